"""The fitted lookup (bake.products.lookup): its target and objective against a float64 brute-force
twin written from the maths, the optimiser, the table's bounds and limits, held-out gains,
determinism, the shading functions and the writers.

Environments here are small (lat-longs 64 - 128 wide, chains 16 - 32) so that every test takes
seconds; the full fit and its error table are bench/bench_lookup.py."""

import json

import numpy as np
import pytest

from bake.envmap import EnvMap
from bake.products import lookup as lk
from tests.reference.brdf_ref import ggx_brdf_cos

CENTRE = np.array([0.48, 0.36, -0.8]) / np.linalg.norm([0.48, 0.36, -0.8])


def analytic_radiance(d):
    """A smooth environment with structure: a gradient, a saddle and a 20-degree bright lobe."""
    d = np.asarray(d, np.float64)
    return np.stack([1.0 + 0.6 * d[..., 1] + 0.4 * d[..., 0] * d[..., 2] + 3.0 * np.exp(8.0 * (d @ CENTRE - 1.0)),
                     0.8 + 0.3 * d[..., 0],
                     0.5 + 0.2 * d[..., 2] + 1.5 * np.exp(8.0 * (d @ CENTRE - 1.0))], axis=-1)


def analytic_env(width=256):
    from bake.resample import directions

    d = directions("latlong", width // 2, width).reshape(1, width // 2, width, 3)
    return EnvMap("latlong", analytic_radiance(d).astype(np.float32), {"source": "analytic"})


@pytest.fixture(scope="module")
def analytic():
    return lk.FitEnv(analytic_env(), "analytic", chain_size=32)


@pytest.fixture(scope="module")
def sky():
    return lk.FitEnv(lk.load_env("procedural:sky:sun=0", size=128), "sky", chain_size=32)


def twin_integral(n, v, alpha, radiance, nz=400, nphi=800):
    """Brute force of int L(l) f(v, l) (n.l) dl per frame and of the albedo int f (n.l) dl: the
    midpoint rule in (z = n.l, phi) of the local frame (n = +z, v in the xz plane), dl = dz dphi;
    f from tests/reference/brdf_ref.py (GGX, height-correlated Smith, F = 1)."""
    z = (np.arange(nz) + 0.5) / nz
    phi = (np.arange(nphi) + 0.5) / nphi * 2.0 * np.pi
    Z, P = np.meshgrid(z, phi, indexing="ij")
    s = np.sqrt(1.0 - Z * Z)
    l_loc = np.stack([s * np.cos(P), s * np.sin(P), Z], axis=-1).reshape(-1, 3)
    dw = (1.0 / nz) * (2.0 * np.pi / nphi)
    out, alb = [], []
    for nk, vk in zip(n, v):
        mu = nk @ vk
        e1 = vk - mu * nk
        e1 = e1 / np.linalg.norm(e1)
        e2 = np.cross(nk, e1)
        v_loc = np.array([np.sqrt(max(1.0 - mu * mu, 0.0)), 0.0, mu])
        f = ggx_brdf_cos(np.broadcast_to(v_loc, l_loc.shape), l_loc, alpha) * dw
        world = l_loc[:, :1] * e1 + l_loc[:, 1:2] * e2 + l_loc[:, 2:3] * nk
        out.append(f @ radiance(world))
        alb.append(f.sum())
    return np.array(out), np.array(alb)


def some_frames(count, nov, salt=3):
    n, psi = lk.frames(count, salt)
    v, _, _ = lk.view_vectors(n, psi, np.full(count, nov))
    return n, v


# ---------------------------------------------------------------------------- target
@pytest.mark.parametrize("roughness,nov", [(0.3, 0.8), (0.5, 0.3), (0.7, 0.1)])
def test_target_matches_brute_force_twin(analytic, roughness, nov):
    n, v = some_frames(6, nov)
    alpha = roughness ** 2
    got, E = lk.exact_radiance(analytic, n, v, alpha)
    want, alb = twin_integral(n, v, alpha, analytic_radiance)
    # the fit's rule (RULE_ORDER = 12) is within 0.6 % of the albedo down to grazing n.v and within
    # 0.9 % of the integral on this map (measured: the worst of these 18 frames; 2 % at r = 0.9,
    # n.v = 0.05; order 16 is within 0.12 %); the twin's midpoint rule is converged to 1e-6 (400 x 800
    # vs 800 x 1600 nodes)
    assert np.allclose(E, alb, rtol=8e-3), (E, alb)
    err = np.abs(got - want) / np.abs(want)
    assert err.max() < 1.2e-2, err
    # ... and the rule converges to the twin: order 16 is within 0.2 % (what is left is the bilinear
    # texture of the analytic map, 1.4-degree texels: ~1e-4 under the r = 0.5 lobe, 1.2e-3 under r = 0.3)
    fine, _ = lk.exact_radiance(analytic, n, v, alpha, order=16)
    assert (np.abs(fine - want) / np.abs(want)).max() < 2e-3


def test_rule_albedo_is_the_dfg_albedo():
    from tests.reference.brdf_ref import dfg_reference

    mu = np.array([0.02, 0.1, 0.3, 0.6, 1.0])
    for r in (0.05, 0.3, 0.6, 1.0):
        _, w = lk.target_rule(mu, r * r)
        A, B, _ = dfg_reference(mu, np.full(mu.shape, r))
        # RULE_ORDER's measured accuracy (module docstring): within 0.6 % down to n.v = 0.02
        assert np.allclose(w.sum(axis=1), A + B, rtol=6e-3), (r, w.sum(axis=1), A + B)
        assert np.all(w >= 0.0)


def test_lights_are_the_bright_texels_through_the_brdf():
    """The sun's texels (split_lights) enter the target as point lights: sum_i f(v, l_i) (n.l_i) P_i,
    checked against the twin's BRDF (tests/reference/brdf_ref.py) light by light. (A quadrature over
    the unsplit map is no reference here: a product rule does not resolve a compact sun in a wide
    lobe; it moves by 20 % between orders 40 and 120.)"""
    spec = "procedural:sky:radius=3,sun=200"
    fe = lk.FitEnv(lk.load_env(spec, size=128), spec, chain_size=16)
    assert len(fe.light_dirs) > 0 and fe.uses_lights(0.49) and not fe.uses_lights(1e-4)
    n, v = some_frames(32, 0.6)
    mu = np.sum(n * v, axis=1)
    got = lk.point_lights(fe.light_dirs, fe.light_power, n, v, mu, 0.49)
    want = np.zeros_like(got)
    for k in range(len(n)):
        e1 = v[k] - mu[k] * n[k]
        e1 /= np.linalg.norm(e1)
        frame = np.stack([e1, np.cross(n[k], e1), n[k]])
        v_loc = frame @ v[k]
        l_loc = fe.light_dirs @ frame.T
        want[k] = ggx_brdf_cos(np.broadcast_to(v_loc, l_loc.shape), l_loc, 0.49) @ fe.light_power
    assert np.allclose(got, want, rtol=1e-10, atol=1e-14)
    # and the target adds them to the rule over the residual (which keeps the rest of the map)
    I, _ = lk.exact_radiance(fe, n, v, 0.49)
    world, w, _, _ = lk.target_directions(n, v, 0.49)
    rest = np.einsum("pq,pqc->pc", w, lk._lookup(fe.residual, fe.env.layout, world))
    assert np.allclose(I, rest + got, rtol=1e-12)


# ---------------------------------------------------------------------------- objective
def twin_objective(fenv, r, nov, n, v, t, dr, twin):
    """J without REG from the maths: E and I by the twin (`twin` = twin_integral(...)), L_pre by the
    chain's own trilinear read at the exact bent direction and level (no tabulation)."""
    from bake.resample.chain import build_chain

    I, E = twin
    R = 2.0 * nov * n - v
    levels = [build_chain(x) for x in fenv.chain.levels]
    lod = lk.lod_of(r + dr, len(levels), fenv.chain.mapping)
    pre = lk.read_levels(levels, fenv.chain.layout, lk.bent(R, n, np.full(len(n), t)), lod)
    return np.abs(E[:, None] * pre - I).sum() / np.abs(I).sum()


@pytest.mark.parametrize("r,nov", [(0.5, 0.3), (0.7, 0.15)])
def test_objective_matches_brute_force_twin(analytic, r, nov):
    K = 8
    row = lk.fit_row_data([analytic], r, [nov], n_frames=K, salt=0)
    n, psi = lk.frames(K, 0)
    v, _, _ = lk.view_vectors(n, psi, np.full(K, nov))
    twin = twin_integral(n, v, r * r, analytic_radiance, nz=300, nphi=600)
    for t, dr in [(0.0, 0.0), (0.3, 0.05), (0.6, -0.1)]:
        got = row.objective(np.array([[np.sqrt(t), dr]]), 1)[0] - lk.REG * (t + (dr / lk.DR_MAX) ** 2)
        want = twin_objective(analytic, r, nov, n, v, t, dr, twin)
        # target twin (~1 %) and the arc's Catmull-Rom tabulation (T_NODES) vs the exact read
        assert abs(got - want) <= 0.03 * want + 2e-3, (t, dr, got, want)


def test_objective_is_lowest_near_the_fitted_point(analytic):
    row = lk.fit_row_data([analytic], 0.6, [0.2], n_frames=16)
    p, fitted, plain, _ = lk.fit_row(row, 1)
    assert fitted[0] < plain[0]
    best = row.objective(np.array([[np.sqrt(p[0, 0]), p[0, 1]]]), 1)[0]
    rng = np.random.default_rng(7)
    for _ in range(20):  # no random point near the optimum does better than NM's
        q = np.array([[np.clip(np.sqrt(p[0, 0]) + rng.normal(0, 0.05), 0, 1), p[0, 1] + rng.normal(0, 0.03)]])
        assert row.objective(q, 1)[0] >= best - 1e-9


# ---------------------------------------------------------------------------- optimiser
def test_nelder_mead_batched_is_each_problem_alone():
    centres = np.array([[0.3, -0.2], [1.5, 0.7], [-1.0, 2.0]])

    def f(p):  # a shifted, rotated quadratic per problem (rows independent)
        d = p - centres[: len(p)]
        return (d[:, 0] + 0.5 * d[:, 1]) ** 2 + 3.0 * d[:, 1] ** 2

    start = np.stack([np.zeros((3, 2)), np.tile([0.2, 0.0], (3, 1)), np.tile([0.0, 0.2], (3, 1))], axis=1)
    p, val, _ = lk.nelder_mead(f, start, tol=1e-14, atol=1e-16)
    assert np.allclose(p, centres, atol=1e-5) and np.all(val < 1e-9)
    for i in range(3):
        alone = lambda q, c=centres[i]: ((q - c)[:, 0] + 0.5 * (q - c)[:, 1]) ** 2 + 3.0 * (q - c)[:, 1] ** 2  # noqa: E731
        pi, _, _ = lk.nelder_mead(alone, start[i:i + 1], tol=1e-14, atol=1e-16)
        assert np.array_equal(pi[0], p[i])  # lockstep does not couple the problems


# ---------------------------------------------------------------------------- the table
@pytest.fixture(scope="module")
def tiny(sky, analytic):
    return lk.fit([sky, analytic], size=4, taps=1, n_frames=12)


def test_table_bounds(tiny):
    table, stats = tiny
    r = lk.texel_centres(4)[:, None]
    t, dr = table[..., 0], table[..., 1]
    assert np.all(np.isfinite(table)) and np.all((t >= 0) & (t <= 1))
    assert np.all(np.abs(dr) <= lk.DR_MAX + 1e-6) and np.all((r + dr >= -1e-6) & (r + dr <= 1 + 1e-6))
    assert np.all(stats["fit_error"] <= stats["plain_error"] + 1e-9)  # R itself is in the search


def test_mirror_limit(sky):
    """As roughness -> 0 the fitted lookup tends to R at the mirror level: t -> 0, lod(r + dr) -> 0."""
    for r in (0.02, 0.01):
        row = lk.fit_row_data([sky], r, [0.1, 0.4, 0.8], n_frames=12)
        p, _, _, _ = lk.fit_row(row, 1)
        assert np.all(p[:, 0] < 0.05), (r, p)
        assert np.all(np.abs(p[:, 1]) <= r + 1e-9), (r, p)


def test_fitted_beats_plain_on_held_out_directions(sky, tiny):
    table, _ = tiny
    fitted, plain = lk.frame_errors(sky, table, [0.45, 0.6], [0.1, 0.25, 0.4], n_frames=24, salt=1)
    assert np.all(fitted < 0.9 * plain), (fitted, plain)


def test_two_taps_never_worse_on_the_fitting_set(sky):
    row = lk.fit_row_data([sky], 0.6, [0.1, 0.3], n_frames=12)
    _, one, _, _ = lk.fit_row(row, 1)
    p2, two, _, _ = lk.fit_row(row, 2)
    assert np.all(p2[:, 0] <= p2[:, 1]) and np.all(two <= one + 5e-3)


def test_fit_is_deterministic_for_any_thread_count(monkeypatch, analytic):
    tables = []
    for threads in ("1", "2", "2"):
        monkeypatch.setenv("BAKE_THREADS", threads)
        tables.append(lk.fit([analytic], size=3, taps=1, n_frames=8)[0])
    assert tables[0].tobytes() == tables[1].tobytes() == tables[2].tobytes()


# ---------------------------------------------------------------------------- shading
def test_zero_table_is_the_plain_split_sum(sky):
    from bake.analysis.preview import read_chain

    n, v = some_frames(64, 0.35)
    zero = np.zeros((4, 4, 2), np.float32)
    a = lk.prefiltered(sky.chain, n, v, 0.5, zero)
    b = lk.prefiltered_plain(sky.chain, n, v, 0.5)
    c = read_chain(sky.chain, 2.0 * 0.35 * n - v, 0.5)
    assert np.allclose(a, b, rtol=1e-12, atol=0) and np.allclose(b, c, rtol=1e-6)
    assert np.allclose(lk.shade(sky.chain, n, v, 0.5, zero), lk.shade_plain(sky.chain, n, v, 0.5), rtol=1e-12)


def test_constant_environment_in_constant_out():
    """A uniform sky: every lookup reads the constant, so shade = L (f0 A + f90 B) for any table."""
    fe = lk.FitEnv(lk.load_env("procedural:uniform:value=2", size=64), "uniform", chain_size=16)
    n, v = some_frames(40, 0.2)
    rng = np.random.default_rng(3)
    table = np.stack([rng.uniform(0, 1, (4, 4)), rng.uniform(-0.2, 0.2, (4, 4))], axis=-1)
    from bake.analysis.lut import read_bilinear

    ab = read_bilinear(lk._dfg_table(), np.full(40, 0.2), np.full(40, 0.55))
    got = lk.shade(fe.chain, n, v, 0.55, table, f0=0.5)
    assert np.allclose(got, 2.0 * (0.5 * ab[:, :1] + ab[:, 1:2]), rtol=2e-6)
    I, E = lk.exact_radiance(fe, n, v, 0.55 ** 2)
    assert np.allclose(I, 2.0 * E[:, None], rtol=1e-6)


def test_shade_is_vectorised_over_pixels_and_roughness(sky):
    n, v = some_frames(10, 0.3)
    table = np.random.default_rng(1).uniform(0, 0.3, (4, 4, 2))
    rough = np.linspace(0.2, 0.8, 10)
    all_at_once = lk.shade(sky.chain, n, v, rough, table)
    one_by_one = np.concatenate([lk.shade(sky.chain, n[i:i + 1], v[i], rough[i], table) for i in range(10)])
    assert np.allclose(all_at_once, one_by_one, rtol=1e-12)


# ---------------------------------------------------------------------------- writers
def _meta(taps=1):
    return {"product": "lookup", "kind": f"ggx_{taps}tap", "size": 4, "taps": taps, "channels": list(lk.channels(taps)),
            "chain": {"size": 128, "quality": "production", "mapping": "linear", "env_size": 256},
            "conventions": lk.conventions(taps)}


@pytest.mark.parametrize("taps", [1, 2])
def test_writers_round_trip(tmp_path, taps):
    import OpenImageIO as oiio

    from bake.products.lookup.write import write_lookup
    from tests.writers.test_ktx2 import read_ktx2

    rng = np.random.default_rng(taps)
    table = np.concatenate([rng.uniform(0, 1, (4, 4, taps)), rng.uniform(-0.2, 0.2, (4, 4, 1))], axis=-1).astype(np.float32)
    meta = _meta(taps)
    files = write_lookup(str(tmp_path / "t.json"), table, meta)
    data = json.loads((tmp_path / "t.json").read_text())
    assert np.array_equal(np.array(data["table"], np.float32).reshape(data["table_shape"]), table)
    assert files == [str(tmp_path / "t.json"), str(tmp_path / "t.glsl"), str(tmp_path / "t.hlsl")]
    write_lookup(str(tmp_path / "t.exr"), table, meta, fmt="rgba32f")
    px = oiio.ImageBuf(str(tmp_path / "t.exr")).get_pixels(oiio.FLOAT)
    assert np.array_equal(px[..., : table.shape[2]], table)
    fmt = "rg32f" if taps == 1 else "rgba32f"
    write_lookup(str(tmp_path / "t.ktx2"), table, meta, fmt=fmt)
    _, kvd, levels = read_ktx2((tmp_path / "t.ktx2").read_bytes())
    assert np.array_equal(np.asarray(levels[0]).reshape(4, 4, -1)[..., : table.shape[2]], table)
    write_lookup(str(tmp_path / "t.h"), table, meta)
    assert "static const float BAKE_LOOKUP_TABLE[4 * 4 * %d]" % table.shape[2] in (tmp_path / "t.h").read_text()
    glsl = (tmp_path / "t.glsl").read_text()
    hlsl = (tmp_path / "t.hlsl").read_text()
    assert "normalize(mix(R, N, p.x))" in glsl and "normalize(lerp(R, N, p.x))" in hlsl
    assert ("p.y)), lod)" in glsl) == (taps == 2)


def test_bad_extension_writes_nothing(tmp_path):
    from bake.errors import FormatError
    from bake.products.lookup.write import write_lookup

    with pytest.raises(FormatError, match="expected one of"):
        write_lookup(str(tmp_path / "t.png"), np.zeros((4, 4, 2), np.float32), _meta())
    assert list(tmp_path.iterdir()) == []


def run_bake(capsys, argv):
    from bake.cli import main

    with pytest.raises(SystemExit) as e:
        main([str(x) for x in argv])
    out, err = capsys.readouterr()
    return e.value.code, out, err


def test_cli_writes_table_and_snippets_and_refuses_bad_input(tmp_path, capsys):
    out = tmp_path / "lut.json"
    code, _, err = run_bake(capsys, ["lookup", out, "--size", "2", "--chain-size", "16", "--env", "procedural:sky:sun=0"])
    assert code == 0, err
    data = json.loads(out.read_text())
    assert data["table_shape"] == [2, 2, 2] and data["envs"] == ["procedural:sky:sun=0"]
    assert (tmp_path / "lut.glsl").exists() and (tmp_path / "lut.hlsl").exists()
    for argv, what in [(["--taps", "3"], "error: --taps:"), (["--chain-size", "24"], "error: --chain-size:")]:
        code, _, err = run_bake(capsys, ["lookup", tmp_path / "x.json"] + argv)
        assert code == 1 and err.strip().startswith(what) and len(err.strip().splitlines()) == 1, err
    code, _, err = run_bake(capsys, ["lookup", tmp_path / "x.png"])
    assert code == 1 and "expected one of .ktx2 .dds .exr .json .h" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["lut.glsl", "lut.hlsl", "lut.json"]


def test_cached_table_fits_once_and_refits_a_damaged_entry(tmp_path, monkeypatch, analytic):
    monkeypatch.setenv("BAKE_CACHE_DIR", str(tmp_path))
    calls = []

    def small_build(size, taps):  # the default fit is ~20 s: the cache logic is what is tested here
        calls.append(size)
        return lk.fit([analytic], size=size, taps=taps, n_frames=8)[0], {}, {}

    monkeypatch.setattr(lk, "build", small_build)
    a = lk.cached_table(size=2)
    b = lk.cached_table(size=2)
    assert calls == [2] and a.tobytes() == b.tobytes() and a.shape == (2, 2, 2)
    (entry,) = (tmp_path / "lookup").glob("*.json")
    entry.write_bytes(entry.read_bytes()[:-20])  # truncated: fails its seal, fitted again
    c = lk.cached_table(size=2)
    assert calls == [2, 2] and c.tobytes() == a.tobytes()


def test_command_writes_what_a_config_run_writes(tmp_path, capsys):
    """`bake lookup OUT` and a config run of the lookup product write the same table and snippets."""
    from bake.pipeline import config as C
    from bake.pipeline import scheduler

    (tmp_path / "cli").mkdir()
    settings = ["--size", "2", "--chain-size", "16", "--env", "procedural:sky:sun=0"]
    code, _, err = run_bake(capsys, ["lookup", tmp_path / "cli" / "p.json", *settings])
    assert code == 0, err
    p = {"type": "lookup", "size": 2, "chain_size": 16, "envs": ["procedural:sky:sun=0"], "output": "p.json"}
    cfg = C.from_dict({"bake": {"name": "lookup"}, "sources": {"sky": {"input": "procedural:sky:size=32"}}, "products": {"p": p}},
                      tmp_path / "c.toml", output_dir=tmp_path / "cfg")
    scheduler.run(cfg, cache=tmp_path / "products")
    for name in ("p.json", "p.glsl", "p.hlsl"):
        assert (tmp_path / "cli" / name).read_bytes() == (tmp_path / "cfg" / name).read_bytes(), name


def test_light_frames_aim_the_mirror_direction_at_the_brightest_light():
    fe = lk.FitEnv(lk.load_env("procedural:sky", size=128), "sky", chain_size=16)
    alpha = 0.09
    n, v = lk.light_frames(fe, [0.05, 0.5, 0.95], 8, alpha)
    mu = np.sum(n * v, axis=1)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0) and np.allclose(np.linalg.norm(v, axis=1), 1.0)
    assert np.allclose(mu, np.repeat([0.05, 0.5, 0.95], 8))
    R = 2.0 * mu[:, None] * n - v
    light = fe.light_dirs[np.argmax(fe.light_power @ fe.env.luma())]
    angle = np.arccos(np.clip(R @ light, -1.0, 1.0))
    assert np.all(angle <= lk.LIGHT_SPREAD * alpha + 1e-9) and angle.max() > 0.5 * lk.LIGHT_SPREAD * alpha
    # a row of an environment with lights uses them: its targets differ from a row without
    with_sun = lk.fit_row_data([fe], 0.3, [0.3], n_frames=12)
    without = lk.fit_row_data([fe], 0.3, [0.3], n_frames=12, sun_frames=0)
    assert np.array_equal(with_sun.I[0, 0, : 3 * 4], without.I[0, 0, : 3 * 4])  # the first 4 frames are shared
    assert with_sun.I[0, 0, 3 * 4:].sum() > 10.0 * without.I[0, 0, 3 * 4:].sum()  # the sun is in the lobe
