"""Bright texels without a cap (bake/products/specular/__init__.py split_lights, light_tree,
light_cut; kernels/prefilter.py's tiled light loop): every texel above 16x the mean luminance is
an exact light, read per output tile through a light cut. Checked against the float64 numpy twin
(tests/reference/specular_ref.py) and the sums the cut must keep."""

import numpy as np
import pytest

from bake.envmap import EnvMap
from bake.products import specular as S
from bake.resample import directions
from reference import specular_ref as ref

# Tolerances
# Production's bound on relative RMSE per level (the issue, tests/products/test_specular.py).
PRODUCTION_RMSE = 0.01
# One merged cluster is off by ~4 rho^2 / max(w_lobe, d)^2 <= 4 eps^2 of its own contribution
# (light_cut's Taylor argument); every contribution is positive, so a texel's light sum is off
# by at most that fraction of itself. Measured worst case here: 0.46 % (Lambert / GGX r 1, fixtures),
# 0.39 % (Charlie r 0.5): 0.3 of it.
CUT_RTOL = 4.0 * S.LIGHT_CUT_EPS ** 2
FLOAT_ATOL = 1e-6  # float32 sums of the light terms, relative to the level's largest value


def lamps(n_src, count, seed=3, power=1.0e3):
    """A dim smooth sky (0.2 .. 1) with `count` lamps: random texels of radiance `power` x the
    sky's, some side by side (a lamp is 1-3 texels), as an interior's fixtures are."""
    d = directions("cube", n_src, n_src).astype(np.float64)
    base = 0.2 + 0.8 * np.clip(d[..., 1:2], 0.0, 1.0) * np.array([0.5, 0.7, 1.0]) + 0.1
    rng = np.random.default_rng(seed)
    flat = base.reshape(-1, 3).copy()
    at = rng.choice(flat.shape[0], size=count, replace=False)
    flat[at] = power * rng.uniform(0.5, 1.5, size=(count, 1)) * np.array([1.0, 0.85, 0.6])
    return EnvMap("cube", flat.reshape(base.shape).astype(np.float32))


def fixtures(n_src, groups, side=4, power=1.0e3, seed=5):
    """The dim sky of `lamps` with `groups` fixtures of side x side lamp texels each (a patch of a
    random face), as an interior's panels and lamp rows are."""
    env = lamps(n_src, 0)
    data = env.data.copy()
    rng = np.random.default_rng(seed)
    for _ in range(groups):
        f, y, x = rng.integers(6), *rng.integers(0, n_src - side, size=2)
        data[f, y : y + side, x : x + side] = power * rng.uniform(0.5, 1.5) * np.array([1.0, 0.85, 0.6])
    return EnvMap("cube", data)


def _cut_vs_flat(env, out_size, roughness, lobe="ggx"):
    """Per output texel of one level: the lights through the cut and every light (numpy, float64)."""
    _, ldir, lrad, lidx = S.split_lights(env, max_lights=0, with_index=True)
    tree = S.light_tree(lidx, ldir, lrad, 6, env.height, env.width, env.luma())
    alpha = S.roughness_to_alpha(roughness)
    if lobe == "charlie":  # as prefilter clamps it
        alpha = max(alpha, S.CHARLIE_ALPHA_MIN)
    d, r, first, count, shift, tw, th = S.light_cut(tree, "cube", out_size, out_size,
                                                    S.lobe_half_width(lobe, alpha), lobe != "charlie")
    n = directions("cube", out_size, out_size).astype(np.float64).reshape(-1, 3)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    i = np.arange(n.shape[0])
    f, y, x = i // (out_size * out_size), (i // out_size) % out_size, i % out_size
    tile = (f * th + (y >> shift)) * tw + (x >> shift)
    flat = ref.lobe(lobe, n @ ldir.astype(np.float64).T, alpha) @ lrad.astype(np.float64)
    cut = np.zeros_like(flat)
    for t in range(len(first)):
        sel = tile == t
        e = slice(first[t], first[t] + count[t])
        cut[sel] = ref.lobe(lobe, n[sel] @ d[e].astype(np.float64).T, alpha) @ r[e].astype(np.float64)
    return cut, flat, len(ldir), float(count.mean())


@pytest.mark.parametrize("lobe", S.LOBES)
@pytest.mark.parametrize("count", [100, 1000, "fixtures"])
@pytest.mark.parametrize("roughness", [0.125, 0.5, 1.0])
def test_cut_keeps_each_texels_light_sum(count, roughness, lobe):
    env = fixtures(64, 64) if count == "fixtures" else lamps(64, count)
    cut, flat, k, mean = _cut_vs_flat(env, 32, roughness, lobe)
    assert k >= (1000 if count == "fixtures" else count)  # every lamp is a light: no cap
    lum_cut, lum_flat = cut @ env.luma(), flat @ env.luma()
    err = np.abs(lum_cut - lum_flat)
    bound = CUT_RTOL * lum_flat + FLOAT_ATOL * lum_flat.max()
    worst = int(np.argmax(err / bound))
    assert np.all(err <= bound), (f"{lobe}, {count} lamps, r {roughness}: texel {worst} cut {lum_cut[worst]:.6g} "
                                  f"flat {lum_flat[worst]:.6g} (bound {bound[worst]:.3g}), {mean:.1f} lights a tile")


def test_cut_reads_fewer_lights_than_it_has():
    """The point of the cut: 64 fixtures of 16 lamp texels, a narrow lobe (r 0.125 on a 64 level:
    tiles 1/8 of a face wide), each tile reads a small part of the lights. (Lamps scattered one
    by one over the sphere, as lamps() puts them, are the cut's worst case: 43 % of them a tile.)"""
    cut, flat, k, mean = _cut_vs_flat(fixtures(128, 64), 64, 0.125)
    assert mean < 0.25 * k, f"{mean:.1f} lights a tile of {k}"


def _cut_twin(tree, c, tr, w_lobe, peaked, eps):
    """light_cut's rule per tile, by recursion from the top cells (the docstring of LIGHT_CUT_EPS):
    a cell whose members are all below the tile's horizon is left out; else it is in the cut if it
    is a single light or rho <= eps max(w_lobe, gap) (peaked; w_lobe alone otherwise), else its
    children are visited."""
    offsets = np.cumsum([0] + [len(lev["rho"]) for lev in tree])
    children = [None] + [[np.flatnonzero(tree[m - 1]["parent"] == k) for k in range(len(tree[m]["rho"]))]
                         for m in range(1, len(tree))]
    out = []
    for t in range(len(tr)):
        def visit(m, k):
            lev = tree[m]
            theta = np.arccos(np.clip(np.sum(c[t] * lev["dir64"][k]), -1.0, 1.0))
            gap = theta - tr[t] - lev["rho"][k]
            if gap >= 0.5 * np.pi:
                return
            scale = max(w_lobe, max(gap, 0.0)) if peaked else w_lobe
            if m == 0 or lev["rho"][k] <= eps * scale:
                out.append((t, offsets[m] + k))
                return
            for j in children[m][k]:
                visit(m - 1, j)

        for k in range(len(tree[-1]["rho"])):
            visit(len(tree) - 1, k)
    out.sort()
    return np.array(out, np.int64).reshape(-1, 2)


@pytest.mark.parametrize("peaked", [True, False])
def test_cut_traversal_matches_its_twin(peaked):
    """bake/products/specular/cut.py's dense level-by-level pass against the rule applied tile by
    tile by recursion: the same (tile, cell) pairs, exactly (both make the same float64 decisions;
    a borderline cell decided differently would show as a pair of difference)."""
    from bake.products.specular.cut import cut_entries

    env = fixtures(32, 24)
    _, ldir, lrad, lidx = S.split_lights(env, max_lights=0, with_index=True)
    tree = S.light_tree(lidx, ldir, lrad, 6, 32, 32, env.luma())
    rng = np.random.default_rng(11)
    c = rng.normal(size=(40, 3))
    c /= np.linalg.norm(c, axis=1, keepdims=True)
    tr = rng.uniform(0.01, 0.4, 40)
    for w_lobe in (0.05, 0.3):
        et, ee = cut_entries(tree, c, tr, w_lobe, peaked, S.LIGHT_CUT_EPS)
        want = _cut_twin(tree, c, tr, w_lobe, peaked, S.LIGHT_CUT_EPS)
        np.testing.assert_array_equal(np.stack([et, ee], axis=1), want, err_msg=f"w_lobe {w_lobe}")


def test_cut_of_a_whole_sphere_tile_is_finite():
    """A 2x2 octahedral level is one tile whose four texels sit symmetrically on the equator: their
    directions sum to 0, so the tile has no centre (it had NaN: every light dropped, the level of
    empty_warehouse_01_1k's octahedral chain 111 % off). It keeps every cell above any texel's
    horizon, and its light sums match every light's within the cut's bound."""
    data = np.full((1, 64, 64, 3), 0.5, np.float32)
    at = np.random.default_rng(2).choice(64 * 64, size=100, replace=False)
    data.reshape(-1, 3)[at] = 1.0e4
    octa = EnvMap("octahedral", data)
    _, ldir, lrad, lidx = S.split_lights(octa, max_lights=0, with_index=True)
    assert len(ldir) > S.MAX_LIGHTS
    tree = S.light_tree(lidx, ldir, lrad, 1, 64, 64, octa.luma())
    d, r, first, count, shift, tw, th = S.light_cut(tree, "octahedral", 2, 2, S.lobe_half_width("ggx", 1.0), True)
    assert np.all(np.isfinite(d)) and count[0] > 0
    n = directions("octahedral", 2, 2).astype(np.float64).reshape(-1, 3)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    luma = octa.luma()
    flat = ref.lobe("ggx", n @ ldir.astype(np.float64).T, 1.0) @ (lrad.astype(np.float64) @ luma)
    cut = ref.lobe("ggx", n @ d.astype(np.float64).T, 1.0) @ (r.astype(np.float64) @ luma)
    assert np.all(np.abs(cut - flat) <= CUT_RTOL * flat), f"cut {cut} every light {flat}"


def test_tree_keeps_power_and_parents():
    env = lamps(32, 300)
    _, ldir, lrad, lidx = S.split_lights(env, max_lights=0, with_index=True)
    tree = S.light_tree(lidx, ldir, lrad, 6, 32, 32, env.luma())
    total = lrad.astype(np.float64).sum(axis=0)
    for m, lev in enumerate(tree):
        # float32 sums of at most 300 positive terms
        np.testing.assert_allclose(lev["rad"].astype(np.float64).sum(axis=0), total, rtol=1e-5, err_msg=f"level {m}")
        assert np.all(np.isfinite(lev["dir"])) and np.all(lev["rho"] >= 0.0)
    assert len(tree[-1]["rho"]) <= 6  # one cell per face at the top
    np.testing.assert_array_equal(tree[0]["dir"], ldir)  # level 0: the lights themselves


def _chain_error(env, cap):
    old = S.LIGHTS_CAP
    S.LIGHTS_CAP = cap
    try:
        chain = S.prefilter(env, 32, quality="production")
    finally:
        S.LIGHTS_CAP = old
    errs = []
    src_dirs = directions("cube", env.height, env.width)
    for lev, alpha in zip(chain.levels[1:], chain.alpha[1:]):
        want = ref.exact_convolution(src_dirs, env.solid_angles(), env.data,
                                     directions("cube", lev.height, lev.width), "ggx", alpha)
        errs.append(ref.relative_rms_difference(want, lev.data, lev.solid_angles()))  # relative to the reference
    return errs


@pytest.mark.slow  # ~6 s: three chains and their exact convolutions from a 64 source
@pytest.mark.parametrize("count", [10, 100, 1000])
def test_production_bound_for_any_number_of_lamps(count):
    env = lamps(64, count)
    errs = _chain_error(env, 0)
    assert max(errs) <= PRODUCTION_RMSE, f"{count} lamps: relative RMSE per level {[f'{e:.4f}' for e in errs]}"
    if count == 1000:  # the old cap of 64 lights misses the bound here: the test can fail
        capped = _chain_error(env, 64)
        assert max(capped) > PRODUCTION_RMSE, f"cap 64: {[f'{e:.4f}' for e in capped]}"


def _cut_difference_twin(env, level, alpha, eps, idx):
    """The cut's part of a level at the texels idx, float64, from the twin's textbook lobe
    (tests/reference/specular_ref.py): sum_cut W r - sum_all W r, over int W d omega."""
    _, ldir, lrad, lidx = S.split_lights(env, max_lights=0, with_index=True)
    tree = S.light_tree(lidx, ldir, lrad, 6, env.height, env.width, env.luma())
    h = level.height
    d, r, first, count, shift, tw, th = S.light_cut(tree, "cube", h, h, S.lobe_half_width("ggx", alpha), True, eps=eps)
    n = directions("cube", h, h).astype(np.float64).reshape(-1, 3)[idx]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    tile = ((idx // (h * h)) * th + (((idx // h) % h) >> shift)) * tw + ((idx % h) >> shift)
    flat = ref.lobe("ggx", n @ ldir.astype(np.float64).T, alpha) @ lrad.astype(np.float64)
    cut = np.zeros_like(flat)
    for t in np.unique(tile):
        sel, e = tile == t, slice(first[t], first[t] + count[t])
        cut[sel] = ref.lobe("ggx", n[sel] @ d[e].astype(np.float64).T, alpha) @ r[e].astype(np.float64)
    c = np.unique(np.concatenate([[0.0], np.geomspace(1e-12, 1.0, 200001), 1.0 - np.geomspace(1e-12, 1.0, 200001)]))
    w = ref.lobe("ggx", c, alpha)
    norm = 2.0 * np.pi * np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(c))  # int W d omega, trapezoid in c = n.l
    return (cut - flat) / norm


@pytest.mark.parametrize("share", [np.inf, 0.0])
def test_recorded_cut_error_is_the_cuts_difference(monkeypatch, share):
    """e_cut (error_parts "cut": the output against a pass of the kernels reading every light at
    CUT_ERROR_TEXELS texels, completed to the replica subset where the cut is a material part of
    the estimate: never with CUT_ERROR_SHARE inf, always with 0) against (1) the float64 twin of
    the cut's part and (2) the same chain (same samples and seeds) with LIGHT_CUT_EPS = 0, where
    only single-light cells pass: every light at every texel, so it differs from the output by
    the cut alone, at the texels the pass read (seen by a spy on cut_error)."""
    env = fixtures(64, 64)
    seen = {}
    real = S.cut_error

    def spy(data, diff, index, omega, sigmas=None):
        seen[np.asarray(data).size // 3] = np.array(index)  # the last call per level size: the recorded one
        return real(data, diff, index, omega, sigmas)

    monkeypatch.setattr(S, "CUT_ERROR_SHARE", share)
    monkeypatch.setattr(S, "cut_error", spy)
    chain, eps = S.prefilter(env, 32, quality="production"), S.LIGHT_CUT_EPS
    used = dict(seen)
    monkeypatch.setattr(S, "LIGHT_CUT_EPS", 0.0)
    every = S.prefilter(env, 32, quality="production")
    for lev in range(1, len(chain.levels)):
        a, b = chain.levels[lev], every.levels[lev]
        n = a.data.size // 3
        idx = used[n]
        first = S.replica_texels(n, S.CUT_ERROR_TEXELS)
        assert np.all(np.isin(first, idx)), f"level {lev}: the pass's texels hold the first {len(first)}"
        if share == np.inf or n <= S.CUT_ERROR_TEXELS:
            np.testing.assert_array_equal(np.sort(idx), first, err_msg=f"level {lev}")
        else:  # completed: the replica subset, more texels than the first pass
            assert len(idx) > len(first), f"level {lev}: {len(idx)} texels, not completed"
        kern = real(a.data, a.data.reshape(-1, 3)[idx].astype(np.float64) - b.data.reshape(-1, 3)[idx], idx,
                    a.solid_angles())
        twin = real(a.data, _cut_difference_twin(env, a, chain.alpha[lev], eps, idx), idx, a.solid_angles())
        want = chain.error_parts[lev]["cut"]
        assert every.error_parts[lev]["cut"] == 0.0
        # 2 % of the figure: the kernels' closed-form int W against the trapezoid; 1e-5 absolute:
        # the float32 light sums of two passes in another order (~1000 terms: ~sqrt(1000) x 6e-8
        # relative) and the record's rounding to 6 places
        for name, got in (("eps 0 chain", kern), ("twin", twin)):
            assert abs(got - want) <= 0.02 * want + 1e-5, f"level {lev}: {name} {got:.6g}, recorded {want:.6g}"


def _cut_error_twin(x, d, w, idx, sigmas):
    """cut_error from its formula, one texel at a time (float64): the ratio R of sum omega |d|^2
    to sum omega |x|^2 over the m texels idx of n, plus sigmas standard errors of the ratio
    estimator, SE^2 = (1 - m/n) m/(m-1) sum (q_i - R s_i)^2 / (sum s_i)^2 (Cochran 1977, 6.3-6.4)."""
    n, m = x.shape[0], len(idx)
    q = [w[i] * sum(float(v) ** 2 for v in d[k]) for k, i in enumerate(idx)]
    s = [w[i] * sum(float(v) ** 2 for v in x[i]) for i in idx]
    r = sum(q) / sum(s)
    var = (1.0 - m / n) * m / (m - 1) * sum((a - r * b) ** 2 for a, b in zip(q, s)) / sum(s) ** 2 if m < n else 0.0
    return np.sqrt(r + sigmas * np.sqrt(var))


def test_cut_error_is_its_formula():
    """cut_error against its twin written from the formula, on a subset and on a whole level
    (where the standard error is 0 by the finite-population correction: the plain ratio). 1e-12:
    float64 sums of ~300 terms in another order."""
    rng = np.random.default_rng(4)
    x = rng.uniform(0.1, 2.0, size=(6, 8, 8, 3))
    omega = rng.uniform(0.5, 1.5, size=(6, 8, 8))
    n = 6 * 8 * 8
    for idx in (S.replica_texels(n, 100), np.arange(n)):
        d = rng.normal(size=(len(idx), 3)) * rng.lognormal(0.0, 1.5, size=(len(idx), 1)) * 1e-3
        for sigmas in (0.0, 2.0):
            got = S.cut_error(x, d, idx, omega, sigmas)
            want = _cut_error_twin(x.reshape(-1, 3), d, omega.reshape(-1), idx, sigmas)
            assert abs(got - want) <= 1e-12 * want, f"{len(idx)} texels, sigmas {sigmas}: {got!r} vs {want!r}"
    assert S.cut_error(x, d, np.arange(n), omega, 2.0) == S.cut_error(x, d, np.arange(n), omega, 0.0)
    assert S.cut_error(np.zeros_like(x), d, np.arange(n), omega) == 0.0  # an all-black level


@pytest.mark.parametrize("tail", [0.8, 1.0])
def test_cut_error_bound_is_low_no_more_than_the_old_subset(tail):
    """The cut-error pass reads CUT_ERROR_TEXELS = 256 texels of a level where it read the 1024 of
    the replica subset; its upper bound (the ratio + 2 standard errors) must be below the whole
    level's e_cut no more often, and by no more, than the bare ratio over 1024 texels was. A
    population as heavy-tailed as the panoramas' (per-texel terms lognormal: coefficient of
    variation ~5 and ~9; measured 2-27 on the cut's levels), 6144 texels, 400 random subsets of each
    size: the share of draws at or above the whole level's figure (measured 0.80 / 0.68 against
    0.41 / 0.41) and the 5th percentile of estimate / whole (0.90 / 0.80 against 0.89 / 0.82;
    3 % allowed: that percentile's own spread over 400 draws)."""
    rng = np.random.default_rng(8)
    n = 6 * 32 * 32
    x = rng.uniform(0.5, 1.5, size=(n, 3))
    omega = rng.uniform(0.8, 1.2, size=n)
    d = 1e-3 * rng.lognormal(0.0, tail, size=(n, 1)) * rng.normal(size=(n, 3))
    whole = S.cut_error(x, d, np.arange(n), omega)
    new, old = [], []
    for _ in range(400):
        i = np.sort(rng.choice(n, size=S.CUT_ERROR_TEXELS, replace=False))
        new.append(S.cut_error(x, d[i], i, omega) / whole)
        i = np.sort(rng.choice(n, size=S.REPLICA_TEXELS, replace=False))
        old.append(S.cut_error(x, d[i], i, omega, 0.0) / whole)
    new, old = np.array(new), np.array(old)
    assert np.mean(new >= 1.0) > np.mean(old >= 1.0), f"covered {np.mean(new >= 1):.3f} vs {np.mean(old >= 1):.3f}"
    q_new, q_old = np.quantile(new, 0.05), np.quantile(old, 0.05)
    assert q_new >= 0.97 * q_old, f"5th percentile of estimate / whole: {q_new:.3f} vs {q_old:.3f}"


@pytest.mark.parametrize("share", [0.0, np.inf])  # the cut-error pass completed on every level, on none
def test_cut_chain_bit_identical_for_any_thread_count(monkeypatch, share):
    monkeypatch.setattr(S, "CUT_ERROR_SHARE", share)
    env = fixtures(64, 64)
    one = S.prefilter(env, 32, quality="draft", threads=1)
    two = S.prefilter(env, 32, quality="draft", threads=2)
    for lev, (a, b) in enumerate(zip(one.levels, two.levels)):
        np.testing.assert_array_equal(a.data, b.data, err_msg=f"level {lev}")
    assert one.error == two.error


@pytest.mark.slow  # 2-5 s a lobe on a loaded machine
@pytest.mark.parametrize("lobe", S.LOBES)
def test_ten_thousand_lamps_stay_finite(lobe):
    """10^4 lamps of ~1e3 x the sky (2.5 % of a 256 cube's texels, every one a light: the
    fixed-point threshold and the cut at 10^4 lights): finite, positive, the sphere's mean kept.
    Charlie at 2500 lamps in a 128 cube: its cut has no distance term, so at 10^4 its tiles read
    nearly every light above their horizon (~4800 of 10^4; 14 kernel CPU-s for the 128 chain at
    load 3, bench/bench_light_cut.py)."""
    n, size = (2500, 128) if lobe == "charlie" else (10000, 256)
    env = lamps(size, n)
    chain = S.prefilter(env, size // 2, lobe=lobe, quality="draft", min_size=8)
    assert len(S.split_lights(env, max_lights=0)[1]) == n
    mean = float(np.sum(env.data @ env.luma() * env.solid_angles()))
    for lev, x in enumerate(chain.levels):
        assert np.all(np.isfinite(x.data)) and np.all(x.data >= 0.0), f"{lobe} level {lev}"
        got = float(np.sum(x.data @ env.luma() * x.solid_angles()))
        # normalised lobes keep the sphere's mean radiance; 3 %: draft noise of lamps at 40 % cover
        # and a 16 chain's coarse levels (test_specular.py holds 0.5 % at production on smooth skies)
        assert abs(got / mean - 1.0) <= 0.03, f"{lobe} level {lev}: mean {got:.6g} of {mean:.6g}"
    assert all(np.isfinite(e) for e in chain.error)
