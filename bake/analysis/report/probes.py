"""Probe-volume sweep: rays per probe through the whole bake (bake.products.probes.build.bake), the
irradiance a shader reads from the volume (bake.products.probes.shade.evaluate: SH L2, trilinear x
validity x Chebyshev visibility) at random points against an independent brute-force reference,
the volume's size in memory, and on the two-room scene the error and the leak of each remedy.

Scenes (the lighting is the scene's own; the report's environments are not used):

  plane       a 200 m grey plane under a uniform sky of SKY nits, no bounce, probes in the box
              [-2, 0, -2]..[2, 2, 2] at 0.5 m (its bottom layer exactly on the plane: relocated).
              Points uniform in [-1.5, 0.1, -1.5]..[1.5, 1.9, 1.5] with uniform random normals.
  sphere_on_plane  bake.scene.generate.sphere_on_plane (a 0.5 m sphere resting on an 8 m plane)
              under the sky, the same box and spacing; points outside the sphere: contact
              occlusion that a 0.5 m grid interpolates.
  two_rooms   bake.scene.generate.two_rooms (a skylight in room A, room B closed, the wall between
              them 3 cm thick) under the same sky and a SUN_LUX lux delta sun, probes at 0.5 m in
              the box BETWEEN: layers 0.25 m on either side of the wall (trilinear weights reach
              across it), layers on the floor, ceiling and end walls. Points uniform in room A's
              and room B's air, random normals.

Reference (independent of bake.scene.lighting; float64 numpy with embree visibility only):
    E(x, n) = E_sun max(n . l, 0) V(x, l) + pi L_sky (1/M) sum_m V(x, w_m),
w_m cosine-distributed about n (Malley's method from numpy's generator), V an occlusion ray
through bake.scene.rays.Tracer; REFERENCE_SAMPLES directions per point (its own relative standard
error is ~sqrt((1 - F) / (F M)), F the sky fraction: 2 % at F = 0.5, M = 2048; its RMS over mean
E is stated per record). The plane's reference is checked against its closed form
pi L (1 + n_y) / 2 (the upper hemisphere seen by a tilted normal): the record's reference_check.

Per setting (rays per probe and estimator):
  value        RMSE of E over the lit points (two_rooms: room A's points the sun does not reach;
               `sunlit` the same over those it does) relative to their mean reference E,
               sqrt(mean (E - E_ref)^2) / mean E_ref (random normals face away from the light as
               often as toward it: a per-point relative error would divide by E ~ 0); mean_abs
               and bias likewise
  sh_l1, octahedral   the same error read through the first 4 SH coefficients (an L1 volume) and
               through the octahedral irradiance maps instead of SH L2
  sh_se        the bake's own error estimate (its error["values"]["sh_l2"]["mean"])
  leak_mean    (two_rooms) mean E over room B's points / mean E over room A's; exact: 0
  leak_near    the same over room B's points within one spacing of the wall
  memory_bytes the three textures' bytes (rgba16f SH and irradiance, rg32f distance)
Time: wall seconds of the bake (read, relocate, gather, dilate), best of N.

`remedies(...)` (the docs' table): the two-room scene lit by the sky alone at one ray count, read
with each remedy: none, validity, dilation (read without validity, what dilation is for),
relocation, the visibility test alone, and all of them.
"""

import math
import tempfile

import numpy as np

from bake.analysis.report.common import REPEATS, pareto, setting, timed_bake

SKY = 1000.0  # nits
SUN_LUX = 1.0e5
SPACING = 0.5
REFERENCE_SAMPLES = {"small": 2048, "full": 8192}
POINTS = {"small": 300, "full": 1500}
RAYS = {"small": [32, 128, 512], "full": [32, 64, 128, 256, 512, 1024, 2048]}
# the two rooms' small ladder stops at 128: its 512-ray bake is the section's longest (12-18 s on
# a shared 2-core machine) and its error is the sun beam's at every count (docs/probes.md)
RAYS_TWO_ROOMS = {"small": [16, 32, 128], "full": RAYS["full"]}
SCENES = ("plane", "sphere_on_plane", "two_rooms")
# the two-room box whose probe layers straddle the shared wall: x = -0.25 and +0.25 (12 layers
# from -2.75 to 2.75), the classic leak (trilinear weights across the wall)
BETWEEN = [[-2.75, 0.0, -1.5], [2.75, 2.5, 1.5]]
LUMA = np.array([0.2126, 0.7152, 0.0722])


def _cosine_dirs(n, M, rng):
    """M cosine-distributed unit directions about each normal (P, 3) -> (P, M, 3) (Malley)."""
    u1, u2 = rng.random((len(n), M)), rng.random((len(n), M))
    r, phi = np.sqrt(u1), 2 * math.pi * u2
    local = np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(0.0, 1 - u1))], -1)
    a = np.where(np.abs(n[:, :1]) > 0.9, np.array([[0.0, 1.0, 0.0]]), np.array([[1.0, 0.0, 0.0]]))
    t = np.cross(a, n)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    b = np.cross(n, t)
    return local[..., :1] * t[:, None] + local[..., 1:2] * b[:, None] + local[..., 2:] * n[:, None]


def reference_irradiance(tracer, x, n, sky, sun=None, samples=2048, seed=0):
    """(E (P,), its standard error (P,), sunlit (P,) bool) of the module docstring's reference.
    sun: (E_perp, unit direction toward the sun) or None."""
    rng = np.random.default_rng(seed)
    E = np.zeros(len(x))
    var = np.zeros(len(x))
    step = max(1, 1 << 20 // samples)
    for a in range(0, len(x), step):
        xs, ns = x[a:a + step], n[a:a + step]
        d = _cosine_dirs(ns, samples, rng)
        o = np.broadcast_to(xs[:, None], d.shape).reshape(-1, 3)
        occ = np.asarray(tracer.occluded(o, d.reshape(-1, 3), np.zeros(len(o)), np.full(len(o), np.inf)), bool)
        vis = (~occ).reshape(len(xs), samples).astype(np.float64)
        E[a:a + step] = math.pi * sky * vis.mean(1)
        var[a:a + step] = (math.pi * sky) ** 2 * vis.var(1, ddof=1) / samples
    if sun is not None:
        Ep, l = sun
        c = np.maximum(n @ l, 0.0)
        lit = c > 0
        occ = np.asarray(tracer.occluded(x[lit], np.broadcast_to(l, (int(lit.sum()), 3)), np.zeros(int(lit.sum())),
                                         np.full(int(lit.sum()), np.inf)), bool)
        v = np.zeros(len(x))
        v[np.flatnonzero(lit)] = ~occ
        E = E + Ep * c * v
        return E, np.sqrt(var), v > 0
    return E, np.sqrt(var), np.zeros(len(x), bool)


def scene_builder(name):
    from bake.scene import generate

    if name == "plane":
        return generate.plane(size=200.0)
    if name == "sphere_on_plane":
        return generate.sphere_on_plane(segments=48, rings=24)
    return generate.two_rooms(sun_lux=SUN_LUX)


def points(name, count, seed=1):
    """(x, n, side) of the measured points; side 0 = lit (room A / above the plane), 1 = room B."""
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(count, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    if name == "plane":
        return rng.uniform([-1.5, 0.1, -1.5], [1.5, 1.9, 1.5], (count, 3)), n, np.zeros(count, int)
    if name == "sphere_on_plane":  # outside the sphere (centre (0, 0.5, 0), radius 0.5) by 2 cm
        x = rng.uniform([-1.5, 0.02, -1.5], [1.5, 1.9, 1.5], (4 * count, 3))
        x = x[np.linalg.norm(x - [0.0, 0.5, 0.0], axis=1) > 0.52][:count]
        return x, n[:len(x)], np.zeros(len(x), int)
    half = count // 2
    xa = rng.uniform([-2.95, 0.05, -1.45], [-0.05, 2.45, 1.45], (half, 3))
    xb = rng.uniform([0.05, 0.05, -1.45], [2.95, 2.45, 1.45], (count - half, 3))
    return np.concatenate([xa, xb]), n, np.r_[np.zeros(half, int), np.ones(count - half, int)]


def settings_for(name, path, rays, **over):
    from bake.products import get

    prod = get("probes")
    s = {**prod.defaults(), "scene": str(path), "spacing": SPACING, "rays": int(rays)}
    if name in ("plane", "sphere_on_plane"):
        s["box"] = [[-2.0, 0.0, -2.0], [2.0, 2.0, 2.0]]
    else:
        s["box"] = BETWEEN
    s.update(over)
    return s


def environment():
    from bake import ingest

    return ingest.load(f"procedural:uniform:value={SKY:g}:size=16")


def reference(name, baked_scene_path, x, n, size):
    """(E, its standard error, sunlit) at the points: reference_irradiance (for the plane, the
    closed form pi L (1 + n_y) / 2 with zero error; `check` compares the Monte Carlo with it)."""
    from bake.scene import gltf
    from bake.scene.rays import Tracer

    sc = gltf.read(baked_scene_path)
    V, F, _ = sc.triangles()
    tr = Tracer(V, F)
    sun = None
    if name == "two_rooms" and sc.lights[0].intensity > 0:
        l = -np.asarray(sc.lights[0].direction, np.float64)
        sun = (float(sc.lights[0].intensity), l / np.linalg.norm(l))
    E, se, sunlit = reference_irradiance(tr, x, n, SKY, sun, REFERENCE_SAMPLES[size])
    if name == "plane":
        closed = math.pi * SKY * (1 + n[:, 1]) / 2
        return closed, np.zeros(len(x)), sunlit, float(np.sqrt(np.mean((E - closed) ** 2)) / closed.mean())
    return E, se, sunlit, None


def read_volume(baked):
    from bake.products import get

    return get("probes").load(baked.arrays, baked.meta)


def errors(name, vol, x, n, side, Eref, sunlit, spacing=SPACING, **shader):
    from bake.products.probes import shade

    E = shade.evaluate(vol, x, n, **shader) @ LUMA
    lit = (side == 0) & ~sunlit
    scale = float(Eref[lit].mean())
    diff = E[lit] - Eref[lit]
    out = {"value": float(np.sqrt(np.mean(diff * diff)) / scale), "mean_abs": float(np.mean(np.abs(diff)) / scale),
           "bias": float(diff.mean() / scale)}
    if sunlit.any():  # points in the sun's beam: a sharp feature a probe grid cannot resolve
        d2 = E[sunlit] - Eref[sunlit]
        out["sunlit"] = float(np.sqrt(np.mean(d2 * d2)) / Eref[sunlit].mean())
    if name == "two_rooms":
        ea = float(E[side == 0].mean())
        near = (side == 1) & (x[:, 0] < spacing)
        out["leak_mean"] = float(E[side == 1].mean() / ea) if ea > 0 else 0.0
        out["leak_near"] = float(E[near].mean() / ea) if ea > 0 and near.any() else 0.0
        out["leak_max"] = float(E[side == 1].max() / ea) if ea > 0 else 0.0
    return out


def sweep_scene(name, size, folder, say=lambda msg: None):
    from bake.products.probes import build
    from bake.products.probes.product import RAYS_BY_QUALITY
    from bake.products.probes.write import texture_bytes

    path = scene_builder(name).write(f"{folder}/{name}.gltf")
    env = environment()
    x, n, side = points(name, POINTS[size])
    Eref, Eref_se, sunlit, check = reference(name, path, x, n, size)
    ref_rel = float(np.sqrt(np.mean(Eref_se ** 2)) / Eref.mean())
    preset_of = {v: k for k, v in RAYS_BY_QUALITY.items()}
    rows = []
    for R in (RAYS_TWO_ROOMS if name == "two_rooms" else RAYS)[size]:
        say(f"probes: {name}, rays={R}")
        s = settings_for(name, path, R)
        secs, baked = timed_bake(build, s, env, REPEATS[size])
        vol = read_volume(baked)
        err = errors(name, vol, x, n, side, Eref, sunlit)
        err["sh_l1"] = errors(name, vol, x, n, side, Eref, sunlit, sh_order=1)["value"]
        err["octahedral"] = errors(name, vol, x, n, side, Eref, sunlit, source="octahedral")["value"]
        err["sh_se"] = baked.error["values"]["sh_l2"]["mean"]
        mem = texture_bytes({**baked.meta, "format": "rgba16f"})
        rows.append(setting("probes", f"rays={R}", {"rays": R, "spacing": SPACING}, err, secs, preset_of.get(R),
                            memory_bytes=int(sum(mem.values())), probes=int(np.prod(baked.meta["grid"]["counts"])),
                            states=baked.meta["leaks"]["states"], stage_seconds=dict(baked.meta["seconds"])))
    pareto(rows)
    counts = rows[0]["probes"] if rows else 0
    rec = {"product": "probes", "env": name,
           "error_metric": "RMSE / mean E of the irradiance read from the volume (SH L2, trilinear x validity x "
                           "visibility) at random points with random normals vs the brute-force reference",
           "reference": (f"the closed form pi L (1 + n_y) / 2; the float64 Monte Carlo reference ({REFERENCE_SAMPLES[size]} "
                         f"cosine directions per point, embree visibility) differs from it by {check:.1e} (RMS / mean)"
                         if check is not None else
                         f"float64 Monte Carlo, {REFERENCE_SAMPLES[size]} cosine directions per point with embree "
                         f"visibility" + (" + the sun's exact term" if name == "two_rooms" else "")
                         + f", its own RMS SE / mean E {ref_rel:.1e}"
                         + (f"; the error is over room A's points outside the sun's beam ({int(sunlit.sum())} sunlit "
                            "points: `sunlit`)" if name == "two_rooms" else "")),
           "lights": f"uniform sky {SKY:g} nits" + (f", sun {SUN_LUX:g} lux" if name == "two_rooms" else ""),
           "time": f"wall seconds of bake.products.probes.build.bake (every stage), best of {REPEATS[size]}",
           "probes": f"{counts} probes at {SPACING} m, {rows[0]['memory_bytes'] / 1e6:.2f} MB of textures (rgba16f SH "
                     f"and irradiance, rg32f distance); {POINTS[size]} points" if rows else "",
           "settings": rows}
    if check is not None:
        rec["reference_check"] = check
    return rec


def remedies(folder, rays=128, size="small", say=lambda msg: None):
    """[(name, error dict)] of the two-room scene lit by the sky alone (its skylight; no sun, so
    room A's error is the probes' and not the unresolvable sun beam's), probe layers at 0.25 m on
    either side of the wall (BETWEEN), each remedy in turn."""
    from bake.products.probes import build
    from bake.scene import generate

    path = generate.two_rooms(sun_lux=0.0).write(f"{folder}/two_rooms_sky.gltf")
    env = environment()
    x, n, side = points("two_rooms", POINTS[size])
    Eref, _, sunlit, _ = reference("two_rooms", path, x, n, size)
    say("probes: remedies")
    plain = read_volume(build.bake(settings_for("two_rooms", path, rays, relocate=False, dilate=False), env))
    dilated = read_volume(build.bake(settings_for("two_rooms", path, rays, relocate=False, dilate=True), env))
    full = read_volume(build.bake(settings_for("two_rooms", path, rays, relocate=True, dilate=True), env))
    out = []
    for label, vol, shader in (
            ("none (trilinear)", plain, dict(validity=False, visibility=False)),
            ("validity", plain, dict(validity=True, visibility=False)),
            ("dilation, read without validity", dilated, dict(validity=False, visibility=False)),
            ("relocation (+ validity)", full, dict(validity=True, visibility=False)),
            ("visibility alone", plain, dict(validity=False, visibility=True)),
            ("relocation + dilation + validity + visibility", full, dict(validity=True, visibility=True))):
        e = errors("two_rooms", vol, x, n, side, Eref, sunlit, **shader)
        e["invalid_probes"] = int((vol["state"] == 0).sum())
        e["dilated_probes"] = int((vol["state"] == 3).sum())
        out.append((label, e))
    return out


def measure(envs, labels, size, draw, say):
    """The report's entry (bake.analysis.report.run): one record per scene."""
    out = []
    with tempfile.TemporaryDirectory(prefix="bake-report-probes-") as tmp:
        for name in SCENES:
            rec = sweep_scene(name, size, tmp, say)
            if name == "two_rooms":
                rec["remedies"] = [{"remedy": k, **v} for k, v in remedies(tmp, size=size, say=say)]
                rec["probes"] += "; leak remedies under the sky alone (report.json `remedies`), room B / room A " \
                                 "within one spacing of the wall: " + ", ".join(
                                     f"{r['remedy']} {r['leak_near']:.1e}" for r in rec["remedies"])
            rec["figures"] = [f"probes_{name}_error_time.png"]
            out.append((rec, {}))
    return out
