"""Float64 numpy twins of the BRDF-table maths, written from the integrals (no warp, no kernels).

Everything here is deliberately a *different* numerical method from the warp kernels: the
kernels use quasi-Monte Carlo importance sampling in float32; these use tensor Gauss-Legendre
quadrature in float64 with the horizon handled in closed form, so a shared bug is unlikely.

Frame: n = +z, v = (sin theta_v, 0, cos theta_v) in the xz plane, h = (sin t cos p, sin t sin p, cos t).

References
  Walter et al. 2007, "Microfacet Models for Refraction through Rough Surfaces" (GGX D).
  Heitz 2014, "Understanding the Masking-Shadowing Function in Microfacet-Based BRDFs", eq. 99
      (height-correlated Smith G2).
  Karis 2013, "Real Shading in Unreal Engine 4" (split-sum scale / bias).
  Estevez & Kulla 2017, "Production Friendly Microfacet Sheen BRDF" (Charlie D).
  Neubelt & Pettineo 2013, "Crafting a Next-Gen Material Pipeline for The Order: 1886" (cloth V).
  Heitz, Dupuy, Hill, Neubelt 2016, "Real-Time Polygonal-Light Shading with Linearly
      Transformed Cosines" (LTC, polygon edge integral).
  Arvo 1995, "Stratified Sampling of Spherical Triangles".
"""

import numpy as np
from numpy.polynomial.legendre import leggauss

# --------------------------------------------------------------------------- BRDF terms


def ggx_d(cos_h, alpha):
    """GGX / Trowbridge-Reitz NDF, density w.r.t. solid angle of h (projected area normalised)."""
    a2 = alpha * alpha
    c2 = cos_h * cos_h
    return a2 / (np.pi * (c2 * (a2 - 1.0) + 1.0) ** 2)


def smith_g2_correlated(nov, nol, alpha):
    """Height-correlated Smith G2 = 1 / (1 + Lambda(v) + Lambda(l)) for GGX (Heitz 2014 eq. 99)."""
    a2 = alpha * alpha
    lam_v = 0.5 * (-1.0 + np.sqrt(1.0 + a2 * (1.0 - nov * nov) / (nov * nov)))
    lam_l = 0.5 * (-1.0 + np.sqrt(1.0 + a2 * (1.0 - nol * nol) / (nol * nol)))
    return 1.0 / (1.0 + lam_v + lam_l)


def charlie_d(cos_h, alpha):
    """Charlie sheen NDF (Estevez & Kulla 2017): (2 + 1/alpha) sin(theta_h)^(1/alpha) / (2 pi)."""
    sin2 = np.maximum(1.0 - cos_h * cos_h, 0.0)
    return (2.0 + 1.0 / alpha) * sin2 ** (0.5 / alpha) / (2.0 * np.pi)


def neubelt_v(nov, nol):
    """Cloth visibility V = G / (4 nov nol) of Neubelt & Pettineo 2013: 1 / (4 (nol + nov - nol nov))."""
    return 1.0 / (4.0 * (nol + nov - nol * nov))


def ggx_lambda(cos_w, alpha):
    """Smith Lambda for GGX from its definition in tan(theta) (Heitz 2014 eq. 72):
    (-1 + sqrt(1 + alpha^2 tan^2 theta)) / 2."""
    tan2 = (1.0 - cos_w * cos_w) / (cos_w * cos_w)
    return 0.5 * (-1.0 + np.sqrt(1.0 + alpha * alpha * tan2))


def ggx_g1(cos_w, alpha):
    """Smith G1 = 1 / (1 + Lambda) (Heitz 2014 eq. 43)."""
    return 1.0 / (1.0 + ggx_lambda(cos_w, alpha))


# --------------------------------------------------------------------------- sampling densities
# Each a density w.r.t. solid angle of h (or w) on the unit sphere, 0 below the surface, written
# from the papers' definitions (not from the samplers, which these test).


def ggx_vndf_pdf(v, h, alpha):
    """Visible normals of v: D_v(h) = G1(v) max(v.h, 0) D(h) / (n.v) (Heitz 2018 eq. 3)."""
    voh = np.maximum(np.sum(v * h, axis=-1), 0.0)
    return np.where(h[..., 2] > 0.0, ggx_g1(v[..., 2], alpha) * voh * ggx_d(h[..., 2], alpha) / v[..., 2], 0.0)


def ggx_dcos_pdf(h, alpha):
    """D(h) (n.h): the density that int D (n.h) dh = 1 makes one."""
    return np.where(h[..., 2] > 0.0, ggx_d(h[..., 2], alpha) * h[..., 2], 0.0)


def charlie_dcos_pdf(h, alpha):
    """D_charlie(h) (n.h)."""
    return np.where(h[..., 2] > 0.0, charlie_d(h[..., 2], alpha) * h[..., 2], 0.0)


def cosine_pdf(w):
    """The cosine lobe, max(n.w, 0) / pi."""
    return np.maximum(w[..., 2], 0.0) / np.pi


def ggx_brdf_cos(v, l, alpha):
    """f(v, l) * cos(theta_l) of GGX with height-correlated Smith, no Fresnel; 0 below the horizon.
    v, l: (..., 3) unit vectors in the local frame (n = +z)."""
    nov = v[..., 2]
    nol = l[..., 2]
    h = v + l
    h = h / np.linalg.norm(h, axis=-1, keepdims=True)
    ok = nol > 0.0
    nol_s = np.where(ok, nol, 1.0)
    val = ggx_d(h[..., 2], alpha) * smith_g2_correlated(nov, nol_s, alpha) / (4.0 * nov)
    return np.where(ok, val, 0.0)


# --------------------------------------------------------------------------- DFG quadrature


def _phi_max(cos_v, sin_v, cos_h, sin_h):
    """Half-width of the azimuth range of h whose mirror direction l = 2(v.h)h - v is above the
    horizon: n.l > 0  <=>  cos(phi) > cos_v (1 - 2 cos_h^2) / (2 sin_v sin_h cos_h)."""
    num = cos_v * (1.0 - 2.0 * cos_h * cos_h)
    den = 2.0 * sin_v * sin_h * cos_h
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where(den > 0.0, num / np.where(den > 0.0, den, 1.0), np.where(num < 0.0, -np.inf, np.inf))
    return np.arccos(np.clip(c, -1.0, 1.0))


def _graded_nodes(n, levels=10, q=0.25):
    """Gauss-Legendre nodes and weights on [0, 1] graded towards x = 1: `n` nodes on each of the
    intervals [1 - q^k, 1 - q^(k+1)] (k < levels) and on [1 - q^levels, 1]. The horizon makes the
    integrands vary on a scale ~ n.v next to the cut (V n.l rises from 0 over n.l ~ n.v), which
    uniform Gauss-Legendre cannot resolve at grazing n.v; the grading resolves widths >= q^levels."""
    x, w = leggauss(n)
    edges = np.r_[1.0 - q ** np.arange(levels + 1), 1.0]
    xs, ws = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        xs.append(0.5 * (b - a) * (x + 1.0) + a)
        ws.append(0.5 * (b - a) * w)
    return np.concatenate(xs), np.concatenate(ws)


def _gl(n, a, b):
    x, w = _graded_nodes(n)
    return (b - a)[..., None] * x + a[..., None], (b - a)[..., None] * w


def _half_vector_integral(nov, alpha, ndf, integrand, n_u, n_phi):
    """Integrate integrand(cos_v, l, h, nol, voh, cos_h) * D(h) * 4 (v.h) d(omega_h) over the h whose
    mirror l is above the horizon, for arrays nov, alpha of one shape (broadcast together).

    The polar angle of h is mapped to a variable u in which D(h) cos(theta_h) d(omega_h) =
    weight(u) du dphi / (2 pi) is smooth (GGX: its CDF, weight 1; Charlie: u = sin(theta_h)); u is split
    at the two kinks of the horizon cut (theta_h = pi/4 -+ theta_v/2), and phi runs over
    [0, phi_max(theta_h)] (times 2 by the xz-plane symmetry). Gauss-Legendre on every segment.
    """
    nov, alpha = np.broadcast_arrays(np.asarray(nov, np.float64), np.asarray(alpha, np.float64))
    cos_v = nov
    sin_v = np.sqrt(np.maximum(1.0 - nov * nov, 0.0))
    theta_v = np.arccos(np.clip(nov, -1.0, 1.0))
    total = np.zeros(nov.shape)
    t_kinks = [np.zeros(nov.shape), np.pi / 4 - theta_v / 2, np.pi / 4 + theta_v / 2]
    u_kinks = [ndf["cdf"](t, alpha) for t in t_kinks]
    xp, wp_ = _graded_nodes(n_phi)
    for seg in range(2):
        u, wu = _gl(n_u, u_kinks[seg], u_kinks[seg + 1])  # (..., n_u)
        cos_h = ndf["cos_from_u"](u, alpha[..., None])
        sin_h = np.sqrt(np.maximum(1.0 - cos_h * cos_h, 0.0))
        pmax = _phi_max(cos_v[..., None], sin_v[..., None], cos_h, sin_h)  # (..., n_u)
        phi = pmax[..., None] * xp  # (..., n_u, n_phi), graded towards the cut at phi_max
        wphi = pmax[..., None] * wp_
        cv = cos_v[..., None, None]
        sv = sin_v[..., None, None]
        ch = cos_h[..., None]
        sh = sin_h[..., None]
        voh = sv * sh * np.cos(phi) + cv * ch
        nol = 2.0 * voh * ch - cv
        val = integrand(cv, nol, voh, ch, alpha[..., None, None])
        # D(h) d(omega_h) = weight(u) du dphi / (2 pi cos_h); factor 2: phi in [-phi_max, phi_max]
        jac = ndf["weight"](u, alpha[..., None])[..., None]
        val = val * jac * 4.0 * voh / (2.0 * np.pi * ch) * 2.0
        # empty segments (n.v = 0 or 1) put nodes where the integrand is 0/0 but the weight is 0
        val = np.where(wphi * wu[..., None] > 0.0, val, 0.0)
        total = total + np.sum(np.sum(val * wphi, axis=-1) * wu, axis=-1)
    return total


def _ggx_cdf(theta, alpha):
    # CDF of D(h) cos(theta_h) d(omega_h) in theta_h: u = sin^2 / (alpha^2 cos^2 + sin^2)
    s2 = np.sin(theta) ** 2
    c2 = np.cos(theta) ** 2
    den = alpha * alpha * c2 + s2
    return np.where(den > 0.0, s2 / np.where(den > 0.0, den, 1.0), 0.0)


def _ggx_cos_from_u(u, alpha):
    return np.sqrt((1.0 - u) / (1.0 + (alpha * alpha - 1.0) * u))


def _charlie_u(theta, alpha):
    # u = s = sin(theta_h): D cos d(omega) = (2 + 1/alpha) s^(1 + 1/alpha) ds dphi / (2 pi), a
    # polynomial-like weight whose mass sits at s -> 1 for small alpha, where the nodes are graded.
    # (Its CDF s^(2 + 1/alpha) would make the mapped integrand singular at u = 0.)
    return np.sin(np.clip(theta, 0.0, np.pi / 2))


def _charlie_cos_from_u(u, alpha):
    return np.sqrt(np.maximum(1.0 - u * u, 0.0))


def _charlie_weight(u, alpha):
    return (2.0 + 1.0 / alpha) * u ** (1.0 + 1.0 / alpha)


GGX = {"cdf": _ggx_cdf, "cos_from_u": _ggx_cos_from_u, "weight": lambda u, a: np.ones_like(u)}
CHARLIE = {"cdf": _charlie_u, "cos_from_u": _charlie_cos_from_u, "weight": _charlie_weight}


def _ggx_vis_nol(cv, nol, alpha):
    # V * nol with V = G2 / (4 nov nol), G2 height-correlated (Heitz 2014 eq. 99)
    a2 = alpha * alpha
    sv = np.sqrt(cv * cv * (1.0 - a2) + a2)
    sl = np.sqrt(nol * nol * (1.0 - a2) + a2)
    return nol * 0.5 / (nol * sv + cv * sl)


def dfg_reference(nov, roughness, n_u=24, n_phi=16):
    """(A, B, C) in float64 for broadcastable arrays nov, roughness (perceptual, alpha = r^2):
        A = int f_ggx (1 - Fc) cos dl,  B = int f_ggx Fc cos dl,  Fc = (1 - v.h)^5
        C = int f_cloth cos dl with Charlie D and Neubelt V (no Fresnel).
    alpha is floored at ALPHA_MIN like in the kernels."""
    nov = np.asarray(nov, np.float64)
    roughness = np.asarray(roughness, np.float64)
    alpha = roughness * roughness

    def spec(fresnel_weight):
        def integrand(cv, nol, voh, ch, a):
            fc = (1.0 - voh) ** 5
            return _ggx_vis_nol(cv, nol, a) * fresnel_weight(fc)

        return integrand

    def cloth(cv, nol, voh, ch, a):
        return neubelt_v(cv, nol) * nol

    a_ggx = np.maximum(alpha, ALPHA_MIN)
    A = _half_vector_integral(nov, a_ggx, GGX, spec(lambda fc: 1.0 - fc), n_u, n_phi)
    B = _half_vector_integral(nov, a_ggx, GGX, spec(lambda fc: fc), n_u, n_phi)
    a_cloth = np.maximum(alpha, ALPHA_MIN)
    C = _half_vector_integral(nov, a_cloth, CHARLIE, cloth, n_u, n_phi)
    return A, B, C


# The kernels' guard (kernels/dfg.py ALPHA_MIN): alpha = 0 is a delta lobe; the integrals are
# continuous in alpha, so the floor is applied identically here.
ALPHA_MIN = 1e-6


def dfg_bruteforce(nov, roughness, n=400):
    """A crude but independent check of dfg_reference: midpoint rule over l in (cos theta_l, phi_l),
    the plain definition int f cos dl, usable only for moderate roughness (no importance mapping)."""
    alpha = roughness * roughness
    ct = (np.arange(n) + 0.5) / n
    ph = (np.arange(2 * n) + 0.5) / (2 * n) * np.pi  # phi in [0, pi], times 2 by symmetry
    ct, ph = np.meshgrid(ct, ph, indexing="ij")
    st = np.sqrt(1.0 - ct * ct)
    l = np.stack([st * np.cos(ph), st * np.sin(ph), ct], axis=-1)
    v = np.array([np.sqrt(1.0 - nov * nov), 0.0, nov])
    fcos = ggx_brdf_cos(v, l, alpha)
    h = (v + l) / np.linalg.norm(v + l, axis=-1, keepdims=True)
    fc = (1.0 - np.sum(v * h, axis=-1)) ** 5
    dw = (1.0 / n) * (np.pi / (2 * n)) * 2.0
    return np.sum(fcos * (1.0 - fc)) * dw, np.sum(fcos * fc) * dw
