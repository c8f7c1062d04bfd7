"""The lights' normaliser: the part of a level's error that lies between the chain's exact int W and the
texel-centre sum the exact convolution divides by (issue 15, docs/specular.md "The last two estimate
misses (session 8)").

The chain adds each exact light j through the lobe as W(n.l_j) Phi_j / N with N = int W d omega (the
closed form, lobe_norm); the exact convolution (quality="reference", the kernel the error is measured
against) divides its whole texel-centre sum by its own quadrature of the same integral,

    C(n) = sum_j W(n.l_j) omega_j        (every source texel j, omega_j its exact solid angle),

so the two light parts differ by a(n) (1 - N / C(n)), a(n) = sum_j W(n.l_j) Phi_j / N the chain's light
part. (The sampled part is a self-normalised estimate, sum_k w_k L_k / sum_k w_k, and the reference's
sampled part a ratio of two centre sums of the same texels: that difference is the texel-scale
quadrature the spot check and the blur probes see.) It is deterministic, not noise: no replica or probe
pass sees it, and it is the whole of studio_small_09's level-1 miss (0.016 % of 0.013 % measured).

C(n) - N is computed from the source texels near n only. W = W phi + W (1 - phi) with a smooth taper
phi(theta) of the angle to n (1 below THETA_2 / 2, a quintic smoothstep to 0 at THETA_2, THETA_2 =
NORM_WINDOW x the lobe's half-width at half maximum); the centre sum of the far part W (1 - phi) is taken
as its integral (its centre-rule error falls as (h a)^2 / THETA_2^4 for W ~ 1 / theta^4 there), so

    C(n) - N ~= sum_{j near n} W(n.l_j) phi_j omega_j - 2 pi int_0^THETA_2 W(cos t) phi(t) sin t dt,

the last a 1D quadrature. Only narrow GGX lobes (the down probes' levels, narrow_lobe) carry a normaliser
difference worth a term: it falls as (texel / lobe width)^2 (0.023 % RMS, 0.12 % at a cube corner, for
r 0.2 from a 64 source; Charlie and Lambert lobes are never narrow). On a cube the texel-centre sums are
the same on every face and symmetric under x <-> w - 1 - x, y <-> h - 1 - y, x <-> y (the source's faces
are the same grid), so they are taken at the folded positions of the level's texels only.
"""

import numpy as np

# THETA_2 of the taper in units of the lobe's half-width at half maximum (see the module docstring):
# against the whole texel-centre sum (tests/products/test_specular_normaliser.py) the windowed C(n) - N
# is within 1 % of its largest value at 6 (r 0.2 from a 64 source, r 0.125 from a 256 one, r 0.2 from
# a 128 one; 4: 2-6 %, 8: 0.2-0.3 % at 2-3x the texels).
NORM_WINDOW = 6.0
NORM_TERM = True  # False: no normaliser term (the estimate of before, for measuring its effect)
NORM_TILE = 8  # source texels per side of the tiles the window is gathered from
NORM_QUAD = 4096  # points of the taper integral's quadrature in theta


def _taper(u, u1, u2):
    """phi as a function of u = 1 - n.l: 1 up to u1, a quintic smoothstep to 0 at u2 (C2)."""
    s = np.clip((u - u1) / (u2 - u1), 0.0, 1.0)
    return 1.0 - s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def _unit64(d):
    d = np.asarray(d, np.float64)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


class SourceGrid:
    """The working source's texels cut into tiles of NORM_TILE x NORM_TILE, for gathering the texels
    within an angle of a direction: per tile a centre direction and a radius (an angle) no member's
    centre is beyond. The members' directions (the exact convolution's: float32 texel centres,
    normalised in float64) and solid angles are computed only for the tiles a window reaches, and kept.
    Cube tiles: centre = the tile's middle texel, radius = (t / sqrt 2 + 1) texel widths of the face
    centre (the widest texels: the cube's texel angle is at most 2 / w); other layouts: every texel's
    direction, the exact largest angle."""

    def __init__(self, layout, h, w, omega):
        from bake.products.specular import texel_directions

        faces = int(np.asarray(omega).size // (h * w))
        t = max(1, min(NORM_TILE, h, w))
        while h % t or w % t:
            t -= 1
        ty, tx = h // t, w // t
        f, yy, xx = np.meshgrid(np.arange(faces), np.arange(ty), np.arange(tx), indexing="ij")
        base = (f * h + yy * t) * w + xx * t  # flat index of each tile's first texel
        oy, ox = np.meshgrid(np.arange(t), np.arange(t), indexing="ij")
        self.members = (base.reshape(-1, 1) + (oy * w + ox).reshape(1, -1)).astype(np.int64)  # (tiles, t*t)
        self.omega = np.asarray(omega, np.float64).reshape(-1)
        self.layout, self.h, self.w, self.faces = layout, h, w, faces
        if layout == "cube":
            mid = base.reshape(-1) + (t // 2) * w + t // 2
            self.centre = _unit64(texel_directions(layout, h, w, mid))
            self.radius = np.full(len(mid), (t / np.sqrt(2.0) + 1.0) * 2.0 / w)
            self._dirs = np.zeros((len(mid), t * t, 3))
            self._have = np.zeros(len(mid), bool)
        else:
            d = _unit64(texel_directions(layout, h, w, np.arange(faces * h * w)))
            md = d[self.members]
            c = md.sum(axis=1)
            self.centre = c / np.linalg.norm(c, axis=1, keepdims=True)
            self.radius = np.arccos(np.clip(np.min(np.einsum("tkc,tc->tk", md, self.centre), axis=1), -1.0, 1.0)) + 1e-9
            self._dirs, self._have = md, np.ones(len(md), bool)

    def tile_dirs(self, tiles):
        """(len(tiles), t*t, 3) member directions of `tiles`, each tile's computed once."""
        from bake.products.specular import texel_directions

        u = np.unique(tiles)
        need = u[~self._have[u]]
        if need.size:
            d = _unit64(texel_directions(self.layout, self.h, self.w, self.members[need].reshape(-1)))
            self._dirs[need] = d.reshape(need.size, -1, 3)
            self._have[need] = True
        return self._dirs[tiles]


def centre_sum_excess(grid, alpha, points, half_width):
    """C(n) - N at unit directions `points` (P, 3) for the GGX lobe of `alpha` (lobe_weight's scale):
    the tapered texel-centre sum near each point less the taper's integral (module docstring). The
    taper is taken in u = 1 - n.l (smooth in the angle too), 1 up to the angle THETA_2 / 2, 0 from
    THETA_2 on, so no arccos is taken per texel."""
    from bake.products.specular import lobe_weight

    t2 = min(np.pi, NORM_WINDOW * half_width)
    u1, u2 = 1.0 - np.cos(0.5 * t2), 1.0 - np.cos(t2)
    # 2 pi int_0^THETA_2 W(cos t) phi(1 - cos t) sin t dt, Simpson's rule in t (NORM_QUAD even)
    th = np.linspace(0.0, t2, NORM_QUAD + 1)
    f = lobe_weight("ggx", np.cos(th), alpha) * _taper(1.0 - np.cos(th), u1, u2) * np.sin(th)
    simpson = np.ones(NORM_QUAD + 1)
    simpson[1:-1:2], simpson[2:-1:2] = 4.0, 2.0
    integral = 2.0 * np.pi * float(np.sum(simpson * f)) * t2 / (3.0 * NORM_QUAD)
    pts = np.asarray(points, np.float64)
    # the tiles with a member within THETA_2 of a point: angle(point, centre) <= THETA_2 + radius
    p, tiles = np.nonzero(pts @ grid.centre.T >= np.cos(np.minimum(np.pi, t2 + grid.radius))[None, :])
    c = np.einsum("pkc,pc->pk", grid.tile_dirs(tiles), pts[p])
    s = np.sum(lobe_weight("ggx", c, alpha) * _taper(1.0 - c, u1, u2) * grid.omega[grid.members[tiles]], axis=1)
    return np.bincount(p, weights=s, minlength=len(pts)) - integral


def _cube_fold(index, h, w):
    """Folded (x, y) of a cube level's flat texel indices (faces alike, x <= y, both in the first half)."""
    x = index % w
    y = (index // w) % h
    x = np.minimum(x, w - 1 - x)
    y = np.minimum(y, h - 1 - y)
    return np.minimum(x, y), np.maximum(x, y)


def grid_coords(half):
    """The folded coordinates at which a cube level's ratio is computed: every one of a face of at
    most 2 NORM_EXACT_HALF texels; beyond, 0 .. 3 (where the face's edge moves it fast: the edge's
    effect reaches a few lobe widths, ~2 texels of a level half its source) and 8 geometric steps to
    the middle, between which it is interpolated bilinearly (it is smooth there: 0.5 -> 0.03 % over
    the first 8 texels of a 128 level, r 0.125)."""
    if half <= NORM_EXACT_HALF:
        return np.arange(half)
    return np.unique(np.concatenate([np.arange(4), np.round(np.geomspace(4, half - 1, 8)).astype(np.int64)]))


def _interp_axis(g, x):
    """(lower index, upper index, weight of the upper) of x in the increasing grid g (x within it)."""
    j = np.clip(np.searchsorted(g, x, side="right") - 1, 0, len(g) - 1)
    k = np.minimum(j + 1, len(g) - 1)
    span = (g[k] - g[j]).astype(np.float64)
    t = np.where(span > 0, (x - g[j]) / np.where(span > 0, span, 1.0), 0.0)
    return j, k, t


def norm_ratio(grid, layout, h, w, index, alpha, norm, half_width, directions=None):
    """1 - N / C(n) at the level's flat texel indices `index` (faces of h x w texels), N = int W
    (lobe_norm). On a cube (square faces, h >= 2) it is computed at face 0's texels of the folded
    grid (grid_coords) and read bilinearly in it; otherwise at `directions` (len(index), 3), the
    texels' unit directions."""
    index = np.asarray(index, np.int64)
    if layout == "cube" and h == w and h >= 2:
        from bake.products.specular import texel_directions

        g = grid_coords(h // 2)
        gi, gj = np.meshgrid(np.arange(len(g)), np.arange(len(g)), indexing="ij")
        keep = gi <= gj
        pts = _unit64(texel_directions(layout, h, w, g[gj[keep]] * w + g[gi[keep]]))  # x = g[i] <= y = g[j]
        excess = centre_sum_excess(grid, alpha, pts, half_width)
        table = np.zeros((len(g), len(g)))
        table[gi[keep], gj[keep]] = excess / (norm + excess)
        table = np.where(keep, table, table.T)  # symmetric under x <-> y
        fx, fy = _cube_fold(index, h, w)
        (x0, x1, tx), (y0, y1, ty) = _interp_axis(g, fx), _interp_axis(g, fy)
        return ((1 - tx) * (1 - ty) * table[x0, y0] + tx * (1 - ty) * table[x1, y0]
                + (1 - tx) * ty * table[x0, y1] + tx * ty * table[x1, y1])
    excess = centre_sum_excess(grid, alpha, directions, half_width)
    return excess / (norm + excess)


def light_part(directions, index, h, w, ldir, lrad, first, count, shift, tiles_w, tiles_h, alpha, inv_norm):
    """a(n) = sum_j W(n.l_j) Phi_j / N at the level's flat texels `index` ((m,), unit directions
    (m, 3)) over the lights each texel reads in the chain (its tile's light cut: `first` / `count`
    per tile, the kernel's addressing, kernels/prefilter.py make_filtered): (m, 3) float64."""
    from bake.products.specular import lobe_weight

    index = np.asarray(index, np.int64)
    x = index % w
    y = (index // w) % h
    f = index // (w * h)
    tile = (f * tiles_h + (y >> shift)) * tiles_w + (x >> shift)
    n0, c0 = np.asarray(first, np.int64)[tile], np.asarray(count, np.int64)[tile]
    rows = np.repeat(np.arange(len(index)), c0)
    j = np.repeat(n0 - np.cumsum(c0) + c0, c0) + np.arange(int(c0.sum()))
    c = np.einsum("kc,kc->k", np.asarray(ldir, np.float64)[j], np.asarray(directions, np.float64)[rows])
    wt = lobe_weight("ggx", c, alpha) * inv_norm
    rad = np.asarray(lrad, np.float64)[j]
    return np.stack([np.bincount(rows, weights=wt * rad[:, k], minlength=len(index)) for k in range(3)], axis=1)


def norm_error(data, index, omega, light, ratio):
    """e_norm of a level: sqrt(sum_i omega_i |a_i r_i|^2 / sum_i omega_i |X_i|^2) over the subset
    `index` (its light part a (m, 3) and ratio r = 1 - N / C (m,)) against the level's radiance."""
    x = np.asarray(data, np.float64).reshape(-1, 3)[index]
    w = np.asarray(omega, np.float64).reshape(-1)[index]
    den = float(np.sum(w[:, None] * x * x))
    if den <= 0.0:  # an all-black level
        return 0.0
    d = np.asarray(light, np.float64) * np.asarray(ratio, np.float64)[:, None]
    return float(np.sqrt(np.sum(w[:, None] * d * d) / den))


# The gate: a level's term is computed in full only where it can matter. Its bound, NORM_BOUND_MARGIN
# x the largest |1 - N / C| at a few folded positions (corner, edges, diagonal, middle: the corner's is
# the largest where the lobe is wider than a texel, the middle's where it is not) x the light part's
# share sqrt(sum omega |a|^2 / sum omega |X|^2), is compared with the rest of the estimate: at or under
# NORM_GATE of it the term would change the estimate by at most sqrt(1 + NORM_GATE^2) - 1 (12 %;
# typically the RMS ratio is 1/5 of the largest, under 1 %), and is left out (recorded as 0). That is
# the 256 chain's level 1 (r 0.125 from a 256 source: the corner's 0.05 %, the estimates >= 0.1 %).
NORM_EXACT_HALF = 16
NORM_GATE = 0.5
NORM_BOUND_MARGIN = 1.25


class LevelNormaliser:
    """The normaliser term of one level (its replica subset, its lights), computed lazily and kept
    for the level's re-runs (it depends on the level, its lobe and its lights, not on the samples)."""

    def __init__(self, grid, layout, h, w, index, alpha, norm, half_width, lights):
        from bake.products.specular import texel_directions

        self.grid, self.layout, self.h, self.w, self.index = grid, layout, h, w, np.asarray(index, np.int64)
        self.alpha, self.norm, self.half_width = alpha, norm, half_width
        self.dirs = _unit64(texel_directions(layout, h, w, self.index))
        d, r, first, count, shift, tw, th = lights
        self.light = light_part(self.dirs, self.index, h, w, d, r, first, count, shift, tw, th, alpha, 1.0 / norm)
        self.ratio = None
        self.peak = None

    def _peak(self):
        from bake.products.specular import texel_directions

        if self.peak is None:
            if self.layout == "cube" and self.h == self.w and self.h >= 2:
                m = self.h // 2 - 1
                fold = [(0, 0), (0, 1), (1, 1), (0, m // 2), (m // 2, m // 2), (0, m), (m // 2, m), (m, m)]
                idx = np.array([y * self.w + x for x, y in fold])
                ex = centre_sum_excess(self.grid, self.alpha, _unit64(texel_directions(self.layout, self.h, self.w, idx)),
                                       self.half_width)
                self.peak = float(np.max(np.abs(ex / (self.norm + ex))))
            else:
                self.peak = float("inf")  # no gate: the term in full
        return self.peak

    def error(self, data, omega, rest):
        """e_norm, or 0 where its bound is at most NORM_GATE x `rest` (the level's other terms)."""
        x = np.asarray(data, np.float64).reshape(-1, 3)[self.index]
        w = np.asarray(omega, np.float64).reshape(-1)[self.index]
        den = float(np.sum(w[:, None] * x * x))
        if den <= 0.0:
            return 0.0
        share = float(np.sqrt(np.sum(w[:, None] * self.light * self.light) / den))
        if share == 0.0 or NORM_BOUND_MARGIN * share * self._peak() <= NORM_GATE * rest:
            return 0.0
        if self.ratio is None:
            self.ratio = norm_ratio(self.grid, self.layout, self.h, self.w, self.index, self.alpha, self.norm,
                                    self.half_width, self.dirs)
        return norm_error(data, self.index, omega, self.light, self.ratio)

