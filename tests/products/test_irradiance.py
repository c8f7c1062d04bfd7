"""Irradiance products (bake/products/irradiance.py, kernels/irradiance.py, `bake irradiance`):
exact convolution vs brute force, constant environment -> pi L, every reconstruction vs its
numpy twin, ringing with and without the automatic window, degenerate inputs, the report, CLI.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from bake.envmap import EnvMap
from bake.errors import ConfigError, NonFiniteError
from bake.products import irradiance as I
from bake.resample import directions
from tests.reference import irradiance_ref as R

DATA = Path(__file__).resolve().parents[3] / "shared" / "data"
COEFF_BASES = ["sh1", "sh2", "sh3", "sh4", "ambient_cube", "hl2", "hemisphere", "ahd", "sg12", "hbasis4", "hbasis6"]


def uniform(L=(0.5, 1.0, 2.0), layout="latlong", size=256):
    from bake import layouts

    lay = layouts.get(layout)
    h, w = lay.face_shape(size)
    return EnvMap(layout, np.broadcast_to(np.float32(L), (lay.faces, h, w, 3)).copy())


def sun(h=32, value=1e4, ambient=0.01):
    data = np.full((1, h, 2 * h, 3), ambient, np.float32)
    data[0, h // 3, 5 * h // 4] = value
    return EnvMap("latlong", data)


# --------------------------------------------------------------------------- exact convolution
@pytest.mark.parametrize("layout,size", [("latlong", 48), ("cube", 10), ("angular", 20)])
def test_exact_matches_brute_force(layout, size):
    from bake import layouts

    lay = layouts.get(layout)
    h, w = lay.face_shape(size)
    data = (np.random.default_rng(1).random((lay.faces, h, w, 3)) ** 4 * 10).astype(np.float32)
    env = EnvMap(layout, data)
    n, _ = I.eval_grid(5)
    got = I.exact_irradiance(env, n)
    ref = R.exact_irradiance(data, directions(layout, h, w), env.solid_angles(), n)
    err = np.abs(got - ref).max() / np.abs(ref).max()
    # float32 texel directions / fluxes; the block test's EPS margin adds < 1e-5 of a texel's flux
    assert err < 2e-6, f"{layout}: relative error {err}"


# --------------------------------------------------------------------------- constant environment
# The SH, the LS fits and the maps reproduce a constant exactly in the continuum; what is left is
# the texel quadrature of the basis functions (the l = 2 polynomials summed at 256x128 texel
# centres: < 2e-5 relative) -- the DC term itself is exact (solid angles sum to 4 pi exactly).
TOL_UNIFORM = 1e-4
# Twelve fixed Gaussian lobes cannot sum to a constant: their LS fit ripples by about 1 %.
TOL_UNIFORM_SG = 0.03


@pytest.mark.parametrize("window", ["none", "auto", "hanning"])
def test_uniform_gives_pi_L(window):
    L = np.array([0.5, 1.0, 2.0])
    env = uniform(L)
    results, ctx = I.bake(env, COEFF_BASES + ["cube"], I.Settings(window=window, size=8))
    n, _ = I.eval_grid(6)
    for name, r in results.items():
        mask = np.ones(len(n), bool) if r.domain is None else n @ r.domain > 0
        E = r.evaluate(n[mask])
        err = np.abs(E / (math.pi * L) - 1).max()
        tol = TOL_UNIFORM_SG if name.startswith("sg") else TOL_UNIFORM
        assert err < tol, f"{name} ({window}): max relative error {err} vs pi L"
    L00 = np.asarray(results["sh2"].data["radiance"])[0]
    assert np.allclose(L00, L * 2 * math.sqrt(math.pi), rtol=1e-6)


def test_uniform_any_layout_dc_exact():
    for layout, size in (("cube", 16), ("octahedral", 16), ("angular", 32), ("paraboloid", 32), ("sphere", 32)):
        L = I.sh_project(uniform((1.0, 1.0, 1.0), layout, size), 2)
        assert L[0, 0] == pytest.approx(2 * math.sqrt(math.pi), rel=2e-6), layout


# --------------------------------------------------------------------------- reconstructions vs twins
def test_reconstructions_match_twins():
    env = sun(24, value=50.0, ambient=0.2)
    results, ctx = I.bake(env, COEFF_BASES, I.Settings(normal=(0.3, 0.5, 0.8)))
    n = R.sphere_quadrature(3000)[0]
    d = results["ambient_cube"].data
    assert np.allclose(results["ambient_cube"].evaluate(n), R.ambient_cube(np.asarray(d["irradiance"]), n))
    d = results["hemisphere"].data
    ref = R.sky_ground(np.asarray(d["radiance"]["sky"]), np.asarray(d["radiance"]["ground"]), n)
    assert np.allclose(results["hemisphere"].evaluate(n), ref)
    for name in ("hl2", "hbasis4", "hbasis6"):
        r = results[name]
        tbn = np.asarray(r.data["tangent_frame"])  # output frame = world for "yup"
        up = n[n @ tbn[2] > 0]
        nt = up @ tbn.T
        ref = R.hl2(r.data["irradiance"], nt) if name == "hl2" else R.hbasis(nt, int(name[-1])) @ np.asarray(r.data["irradiance"])
        assert np.allclose(r.evaluate(up), ref), name
    # SH: E(n) = sum Y_i E_i with the twin's basis and A_l
    for order in (1, 2, 4):
        r = results[f"sh{order}"]
        E_ref = R.sh_irradiance(np.asarray(r.data["radiance"]), order)
        assert np.allclose(r.evaluate(n), R.sh_eval(E_ref, order, n))
        # shader constants: albedo * sum c_i p_i(n) = E / pi
        c = np.asarray(r.data["shader"]["constants"])
        assert np.allclose(I.sh_polynomials(n, order) @ c, r.evaluate(n) / math.pi)


def test_hl2_frame_and_hbasis_orthonormal():
    m = I.HL2_DIRS
    assert np.allclose(np.linalg.norm(m, axis=1), 1.0)
    assert np.allclose(m @ m.T, np.eye(3))  # an orthonormal basis tilted so each is 54.7 deg from the normal
    assert np.allclose(m[:, 2], 1 / math.sqrt(3))
    q, w = R.sphere_quadrature(200000)
    up = q[:, 2] > 0
    H = I.hbasis(q[up], 6)
    G = (H * w[up, None]).T @ H
    assert np.abs(G - np.eye(6)).max() < 3e-3
    assert np.allclose(H, R.hbasis(q[up], 6))


def test_sg_maths():
    # cancellation-free lambda -> 0 (the notes' corrected formula 2 pi (1 - e^{-2 lambda}) / lambda)
    assert I.sg_integral(1e-12) == pytest.approx(4 * math.pi, rel=1e-11)
    assert I.sg_integral(1e-5) == pytest.approx(2 * math.pi * -math.expm1(-2e-5) / 1e-5, rel=1e-14)
    assert I.sg_integral(3.0) == pytest.approx(2 * math.pi * (1 - math.exp(-6)) / 3, rel=1e-14)
    q, w = R.sphere_quadrature(200000)
    mu1, mu2 = np.array([0.0, 0.0, 1.0]), np.array([0.6, 0.0, 0.8])
    num = np.sum(w * R.sg(q, mu1, 4.0) * R.sg(q, mu2, 2.5))
    assert I.sg_inner(mu1, np.array(4.0), mu2, np.array(2.5)) == pytest.approx(num, rel=1e-4)
    assert I.sg_inner(mu1, np.array(1e-12), -mu1, np.array(1e-12)) == pytest.approx(4 * math.pi, rel=1e-9)
    for lam in (0.05, 3.8, 40.0):
        mu, table = I.sg_cosine_table(lam)
        c = np.array([-0.9, -0.3, 0.0, 0.4, 0.95, 1.0])
        ref = R.sg_cosine(lam, c, (q, w))
        assert np.allclose(np.interp(c, mu, table), ref, rtol=2e-3, atol=1e-4 * ref.max()), lam
    mu, table = I.sg_cosine_table(1e-9)
    assert table[-1] == pytest.approx(math.pi, rel=1e-6)  # lambda -> 0: int cos+ = pi


# --------------------------------------------------------------------------- ringing and windows
def dense_min(r, n=20000):
    d = R.sphere_quadrature(n)[0]  # not the probe set the automatic window used
    E = r.evaluate(d)
    return E.min() / E.max()


def test_sun_rings_without_window_and_not_with_auto():
    env = sun(32)
    for name in ("sh1", "sh2", "sh4"):
        none = dense_min(I.bake(env, [name], I.Settings(window="none"))[0][name])
        auto_r = I.bake(env, [name], I.Settings(window="auto"))[0][name]
        auto = dense_min(auto_r)
        assert none < -0.02, f"{name}: expected ringing without a window, min/max {none}"
        assert auto >= -1e-6, f"{name}: auto window left min/max {auto}"
        # (Hanning / Lanczos at width order + 1 guarantee nothing for irradiance: on sh2 a point
        # light's negative lobe deepens from -3.7 % to -6.6 % with Hanning, see docs/irradiance.md.)
        assert auto_r.data["window"]["heat_t"] > 0


def test_auto_window_is_identity_when_not_needed():
    env = uniform((1.0, 1.0, 1.0), size=32)
    r = I.bake(env, ["sh2"], I.Settings(window="auto"))[0]["sh2"]
    assert r.data["window"]["weights"] == [1.0, 1.0, 1.0]


# --------------------------------------------------------------------------- degenerate inputs
@pytest.mark.parametrize("layout,h,w", [("latlong", 1, 1), ("latlong", 1, 2), ("cube", 1, 1)])
def test_tiny_inputs_no_nan(layout, h, w):
    faces = 6 if layout == "cube" else 1
    env = EnvMap(layout, np.random.default_rng(2).random((faces, h, w, 3)).astype(np.float32) + 0.1)
    results, ctx = I.bake(env, COEFF_BASES + ["cube"], I.Settings(window="auto", size=2), exact=True)
    for row in I.report(ctx, results):
        assert all(np.isfinite(v) for k, v in row.items() if isinstance(v, float)), row
    for r in results.values():
        assert np.all(np.isfinite(r.evaluate(I.eval_grid(3)[0]))), r.name


@pytest.mark.parametrize("peak,floor", [(3e38, 1e-38), (1e30, 0.0), (1e-30, 1e-40)])
def test_extreme_dynamic_range(peak, floor):
    data = np.full((1, 16, 32, 3), floor, np.float32)
    data[0, 4, 9] = peak
    env = EnvMap("latlong", data)
    results, ctx = I.bake(env, COEFF_BASES, I.Settings(window="auto"), exact=True)
    L = np.asarray(results["sh2"].data["radiance"])
    assert np.all(np.isfinite(L)) and L[0, 0] > 0
    for row in I.report(ctx, results):
        assert all(np.isfinite(v) for k, v in row.items() if isinstance(v, float)), row


def test_nonfinite_is_an_error():
    data = np.ones((1, 8, 16, 3), np.float32)
    data[0, 2, 3, 1] = np.nan
    with pytest.raises(NonFiniteError, match="1 non-finite"):
        I.bake(EnvMap("latlong", data), ["sh2"])


def test_bad_settings():
    with pytest.raises(ConfigError):
        I.parse_bases("sh9")
    with pytest.raises(ConfigError):
        I.bake(uniform(size=8), ["sh2"], I.Settings(window="gauss"))
    with pytest.raises(ConfigError):
        I.frame_matrix("xup")


# --------------------------------------------------------------------------- frames
def test_frames_rotate_coefficients():
    env = sun(16, value=100.0)
    yup = I.sh_project(env, 2, "yup")
    rh = I.sh_project(env, 2, "rh")  # z -> -z: L10, L2-1, L21 change sign
    s = np.array([1, 1, -1, 1, 1, -1, 1, -1, 1])[:, None]
    assert np.allclose(rh, yup * s, rtol=1e-5, atol=1e-6 * np.abs(yup).max())
    # the reconstruction does not depend on the frame
    n = I.eval_grid(4)[0]
    a = I.bake(env, ["sh2", "ahd"], I.Settings(frame="yup"))[0]
    b = I.bake(env, ["sh2", "ahd"], I.Settings(frame="zup"))[0]
    for k in a:
        assert np.allclose(a[k].evaluate(n), b[k].evaluate(n), rtol=1e-5, atol=1e-6)


# --------------------------------------------------------------------------- report
def test_report_orders_sh_by_error():
    env = sun(32, value=200.0, ambient=0.5)
    results, ctx = I.bake(env, COEFF_BASES + ["cube"], I.Settings(size=16), exact=True)
    rows = {r["basis"]: r for r in I.report(ctx, results)}
    assert rows["sh1"]["rel_rmse"] > rows["sh2"]["rel_rmse"] > rows["sh4"]["rel_rmse"]
    assert rows["cube"]["rel_rmse"] < 0.02
    assert rows["hl2"]["domain"] == "hemisphere"
    assert "sh2" in I.format_report(list(rows.values()))


@pytest.mark.data
def test_single_pixel_oracle():
    """SOURCES.md: spot1Lux.hdr's one pixel carries L dOmega = 0.959: E = 0.959 facing it, 0 away."""
    path = DATA / "synthetic" / "spot1Lux.hdr"
    if not path.exists():
        pytest.skip("shared data absent")
    from bake.ingest import load

    env = load(path)
    d = directions("latlong", env.height, env.width)[0, 213, 597].astype(np.float64)
    E = I.exact_irradiance(env, np.stack([d, -d]))
    assert E[0].mean() == pytest.approx(0.959, abs=0.002)
    assert np.abs(E[1]).max() == 0.0


# --------------------------------------------------------------------------- command line
def test_cli(tmp_path):
    from click.testing import CliRunner

    from bake.cli.commands.irradiance import command
    from bake.writers.image import write_image

    src = tmp_path / "env.exr"
    write_image(src, sun(16, value=20.0, ambient=0.3).data[0])
    out = tmp_path / "irr.json"
    res = CliRunner().invoke(command, [str(src), str(out), "--basis", "sh2,ambient_cube,hl2,cube", "--window", "auto",
                                       "--report", "--size", "8"])
    assert res.exit_code == 0, res.output
    doc = json.loads(out.read_text())
    assert set(doc["bases"]) == {"sh2", "ambient_cube", "hl2", "cube"}
    assert len(doc["bases"]["sh2"]["irradiance"]) == 9
    assert Path(doc["bases"]["cube"]["file"]).exists()
    assert "rel RMSE" in res.output
    hdr = tmp_path / "irr.h"
    res = CliRunner().invoke(command, [str(src), str(hdr), "--basis", "sh2,sg12,hbasis6"])
    assert res.exit_code == 0, res.output
    assert "static const float BAKE_IRRADIANCE_SH2_SHADER[9 * 3]" in hdr.read_text()  # bake.writers.tables layout
    res = CliRunner().invoke(command, [str(src), str(tmp_path / "irr.exr"), "--basis", "octahedral", "--size", "8"])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(command, [str(src), str(tmp_path / "irr.exr"), "--basis", "sh2"])
    assert res.exit_code != 0
