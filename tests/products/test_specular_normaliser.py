"""The lights' normaliser term of the specular error estimate (bake/products/specular/normaliser.py,
issue 15): the chain divides each exact light by int W, the exact convolution by its own texel-centre
sum C(n) = sum_j W(n.l_j) omega_j; the term is their difference at the replica subset. Checked against
float64 numpy twins written from the maths (the textbook GGX D of tests/reference/specular_ref.py, every
source texel, int W by quadrature), plus the whole-level replica subset of narrow small levels."""

import os

import numpy as np
import pytest

from bake.envmap import EnvMap
from bake.products import specular as S
from bake.products.specular import normaliser as NZ
from reference import specular_ref as ref

DATA = os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared", "data")

# Tolerances
# The windowed C(n) - N against the whole texel-centre sum: the far part's centre-rule error and the
# taper's quadrature, measured <= 1.0 % of the largest |C - N| over a face at NORM_WINDOW 6 (r 0.2
# from a 64 source, r 0.125 from 128 and 256 sources). 2 % of the largest leaves room for
# the twin's own directions (exact float64 against the kernels' float32 texel centres: ~1e-7 in n.l,
# ~1e-4 of C - N at these widths).
EXCESS_RTOL_OF_MAX = 0.02
# The folded grid's bilinear reading of a level larger than 2 NORM_EXACT_HALF (64 level from a 128
# source, r 1/6): measured 6 % of the RMS ratio; the term is an RMS of it (weighted), so 10 %.
INTERP_RTOL_OF_RMS = 0.10


def twin_ratio(src_n, out_dirs, alpha):
    """1 - N / C(n) from the maths: C(n) = sum_j W(n.l_j) omega_j over every texel of a src_n cube
    (exact solid angles), N = 2 pi int_0^pi W(cos t) sin t dt (Simpson, 2e5 intervals in t^(1/2))."""
    d = ref.cube_directions(src_n).reshape(-1, 3)
    om = EnvMap("cube", np.zeros((6, src_n, src_n, 3), np.float32)).solid_angles().reshape(-1)
    c = np.concatenate([ref.lobe("ggx", out_dirs[i:i + 64] @ d.T, alpha) @ om for i in range(0, len(out_dirs), 64)])
    k = 200000
    s = np.linspace(0.0, np.sqrt(np.pi / 2.0), k + 1)  # t = s^2: dense where the narrow lobe is
    t = s * s
    f = ref.lobe("ggx", np.cos(t), alpha) * np.sin(t) * 2.0 * s
    wts = np.ones(k + 1)
    wts[1:-1:2], wts[2:-1:2] = 4.0, 2.0
    n = 2.0 * np.pi * np.sum(wts * f) * (s[1] - s[0]) / 3.0
    return 1.0 - n / c


def _grid(src_n):
    return NZ.SourceGrid("cube", src_n, src_n)


def test_cube_geometry_matches_the_layout():
    """The numpy cube directions and one face's solid angles (what the windows are summed with) against
    the twin's OpenGL face table and the layout's exact solid angles (EnvMap.solid_angles)."""
    for n in (2, 16, 64):
        np.testing.assert_allclose(NZ.cube_directions(n, n, np.arange(6 * n * n)), ref.cube_directions(n).reshape(-1, 3), atol=1e-15)
        om = EnvMap("cube", np.zeros((6, n, n, 3), np.float32)).solid_angles()
        np.testing.assert_allclose(NZ.cube_solid_angles(n, n, np.arange(6 * n * n)), om.reshape(-1), rtol=1e-12)
        g = NZ.SourceGrid("cube", n, n)
        np.testing.assert_allclose(g.omega(np.arange(6 * n * n)), om.reshape(-1), rtol=1e-12)
        # every member of a tile is within its radius of its centre
        every = g.tiles_near(np.array([[1.0, 0.0, 0.0]]), np.pi)[1]  # every block
        assert np.array_equal(np.sort(every), np.arange(6 * (n // g.t) ** 2))
        d, om_t = g.tile_dirs(every)
        np.testing.assert_allclose(om_t, om.reshape(-1)[g.members(every)], rtol=1e-12)
        ang = np.arccos(np.clip(np.einsum("tkc,tc->tk", d, g.centre[every]), -1.0, 1.0))
        assert np.all(ang <= g.radius[every, None]), (ang - g.radius[every, None]).max()
        # a block's radius holds its tiles' members too
        for b, tiles in enumerate(g.block_tiles):
            m = g.tile_dirs(tiles)[0].reshape(-1, 3)
            assert np.all(np.arccos(np.clip(m @ g.block_centre[b], -1.0, 1.0)) <= g.block_radius[b])


@pytest.mark.parametrize("src_n, lev_n, r", [(64, 16, 0.2), (64, 32, 0.25), (128, 32, 0.2), (32, 16, 0.2)])
def test_norm_ratio_matches_the_whole_centre_sum(src_n, lev_n, r):
    alpha = S.roughness_to_alpha(r)
    norm = S.lobe_norm("ggx", alpha)[0]
    n = 6 * lev_n * lev_n
    index = np.arange(n) if n <= 1536 else S.replica_texels(n)
    out = ref.cube_directions(lev_n).reshape(-1, 3)[index]
    got = NZ.norm_ratio(_grid(src_n), "cube", lev_n, lev_n, index, alpha, norm, S.lobe_half_width("ggx", alpha))
    want = twin_ratio(src_n, out, alpha)
    scale = np.abs(want).max()
    assert scale > 1e-4  # a difference worth the term (0.12 % at the corner of r 0.2 from 64)
    assert np.abs(got - want).max() <= EXCESS_RTOL_OF_MAX * scale, (np.abs(got - want).max(), scale)
    # the same on every face and symmetric in the face (the fold): the twin is, within 1e-9 of its scale
    w6 = want.reshape(-1) if n <= 1536 else None
    if w6 is not None:
        faces = w6.reshape(6, lev_n, lev_n)
        assert np.abs(faces - faces[0]).max() <= 1e-9 * scale
        assert np.abs(faces[0] - faces[0].T).max() <= 1e-9 * scale and np.abs(faces[0] - faces[0][::-1]).max() <= 1e-9 * scale


def test_norm_ratio_interpolated_on_a_large_level():
    """A 64 level from a 128 source (r 1/6, a 64 chain's level 1): the folded grid (grid_coords) is read
    bilinearly between its points; against the twin at 256 texels of the level, in RMS."""
    alpha = S.roughness_to_alpha(1.0 / 6.0)
    norm = S.lobe_norm("ggx", alpha)[0]
    index = S.replica_texels(6 * 64 * 64, 256)
    got = NZ.norm_ratio(_grid(128), "cube", 64, 64, index, alpha, norm, S.lobe_half_width("ggx", alpha))
    want = twin_ratio(128, ref.cube_directions(64).reshape(-1, 3)[index], alpha)
    rms = np.sqrt(np.mean(want * want))
    assert np.sqrt(np.mean((got - want) ** 2)) <= INTERP_RTOL_OF_RMS * rms, (np.sqrt(np.mean((got - want) ** 2)), rms)
    assert len(NZ.grid_coords(32)) < 32  # it is interpolated (not every position computed)


def test_grid_coords():
    assert list(NZ.grid_coords(8)) == list(range(8))
    g = NZ.grid_coords(64)
    assert g[0] == 0 and g[-1] == 63 and np.all(np.diff(g) > 0) and set(range(4)) <= set(g)


def test_light_part_and_norm_error_match_twins():
    rng = np.random.default_rng(5)
    h = w = 8
    n = 6 * h * w
    alpha = S.roughness_to_alpha(0.3)
    norm = S.lobe_norm("ggx", alpha)[0]
    ldir = rng.normal(size=(40, 3))
    ldir /= np.linalg.norm(ldir, axis=1, keepdims=True)
    lrad = rng.uniform(0.0, 5.0, (40, 3))
    index = np.arange(0, n, 3)
    dirs = ref.cube_directions(h).reshape(-1, 3)[index]
    # every light for every texel (the kernel's table for <= MAX_LIGHTS: one tile per face)
    got = NZ.light_part(dirs, index, h, w, ldir, lrad, np.zeros(6, int), np.full(6, 40), S.NO_TILES, 1, 1, alpha, 1.0 / norm)
    # twin: the textbook W (its own constant: the ratio W / N is what the chain adds) over its quadrature N
    k = 200000
    s = np.linspace(0.0, np.sqrt(np.pi / 2.0), k + 1)
    f = ref.lobe("ggx", np.cos(s * s), alpha) * np.sin(s * s) * 2.0 * s
    wts = np.ones(k + 1)
    wts[1:-1:2], wts[2:-1:2] = 4.0, 2.0
    n_twin = 2.0 * np.pi * np.sum(wts * f) * (s[1] - s[0]) / 3.0
    want = ref.lobe("ggx", dirs @ ldir.T, alpha) @ lrad / n_twin
    np.testing.assert_allclose(got, want, rtol=1e-6)  # lobe_norm's closed form against Simpson
    # a cut: a texel reads lights [first, first + count) of its tile (here 2 x 2 tiles of 4 x 4 a face)
    first = (np.arange(24) * 3) % 37
    count = np.full(24, 3)
    got2 = NZ.light_part(dirs, index, h, w, ldir, lrad, first, count, 2, 2, 2, alpha, 1.0 / norm)
    x, y = index % w, (index // w) % h
    tile = ((index // (w * h)) * 2 + (y >> 2)) * 2 + (x >> 2)
    want2 = np.stack([ref.lobe("ggx", dirs[i] @ ldir[first[t]:first[t] + 3].T, alpha) @ lrad[first[t]:first[t] + 3]
                      for i, t in enumerate(tile)]) / n_twin
    np.testing.assert_allclose(got2, want2, rtol=1e-6)
    # norm_error: sqrt(sum omega |a r|^2 / sum omega |X|^2) over the subset
    data = rng.uniform(0.5, 2.0, (6, h, w, 3))
    omega = EnvMap("cube", data.astype(np.float32)).solid_angles()
    ratio = rng.normal(0.0, 1e-3, len(index))
    wsub = omega.reshape(-1)[index, None]
    x = data.reshape(-1, 3)[index]
    e = np.sqrt(np.sum(wsub * (got * ratio[:, None]) ** 2) / np.sum(wsub * x * x))
    assert NZ.norm_error(data, index, omega, got, ratio) == pytest.approx(e, rel=1e-12)
    assert NZ.norm_error(np.zeros_like(data), index, omega, got, ratio) == 0.0  # all black: 0, not 0 / 0


def test_gate_leaves_the_term_out_only_where_it_cannot_matter():
    """LevelNormaliser.error: the full term where its bound (NORM_BOUND_MARGIN x the largest ratio at
    the probe positions x the light's share) is over NORM_GATE x the rest, 0 where it is not; and the
    bound is a bound: the full term never exceeds it."""
    src_n, h = 64, 16
    alpha = S.roughness_to_alpha(0.2)
    norm = S.lobe_norm("ggx", alpha)[0]
    rng = np.random.default_rng(9)
    ldir = rng.normal(size=(20, 3))
    ldir /= np.linalg.norm(ldir, axis=1, keepdims=True)
    lights = (ldir, rng.uniform(0.0, 1.0, (20, 3)), np.zeros(6, int), np.full(6, 20), S.NO_TILES, 1, 1)
    index = np.arange(6 * h * h)
    nz = NZ.LevelNormaliser(_grid(src_n), "cube", h, h, index, alpha, norm, S.lobe_half_width("ggx", alpha), lights)
    data = nz.light + 0.01  # a level that is almost all light
    data = data.reshape(6, h, h, 3)
    omega = EnvMap("cube", data.astype(np.float32)).solid_angles()
    full = nz.error(data, omega, 0.0)
    assert full > 0.0 and nz.ratio is not None
    assert full == pytest.approx(NZ.norm_error(data, index, omega, nz.light, nz.ratio), rel=1e-12)
    x = data.reshape(-1, 3)
    share = np.sqrt(np.sum(omega.reshape(-1, 1) * nz.light ** 2) / np.sum(omega.reshape(-1, 1) * x * x))
    bound = NZ.NORM_BOUND_MARGIN * share * nz._peak()
    assert full <= bound
    assert nz.error(data, omega, 1.01 * bound / NZ.NORM_GATE) == 0.0
    assert nz.error(data, omega, 0.99 * bound / NZ.NORM_GATE) == full


def test_whole_level_replica_subset_of_small_narrow_levels():
    assert np.array_equal(S.replica_texels(1536, whole=True), np.arange(1536))
    assert len(S.replica_texels(1536)) <= S.REPLICA_TEXELS  # a wide lobe's level keeps its R1 subset
    assert np.array_equal(S.replica_texels(6144, whole=True), S.replica_texels(6144))  # beyond REPLICA_WHOLE
    assert np.array_equal(S.replica_texels(1536, 96, whole=True), S.replica_texels(1536, 96))  # an explicit size


@pytest.mark.data
@pytest.mark.slow  # ~3 s: the chain, and the twin of C at every texel of level 1 (1536 x 24576)
def test_normaliser_term_is_what_the_chain_and_reference_differ_by():
    """studio_small_09 (one soft box, 96 % of the power in exact lights), production 32 chain from a
    64 source, level 1 (r 0.2, 1536 texels: its whole level is the replica subset): the chain's
    recorded e_norm against the twin's sqrt(sum omega |a (1 - N / C)|^2 / sum omega |X|^2) with a from
    every light and C from every source texel; and the measured error less that difference is what
    the noise and blur terms estimate (measured: 0.0131 % in all, 0.0067 % without it, noise and blur
    0.0062 %)."""
    from tests.products.test_specular_error import _source

    src = _source("latlong/studio_small_09_1k.hdr", 64)
    chain = S.prefilter(src, 32, quality="production")
    exact = S.prefilter(src, 32, quality="reference")
    lv, alpha = chain.levels[1], chain.alpha[1]
    _, ldir, lrad, _ = S.split_lights(src, max_lights=S.LIGHTS_CAP, with_index=True)
    out = ref.cube_directions(16).reshape(-1, 3)
    ld = ldir.astype(np.float64) / np.linalg.norm(ldir.astype(np.float64), axis=1, keepdims=True)
    q = twin_ratio(64, out, alpha)
    # the chain's light part from the textbook lobe: W / N is scale-free (N = C / (1 - q) from the twin)
    d = ref.cube_directions(64).reshape(-1, 3)
    om_src = src.solid_angles().reshape(-1)
    c = np.concatenate([ref.lobe("ggx", out[i:i + 64] @ d.T, alpha) @ om_src for i in range(0, len(out), 64)])
    a = ref.lobe("ggx", out @ ld.T, alpha) @ lrad.astype(np.float64) / (c * (1.0 - q))[:, None]
    om = lv.solid_angles().reshape(-1, 1)
    x = lv.data.reshape(-1, 3).astype(np.float64)
    diff = a * q[:, None]
    want = np.sqrt(np.sum(om * diff ** 2) / np.sum(om * x * x))
    got = chain.error_parts[1]["norm"]
    # the recorded figure is rounded to 1e-6; the window and the twin's directions: EXCESS_RTOL_OF_MAX
    assert abs(got - want) <= 0.05 * want + 1e-6, (got, want)
    r = exact.levels[1].data.reshape(-1, 3).astype(np.float64)
    den = np.sum(om * r * r)
    measured = np.sqrt(np.sum(om * (x - r) ** 2) / den)
    rest = np.sqrt(np.sum(om * (x - r - diff) ** 2) / den)
    # the difference is most of the error here, and what remains is of the size the other terms give
    assert rest <= 0.6 * measured, (rest, measured)
    p = chain.error_parts[1]
    assert rest <= 1.5 * np.hypot(p["noise"], p["blur"]), (rest, p)


def test_its_ggx_weight_is_the_products_lobe_weight():
    """normaliser.py keeps its own copy of lobe_weight's GGX branch (the package imports it): the
    same bits, below the horizon included."""
    from bake.products.specular import lobe_weight
    from bake.products.specular.normaliser import _ggx_weight

    c = np.linspace(-0.2, 1.0, 1001)
    for alpha in (1e-4, 0.04, 0.3, 1.0):
        assert np.array_equal(_ggx_weight(c, alpha), lobe_weight("ggx", c, alpha))
