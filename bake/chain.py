"""Build the padded, solid-angle-weighted mip chain of an EnvMap (kernels/chain.py's Chain).

Level l+1 averages 2x2 texels of level l weighted by their exact solid angles, so every level
keeps the map's integral over the sphere (odd sizes round up; a missing child weighs zero).
Each level is then padded by `pad` texels filled from across its seams (kernels.resample.
make_fill), which makes every bilinear tap seam-continuous.
"""

import numpy as np

from bake import runtime
from bake.envmap import EnvMap

PAD = 2


def mip_levels(data, omega, min_size=1):
    """[(data, omega)] from full size down to min_size (solid-angle-weighted 2x2 means)."""
    levels = [(data.astype(np.float64), omega)]
    while max(levels[-1][0].shape[1:3]) > min_size:
        d, o = levels[-1]
        f, h, w = o.shape
        h2, w2 = (h + 1) // 2, (w + 1) // 2
        dp = np.zeros((f, 2 * h2, 2 * w2, 3))
        op = np.zeros((f, 2 * h2, 2 * w2))
        dp[:, :h, :w] = d
        op[:, :h, :w] = o
        osum = op.reshape(f, h2, 2, w2, 2).sum(axis=(2, 4))
        dsum = (dp * op[..., None]).reshape(f, h2, 2, w2, 2, 3).sum(axis=(2, 4))
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(osum[..., None] > 0, dsum / np.where(osum > 0, osum, 1.0)[..., None], 0.0)
        levels.append((mean, osum))
    return levels


def build_chain(env: EnvMap, max_levels=None, pad=PAD):
    """Chain struct (with its backing arrays kept alive on it) for `env`."""
    wp = runtime.warp()
    from bake.kernels.chain import Chain
    from bake.kernels.resample import make_fill

    levels = mip_levels(env.data, env.solid_angles())
    if max_levels is not None:
        levels = levels[:max_levels]
    f = env.faces
    flat, valid, offsets, widths, heights = [], [], [], [], []
    total = 0
    for d, o in levels:
        h, w = o.shape[1:]
        padded = np.zeros((f, h + 2 * pad, w + 2 * pad, 3), np.float32)
        mask = np.zeros((f, h + 2 * pad, w + 2 * pad), np.float32)
        padded[:, pad : pad + h, pad : pad + w] = d
        mask[:, pad : pad + h, pad : pad + w] = o > 0
        offsets.append(total)
        widths.append(w)
        heights.append(h)
        total += padded[..., 0].size
        flat.append(padded.reshape(-1, 3))
        valid.append(mask.reshape(-1))
    data = wp.array(np.concatenate(flat), dtype=wp.vec3, device="cpu")
    vmask = wp.array(np.concatenate(valid), dtype=float, device="cpu")
    fill = make_fill(env.layout)
    for base, w, h in zip(offsets, widths, heights):
        n = f * (h + 2 * pad) * (w + 2 * pad)
        runtime.launch_split(fill, n, [data, vmask, base, f, w, h, pad])
    ch = Chain()
    ch.data = data
    ch.offset = wp.array(np.array(offsets, np.int32), dtype=wp.int32, device="cpu")
    ch.width = wp.array(np.array(widths, np.int32), dtype=wp.int32, device="cpu")
    ch.height = wp.array(np.array(heights, np.int32), dtype=wp.int32, device="cpu")
    ch.levels = len(levels)
    ch.faces = f
    ch.pad = pad
    return ch
