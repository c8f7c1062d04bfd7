"""A source mip chain in any layout, and seam-continuous filtered lookups into it.

Every level of every face is stored with a border of `pad` texels on each side, filled with
the radiance that lies across the seam (bake/resample/chain.py), so a bilinear tap never needs to know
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


# ---------------------------------------------------------------------------- building a chain
# Used by bake/resample/chain.py: level 0 is copied into its padded rectangle, then each level is reduced
# from the one above it, then (kernels/resample.py make_fill) every level's border is filled.
# Each kernel writes each output texel from one thread only, so any thread count gives the same
# bits. `weight` holds each stored texel's solid angle (0 on borders and outside disks).


@wp.kernel(module="unique")
def chain_reduce(
    data: wp.array(dtype=wp.vec3),
    weight: wp.array(dtype=float),  # every stored texel's solid angle (bake.resample.chain.level_weights)
    base: int,  # level l: offset, width, height
    w: int,
    h: int,
    base2: int,  # level l + 1 (w2 = ceil(w / 2), h2 = ceil(h / 2))
    w2: int,
    h2: int,
    pad: int,
    offset: int,
):
    # One thread per padded row of level l+1 (a loop along the row spares per-texel index
    # divisions). An inner texel is the solid-angle-weighted mean of its 2x2 children at level
    # l, so every level keeps the map's integral over the sphere; border texels are written as
    # zero (filled afterwards). A child past an odd edge lies in level l's border, whose weight
    # is zero (and whose texels are still zero here), so every inner texel reads all four.
    r = wp.tid() + offset
    wp2 = w2 + 2 * pad
    hp2 = h2 + 2 * pad
    y = r % hp2 - pad
    f = r // hp2
    j2 = base2 + r * wp2
    row = w + 2 * pad
    if y < 0 or y >= h2:
        for xp in range(wp2):
            data[j2 + xp] = wp.vec3(0.0)
        return
    for xp in range(pad):
        data[j2 + xp] = wp.vec3(0.0)
        data[j2 + pad + w2 + xp] = wp.vec3(0.0)
    j = base + (f * (h + 2 * pad) + 2 * y + pad) * row + pad
    for x in range(w2):
        o0 = weight[j]
        o1 = weight[j + 1]
        o2 = weight[j + row]
        o3 = weight[j + row + 1]
        acc = o0 * data[j]
        acc += o1 * data[j + 1]
        acc += o2 * data[j + row]
        acc += o3 * data[j + row + 1]
        osum = o0 + o1 + o2 + o3
        if osum > 0.0:
            data[j2 + pad + x] = acc / osum
        else:
            data[j2 + pad + x] = wp.vec3(0.0)
        j += 2
