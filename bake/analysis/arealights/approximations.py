"""The approximations measured: point and wrap lighting, roughness widening, representative points,
the tube's line integral, vector irradiance, the clipped form factor and LTC (formulas and sources
at each function; docs/arealights.md has the table)."""

import numpy as np

from bake.analysis.arealights.constants import ALPHA_MIN
from bake.analysis.arealights.geometry import (
    clip_horizon, clip_segment, dot, edge_sum, line_integral, mirror_dir, norm, normalize,
    polygon_form_factor, view_dir)
from bake.analysis.arealights.truth import ggx_fcos
from bake.analysis.lut import read_bilinear
from bake.brdf import PI


def point_light_c(light):
    """The notes' c_light = L r^2 / |p_l - p|^2 (L = 1) and l_c for a sphere light."""
    c = light["centre"]
    d = norm(c)
    return (light["radius"] / d) ** 2, c / d[:, None], d


def sphere_point_lambert(light, nov=None, alpha=None):
    """E = pi c_light (n.l_c)+ (the notes; exact for a sphere wholly above the horizon)."""
    c, lc, _ = point_light_c(light)
    return PI * c * np.maximum(lc[:, 2], 0.0)


def wrap(nol, k):
    """The notes' first wrap form ((n.l + k) / (1 + k))+."""
    return np.maximum((nol + k) / (1.0 + k), 0.0)


def sphere_wrap(light, nov=None, alpha=None):
    """E = pi c_light ((n.l_c + k) / (1 + k))+ with k = sin(sigma) = r / d: the notes' first wrap form
    with the wrap set to the sphere's angular radius, so that it reaches 0 where the sphere has set
    (n.l_c = -sin sigma) and is exact at n.l_c = 1."""
    c, lc, d = point_light_c(light)
    return PI * c * wrap(lc[:, 2], light["radius"] / d)


def sphere_wrap_squared(light, nov=None, alpha=None):
    """E = pi c_light ((n.l_c + 1) / 2)^2: the notes' second form (half-Lambert, Valve 2004), a
    'subsurface-ish' softening with no free width; as a sphere-light approximation only exact at
    n.l_c = 1."""
    c, lc, _ = point_light_c(light)
    return PI * c * ((lc[:, 2] + 1.0) / 2.0) ** 2


def widened_alpha(alpha, r, d):
    """alpha' = saturate(alpha + r / (2 d)) (the notes; Karis 2013)."""
    return np.clip(alpha + r / (2.0 * d), 0.0, 1.0)


def sphere_widening(light, nov, alpha):
    """Roughness widening: pi f_{alpha'}(v, l_c) (n.l_c)+ c_light, the centre as a point light."""
    c, lc, d = point_light_c(light)
    a2 = widened_alpha(alpha, light["radius"], d)
    return PI * c * ggx_fcos(view_dir(nov), lc, np.maximum(a2, ALPHA_MIN))


def closest_on_sphere(centre, radius, r):
    """Karis 2013: the point of the sphere closest to the ray along r (unit)."""
    ctr = dot(centre, r)[..., None] * r - centre
    dl = norm(ctr)
    t = np.clip(radius / np.where(dl > 0.0, dl, 1.0), 0.0, 1.0)
    return centre + ctr * t[..., None]


def sphere_representative_point(light, nov, alpha):
    """Representative point with Karis's normalisation:
    pi f_alpha(v, l_rp) (n.l_rp)+ c_light (alpha / alpha')^2, l_rp towards the sphere point closest to
    the reflection ray, alpha' = saturate(alpha + r / (2 d))."""
    c, _, d = point_light_c(light)
    a = np.maximum(alpha, ALPHA_MIN)
    l = normalize(closest_on_sphere(light["centre"], light["radius"], mirror_dir(nov)))
    a2 = widened_alpha(a, light["radius"], d)
    return PI * c * ggx_fcos(view_dir(nov), l, a) * (a / a2) ** 2


def tube_line_lambert(light, nov=None, alpha=None):
    """Tube (capsule) irradiance: the notes' line integral for the cylinder, as an isotropic line
    emitter of intensity 2 r L per unit length, clipped to the horizon, plus the two hemispherical
    caps as half sphere lights at the ends:
        E = 2 r line_integral(clip(p0, p1)) + (pi r^2 / 2) sum_ends (n.p_i^)+ / |p_i|^2.
    (The cylinder's true projected width is 2 r sin(phi) of the angle phi to the axis; the line form
    drops the sin, so it overestimates where the tube is seen end-on.)"""
    p0, p1, r = light["p0"], light["p1"], light["radius"]
    q0, q1, empty = clip_segment(p0, p1)
    with np.errstate(divide="ignore", invalid="ignore"):
        li = np.where(empty, 0.0, np.nan_to_num(line_integral(q0, q1)))
    caps = 0.0
    for p in (p0, p1):
        dp = norm(p)
        caps = caps + 0.5 * PI * r * r * np.maximum(p[:, 2] / dp, 0.0) / (dp * dp)
    return 2.0 * r * np.maximum(li, 0.0) + caps


def closest_on_segment_to_ray(p0, p1, r):
    """Karis 2013: the point of segment p0 p1 closest to the ray along r (from the origin)."""
    ld = p1 - p0
    rl0, rld, l0ld, ldld = dot(r, p0), dot(r, ld), dot(p0, ld), dot(ld, ld)
    den = ldld - rld * rld
    t = np.where(den > 0.0, (rl0 * rld - l0ld) / np.where(den > 0.0, den, 1.0), 0.5)
    return p0 + np.clip(t, 0.0, 1.0)[..., None] * ld


def tube_representative_point(light, nov, alpha):
    """Karis 2013 tube representative point: the segment point closest to the reflection ray, then
    the closest point of the tube's sphere around it; shaded as pi f_alpha(v, l_rp) (n.l_rp)+ c N with
        c = L (r^2 + 2 r l_perp / pi) / d_c^2   (the capsule's broadside projected area / (pi d_c^2)),
        N = (alpha / alpha_s) (alpha / alpha_l),  alpha_s = saturate(alpha + r / (2 d)),
            alpha_l = saturate(alpha + r / (2 d) + l_perp / (pi d)),  d = |x_rp|
    l_perp = the segment's length across the view of its centre. N is Karis's sphere normalisation
    (alpha / alpha')^2 with one widening taken along the line, its width chosen (our derivation) so
    that both limits are exact: alpha >> size gives a point light of the capsule's power, and
    alpha -> 0 at normal incidence gives L where the mirror ray hits the tube."""
    p0, p1, r = light["p0"], light["p1"], light["radius"]
    a = np.maximum(alpha, ALPHA_MIN)
    m = mirror_dir(nov)
    x = closest_on_segment_to_ray(p0, p1, m)
    x = closest_on_sphere(x, r, m)
    d = norm(x)
    l = x / d[:, None]
    mid = 0.5 * (p0 + p1)
    dc = norm(mid)
    lperp = norm(np.cross(p1 - p0, mid / dc[:, None]))
    c = (r * r + 2.0 * r * lperp / PI) / (dc * dc)
    a_s = np.clip(a + r / (2.0 * d), 0.0, 1.0)
    a_l = np.clip(a + r / (2.0 * d) + lperp / (PI * d), 0.0, 1.0)
    return PI * c * ggx_fcos(view_dir(nov), l, a) * (a / a_s) * (a / a_l)


def polygon_vector_irradiance(light, nov=None, alpha=None):
    """The notes' E(p, n) = n . e(p), e = (L / 2) sum_i theta_i u_i (unclipped, clamped at 0): exact
    while the polygon is wholly above the horizon, the notes' caveat otherwise."""
    return np.maximum(PI * edge_sum(np.asarray(light["verts"], np.float64)), 0.0)


def polygon_form_factor_lambert(light, nov=None, alpha=None):
    """E = pi L F with the horizon-clipped edge sum (exact for Lambert: a check of the ground truth)."""
    return PI * polygon_form_factor(light["verts"])


_LTC_CACHE = {}


def ltc_table(size=64):
    """bake's own fitted LTC tables (bake.products.ltc.build), fitted once per size and kept."""
    if size not in _LTC_CACHE:
        from bake.products import ltc

        ltc1, ltc2, meta, _ = ltc.build(size)
        _LTC_CACHE[size] = (ltc1.astype(np.float64), ltc2.astype(np.float64), meta["seconds"])
    return _LTC_CACHE[size]


def ltc_lookup(ltc1, ltc2, roughness, nov):
    """(Minv, E) read from bake's LTC tables (bake.products.ltc conventions): bilinear, clamp-to-edge,
    at (u, v) = (roughness, sqrt(1 - n.v)) with the texels on the nodes a / (N - 1), t / (N - 1)
    (bake.analysis.lut.read_bilinear, "node_aligned": the texel weights of the shader's
    uv * (N - 1) / N + 0.5 / N). Arrays of any (same) shape S -> normalised Minv S + (3, 3), E S."""
    from bake.products.ltc import unpack_ltc1

    u = np.asarray(roughness, np.float64)
    v = np.sqrt(np.maximum(1.0 - np.asarray(nov, np.float64), 0.0))
    return (unpack_ltc1(read_bilinear(ltc1, u, v, addressing="node_aligned")),
            read_bilinear(ltc2, u, v, addressing="node_aligned")[..., 0])


def ltc_shade(Minv, E, verts):
    """Heitz et al. 2016: E int_P D_LTC = E edge_sum(horizon-clipped Minv P) for polygons (C, K, 3)
    ordered for a positive edge sum (see edge_sum), Minv (C, 3, 3) (det > 0 keeps the order), E (C,)."""
    p = np.einsum("cij,ckj->cki", Minv, np.asarray(verts, np.float64))
    slots, mask = clip_horizon(p)
    return E * edge_sum(slots, mask)


def polygon_ltc(light, nov, alpha, size=64):
    """The polygon lights shaded by LTC with bake's `size` table, looked up at roughness sqrt(alpha)."""
    ltc1, ltc2, _ = ltc_table(size)
    roughness = np.sqrt(np.asarray(alpha, np.float64))
    Minv, E = ltc_lookup(ltc1, ltc2, roughness, nov)
    return ltc_shade(Minv, E, light["verts"])


# name, light, brdf, function, formula (for the report)
APPROXIMATIONS = [
    ("point_light", "sphere", "lambert", sphere_point_lambert,
     "pi c_light (n.l_c)+, c_light = L r^2/d^2"),
    ("wrap_sin_sigma", "sphere", "lambert", sphere_wrap,
     "pi c_light ((n.l_c + k)/(1 + k))+, k = r/d"),
    ("wrap_squared", "sphere", "lambert", sphere_wrap_squared,
     "pi c_light ((n.l_c + 1)/2)^2 (half-Lambert)"),
    ("roughness_widening", "sphere", "ggx", sphere_widening,
     "pi f_alpha'(v, l_c) (n.l_c)+ c_light, alpha' = sat(alpha + r/2d)"),
    ("representative_point", "sphere", "ggx", sphere_representative_point,
     "pi f_alpha(v, l_rp) (n.l_rp)+ c_light (alpha/alpha')^2"),
    ("line_integral", "tube", "lambert", tube_line_lambert,
     "2 r int (n.x^)/|x|^2 dx (horizon-clipped) + end caps"),
    ("representative_point", "tube", "ggx", tube_representative_point,
     "pi f_alpha(v, l_rp) (n.l_rp)+ c N (Karis 2013)"),
    ("vector_irradiance", "polygon", "lambert", polygon_vector_irradiance,
     "max(n.e, 0), e = (L/2) sum theta_i u_i, unclipped"),
    ("form_factor_clipped", "polygon", "lambert", polygon_form_factor_lambert,
     "pi L (1/2pi) sum over the clipped edges"),
    ("ltc", "polygon", "ggx", polygon_ltc,
     "E (1/2pi) sum over the clipped edges of Minv P (bake LTC table)"),
]


__all__ = ['point_light_c', 'sphere_point_lambert', 'wrap', 'sphere_wrap', 'sphere_wrap_squared', 'widened_alpha', 'sphere_widening', 'closest_on_sphere', 'sphere_representative_point', 'tube_line_lambert', 'closest_on_segment_to_ray', 'tube_representative_point', 'polygon_vector_irradiance', 'polygon_form_factor_lambert', 'ltc_table', 'ltc_lookup', 'ltc_shade', 'polygon_ltc', 'APPROXIMATIONS']
