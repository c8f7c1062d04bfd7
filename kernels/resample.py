"""One generic resampling kernel, specialised per (source, destination) layout pair.

Each destination texel is filtered over its footprint, the image of its square in the source.
The work is split in two: a plan (`plan`: which taps each texel reads) that depends on the
two layouts' shapes only, and `apply`, which reads the chain through the plan. Conversions
between the same shapes build the plan once (bake/resample/__init__.py keeps it in memory and on disk).

Fast path (nearly every texel). The plan maps the destination's texel-corner grid to source
coordinates, a corner row at a time into two scratch rows per band of destination rows (one
mapping per texel, shared by four texels, plus one row per band). From its four corners a texel's
footprint is a parallelogram with centre p and edges a, b (source texels); it is used when the
four corners lie on one source face and the area spanned at each corner agrees with the ratio of
the two layouts' densities at the centre (a grid across a wrap, a fold or a pole does not). The
box over the footprint has covariance (a a^T + b b^T) / 12. One bilinear read at level l already
spreads the source texel's own box and the tent, 4^l (1/12 + 1/6) = 3 4^l / 12 per axis, so the
taps only need to add the rest: along each principal axis i of the footprint (eigenvalues lam_i
of a a^T + b b^T) the taps cover a segment of length m_i = sqrt(max(lam_i - 3 4^l, 0)), at most
one read texel apart (TAP_DENSITY; bilinear tents one texel apart already sum to a plateau, and
half-texel spacing, 1.6x the taps on a lat-long's polar cube faces, left the bench's error
unchanged to 4 digits):

    L_dst = (1 / (n1 n2)) sum_jk L_src(p + o_j e1 + o_k e2, l),   n_i = ceil(m_i / 2^l)

so the effective filter has the footprint box's second moments (variance matching). A footprint
within sqrt(3) source texels is therefore one bilinear tap; a larger or anisotropic one (lat-long
poles, sphere-map rim) a short line or grid of taps along its axes. The level l is the finest one
with density sqrt(lam_1) <= n_max 2^l (the mip chain absorbs larger footprints).

The corner test costs no per-corner products: with the twist e = c00 + c11 - c10 - c01 the four
corners' edge products are exactly A -+ P -+ Q (A = a x b, P = a x e / 2, Q = e x b / 2), so their
extremes are |A| -+ (|P| + |Q|). Where the source mapping depends on a direction only up to scale
(lat-long: two atan2 of ratios), the corners are mapped as unnormalised rays (layouts FAST "to_ray" /
"from_ray"); the source density in the test may be a cheaper variant (FAST "density").

Exact path (texels across source seams and wraps, at poles and disk rims, and the refinement).
n x n sub-samples spread over the texel, each mapped exactly and read bilinearly from the chain:

    L_dst(texel) = sum_k w_k L_src(d_k, lod_k) / sum_k w_k,   w_k = d(omega)/(du dv) at sub-sample k

n grows with the footprint ratio, n = ceil(density * sqrt(omega_dst / omega_src)) up to n_max;
past n_max the mip level takes over, lod_k = 1/2 log2(omega_k / omega_src(d_k)) + log2(density).
Away from the refinement the grid shrinks to the same variance-matched box (by
beta = sqrt(1 - 3 omega_src / omega_dst)). With the full box and a spacing of half a texel the
tent weights the sub-samples give each source texel sum to nearly the same for every texel, so
the conversion keeps the sphere's integral: texels that carry a large share of the sphere's
power (a sun), and the ring of texels whose reads reach the same source texels, are computed
again this way at a higher density (bake/resample/__init__.py), so the sun's power is summed by tiling
box filters only (the mean radiance changes by < 0.1%) while everything else keeps the sharper
variance-matched filter.

Also the border fill of a padded chain level (`make_fill`) and plain per-direction lookups.

What the fast path is closest to: an elliptical-weighted-average footprint filter (EWA: Greene &
Heckbert 1986; Heckbert 1989) approximated the way Feline does it (McCormack et al. 1999): a few
trilinear probes along the footprint's major axis on a mip level chosen by its minor axis, here
with a box (not a Gaussian) footprint, the parallelogram from the texel's four mapped corners
instead of the Jacobian at its centre, and the probes' count and spacing from variance matching.
The exact path is a supersampled box filter on the sphere, weighted by solid angle.

References:
  N. Greene, P. Heckbert, "Creating Raster Omnimax Images from Multiple Perspective Views Using
    the Elliptical Weighted Average Filter", IEEE CG&A 6(6), 1986.
  P. Heckbert, "Fundamentals of Texture Mapping and Image Warping", MSc thesis, UC Berkeley, 1989.
  J. McCormack, R. Perry, K. Farkas, N. Jouppi, "Feline: Fast Elliptical Lines for Anisotropic
    Texture Mapping", SIGGRAPH 1999.
"""

import warp as wp

from .chain import Chain, chain_bilinear, chain_trilinear
from .layouts import FAST, FUNCS

_cache = {}

# What one read spreads, as a box variance times 12 in its level's texels: the source texel's own
# box (1/12) and the bilinear tent (1/6) make 1/4, i.e. 3 / 12.
READ_VAR = wp.constant(3.0)
# The corner grid stands for a texel's footprint when the area spanned at each of its four
# corners agrees with the densities' area ratio within this factor.
AREA_TOL = wp.constant(1.25)
CORNER_NUDGE = wp.constant(1.0e-3)
TAP_DENSITY = wp.constant(1.0)


# A texel's taps packed in one int32 by plan(): source face (3 bits), taps along each axis
# (8 bits each, so at most CODE_MAX_TAPS; a footprint that needs more goes the exact path),
# level l0 (5 bits) and whether level l0 + 1 is blended in (1 bit).
CODE_MAX_TAPS = wp.constant(255)
# pack_code(face, 1, 1, 0, 0) without its face: the code of every one-tap texel (bake/resample/__init__.py
# tells those from the others on the host by it).
ONE_TAP = (1 << 3) | (1 << 11)


@wp.func
def pack_code(face: int, n1: int, n2: int, l0: int, two: int):
    return face | (n1 << 3) | (n2 << 11) | (l0 << 19) | (two << 24)


@wp.func
def tap_inside(data: wp.array(dtype=wp.vec3), base: int, row: int, w: int, h: int, p: int, u: float, v: float):
    """chain_bilinear at one level with its addressing hoisted (base indexes texel (-p, -p) of
    the face at that level, row = w + 2 p), for a read known to lie within p - 1 texels of the
    face (the fast path checks that first): its four texels are then inside the padded
    rectangle without clamping."""
    x = u * float(w) - 0.5
    y = v * float(h) - 0.5
    xf = wp.floor(x)
    yf = wp.floor(y)
    fx = x - xf
    fy = y - yf
    i = base + (int(yf) + p) * row + int(xf) + p
    gx = 1.0 - fx
    gy = 1.0 - fy
    return (data[i] * gx + data[i + 1] * fx) * gy + (data[i + row] * gx + data[i + row + 1] * fx) * fy


def _memo(key, build):
    if key not in _cache:
        _cache[key] = build()
    return _cache[key]


def make_resample(src: str, dst: str):
    """(plan, apply, ring) kernels for one (source, destination) layout pair.

    `plan` maps the destination's texel corners to source coordinates (`corner_row`, a row at
    a time) and turns each texel's four corners into its fast-path taps (a packed code, the
    first tap and the steps between taps), or marks it for the exact path where the corners do
    not describe a small parallelogram inside one source face; `apply` reads the chain through
    those taps, or maps each sub-sample exactly (`exact`, also used for the hot-texel
    refinement). The plan depends on the two layouts' shapes only, so it serves every
    conversion between the same shapes (bake/resample/__init__.py keeps it). `ring` finds the texels
    around hot ones for the refinement.
    """

    def build():
        src_from_dir = FAST.get(src, {}).get("from_dir", FUNCS[src][1])
        src_density = FUNCS[src][2]
        dst_to_dir = FAST.get(dst, {}).get("to_dir", FUNCS[dst][0])
        src_density_fast = FAST.get(src, {}).get("density", src_density)
        # the corner grid and the exact path's sub-samples need no unit directions where the
        # source mapping is scale-free
        corner_to_dir, corner_from_dir = dst_to_dir, src_from_dir
        if "from_ray" in FAST.get(src, {}) and "to_ray" in FAST.get(dst, {}):
            corner_to_dir, corner_from_dir = FAST[dst]["to_ray"], FAST[src]["from_ray"]
        dst_from_dir, dst_density, dst_inside = FUNCS[dst][1], FUNCS[dst][2], FUNCS[dst][3]

        @wp.func
        def exact(
            chain: Chain,
            src_texels: float,
            w: int,
            h: int,
            density: float,
            n_max: int,
            narrow: int,
            x: int,
            y: int,
            f: int,
        ):
            # The n x n sub-sample grid over the texel, every sub-sample mapped exactly. With
            # `narrow` the grid shrinks to the variance-matched box (see the module docstring).
            texels = float(w * h)
            sw = float(chain.width[0])
            sh = float(chain.height[0])
            uc = (float(x) + 0.5) / float(w)
            vc = (float(y) + 0.5) / float(h)
            n = n_max
            beta = float(1.0)
            if dst_inside(f, uc, vc) > 0.0:
                fuv = corner_from_dir(corner_to_dir(f, uc, vc))
                ratio = dst_density(f, uc, vc) / texels / wp.max(src_density_fast(int(fuv[0]), fuv[1], fuv[2]) / src_texels, 1.0e-30)
                if narrow != 0:
                    beta = wp.sqrt(wp.max(1.0 - READ_VAR / ratio, 0.0))
                # Where the map is anisotropic (sphere-map rim, lat-long poles) the footprint is
                # a long ellipse: count sub-samples along its major axis, from the Jacobian of
                # destination -> source texel coordinates (quarter-texel differences).
                stretch = wp.sqrt(ratio)
                du = corner_from_dir(corner_to_dir(f, uc + 0.25 / float(w), vc))
                dv = corner_from_dir(corner_to_dir(f, uc, vc + 0.25 / float(h)))
                if int(du[0]) == int(fuv[0]) and int(dv[0]) == int(fuv[0]):
                    j00 = (du[1] - fuv[1]) * sw * 4.0
                    j10 = (du[2] - fuv[2]) * sh * 4.0
                    j01 = (dv[1] - fuv[1]) * sw * 4.0
                    j11 = (dv[2] - fuv[2]) * sh * 4.0
                    if wp.abs(j00) < 0.5 * sw and wp.abs(j01) < 0.5 * sw:  # not across a wrap
                        g00 = j00 * j00 + j10 * j10  # J^T J
                        g01 = j00 * j01 + j10 * j11
                        g11 = j01 * j01 + j11 * j11
                        big = 0.5 * (g00 + g11) + wp.sqrt(0.25 * (g00 - g11) * (g00 - g11) + g01 * g01)
                        # An isotropic n x n grid that resolves the major axis costs (major /
                        # minor) times the area's count: allow at most 4x, and let the mip level
                        # (a coarser read) absorb anisotropy beyond that.
                        stretch = wp.clamp(wp.sqrt(big), stretch, 2.0 * stretch)
                n = wp.clamp(int(wp.ceil(density * stretch * beta)), 1, n_max)
            else:
                n = wp.clamp(int(density) * 2, 1, n_max)  # centre outside a disk: find the covered part
            inv_sub = beta * beta / (texels * float(n * n))
            bias = wp.log2(density)
            # float64 sums: up to n_max^2 terms per texel
            acc = wp.vec3d(0.0)
            wsum = wp.float64(0.0)
            for sy in range(n):
                for sx in range(n):
                    u = (float(x) + 0.5 + beta * ((float(sx) + 0.5) / float(n) - 0.5)) / float(w)
                    v = (float(y) + 0.5 + beta * ((float(sy) + 0.5) / float(n) - 0.5)) / float(h)
                    if dst_inside(f, u, v) > 0.0:
                        wt = dst_density(f, u, v)
                        fuv = corner_from_dir(corner_to_dir(f, u, v))
                        sf = int(fuv[0])
                        omega_src = wp.max(src_density_fast(sf, fuv[1], fuv[2]) / src_texels, 1.0e-30)
                        lod = 0.5 * wp.log2(wp.max(wt * inv_sub / omega_src, 1.0e-30)) + bias
                        c = wt * chain_trilinear(chain, sf, fuv[1], fuv[2], lod)
                        acc += wp.vec3d(wp.float64(c[0]), wp.float64(c[1]), wp.float64(c[2]))
                        wsum += wp.float64(wt)
            if wsum > wp.float64(0.0):
                m = acc / wsum
                return wp.vec3(float(m[0]), float(m[1]), float(m[2]))
            # Outside the destination's domain (corners of a disk layout): continue the
            # mapping from the texel centre so bilinear filtering at the rim reads no black.
            fuv = corner_from_dir(corner_to_dir(f, uc, vc))
            return chain_bilinear(chain, 0, int(fuv[0]), fuv[1], fuv[2])

        @wp.func
        def corner_row(f: int, cy: int, w: int, h: int, out: wp.array(dtype=wp.vec3), base: int):
            # Row cy of face f's (h + 1) x (w + 1) texel-corner grid: the source (face, u, v) of
            # every corner, face -1 where the corner is outside a disk, at out[base + cx]. Each
            # corner is taken CORNER_NUDGE texel towards the face's centre so that none lies
            # exactly on a direction where the source mapping is singular (a lat-long pole, whose
            # azimuth is arbitrary); that moves the footprint by a negligible 1e-3 texel.
            v = (float(cy) + wp.where(2 * cy < h, CORNER_NUDGE, -CORNER_NUDGE)) / float(h)
            for cx in range(w + 1):
                u = (float(cx) + wp.where(2 * cx < w, CORNER_NUDGE, -CORNER_NUDGE)) / float(w)
                fuv = corner_from_dir(corner_to_dir(f, u, v))
                if dst_inside(f, u, v) <= 0.0:
                    fuv = wp.vec3(-1.0, fuv[1], fuv[2])
                out[base + cx] = fuv

        @wp.func
        def plan_row(
            chain: Chain,
            corners: wp.array(dtype=wp.vec3),
            top: int,  # where the row's upper and lower corner rows start in `corners`
            bot: int,
            r: int,  # destination row (face * h + y)
            f: int,
            w: int,
            h: int,
            vc: float,
            area_scale: float,
            sw: float,
            sh: float,
            isw: float,
            ish: float,
            rx0: float,
            ry0: float,
            pad: int,
            density: float,
            n_max: int,
            code: wp.array(dtype=wp.int32),
            start: wp.array(dtype=wp.vec2),
            steps: wp.array(dtype=wp.vec4),
            blend: wp.array(dtype=float),
        ):
            # The plan of one destination row from its two corner rows (see `plan`).
            for x in range(w):
                i = r * w + x
                c00 = corners[top + x]
                c10 = corners[top + x + 1]
                c01 = corners[bot + x]
                c11 = corners[bot + x + 1]
                sf = int(c00[0])
                ok = sf >= 0 and int(c10[0]) == sf and int(c01[0]) == sf and int(c11[0]) == sf
                # The footprint as a parallelogram in source texels: centre p, edges a (along
                # destination x) and b (along y).
                px = 0.25 * (c00[1] + c10[1] + c01[1] + c11[1])
                py = 0.25 * (c00[2] + c10[2] + c01[2] + c11[2])
                ax = 0.5 * (c10[1] - c00[1] + c11[1] - c01[1]) * sw
                ay = 0.5 * (c10[2] - c00[2] + c11[2] - c01[2]) * sh
                bx = 0.5 * (c01[1] - c00[1] + c11[1] - c10[1]) * sw
                by = 0.5 * (c01[2] - c00[2] + c11[2] - c10[2]) * sh
                if ok:
                    uc = (float(x) + 0.5) / float(w)
                    # The area in source texels from the two densities at the centre. Each corner
                    # of a near-parallelogram spans the same area (edge x edge at that corner);
                    # a corner grid across a wrap, a fold or a pole does not.
                    dd = dst_density(f, uc, vc) * area_scale
                    sd = src_density_fast(sf, px, py)
                    # With the twist e = c00 + c11 - c10 - c01, the corners' edge products are
                    # A -+ P -+ Q (A = a x b, P = a x e / 2, Q = e x b / 2): their extremes, signed
                    # like A, are |A| -+ (|P| + |Q|).
                    ex = (c00[1] + c11[1] - c10[1] - c01[1]) * sw
                    ey = (c00[2] + c11[2] - c10[2] - c01[2]) * sh
                    area = wp.abs(ax * by - ay * bx)
                    twist = 0.5 * (wp.abs(ax * ey - ay * ex) + wp.abs(ex * by - ey * bx))
                    ok = (area - twist) * sd > dd * (1.0 / AREA_TOL) and (area + twist) * sd < dd * AREA_TOL
                cd = int(-1)
                if ok:
                    # Covariance of the footprint's box, times 12: sum of a a^T and b b^T.
                    g00 = ax * ax + bx * bx
                    g01 = ax * ay + bx * by
                    g11 = ay * ay + by * by
                    half = 0.5 * (g00 + g11)
                    disc = wp.sqrt(wp.max(half * half - (g00 * g11 - g01 * g01), 0.0))
                    lam1 = half + disc
                    lam2 = wp.max(half - disc, 0.0)
                    if lam1 <= READ_VAR:
                        # The reads' own spread already covers the footprint: one bilinear tap.
                        if px > -rx0 and px < 1.0 + rx0 and py > -ry0 and py < 1.0 + ry0:
                            cd = pack_code(sf, 1, 1, 0, 0)
                            start[i] = wp.vec2(px, py)
                    else:
                        e1x = float(1.0)
                        e1y = float(0.0)
                        if wp.abs(g01) > 1.0e-12 * lam1:
                            e1x = lam1 - g11
                            e1y = g01
                            inv = 1.0 / wp.sqrt(e1x * e1x + e1y * e1y)
                            e1x = e1x * inv
                            e1y = e1y * inv
                        elif g11 > g00:
                            e1x = 0.0
                            e1y = 1.0
                        s1 = wp.sqrt(lam1)
                        # The finest level that keeps at most n_max taps along the major axis, and
                        # what its reads already spread (their tent and the texels' own boxes):
                        # READ_VAR 4^l0 (1 + 3 t) source texels^2 (box variance times 12) for trilinear
                        # weight t between levels l0 and l0 + 1.
                        lod = float(0.0)
                        scale = float(1.0)
                        rv = READ_VAR
                        l0 = int(0)
                        if density * s1 > float(n_max):
                            # (no coarser than the chain's last level, which the reads then use)
                            lod = wp.min(wp.log2(density * s1 / float(n_max)), float(chain.levels - 1))
                            l0 = int(lod)
                            scale = wp.pow(2.0, lod)
                            rv = READ_VAR * wp.pow(4.0, float(l0)) * (1.0 + 3.0 * (lod - float(l0)))
                        m1 = wp.sqrt(wp.max(lam1 - rv, 0.0))
                        m2 = wp.sqrt(wp.max(lam2 - rv, 0.0))
                        n1 = wp.max(1, int(wp.ceil(TAP_DENSITY * m1 / scale)))
                        n2 = wp.max(1, int(wp.ceil(TAP_DENSITY * m2 / scale)))
                        # the taps and their tents must stay inside the padded face at level l0
                        lw = rx0
                        lh = ry0
                        if l0 > 0:
                            lw = float(pad - 1) / float(chain.width[l0])
                            lh = float(pad - 1) / float(chain.height[l0])
                        hx = 0.5 * (wp.abs(e1x) * m1 + wp.abs(e1y) * m2) * isw
                        hy = 0.5 * (wp.abs(e1y) * m1 + wp.abs(e1x) * m2) * ish
                        inside = px - hx > -lw and px + hx < 1.0 + lw and py - hy > -lh and py + hy < 1.0 + lh
                        if inside and n1 <= CODE_MAX_TAPS and n2 <= CODE_MAX_TAPS:
                            if n1 * n2 == 1 and l0 == 0 and lod == 0.0:
                                cd = pack_code(sf, 1, 1, 0, 0)
                                start[i] = wp.vec2(px, py)
                            else:
                                # chain_trilinear's level pair (level 0 alone for nearly every texel)
                                tt = float(0.0)
                                two = int(0)
                                if lod > 0.0:
                                    # lod is already capped at the last level, and l0 = floor(lod)
                                    tt = lod - float(l0)
                                    if tt > 0.0 and l0 + 1 < chain.levels:
                                        two = 1
                                # tap (j, q) at p + (j - (n1 - 1) / 2) d1 + (q - (n2 - 1) / 2) d2, in (u, v)
                                s1u = m1 / float(n1)
                                s2u = m2 / float(n2)
                                d1x = e1x * s1u * isw
                                d1y = e1y * s1u * ish
                                d2x = -e1y * s2u * isw
                                d2y = e1x * s2u * ish
                                h1 = 0.5 * float(n1 - 1)
                                h2 = 0.5 * float(n2 - 1)
                                cd = pack_code(sf, n1, n2, l0, two)
                                start[i] = wp.vec2(px - h1 * d1x - h2 * d2x, py - h1 * d1y - h2 * d2y)
                                steps[i] = wp.vec4(d1x, d1y, d2x, d2y)
                                blend[i] = tt
                code[i] = cd

        @wp.kernel(module="unique")
        def plan(
            chain: Chain,  # the source chain's shape (its data is not read)
            scratch: wp.array(dtype=wp.vec3),  # two corner rows per band: bands * 2 * (w + 1)
            src_texels: float,  # level-0 texels per unit (u, v) area of one source face: w * h
            w: int,
            h: int,
            density: float,  # sub-samples per source texel side (2: half-texel spacing)
            n_max: int,
            band: int,  # destination rows per thread
            code: wp.array(dtype=wp.int32),  # per texel: -1 (exact path) or the taps' pack_code
            start: wp.array(dtype=wp.vec2),  # the first tap (u, v)
            steps: wp.array(dtype=wp.vec4),  # steps between taps along e1 and e2 (multi-tap only)
            blend: wp.array(dtype=float),  # weight of level l0 + 1 (multi-tap only)
            offset: int,
        ):
            # One thread per band of destination rows of one face: the fast path's footprint
            # test and its taps, for `apply`. The texel corners are mapped a row at a time into
            # the band's two scratch rows (each corner once, and one row more per band), so the
            # corner grid never goes through memory. Everything here depends on the two
            # layouts' shapes only, never on radiance.
            bnd = wp.tid() + offset
            bands = (h + band - 1) // band
            f = bnd // bands
            y0 = (bnd % bands) * band
            y1 = wp.min(y0 + band, h)
            sbase = bnd * 2 * (w + 1)
            corner_row(f, y0, w, h, scratch, sbase)
            texels = float(w * h)
            area_scale = src_texels / texels
            sw = float(chain.width[0])
            sh = float(chain.height[0])
            isw = 1.0 / sw
            ish = 1.0 / sh
            rx0 = float(chain.pad - 1) / sw
            ry0 = float(chain.pad - 1) / sh
            pad = chain.pad
            for y in range(y0, y1):
                top = sbase + ((y - y0) % 2) * (w + 1)
                bot = sbase + ((y - y0 + 1) % 2) * (w + 1)
                corner_row(f, y + 1, w, h, scratch, bot)
                r = f * h + y
                vc = (float(y) + 0.5) / float(h)
                plan_row(chain, scratch, top, bot, r, f, w, h, vc, area_scale, sw, sh, isw, ish, rx0, ry0, pad, density, n_max, code, start, steps, blend)

        @wp.kernel(module="unique")
        def apply(
            chain: Chain,
            src_texels: float,  # level-0 texels per unit (u, v) area of one source face: w * h
            w: int,
            h: int,
            density: float,
            n_max: int,
            code: wp.array(dtype=wp.int32),  # plan()
            start: wp.array(dtype=wp.vec2),  # one-tap texels: the tap; others: (their row in side_a / side_b, 0)
            side_a: wp.array(dtype=wp.vec4),  # per texel of several taps: first tap (u, v), step along e1
            side_b: wp.array(dtype=wp.vec4),  # step along e2, weight of level l0 + 1, 0
            todo: wp.array(dtype=wp.int32),  # texels to compute exactly, with the full box (refinement)
            omega: wp.array(dtype=float),  # destination texel solid angles
            out: wp.array(dtype=wp.vec3),
            row_power: wp.array(dtype=wp.float64),  # per row: the sum of omega |r + g + b| (main pass only)
            row_max: wp.array(dtype=float),  # per row: the largest texel's omega |r + g + b|
            offset: int,
        ):
            if todo.shape[0] > 0:
                i = todo[wp.tid() + offset]
                out[i] = exact(chain, src_texels, w, h, density, n_max, 0, i % w, (i // w) % h, i // (w * h))
                return
            # One thread per destination row.
            r = wp.tid() + offset
            psum = wp.float64(0.0)
            pmax = float(0.0)
            # level-0 addressing, hoisted out of the taps
            pad = chain.pad
            w0 = chain.width[0]
            h0 = chain.height[0]
            row0 = w0 + 2 * pad
            fs0 = (h0 + 2 * pad) * row0
            off0 = chain.offset[0]
            for x in range(w):
                i = r * w + x
                cd = code[i]
                c = wp.vec3(0.0)
                if cd < 0:
                    c = exact(chain, src_texels, w, h, density, n_max, 1, x, r % h, r // h)
                else:
                    sf = cd & 7
                    t0 = start[i]
                    if cd == pack_code(sf, 1, 1, 0, 0):
                        c = tap_inside(chain.data, off0 + sf * fs0, row0, w0, h0, pad, t0[0], t0[1])
                    else:
                        n1 = (cd >> 3) & CODE_MAX_TAPS
                        n2 = (cd >> 11) & CODE_MAX_TAPS
                        l0 = (cd >> 19) & 31
                        two = (cd >> 24) & 1
                        k = int(t0[0])
                        sa = side_a[k]
                        t1 = side_b[k]
                        tt = t1[2]
                        wa = chain.width[l0]
                        ha = chain.height[l0]
                        ba = chain.offset[l0] + sf * (ha + 2 * pad) * (wa + 2 * pad)
                        lb = wp.min(l0 + 1, chain.levels - 1)
                        wb = chain.width[lb]
                        hb = chain.height[lb]
                        bb = chain.offset[lb] + sf * (hb + 2 * pad) * (wb + 2 * pad)
                        acc = wp.vec3(0.0)
                        for j in range(n1):
                            tx = sa[0] + float(j) * sa[2]
                            ty = sa[1] + float(j) * sa[3]
                            for q in range(n2):
                                # inside level l0's padding by plan's test, and so inside the
                                # coarser level's too
                                ct = tap_inside(chain.data, ba, wa + 2 * pad, wa, ha, pad, tx, ty)
                                if two != 0:
                                    ct = ct * (1.0 - tt) + tap_inside(chain.data, bb, wb + 2 * pad, wb, hb, pad, tx, ty) * tt
                                acc += ct
                                tx += t1[0]
                                ty += t1[1]
                        c = acc / float(n1 * n2)
                out[i] = c
                pw = omega[i] * (wp.abs(c[0]) + wp.abs(c[1]) + wp.abs(c[2]))
                psum += wp.float64(pw)
                pmax = wp.max(pmax, pw)
            row_power[r] = psum
            row_max[r] = pmax

        @wp.kernel(module="unique")
        def ring(
            hot: wp.array(dtype=wp.int32),
            src_texels: float,
            w: int,
            h: int,
            k_max: int,
            near: wp.array(dtype=wp.int32),  # (hot count * (2 k_max + 1)^2) texel indices or -1
            offset: int,
        ):
            # The texels around a hot texel whose reads can reach the source texels under it:
            # its neighbours within k texels, k = 1 + 2 / s (s source texels per texel side: one
            # footprint plus two read tents), stepping across seams through the continued mapping.
            t = wp.tid() + offset
            i = hot[t]
            x = i % w
            y = (i // w) % h
            f = i // (w * h)
            uc = (float(x) + 0.5) / float(w)
            vc = (float(y) + 0.5) / float(h)
            fuv = src_from_dir(dst_to_dir(f, uc, vc))
            ratio = dst_density(f, uc, vc) / float(w * h) / wp.max(src_density(int(fuv[0]), fuv[1], fuv[2]) / src_texels, 1.0e-30)
            k = wp.clamp(int(wp.ceil(1.0 + 2.0 / wp.sqrt(wp.max(ratio, 1.0e-6)))), 1, k_max)
            side = 2 * k_max + 1
            for dy in range(-k_max, k_max + 1):
                for dx in range(-k_max, k_max + 1):
                    j = t * side * side + (dy + k_max) * side + dx + k_max
                    near[j] = -1
                    if wp.abs(dx) <= k and wp.abs(dy) <= k:
                        q = dst_from_dir(dst_to_dir(f, (float(x + dx) + 0.5) / float(w), (float(y + dy) + 0.5) / float(h)))
                        qx = wp.clamp(int(q[1] * float(w)), 0, w - 1)
                        qy = wp.clamp(int(q[2] * float(h)), 0, h - 1)
                        near[j] = (int(q[0]) * h + qy) * w + qx

        return plan, apply, ring

    return _memo(("resample", src, dst), build)


def make_fill(layout: str):
    """Fill a padded level's border and its invalid texels (zero solid angle) in place.

    Each such texel takes the radiance at its (continued) direction, read bilinearly from the
    valid texels of the same level only, so no tap ever reads a texel that is itself unfilled.
    """

    def build():
        to_dir, from_dir = FUNCS[layout][0], FUNCS[layout][1]

        @wp.kernel(module="unique")
        def fill(
            data: wp.array(dtype=wp.vec3),
            weight: wp.array(dtype=float),  # texel solid angles (bake.resample.chain.level_weights): > 0 where valid
            base: int,
            faces: int,
            w: int,
            h: int,
            pad: int,
            borders_only: int,
            offset: int,
        ):
            # One thread per padded row (faces * (h + 2 pad) rows).
            r = wp.tid() + offset
            wp_ = w + 2 * pad
            hp = h + 2 * pad
            yp = r % hp
            f = r // hp
            v = (float(yp - pad) + 0.5) / float(h)
            # Where the layout has no invalid texels inside its faces (not a disk), an inner row
            # needs only its 2 pad border texels: step over the rest.
            inner = borders_only != 0 and yp >= pad and yp < h + pad
            for n in range(wp_):
                xp = n
                if inner:
                    if n >= 2 * pad:
                        break
                    xp = wp.where(n < pad, n, w + n)
                i = r * wp_ + xp
                if weight[base + i] > 0.0:
                    continue
                u = (float(xp - pad) + 0.5) / float(w)
                fuv = from_dir(to_dir(f, u, v))
                sf = int(fuv[0])
                x = wp.clamp(fuv[1] * float(w) - 0.5, 0.0, float(w - 1))
                y = wp.clamp(fuv[2] * float(h) - 0.5, 0.0, float(h - 1))
                x0 = int(wp.floor(x))
                y0 = int(wp.floor(y))
                fx = x - float(x0)
                fy = y - float(y0)
                acc = wp.vec3(0.0)
                wsum = float(0.0)
                for k in range(4):
                    tx = wp.min(x0 + k % 2, w - 1)
                    ty = wp.min(y0 + k // 2, h - 1)
                    wt = wp.where(k % 2 == 1, fx, 1.0 - fx) * wp.where(k // 2 == 1, fy, 1.0 - fy)
                    j = (sf * hp + ty + pad) * wp_ + tx + pad
                    wt = wt * wp.where(weight[base + j] > 0.0, 1.0, 0.0)
                    acc += wt * data[base + j]
                    wsum += wt
                if wsum > 0.0:
                    data[base + i] = acc / wsum
                else:
                    # No valid neighbour among the four taps (only beside a disk's rim): take the
                    # nearest valid texel along the ray back to the centre of the face.
                    cx = float(w - 1) * 0.5
                    cy = float(h - 1) * 0.5
                    found = int(0)
                    for step in range(1, 65):
                        if found == 0:
                            t = float(step) / 64.0
                            tx = int(wp.round(x + (cx - x) * t))
                            ty = int(wp.round(y + (cy - y) * t))
                            j = (sf * hp + ty + pad) * wp_ + tx + pad
                            if weight[base + j] > 0.0:
                                data[base + i] = data[base + j]
                                found = 1

        return fill

    return _memo(("fill", layout), build)


def make_lookup(layout: str):
    """Radiance of a chain at arbitrary directions and lods (used by tests, previews, probes)."""

    def build():
        from_dir = FUNCS[layout][1]

        @wp.kernel(module="unique")
        def lookup(
            chain: Chain,
            dirs: wp.array(dtype=wp.vec3),
            lod: float,
            out: wp.array(dtype=wp.vec3),
            offset: int,
        ):
            i = wp.tid() + offset
            fuv = from_dir(wp.normalize(dirs[i]))
            out[i] = chain_trilinear(chain, int(fuv[0]), fuv[1], fuv[2], lod)

        return lookup

    return _memo(("lookup", layout), build)


def make_directions(layout: str):
    """Texel-centre directions of a layout (F, H, W): of every texel in order, or of the flat
    texel indices `index` (face-major, then rows) when it is not empty."""

    def build():
        to_dir = FUNCS[layout][0]

        @wp.kernel(module="unique")
        def directions(index: wp.array(dtype=wp.int32), w: int, h: int, out: wp.array(dtype=wp.vec3), offset: int):
            k = wp.tid() + offset
            i = k
            if index.shape[0] > 0:
                i = index[k]
            x = i % w
            y = (i // w) % h
            f = i // (w * h)
            out[k] = to_dir(f, (float(x) + 0.5) / float(w), (float(y) + 0.5) / float(h))

        return directions

    return _memo(("directions", layout), build)
