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
are the same grid), so they are taken at the folded positions of the level's texels only (every one up
to a 32-texel face, else a grid dense at the face's edges, read bilinearly: grid_coords), and only
where the light is (the texels holding all but NORM_LIGHT_TAIL of sum omega |a|^2).

The level's term, at its replica subset (X the chain's radiance, omega the texels' solid angles),

    e_norm^2 = sum_i omega_i |a_i (1 - N / C_i)|^2 / sum_i omega_i |X_i|^2,

joins the light cut's error in level_error (both deterministic, both at the subset). It is a bias
that can add to or cancel the blur (studio_small_09's draft level 1: estimated at 1.45x the measured
error with it, 1.22x without); it is counted in quadrature, as the other terms are.
"""

import numpy as np

# THETA_2 of the taper in units of the lobe's half-width at half maximum (see the module docstring):
# against the whole texel-centre sum (tests/products/test_specular_normaliser.py) the windowed C(n) - N
# is within 1 % of its largest value at 6 (r 0.2 from a 64 source, r 0.125 from a 256 one, r 0.2 from
# a 128 one; 4: 2-6 %, 8: 0.2-0.3 % at 2-3x the texels).
NORM_WINDOW = 6.0
NORM_TERM = True  # False: no normaliser term (the estimate of before, for measuring its effect)
NORM_TILE = 4  # source texels per side of the tiles the window is gathered from (8: 4.6x the texels at 256)
NORM_BLOCK = 8  # tiles per side of the blocks that are looked at first
NORM_QUAD = 4096  # points of the taper integral's quadrature in theta


def _taper(u, u1, u2):
    """phi as a function of u = 1 - n.l: 1 up to u1, a quintic smoothstep to 0 at u2 (C2)."""
    s = np.clip((u - u1) / (u2 - u1), 0.0, 1.0)
    return 1.0 - s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def _dots(a, b):
    """(len(a), len(b)) dot products of two sets of 3-vectors, without BLAS: a (P, 3) @ (3, K) that
    small runs the BLAS's threads, which cost more than the products on a loaded machine."""
    return a[:, 0, None] * b[None, :, 0] + a[:, 1, None] * b[None, :, 1] + a[:, 2, None] * b[None, :, 2]


def _unit64(d):
    d = np.asarray(d, np.float64)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _cube_table(f, s, t):
    """Unit directions (K, 3) of cube face f (K,) at s, t in [-1, 1] (bake/layouts/cube.py cube_to_dir)."""
    d = np.empty((len(f), 3))
    for face in range(6):
        m = np.nonzero(f == face)[0]
        if m.size:
            ss, tt = s[m], t[m]
            one = np.ones_like(ss)
            d[m] = np.stack(((one, -tt, -ss), (-one, -tt, ss), (ss, one, tt), (ss, -one, -tt), (ss, -tt, one),
                             (-ss, -tt, -one))[face], axis=-1)
    return _unit64(d)


def cube_directions(h, w, index):
    """Unit texel-centre directions (K, 3) float64 of a cube's flat texel indices, in numpy: the
    layout's face table (bake/layouts/cube.py cube_to_dir) at u = (x + 1/2) / w, v = (y + 1/2) / h.
    (The exact convolution's directions are the same in float32: ~1e-7 apart, ~1e-4 of C - N.)"""
    index = np.asarray(index, np.int64)
    return _cube_table(index // (w * h), 2.0 * ((index % w) + 0.5) / w - 1.0, 2.0 * (((index // w) % h) + 0.5) / h - 1.0)


def cube_solid_angles(h, w, index):
    """Exact solid angles of a cube's flat texel indices (bake/layouts/cube.py texel_solid_angle:
    A(s, t) = atan2(s t, sqrt(s^2 + t^2 + 1)) at the texel's corners; every face has the same)."""
    from bake.layouts.cube import _area

    index = np.asarray(index, np.int64)
    x, y = index % w, (index // w) % h

    def area(i, j):
        return _area(-1.0 + 2.0 * i / w, -1.0 + 2.0 * j / h)

    return area(x + 1, y + 1) - area(x, y + 1) - area(x + 1, y) + area(x, y)


def _ggx_weight(c, alpha):
    """bake.products.specular.lobe_weight("ggx", c, alpha): W(c) up to a constant, 0 below the
    horizon (here, not imported from there: that package imports this module)."""
    from bake.brdf import ggx_lobe_nv

    c = np.asarray(c, dtype=np.float64)
    return np.where(c > 0.0, ggx_lobe_nv(c, alpha), 0.0)


def level_directions(layout, h, w, index):
    """Unit texel-centre directions (K, 3) float64 of a level's flat texel indices."""
    if layout == "cube":
        return cube_directions(h, w, index)
    from bake.resample import directions

    return _unit64(directions(layout, h, w, index))


class SourceGrid:
    """The working source's texels cut into tiles of NORM_TILE x NORM_TILE, for gathering the texels
    within an angle of a direction: per tile a centre direction and a radius (an angle) no member's
    centre is beyond, and blocks of NORM_BLOCK x NORM_BLOCK tiles with the same, so that a window
    looks at the tiles of the blocks it reaches only. Cube: centres are the directions of the
    squares' middles, radii the angle to their farthest corner member (the points of a face plane
    within an angle of a direction form an ellipse, convex, so a square's farthest point is a vertex;
    a tile's radius is the same at its position on every face), all computed when first reached, as
    are the members' directions; other layouts: every texel's direction, one tile per block."""

    def __init__(self, layout, h, w, omega=None):
        from bake import layouts

        faces = layouts.get(layout).faces
        t = max(1, min(NORM_TILE, h, w))
        while h % t or w % t:
            t -= 1
        ty, tx = h // t, w // t
        bt = max(1, min(NORM_BLOCK, ty, tx)) if layout == "cube" else 1
        while ty % bt or tx % bt:
            bt -= 1
        self.layout, self.h, self.w, self.faces, self.t, self.ty, self.tx, self.bt = layout, h, w, faces, t, ty, tx, bt
        oy, ox = np.meshgrid(np.arange(t), np.arange(t), indexing="ij")
        self.offsets = (oy * w + ox).reshape(-1)
        ntiles = faces * ty * tx
        self._dirs = np.empty((ntiles, t * t, 3))
        self._om = np.empty((ntiles, t * t))
        self._have = np.zeros(ntiles, bool)
        f, by, bx = np.meshgrid(np.arange(faces), np.arange(ty // bt), np.arange(tx // bt), indexing="ij")
        f, by, bx = f.reshape(-1), by.reshape(-1), bx.reshape(-1)
        oy, ox = np.meshgrid(np.arange(bt), np.arange(bt), indexing="ij")
        self.block_tiles = ((f[:, None] * ty + by[:, None] * bt + oy.reshape(1, -1)) * tx + bx[:, None] * bt + ox.reshape(1, -1))
        self.centre, self.radius = np.zeros((ntiles, 3)), np.zeros(ntiles)
        if layout == "cube":
            self._omega = None  # (computed per texel, cube_solid_angles)
            self.block_centre, self.block_radius = self._squares(f, by * bt * t, bx * bt * t, bt * t)
            self._tile_ok = np.zeros(ntiles, bool)
        else:
            om = layouts.get(layout).texel_solid_angle(h, w) if omega is None else omega
            self._omega = np.asarray(om, np.float64).reshape(-1)
            every = np.arange(ntiles)
            self._dirs[:] = level_directions(layout, h, w, self.members(every).reshape(-1)).reshape(ntiles, -1, 3)
            self._om[:] = self._omega[self.members(every)]
            self._have[:] = True
            c = self._dirs.sum(axis=1)
            self.centre = c / np.linalg.norm(c, axis=1, keepdims=True)
            self.radius = np.arccos(np.clip(np.min(np.einsum("tkc,tc->tk", self._dirs, self.centre), axis=1), -1.0, 1.0)) + 1e-9
            self.block_centre, self.block_radius = self.centre, self.radius
            self._tile_ok = np.ones(ntiles, bool)

    def _squares(self, f, y0, x0, side):
        """Centre directions and radii of cube squares of `side` texels from texel (y0, x0) of face f."""
        h, w = self.h, self.w
        centre = _cube_table(f, 2.0 * (x0 + 0.5 * side) / w - 1.0, 2.0 * (y0 + 0.5 * side) / h - 1.0)
        first = (f * h + y0) * w + x0
        corners = first[:, None] + np.array([0, side - 1, (side - 1) * w, (side - 1) * w + side - 1])[None, :]
        cd = cube_directions(h, w, corners.reshape(-1)).reshape(len(f), 4, 3)
        return centre, np.arccos(np.clip(np.min(np.einsum("tkc,tc->tk", cd, centre), axis=1), -1.0, 1.0)) + 1e-9

    def tiles_near(self, points, reach):
        """(point, tile) pairs (two (K,) arrays) of the tiles of the blocks whose centre is within reach
        + their radius of each unit direction of points (P, 3), the tiles' centres and radii computed."""
        p, blocks = np.nonzero(_dots(points, self.block_centre) >= np.cos(np.minimum(np.pi, reach + self.block_radius))[None, :])
        k = self.block_tiles.shape[1]
        tiles = self.block_tiles[blocks].reshape(-1)
        u = np.unique(tiles)
        need = u[~self._tile_ok[u]]
        if need.size:
            f, rest = need // (self.ty * self.tx), need % (self.ty * self.tx)
            self.centre[need], self.radius[need] = self._squares(f, (rest // self.tx) * self.t, (rest % self.tx) * self.t, self.t)
            self._tile_ok[need] = True
        return np.repeat(p, k), tiles

    def base(self, tiles):
        """Flat index of each tile's first texel."""
        f, rest = tiles // (self.ty * self.tx), tiles % (self.ty * self.tx)
        return (f * self.h + (rest // self.tx) * self.t) * self.w + (rest % self.tx) * self.t

    def omega(self, index):
        """Exact solid angles of the source's flat texel indices."""
        if self._omega is None:
            return cube_solid_angles(self.h, self.w, index)
        return self._omega[np.asarray(index)]

    def members(self, tiles):
        """(len(tiles), t*t) flat texel indices of `tiles`."""
        return self.base(np.asarray(tiles))[:, None] + self.offsets[None, :]

    def tile_dirs(self, tiles):
        """(len(tiles), t*t, 3) member directions and (len(tiles), t*t) solid angles of `tiles`, each
        tile's computed once."""
        u = np.unique(tiles)
        need = u[~self._have[u]]
        if need.size:
            m = self.members(need).reshape(-1)
            self._dirs[need] = level_directions(self.layout, self.h, self.w, m).reshape(need.size, -1, 3)
            self._om[need] = self.omega(m).reshape(need.size, -1)
            self._have[need] = True
        return self._dirs[tiles], self._om[tiles]


def centre_sum_excess(grid, alpha, points, half_width):
    """C(n) - N at unit directions `points` (P, 3) for the GGX lobe of `alpha` (lobe_weight's scale):
    the tapered texel-centre sum near each point less the taper's integral (module docstring). The
    taper is taken in u = 1 - n.l (smooth in the angle too), 1 up to the angle THETA_2 / 2, 0 from
    THETA_2 on, so no arccos is taken per texel."""
    t2 = min(np.pi, NORM_WINDOW * half_width)
    u1, u2 = 1.0 - np.cos(0.5 * t2), 1.0 - np.cos(t2)
    # 2 pi int_0^THETA_2 W(cos t) phi(1 - cos t) sin t dt, Simpson's rule in t (NORM_QUAD even)
    th = np.linspace(0.0, t2, NORM_QUAD + 1)
    f = _ggx_weight(np.cos(th), alpha) * _taper(1.0 - np.cos(th), u1, u2) * np.sin(th)
    simpson = np.ones(NORM_QUAD + 1)
    simpson[1:-1:2], simpson[2:-1:2] = 4.0, 2.0
    integral = 2.0 * np.pi * float(np.sum(simpson * f)) * t2 / (3.0 * NORM_QUAD)
    pts = np.asarray(points, np.float64)
    # the tiles with a member within THETA_2 of a point: angle(point, centre) <= THETA_2 + radius,
    # among those of the blocks that reach that far
    p, tiles = grid.tiles_near(pts, t2)
    keep = np.einsum("kc,kc->k", pts[p], grid.centre[tiles]) >= np.cos(np.minimum(np.pi, t2 + grid.radius[tiles]))
    p, tiles = p[keep], tiles[keep]
    d, om = grid.tile_dirs(tiles)
    c = np.einsum("pkc,pc->pk", d, pts[p]).reshape(-1)
    inside = np.nonzero(c > 1.0 - u2)[0]  # (the taper is 0 beyond THETA_2)
    c = c[inside]
    s = _ggx_weight(c, alpha) * _taper(1.0 - c, u1, u2) * om.reshape(-1)[inside]
    return np.bincount(np.repeat(p, grid.t * grid.t)[inside], weights=s, minlength=len(pts)) - integral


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
    effect reaches a few lobe widths, ~2 texels of a level half its source) and NORM_GRID_STEPS geometric steps to
    the middle, between which it is interpolated bilinearly (it is smooth there: 0.5 -> 0.03 % over
    the first 8 texels of a 128 level, r 0.125)."""
    if half <= NORM_EXACT_HALF:
        return np.arange(half)
    return np.unique(np.concatenate([np.arange(4), np.round(np.geomspace(4, half - 1, NORM_GRID_STEPS)).astype(np.int64)]))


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
        g = grid_coords(h // 2)
        fx, fy = _cube_fold(index, h, w)
        (x0, x1, tx), (y0, y1, ty) = _interp_axis(g, fx), _interp_axis(g, fy)
        # the grid points these texels are read from (only those are computed), symmetric in x <-> y
        corners = [(x0, y0), (x1, y0), (x0, y1), (x1, y1)]
        keys = [np.minimum(a, b) * len(g) + np.maximum(a, b) for a, b in corners]
        uniq, inv = np.unique(np.concatenate(keys), return_inverse=True)
        pts = level_directions(layout, h, w, g[uniq % len(g)] * w + g[uniq // len(g)])  # x = g[lo] <= y = g[hi]
        excess = centre_sum_excess(grid, alpha, pts, half_width)
        v = (excess / (norm + excess))[inv].reshape(4, -1)
        return (1 - tx) * (1 - ty) * v[0] + tx * (1 - ty) * v[1] + (1 - tx) * ty * v[2] + tx * ty * v[3]
    excess = centre_sum_excess(grid, alpha, directions, half_width)
    return excess / (norm + excess)


def light_part(directions, index, h, w, ldir, lrad, first, count, shift, tiles_w, tiles_h, alpha, inv_norm):
    """a(n) = sum_j W(n.l_j) Phi_j / N at the level's flat texels `index` ((m,), unit directions
    (m, 3)) over the lights each texel reads in the chain (its tile's light cut: `first` / `count`
    per tile, the kernel's addressing, kernels/prefilter.py make_filtered): (m, 3) float64."""
    index = np.asarray(index, np.int64)
    x = index % w
    y = (index // w) % h
    f = index // (w * h)
    tile = (f * tiles_h + (y >> shift)) * tiles_w + (x >> shift)
    n0, c0 = np.asarray(first, np.int64)[tile], np.asarray(count, np.int64)[tile]
    rows = np.repeat(np.arange(len(index)), c0)
    j = np.repeat(n0 - np.cumsum(c0) + c0, c0) + np.arange(int(c0.sum()))
    c = np.einsum("kc,kc->k", np.asarray(ldir, np.float64)[j], np.asarray(directions, np.float64)[rows])
    wt = _ggx_weight(c, alpha) * inv_norm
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
# x the largest |1 - N / C| at three folded positions (the face's corner, the middle of its edge and its
# middle: on every level measured -- r 0.2 from 32, 64 and 128 sources, 0.25 from 64, 0.125 from 256 --
# the face's largest was the corner's where the lobe is wider than a texel, the middle's where not) x the light part's
# share sqrt(sum omega |a|^2 / sum omega |X|^2), is compared with the rest of the estimate: at or under
# NORM_GATE of it the term would change the estimate by at most sqrt(1 + NORM_GATE^2) - 1 (12 %;
# typically the RMS ratio is 1/5 of the largest, under 1 %), and is left out (recorded as 0). That is
# the 256 chain's level 1 (r 0.125 from a 256 source: the corner's 0.05 %, the estimates >= 0.1 %),
# except where the rest is itself ~1e-4 (studio_small_09: computed, 0.0008 % against 0.0052 %).
# (The probes are not a proven bound of the face's largest ratio: a lobe between those regimes could
# peak elsewhere; the margin covers a 25 % miss.) NORM_EXACT_HALF, NORM_GRID_STEPS: grid_coords.
NORM_EXACT_HALF = 16
NORM_GRID_STEPS = 4
NORM_GATE = 0.5
NORM_BOUND_MARGIN = 1.25
NORM_LIGHT_TAIL = 1e-5


class LevelNormaliser:
    """The normaliser term of one level (its replica subset, its lights), computed lazily and kept
    for the level's re-runs (it depends on the level, its lobe and its lights, not on the samples)."""

    def __init__(self, grid, layout, h, w, index, alpha, norm, half_width, lights):
        self.grid, self.layout, self.h, self.w, self.index = grid, layout, h, w, np.asarray(index, np.int64)
        self.alpha, self.norm, self.half_width = alpha, norm, half_width
        self.dirs = level_directions(layout, h, w, self.index)
        self.lights, self._light = lights, None
        self.ratio = None
        self.peak = None

    @property
    def light(self):
        """The light part a(n) at the replica subset (m, 3), computed when first asked for."""
        if self._light is None:
            d, r, first, count, shift, tw, th = self.lights
            self._light = light_part(self.dirs, self.index, self.h, self.w, d, r, first, count, shift, tw, th, self.alpha,
                                     1.0 / self.norm)
        return self._light

    def _peak(self):
        if self.peak is None:
            if self.layout == "cube" and self.h == self.w and self.h >= 2:
                m = self.h // 2 - 1
                fold = [(0, 0), (0, m), (m, m)]
                idx = np.array([y * self.w + x for x, y in fold])
                ex = centre_sum_excess(self.grid, self.alpha, level_directions(self.layout, self.h, self.w, idx), self.half_width)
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
        # (the share is at most 1, a <= X: the peak alone gates first, without the light part)
        if NORM_BOUND_MARGIN * self._peak() <= NORM_GATE * rest:
            return 0.0
        share = float(np.sqrt(np.sum(w[:, None] * self.light * self.light) / den))
        if share == 0.0 or NORM_BOUND_MARGIN * share * self._peak() <= NORM_GATE * rest:
            return 0.0
        if self.ratio is None:
            # the ratio where the light is: the texels holding all but NORM_LIGHT_TAIL of sum omega |a|^2
            # (the rest take the probes' largest, a bound: their share of the term is under NORM_LIGHT_TAIL)
            wa = w * np.sum(self.light * self.light, axis=1)
            order = np.argsort(-wa, kind="stable")
            cum = np.cumsum(wa[order])
            keep = np.sort(order[: int(np.searchsorted(cum, (1.0 - NORM_LIGHT_TAIL) * cum[-1])) + 1])
            self.ratio = np.full(len(self.index), self.peak if np.isfinite(self.peak) else 0.0)
            if not np.isfinite(self.peak):
                keep = np.arange(len(self.index))
            self.ratio[keep] = norm_ratio(self.grid, self.layout, self.h, self.w, self.index[keep], self.alpha, self.norm,
                                          self.half_width, self.dirs[keep])
        return norm_error(data, self.index, omega, self.light, self.ratio)

