"""Split-sum DFG integrals per (n.v, roughness) texel: GGX scale / bias and the cloth albedo.

Derivation (Karis 2013, "Real Shading in Unreal Engine 4", eq. 3-4). With Schlick's Fresnel
F = f0 + (f90 - f0) Fc, Fc = (1 - v.h)^5, the directional albedo of a microfacet BRDF splits into

    int f(v, l) cos(theta_l) dl = f0 * A + f90 * B,
    A = int D V (1 - Fc) n.l dl,      B = int D V Fc n.l dl,        V = G2 / (4 n.v n.l).

GGX, height-correlated Smith G2 (Heitz 2014 eq. 99). Sample visible normals
h ~ D_v(h) = G1(v) (v.h) D(h) / n.v (Dupuy & Benyoub 2023), l = 2 (v.h) h - v; the density of l
is D_v / (4 v.h), so each sample weighs

    f n.l / pdf(l) = D V n.l 4 (v.h) n.v / (G1 (v.h) D) = G2 / G1(v)        (in [0, 1], D-free)

    +------------------------------------------------------------------------------+
    |  A ~= 1/S sum_k [n.l_k > 0] G2/G1 (1 - Fc_k),   B ~= 1/S sum_k [n.l_k > 0] G2/G1 Fc_k  |
    +------------------------------------------------------------------------------+

Cloth: C = int D_charlie V_neubelt n.l dl (no Fresnel; Estevez & Kulla 2017, Neubelt & Pettineo
2013). D cos sampling would weigh samples by 1 / cos(theta_h), unbounded where the sheen lobe lies,
on the horizon. So h is drawn with density D(h) / Z (Z = int D dh): cos^2(theta_h) is an inverse
regularised incomplete beta function of u0, tabulated per roughness before the texel loop. Only the
azimuths whose mirror l is above the horizon are drawn: n.l > 0 <=> cos(phi) > n.v (1 - 2 cos^2
theta_h) / (2 sin(theta_v) sin(theta_h) cos(theta_h)), an interval |phi| < phi_max(theta_h). phi
uniform in it (density 1 / (2 phi_max) instead of 1 / (2 pi)) removes the horizon discontinuity,
so the Hammersley points converge at their smooth-integrand rate:

    +------------------------------------------------------------------------------+
    |  C ~= 1/S sum_k 4 Z V n.l (v.h) phi_max / pi          (bounded: V n.l <= 1/4)  |
    +------------------------------------------------------------------------------+

Sums are accumulated in float64: a float32 running sum of S ~ 1 terms loses ~S * 6e-8, i.e. 2.5e-4
at S = 4096, more than the error budget of the table.

Runtime contract: spec = f0 * A + f90 * B (single scatter); with the multiscatter form
(x, y) = (B, A + B) and f90 = 1: spec = mix(x, y, f0), energy compensation 1 + f0 (1/y - 1)
(Fdez-Aguera 2019; Filament "Energy loss in specular reflectance"); cloth: sheen = f_sheen * C.
"""

import warp as wp

from bake.kernels.microfacet import (
    PI,
    TWO_PI,
    ggx_g2_over_g1,
    ggx_stretch_view,
    hammersley,
    neubelt_vis,
    sample_ggx_vndf_stretched,
)

# alpha = 0 makes the visible-normal warp 0/0 at n.v = 0 (the stretched view vector vanishes)
# and the Charlie NDF a delta on the horizon. The integrals are continuous in alpha, so this floor
# changes A + B and C by less than 1e-6 while keeping every sample finite.
ALPHA_MIN = wp.constant(1.0e-6)


@wp.kernel
def sample_points(n: int, out: wp.array(dtype=wp.vec4), offset: int):
    """out[k] = (u0, u1, cos(2 pi u0), sin(2 pi u0)) of Hammersley point k of n: the work that
    depends only on the sample index, done once before the texel loops."""
    k = wp.tid() + offset
    u = hammersley(k, n)
    phi = TWO_PI * u[0]
    out[k] = wp.vec4(u[0], u[1], wp.cos(phi), wp.sin(phi))


@wp.func
def dfg_ggx(nov: float, alpha: float, points: wp.array(dtype=wp.vec4)):
    """(A, B) of the split sum for GGX with height-correlated Smith visibility."""
    a = wp.max(alpha, ALPHA_MIN)
    v = wp.vec3(wp.sqrt(wp.max(1.0 - nov * nov, 0.0)), 0.0, nov)
    wi = ggx_stretch_view(v, a)
    sum_a = wp.float64(0.0)
    sum_b = wp.float64(0.0)
    n = points.shape[0]
    for k in range(n):
        p = points[k]
        h = sample_ggx_vndf_stretched(wi, a, p[2], p[3], p[1])  # pdf(h) = G1 (v.h) D / n.v
        voh = wp.dot(v, h)
        nol = 2.0 * voh * h[2] - nov
        if nol > 0.0:
            w = ggx_g2_over_g1(nov, nol, a)
            t = 1.0 - voh
            t2 = t * t
            fc = t2 * t2 * t
            sum_a += wp.float64(w * (1.0 - fc))
            sum_b += wp.float64(w * fc)
    inv = wp.float64(1.0) / wp.float64(n)
    return wp.vec2(float(sum_a * inv), float(sum_b * inv))


@wp.func
def dfg_cloth(nov: float, cos2_h: wp.array(dtype=float), z_norm: float, points: wp.array(dtype=wp.vec4)):
    """C = int D_charlie V_neubelt n.l dl with h ~ D / Z restricted to the above-horizon azimuths;
    cos2_h[k] = cos^2(theta_h) of sample k for this roughness."""
    sin_v = wp.sqrt(wp.max(1.0 - nov * nov, 0.0))
    total = wp.float64(0.0)
    n = points.shape[0]
    for k in range(n):
        c2 = cos2_h[k]
        ch = wp.sqrt(c2)
        sh = wp.sqrt(wp.max(1.0 - c2, 0.0))
        num = nov * (1.0 - 2.0 * c2)
        den = 2.0 * sin_v * sh * ch
        cphi = float(0.0)
        if den > 0.0:
            cphi = num / den
        elif num < 0.0:
            cphi = -1.0  # h = n (or v = n): every azimuth reflects above the horizon
        else:
            cphi = 1.0  # h on the horizon: no azimuth does
        phi_max = wp.acos(wp.clamp(cphi, -1.0, 1.0))
        if phi_max > 0.0:
            phi = phi_max * (2.0 * points[k][1] - 1.0)  # uniform in (-phi_max, phi_max)
            voh = sin_v * sh * wp.cos(phi) + nov * ch
            nol = wp.max(2.0 * voh * ch - nov, 0.0)
            total += wp.float64(4.0 * neubelt_vis(nov, nol) * nol * voh * (phi_max / PI))
    return float(total * wp.float64(z_norm) / wp.float64(n))


@wp.kernel
def dfg_table(
    nov: wp.array(dtype=float),
    alpha: wp.array(dtype=float),
    points: wp.array(dtype=wp.vec4),
    cloth_cos2: wp.array2d(dtype=float),
    cloth_z: wp.array(dtype=float),
    with_ggx: int,
    with_cloth: int,
    out: wp.array2d(dtype=float),
    offset: int,
):
    """out[j * len(nov) + i] = (A, B, C) at (nov[i], alpha[j]); the caller converts roughness with
    bake.brdf.roughness_to_alpha and tabulates the cloth half-vector angles per row j."""
    tid = wp.tid() + offset
    n_u = nov.shape[0]
    i = tid % n_u
    j = tid // n_u
    if with_ggx != 0:
        ab = dfg_ggx(nov[i], alpha[j], points)
        out[tid, 0] = ab[0]
        out[tid, 1] = ab[1]
    if with_cloth != 0:
        out[tid, 2] = dfg_cloth(nov[i], cloth_cos2[j], cloth_z[j], points)
