"""Float64 numpy twins for bake.analysis.arealights, written from the integrals (no warp, no bake import).

Each is a different numerical method from the module under test:

* `polygon_irradiance_quadrature(poly)`: E = int_A (n.x^)+ (-n_A.x^) / |x|^2 dA over the planar quad
  itself (bilinear map of the unit square, Gauss-Legendre), not the edge sum.
* `line_irradiance_quadrature(p0, p1)`: int (n.x^)+ / |x|^2 dx along the segment, Gauss-Legendre split
  at the horizon crossing.
* `thin_cylinder_irradiance(p0, p1, r)`: 2 r int (n.x^)+ sin(phi) / |x|^2 dx, the exact first-order
  irradiance of a cylinder of radius r -> 0 (projected width 2 r, foreshortened by the angle phi
  between the view ray and the axis).
* `sphere_visible_irradiance(c, r)`: pi (r/d)^2 cos(theta), exact for a sphere wholly above the
  horizon (the sphere subtends a cap of sin(sigma) = r/d; int_cap cos = pi sin^2 sigma cos theta).
* `sphere_irradiance_quadrature(cos_theta, sin_sigma)`: the horizon-clipped cap by quadrature in the
  cap's own polar coordinates (each azimuth's radial range cut at the horizon in closed form).
* `sphere_brdf_quadrature(nov, alpha, centre, sin_sigma)`: int_cap f_ggx cos dl by the same polar
  rule with brdf_ref's GGX (for lobes smooth on the cap's scale).
* `closest_point_on_sphere_to_ray`, `closest_point_on_segment_to_ray`: by dense search.

References
  Lambert 1760 / Arvo 1995 (polygon form factor); Snyder 1996 (sphere under the horizon);
  Karis 2013, "Real Shading in Unreal Engine 4" (representative points).
"""

from functools import lru_cache

import numpy as np
from numpy.polynomial.legendre import leggauss as _leggauss


@lru_cache(maxsize=None)
def leggauss(n):
    """Gauss-Legendre nodes / weights (cached: numpy solves an n x n eigenproblem per call)."""
    return _leggauss(n)


def _gl(n, a, b):
    x, w = leggauss(n)
    return 0.5 * (b - a) * (x + 1.0) + a, 0.5 * (b - a) * w


def polygon_irradiance_quadrature(poly, n=200):
    """E / L = int over the planar quad `poly` (4, 3) of (z / |x|)+ cos_A / |x|^2 dA: the unit square
    mapped bilinearly onto the quad (exact for a planar quad), n x n Gauss-Legendre nodes. The
    clamp makes the integrand kinked along the horizon line, so convergence there is ~ n^-2."""
    q = np.asarray(poly, np.float64)
    s, ws = _gl(n, 0.0, 1.0)
    S, T = np.meshgrid(s, s, indexing="ij")
    W = np.outer(ws, ws)
    x = ((1 - S) * (1 - T))[..., None] * q[0] + (S * (1 - T))[..., None] * q[1] \
        + (S * T)[..., None] * q[2] + ((1 - S) * T)[..., None] * q[3]
    dxs = (1 - T)[..., None] * (q[1] - q[0]) + T[..., None] * (q[2] - q[3])
    dxt = (1 - S)[..., None] * (q[3] - q[0]) + S[..., None] * (q[2] - q[1])
    cr = np.cross(dxs, dxt)
    dA = np.linalg.norm(cr, axis=-1)
    nA = cr / dA[..., None]
    r2 = np.sum(x * x, axis=-1)
    r = np.sqrt(r2)
    cos_a = np.abs(np.sum(nA * x, axis=-1)) / r
    cos_n = np.maximum(x[..., 2] / r, 0.0)
    return float(np.sum(W * dA * cos_n * cos_a / r2))


def line_irradiance_quadrature(p0, p1, n=128):
    """int (n.x^)+ / |x|^2 dx (arc length) along the segment, split at z = 0."""
    p0, p1 = np.asarray(p0, np.float64), np.asarray(p1, np.float64)
    length = np.linalg.norm(p1 - p0)
    cuts = [0.0, 1.0]
    if (p0[2] > 0) != (p1[2] > 0):
        cuts.insert(1, p0[2] / (p0[2] - p1[2]))
    total = 0.0
    for a, b in zip(cuts[:-1], cuts[1:]):
        t, w = _gl(n, a, b)
        x = p0 + t[:, None] * (p1 - p0)
        r = np.linalg.norm(x, axis=1)
        total += np.sum(w * np.maximum(x[:, 2] / r, 0.0) / r**2) * length
    return float(total)


def thin_cylinder_irradiance(p0, p1, radius, n=128):
    """2 r int (n.x^)+ sin(phi) / |x|^2 dx: a cylinder's irradiance to first order in r / |x|."""
    p0, p1 = np.asarray(p0, np.float64), np.asarray(p1, np.float64)
    axis = (p1 - p0) / np.linalg.norm(p1 - p0)
    cuts = [0.0, 1.0]
    if (p0[2] > 0) != (p1[2] > 0):
        cuts.insert(1, p0[2] / (p0[2] - p1[2]))
    total = 0.0
    for a, b in zip(cuts[:-1], cuts[1:]):
        t, w = _gl(n, a, b)
        x = p0 + t[:, None] * (p1 - p0)
        r = np.linalg.norm(x, axis=1)
        sin_phi = np.linalg.norm(np.cross(x / r[:, None], axis), axis=1)
        total += np.sum(w * np.maximum(x[:, 2] / r, 0.0) * sin_phi / r**2) * np.linalg.norm(p1 - p0)
    return float(2.0 * radius * total)


def sphere_visible_irradiance(centre, radius):
    """pi (r/d)^2 cos(theta) (fully visible sphere)."""
    c = np.asarray(centre, np.float64)
    d = np.linalg.norm(c)
    return float(np.pi * (radius / d) ** 2 * c[2] / d)


def sphere_irradiance_quadrature(cos_theta, sin_sigma, n=400):
    """int_cap (cos)+ dw for a cap of angular radius sigma centred at elevation cos(theta) from n."""
    sigma = np.arcsin(sin_sigma)
    z = cos_theta
    c = np.array([np.sqrt(max(1.0 - z * z, 0.0)), 0.0, z])
    t1 = np.array([c[2], 0.0, -c[0]])
    t2 = np.array([0.0, 1.0, 0.0])
    psi, wpsi = _gl(n, 0.0, 2.0 * np.pi)
    b = np.cos(psi) * t1[2] + np.sin(psi) * t2[2]
    # cos(theta(rho)) = z cos(rho) + b sin(rho) >= 0  <=>  rho in [delta - pi/2, delta + pi/2]
    delta = np.arctan2(b, z)
    lo = np.clip(delta - np.pi / 2, 0.0, sigma)
    hi = np.clip(delta + np.pi / 2, 0.0, sigma)
    x, w = leggauss(n)
    rho = 0.5 * (hi - lo)[:, None] * (x + 1.0) + lo[:, None]
    wr = 0.5 * (hi - lo)[:, None] * w
    val = np.maximum(z * np.cos(rho) + b[:, None] * np.sin(rho), 0.0) * np.sin(rho)
    return float(np.sum(np.sum(val * wr, axis=1) * wpsi))


def sphere_brdf_quadrature(nov, alpha, centre, sin_sigma, n=256):
    """int over the cap of sin(sigma) = sin_sigma around the unit `centre` of f_ggx(v, l) (n.l)+ dl
    (brdf_ref.ggx_brdf_cos, F = 1): Gauss-Legendre in the cap's polar coordinates (psi, rho), the
    radial range cut at the horizon per azimuth, as in sphere_irradiance_quadrature."""
    from tests.reference.brdf_ref import ggx_brdf_cos

    c = np.asarray(centre, np.float64)
    c = c / np.linalg.norm(c)
    a = np.array([0.0, 1.0, 0.0]) if abs(c[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    t1 = np.cross(a, c)
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(c, t1)
    sigma = np.arcsin(sin_sigma)
    psi, wpsi = _gl(n, 0.0, 2.0 * np.pi)
    t = np.cos(psi)[:, None] * t1 + np.sin(psi)[:, None] * t2
    b = t[:, 2]
    delta = np.arctan2(b, c[2])
    lo = np.clip(delta - np.pi / 2, 0.0, sigma)
    hi = np.clip(delta + np.pi / 2, 0.0, sigma)
    x, w = leggauss(n)
    rho = 0.5 * (hi - lo)[:, None] * (x + 1.0) + lo[:, None]
    wr = 0.5 * (hi - lo)[:, None] * w
    l = np.cos(rho)[..., None] * c + np.sin(rho)[..., None] * t[:, None, :]
    v = np.array([np.sqrt(max(1.0 - nov * nov, 0.0)), 0.0, nov])
    val = ggx_brdf_cos(np.broadcast_to(v, l.shape), l, alpha) * np.sin(rho)
    return float(np.sum(np.sum(val * wr, axis=1) * wpsi))


def closest_point_on_sphere_to_ray(centre, radius, r, n=400):
    """The sphere point nearest the ray {t r, t >= 0}, by a dense (theta, phi) search."""
    th, ph = np.meshgrid(np.linspace(0, np.pi, n), np.linspace(0, 2 * np.pi, 2 * n), indexing="ij")
    pts = centre + radius * np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    t = np.maximum(pts @ r, 0.0)
    d = np.linalg.norm(pts - t[..., None] * r, axis=-1)
    return pts.reshape(-1, 3)[np.argmin(d)], float(d.min())


def closest_point_on_segment_to_ray(p0, p1, r, n=200001):
    """The segment point nearest the line {t r} (t free: Karis's construction), by a dense search."""
    t = np.linspace(0.0, 1.0, n)
    pts = p0 + t[:, None] * (p1 - p0)
    d = np.linalg.norm(pts - (pts @ r)[:, None] * r, axis=1)
    return pts[np.argmin(d)]
