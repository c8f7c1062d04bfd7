"""Split-sum DFG integrals per (n.v, roughness) texel: GGX scale / bias and the cloth albedo, by
deterministic product Gauss-Legendre quadrature in coordinates where the integrands are smooth.

Derivation (Karis 2013, "Real Shading in Unreal Engine 4", eq. 3-4). With Schlick's Fresnel
F = f0 + (f90 - f0) Fc, Fc = (1 - v.h)^5, the directional albedo of a microfacet BRDF splits into

    int f(v, l) cos(theta_l) dl = f0 * A + f90 * B,
    A = int D V (1 - Fc) n.l dl,      B = int D V Fc n.l dl,        V = G2 / (4 n.v n.l).

Frame: n = +z, v = (sin theta_v, 0, cos theta_v) = (sv, 0, cv); everything is even in the
azimuth, so only phi in [0, pi] is integrated (factor 2).

GGX (height-correlated Smith G2, Heitz 2014 eq. 99), over the visible-normal sample domain of
Dupuy & Benyoub 2023 (listing 3). With the stretched view wi = normalize(a sv, 0, cv) = (wx, 0, wz),
a point (z, phi) of the spherical cap z in [-wz, 1] maps to the visible normal

    o = (rho cos phi + wx, rho sin phi, z + wz),  rho = sqrt(1 - z^2),  h = normalize(a ox, a oy, oz)

and the cap measure is the visible-normal density: dz dphi / (2 pi (1 + wz)) = D_v(h) dh,
D_v = G1(v) (v.h) D / n.v. The weight of l = 2 (v.h) h - v is then f n.l / pdf = G2 / G1(v), so

    +------------------------------------------------------------------------------------+
    |  (A, B) = 1 / (pi (1 + wz)) int_{-wz}^{1} dz int_{Phi(z)} dphi  G2/G1 (1 - Fc, Fc)   |
    +------------------------------------------------------------------------------------+

The horizon n.l > 0 is, for fixed z, *linear in cos(phi)*: 2 (v.hu) hu_z - cv |hu|^2 =
k1(z) cos(phi) + k0(z) with hu = (a ox, a oy, oz), so Phi(z) is one interval [0, phi_c] or
[phi_c, pi], phi_c = acos(-k0 / k1), in closed form. Phi(z) meets phi = 0 or pi (a square-root
kink of the phi-integral in z) where the in-plane half vector h ~ v + (+-1, 0, 0) sends l onto the
horizon; its cap point is the reflection of wi about the stretched h (e, unit): z = 2 (e.wi) e_z - wz.
z is split at those two kinks and each piece is mapped by the smoothstep z = za + (zb - za) s(t),
s = t^2 (3 - 2 t), whose vanishing derivative at both ends turns the square roots into smooth
functions of t; phi runs linearly over Phi(z). Gauss-Legendre in t and in phi. G2/G1 is in [0, 1]
and vanishes linearly at the cut, so the integrand in (t, phi) is smooth: the error falls
geometrically with the node count (measured, 16 x 16 nodes on 3 pieces: 2.4e-5; 20 x 16: 9e-6).

Cloth: C = int D_charlie V_neubelt n.l dl (no Fresnel; Estevez & Kulla 2017, Neubelt & Pettineo
2013), over half vectors h = (sin t cos phi, sin t sin phi, s), s = cos(theta_h): with dl = 4 (v.h)
dh and D dh = (2 + 1/alpha) / (2 pi) (1 - s^2)^k ds dphi, k = 1 / (2 alpha),

    +------------------------------------------------------------------------------------+
    |  C = 2 (2 + 1/alpha) / (2 pi) int ds (1 - s^2)^k int_0^{phi_max(s)} dphi 4 V n.l v.h   |
    +------------------------------------------------------------------------------------+

phi_max(s) (n.l > 0 <=> cos(phi) > cv (1 - 2 s^2) / (2 sv sin(theta_h) s)) is pi above
s1 = cos(pi/4 - theta_v/2) and 0 below s2 = cos(pi/4 + theta_v/2): the pieces [s2, s1] and
[s1, 1], each mapped by the smoothstep (the kinks) composed with a truncated exponential map of
rate lambda = max(2 k sa / (1 - sa^2), sqrt(2 k)) (the log-slope of (1 - s^2)^k at the piece's
start, floored at the width of its Gaussian core), so the nodes follow the sheen lobe whatever its
sharpness (1/alpha up to 1e6). Gauss-Legendre in t and phi.

Independence from the test reference (tests/reference/brdf_ref.py): that one integrates both lobes
over half vectors in (CDF or sin(theta_h), phi) with geometrically graded Gauss-Legendre panels.
Here GGX uses a different domain (the visible-normal cap) and both use different maps (smoothstep /
exponential, plain Gauss-Legendre), so a shared mistake would have to be made twice.

Sums are float64 per texel (the inner phi sums float32: at most a few dozen terms in [0, 1]).

Runtime contract: spec = f0 * A + f90 * B (single scatter); with the multiscatter form
(x, y) = (B, A + B) and f90 = 1: spec = mix(x, y, f0), energy compensation 1 + f0 (1/y - 1)
(Fdez-Aguera 2019; Filament "Energy loss in specular reflectance"); cloth: sheen = f_sheen * C.
"""

import warp as wp

from bake.kernels.brdf import PI, ggx_g2_over_g1

f64 = wp.float64

# alpha = 0 makes the visible-normal map 0/0 at n.v = 0 (the stretched view vector vanishes)
# and the Charlie NDF a delta on the horizon. The integrals are continuous in alpha, so this floor
# changes A + B and C by less than 1e-6 while keeping every node finite.
ALPHA_MIN = wp.constant(1.0e-6)


@wp.func
def cap_kink_z(sv: float, cv: float, a: float, wx: float, wz: float, side: float):
    """Cap height z of the in-plane visible normal whose mirror l = (side, 0, 0) is on the horizon:
    h ~ v + l, stretched e = normalize((sv + side) / a, 0, cv), cap point = reflect(wi about e)."""
    e = wp.normalize(wp.vec3((sv + side) / a, 0.0, cv))
    return 2.0 * (e[0] * wx + e[2] * wz) * e[2] - wz


@wp.func
def dfg_ggx(nov: float, alpha: float, zn: wp.array(dtype=wp.vec2), pn: wp.array(dtype=wp.vec2)):
    """(A, B) of the split sum for GGX with height-correlated Smith visibility.
    zn: (s(t_i), s'(t_i) w_i) smoothstep-mapped Gauss-Legendre nodes on [0, 1]; pn: (t_j, w_j)."""
    a = wp.max(alpha, ALPHA_MIN)
    cv = nov
    sv = wp.sqrt(wp.max(1.0 - nov * nov, 0.0))
    s = wp.sqrt(a * a * sv * sv + cv * cv)
    wx = a * sv / s
    wz = cv / s
    z1 = wp.clamp(cap_kink_z(sv, cv, a, wx, wz, 1.0), -wz, 1.0)
    z2 = wp.clamp(cap_kink_z(sv, cv, a, wx, wz, -1.0), -wz, 1.0)
    zl = wp.min(z1, z2)
    zh = wp.max(z1, z2)
    sum_a = wp.float64(0.0)
    sum_b = wp.float64(0.0)
    for piece in range(3):
        za = -wz
        zb = zl
        if piece == 1:
            za = zl
            zb = zh
        if piece == 2:
            za = zh
            zb = 1.0
        length = zb - za
        if length > 0.0:
            for i in range(zn.shape[0]):
                q = zn[i]
                z = za + length * q[0]
                rho = wp.sqrt(wp.max(1.0 - z * z, 0.0))
                oz = z + wz
                # n.l > 0  <=>  k1 cos(phi) + k0 > 0
                k1 = 2.0 * a * rho * (sv * oz - cv * a * wx)
                k0 = 2.0 * sv * a * wx * oz + cv * oz * oz - cv * a * a * (rho * rho + wx * wx)
                lo = float(0.0)
                hi = float(0.0)
                if k1 > 0.0:
                    hi = wp.acos(wp.clamp(-k0 / k1, -1.0, 1.0))
                elif k1 < 0.0:
                    lo = wp.acos(wp.clamp(-k0 / k1, -1.0, 1.0))
                    hi = PI
                elif k0 > 0.0:
                    hi = PI
                width = hi - lo
                if width > 0.0:
                    ra = float(0.0)
                    rb = float(0.0)
                    for j in range(pn.shape[0]):
                        p = pn[j]
                        phi = lo + width * p[0]
                        h = wp.normalize(wp.vec3(a * (rho * wp.cos(phi) + wx), a * rho * wp.sin(phi), oz))
                        voh = sv * h[0] + cv * h[2]
                        nol = 2.0 * voh * h[2] - cv
                        if nol > 0.0:  # rounding at the cut only
                            g = ggx_g2_over_g1(cv, nol, a) * p[1]
                            t = 1.0 - voh
                            t2 = t * t
                            fc = t2 * t2 * t
                            ra += g * (1.0 - fc)
                            rb += g * fc
                    dz = wp.float64(width * length * q[1])
                    sum_a += wp.float64(ra) * dz
                    sum_b += wp.float64(rb) * dz
    norm = wp.float64(1.0) / (wp.float64(PI) * wp.float64(1.0 + wz))
    return wp.vec2(float(sum_a * norm), float(sum_b * norm))


@wp.func
def dfg_cloth(nov: float, alpha: float, zn: wp.array(dtype=wp.vec2), pn: wp.array(dtype=wp.vec2)):
    """C = int D_charlie V_neubelt n.l dl over half vectors in (s = cos theta_h, phi).

    float64 throughout: at alpha ~ 1e-5 the lobe (1 - s^2)^k has k ~ 3e4, so the float32 rounding
    of s and of k log(1 - s^2) alone moved C by 2e-4 of itself at grazing n.v (measured)."""
    one = f64(1.0)
    two = f64(2.0)
    a = f64(wp.max(alpha, ALPHA_MIN))
    k = f64(0.5) / a
    cv = f64(nov)
    sv = wp.sqrt(wp.max(one - cv * cv, f64(0.0)))
    theta_v = wp.acos(wp.clamp(cv, -one, one))
    quarter = f64(0.25) * f64(PI)
    s1 = wp.cos(quarter - f64(0.5) * theta_v)
    s2 = wp.cos(quarter + f64(0.5) * theta_v)
    total = f64(0.0)
    for piece in range(2):
        sa = s2
        sb = s1
        if piece == 1:
            sa = s1
            sb = one
        length = sb - sa
        if length > f64(0.0):
            lam = wp.max(two * k * sa / wp.max(one - sa * sa, f64(1.0e-300)), wp.sqrt(two * k))
            x = lam * length
            qx = one - wp.exp(-x)
            for i in range(zn.shape[0]):
                node = zn[i]
                t = f64(node[0])
                w = f64(node[1])
                # truncated exponential map tau -> s = sa + length m(tau), m = -log(1 - tau q) / x,
                # ds = length m'(tau) dtau; below x = 1e-6 the lobe is flat over the piece and the
                # identity map is used (log(1 - tau q) would lose the digits of m there)
                s = sa + length * t
                ds = length * w
                if x > f64(1.0e-6):
                    tq = t * qx
                    s = sa + length * (-wp.log(one - tq) / x)
                    ds = length * qx / (x * (one - tq)) * w
                sin2 = wp.max(one - s * s, f64(0.0))
                sin_h = wp.sqrt(sin2)
                num = cv * (one - two * s * s)
                den = two * sv * sin_h * s
                cphi = f64(0.0)
                if den > f64(0.0):
                    cphi = num / den
                elif num < f64(0.0):
                    cphi = -one  # h = n (or v = n): every azimuth reflects above the horizon
                else:
                    cphi = one  # h on the horizon: none does
                phi_max = wp.acos(wp.clamp(cphi, -one, one))
                if phi_max > f64(0.0) and sin2 > f64(0.0):
                    # the azimuth sum needs no float64: only the lobe weight is ill-conditioned
                    inner = float(0.0)
                    pm = float(phi_max)
                    b = float(sv * sin_h)
                    c = float(cv * s)
                    s32 = float(s)
                    for j in range(pn.shape[0]):
                        p = pn[j]
                        voh = b * wp.cos(pm * p[0]) + c
                        nol = wp.max(2.0 * voh * s32 - nov, 0.0)
                        # Neubelt & Pettineo 2013: 4 V = 1 / (n.l + n.v - n.l n.v)
                        inner += nol * voh / (nol + nov - nol * nov) * p[1]
                    # (1 - s^2)^k without overflow: exp(k log(1 - s^2))
                    total += f64(inner) * phi_max * wp.exp(k * wp.log(sin2)) * ds
    return float(total * (two + one / a) / f64(PI))


@wp.kernel
def dfg_table(
    nov: wp.array(dtype=float),
    alpha: wp.array(dtype=float),
    zn: wp.array(dtype=wp.vec2),
    pn: wp.array(dtype=wp.vec2),
    with_ggx: int,
    with_cloth: int,
    out: wp.array2d(dtype=float),
    offset: int,
):
    """out[j * len(nov) + i] = (A, B, C) at (nov[i], alpha[j]); the caller converts roughness with
    bake.brdf.roughness_to_alpha and builds the node tables (bake/products/dfg.py)."""
    tid = wp.tid() + offset
    n_u = nov.shape[0]
    i = tid % n_u
    j = tid // n_u
    if with_ggx != 0:
        ab = dfg_ggx(nov[i], alpha[j], zn, pn)
        out[tid, 0] = ab[0]
        out[tid, 1] = ab[1]
    if with_cloth != 0:
        out[tid, 2] = dfg_cloth(nov[i], alpha[j], zn, pn)
