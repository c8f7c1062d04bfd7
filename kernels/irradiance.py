"""Exact cosine convolution of a texel-sampled environment, accelerated with vector irradiance.

For a normal n the irradiance of the environment's texel quadrature is

    E(n) = sum_t L_t omega_t max(n . d_t, 0)

(the same quadrature the SH projection uses, so "exact" means: no approximation beyond the
texels themselves). The texels are grouped into blocks of B x B within one face. For a block
whose texels all lie in the hemisphere around n, max(n . d_t, 0) = n . d_t, so the block's
contribution is n . V_b with V_b = sum_{t in b} L_t omega_t d_t its vector irradiance (RTR4
section 10.1.1: E(n) = n . e for a light entirely above the horizon); a block entirely below
the horizon gives nothing; only the O(sqrt(N)) blocks that straddle the horizon are summed
texel by texel. Each block carries a cone (axis a, sin of its half-angle beta) bounding its
texel directions:

    all n . d >= 0  if  n . a >=  sin(beta) + EPS        (alpha + beta <= pi/2)
    all n . d <= 0  if  n . a <= -sin(beta) - EPS        (alpha - beta >= pi/2)
    otherwise: texel loop.                               (beta >= pi/2 always loops)

EPS keeps float32 rounding of the directions from misclassifying a texel that lies on the
horizon (such a texel contributes at most EPS of its flux either way).

One thread per normal; each writes its own output, so results do not depend on the thread count.
"""

import warp as wp

EPS = wp.constant(1.0e-5)


@wp.kernel(module="unique")
def convolve_exact(
    normals: wp.array(dtype=wp.vec3d),
    block_axis: wp.array(dtype=wp.vec3),
    block_sin: wp.array(dtype=wp.float32),  # sin(beta), or 2 when beta >= pi/2 (always split)
    block_vr: wp.array(dtype=wp.vec3d),  # vector irradiance per channel
    block_vg: wp.array(dtype=wp.vec3d),
    block_vb: wp.array(dtype=wp.vec3d),
    block_start: wp.array(dtype=wp.int32),  # texels of block b: [start[b], start[b + 1])
    texel_dir: wp.array(dtype=wp.vec3),  # texels ordered by block
    texel_flux: wp.array(dtype=wp.vec3),  # L omega, ordered by block
    out: wp.array(dtype=wp.vec3d),
    offset: int,
):
    i = wp.tid() + offset
    n = normals[i]
    nf = wp.vec3(wp.float32(n[0]), wp.float32(n[1]), wp.float32(n[2]))
    acc = wp.vec3d()
    for b in range(block_axis.shape[0]):
        c = wp.dot(nf, block_axis[b])
        s = block_sin[b]
        if s <= wp.float32(1.0) and c >= s + EPS:
            acc += wp.vec3d(wp.dot(n, block_vr[b]), wp.dot(n, block_vg[b]), wp.dot(n, block_vb[b]))
        elif s <= wp.float32(1.0) and c <= -s - EPS:
            pass
        else:
            for t in range(block_start[b], block_start[b + 1]):
                cd = wp.dot(nf, texel_dir[t])
                if cd > wp.float32(0.0):
                    f = texel_flux[t]
                    cdd = wp.float64(cd)
                    acc += wp.vec3d(wp.float64(f[0]) * cdd, wp.float64(f[1]) * cdd, wp.float64(f[2]) * cdd)
    out[i] = acc
