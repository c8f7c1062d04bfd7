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
        lod_k = lod0_k - 1/2 log2(density(R_n l_k) / mean density)               (texel-size term)

    R_n is n's tangent frame (Duff et al. 2017, "Building an Orthonormal Basis, Revisited")
    turned about n by a per-texel angle hashed from the texel index, a Cranley-Patterson rotation
    of the azimuth that breaks the identical sample pattern across texels into noise. The hash
    depends only on (level seed, texel index), so results do not depend on the thread count.

`make_exact(lobe, layout)` -- the reference: every source texel j weighted by W(n.l_j) omega_j,
    in float64. O(texels_out x texels_src): for small sources and for measuring the error of the
    sampled modes.
"""

import warp as wp

from .chain import Chain, chain_trilinear
from .layouts import FUNCS, TWO_PI

_cache = {}


def _memo(key, build):
    if key not in _cache:
        _cache[key] = build()
    return _cache[key]


# ---------------------------------------------------------------------------- lobes W(c), float64
# Constant factors are dropped (both integrators normalise by the sum of weights), which also keeps
# the values finite for alpha as small as 1e-4 (GGX peak ~ 1/alpha^4 would otherwise be 1e16/pi).
@wp.func
def ggx_lobe(c: wp.float64, alpha: wp.float64):
    # D_GGX(h) = alpha^2 / (pi ((n.h)^2 (alpha^2 - 1) + 1)^2), (n.h)^2 = (1 + c)/2
    a2 = alpha * alpha
    t = wp.float64(0.5) * (wp.float64(1.0) + c) * (a2 - wp.float64(1.0)) + wp.float64(1.0)
    return c * a2 / (t * t)


@wp.func
def charlie_lobe(c: wp.float64, alpha: wp.float64):
    # D_Charlie(h) ~ sin^2(theta_h)^(1/(2 alpha)), sin^2(theta_h) = (1 - c)/2; the 2^(-1/(2 alpha))
    # is dropped: it underflows float64 for alpha < 1e-3 and cancels in the ratio anyway.
    return c * wp.pow(wp.max(wp.float64(1.0) - c, wp.float64(0.0)), wp.float64(0.5) / alpha)


@wp.func
def lambert_lobe(c: wp.float64, alpha: wp.float64):
    return c


LOBES = {"ggx": ggx_lobe, "charlie": charlie_lobe, "lambert": lambert_lobe}


@wp.func
def ggx_lobe32(c: float, alpha: float):
    a2 = alpha * alpha
    t = 0.5 * (1.0 + c) * (a2 - 1.0) + 1.0
    return c * a2 / (t * t)


@wp.func
def charlie_lobe32(c: float, alpha: float):
    return c * wp.pow(wp.max(1.0 - c, 0.0), 0.5 / alpha)


@wp.func
def lambert_lobe32(c: float, alpha: float):
    return c


LOBES32 = {"ggx": ggx_lobe32, "charlie": charlie_lobe32, "lambert": lambert_lobe32}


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


# ---------------------------------------------------------------------------- filtered IS
def make_filtered(lobe: str, layout: str, density_per_sample: bool = True):
    """Filtered-importance-sampling prefilter of one output level, for a chain in `layout`.

    samples[k] = (l_x, l_y, l_z, lod0) in the tangent frame (z = n), weights[k] = w_k;
    the kernel reads samples[first : first + count]. The chain holds the environment with its
    brightest texels clamped; what was clamped off (`light_rad` = omega_j (L_j - L_clamped_j) at
    `light_dir`) is added exactly, as point lights through the lobe:

        L_pre(n) = FIS(n) + sum_j W(n.l_j) light_rad_j / int W,   inv_norm = 1 / int W

    so a sun of 1e5 costs a few lobe evaluations instead of the noise of every sample that
    might hit it.
    """

    def build():
        to_dir, from_dir, density = FUNCS[layout][0], FUNCS[layout][1], FUNCS[layout][2]
        lobe_w = LOBES32[lobe]

        @wp.kernel(module="unique")
        def filtered(
            chain: Chain,
            samples: wp.array(dtype=wp.vec4),
            weights: wp.array(dtype=float),
            first: int,
            count: int,
            light_dir: wp.array(dtype=wp.vec3),
            light_rad: wp.array(dtype=wp.vec3),
            n_lights: int,
            alpha: float,
            inv_norm: float,
            w: int,
            h: int,
            seed: int,
            out: wp.array(dtype=wp.vec3),
            offset: int,
        ):
            i = wp.tid() + offset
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
            cp = wp.cos(phi)
            sp = wp.sin(phi)
            t = cp * t0 + sp * b0
            b = cp * b0 - sp * t0
            # lod term of the texel-size variation: -1/2 log2(density) (lod0 holds the rest)
            dlod = float(0.0)
            if wp.static(not density_per_sample):
                dlod = -0.5 * wp.log2(density(f, u, v))
            acc = wp.vec3(0.0)
            wsum = float(0.0)
            for k in range(first, first + count):
                s = samples[k]
                d = s[0] * t + s[1] * b + s[2] * n
                fuv = from_dir(d)
                sf = int(fuv[0])
                lod = s[3] + dlod
                if wp.static(density_per_sample):
                    lod = s[3] - 0.5 * wp.log2(density(sf, fuv[1], fuv[2]))
                wk = weights[k]
                acc += wk * chain_trilinear(chain, sf, fuv[1], fuv[2], lod)
                wsum += wk
            lights = wp.vec3(0.0)
            for j in range(n_lights):
                c = wp.dot(n, light_dir[j])
                if c > 0.0:
                    lights += lobe_w(c, alpha) * light_rad[j]
            out[i] = acc / wsum + inv_norm * lights

        return filtered

    return _memo(("filtered", lobe, layout, density_per_sample), build)


# ---------------------------------------------------------------------------- exact convolution
def make_exact(lobe: str, layout: str):
    """Exact convolution of one output level: every source texel weighted by W(n.l_j) omega_j."""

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
            out: wp.array(dtype=wp.vec3),
            offset: int,
        ):
            i = wp.tid() + offset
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
            out[i] = wp.vec3(float(r[0]), float(r[1]), float(r[2]))

        return exact

    return _memo(("exact", lobe, layout), build)
