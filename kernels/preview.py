"""Brute-force shading of preview spheres: the full BRDF under the actual view, per pixel.

One kernel per environment layout (specialised by closure, like kernels/resample.py). Per pixel
with normal n and view v = +Z (bake/analysis/preview.py's orthographic camera):

    I = int L(l) [ D G2 F / (4 n.v n.l) + albedo / pi ] (n.l) dl

    D   GGX (Walter et al. 2007, eq. 33)
    G2  height-correlated Smith, 1 / (1 + Lambda(v) + Lambda(l)) (Heitz 2014, eq. 99)
    F   Schlick 1994, f0 + (1 - f0) (1 - v.h)^5, f90 = 1

Estimators, two halves of `half` samples each (Hammersley points, each half shifted by its own
per-pixel Cranley-Patterson offset, so the halves are independent):

    specular  h ~ D_v(h), the visible normals of v (Heitz 2018, "Sampling the GGX Distribution
              of Visible Normals", listing 1); l = 2 (v.h) h - v
              // pdf(l) = G1(v) max(v.h, 0) D(h) / (n.v) / (4 v.h)
              weight = f (n.l) / pdf = F(v.h) G2(v, l) / G1(v) = F (1 + Lambda_v) / (1 + Lambda_v + Lambda_l)
    diffuse   l ~ (n.l) / pi (Malley's method)        // pdf = n.l / pi

The BRDF terms and both samplers are kernels/brdf.py's (ggx_d, ggx_lambda, ggx_g2,
ggx_vndf_sample, cosine_sample).
              weight = albedo

The sampled radiance is the residual of bake.products.specular.split_lights (bright texels
clamped); the split-off texels are added exactly as point lights through the same f (n.l).
A specular lobe too narrow for a texel to be a point (lit_px = 0) samples the unsplit source
instead, and the lights then add only their diffuse part. alpha = 0 is the exact mirror:
F(n.v) L_full(R) from the unsplit source, no sampling.
"""

import warp as wp

from .chain import Chain, chain_bilinear
from .layouts import FUNCS
from .brdf import PI, cosine_sample, ggx_d, ggx_g2, ggx_lambda, ggx_vndf_sample
from .prefilter import frame_b, frame_t

_cache = {}


def _memo(key, build):
    if key not in _cache:
        _cache[key] = build()
    return _cache[key]


@wp.func
def schlick(f0: wp.vec3, voh: float):
    m = 1.0 - wp.clamp(voh, 0.0, 1.0)
    m5 = m * m * m * m * m
    return f0 + (wp.vec3(1.0, 1.0, 1.0) - f0) * m5


@wp.func
def frac(x: float):
    return x - wp.floor(x)


def make_brute(layout: str):
    """brute(normals, alpha, lit, f0, albedo, full, resid, pts, shifts, ldir, lrad, nl, out0, out1, offset).

    shifts[2 i] = the two specular offsets of pixel i (x0, y0, x1, y1), shifts[2 i + 1] the two
    diffuse ones. out0 / out1: the two half estimates (the point lights are in both)."""

    def build():
        from_dir = FUNCS[layout][1]

        @wp.func
        def radiance(ch: Chain, d: wp.vec3):
            fuv = from_dir(wp.normalize(d))
            return chain_bilinear(ch, 0, int(fuv[0]), fuv[1], fuv[2])

        @wp.kernel(module="unique")
        def brute(
            normals: wp.array(dtype=wp.vec3),
            alpha_px: wp.array(dtype=float),
            lit_px: wp.array(dtype=wp.int32),  # 1: sample the residual + exact lights, 0: the full source
            f0: wp.vec3,
            albedo: wp.vec3,
            full: Chain,
            resid: Chain,
            pts: wp.array(dtype=wp.vec2),
            shifts: wp.array(dtype=wp.vec4),
            ldir: wp.array(dtype=wp.vec3),
            lrad: wp.array(dtype=wp.vec3),
            nl: int,
            out0: wp.array(dtype=wp.vec3),
            out1: wp.array(dtype=wp.vec3),
            offset: int,
        ):
            i = wp.tid() + offset
            n = normals[i]
            alpha = alpha_px[i]
            lit = lit_px[i]
            v = wp.vec3(0.0, 0.0, 1.0)
            t = frame_t(n)
            b = frame_b(n)
            nov = n[2]
            vl = wp.vec3(t[2], b[2], nov)  # v in the local frame
            half = pts.shape[0]
            inv = 1.0 / float(half)
            diffuse = albedo[0] + albedo[1] + albedo[2] > 0.0
            a0 = wp.vec3(0.0, 0.0, 0.0)
            a1 = wp.vec3(0.0, 0.0, 0.0)
            if alpha == 0.0:
                r = 2.0 * nov * n - v
                m = wp.cw_mul(schlick(f0, nov), radiance(full, r))
                a0 = m
                a1 = m
            else:
                lam_v = ggx_lambda(nov, alpha)
                sh = shifts[2 * i]
                for k in range(half):
                    p = pts[k]
                    for s in range(2):
                        u1 = frac(p[0] + wp.where(s == 0, sh[0], sh[2]))
                        u2 = frac(p[1] + wp.where(s == 0, sh[1], sh[3]))
                        h = ggx_vndf_sample(vl, alpha, u1, u2)
                        voh = wp.dot(vl, h)
                        ll = 2.0 * voh * h - vl
                        if ll[2] > 0.0:
                            w = (1.0 + lam_v) / (1.0 + lam_v + ggx_lambda(ll[2], alpha))
                            lw = ll[0] * t + ll[1] * b + ll[2] * n
                            src = radiance(resid, lw)
                            if lit == 0:
                                src = radiance(full, lw)
                            c = wp.cw_mul(schlick(f0, voh), src) * (w * inv)
                            if s == 0:
                                a0 += c
                            else:
                                a1 += c
            if diffuse:
                sh = shifts[2 * i + 1]
                for k in range(half):
                    p = pts[k]
                    for s in range(2):
                        u1 = frac(p[0] + wp.where(s == 0, sh[0], sh[2]))
                        u2 = frac(p[1] + wp.where(s == 0, sh[1], sh[3]))
                        ls = cosine_sample(u1, u2)
                        lw = ls[0] * t + ls[1] * b + ls[2] * n
                        c = wp.cw_mul(albedo, radiance(resid, lw)) * inv
                        if s == 0:
                            a0 += c
                        else:
                            a1 += c
            # the split-off bright texels, exactly: f (n.l) Phi_j
            pl = wp.vec3(0.0, 0.0, 0.0)
            for j in range(nl):
                l = ldir[j]
                nol = wp.dot(n, l)
                if nol > 0.0:
                    f = albedo * (nol / PI)
                    if alpha > 0.0 and lit == 1:
                        h = wp.normalize(v + l)
                        spec = ggx_d(wp.dot(n, h), alpha) * ggx_g2(nov, nol, alpha) / (4.0 * wp.max(nov, 1.0e-12))
                        f = f + schlick(f0, wp.dot(v, h)) * spec
                    pl += wp.cw_mul(f, lrad[j])
            out0[i] = a0 + pl
            out1[i] = a1 + pl

        return brute

    return _memo(("preview_brute", layout), build)
