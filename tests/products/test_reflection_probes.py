"""Reflection probes (bake/products/reflection_probes/): the captures against float64 twins written
from the maths, the planner's rule, placement and its hard cases, determinism.

Twins (numpy, float64, nothing imported from the product's maths):
  * a closed box with an emissive ceiling: a wall point's radiance toward the probe is
    rho / pi E, E = the irradiance from the uniformly emitting ceiling rectangle by Lambert's
    contour integral E = L_e / 2 |sum_i gamma_i n . (R_i x R_i+1) / |R_i x R_i+1||, the exact
    point-to-polygon form factor; the ceiling shows L_e; rays to the walls by slab intersection;
  * a GGX plane under a uniform sky: the outgoing radiance int F D V (n.l) dl by a midpoint
    quadrature over l (plus rho for the Lambert part: a plane under a uniform sky L = 1 has E = pi);
  * open space: the environment's own chain from bake.products.specular.prefilter (the same
    prefilter: what is compared is the capture, not the filter).
"""

import numpy as np
import pytest

from bake import ingest
from bake.errors import InputError
from bake.layouts.cube import texel_solid_angle
from bake.products import get
from bake.products import specular as sp
from bake.products.reflection_probes import capture as C
from bake.products.reflection_probes import place as Pl
from bake.products.reflection_probes.product import ROUGHNESS_MAX, specular_materials
from bake.resample import directions
from bake.scene import generate, gltf
from bake.scene.generate import Builder, box_faces, quad_grid

P = get("reflection_probes")
LE = 10.0  # ceiling radiance (nits)
RHO = 0.5  # wall albedo


def build(path, env=None, **kw):
    s = {**P.defaults(), "scene": str(path), "size": 8, "samples": 16, "supersample": 1, **kw}
    return P.build(s, env)


@pytest.fixture(scope="module")
def closed_box(tmp_path_factory):
    """[-1, 1] x [0, 2] x [-1, 1]: floor and walls Lambertian (albedo 0.5, specular 0), the ceiling
    a 10-nit emitter facing down (black, no reflection)."""
    b = Builder()
    wall = b.add_material("wall", base_color=(RHO,) * 3, metallic=0.0, roughness=1.0, specular=0.0)
    lamp = b.add_material("lamp", base_color=(0.0,) * 3, metallic=0.0, roughness=1.0, specular=0.0,
                          emissive=(1.0, 1.0, 1.0), emissive_strength=LE)
    p, f, n = box_faces([-1, 0, -1], [1, 2, 1], inward=True, skip=("+y",))
    b.add_mesh("walls", p, f, normals=n, material=wall)
    p, f, n = quad_grid([-1, 2, -1], [2, 0, 0], [0, 0, 2])  # (+X) x (+Z) = -Y: faces into the box
    b.add_mesh("ceiling", p, f, normals=n, material=lamp)
    return b.write(tmp_path_factory.mktemp("box") / "box.gltf")


# --------------------------------------------------------------------------- twins
def lambert_polygon_irradiance(y, n, verts, Le):
    """E at points y (k, 3) with normals n from a uniform polygon of radiance Le wholly above their
    horizon: Lambert's contour integral."""
    total = np.zeros(len(y))
    for i in range(len(verts)):
        a = verts[i] - y
        c = verts[(i + 1) % len(verts)] - y
        a = a / np.linalg.norm(a, axis=1)[:, None]
        c = c / np.linalg.norm(c, axis=1)[:, None]
        cr = np.cross(a, c)
        ln = np.linalg.norm(cr, axis=1)
        gamma = np.arccos(np.clip((a * c).sum(1), -1.0, 1.0))
        total += gamma * (cr * n).sum(1) / np.where(ln > 0, ln, 1.0)
    return 0.5 * Le * np.abs(total)


def box_twin(p, d):
    """Radiance along unit directions d (k, 3) from p inside the closed box."""
    lo, hi = np.array([-1.0, 0.0, -1.0]), np.array([1.0, 2.0, 1.0])
    safe = np.where(d != 0, d, 1.0)
    t = np.where(d > 0, (hi - p) / safe, np.where(d < 0, (lo - p) / safe, np.inf))
    ax = np.argmin(t, axis=1)
    k = np.arange(len(d))
    y = p + t[k, ax][:, None] * d
    n = np.zeros_like(d)
    n[k, ax] = -np.sign(d[k, ax])  # inward normal of the wall hit
    ceiling = np.array([[-1, 2, -1], [1, 2, -1], [1, 2, 1], [-1, 2, 1]], np.float64)
    L = RHO / np.pi * lambert_polygon_irradiance(y, n, ceiling, LE)
    return np.where((ax == 1) & (d[:, 1] > 0), LE, L)


def unit_dirs(n):
    d = directions("cube", n, n).reshape(-1, 3).astype(np.float64)
    return d / np.linalg.norm(d, axis=1)[:, None]


def test_lambert_polygon_twin_matches_the_parallel_rectangle_closed_form():
    # Howell's element-to-parallel-rectangle factor (the open_box docstring): F = 0.239457 for a
    # 2 x 2 rectangle 2 above the point, E = pi Le F
    E = lambert_polygon_irradiance(np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]),
                                   np.array([[-1, 2, -1], [1, 2, -1], [1, 2, 1], [-1, 2, 1]], np.float64), 1.0)
    assert E[0] == pytest.approx(np.pi * 0.239457, rel=1e-5)


# --------------------------------------------------------------------------- cube directions
def test_cube_directions_are_the_layouts_texel_centres_and_sub_directions_stay_in_their_texel():
    n, s = 8, 3
    np.testing.assert_allclose(C.texel_centres(n), directions("cube", n, n), atol=2e-7)  # float32 kernel
    sub = C.cube_directions(n, s)
    np.testing.assert_allclose(np.linalg.norm(sub, axis=-1), 1.0, atol=1e-14)
    # each sub-direction is the centre of a texel of the n s cube, inside texel (x, y) of the n cube
    fine = directions("cube", n * s, n * s).astype(np.float64).reshape(6, n, s, n, s, 3).transpose(0, 1, 3, 2, 4, 5)
    np.testing.assert_allclose(sub, fine.reshape(6, n, n, s * s, 3), atol=2e-7)


# --------------------------------------------------------------------------- closed form
def test_closed_box_with_an_emissive_ceiling_matches_the_form_factor_twin(closed_box):
    """Measured (N = 16, supersample 1, probe at the centre): solid-angle RMS relative error 7.3 %
    at 64 samples, 2.4 % at 256, 0.63 % at 1024 (1/sqrt(S): no bias); the integrated radiance
    within 3.4e-5 at 1024. The stated standard errors over-estimate (Owen-scrambled Sobol)."""
    n = 16
    arrays, meta, err = build(closed_box, size=n, samples=256, points=[[0.0, 1.0, 0.0]])
    cap = arrays["capture.0"].astype(np.float64)
    e = arrays["error.0"].astype(np.float64)
    np.testing.assert_array_equal(cap[..., 0], cap[..., 1])  # grey in, grey out
    ref = box_twin(np.array([0.0, 1.0, 0.0]), unit_dirs(n)).reshape(6, n, n)
    om = texel_solid_angle(n, n)
    rms = np.sqrt((om * (cap[..., 0] - ref) ** 2).sum() / (om * ref ** 2).sum())
    assert rms < 0.035  # 2.4 % measured; 0.035 ~ 1.5x (the i.i.d. stated error says 5.8 %)
    total = abs((om * cap[..., 0]).sum() - (om * ref).sum()) / (om * ref).sum()
    assert total < 0.003  # 8.5e-4 measured: the noise averages out over 1536 texels
    z = np.abs(cap[..., 0] - ref) / np.maximum(e[..., 0], 1e-12)
    assert (z > 4).mean() < 0.01  # stated errors cover the deviations (0.07 % beyond 4 sigma measured)
    assert np.all(cap[2, ..., 0] == pytest.approx(LE))  # the +Y face sees the emitter alone
    assert meta["captured"][0] == {"escaped": 0, "back_faces": 0, "hits": 6 * n * n}


def test_capture_error_falls_as_one_over_root_samples(closed_box):
    n = 8
    ref = box_twin(np.array([0.0, 1.0, 0.0]), unit_dirs(n)).reshape(6, n, n)
    om = texel_solid_angle(n, n)
    rms = []
    for S in (32, 512):
        cap = build(closed_box, size=n, samples=S, points=[[0.0, 1.0, 0.0]])[0]["capture.0"][..., 0]
        rms.append(np.sqrt((om * (cap - ref) ** 2).sum() / (om * ref ** 2).sum()))
    assert rms[1] < rms[0] / 2.5  # 16x the samples: 4x less error for an unbiased estimator (>= 2.5x asked)


def test_the_stated_error_is_the_size_of_the_deviations_for_iid_samples(closed_box):
    """With sampler "random" the i.i.d. standard error is right in expectation: z = (capture -
    twin) / stated error has RMS ~1 over the wall texels (1.07 and 1.00 for seeds 0 and 1 at 256
    samples; 1.8 / 1.1 at 64 and 3.1 at 16, where the heavy tail near the emitter's edge is
    under-sampled). With Sobol it is an over-estimate (tests above)."""
    n = 8
    ref = box_twin(np.array([0.0, 1.0, 0.0]), unit_dirs(n)).reshape(6, n, n)
    a = build(closed_box, size=n, samples=256, points=[[0.0, 1.0, 0.0]], sampler="random", seed=1)[0]
    walls = ref != LE
    z = (a["capture.0"][..., 0] - ref)[walls] / a["error.0"][..., 0][walls]
    assert 0.8 < np.sqrt(np.mean(z ** 2)) < 1.25


# --------------------------------------------------------------------------- GGX on a plane
def ggx_outgoing(nov, alpha, f0, specular=1.0, grid=300):
    """int F D V (n.l) dl over the hemisphere for a view at cos = nov (float64 midpoint rule in
    (cos theta_l, phi), phi in [0, pi] doubled: the integrand is even in phi for v in the xz
    plane), F = specular Schlick(f0). Good to ~1e-4 at grid 300 (grid 200 vs 800: 9e-5)."""
    u, inverse = np.unique(np.round(nov, 12), return_inverse=True)
    return _ggx_outgoing(u, alpha, f0, specular, grid)[inverse]


def _ggx_outgoing(nov, alpha, f0, specular, grid):
    v = np.stack([np.sqrt(1 - nov ** 2), np.zeros_like(nov), nov], -1)[:, None]
    c = (np.arange(grid) + 0.5) / grid
    ph = np.pi * (np.arange(grid) + 0.5) / grid
    C_, PH = np.meshgrid(c, ph, indexing="ij")
    st = np.sqrt(1 - C_ ** 2)
    l = np.stack([st * np.cos(PH), st * np.sin(PH), C_], -1).reshape(-1, 3)[None]
    h = l + v
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    a2 = alpha * alpha
    D = a2 / (np.pi * ((h[..., 2] ** 2) * (a2 - 1) + 1) ** 2)
    nl, nv = l[..., 2], v[..., 2]
    lam = lambda x: 0.5 * (np.sqrt(1 + a2 * (1 - x * x) / (x * x)) - 1)  # noqa: E731  Heitz 2014 eq. 72
    G2 = 1 / (1 + lam(nv) + lam(nl))
    voh = (v * h).sum(-1)
    F = specular * (f0 + (1 - f0) * (1 - voh) ** 5)
    f = F * D * G2 / (4 * nv * nl) * nl
    return 2.0 * f.sum(-1) * (1.0 / grid) * (np.pi / grid)


@pytest.mark.parametrize("kind", ["metal", "dielectric"])
def test_ggx_plane_under_a_uniform_sky_matches_the_quadrature_twin(tmp_path, kind):
    b = Builder()
    if kind == "metal":
        m = b.add_material("chrome", base_color=(1.0, 1.0, 1.0), metallic=1.0, roughness=0.5)
    else:
        m = b.add_material("plastic", base_color=(0.5, 0.5, 0.5), metallic=0.0, roughness=0.5, specular=1.0)
    p, f, nrm = quad_grid([-100, 0, -100], [0, 0, 200], [200, 0, 0])  # (+Z) x (+X) = +Y
    b.add_mesh("plane", p, f, normals=nrm, material=m)
    path = b.write(tmp_path / "plane.gltf")
    n = 8
    env = ingest.load("procedural:uniform:value=1,size=16")
    arrays, meta, _ = build(path, env, size=n, samples=256, points=[[0.0, 1.0, 0.0]])
    cap = arrays["capture.0"][3, ..., 0].astype(np.float64)  # the -Y face: it sees the plane only
    err = arrays["error.0"][3, ..., 0].astype(np.float64)
    d = unit_dirs(n).reshape(6, n, n, 3)[3]
    nov = -d[..., 1].reshape(-1)
    if kind == "metal":
        ref = ggx_outgoing(nov, 0.25, 1.0)  # F0 = base = 1: F = 1, the GGX directional albedo
    else:
        ref = 0.5 + ggx_outgoing(nov, 0.25, 0.04)  # rho / pi x (E = pi) + the dielectric lobe
    ref = ref.reshape(n, n)
    # the quadrature is good to ~1e-4 (400 x 800 cells); the estimator's stated error bounds the rest
    assert np.all(np.abs(cap - ref) <= 4 * err + 2e-3), (cap - ref, err)
    assert np.sqrt(np.mean((cap / ref - 1) ** 2)) < 0.01
    assert np.all(arrays["capture.0"][2] == pytest.approx(1.0))  # +Y escapes to the uniform sky


# --------------------------------------------------------------------------- open space
@pytest.fixture(scope="module")
def pebble(tmp_path_factory):
    """A 10 cm square 5 m below the probe: the only geometry (it covers 4e-4 sr)."""
    b = Builder()
    m = b.add_material("grey", base_color=(0.5, 0.5, 0.5), roughness=1.0)
    p, f, n = quad_grid([-0.05, -5, -0.05], [0, 0, 0.1], [0.1, 0, 0])
    b.add_mesh("pebble", p, f, normals=n, material=m)
    return b.write(tmp_path_factory.mktemp("pebble") / "pebble.gltf")


@pytest.mark.parametrize("spec,tol", [
    # a smooth sky: every level within 1 % (measured 0.29, 0.46, 0.11, 0.06, 0.05 %)
    ("procedural:sky:sun=0,size=128", [0.01] * 5),
    # with a sun smaller than a texel the mirror levels differ by the filter that put the sun in
    # the cube (the capture: the environment resampled to the capture's cube; the chain: to its
    # working source at twice the size, then resampled): measured 30.5, 2.7, 0.45, 0.18, 0.16 %
    ("procedural:sky:size=128", [0.4, 0.04, 0.01, 0.01, 0.01]),
])
def test_a_probe_in_open_space_equals_the_environments_own_chain(pebble, spec, tol):
    env = ingest.load(spec)
    n = 16
    arrays, meta, _ = build(pebble, env, size=n, samples=8, points=[[0.0, 0.0, 0.0]])
    assert meta["captured"][0]["hits"] == 0  # the pebble is smaller than a texel: no ray meets it
    ref = sp.prefilter(env, n, layout="cube", lobe="ggx", quality="production")
    assert len(ref.levels) == len(tol)
    for i, lev in enumerate(ref.levels):
        e = sp.relative_rmse(arrays[f"level{i}"][0], lev.data, lev.solid_angles())
        assert e < tol[i], (i, e)


def test_a_sub_texel_sun_keeps_its_energy_in_the_capture(pebble):
    env = ingest.load("procedural:sky:size=128")
    cap = build(pebble, env, size=8, points=[[0.0, 0.0, 0.0]])[0]["capture.0"].astype(np.float64)
    om = texel_solid_angle(8, 8)
    lat = env.data[0].astype(np.float64)
    mean = (np.einsum("fhw,fhwc->c", om, cap) / om.sum())
    np.testing.assert_allclose(mean, env.mean_radiance(), rtol=2e-3)  # the resample's own accuracy
    assert lat.max() > 100 * lat.mean()  # the sun is there, and far brighter than the sky


# --------------------------------------------------------------------------- placement, hard cases
def test_two_rooms_get_one_probe_each_with_the_rooms_bounds_as_proxy(tmp_path):
    path = generate.two_rooms().write(tmp_path / "rooms.glb")
    sc = gltf.read(path)
    from bake.scene.rays import Tracer

    V, F, _ = sc.triangles()
    probes = Pl.place(sc, Tracer(V, F), check_dirs=C.texel_centres(4).reshape(-1, 3))
    assert len(probes) == 2, [p.describe() for p in probes]
    half = 0.5 / generate.DEFAULT_DENSITY
    xs = sorted(float(p.position[0]) for p in probes)
    assert -3 < xs[0] < -half and half < xs[1] < 3  # one in room A (its roof opening does not matter), one in B
    b = [p for p in probes if p.position[0] > 0][0]
    np.testing.assert_allclose(b.proxy["min"], [half, 0, -1.5], atol=1e-5)
    np.testing.assert_allclose(b.proxy["max"], [3, 2.5, 1.5], atol=1e-5)
    assert b.enclosed and b.influence["blend_distance"] == pytest.approx(0.1 * 2.5, rel=1e-5)


def test_a_closed_room_gets_its_probe_at_the_centre(closed_box):
    _, meta, _ = build(closed_box, size=4)
    (pr,) = meta["probes"]
    np.testing.assert_allclose(pr["position"], [0, 1, 0], atol=1e-12)
    assert pr["source"].startswith("region") and pr["enclosed"]


def test_a_probe_inside_a_wall_is_an_error_naming_it(tmp_path):
    b = Builder()
    m = b.add_material("stone", roughness=0.2, metallic=1.0)
    p, f, n = box_faces([-1, 0, -1], [1, 1, 1])  # a solid block (faces outward)
    b.add_mesh("block", p, f, normals=n, material=m)
    path = b.write(tmp_path / "block.gltf")
    with pytest.raises(InputError, match=r"reflection probe 'probe0' at \[0.0, 0.5, 0.0\] is inside geometry: "
                                         r"96 of its 96 hitting rays \(100 %\) meet back faces"):
        build(path, size=4, points=[[0.0, 0.5, 0.0]])


def test_a_probe_exactly_on_a_surface_is_moved_off_it_and_sees_the_floor_lit(closed_box):
    n = 8
    arrays, meta, _ = build(closed_box, size=n, samples=256, points=[[0.25, 0.0, 0.25]])
    (pr,) = meta["probes"]
    assert pr["notes"] and pr["notes"][0].startswith("on a surface: moved")
    assert 0 < pr["position"][1] < 1e-4 and pr["position"][0] == 0.25
    assert meta["captured"][0]["back_faces"] == 0 and meta["captured"][0]["escaped"] == 0
    cap = arrays["capture.0"][..., 0].astype(np.float64)
    ref = box_twin(np.asarray(pr["position"]), unit_dirs(n)).reshape(6, n, n)
    # the -Y face looks at the floor from 15 um above: its radiance, not a self-hit's black
    np.testing.assert_allclose(cap[3], ref[3], rtol=0.05)


def test_a_scene_with_no_enclosed_volume_gets_one_probe_at_its_centre(tmp_path):
    path = generate.plane(size=2.0).write(tmp_path / "plane.glb")
    _, meta, _ = build(path, size=4)
    (pr,) = meta["probes"]
    assert pr["source"] == "scene bounds centre" and not pr["enclosed"]
    assert any("no enclosed volume" in t for t in pr["notes"]) and any("on a surface" in t for t in pr["notes"])
    np.testing.assert_allclose(pr["proxy"]["min"][::2], [-1, -1], atol=1e-6)
    np.testing.assert_allclose(pr["proxy"]["max"][::2], [1, 1], atol=1e-6)


def test_scene_extras_and_probe_nodes_place_probes(tmp_path):
    b = Builder()
    m = b.add_material("grey", roughness=1.0)
    p, f, n = box_faces([-2, 0, -2], [2, 3, 2], inward=True)
    b.add_mesh("room", p, f, normals=n, material=m)
    b.add_node("desk_probe", translation=[0.5, 1.0, -0.5], extras={"reflection_probe": {"name": "desk"}})
    path = b.write(tmp_path / "room.gltf")
    _, meta, _ = build(path, size=4)
    assert [(p["name"], p["source"], p["position"]) for p in meta["probes"]] == [("desk", "node desk",
                                                                                 [0.5, 1.0, -0.5])]
    side = tmp_path / "room.bake.toml"
    side.write_text('[scene]\nreflection_probes = [{name = "corner", position = [1.5, 2.5, 1.5]}]\n')
    _, meta, _ = build(path, size=4)
    assert [(p["name"], p["source"]) for p in meta["probes"]] == [("corner", "scene extras")]
    _, meta, _ = build(path, size=4, points=[[0, 1, 0]], proxy="sphere", blend_distance=0.25)
    (pr,) = meta["probes"]
    assert pr["proxy"] == {"shape": "sphere", "center": [0.0, 1.0, 0.0], "radius": pytest.approx(11 / 6, abs=1e-5)}  # mean of 2, 2, 2, 1, 2, 2
    assert pr["influence"]["blend_distance"] == 0.25


# --------------------------------------------------------------------------- planner, determinism
def test_planner_wants_probes_only_for_specular_materials(tmp_path):
    b = Builder()
    rough = b.add_material("plaster", roughness=0.9, metallic=0.0)
    p, f, n = box_faces([-1, 0, -1], [1, 2, 1], inward=True)
    b.add_mesh("room", p, f, normals=n, material=rough)
    sc = gltf.read(b.write(tmp_path / "a.gltf"))
    needed, reason, settings = P.plan_scene(sc, {"gltf": "a.gltf"}, "sky", True)
    assert not needed and settings is None and f"roughness < {ROUGHNESS_MAX:g}" in reason
    glossy = b.add_material("lacquer", roughness=0.3, metallic=0.0, specular=1.0)
    dull = b.add_material("unlit", roughness=0.1, metallic=0.0, specular=0.0)  # specular off: not specular
    p, f, n = quad_grid([-0.5, 0.5, -0.5], [0, 0, 1], [1, 0, 0])
    b.add_mesh("table", p, f, normals=n, material=glossy)
    b.add_mesh("sheet", p + [0, 0.2, 0], f, normals=n, material=dull)
    sc = gltf.read(b.write(tmp_path / "b.gltf"))
    assert specular_materials(sc) == ["lacquer"]
    needed, reason, settings = P.plan_scene(sc, {"gltf": "b.gltf", "reflection_probes": {"size": 32}}, "sky", False)
    assert needed and "lacquer" in reason and "plaster" not in reason and "unlit" not in reason
    assert settings == {"type": "reflection_probes", "source": "sky", "scene": "b.gltf", "size": 32,
                        "output": "reflection_probes.ktx2", "environment": False}
    assert P.plan_scene(None, {}, "sky", True)[0] is False
    # a moving glossy object reads the probes too (only static meshes are captured)
    b2 = Builder()
    b2.add_mesh("room", *box_faces([-1, 0, -1], [1, 2, 1], inward=True)[:2], material=b2.add_material("plaster"))
    b2.add_mesh("car", p, f, normals=n, material=b2.add_material("paint", roughness=0.2, metallic=1.0),
                flags={"static": False})
    sc = gltf.read(b2.write(tmp_path / "c.gltf"))
    assert [m.static for m in sc.meshes] == [True, False] and specular_materials(sc) == ["paint"]
    assert P.plan_scene(sc, {"gltf": "c.gltf"}, "sky", True)[0] is True


def test_bit_identical_whatever_the_thread_count(tmp_path, monkeypatch):
    b = Builder()  # every estimator: Lambert with a bounce, GGX direct and indirect, emission
    white = b.add_material("white", base_color=(0.8, 0.7, 0.6), roughness=1.0, specular=0.5)
    metal = b.add_material("metal", base_color=(0.9, 0.8, 0.7), metallic=1.0, roughness=0.3)
    lamp = b.add_material("lamp", base_color=(0.0,) * 3, specular=0.0, emissive=(1.0, 1.0, 1.0), emissive_strength=LE)
    p, f, n = box_faces([-1, 0, -1], [1, 2, 1], inward=True, skip=("+y", "-y"))
    b.add_mesh("walls", p, f, normals=n, material=white)
    p, f, n = quad_grid([-1, 0, -1], [0, 0, 2], [2, 0, 0])
    b.add_mesh("floor", p, f, normals=n, material=metal)
    p, f, n = quad_grid([-1, 2, -1], [2, 0, 0], [0, 0, 2])
    b.add_mesh("ceiling", p, f, normals=n, material=lamp)
    path = b.write(tmp_path / "glossy.gltf")
    out = []
    for threads in ("1", "2"):
        monkeypatch.setenv("BAKE_THREADS", threads)
        arrays, meta, _ = build(path, size=8, samples=16, supersample=2, bounces=1)
        out.append(arrays)
    assert sorted(out[0]) == sorted(out[1])
    for k in out[0]:
        assert out[0][k].tobytes() == out[1][k].tobytes(), k


def test_a_bounce_brightens_the_walls_by_the_interreflection(closed_box):
    a = build(closed_box, size=8, samples=128, points=[[0.0, 1.0, 0.0]])[0]["capture.0"][3, ..., 0]
    b = build(closed_box, size=8, samples=128, points=[[0.0, 1.0, 0.0]], bounces=1)[0]["capture.0"][3, ..., 0]
    # the floor's extra irradiance from one bounce off the walls (albedo 0.5): positive, below the direct's
    gain = float(b.mean() / a.mean())
    assert 1.05 < gain < 1.5, gain


# --------------------------------------------------------------------------- the report's sweep
def test_report_sweep_exact_capture_is_the_contour_integral_twin_and_records_error_and_time(monkeypatch):
    from bake.analysis.report import reflection_probes as R

    n = 8
    # the report's exact capture (the lightmap report's horizon-clipped form factor) against this
    # file's twin (Lambert's contour integral) at the texel centres: two derivations, one answer
    np.testing.assert_allclose(R.exact_capture(n, 1), box_twin(np.array(R.CENTRE), unit_dirs(n)).reshape(6, n, n),
                               rtol=1e-6)
    monkeypatch.setattr(R, "SAMPLES", {"small": (16, 64)})
    monkeypatch.setattr(R, "SUPERSAMPLE", (1,))
    monkeypatch.setattr(R, "SIZE", 8)
    ((rec, figs),) = R.measure([], [], "small", False, lambda m: None)
    assert rec["product"] == "reflection_probes" and figs == {}
    e16, e64 = (s["error"] for s in rec["settings"])
    assert e64["value"] < e16["value"] and all(s["seconds"] > 0 for s in rec["settings"])
    assert 0.2 < e16["measured_over_estimate"] <= 1.2  # the stated error is of the right size (Sobol: below 1)


# --------------------------------------------------------------------------- GGX under lights
def ggx_f_cos(l, v, alpha, f0):
    """F D V (n.l) for unit l, v (k, 3) about n = +Y (float64, Walter 2007 D, Heitz 2014 G2)."""
    h = l + v
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    a2 = alpha * alpha
    D = a2 / (np.pi * ((h[..., 1] ** 2) * (a2 - 1) + 1) ** 2)
    nl, nv = l[..., 1], v[..., 1]
    lam = lambda x: 0.5 * (np.sqrt(1 + a2 * (1 - x * x) / (x * x)) - 1)  # noqa: E731
    F = f0 + (1 - f0) * (1 - (v * h).sum(-1)) ** 5
    return np.where(nl > 0, F * D / (1 + lam(nv) + lam(nl)) / (4 * nv * nl) * nl, 0.0)


def test_a_point_light_on_a_metal_floor_is_the_exact_brdf_times_inverse_square(tmp_path):
    """A delta light is one deterministic sample: the capture is F D V (n.l) I / r^2 to float32."""
    b = Builder()
    m = b.add_material("steel", base_color=(0.9, 0.9, 0.9), metallic=1.0, roughness=0.4)
    p, f, n = quad_grid([-50, 0, -50], [0, 0, 100], [100, 0, 0])
    b.add_mesh("floor", p, f, normals=n, material=m)
    b.add_light("point", "bulb", intensity=100.0, translation=[0.3, 2.0, -0.2])
    path = b.write(tmp_path / "bulb.gltf")
    n_ = 8
    arrays, _, _ = build(path, size=n_, samples=4, points=[[0.0, 1.0, 0.0]])
    cap = arrays["capture.0"][3, ..., 0].astype(np.float64)
    d = unit_dirs(n_).reshape(6, n_, n_, 3)[3].reshape(-1, 3)
    y = np.array([0.0, 1.0, 0.0]) + (1.0 / -d[:, 1])[:, None] * d  # on the floor y = 0
    to = np.array([0.3, 2.0, -0.2]) - y
    r2 = (to * to).sum(1)
    ref = ggx_f_cos(to / np.sqrt(r2)[:, None], -d, 0.16, 0.9) * 100.0 / r2
    # float32 hit points (embree barycentrics) on the steep side of the lobe: 2.1e-5 measured at most
    np.testing.assert_allclose(cap.reshape(-1), ref, rtol=1e-4)
    assert np.all(arrays["error.0"][3] == 0)  # no random estimator took part


@pytest.mark.parametrize("emitter", ["emissive mesh", "rect light"])
def test_an_emissive_ceiling_on_a_glossy_floor_matches_the_area_quadrature(tmp_path, emitter):
    """Black walls, a metal floor (roughness 0.3, F0 = 1) under a 2 x 2 m, 10-nit emitter at the
    ceiling: the floor shows the GGX direct term alone, int_A F D V (n.l) L_e cos_l / r^2 dA. As an
    emissive mesh: the BRDF-sampled rays that hit it and its own samples, MIS-weighted; as a rect
    light (bake.scene.lighting's Urena sampler; not in the ray tracer): light samples alone."""
    b = Builder()
    black = b.add_material("black", base_color=(0.0,) * 3, specular=0.0)
    metal = b.add_material("metal", base_color=(1.0, 1.0, 1.0), metallic=1.0, roughness=0.3)
    lamp = b.add_material("lamp", base_color=(0.0,) * 3, specular=0.0, emissive=(1.0, 1.0, 1.0), emissive_strength=LE)
    p, f, n = box_faces([-1, 0, -1], [1, 2, 1], inward=True, skip=("+y", "-y"))
    b.add_mesh("walls", p, f, normals=n, material=black)
    p, f, n = quad_grid([-1, 0, -1], [0, 0, 2], [2, 0, 0])
    b.add_mesh("floor", p, f, normals=n, material=metal)
    if emitter == "emissive mesh":
        p, f, n = quad_grid([-1, 2, -1], [2, 0, 0], [0, 0, 2])
        b.add_mesh("ceiling", p, f, normals=n, material=lamp)
    else:
        b.add_light("rect", "panel", intensity=LE, width=2.0, height=2.0, translation=[0.0, 2.0, 0.0],
                    rotation=generate.rotation_towards([0.0, -1.0, 0.0]))
    path = b.write(tmp_path / "glossy.gltf")
    n_ = 8
    arrays, _, _ = build(path, size=n_, samples=256, points=[[0.0, 1.0, 0.0]])
    cap = arrays["capture.0"][3, ..., 0].astype(np.float64)
    err = arrays["error.0"][3, ..., 0].astype(np.float64)
    d = unit_dirs(n_).reshape(6, n_, n_, 3)[3].reshape(-1, 3)
    y = np.array([0.0, 1.0, 0.0]) + (1.0 / -d[:, 1])[:, None] * d
    g = 250  # midpoint rule over the 2 x 2 m ceiling: 8 mm cells against a lobe ~0.2 m wide there
    c = -1 + (np.arange(g) + 0.5) * 2.0 / g
    X, Z = np.meshgrid(c, c, indexing="ij")
    A = np.stack([X.ravel(), np.full(X.size, 2.0), Z.ravel()], -1)
    ref = np.empty(len(y))
    for k in range(len(y)):
        to = A - y[k]
        r2 = (to * to).sum(1)
        l = to / np.sqrt(r2)[:, None]
        cos_l = l[:, 1]  # the ceiling faces -Y: cos at the emitter = l . (0, 1, 0)
        ref[k] = (ggx_f_cos(l, np.broadcast_to(-d[k], l.shape), 0.09, 1.0) * LE * cos_l / r2).sum() * (2.0 / g) ** 2
    assert np.all(np.abs(cap.reshape(-1) - ref) <= 4 * err.reshape(-1) + 2e-3 * ref), (cap.reshape(-1) - ref) / ref
    # measured RMS rel. 2.0 % at 128 samples, 1.2 % at 256, 0.53 % at 1024, 0.18 % at 4096 (the
    # quadrature is good to 2e-5: grid 250 vs 700); with sampler "random" the z-scores have RMS
    # 0.96 (1024) and 0.88 (4096): the stated error is the right size for i.i.d. samples
    # (the rect light, Urena's solid-angle sampler: 0.40 % at 256)
    assert np.sqrt(np.mean((cap.reshape(-1) / ref - 1) ** 2)) < 0.02


def test_with_a_bounce_a_glossy_floor_mirrors_the_lit_walls(tmp_path):
    """Metal floor (roughness 0.3, F0 = 1), white Lambertian walls (albedo 0.8), the 10-nit ceiling,
    bounces = 1: the floor shows int F D V (n.l) L dl over the ceiling (L_e) and over the walls
    (L = 0.8 / pi E_wall, E_wall the ceiling's contour-integral irradiance: bounces - 1 = 0 at the
    walls), both by area quadrature (walls 120^2 cells each, ceiling 200^2: within 0.23 % of 240 /
    400, at the 10 distinct texels of the -Y face's 8-fold symmetry).

    Statistics: the walls' E is estimated with INDIRECT_SAMPLES area samples of the emitter, whose
    variance is unbounded at wall points touching the emitter's edge (the 1/r^2 of area sampling):
    the estimate is unbiased but heavy-tailed (seeds 0-3, Sobol, 256 samples: RMS rel. 5.9, 5.4,
    53, 5.6 % -- seed 2 has one 4x firefly, inside its own stated error; medians 2.4, 2.3, 2.8,
    1.9 %, every texel within 4 stated sigma). So the measures are robust ones."""
    from bake.products.reflection_probes import capture as Cap

    b = Builder()
    white = b.add_material("white", base_color=(0.8,) * 3, metallic=0.0, roughness=1.0, specular=0.0)
    metal = b.add_material("metal", base_color=(1.0, 1.0, 1.0), metallic=1.0, roughness=0.3)
    lamp = b.add_material("lamp", base_color=(0.0,) * 3, specular=0.0, emissive=(1.0, 1.0, 1.0), emissive_strength=LE)
    p, f, n = box_faces([-1, 0, -1], [1, 2, 1], inward=True, skip=("+y", "-y"))
    b.add_mesh("walls", p, f, normals=n, material=white)
    p, f, n = quad_grid([-1, 0, -1], [0, 0, 2], [2, 0, 0])
    b.add_mesh("floor", p, f, normals=n, material=metal)
    p, f, n = quad_grid([-1, 2, -1], [2, 0, 0], [0, 0, 2])
    b.add_mesh("ceiling", p, f, normals=n, material=lamp)
    path = b.write(tmp_path / "mirror.gltf")
    n_ = 8
    arrays, _, _ = build(path, size=n_, samples=256, points=[[0.0, 1.0, 0.0]], bounces=1)
    cap = arrays["capture.0"][3, ..., 0].astype(np.float64).reshape(-1)
    err = arrays["error.0"][3, ..., 0].astype(np.float64).reshape(-1)
    d = unit_dirs(n_).reshape(6, n_, n_, 3)[3].reshape(-1, 3)
    y = np.array([0.0, 1.0, 0.0]) + (1.0 / -d[:, 1])[:, None] * d
    _, first, inverse = np.unique(np.round(np.sort(np.abs(y[:, [0, 2]]), axis=1), 9), axis=0, return_index=True,
                                  return_inverse=True)
    g, gc = 120, 200
    c = -1 + (np.arange(g) + 0.5) * 2.0 / g
    U, W = np.meshgrid(c, c + 1.0, indexing="ij")  # along the wall, and height in [0, 2]
    u, h = U.ravel(), W.ravel()
    Q, NQ = [], []
    for axis, sign in ((0, 1), (0, -1), (2, 1), (2, -1)):
        q = np.zeros((len(u), 3))
        q[:, axis], q[:, 2 - axis], q[:, 1] = sign, u, h
        nrm = np.zeros(3)
        nrm[axis] = -sign  # inward
        Q.append(q)
        NQ.append(np.broadcast_to(nrm, q.shape))
    Q, NQ = np.concatenate(Q), np.concatenate(NQ)
    ceiling = np.array([[-1, 2, -1], [1, 2, -1], [1, 2, 1], [-1, 2, 1]], np.float64)
    Lw = 0.8 / np.pi * lambert_polygon_irradiance(Q, NQ, ceiling, LE)  # the walls' radiance
    c2 = -1 + (np.arange(gc) + 0.5) * 2.0 / gc
    X, Z = np.meshgrid(c2, c2, indexing="ij")
    A = np.stack([X.ravel(), np.full(X.size, 2.0), Z.ravel()], -1)
    ref_u = []
    for k in first:
        to = A - y[k]
        r2 = (to * to).sum(1)
        l = to / np.sqrt(r2)[:, None]
        direct = (ggx_f_cos(l, np.broadcast_to(-d[k], l.shape), 0.09, 1.0) * LE * l[:, 1] / r2).sum() * (2.0 / gc) ** 2
        to = Q - y[k]
        r2 = (to * to).sum(1)
        l = to / np.sqrt(r2)[:, None]
        cos_w = np.maximum(-(l * NQ).sum(1), 0.0)
        wall = (ggx_f_cos(l, np.broadcast_to(-d[k], l.shape), 0.09, 1.0) * Lw * cos_w / r2).sum() * (2.0 / g) ** 2
        ref_u.append((direct, wall))
    ref_u = np.array(ref_u)
    ref = ref_u.sum(1)[inverse.ravel()]
    assert ref_u[:, 1].sum() > 0.25 * ref_u.sum()  # the walls' reflection is a large part of what the floor shows
    rel = cap / ref - 1
    assert np.median(np.abs(rel)) < 0.04
    assert np.mean(np.abs(cap - ref) <= 4 * err + 5e-3 * ref) >= 0.9
    # without the bounce the lobe sees the ceiling alone: the walls' share is missing
    direct = build(path, size=n_, samples=64, points=[[0.0, 1.0, 0.0]])[0]["capture.0"][3, ..., 0].reshape(-1)
    assert np.median(direct / ref_u[:, 0][inverse.ravel()] - 1) == pytest.approx(0.0, abs=0.03)
    assert Cap.INDIRECT_SAMPLES >= 2  # the least that gives the walls' E a standard error


def test_constant_in_constant_out_in_open_space(pebble):
    """A uniform sky and nothing in sight: every texel of the capture and of every mip is the sky's
    radiance (the resample and the normalised GGX lobes keep a constant: float32 rounding only)."""
    env = ingest.load("procedural:uniform:value=2.5,size=16")
    arrays, meta, _ = build(pebble, env, size=8, supersample=2, points=[[0.0, 0.0, 0.0]])
    np.testing.assert_allclose(arrays["capture.0"], 2.5, rtol=1e-6)
    for i in range(len(meta["chain"]["sizes"])):
        np.testing.assert_allclose(arrays[f"level{i}"], 2.5, rtol=2e-5)
    assert float(arrays["error.0"].max()) == 0.0  # nothing was sampled


@pytest.mark.parametrize("bounces", [0, 1, 2])
def test_a_glowing_closed_box_is_the_geometric_series_of_its_albedo(tmp_path, bounces):
    """Every surface of a closed box emits L_e and reflects rho (Lambert): the irradiance anywhere
    is pi L_e from the emission alone, so the radiance after B bounces is exactly
    L_e (1 + rho + ... + rho^(B+1)) everywhere (energy conservation of the emitter, the Lambert
    term and each bounce)."""
    rho, Le = 0.5, 1.0
    b = Builder()
    m = b.add_material("glow", base_color=(rho,) * 3, roughness=1.0, specular=0.0, emissive=(Le,) * 3)
    p, f, n = box_faces([-1, 0, -1], [1, 2, 1], inward=True)
    b.add_mesh("box", p, f, normals=n, material=m)
    path = b.write(tmp_path / "glow.gltf")
    # a generic position: at (0.2, 0.7, -0.3) the column-7 texel centres of +X line up with the
    # edge x = 1, z = -1 (dz / dx = -7 / 8 both), whose hits miss the adjacent emitting face (docs: Limits)
    arrays, _, _ = build(path, size=8, samples=256, points=[[0.137, 0.713, -0.291]], bounces=bounces)
    cap = arrays["capture.0"][..., 0].astype(np.float64)
    want = Le * sum(rho ** k for k in range(bounces + 2))
    om = texel_solid_angle(8, 8)
    mean = float((om * cap).sum() / om.sum())
    # The emitter is sampled by area over the whole box, whose variance is unbounded at points near
    # an edge (the adjacent face's emission sits within r ~ their distance): unbiased but heavy-
    # tailed, so robust measures. Measured (seed 0): sphere mean +0.59 / +0.59 / +0.75 %, median
    # -0.10 / -0.89 / -1.0 % for 0 / 1 / 2 bounces (one texel 6.5x: a firefly next to an edge);
    # seeds 0-2 at 0 bounces: means +0.59 / -0.32 / -0.62 %, 98-99 % of the texels within 20 %.
    assert mean == pytest.approx(want, rel=0.02), (mean, want)
    assert np.median(cap / want - 1) == pytest.approx(0.0, abs=0.02)
    assert np.mean(np.abs(cap / want - 1) < 0.2) > 0.95
