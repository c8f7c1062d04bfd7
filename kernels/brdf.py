"""The BRDF and sampling library as warp functions (float32; local frame: n = +z).

The twin of bake/brdf (numpy, float64; module docstrings there): the same names, the same
formulas in the same float order, the same constants (bake/brdf/constants.py, read here as
`wp.constant`s of the same Python floats). alpha comes from `bake.brdf.roughness_to_alpha`.

    terms     ggx_d, ggx_lambda, ggx_g1, ggx_g2, ggx_v, ggx_g2_over_g1; charlie_d, neubelt_v
    triads    ggx_vndf_{sample,pdf,invert}    h ~ G1(v) max(v.h, 0) D(h) / n.v   (Heitz 2018, listing 1)
              ggx_dcos_{sample,pdf,invert}    h ~ D(h) cos(theta_h)               (Walter 2007, eq. 35-36)
              charlie_dcos_{sample,pdf,invert} h ~ D_charlie(h) cos(theta_h)      (Estevez & Kulla 2017)
              cosine_{sample,pdf,invert}      w ~ max(n.w, 0) / pi                 (Malley's method)
              each pdf a density w.r.t. solid angle of h (or w); for l = reflect(-v, h) the density
              of l is pdf(h) / (4 v.h) (Walter 2007, eq. 14)
    lobes     ggx_lobe_nv, charlie_lobe_nv, lambert_lobe_nv: the prefilter weights W(c), c = n.l, at
              n = v = r, generic over float32 / float64 (kernels/prefilter.py uses both)

References
  Walter, Marschner, Li, Torrance 2007, "Microfacet Models for Refraction through Rough Surfaces".
  Heitz 2014, "Understanding the Masking-Shadowing Function in Microfacet-Based BRDFs", eq. 72, 99.
  Heitz 2018, "Sampling the GGX Distribution of Visible Normals", JCGT 7(4), listing 1 and eq. 3.
  Estevez & Kulla 2017, "Production Friendly Microfacet Sheen BRDF" (Charlie D, eq. 2).
  Neubelt & Pettineo 2013, "Crafting a Next-Gen Material Pipeline for The Order: 1886" (cloth V).
  Karis 2013, "Real Shading in Unreal Engine 4", p. 4 (the N = V = R prefilter lobes).
"""

from typing import Any

import warp as wp

from bake.brdf import constants as _c

PI = wp.constant(_c.PI)
TWO_PI = wp.constant(_c.TWO_PI)
INV_PI = wp.constant(_c.INV_PI)
PI64 = wp.constant(wp.float64(_c.PI))
LAMBDA_COS2_MIN = wp.constant(_c.LAMBDA_COS2_MIN)
EXPM1_SERIES = wp.constant(_c.EXPM1_SERIES)


@wp.func
def _azimuth_u(x: float, y: float):
    # u in [0, 1) of the azimuth phi = 2 pi u (the inverse of every sampler's phi = 2 pi u2)
    u = wp.atan2(y, x) * (1.0 / TWO_PI)
    return wp.where(u < 0.0, u + 1.0, u)


# ---------------------------------------------------------------------------- GGX terms
@wp.func
def ggx_d(cos_h: float, alpha: float):
    """GGX / Trowbridge-Reitz NDF (Walter 2007 eq. 33), per steradian of h: int D cos(h) dh = 1."""
    a2 = alpha * alpha
    t = cos_h * cos_h * (a2 - 1.0) + 1.0
    return a2 / (PI * t * t)


@wp.func
def ggx_lambda(cos_w: float, alpha: float):
    """Smith Lambda for GGX (Heitz 2014, eq. 72). The floor LAMBDA_COS2_MIN keeps n.w = 0 finite;
    callers only use n.w > 0."""
    c2 = wp.max(cos_w * cos_w, LAMBDA_COS2_MIN)
    return 0.5 * (wp.sqrt(1.0 + alpha * alpha * (1.0 - c2) / c2) - 1.0)


@wp.func
def ggx_g1(cos_w: float, alpha: float):
    """Smith G1 = 1 / (1 + Lambda) = 2 n.w / (n.w + sqrt(a^2 + (1 - a^2) (n.w)^2)) (Heitz 2014 eq. 72)."""
    a2 = alpha * alpha
    return 2.0 * cos_w / (cos_w + wp.sqrt(a2 + (1.0 - a2) * cos_w * cos_w))


@wp.func
def ggx_g2(nov: float, nol: float, alpha: float):
    """Height-correlated Smith G2 = 1 / (1 + Lambda(v) + Lambda(l)) (Heitz 2014 eq. 99)."""
    return 1.0 / (1.0 + ggx_lambda(nov, alpha) + ggx_lambda(nol, alpha))


@wp.func
def ggx_v(nov: float, nol: float, alpha: float):
    """V = G2 / (4 n.v n.l), height-correlated G2 (Heitz 2014 eq. 99), division-free form
    0.5 / (n.l sv + n.v sl)."""
    a2 = alpha * alpha
    sv = wp.sqrt(nov * nov * (1.0 - a2) + a2)
    sl = wp.sqrt(nol * nol * (1.0 - a2) + a2)
    return 0.5 / (nol * sv + nov * sl)


@wp.func
def ggx_g2_over_g1(nov: float, nol: float, alpha: float):
    """G2(v, l) / G1(v) = n.l (n.v + sv) / (n.l sv + n.v sl): the weight f cos / pdf of visible-normal
    sampling. Written without 1/n.v so that it stays finite (-> 1) at grazing n.v -> 0."""
    a2 = alpha * alpha
    sv = wp.sqrt(nov * nov * (1.0 - a2) + a2)
    sl = wp.sqrt(nol * nol * (1.0 - a2) + a2)
    return nol * (nov + sv) / (nol * sv + nov * sl)


# ---------------------------------------------------------------------------- GGX samplers
@wp.func
def _vndf_t1(vh: wp.vec3):
    # Heitz 2018 listing 1: T1 = normalize(-vh.y, vh.x, 0), or +x when vh = +z (the normal view)
    lensq = vh[0] * vh[0] + vh[1] * vh[1]
    t1 = wp.vec3(1.0, 0.0, 0.0)
    if lensq > 0.0:
        t1 = wp.vec3(-vh[1], vh[0], 0.0) / wp.sqrt(lensq)
    return t1


@wp.func
def ggx_vndf_sample(v: wp.vec3, alpha: float, u1: float, u2: float):
    """h ~ D_v(h) = G1(v) max(v.h, 0) D(h) / n.v, the visible normals of v (Heitz 2018, listing 1)."""
    vh = wp.normalize(wp.vec3(alpha * v[0], alpha * v[1], v[2]))
    t1 = _vndf_t1(vh)
    t2 = wp.cross(vh, t1)
    r = wp.sqrt(u1)
    phi = TWO_PI * u2
    p1 = r * wp.cos(phi)
    p2 = r * wp.sin(phi)
    s = 0.5 * (1.0 + vh[2])
    p2 = (1.0 - s) * wp.sqrt(wp.max(1.0 - p1 * p1, 0.0)) + s * p2
    nh = p1 * t1 + p2 * t2 + wp.sqrt(wp.max(1.0 - p1 * p1 - p2 * p2, 0.0)) * vh
    return wp.normalize(wp.vec3(alpha * nh[0], alpha * nh[1], wp.max(nh[2], 0.0)))


@wp.func
def ggx_vndf_pdf(v: wp.vec3, h: wp.vec3, alpha: float):
    """Density of `ggx_vndf_sample` w.r.t. solid angle of h: G1(v) max(v.h, 0) D(h) / n.v (Heitz 2018 eq. 3)."""
    pdf = float(0.0)
    if h[2] > 0.0:
        pdf = ggx_g1(v[2], alpha) * wp.max(wp.dot(v, h), 0.0) * ggx_d(h[2], alpha) / v[2]
    return pdf


@wp.func
def ggx_vndf_invert(v: wp.vec3, h: wp.vec3, alpha: float):
    """(u1, u2) with ggx_vndf_sample(v, alpha, u1, u2) = h, for v.h > 0: h stretched back to the
    hemisphere normal, projected onto the disk frame, the warp of p2 undone."""
    vh = wp.normalize(wp.vec3(alpha * v[0], alpha * v[1], v[2]))
    t1 = _vndf_t1(vh)
    t2 = wp.cross(vh, t1)
    nh = wp.normalize(wp.vec3(h[0] / alpha, h[1] / alpha, h[2]))
    p1 = wp.dot(nh, t1)
    p2 = wp.dot(nh, t2)
    s = 0.5 * (1.0 + vh[2])
    p2 = (p2 - (1.0 - s) * wp.sqrt(wp.max(1.0 - p1 * p1, 0.0))) / s
    return wp.vec2(p1 * p1 + p2 * p2, _azimuth_u(p1, p2))


@wp.func
def ggx_dcos_cos2(u1: float, alpha: float):
    """cos^2(theta_h) of h ~ D(h) cos(theta_h): (1 - u) / (1 + (a^2 - 1) u) (Walter 2007 eq. 35)."""
    a2 = alpha * alpha
    return (1.0 - u1) / (1.0 + (a2 - 1.0) * u1)


@wp.func
def ggx_dcos_sample(alpha: float, u1: float, u2: float):
    """h ~ D(h) cos(theta_h) (Walter 2007 eq. 35-36), phi = 2 pi u2. sin^2 = a^2 u / (1 + (a^2 - 1) u)
    directly: 1 - cos^2 loses ~eps / a^2 of it in float32 (1 % at alpha = 0.0025, which the
    chi-square test detects)."""
    a2 = alpha * alpha
    den = 1.0 + (a2 - 1.0) * u1
    c2 = (1.0 - u1) / den
    s = wp.sqrt(a2 * u1 / den)
    phi = TWO_PI * u2
    return wp.vec3(s * wp.cos(phi), s * wp.sin(phi), wp.sqrt(c2))


@wp.func
def ggx_dcos_pdf(h: wp.vec3, alpha: float):
    """Density of `ggx_dcos_sample` w.r.t. solid angle of h: D(h) cos(theta_h) (0 below)."""
    return wp.where(h[2] > 0.0, ggx_d(h[2], alpha) * h[2], 0.0)


@wp.func
def ggx_dcos_invert(h: wp.vec3, alpha: float):
    """(u1, u2) of `ggx_dcos_sample`: u1 = sin^2 / (a^2 cos^2 + sin^2), the CDF of D cos in theta_h."""
    s2 = h[0] * h[0] + h[1] * h[1]
    c2 = h[2] * h[2]
    return wp.vec2(s2 / (alpha * alpha * c2 + s2), _azimuth_u(h[0], h[1]))


# ---------------------------------------------------------------------------- Charlie (cloth)
@wp.func
def charlie_d(cos_h: float, alpha: float):
    """Charlie sheen NDF (Estevez & Kulla 2017 eq. 2): (2 + 1/alpha) sin(theta_h)^(1/alpha) / (2 pi)."""
    sin2 = wp.max(1.0 - cos_h * cos_h, 0.0)
    return (2.0 + 1.0 / alpha) * wp.pow(sin2, 0.5 / alpha) * (0.5 * INV_PI)


@wp.func
def neubelt_v(nov: float, nol: float):
    """Cloth visibility V = G / (4 n.v n.l) = 1 / (4 (n.l + n.v - n.l n.v)) (Neubelt & Pettineo 2013)."""
    return 1.0 / (4.0 * (nol + nov - nol * nov))


@wp.func
def _expm1(x: float):
    # exp(x) - 1 without cancellation for small |x| (3-term series: relative error < x^3/24)
    if wp.abs(x) < EXPM1_SERIES:
        return x * (1.0 + 0.5 * x * (1.0 + x / 3.0))
    return wp.exp(x) - 1.0


@wp.func
def charlie_dcos_cos2(u1: float, alpha: float):
    """cos^2(theta_h) of h ~ D_charlie(h) cos(theta_h): the density of s = sin(theta_h) is
    (2 + 1/alpha) s^(1 + 1/alpha) ds, so s = u^(alpha / (2 alpha + 1)); returned as
    cos^2 = -expm1(2 ln s), which keeps its digits as s -> 1 (small alpha)."""
    e = alpha / (2.0 * alpha + 1.0)
    return -_expm1(2.0 * e * wp.log(u1))


@wp.func
def charlie_dcos_sample(alpha: float, u1: float, u2: float):
    """h ~ D_charlie(h) cos(theta_h) (inverse CDF, see charlie_dcos_cos2), phi = 2 pi u2."""
    c2 = charlie_dcos_cos2(u1, alpha)
    s = wp.sqrt(wp.max(1.0 - c2, 0.0))
    phi = TWO_PI * u2
    return wp.vec3(s * wp.cos(phi), s * wp.sin(phi), wp.sqrt(c2))


@wp.func
def charlie_dcos_pdf(h: wp.vec3, alpha: float):
    """Density of `charlie_dcos_sample` w.r.t. solid angle of h: D_charlie(h) cos(theta_h)."""
    return wp.where(h[2] > 0.0, charlie_d(h[2], alpha) * h[2], 0.0)


@wp.func
def charlie_dcos_invert(h: wp.vec3, alpha: float):
    """(u1, u2) of `charlie_dcos_sample`: u1 = sin(theta_h)^((2 alpha + 1) / alpha)."""
    s2 = h[0] * h[0] + h[1] * h[1]
    return wp.vec2(wp.pow(s2, (2.0 * alpha + 1.0) / (2.0 * alpha)), _azimuth_u(h[0], h[1]))


# ---------------------------------------------------------------------------- cosine lobe
@wp.func
def cosine_sample(u1: float, u2: float):
    """w ~ max(n.w, 0) / pi: the disk point (sqrt(u1), 2 pi u2) lifted to the hemisphere (Malley)."""
    r = wp.sqrt(u1)
    phi = TWO_PI * u2
    return wp.vec3(r * wp.cos(phi), r * wp.sin(phi), wp.sqrt(wp.max(1.0 - u1, 0.0)))


@wp.func
def cosine_pdf(w: wp.vec3):
    """Density of `cosine_sample` w.r.t. solid angle: max(n.w, 0) / pi."""
    return wp.max(w[2], 0.0) / PI


@wp.func
def cosine_invert(w: wp.vec3):
    """(u1, u2) of `cosine_sample`: u1 = r^2 of the disk point, u2 = phi / (2 pi)."""
    return wp.vec2(w[0] * w[0] + w[1] * w[1], _azimuth_u(w[0], w[1]))


# ---------------------------------------------------------------------------- prefilter lobes
# W(c), c = n.l, of the prefilter at n = v = r, generic over float32 / float64. Constant factors
# are dropped (both integrators normalise by the sum of the weights; bake.products.specular's
# lobe_norm integrates these same forms).
@wp.func
def ggx_lobe_nv(c: Any, alpha: Any):
    """D_GGX(h) c up to 1/pi, (n.h)^2 = (1 + c) / 2 (Karis 2013, p. 4)."""
    one = type(c)(1.0)
    a2 = alpha * alpha
    t = type(c)(0.5) * (one + c) * (a2 - one) + one
    return c * a2 / (t * t)


@wp.func
def charlie_lobe_nv(c: Any, alpha: Any):
    """D_Charlie(h) c up to a constant: c ((1 - c))^(1 / (2 alpha)), sin^2(theta_h) = (1 - c) / 2; the
    factor 2^(-1 / (2 alpha)) is dropped (it underflows float64 for alpha < 1e-3, cancels anyway)."""
    return c * wp.pow(wp.max(type(c)(1.0) - c, type(c)(0.0)), type(c)(0.5) / alpha)


@wp.func
def lambert_lobe_nv(c: Any, alpha: Any):
    """The cosine lobe W(c) = c (irradiance / pi)."""
    return c
