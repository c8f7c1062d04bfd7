"""The lightmap bake, stage by stage: a glTF scene (and an environment) -> per-basis lightmap atlases.

    bake(s, env, reporter=None) -> Baked(arrays, meta, error, scene, atlas)

`s` is the product's settings dict (bake/products/lightmap/product.py: scene, bases, samples, ...);
`env` an EnvMap (the product's source) or None (scene lights only). Stages, each timed in
meta["seconds"] and reported through bake.progress when a reporter is given:

  read       bake.scene.gltf.read(scene, sidecar) -> Scene; a scene without a lightmapped node is
             refused (there would be nothing to bake).
  unwrap     bake.scene.unwrap.unwrap -> Atlas: xatlas charts in a child process (timeout, face
             cap), a mesh's own TEXCOORD_1 where xatlas fails, a clean error naming the mesh
             otherwise. More atlases than `atlases` is refused: the planned files list that many.
  raster     bake.scene.raster.rasterize per atlas: each texel's sample point, tangent frame and
             coverage, and its s x s covered sub-samples (s = supersample).
  unocclude  raster.unocclude: texel samples and sub-samples inside or behind geometry moved out
             (the ray tracer is built here: bake.scene.rays.TracerPool, worker count from
             bake.runtime.thread_count(), bit-identical for any count).
  gather     lighting.gather at every sub-sample, reduced per texel (below); lighting.occlusion
             for the occlusion channels asked for. Batches of texels run on thread_count()
             threads (numpy and embree release the GIL; bench/bench_lightmap.py: 1.3x on 2
             cores); each writes its own texels' rows, so the result is the same for any count.
  post       padding texels filled (raster.dilate), seams stitched (raster.stitch), the texel
             channels of write.pack, the error summaries; with `denoise`, Open Image Denoise's
             lightmap filter before them (Denoising, below).

Supersampling. A texel stores the mean over its covered area: with n sub-samples (n <= s^2, fewer
on chart borders; a conservative texel has its one snapped sample) each estimated with
ceil(S / n) samples per strategy (S = `samples`), the texel's projections are

    P = sum_i w_i P_i,   SE(P)^2 = sum_i w_i^2 SE(P_i)^2,   G_k = sum_i w_i G_{i,k},      w_i = 1/n

(independent sub-samples; G_k the k-th independent sample group, from which lighting.py's
non-linear fits (AHD) take their errors), and the bases are fitted to P once (bases.KernelSet.fit),
never averaged after a non-linear fit. The same budget as one point with S samples, spread over
the footprint: shadow edges and contact occlusion are box-filtered instead of point-sampled.
Random numbers are keyed by (atlas, texel, sub-sample rank) (lighting.RandomNumbers), so a texel's
value depends on nothing but its inputs: not on batching, not on the worker count.

Ray origins. lighting.gather pushes each origin off its surface along the geometric normal by
OFFSET_SCALE max(|p|_inf, M), M = the largest |coordinate| of the ray scene. embree rounds every
vertex to float32, so a triangle's plane is off its float64 one by a few ulps of its largest
coordinate, at most ~2^-22 M anywhere in the scene; 2^-16 M clears that 64 times over at every
scale (1e-3 m and 1e4 m scenes alike) and is 1.5e-5 of the scene's extent (76 um in a 10 m room),
far below a texel and below any wall a lightmap can resolve (a wall must be thicker than twice
the push for no ray to start beyond it).

Post-processing, per atlas. Padding: every empty texel within `padding` texels of a sampled one
gets the mean of its sampled neighbours (raster.dilate), so bilinear lookups at chart borders
read no black. Seams: edges shared in 3D and split in UV (raster.find_seams) with faces meeting at
<= SEAM_MAX_ANGLE are stitched (raster.stitch, least squares) in the frame-free channels only --
irradiance, sh_l1 (world frame) and the occlusion channels. hl2 and ahd are stored in each chart's
own tangent frame; across a UV seam the two frames differ, so equal numbers would mean different
directions: they are dilated, not stitched. Unit directions (ahd's h, the bent normal) are
renormalised after filtering.

Denoising (`denoise`, off by default; the optional extra bake[denoise], pyoidn >= 2.5). Intel Open
Image Denoise's "RTLightmap" filter (OIDN 2 documentation, "RTLightmap"), on the CPU device, over
each atlas image of a basis's layers, before the padding and seams: the sampled texels only (the
empty ones are first filled by DENOISE_FILL dilation passes so that the filter sees no black
step at a chart's border, and the image is reflected DENOISE_FILL texels beyond its own border:
the filter's outer 2-4 rows carry artifacts, up to 15 % of a neighbouring value measured; the
denoised values of both are dropped and padded again after). An image without light is kept as
it is (the filter turns an all-zero image into values up to 2e-3). Which layers, and how:

    irradiance E, hl2 E_k, sh_l1 L_00    HDR mode (non-negative irradiance, any range)
    sh_l1 L_1m                           directional mode on r = L_1m / (sqrt3 L_00),
                                         L_1m' = sqrt3 L_00' r' after
    ahd A, D                             through the irradiance at the normal: E = A + D h_z in HDR
                                         mode, then A' = g A, D' = g D, g = E' / E per channel
    ahd h, the occlusion channels        not denoised

|r| <= 1 exactly, sample by sample (|Y_1m| <= sqrt3 Y_00 and the estimates share their samples),
so r is the signed coefficient in [-1, 1] the directional mode takes. AHD's A and D are least-
squares values that may be negative, and the HDR mode clamps negative input to 0 (measured: a
-0.5 half-image came out in [0, 0.15]): so they are not filtered themselves; the gain keeps each
texel's A : D : h shape (still noisy) and its E(n) = A + D h_z the denoised irradiance exactly. The filter's thread count is
set explicitly (bake.runtime.thread_count()); the output measured bit-identical across runs and
across 1 and 2 threads on one machine (tests/products/test_lightmap_product.py); OIDN picks its
kernels by the CPU's instruction set, so another CPU may give other bits (meta["denoise"] says
so). The errors below stay those of the Monte Carlo estimate before denoising: the denoiser's own
error is not estimated (bench/bench_lightmap.py and the commit that added it measure it).

Errors (meta["errors"] per basis and the product's error estimate): the standard error of each
stored value relative to the texel's irradiance E (luminance), over covered texels with E > 0:
mean, 95th percentile and max. sh_l1 is measured through its irradiance terms (c0, c: the values
a shader adds), ahd's h as an angle (radians); the occlusion channels' errors are absolute (ao and
sky visibility are fractions, the bent normal an angle).

References: Pharr, Jakob & Humphreys, PBR 4th ed., sec. 6.8.6 (spawned rays); Khronos glTF 2.0
spec, appendix B (the metallic-roughness diffuse colour, lerp(base, black, metallic)); the stages'
own modules for the rest.
"""

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from bake.envmap import LUMA, REC709
from bake.errors import ConfigError, InputError, NonFiniteError
from bake.scene import bases as B
from bake.scene import lighting as Lt
from bake.products.lightmap import write as W
from bake.scene.product import SceneProduct
from bake.scene.shading import diffuse_albedo, emissive_triangles, environment, samples_for, scene_offset

STAGES = ("read", "unwrap", "raster", "unocclude", "gather", "post")
OCCLUSION_CHANNELS = tuple(W.OCCLUSION)  # ao, bent_normal, sky_visibility
# Channels of the occlusion image per requested channel, in OCCLUSION_CHANNELS order (the
# writer's OpenEXR channel names).
OCCLUSION_LAYOUT = {c: W.OCCLUSION[c].exr for c in OCCLUSION_CHANNELS}
# Seams whose faces meet at more than this are creases (a box edge): the irradiance really differs
# across them, and stitching would blur it. A tessellated smooth surface turns by far less per edge
# (a 32-segment sphere: 11 degrees).
SEAM_MAX_ANGLE = math.radians(30.0)
# float64 bytes one batch of sub-samples may hold in lighting.gather's kept projections
# ((K + 2) x J x 3 per sub-sample): bounds memory whatever the atlas size.
BATCH_BYTES = 1 << 26
# Dilation passes filling the empty texels around each chart before denoising: covers the
# filter's footprint at a border (a gutter of this many texels looks like the chart's continuation).
DENOISE_FILL = 8
DENOISE_MIN_VERSION = (2, 5)
DENOISE_EXTRA = "pip install 'bake[denoise]' (pyoidn >= 2.5)"
# Memory per atlas texel for the budget check: TexelSamples (~25 float64 per texel), the layers,
# and ~56 bytes per sub-sample (bake.scene.raster.rasterize's docstring).
BYTES_PER_TEXEL = 256
BYTES_PER_SUBSAMPLE = 64


@dataclass
class Baked:
    arrays: dict
    meta: dict
    error: dict
    scene: object = None  # bake.scene.model.Scene
    atlas: object = None  # bake.scene.unwrap.Atlas
    samples: list = field(default_factory=list)  # [raster.TexelSamples] per atlas, after unocclude


class _Clock:
    """Per-stage wall time, reported to a bake.progress.Reporter when there is one."""

    def __init__(self, reporter):
        self.reporter = reporter
        self.seconds = {}

    @contextmanager
    def stage(self, name):
        if self.reporter is not None:
            self.reporter.node_start(name)
        t0 = time.perf_counter()
        yield
        dt = time.perf_counter() - t0
        self.seconds[name] = round(self.seconds.get(name, 0.0) + dt, 4)
        if self.reporter is not None:
            self.reporter.node(name, "computed", dt)


# --------------------------------------------------------------------------- inputs
scene_path = SceneProduct.scene_path
sidecar_path = SceneProduct.sidecar_path


# --------------------------------------------------------------------------- the stages
def read_scene(s):
    from bake.scene import gltf

    path = scene_path(s)
    if path.suffix.lower() not in (".gltf", ".glb"):
        raise InputError(path, f"unknown scene extension {path.suffix or '(none)'!r} (expected a glTF 2.0 .gltf or .glb)")
    scene = gltf.read(path, sidecar_path(s))
    if not scene.lightmapped:
        raise InputError(path, "no lightmapped node (expected a node with extras.bake.lightmapped = true, or "
                               '[nodes."<name>"] lightmapped = true in the sidecar)')
    return scene


def unwrap_scene(scene, s):
    from bake.scene.unwrap import unwrap

    atlas = unwrap(scene.meshes, s["texel_density"], s["atlas_size"], padding=s["padding"],
                   timeout=s["unwrap_timeout"], max_chart_faces=s["max_chart_faces"],
                   allow_downscale=s["allow_downscale"])
    if atlas.count > s["atlases"]:
        raise ConfigError("atlases", f"the charts fill {atlas.count} atlases of {s['atlas_size']}x{s['atlas_size']}, "
                                     f"more than atlases = {s['atlases']} (expected them to fit: raise atlases or "
                                     "atlas_size, or lower the texel density)")
    if atlas.count == 0:  # every lightmapped mesh has zero area: no texel to bake
        raise InputError(scene.path, "the lightmapped meshes have no area (expected triangles with area to lightmap)")
    return atlas


def check_memory(s):
    from bake.gates import budget

    n = s["atlas_size"] ** 2 * s["atlases"]
    budget.check(n * (BYTES_PER_TEXEL + BYTES_PER_SUBSAMPLE * s["supersample"] ** 2), "atlas_size",
                 f"{s['atlases']} lightmap atlas(es) of {s['atlas_size']}^2 texels at supersample {s['supersample']}")


class _Gatherer:
    """lighting.gather / lighting.occlusion over the sub-samples of one atlas, reduced per texel."""

    def __init__(self, s, tracer, env, scene, emissive, offset, albedo, luma, workers):
        self.s = s
        self.workers = workers
        self.tracer = tracer
        self.env = env
        self.scene = scene
        self.emissive = emissive
        self.offset = offset
        self.albedo = albedo
        self.rays = {"occluded": 0, "intersect": 0}
        self.luma = luma

    def surface(self, ts, atlas_index, idx, texel):
        """lighting.Surface of sub-samples `idx` (flat), their texels `texel`, keyed by
        (atlas, texel, rank within the texel)."""
        s2 = ts.supersample ** 2 + 1
        first = np.searchsorted(ts.sub_texel, texel)  # sub_texel is ascending
        rank = idx - first
        keys = ((np.uint64(atlas_index) * np.uint64(ts.width * ts.height) + texel.astype(np.uint64))
                * np.uint64(s2) + rank.astype(np.uint64))
        flat = lambda a: a.reshape(-1, 3)[texel]  # noqa: E731 - the texel's own frame per sub-sample
        return Lt.surface_points(ts.sub_position[idx], ts.sub_normal[idx], flat(ts.tangent), flat(ts.bitangent),
                                 flat(ts.geometric_normal), keys=keys, where=f"atlas {atlas_index} texels")

    def batches(self, ts, per_sub_bytes):
        """(texels (B,), sub-sample indices (B, n), n) over the sampled texels, grouped by their
        sub-sample count n, in texel order within a group."""
        HW = ts.width * ts.height
        texels = np.flatnonzero(ts.valid.ravel())
        counts = np.bincount(ts.sub_texel, minlength=HW)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        for n in np.unique(counts[texels]):
            T = texels[counts[texels] == n]
            step = max(1, int(BATCH_BYTES // (per_sub_bytes * int(n))))
            for a in range(0, len(T), step):
                t = T[a:a + step]
                yield t, first[t][:, None] + np.arange(int(n)), int(n)

    def _map(self, work, batches):
        """work(batch) over the batches on `workers` threads, results in batch order. numpy's
        array operations and embree's traversal release the GIL, and each batch writes rows of
        its own texels only: the result is the same for any thread count."""
        if self.workers == 1:
            return [work(b) for b in batches]
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(self.workers, thread_name_prefix="bake-lightmap") as pool:
            return list(pool.map(work, batches))

    def lighting(self, ts, atlas_index, kernels_count):
        """({basis: {name: coefficients}}, {basis: {name: standard errors}}, {basis: convention})
        per sampled texel, rows in flatnonzero(valid) order (the supersampling reduction of the
        module docstring, then one fit per batch)."""
        s = self.s
        texels = np.flatnonzero(ts.valid.ravel())
        slot = np.full(ts.width * ts.height, -1, np.int64)
        slot[texels] = np.arange(len(texels))
        per_sub = (Lt.GROUPS + 2) * kernels_count * 3 * 8

        def work(batch):
            t, idx, n = batch
            surf = self.surface(ts, atlas_index, idx.ravel(), np.repeat(t, n))
            g = Lt.gather(surf, self.tracer, bases=s["bases"], environment=self.env, lights=self.scene.lights,
                          emissive=self.emissive, samples=samples_for(s["samples"], n), bounces=s["bounces"],
                          albedo=self.albedo, offset=self.offset, seed=s["seed"], sampler=s["sampler"],
                          luma=self.luma, sh_reconstruction=s["sh_reconstruction"], keep_projections=True)
            Bn = len(t)
            J = g.kernels.count
            m = g.projections.value.reshape(Bn, n, J, 3)
            e = g.projections.error.reshape(Bn, n, J, 3)
            K = g.groups.shape[1]
            gr = g.groups.reshape(Bn, n, K, J, 3)
            w = ts.sub_weight[idx]  # (Bn, n): 1 / n
            M = np.zeros((Bn, J, 3))
            E2 = np.zeros((Bn, J, 3))
            G = np.zeros((Bn, K, J, 3))
            for i in range(n):  # in rank order: the same sums for any batch
                wi = w[:, i, None, None]
                M += wi * m[:, i]
                E2 += (wi * e[:, i]) ** 2
                G += wi[:, None] * gr[:, i]
            return t, g.kernels.fit(M, np.sqrt(E2), G), g.stats["rays"]

        coeffs, errors, conventions = {}, {}, {}
        for t, fits, rays in self._map(work, list(self.batches(ts, per_sub))):
            for k, v in rays.items():
                self.rays[k] += v
            rows = slot[t]
            for name, f in fits.items():
                if name not in coeffs:
                    coeffs[name] = {k: np.zeros((len(texels),) + v.shape[1:]) for k, v in f.coeffs.items()}
                    errors[name] = {k: np.zeros((len(texels),) + v.shape[1:]) for k, v in f.errors.items()}
                    conventions[name] = f.convention
                for k, v in f.coeffs.items():
                    coeffs[name][k][rows] = v
                for k, v in f.errors.items():
                    errors[name][k][rows] = v
        return coeffs, errors, conventions

    def occlusion(self, ts, atlas_index):
        """{"ao", "sky", "bent" (unit), and their "_error"s} per sampled texel (flatnonzero(valid)
        order): the sub-samples' lighting.occlusion, weighted as the module docstring says (the
        bent normal: the normalised weighted mean of the sub-samples' unit bent normals)."""
        s = self.s
        texels = np.flatnonzero(ts.valid.ravel())
        slot = np.full(ts.width * ts.height, -1, np.int64)
        slot[texels] = np.arange(len(texels))
        out = {k: np.zeros((len(texels),) + sh) for k, sh in
               (("ao", ()), ("ao_error", ()), ("sky", ()), ("sky_error", ()), ("bent", (3,)), ("bent_error", ()))}
        d = s.get("ao_distance")
        for t, idx, n in self.batches(ts, 16 * 8):
            surf = self.surface(ts, atlas_index, idx.ravel(), np.repeat(t, n))
            o = Lt.occlusion(surf, self.tracer, samples=samples_for(s["samples"], n).occlusion,
                             max_distance=np.inf if d is None else d, offset=self.offset, seed=s["seed"],
                             sampler=s["sampler"])
            self.rays["occluded"] += o.stats["rays"]
            Bn = len(t)
            w = ts.sub_weight[idx]
            acc = {k: np.zeros((Bn,) + v.shape[1:]) for k, v in out.items()}
            for i in range(n):
                wi = w[:, i]
                sl = np.arange(Bn) * n + i
                acc["ao"] += wi * o.ao[sl]
                acc["ao_error"] += (wi * o.ao_error[sl]) ** 2
                acc["sky"] += wi * o.sky[sl]
                acc["sky_error"] += (wi * o.sky_error[sl]) ** 2
                acc["bent"] += wi[:, None] * o.bent_normal[sl]
                acc["bent_error"] += (wi * o.bent_normal_error[sl]) ** 2
            rows = slot[t]
            for k in out:
                out[k][rows] = np.sqrt(acc[k]) if k.endswith("_error") else acc[k]
        out["bent"] = _unit(out["bent"])
        return out


def unocclude(ts, tracer):
    """raster.unocclude, once: it moves a sample on the line where two walls meet (a floor corner)
    in front of both, and checks the new position itself (its docstring; a second call moves
    nothing, tests/scene/test_raster.py)."""
    from bake.scene import raster

    return raster.unocclude(ts, tracer)


def texel_samples(atlas, s, tracer):
    """[TexelSamples] per atlas: rasterised at `supersample`, then unoccluded (the raster and
    unocclude stages; tests call it to get the sub-samples a bake used)."""
    from bake.scene import raster

    return [unocclude(raster.rasterize(atlas.width, atlas.height, atlas.charts_in(a), supersample=s["supersample"]),
                      tracer) for a in range(atlas.count)]


def _unit(v):
    """Rows of v normalised; a zero row (sub-samples whose bent normals cancel) stays zero."""
    length = np.sqrt((v * v).sum(axis=-1, keepdims=True))
    return v / np.where(length > 0, length, 1.0)


def _luma(x, y):
    return x[..., 0] * y[0] + x[..., 1] * y[1] + x[..., 2] * y[2]


def _stats(x):
    x = np.asarray(x, np.float64)
    if not x.size:
        return {"mean": 0.0, "p95": 0.0, "max": 0.0}
    return {"mean": round(float(x.mean()), 6), "p95": round(float(np.percentile(x, 95)), 6), "max": round(float(x.max()), 6)}


def relative_errors(name, errors, E, luma):
    """(N,) per texel: the largest SE of the basis's stored RGB values relative to luma(E) (the
    module docstring); sh_l1 through its irradiance terms; ahd without its direction."""
    y = luma
    e_E = np.maximum(_luma(E, y), 0.0)
    if name == "sh_l1":
        c0, c = B.linear_terms(errors["L"])
        parts = [c0] + [c[:, k] for k in range(3)]
    elif name == "ahd":
        parts = [errors["A"], errors["D"]]
    else:
        arr = errors["E"]
        parts = [arr] if arr.ndim == 2 else [arr[:, k] for k in range(arr.shape[1])]
    worst = np.max(np.stack([np.abs(_luma(p, y)) for p in parts], axis=0), axis=0)
    return worst, e_E


def post_image(values, ts, seams, stitch, padding):
    """One (H, W, C) image from per-texel values (N, C) in flatnonzero(valid) order: padding
    filled, seams stitched when asked for (module docstring)."""
    from bake.scene import raster

    H, W = ts.height, ts.width
    img = np.zeros((H * W, values.shape[1]))
    img[np.flatnonzero(ts.valid.ravel())] = values
    img, _ = raster.dilate(img.reshape(H, W, -1), ts.valid, padding)
    if stitch and len(seams):
        img = raster.stitch(img, seams, ts.coverage)
    return img


def _renormalise(img, sl):
    v = img[..., sl]
    img[..., sl] = _unit(v)
    return img


# --------------------------------------------------------------------------- denoising
def pyoidn_module():
    """pyoidn, or one ConfigError naming the extra to install (module docstring)."""
    try:
        import pyoidn
    except ImportError:
        raise ConfigError("denoise", "needs Open Image Denoise's Python binding pyoidn, which is not installed "
                                     f"(expected the optional extra: {DENOISE_EXTRA})") from None
    version = getattr(getattr(pyoidn, "version", None), "oidn_version", "0")
    if tuple(int(x) for x in version.split(".")[:2] if x.isdigit()) < DENOISE_MIN_VERSION:
        raise ConfigError("denoise", f"pyoidn {version} is too old (expected {DENOISE_EXTRA})")
    return pyoidn


class Denoiser:
    """OIDN's RTLightmap filter on the CPU device, `threads` threads (module docstring)."""

    def __init__(self, threads):
        self.oidn = pyoidn_module()
        self.threads = int(threads)
        self.seconds = 0.0
        self.images = 0

    def run(self, images, directional=False):
        """[(H, W, 3) float32] -> denoised, same shapes; HDR mode, or directional (values in [-1, 1])."""
        o = self.oidn
        t0 = time.perf_counter()
        dev = o.Device(o.OIDN_DEVICE_TYPE_CPU)
        try:
            dev.set_int("numThreads", self.threads)  # explicit: the count is part of the determinism claim
            dev.set_bool("setAffinity", False)  # a shared machine: no thread pinning
            dev.commit()
            out = []
            for img in images:
                x = np.ascontiguousarray(img, np.float32)
                y = np.zeros_like(x)
                if not x.any():  # no light at all: the filter would invent some (~2e-3 absolute, measured)
                    out.append(y)
                    continue
                f = o.Filter(dev, o.OIDN_FILTER_TYPE_RT_LIGHTMAP)
                try:
                    f.set_image(o.OIDN_IMAGE_COLOR, x, o.OIDN_FORMAT_FLOAT3)
                    f.set_image(o.OIDN_IMAGE_OUTPUT, y, o.OIDN_FORMAT_FLOAT3)
                    f.set_bool("directional", bool(directional))
                    f.commit()
                    f.execute()
                finally:
                    f.release()
                err = dev.get_error()
                if err is not None:
                    raise NonFiniteError("denoise", f"Open Image Denoise failed: {err} (expected a denoised image)")
                out.append(y)
                self.images += 1
        finally:
            dev.release()
        self.seconds += time.perf_counter() - t0
        return out

    def meta(self):
        return {"filter": "Open Image Denoise RTLightmap (CPU)", "oidn": self.oidn.version.oidn_version,
                "threads": "bake.runtime.thread_count() (BAKE_THREADS), set explicitly", "images": self.images,
                "layers": "irradiance E, hl2 E_k, sh_l1 L00 in HDR mode; sh_l1 L1m in directional mode on "
                          "L1m / (sqrt3 L00); ahd A and D scaled by E'/E, E = A + D h_z denoised in HDR mode; "
                          "ahd h and the occlusion channels not denoised",
                "deterministic": "bit-identical across runs and across 1 and 2 threads on one machine (measured); "
                                 "another CPU instruction set may give other bits",
                "errors": "the stated errors are those of the Monte Carlo estimate before denoising"}


def denoise_values(name, vals, ts, denoiser):
    """(N, C) texel values of basis `name` (write.pack order, flatnonzero(valid) order) ->
    denoised (N, C): the module docstring's layers, over the atlas image of the sampled texels."""
    from bake.scene import raster

    H, W_ = ts.height, ts.width
    valid = ts.valid
    rows = np.flatnonzero(valid.ravel())

    def image(cols):
        img = np.zeros((H * W_, cols.shape[1]))
        img[rows] = cols
        img, _ = raster.dilate(img.reshape(H, W_, -1), valid, DENOISE_FILL)
        # the image's own border extended by reflection (replicating the edge row would draw streaks of
        # its noise): a chart at the atlas edge meets no edge of the filter (measured on a plane at the
        # atlas corner: 22 % off at the corner texel without, 0.5 % with)
        return np.pad(img, ((DENOISE_FILL, DENOISE_FILL), (DENOISE_FILL, DENOISE_FILL), (0, 0)), mode="reflect").astype(np.float32)

    def back(y):
        return y[DENOISE_FILL:DENOISE_FILL + H, DENOISE_FILL:DENOISE_FILL + W_].reshape(-1, 3)[rows]

    out = np.array(vals, np.float64)
    layers = W.LAYERS[name]
    hdr = [j for j, layer in enumerate(layers) if layer.coeff == "E" or (name == "sh_l1" and j == 0)]
    for j, y in zip(hdr, denoiser.run([image(vals[:, 3 * j:3 * j + 3]) for j in hdr])):
        out[:, 3 * j:3 * j + 3] = back(y)
    if name == "ahd":
        A, D, hz = vals[:, 0:3], vals[:, 3:6], vals[:, 8:9]
        E = A + D * hz  # the irradiance at the normal (bases.AHD's constraint): >= 0
        (Ed,) = denoiser.run([image(np.maximum(E, 0.0))])  # the max: rounding's -1e-17, not a value
        Ed = back(Ed)
        g = np.where(E > 0, Ed / np.where(E > 0, E, 1.0), 1.0)  # E = 0: nothing arrives, nothing to scale
        out[:, 0:3], out[:, 3:6] = g * A, g * D
    if name == "sh_l1":
        L00, L00d = vals[:, 0:3], out[:, 0:3]
        k = math.sqrt(3.0)
        safe = np.where(L00 > 0, L00, 1.0)  # L00 = 0: nothing arrives, every L1m is 0 too
        ratios = [np.where(L00 > 0, vals[:, 3 * j:3 * j + 3] / (k * safe), 0.0) for j in (1, 2, 3)]
        for j, r in zip((1, 2, 3), denoiser.run([image(r) for r in ratios], directional=True)):
            out[:, 3 * j:3 * j + 3] = k * np.maximum(L00d, 0.0) * back(r)
    return out


def bake(s, env, reporter=None):
    """Run the stages of the module docstring -> Baked."""
    from bake import runtime
    from bake.scene import raster
    from bake.scene.rays import TracerPool

    clock = _Clock(reporter)
    names = [b for b in B.BASES if b in s["bases"]]
    occ_names = [c for c in OCCLUSION_CHANNELS if c in (s.get("occlusion") or [])]
    with clock.stage("read"):
        scene = read_scene(s)
        if not s.get("environment", True):  # scene.lights.environment = false: the lights alone
            env = None
        envobj = environment(env)
        luma = env.luma() if env is not None else LUMA[REC709]
    with clock.stage("unwrap"):
        check_memory(s)
        atlas = unwrap_scene(scene, s)
    with clock.stage("raster"):
        rasters = []
        for a in range(atlas.count):
            ts = raster.rasterize(atlas.width, atlas.height, atlas.charts_in(a), supersample=s["supersample"])
            rasters.append(ts)
    V, F, owner = scene.triangles()
    M = float(np.abs(V).max()) if len(V) else 1.0
    offset = scene_offset(M)
    rho = diffuse_albedo(scene)
    mat_of_mesh = np.array([m.material for m in scene.meshes], np.int64)

    def albedo(prim):
        return rho[mat_of_mesh[owner[np.asarray(prim, np.int64)]]]

    emissive = emissive_triangles(scene)
    kernels = B.KernelSet(B.make(["irradiance", *names], None, s["sh_reconstruction"]))
    with TracerPool(V, F, runtime.thread_count(), where=str(scene.path)) as tracer:
        with clock.stage("unocclude"):
            rasters = [unocclude(ts, tracer) for ts in rasters]
        gatherer = _Gatherer(s, tracer, envobj, scene, emissive, offset, albedo if s["bounces"] else None, luma,
                             runtime.thread_count())
        with clock.stage("gather"):
            lit = [gatherer.lighting(ts, a, kernels.count) for a, ts in enumerate(rasters)]
            occ = [gatherer.occlusion(ts, a) for a, ts in enumerate(rasters)] if occ_names else [None] * len(rasters)
    denoiser = Denoiser(runtime.thread_count()) if s.get("denoise") else None
    with clock.stage("post"):
        arrays, meta, error = _assemble(s, scene, atlas, rasters, lit, occ, names, occ_names, envobj is not None, luma,
                                        denoiser)
    meta["rays"] = dict(gatherer.rays)
    meta["seconds"] = dict(clock.seconds)
    if denoiser is not None:
        meta["denoise"] = denoiser.meta()
        meta["seconds"]["denoise"] = round(denoiser.seconds, 4)  # part of post
    return Baked(arrays, meta, error, scene, atlas, rasters)


def _assemble(s, scene, atlas, rasters, lit, occ, names, occ_names, has_env, y, denoiser=None):
    from bake.scene import raster

    arrays, per_basis_rel, conventions = {}, {n: [] for n in names}, {}
    ahd_angles, occ_err = [], {c: [] for c in occ_names}
    atlases_meta, mesh_texels = [], {}
    for a, ts in enumerate(rasters):
        charts = atlas.charts_in(a)
        seams = raster.find_seams(charts, max_angle=SEAM_MAX_ANGLE)
        coeffs, errors, conv = lit[a]
        covered = ts.coverage.ravel()[np.flatnonzero(ts.valid.ravel())] > 0
        E = coeffs["irradiance"]["E"]
        for name in names:
            conventions[name] = conv[name]
            vals = W.pack(name, coeffs[name])
            if denoiser is not None:
                vals = denoise_values(name, vals, ts, denoiser)
            img = post_image(vals, ts, seams, stitch=name in ("irradiance", "sh_l1"), padding=s["padding"])
            if name == "ahd":
                img = _renormalise(img, slice(6, 9))
            arrays[f"{name}.{a}"] = img.astype(np.float32)
            worst, eE = relative_errors(name, errors[name], E, y)
            ok = covered & (eE > 0)
            per_basis_rel[name].append(worst[ok] / eE[ok])
            if name == "ahd":
                ahd_angles.append(errors["ahd"]["h"][covered])
        se = np.zeros((ts.height * ts.width, 3))
        se[np.flatnonzero(ts.valid.ravel())] = errors["irradiance"]["E"]
        arrays[f"error.irradiance.{a}"] = se.reshape(ts.height, ts.width, 3).astype(np.float32)
        if occ_names:
            o = occ[a]
            cols, ecols = [], []
            for c in occ_names:
                if c == "ao":
                    cols.append(o["ao"][:, None])
                    ecols.append(o["ao_error"][covered])
                elif c == "sky_visibility":
                    cols.append(o["sky"][:, None])
                    ecols.append(o["sky_error"][covered])
                else:
                    cols.append(o["bent"])
                    ecols.append(o["bent_error"][covered])
            img = post_image(np.concatenate(cols, axis=1), ts, seams, stitch=True, padding=s["padding"])
            if "bent_normal" in occ_names:
                j = sum(len(OCCLUSION_LAYOUT[c]) for c in occ_names[:occ_names.index("bent_normal")])
                img = _renormalise(img, slice(j, j + 3))
            arrays[f"occlusion.{a}"] = img.astype(np.float32)
            for c, e in zip(occ_names, ecols):
                occ_err[c].append(e)
        arrays[f"valid.{a}"] = ts.valid
        arrays[f"coverage.{a}"] = ts.coverage.astype(np.float32)
        arrays[f"position.{a}"] = ts.position.astype(np.float32)
        arrays[f"mesh.{a}"] = ts.mesh.astype(np.int32)  # scene.meshes index, -1 empty
        atlases_meta.append({"index": a, "width": ts.width, "height": ts.height, "texels": int(ts.valid.sum()),
                             "covered": int((ts.coverage > 0).sum()), "moved": int(ts.moved.sum()),
                             "seams": len(seams), "overlapping_texels": int(ts.overlaps),
                             "degenerate_uv_triangles": int(ts.degenerate)})
        for mid, count in zip(*np.unique(ts.mesh[ts.valid], return_counts=True)):
            mesh_texels.setdefault(int(mid), {})[a] = int(count)
    charts_meta = []
    for k, c in enumerate(atlas.charts):
        for key in ("xref", "indices", "uv", "faces", "mapped"):
            arrays[f"chart.{k}.{key}"] = np.asarray(getattr(c, key))
        charts_meta.append({"mesh": int(c.mesh), "name": c.name, "atlas": int(c.atlas), "source": c.source,
                            "density": round(float(c.density), 6)})
    meshes = []
    for i, m in enumerate(scene.meshes):
        if not m.lightmapped:
            continue
        atl = sorted({int(c.atlas) for c in atlas.charts if c.mesh == i})
        meshes.append({"name": m.name, "atlas": atl, "texels": sum(mesh_texels.get(i, {}).values()),
                       "source": sorted({c.source for c in atlas.charts if c.mesh == i})})
    for k, v in arrays.items():
        if v.dtype.kind == "f" and not np.isfinite(v).all():  # never NaN in an output
            raise NonFiniteError(scene.path, f"{k}: {int((~np.isfinite(v)).sum())} values are not finite "
                                             "(expected finite lightmap values: a bug, please report the scene)")
    err_values = {n: _stats(np.concatenate(per_basis_rel[n]) if per_basis_rel[n] else []) for n in names}
    if ahd_angles:
        err_values["ahd_h_angle"] = _stats(np.concatenate(ahd_angles))
    for c in occ_names:
        err_values[f"occlusion_{c}"] = _stats(np.concatenate(occ_err[c]))
    error = {"metric": "standard error of each stored value relative to the texel's irradiance E (luminance; sh_l1 "
                       "through its irradiance terms c0, c) over covered texels with E > 0: mean, p95, max; "
                       "ahd_h_angle in radians; occlusion errors absolute (fractions; the bent normal in radians)",
             "values": err_values}
    meta = {"product": "lightmap", "scene": str(scene.path), "bases": names, "occlusion": occ_names,
            "occlusion_channels": [ch for c in occ_names for ch in OCCLUSION_LAYOUT[c]],
            "conventions": {n: conventions[n] for n in names}, "units": W.UNITS,
            "atlas_count": atlas.count, "atlases": atlases_meta, "charts": charts_meta, "meshes": meshes,
            "fallbacks": [list(f) for f in atlas.fallbacks], "texel_density": float(atlas.texel_density),
            "supersample": int(s["supersample"]), "samples": int(s["samples"]), "bounces": int(s["bounces"]),
            "padding": int(s["padding"]), "sampler": s["sampler"], "seed": int(s["seed"]),
            "sh_reconstruction": s["sh_reconstruction"],
            "ao_distance": None if s.get("ao_distance") is None else float(s["ao_distance"]),
            "environment": has_env, "lights": len(scene.lights), "errors": err_values,
            "denoise": bool(s.get("denoise", False))}
    return arrays, meta, error
