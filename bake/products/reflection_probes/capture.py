"""Cube captures of a scene from a point: the radiance every cube texel sees, ray traced.

A texel of face f at (x, y) of an N x N face is the mean over s x s sub-directions (the centres of
an s x s grid inside the texel, u = (x + (i + 1/2) / s) / N, v likewise: deterministic, no random
jitter) of the radiance L(p, d) arriving at the probe p from direction d (the cube table of
bake.kernels.layouts / bake.layouts.cube: `texture(cube, d)` returns the radiance seen along d).

L(p, d). The ray p + t d (embree, bake.scene.rays) either escapes -- L is the environment seen
through the sub-direction's footprint: the environment resampled (bake.resample, filtered over
each destination texel) to a cube of N s texels, the sub-direction being that cube's texel centre
(`background`), so a sun smaller than a texel keeps its energy -- or hits a surface point y
(moved back toward the probe by EDGE_PUSH float32 pushes, so a hit on an edge is off both faces)
with geometric normal n_g. Then L = L_o(y -> p), the outgoing radiance toward the probe, v = -d:

    L_o = L_e [front face, or any face of a double-sided material]
        + (1 - metallic) base / pi  E(y)                                          (Lambert)
        + int f_ggx(l, v) L_i(y, l) (n.l) dl              (GGX: direct; with bounces, diffuse too)

    f_ggx = F(v.h) D(n.h) V(n.v, n.l),   D, V height-correlated: bake.brdf (ggx_d, ggx_v),
    alpha = max(roughness^2, ALPHA_MIN),
    F(c) = (1 - metallic) specular Schlick(0.04, c) + metallic Schlick(base, c),
    Schlick(F0, c) = F0 + (1 - F0) (1 - c)^5   (glTF 2.0 appendix B; KHR_materials_specular's
    specularFactor scales the dielectric Fresnel, so specular = 0 and metallic = 0 is Lambert alone).

The two lobes add (the Lambert term is not weighted by 1 - F: a stated simplification that lets
the diffuse part be the irradiance E of the lightmap integrator). E(y) comes from
bake.scene.lighting.gather (environment importance sampling + MIS, every light with shadows,
emissive triangles, the configured diffuse bounces, Sobol), exactly as a lightmap texel's; a back
face of a single-sided material shows 0 (the ray is inside geometry). The GGX lobe sees direct
light, and with bounces > 0 the diffuse light of the surfaces it reflects: per point and sample,

  brdf     a visible normal h ~ D_v (Heitz 2018; bake.brdf.ggx_vndf_sample), l = reflect(-v, h),
           weight F G2/G1; the ray l escapes -> environment radiance, or hits an emissive face ->
           its L_e, each MIS-weighted (power heuristic, sample counts in the weights) against
  env      a direction from the environment's own distribution (Environment.sample),
  emissive an emissive triangle by area x luminance, a point uniform on it (lighting.Emissive's
           distribution, with the triangle's index for the MIS pdf),
  lights   each area light and sun disk by its own sampler (LightSource.sample), each delta light
           evaluated once (no MIS: they are not in the ray tracer's geometry);
  indirect with bounces > 0: visible normals again (their own stream, brdf / INDIRECT_SHARE of
           them), the diffuse radiance (1 - metallic) base / pi E of the surface each ray meets, E
           from the integrator with bounces - 1 (`ggx_indirect`): the glossy floor mirrors the lit
           walls. Glossy-to-glossy paths (a mirror in a mirror) stay out.

Shadow rays start at the pushed point (bake.scene.shading.scene_offset, the push the
lightmap's gather uses) and stop SHADOW_EPSILON short of a light point. Random numbers: the
integrator's counter-based generator keyed by (probe, texel, sub-direction), streams of their
own (S_SPEC_*), so a texel's value does not depend on the batch or the thread count.

Errors: per texel the standard error of the mean of its sub-directions' estimates, from the
gather's standard error of E and the i.i.d. variance of the GGX samples (quadrature).
"""

import numpy as np

from bake.brdf import INV_PI, ggx_d, ggx_g2_over_g1, ggx_v, ggx_vndf_pdf, ggx_vndf_sample
from bake.brdf.sampling import orthonormal_basis
from bake.scene import lighting as Lt
from bake.scene.rays import offset_margin

ALPHA_MIN = 1.0e-3  # GGX width floor: a mirror (roughness 0) keeps a finite D for light sampling
SAMPLE_BLOCK = 16  # GGX samples per block (bounds the (points, samples, 3) temporaries)
SHADE_BLOCK = 4096  # hit points per block of the shading (a fixed size: the unit of work of the threads)
# stream kinds of the GGX estimator: above the integrator's (lighting.S_ENV .. S_BOUNCE = 1 .. 6)
S_SPEC_BRDF, S_SPEC_ENV, S_SPEC_EMISSIVE, S_SPEC_LIGHT, S_SPEC_INDIRECT = 40, 41, 42, 43, 44
INDIRECT_SAMPLES = 4  # per estimator of the irradiance at a lobe ray's hit (bounces > 0); 2 is the least
# with an error, 4 halves the fireflies next to emitters' edges (tests: the bounce test's worst texel 8.5x -> 4.2x)
INDIRECT_SHARE = 4  # the lobe's indirect rays per point: the brdf count / INDIRECT_SHARE (at least 2)
DIELECTRIC_F0 = 0.04  # glTF 2.0: ior 1.5
EDGE_PUSH = 2.0  # x bake.scene.rays.offset_margin: how far a hit point moves back toward the probe


# --------------------------------------------------------------------------- cube directions
def face_direction(face, s, t):
    """Unnormalised direction of cube face `face` at (s, t) in [-1, 1] (s = 2u - 1 along columns,
    t = 2v - 1 along rows): OpenGL 4.6 table 8.19, the table of bake.kernels.layouts."""
    one = np.ones_like(s)
    table = {0: (one, -t, -s), 1: (-one, -t, s), 2: (s, one, t), 3: (s, -one, -t), 4: (s, -t, one), 5: (-s, -t, -one)}
    return np.stack(table[face], axis=-1)


def cube_directions(size, sub=1):
    """(6, size, size, sub * sub, 3) float64 unit directions: the s x s sub-texel centres of every
    texel (face-major, rows, columns, then sub-samples row-major)."""
    k = (np.arange(size)[:, None] + (np.arange(sub)[None, :] + 0.5) / sub).reshape(-1) / size  # (size * sub,)
    c = 2.0 * k - 1.0
    t, s = np.meshgrid(c, c, indexing="ij")  # rows (v), columns (u)
    out = np.empty((6, size, size, sub * sub, 3))
    for f in range(6):
        d = face_direction(f, s, t)
        d /= np.sqrt((d * d).sum(-1))[..., None]
        out[f] = d.reshape(size, sub, size, sub, 3).transpose(0, 2, 1, 3, 4).reshape(size, size, sub * sub, 3)
    return out


def texel_centres(size):
    """(6, size, size, 3) unit texel-centre directions."""
    return cube_directions(size, 1)[:, :, :, 0]


# --------------------------------------------------------------------------- the scene's shading data
class Shading:
    """What the capture needs of a scene, per triangle of the tracer's geometry (scene.triangles()):
    materials, shading normals, emission, and the emissive triangles' distribution."""

    def __init__(self, scene, environment, emissive_luma=None):
        from bake.scene.model import Material

        V, F, owner = scene.triangles()
        self.V, self.F, self.owner = V, F, owner
        mats = list(scene.materials) + [Material("default")]
        mat_of_mesh = np.array([m.material for m in scene.meshes], np.int64)
        mi = np.where(mat_of_mesh[owner] >= 0, mat_of_mesh[owner], len(mats) - 1) if len(owner) else np.zeros(0, np.int64)
        base = np.array([np.clip(np.asarray(m.base_color, np.float64), 0.0, 1.0) for m in mats])
        metal = np.array([float(m.metallic) for m in mats])
        rough = np.array([float(m.roughness) for m in mats])
        spec = np.array([float(m.specular) for m in mats])
        emit = np.array([np.asarray(m.emissive, np.float64) for m in mats])
        two = np.array([bool(m.double_sided) for m in mats])
        self.base, self.metallic, self.roughness = base[mi], metal[mi], rough[mi]
        self.specular, self.emission, self.double_sided = spec[mi], emit[mi], two[mi]
        self.albedo = self.base * (1.0 - self.metallic)[:, None]  # the Lambertian albedo (lightmap's rule)
        normals = [np.asarray(m.normals, np.float64) for i, m in enumerate(scene.meshes)
                   if m.static and m.casts_shadows]
        self.N = np.concatenate(normals) if normals else np.zeros((0, 3))
        self.env = environment
        # emissive triangles of the tracer's geometry, in prim order (the MIS pdf needs the index)
        em = np.flatnonzero((self.emission > 0).any(axis=1))
        self.emissive = None
        self.emissive_of_prim = np.full(len(F), -1, np.int64)
        if len(em):
            self.emissive = Lt.Emissive(V[F[em]], self.emission[em], self.double_sided[em], luma=emissive_luma,
                                        where=f"{scene.path}: emissive meshes")
            if self.emissive.empty:
                self.emissive = None
            else:
                self.emissive_of_prim[em] = np.arange(len(em))
        self.scene_lights = list(scene.lights)
        self.lights = [Lt.light_source(light, i) for i, light in enumerate(scene.lights)]
        M = float(np.abs(V).max()) if len(V) else 1.0
        from bake.scene.shading import scene_offset

        self.offset = scene_offset(M)

    def shading_normal(self, prim, u, v, ng):
        """Interpolated vertex normal at the barycentrics, on n_g's side; n_g where it is degenerate."""
        tri = self.F[prim]
        n = ((1.0 - u - v)[:, None] * self.N[tri[:, 0]] + u[:, None] * self.N[tri[:, 1]] + v[:, None] * self.N[tri[:, 2]])
        length = np.sqrt(Lt._dot(n, n))
        n = np.where((length > 1e-12)[:, None], n / np.where(length > 1e-12, length, 1.0)[:, None], ng)
        return np.where((Lt._dot(n, ng) > 0)[:, None], n, ng)

    def albedo_of(self, prim):
        return self.albedo[np.asarray(prim, np.int64)]


def schlick(f0, c):
    m = np.clip(1.0 - c, 0.0, 1.0)
    m2 = m * m
    return f0 + (1.0 - f0) * (m2 * m2 * m)[..., None]


def fresnel(base, metallic, specular, voh):
    """F(v.h) (..., 3) of the module docstring's metallic-roughness mix."""
    d = (1.0 - metallic)[..., None] * specular[..., None] * schlick(np.full(base.shape, DIELECTRIC_F0), voh)
    return d + metallic[..., None] * schlick(base, voh)


def _power(a, b):
    return a * a / np.where(a * a + b * b > 0, a * a + b * b, 1.0)


class _Visibility:
    def __init__(self, tracer):
        self.tracer = tracer
        self.rays = 0

    def __call__(self, o, w, dist, mask, casts=True):
        """1.0 where mask and o + s w, s in [0, dist (1 - eps)], is clear (dist inf: the whole ray)."""
        V = np.where(mask, 1.0, 0.0)
        if not casts:
            return V
        idx = np.flatnonzero(mask)
        if len(idx):
            d = dist.reshape(-1)[idx]
            tmax = np.where(np.isfinite(d), d * (1.0 - Lt.SHADOW_EPSILON), np.inf)
            occ = np.asarray(self.tracer.occluded(o.reshape(-1, 3)[idx], w.reshape(-1, 3)[idx], np.zeros(len(idx)), tmax), bool)
            self.rays += len(idx)
            V.reshape(-1)[idx] = np.where(occ, 0.0, 1.0)
        return V


def _emissive_sample(em, p, u0, u1):
    """lighting.Emissive.sample's distribution, also returning the triangle index and the pdf
    (solid angle) for the MIS weights."""
    i = np.minimum(np.searchsorted(em.cdf, u0, side="right"), em.last)
    prev = np.where(i > 0, em.cdf[np.maximum(i - 1, 0)], 0.0)
    Pi = em.pmf[i]
    r = np.clip((u0 - prev) / np.where(Pi > 0, Pi, 1.0), 0.0, 1.0 - 2.0**-53)
    b0, b1 = Lt.sample_uniform_triangle(r, u1)
    T = em.V[i]
    x = b0[..., None] * T[..., 0, :] + b1[..., None] * T[..., 1, :] + (1.0 - b0 - b1)[..., None] * T[..., 2, :]
    d = x - p
    dist = np.sqrt(Lt._dot(d, d))
    w = d / np.where(dist > 0, dist, 1.0)[..., None]
    cos_l = -Lt._dot(w, em.n[i])
    cos_l = np.where(em.two_sided[i], np.abs(cos_l), cos_l)
    ok = (cos_l > 0) & (dist > 0)
    pdf = np.where(ok, Pi * dist * dist / np.where(ok, em.area[i] * cos_l, 1.0), 0.0)
    return w, dist, em.Le[i], pdf


def emissive_pdf(em, i, dist, cos_l):
    """Solid-angle density of _emissive_sample for a direction that reaches triangle i at dist."""
    ok = (i >= 0) & (cos_l > 0)
    j = np.maximum(i, 0)
    return np.where(ok, em.pmf[j] * dist * dist / np.where(ok, em.area[j] * np.abs(cos_l), 1.0), 0.0)


def vndf_reflect(vl, alpha, u0, u1, t, b, n, v, ng, nov, base, metal, spec):
    """GGX visible-normal samples (Heitz 2018) at points (k,) for sample pairs u0, u1 (k, m): the
    local half vectors hl, the reflected directions w (k, m, 3), v.h, which directions are valid
    (above the shading and the geometric surface), and the estimator weight F G2 / G1 of each
    (the VNDF pdf cancels D G1 cos / 4 v.h). `vl`: the view in each point's (t, b, n) frame."""
    hl = ggx_vndf_sample(np.broadcast_to(vl[:, None], u0.shape + (3,)), alpha[:, None], u0, u1)
    h = Lt.local_to_world(hl, t[:, None], b[:, None], n[:, None])
    voh = Lt._dot(v[:, None], h)
    w = Lt._normalize(2.0 * voh[..., None] * h - v[:, None])
    nol = Lt._dot(w, n[:, None])
    ok = (nol > 0) & (Lt._dot(w, ng[:, None]) > 0) & (voh > 0)
    F = fresnel(base[:, None], metal[:, None], spec[:, None], np.maximum(voh, 0.0))
    wt = F * ggx_g2_over_g1(nov[:, None], np.maximum(nol, 1e-8), alpha[:, None])[..., None]
    return hl, w, voh, ok, wt


def ggx_direct(sh, tracer, y, n, ng, v, prim, keys, counts, rng):
    """The GGX term of the module docstring at points y (k, 3) seen from v (k, 3): (mean (k, 3),
    variance of the mean (k, 3), rays traced). counts: {"brdf", "env", "emissive", "area", "sun"}."""
    k = len(y)
    base, metal, spec = sh.base[prim], sh.metallic[prim], sh.specular[prim]
    alpha = np.maximum(sh.roughness[prim] ** 2, ALPHA_MIN)
    t, b = orthonormal_basis(n)
    o = sh.offset(y, ng)
    nov = np.maximum(Lt._dot(n, v), 1e-8)
    vis = _Visibility(tracer)
    env = sh.env
    em = sh.emissive
    n_b = counts["brdf"]
    n_e = counts["env"] if env is not None else 0
    n_m = counts["emissive"] if em is not None else 0
    mean = np.zeros((k, 3))
    var = np.zeros((k, 3))

    def f_cos(w):
        """F D V (n.l) for directions w (k, C, 3); 0 below either horizon."""
        nol = Lt._dot(w, n[:, None])
        h = Lt._normalize(w + v[:, None])
        noh = Lt._dot(h, n[:, None])
        voh = np.maximum(Lt._dot(v[:, None], h), 0.0)
        ok = (nol > 0) & (Lt._dot(w, ng[:, None]) > 0)
        a = alpha[:, None]
        val = ggx_d(noh, a) * ggx_v(nov[:, None], np.maximum(nol, 1e-8), a) * nol
        F = fresnel(base[:, None], metal[:, None], spec[:, None], voh)
        return np.where(ok[..., None], F * val[..., None], 0.0), ok

    def brdf_pdf(w):
        h = Lt._normalize(w + v[:, None])
        vl = np.stack([Lt._dot(v, t), Lt._dot(v, b), nov], axis=-1)[:, None]
        hl = np.stack([Lt._dot(h, t[:, None]), Lt._dot(h, b[:, None]), Lt._dot(h, n[:, None])], axis=-1)
        voh = Lt._dot(v[:, None], h)
        return np.where(voh > 0, ggx_vndf_pdf(vl, hl, alpha[:, None]) / (4.0 * np.where(voh > 0, voh, 1.0)), 0.0)

    def accumulate(est, S):
        """Per-point sums of the block's estimates and their squares, in sample order."""
        S[0] += Lt._scan_sum(est, 1)
        S[1] += Lt._scan_sum(est * est, 1)

    def finish(S, count):
        nonlocal mean, var
        mean += S[0] / count
        var += np.maximum(S[1] - S[0] * S[0] / count, 0.0) / (count * max(count - 1, 1))

    def blocks(count):
        return [(a, min(a + SAMPLE_BLOCK, count)) for a in range(0, count, SAMPLE_BLOCK)]

    # brdf sampling (MIS partner of env and emissive)
    if n_b and (env is not None or em is not None):
        S = [np.zeros((k, 3)), np.zeros((k, 3))]
        vl = np.stack([Lt._dot(v, t), Lt._dot(v, b), nov], axis=-1)
        for lo, hi in blocks(n_b):
            ids = np.arange(lo, hi, dtype=np.uint64)
            u0, u1 = rng(keys[:, None], ids[None, :], Lt.stream(S_SPEC_BRDF))
            hl, w, voh, ok, wt = vndf_reflect(vl, alpha, u0, u1, t, b, n, v, ng, nov, base, metal, spec)
            pb = np.where(ok, ggx_vndf_pdf(np.broadcast_to(vl[:, None], hl.shape), hl, alpha[:, None])
                          / (4.0 * np.where(voh > 0, voh, 1.0)), 0.0)
            est = np.zeros(w.shape)
            idx = np.flatnonzero(ok)
            if len(idx):
                ob = np.broadcast_to(o[:, None], w.shape).reshape(-1, 3)[idx]
                wb = w.reshape(-1, 3)[idx]
                hits = tracer.intersect(ob, wb)
                vis.rays += len(idx)
                prim_h = np.asarray(hits.prim)
                L = np.zeros((len(idx), 3))
                miss = prim_h < 0
                if env is not None and miss.any():
                    pe = env.pdf(wb[miss])
                    L[miss] = env.radiance(wb[miss]) * _power(n_b * pb.reshape(-1)[idx[miss]], n_e * pe)[:, None]
                if em is not None:
                    hit = ~miss
                    j = np.where(hit, sh.emissive_of_prim[np.maximum(prim_h, 0)], -1)
                    front = np.asarray(hits.front, bool)
                    lit = (j >= 0) & (front | em.two_sided[np.maximum(j, 0)])
                    if lit.any():
                        cos_l = -Lt._dot(wb[lit], em.n[j[lit]])
                        tt = np.asarray(hits.t, np.float64)[lit]
                        pm = emissive_pdf(em, j[lit], tt, np.abs(cos_l))
                        L[lit] = em.Le[j[lit]] * _power(n_b * pb.reshape(-1)[idx[lit]], n_m * pm)[:, None]
                est.reshape(-1, 3)[idx] = wt.reshape(-1, 3)[idx] * L
            accumulate(est, S)
        finish(S, n_b)
    # environment sampling
    if n_e:
        S = [np.zeros((k, 3)), np.zeros((k, 3))]
        for lo, hi in blocks(n_e):
            ids = np.arange(lo, hi, dtype=np.uint64)
            u0, u1 = rng(keys[:, None], ids[None, :], Lt.stream(S_SPEC_ENV))
            w, pe, L = env.sample(u0, u1)
            fc, ok = f_cos(w)
            ok &= pe > 0
            wgt = _power(n_e * pe, n_b * brdf_pdf(w)) if n_b else np.ones(pe.shape)
            est = np.where(ok[..., None], fc * L * (wgt / np.where(ok, pe, 1.0))[..., None], 0.0)
            mask = ok & (est > 0).any(-1)
            est = est * vis(np.broadcast_to(o[:, None], w.shape), w, np.full(pe.shape, np.inf), mask)[..., None]
            accumulate(est, S)
        finish(S, n_e)
    # emissive triangles
    if n_m:
        S = [np.zeros((k, 3)), np.zeros((k, 3))]
        for lo, hi in blocks(n_m):
            ids = np.arange(lo, hi, dtype=np.uint64)
            u0, u1 = rng(keys[:, None], ids[None, :], Lt.stream(S_SPEC_EMISSIVE))
            w, dist, Le, pm = _emissive_sample(em, y[:, None], u0, u1)
            fc, ok = f_cos(w)
            ok &= pm > 0
            wgt = _power(n_m * pm, n_b * brdf_pdf(w)) if n_b else np.ones(pm.shape)
            est = np.where(ok[..., None], fc * Le * (wgt / np.where(ok, pm, 1.0))[..., None], 0.0)
            x = y[:, None] + dist[..., None] * w  # the light point; the shadow ray runs from o to it
            d = x - o[:, None]
            length = np.sqrt(Lt._dot(d, d))
            ws = d / np.where(length > 0, length, 1.0)[..., None]
            mask = ok & (est > 0).any(-1)
            est = est * vis(np.broadcast_to(o[:, None], w.shape), ws, length, mask)[..., None]
            accumulate(est, S)
        finish(S, n_m)
    # lights: delta ones once, the others by their samplers
    for li, src in enumerate(sh.lights):
        if src.delta:
            w, dist, val = src.evaluate(y[:, None])
            w, dist, val = w[:, :1], dist[:, :1], val[:, :1]
            fc, ok = f_cos(w)
            est = fc * val
            est = est * _shadow(vis, src, y, o, w, dist, ok & (est > 0).any(-1))[..., None]
            mean += est[:, 0]
            continue
        count = counts["sun"] if isinstance(src, Lt.Directional) else counts["area"]
        if not count:
            continue
        S = [np.zeros((k, 3)), np.zeros((k, 3))]
        for lo, hi in blocks(count):
            ids = np.arange(lo, hi, dtype=np.uint64)
            u0, u1 = rng(keys[:, None], ids[None, :], Lt.stream(S_SPEC_LIGHT, li))
            w, dist, val = src.sample(y[:, None], u0, u1)
            fc, ok = f_cos(w)
            est = fc * val
            est = est * _shadow(vis, src, y, o, w, dist, ok & (est > 0).any(-1))[..., None]
            accumulate(est, S)
        finish(S, count)
    return mean, var, vis.rays


def ggx_indirect(sh, tracer, y, n, ng, v, prim, keys, count, rng, *, bounces, seed, sampler):
    """The GGX lobe's view of the scene's diffuse light (bounces > 0): (mean (k, 3), variance of the
    mean (k, 3), rays). Per point `count` visible normals h ~ D_v (stream S_SPEC_INDIRECT), l =
    reflect(-v, h), weight F G2/G1; where l meets a front face (or a double-sided back face) at
    y2, the estimate is weight x (1 - metallic) base / pi E(y2), E from the lightmap integrator
    with bounces - 1 and INDIRECT_SAMPLES per estimator (keys of their own: the point's key and the
    sample index). The only strategy for this light (surfaces are not sampled as lights), so no MIS
    weight; the emission of what l meets is the direct strategies' (ggx_direct), never counted here."""
    k = len(y)
    mean, var = np.zeros((k, 3)), np.zeros((k, 3))
    if count < 1 or not k:
        return mean, var, 0
    base, metal, spec = sh.base[prim], sh.metallic[prim], sh.specular[prim]
    alpha = np.maximum(sh.roughness[prim] ** 2, ALPHA_MIN)
    t, b = orthonormal_basis(n)
    o = sh.offset(y, ng)
    nov = np.maximum(Lt._dot(n, v), 1e-8)
    vl = np.stack([Lt._dot(v, t), Lt._dot(v, b), nov], axis=-1)
    S1, S2 = np.zeros((k, 3)), np.zeros((k, 3))
    rays = 0
    second = Lt.Samples(*(INDIRECT_SAMPLES,) * 6)
    for lo in range(0, count, SAMPLE_BLOCK):
        hi = min(lo + SAMPLE_BLOCK, count)
        ids = np.arange(lo, hi, dtype=np.uint64)
        u0, u1 = rng(keys[:, None], ids[None, :], Lt.stream(S_SPEC_INDIRECT))
        hl, w, voh, ok, wt = vndf_reflect(vl, alpha, u0, u1, t, b, n, v, ng, nov, base, metal, spec)
        est = np.zeros(w.shape)
        idx = np.flatnonzero(ok)
        if len(idx):
            hits = tracer.intersect(np.broadcast_to(o[:, None], w.shape).reshape(-1, 3)[idx], w.reshape(-1, 3)[idx])
            rays += len(idx)
            p2 = np.asarray(hits.prim, np.int64)
            front = np.asarray(hits.front, bool)
            seen = (p2 >= 0) & (front | sh.double_sided[np.maximum(p2, 0)]) & (sh.albedo[np.maximum(p2, 0)] > 0).any(-1)
            j = np.flatnonzero(seen)
            if len(j):
                sub = type(hits)(*(np.asarray(a)[j] for a in (hits.t, hits.prim, hits.u, hits.v, hits.ng, hits.front)))
                y2 = tracer.points(sub)
                ng2 = np.asarray(sub.ng, np.float64)
                ng2 = np.where(np.asarray(sub.front, bool)[:, None], ng2, -ng2)
                n2 = sh.shading_normal(p2[j], np.asarray(sub.u, np.float64), np.asarray(sub.v, np.float64), ng2)
                flat = idx[j]
                point, sample = np.divmod(flat, hi - lo)
                key2 = (keys[point].astype(np.uint64) << np.uint64(20)) | (ids[sample] & np.uint64(0xFFFFF))
                key2 = key2 | np.uint64(1 << 62)  # apart from every camera ray's key
                g = Lt.gather(Lt.surface_points(y2, n2, ng=ng2, keys=key2, where="reflection probe lobe hits"), tracer,
                              bases=("irradiance",), environment=sh.env, lights=sh.scene_lights, emissive=sh.emissive,
                              samples=second, bounces=bounces - 1, albedo=sh.albedo_of if bounces > 1 else None,
                              offset=sh.offset, seed=seed, sampler=sampler)
                rays += sum(g.stats["rays"].values())
                est.reshape(-1, 3)[flat] = wt.reshape(-1, 3)[flat] * sh.albedo[p2[j]] * INV_PI * g.irradiance.value
        S1 += Lt._scan_sum(est, 1)
        S2 += Lt._scan_sum(est * est, 1)
    mean = S1 / count
    var = np.maximum(S2 - S1 * S1 / count, 0.0) / (count * max(count - 1, 1))
    return mean, var, rays


def _shadow(vis, src, y, o, w, dist, mask):
    """Visibility of light samples from y along w (dist: to the light point, inf for a direction)."""
    finite = np.isfinite(dist)
    x = y[:, None] + np.where(finite, dist, 0.0)[..., None] * w
    d = x - o[:, None]
    length = np.sqrt(Lt._dot(d, d))
    ok = finite & (length > 0)
    ws = np.where(ok[..., None], d / np.where(ok, length, 1.0)[..., None], w)
    return vis(np.broadcast_to(o[:, None], w.shape), ws, np.where(finite, length, np.inf), mask,
               casts=getattr(src, "casts_shadows", True))


# --------------------------------------------------------------------------- one probe
def radiance(sh, tracer, origin, dirs, keys, *, samples, bounces=0, seed=0, sampler="sobol", seen=None):
    """L(origin, d) and its standard error for unit directions dirs (M, 3) -> (value (M, 3),
    error (M, 3), stats). keys (M,) uint64: the per-direction random keys. samples: a
    lighting.Samples (the gather's counts; surface / environment / area / sun / emissive also
    set the GGX estimator's brdf / env / area / emissive counts)."""
    M = len(dirs)
    o = np.broadcast_to(np.asarray(origin, np.float64), (M, 3))
    hits = tracer.intersect(o, dirs)
    prim = np.asarray(hits.prim, np.int64)
    value = np.zeros((M, 3))
    var = np.zeros((M, 3))
    stats = {"rays": M, "escaped": int((prim < 0).sum()), "back_faces": 0, "hits": 0}
    miss = prim < 0
    if sh.env is not None and miss.any():
        value[miss] = seen[miss] if seen is not None else sh.env.radiance(dirs[miss])
    hit = np.flatnonzero(~miss)
    if not len(hit):
        return value, np.sqrt(var), stats
    front = np.asarray(hits.front, bool)[hit]
    ph = prim[hit]
    seen = front | sh.double_sided[ph]
    stats["back_faces"] = int((~front).sum())
    stats["hits"] = int(len(hit))
    idx = hit[seen]
    if not len(idx):
        return value, np.sqrt(var), stats
    p = prim[idx]
    y = tracer.points(type(hits)(*(np.asarray(a)[idx] for a in (hits.t, hits.prim, hits.u, hits.v, hits.ng, hits.front))))
    # back along the ray by twice the float32 push: a hit exactly on an edge (a ray through a
    # corner, or a probe whose texel centres line up with an edge) then lies off both faces, so
    # the adjacent face neither shadows its light samples nor hides half of its hemisphere
    y = y - (EDGE_PUSH * offset_margin(y))[:, None] * dirs[idx]
    ng = np.asarray(hits.ng, np.float64)[idx]
    ng = np.where(np.asarray(hits.front, bool)[idx][:, None], ng, -ng)  # a double-sided back face: its own side
    v = -dirs[idx]
    n = sh.shading_normal(p, np.asarray(hits.u, np.float64)[idx], np.asarray(hits.v, np.float64)[idx], ng)
    F0 = (1.0 - sh.metallic[p]) * sh.specular[p] * DIELECTRIC_F0 + sh.metallic[p] * sh.base[p].max(axis=1)
    rng = Lt.RandomNumbers(sampler, seed)
    counts = {"brdf": samples.surface, "env": samples.environment, "emissive": samples.emissive,
              "area": samples.area, "sun": samples.sun}
    kidx = keys[idx]

    def shade(block):
        """L_o of the hit points idx[block]: emission + Lambert + GGX (direct, indirect), per point
        in that order, whatever the block (every estimate is a function of the point's key)."""
        pb = p[block]
        val = sh.emission[pb].astype(np.float64)
        var_ = np.zeros(val.shape)
        rays = {"gather": 0, "specular": 0}
        dk = np.flatnonzero((sh.albedo[pb] > 0).any(axis=1))  # Lambert: the lightmap integrator's E
        if len(dk):
            q = block[dk]
            surf = Lt.surface_points(y[q], n[q], ng=ng[q], keys=kidx[q], where="reflection probe hits")
            g = Lt.gather(surf, tracer, bases=("irradiance",), environment=sh.env, lights=sh.scene_lights,
                          emissive=sh.emissive, samples=samples, bounces=bounces,
                          albedo=sh.albedo_of if bounces else None, offset=sh.offset, seed=seed, sampler=sampler)
            E = g.irradiance
            rho = sh.albedo[pb[dk]] * INV_PI
            val[dk] += rho * E.value
            var_[dk] += (rho * E.error) ** 2
            rays["gather"] = sum(g.stats["rays"].values())
        sk = np.flatnonzero(F0[block] > 0)  # GGX: direct light (and with bounces the diffuse light) on the lobe
        if len(sk):
            q = block[sk]
            m, e2, r = ggx_direct(sh, tracer, y[q], n[q], ng[q], v[q], p[q], kidx[q], counts, rng)
            val[sk] += m
            var_[sk] += e2
            rays["specular"] += r
            if bounces > 0:
                m, e2, r = ggx_indirect(sh, tracer, y[q], n[q], ng[q], v[q], p[q], kidx[q],
                                        max(2, samples.surface // INDIRECT_SHARE), rng, bounces=bounces, seed=seed,
                                        sampler=sampler)
                val[sk] += m
                var_[sk] += e2
                rays["specular"] += r
        return val, var_, rays

    blocks = [np.arange(a, min(a + SHADE_BLOCK, len(idx))) for a in range(0, len(idx), SHADE_BLOCK)]
    from bake import runtime

    workers = min(runtime.thread_count(), len(blocks))
    if workers > 1:  # numpy and embree release the GIL in their loops; blocks land in their own rows
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(workers, thread_name_prefix="bake-probe") as pool:
            results = list(pool.map(shade, blocks))
    else:
        results = [shade(b) for b in blocks]
    for block, (val, var_, rays) in zip(blocks, results):
        value[idx[block]] = val
        var[idx[block]] = var_
        stats["gather_rays"] = stats.get("gather_rays", 0) + rays["gather"]
        stats["specular_rays"] = stats.get("specular_rays", 0) + rays["specular"]
    return value, np.sqrt(var), stats


def background(env, size, sub):
    """The environment as the capture's escaping rays see it: resampled (bake.resample, each
    destination texel filtered over its footprint) to a cube of size x sub, one texel per
    sub-direction, in cube_directions' order -> (6 size^2 sub^2, 3) float64, or None."""
    if env is None:
        return None
    from bake.resample import resample

    n = size * sub
    cube = env.data if env.layout == "cube" and env.width == n else resample(env, "cube", n).data
    cube = np.asarray(cube, np.float64).reshape(6, size, sub, size, sub, 3).transpose(0, 1, 3, 2, 4, 5)
    return cube.reshape(-1, 3)


def capture(sh, tracer, origin, size, sub, samples, *, bounces=0, seed=0, sampler="sobol", key_base=0, seen=None):
    """One probe's cube: (faces (6, size, size, 3) float64, standard error (6, size, size, 3), stats).
    key_base offsets the random keys (probe index x texels x sub-samples); seen: `background`'s
    radiance per sub-direction for the rays that escape (None: the integrator's lat-long lookup)."""
    dirs = cube_directions(size, sub).reshape(-1, 3)
    keys = (np.uint64(key_base) + np.arange(len(dirs), dtype=np.uint64)).astype(np.uint64)
    val, err, stats = radiance(sh, tracer, origin, dirs, keys, samples=samples, bounces=bounces, seed=seed,
                               sampler=sampler, seen=seen)
    n = sub * sub
    faces = Lt._scan_sum(val.reshape(6, size, size, n, 3), 3) / n
    error = np.sqrt(Lt._scan_sum((err * err).reshape(6, size, size, n, 3), 3)) / n
    return faces, error, stats
