"""One generic resampling kernel, specialised per (source, destination) layout pair.

Each destination texel is the solid-angle-weighted mean of n x n sub-samples spread over its
footprint, each read bilinearly from the source chain:

    L_dst(texel) = sum_k w_k L_src(d_k, lod_k) / sum_k w_k,   w_k = d(omega)/(du dv) at sub-sample k

n grows with the footprint ratio, n = ceil(density * sqrt(omega_dst / omega_src)) up to n_max,
so the sub-samples are at most 1/density of a source texel apart; past n_max the mip level
takes over, lod_k = 1/2 log2(omega_k / omega_src(d_k)) + log2(density), which keeps the same
spacing relative to that level's texels. With a spacing of half a texel, the bilinear (tent)
weights that the sub-samples give each source texel sum to nearly the same for every texel, so
the conversion keeps the sphere's integral: a sun of a few texels keeps its power when a
panorama shrinks to a small cube (the mean radiance changes by < 0.1%), and an upscale stays
bilinear-smooth. Texels that carry a large share of the sphere's power (a sun) are computed
again at a higher density (bake/resample.py), which brings their tent-weight error down by
the square of the density ratio.

Also the border fill of a padded chain level (`make_fill`) and plain per-direction lookups.
"""

import warp as wp

from .chain import Chain, chain_bilinear, chain_trilinear
from .layouts import FUNCS

_cache = {}


def _memo(key, build):
    if key not in _cache:
        _cache[key] = build()
    return _cache[key]


def make_resample(src: str, dst: str):
    def build():
        src_from_dir, src_density = FUNCS[src][1], FUNCS[src][2]
        dst_to_dir, _, dst_density, dst_inside = FUNCS[dst]

        @wp.kernel(module="unique")
        def resample(
            chain: Chain,
            src_texels: float,  # level-0 texels per unit (u, v) area of one source face: w * h
            src_w: float,
            src_h: float,
            w: int,
            h: int,
            density: float,  # sub-samples per source texel side (2: half-texel spacing)
            n_max: int,
            todo: wp.array(dtype=wp.int32),  # destination texels to compute (empty: all)
            out: wp.array(dtype=wp.vec3),
            offset: int,
        ):
            i = wp.tid() + offset
            if todo.shape[0] > 0:
                i = todo[i]
            x = i % w
            y = (i // w) % h
            f = i // (w * h)
            texels = float(w * h)
            uc = (float(x) + 0.5) / float(w)
            vc = (float(y) + 0.5) / float(h)
            n = n_max
            if dst_inside(f, uc, vc) > 0.0:
                fuv = src_from_dir(dst_to_dir(f, uc, vc))
                ratio = dst_density(f, uc, vc) / texels / wp.max(src_density(int(fuv[0]), fuv[1], fuv[2]) / src_texels, 1.0e-30)
                # Where the map is anisotropic (sphere-map rim, lat-long poles) the footprint is
                # a long ellipse: count sub-samples along its major axis, from the Jacobian of
                # destination -> source texel coordinates (quarter-texel differences).
                stretch = wp.sqrt(ratio)
                du = src_from_dir(dst_to_dir(f, uc + 0.25 / float(w), vc))
                dv = src_from_dir(dst_to_dir(f, uc, vc + 0.25 / float(h)))
                if int(du[0]) == int(fuv[0]) and int(dv[0]) == int(fuv[0]):
                    j00 = (du[1] - fuv[1]) * src_w * 4.0
                    j10 = (du[2] - fuv[2]) * src_h * 4.0
                    j01 = (dv[1] - fuv[1]) * src_w * 4.0
                    j11 = (dv[2] - fuv[2]) * src_h * 4.0
                    if wp.abs(j00) < 0.5 * src_w and wp.abs(j01) < 0.5 * src_w:  # not across a wrap
                        g00 = j00 * j00 + j10 * j10  # J^T J
                        g01 = j00 * j01 + j10 * j11
                        g11 = j01 * j01 + j11 * j11
                        big = 0.5 * (g00 + g11) + wp.sqrt(0.25 * (g00 - g11) * (g00 - g11) + g01 * g01)
                        # An isotropic n x n grid that resolves the major axis costs (major /
                        # minor) times the area's count: allow at most 4x, and let the mip level
                        # (a coarser read) absorb anisotropy beyond that.
                        stretch = wp.clamp(wp.sqrt(big), stretch, 2.0 * stretch)
                n = wp.clamp(int(wp.ceil(density * stretch)), 1, n_max)
            else:
                n = wp.clamp(int(density) * 2, 1, n_max)  # centre outside a disk: find the covered part
            inv_sub = 1.0 / (texels * float(n * n))
            bias = wp.log2(density)
            # float64 sums: up to n_max^2 terms per texel
            acc = wp.vec3d(0.0)
            wsum = wp.float64(0.0)
            for sy in range(n):
                for sx in range(n):
                    u = (float(x) + (float(sx) + 0.5) / float(n)) / float(w)
                    v = (float(y) + (float(sy) + 0.5) / float(n)) / float(h)
                    if dst_inside(f, u, v) > 0.0:
                        wt = dst_density(f, u, v)
                        fuv = src_from_dir(dst_to_dir(f, u, v))
                        sf = int(fuv[0])
                        omega_src = wp.max(src_density(sf, fuv[1], fuv[2]) / src_texels, 1.0e-30)
                        lod = 0.5 * wp.log2(wp.max(wt * inv_sub / omega_src, 1.0e-30)) + bias
                        c = wt * chain_trilinear(chain, sf, fuv[1], fuv[2], lod)
                        acc += wp.vec3d(wp.float64(c[0]), wp.float64(c[1]), wp.float64(c[2]))
                        wsum += wp.float64(wt)
            if wsum > wp.float64(0.0):
                m = acc / wsum
                out[i] = wp.vec3(float(m[0]), float(m[1]), float(m[2]))
            else:
                # Outside the destination's domain (corners of a disk layout): continue the
                # mapping from the texel centre so bilinear filtering at the rim reads no black.
                fuv = src_from_dir(dst_to_dir(f, (float(x) + 0.5) / float(w), (float(y) + 0.5) / float(h)))
                out[i] = chain_bilinear(chain, 0, int(fuv[0]), fuv[1], fuv[2])

        return resample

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
            valid: wp.array(dtype=float),
            base: int,
            faces: int,
            w: int,
            h: int,
            pad: int,
            offset: int,
        ):
            i = wp.tid() + offset
            wp_ = w + 2 * pad
            hp = h + 2 * pad
            xp = i % wp_
            yp = (i // wp_) % hp
            f = i // (wp_ * hp)
            if valid[base + i] > 0.0:
                return
            u = (float(xp - pad) + 0.5) / float(w)
            v = (float(yp - pad) + 0.5) / float(h)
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
                wt = wt * valid[base + j]
                acc += wt * data[base + j]
                wsum += wt
            if wsum > 0.0:
                data[base + i] = acc / wsum
            else:
                # No valid neighbour among the four taps (only beside a disk's rim): take the
                # nearest valid texel along the ray back to the centre of the face.
                cx = float(w - 1) * 0.5
                cy = float(h - 1) * 0.5
                for step in range(1, 65):
                    t = float(step) / 64.0
                    tx = int(wp.round(x + (cx - x) * t))
                    ty = int(wp.round(y + (cy - y) * t))
                    j = (sf * hp + ty + pad) * wp_ + tx + pad
                    if valid[base + j] > 0.0:
                        data[base + i] = data[base + j]
                        return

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
    """Texel-centre directions of a layout (F, H, W) -> (F*H*W,) vec3."""

    def build():
        to_dir = FUNCS[layout][0]

        @wp.kernel(module="unique")
        def directions(w: int, h: int, out: wp.array(dtype=wp.vec3), offset: int):
            i = wp.tid() + offset
            x = i % w
            y = (i // w) % h
            f = i // (w * h)
            out[i] = to_dir(f, (float(x) + 0.5) / float(w), (float(y) + 0.5) / float(h))

        return directions

    return _memo(("directions", layout), build)
