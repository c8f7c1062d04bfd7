"""LTC tables: the reference integrators, the 64 x 64 fit (small-alpha limit, finiteness, magnitude / Fresnel),
polygon shading against brute force side by side with the published table, packing and the CLI."""

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from bake.errors import BakeError
from bake.products import ltc
from tests.reference import ltc_ref
from tests.reference.brdf_ref import dfg_reference

PUBLISHED = Path(__file__).resolve().parents[3] / "shared" / "reference" / "ltc_published"
N = 64


@pytest.fixture(scope="module")
def fitted():
    # (the fit's time is measured by bench/bench_ltc.py, not asserted here)
    ltc1, ltc2, meta, extra = ltc.build(N)
    return ltc1, ltc2, meta, extra, None


@pytest.fixture(scope="module")
def published():
    f1 = PUBLISHED / "ltc_pub_ltc1_64x64x4.npy"
    if not f1.exists():
        pytest.skip("published LTC tables absent (../shared/reference/ltc_published)")
    return np.load(f1), np.load(PUBLISHED / "ltc_pub_ltc2_64x64x4.npy")


# ----------------------------------------------------------------------------- reference


def test_reference_cosine_region_matches_edge_integral():
    # the brute-force region integrator on D_o = cos / pi against the closed-form edge integral.
    # 5e-4 relative: measured up to 3.7e-4 on large quads straddling the horizon (the clamped cosine
    # is the wide, kinked worst case; on the compact GGX lobes the rule converges to < 1e-6, see
    # test_reference_albedo_matches_brdf_quadrature and the n vs 2n check in bench/bench_ltc.py)
    for q in ltc_ref.test_quads(0.6, 0.5, 20, seed=3):
        a = ltc_ref.cosine_polygon(q)
        b = ltc_ref.region_integral(lambda l: np.maximum(l[..., 2], 0.0) / np.pi, q, np.array([0.0, 0.0, 1.0]),
                                    np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), 0.5, 0.5, 64, 128)
        if a > 1e-3:
            assert abs(a - b) <= 5e-4 * a, (q.tolist(), a, b)


def test_reference_albedo_matches_brdf_quadrature():
    # two unrelated float64 methods (gnomonic polar rule vs half-vector Gauss-Legendre): 1e-5 away
    # from extreme grazing, where both need far more nodes
    for nov, r in [(0.9, 0.0), (0.5, 0.05), (0.5, 0.5), (0.05, 0.3), (1.0, 1.0), (0.3, 0.03)]:
        alpha = max(r * r, 1e-5)
        A, B, _ = dfg_reference(nov, np.sqrt(alpha))
        e = ltc_ref.brdf_albedo(nov, alpha, 64, 128)
        assert abs(e - (A + B)) < 1e-5, (nov, r, e, A + B)


@pytest.mark.slow
def test_sphere_table_matches_quadrature():
    S = ltc.sphere_table(N)
    z = 2.0 * np.arange(N) / (N - 1) - 1.0
    ln = np.arange(N) / (N - 1)
    for j in [1, 5, 20, 40, 63]:
        for i in [0, 10, 25, 31, 32, 40, 50, 63]:
            want = ltc_ref.sphere_form_factor(z[i], ln[j], n=800) / ln[j]
            # closed form vs 800-point quadrature of the clipped cap: 1e-5 (the quadrature converges
            # slowly, ~n^-3, across the azimuths where the horizon cut starts: 3.8e-5 at n = 96,
            # 7e-8 at n = 800 for the worst cap)
            assert abs(S[j, i] - want) < 1e-5, (i, j, S[j, i], want)
    assert np.allclose(S[0], np.maximum(z, 0.0))  # len -> 0 limit


def test_sphere_table_matches_published(published):
    # the same definition as the published table (their 6-digit ltc.js values)
    assert np.abs(ltc.sphere_table(N) - published[1][..., 3]).max() < 5e-6


# ----------------------------------------------------------------------------- fit


@pytest.mark.slow
def test_small_alpha_limit(fitted):
    # As alpha -> 0 the GGX lobe is exactly an LTC: a tilt d of h moves l = reflect(v, h) by 2 d in
    # the plane of incidence and by 2 (n.v) d out of it, n.l, 4 v.h and V are constant to O(alpha),
    # and GGX's slope distribution alpha^2 / (pi (alpha^2 + s^2)^2) is the clamped cosine's under
    # the linear map diag(alpha, alpha). So around the mirror direction the lobe is M = diag(2 alpha,
    # 2 alpha n.v, 1): A = 2, B = 2 n.v, and the shear and rotation cancel (C + Dz = 0, the lobe
    # centre on the mirror direction). At alpha = 1e-5 (column 0) the fit must find it on every row,
    # grazing included (the horizon is >= 40 lobe widths away). Measured: 2.5e-5 in log A and log B
    # (the float32 fit of last session: 1.7e-3, which is what the polygon test saw at roughness < 0.1),
    # 4.2e-3 in C + Dz (a shift of 0.004 alpha).
    extra = fitted[3]
    p = extra["params"][:, 0]
    nov = extra["cos_theta"]
    assert extra["alpha"][0] == pytest.approx(1e-5)
    assert np.abs(p[:, 0] - np.log(2.0)).max() < 1e-4
    assert np.abs(p[:, 1] - np.log(2.0 * nov)).max() < 1e-4
    assert np.abs(p[:, 2] + p[:, 3]).max() < 1e-2


@pytest.mark.slow  # the full 64x64 fit / float64 reference fixture
def test_matrices_finite_and_invertible(fitted):
    ltc1, ltc2, meta, extra, _ = fitted
    assert np.isfinite(ltc1).all() and np.isfinite(ltc2).all()
    M, Minv = extra["M"], extra["Minv"]
    eye = np.eye(3)
    err = np.abs(M @ Minv - eye).max(axis=(-1, -2))
    t, a = np.unravel_index(err.argmax(), err.shape)
    # float64 closed-form inverse: round trip to 1e-9 even where det M ~ alpha^2 = 1e-10
    assert err.max() < 1e-9, f"M Minv != I by {err.max():.2g} at t={t}, a={a}"
    # the stored float32 texels still give an invertible matrix whose inverse is finite, in
    # particular at roughness 0 and at grazing (the published table reaches det ~ 1e-16 there)
    Mn = ltc.unpack_ltc1(ltc1.astype(np.float64))
    det = np.linalg.det(Mn)
    assert (np.abs(det) > 0).all()
    Mi = np.linalg.inv(Mn)
    assert np.isfinite(Mi).all()
    for t, a in [(0, 0), (N - 1, 0), (N - 1, N - 1), (N - 1, 1), (0, N - 1)]:
        r = np.abs(Mi[t, a] @ Mn[t, a] - eye).max()
        assert r < 1e-3, (t, a, r)


@pytest.mark.slow  # the full 64x64 fit / float64 reference fixture
def test_magnitude_fresnel_exact(fitted):
    ltc1, ltc2, meta, extra, _ = fitted
    rows = np.array([0, 30, 55, 61, 63])
    cols = np.array([0, 1, 2, 4, 8, 16, 24, 32, 48, 63])
    r, alpha, cos_v = ltc.axes(N)
    A, B, _ = dfg_reference(cos_v[rows][None, :], np.sqrt(alpha[cols])[:, None])
    eE = np.abs(ltc2[rows][:, cols, 0].T - (A + B))
    eF = np.abs(ltc2[rows][:, cols, 1].T - B)
    # the bar, 1e-4 against exact integration (graded Gauss-Legendre, converged to ~1e-5
    # at grazing; measured 3.8e-5 / 1.1e-5)
    assert eE.max() <= 1e-4, eE.max()
    assert eF.max() <= 1e-4, eF.max()
    assert (ltc2[..., 2] == 0).all()
    assert np.allclose(ltc2[0, 0, :2], [1.0, 0.0], atol=1e-6)  # mirror at normal incidence: E = 1, F = 0


@pytest.mark.slow  # the full 64x64 fit / float64 reference fixture
def test_isotropic_at_normal_incidence(fitted):
    ltc1 = fitted[0]
    assert np.allclose(ltc1[0, :, 1:3], 0.0) and np.allclose(ltc1[0, :, 0], 1.0)


@pytest.mark.slow  # the full 64x64 fit / float64 reference fixture
def test_fit_beats_unit_cosine(fitted):
    # J (alpha^2 (int D^2 - 2 int D g)) must be below that of the start point of every cell
    extra = fitted[3]
    assert np.isfinite(extra["objective"]).all()
    assert (extra["objective"] < 0).all()  # int D^2 - 2 int D g < 0 <=> closer to g than D = 0


def test_thread_count_invariant(monkeypatch):
    r, alpha, cos_v = ltc.axes(8)
    monkeypatch.setenv("BAKE_THREADS", "1")
    p1, _ = ltc.fit_params(alpha, cos_v)
    monkeypatch.setenv("BAKE_THREADS", "2")
    p2, _ = ltc.fit_params(alpha, cos_v)
    assert np.array_equal(p1, p2)


def test_pack_round_trip():
    rng = np.random.default_rng(1)
    m = rng.normal(size=(5, 3, 3))
    m[:, 0, 1] = m[:, 1, 0] = m[:, 1, 2] = m[:, 2, 1] = 0.0
    t = ltc.pack_ltc1(m)
    assert np.allclose(ltc.unpack_ltc1(t), m / m[:, 1:2, 1:2])


# ----------------------------------------------------------------------------- shading


_CACHE = {}


def _band_errors(ltc1, ltc2, pub, lo, hi):
    if (lo, hi) in _CACHE:
        return _CACHE[(lo, hi)]
    r, alpha, cos_v = ltc.axes(N)
    a_all = [a for a in range(N) if lo <= r[a] < hi]
    cells = sorted({a_all[i] for i in np.linspace(0, len(a_all) - 1, 2).round().astype(int)})
    ours, theirs = [], []
    for a in cells:
        for t in (0, 32, 52, 62):
            quads = ltc_ref.test_quads(cos_v[t], alpha[a], 10, seed=1000 * a + t)
            tables = {"ours": (ltc.unpack_ltc1(ltc1[t, a]), float(ltc2[t, a, 0])),
                      "pub": (ltc.unpack_ltc1(pub[0][t, a]), float(pub[1][t, a, 0]))}
            _, e = ltc_ref.shading_errors(cos_v[t], alpha[a], quads, tables, n_psi=24, n_beta=96)
            ours.append(e["ours"])
            theirs.append(e["pub"])
    _CACHE[(lo, hi)] = np.concatenate(ours), np.concatenate(theirs)
    return _CACHE[(lo, hi)]


CASES = [pytest.param(b, stat) for b in ltc_ref.BANDS for stat in (50, 90)]


@pytest.mark.slow
@pytest.mark.parametrize("band,stat", CASES, ids=[f"r{c.values[0][0]:.1f}-p{c.values[1]}" for c in CASES])
def test_polygon_shading_not_worse_than_published(fitted, published, band, stat):
    # The bar: median and 90th percentile of the relative polygon-shading error no worse than
    # the published table's, per roughness band, on the same quads and the same reference. The
    # reference's own error (ltc_ref, converged to < 1e-6 relative here) is far below either table's.
    ltc1, ltc2 = fitted[0], fitted[1]
    o, p = _band_errors(ltc1, ltc2, published, *band)
    msg = f"band {band}: ours median {np.median(o):.4g} p90 {np.percentile(o, 90):.4g}; " \
          f"published median {np.median(p):.4g} p90 {np.percentile(p, 90):.4g} ({o.size} quads)"
    assert np.percentile(o, stat) <= np.percentile(p, stat), msg


# ----------------------------------------------------------------------------- CLI


def test_cli_outputs(tmp_path):
    from bake.cli import cli as main

    runner = CliRunner()
    res = runner.invoke(main, ["ltc", str(tmp_path / "t.json"), "--size", "8"])
    assert res.exit_code == 0, res.output
    d = json.loads((tmp_path / "t.json").read_text())
    assert d["ltc_1_shape"] == [8, 8, 4] and d["ltc_2_shape"] == [8, 8, 4]
    assert "ltc_1" in d["conventions"]
    res = runner.invoke(main, ["ltc", str(tmp_path / "t.h"), "--size", "8"])
    assert res.exit_code == 0, res.output
    assert "BAKE_LTC_LTC_1[8 * 8 * 4]" in (tmp_path / "t.h").read_text()
    res = runner.invoke(main, ["ltc", str(tmp_path / "l_{table}.dds"), "--size", "8"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "l_1.dds").exists() and (tmp_path / "l_2.dds").exists()
    res = runner.invoke(main, ["ltc", str(tmp_path / "x.exr"), "--size", "8"])
    # (bake.cli.main turns these BakeErrors into `error: ...` and exit status 1)
    assert isinstance(res.exception, BakeError) and "{table}" in str(res.exception)
    res = runner.invoke(main, ["ltc", str(tmp_path / "x.json"), "--size", "1"])
    assert isinstance(res.exception, BakeError) and "--size" in str(res.exception)
