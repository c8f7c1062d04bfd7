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


@lru_cache(maxsize=8)
def texel_weights(layout: str, h: int, w: int):
    """Exact texel solid angles of a layout as a float32 numpy array (faces * h * w), kept in
    memory and on disk (bake/resample/store.py): they depend on the shape only, and computing them
    costs as much as a small conversion. Read-only: it is shared."""
    n = layouts.get(layout).faces * h * w

    def compute():
        return {"omega": np.ascontiguousarray(layouts.get(layout).texel_solid_angle(h, w).reshape(-1), np.float32)}

    got = plan_store.fetch(("texel_weights", layout, h, w), n, {"omega": (np.float32, (n,))}, compute)
    return _read_only(got["omega"])


def _read_only(a):
    a.setflags(write=False)
    return a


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
    read-only float32 numpy array, kept in memory and on disk (bake/resample/store.py).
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
    return shapes, offsets, _read_only(got["weight"])


def build_chain(env: EnvMap, max_levels=None, pad=PAD, weights=None, arrays=runtime.WARP):
    """Chain struct (with its backing arrays kept alive on it) for `env`.

    Level 0 is copied into its padded rectangle (numpy), each coarser level reduced from the
    one above it by a warp kernel on all cores (solid-angle-weighted 2x2 means in float32, with
    the cached `level_weights`; float64 twin: tests/reference mip_chain), then every level's
    border filled from across its seams. `weights`: a future of level_weights for this shape
    (being computed elsewhere while level 0 is copied), else they are got here. `arrays`: the
    array set (bake.runtime.WARP / NUMPY): warp's (a warp Chain, for any warp kernel) or numpy's
    (a bake.native.Struct, launched without importing warp where the kernels are recorded).
    """
    chain_reduce = arrays.kernels("bake.kernels.chain", "chain_reduce")
    fill = arrays.kernels("bake.kernels.resample", "make_fill", env.layout)
    f = env.faces
    shapes, offsets = level_layout(f, env.height, env.width, pad)
    if max_levels is not None:
        shapes, offsets = shapes[:max_levels], offsets[:max_levels]
    h, w = shapes[-1]
    total = offsets[-1] + f * (h + 2 * pad) * (w + 2 * pad)
    # level 0 here; every texel of the coarser levels is written by chain_reduce
    data = arrays.empty(total, "vec3")
    h, w = shapes[0]
    level0 = arrays.numpy(data)[: f * (h + 2 * pad) * (w + 2 * pad)].reshape(f, h + 2 * pad, w + 2 * pad, 3)
    _copy_rows(level0[:, pad : pad + h, pad : pad + w], env.data)
    for border in (np.s_[:, :pad], np.s_[:, pad + h :], np.s_[:, pad : pad + h, :pad], np.s_[:, pad : pad + h, pad + w :]):
        level0[border] = 0.0
    _, _, weight = weights.result() if weights is not None else level_weights(env.layout, f, env.height, env.width, pad)
    weight = arrays.view(weight, "float32")
    for l in range(1, len(shapes)):
        (h, w), (h2, w2) = shapes[l - 1], shapes[l]
        n = f * (h2 + 2 * pad)
        runtime.launch_split(chain_reduce, n, [data, weight, offsets[l - 1], w, h, offsets[l], w2, h2, pad], threads=_threads(n * (w2 + 2 * pad)))
    borders_only = 0 if layouts.get(env.layout).disk else 1
    for base, (h, w) in zip(offsets, shapes):
        n = f * (h + 2 * pad)
        # (without invalid inner texels only the border is computed: its texels are the work)
        work = n * (w + 2 * pad) if not borders_only else f * 2 * pad * (h + w + 4 * pad)
        runtime.launch_split(fill, n, [data, weight, base, f, w, h, pad, borders_only], threads=_threads(work))
    return _chain(data, shapes, offsets, f, pad, arrays)


def chain_shape(layout: str, faces: int, h: int, w: int, pad=PAD, arrays=runtime.WARP):
    """The Chain that build_chain makes for a map of this shape, without its texels (an empty
    data array): what kernels that only need the levels' sizes (the resampling plan) take."""
    shapes, offsets = level_layout(faces, h, w, pad)
    return _chain(arrays.empty(0, "vec3"), shapes, offsets, faces, pad, arrays)


def _chain(data, shapes, offsets, faces, pad, arrays=runtime.WARP):
    i32 = lambda v: arrays.view(np.array(v, np.int32), "int32")  # noqa: E731
    return arrays.struct(("bake.kernels.chain", "Chain"), data=data, offset=i32(offsets),
                         width=i32([s[1] for s in shapes]), height=i32([s[0] for s in shapes]),
                         levels=len(shapes), faces=faces, pad=pad)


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
