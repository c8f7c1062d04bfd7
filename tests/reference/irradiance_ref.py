"""Float64 numpy twins of the irradiance kernels and reconstructions, written from the maths
(no warp import, and none of bake.products.irradiance's own formulas):

* real SH from the associated Legendre recurrence (no Condon-Shortley phase, R&H's signs):
  Y_lm = K_lm P_l^|m|(cos t) {sqrt2 cos(m phi) (m > 0), 1 (m = 0), sqrt2 sin(|m| phi) (m < 0)},
  K_lm = sqrt((2l+1)/(4pi) (l-|m|)!/(l+|m|)!), phi = atan2(y, x), cos t = z;
* A_l from a numerical integral of P_l(x) x over [0, 1] (R&H 2001 eq. 8);
* the exact convolution by brute force over every texel;
* the other bases straight from their definitions.
"""

import math

import numpy as np


def legendre_p(l, m, x):
    """Associated Legendre P_l^m(x), m >= 0, without the (-1)^m phase."""
    pmm = np.ones_like(x)
    s = np.sqrt(np.maximum(0.0, 1.0 - x * x))
    for i in range(1, m + 1):
        pmm = pmm * (2 * i - 1) * s
    if l == m:
        return pmm
    pm1 = x * (2 * m + 1) * pmm
    if l == m + 1:
        return pm1
    for ll in range(m + 2, l + 1):
        pm1, pmm = ((2 * ll - 1) * x * pm1 - (ll + m - 1) * pmm) / (ll - m), pm1
    return pm1


def sh_basis(d, order):
    d = np.asarray(d, np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    phi = np.arctan2(y, x)
    out = []
    for l in range(order + 1):
        for m in range(-l, l + 1):
            am = abs(m)
            K = math.sqrt((2 * l + 1) / (4 * math.pi) * math.factorial(l - am) / math.factorial(l + am))
            P = legendre_p(l, am, z)
            if m > 0:
                out.append(math.sqrt(2) * K * P * np.cos(m * phi))
            elif m < 0:
                out.append(math.sqrt(2) * K * P * np.sin(am * phi))
            else:
                out.append(K * P)
    return np.stack(out, axis=-1)


def cosine_lobe_factor(l, n=4000):
    """A_l = 2 pi int_0^1 P_l(x) x dx (Gauss-Legendre, exact for these polynomials)."""
    x, w = np.polynomial.legendre.leggauss(64)
    t = 0.5 * (x + 1.0)
    return 2.0 * math.pi * 0.5 * np.sum(w * legendre_p(l, 0, t) * t)


def project(radiance, dirs, omega, order, M=np.eye(3)):
    """L_i = sum_t Y_i(M d_t) L_t omega_t."""
    d = np.asarray(dirs, np.float64).reshape(-1, 3) @ np.asarray(M).T
    Y = sh_basis(d, order)
    L = np.asarray(radiance, np.float64).reshape(-1, 3) * np.asarray(omega, np.float64).reshape(-1, 1)
    ok = np.asarray(omega).reshape(-1) > 0
    return Y[ok].T @ L[ok]


def sh_irradiance(L, order, window=None):
    w = np.ones(order + 1) if window is None else np.asarray(window)
    f = []
    for l in range(order + 1):
        f += [cosine_lobe_factor(l) * w[l]] * (2 * l + 1)
    return np.asarray(L)[: (order + 1) ** 2] * np.array(f)[:, None]


def sh_eval(E, order, d):
    return sh_basis(d, order) @ E


def exact_irradiance(radiance, dirs, omega, normals):
    """Brute force: E(n) = sum_t L_t omega_t max(n . d_t, 0)."""
    d = np.asarray(dirs, np.float64).reshape(-1, 3)
    L = np.asarray(radiance, np.float64).reshape(-1, 3) * np.asarray(omega, np.float64).reshape(-1, 1)
    ok = np.asarray(omega).reshape(-1) > 0
    return np.maximum(np.asarray(normals, np.float64) @ d[ok].T, 0.0) @ L[ok]


def hanning(order):
    return np.array([(1 + math.cos(math.pi * l / (order + 1))) / 2 for l in range(order + 1)])


def lanczos(order):
    out = [1.0]
    for l in range(1, order + 1):
        a = math.pi * l / (order + 1)
        out.append(math.sin(a) / a)
    return np.array(out)


def ambient_cube(c, n):
    """F_AC(n) = n.n-weighted selection: sum over axes of n_i^2 * (c+ if n_i >= 0 else c-)."""
    n = np.asarray(n, np.float64)
    out = np.zeros((len(n), 3))
    for i in range(3):
        pos = n[:, i] >= 0
        out += (n[:, i] ** 2)[:, None] * np.where(pos[:, None], c[2 * i][None], c[2 * i + 1][None])
    return out


def hl2(Ek, n_tangent):
    m = np.array([[-1 / math.sqrt(6), 1 / math.sqrt(2), 1 / math.sqrt(3)],
                  [-1 / math.sqrt(6), -1 / math.sqrt(2), 1 / math.sqrt(3)],
                  [math.sqrt(2 / 3), 0.0, 1 / math.sqrt(3)]])
    w = np.maximum(np.asarray(n_tangent) @ m.T, 0.0) ** 2
    return (w / w.sum(axis=1, keepdims=True)) @ np.asarray(Ek)


def sky_ground(sky, ground, n, up=(0.0, 1.0, 0.0)):
    c = np.asarray(n) @ np.asarray(up)
    return math.pi * (((1 + c) / 2)[:, None] * sky + ((1 - c) / 2)[:, None] * ground)


def hbasis(n_tangent, count):
    """Habel & Wimmer 2010 from (theta, phi): 1/sqrt(2pi); sqrt(3/2pi) sin(phi) sin(t);
    sqrt(3/2pi) (2 cos t - 1); sqrt(3/2pi) cos(phi) sin(t); 1/2 sqrt(15/2pi) sin(2phi) sin^2 t;
    1/2 sqrt(15/2pi) cos(2phi) sin^2 t."""
    n = np.asarray(n_tangent, np.float64)
    t = np.arccos(np.clip(n[:, 2], -1, 1))
    p = np.arctan2(n[:, 1], n[:, 0])
    a = math.sqrt(3 / (2 * math.pi))
    b = 0.5 * math.sqrt(15 / (2 * math.pi))
    cols = [np.full(len(n), 1 / math.sqrt(2 * math.pi)), a * np.sin(p) * np.sin(t), a * (2 * np.cos(t) - 1),
            a * np.cos(p) * np.sin(t), b * np.sin(2 * p) * np.sin(t) ** 2, b * np.cos(2 * p) * np.sin(t) ** 2]
    return np.stack(cols[:count], axis=-1)


def sphere_quadrature(n=200000):
    """Equal-area random-free quadrature: spherical Fibonacci points, weight 4 pi / n each."""
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    phi = math.pi * (3 - math.sqrt(5)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1), np.full(n, 4 * math.pi / n)


def sg(v, mu, lam):
    return np.exp(lam * (np.asarray(v) @ np.asarray(mu) - 1.0))


def sg_cosine(lam, mu_dot_n, quad=None):
    """int exp(lam (w.a - 1)) max(w.n, 0) dw by brute-force quadrature, a = +Z."""
    q, w = quad if quad is not None else sphere_quadrature()
    out = []
    for c in np.atleast_1d(mu_dot_n):
        n = np.array([math.sqrt(max(0.0, 1 - c * c)), 0.0, c])
        out.append(np.sum(w * np.exp(lam * (q[:, 2] - 1)) * np.maximum(q @ n, 0.0)))
    return np.array(out)
