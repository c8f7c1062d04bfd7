"""The lightmap product end to end (bake/products/lightmap/product.py, build.py): a glTF scene
written by bake.scene.generate -> PRODUCT.build -> lightmap arrays, against closed forms.

Every closed form is evaluated at the sub-samples the bake used (build.texel_samples on the atlas
the product stored: the same rasteriser and unocclude passes on the same charts) and averaged with
their weights, because that mean over the texel's covered area is what a supersampled texel holds.

  open-top box   floor E = pi L F, F the Lambert form factor of the opening (checked against
                 bake.analysis.arealights' polygon form factor and the catalogue value 0.23945 at
                 the centre); 1 % and 4 standard errors at every texel; 1e-3 and 1e4 m scales give
                 the same texels (slow)
  point light    E = I cos / r^2 = I h / d^3 at 1e-3, 1 and 1e4 m (E s^2 the same in texel units)
  plane          a constant environment: E = pi L, and every basis its closed form (bases.py)
  two rooms      nothing reaches the closed room, from the sky, the sun or a bounce; the sun
                 patch on the lit side's wall is sun_lux cos 45 deg
  sphere         seams: stitching closes them and touches no texel outside their footprints
plus the hard cases (degenerate triangles, a mesh xatlas cannot unwrap, no lightmapped node, too
many atlases), the input files that key the product, and determinism (two runs, 1 vs 2 workers).
"""

import json
import math

import numpy as np
import pytest

from bake import ingest, products
from bake.envmap import EnvMap
from bake.errors import ConfigError, InputError
from bake.scene import bases as B
from bake.products.lightmap import build
from bake.products.lightmap.product import check_settings
from bake.scene import generate, gltf, raster, rays
from tests.reference import lightmap_ref as R

P = products.get("lightmap")
SKY = np.array([0.5, 1.0, 2.0])
UP = np.array([0.0, 1.0, 0.0])
Y709 = np.array([0.2126, 0.7152, 0.0722])


def settings(scene, **kw):
    p = {**P.defaults(), "scene": str(scene), "samples": 64, "atlas_size": 64}
    p.update(kw)
    check_settings(p)
    return p


def bake(p, env=None):
    """PRODUCT.build as the graph calls it (its input files in s["files"]); every float array finite."""
    arrays, meta, error = P.build({**p, "files": P.files(p, None)}, env)
    for k, v in arrays.items():
        assert np.isfinite(v).all() if v.dtype.kind == "f" else True, k
    return arrays, meta, error


def subsamples(p, arrays, meta):
    """The TexelSamples (per atlas, after unocclude) of the bake that gave `arrays`."""
    scene = gltf.read(p["scene"])
    V, F, _ = scene.triangles()
    return build.texel_samples(P.load(arrays, meta).atlas(scene), p, rays.Tracer(V, F))


def texel_mean(ts, values):
    """Per-texel weighted mean (H, W) of values given at the sub-samples."""
    return np.bincount(ts.sub_texel, weights=values * ts.sub_weight, minlength=ts.width * ts.height).reshape(ts.height, ts.width)


def uniform_sky():
    return ingest.load("procedural:uniform:value=0.5/1/2:size=32")


# --------------------------------------------------------------------------- open-top box
def _box_floor(scale, tmp_path, supersample=2):
    path = generate.open_box(scale=scale, density=8).write(tmp_path / f"box{scale:g}.glb")
    p = settings(path, samples=8192, atlas_size=32, supersample=supersample)
    arrays, meta, error = bake(p, uniform_sky())
    ts = subsamples(p, arrays, meta)[0]
    opening = np.array([(-0.5, 1, -0.5), (0.5, 1, -0.5), (0.5, 1, 0.5), (-0.5, 1, 0.5)]) * scale
    ff = np.array([R.form_factor_polygon(q, UP, opening) for q in ts.sub_position])
    return arrays, meta, error, ts, texel_mean(ts, ff)


def test_open_top_box_floor_under_a_uniform_sky(tmp_path):
    """E = pi L F at every texel of the floor (81 at 8 texels/m, supersample 2, 8192 samples):
    within 1 % and within 4 of the stated standard errors (the i.i.d. formula, an over-estimate
    for scrambled Sobol points: measured errors are ~1/5 of it)."""
    from bake.analysis.arealights.geometry import polygon_form_factor

    centre = np.zeros(3)
    opening = np.array([(-0.5, 1, -0.5), (0.5, 1, -0.5), (0.5, 1, 0.5), (-0.5, 1, 0.5)], np.float64)
    local = (opening - centre)[:, [0, 2, 1]] * np.array([1.0, -1.0, 1.0])  # frame z = up
    assert abs(abs(polygon_form_factor(local[None])[0]) - R.form_factor_polygon(centre, UP, opening)) < 1e-12
    assert abs(R.form_factor_polygon(centre, UP, opening) - 0.23945) < 1e-5  # generate.open_box's catalogue value

    arrays, meta, error, ts, F = _box_floor(1.0, tmp_path)
    v = arrays["valid.0"]
    assert v.sum() == 81 and (arrays["mesh.0"][v] == 0).all()  # the floor's texels only: walls are not lightmapped
    E = arrays["irradiance.0"][v].astype(np.float64)
    want = math.pi * F[v][:, None] * SKY
    se = arrays["error.irradiance.0"][v].astype(np.float64)
    rel = np.abs(E - want) / want
    assert rel.max() < 0.01, f"max relative error {rel.max():.4f} at texel {np.argmax(rel.max(1))}"
    assert (np.abs(E - want) <= 4 * se).all()
    assert error["values"]["irradiance"]["max"] > 0 and meta["errors"] == error["values"]


def test_open_top_box_corners_at_supersample_1(tmp_path):
    """Supersample 1: each texel is its one (snapped) sample, so the floor's corner texels sit on
    the line where two walls meet. One unocclude pass (build.unocclude) must move them in front of
    both walls: every texel within 1 % and 4 SE of pi L F at its own sample (one pass used to leave
    corner texels at 0 or 4.5x the closed form, crossing the other wall)."""
    arrays, meta, error, ts, F = _box_floor(1.0, tmp_path, supersample=1)
    v = arrays["valid.0"]
    p = ts.position[v]
    assert np.all(np.abs(p[:, [0, 2]]) < 0.5)  # every sample inside the box, none on a wall
    corner = (np.abs(p[:, 0]) > 0.45) & (np.abs(p[:, 2]) > 0.45)
    assert corner.sum() == 4
    E = arrays["irradiance.0"][v].astype(np.float64)
    want = math.pi * F[v][:, None] * SKY
    se = arrays["error.irradiance.0"][v].astype(np.float64)
    rel = np.abs(E - want) / want
    assert rel.max() < 0.01, f"max relative error {rel.max():.4f} at {p[np.argmax(rel.max(1))]}"
    assert (np.abs(E - want) <= 4 * se).all()


@pytest.mark.slow
def test_open_top_box_at_a_millimetre_and_ten_kilometres(tmp_path):
    """The same box at 1e-3 and 1e4 m (texel_density scaled with it): the same atlas, the same
    texels within 1e-5 relative (float32 storage and the scaled geometry's rounding; the random
    numbers are keyed by texel), each within 1 % of its own closed form."""
    ref = _box_floor(1.0, tmp_path)[0]
    for scale in (1e-3, 1e4):
        arrays, meta, _, ts, F = _box_floor(scale, tmp_path)
        v = arrays["valid.0"]
        assert np.array_equal(v, ref["valid.0"])
        E = arrays["irradiance.0"][v].astype(np.float64)
        assert np.allclose(E, ref["irradiance.0"][v], rtol=1e-5, atol=0), scale
        want = math.pi * F[v][:, None] * SKY
        assert (np.abs(E - want) / want).max() < 0.01, scale


# --------------------------------------------------------------------------- point light
@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e4])
def test_point_light_over_a_plane(tmp_path, scale):
    """E = I h / d^3 (inverse square x cosine) for the 100 cd light at height h = scale, averaged
    over each texel's sub-samples: within 1e-6 relative (the light is evaluated at the sample
    point itself, only the shadow ray starts at the pushed origin; float32 storage is 6e-8)."""
    path = generate.point_over_plane(scale=scale, density=4).write(tmp_path / "pt.glb")
    p = settings(path)
    arrays, meta, _ = bake(p)
    ts = subsamples(p, arrays, meta)[0]
    q = ts.sub_position
    I, h = 100.0, scale
    want = texel_mean(ts, I * h / (q[:, 0] ** 2 + (h - q[:, 1]) ** 2 + q[:, 2] ** 2) ** 1.5)
    v = arrays["valid.0"]
    E = arrays["irradiance.0"][v].astype(np.float64)
    assert v.sum() == 17 * 17  # 16 texels per side and the conservative border
    assert np.allclose(E, want[v][:, None], rtol=1e-6, atol=0)
    assert meta["rays"]["occluded"] == int(ts.sub_texel.size)  # one shadow ray per sub-sample


def test_environment_false_leaves_the_lights_alone(tmp_path):
    """environment = false (what the planner writes for scene.lights.environment = false): the
    environment the graph passes lights nothing, so the point light's bake under a bright sky is
    the bake without any environment, texel for texel."""
    path = generate.point_over_plane(scale=1.0, density=4).write(tmp_path / "pt.glb")
    alone, _, _ = bake(settings(path))
    off, meta, _ = bake(settings(path, environment=False), uniform_sky())
    lit, _, _ = bake(settings(path), uniform_sky())
    assert np.array_equal(off["irradiance.0"], alone["irradiance.0"]) and meta["environment"] is False
    assert (lit["irradiance.0"][lit["valid.0"]] > alone["irradiance.0"][alone["valid.0"]]).all()


def test_point_light_texels_agree_across_scales(tmp_path):
    """E s^2 at 1e-3, 1 and 1e4 m: the same texels within 1e-6 (texel units: the charts, the
    sub-samples and the light's geometry all scale together)."""
    got = []
    for scale in (1e-3, 1.0, 1e4):
        path = generate.point_over_plane(scale=scale, density=4).write(tmp_path / f"pt{scale:g}.glb")
        arrays, _, _ = bake(settings(path))
        got.append(arrays["irradiance.0"].astype(np.float64) * scale**2)
    assert np.allclose(got[0], got[1], rtol=1e-6, atol=0) and np.allclose(got[2], got[1], rtol=1e-6, atol=0)


# --------------------------------------------------------------------------- constant environment
def assert_uniform_sky_bases(arrays, v, ahd_rtol=0.01):
    """Every basis of a plane under the uniform SKY, at its valid texels v: E = pi L, hl2 E_k =
    pi L (1 + 1/sqrt3) / 2, sh_l1 linear = pi L and geomerics 7/6 pi L at n, ahd A = D = pi L / 2
    (within `ahd_rtol`: its split keeps more noise than E). Returns the (A, D, h) rows."""
    piL = math.pi * SKY
    assert np.allclose(arrays["irradiance.0"][v], piL, rtol=0.01)
    hl2 = arrays["hl2.0"][v].reshape(-1, 3, 3)
    assert np.allclose(hl2, R.hl2_uniform_sky(math.acos(1 / math.sqrt(3))) * SKY, rtol=0.01)
    L = arrays["sh_l1.0"][v].reshape(-1, 4, 3).astype(np.float64)
    sh = B.SHL1()
    assert np.allclose(sh.reconstruct({"L": L}, UP, "linear"), piL, rtol=0.01)
    assert np.allclose(sh.reconstruct({"L": L}, UP, "geomerics"), 7 / 6 * piL, rtol=0.01)
    ahd = arrays["ahd.0"][v].reshape(-1, 3, 3)
    assert np.allclose(ahd[:, 0], piL / 2, rtol=ahd_rtol) and np.allclose(ahd[:, 1], piL / 2, rtol=ahd_rtol)
    return ahd


def test_constant_environment_over_a_plane_every_basis(tmp_path):
    """A plane under a uniform environment L (nothing occludes it): E = pi L at every texel, and
    each basis its closed form (bases.py, tests/products/test_lightmap_bases.py): hl2 E_k =
    pi L (1 + 1/sqrt3) / 2; sh_l1 linear = pi L, geomerics 7/6 pi L at n; ahd A = D = pi L / 2,
    h = n; ao = sky visibility = 1, bent normal = n. 1024 samples: within 1 % (measured 0.5 %)."""
    path = generate.plane(density=8).write(tmp_path / "plane.glb")
    p = settings(path, samples=1024, bases=list(B.BASES), occlusion=["ao", "bent_normal", "sky_visibility"])
    arrays, meta, error = bake(p, uniform_sky())
    v = arrays["valid.0"]
    ahd = assert_uniform_sky_bases(arrays, v)
    assert np.allclose(ahd[:, 2], [0.0, 0.0, 1.0], atol=0.01)
    assert np.allclose(np.linalg.norm(arrays["ahd.0"][..., 6:9][v], axis=-1), 1.0, atol=1e-6)  # renormalised
    occ = arrays["occlusion.0"][v]
    assert meta["occlusion_channels"] == ["ao", "bent_normal.X", "bent_normal.Y", "bent_normal.Z", "sky_visibility"]
    assert np.array_equal(occ[:, 0], np.ones(len(occ))) and np.array_equal(occ[:, 4], np.ones(len(occ)))
    assert np.allclose(occ[:, 1:4], UP, atol=0.01)
    assert set(error["values"]) == {*B.BASES, "ahd_h_angle", "occlusion_ao", "occlusion_bent_normal",
                                    "occlusion_sky_visibility"}
    # padding: texels beside the chart hold their neighbours' values (dilated), not zero
    filled = (arrays["irradiance.0"][..., 1] > 0) & ~v
    assert filled.sum() > 0 and np.allclose(arrays["irradiance.0"][filled], math.pi * SKY, rtol=0.01)


# --------------------------------------------------------------------------- leaks
@pytest.mark.parametrize("bounces", [0, 1])
def test_two_rooms_do_not_leak(tmp_path, bounces):
    """bake.scene.generate.two_rooms at 8 texels/m (the shared wall one texel, 1/8 m, thick) under
    procedural:sky and a 1e5 lux sun: every texel of the closed room (its floor, ceiling, walls
    and its face of the shared wall) is exactly 0 -- nothing from the sky, the sun or a bounce --
    which is <= 1 % of the lit room's at every texel; the sun patch on the lit face of the wall
    (y in [0.5 + t/2, 1.5 + t/2], |z| <= 0.5) reads sun_lux / sqrt 2 (+ the sky, < 1e-4 of it)."""
    path = generate.two_rooms(density=8).write(tmp_path / "rooms.glb")
    p = settings(path, atlas_size=256, bounces=bounces, format="rgba32f")
    arrays, meta, _ = bake(p, ingest.load("procedural:sky:size=64"))
    names = [m["name"] for m in meta["charts"]]
    scene = gltf.read(path)
    index = {m.name: i for i, m in enumerate(scene.meshes)}
    assert set(names) == set(index)
    v, mesh, pos = arrays["valid.0"], arrays["mesh.0"], arrays["position.0"]
    lum = arrays["irradiance.0"].astype(np.float64) @ Y709
    t = 1.0 / 8
    dark = v & np.isin(mesh, [index["b_floor"], index["b_ceiling"], index["b_walls"]])
    wall = v & (mesh == index["wall"])
    inside = (pos[..., 1] > 1e-6) & (pos[..., 1] < 2.5 - 1e-6) & (np.abs(pos[..., 2]) < 1.5 - 1e-6)
    dark |= wall & inside & (pos[..., 0] > 0)
    lit = v & np.isin(mesh, [index["a_floor"], index["a_ceiling"], index["a_walls"]])
    lit |= wall & inside & (pos[..., 0] < 0)
    assert dark.sum() > 2500 and lit.sum() > 2500
    assert lum[dark].max() == 0.0
    assert lum[dark].max() <= 0.01 * lum[lit].min(initial=np.inf, where=lum[lit] > 0)
    # the sun patch, texels whose whole footprint lies inside it (half a texel from its edges)
    patch = wall & (pos[..., 0] < 0) & (np.abs(pos[..., 2]) < 0.5 - t) & (pos[..., 1] > 0.5 + 1.5 * t) & (pos[..., 1] < 1.5 - 0.5 * t)
    assert patch.sum() >= 25  # the 1 m patch at 8 texels/m, less a texel at its borders: ~6 x 5
    assert np.allclose(lum[patch], 1e5 / math.sqrt(2), rtol=1e-3)
    if bounces:
        assert lum[v & (mesh == index["a_floor"])].mean() > 100.0  # the sunlit wall lights room A's floor


# --------------------------------------------------------------------------- seams
def faceted_irradiance(n, ng, radiance_of_row, rows, rule=(24, 48)):
    """int_{w.n > 0, w.n_g > 0} L(w) (n . w) dw per point (float64 quadrature twin of what the
    integrator estimates on a faceted surface: lighting.py cuts the hemisphere of the shading
    normal n at the facet's n_g), L(w) = radiance_of_row[row of w in a lat-long of `rows` rows]."""
    from bake.brdf.sampling import orthonormal_basis

    d, w = R.hemisphere_rule(*rule)
    t, b = orthonormal_basis(n)
    out = np.zeros(len(n))
    for k in range(0, len(n), 512):
        sl = slice(k, k + 512)
        W = d[None, :, 0:1] * t[sl, None] + d[None, :, 1:2] * b[sl, None] + d[None, :, 2:3] * n[sl, None]
        row = np.clip(np.floor(np.arccos(np.clip(W[..., 1], -1, 1)) / np.pi * rows).astype(int), 0, rows - 1)
        above = (W * ng[sl, None]).sum(-1) > 0
        out[sl] = (w * radiance_of_row[row] * d[:, 2] * above).sum(-1)
    return out


def test_sphere_seams_are_stitched(tmp_path, monkeypatch):
    """A lightmapped UV sphere (xatlas cuts it into charts) under L = a + b cos(theta): the
    bilinear step across every seam (raster.seam_steps) is >= 10x smaller than in the same bake
    without stitching, and the texels outside the seams' footprints are bit-identical to it and
    within 4 standard errors and 3 % (512 samples: the stated SE is 1.7 %) of the faceted
    surface's irradiance (faceted_irradiance: the smooth sphere's pi a + 2 pi b n_y / 3 is 1.7 %
    off at 24 segments, because the facets cut the hemisphere up to 7.5 deg from n)."""
    b = generate.Builder()
    p_, f_, n_ = generate.uv_sphere([0.0, 0.0, 0.0], 0.5, 24, 12)
    b.add_mesh("ball", p_, f_, normals=n_, material=generate._grey(b), flags={"lightmapped": True, "texel_density": 12.0})
    path = b.write(tmp_path / "ball.glb")
    H = 32
    edges = np.cos(np.pi * np.arange(H + 1) / H)
    a0, b0 = 1.0, 0.8
    Lrow = a0 + b0 * 0.5 * (edges[:-1] + edges[1:])  # the exact mean of a + b cos(theta) over each row
    env = EnvMap("latlong", np.broadcast_to(Lrow[None, :, None, None], (1, H, 2 * H, 3)).astype(np.float32))
    p = settings(path, samples=512)
    arrays, meta, _ = bake(p, env)
    ts = subsamples(p, arrays, meta)[0]
    scene = gltf.read(path)
    seams = raster.find_seams(P.load(arrays, meta).atlas(scene).charts_in(0), max_angle=build.SEAM_MAX_ANGLE)
    assert len(seams) > 10 and meta["atlases"][0]["seams"] == len(seams)
    stitched = raster.seam_steps(arrays["irradiance.0"], seams)
    monkeypatch.setattr(raster, "stitch", lambda values, *a, **k: np.array(values, dtype=np.float64))
    plain, _, _ = bake(p, env)
    unstitched = raster.seam_steps(plain["irradiance.0"], seams)
    assert stitched.max() * 10 <= unstitched.max() and np.median(stitched) * 10 <= np.median(unstitched)
    xa, ya, xb, yb = raster.seam_points(seams, ts.width, ts.height)
    taps = np.concatenate([raster.bilinear_taps(x, y, ts.width, ts.height)[0].ravel() for x, y in ((xa, ya), (xb, yb))])
    free = np.ones(ts.width * ts.height, bool)
    free[taps] = False
    free = free.reshape(ts.height, ts.width) & arrays["valid.0"]
    assert free.sum() > 200
    assert np.array_equal(arrays["irradiance.0"][free], plain["irradiance.0"][free])
    ng = ts.geometric_normal.reshape(-1, 3)[ts.sub_texel]
    want = texel_mean(ts, faceted_irradiance(ts.sub_normal, ng, Lrow, H))[free]
    E = arrays["irradiance.0"][free][:, 0].astype(np.float64)
    se = arrays["error.irradiance.0"][free][:, 0]
    assert (np.abs(E - want) <= 4 * se).all() and (np.abs(E - want) <= 0.03 * want).all()


# --------------------------------------------------------------------------- hard cases
def test_degenerate_triangles_are_harmless(tmp_path):
    """A quad plus zero-area triangles (a repeated vertex, three collinear vertices): the bake
    skips them (xatlas ignores them, the rasteriser and embree too) and the quad's texels read
    pi L under a uniform sky, all finite."""
    b = generate.Builder()
    pos = np.array([[-0.5, 0, -0.5], [-0.5, 0, 0.5], [0.5, 0, 0.5], [0.5, 0, -0.5], [0.0, 0, 0.0], [0.25, 0, 0.25]])
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 0, 2], [0, 4, 2], [4, 5, 4]])  # (0, 1, 2) x (0, 2, 3) face +Y
    b.add_mesh("quad", pos, faces, normals=np.tile(UP, (6, 1)), material=generate._grey(b),
               flags={"lightmapped": True, "texel_density": 8.0})
    path = b.write(tmp_path / "degenerate.glb")
    assert gltf.degenerate_triangles(gltf.read(path).meshes[0].positions, faces).sum() == 3
    p = settings(path, samples=256, bases=list(B.BASES))
    arrays, meta, _ = bake(p, uniform_sky())
    v = arrays["valid.0"]
    assert v.sum() >= 64
    assert np.allclose(arrays["irradiance.0"][v], math.pi * SKY, rtol=0.01)
    written = P.write(str(tmp_path / "out.exr"), arrays, meta, {})
    copy = gltf.read(tmp_path / "out.glb")  # the copy keeps the faces, degenerate ones included
    assert str(tmp_path / "out.glb") in written and len(copy.meshes[0].indices) == len(faces)


def test_a_lightmapped_mesh_without_area_is_refused(tmp_path):
    b = generate.Builder()
    pos = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])  # collinear: the one triangle has no area
    b.add_mesh("line", pos, np.array([[0, 1, 2]]), normals=np.tile(UP, (3, 1)), material=generate._grey(b),
               flags={"lightmapped": True})
    with pytest.raises(InputError, match="no area"):
        bake(settings(b.write(tmp_path / "line.glb")))


def test_a_mesh_xatlas_cannot_unwrap(tmp_path):
    """xatlas timing out on a mesh without TEXCOORD_1 is one InputError naming the mesh and the
    fix; with a TEXCOORD_1 the mesh falls back to it (its own atlas, source uv1)."""
    path = generate.plane(density=8).write(tmp_path / "plane.glb")
    with pytest.raises(InputError, match=r"plane.*timed out.*TEXCOORD_1"):
        bake(settings(path, unwrap_timeout=1e-3), uniform_sky())
    path = generate.plane(density=8, uv1=True).write(tmp_path / "plane_uv1.glb")
    arrays, meta, _ = bake(settings(path, unwrap_timeout=1e-3, atlas_size=16), uniform_sky())
    assert meta["fallbacks"][0][0] == "plane" and "timed out" in meta["fallbacks"][0][1]
    assert [c["source"] for c in meta["charts"]] == ["uv1"]
    assert arrays["valid.0"].sum() == 16 * 16  # its UVs span the whole atlas
    assert np.allclose(arrays["irradiance.0"][arrays["valid.0"]], math.pi * SKY, rtol=0.02)


def test_non_manifold_book_is_baked_without_nan(tmp_path):
    """Three quads on one spine edge with shared vertex indices (two floor pages at y = 0 facing
    +Y, one page standing up facing +X): the spine belongs to three quads, a non-manifold edge.
    xatlas charts it, every sampled texel is finite, and no texel exceeds the unoccluded pi L
    (energy never created; 5 %: the noise of 128 samples)."""
    b = generate.Builder()
    pos = np.array([[0, 0, -0.5], [0, 0, 0.5],  # the spine
                    [0.5, 0, 0.5], [0.5, 0, -0.5], [-0.5, 0, 0.5], [-0.5, 0, -0.5], [0, 0.25, 0.5], [0, 0.25, -0.5]])
    faces = np.array([[0, 1, 2], [0, 2, 3],  # +X page, facing +Y
                      [0, 4, 1], [0, 5, 4],  # -X page, facing +Y
                      [0, 6, 1], [0, 7, 6]])  # the standing page, facing +X
    ng = np.cross(pos[faces[:, 1]] - pos[faces[:, 0]], pos[faces[:, 2]] - pos[faces[:, 0]])
    assert (ng[:4, 1] > 0).all() and (ng[4:, 0] > 0).all()  # the orientations the docstring says
    b.add_mesh("book", pos, faces, material=generate._grey(b), flags={"lightmapped": True, "texel_density": 16.0})
    p = settings(b.write(tmp_path / "book.glb"), samples=128, atlas_size=64)
    arrays, meta, _ = bake(p, uniform_sky())
    v = arrays["valid.0"]
    assert v.sum() > 0 and np.isfinite(arrays["irradiance.0"][v]).all()
    assert (arrays["irradiance.0"][v] <= math.pi * SKY * 1.05).all()


def test_overlapping_given_uvs_are_counted_and_finite(tmp_path):
    """A mesh whose own TEXCOORD_1 maps two quads onto the same texels (xatlas made to fail, so
    the given UVs are used as they are): the overlap is counted in the metadata, the texels are
    finite and hold one of the two surfaces' irradiance (both read pi L here)."""
    b = generate.Builder()
    q = np.array([[-0.5, 0, -0.5], [-0.5, 0, 0.5], [0.5, 0, 0.5], [0.5, 0, -0.5]])
    pos = np.concatenate([q, q + [2.0, 0, 0]])
    faces = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    uv = np.array([[0, 0], [0, 1], [1, 1], [1, 0]] * 2, float)
    b.add_mesh("twice", pos, faces, normals=np.tile(UP, (8, 1)), uv1=uv, material=generate._grey(b),
               flags={"lightmapped": True, "texel_density": 8.0})
    p = settings(b.write(tmp_path / "twice.glb"), samples=64, atlas_size=16, unwrap_timeout=1e-3)
    arrays, meta, _ = bake(p, uniform_sky())
    assert [c["source"] for c in meta["charts"]] == ["uv1"]
    assert meta["atlases"][0]["overlapping_texels"] > 0
    v = arrays["valid.0"]
    assert np.allclose(arrays["irradiance.0"][v], math.pi * SKY, rtol=0.05)


def test_more_atlases_than_allowed_is_refused(tmp_path):
    """A mesh on its TEXCOORD_1 (max_chart_faces below its faces) and one xatlas packs: two
    atlases, refused at atlases = 1 naming the setting; accepted at 2."""
    b = generate.Builder()
    g = generate._grey(b)
    p_, f_, n_ = generate.quad_grid([-0.5, 0, -0.5], [0, 0, 1.0], [1.0, 0, 0], 3, 3)
    b.add_mesh("big", p_, f_, normals=n_, uv1=(p_[:, [2, 0]] + 0.5), material=g, flags={"lightmapped": True})
    p_, f_, n_ = generate.quad_grid([2.0, 0, -0.5], [0, 0, 1.0], [1.0, 0, 0])
    b.add_mesh("small", p_, f_, normals=n_, material=g, flags={"lightmapped": True})
    path = b.write(tmp_path / "two.glb")
    with pytest.raises(ConfigError, match="atlases"):
        bake(settings(path, max_chart_faces=4, texel_density=8.0, atlas_size=16))
    arrays, meta, _ = bake(settings(path, max_chart_faces=4, texel_density=8.0, atlas_size=16, atlases=2))
    assert meta["atlas_count"] == 2 and "irradiance.1" in arrays
    assert sorted(m["name"] for m in meta["meshes"]) == ["big", "small"]


def test_no_lightmapped_node_is_refused(tmp_path):
    b = generate.Builder()
    p_, f_, n_ = generate.quad_grid([-0.5, 0, -0.5], [0, 0, 1.0], [1.0, 0, 0])
    b.add_mesh("floor", p_, f_, normals=n_, material=generate._grey(b))
    path = b.write(tmp_path / "unlit.glb")
    with pytest.raises(InputError, match="no lightmapped node"):
        bake(settings(path))


def test_settings_are_checked():
    for key, value in (("samples", 1), ("supersample", 0), ("bases", ["sh2"]), ("bases", []),
                       ("occlusion", ["ao", "ao"]), ("texel_density", float("nan")), ("scene", "x.obj"),
                       ("ao_distance", -1.0), ("atlas_size", 4)):
        with pytest.raises(ConfigError, match="--" + key.replace("_", "-")):
            settings("s.glb", **{key: value}) if key != "scene" else settings(value)


# --------------------------------------------------------------------------- inputs and outputs
def test_input_files_key_the_product(tmp_path):
    """files(): the scene, its external buffer and its sidecar (the one beside it by name, or the
    one given), resolved against the config's folder."""
    path = generate.plane().write(tmp_path / "p.gltf", embed=False)
    p = settings(path)
    assert P.files(p, None) == [str(path), str(tmp_path / "p.bin")]
    (tmp_path / "p.bake.toml").write_text('[nodes."plane"]\nlightmapped = true\n')
    assert P.files(p, None)[-1] == str(tmp_path / "p.bake.toml")

    class Cfg:
        base_dir = tmp_path
        output_dir = tmp_path / "out"

    (tmp_path / "side.toml").write_text("")
    p = settings("p.gltf", sidecar="side.toml")
    assert P.files(p, Cfg) == [str(tmp_path / "p.gltf"), str(tmp_path / "p.bin"), str(tmp_path / "side.toml")]
    P.validate({**p, "output": "x.exr"}, "products.lm", "c.toml", Cfg)
    with pytest.raises(ConfigError, match="is the input"):
        P.validate({**p, "output": "../p.exr"}, "products.lm", "c.toml", Cfg)  # its copy p.gltf is the scene


def test_planned_files_are_written(tmp_path):
    """write() creates exactly planned_files(), for .exr, .json, .ktx2 and .dds outputs (the
    occlusion channels and the glTF copy included)."""
    path = generate.plane(density=4).write(tmp_path / "plane.gltf", embed=False)
    for out, kw in (("a.exr", {"occlusion": ["ao"]}), ("b.json", {"bases": ["irradiance", "hl2"]}),
                    ("c.ktx2", {"bases": ["sh_l1"], "gltf_copy": False}),
                    ("d.ktx2", {"occlusion": ["ao", "bent_normal", "sky_visibility"]}),
                    ("e.dds", {"bases": ["hl2"], "occlusion": ["sky_visibility"], "gltf_copy": False})):
        p = settings(path, samples=8, **kw)
        arrays, meta, _ = bake(p, uniform_sky())
        target = tmp_path / "out" / out
        target.parent.mkdir(exist_ok=True)
        written = P.write(str(target), arrays, meta, {})
        assert sorted(written) == sorted(P.planned_files(str(target), p))
        assert all((tmp_path / "out" / f).is_file() for f in written)
    import OpenImageIO as oiio

    occ = oiio.ImageBuf(str(tmp_path / "out" / "a.occlusion.0.exr"))
    assert tuple(occ.spec().channelnames) == ("ao",) and occ.spec().format == oiio.HALF
    doc = json.loads((tmp_path / "out" / "d.json").read_text())
    assert doc["occlusion"]["files"] == [["d.ao.0.ktx2", "d.bent_normal.0.ktx2", "d.sky_visibility.0.ktx2"]]
    copy = (tmp_path / "out" / "d.gltf").read_text()
    assert "d.bent_normal.0.ktx2" in copy  # the glTF copy references the occlusion textures


# --------------------------------------------------------------------------- determinism
def test_two_runs_and_one_or_two_workers_are_bit_identical(tmp_path, monkeypatch):
    """Every array of a bake with an environment, a point light, occlusion and a bounce: equal
    bytes across two runs and across BAKE_THREADS = 1 and 2 (TracerPool workers)."""
    path = generate.point_over_plane(density=4, size=2.0).write(tmp_path / "pt.glb")
    p = settings(path, samples=16, bases=["irradiance", "ahd"], occlusion=["ao", "bent_normal"], bounces=1,
                 ao_distance=0.5)
    env = ingest.load("procedural:sky:size=32")
    monkeypatch.setenv("BAKE_THREADS", "1")
    one, m1, e1 = bake(p, env)
    again, _, _ = bake(p, env)
    monkeypatch.setenv("BAKE_THREADS", "2")
    two, m2, e2 = bake(p, env)
    for k in one:
        assert one[k].tobytes() == again[k].tobytes() == two[k].tobytes(), k
    m1.pop("seconds"), m2.pop("seconds")
    assert m1 == m2 and e1 == e2


# --------------------------------------------------------------------------- denoising
def test_denoise_without_pyoidn_is_one_clean_error(tmp_path, monkeypatch):
    """denoise = true without the optional extra: one ConfigError naming the option and the extra
    to install, raised by the settings check (before any work); denoise = false never imports it."""
    import sys

    path = generate.plane(density=4).write(tmp_path / "plane.glb")
    monkeypatch.setitem(sys.modules, "pyoidn", None)  # import pyoidn -> ImportError
    check_settings(settings(path))
    with pytest.raises(ConfigError) as e:
        check_settings(settings(path, denoise=True))
    line = str(e.value)
    assert "\n" not in line and line.startswith("denoise: ") and "pip install 'bake[denoise]'" in line
    with pytest.raises(ConfigError, match="expected true or false"):
        check_settings(settings(path, denoise="yes"))


def _box_rms(tmp_path, samples, denoise):
    """RMS and mean of the relative error of E against pi L F over the covered floor texels of an
    open box at 32 texels/m (1089 texels), supersample 2."""
    path = generate.open_box(density=32).write(tmp_path / "box32.glb")
    p = settings(path, samples=samples, denoise=denoise)
    arrays, meta, _ = bake(p, uniform_sky())
    ts = subsamples(p, arrays, meta)[0]
    opening = np.array([(-0.5, 1, -0.5), (0.5, 1, -0.5), (0.5, 1, 0.5), (-0.5, 1, 0.5)])
    F = texel_mean(ts, np.array([R.form_factor_polygon(q, UP, opening) for q in ts.sub_position]))
    v = arrays["valid.0"] & (arrays["coverage.0"] > 0)
    rel = arrays["irradiance.0"][v].astype(np.float64) / (math.pi * F[v][:, None] * SKY) - 1.0
    return float(np.sqrt(np.mean(rel ** 2))), float(rel.mean()), arrays, meta


def test_denoised_open_box_floor_is_closer_to_the_closed_form(tmp_path):
    """OIDN's lightmap filter at 64 samples: the RMS relative error of E against pi L F at least
    halves (measured 12.6 % -> 2.5 %), the mean error (the bias the filter may add) stays within
    1 % (measured +0.08 %), and texels beyond the padding stay empty."""
    pytest.importorskip("pyoidn")
    rms0, _, plain, _ = _box_rms(tmp_path, 64, False)
    rms1, bias1, arrays, meta = _box_rms(tmp_path, 64, True)
    assert rms1 < 0.5 * rms0, (rms0, rms1)
    assert abs(bias1) < 0.01, bias1
    empty = (arrays["irradiance.0"] == 0).all(axis=-1)
    assert np.array_equal(empty, (plain["irradiance.0"] == 0).all(axis=-1))  # the same texels filled
    assert meta["denoise"]["filter"].startswith("Open Image Denoise RTLightmap")
    assert np.array_equal(arrays["error.irradiance.0"], plain["error.irradiance.0"])  # the MC errors, as stated


def test_denoise_every_basis_closed_forms_and_bit_identical(tmp_path, monkeypatch):
    """A plane under a uniform sky, every basis denoised (sh_l1's L1 in directional mode): each
    basis its closed form within 1 % at 256 samples (measured 0.5 %: the filter's residual on a
    constant image; without it 1024 samples reach 1 %), ahd's A and D within 3 % (below); two runs and 1 or 2 threads (BAKE_THREADS, OIDN's
    numThreads) give the same bytes."""
    pytest.importorskip("pyoidn")
    path = generate.plane(density=8).write(tmp_path / "plane.glb")
    p = settings(path, samples=256, bases=list(B.BASES), denoise=True)
    monkeypatch.setenv("BAKE_THREADS", "1")
    arrays, meta, _ = bake(p, uniform_sky())
    again, _, _ = bake(p, uniform_sky())
    monkeypatch.setenv("BAKE_THREADS", "2")
    two, m2, _ = bake(p, uniform_sky())
    for k in arrays:
        assert arrays[k].tobytes() == again[k].tobytes() == two[k].tobytes(), k
    meta.pop("seconds"), m2.pop("seconds")
    assert meta == m2 and meta["denoise"]["images"] == 1 + 3 + 4 + 1  # E, hl2 E_k, sh_l1 L00 + 3 L1m, ahd E(n)
    v = arrays["valid.0"]
    # A and D are scaled, not filtered: their split keeps the Monte Carlo noise of 256 samples
    # (measured 2.2 % max without denoising, 2.2 % with): 3 %
    ahd = assert_uniform_sky_bases(arrays, v, ahd_rtol=0.03)
    # ahd is scaled to its denoised E(n) = A + D h_z, the same image as the irradiance basis's
    # (the fit's constraint makes them equal before denoising): equal after, to float32 rounding
    En = ahd[:, 0] + ahd[:, 1] * ahd[:, 2, 2:3]
    assert np.allclose(En, arrays["irradiance.0"][v], rtol=1e-5, atol=0)


def test_denoise_keeps_ahd_signs_and_sh_ratios():
    """build.denoise_values on a noisy 24 x 24 chart: ahd's negative D (a least-squares value the
    HDR mode would clamp to 0) stays negative, scaled with A so that A + D h_z is the denoised E
    (1e-6: float64 arithmetic on float32 filter output); sh_l1's L1m / (sqrt3 L00) stays in
    [-1, 1] and its sign is kept where the input's mean has one; an image without light stays 0."""
    from types import SimpleNamespace

    pytest.importorskip("pyoidn")
    rng = np.random.default_rng(5)
    H = W_ = 32
    valid = np.zeros((H, W_), bool)
    valid[4:28, 4:28] = True
    ts = SimpleNamespace(height=H, width=W_, valid=valid)
    N = int(valid.sum())
    noise = lambda: 1.0 + 0.2 * rng.standard_normal((N, 3))  # noqa: E731
    A, D = 1.0 * noise(), -0.2 * noise()
    h = np.tile([0.0, 0.0, 1.0], (N, 1))
    den = build.Denoiser(1)
    out = build.denoise_values("ahd", np.concatenate([A, D, h], axis=1), ts, den)
    assert (out[:, 3:6] < 0).all() and np.array_equal(out[:, 6:9], h)
    E = A + D
    (Ed,) = den.run([np.zeros((H, W_, 3))])  # no light: kept (the filter alone makes up to 2e-3)
    assert not Ed.any()
    g = out[:, 0:3] / A
    assert np.allclose(out[:, 3:6] / D, g, rtol=1e-6) and np.std(g * E) < 0.5 * np.std(E)  # E itself denoised
    L00 = 2.0 * noise()
    L1 = np.stack([0.5 * L00 * s * noise() for s in (1.0, -1.0, 0.3)], axis=1)  # |L1m| < sqrt3 L00
    vals = np.concatenate([L00, L1.reshape(N, 9)], axis=1)
    sh = build.denoise_values("sh_l1", vals, ts, den)
    r = sh[:, 3:].reshape(N, 3, 3) / (math.sqrt(3.0) * sh[:, None, 0:3])
    assert np.abs(r).max() <= 1.0 + 1e-6
    assert (r[:, 0] > 0).all() and (r[:, 1] < 0).all()
