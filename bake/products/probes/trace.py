"""A probe's incoming radiance over the whole sphere, projected onto SH L2 and onto DDGI's
octahedral irradiance texels, with the distance moments of its rays.

What is estimated. At a probe position p, for kernels g_j over the sphere S^2,

    P_j(p) = int_{S^2} L_i(p, w) g_j(w) dw                                               (1)

with g = the real SH Y_0..Y_8 (bake.products.irradiance.sh_basis: R&H 2001 order and signs, bake's
world frame) and g = max(n_k . w, 0) for each interior texel direction n_k of the octahedral
irradiance map (octa.texel_directions), so those texels hold the irradiance E(n_k) (not divided
by pi). L_i is what bake.scene.lighting's integrator counts (the same sources, shadows, bounces
and random numbers, through lighting.tracing_context); there is no surface at a probe, so no
horizon: every direction counts.

Estimators (per probe; N_* the sample counts):
  sphere      N_s directions uniform on the sphere, p_s = 1 / (4 pi) (z = 1 - 2 u0, phi = 2 pi u1;
              PBR 4th ed., sec. A.5.3). A ray that misses brings the environment, weighted against
              the environment strategy by the power heuristic (Veach 1997, eq. 9.13, counts in the
              weights); one that meets a front face brings that surface's outgoing radiance after
              `bounces` - 1 further diffuse reflections (lighting path_radiance: next-event
              estimation at every vertex; bounces = 0: surfaces are black, as in a lightmap's
              direct-only bake); a back face brings nothing (the ray is inside geometry).
  environment N_e directions from the environment's luminance x solid-angle distribution
              (lighting.Environment.sample), with visibility, MIS-weighted against the sphere.
  lights      the scene's lights and emissive triangles by next-event estimation with shadow rays
              (lighting: a delta sun or punctual light is one exact sample; area lights, a sun disk
              and emissive triangles N_a samples each). Surface rays never count an emitter's
              emission (they add its reflection), so nothing is counted twice.
Each estimator's per-probe mean and standard error (the i.i.d. formula) add.

Geometry of the sphere rays (the same N_s directions):
  back-face share   the fraction of rays whose first hit is a back face (d . n_g > 0): the
                    validity test (a probe inside a closed wall sees only back faces);
  nearest hits      the closest front-face and back-face hit (distance, direction): relocation;
  distance moments  per texel k of the distance map (its own resolution m), from
                    `distance_rays` further rays jittered inside the texel's square (so every
                    texel is resolved whatever `rays` is),
                    mu_1k = mean_r t_r,  mu_2k = mean_r t_r^2,  t_r = min(hit distance, max_distance)
                    (a miss counts max_distance): DDGI's mean and mean-squared distance
                    (Majercik et al. 2019, sec. 5.2) for the shader's Chebyshev test. DDGI blends
                    its frame's rays into a texel with the weight max(n_k . w, 0)^50; with a bake's
                    one pass that lobe holds ~1 ray at 128 rays per probe and mixes the distances
                    of whatever rays fall near it (measured on the two-room test: a probe 5 cm from
                    the wall read mu_1 = 0.12 m, sigma = 0.12 m toward it, and the test let 4 % of
                    the lit side through), so the filter here is the texel's own footprint.

Determinism: random numbers are keyed by the probe's grid index and the sample index
(lighting.RandomNumbers); sums run over samples in index order inside fixed blocks; probes are
independent rows. So a probe's values depend on its position and key only, not on batching or on
the thread count.

References: Majercik, Guertin, Nowrouzezahrai & McGuire 2019, "Dynamic Diffuse Global
Illumination with Ray-Traced Irradiance Fields", JCGT 8(2); Veach 1997, ch. 9; Ramamoorthi &
Hanrahan 2001; Pharr, Jakob & Humphreys, PBR 4th ed.
"""

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from bake.products.irradiance import sh_basis
from bake.layouts.octahedral import octahedron_point
from bake.products.probes import octa
from bake.scene import lighting as Lt

SH_COUNT = 9  # L2
S_PROBE = 7  # stream kind of the sphere directions (lighting uses 1-6)
S_DISTANCE = 8  # stream kind of the distance texels' jitter
BLOCK = Lt.SAMPLE_CHUNK  # samples per block of the in-order sums
PROBE_CHUNK = 64  # probes per batch (a batch's temporaries: PROBE_CHUNK x BLOCK x kernels floats)
FOUR_PI = 4.0 * math.pi


@dataclass
class Traced:
    """Per probe (N rows): sh (N, 9, 3) radiance projections and their standard errors,
    irradiance (N, n, n, 3) E at the octahedral texel directions and errors, moments (N, m, m, 2)
    mean / mean-squared distance, backface (N,) share of back-face hits, nearest front / back
    hit distance (N,) (inf: none), direction and the hit face's unit normal (N, 3), and the rays
    traced (by kind)."""

    sh: np.ndarray
    sh_error: np.ndarray
    irradiance: np.ndarray
    irradiance_error: np.ndarray
    moments: np.ndarray
    backface: np.ndarray
    front_t: np.ndarray
    front_dir: np.ndarray
    back_t: np.ndarray
    back_dir: np.ndarray
    front_ng: np.ndarray
    back_ng: np.ndarray
    rays: dict


def sphere_directions(rng, keys, ids):
    """Uniform directions on the sphere (P, C, 3) for probe keys (P,) and sample ids (C,)."""
    u0, u1 = rng(keys[:, None], ids[None, :], Lt.stream(S_PROBE))
    z = 1.0 - 2.0 * u0
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = Lt.TWO_PI * u1
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


class _Geometry:
    """Emissive triangles are scene geometry: they always cast shadows."""

    casts_shadows = True


def _cos(w, dirs):
    """w (P, C, 3) . dirs (K, 3) -> (P, C, K), written out (the same float order for any batch)."""
    return (w[..., 0, None] * dirs[:, 0] + w[..., 1, None] * dirs[:, 1]) + w[..., 2, None] * dirs[:, 2]


def _blocks(n):
    return [(a, min(a + BLOCK, n)) for a in range(0, n, BLOCK)]


def _sums(G, f, s1, s2):
    """s1 += sum_c G_cj f_c, s2 += sum_c (G_cj f_c)^2, over the block's samples in order."""
    for c in range(G.shape[1]):
        x = G[:, c, :, None] * f[:, c, None, :]
        s1 += x
        s2 += x * x


class Gatherer:
    """The estimators of the module docstring for a set of light sources; `run(positions, keys)`
    -> Traced. `make_context()` builds a fresh lighting context per batch (its ray counters are
    the batch's own, summed in batch order)."""

    def __init__(self, make_context, *, rays, samples, irradiance_res, distance_res, max_distance, distance_rays,
                 workers=1, geometry_only=False):
        self.make_context = make_context
        self.rays = int(rays)
        self.samples = int(samples)
        self.irradiance_dirs = octa.texel_directions(irradiance_res).reshape(-1, 3)
        self.irradiance_res, self.distance_res = irradiance_res, distance_res
        self.max_distance = float(max_distance)
        self.distance_rays = int(distance_rays)
        self.workers = max(1, int(workers))
        self.geometry_only = geometry_only

    def kernels(self, w):
        """(P, C, 9 + n^2): Y_0..Y_8(w), then max(n_k . w, 0)."""
        return np.concatenate([sh_basis(w, 2), np.maximum(_cos(w, self.irradiance_dirs), 0.0)], axis=-1)

    def run(self, positions, keys):
        P = np.asarray(positions, np.float64).reshape(-1, 3)
        keys = np.asarray(keys, np.uint64).reshape(-1)
        batches = [(a, min(a + PROBE_CHUNK, len(P))) for a in range(0, len(P), PROBE_CHUNK)]
        if self.workers > 1 and len(batches) > 1:
            with ThreadPoolExecutor(self.workers, thread_name_prefix="bake-probes") as ex:
                parts = list(ex.map(lambda ab: self._batch(P[ab[0]:ab[1]], keys[ab[0]:ab[1]]), batches))
        else:
            parts = [self._batch(P[a:b], keys[a:b]) for a, b in batches]
        if not parts:
            parts = [self._batch(P[:0], keys[:0])]
        cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k != "rays"}
        rays = {}
        for p in parts:
            for k, v in p["rays"].items():
                rays[k] = rays.get(k, 0) + int(v)
        return Traced(rays=rays, **cat)

    # ------------------------------------------------------------------------------ one batch
    def _batch(self, P, keys):
        ctx = self.make_context()
        n = len(P)
        J = SH_COUNT + len(self.irradiance_dirs)
        mean = np.zeros((n, J, 3))
        var = np.zeros((n, J, 3))
        geo = self._sphere(ctx, P, keys, mean, var)
        distance_rays = 0
        geo["moments"] = np.zeros((n, 0, 0, 2))  # geometry_only: no distance map
        if not self.geometry_only:
            geo["moments"], distance_rays = self._moments(ctx, P, keys)
            self._environment(ctx, P, keys, mean, var)
            for li, src in enumerate(ctx.lights):
                self._light(ctx, P, keys, mean, var, li, src)
            if ctx.emissive is not None:
                self._emissive(ctx, P, keys, mean, var)
        res = self.irradiance_res
        err = np.sqrt(var)
        probe_rays = geo.pop("probe_rays")
        return {"sh": mean[:, :SH_COUNT], "sh_error": err[:, :SH_COUNT],
                "irradiance": mean[:, SH_COUNT:].reshape(n, res, res, 3),
                "irradiance_error": err[:, SH_COUNT:].reshape(n, res, res, 3), **geo,
                "rays": {**ctx.rays, "probe": probe_rays, "distance": distance_rays}}

    def _add(self, mean, var, S1, S2, count):
        mean += S1 / count
        var += np.maximum(S2 - S1 * S1 / count, 0.0) / (count * (count - 1))

    def _sphere(self, ctx, P, keys, mean, var):
        n, R = len(P), self.rays
        J = mean.shape[1]
        S1, S2 = np.zeros((n, J, 3)), np.zeros((n, J, 3))
        back = np.zeros(n)
        front_t, back_t = np.full(n, np.inf), np.full(n, np.inf)
        front_dir, back_dir = np.zeros((n, 3)), np.zeros((n, 3))
        front_ng, back_ng = np.zeros((n, 3)), np.zeros((n, 3))
        probe_rays = 0
        p_s = 1.0 / FOUR_PI
        for lo, hi in _blocks(R):
            ids = np.arange(lo, hi, dtype=np.uint64)
            w = sphere_directions(ctx.rng, keys, ids)
            C = hi - lo
            o = np.broadcast_to(P[:, None], w.shape).reshape(-1, 3)
            wf = w.reshape(-1, 3)
            hits = ctx.tracer.intersect(o, wf, np.zeros(len(o)), np.full(len(o), np.inf))
            probe_rays += len(o)
            prim = np.asarray(hits.prim).reshape(n, C)
            t = np.where(prim >= 0, np.asarray(hits.t, np.float64).reshape(n, C), np.inf)
            front = (prim >= 0) & np.asarray(hits.front, bool).reshape(n, C)
            isback = (prim >= 0) & ~front
            back += isback.sum(axis=1)
            ng = np.asarray(hits.ng, np.float64).reshape(n, C, 3)
            for c in range(C):  # nearest hits, in sample order (the first of equal distances wins)
                tf = np.where(front[:, c], t[:, c], np.inf)
                better = tf < front_t
                front_t = np.where(better, tf, front_t)
                front_dir = np.where(better[:, None], w[:, c], front_dir)
                front_ng = np.where(better[:, None], ng[:, c], front_ng)
                tb = np.where(isback[:, c], t[:, c], np.inf)
                better = tb < back_t
                back_t = np.where(better, tb, back_t)
                back_dir = np.where(better[:, None], w[:, c], back_dir)
                back_ng = np.where(better[:, None], ng[:, c], back_ng)
            if self.geometry_only:
                continue
            f = np.zeros((n, C, 3))
            miss = prim < 0
            if ctx.env is not None:
                pe = ctx.env.pdf(w)
                a, s = self.samples * pe, R * p_s
                wgt = np.where(miss, s * s / (s * s + a * a), 0.0)
                f += (wgt / p_s)[..., None] * ctx.env.radiance(w)
            if ctx.bounces > 0 and front.any():
                sel = np.flatnonzero(front.reshape(-1))
                y = o[sel] + np.asarray(hits.t, np.float64)[sel, None] * wf[sel]
                ng = np.asarray(hits.ng, np.float64)[sel]
                ny = ng / np.linalg.norm(ng, axis=-1, keepdims=True)
                kk = np.broadcast_to(keys[:, None], (n, C)).reshape(-1)[sel]
                ii = np.broadcast_to(ids[None, :], (n, C)).reshape(-1)[sel]
                Lo = ctx.path_radiance(y, ny, np.asarray(hits.prim)[sel], kk.astype(np.uint64), ii.astype(np.uint64))
                f.reshape(-1, 3)[sel] += Lo / p_s
            G = self.kernels(w)
            _sums(G, f, S1, S2)
        if not self.geometry_only and R:
            self._add(mean, var, S1, S2, R)
        return {"backface": back / max(R, 1),
                "front_t": front_t, "front_dir": front_dir, "front_ng": front_ng, "back_t": back_t,
                "back_dir": back_dir, "back_ng": back_ng,
                "probe_rays": probe_rays}

    def _moments(self, ctx, P, keys):
        """(n, m, m, 2) mean and mean-squared distance per distance texel, from `distance_rays`
        rays jittered inside each texel's square (Owen-scrambled Sobol per texel), each counting
        min(t, max_distance) (a miss: max_distance)."""
        n, m, k = len(P), self.distance_res, self.distance_rays
        s1, s2 = np.zeros((n, m * m)), np.zeros((n, m * m))
        rows, cols = np.divmod(np.arange(m * m), m)
        rays = 0
        for j in range(k):
            ids = (np.arange(m * m, dtype=np.uint64) * np.uint64(k) + np.uint64(j))
            u0, u1 = ctx.rng(keys[:, None], ids[None, :], Lt.stream(S_DISTANCE))
            x = 2.0 * (cols[None, :] + u0) / m - 1.0
            z = 2.0 * (rows[None, :] + u1) / m - 1.0
            d = octahedron_point(x, z)
            d = d / np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2 + d[..., 2] ** 2)[..., None]
            o = np.broadcast_to(P[:, None], d.shape).reshape(-1, 3)
            hits = ctx.tracer.intersect(o, d.reshape(-1, 3), np.zeros(len(o)), np.full(len(o), self.max_distance))
            rays += len(o)
            prim = np.asarray(hits.prim).reshape(n, m * m)
            t = np.where(prim >= 0, np.minimum(np.asarray(hits.t, np.float64).reshape(n, m * m), self.max_distance),
                         self.max_distance)
            s1 += t
            s2 += t * t
        return np.stack([s1 / k, s2 / k], axis=-1).reshape(n, m, m, 2), rays

    def _environment(self, ctx, P, keys, mean, var):
        if ctx.env is None or not self.samples:
            return
        n, N = len(P), self.samples
        J = mean.shape[1]
        S1, S2 = np.zeros((n, J, 3)), np.zeros((n, J, 3))
        for lo, hi in _blocks(N):
            ids = np.arange(lo, hi, dtype=np.uint64)
            u0, u1 = ctx.rng(keys[:, None], ids[None, :], Lt.stream(Lt.S_ENV))
            w, pe, L = ctx.env.sample(u0, u1)
            ok = pe > 0
            a, s = N * pe, self.rays / FOUR_PI
            wgt = np.where(ok, a * a / np.where(ok, a * a + s * s, 1.0), 0.0)
            f = np.where(ok, wgt / np.where(ok, pe, 1.0), 0.0)[..., None] * L
            V = ctx.visible(P[:, None], w, np.inf, ok & (f > 0).any(-1))
            _sums(self.kernels(w), f * V[..., None], S1, S2)
        self._add(mean, var, S1, S2, N)

    def _shadowed(self, ctx, source, P, w, dist, val):
        # a probe has no surface: both horizons of lighting's shadowed() are the ray itself
        return ctx.shadowed(source, P[:, None], P[:, None], w, dist, val, w, w)

    def _light(self, ctx, P, keys, mean, var, li, src):
        n = len(P)
        J = mean.shape[1]
        if src.delta:
            w, dist, val = src.evaluate(P[:, None])
            f = self._shadowed(ctx, src, P, w, dist, val)
            S1, S2 = np.zeros((n, J, 3)), np.zeros((n, J, 3))
            _sums(self.kernels(w), f, S1, S2)
            mean += S1  # exact: no variance
            return
        N = self.samples
        if not N:
            return
        S1, S2 = np.zeros((n, J, 3)), np.zeros((n, J, 3))
        for lo, hi in _blocks(N):
            ids = np.arange(lo, hi, dtype=np.uint64)
            u0, u1 = ctx.rng(keys[:, None], ids[None, :], Lt.stream(Lt.S_LIGHT, li))
            w, dist, val = src.sample(P[:, None], u0, u1)
            _sums(self.kernels(w), self._shadowed(ctx, src, P, w, dist, val), S1, S2)
        self._add(mean, var, S1, S2, N)

    def _emissive(self, ctx, P, keys, mean, var):
        N = self.samples
        if not N:
            return
        n = len(P)
        J = mean.shape[1]
        S1, S2 = np.zeros((n, J, 3)), np.zeros((n, J, 3))
        for lo, hi in _blocks(N):
            ids = np.arange(lo, hi, dtype=np.uint64)
            u0, u1 = ctx.rng(keys[:, None], ids[None, :], Lt.stream(Lt.S_EMISSIVE))
            w, dist, val = ctx.emissive.sample(P[:, None], u0, u1)
            _sums(self.kernels(w), self._shadowed(ctx, _Geometry, P, w, dist, val), S1, S2)
        self._add(mean, var, S1, S2, N)
