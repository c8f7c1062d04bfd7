"""The lightmap lighting integrator (bake/scene/lighting.py) against closed forms and the
float64 twins of tests/reference/lightmap_ref.py (a brute-force tracer with analytic spheres):
the floor of an open-top box under a uniform sky, the visibility beside a sphere on a plane, AO
in the inner corner of two planes, punctual lights, the sun, area lights, emissive triangles, a
white furnace for the bounces, bake's exact irradiance for a non-uniform environment; plus the
properties: pdfs integrate to 1, strategies agree, errors are calibrated, results do not depend
on batching, bad input is refused and nothing is NaN.

Sample counts are stated per test; "within 1 %" is checked together with "within 4 standard
errors" (the estimator's own error bar), so a test can fail by bias, by noise beyond its error
bar, or by an error bar that lies.
"""

import math

import numpy as np
import pytest

from bake.errors import ConfigError, InputError
from bake.scene import lighting as Lt
from bake.scene.model import Light
from tests.reference import lightmap_ref as R

UP = np.array([0.0, 1.0, 0.0])
SKY = np.array([0.5, 1.0, 2.0])


def uniform_env(L=SKY, h=16):
    return Lt.Environment(np.broadcast_to(np.asarray(L, np.float64), (h, 2 * h, 3)))


def procedural_sky(h=32):
    """A sky gradient, a dim ground and a bright sun blob: smooth plus one strong feature."""
    v = (np.arange(h) + 0.5) / h
    u = (np.arange(2 * h) + 0.5) / (2 * h)
    U, V = np.meshgrid(u, v)
    d = R.latlong_dir(U, V)
    s = np.array([0.5, 0.6, -0.62])
    s /= np.linalg.norm(s)
    up = np.maximum(d[..., 1], 0.0)
    L = 0.05 + up[..., None] ** 2 * np.array([0.3, 0.5, 1.0]) + 0.02 * (d[..., 1] < 0)[..., None]
    L = L + 30.0 * np.exp(60.0 * ((d * s).sum(-1) - 1.0))[..., None] * np.array([1.0, 0.9, 0.7])
    return L


def pts(p, n=UP, **kw):
    p = np.atleast_2d(np.asarray(p, np.float64))
    return Lt.surface_points(p, np.broadcast_to(np.asarray(n, np.float64), p.shape), **kw)


def within(got, want, se, rel=0.01, k=4.0, what=""):
    got, want, se = (np.asarray(x, np.float64) for x in (got, want, se))
    err = np.abs(got - want)
    scale = np.maximum(np.abs(want), 1e-300)
    assert (err <= rel * scale).all(), f"{what}: relative error {(err / scale).max():.4g} > {rel} (got {got}, want {want})"
    assert (err <= k * se + 1e-12 * scale).all(), f"{what}: error {err.max():.4g} > {k} SE (SE {se})"


# --------------------------------------------------------------------------- random numbers
def test_random_numbers_are_counter_based():
    """A (key, sample) pair gives the same numbers whatever grid it is computed in."""
    for kind in Lt.SAMPLERS:
        rng = Lt.RandomNumbers(kind, seed=3)
        keys = np.array([5, 17, 2**40 + 3], np.uint64)
        a0, a1 = rng(keys[:, None], np.arange(100, dtype=np.uint64)[None, :], 7)
        b0, b1 = rng(keys[1:2, None], np.arange(40, 60, dtype=np.uint64)[None, :], 7)
        assert np.array_equal(a0[1:2, 40:60], b0) and np.array_equal(a1[1:2, 40:60], b1)
        c0, _ = rng(keys[:, None], np.arange(100, dtype=np.uint64)[None, :], 8)
        assert not np.array_equal(a0, c0)
        assert ((a0 >= 0) & (a0 < 1)).all() and ((a1 >= 0) & (a1 < 1)).all()


@pytest.mark.parametrize("m", [4, 6, 8])
def test_sobol_blocks_are_nets(m):
    """Every aligned block of 2^m shuffled, Owen-scrambled Sobol points is a (0, m, 2)-net: each
    elementary interval of area 2^-m holds exactly one point (Burley 2020, sec. 4)."""
    rng = Lt.RandomNumbers("sobol", seed=11)
    n = 2**m
    for key in range(4):
        for block in range(3):
            u0, u1 = rng(np.array([[key]], np.uint64), np.arange(block * n, (block + 1) * n, dtype=np.uint64)[None], 5)
            for a in range(m + 1):
                cell = np.floor(u0[0] * 2**a).astype(int) * 2 ** (m - a) + np.floor(u1[0] * 2 ** (m - a)).astype(int)
                assert (np.bincount(cell, minlength=n) == 1).all(), (key, block, a)


# --------------------------------------------------------------------------- pdfs
def test_surface_pdf_integrates_to_one():
    d, w = R.hemisphere_rule(64, 64)
    for beta in (0.0, Lt.HEMISPHERE_MIX, 1.0):
        total = float((Lt.surface_pdf(d[:, 2], beta) * w).sum())
        assert abs(total - 1.0) < 1e-12, (beta, total)


def test_environment_pdf_integrates_to_one_and_matches_its_samples():
    env = Lt.Environment(procedural_sky(16))
    # a rule aligned with the texels (5 x 5 equal-solid-angle cells each): exact for a
    # piecewise-constant pdf, so any error is the pdf's or the texel lookup's
    H, W, sub = env.H, env.W, 5
    total = 0.0
    for row in range(H):
        c0, c1 = math.cos(math.pi * row / H), math.cos(math.pi * (row + 1) / H)
        cs = c0 + (c1 - c0) * (np.arange(sub) + 0.5) / sub
        us = (np.arange(W * sub) + 0.5) / (W * sub)
        C, U = np.meshgrid(cs, us, indexing="ij")
        d = R.latlong_dir(U, np.arccos(C) / math.pi)
        total += float(env.pdf(d).sum()) * (2 * math.pi / (W * sub)) * (c0 - c1) / sub
    assert abs(total - 1.0) < 1e-12
    u0, u1 = Lt.RandomNumbers("random", 1)(np.arange(64, dtype=np.uint64)[:, None], np.arange(64, dtype=np.uint64)[None], 1)
    w, pdf, L = env.sample(u0, u1)
    assert np.allclose(np.linalg.norm(w, axis=-1), 1.0, atol=1e-12)
    same = np.isclose(env.pdf(w), pdf, rtol=1e-12)
    # a sample within rounding of a texel edge may be looked up in the neighbour
    assert same.mean() > 0.999
    assert np.array_equal(env.radiance(w)[same], L[same])


def _light(kind, **kw):
    base = dict(kind=kind, name=kind, color=np.array([1.0, 0.8, 0.6]), intensity=5.0)
    base.update(kw)
    return Light(**base)


AREA = {
    "sphere": _light("sphere", position=np.array([0.4, 2.0, -0.3]), radius=0.6),
    "rect": _light("rect", position=np.array([0.2, 2.0, 0.1]), direction=np.array([0.1, -1.0, 0.2]),
                   tangent=np.array([1.0, 0.0, 0.0]), width=1.5, height=0.8),
    "rect_small": _light("rect", position=np.array([0.2, 20.0, 0.1]), direction=np.array([0.0, -1.0, 0.0]),
                         tangent=np.array([1.0, 0.0, 0.3]), width=0.15, height=0.1),
    "disk": _light("disk", position=np.array([0.0, 1.5, 0.5]), direction=np.array([0.0, -1.0, -0.3]), radius=0.7),
    "sun": _light("directional", direction=np.array([0.3, -1.0, 0.2]), angular_radius=0.2, intensity=1e4),
}


def _outline(src, p):
    """Directions from p to points of a light's outline (an independent bound of its extent)."""
    if isinstance(src, Lt.Directional):
        return None
    if isinstance(src, Lt.SphereLight):
        return None
    phi = 2 * math.pi * np.arange(256) / 256
    if isinstance(src, Lt.RectLight):
        pts_ = [src.s, src.s + src.w_len * src.x, src.s + src.h_len * src.y, src.s + src.w_len * src.x + src.h_len * src.y]
        return np.array(pts_) - p
    return src.c + src.R * (np.cos(phi)[:, None] * src.x + np.sin(phi)[:, None] * src.y) - p


@pytest.mark.parametrize("name", sorted(AREA))
def test_light_pdfs_integrate_to_one(name):
    """int pdf dw = 1 over the directions from a point, by a polar midpoint rule on a cap about the
    light that holds it (its outline's largest angle x 1.25). The pdfs are indicators of the
    outline (or smooth inside it), so the rule's error is the outline's cells: ~ 5e-4 at 1000 x
    1000 cells for these shapes; 2e-3 leaves margin. The samples' own value / radiance must be
    1 / pdf(w)."""
    src = Lt.light_source(AREA[name])
    p = np.array([0.1, 0.0, 0.2])
    if isinstance(src, Lt.Directional):
        axis, extent = src.w, math.acos(src.cos_max)
    elif isinstance(src, Lt.SphereLight):
        axis = src.c - p
        extent = math.asin(src.R / np.linalg.norm(axis))
    else:
        rim = _outline(src, p)
        axis = rim.mean(axis=0)
        cosang = (rim @ axis) / (np.linalg.norm(rim, axis=1) * np.linalg.norm(axis))
        extent = float(np.arccos(cosang.min()))
    d, w = R.cap_rule_about(axis, min(math.pi, 1.25 * extent), 1000, 1000)
    pdf = src.pdf(np.broadcast_to(p, d.shape), d)
    assert abs(float((pdf * w).sum()) - 1.0) < 2e-3
    # the samples follow that pdf: E[f(w)] = int pdf f dw for the first and second moments of w
    # (20000 i.i.d. samples, within 4 SE plus the rule's 2e-3)
    u0, u1 = Lt.RandomNumbers("random", 5)(np.array([[2]], np.uint64), np.arange(20000, dtype=np.uint64)[None], 3)
    ws = src.sample(p[None, None], u0, u1)[0][0]
    for f in (lambda v: v[:, 0], lambda v: v[:, 1], lambda v: v[:, 2], lambda v: v[:, 0] * v[:, 2], lambda v: v[:, 1] ** 2):
        fs = f(ws)
        want = float((pdf * f(d) * w).sum())
        assert abs(fs.mean() - want) <= 4 * fs.std() / math.sqrt(len(fs)) + 2e-3, (fs.mean(), want)
    u0, u1 = Lt.RandomNumbers("random", 2)(np.array([[1]], np.uint64), np.arange(256, dtype=np.uint64)[None], 3)
    ws, dist, value = src.sample(p[None, None], u0, u1)
    ok = value[..., 0] > 0
    inv = value[..., 0][ok] / src.radiance[0]
    assert np.allclose(inv * src.pdf(np.broadcast_to(p, ws.shape)[ok], ws[ok]), 1.0, rtol=1e-9)
    if name != "sun":  # the sample is on the light at distance dist
        x = p + dist[..., None] * ws
        if name == "sphere":
            assert np.allclose(np.linalg.norm(x - src.c, axis=-1), src.R, rtol=1e-9)
        else:
            nrm = src.n
            c = src.c if name == "disk" else src.s
            assert np.allclose(((x - c) * nrm).sum(-1), 0.0, atol=1e-9)


# --------------------------------------------------------------------------- the environment
def test_uniform_environment_cosine_sampling_is_exact():
    """Uniform radiance, no occluders, cosine sampling: every sample is L cos / (cos / pi) = pi L,
    so E = pi L to rounding, with a zero error bar."""
    s = pts(np.zeros((3, 3)), np.array([[0, 1, 0], [1, 0, 0], [0.0, 0.6, 0.8]]))
    g = Lt.gather(s, R.BruteTracer(), environment=uniform_env(), samples=Lt.Samples(surface=64, environment=0))
    assert np.allclose(g.irradiance.value, math.pi * SKY, rtol=1e-12)
    assert (g.irradiance.error <= 1e-8 * math.pi * SKY).all()


@pytest.mark.parametrize("env_n,surf_n", [(4096, 0), (4096, 4096)])
def test_uniform_environment_env_sampling_and_mis(env_n, surf_n):
    """Environment sampling alone (p = 1 / 4 pi for a uniform map) and MIS, 4096 samples each:
    within 1 % of pi L and 4 SE."""
    s = pts(np.zeros((3, 3)), np.array([[0, 1, 0], [1, 0, 0], [0.0, 0.6, 0.8]]))
    g = Lt.gather(s, R.BruteTracer(), environment=uniform_env(), samples=Lt.Samples(surface=surf_n, environment=env_n))
    within(g.irradiance.value, np.broadcast_to(math.pi * SKY, (3, 3)), g.irradiance.error, what="uniform env")


def test_environment_matches_bake_exact_irradiance():
    """A non-uniform environment, no occluders: MIS (2048 + 2048 samples) against
    bake.products.irradiance.exact_irradiance (texel-centre quadrature, warp) and against this
    file's float64 twin (sub-texel cells): within 1 % and 4 SE. The two references differ by
    the texel quadrature only (measured < 2e-3 here)."""
    from bake.envmap import EnvMap
    from bake.products.irradiance import exact_irradiance

    L = procedural_sky(32)
    normals = np.array([[0, 1, 0], [1, 0, 0], [0.3, 0.5, -0.81], [0, -1, 0], [-0.6, 0.1, 0.79]], np.float64)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    s = pts(np.zeros((5, 3)), normals)
    g = Lt.gather(s, R.BruteTracer(), environment=Lt.Environment(L), samples=Lt.Samples(surface=2048, environment=2048))
    exact = exact_irradiance(EnvMap("latlong", L[None].astype(np.float32)), normals)
    twin = np.stack([R.env_projection(L, lambda d, n=n: np.maximum((d * n).sum(-1), 0.0)[..., None], sub=6)[0] for n in normals])
    assert np.abs(twin - exact).max() / np.abs(exact).max() < 2e-3
    within(g.irradiance.value, twin, g.irradiance.error, what="vs float64 twin")
    within(g.irradiance.value, exact, g.irradiance.error + 2e-3 * np.abs(exact).max(), what="vs exact_irradiance")


def test_strategies_agree_on_a_nonuniform_environment():
    """Environment sampling alone, surface sampling alone and their MIS estimate the same integral:
    pairwise within 4 combined SE; the MIS error bar obeys Veach's bound."""
    env = Lt.Environment(procedural_sky(32))
    s = pts(np.zeros((2, 3)), np.array([[0, 1, 0], [0.6, 0.0, 0.8]]))
    out = {}
    for name, smp in (("env", Lt.Samples(surface=0, environment=1024)), ("surf", Lt.Samples(surface=1024, environment=0)),
                      ("mis", Lt.Samples(surface=512, environment=512))):
        out[name] = Lt.gather(s, R.BruteTracer(), environment=env, samples=smp, sampler="random").irradiance
    for a, b in (("env", "surf"), ("env", "mis"), ("surf", "mis")):
        diff = np.abs(out[a].value - out[b].value)
        assert (diff <= 4 * np.hypot(out[a].error, out[b].error)).all(), (a, b, diff)
    # Veach 1997, theorem 9.2 (balance heuristic; the power heuristic stays near it): with n_i
    # samples per strategy, V_mis <= V_best(n_i) + (1 / min n_i - 1 / sum n_i) F^2, where
    # V_best(512) = 2 V_best(1024); 1.2 covers the power heuristic and the SEs' own noise
    best = np.minimum(out["env"].error, out["surf"].error)
    bound = np.sqrt(2.0 * best**2 + (1.0 / 512 - 1.0 / 1024) * out["mis"].value ** 2)
    assert (out["mis"].error <= 1.2 * bound).all()
    # and far better than the strategy that is poor at a point (cosine sampling of the sun)
    assert (out["mis"].error[0] < 0.5 * out["surf"].error[0]).all()


# --------------------------------------------------------------------------- closed-form scenes
BOX_POINTS = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.3], [0.9, 0.0, -0.8]])


def test_open_top_box_floor_under_uniform_sky():
    """E = pi L F with F the Lambert form factor of the opening (checked against
    bake.analysis.arealights' edge sum to 1e-12); 8192 surface + 1024 environment samples: within
    1 % and 4 SE; the sky visibility (occlusion, 4096 samples) equals F within 1 %."""
    from bake.analysis.arealights.geometry import polygon_form_factor

    V, F = R.open_top_box(1.0, 1.0)
    tracer = R.BruteTracer(V, F)
    opening = np.array([(-1, 1, -1), (1, 1, -1), (1, 1, 1), (-1, 1, 1)], np.float64)
    ff = np.array([R.form_factor_polygon(p, UP, opening) for p in BOX_POINTS])
    local = (opening[None] - BOX_POINTS[:, None])[..., [0, 2, 1]] * np.array([1.0, -1.0, 1.0])  # frame z = up
    assert np.allclose(np.abs(polygon_form_factor(local)), ff, rtol=1e-12)
    s = pts(BOX_POINTS)
    g = Lt.gather(s, tracer, environment=uniform_env(), samples=Lt.Samples(surface=8192, environment=1024))
    within(g.irradiance.value, math.pi * ff[:, None] * SKY, g.irradiance.error, what="box floor")
    occ = Lt.occlusion(s, tracer, samples=4096)
    within(occ.sky, ff, occ.sky_error, what="box sky visibility")
    assert np.array_equal(occ.ao, occ.sky)  # max distance inf: AO is the sky visibility


def test_sphere_resting_on_a_plane():
    """Beside a sphere of radius R on the plane, at horizontal distance d: sky visibility
    1 - (R / D)^3 (lightmap_ref.sphere_on_plane_sky; the cap touches the horizon, cross-checked
    against bake.products.ltc.cap_irradiance's horizon-clipped form), irradiance pi L times it.
    4096 samples: within 1 % and 4 SE."""
    from bake.products.ltc import cap_irradiance

    Rs = 1.0
    V, F = R.ground(100.0)
    tracer = R.BruteTracer(V, F, spheres=[((0.0, Rs, 0.0), Rs)])
    d = np.array([0.5, 1.0, 2.0, 4.0])
    want = np.array([R.sphere_on_plane_sky(x, Rs) for x in d])
    z = Rs / np.hypot(d, Rs)
    assert np.allclose(1.0 - cap_irradiance(z, z * z) / math.pi, want, rtol=1e-12)
    s = pts(np.stack([d, np.zeros(4), np.zeros(4)], 1))
    occ = Lt.occlusion(s, tracer, samples=4096)
    within(occ.sky, want, occ.sky_error, what="sphere sky visibility")
    g = Lt.gather(s, tracer, environment=uniform_env(), samples=Lt.Samples(surface=4096, environment=512))
    within(g.irradiance.value, math.pi * want[:, None] * SKY, g.irradiance.error, what="sphere irradiance")


def _corner():
    floor = R.ground(1000.0)
    wall = R.quad((0, 0, -1000), (0, 1000, -1000), (0, 1000, 1000), (0, 0, 1000))  # x = 0, normal +x
    return R.BruteTracer(*R.merge(floor, wall))


def test_inner_corner_ambient_occlusion():
    """A floor point at distance x from a wall: AO within max distance r is
    1 - (acos a - a sqrt(1 - a^2)) / pi, a = x / r (lightmap_ref.corner_ao); with r = inf 1/2, and
    the bent normal tilts away from the wall to lightmap_ref.corner_bent_normal. 4096 samples:
    within 1 % and 4 SE; the bent normal within 4 SE (radians) and 0.5 degrees."""
    tracer = _corner()
    x = np.array([0.05, 0.3, 0.7, 1.5])
    s = pts(np.stack([x, np.zeros(4), np.zeros(4)], 1))
    occ = Lt.occlusion(s, tracer, samples=4096, max_distance=1.0)
    within(occ.ao, [R.corner_ao(v, 1.0) for v in x], occ.ao_error, what="corner AO")
    assert np.all(occ.ao[-1] == 1.0)  # beyond reach: nothing occludes
    far = Lt.occlusion(pts([[0.01, 0.0, 0.0]]), tracer, samples=4096)
    within(far.ao, [0.5], far.ao_error, what="corner AO, no max distance")
    b = R.corner_bent_normal()  # (toward the wall, 0, up) -> world (+x away from the wall, up = y)
    want = np.array([-b[0], b[2], 0.0])
    ang = math.acos(min(1.0, float(far.bent_normal[0] @ want)))
    assert ang <= 4 * far.bent_normal_error[0] + 1e-9 and ang < math.radians(0.5), (ang, far.bent_normal_error)


def test_point_and_spot_lights_over_a_plane():
    """E = I cos(theta) / r^2 exactly (one deterministic sample), times the KHR_lights_punctual
    range window and spot falloff; an occluder in between gives 0."""
    pos = np.array([0.3, 2.0, -0.4])
    I = 100.0 * np.array([1.0, 0.5, 0.25])
    p = np.array([[0.0, 0.0, 0.0], [1.5, 0.0, 0.7], [-2.0, 0.0, 1.0]])
    r = pos - p
    dist = np.linalg.norm(r, axis=1)
    cos = r[:, 1] / dist
    tracer = R.BruteTracer(*R.ground(50.0))
    s = pts(p)
    point = Light("point", "p", np.array([1.0, 0.5, 0.25]), 100.0, position=pos)
    g = Lt.gather(s, tracer, lights=[point])
    assert np.allclose(g.irradiance.value, I * (cos / dist**2)[:, None], rtol=1e-12)
    assert (g.irradiance.error == 0).all()
    ranged = Light("point", "p", np.array([1.0, 0.5, 0.25]), 100.0, position=pos, range=3.0)
    g = Lt.gather(s, tracer, lights=[ranged])
    window = np.clip(1.0 - (dist / 3.0) ** 4, 0.0, 1.0)
    assert np.allclose(g.irradiance.value, I * (window * cos / dist**2)[:, None], rtol=1e-12, atol=1e-15)
    down = np.array([0.0, -1.0, 0.0])
    spot = Light("spot", "s", np.array([1.0, 0.5, 0.25]), 100.0, position=pos, direction=down,
                 inner_cone=0.3, outer_cone=0.8)
    g = Lt.gather(s, tracer, lights=[spot])
    cd = (-r / dist[:, None]) @ down
    scale = 1.0 / (math.cos(0.3) - math.cos(0.8))
    att = np.clip(cd * scale - math.cos(0.8) * scale, 0.0, 1.0) ** 2
    assert att[0] == 1.0 and 0.0 < att[1] < 1.0 and att[2] == 0.0  # inside, in the falloff, outside
    assert np.allclose(g.irradiance.value, I * (att * cos / dist**2)[:, None], rtol=1e-12, atol=1e-15)
    blocker = R.quad((-1, 1, -1), (-1, 1, 1), (1, 1, 1), (1, 1, -1))
    g = Lt.gather(pts(p[:1]), R.BruteTracer(*R.merge(R.ground(50.0), blocker)), lights=[point])
    assert (g.irradiance.value == 0).all()


def test_sun_with_and_without_an_occluder():
    """A delta sun of E_perp lux at 30 degrees elevation: E = E_perp sin(30 deg) exactly on a floor;
    a disk sun (0.05 rad) reads E_perp cos(theta) (its cap is above the horizon; L_sun = E_perp /
    (pi sin^2 a)), 64 samples within 1 % and 4 SE; under a roof both read 0."""
    elev = math.radians(30.0)
    direction = -np.array([math.cos(elev), math.sin(elev), 0.0])
    s = pts([[0.0, 0.0, 0.0], [3.0, 0.0, 1.0]])
    open_scene = R.BruteTracer(*R.ground(50.0))
    roof = R.quad((-20, 2, -20), (-20, 2, 20), (20, 2, 20), (20, 2, -20))
    covered = R.BruteTracer(*R.merge(R.ground(50.0), roof))
    want = 1e5 * math.sin(elev) * np.ones((2, 3))
    for alpha in (0.0, 0.05):
        sun = Light("directional", "sun", np.ones(3), 1e5, direction=direction, angular_radius=alpha)
        g = Lt.gather(s, open_scene, lights=[sun], samples=Lt.Samples(sun=64))
        if alpha == 0.0:
            assert np.allclose(g.irradiance.value, want, rtol=1e-12)
        else:
            within(g.irradiance.value, want, g.irradiance.error, what="disk sun")
        assert (Lt.gather(s, covered, lights=[sun], samples=Lt.Samples(sun=64)).irradiance.value == 0).all()


def _disk_quadrature(p, n, light, n_r=400, n_phi=400):
    """E / L of a one-sided disk light by the midpoint rule in polar coordinates on the disk."""
    src = Lt.light_source(light)
    r = np.sqrt((np.arange(n_r) + 0.5) / n_r) * src.R  # equal-area rings
    phi = 2 * math.pi * (np.arange(n_phi) + 0.5) / n_phi
    RR, PH = np.meshgrid(r, phi, indexing="ij")
    x = src.c + (RR * np.cos(PH))[..., None] * src.x + (RR * np.sin(PH))[..., None] * src.y
    d = x - p
    d2 = (d * d).sum(-1)
    dh = d / np.sqrt(d2)[..., None]
    cr = np.maximum(dh @ n, 0.0)
    cl = np.maximum(-(dh @ src.n), 0.0)
    return float((cr * cl / d2).sum() * src.area / (n_r * n_phi))


AREA_CASES = ["sphere_above", "sphere_horizon", "rect", "disk_axis", "disk_off_axis", "tube", "emissive"]


@pytest.mark.parametrize("case", AREA_CASES)
def test_area_lights_against_closed_forms(case):
    """Each area light's irradiance at a point (normal up, no occluders), 2048 samples, against:
    a sphere: L cap_irradiance(z, sin^2 sigma) (Snyder's horizon-clipped form); a rect and an
    emissive square: pi L times the Lambert polygon form factor; a coaxial disk: pi L R^2 /
    (R^2 + h^2); an off-axis disk and a tube: float64 area quadratures. Within 1 % and 4 SE."""
    from bake.products.ltc import cap_irradiance

    p = np.array([0.1, 0.0, -0.2])
    color = np.array([1.0, 0.8, 0.6])
    L = 5.0 * color
    emissive = None
    lights = []
    if case.startswith("sphere"):
        c = np.array([0.4, 2.0, -0.3]) if case == "sphere_above" else np.array([1.5, 0.3, 0.2])
        lights = [_light("sphere", position=c, radius=0.6)]
        dvec = c - p
        D = np.linalg.norm(dvec)
        want = L * float(cap_irradiance(dvec[1] / D, (0.6 / D) ** 2))
    elif case == "rect":
        lights = [AREA["rect"]]
        src = Lt.light_source(AREA["rect"])
        corners = [src.s, src.s + src.w_len * src.x, src.s + src.w_len * src.x + src.h_len * src.y, src.s + src.h_len * src.y]
        want = L * math.pi * R.form_factor_polygon(p, UP, corners)
    elif case == "disk_axis":
        h = 1.3
        lights = [_light("disk", position=p + h * UP, direction=-UP, radius=0.7)]
        want = L * R.disk_on_axis(0.7, h)
    elif case == "disk_off_axis":
        lights = [AREA["disk"]]
        want = L * _disk_quadrature(p, UP, AREA["disk"])
    elif case == "tube":
        t = np.array([1.0, 0.2, 0.4])
        t /= np.linalg.norm(t)
        c = np.array([0.3, 1.2, 0.1])
        lights = [_light("tube", position=c, tangent=t, length=1.4, radius=0.15)]
        want = R.tube_irradiance(p, UP, c - 0.7 * t, c + 0.7 * t, 0.15, 1.0, 400, 400, 200) * L
    else:  # emissive: a square of two triangles facing down at height 1.5
        a, b, c_, d = (np.array(v, np.float64) for v in ((-0.5, 1.5, -0.5), (0.5, 1.5, -0.5), (0.5, 1.5, 0.5), (-0.5, 1.5, 0.5)))
        tris = np.array([[a, b, c_], [a, c_, d]])  # normal -y (counter-clockwise seen from below)
        assert (np.cross(b - a, c_ - a) @ UP) < 0
        emissive = Lt.Emissive(tris, np.array([L, L]))
        want = L * math.pi * R.form_factor_polygon(p, UP, [a, b, c_, d])
    g = Lt.gather(pts(p), R.BruteTracer(), lights=lights, emissive=emissive,
                  samples=Lt.Samples(area=2048, emissive=2048))
    within(g.irradiance.value[0], want, g.irradiance.error[0], what=case)


@pytest.mark.parametrize("kind", ["sphere", "rect", "disk", "tube", "emissive", "sun", "point"])
def test_every_source_is_shadowed(kind):
    """A slab between the point and the light blocks all of it (and nothing else does)."""
    p = np.array([0.0, 0.0, 0.0])
    light = {"sphere": _light("sphere", position=np.array([0, 3.0, 0]), radius=0.5),
             "rect": _light("rect", position=np.array([0, 3.0, 0]), direction=-UP, width=1.0, height=1.0),
             "disk": _light("disk", position=np.array([0, 3.0, 0]), direction=-UP, radius=0.5),
             "tube": _light("tube", position=np.array([0, 3.0, 0]), length=1.0, radius=0.2),
             "sun": _light("directional", direction=-UP, angular_radius=0.05),
             "point": _light("point", position=np.array([0, 3.0, 0]))}.get(kind)
    emissive = None
    if kind == "emissive":
        V, F = R.quad((-0.5, 3, -0.5), (0.5, 3, -0.5), (0.5, 3, 0.5), (-0.5, 3, 0.5))
        emissive = Lt.Emissive(V[F], np.ones((2, 3)))
    slab = R.quad((-10, 1, -10), (-10, 1, 10), (10, 1, 10), (10, 1, -10))
    args = dict(lights=[light] if light else [], emissive=emissive, samples=Lt.Samples(area=64, sun=16, emissive=64))
    lit = Lt.gather(pts(p), R.BruteTracer(), **args).irradiance.value
    dark = Lt.gather(pts(p), R.BruteTracer(*slab), **args).irradiance.value
    assert (lit > 0).all() and (dark == 0).all()
    if light is not None:
        light.casts_shadows = False
        assert np.array_equal(Lt.gather(pts(p), R.BruteTracer(*slab), **args).irradiance.value, lit)


@pytest.mark.parametrize("size,shift", [(1e-3, 0.0), (1.0, 0.0), (1.0, 1e4), (1e-3, 10.0)])
def test_emitters_in_the_geometry_do_not_shadow_themselves(size, shift):
    """An emissive square that is also scene geometry, above a floor point, at scene scales 1e-3
    and 1 m and 1e4 m from the origin: the shadow rays start at the pushed origin and end short
    of the emitter, so it lights the point fully: pi L F (Lambert form factor), 512 samples,
    within 1 % and 4 SE."""
    T = np.array([shift, 0.0, -0.5 * shift])
    corners = [T + size * np.array(v) for v in ((-0.5, 0.5, -0.5), (0.5, 0.5, -0.5), (0.5, 0.5, 0.5), (-0.5, 0.5, 0.5))]
    V = np.array(corners)
    F = np.array([[0, 1, 2], [0, 2, 3]])  # normal -y: facing the floor
    Vf, Ff = R.quad(*(T + size * np.array(v) for v in ((-2, 0, -2), (-2, 0, 2), (2, 0, 2), (2, 0, -2))))
    tracer = R.BruteTracer(*R.merge((V, F), (Vf, Ff)))
    Le = np.array([2.0, 1.0, 0.5])
    g = Lt.gather(pts(T[None]), tracer, emissive=Lt.Emissive(V[F], np.tile(Le, (2, 1))), samples=Lt.Samples(emissive=512))
    want = math.pi * Le * R.form_factor_polygon(T, UP, corners)
    within(g.irradiance.value[0], want, g.irradiance.error[0], what=f"emitter at scale {size}, shift {shift}")


# --------------------------------------------------------------------------- bounces
@pytest.mark.parametrize("bounces,rr", [(0, False), (1, False), (2, False), (4, True)])
def test_white_furnace_bounces(bounces, rr):
    """Inside a closed polyhedron (an icosphere, 320 facets, fronts inward) whose every facet emits
    L_e and reflects rho = 0.5, every vertex of every path sees emitters over its whole hemisphere,
    so E = pi L_e sum_{k=0}^{B} rho^k exactly (any closed shape). On a sphere, area sampling of
    the emitters is nearly zero-variance (cos_x cos_l / r^2 = 1 / 4R^2 on a true sphere); a cube's
    concave edges would make it heavy-tailed (see the module's report). 1024 paths and 1024
    emissive samples: within 1 % and 4 SE (Russian roulette on for B = 4)."""
    from tests.reference import rays as rays_ref

    V, F = rays_ref.icosphere(2)
    F = F[:, ::-1].copy()
    Le = np.array([1.0, 2.0, 0.5])
    rho = 0.5
    emissive = Lt.Emissive(V[F], np.tile(Le, (len(F), 1)))
    facets = [0, 200]
    s = Lt.surface_points(V[F[facets]].mean(axis=1), R.triangle_normals(V, F)[facets])
    g = Lt.gather(s, R.BruteTracer(V, F), emissive=emissive, bounces=bounces, russian_roulette=rr,
                  albedo=lambda prim: np.full((len(prim), 3), rho), samples=Lt.Samples(surface=1024, emissive=1024))
    want = math.pi * Le * sum(rho**k for k in range(bounces + 1))
    within(g.irradiance.value, np.broadcast_to(want, (2, 3)), g.irradiance.error, what=f"furnace B={bounces}")


def test_black_albedo_adds_nothing():
    """With rho = 0 the bounce paths carry nothing: the estimate equals the direct one bit for bit."""
    V, F = R.open_top_box(1.0, 1.0)
    s = pts(BOX_POINTS)
    args = dict(environment=Lt.Environment(procedural_sky(16)), samples=Lt.Samples(surface=64, environment=64))
    direct = Lt.gather(s, R.BruteTracer(V, F), **args)
    bounced = Lt.gather(s, R.BruteTracer(V, F), bounces=2, albedo=lambda prim: np.zeros((len(prim), 3)), **args)
    assert np.array_equal(direct.irradiance.value, bounced.irradiance.value)


def test_bounces_add_light_in_a_box():
    """Bounced light only adds: E(B = 2) >= E(B = 1) >= E(B = 0) beyond their error bars' overlap."""
    V, F = R.open_top_box(1.0, 1.0)
    s = pts(BOX_POINTS)
    args = dict(environment=uniform_env(), samples=Lt.Samples(surface=256, environment=128),
                albedo=lambda prim: np.full((len(prim), 3), 0.7))
    E = [Lt.gather(s, R.BruteTracer(V, F), bounces=b, **args).irradiance for b in (0, 1, 2)]
    for lo, hi in zip(E, E[1:]):
        assert (hi.value >= lo.value - 4 * np.hypot(hi.error, lo.error)).all()
    assert (E[1].value > E[0].value).all()


# --------------------------------------------------------------------------- errors and determinism
def test_standard_error_is_calibrated():
    """With i.i.d. samples the reported SE matches the spread of 24 independent estimates (the
    ratio of a 23-dof chi over its expectation: within [0.55, 1.5] at 3 sigma); with Sobol points
    the actual error is below the reported SE (the i.i.d. formula over-estimates)."""
    V, F = R.open_top_box(1.0, 1.0)
    tracer = R.BruteTracer(V, F)
    s = pts(BOX_POINTS[1:2])
    env = Lt.Environment(procedural_sky(16))
    smp = Lt.Samples(surface=128, environment=128)
    for sampler in ("random", "sobol"):
        runs = [Lt.gather(s, tracer, environment=env, samples=smp, seed=k, sampler=sampler).irradiance for k in range(24)]
        vals = np.array([r.value[0, 1] for r in runs])
        se = np.mean([r.error[0, 1] for r in runs])
        ratio = vals.std(ddof=1) / se
        if sampler == "random":
            assert 0.55 < ratio < 1.5, ratio
        else:
            assert ratio < 1.0, ratio


@pytest.mark.parametrize("sampler", Lt.SAMPLERS)
def test_results_do_not_depend_on_batching(monkeypatch, sampler):
    """The same points through point batches of 1, 5 and all, and a subset on its own (keys kept),
    give bit-identical fits and errors: environment, lights, emissive, bounces and every basis."""
    V, F = R.open_top_box(1.0, 1.0)
    rng = np.random.default_rng(4)
    p = np.column_stack([rng.uniform(-0.9, 0.9, 9), np.zeros(9), rng.uniform(-0.9, 0.9, 9)])
    s = pts(p, t=np.tile([1.0, 0.0, 0.0], (9, 1)))
    Vq, Fq = R.quad((-0.3, 0.9, -0.3), (0.3, 0.9, -0.3), (0.3, 0.9, 0.3), (-0.3, 0.9, 0.3))
    args = dict(bases=("hl2", "sh_l1", "ahd"), environment=Lt.Environment(procedural_sky(8)),
                lights=[_light("sphere", position=np.array([0.2, 0.8, 0.1]), radius=0.1),
                        _light("point", position=np.array([-0.2, 0.7, 0.3]))],
                emissive=Lt.Emissive(Vq[Fq], np.ones((2, 3))), bounces=1, albedo=lambda prim: np.full((len(prim), 3), 0.5),
                samples=Lt.Samples(surface=40, environment=36, area=20, emissive=18), sampler=sampler, seed=9)

    def run(surface):
        return Lt.gather(surface, R.BruteTracer(V, F), **args)

    ref = run(s)
    per_point = Lt.SAMPLE_CHUNK * ref.kernels.count * 3
    for step in (1, 5):
        monkeypatch.setattr(Lt, "MEMORY", step * per_point)
        got = run(s)
        for name, fit in ref.fits.items():
            for k, v in fit.coeffs.items():
                assert np.array_equal(got.fits[name].coeffs[k], v), (step, name, k)
                assert np.array_equal(got.fits[name].errors[k], fit.errors[k]), (step, name, k)
    monkeypatch.undo()
    sub = run(s.take(slice(3, 7)))
    for name, fit in ref.fits.items():
        for k, v in fit.coeffs.items():
            assert np.array_equal(sub.fits[name].coeffs[k], v[3:7]), (name, k)


# --------------------------------------------------------------------------- inputs
def test_bad_inputs_are_refused():
    s = pts([[0.0, 0.0, 0.0]])
    tr = R.BruteTracer()
    bad_env = np.ones((4, 8, 3))
    bad_env[1, 2, 0] = np.nan
    with pytest.raises(InputError):
        Lt.Environment(bad_env)
    with pytest.raises(InputError):
        Lt.Environment(-np.ones((4, 8, 3)))
    with pytest.raises(InputError):
        Lt.Environment(np.ones((4, 8)))
    with pytest.raises(InputError):
        Lt.gather(s, tr, lights=[_light("rect", width=0.0, height=1.0)])
    with pytest.raises(InputError):
        Lt.gather(s, tr, lights=[_light("spot", inner_cone=0.8, outer_cone=0.4)])
    with pytest.raises(InputError):
        Lt.gather(s, tr, lights=[Light("laser", "x", np.ones(3), 1.0)])
    with pytest.raises(InputError):
        Lt.gather(s, tr, lights=[_light("point", position=np.array([np.nan, 0, 0]))])
    with pytest.raises(ConfigError):
        Lt.gather(s, tr, environment=uniform_env(), samples=Lt.Samples(surface=1))
    with pytest.raises(ConfigError):
        Lt.gather(s, tr, environment=uniform_env(), bounces=1)  # no albedo
    with pytest.raises(ConfigError):
        Lt.gather(s, tr, sampler="halton")
    with pytest.raises(InputError):
        Lt.surface_points(np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(InputError):
        Lt.surface_points(np.zeros((2, 3)), np.array([[0, 1.0, 0], [np.inf, 0, 0]]))
    V, F = R.open_top_box()
    with pytest.raises(InputError):
        Lt.gather(pts(BOX_POINTS[:1]), R.BruteTracer(V, F), environment=uniform_env(), bounces=1,
                  albedo=lambda prim: np.full((len(prim), 3), 1.5), samples=Lt.Samples(surface=8, environment=8))
    with pytest.raises(InputError):
        Lt.Emissive(np.zeros((2, 3, 3)), -np.ones((2, 3)))


def test_degenerate_scenes_give_finite_zeros():
    """A black environment, lights behind the surface, zero-area emitters: zeros, never NaN."""
    s = pts([[0.0, 0.0, 0.0], [1.0, 0.0, 1.0]])
    lights = [_light("rect", position=np.array([0, -2.0, 0]), direction=-UP, width=1, height=1),
              _light("sphere", position=np.array([0, -3.0, 0]), radius=0.5),
              _light("directional", direction=UP), _light("point", position=np.array([0.0, 0.0, 0.0]))]
    emissive = Lt.Emissive(np.zeros((1, 3, 3)), np.ones((1, 3)))
    g = Lt.gather(s, R.BruteTracer(), bases=("hl2", "sh_l1", "ahd"), environment=Lt.Environment(np.zeros((4, 8, 3))),
                  lights=lights, emissive=emissive, samples=Lt.Samples(surface=8, environment=8, area=8))
    for fit in g.fits.values():
        for arr in (*fit.coeffs.values(), *fit.errors.values()):
            assert np.isfinite(arr).all()
    assert (g.irradiance.value == 0).all()
    occ = Lt.occlusion(s, R.BruteTracer(*R.quad((-5, 1e-3, -5), (-5, 1e-3, 5), (5, 1e-3, 5), (5, 1e-3, -5))), samples=8)
    assert (occ.ao == 0).all() and np.allclose(occ.bent_normal, s.n) and occ.stats["fully_occluded"] == 2


def test_surface_frames_are_orthonormal_and_keep_handedness():
    rng = np.random.default_rng(2)
    n = rng.normal(size=(50, 3))
    t = rng.normal(size=(50, 3))
    b = np.cross(n, t) * np.where(rng.random(50) < 0.5, -1.0, 1.0)[:, None]
    t[3] = n[3] * 2.0  # a tangent along the normal: replaced by the Duff frame
    s = Lt.surface_points(np.zeros((50, 3)), n, t=t, b=b)
    for u, v in ((s.t, s.t), (s.b, s.b), (s.n, s.n)):
        assert np.allclose((u * v).sum(1), 1.0, atol=1e-12)
    for u, v in ((s.t, s.n), (s.b, s.n), (s.t, s.b)):
        assert np.allclose((u * v).sum(1), 0.0, atol=1e-12)
    keep = np.arange(50) != 3
    assert np.all(np.sign((np.cross(s.n, s.t) * s.b).sum(1))[keep] == np.sign((np.cross(n, t) * b).sum(1))[keep])
    assert s.fixed_tangents == 1
