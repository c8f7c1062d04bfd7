"""The non-finite pixel policy: what ingest does with NaN, infinite or negative texels.

  error      (default) refuse the input, naming the count and the first texel
  zero       replace them with 0 and log the count
  neighbour  replace them with the mean of their finite neighbours, growing inwards, and log it

Procedural renderings pass the same check (`error`), so no source of any kind reaches a product
with a bad texel.
"""

import logging

import numpy as np

from bake.errors import NonFiniteError

log = logging.getLogger("bake.ingest")

NONFINITE_POLICIES = ("error", "zero", "neighbour")


# Values per block of the clean-input test: a block's min and max stay in the core's cache.
CHECK_BLOCK = 1 << 16


def all_clean(pixels):
    """True when every value is finite and >= 0 (-0.0 included), from one min/max pass per block:
    NaN propagates through min and max, +inf fails `max < inf`, -inf and negatives `min >= 0`.
    No mask is allocated: ~6 ms for a 2048x1024 RGB float32 map, against ~150 ms for the masks
    of the per-pixel test, which only a map that fails this one pays for."""
    flat = np.asarray(pixels).reshape(-1)
    if flat.dtype.kind != "f":
        return bool(flat.size == 0 or flat.min() >= 0)
    for s in range(0, flat.size, CHECK_BLOCK):
        block = flat[s : s + CHECK_BLOCK]
        if not (block.min() >= 0 and block.max() < np.inf):
            return False
    return True


def apply_policy(pixels, policy, where):
    """Apply the non-finite/negative pixel policy; return (pixels, number of pixels changed)."""
    if all_clean(pixels):
        return pixels, 0
    bad = ~np.isfinite(pixels).all(axis=2) | (pixels < 0).any(axis=2)
    count = int(bad.sum())
    if count == 0:
        return pixels, 0
    if policy == "error":
        y, x = map(int, np.argwhere(bad)[0])
        raise NonFiniteError(
            where,
            f"{count} pixel(s) are NaN, infinite or negative, first at x={x} y={y} value={pixels[y, x].tolist()} "
            "(expected finite non-negative radiance; --nonfinite zero|neighbour replaces them)",
        )
    out = pixels.copy()
    if policy == "zero":
        out[bad] = 0.0
    else:  # neighbour: mean of the good pixels among the 8 neighbours, growing inwards
        good = ~bad
        out[bad] = 0.0
        remaining = bad.copy()
        for _ in range(max(pixels.shape[:2])):
            if not remaining.any():
                break
            acc = np.zeros_like(out)
            cnt = np.zeros(out.shape[:2])
            padded = np.pad(out * good[..., None], ((1, 1), (1, 1), (0, 0)))
            gpad = np.pad(good.astype(np.float64), 1)
            h, w = good.shape
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    if dy or dx:
                        acc += padded[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]
                        cnt += gpad[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w]
            fix = remaining & (cnt > 0)
            out[fix] = acc[fix] / cnt[fix][:, None]
            good = good | fix
            remaining = remaining & ~fix
        out[remaining] = 0.0
    log.warning("%s: replaced %d non-finite or negative pixel(s) (policy %s)", where, count, policy)
    return out, count
