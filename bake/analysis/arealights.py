"""Area-light approximations of the notes, measured against brute-force ground truth.

Everything is float64 numpy, vectorised over shade points. Local frame: the shading point is the
origin, n = +z, v = (sin theta_v, 0, cos theta_v); every light has uniform radiance L = 1, so the
"shaded value" is

    diffuse   E  = int_light (n.l)+ dl                         (irradiance; Lambert L_o = rho E / pi)
    specular  Ls = int_light f_ggx(v, l) (n.l)+ dl             (GGX, height-correlated Smith, F = 1)

the same BRDF as bake's DFG and LTC tables (bake.products.ltc: "F = 1"). alpha = roughness^2
(bake.brdf.roughness_to_alpha).

Approximations (formulas and sources at each function; docs/arealights.md has the table):

    sphere, diffuse    point light at the centre (exact above the horizon), the notes' wrap forms
    sphere, specular   roughness widening alpha' = saturate(alpha + r / (2 d)); representative point
                       with Karis's normalisation (alpha / alpha')^2
    tube, diffuse      the closed-form line integral (horizon-clipped) + end caps
    tube, specular     representative point (closest point of the segment to the reflection ray)
    polygon, diffuse   vector irradiance n.e (unclipped) and the clipped edge-sum form factor
    polygon, specular  LTC with bake's own fitted table (bake.products.ltc.build)

Ground truth: multiple importance sampling (balance heuristic, one light sample and one BRDF sample
per index) with randomised quasi-Monte Carlo points (a Hammersley set under independent
Cranley-Patterson shifts); the spread over the shifts gives each configuration's own standard error.

    light sampling   sphere: uniform in the subtended cone (pdf 1 / Omega);
                     capsule: uniform over its surface area (pdf |x|^2 / (A cos theta_x), front faces);
                     polygon: spherical triangles (Arvo 1995), pdf 1 / Omega
    BRDF sampling    GGX visible normals (Heitz 2018, pdf G1(v) D(h) / (4 n.v)), or cosine (pdf n.l / pi)

References
  Karis 2013, "Real Shading in Unreal Engine 4" (SIGGRAPH course notes): widening, representative
      point, sphere normalisation (alpha / alpha')^2, tube lights.
  Akenine-Moller et al. 2018, "Real-Time Rendering", 4th ed., section 10.1 (the notes' source):
      c_light = L r^2 / d^2, wrap lighting, the line integral (eq. 10.15), vector irradiance.
  Lambert 1760 / Arvo 1995, "Applications of Irradiance Tensors ..." (polygon edge integral).
  Arvo 1995, "Stratified Sampling of Spherical Triangles" (SIGGRAPH).
  Heitz, Dupuy, Hill, Neubelt 2016, "Real-Time Polygonal-Light Shading with LTC".
  Heitz 2018, "Sampling the GGX Distribution of Visible Normals".
  Snyder 1996, "Area Light Sources for Real-Time Graphics" (sphere under the horizon, closed form).
  Veach 1997, thesis, ch. 9 (balance heuristic).
"""

import time

import numpy as np

from bake.brdf import PI, cosine_sample, ggx_d, ggx_g1, ggx_v, ggx_vndf_sample, hammersley, roughness_to_alpha
from bake.analysis.lut import read_bilinear

# GGX width floor: the roughness axis of the configurations starts at 0.03 (alpha 9e-4), so this only
# guards alpha = 0 passed by a caller (D is a delta there).
ALPHA_MIN = 1e-5
# Relative errors are taken against max(truth, FLOOR * facing), `facing` being the truth for the same
# light turned to face the lobe (normal or mirror direction): a light that has set below the horizon
# but that an approximation still shows counts as error instead of dividing by ~0.
FLOOR = 1e-2
ROUGHNESS_BANDS = ((0.0, 0.1), (0.1, 0.3), (0.3, 0.6), (0.6, 1.0001))
# Configurations per (light, brdf), Hammersley points per shift, shifts (independent randomisations)
SIZES = {
    # small: the CI size; a 16 x 16 LTC table fits in ~0.6 s idle (32: ~2.5 s, 64: ~8 s since the
    # float64 fit), and only the structure of the small result is asserted on
    "small": {"configs": 24, "points": 512, "shifts": 4, "ltc_size": 16, "timing": (4000, 3)},
    "full": {"configs": 160, "points": 4096, "shifts": 8, "ltc_size": 64, "timing": (20000, 5)},
}
CHUNK = 400_000  # (configs x samples) elements per vectorised block (~10 MB per 3-vector)


# ============================================================================ vector helpers


def dot(a, b):
    return np.sum(a * b, axis=-1)


def norm(a):
    return np.sqrt(dot(a, a))


def normalize(a):
    return a / norm(a)[..., None]


def onb(w):
    """Tangents (t1, t2) of unit vectors w (..., 3) (Duff et al. 2017, branchless, no w.z = -1 hole)."""
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    s = np.where(z >= 0.0, 1.0, -1.0)
    a = -1.0 / (s + z)
    b = x * y * a
    t1 = np.stack([1.0 + s * x * x * a, s * b, -s * x], axis=-1)
    t2 = np.stack([b, s + y * y * a, -y], axis=-1)
    return t1, t2


def view_dir(nov):
    nov = np.asarray(nov, np.float64)
    return np.stack([np.sqrt(np.maximum(1.0 - nov * nov, 0.0)), np.zeros_like(nov), nov], axis=-1)


def mirror_dir(nov):
    """Reflection ray r = 2 (n.v) n - v."""
    v = view_dir(nov)
    return np.stack([-v[..., 0], v[..., 1], v[..., 2]], axis=-1)


# ============================================================================ BRDF (GGX, F = 1)
# The terms (D, G1, V) and the samplers are bake.brdf's; these compose them for the study.


def ggx_fcos(v, l, alpha):
    """f(v, l) (n.l)+ for unit v, l (..., 3), alpha broadcastable to (...); 0 below the horizon."""
    nol = l[..., 2]
    nov = v[..., 2]
    h = v + l
    hn = norm(h)
    ok = (nol > 0.0) & (hn > 0.0)
    cos_h = np.where(ok, h[..., 2] / np.where(hn > 0.0, hn, 1.0), 1.0)
    nl = np.where(ok, nol, 1.0)
    return np.where(ok, ggx_d(cos_h, alpha) * ggx_v(nov, nl, alpha) * nl, 0.0)


def ggx_pdf_l(v, l, alpha):
    """Density (per steradian of l) of visible-normal sampling: G1(v) D(h) / (4 n.v) (Heitz 2018)."""
    nov = v[..., 2]
    h = v + l
    hn = norm(h)
    ok = hn > 0.0
    h = h / np.where(ok, hn, 1.0)[..., None]
    voh = dot(v, h)
    ok = ok & (voh > 0.0) & (h[..., 2] > 0.0)
    return np.where(ok, ggx_g1(nov, alpha) * ggx_d(h[..., 2], alpha) / (4.0 * nov), 0.0)


def sample_ggx_vndf(v, alpha, u1, u2):
    """l = reflect(-v, h), h from the visible normals of v (bake.brdf.ggx_vndf_sample, Heitz 2018)."""
    h = ggx_vndf_sample(v, alpha, u1, u2)
    return 2.0 * dot(v, h)[..., None] * h - v


# ============================================================================ closed forms


def edge_sum(poly, mask=None):
    """(1 / 2 pi) sum_i acos(p_i . p_j) normalize(p_i x p_j) . z over the edges of polygons
    (..., K, 3) (Lambert 1760; Arvo 1995), vertices ordered so that a polygon above the horizon
    gives a positive sum ((p1 - p0) x (p2 - p0) pointing away from the origin, i.e. counter-clockwise
    seen from the light's far side).
    `mask` (..., K) marks valid vertices, which must come first (a compacted, clipped polygon)."""
    p = normalize(poly)
    k = p.shape[-2]
    if mask is None:
        q = np.roll(p, -1, axis=-2)
        valid = np.ones(p.shape[:-1], bool)
    else:
        count = mask.sum(axis=-1)
        j = np.arange(k)
        nxt = np.where(j + 1 < count[..., None], j + 1, 0)  # the next valid vertex, cyclically
        q = np.take_along_axis(p, nxt[..., None].repeat(3, axis=-1), axis=-2)
        valid = mask & (count[..., None] >= 3)
    c = np.cross(p, q)
    s = norm(c)
    ang = np.arctan2(s, dot(p, q))
    ok = valid & (s > 0.0)
    return np.sum(np.where(ok, ang * c[..., 2] / np.where(ok, s, 1.0), 0.0), axis=-1) / (2.0 * PI)


def clip_horizon(poly):
    """Sutherland-Hodgman clip of polygons (C, K, 3) to z >= 0: (C, 2K, 3) vertices, valid first, and
    the mask. Slot 2i holds vertex i (if above), slot 2i + 1 the crossing of edge i (if any)."""
    a = poly
    b = np.roll(poly, -1, axis=-2)
    za, zb = a[..., 2], b[..., 2]
    keep_a = za >= 0.0
    cross = (za >= 0.0) != (zb >= 0.0)
    t = np.where(cross, za / np.where(cross, za - zb, 1.0), 0.0)
    x = a + t[..., None] * (b - a)
    x[..., 2] = 0.0
    slots = np.stack([a, x], axis=-2).reshape(poly.shape[0], -1, 3)
    mask = np.stack([keep_a, cross], axis=-1).reshape(poly.shape[0], -1)
    order = np.argsort(~mask, axis=-1, kind="stable")
    slots = np.take_along_axis(slots, order[..., None].repeat(3, axis=-1), axis=-2)
    mask = np.take_along_axis(mask, order, axis=-1)
    return slots, mask


def polygon_form_factor(poly):
    """Exact Lambert form factor (1/pi) int_P (n.l)+ dl of planar convex polygons (C, K, 3):
    horizon clip, then the edge sum. Irradiance E = pi L * this."""
    slots, mask = clip_horizon(np.asarray(poly, np.float64))
    return edge_sum(slots, mask)


def sphere_irradiance_exact(cos_theta, sin_sigma):
    """E / L of a sphere whose centre is at cos(theta) from n and subtends sin(sigma):
    bake.products.ltc.cap_irradiance (pi sin^2 sigma cos theta when fully above the horizon, else
    Snyder's horizon-clipped form)."""
    from bake.products.ltc import cap_irradiance

    s = np.asarray(sin_sigma, np.float64)
    return cap_irradiance(cos_theta, s * s)


def line_integral(p0, p1, n=np.array([0.0, 0.0, 1.0])):
    """int_{p0}^{p1} (n . x/|x|) / |x|^2 dx (arc length) = |p1 - p0| (n.p0/|p0| + n.p1/|p1|) /
    (|p0||p1| + p0.p1), for a segment wholly above the horizon.

    Real-Time Rendering 4th ed. eq. 10.15 prints this without the |p1 - p0| factor (it holds for the
    parameter t in [0, 1] of x = p0 + t (p1 - p0)); the notes print |p_i|^2 under n.p_i, a slip (the
    integrand n.x / |x|^3 has dimension 1/length, their form 1/length^3). Derivation: the field of a
    uniform segment, int x / |x|^3 dx = (p0^ + p1^) |p1 - p0| / (|p0||p1| + p0.p1)."""
    l0, l1 = norm(p0), norm(p1)
    return norm(p1 - p0) * (dot(n, p0) / l0 + dot(n, p1) / l1) / (l0 * l1 + dot(p0, p1))


def clip_segment(p0, p1):
    """The part of segments (C, 3) with z >= 0 (endpoints moved to the crossing); `empty` if none."""
    z0, z1 = p0[..., 2], p1[..., 2]
    empty = (z0 < 0.0) & (z1 < 0.0)
    t = np.where((z0 >= 0.0) != (z1 >= 0.0), z0 / np.where(z0 != z1, z0 - z1, 1.0), 0.0)
    x = p0 + t[..., None] * (p1 - p0)
    x[..., 2] = 0.0
    q0 = np.where((z0 < 0.0)[..., None], x, p0)
    q1 = np.where((z1 < 0.0)[..., None], x, p1)
    return q0, q1, empty


# ============================================================================ lights

# A light is a dict of arrays over C configurations:
#   sphere:  centre (C, 3), radius (C,)
#   tube:    p0, p1 (C, 3) segment ends, radius (C,): a capsule (cylinder + two hemispherical caps)
#   polygon: verts (C, 4, 3) planar convex quads, ordered for a positive edge sum (see edge_sum)


def solid_angle_triangle(a, b, c):
    """Van Oosterom & Strackee 1983: tan(Omega / 2) = |a.(b x c)| / (1 + a.b + b.c + c.a), unit a, b, c."""
    num = np.abs(dot(a, np.cross(b, c)))
    den = 1.0 + dot(a, b) + dot(b, c) + dot(c, a)
    return 2.0 * np.arctan2(num, den)


def sample_spherical_triangle(A, B, C, u1, u2):
    """Arvo 1995, "Stratified Sampling of Spherical Triangles", fig. 2: area-uniform point of the
    spherical triangle ABC (unit vertices) from (u1, u2) in [0, 1)^2."""
    def angle_at(p, q, r):  # interior angle at p between arcs pq and pr
        tq = normalize(q - dot(p, q)[..., None] * p)
        tr = normalize(r - dot(p, r)[..., None] * p)
        return np.arccos(np.clip(dot(tq, tr), -1.0, 1.0))

    alpha = angle_at(A, B, C)
    area = solid_angle_triangle(A, B, C)
    area_hat = u1 * area
    s = np.sin(area_hat - alpha)
    t = np.cos(area_hat - alpha)
    cos_c = dot(A, B)
    u = t - np.cos(alpha)
    v = s + np.sin(alpha) * cos_c
    den = (v * s + u * t) * np.sin(alpha)
    q = np.where(den != 0.0, ((v * t - u * s) * np.cos(alpha) - v) / np.where(den != 0.0, den, 1.0), 1.0)
    q = np.clip(q, -1.0, 1.0)
    Cp = q[..., None] * A + np.sqrt(np.maximum(1.0 - q * q, 0.0))[..., None] * normalize(C - dot(C, A)[..., None] * A)
    z = 1.0 - u2 * (1.0 - dot(Cp, B))
    w = Cp - dot(Cp, B)[..., None] * B
    wn = norm(w)
    w = w / np.where(wn > 0.0, wn, 1.0)[..., None]
    return z[..., None] * B + np.sqrt(np.maximum(1.0 - z * z, 0.0))[..., None] * w


def _capsule_frame(light):
    p0, p1, r = light["p0"], light["p1"], light["radius"]
    axis = p1 - p0
    length = norm(axis)
    a = axis / length[..., None]
    b1, b2 = onb(a)
    area_cyl = 2.0 * PI * r * length
    area = area_cyl + 4.0 * PI * r * r
    return p0, p1, r, a, b1, b2, length, area_cyl / area, area


def light_sample(kind, light, u0, u1):
    """Directions (C, N, 3) sampled on the light and their density per steradian (0: no contribution)."""
    if kind == "sphere":
        c, r = light["centre"], light["radius"]
        d = norm(c)
        w = c / d[..., None]
        s2 = (r / d) ** 2
        omc = s2 / (1.0 + np.sqrt(1.0 - s2))  # 1 - cos(sigma) without cancellation
        omega = 2.0 * PI * omc
        t1, t2 = onb(w)
        om = u0 * omc[:, None]  # 1 - cos(theta), uniform in solid angle
        st = np.sqrt(np.maximum(om * (2.0 - om), 0.0))
        ct = 1.0 - om
        phi = 2.0 * PI * u1
        l = (st * np.cos(phi))[..., None] * t1[:, None] + (st * np.sin(phi))[..., None] * t2[:, None] \
            + ct[..., None] * w[:, None]
        return l, np.broadcast_to((1.0 / omega)[:, None], u0.shape)
    if kind == "tube":
        p0, p1, r, a, b1, b2, length, f_cyl, area = _capsule_frame(light)
        cyl = u0 < f_cyl[:, None]
        ua = np.where(cyl, u0 / f_cyl[:, None], (u0 - f_cyl[:, None]) / (1.0 - f_cyl[:, None]))
        phi = 2.0 * PI * u1
        # cylinder: along the axis by ua; caps: a uniform sphere direction, z = 1 - 2 ua about the axis
        zc = 1.0 - 2.0 * ua
        sc = np.sqrt(np.maximum(1.0 - zc * zc, 0.0))
        radial = np.cos(phi)[..., None] * b1[:, None] + np.sin(phi)[..., None] * b2[:, None]
        n_cap = sc[..., None] * radial + zc[..., None] * a[:, None]
        nrm = np.where(cyl[..., None], radial, n_cap)
        base = np.where(cyl[..., None], p0[:, None] + (ua * length[:, None])[..., None] * a[:, None],
                        np.where((zc >= 0.0)[..., None], p1[:, None], p0[:, None]))
        x = base + r[:, None, None] * nrm
        dist = norm(x)
        l = x / dist[..., None]
        cos_x = -dot(nrm, l)
        ok = cos_x > 0.0  # front faces of a convex emitter: exactly the visible ones
        pdf = np.where(ok, dist * dist / (area[:, None] * np.where(ok, cos_x, 1.0)), 0.0)
        return l, pdf
    if kind == "polygon":
        p = normalize(light["verts"])
        A, B, C, D = p[:, 0], p[:, 1], p[:, 2], p[:, 3]
        o1 = solid_angle_triangle(A, B, C)
        o2 = solid_angle_triangle(A, C, D)
        f1 = (o1 / (o1 + o2))[:, None]
        first = u0 < f1
        uu = np.where(first, u0 / f1, (u0 - f1) / (1.0 - f1))
        uu = np.clip(uu, 0.0, 1.0)
        T2 = np.where(first[..., None], B[:, None], C[:, None])
        T3 = np.where(first[..., None], C[:, None], D[:, None])
        l = sample_spherical_triangle(np.broadcast_to(A[:, None], T2.shape), T2, T3, uu, u1)
        return l, np.broadcast_to((1.0 / (o1 + o2))[:, None], u0.shape)
    raise ValueError(kind)


def light_pdf(kind, light, l):
    """Density per steradian of light_sample at directions l (C, N, 3), 0 where l misses the light."""
    if kind == "sphere":
        c, r = light["centre"], light["radius"]
        d = norm(c)
        s2 = (r / d) ** 2
        omega = 2.0 * PI * s2 / (1.0 + np.sqrt(1.0 - s2))
        cos_t = dot(l, (c / d[:, None])[:, None])
        hit = cos_t >= np.sqrt(1.0 - s2)[:, None]
        return np.where(hit, (1.0 / omega)[:, None], 0.0)
    if kind == "tube":
        t, nrm = capsule_hit(light, l)
        p0, p1, r, a, b1, b2, length, f_cyl, area = _capsule_frame(light)
        hit = np.isfinite(t)
        cos_x = np.where(hit, -dot(nrm, l), 1.0)
        ok = hit & (cos_x > 0.0)
        tt = np.where(ok, t, 0.0)
        return np.where(ok, tt * tt / (area[:, None] * np.where(ok, cos_x, 1.0)), 0.0)
    if kind == "polygon":
        p = normalize(light["verts"])
        o = solid_angle_triangle(p[:, 0], p[:, 1], p[:, 2]) + solid_angle_triangle(p[:, 0], p[:, 2], p[:, 3])
        inside = np.ones(l.shape[:-1], bool)
        for i in range(4):
            e = np.cross(p[:, i], p[:, (i + 1) % 4])
            inside &= dot(l, e[:, None]) >= 0.0
        return np.where(inside, (1.0 / o)[:, None], 0.0)
    raise ValueError(kind)


def capsule_hit(light, l):
    """First hit distance t (inf if none) and outward normal of rays from the origin along l (C, N, 3)
    with the capsule (Quilez's capsule intersection, the origin being outside)."""
    p0, p1, r = light["p0"][:, None], light["p1"][:, None], light["radius"][:, None]
    ba = p1 - p0
    oa = -p0
    baba = dot(ba, ba)
    bard = dot(ba, l)
    baoa = dot(ba, oa)
    rdoa = dot(l, oa)
    oaoa = dot(oa, oa)
    a = baba - bard * bard
    b = baba * rdoa - baoa * bard
    c = baba * oaoa - baoa * baoa - r * r * baba
    h = b * b - a * c
    with np.errstate(divide="ignore", invalid="ignore"):
        t_cyl = np.where((h >= 0.0) & (a > 0.0), (-b - np.sqrt(np.maximum(h, 0.0))) / np.where(a > 0.0, a, 1.0), np.inf)
        y = baoa + t_cyl * bard
        on_cyl = np.isfinite(t_cyl) & (y > 0.0) & (y < baba) & (t_cyl > 0.0)
        # caps: the sphere at the end nearer the hit
        best = np.full(l.shape[:-1], np.inf)
        for end in (p0, p1):
            oc = -end
            bb = dot(l, oc)
            cc = dot(oc, oc) - r * r
            hh = bb * bb - cc
            ts = np.where(hh >= 0.0, -bb - np.sqrt(np.maximum(hh, 0.0)), np.inf)
            best = np.where((ts > 0.0) & (ts < best), ts, best)
    t = np.where(on_cyl, t_cyl, best)
    x = t[..., None] * l
    hit = np.isfinite(t)
    xs = np.where(hit[..., None], x, 0.0)
    s = np.clip(dot(xs - p0, ba) / baba, 0.0, 1.0)
    q = p0 + s[..., None] * ba
    nrm = (xs - q) / r[..., None]
    return t, nrm


# ============================================================================ ground truth


def integrand(brdf, v, alpha, l):
    if brdf == "lambert":
        return np.maximum(l[..., 2], 0.0)
    return ggx_fcos(v, l, alpha)


def brdf_sample(brdf, v, alpha, u0, u1):
    if brdf == "lambert":
        l = cosine_sample(u0, u1)
        return l, l[..., 2] / PI
    l = sample_ggx_vndf(v, alpha, u0, u1)
    return l, ggx_pdf_l(v, l, alpha)


def brdf_pdf(brdf, v, alpha, l):
    if brdf == "lambert":
        return np.maximum(l[..., 2], 0.0) / PI
    return ggx_pdf_l(v, l, alpha)


def _subset(light, sel):
    return {k: val[sel] for k, val in light.items()}


def ground_truth(kind, brdf, light, nov, alpha, points=4096, shifts=8, seed=0):
    """MIS estimate (balance heuristic) of the shaded value per configuration: (mean, relative
    standard error over the `shifts` independent Cranley-Patterson shifts of a Hammersley set)."""
    C = len(nov)
    ha, hb = hammersley(points)
    rng = np.random.default_rng(seed)
    shift = rng.random((shifts, 2, 2, C))  # (shift, strategy, dim, config)
    est = np.zeros((shifts, C))
    per = max(1, CHUNK // points)
    v_all = view_dir(nov)
    for s in range(shifts):
        for c0 in range(0, C, per):
            sel = slice(c0, min(C, c0 + per))
            lt = _subset(light, sel)
            v = v_all[sel][:, None]
            a = np.asarray(alpha, np.float64)[sel][:, None]
            u = [(ha[None] + shift[s, k, 0, sel][:, None]) % 1.0 for k in range(2)]
            w = [(hb[None] + shift[s, k, 1, sel][:, None]) % 1.0 for k in range(2)]
            # light strategy
            l, pa = light_sample(kind, lt, u[0], w[0])
            f = integrand(brdf, v, a, l)
            pb = brdf_pdf(brdf, v, a, l)
            e_light = np.where(pa > 0.0, f / np.where(pa > 0.0, pa + pb, 1.0), 0.0)
            # BRDF strategy
            l, pb = brdf_sample(brdf, v, a, u[1], w[1])
            pa = light_pdf(kind, lt, l)
            f = integrand(brdf, v, a, l)
            e_brdf = np.where((pa > 0.0) & (pb > 0.0), f / np.where(pb > 0.0, pa + pb, 1.0), 0.0)
            est[s, sel] = np.mean(e_light + e_brdf, axis=-1)
    mean = est.mean(axis=0)
    se = est.std(axis=0, ddof=1) / np.sqrt(shifts) if shifts > 1 else np.zeros(C)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(mean > 0.0, se / mean, 0.0)
    return mean, rel


# ============================================================================ approximations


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


# ============================================================================ configurations


def _rotate_towards(w, t, angle):
    """Unit vectors w tilted by `angle` towards the unit tangent t (perpendicular to w)."""
    return np.cos(angle)[:, None] * w + np.sin(angle)[:, None] * t


def _random_tangent(w, rng):
    t1, t2 = onb(w)
    psi = rng.uniform(0.0, 2.0 * PI, len(w))
    return np.cos(psi)[:, None] * t1 + np.sin(psi)[:, None] * t2


def _centres(brdf, nov, alpha, size_ang, rng):
    """Light-centre directions: Lambert: elevation cos uniform in [-0.45, 1] (lights straddling or just
    under the horizon included); GGX: around the mirror direction, offset by up to 1.5 x (the light's
    angular size + 3 alpha, the reflected lobe's width ~ 2 alpha), so that lights on, beside and off
    the lobe appear."""
    C = len(nov)
    if brdf == "lambert":
        z = rng.uniform(-0.45, 1.0, C)
        phi = rng.uniform(0.0, 2.0 * PI, C)
        s = np.sqrt(1.0 - z * z)
        return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=-1)
    m = mirror_dir(nov)
    off = rng.uniform(0.0, 1.5, C) * (size_ang + 3.0 * alpha + 0.02)
    return _rotate_towards(m, _random_tangent(m, rng), np.minimum(off, 1.4))


def configurations(kind, brdf, count, seed):
    """A fixed, seeded set of (light, n.v, alpha, roughness) over size, distance, orientation and
    roughness. Distances are 1 to the light's centre (only size / distance matters for a light of
    fixed radiance); perceptual roughness is log-uniform in [0.03, 1]; n.v uniform in [0.05, 1]."""
    rng = np.random.default_rng(seed)
    C = count
    rough = np.exp(rng.uniform(np.log(0.03), 0.0, C))
    alpha = roughness_to_alpha(rough)
    nov = rng.uniform(0.05, 1.0, C)
    if kind == "sphere":
        sin_s = np.exp(rng.uniform(np.log(0.005), np.log(0.9), C))  # tiny to large
        w = _centres(brdf, nov, alpha, np.arcsin(sin_s), rng)
        light = {"centre": w, "radius": sin_s}
    elif kind == "tube":
        half = np.exp(rng.uniform(np.log(0.02), np.log(1.5), C))
        r = np.exp(rng.uniform(np.log(0.005), np.log(0.15), C))
        w = _centres(brdf, nov, alpha, np.arctan(half), rng)
        ax = normalize(rng.normal(size=(C, 3)))
        p0, p1 = w - half[:, None] * ax, w + half[:, None] * ax
        # keep the shading point well outside the capsule: else turn the axis across the view
        dseg = norm(np.cross(ax, w))  # distance from the origin to the infinite line (|w| = 1)
        bad = dseg < 3.0 * r
        if bad.any():
            perp = normalize(np.cross(w[bad], _random_tangent(w[bad], rng)))
            p0[bad] = w[bad] - half[bad, None] * perp
            p1[bad] = w[bad] + half[bad, None] * perp
        light = {"p0": p0, "p1": p1, "radius": r}
    elif kind == "polygon":
        hw = np.exp(rng.uniform(np.log(0.02), np.log(2.5), C))
        hh = hw * np.exp(rng.uniform(np.log(0.3), np.log(3.0), C))
        w = _centres(brdf, nov, alpha, np.arctan(np.maximum(hw, hh)), rng)
        light = {"verts": make_quads(w, hw, hh, rng.uniform(-1.1, 1.1, C), rng.uniform(0.0, PI, C))}
    else:
        raise ValueError(kind)
    return light, nov, alpha, rough


def make_quads(w, hw, hh, tilt, spin):
    """Planar rectangles (C, 4, 3) centred at the unit vectors w, half-sizes (hw, hh), spun about
    their normal and tilted about their own first axis (|tilt| < pi/2 keeps the shading point in
    front); vertices ordered for a positive edge sum (see edge_sum)."""
    nrm = -w
    t1, t2 = onb(nrm)
    e1 = np.cos(spin)[:, None] * t1 + np.sin(spin)[:, None] * t2
    e2 = -np.sin(spin)[:, None] * t1 + np.cos(spin)[:, None] * t2
    e2 = np.cos(tilt)[:, None] * e2 + np.sin(tilt)[:, None] * nrm
    a, b = hw[:, None], hh[:, None]
    q = np.stack([w - a * e1 - b * e2, w + a * e1 - b * e2, w + a * e1 + b * e2, w - a * e1 + b * e2], axis=1)
    # orientation of a positive edge sum: (q1 - q0) x (q2 - q0) points away from the origin
    flip = dot(np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]), q[:, 0]) < 0.0
    q[flip] = q[flip][:, ::-1]
    return q


def face_lobe(kind, light, brdf, nov):
    """The same light rigidly rotated so that its centre lies on n (Lambert) or on the mirror
    direction (GGX): the scale for FLOOR."""
    if kind == "sphere":
        c = light["centre"]
    elif kind == "tube":
        c = 0.5 * (light["p0"] + light["p1"])
    else:
        c = light["verts"].mean(axis=1)
    d = norm(c)
    src = c / d[:, None]
    dst = np.tile([0.0, 0.0, 1.0], (len(d), 1)) if brdf == "lambert" else mirror_dir(nov)
    R = rotation_between(src, dst)
    rot = lambda x: np.einsum("cij,c...j->c...i", R, x)  # noqa: E731
    return {k: (rot(val) if val.ndim >= 2 else val) for k, val in light.items()}


def rotation_between(a, b):
    """Rotation matrices (C, 3, 3) taking unit a to unit b (Rodrigues; a = -b turned about a tangent)."""
    v = np.cross(a, b)
    c = dot(a, b)
    K = np.zeros(a.shape[:-1] + (3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    anti = c < -1.0 + 1e-12
    k = np.where(anti, 0.0, 1.0 / np.where(anti, 1.0, 1.0 + c))
    R = np.eye(3)[None] + K + (K @ K) * k[:, None, None]
    if anti.any():
        t, _ = onb(a[anti])
        R[anti] = 2.0 * t[:, :, None] * t[:, None, :] - np.eye(3)[None]
    return R


# ============================================================================ evaluation


def horizon_class(kind, light):
    """0 where the light is wholly above the surface's plane, 1 where it straddles it, 2 below it."""
    if kind == "sphere":
        z, r = light["centre"][:, 2], light["radius"]
        lo, hi = z - r, z + r
    elif kind == "tube":
        z0, z1, r = light["p0"][:, 2], light["p1"][:, 2], light["radius"]
        lo, hi = np.minimum(z0, z1) - r, np.maximum(z0, z1) + r
    else:
        z = light["verts"][..., 2]
        lo, hi = z.min(axis=-1), z.max(axis=-1)
    return np.where(lo >= 0.0, 0, np.where(hi > 0.0, 1, 2))


def relative_errors(approx, truth, facing):
    return np.abs(approx - truth) / np.maximum(truth, FLOOR * facing)


def _stats(e):
    return {"median": float(np.median(e)), "p90": float(np.percentile(e, 90)), "max": float(np.max(e))}


def seconds_per_shade(fn, light, nov, alpha, target=20000, repeats=5):
    """Best-of-`repeats` wall time of one vectorised call over >= `target` shade points, per point."""
    reps = max(1, target // len(nov))
    big = {k: np.concatenate([val] * reps) for k, val in light.items()}
    nv, al = np.concatenate([nov] * reps), np.concatenate([alpha] * reps)
    fn(big, nv, al)  # warm (the LTC table is cached before timing)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(big, nv, al)
        best = min(best, time.perf_counter() - t0)
    return best / len(nv)


def evaluate(size: str = "small") -> dict:
    """Every approximation's error against the brute-force ground truth, and its time per shade.

    size: "small" (CI, a few seconds) or "full" (docs/arealights.md, about a minute). Returns a
    JSON-able dict (see docs/arealights.md)."""
    if size not in SIZES:
        raise ValueError(f"size {size!r} (expected one of {sorted(SIZES)})")
    cfg = SIZES[size]
    t_start = time.perf_counter()
    ltc_size = cfg["ltc_size"]
    ltc_table(ltc_size)
    cases = {}
    seeds = {"sphere": 11, "tube": 23, "polygon": 37}
    self_err = []
    validation = {}
    for kind in ("sphere", "tube", "polygon"):
        for brdf in ("lambert", "ggx"):
            light, nov, alpha, rough = configurations(kind, brdf, cfg["configs"], seeds[kind] + (brdf == "ggx"))
            truth, rel = ground_truth(kind, brdf, light, nov, alpha, cfg["points"], cfg["shifts"], seed=seeds[kind])
            facing, _ = ground_truth(kind, brdf, face_lobe(kind, light, brdf, nov), nov, alpha,
                                     max(256, cfg["points"] // 4), 2, seed=seeds[kind] + 100)
            lit = truth >= FLOOR * facing
            self_err.append(rel[lit])
            cases[(kind, brdf)] = (light, nov, alpha, rough, truth, facing, rel)
            if kind == "sphere" and brdf == "lambert":
                c = light["centre"]
                exact = sphere_irradiance_exact(c[:, 2], light["radius"])
                validation["sphere_lambert_vs_closed_form"] = _stats(relative_errors(truth, exact, facing))
            if kind == "polygon" and brdf == "lambert":
                exact = polygon_form_factor_lambert(light)
                validation["polygon_lambert_vs_closed_form"] = _stats(relative_errors(truth, exact, facing))
    self_err = np.concatenate(self_err)
    out = []
    for name, kind, brdf, fn, formula in APPROXIMATIONS:
        light, nov, alpha, rough, truth, facing, rel = cases[(kind, brdf)]
        call = (lambda lt, nv, al: polygon_ltc(lt, nv, al, ltc_size)) if fn is polygon_ltc else fn
        approx = call(light, nov, alpha)
        err = relative_errors(approx, truth, facing)
        # the overall figures leave out lights wholly below the horizon (truth 0: any error there is
        # a leak, reported in by_horizon["below"]), so that they do not dilute the medians
        cls = horizon_class(kind, light)
        lit = cls < 2
        measured = lit & (truth >= FLOOR * facing)
        bands = []
        if brdf == "ggx":
            for lo, hi in ROUGHNESS_BANDS:
                sel = lit & (rough >= lo) & (rough < hi)
                if sel.any():
                    bands.append({"roughness": [lo, min(hi, 1.0)], "count": int(sel.sum()), **_stats(err[sel])})
        horizon = {key: {"count": int((cls == i).sum()), **(_stats(err[cls == i]) if (cls == i).any() else {})}
                   for i, key in enumerate(("above", "straddling", "below"))}
        out.append({
            "name": name, "light": kind, "brdf": brdf, "formula": formula,
            "configs": int(len(nov)), "error": _stats(err[lit]), "by_roughness": bands, "by_horizon": horizon,
            # the ground truth's own relative standard error on the same configurations (those above the floor)
            "ground_truth_self_error": _stats(rel[measured] if measured.any() else rel),
            "seconds_per_shade": seconds_per_shade(call, light, nov, alpha, *cfg["timing"]),
        })
    points = cfg["points"] * cfg["shifts"]
    return {
        "size": size,
        "ground_truth": {
            "method": "MIS (balance heuristic) of light sampling (sphere: cone, capsule: surface area, polygon: "
                      "spherical triangles, Arvo 1995) and BRDF sampling (GGX visible normals / cosine), "
                      "randomised QMC: Hammersley points under independent Cranley-Patterson shifts",
            "brdf": "GGX, height-correlated Smith, F = 1 (no Fresnel); Lambert shaded value = irradiance E",
            "samples": {"per_config": 2 * points, "points": cfg["points"], "shifts": cfg["shifts"], "strategies": 2},
            "self_error": {"measure": "standard error over the shifts / mean, configurations above the floor",
                           **_stats(self_err)},
            "validation": validation,
        },
        "error_measure": f"|approx - truth| / max(truth, {FLOOR} x truth of the same light facing the lobe); "
                         "'error' and 'by_roughness' over lights not wholly below the horizon",
        "ltc_size": ltc_size,
        "approximations": out,
        "seconds": round(time.perf_counter() - t_start, 3),
    }
