"""Specular chains (bake/products/specular.py, kernels/prefilter.py) against the float64 twin
(tests/reference/specular_ref.py) and the properties a prefiltered chain must have."""

import glob
import os

import numpy as np
import pytest

from bake.envmap import EnvMap
from bake.products import specular as S
from bake.resample import directions
from reference import specular_ref as ref

DATA = os.path.join(os.path.dirname(__file__), "..", "..", "..", "shared", "data", "latlong")

# Tolerances
PRODUCTION_RMSE = 0.01  # the bound on relative RMSE per mip at `production`
MEAN_RTOL = 0.005  # mean radiance of each mip vs the source, normalised lobes (issue)
TWIN_RTOL = 2e-5  # warp exact kernel (float64 sums, float32 output) vs the numpy twin
LOD_ATOL = 1e-3  # the kernels' texel-size lod term: a cubic fit of log2, |error| < 8e-4 in lod
TAP_RTOL = 2e-6  # chain_bilinear_lf vs kernels/chain.py chain_bilinear: the same lerps, float32
CONST_RTOL = 2e-6  # constant in -> constant out: a ratio of float32 sums of equal terms


def sky_sun(n, sun=1.0e5, layout="cube"):
    """A smooth sky (gradient + lobes) with a sun of radiance `sun` a few texels wide."""
    if layout == "cube":
        d = directions("cube", n, n).astype(np.float64)
    else:
        d = directions(layout, n, n).astype(np.float64)
    y = d[..., 1:2]
    base = 0.3 + 0.7 * np.clip(y, 0, 1) * np.array([0.4, 0.6, 1.0]) + 0.2 * (1 + d[..., 0:1]) ** 3 * np.array([1.0, 0.5, 0.2])
    s = np.array([0.45, 0.55, -0.7])
    s /= np.linalg.norm(s)
    cos = d @ s
    base = base + sun * (cos > np.cos(0.04))[..., None] * np.array([1.0, 0.9, 0.8])
    return EnvMap(layout, base.astype(np.float32))


def rmse_per_level(a, b):
    return [S.relative_rmse(x.data, y.data, x.solid_angles()) for x, y in zip(a.levels, b.levels)]


def twin_chain(src, chain):
    """Every level of `chain` recomputed by the numpy twin from the texels of `src`."""
    out = []
    for lev, alpha in zip(chain.levels, chain.alpha):
        if alpha == 0.0 and chain.lobe == "ggx":
            out.append(None)
            continue
        dirs = directions(chain.layout, lev.height, lev.width)
        res = ref.exact_convolution(directions(src.layout, src.height, src.width), src.solid_angles(), src.data,
                                    dirs, chain.lobe, alpha)
        out.append(res.reshape(lev.data.shape))
    return out


def _unit_directions(n, seed):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return (d / np.linalg.norm(d, axis=1, keepdims=True)).astype(np.float32)


@pytest.mark.parametrize("layout", S.LAYOUTS)
def test_texel_lod_term_matches_twin(layout):
    # kernels/prefilter.py LOD_DENSITY (no log2f in the sampling loop) against -1/2 log2 of the
    # density written from the map's geometry; includes face centres, edges and corners
    from bake import runtime
    from bake.kernels.prefilter import LOD_DENSITY

    wp = runtime.warp()
    fn = LOD_DENSITY[layout]

    @wp.kernel
    def apply(d: wp.array(dtype=wp.vec3), out: wp.array(dtype=float)):
        i = wp.tid()
        out[i] = fn(d[i])

    special = np.array([[1, 0, 0], [0, -1, 0], [1, 1, 0], [1, 1, 1], [-1, 1, -1], [0.2, 0.3, -1]], np.float64)
    d = np.concatenate([_unit_directions(20000, 1), (special / np.linalg.norm(special, axis=1, keepdims=True)).astype(np.float32)])
    out = wp.zeros(len(d), dtype=float, device="cpu")
    wp.launch(apply, len(d), [wp.array(d, dtype=wp.vec3, device="cpu"), out], device="cpu")
    want = ref.texel_lod_term(layout, d)
    err = np.abs(out.numpy() - want)
    assert err.max() <= LOD_ATOL, f"{layout}: lod term off by {err.max():.2e} at {d[err.argmax()]}"


@pytest.mark.parametrize("layout", S.LAYOUTS)
def test_level_face_taps_match_chain_bilinear(layout):
    # The sampling loop's addressing (level_face_table + chain_bilinear_lf) reads the same
    # texels with the same weights as kernels/chain.py's chain_bilinear, at every level and face,
    # including lookups at u, v = 0 and 1 (the padded borders)
    from bake import runtime
    from bake.resample.chain import build_chain
    from bake.kernels.chain import Chain, chain_bilinear
    from bake.kernels.prefilter import chain_bilinear_lf

    wp = runtime.warp()
    src = sky_sun(32, sun=50.0, layout=layout)
    ch = build_chain(src)
    size, start = S.level_face_table(ch)

    @wp.kernel
    def taps(ch: Chain, size: wp.array(dtype=wp.vec3), start: wp.array(dtype=int), q: wp.array(dtype=wp.vec4),
             a: wp.array(dtype=wp.vec3), b: wp.array(dtype=wp.vec3)):
        i = wp.tid()
        lev = int(q[i][0])
        face = int(q[i][1])
        j = lev * ch.faces + face
        a[i] = chain_bilinear(ch, lev, face, q[i][2], q[i][3])
        b[i] = chain_bilinear_lf(ch.data, size[j], start[j], q[i][2], q[i][3])

    rng = np.random.default_rng(2)
    n = 20000
    uv = rng.random((n, 2))
    uv[:200] = rng.integers(0, 2, (200, 2))  # corners and edges of the faces
    q = np.stack([rng.integers(0, ch.levels, n), rng.integers(0, ch.faces, n), uv[:, 0], uv[:, 1]], axis=1)
    a = wp.zeros(n, dtype=wp.vec3, device="cpu")
    b = wp.zeros(n, dtype=wp.vec3, device="cpu")
    wp.launch(taps, n, [ch, size, start, wp.array(q.astype(np.float32), dtype=wp.vec4, device="cpu"), a, b], device="cpu")
    np.testing.assert_allclose(b.numpy(), a.numpy(), rtol=TAP_RTOL, atol=1e-6 * float(np.abs(src.data).max()))


@pytest.mark.slow
@pytest.mark.parametrize("taps", ["bilinear", "trilinear"])
def test_both_taps_meet_production_error(taps):
    # The stochastic level (one bilinear tap at floor(lod + xi)) has the trilinear read as its
    # expectation: both readers keep production under the bound, and the two chains agree to
    # within the sampling error of either (2 x the bound)
    src = sky_sun(64, sun=1.0e4)
    got = S.prefilter(src, 32, quality="production", taps=taps)
    other = S.prefilter(src, 32, quality="production", taps="trilinear" if taps == "bilinear" else "bilinear")
    exact = twin_chain(src, got)
    for lev, (g, o, want) in enumerate(zip(got.levels, other.levels, exact)):
        if want is None:
            continue
        err = S.relative_rmse(g.data, want, g.solid_angles())
        assert err <= PRODUCTION_RMSE, f"{taps} level {lev}: relative RMSE {err:.4f}"
        assert S.relative_rmse(g.data, o.data, g.solid_angles()) <= 2 * PRODUCTION_RMSE, f"level {lev}"


@pytest.mark.parametrize("alpha", [1e-4, 0.0156, 0.25, 0.7, 0.99995, 1.0])
def test_ggx_lobe_norm_closed_form(alpha):
    # lobe_norm's closed form for GGX against adaptive quadrature of the twin's textbook lobe
    # D(h) n.l (which carries the 1/pi that the kernels' scaled form drops)
    from scipy.integrate import quad

    norm, peak = S.lobe_norm("ggx", alpha)
    # c = 1 - e^-y spreads the peak at c = 1 (width ~alpha^2 in c) over y ~ 2 ln(1/alpha)
    val, _ = quad(lambda y: float(ref.lobe("ggx", -np.expm1(-y), alpha)) * np.exp(-y), 0.0, 80.0, limit=400,
                  epsabs=0.0, epsrel=1e-9)
    # the twin's (n.h)^2 (a^2 - 1) + 1 cancels to ~a^2 at the peak: ~1e-16 / a^2 relative (1e-8 at
    # alpha = 1e-4), so 1e-7
    np.testing.assert_allclose(norm / np.pi, 2.0 * np.pi * val, rtol=1e-7)
    assert peak == pytest.approx(1.0 / (alpha * alpha), rel=1e-12)


def test_cube_directions_match_twin():
    np.testing.assert_allclose(directions("cube", 8, 8), ref.cube_directions(8), atol=1e-6)


@pytest.mark.parametrize("lobe", S.LOBES)
def test_exact_kernel_matches_numpy_twin(lobe):
    src = sky_sun(16, sun=1.0e3)
    chain = S.prefilter(src, 16, lobe=lobe, quality="reference")
    assert chain.source_size == 16
    for lev, (got, want) in enumerate(zip(chain.levels, twin_chain(src, chain))):
        if want is None:
            np.testing.assert_array_equal(got.data, src.data)  # mirror = the source itself
            continue
        np.testing.assert_allclose(got.data, want, rtol=TWIN_RTOL, err_msg=f"{lobe} level {lev}")


@pytest.mark.slow
@pytest.mark.parametrize("lobe", S.LOBES)
def test_production_error_procedural_sun(lobe):
    src = sky_sun(64)
    prod = S.prefilter(src, 32, lobe=lobe, quality="production")
    assert prod.source_size == 64
    exact = twin_chain(src, prod)
    for lev, (got, want) in enumerate(zip(prod.levels, exact)):
        if want is None:
            continue
        err = S.relative_rmse(got.data, want, got.solid_angles())
        assert err <= PRODUCTION_RMSE, f"{lobe} level {lev} alpha {prod.alpha[lev]:.4g}: relative RMSE {err:.4f}"


def test_production_error_octahedral():
    src = sky_sun(64, layout="octahedral")
    prod = S.prefilter(src, 32, layout="octahedral", quality="production")
    exact = S.prefilter(src, 32, layout="octahedral", quality="reference")
    for lev, err in enumerate(rmse_per_level(prod, exact)):
        assert err <= PRODUCTION_RMSE, f"octahedral level {lev}: relative RMSE {err:.4f}"


PANORAMAS = ["pedestrian_overpass_1k.hdr", "venice_sunset_1k.hdr", "royal_esplanade_1k.hdr"]


@pytest.mark.data
@pytest.mark.parametrize("name", PANORAMAS)
def test_production_error_real_panoramas(name):
    path = os.path.join(DATA, name)
    if not os.path.exists(path):
        pytest.skip(f"{path} not present")
    import OpenImageIO as oiio

    from bake.resample import resample

    pixels = oiio.ImageBuf(path).get_pixels(oiio.FLOAT)[..., :3]
    src = resample(EnvMap("latlong", pixels[None]), "cube", 64)
    prod = S.prefilter(src, 32, quality="production")
    exact = S.prefilter(src, 32, quality="reference")
    errs = rmse_per_level(prod, exact)
    assert max(errs) <= PRODUCTION_RMSE, f"{name}: relative RMSE per mip {np.round(errs, 4).tolist()}"


@pytest.mark.parametrize("layout", S.LAYOUTS)
@pytest.mark.parametrize("lobe", S.LOBES)
def test_constant_environment(layout, lobe):
    c = np.array([0.25, 1.5, 3.0], np.float32)
    n = 16
    src = EnvMap(layout, np.broadcast_to(c, (6 if layout == "cube" else 1, n, n, 3)).copy())
    chain = S.prefilter(src, n, layout=layout, lobe=lobe, quality="draft")
    for lev, env in enumerate(chain.levels):
        np.testing.assert_allclose(env.data, np.broadcast_to(c, env.data.shape), rtol=CONST_RTOL, err_msg=f"level {lev}")


@pytest.mark.slow
@pytest.mark.parametrize("lobe", S.LOBES)
def test_mean_radiance_kept(lobe):
    # A bright but resolved sun: with a 1e5 sun a 2x2 face samples the convolved sun at so few
    # directions that its texel-centre mean is off the integral, whatever the integrator.
    # Levels of 4x4 texels or fewer a face sample the convolved map at too few directions for
    # their texel-centre mean to be the integral: there the exact convolution's own mean is the
    # target (what the integrator must keep), and the source mean from 8x8 up.
    src = sky_sun(64, sun=100.0)
    chain = S.prefilter(src, 32, lobe=lobe, quality="production")
    exact = twin_chain(src, chain)
    m0 = src.mean_radiance()
    for lev, (env, want) in enumerate(zip(chain.levels, exact)):
        if env.width >= 8:
            np.testing.assert_allclose(env.mean_radiance(), m0, rtol=MEAN_RTOL, err_msg=f"{lobe} level {lev}")
        if want is not None:
            m_exact = EnvMap("cube", want.astype(np.float32)).mean_radiance()
            np.testing.assert_allclose(env.mean_radiance(), m_exact, rtol=MEAN_RTOL, err_msg=f"{lobe} level {lev}")


def test_roughness_zero_and_tiny_alpha_reproduce_source():
    src = sky_sun(32, sun=50.0)
    chain = S.prefilter(src, 32)
    np.testing.assert_array_equal(chain.levels[0].data, src.data)
    # alpha = 1e-4 through the sampling kernel: every sample reads within ~1e-4 rad of the texel
    # centre, i.e. the texel plus ~0.3% of its neighbours' differences (texel ~0.06 rad)
    smooth = sky_sun(32, sun=0.0)
    tiny = S.prefilter(smooth, 32, roughness=[0.01])
    assert tiny.alpha == [pytest.approx(1e-4)] and tiny.samples[0] > 0
    assert S.relative_rmse(tiny.levels[0].data, smooth.data, src.solid_angles()) < 1e-4


@pytest.mark.parametrize("lobe", S.LOBES)
def test_bright_sun_stays_finite_and_positive(lobe):
    src = sky_sun(32, sun=1.0e6)
    chain = S.prefilter(src, 32, lobe=lobe, roughness=[0.0, 0.01, 0.05, 0.3, 1.0] if lobe == "ggx" else None)
    for lev, env in enumerate(chain.levels):
        assert np.all(np.isfinite(env.data)), f"level {lev} not finite"
        assert env.data.min() >= 0.0, f"level {lev} min {env.data.min()}"


def test_one_by_one_mips():
    cube = S.prefilter(sky_sun(16), 16)
    assert [e.width for e in cube.levels] == [16, 8, 4, 2, 1]
    assert cube.levels[-1].data.shape == (6, 1, 1, 3) and cube.roughness[-1] == 1.0
    octa = S.prefilter(sky_sun(16, layout="octahedral"), 16, layout="octahedral")
    assert [e.width for e in octa.levels] == [16, 8, 4, 2]


def test_mappings_round_trip():
    for name in S.MAPPINGS:
        r = np.array(S.level_roughness(9, name))
        assert r[0] == 0.0 and r[-1] == pytest.approx(1.0) and np.all(np.diff(r) > 0)
        np.testing.assert_allclose(S.roughness_lod(r, 9, name), np.arange(9), atol=1e-9)


def _face_grid_pairs(n):
    """Index pairs (flat, 6*n*n) of texels adjacent across a cube seam, and inside faces."""
    d = directions("cube", n, n).reshape(-1, 3).astype(np.float64)
    face = np.repeat(np.arange(6), n * n)
    from scipy.spatial import cKDTree

    pairs = cKDTree(d).query_pairs(1.2 * 2.0 / n, output_type="ndarray")
    cross = face[pairs[:, 0]] != face[pairs[:, 1]]
    ang = np.arccos(np.clip(np.sum(d[pairs[:, 0]] * d[pairs[:, 1]], axis=1), -1, 1))
    return pairs, cross, ang


def test_seam_jumps_no_larger_than_interior_differences():
    chain = S.prefilter(sky_sun(64, sun=1.0e3), 64)
    for lev, env in enumerate(chain.levels):
        n = env.width
        if n < 4:
            continue
        pairs, cross, ang = _face_grid_pairs(n)
        lum = env.data.reshape(-1, 3) @ env.luma()
        # differences per radian, so the seams' shorter / longer texel spacings compare fairly
        grad = np.abs(lum[pairs[:, 0]] - lum[pairs[:, 1]]) / ang
        assert grad[cross].max() <= 1.1 * grad[~cross].max(), f"level {lev}: seam {grad[cross].max():.4g} vs interior {grad[~cross].max():.4g}"


def test_bit_identical_for_any_thread_count(monkeypatch):
    src = sky_sun(32, sun=1.0e4)
    runs = [S.prefilter(src, 32, threads=t).arrays() for t in (1, 2, 3)]
    monkeypatch.setenv("BAKE_THREADS", "5")
    runs.append(S.prefilter(src, 32).arrays())
    for other in runs[1:]:
        for a, b in zip(runs[0], other):
            np.testing.assert_array_equal(a, b)


def test_cli_writes_levels(tmp_path):
    from click.testing import CliRunner

    from bake.cli.commands.specular import command

    runner = CliRunner()
    res = runner.invoke(command, ["procedural:uniform", str(tmp_path / "spec_{level}.exr"), "--size", "8", "--quality", "draft"])
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"spec_{i}.exr" for i in range(4)]
    res = runner.invoke(command, ["procedural:uniform", str(tmp_path / "all.exr"), "--size", "8", "--layout", "octahedral"])
    assert res.exit_code == 0, res.output
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(tmp_path / "all.exr"))
    parts = []
    while inp.seek_subimage(len(parts), 0):
        parts.append((inp.spec().width, inp.spec().getattribute("bake:roughness")))
    inp.close()
    assert [w for w, _ in parts] == [8, 4, 2] and parts[-1][1] == pytest.approx(1.0)


def test_bad_settings_raise_bake_errors():
    from bake.errors import BakeError

    src = sky_sun(8)
    for kwargs in (dict(size=0), dict(size=8, lobe="phong"), dict(size=8, mapping="x"), dict(size=8, min_size=16),
                   dict(size=7, layout="octahedral"), dict(size=8, samples=0)):
        with pytest.raises(BakeError):
            S.prefilter(src, **kwargs)
