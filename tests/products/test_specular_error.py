"""The specular chain's own error estimate and --max-error (bake.products.specular, issue 15):

    e = sqrt(e_noise^2 + e_blur^2)   per level: a replica pass (another seed) for the noise, blur
                                     probes (every lod one coarser; one finer, for the output's and
                                     the replica's seed) for the filtering bias

checked against the exact float64 convolution (the reference mode's kernel, itself checked against
tests/reference/specular_ref.py in test_specular.py), plus the estimate's parts against closed
forms and numpy twins, --max-error's choice of counts, its warning, the metadata that carries the
estimate, and the hard cases."""

import json
import logging
import os

import numpy as np
import pytest

from bake.envmap import EnvMap
from bake.errors import BakeError, ConfigError
from bake.products import specular as S
from reference import specular_ref as ref
from tests.products.test_specular import sky_sun

DATA = os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared", "data")

# Tolerances
# The bound: the measured relative RMSE of a level may exceed its estimate by 1.5x at most.
MEASURED_OVER_ESTIMATE = 1.5
# ... on levels of at least BOUND_MIN_TEXELS texels. Below (the 1x1 and 2x2 cubes) both figures
# are themselves random numbers of a few texels: the realised RMS of 6 texels is sigma
# sqrt(chi2_6 / 6), up to 1.55 sigma (97.5 % quantile), and the estimate from 2 replica passes,
# sigma sqrt(chi2_12 / 12), down to 0.61 sigma (2.5 %): their ratio reaches 2.5 in 5 % of cases
# with a perfect estimator. Those levels are held to TINY_MEASURED_OVER_ESTIMATE.
BOUND_MIN_TEXELS = 96
TINY_MEASURED_OVER_ESTIMATE = 2.5
# An estimate far above the measured error is no use to --max-error either (it buys 4x the
# samples at 2x): on levels of at least ESTIMATE_MIN_TEXELS texels (a 1x1 cube has 6 texels: its
# RMS is a mean of 6 squares, and the estimate's own spread is of the order of itself) the
# estimate stays under 2x the measured error plus ESTIMATE_ATOL (below it float32 output rounding
# and the reference's own quadrature error, ~1e-4 relative, dominate both figures).
ESTIMATE_OVER_MEASURED = 2.0
ESTIMATE_MIN_TEXELS = 384
ESTIMATE_ATOL = 2.0e-4
# replica_noise of synthetic Gaussian noise against its closed form: 3 x 20000 samples, the
# relative standard deviation of an RMS of N squares is 1/sqrt(2N) = 0.4 %: 2 % is 5 sigma.
SYNTH_RTOL = 0.02


def _measured(chain, exact):
    return [S.relative_rmse(a.data, b.data, a.solid_angles()) for a, b in zip(chain.levels, exact.levels)]


def _check_estimate(chain, exact, label, upper=True):
    meas = _measured(chain, exact)
    rows = [f"level {lev}: measured {100 * m:.3f} % estimated {100 * e:.3f} % (S {n})"
            for lev, (m, e, n) in enumerate(zip(meas, chain.error, chain.samples))]
    for lev, (m, e) in enumerate(zip(meas, chain.error)):
        assert np.isfinite(e) and e >= 0.0, f"{label} " + "; ".join(rows)
        if chain.samples[lev] <= 0:  # the mirror copy and the exact convolution: no sampling error
            assert e == 0.0
            continue
        texels = chain.levels[lev].data[..., 0].size
        bound = MEASURED_OVER_ESTIMATE if texels >= BOUND_MIN_TEXELS else TINY_MEASURED_OVER_ESTIMATE
        assert m <= bound * e, f"{label} level {lev}: " + "; ".join(rows)
        if upper and texels >= ESTIMATE_MIN_TEXELS:
            assert e <= ESTIMATE_OVER_MEASURED * m + ESTIMATE_ATOL, f"{label} level {lev}: " + "; ".join(rows)
    return meas


# ---------------------------------------------------------------------------- the estimate's parts
def test_replica_noise_matches_twin_and_closed_form():
    rng = np.random.default_rng(7)
    faces, n = 6, 58  # 20184 texels
    truth = np.abs(rng.normal(2.0, 0.5, (faces, n, n, 3)))
    omega = EnvMap("cube", truth.astype(np.float32)).solid_angles()
    sigma = 0.03
    x = truth + rng.normal(0.0, sigma, truth.shape)
    x2 = truth + rng.normal(0.0, sigma, truth.shape)
    index = S.replica_texels(x[..., 0].size)
    got = S.replica_noise(x, x2.reshape(-1, 3)[index], index, omega)
    # twin: the relative RMS difference of the subset, / sqrt 2 (two independent replicas)
    xs, ws = x.reshape(-1, 3)[index], omega.reshape(-1)[index]
    np.testing.assert_allclose(got, ref.relative_rms_difference(xs, x2.reshape(-1, 3)[index], ws) / np.sqrt(2.0), rtol=1e-12)
    # closed form: the noise is sigma in every channel, relative to the RMS of x
    want = sigma / np.sqrt(np.sum(ws[:, None] * xs * xs) / (3.0 * ws.sum()))
    # subset of REPLICA_TEXELS = 1024 texels x 3: 1/sqrt(2 * 3072) = 1.3 % relative spread: 4 sigma
    assert abs(got / want - 1.0) <= 0.05, (got, want)
    # the same noise on every texel (a whole level as the subset)
    full = np.arange(x[..., 0].size)
    got_full = S.replica_noise(x, x2.reshape(-1, 3), full, omega)
    want_full = sigma / np.sqrt(np.sum(omega[..., None] * x * x) / (3.0 * omega.sum()))
    assert abs(got_full / want_full - 1.0) <= SYNTH_RTOL, (got_full, want_full)


def test_blur_bias_matches_twin():
    rng = np.random.default_rng(3)
    x = np.abs(rng.normal(1.0, 0.2, (6, 8, 8, 3)))
    omega = EnvMap("cube", x.astype(np.float32)).solid_angles()
    index = S.replica_texels(x[..., 0].size)
    probe = x.reshape(-1, 3)[index] * 1.03
    got = S.blur_bias(x, probe, index, omega)
    want = ref.relative_rms_difference(x.reshape(-1, 3)[index], probe, omega.reshape(-1)[index]) / (4.0 ** S.BLUR_PROBE_LOD - 1.0)
    np.testing.assert_allclose(got, want, rtol=1e-12)
    np.testing.assert_allclose(got, 0.03 / 3.0, rtol=1e-9)  # a uniform 3 % change over 4^1 - 1


def test_down_probe_is_unbiased_under_noise_and_falls_back_when_unresolved():
    """The down probes' estimate (blur_bias): per texel X - X_down = (1 - 4^-k) b + the finer read's
    own noise, independent for the output's and the replica's seed, so the mean product of the two
    differences is |(1 - 4^-k) b|^2 whatever that noise (the squared difference alone is not)."""
    rng = np.random.default_rng(11)
    faces, n = 6, 16  # 1536 texels: a subset of 1024
    x = np.abs(rng.normal(2.0, 0.3, (faces, n, n, 3)))
    omega = EnvMap("cube", x.astype(np.float32)).solid_angles()
    index = S.replica_texels(x[..., 0].size)
    xs = x.reshape(-1, 3)[index]
    b = 0.02 * xs * rng.choice([-1.0, 1.0], xs.shape)  # a 2 % bias of either sign per texel and channel
    kd = 1.0 - 4.0 ** -S.BLUR_PROBE_DOWN
    sigma = 0.02 * np.sqrt(np.mean(xs * xs))  # the finer reads' noise: as large as the bias
    rep = xs + rng.normal(0.0, 0.01, xs.shape)  # a replica (its own noise)
    down = xs - kd * b + rng.normal(0.0, sigma, xs.shape)
    rdown = rep - kd * b + rng.normal(0.0, sigma, xs.shape)
    up = xs  # an up probe that sees nothing: the down probe's figure must win
    got = S.blur_bias(x, up, index, omega, rep, down, rdown)
    # twin, from the formula: the products' weighted sum over the subset, less BLUR_DOWN_SIGMAS
    # standard errors of that sum (the texels' terms independent)
    w = omega.reshape(-1)[index, None]
    u = w[:, 0] * np.sum((xs - down) * (rep - rdown), axis=1)
    low = u.sum() - S.BLUR_DOWN_SIGMAS * np.sqrt(u.size * u.var())
    want = np.sqrt(low / np.sum(w * xs * xs)) / kd
    np.testing.assert_allclose(got, want, rtol=1e-9)
    truth = np.sqrt(np.sum(w * b * b) / np.sum(w * xs * xs))
    # 1024 texels' products, each of noise ~ its mean: relative spread of the sum ~ 5 %, of its
    # root 2.5 %; the 2-sigma lower bound takes ~5 % off the root: 10 % in all
    assert abs(got / truth - 1.0) <= 0.10, (got, truth)
    # the squared difference alone reads the noise as bias: sqrt(1 + (sigma / kd b)^2) ~ 1.25x here
    plain = np.sqrt(np.sum(w * (xs - down) ** 2) / np.sum(w * xs * xs)) / kd
    assert plain > 1.15 * truth, (plain, truth)
    # noise alone (no bias): the lower bound is below the up probe's 0, so the up probe stands
    down0 = xs + rng.normal(0.0, sigma, xs.shape)
    rdown0 = rep + rng.normal(0.0, sigma, xs.shape)
    assert S.blur_bias(x, up, index, omega, rep, down0, rdown0) == 0.0


def test_replica_subset_spread_and_fixed():
    for n in (6, 384, 1536, 6 * 128 * 128):
        idx = S.replica_texels(n)
        m = min(n, S.REPLICA_TEXELS)
        # the R1 points that fall in one texel count once: a few fewer when m is close to n
        assert (idx.size == m if m == n else 0.95 * m <= idx.size <= m), (n, idx.size)
        assert np.all(np.diff(idx) > 0) and idx[0] >= 0 and idx[-1] < n
        np.testing.assert_array_equal(idx, S.replica_texels(n))
        if n > S.REPLICA_TEXELS:  # every face has its share (n / 6 texels per face), every column some
            counts = np.bincount(idx // (n // 6), minlength=6)
            # R1's discrepancy over m points is O(log m / m): within 3 % of m / 6 per face here
            assert counts.min() >= 0.97 * idx.size / 6, counts
            w = int(round(np.sqrt(n / 6)))
            assert np.unique(idx % w).size >= min(w, idx.size) // 2, np.unique(idx % w).size


def test_probe_at_lod_zero_is_the_output_itself(monkeypatch):
    # the blur probes run the output's own seed and samples through the indexed path (and the
    # down probes the replicas' too): with no lod change they must reproduce the written and the
    # replica texels bit for bit, so e_blur is exactly 0 (and the replica pass, another seed, is not)
    monkeypatch.setattr(S, "BLUR_PROBE_LOD", 0.0)
    monkeypatch.setattr(S, "BLUR_PROBE_DOWN", 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        chain = S.prefilter(sky_sun(32, sun=1.0e3), 16, quality="draft")
    for lev, parts in enumerate(chain.error_parts):
        if chain.samples[lev] > 0:
            assert parts["blur"] == 0.0 and parts["noise"] > 0.0, (lev, parts)


def test_constant_environment_has_no_error():
    env = EnvMap("cube", np.full((6, 16, 16, 3), [0.5, 1.0, 2.0], np.float32))
    for lobe in S.LOBES:
        chain = S.prefilter(env, 16, lobe=lobe, quality="draft")
        # constant in -> constant out to float32 rounding: both terms are that rounding
        assert max(chain.error) <= 1e-6, (lobe, chain.error)


def test_hard_cases_stay_finite():
    black = EnvMap("cube", np.zeros((6, 16, 16, 3), np.float32))
    assert S.prefilter(black, 8).error == [0.0] * 4  # no radiance: 0, not 0 / 0
    spike = np.full((6, 16, 16, 3), 0.1, np.float32)
    spike[2, 5, 7] = 1.0e6  # a single 1e6 texel
    for kw in ({}, {"max_error": 0.01}, {"max_error": 1e-4}):
        chain = S.prefilter(EnvMap("cube", spike), 8, **kw)
        assert all(np.isfinite(e) for e in chain.error) and all(np.isfinite(lv.data).all() for lv in chain.levels), kw
    lamps = np.full((6, 32, 32, 3), 0.05, np.float32)
    rng = np.random.default_rng(1)
    lamps.reshape(-1, 3)[rng.choice(lamps[..., 0].size, 1000, replace=False)] = 1.0e3  # many lamps
    chain = S.prefilter(EnvMap("cube", lamps), 16, roughness=[1e-4, 0.5, 1.0])
    assert all(np.isfinite(e) for e in chain.error)


# ---------------------------------------------------------------------------- estimate vs measured
@pytest.mark.parametrize("quality", ["draft", "production"])
# Charlie's exact reference takes ~3-5 s here (its lobe evaluations are a pow each)
@pytest.mark.parametrize("lobe", ["ggx", pytest.param("charlie", marks=pytest.mark.slow), "lambert"])
def test_estimate_bounds_measured_error_sky_sun(quality, lobe):
    src = sky_sun(64, sun=1.0e4)
    chain = S.prefilter(src, 32, lobe=lobe, quality=quality)
    exact = S.prefilter(src, 32, lobe=lobe, quality="reference")
    _check_estimate(chain, exact, f"sky_sun {lobe} {quality}")


def horizon(n=64):
    """A sky of 10 over a ground of 0.5 with a sharp horizon (at elevation asin 0.1): an edge, whose
    blur grows as the footprint's width (2x per lod), not its area (4x)."""
    d = ref.cube_directions(n)
    return EnvMap("cube", (np.where(d[..., 1] > 0.1, 10.0, 0.5)[..., None] * np.array([1.0, 0.9, 0.8])).astype(np.float32))


def test_down_probe_sees_the_blur_of_an_edge(monkeypatch):
    """At r 0.2 from a 64 source (a lobe ~3 texels wide, its samples near the lod clamp) the blur
    of an edge grows as the footprint's width, so the up probe's area law ((X_up - X) / 3) reads
    it low; the down probe measures the top lod step itself. Measured against the float64 twin of
    the exact convolution; the bias there is sqrt(measured^2 - e_noise^2) (e_noise checked against
    its closed form above). Measured: e_blur 2.09 %, that bias 2.15 %, the up probe alone 1.35 %."""
    env = horizon()
    lv_size, alpha = 16, S.roughness_to_alpha(0.2)
    r = ref.exact_convolution(ref.cube_directions(64), env.solid_angles(), env.data, ref.cube_directions(lv_size), "ggx", alpha)
    chain = S.prefilter(env, 32, quality="draft", roughness=[0.0, 0.2])
    lv = chain.levels[1]
    m = S.relative_rmse(lv.data, r.reshape(lv.data.shape), lv.solid_angles())
    parts = chain.error_parts[1]
    bias = np.sqrt(m * m - parts["noise"] ** 2)
    # the realised error of 1536 texels and a subset's estimate: ~5 % each; 20 % either way
    assert 0.8 <= parts["blur"] / bias <= 1.25, (parts, m, bias)
    assert m <= MEASURED_OVER_ESTIMATE * chain.error[1], (m, chain.error)
    # the up probe alone (the down probe never resolved) reads the edge's blur at ~0.6x
    monkeypatch.setattr(S, "BLUR_DOWN_SIGMAS", float("inf"))
    up = S.prefilter(env, 32, quality="draft", roughness=[0.0, 0.2]).error_parts[1]
    assert up["noise"] == parts["noise"] and up["blur"] <= 0.75 * bias, (up, bias)


# ---------------------------------------------------------------------------- --max-error
def test_max_error_reaches_the_target_at_less_cost():
    src = sky_sun(64, sun=1.0e4)
    exact = S.prefilter(src, 32, quality="reference")
    prod = S.prefilter(src, 32, quality="production")
    loose = S.prefilter(src, 32, quality="production", max_error=0.01)
    # every level of the production chain is far under 1 %: the pilot (a quarter) suffices
    assert loose.samples[1:] == [max(S.S_MIN, n // S.PILOT_FRACTION) for n in prod.samples[1:]]
    assert max(loose.error) <= 0.01 and loose.max_error == 0.01
    # (a --max-error chain's top level adds the spot check's floor, from 64 texels: no upper check)
    _check_estimate(loose, exact, "max_error 0.01", upper=False)
    tight = S.prefilter(src, 32, quality="production", max_error=0.0005)
    assert max(tight.error) <= 0.0005, tight.error
    assert all(n <= max(S.S_MAX, S.QUALITY["production"]) for n in tight.samples)
    _check_estimate(tight, exact, "max_error 0.0005", upper=False)
    # the error follows the target: each level's count is what its own noise asked for, so
    # levels under the loose target at the pilot keep it, the others grow
    assert any(t > lo for t, lo in zip(tight.samples, loose.samples))


def test_preset_bound_keeps_a_chain_inside_it_unchanged():
    """The preset's bound (QUALITY_BOUND) is a guard: a chain whose every level is inside it is the
    very chain the preset's counts give (the same bytes as --samples at the preset's count, which
    has no bound)."""
    src = sky_sun(64, sun=1.0e4)
    for q in ("draft", "production"):
        chain = S.prefilter(src, 32, quality=q)
        assert max(chain.error) <= S.QUALITY_BOUND[q], (q, chain.error)
        plain = S.prefilter(src, 32, samples=S.QUALITY[q])
        assert chain.samples == plain.samples
        assert all(np.array_equal(a, b) for a, b in zip(chain.arrays(), plain.arrays())), q


def test_preset_bound_reruns_only_the_levels_over_it(monkeypatch):
    """A level whose estimate is over the preset's bound is re-run with more samples until it is
    under it (or at the cap); a level already under it keeps its count and its texels."""
    src = sky_sun(64, sun=1.0e4)
    plain = S.prefilter(src, 32, quality="draft")
    e = sorted(x for x in plain.error if x > 0)
    k = len(e) // 2
    bound = 0.5 * (e[k - 1] + e[k])  # between two levels' estimates (not on one: they are rounded)
    monkeypatch.setitem(S.QUALITY_BOUND, "draft", bound)
    guarded = S.prefilter(src, 32, quality="draft")
    over = [lev for lev, e in enumerate(plain.error) if e > bound]
    assert over
    for lev, (e0, e1, n0, n1) in enumerate(zip(plain.error, guarded.error, plain.samples, guarded.samples)):
        if lev in over:
            assert n1 > n0 and (e1 <= bound or n1 >= max(S.S_MAX, S.QUALITY["draft"])), (lev, e0, e1, n0, n1)
        else:
            assert n1 == n0 and np.array_equal(plain.levels[lev].data, guarded.levels[lev].data), lev


def test_unreachable_target_warns_with_the_figure(caplog):
    lamps = np.full((6, 32, 32, 3), 0.05, np.float32)
    rng = np.random.default_rng(2)
    lamps.reshape(-1, 3)[rng.choice(lamps[..., 0].size, 400, replace=False)] = 2.0e3
    with caplog.at_level(logging.WARNING, logger="bake.specular"):
        chain = S.prefilter(EnvMap("cube", lamps), 16, quality="draft", max_error=1e-4)
    missed = [lev for lev, e in enumerate(chain.error) if e > 1e-4]
    assert missed, chain.error
    text = caplog.text
    for lev in missed:
        assert f"level {lev} " in text and f"{100 * chain.error[lev]:.3g} %" in text, text
    assert all(n <= max(S.S_MAX, S.QUALITY["draft"]) for n in chain.samples)


def test_max_error_bit_identical_for_any_thread_count():
    src = sky_sun(32, sun=1.0e4)
    runs = [S.prefilter(src, 16, max_error=0.002, threads=t) for t in (1, 2, 3)]
    for other in runs[1:]:
        assert other.samples == runs[0].samples and other.error == runs[0].error
        for a, b in zip(runs[0].arrays(), other.arrays()):
            np.testing.assert_array_equal(a, b)


def test_bad_max_error_is_refused():
    src = sky_sun(8)
    for bad in (0.0, -0.01, 1e-6, 0.9, float("nan"), float("inf")):
        with pytest.raises(ConfigError):
            S.prefilter(src, 8, max_error=bad)
    from bake.products import get

    p = {"size": 8, "layout": "cube", "min_size": 1, "first_mip": 0, "max_error": 2.0}
    with pytest.raises(BakeError, match="max_error"):
        get("specular").validate(p, "spec", "cfg.json", None)


# ---------------------------------------------------------------------------- where it is recorded
def test_estimate_in_meta_exr_ktx2_and_error_field(tmp_path):
    import OpenImageIO as oiio

    from bake.products import get

    product = get("specular")
    s = {"size": 16, "layout": "cube", "lobe": "ggx", "quality": "draft", "min_size": 1, "mapping": "linear",
         "first_mip": 0, "max_error": 0.004}
    arrays, meta, error = product.build(s, sky_sun(32, sun=1.0e3))
    assert len(meta["error"]) == len(meta["sizes"]) and meta["error"][0] == 0.0 and meta["max_error"] == 0.004
    # the manifest's error field (bake/pipeline/manifest.py copies it as it is): the sphere-mean
    # change kept, the RMSE estimate beside it
    assert len(error["values"]) == len(meta["sizes"])
    assert error["rmse_estimate"]["values"] == meta["error"] and error["rmse_estimate"]["max_error"] == 0.004
    json.dumps(error)  # JSON as it is
    product.write(str(tmp_path / "c.exr"), arrays, meta, {})
    inp = oiio.ImageInput.open(str(tmp_path / "c.exr"))
    got = []
    while inp.seek_subimage(len(got), 0):
        got.append(inp.spec().getattribute("bake:error"))
    inp.close()
    np.testing.assert_allclose(got, meta["error"], rtol=1e-6)  # float32 attributes
    product.write(str(tmp_path / "c.ktx2"), arrays, meta, {})
    raw = (tmp_path / "c.ktx2").read_bytes()
    k = raw.index(b"bake.error\x00") + len(b"bake.error\x00")
    assert json.loads(raw[k:raw.index(b"\x00", k)].decode()) == meta["error"]
    # a chain back from the cache keeps its estimate
    assert product.load(arrays, meta).error == meta["error"]


# ---------------------------------------------------------------------------- real environments
def _panoramas():
    found = []
    for sub, pattern in (("latlong", ".hdr"), ("latlong", ".exr"), ("cross", ".hdr"), ("angular", ".hdr"), ("synthetic", ".hdr")):
        folder = os.path.join(DATA, sub)
        if os.path.isdir(folder):
            found += [os.path.join(sub, f) for f in sorted(os.listdir(folder)) if f.endswith(pattern)]
    cube = os.path.join(DATA, "cube", "pisa_hdr")
    if os.path.isdir(cube):
        found.append(os.path.join("cube", "pisa_hdr"))
    return found


def _source(name, size):
    from bake import ingest
    from bake.resample import resample

    if name == "procedural:sky":
        return resample(ingest.load("procedural:sky:size=512"), "cube", size)
    if name == "sky+sun":
        return sky_sun(size, sun=1.0e5)
    path = os.path.join(DATA, name)
    if not os.path.exists(path):
        pytest.skip(f"{path} not present")
    # a panorama with a few negative / NaN pixels (st_fagans) is read with them zeroed, as --nonfinite
    # zero; a square probe is ambiguous without --from
    frm = "angular" if name.startswith("angular") else None
    return resample(ingest.load(path, nonfinite="zero", from_layout=frm), "cube", size)


def subtexel_source(env, k):
    """Float64 twin of a finer quadrature of the SAME piecewise-constant cube map: each source texel
    split into k x k sub-points of its value, each with its own direction and exact solid angle
    (A(s, t) = atan2(s t, sqrt(s^2 + t^2 + 1)) at its corners): (directions (N, 3), omega (N,),
    radiance (N, 3)) for ref.exact_convolution."""
    n = env.width
    e = -1.0 + 2.0 * np.arange(n * k + 1) / (n * k)
    c = 0.5 * (e[1:] + e[:-1])
    a = np.arctan2(e[None, :] * e[:, None], np.sqrt(e[None, :] ** 2 + e[:, None] ** 2 + 1.0))
    om = a[1:, 1:] - a[:-1, 1:] - a[1:, :-1] + a[:-1, :-1]
    s, t = np.meshgrid(c, c)
    d = np.stack([np.stack(f(s, t), -1) for f in ref._CUBE]).reshape(-1, 3)
    rad = np.repeat(np.repeat(env.data.astype(np.float64), k, axis=1), k, axis=2)
    return d / np.linalg.norm(d, axis=1, keepdims=True), np.broadcast_to(om[None], (6, n * k, n * k)).reshape(-1), rad.reshape(-1, 3)


@pytest.mark.slow  # ~3 s: 96 texels against 393216 sub-points
@pytest.mark.data
def test_reference_quadrature_is_far_below_the_error_it_measures():
    """The texel-centre reference is itself a quadrature of the piecewise-constant source. Against
    a 4x4-sub-point quadrature of the same texels (subtexel_source) it differs at level 1 (r 0.2,
    a lobe ~3 texels wide) of kloofendal_overcast by 0.05 % (measured over all 1536 texels; 2x2:
    0.04 %, 8x8: 0.06 %, converging as h^2), against the 2.9 % the draft chain is measured at there:
    the reference is not what made that level miss. (Where bright texels dominate it is not so:
    procedural sky 1.2 %, spot1Lux 2.0 % -- the chain's lights and the reference both put a light
    at its texel's centre; docs/specular.md.)"""
    src = _source("latlong/kloofendal_overcast_1k.hdr", 64)
    alpha = S.roughness_to_alpha(0.2)
    out = ref.cube_directions(16).reshape(-1, 3)
    idx = S.replica_texels(out.shape[0], 96)
    d, om = ref.cube_directions(64), src.solid_angles()
    centre = ref.exact_convolution(d, om, src.data, out[idx], "ggx", alpha)
    fine = ref.exact_convolution(*subtexel_source(src, 4), out[idx], "ggx", alpha)
    w = EnvMap("cube", np.zeros((6, 16, 16, 3), np.float32)).solid_angles().reshape(-1)[idx]
    # 96 texels of the 1536: 0.05 % over the level; 0.15 % leaves room for the subset's spread and is
    # still 1/19 of the chain's measured 2.87 %
    assert ref.relative_rms_difference(fine, centre, w) <= 0.0015


# Where the estimate used to miss (measured, 32 chain from a 64 source), both at production level 1
# (r 0.2, a lobe ~3 texels wide) of the two environments whose light is almost all in exact lights,
# at ~1e-4, and why each holds now (session 8; docs/specular.md "The last two estimate misses"):
# - latlong/studio_small_09_1k.hdr: measured 0.0131 %, estimated 0.0070 % (1.88x). The chain divides
#   each exact light by the exact int W, the reference by its own texel-centre sum C(n) = sum_j
#   W(n.l_j) omega_j (off by -0.02 .. +0.12 % per texel here); that difference, 0.0157 % over the
#   level, was the whole miss (the measured error less it: 0.0067 %). It is deterministic, so no
#   replica or probe sees it; the estimate now computes it (normaliser.py: e_norm from each texel's
#   light part a(n) and 1 - N / C(n) at the replica subset, C - N from the source texels within six
#   lobe half-widths): 0.0151 %, estimate 0.0162 % (0.81x). (The reference's normaliser stays: a
#   constant source keeps it exact, and its difference from a 4x4-sub-point quadrature of the same
#   texels is smaller than with int W; the chain's would need C(n) per output texel, O(source).)
# - synthetic/spot1Lux.hdr: measured 0.0259 %, estimated 0.0132 % (1.96x). The noise sits in the few
#   texels whose lobe reaches the lamp's clamped texels: 0.018 % over the level, of which the
#   1024-texel replica subset of the 1536 read 0.0097 %. A narrow lobe's level of at most
#   REPLICA_WHOLE (1536) texels is now its own replica subset: noise 0.0226 %, estimate 0.0251 %
#   (1.03x). (What is left of the bias of mip 0's bilinear reconstruction of its two clamped texels,
#   ~0.01 %, stays unmodelled; it no longer decides the bound.)
# Both hold at draft and --max-error too. (kloofendal_overcast's draft level 1, 2.87 % measured against
# 1.86 %, holds since the down probe, 2.51 %: the blur of texel-scale detail grows as the footprint's
# width, not its area. st_fagans_interior's max_error level 1 holds since every lamp texel is a light:
# issue 15.) No environment is a known miss: the test passes strictly for every one.


@pytest.mark.slow  # ~2-4 s per environment: the exact convolution of a 32 chain from a 64 source
@pytest.mark.data
@pytest.mark.parametrize("name", ["procedural:sky", "sky+sun", *_panoramas()])
def test_estimate_bounds_measured_error_every_environment(name):
    src = _source(name, 64)
    exact = S.prefilter(src, 32, quality="reference")
    for quality in ("draft", "production"):
        _check_estimate(S.prefilter(src, 32, quality=quality), exact, f"{name} {quality}")
    # a --max-error chain: its counts come from its own pilot, its estimate must still hold
    _check_estimate(S.prefilter(src, 32, quality="production", max_error=0.01), exact, f"{name} max_error 0.01", upper=False)
