"""Resampling between layouts: constant in -> constant out, power kept, round trips, seams,
no aliasing on shrink, smooth upscale, orientation through every layout, determinism."""

import os

import numpy as np
import pytest

from bake import ingest
from bake.ingest import procedural
from bake.envmap import EnvMap
from bake.resample.chain import build_chain
from bake.resample import clear_plans, directions, lookup, resample
from tests.conftest import shared
from tests.reference import layouts_ref as ref

LAYOUTS = ["latlong", "cube", "sphere", "angular", "paraboloid", "octahedral"]
SIZES = {"latlong": 256, "cube": 64, "sphere": 128, "angular": 128, "paraboloid": 64, "octahedral": 128}


def smooth_env(layout="latlong", h=128, w=256):
    """A smooth analytic environment: 1 + a dipole and a quadrupole, different per channel."""
    d = directions(layout, h, w).astype(np.float64)
    r = 1.0 + 0.5 * d[..., 0] + 0.3 * d[..., 1] ** 2
    g = 1.0 + 0.4 * d[..., 2] - 0.2 * d[..., 0] * d[..., 1]
    b = 1.5 + 0.5 * d[..., 1]
    return EnvMap(layout, np.stack([r, g, b], -1))


def analytic(d):
    r = 1.0 + 0.5 * d[..., 0] + 0.3 * d[..., 1] ** 2
    g = 1.0 + 0.4 * d[..., 2] - 0.2 * d[..., 0] * d[..., 1]
    b = 1.5 + 0.5 * d[..., 1]
    return np.stack([r, g, b], -1)


def resample_plans_kept():
    import bake.resample as rs

    return len(rs._plans)


@pytest.fixture(scope="module")
def sky():
    return procedural.make("procedural:sky", size=512)


@pytest.mark.parametrize("to", LAYOUTS)
def test_constant_in_constant_out(to):
    env = EnvMap("latlong", np.full((1, 64, 128, 3), 2.5, np.float32))
    out = resample(env, to, SIZES[to] // 2)
    # every output texel is a normalised weighted mean of 2.5: float32 rounding only
    np.testing.assert_allclose(out.data, 2.5, rtol=1e-6)
    back = resample(out, "latlong", 64)
    np.testing.assert_allclose(back.data, 2.5, rtol=1e-6)


@pytest.mark.parametrize("to", LAYOUTS)
def test_mean_radiance_kept(to, sky):
    """The solid-angle-weighted mean changes by at most 0.1% (sky with a 5e4 sun disk)."""
    for size in (SIZES[to], SIZES[to] // 4):
        out = resample(sky, to, size)
        rel = np.abs(out.mean_radiance() / sky.mean_radiance() - 1)
        assert rel.max() < 1e-3, (to, size, rel)


@pytest.mark.parametrize("to", LAYOUTS)
def test_values_match_the_analytic_function(to):
    """A converted smooth environment equals the function at texel centres: the error is the
    box filter over one texel (second order in the texel size) plus bilinear interpolation."""
    env = smooth_env(h=256, w=512)
    out = resample(env, to, SIZES[to])
    d = directions(to, out.height, out.width).astype(np.float64)
    want = analytic(d)
    inside = out.solid_angles() > 0
    if to in ("sphere", "angular"):
        # towards the rim of these maps a texel stretches over a long arc of the sphere (around
        # -Z for the mirror ball, +Z for the probe) and its mean is no longer the value at its
        # centre: compare where texels span a few degrees at most
        inside &= d[..., 2] > -0.7 if to == "sphere" else d[..., 2] < 0.7
    err = np.abs(out.data - want)[inside]
    # the function changes by <= 1.2 per radian; texels are <= 0.03 rad: filter error < 1%
    assert err.max() < 0.01, (to, err.max())


@pytest.mark.parametrize("to", LAYOUTS)
def test_round_trip_through_every_layout(to):
    env = smooth_env(h=128, w=256)
    mid = resample(env, to, SIZES[to])
    back = resample(mid, "latlong", 256)
    err = np.abs(back.data - env.data)
    d = directions("latlong", 128, 256)
    if to == "sphere":
        err = err[d[..., 2] > -0.9]  # the mirror ball squeezes -Z into its rim
    # two box filters of ~1 texel each on a function varying <= 1.2 / rad: < 1%
    assert err.max() < 0.01, (to, err.max())


@pytest.mark.parametrize("to", LAYOUTS)
def test_axis_colours_land_where_they_belong(to):
    env = procedural.make("procedural:axes", size=256)
    out = resample(env, to, SIZES[to])
    axes = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
    # 10 degrees off each axis (never on a face edge), in four directions around it
    for i, a in enumerate(axes):
        t = np.cross(a, [0.3, 0.5, 0.8])
        t /= np.linalg.norm(t)
        b = np.cross(a, t)
        for off in (t, -t, b, -b):
            dirv = a * np.cos(0.17) + off * np.sin(0.17)
            if to == "sphere" and i == 5:
                continue  # -Z is the mirror ball's rim
            got = lookup(out, to, dirv[None])[0]
            np.testing.assert_allclose(got, procedural.AXIS_COLOURS[i], atol=0.02, err_msg=f"{to} axis {i}")


def test_no_aliasing_when_shrinking():
    """Fine stripes (24 cycles around) shrunk to an 8 cube equal each texel's exact box mean
    (twin: 64x64 points of the analytic stripes per texel); point sampling would be off by up to
    the full stripe contrast (1)."""
    def stripes(d):
        return 1.0 + np.sign(np.sin(24 * np.arctan2(d[..., 0], -d[..., 2])))

    d = directions("latlong", 512, 1024).astype(np.float64)
    env = EnvMap("latlong", np.repeat(stripes(d)[..., None], 3, -1))
    out = resample(env, "cube", 8)
    g = (np.arange(64) + 0.5) / 64
    want = np.zeros((6, 8, 8))
    for f in range(6):
        for y in range(8):
            for x in range(8):
                uu, vv = np.meshgrid((x + g) / 8, (y + g) / 8)
                dd = ref.cube_to_dir(np.full(uu.shape, f), uu, vv)
                w = ref.cube_density(f, uu, vv)
                want[f, y, x] = (w * stripes(dd)).sum() / w.sum()
    err = np.abs(out.data[..., 0] - want)
    # An 8-cube texel spans ~32 source texels: past 16 sub-samples per side the reads come from
    # mip level ~2, whose tent widens the texel's box by ~2^2 source texels on each side (~15% of
    # its area), so where a stripe edge runs along a texel's border its mean can move by up to
    # that share; point sampling would be off by up to 1.
    assert err.max() < 0.15, err.max()


def test_upscale_is_smooth():
    """32 lat-long -> 256 cube: bilinear interpolation, no blocks: neighbour steps stay below
    the source's own texel-to-texel steps divided by the magnification."""
    env = smooth_env(h=16, w=32)
    out = resample(env, "cube", 128)
    steps = np.abs(np.diff(out.data, axis=2)).max()
    src = np.abs(np.diff(env.data, axis=2)).max()
    # magnification: source texel 11.25 deg, destination texel ~0.7 deg -> ~16x
    assert steps < src / 4, (steps, src)


@pytest.mark.parametrize("to", ["cube", "octahedral", "paraboloid", "latlong"])
def test_seams_are_continuous(to, sky):
    """Across every face edge the step between neighbouring texels is no larger than the
    interior steps nearby (measured through direction lookups straddling the edges)."""
    env = smooth_env(h=256, w=512)
    out = resample(env, to, SIZES[to])
    # sample pairs of directions 0.2 texel apart all over the sphere; steps across seams must not
    # exceed the worst interior step by more than 2x
    rng = np.random.default_rng(5)
    dd = rng.normal(size=(20000, 3))
    dd /= np.linalg.norm(dd, axis=1, keepdims=True)
    off = np.cross(dd, rng.normal(size=(20000, 3)))
    off /= np.linalg.norm(off, axis=1, keepdims=True)
    step = 0.2 * np.sqrt(4 * np.pi / (out.faces * out.width * out.height))
    a = lookup(out, to, dd)
    b = lookup(out, to, dd + step * off)
    jumps = np.abs(a - b).max(axis=1)
    # the analytic gradient bounds the change over `step` by 1.2 * step (+ float32 rounding)
    assert jumps.max() < 2 * 1.2 * step + 1e-5, (jumps.max(), step)


def test_bit_identical_across_thread_counts(sky, monkeypatch):
    outs = []
    for threads in ("1", "2", "3"):
        monkeypatch.setenv("BAKE_THREADS", threads)
        clear_plans()  # the plan too is built with this thread count
        outs.append(resample(sky, "cube", 48).data.tobytes())
    assert outs[0] == outs[1] == outs[2]


@pytest.mark.parametrize("src,to,size", [("latlong", "cube", 40), ("cube", "latlong", 160), ("sphere", "octahedral", 64), ("latlong", "paraboloid", 48)])
def test_kept_plan_gives_the_same_bits(src, to, size):
    """A conversion through a kept plan (the second one between these shapes, or with the chain
    given) equals one that builds its plan afresh, bit for bit."""
    env = smooth_env() if src == "latlong" else resample(smooth_env(), src, 48 if src == "cube" else 96)
    clear_plans()
    fresh = resample(env, to, size).data
    assert resample_plans_kept() >= 1
    again = resample(env, to, size).data
    with_chain = resample(env, to, size, chain=build_chain(env)).data
    assert fresh.tobytes() == again.tobytes() == with_chain.tobytes()


def test_plan_is_kept_per_pair_of_shapes():
    """A plan serves only the shapes it was built for: converting a second source of another
    size to the same destination gives what it gives with no plan kept."""
    a, b = smooth_env(h=64, w=128), smooth_env(h=32, w=64)
    clear_plans()
    resample(a, "cube", 24)
    b_after_a = resample(b, "cube", 24).data
    clear_plans()
    assert resample(b, "cube", 24).data.tobytes() == b_after_a.tobytes()
    assert resample_plans_kept() == 1


def test_plan_cache_stays_within_its_budget(monkeypatch):
    import bake.resample as rs

    env = smooth_env(h=32, w=64)
    clear_plans()
    sizes = {}
    for n in (8, 12, 16):
        resample(env, "cube", n)
        sizes[n] = next(p.nbytes for k, p in rs._plans.items() if k[5] == n)
    clear_plans()
    monkeypatch.setattr(rs, "PLAN_CACHE_BYTES", sizes[12] + sizes[16])
    for n in (8, 12, 16):
        resample(env, "cube", n)
    kept = [k[5] for k in rs._plans]
    assert kept == [12, 16]  # the oldest dropped to make room
    resample(env, "cube", 40)  # larger than the whole budget: used, not kept
    assert [k[5] for k in rs._plans] == [12, 16]
    assert sum(p.nbytes for p in rs._plans.values()) <= rs.PLAN_CACHE_BYTES


@pytest.mark.slow
@pytest.mark.data
def test_cross_and_angular_probe_agree():
    """The same scene as an HDR Shop cross and as an angular probe: their first and second
    radiance moments agree without any rotation or mirror (orientation of both readers)."""
    a = ingest.load(shared("cross/rnl_cross.hdr"))
    b = ingest.load(shared("angular/rnl_probe.hdr"), from_layout="angular")

    def moments(env):
        d = directions(env.layout, env.height, env.width).astype(np.float64)
        w = env.data.astype(np.float64).mean(-1) * env.solid_angles()
        return np.einsum("fhw,fhwi->i", w, d) / w.sum(), np.einsum("fhw,fhwi,fhwj->ij", w, d, d) / w.sum()

    va, ma = moments(a)
    vb, mb = moments(b)
    # the two captures differ by resampling only: moments agree to ~1e-3 (a mirror gives > 0.1)
    assert np.abs(va - vb).max() < 2e-3 and np.abs(ma - mb).max() < 2e-3, (va, vb)


@pytest.mark.data
@pytest.mark.parametrize("name", ["latlong/pedestrian_overpass_1k.hdr", "latlong/venice_sunset_1k.hdr"])
def test_real_panorama_round_trip(name):
    env = ingest.load(shared(name))
    for to, size in (("cube", 256), ("octahedral", 512)):
        mid = resample(env, to, size)
        rel = np.abs(mid.mean_radiance() / env.mean_radiance() - 1).max()
        assert rel < 2e-3, (to, rel)  # measured <= 1e-3 (see README "Resampling"), sun panorama
        back = resample(mid, "latlong", 1024)
        # RMSE of the round trip on tone-mapped luminance L/(1+L), relative: two filters of about
        # one texel each blur sharp detail; measured 8-9% on the overpass (dense structure) and
        # 2-3% on smooth skies, so 15% catches a broken resampler (a shifted or mirrored map
        # gives > 40%) without pinning today's figure.
        w = env.solid_angles()
        a, b = env.data[..., 1] / (1 + env.data[..., 1]), back.data[..., 1] / (1 + back.data[..., 1])
        rmse = np.sqrt((w * (a - b) ** 2).sum() / (w * a**2).sum())
        assert rmse < 0.15, (to, rmse)


def _fast_variant_kernels():
    from bake import runtime

    wp = runtime.warp()
    from bake.kernels.layouts import cube_to_dir_fast, latlong_from_dir_fast

    @wp.kernel(module="unique")
    def k(fuv: wp.array(dtype=wp.vec3), d: wp.array(dtype=wp.vec3), to_cube: wp.array(dtype=wp.vec3), from_ll: wp.array(dtype=wp.vec3)):
        i = wp.tid()
        p = fuv[i]
        to_cube[i] = cube_to_dir_fast(int(p[0]), p[1], p[2])
        from_ll[i] = latlong_from_dir_fast(d[i])

    return wp, k


def test_fast_mapping_variants_match_twins():
    """The branch-free cube_to_dir and the polynomial-atan2 latlong_from_dir equal the float64
    twins to float32 rounding: 1e-6 in direction and in v (atan2(rho, y) is well conditioned
    everywhere); u = azimuth / 2 pi to 1e-6 away from the poles, where the azimuth of a float32
    direction is itself ill-defined."""
    wp, k = _fast_variant_kernels()
    rng = np.random.default_rng(11)
    n = 20000
    f = rng.integers(0, 6, n)
    u, v = rng.uniform(0, 1, (2, n))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    fuv = wp.array(np.stack([f, u, v], -1).astype(np.float32), dtype=wp.vec3, device="cpu")
    din = wp.array(d.astype(np.float32), dtype=wp.vec3, device="cpu")
    a = wp.zeros(n, dtype=wp.vec3, device="cpu")
    b = wp.zeros(n, dtype=wp.vec3, device="cpu")
    wp.launch(k, dim=n, inputs=[fuv, din, a, b], device="cpu")
    np.testing.assert_allclose(a.numpy(), ref.cube_to_dir(f, u.astype(np.float32), v.astype(np.float32)), atol=1e-6)
    _, ru, rv = ref.latlong_from_dir(d.astype(np.float32).astype(np.float64))
    got = b.numpy().astype(np.float64)
    du = np.abs(got[:, 1] - ru)
    du = np.minimum(du, 1 - du)  # u = 0 and 1 are the same meridian
    assert np.abs(got[:, 2] - rv).max() < 1e-6
    assert du[np.abs(d[:, 1]) < 0.999].max() < 1e-6, du.max()


@pytest.mark.parametrize("to", ["latlong", "cube", "sphere", "octahedral"])
def test_chain_levels_match_twin(to):
    """Every level of the chain built by the warp kernels equals the float64 twin of the
    solid-angle-weighted 2x2 means (float32 storage: 1e-6 relative), and keeps the integral."""
    from bake.resample.chain import build_chain

    env = smooth_env(h=64, w=128) if to == "latlong" else resample(smooth_env(h=64, w=128), to, 36 if to == "cube" else 72)
    ch = build_chain(env)
    data, p = ch.data.numpy(), ch.pad
    offs, ws, hs = ch.offset.numpy(), ch.width.numpy(), ch.height.numpy()
    want = ref.mip_chain(env.data, env.solid_angles())
    assert ch.levels == len(want)
    total = (want[0][1][..., None] * want[0][0]).sum((0, 1, 2))
    for l, (d, o) in enumerate(want):
        h, w = hs[l], ws[l]
        got = data[offs[l] : offs[l] + env.faces * (h + 2 * p) * (w + 2 * p)].reshape(env.faces, h + 2 * p, w + 2 * p, 3)[:, p : p + h, p : p + w]
        ok = o > 0
        np.testing.assert_allclose(got[ok], d[ok], rtol=1e-6, atol=1e-6, err_msg=f"level {l}")
        np.testing.assert_allclose((o[..., None] * got).sum((0, 1, 2)), total, rtol=1e-6)


def _ray_variant_kernels():
    from bake import runtime

    wp = runtime.warp()
    from bake.kernels.layouts import cube_to_ray_fast, latlong_density_fast, latlong_from_dir_fast

    @wp.kernel(module="unique")
    def k(fuv: wp.array(dtype=wp.vec3), scale: wp.array(dtype=float), ray: wp.array(dtype=wp.vec3), from_ray: wp.array(dtype=wp.vec3), dens: wp.array(dtype=float)):
        i = wp.tid()
        p = fuv[i]
        r = cube_to_ray_fast(int(p[0]), p[1], p[2])
        ray[i] = r
        from_ray[i] = latlong_from_dir_fast(r * scale[i])
        dens[i] = latlong_density_fast(0, p[1], p[2])

    return wp, k


def test_ray_and_density_variants_match_twins():
    """The corner grid's unnormalised cube ray points along the twin's direction, and the
    lat-long mapping of any positive multiple of it equals the twin's mapping of the unit
    direction (atan2 of ratios: 1e-6, u away from the poles as above); the polynomial lat-long
    density equals 2 pi^2 |sin(pi v)| to 1e-6 relative (its series remainder is < 6e-8) on and
    a little beyond [0, 1] (padded borders)."""
    wp, k = _ray_variant_kernels()
    rng = np.random.default_rng(12)
    n = 20000
    f = rng.integers(0, 6, n)
    u, v = rng.uniform(0, 1, (2, n))
    v[:200] = np.linspace(-0.05, 1.05, 200)
    scale = rng.uniform(0.3, 3.0, n)
    fuv = wp.array(np.stack([f, u, v], -1).astype(np.float32), dtype=wp.vec3, device="cpu")
    sc = wp.array(scale.astype(np.float32), dtype=float, device="cpu")
    ray = wp.zeros(n, dtype=wp.vec3, device="cpu")
    fr = wp.zeros(n, dtype=wp.vec3, device="cpu")
    dens = wp.zeros(n, dtype=float, device="cpu")
    wp.launch(k, dim=n, inputs=[fuv, sc, ray, fr, dens], device="cpu")
    u32, v32 = u.astype(np.float32).astype(np.float64), v.astype(np.float32).astype(np.float64)
    want = ref.cube_to_dir(f, u32, v32)
    r = ray.numpy().astype(np.float64)
    np.testing.assert_allclose(r / np.linalg.norm(r, axis=1, keepdims=True), want, atol=1e-6)
    assert (np.einsum("ij,ij->i", r, want) > 0).all()
    _, ru, rv = ref.latlong_from_dir(want)
    got = fr.numpy().astype(np.float64)
    du = np.abs(got[:, 1] - ru)
    du = np.minimum(du, 1 - du)
    assert np.abs(got[:, 2] - rv).max() < 1e-6
    assert du[np.abs(want[:, 1]) < 0.999].max() < 1e-6, du.max()
    np.testing.assert_allclose(dens.numpy(), np.abs(ref.latlong_density(0, u32, v32)), rtol=1e-6, atol=1e-6)


def test_atan2_fast_matches_numpy():
    """The one-division polynomial atan2 equals numpy's float64 arctan2 of the same float32
    inputs to 3e-7 rad (its fit is 3.7e-8; the rest is float32 rounding of t, t^2 and the
    octant folds near pi), in every octant, on the axes and the diagonals."""
    from bake import runtime

    wp = runtime.warp()
    from bake.kernels.layouts import atan2_fast

    @wp.kernel(module="unique")
    def k(yx: wp.array(dtype=wp.vec2), out: wp.array(dtype=float)):
        i = wp.tid()
        out[i] = atan2_fast(yx[i][0], yx[i][1])

    rng = np.random.default_rng(13)
    yx = rng.normal(size=(40000, 2)) * np.exp(rng.uniform(-8, 8, (40000, 1)))
    a = np.linspace(-np.pi, np.pi, 17)
    yx[:17] = np.stack([np.sin(a), np.cos(a)], -1)  # axes and diagonals
    yx = yx.astype(np.float32)
    out = wp.zeros(len(yx), dtype=float, device="cpu")
    wp.launch(k, dim=len(yx), inputs=[wp.array(yx, dtype=wp.vec2, device="cpu"), out], device="cpu")
    want = np.arctan2(yx[:, 0].astype(np.float64), yx[:, 1].astype(np.float64))
    err = np.abs(out.numpy() - want)
    err = np.minimum(err, 2 * np.pi - err)  # -pi and pi are the same angle
    assert err.max() < 3e-7, err.max()


def test_side_table_overflow_takes_the_exact_path(monkeypatch):
    """Texels of several taps past SIDE_ROWS_MAX side-table rows are filtered by the exact path:
    the same footprint's variance-matched box from mapped sub-samples, so the map changes only
    by the two filters' difference on a smooth environment (measured 1.2e-3; bound 3e-3)."""
    import bake.resample as rs

    env = smooth_env(h=128, w=256)
    clear_plans()
    normal = resample(env, "cube", 48).data
    (plan,) = rs._plans.values()
    rows = len(plan.arrays["side_a"])
    assert rows > 100  # the polar faces' stretched footprints
    monkeypatch.setattr(rs, "SIDE_ROWS_MAX", 10)
    clear_plans()
    capped = resample(env, "cube", 48).data
    (plan,) = rs._plans.values()
    assert len(plan.arrays["side_a"]) == 10
    assert np.isfinite(capped).all()
    err = np.abs(capped - normal).max() / np.abs(normal).max()
    assert 0 < err < 3e-3, err
    clear_plans()
