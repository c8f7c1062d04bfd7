"""Prefiltered specular radiance: one mip per roughness, under N = V = R.

For an output direction n (= v = r) the prefiltered radiance of a rotationally symmetric lobe W is

    L_pre(n) = int L(l) W(n.l) dl / int W(n.l) dl,         W(c) >= 0 for c = n.l > 0, else 0.

With n = v the half vector h = (n + l)/|n + l| has n.h = v.h = sqrt((1 + c)/2), so every lobe is a
function of c alone:

    GGX      W(c) = D_GGX(h) c                 Karis 2013, "Real Shading in Unreal Engine 4", p. 4:
                                                the NoL weight of the split-sum prefilter
    Charlie  W(c) = D_Charlie(h) c             Estevez & Kulla 2017, "Production Friendly
                                                Microfacet Sheen BRDF" (D ~ sin(theta_h)^(1/alpha))
    Lambert  W(c) = c                          the cosine lobe (irradiance / pi)

Two integrators, each one kernel built per layout by a closure (the resample.py pattern):

`make_filtered(layout)` -- filtered importance sampling (Krivanek & Colbert 2008, "Real-time
    Shading with Filtered Importance Sampling"). Because n = v, the samples of a given roughness
    are the same in every texel's tangent frame, so they are tabulated once per roughness
    (bake/products/specular.py builds the table from the lobe): tangent-space direction l_k,
    weight w_k = W(l_k)/p(l_k) and the lod at which one source texel covers the solid angle
    1/(S p(l_k)) that the sample stands for. The kernel itself therefore knows no lobe:

        L_pre(n) ~= sum_k w_k L_chain(R_n l_k, lod_k) / sum_k w_k                 (boxed estimator)
        lod_k = lod0_k - 1/2 log2(density(R_n l_k))                              (texel-size term)

    R_n is n's tangent frame (Duff et al. 2017, "Building an Orthonormal Basis, Revisited")
    turned about n by a per-texel angle hashed from the texel index, a Cranley-Patterson rotation
    of the azimuth that breaks the identical sample pattern across texels into noise. The hash
    depends only on (level seed, texel index), so results do not depend on the thread count.

`make_exact(lobe, layout)` -- the reference: every source texel j weighted by W(n.l_j) omega_j,
    in float64. O(texels_out x texels_src): for small sources and for measuring the error of the
    sampled modes.
"""

import warp as wp

from .brdf import charlie_lobe_nv, ggx_lobe_nv, lambert_lobe_nv
from .chain import Chain, chain_trilinear
from .layouts import FUNCS, TWO_PI

_cache = {}


def _memo(key, build):
    if key not in _cache:
        _cache[key] = build()
    return _cache[key]


# ---------------------------------------------------------------------------- lobes W(c)
# The lobes are kernels/brdf.py's ggx_lobe_nv / charlie_lobe_nv / lambert_lobe_nv, generic over
# float32 (the filtered kernel's point lights) and float64 (the exact kernel). Constant factors are
# dropped (both integrators normalise by the sum of weights; bake.products.specular.lobe_norm
# integrates the same forms).
LOBES = {"ggx": ggx_lobe_nv, "charlie": charlie_lobe_nv, "lambert": lambert_lobe_nv}


# ---------------------------------------------------------------------------- tangent frames
@wp.func
def frame_t(n: wp.vec3):
    # Duff et al. 2017, listing 3: branchless, continuous except across n.z = 0 (harmless here:
    # each texel's pattern is rotated by its own random angle anyway).
    s = wp.where(n[2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (s + n[2])
    b = n[0] * n[1] * a
    return wp.vec3(1.0 + s * n[0] * n[0] * a, s * b, -s * n[0])


@wp.func
def frame_b(n: wp.vec3):
    s = wp.where(n[2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (s + n[2])
    b = n[0] * n[1] * a
    return wp.vec3(b, s + n[1] * n[1] * a, -n[1])


# ---------------------------------------------------------------------------- chain taps
# The sampling loop addresses the chain (kernels/chain.py's padded layout) through a table per
# (level, face) j = level * faces + face: lf_size[j] = (w, h, row) as floats and lf_start[j] =
# the flat index of texel (0, 0), so a tap costs two small loads and no int -> float conversion
# (offsets within a face, below 2^24, are exact in float32). bake/products/specular.py builds
# the table (level_face_table) from the Chain. With u, v in [0, 1] every tap below stays inside
# a pad of at least one texel.
@wp.func
def chain_bilinear_lf(data: wp.array(dtype=wp.vec3), q: wp.vec3, start: int, u: float, v: float):
    """Bilinear tap of level-face (q, start) = (lf_size[j], lf_start[j])."""
    x = wp.clamp(u * q[0] - 0.5, -1.0, q[0] - 1.0e-3)
    y = wp.clamp(v * q[1] - 0.5, -1.0, q[1] - 1.0e-3)
    xf = wp.floor(x)
    yf = wp.floor(y)
    fx = x - xf
    fy = y - yf
    row = int(q[2])
    base = start + int(yf * q[2] + xf)
    c00 = data[base]
    c10 = data[base + 1]
    c01 = data[base + row]
    c11 = data[base + row + 1]
    # lerps of the form a + (b - a) t: equal taps give exactly that value (constant in -> out)
    c0 = c00 + (c10 - c00) * fx
    c1 = c01 + (c11 - c01) * fx
    return c0 + (c1 - c0) * fy


# ---------------------------------------------------------------------------- texel-size lod term
# -1/2 log2(density(d)) at a unit direction d, density = d(omega) / (du dv) of kernels/layouts.py,
# without a log2f call (a call in the sampling loop spills every vector register around it: with
# density() and log2f at each sample a level took 2.2x the time of one lod per texel):
#   cube        density = 4 / (1 + s^2 + t^2)^(3/2) = 4 m^3, m = max |d_i|   (d = m (s, t, 1))
#   octahedral  density = 4 |P|^-3 = 4 m^3,         m = |d|_1               (P = d / |d|_1)
# so the term is -1 - 3/2 log2(m), with log2(m) a cubic in (m - 1) fitted (Chebyshev, least
# squares) on m's range, [1/sqrt 3, 1] and [1, sqrt 3]: |error| < 5.2e-4 in log2, 8e-4 in lod.
@wp.func
def cube_lod_density(d: wp.vec3):
    m = wp.max(wp.max(wp.abs(d[0]), wp.abs(d[1])), wp.abs(d[2]))
    x = m - 1.0
    log2m = 4.05261684e-04 + x * (1.46086663 + x * (-0.544115841 + x * 1.02964845))
    return -1.0 - 1.5 * log2m


@wp.func
def octahedral_lod_density(d: wp.vec3):
    m = wp.abs(d[0]) + wp.abs(d[1]) + wp.abs(d[2])
    x = m - 1.0
    log2m = 5.17155808e-04 + x * (1.42755304 + x * (-0.616552589 + x * 0.198155937))
    return -1.0 - 1.5 * log2m


LOD_DENSITY = {"cube": cube_lod_density, "octahedral": octahedral_lod_density}


# ---------------------------------------------------------------------------- filtered IS
# Step of the per-sample level dither: the golden ratio's R1 sequence (Roberts 2018, "The
# Unreasonable Effectiveness of Quasirandom Sequences").
DITHER_LOD = wp.constant(0.6180339887498949)

# How a filtered sample reads the chain at its (fractional) lod:
#   trilinear  two bilinear taps of levels floor(lod) and floor(lod) + 1, blended (8 texels)
#   bilinear   one bilinear tap of level floor(lod + xi), xi in [0, 1) (4 texels)
# The stochastic level has the trilinear value as its expectation over xi (Pharr et al. 2024,
# "Filtering After Shading With Stochastic Texture Filtering", sec. 3); xi runs along the R1
# sequence from a per-texel hashed start, so it is stratified over the texel's samples.
# (Picking one texel of the footprint the same way, stochastic bilinear, was measured too:
# 1.4x faster again but 2-4x the error, docs/specular.md.) Error and time: docs/specular.md.
TAPS = ("trilinear", "bilinear")


# Per-region sample counts (bake/products/specular/regions.py): the map is cut into regions of
# 2^shift x 2^shift texels, cols x rows of them per face, region r = (face rows + y >> shift) cols
# + x >> shift; a texel of region r reads samples[first + first[r] : first + first[r] + count[r]].
# One count for the whole level is one region per face (shift 30) with the same run for each.
@wp.struct
class Regions:
    first: wp.array(dtype=int)
    count: wp.array(dtype=int)
    shift: int
    cols: int
    rows: int


def uniform_regions(faces: int, count: int):
    """The Regions of a level with one count: every face reads samples[first : first + count]."""
    r = Regions()
    r.first = wp.zeros(faces, dtype=int, device="cpu")
    r.count = wp.full(faces, count, dtype=int, device="cpu")
    r.shift, r.cols, r.rows = 30, 1, 1
    return r


def region_table(first, count, shift: int, cols: int, rows: int):
    """The Regions of per-region runs first[r], count[r] (relative to the launch's `first`)."""
    r = Regions()
    r.first = wp.array(first, dtype=int, device="cpu")
    r.count = wp.array(count, dtype=int, device="cpu")
    r.shift, r.cols, r.rows = int(shift), int(cols), int(rows)
    return r


def make_filtered(lobe: str, layout: str, taps: str = "bilinear", per_texel_lod: bool = False):
    """Filtered-importance-sampling prefilter of one output level, for a chain in `layout`.

    samples[k] = (l_x, l_y, l_z, lod0) in the tangent frame (z = n), weights[k] = w_k;
    a texel of region r reads samples[first + regions.first[r] : ... + regions.count[r]] (Regions:
    one run for the whole level, or a count per face / tile of the map). The chain holds the environment with its
    brightest texels clamped; what was clamped off (`light_rad` = omega_j (L_j - L_clamped_j) at
    `light_dir`) is added exactly, as point lights through the lobe:

        L_pre(n) = FIS(n) + sum_j W(n.l_j) light_rad_j / int W,   inv_norm = 1 / int W

    so a sun of 1e5 costs a few lobe evaluations instead of the noise of every sample that
    might hit it. The lights are read per tile of 2^tile_shift x 2^tile_shift output texels
    (tiles_w x tiles_h per face): tile t sums light_dir / light_rad[tile_first[t] :
    tile_first[t] + tile_count[t]], its light cut (bake/products/specular/__init__.py
    light_cut: single lights near the tile, merged clusters of them far from it).
    `taps` is one of TAPS; lf_size / lf_start address the chain (above).

    `texels` / `indexed`: with indexed = 0 output t is texel t of the level (the whole level);
    otherwise output t is texel texels[t] (a replica pass over a subset, with its own seed: the
    error estimate of bake/products/specular/__init__.py).

    `per_texel_lod`: the texel-size lod term is taken once, at n, instead of at each sample's
    direction, for lobes narrow enough that it does not change across them. Besides its own
    cost this takes the lod off the chain of dependent work from the sample's direction to its
    texel reads (direction -> lod -> level -> address -> load): a level then takes 0.72-0.79x
    the CPU time (measured on 256-chain levels 1, 2 and 4).
    """
    if taps not in TAPS:
        raise ValueError(f"taps {taps!r} (expected one of {', '.join(TAPS)})")

    def build():
        to_dir, from_dir = FUNCS[layout][0], FUNCS[layout][1]
        lobe_w = LOBES[lobe]
        lod_density = LOD_DENSITY[layout]

        @wp.kernel(module="unique")
        def filtered(
            chain: Chain,
            lf_size: wp.array(dtype=wp.vec3),
            lf_start: wp.array(dtype=int),
            samples: wp.array(dtype=wp.vec4),
            weights: wp.array(dtype=float),
            first: int,
            regions: Regions,
            light_dir: wp.array(dtype=wp.vec3),
            light_rad: wp.array(dtype=wp.vec3),
            tile_first: wp.array(dtype=int),
            tile_count: wp.array(dtype=int),
            tile_shift: int,
            tiles_w: int,
            tiles_h: int,
            alpha: float,
            inv_norm: float,
            w: int,
            h: int,
            seed: int,
            texels: wp.array(dtype=int),
            indexed: int,
            out: wp.array(dtype=wp.vec3),
            offset: int,
        ):
            t_out = wp.tid() + offset
            i = t_out
            if indexed != 0:  # a replica pass: output t_out is texel texels[t_out] of the level
                i = texels[t_out]
            x = i % w
            y = (i // w) % h
            f = i // (w * h)
            u = (float(x) + 0.5) / float(w)
            v = (float(y) + 0.5) / float(h)
            n = to_dir(f, u, v)
            t0 = frame_t(n)
            b0 = frame_b(n)
            rng = wp.rand_init(seed, i)
            phi = TWO_PI * wp.randf(rng)
            xi = wp.randf(rng)
            cp = wp.cos(phi)
            sp = wp.sin(phi)
            t = cp * t0 + sp * b0
            b = cp * b0 - sp * t0
            top = float(chain.levels - 1)
            faces = chain.faces
            dlod = float(0.0)
            if wp.static(per_texel_lod):
                dlod = lod_density(n)
            acc = wp.vec3(0.0)
            wsum = float(0.0)
            # the texel's region (a face, or a tile of the map) and its own run of the table
            region = (f * regions.rows + (y >> regions.shift)) * regions.cols + (x >> regions.shift)
            k0 = first + regions.first[region]
            for k in range(k0, k0 + regions.count[region]):
                s = samples[k]
                d = s[0] * t + s[1] * b + s[2] * n
                fuv = from_dir(d)
                sf = int(fuv[0])
                # lod0 + the texel-size variation at the sample's direction (or at n)
                if wp.static(per_texel_lod):
                    lod = wp.clamp(s[3] + dlod, 0.0, top)
                else:
                    lod = wp.clamp(s[3] + lod_density(d), 0.0, top)
                wk = weights[k]
                if wp.static(taps == "trilinear"):
                    acc += wk * chain_trilinear(chain, sf, fuv[1], fuv[2], lod)
                else:
                    # lod <= top, but top + xi can round up to top + 1 in float32
                    j = wp.min(int(lod + xi), chain.levels - 1) * faces + sf
                    q = lf_size[j]
                    xi += DITHER_LOD
                    xi = wp.where(xi >= 1.0, xi - 1.0, xi)
                    acc += wk * chain_bilinear_lf(chain.data, q, lf_start[j], fuv[1], fuv[2])
                wsum += wk
            lights = wp.vec3(0.0)
            # the light cut of the texel's tile: tile (f, x >> tile_shift, y >> tile_shift)
            tile = (f * tiles_h + (y >> tile_shift)) * tiles_w + (x >> tile_shift)
            j0 = tile_first[tile]
            for j in range(j0, j0 + tile_count[tile]):
                c = wp.dot(n, light_dir[j])
                if c > 0.0:
                    lights += lobe_w(c, alpha) * light_rad[j]
            out[t_out] = acc / wsum + inv_norm * lights

        return filtered

    return _memo(("filtered", lobe, layout, taps, per_texel_lod), build)


# ---------------------------------------------------------------------------- texel directions
# ---------------------------------------------------------------------------- exact convolution
def make_exact(lobe: str, layout: str):
    """Exact convolution of one output level: every source texel weighted by W(n.l_j) omega_j.
    `texels` / `indexed` as in make_filtered (indexed != 0: output t is texel texels[t], the
    spot check of bake/products/specular/__init__.py)."""

    def build():
        to_dir = FUNCS[layout][0]
        lobe_w = LOBES[lobe]

        @wp.kernel(module="unique")
        def exact(
            src_dir: wp.array(dtype=wp.vec3d),
            src_omega: wp.array(dtype=wp.float64),
            src_rad: wp.array(dtype=wp.vec3d),  # radiance * omega
            n_src: int,
            alpha: wp.float64,
            w: int,
            h: int,
            texels: wp.array(dtype=int),
            indexed: int,
            out: wp.array(dtype=wp.vec3),
            offset: int,
        ):
            t_out = wp.tid() + offset
            i = t_out
            if indexed != 0:  # a spot check: output t_out is texel texels[t_out] of the level
                i = texels[t_out]
            x = i % w
            y = (i // w) % h
            f = i // (w * h)
            nf = to_dir(f, (float(x) + 0.5) / float(w), (float(y) + 0.5) / float(h))
            n = wp.vec3d(wp.float64(nf[0]), wp.float64(nf[1]), wp.float64(nf[2]))
            n = n / wp.length(n)
            acc = wp.vec3d(wp.float64(0.0), wp.float64(0.0), wp.float64(0.0))
            wsum = wp.float64(0.0)
            for j in range(n_src):
                c = wp.dot(n, src_dir[j])
                if c > wp.float64(0.0):
                    wj = lobe_w(c, alpha)
                    acc += wj * src_rad[j]
                    wsum += wj * src_omega[j]
            r = acc / wsum
            out[t_out] = wp.vec3(float(r[0]), float(r[1]), float(r[2]))

        return exact

    return _memo(("exact", lobe, layout), build)
