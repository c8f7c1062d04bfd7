"""Convert an EnvMap between layouts with footprint-filtered resampling (kernels/resample.py)."""

import threading
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from bake import layouts, runtime
from bake.resample import store as plan_store
from bake.resample.chain import build_chain, chain_shape, level_weights, texel_weights
from bake.envmap import EnvMap

# Sub-samples per source texel side (spacing 1/DENSITY of a source texel), and the most
# sub-samples per destination texel side before coarser mip levels take over.
DENSITY = 2.0
N_MAX = 16
# Destination texels holding more than REFINE_SHARE of the total power and REFINE_CONTRAST times
# the mean texel's are resampled again at
# REFINE_DENSITY sub-samples per source texel side (up to REFINE_N_MAX per destination side).
REFINE_SHARE = 1.0e-4
REFINE_CONTRAST = 8.0
REFINE_BUDGET = 4.0e6
REFINE_DENSITY = 8.0
REFINE_N_MAX = 4096
RING_MAX = 4  # at most this many texels around a hot texel are refined with it


# Plans kept for reuse (bytes): a plan depends on the two shapes only, so a batch converting
# many maps of one size builds it once. 12 bytes per one-tap texel and 44 per texel of several
# taps (24 MB for 2048x1024 -> 512 cube).
PLAN_CACHE_BYTES = 256 << 20
# Destination rows per thread of the plan kernel: each band maps one corner row more than it
# has rows (3 % more mappings at 32), and keeps its two corner rows in cache.
PLAN_BAND = 32
SIDE_ROWS_MAX = 1 << 24  # a side-table row is named by a float32 in `start`: exact below 2^24
_plans = OrderedDict()
_plans_lock = threading.Lock()


# kernels/resample.py's ONE_TAP, pack_code(face, 1, 1, 0, 0) without its face, here so that a plan
# read from disk is checked without importing warp (tests/test_native.py holds the two equal)
ONE_TAP = (1 << 3) | (1 << 11)


def several_taps(code):
    """Which texels of a plan's codes read more than one tap (or a second level): every fast-path
    code but a one-tap one (ONE_TAP)."""
    return (code >= 0) & ((code & ~7) != ONE_TAP)


class Plan:
    """What resample needs of a (source shape, destination shape) pair, radiance aside
    (kernels/resample.py `plan`, `apply`): per destination texel a packed code (-1: the exact
    path) and, for a one-tap texel, its tap (12 bytes); for a texel of several taps its first tap,
    the steps between taps and the weight of the coarser level, in side tables (32 bytes) whose
    row `start` holds. Read-only once built, shared between threads; the same arrays are what is
    kept on disk (bake/resample/store.py), so reading a plan back is one read per array."""

    KINDS = {"code": "int32", "start": "vec2", "side_a": "vec4", "side_b": "vec4"}

    def __init__(self, code, start, side_a, side_b):
        self.arrays = {"code": code, "start": start, "side_a": side_a, "side_b": side_b}
        self._args = {}  # per array set (bake.runtime.WARP / NUMPY): the kernel arguments over these arrays
        self.nbytes = sum(a.nbytes for a in self.arrays.values())
        self.unsaved = None  # the key under which it is still to be written to disk

    @staticmethod
    def compact(code, start, steps, blend):
        """A Plan from the plan kernel's per-texel output: the texels of several taps (their
        code is not pack_code(face, 1, 1, 0, 0)) move their taps into the side tables."""
        idx = np.nonzero(several_taps(code))[0]
        if idx.size > SIDE_ROWS_MAX:  # rows past float32's exact integers take the exact path
            code[idx[SIDE_ROWS_MAX:]] = -1
            idx = idx[:SIDE_ROWS_MAX]
        side_a = np.concatenate([start[idx], steps[idx, :2]], axis=1)
        side_b = np.concatenate([steps[idx, 2:], blend[idx, None], np.zeros((idx.size, 1), np.float32)], axis=1)
        start[idx] = np.stack([np.arange(idx.size, dtype=np.float32), np.zeros(idx.size, np.float32)], axis=1)
        return Plan(code, start, np.ascontiguousarray(side_a), np.ascontiguousarray(side_b))

    def save(self):
        """Write a newly built plan to disk on a thread of its own, once: after the conversion
        that built it, so that the write does not take a core from it."""
        key, self.unsaved = self.unsaved, None
        if key is not None:
            plan_store.keep_later(("plan", *key), self.arrays)

    @staticmethod
    def load(key, n):
        """The plan for `key` (n texels) kept on disk by an earlier run, or None."""
        got = plan_store.load(("plan", *key), {"code": (np.int32, (n,)), "start": (np.float32, (n, 2)),
                                               "side_a": (np.float32, (None, 4)), "side_b": (np.float32, (None, 4))})
        if got is None or len(got["side_a"]) != len(got["side_b"]):
            return None
        # every side-table row a texel of several taps names must exist
        code, rows = got["code"], got["start"][:, 0]
        multi = several_taps(code)
        if multi.any() and not (rows[multi].min() >= 0 and rows[multi].max() < len(got["side_a"])):
            return None
        return Plan(code, got["start"], got["side_a"], got["side_b"])

    def args(self, arrays=runtime.WARP):
        got = self._args.get(arrays.native)
        if got is None:
            got = self._args[arrays.native] = [arrays.view(self.arrays[k], t) for k, t in self.KINDS.items()]
        return list(got)


def plan_key(env: EnvMap, to: str, size: int, density: float, n_max: int, levels: int):
    return (env.layout, env.faces, env.height, env.width, to, int(size), float(density), int(n_max), int(levels))


def make_plan(env: EnvMap, to: str, size: int, density: float = DENSITY, n_max: int = N_MAX, shape=None,
              arrays=runtime.WARP) -> Plan:
    """The resampling plan from `env`'s shape to `to` at `size`, built by the plan kernel on
    all cores (shape: the source chain, or one without texels from chain_shape)."""
    plan, _, _ = arrays.kernels("bake.kernels.resample", "make_resample", env.layout, to)
    lay = layouts.get(to)
    h, w = lay.face_shape(size)
    n = lay.faces * h * w
    if shape is None:
        shape = chain_shape(env.layout, env.faces, env.height, env.width, arrays=arrays)
    bands = lay.faces * -(-h // PLAN_BAND)
    scratch = arrays.empty(bands * 2 * (w + 1), "vec3")
    code, start, steps, blend = (arrays.empty(n, k) for k in ("int32", "vec2", "vec4", "float32"))
    src_texels = float(env.width * env.height)
    args = [shape, scratch, src_texels, w, h, float(density), int(n_max), PLAN_BAND, code, start, steps, blend]
    runtime.launch_split(plan, bands, args)
    return Plan.compact(*(arrays.numpy(a) for a in (code, start, steps, blend)))


def cached_plan(env: EnvMap, to: str, size: int, density: float, n_max: int, levels: int, build):
    """The plan for this pair of shapes: one kept in memory, else one kept on disk by an
    earlier run (bake/resample/store.py), else build() (then kept in both: in memory while
    PLAN_CACHE_BYTES allows, least recently used dropped first)."""
    key = plan_key(env, to, size, density, n_max, levels)
    with _plans_lock:
        if key in _plans:
            _plans.move_to_end(key)
            return _plans[key]
    n = layouts.get(to).faces * int(np.prod(layouts.get(to).face_shape(size)))
    p = Plan.load(key, n) if n >= plan_store.MIN_TEXELS else None
    if p is None:
        p = build()
        if plan_store.enabled() and n >= plan_store.MIN_TEXELS:
            p.unsaved = key  # written by resample once its conversion is done (Plan.save)
    with _plans_lock:
        if p.nbytes <= PLAN_CACHE_BYTES:
            _plans[key] = p
            while sum(q.nbytes for q in _plans.values()) > PLAN_CACHE_BYTES:
                _plans.popitem(last=False)
    return p


def preload(key) -> int:
    """Read into this process's in-memory caches what a conversion between the shapes of plan
    key `key` (plan_key's tuple) finds on disk: its plan (read-only; kept while PLAN_CACHE_BYTES
    allows, as cached_plan keeps one), the destination's texel solid angles and the source
    chain's level weights. Only tables kept on disk are read: nothing is built. For the bake
    server's parent (bake/cli/server.py), whose forks then inherit them. -> plan bytes now held."""
    from bake.resample.chain import PAD

    layout, faces, h, w, to, size = key[:6]
    lay = layouts.get(to)
    fh, fw = lay.face_shape(size)
    n = lay.faces * fh * fw
    if plan_store.path_for(("texel_weights", to, fh, fw)).exists():
        texel_weights(to, fh, fw)
    if plan_store.path_for(("level_weights", layout, faces, h, w, PAD)).exists():
        level_weights(layout, faces, h, w)
    plan_store.wait()  # a table removed meanwhile was computed and is being written: no thread stays
    with _plans_lock:
        if key in _plans or n < plan_store.MIN_TEXELS:
            return 0
    p = Plan.load(key, n)
    if p is None or p.nbytes > PLAN_CACHE_BYTES:
        return 0
    for a in p.arrays.values():
        a.setflags(write=False)
    with _plans_lock:
        _plans[key] = p
        while sum(q.nbytes for q in _plans.values()) > PLAN_CACHE_BYTES:
            _plans.popitem(last=False)
    return p.nbytes if key in _plans else 0


def clear_plans():
    """Forget every plan kept in memory, and the other tables that depend on shapes only
    (texel solid angles, chain level weights): a benchmark's first conversion computes them
    all. Plans kept on disk stay (bake/resample/store.py); plans being written are waited for."""
    plan_store.wait()
    with _plans_lock:
        _plans.clear()
    texel_weights.cache_clear()
    level_weights.cache_clear()


def resample(env: EnvMap, to: str, size: int, density: float = DENSITY, n_max: int = N_MAX, chain=None, refine=True) -> EnvMap:
    """`env` in layout `to` at `size` (face width; lat-long: the full width).

    In a process that has not imported warp, the kernels run from warp's kernel cache without
    importing it where an earlier run recorded them (bake.native: the same object code, the same
    bits); `chain` (a warp Chain) means warp's."""
    from bake.gates import budget

    budget.check_layout_size(to, size, "--size", f"a {to} map of size {size}")  # before any allocation
    arrays = runtime.arrays_for(native_ok=chain is None)
    lay = layouts.get(to)
    h, w = lay.face_shape(size)
    n = lay.faces * h * w
    plan_kernel, kernel, ring = arrays.kernels("bake.kernels.resample", "make_resample", env.layout, to)
    if chain is not None:
        ch = chain
        plan = cached_plan(env, to, size, density, n_max, ch.levels, lambda: make_plan(env, to, size, density, n_max, shape=ch))
        omega = texel_weights(to, h, w)
    else:
        # The plan and the destination's texel solid angles do not depend on the chain's
        # texels: get them (when none is kept for these shapes) while the chain is built, so
        # the cores stay busy through the chain's small single-thread levels. Each launch
        # writes its own outputs from one thread per element, so the bits do not change.
        shape = chain_shape(env.layout, env.faces, env.height, env.width, arrays=arrays)
        if not arrays.native:
            wp = runtime.warp()
            wp.load_module(plan_kernel.module, device="cpu")  # compile (or load) here, not in the thread

        def build_plan():
            return make_plan(env, to, size, density, n_max, shape=shape, arrays=arrays)

        with ThreadPoolExecutor(max_workers=3) as pool:
            job = pool.submit(cached_plan, env, to, size, density, n_max, shape.levels, build_plan)
            omega_job = pool.submit(texel_weights, to, h, w)
            # the chain's level weights while its level 0 is copied
            weights = pool.submit(level_weights, env.layout, env.faces, env.height, env.width)
            ch = build_chain(env, weights=weights, arrays=arrays)
            plan, omega = job.result(), omega_job.result()
    omega_host = omega
    omega = arrays.view(omega, "float32")
    out = arrays.empty(n, "vec3")
    rows = lay.faces * h
    row_power, row_max = arrays.empty(rows, "float64"), arrays.empty(rows, "float32")
    src_texels = float(env.width * env.height)
    everything = arrays.view(np.zeros(0, np.int32), "int32")
    common = [ch, src_texels, w, h, float(density), int(n_max), *plan.args(arrays)]
    runtime.launch_split(kernel, rows, [*common, everything, omega, out, row_power, row_max])
    out_host = arrays.numpy(out)
    if refine and density < REFINE_DENSITY:
        # hot: a large share of the total, and well above the average texel (a sun, not a sky);
        # only the rows whose largest texel passes are looked at texel by texel, with the
        # kernel's float32 expression
        total = arrays.numpy(row_power).sum()
        limit = max(REFINE_SHARE * total, REFINE_CONTRAST * total / n)
        cand = np.nonzero(arrays.numpy(row_max) > limit)[0]
        hot = np.zeros(0, np.int32)
        if cand.size:
            c = out_host.reshape(rows, w, 3)[cand]
            power = omega_host.reshape(rows, w)[cand] * ((np.abs(c[..., 0]) + np.abs(c[..., 1])) + np.abs(c[..., 2]))
            ri, xi = np.nonzero(power > limit)
            hot = (cand[ri] * w + xi).astype(np.int32)
        if hot.size:
            # with the texels around them whose reads reach the same source texels, so that the
            # hot source texels are summed by tiling box filters only
            near = arrays.empty(hot.size * (2 * RING_MAX + 1) ** 2, "int32")
            runtime.launch_split(ring, int(hot.size), [arrays.view(hot, "int32"), src_texels, w, h, RING_MAX, near])
            # np.unique's result (sorted, distinct) without its check for masked arrays, which
            # imports numpy.ma (18 ms of a whole process)
            hot = np.sort(arrays.numpy(near))
            hot = hot[np.concatenate(([True], hot[1:] != hot[:-1]))] if hot.size else hot
            hot = hot[hot >= 0].astype(np.int32)
            # The refinement costs about (density^2 x source texels under the hot texels): keep
            # it within REFINE_BUDGET sub-samples by lowering its density if need be.
            src_per_texel = (env.faces * env.width * env.height) / n
            cost = hot.size * src_per_texel * REFINE_DENSITY**2
            dens = REFINE_DENSITY * min(1.0, np.sqrt(REFINE_BUDGET / max(cost, 1.0)))
            if dens > density:
                todo = arrays.view(hot, "int32")
                refined = [ch, src_texels, w, h, float(dens), REFINE_N_MAX, *plan.args(arrays)]
                runtime.launch_split(kernel, int(hot.size), [*refined, todo, omega, out, row_power, row_max])
    plan.save()
    data = out_host.reshape(lay.faces, h, w, 3)
    return EnvMap(to, data, dict(env.meta))


def directions(layout: str, h: int, w: int, index=None) -> np.ndarray:
    """Texel-centre directions, float32: (faces, h, w, 3) of a layout, or (K, 3) of the flat
    texel indices `index` (face-major, then rows)."""
    wp = runtime.warp()
    from bake.kernels.resample import make_directions

    f = layouts.get(layout).faces
    if index is None:
        n, idx = f * h * w, wp.zeros(0, dtype=wp.int32, device="cpu")
    else:
        index = np.ascontiguousarray(index, dtype=np.int32)
        n, idx = len(index), wp.array(index, dtype=wp.int32, device="cpu")
    out = wp.zeros(n, dtype=wp.vec3, device="cpu")
    runtime.launch_split(make_directions(layout), n, [idx, w, h, out])
    return out.numpy().reshape(f, h, w, 3) if index is None else out.numpy()


def lookup(env_or_chain, layout: str, dirs: np.ndarray, lod: float = 0.0) -> np.ndarray:
    """Radiance at directions (..., 3) read from a chain (trilinear at `lod`)."""
    wp = runtime.warp()
    from bake.kernels.resample import make_lookup

    ch = build_chain(env_or_chain) if isinstance(env_or_chain, EnvMap) else env_or_chain
    shape = dirs.shape
    d = wp.array(np.ascontiguousarray(dirs.reshape(-1, 3), np.float32), dtype=wp.vec3, device="cpu")
    out = wp.zeros(d.shape[0], dtype=wp.vec3, device="cpu")
    runtime.launch_split(make_lookup(layout), d.shape[0], [ch, d, float(lod), out])
    return out.numpy().reshape(shape)
