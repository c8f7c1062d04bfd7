"""Microfacet BRDF terms and their samplers as warp functions (local frame: n = +z).

Names follow the papers: D (NDF), V = G2 / (4 |n.v| |n.l|) (visibility), G1, Lambda, alpha.
alpha comes from `bake.brdf.roughness_to_alpha` (alpha = perceptual_roughness^2); nothing here
converts roughness.

Samplers come as pairs, `sample_X(u) -> h` next to `X_pdf(...)`, each pdf a density with respect
to solid angle of the half vector h. For a mirror direction l = reflect(-v, h) the density of l is
pdf(h) / (4 v.h) (Walter et al. 2007, eq. 14).

References
  Walter, Marschner, Li, Torrance 2007, "Microfacet Models for Refraction through Rough Surfaces".
  Heitz 2014, "Understanding the Masking-Shadowing Function in Microfacet-Based BRDFs", eq. 99.
  Heitz 2018, "Sampling the GGX Distribution of Visible Normals" (density D_v = G1 (v.h)+ D / n.v).
  Dupuy & Benyoub 2023, "Sampling Visible GGX Normals with Spherical Caps", listing 3.
  Estevez & Kulla 2017, "Production Friendly Microfacet Sheen BRDF" (Charlie D).
  Neubelt & Pettineo 2013, "Crafting a Next-Gen Material Pipeline for The Order: 1886" (cloth V,
      after Ashikhmin & Premoze 2007).
  Hammersley & Handscomb 1964; radical inverse as in pbrt-v4 `RadicalInverse(0, i)`.
"""

import warp as wp

PI = wp.constant(3.14159265358979323846)
TWO_PI = wp.constant(6.28318530717958647692)
INV_PI = wp.constant(0.31830988618379067154)


# ---------------------------------------------------------------------------- GGX
@wp.func
def ggx_d(cos_h: float, alpha: float):
    """GGX / Trowbridge-Reitz NDF (Walter 2007 eq. 33), per steradian of h: int D cos(h) dh = 1."""
    a2 = alpha * alpha
    t = cos_h * cos_h * (a2 - 1.0) + 1.0
    return a2 / (PI * t * t)


@wp.func
def ggx_smith_g1(nov: float, alpha: float):
    """Smith G1 for GGX: 2 n.v / (n.v + sqrt(a^2 + (1 - a^2) (n.v)^2)) (Heitz 2014 eq. 72)."""
    a2 = alpha * alpha
    return 2.0 * nov / (nov + wp.sqrt(a2 + (1.0 - a2) * nov * nov))


@wp.func
def ggx_vis_correlated(nov: float, nol: float, alpha: float):
    """V = G2 / (4 n.v n.l) with height-correlated Smith G2 = 1 / (1 + Lambda(v) + Lambda(l))
    (Heitz 2014 eq. 99), in the division-free form 0.5 / (n.l sv + n.v sl)."""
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


@wp.func
def ggx_stretch_view(v: wp.vec3, alpha: float):
    """v mapped to the hemisphere configuration of alpha = 1 (the first step of VNDF sampling).
    Needs v.z > 0 or alpha > 0, else the stretched vector vanishes."""
    return wp.normalize(wp.vec3(v[0] * alpha, v[1] * alpha, v[2]))


@wp.func
def sample_ggx_vndf_stretched(wi: wp.vec3, alpha: float, cos_phi: float, sin_phi: float, u1: float):
    """Visible normal from the stretched view `wi` (ggx_stretch_view) and the point
    (phi = 2 pi u0, u1), with cos/sin(phi) given so callers can tabulate them per sample index."""
    z = (1.0 - u1) * (1.0 + wi[2]) - wi[2]
    sin_t = wp.sqrt(wp.clamp(1.0 - z * z, 0.0, 1.0))
    hs = wp.vec3(sin_t * cos_phi + wi[0], sin_t * sin_phi + wi[1], z + wi[2])
    return wp.normalize(wp.vec3(hs[0] * alpha, hs[1] * alpha, hs[2]))


@wp.func
def sample_ggx_vndf(v: wp.vec3, alpha: float, u: wp.vec2):
    """Visible normal h ~ D_v(h) = G1(v) max(v.h, 0) D(h) / n.v (Dupuy & Benyoub 2023, listing 3)."""
    phi = TWO_PI * u[0]
    return sample_ggx_vndf_stretched(ggx_stretch_view(v, alpha), alpha, wp.cos(phi), wp.sin(phi), u[1])


@wp.func
def ggx_vndf_pdf(v: wp.vec3, h: wp.vec3, alpha: float):
    """Density of `sample_ggx_vndf` w.r.t. solid angle of h: G1(v) max(v.h, 0) D(h) / n.v (Heitz 2018 eq. 3)."""
    return ggx_smith_g1(v[2], alpha) * wp.max(wp.dot(v, h), 0.0) * ggx_d(h[2], alpha) / v[2]


@wp.func
def sample_ggx_dcos(alpha: float, u: wp.vec2):
    """h ~ D(h) cos(theta_h): cos^2 = (1 - u) / (1 + (a^2 - 1) u) (Walter 2007 eq. 35-36)."""
    a2 = alpha * alpha
    c2 = (1.0 - u[0]) / (1.0 + (a2 - 1.0) * u[0])
    c = wp.sqrt(c2)
    s = wp.sqrt(wp.max(1.0 - c2, 0.0))
    phi = TWO_PI * u[1]
    return wp.vec3(s * wp.cos(phi), s * wp.sin(phi), c)


@wp.func
def ggx_dcos_pdf(h: wp.vec3, alpha: float):
    """Density of `sample_ggx_dcos` w.r.t. solid angle of h: D(h) cos(theta_h)."""
    return ggx_d(h[2], alpha) * h[2]


# ---------------------------------------------------------------------------- cloth
@wp.func
def charlie_d(cos_h: float, alpha: float):
    """Charlie sheen NDF (Estevez & Kulla 2017 eq. 2): (2 + 1/alpha) sin(theta_h)^(1/alpha) / (2 pi)."""
    sin2 = wp.max(1.0 - cos_h * cos_h, 0.0)
    return (2.0 + 1.0 / alpha) * wp.pow(sin2, 0.5 / alpha) * (0.5 * INV_PI)


@wp.func
def neubelt_vis(nov: float, nol: float):
    """Cloth visibility V = G / (4 n.v n.l) = 1 / (4 (n.l + n.v - n.l n.v)) (Neubelt & Pettineo 2013)."""
    return 1.0 / (4.0 * (nol + nov - nol * nov))


@wp.func
def _expm1(x: float):
    # exp(x) - 1 without cancellation for small |x| (3-term series: relative error < x^3/24)
    if wp.abs(x) < 1.0e-3:
        return x * (1.0 + 0.5 * x * (1.0 + x / 3.0))
    return wp.exp(x) - 1.0


@wp.func
def charlie_dcos_cos2_from_u(alpha: float, u: float):
    """cos^2(theta_h) for h ~ D_charlie(h) cos(theta_h): the density of s = sin(theta_h) is
    (2 + 1/alpha) s^(1 + 1/alpha) ds, so s = u^(alpha / (2 alpha + 1)); returned as
    cos^2 = -expm1(2 ln(s)) so that it keeps its digits when s -> 1 (small alpha)."""
    e = alpha / (2.0 * alpha + 1.0)
    return -_expm1(2.0 * e * wp.log(u))


@wp.func
def sample_charlie_dcos(alpha: float, u: wp.vec2):
    """h ~ D_charlie(h) cos(theta_h) (inverse CDF, see charlie_dcos_cos2_from_u)."""
    c2 = charlie_dcos_cos2_from_u(alpha, u[0])
    s = wp.sqrt(wp.max(1.0 - c2, 0.0))
    phi = TWO_PI * u[1]
    return wp.vec3(s * wp.cos(phi), s * wp.sin(phi), wp.sqrt(c2))


@wp.func
def charlie_dcos_pdf(h: wp.vec3, alpha: float):
    """Density of `sample_charlie_dcos` w.r.t. solid angle of h: D_charlie(h) cos(theta_h)."""
    return charlie_d(h[2], alpha) * h[2]


# ---------------------------------------------------------------------------- points
@wp.func
def radical_inverse2(i: int):
    """Van der Corput radical inverse of i in base 2, in [0, 1) (24 bits, exact in float32)."""
    b = wp.uint32(i)
    # swap halves, then bytes, nibbles, pairs and bits; every mask fits in a positive int32
    b = (b << wp.uint32(16)) | (b >> wp.uint32(16))
    b = ((b & wp.uint32(0x00FF00FF)) << wp.uint32(8)) | ((b >> wp.uint32(8)) & wp.uint32(0x00FF00FF))
    b = ((b & wp.uint32(0x0F0F0F0F)) << wp.uint32(4)) | ((b >> wp.uint32(4)) & wp.uint32(0x0F0F0F0F))
    b = ((b & wp.uint32(0x33333333)) << wp.uint32(2)) | ((b >> wp.uint32(2)) & wp.uint32(0x33333333))
    b = ((b & wp.uint32(0x55555555)) << wp.uint32(1)) | ((b >> wp.uint32(1)) & wp.uint32(0x55555555))
    return float(b >> wp.uint32(8)) * (1.0 / 16777216.0)


@wp.func
def hammersley(i: int, n: int):
    """Point i of the n-point Hammersley set, centred: ((i + 0.5) / n, radical_inverse2(i) + 0.5 / n).
    For n a power of two both coordinates then sit at the midpoints of their n strata; the plain
    radical inverse is a left-endpoint rule with an O(1/n) bias (measured: 3x the error at n = 4096)."""
    return wp.vec2((float(i) + 0.5) / float(n), radical_inverse2(i) + 0.5 / float(n))
