"""Integrals over texels clipped to the unit disk, for the disk layouts (sphere, angular,
paraboloid). Disk coordinates: the image square is [-1, 1]^2, x to the right, y up.

Area (density None) is exact in closed form: with h(s) = sqrt(1 - s^2) and
H(s) = (s h(s) + asin s) / 2 its antiderivative, the area of the disk below y and left of x is
a sum of H differences, and a rectangle is four such corner terms.

With a density f(x, y), texels wholly inside the disk use an 8x8 Gauss-Legendre rule; texels
crossing the rim are cut at the x where the rim meets their top and bottom edges, and each
piece is integrated with 16x16 Gauss-Legendre between the clipped y limits, after a smoothstep
change of variable in x that removes the rim's square-root behaviour at the piece ends.
"""

import functools

import numpy as np


def _H(s):
    s = np.clip(s, -1.0, 1.0)
    return 0.5 * (s * np.sqrt(np.maximum(1.0 - s * s, 0.0)) + np.arcsin(s))


def _below_left(x, y):
    """Area of {(s, t) in unit disk : s <= x, t <= y}."""
    x = np.clip(x, -1.0, 1.0)
    y = np.clip(y, -1.0, 1.0)
    a = np.sqrt(np.maximum(1.0 - y * y, 0.0))

    # |s| < a: the column below y spans (-h(s), y], length y + h(s) (> 0 there).
    middle = (_H(np.clip(x, -a, a)) - _H(-a)) + y * (np.clip(x, -a, a) + a)
    # |s| >= a (only when y >= 0): the whole column, length 2 h(s).
    sides = 2.0 * ((_H(np.clip(x, -1.0, -a)) - _H(-1.0)) + (_H(np.clip(x, a, 1.0)) - _H(a)))
    return np.where(y >= 0.0, middle + sides, middle)


def texel_edges(h, w):
    xs = -1.0 + 2.0 * np.arange(w + 1, dtype=np.float64) / w
    ys = 1.0 - 2.0 * np.arange(h + 1, dtype=np.float64) / h  # row 0 at the top
    return xs, ys


def clipped_area(h, w):
    xs, ys = texel_edges(h, w)
    x0, x1 = xs[None, :-1], xs[None, 1:]
    y1, y0 = ys[:-1, None], ys[1:, None]
    area = _below_left(x1, y1) - _below_left(x0, y1) - _below_left(x1, y0) + _below_left(x0, y0)
    # The four-term difference leaves +-1e-17 of rounding on texels wholly outside the disk:
    # those (nearest point beyond the rim) are exactly zero, and no texel is negative.
    nx = np.where((x0 <= 0) & (x1 >= 0), 0.0, np.minimum(np.abs(x0), np.abs(x1)))
    ny = np.where((y0 <= 0) & (y1 >= 0), 0.0, np.minimum(np.abs(y0), np.abs(y1)))
    return np.where(nx * nx + ny * ny >= 1.0, 0.0, np.maximum(area, 0.0))


def clipped_integral(h, w, density):
    """Integral of density(x, y) over each texel clipped to the unit disk, (h, w) float64.
    density None means 1 (the clipped area, exact)."""
    area = clipped_area(h, w)
    if density is None:
        return area
    xs, ys = texel_edges(h, w)
    X0 = np.broadcast_to(xs[None, :-1], (h, w))
    X1 = np.broadcast_to(xs[None, 1:], (h, w))
    Y1 = np.broadcast_to(ys[:-1, None], (h, w))
    Y0 = np.broadcast_to(ys[1:, None], (h, w))
    r_max = np.sqrt(np.maximum(X0 * X0, X1 * X1) + np.maximum(Y0 * Y0, Y1 * Y1))
    out = np.zeros((h, w))
    inner = r_max <= 1.0
    partial = (area > 0.0) & ~inner

    g, gw = np.polynomial.legendre.leggauss(8)
    if inner.any():
        a0, a1, b0, b1 = X0[inner], X1[inner], Y0[inner], Y1[inner]
        xs_ = 0.5 * (a0 + a1)[:, None] + 0.5 * (a1 - a0)[:, None] * g[None, :]
        ys_ = 0.5 * (b0 + b1)[:, None] + 0.5 * (b1 - b0)[:, None] * g[None, :]
        f = density(xs_[:, :, None], ys_[:, None, :])
        out[inner] = 0.25 * (a1 - a0) * (b1 - b0) * np.einsum("nij,i,j->n", f, gw, gw)

    if partial.any():
        g, gw = np.polynomial.legendre.leggauss(16)
        a0, a1, b0, b1 = X0[partial], X1[partial], Y0[partial], Y1[partial]
        # Break points in x where the rim crosses y = b0 and y = b1 (and the disk's own ends).
        cuts = []
        for b in (b0, b1):
            r = np.sqrt(np.maximum(1.0 - b * b, 0.0))
            cuts += [-r, r]
        ends = [np.clip(np.full_like(a0, e), a0, a1) for e in (-1.0, 1.0)]
        pts = np.sort(np.stack([a0, a1, *[np.clip(c, a0, a1) for c in cuts], *ends], axis=1), axis=1)
        total = np.zeros(a0.shape)
        for k in range(pts.shape[1] - 1):
            lo, hi = pts[:, k], pts[:, k + 1]
            # x = lo + (hi - lo) S(t), S(t) = 3t^2 - 2t^3: the rim's sqrt(1 - x^2) behaves like
            # sqrt(x - lo) at a piece's end; under S it becomes smooth in t.
            t = 0.5 * (g + 1.0)
            xq = lo[:, None] + (hi - lo)[:, None] * (t * t * (3.0 - 2.0 * t))[None, :]
            jac = 6.0 * t * (1.0 - t)
            rim = np.sqrt(np.maximum(1.0 - xq * xq, 0.0))
            ylo = np.maximum(b0[:, None], -rim)
            yhi = np.minimum(b1[:, None], rim)
            span = np.maximum(yhi - ylo, 0.0)
            yq = 0.5 * (ylo + yhi)[:, :, None] + 0.5 * span[:, :, None] * g[None, None, :]
            f = density(xq[:, :, None], yq)
            inner_int = 0.5 * span * np.einsum("nij,j->ni", f, gw)
            total += 0.5 * (hi - lo) * np.einsum("ni,i->n", inner_int, gw * jac)
        out[partial] = total
    return out


@functools.cache
def kernels():
    """(disk_xy, disk_inside) as warp functions: the disk coordinates of the disk layouts (x to the
    right, y up, the image square [-1, 1]^2) and 1 inside the unit disk, 0 outside."""
    import warp as wp

    @wp.func
    def disk_xy(u: float, v: float):
        return wp.vec2(2.0 * u - 1.0, 1.0 - 2.0 * v)

    @wp.func
    def disk_inside(face: int, u: float, v: float):
        p = disk_xy(u, v)
        if wp.dot(p, p) <= 1.0:
            return 1.0
        return 0.0

    return disk_xy, disk_inside
