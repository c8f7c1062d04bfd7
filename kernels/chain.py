"""A source mip chain in any layout, and seam-continuous filtered lookups into it.

Every level of every face is stored with a border of `pad` texels on each side, filled with
the radiance that lies across the seam (bake/chain.py), so a bilinear tap never needs to know
about faces, wrap-around or poles: it only clamps into the padded rectangle.

Flat index of texel (x, y) of face f at level l, x in [-pad, w + pad):
    offset[l] + (f * (h + 2 pad) + y + pad) * (w + 2 pad) + x + pad
"""

import warp as wp


@wp.struct
class Chain:
    data: wp.array(dtype=wp.vec3)
    offset: wp.array(dtype=wp.int32)
    width: wp.array(dtype=wp.int32)
    height: wp.array(dtype=wp.int32)
    levels: int
    faces: int
    pad: int


@wp.func
def chain_bilinear(ch: Chain, level: int, face: int, u: float, v: float):
    w = ch.width[level]
    h = ch.height[level]
    p = ch.pad
    lo = -float(p)
    # Texel centres sit at (i + 0.5) / w. Clamp inside the padded rectangle.
    x = wp.clamp(u * float(w) - 0.5, lo, float(w - 1 + p))
    y = wp.clamp(v * float(h) - 0.5, lo, float(h - 1 + p))
    x0 = int(wp.floor(x))
    y0 = int(wp.floor(y))
    fx = x - float(x0)
    fy = y - float(y0)
    # The level's offsets are read once and the four taps addressed from one base index
    # (about 2x faster in the sampling loops than a full index computation per tap).
    row = w + 2 * p
    dx = wp.min(x0 + 1, w - 1 + p) - x0
    dy = (wp.min(y0 + 1, h - 1 + p) - y0) * row
    base = ch.offset[level] + (face * (h + 2 * p) + y0 + p) * row + x0 + p
    c00 = ch.data[base]
    c10 = ch.data[base + dx]
    c01 = ch.data[base + dy]
    c11 = ch.data[base + dy + dx]
    return (c00 * (1.0 - fx) + c10 * fx) * (1.0 - fy) + (c01 * (1.0 - fx) + c11 * fx) * fy


@wp.func
def chain_trilinear(ch: Chain, face: int, u: float, v: float, lod: float):
    lod = wp.clamp(lod, 0.0, float(ch.levels - 1))
    l0 = int(wp.floor(lod))
    t = lod - float(l0)
    c = chain_bilinear(ch, l0, face, u, v)
    if t > 0.0 and l0 + 1 < ch.levels:
        c = c * (1.0 - t) + chain_bilinear(ch, l0 + 1, face, u, v) * t
    return c
