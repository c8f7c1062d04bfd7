"""Build the padded, solid-angle-weighted mip chain of an EnvMap (kernels/chain.py's Chain).

Level l+1 averages 2x2 texels of level l weighted by their exact solid angles, so every level
keeps the map's integral over the sphere (odd sizes round up; a missing child weighs zero).
Each level is then padded by `pad` texels filled from across its seams (kernels.resample.
make_fill), which makes every bilinear tap seam-continuous.
"""

from functools import lru_cache

import numpy as np

from bake import layouts, runtime
from bake.resample import store as plan_store
from bake.envmap import EnvMap

PAD = 2
SMALL_LAUNCH = 1 << 18  # texels below which a launch stays on one thread


def empty(n, dtype):
    """An uninitialised CPU warp array of n elements backed by numpy memory. numpy asks the
    kernel for transparent huge pages on large blocks (madvise), so first touching tens of MB
    costs ~2.5x less in page faults than warp's own allocation (measured 14 vs 34 ms for 50 MB):
    a conversion writes ~60 MB of fresh chain, plan and output."""
    wp = runtime.warp()
    width = {wp.vec2: 2, wp.vec3: 3, wp.vec4: 4}.get(dtype, 1)
    np_dtype = {wp.int32: np.int32, wp.float64: np.float64}.get(dtype, np.float32)
    a = np.empty((n, width) if width > 1 else n, np_dtype)
    return wp.array(a, dtype=dtype, device="cpu", copy=False)


@lru_cache(maxsize=8)
def texel_weights(layout: str, h: int, w: int):
    """Exact texel solid angles of a layout as a float32 warp array (faces * h * w), kept in
    memory and on disk (bake/resample/store.py): they depend on the shape only, and computing them
    costs as much as a small conversion."""
    n = layouts.get(layout).faces * h * w

    def compute():
        return {"omega": np.ascontiguousarray(layouts.get(layout).texel_solid_angle(h, w).reshape(-1), np.float32)}

    got = plan_store.fetch(("texel_weights", layout, h, w), n, {"omega": (np.float32, (n,))}, compute)
    return _warp_view(got["omega"])


def _warp_view(a):
    """A float CPU warp array over numpy memory `a` (no copy; the warp array keeps `a` alive)."""
    wp = runtime.warp()
    return wp.array(a, dtype=float, device="cpu", copy=False)


def level_shapes(h, w, min_size=1):
    """[(h, w)] of every chain level, full size first (odd sizes round up)."""
    shapes = [(h, w)]
    while max(shapes[-1]) > min_size:
        h, w = shapes[-1]
        shapes.append(((h + 1) // 2, (w + 1) // 2))
    return shapes


def level_layout(faces: int, h: int, w: int, pad: int = PAD):
    """(shapes, offsets) of a chain's levels: each level's (h, w) and where it starts."""
    shapes = level_shapes(h, w)
    sizes = [faces * (lh + 2 * pad) * (lw + 2 * pad) for lh, lw in shapes]
    return shapes, [int(o) for o in np.cumsum([0] + sizes[:-1])]


@lru_cache(maxsize=4)
def level_weights(layout: str, faces: int, h: int, w: int, pad: int = PAD):
    """(shapes, offsets, weight) of a chain: every level's padded texel solid angles (children's
    sums, 0 on borders and outside disks: a texel is valid where its weight is positive), as a
    float32 warp array, kept in memory and on disk (bake/resample/store.py).
    They depend on the shape only, so they are computed once (float64 sums, numpy) and shared."""
    shapes, offsets = level_layout(faces, h, w, pad)
    sizes = [faces * (lh + 2 * pad) * (lw + 2 * pad) for lh, lw in shapes]

    def compute():
        weight = np.zeros(sum(sizes), np.float32)
        omega = layouts.get(layout).texel_solid_angle(h, w)
        for (lh, lw), off, size in zip(shapes, offsets, sizes):
            if (lh, lw) != omega.shape[1:]:
                # the sum of each 2x2 block of children (a child past an odd edge weighs zero)
                if omega.shape[1] % 2 or omega.shape[2] % 2:
                    omega = np.pad(omega, ((0, 0), (0, omega.shape[1] % 2), (0, omega.shape[2] % 2)))
                omega = (omega[:, 0::2, 0::2] + omega[:, 0::2, 1::2]) + (omega[:, 1::2, 0::2] + omega[:, 1::2, 1::2])
            weight[off : off + size].reshape(faces, lh + 2 * pad, lw + 2 * pad)[:, pad : pad + lh, pad : pad + lw] = omega
        return {"weight": weight}

    key = ("level_weights", layout, faces, h, w, pad)
    got = plan_store.fetch(key, faces * h * w, {"weight": (np.float32, (sum(sizes),))}, compute)
    return shapes, offsets, _warp_view(got["weight"])


def build_chain(env: EnvMap, max_levels=None, pad=PAD, weights=None):
    """Chain struct (with its backing arrays kept alive on it) for `env`.

    Level 0 is copied into its padded rectangle (numpy), each coarser level reduced from the
    one above it by a warp kernel on all cores (solid-angle-weighted 2x2 means in float32, with
    the cached `level_weights`; float64 twin: tests/reference mip_chain), then every level's
    border filled from across its seams. `weights`: a future of level_weights for this shape
    (being computed elsewhere while level 0 is copied), else they are got here.
    """
    wp = runtime.warp()
    from bake.kernels.chain import chain_reduce
    from bake.kernels.resample import make_fill

    f = env.faces
    shapes, offsets = level_layout(f, env.height, env.width, pad)
    if max_levels is not None:
        shapes, offsets = shapes[:max_levels], offsets[:max_levels]
    h, w = shapes[-1]
    total = offsets[-1] + f * (h + 2 * pad) * (w + 2 * pad)
    # level 0 here; every texel of the coarser levels is written by chain_reduce
    data = empty(total, wp.vec3)
    h, w = shapes[0]
    level0 = data.numpy()[: f * (h + 2 * pad) * (w + 2 * pad)].reshape(f, h + 2 * pad, w + 2 * pad, 3)
    _copy_rows(level0[:, pad : pad + h, pad : pad + w], env.data)
    for border in (np.s_[:, :pad], np.s_[:, pad + h :], np.s_[:, pad : pad + h, :pad], np.s_[:, pad : pad + h, pad + w :]):
        level0[border] = 0.0
    _, _, weight = weights.result() if weights is not None else level_weights(env.layout, f, env.height, env.width, pad)
    for l in range(1, len(shapes)):
        (h, w), (h2, w2) = shapes[l - 1], shapes[l]
        n = f * (h2 + 2 * pad)
        runtime.launch_split(chain_reduce, n, [data, weight, offsets[l - 1], w, h, offsets[l], w2, h2, pad], threads=_threads(n * (w2 + 2 * pad)))
    fill = make_fill(env.layout)
    borders_only = 0 if layouts.get(env.layout).disk else 1
    for base, (h, w) in zip(offsets, shapes):
        n = f * (h + 2 * pad)
        # (without invalid inner texels only the border is computed: its texels are the work)
        work = n * (w + 2 * pad) if not borders_only else f * 2 * pad * (h + w + 4 * pad)
        runtime.launch_split(fill, n, [data, weight, base, f, w, h, pad, borders_only], threads=_threads(work))
    return _chain(data, shapes, offsets, f, pad)


def chain_shape(layout: str, faces: int, h: int, w: int, pad=PAD):
    """The Chain that build_chain makes for a map of this shape, without its texels (an empty
    data array): what kernels that only need the levels' sizes (the resampling plan) take."""
    wp = runtime.warp()
    shapes, offsets = level_layout(faces, h, w, pad)
    return _chain(wp.zeros(0, dtype=wp.vec3, device="cpu"), shapes, offsets, faces, pad)


def _chain(data, shapes, offsets, faces, pad):
    wp = runtime.warp()
    from bake.kernels.chain import Chain

    ch = Chain()
    ch.data = data
    ch.offset = wp.array(np.array(offsets, np.int32), dtype=wp.int32, device="cpu")
    ch.width = wp.array(np.array([s[1] for s in shapes], np.int32), dtype=wp.int32, device="cpu")
    ch.height = wp.array(np.array([s[0] for s in shapes], np.int32), dtype=wp.int32, device="cpu")
    ch.levels = len(shapes)
    ch.faces = faces
    ch.pad = pad
    return ch


def _copy_rows(dst, src):
    """dst[...] = src for (faces, h, w, 3) arrays, in row bands on all cores (numpy releases
    the GIL while copying; each band is written by one thread, so the bits do not depend on
    the thread count)."""
    f, h = src.shape[:2]
    threads = min(runtime.thread_count(), max(1, src.size // SMALL_LAUNCH))
    if threads == 1:
        dst[...] = src
        return
    from concurrent.futures import ThreadPoolExecutor

    bands = [(i, h * k // threads, h * (k + 1) // threads) for i in range(f) for k in range(threads)]

    def copy(band):
        i, y0, y1 = band
        dst[i, y0:y1] = src[i, y0:y1]

    with ThreadPoolExecutor(max_workers=threads) as pool:
        list(pool.map(copy, bands))


def _threads(n):
    # A small level costs less than starting the thread pool: run it on this thread.
    return 1 if n < SMALL_LAUNCH else None
