"""Microfacet BRDF terms and their samplers, float64 numpy (local frame: n = +z).

The twin of kernels/brdf.py (warp, float32): the same formulas in the same float order, so that
a host computation (a sample table, the area-light study) and a kernel agree to float32 rounding.
Everything is vectorised: arguments broadcast together; vectors are (..., 3) arrays.

Names follow pbrt-v4 and the papers: D (NDF, density per steradian of the half vector h with
int D (n.h) dh = 1), Lambda, G1, G2 (height-correlated), V = G2 / (4 n.v n.l) (visibility).
alpha comes from `bake.brdf.roughness_to_alpha`; nothing here converts roughness.

Samplers are pbrt-style triads, declared side by side:
    X_sample(..., u1, u2) -> h        a warp of the unit square
    X_pdf(..., h)                     its density w.r.t. solid angle of h
    X_invert(..., h) -> (u1, u2)      the inverse warp: X_invert(X_sample(u)) = u
For a mirror direction l = reflect(-v, h) the density of l is pdf(h) / (4 v.h) (Walter et al.
2007, eq. 14): `mirror_pdf`.

References
  Walter, Marschner, Li, Torrance 2007, "Microfacet Models for Refraction through Rough
      Surfaces" (GGX D eq. 33, D cos sampling eq. 35-36, the half-vector Jacobian eq. 14).
  Heitz 2014, "Understanding the Masking-Shadowing Function in Microfacet-Based BRDFs", JCGT 3(2)
      (Lambda eq. 72, G1 = 1 / (1 + Lambda), height-correlated G2 eq. 99).
  Heitz 2018, "Sampling the GGX Distribution of Visible Normals", JCGT 7(4) (listing 1; the
      visible-normal density D_v(h) = G1(v) max(v.h, 0) D(h) / n.v, eq. 3).
  Estevez & Kulla 2017, "Production Friendly Microfacet Sheen BRDF" (Charlie D, eq. 2).
  Neubelt & Pettineo 2013, "Crafting a Next-Gen Material Pipeline for The Order: 1886" (cloth V,
      after Ashikhmin & Premoze 2007).
  Karis 2013, "Real Shading in Unreal Engine 4" (the N = V = R prefilter lobes, p. 4).
"""

import numpy as np

from .constants import INV_PI, LAMBDA_COS2_MIN, PI, TWO_PI


def _dot(a, b):
    return np.sum(a * b, axis=-1)


def _normalize(a):
    return a / np.sqrt(_dot(a, a))[..., None]


def _azimuth_u(x, y):
    # u in [0, 1) of the azimuth phi = 2 pi u (the inverse of every sampler's phi = 2 pi u2)
    u = np.arctan2(y, x) * (1.0 / TWO_PI)
    return np.where(u < 0.0, u + 1.0, u)


# ============================================================================ GGX terms
def ggx_d(cos_h, alpha):
    """GGX / Trowbridge-Reitz NDF (Walter 2007 eq. 33): a^2 / (pi ((n.h)^2 (a^2 - 1) + 1)^2)."""
    a2 = alpha * alpha
    t = cos_h * cos_h * (a2 - 1.0) + 1.0
    return a2 / (PI * t * t)


def ggx_lambda(cos_w, alpha):
    """Smith Lambda for GGX: (sqrt(1 + a^2 tan^2(theta_w)) - 1) / 2 (Heitz 2014 eq. 72).
    (n.w)^2 is floored at LAMBDA_COS2_MIN so that n.w = 0 stays finite; use it for n.w > 0."""
    c2 = np.maximum(cos_w * cos_w, LAMBDA_COS2_MIN)
    return 0.5 * (np.sqrt(1.0 + alpha * alpha * (1.0 - c2) / c2) - 1.0)


def ggx_g1(cos_w, alpha):
    """Smith G1 = 1 / (1 + Lambda) = 2 n.w / (n.w + sqrt(a^2 + (1 - a^2) (n.w)^2)) (Heitz 2014 eq. 72),
    in the form without tan, finite (-> 0) at n.w = 0."""
    a2 = alpha * alpha
    return 2.0 * cos_w / (cos_w + np.sqrt(a2 + (1.0 - a2) * cos_w * cos_w))


def ggx_g2(nov, nol, alpha):
    """Height-correlated Smith G2 = 1 / (1 + Lambda(v) + Lambda(l)) (Heitz 2014 eq. 99)."""
    return 1.0 / (1.0 + ggx_lambda(nov, alpha) + ggx_lambda(nol, alpha))


def ggx_v(nov, nol, alpha):
    """V = G2 / (4 n.v n.l), height-correlated G2 (Heitz 2014 eq. 99), in the division-free form
    0.5 / (n.l sv + n.v sl), sw = sqrt((n.w)^2 (1 - a^2) + a^2)."""
    a2 = alpha * alpha
    sv = np.sqrt(nov * nov * (1.0 - a2) + a2)
    sl = np.sqrt(nol * nol * (1.0 - a2) + a2)
    return 0.5 / (nol * sv + nov * sl)


def ggx_g2_over_g1(nov, nol, alpha):
    """G2(v, l) / G1(v) = n.l (n.v + sv) / (n.l sv + n.v sl): the weight f cos / pdf of visible-normal
    sampling, written without 1/n.v so that it stays finite (-> 1) at grazing n.v -> 0."""
    a2 = alpha * alpha
    sv = np.sqrt(nov * nov * (1.0 - a2) + a2)
    sl = np.sqrt(nol * nol * (1.0 - a2) + a2)
    return nol * (nov + sv) / (nol * sv + nov * sl)


def ggx_lobe_nv(c, alpha):
    """The GGX prefilter lobe at n = v = r as a function of c = n.l, up to the factor 1/pi (both
    prefilter integrators normalise by the sum of the weights): W(c) = D(h) c with
    (n.h)^2 = (1 + c) / 2 (Karis 2013, p. 4). 0 is not imposed below the horizon (callers do)."""
    a2 = alpha * alpha
    t = 0.5 * (1.0 + c) * (a2 - 1.0) + 1.0
    return c * a2 / (t * t)


# ============================================================================ GGX samplers
def ggx_vndf_sample(v, alpha, u1, u2):
    """h ~ D_v(h) = G1(v) max(v.h, 0) D(h) / n.v, the visible normals of v (Heitz 2018, listing 1):
    v stretched to the alpha = 1 configuration, a point of the unit disk warped onto the visible
    half of its projection, lifted to the hemisphere and unstretched. v (..., 3), v.z > 0."""
    a = alpha
    vh = _normalize(np.stack([a * v[..., 0], a * v[..., 1], v[..., 2]], axis=-1))
    t1, t2 = _vndf_frame(vh)
    r = np.sqrt(u1)
    phi = TWO_PI * u2
    p1 = r * np.cos(phi)
    p2 = r * np.sin(phi)
    s = 0.5 * (1.0 + vh[..., 2])
    p2 = (1.0 - s) * np.sqrt(np.maximum(1.0 - p1 * p1, 0.0)) + s * p2
    nh = p1[..., None] * t1 + p2[..., None] * t2 + np.sqrt(np.maximum(1.0 - p1 * p1 - p2 * p2, 0.0))[..., None] * vh
    return _normalize(np.stack([a * nh[..., 0], a * nh[..., 1], np.maximum(nh[..., 2], 0.0)], axis=-1))


def _vndf_frame(vh):
    # Heitz 2018 listing 1: T1 = normalize(-vh.y, vh.x, 0), or +x when vh = +z (the normal view)
    lensq = vh[..., 0] ** 2 + vh[..., 1] ** 2
    inv = np.where(lensq > 0.0, 1.0 / np.sqrt(np.where(lensq > 0.0, lensq, 1.0)), 0.0)
    t1 = np.where((lensq > 0.0)[..., None], np.stack([-vh[..., 1] * inv, vh[..., 0] * inv, 0.0 * inv], axis=-1),
                  np.array([1.0, 0.0, 0.0]))
    return t1, np.cross(vh, t1)


def ggx_vndf_pdf(v, h, alpha):
    """Density of `ggx_vndf_sample` w.r.t. solid angle of h: G1(v) max(v.h, 0) D(h) / n.v (Heitz 2018
    eq. 3); 0 for h below the surface."""
    pdf = ggx_g1(v[..., 2], alpha) * np.maximum(_dot(v, h), 0.0) * ggx_d(h[..., 2], alpha) / v[..., 2]
    return np.where(h[..., 2] > 0.0, pdf, 0.0)


def ggx_vndf_invert(v, h, alpha):
    """(u1, u2) with ggx_vndf_sample(v, alpha, u1, u2) = h, for h with v.h > 0: stretch h back to
    the hemisphere normal nh, project it onto the disk frame (t1, t2), undo the warp of p2."""
    a = alpha
    vh = _normalize(np.stack([a * v[..., 0], a * v[..., 1], v[..., 2]], axis=-1))
    t1, t2 = _vndf_frame(vh)
    nh = _normalize(np.stack([h[..., 0] / a, h[..., 1] / a, h[..., 2]], axis=-1))
    p1 = _dot(nh, t1)
    p2 = _dot(nh, t2)
    s = 0.5 * (1.0 + vh[..., 2])
    p2 = (p2 - (1.0 - s) * np.sqrt(np.maximum(1.0 - p1 * p1, 0.0))) / s
    return p1 * p1 + p2 * p2, _azimuth_u(p1, p2)


def ggx_dcos_cos2(u1, alpha):
    """cos^2(theta_h) of h ~ D(h) cos(theta_h): (1 - u) / (1 + (a^2 - 1) u) (Walter 2007 eq. 35)."""
    a2 = alpha * alpha
    return (1.0 - u1) / (1.0 + (a2 - 1.0) * u1)


def ggx_dcos_sample(alpha, u1, u2):
    """h ~ D(h) cos(theta_h) (Walter 2007 eq. 35-36), phi = 2 pi u2. sin^2 = a^2 u / (1 + (a^2 - 1) u)
    directly, without the cancellation of 1 - cos^2 for narrow lobes."""
    a2 = alpha * alpha
    den = 1.0 + (a2 - 1.0) * u1
    c2 = (1.0 - u1) / den
    s = np.sqrt(a2 * u1 / den)
    phi = TWO_PI * u2
    return np.stack([s * np.cos(phi), s * np.sin(phi), np.sqrt(c2)], axis=-1)


def ggx_dcos_pdf(h, alpha):
    """Density of `ggx_dcos_sample` w.r.t. solid angle of h: D(h) cos(theta_h) (0 below)."""
    return np.where(h[..., 2] > 0.0, ggx_d(h[..., 2], alpha) * h[..., 2], 0.0)


def ggx_dcos_invert(h, alpha):
    """(u1, u2) of `ggx_dcos_sample`: u1 = sin^2 / (a^2 cos^2 + sin^2), the CDF of D cos in theta_h."""
    s2 = h[..., 0] * h[..., 0] + h[..., 1] * h[..., 1]
    c2 = h[..., 2] * h[..., 2]
    return s2 / (alpha * alpha * c2 + s2), _azimuth_u(h[..., 0], h[..., 1])


def mirror_pdf(pdf_h, voh):
    """Density of l = reflect(-v, h) w.r.t. solid angle of l, given the density of h:
    pdf_h / (4 v.h) (Walter 2007 eq. 14)."""
    return pdf_h / (4.0 * voh)


# ============================================================================ Charlie (cloth)
def charlie_d(cos_h, alpha):
    """Charlie sheen NDF (Estevez & Kulla 2017 eq. 2): (2 + 1/alpha) sin(theta_h)^(1/alpha) / (2 pi)."""
    sin2 = np.maximum(1.0 - cos_h * cos_h, 0.0)
    return (2.0 + 1.0 / alpha) * sin2 ** (0.5 / alpha) * (0.5 * INV_PI)


def neubelt_v(nov, nol):
    """Cloth visibility V = G / (4 n.v n.l) = 1 / (4 (n.l + n.v - n.l n.v)) (Neubelt & Pettineo 2013)."""
    return 1.0 / (4.0 * (nol + nov - nol * nov))


def charlie_lobe_nv(c, alpha):
    """The Charlie prefilter lobe at n = v = r as a function of c = n.l, up to a constant factor:
    W(c) = D(h) c ~ c sin^2(theta_h)^(1 / (2 alpha)), sin^2(theta_h) = (1 - c) / 2. The factor
    2^(-1 / (2 alpha)) is dropped (it underflows float64 for alpha < 1e-3 and cancels in the ratio);
    the power as exp(log(.) k) so that (1 - c) = 0 gives 0 without a warning."""
    with np.errstate(divide="ignore"):
        return c * np.exp(np.log(np.maximum(1.0 - c, 0.0)) * (0.5 / alpha))


def charlie_dcos_cos2(u1, alpha):
    """cos^2(theta_h) of h ~ D_charlie(h) cos(theta_h): the density of s = sin(theta_h) is
    (2 + 1/alpha) s^(1 + 1/alpha) ds, so s = u^(alpha / (2 alpha + 1)); returned as
    cos^2 = -expm1(2 ln s), which keeps its digits as s -> 1 (small alpha)."""
    e = alpha / (2.0 * alpha + 1.0)
    return -np.expm1(2.0 * e * np.log(u1))


def charlie_dcos_sample(alpha, u1, u2):
    """h ~ D_charlie(h) cos(theta_h) (inverse CDF, see charlie_dcos_cos2), phi = 2 pi u2."""
    c2 = charlie_dcos_cos2(u1, alpha)
    s = np.sqrt(np.maximum(1.0 - c2, 0.0))
    phi = TWO_PI * u2
    return np.stack([s * np.cos(phi), s * np.sin(phi), np.sqrt(c2)], axis=-1)


def charlie_dcos_pdf(h, alpha):
    """Density of `charlie_dcos_sample` w.r.t. solid angle of h: D_charlie(h) cos(theta_h)."""
    return np.where(h[..., 2] > 0.0, charlie_d(h[..., 2], alpha) * h[..., 2], 0.0)


def charlie_dcos_invert(h, alpha):
    """(u1, u2) of `charlie_dcos_sample`: u1 = sin(theta_h)^((2 alpha + 1) / alpha)."""
    s2 = h[..., 0] * h[..., 0] + h[..., 1] * h[..., 1]
    return s2 ** ((2.0 * alpha + 1.0) / (2.0 * alpha)), _azimuth_u(h[..., 0], h[..., 1])
