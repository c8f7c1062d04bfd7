"""Sun extraction (bake/ingest/sun.py): energy, direction, hard cases, the CLI's error lines.

Twins (float64 numpy, written from the maths, not from the module):
  * `render`: a lat-long of a smooth sky plus uniform disks, every texel near a disk integrated on
    a 24 x 24 grid (its coverage), solid angles 2 pi / W (cos theta0 - cos theta1);
  * `irradiance`: E(n) = sum over texels max(n.l, 0) L Omega;
  * `removed_light`: what the hole lost, (original - residual) Omega, gives the light's power, its
    vector-irradiance direction and its illuminance, computed again from the two images;
  * `disk_irradiance_quadrature`: a uniform disk's horizon-clipped irradiance by a Fibonacci
    quadrature of the cap, against the closed form the extraction uses;
  * the sky level's weighted median by a brute-force loop over the blocks.
"""

import json
import math

import numpy as np
import pytest

from bake.envmap import EnvMap
from bake.ingest import sun

# Texels of 0.35 degrees (a 1k panorama's) and a sun of 0.5 degrees: resolved over a few texels,
# so its centre is recoverable to a fraction of a texel (a disk wholly inside one texel is only
# known to that texel), and small enough that the pixelated disk and the analytic one agree at the
# terminator (a disk of 2 degrees on 1.4-degree texels differs there by 4 % of the total: the
# texel-centre quadrature of the map itself, not the extraction).
H, W = 512, 1024
SUN_RADIANCE = 2.0e4
SUN_RADIUS = 0.5  # degrees


# ---------------------------------------------------------------------------- twins
def texel_dirs(h, w):
    theta = np.pi * (np.arange(h) + 0.5) / h
    phi = 2.0 * np.pi * ((np.arange(w) + 0.5) / w - 0.5)
    T, P = np.meshgrid(theta, phi, indexing="ij")
    return np.stack([np.sin(T) * np.sin(P), np.cos(T), -np.sin(T) * np.cos(P)], axis=-1)


def texel_omega(h, w):
    t = np.pi * np.arange(h + 1) / h
    return np.repeat(((2.0 * np.pi / w) * (np.cos(t[:-1]) - np.cos(t[1:])))[:, None], w, axis=1)


def unit(elevation, azimuth):
    el, az = math.radians(elevation), math.radians(azimuth)
    return np.array([math.cos(el) * math.sin(az), math.sin(el), -math.cos(el) * math.cos(az)])


def sky_dome(d):
    """A blue gradient over a darker ground (radiance ~0.3 .. 1)."""
    up = np.clip(d[..., 1:2], 0.0, 1.0)
    dome = np.array([0.7, 0.8, 0.95]) + (np.array([0.2, 0.35, 0.8]) - np.array([0.7, 0.8, 0.95])) * np.sqrt(up)
    return np.where(d[..., 1:2] >= 0.0, dome, np.array([0.3, 0.27, 0.24]))


def render(disks, h=H, w=W, sky=sky_dome, sub=16, horizon_clip=False):
    """(h, w, 3) float64: sky + uniform disks [(direction, radius_deg, rgb radiance)], each texel
    within reach of a disk integrated on a sub x sub grid (exact coverage to ~1 / sub^2)."""
    d = texel_dirs(h, w)
    img = sky(d).astype(np.float64)
    o = (np.arange(sub) + 0.5) / sub
    reach = math.hypot(math.pi / h, 2.0 * math.pi / w)
    for c, radius, L in disks:
        cr = math.cos(math.radians(radius))
        near = np.nonzero(d @ c >= math.cos(min(math.radians(radius) + reach, math.pi)))
        rows, cols = near
        th = np.pi * (rows[:, None, None] + o[None, :, None]) / h
        ph = 2.0 * np.pi * ((cols[:, None, None] + o[None, None, :]) / w - 0.5)
        th, ph = np.broadcast_arrays(th, ph)
        sd = np.stack([np.sin(th) * np.sin(ph), np.cos(th), -np.sin(th) * np.cos(ph)], axis=-1)
        inside = sd @ c >= cr
        if horizon_clip:
            inside &= sd[..., 1] >= 0.0
        # sub-sample weights: sin(theta) (the solid-angle density) within the texel
        wt = np.sin(th)
        cover = (inside * wt).sum(axis=(1, 2)) / wt.sum(axis=(1, 2))
        disk_rgb = np.asarray(L, np.float64)
        sky_part = (sky(sd) * (wt * ~inside)[..., None]).sum(axis=(1, 2)) / wt.sum(axis=(1, 2))[:, None]
        img[rows, cols] = sky_part + cover[:, None] * disk_rgb
    return img


def envmap(img):
    return EnvMap("latlong", img[None].astype(np.float32), {})


def irradiance(img, normals):
    """E(n) = sum over the non-zero texels of max(n.l, 0) L Omega."""
    h, w = img.shape[:2]
    lit = np.any(img != 0.0, axis=-1)
    L = np.asarray(img, np.float64)[lit] * texel_omega(h, w)[lit][:, None]
    return np.maximum(normals @ texel_dirs(h, w)[lit].T, 0.0) @ L


def random_normals(n=1000, seed=7):
    v = np.random.default_rng(seed).normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def removed_light(orig, residual, luma=np.array([0.2126, 0.7152, 0.0722])):
    p = (orig.astype(np.float64) - residual.astype(np.float64)) * texel_omega(*orig.shape[:2])[..., None]
    d = texel_dirs(*orig.shape[:2])
    m = np.einsum("hwc,hwk->ck", p, d)
    mY = luma @ m
    direction = mY / np.linalg.norm(mY)
    return {"power": p.sum(axis=(0, 1)), "direction": direction, "illuminance": m @ direction}


def disk_irradiance_quadrature(z, sigma, n=20000):
    """(1 / L) int_disk max(n.l, 0) dl with n at cos(theta) = z from the disk's centre (+Z): a
    Fibonacci lattice on the cap, uniform in cos."""
    k = np.arange(n) + 0.5
    ct = 1.0 - (1.0 - math.cos(sigma)) * k / n
    ph = k * math.pi * (3.0 - math.sqrt(5.0))
    st = np.sqrt(1.0 - ct * ct)
    l = np.stack([st * np.cos(ph), st * np.sin(ph), ct], axis=-1)
    nrm = np.array([math.sqrt(max(0.0, 1.0 - z * z)), 0.0, z])
    return np.maximum(l @ nrm, 0.0).mean() * 2.0 * math.pi * (1.0 - math.cos(sigma))


def angle_deg(a, b):
    return math.degrees(math.acos(min(1.0, float(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b)))))


def light_irradiance(ex, normals):
    return sum((sun.disk_irradiance(L, normals) for L in ex.lights), np.zeros((len(normals), 3)))


def block_irradiance(img, normals, block=8):
    """E(n) of img read as blocks of block x block texels (Omega-weighted means at the blocks'
    Omega-weighted mean directions): for a smooth map only, ~1e-3 relative."""
    h, w = img.shape[:2]
    om = texel_omega(h, w)
    d = texel_dirs(h, w)
    hb, wb = h // block, w // block
    P = (img * om[..., None]).reshape(hb, block, wb, block, 3).sum(axis=(1, 3))
    D = (d * om[..., None]).reshape(hb, block, wb, block, 3).sum(axis=(1, 3))
    D /= np.linalg.norm(D, axis=-1, keepdims=True)
    return np.maximum(normals @ D.reshape(-1, 3).T, 0.0) @ P.reshape(-1, 3)


def assert_energy(img, ex, tol=5e-3, normals=None):
    """residual + lights = original irradiance at 1000 random normals, within tol (relative).

    The difference is exact: the residual differs from the original only where it changed, so
    E_res - E_orig is the texel sum over those texels. The denominator E_orig: the changed texels
    exactly plus the rest (smooth sky) read by blocks (~1e-3 of the denominator: 5e-6 on the ratio)."""
    n = random_normals() if normals is None else normals
    res = ex.residual.data[0].astype(np.float64)
    img = np.asarray(img, np.float32).astype(np.float64)  # what the extraction read (float32)
    changed = np.any(res != img, axis=-1)
    d = texel_dirs(*img.shape[:2])[changed]
    om = texel_omega(*img.shape[:2])[changed]
    cos = np.maximum(n @ d.T, 0.0)
    diff = cos @ ((res[changed] - img[changed]) * om[:, None]) + light_irradiance(ex, n)
    rest = img.copy()
    rest[changed] = 0.0
    e0 = block_irradiance(rest, n) + cos @ (img[changed] * om[:, None])
    rel = np.abs(diff) / np.maximum(e0, 1e-300)
    assert rel.max() <= tol, f"worst {rel.max():.3g} at n = {n[np.argmax(rel.max(axis=1))]}"
    return rel.max()


# ---------------------------------------------------------------------------- twins of the statistics
def test_sky_level_is_the_weighted_median_of_block_means():
    rng = np.random.default_rng(3)
    Y = rng.lognormal(size=(64, 128))
    om = texel_omega(64, 128)[:, 0]
    b = sun.BLOCK
    means, weights = [], []
    for i in range(64 // b):
        for j in range(128 // b):
            o = om[i * b:(i + 1) * b]
            means.append((Y[i * b:(i + 1) * b, j * b:(j + 1) * b] * o[:, None]).sum() / (o.sum() * b))
            weights.append(o.sum() * b)
    order = np.argsort(means)
    cw = np.cumsum(np.asarray(weights)[order])
    want = np.asarray(means)[order][np.argmax(cw >= 0.5 * cw[-1])]
    assert sun.sky_level(Y, om) == pytest.approx(want, rel=1e-12)  # same sums, another order: rounding only


@pytest.mark.parametrize("z", [1.0, 0.6, 0.1, 0.0, -0.01, -0.05])
def test_disk_irradiance_closed_form_matches_quadrature(z):
    sigma = math.radians(3.0)
    light = {"direction": np.array([0.0, 0.0, 1.0]), "angular_radius": sigma, "radiance": np.ones(3)}
    nrm = np.array([[math.sqrt(max(0.0, 1.0 - z * z)), 0.0, z]])
    got = sun.disk_irradiance(light, nrm)[0, 0]
    want = disk_irradiance_quadrature(z, sigma)
    # quadrature error of 2e4 lattice points on a kink (the horizon crossing): ~1e-4 of the disk's E
    assert abs(got - want) <= 2e-4 * math.pi * math.sin(sigma) ** 2


def test_light_statistics_are_what_the_hole_lost():
    c = unit(30.0, 40.0)
    img = render([(c, SUN_RADIUS, SUN_RADIANCE * np.array([1.0, 0.9, 0.8]))])
    ex = sun.extract(envmap(img))
    assert len(ex.lights) == 1
    L = ex.lights[0]
    twin = removed_light(img.astype(np.float32), ex.residual.data[0])
    # float32 storage of the residual: relative rounding 6e-8 of each texel, summed
    assert np.allclose(L["power"], twin["power"], rtol=1e-6)
    assert angle_deg(L["direction"], twin["direction"]) < 1e-4
    assert np.allclose(L["illuminance"], twin["illuminance"], rtol=1e-6)
    # the disk of that illuminance and radius: E = L pi sin^2 sigma
    assert np.allclose(L["radiance"] * math.pi * math.sin(L["angular_radius"]) ** 2, L["illuminance"], rtol=1e-12)
    # the true disk: 0.5 degree; the moment radius with the texels' spread removed within a tenth of
    # a texel (0.035 degree), the map's own spread (the light's radius) within half a texel
    assert abs(math.degrees(L["source_radius"]) - SUN_RADIUS) < 0.035
    assert 0.0 <= math.degrees(L["angular_radius"]) - SUN_RADIUS < 0.18
    doc = ex.as_json(np.array([0.2126, 0.7152, 0.0722]))
    json.dumps(doc, allow_nan=False)
    Ld = doc["lights"][0]
    assert Ld["illuminance_lux"] == pytest.approx(683.0 * float(np.dot([0.2126, 0.7152, 0.0722], L["illuminance"])))
    # the light's power = removed - fill
    assert np.allclose(np.array(Ld["removed_power_rgb"]) - Ld["fill_power_rgb"], Ld["power_rgb"], rtol=1e-9)


# ---------------------------------------------------------------------------- energy and direction
POSITIONS = [  # (elevation, azimuth): the seam is azimuth 180 (+Z), the poles elevation +-90
    (30.0, 40.0), (5.0, -120.0), (60.0, 200.0), (0.0, 180.0), (20.0, 180.0), (-40.0, 179.5), (45.0, -179.6),
    (90.0, 0.0), (-90.0, 0.0), (89.3, 77.0), (-88.8, 250.0), (75.0, 10.0), (-15.0, 95.0), (10.0, 0.0),
]


@pytest.mark.parametrize("elevation,azimuth", POSITIONS)
def test_direction_and_energy_at_every_position(elevation, azimuth):
    c = unit(elevation, azimuth)
    img = render([(c, SUN_RADIUS, SUN_RADIANCE * np.array([1.0, 0.95, 0.85]))])
    ex = sun.extract(envmap(img))
    assert len(ex.lights) == 1, ex.refused
    assert angle_deg(ex.lights[0]["direction"], c) < 0.1
    assert_energy(img, ex)


def test_energy_on_the_procedural_sky():
    from bake import ingest

    env = ingest.load("procedural:sky:size=512")
    ex = sun.extract(env)
    assert len(ex.lights) == 1
    from bake.ingest.procedural import direction_from_angles

    assert angle_deg(ex.lights[0]["direction"], direction_from_angles(35.0, 30.0)) < 0.1
    assert_energy(env.data[0].astype(np.float64), ex)


def test_residual_is_the_original_outside_the_hole():
    c = unit(20.0, -60.0)
    img = render([(c, SUN_RADIUS, SUN_RADIANCE * np.ones(3))]).astype(np.float32)
    ex = sun.extract(envmap(img.astype(np.float64)))
    changed = np.any(ex.residual.data[0] != img, axis=-1)
    d = texel_dirs(H, W)
    hole = math.radians(math.degrees(ex.lights[0]["hole_radius"]))
    assert np.all(d[changed] @ ex.lights[0]["direction"] >= math.cos(hole) - 1e-12)
    assert np.all(ex.residual.data[0] <= img)  # the fill is never brighter than what it replaces
    # and the hole is filled with sky-like values: no texel of it above the brightest ring texel
    ring = (d @ c < math.cos(hole)) & (d @ c > math.cos(2 * hole))
    assert ex.residual.data[0][changed].max() <= img[ring].max() * 1.0001


# ---------------------------------------------------------------------------- hard cases
def test_no_sun_leaves_the_environment_unchanged():
    img = render([])
    ex = sun.extract(envmap(img))
    assert ex.lights == [] and ex.refused == []
    assert np.array_equal(ex.residual.data, envmap(img).data)
    assert sun.sun_matters([{"name": "m", "roughness": [0.1, 0.1], "metal": True}], None)[0] is False


def test_sun_split_by_the_seam():
    c = unit(10.0, 180.0)  # +Z-ish: the lat-long's first and last columns
    img = render([(c, 2.0, SUN_RADIANCE * np.ones(3))])
    cols = np.nonzero(img[..., 0].max(axis=0) > 100.0)[0]
    assert 0 in cols and W - 1 in cols  # really on both sides of the seam
    ex = sun.extract(envmap(img))
    assert len(ex.lights) == 1 and angle_deg(ex.lights[0]["direction"], c) < 0.1
    assert_energy(img, ex)


def test_sun_at_a_pole_covers_every_column_of_the_top_rows():
    c = np.array([0.0, 1.0, 0.0])
    img = render([(c, 2.0, SUN_RADIANCE * np.ones(3))])
    assert (img[0, :, 0] > 100.0).all()
    ex = sun.extract(envmap(img))
    assert len(ex.lights) == 1 and angle_deg(ex.lights[0]["direction"], c) < 0.1
    assert abs(math.degrees(ex.lights[0]["source_radius"]) - 2.0) < 0.035
    assert_energy(img, ex)


def test_sun_partly_below_the_horizon():
    c = unit(0.2, 70.0)  # the disk straddles the horizon; only its upper part is drawn
    img = render([(c, SUN_RADIUS, SUN_RADIANCE * np.ones(3))], horizon_clip=True)
    ex = sun.extract(envmap(img))
    assert len(ex.lights) == 1
    # the light sits at the visible part's centroid: above the horizon, inside the disk
    assert ex.lights[0]["direction"][1] > 0.0 and angle_deg(ex.lights[0]["direction"], c) < SUN_RADIUS
    # the cut disk is not a disk: at normals grazing it the two differ by its shape (a 1.5-degree
    # half-set sun: 2.3 % there, docs/sun.md); a 0.5-degree one stays within the 0.5 %
    assert_energy(img, ex)


def test_two_suns():
    a, b = unit(40.0, 10.0), unit(15.0, -100.0)
    img = render([(a, SUN_RADIUS, SUN_RADIANCE * np.ones(3)), (b, 1.5, 0.6 * SUN_RADIANCE * np.ones(3))])
    ex = sun.extract(envmap(img))
    assert len(ex.lights) == 2
    # brightest first
    assert angle_deg(ex.lights[0]["direction"], a) < 0.1 and angle_deg(ex.lights[1]["direction"], b) < 0.1
    assert_energy(img, ex)


def test_sun_of_one_texel():
    img = render([])
    img[40, 100] += 5.0e5  # one texel, nothing around it
    ex = sun.extract(envmap(img))
    assert len(ex.lights) == 1
    d = texel_dirs(H, W)[40, 100]
    assert angle_deg(ex.lights[0]["direction"], d) < 0.1
    assert_energy(img, ex)


def test_black_sky_with_a_single_texel_light():
    img = np.zeros((H, W, 3))
    img[70, 30] = 1.0e3
    ex = sun.extract(envmap(img))
    assert len(ex.lights) == 1 and not ex.residual.data.any()  # all of it is the light
    n = random_normals()
    e0 = irradiance(img, n)
    e1 = light_irradiance(ex, n)
    lit = e0[:, 0] > 1e-2 * e0[:, 0].max()  # away from the terminator (no sky to compare with there)
    assert np.allclose(e1[lit], e0[lit], rtol=5e-3)


def test_very_large_soft_sun_is_not_extracted_and_says_why():
    c = unit(40.0, 30.0)

    def glow(d):  # a 15-degree Gaussian 500 x the sky
        ang = np.arccos(np.clip(d @ c, -1.0, 1.0))
        return sky_dome(d) + 500.0 * np.exp(-0.5 * (ang / math.radians(15.0)) ** 2)[..., None]

    img = render([], sky=glow)
    ex = sun.extract(envmap(img))
    assert ex.lights == []
    assert ex.refused and "soft" in ex.refused[0]["reason"], ex.refused
    assert np.array_equal(ex.residual.data, envmap(img).data)


def test_very_large_hard_disk_is_not_extracted_and_says_why():
    c = unit(30.0, -30.0)
    img = render([(c, 12.0, 200.0 * np.ones(3))])
    ex = sun.extract(envmap(img))
    assert ex.lights == []
    assert "larger than the compact limit" in ex.refused[0]["reason"]


def test_a_disk_over_few_texels_is_refused_as_not_disk_like():
    """A 2-degree disk on 1.4-degree texels: its texel-centre irradiance at the terminator differs
    from the disk's by ~4 % of the total (above ENERGY_TOL): refused, the map kept as it is."""
    c = unit(30.0, 40.0)
    img = render([(c, 2.0, SUN_RADIANCE * np.ones(3))], h=128, w=256)
    ex = sun.extract(envmap(img))
    assert ex.lights == [] and "not disk-like" in ex.refused[0]["reason"]
    assert np.array_equal(ex.residual.data, envmap(img).data)


def test_a_dim_compact_source_is_not_dominant():
    c = unit(30.0, 60.0)
    img = render([(c, 0.5, 200.0 * np.ones(3))])  # far above the sky, but ~1 % of the power
    ex = sun.extract(envmap(img))
    assert ex.lights == [] and "not dominant" in ex.refused[0]["reason"]


def test_a_cube_input_is_searched_as_a_latlong():
    from bake.resample import resample

    c = unit(25.0, 130.0)
    img = render([(c, SUN_RADIUS, SUN_RADIANCE * np.ones(3))])
    cube = resample(envmap(img), "cube", 192)
    ex = sun.extract(cube)
    assert ex.residual.layout == "latlong" and len(ex.lights) == 1, ex.refused
    # through a resampling (texels of ~0.5 degree): within a fifth of a texel
    assert angle_deg(ex.lights[0]["direction"], c) < 0.1


def test_sun_matters_rule():
    light = {"fraction": 0.4}
    assert sun.sun_matters([{"name": "gold", "roughness": [0.2, 0.2], "metal": True}], light)[0]
    assert not sun.sun_matters([{"name": "plaster", "roughness": [0.3, 0.3], "diffuse_only": True}], light)[0]
    ok, why = sun.sun_matters([{"name": "rough", "roughness": [0.9, 1.0]}], light)
    assert not ok and "rougher" in why


# ---------------------------------------------------------------------------- the command
def run(*args):
    from tests.ingest.test_ingest_cli import run_cli

    return run_cli("sun", *args)


def test_cli_writes_the_json_and_the_residual(tmp_path):
    out, res = tmp_path / "sun.json", tmp_path / "residual.exr"
    code, stdout, err = run("procedural:sky:size=512", str(out), "--residual", str(res))
    assert code == 0, err
    doc = json.loads(out.read_text())
    assert len(doc["lights"]) == 1 and doc["lights"][0]["luminous_efficacy_lm_per_w"] == 683.0
    assert res.exists() and "sun: direction" in stdout


@pytest.mark.parametrize("args,needle", [
    (("procedural:sky:size=64", "{tmp}/x.txt"), "expected .json"),
    (("procedural:sky:size=64", "{tmp}/x.json", "--max-radius", "90"), "--max-radius"),
    (("procedural:sky:size=64", "{tmp}/x.json", "--min-fraction", "2"), "--min-fraction"),
    (("{tmp}/missing.hdr", "{tmp}/x.json"), "does not exist"),
    (("procedural:sky:size=64", "{tmp}/x.json", "--residual", "{tmp}/r.xyz"), "r.xyz"),
])
def test_cli_errors_are_one_line_and_leave_nothing(tmp_path, args, needle):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    code, _, err = run(*args)
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert code != 0 and len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], err
    assert list(tmp_path.iterdir()) == []  # no JSON without its residual, no temporary


# ---------------------------------------------------------------------------- glTF
def test_gltf_sun_is_a_punctual_directional_light_beside_the_ibl(tmp_path):
    from bake.writers.gltf import PUNCTUAL, write_gltf_ibl

    c = unit(35.0, 30.0)
    img = render([(c, SUN_RADIUS, SUN_RADIANCE * np.array([1.0, 0.9, 0.7]))])
    ex = sun.extract(envmap(img))
    light = ex.as_json(np.array([0.2126, 0.7152, 0.0722]))["lights"][0]
    levels = [np.full((6, n, n, 3), 0.5, np.float32) for n in (16, 8, 4, 2, 1)]
    out = tmp_path / "ibl.gltf"
    write_gltf_ibl(out, levels, np.zeros((9, 3)), suns=[light])
    doc = json.loads(out.read_text())
    assert set(doc["extensionsUsed"]) == {"EXT_lights_image_based", PUNCTUAL}
    (L,) = doc["extensions"][PUNCTUAL]["lights"]
    (node,) = doc["nodes"]
    assert doc["scenes"][0]["nodes"] == [0] and node["extensions"][PUNCTUAL]["light"] == 0
    assert L["type"] == "directional" and max(L["color"]) == 1.0 and min(L["color"]) >= 0.0
    # color x intensity = 683 lm/W x E per channel
    assert np.allclose(np.array(L["color"]) * L["intensity"], 683.0 * np.array(light["illuminance_rgb"]), rtol=1e-12)
    # the light shines along the node's -Z: its rotation takes +Z to the direction towards the sun
    x, y, z, w = node["rotation"]
    u = np.array([x, y, z])
    zr = np.array([0.0, 0.0, 1.0])
    zr = zr + 2.0 * np.cross(u, np.cross(u, zr) + w * zr)
    assert angle_deg(zr, light["direction"]) < 1e-6


def test_filament_sun_parameters():
    c = unit(50.0, -20.0)
    img = render([(c, SUN_RADIUS, SUN_RADIANCE * np.array([1.0, 0.8, 0.6]))])
    L = sun.extract(envmap(img)).as_json(np.array([0.2126, 0.7152, 0.0722]))["lights"][0]
    f = L["filament"]
    assert f["type"] == "SUN" and angle_deg(-np.array(f["direction"]), c) < 0.1  # Filament: where the light goes
    assert np.allclose(np.array(f["color"]) * f["intensity"], 683.0 * np.array(L["illuminance_rgb"]), rtol=1e-12)
    assert f["sunAngularRadius"] == pytest.approx(L["source_radius_deg"])
    # the light's JSON (what a chain's meta carries to the engine targets) gives the same parameters
    again = sun.filament_sun(L)
    assert again.keys() == f.keys() and all(np.allclose(again[k], f[k], rtol=1e-12) for k in f if k != "type")


def test_a_config_source_can_extract_its_sun(tmp_path):
    """`sun = "extract"` (schema + graph.load_source): the source's products read the residual; the
    key of the source changes with it."""
    from bake.pipeline import config, graph

    base = {"sources": {"sky": {"input": "procedural:sky:size=512"}},
            "products": {"c": {"type": "convert", "source": "sky", "to": "latlong", "size": 64, "output": "c.exr"}}}
    keep = config.from_dict(base, tmp_path / "c.toml", output_dir=tmp_path / "out")
    base["sources"]["sky"]["sun"] = "extract"
    ext = config.from_dict(base, tmp_path / "c.toml", output_dir=tmp_path / "out")
    nk, ne = graph.build(keep), graph.build(ext)
    assert nk["source:sky"].key != ne["source:sky"].key and nk["c"].key != ne["c"].key
    env_k = graph.load_source(keep, nk["source:sky"])
    env_e = graph.load_source(ext, ne["source:sky"])
    assert len(env_e.meta["sun_lights"]) == 1 and "sun_lights" not in env_k.meta
    assert env_e.data.max() < 1e-3 * env_k.data.max()  # the sun is out of the residual
    base["sources"]["sky"]["sun"] = "remove"
    with pytest.raises(Exception, match="sun"):
        config.from_dict(base, tmp_path / "c.toml", output_dir=tmp_path / "out")
