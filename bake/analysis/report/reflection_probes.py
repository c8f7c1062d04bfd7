"""Reflection-probe sweep: samples per texel through the whole bake
(bake.products.reflection_probes.build.bake) on a scene whose capture is known exactly, the
measured error next to the error the bake itself states, and each setting's time.

Scene: a closed box [-1, 1] x [0, 2] x [-1, 1] (floor and walls Lambertian, albedo RHO, specular
off), its ceiling a uniform emitter of radiance LE facing down, the probe at the centre (0, 1, 0),
no environment, no bounce. Exact capture: a ray to the ceiling sees LE; a ray to a wall or the
floor at y sees RHO / pi E(y), E = the ceiling's irradiance at y by Lambert's polygon form factor
(bake.analysis.report.lightmap.polygon_irradiance, the horizon-clipped edge sum), evaluated at the
capture's own sub-directions (bake.products.reflection_probes.capture.cube_directions) and averaged
per texel as the bake does, so the measured error is the Monte Carlo error (and any bias), not the
texel filter's.

Per setting (samples per texel and estimator, `samples`; supersample 1 and 2):
  value      solid-angle-weighted relative RMSE of the capture against the exact one (RGB equal)
  estimate   the bake's own relative standard error (its error["values"], luminance-weighted)
  total      relative error of the capture's integral (the sphere mean), where the noise averages
  seconds    wall seconds of the whole bake (read, place, capture, prefilter), best of REPEATS
"""

import math
import tempfile
import time

import numpy as np

from bake.analysis.report.common import REPEATS, best_of, pareto, setting

SIZE = 16  # cube face width of the sweep
RHO = 0.5
LE = 10.0
SAMPLES = {"small": (16, 64, 256), "full": (16, 64, 256, 1024)}
SUPERSAMPLE = (1, 2)
CENTRE = (0.0, 1.0, 0.0)


def write_scene(path):
    from bake.scene.generate import Builder, box_faces, quad_grid

    b = Builder()
    wall = b.add_material("wall", base_color=(RHO,) * 3, metallic=0.0, roughness=1.0, specular=0.0)
    lamp = b.add_material("lamp", base_color=(0.0,) * 3, metallic=0.0, roughness=1.0, specular=0.0,
                          emissive=(1.0, 1.0, 1.0), emissive_strength=LE)
    p, f, n = box_faces([-1, 0, -1], [1, 2, 1], inward=True, skip=("+y",))
    b.add_mesh("walls", p, f, normals=n, material=wall)
    p, f, n = quad_grid([-1, 2, -1], [2, 0, 0], [0, 0, 2])
    b.add_mesh("ceiling", p, f, normals=n, material=lamp)
    return b.write(path)


def exact_capture(size, sub):
    """(6, size, size) exact texel radiance (module docstring)."""
    from bake.analysis.report.lightmap import polygon_irradiance
    from bake.products.reflection_probes.capture import cube_directions

    d = cube_directions(size, sub).reshape(-1, 3)
    p = np.asarray(CENTRE)
    lo, hi = np.array([-1.0, 0.0, -1.0]), np.array([1.0, 2.0, 1.0])
    safe = np.where(d != 0, d, 1.0)
    t = np.where(d > 0, (hi - p) / safe, np.where(d < 0, (lo - p) / safe, np.inf))
    ax = np.argmin(t, axis=1)
    k = np.arange(len(d))
    y = p + t[k, ax][:, None] * d
    n = np.zeros_like(d)
    n[k, ax] = -np.sign(d[k, ax])
    ceiling = np.array([[-1, 2, -1], [1, 2, -1], [1, 2, 1], [-1, 2, 1]], np.float64)
    L = RHO / math.pi * np.asarray(polygon_irradiance(y, n, ceiling, LE), np.float64)
    L = np.where((ax == 1) & (d[:, 1] > 0), LE, L)
    return L.reshape(6, size, size, sub * sub).mean(axis=-1)


def sweep(size="small", say=lambda msg: None):
    from bake.layouts.cube import texel_solid_angle
    from bake.products import get
    from bake.products.reflection_probes import build

    product = get("reflection_probes")
    om = texel_solid_angle(SIZE, SIZE)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bake-report-reflection-probes-") as tmp:
        path = write_scene(f"{tmp}/box.gltf")
        # warm-up, not timed: the first prefilter compiles its warp kernels
        build.bake({**product.defaults(), "scene": str(path), "size": SIZE, "samples": 2, "supersample": 1,
                    "points": [list(CENTRE)], "prefilter_quality": "draft"}, None)
        for sub in SUPERSAMPLE:
            ref = exact_capture(SIZE, sub)
            for S in SAMPLES[size]:
                say(f"reflection_probes: closed box, samples={S}, supersample={sub}")
                s = {**product.defaults(), "scene": str(path), "size": SIZE, "samples": S, "supersample": sub,
                     "points": [list(CENTRE)], "prefilter_quality": "draft"}
                secs, (arrays, meta, error) = best_of(lambda: build.bake(s, None), REPEATS[size])
                cap = arrays["capture.0"][..., 0].astype(np.float64)
                rms = float(np.sqrt((om * (cap - ref) ** 2).sum() / (om * ref ** 2).sum()))
                total = float(abs((om * cap).sum() - (om * ref).sum()) / (om * ref).sum())
                err = {"value": rms, "estimate": error["values"][0], "total": total,
                       "measured_over_estimate": rms / error["values"][0] if error["values"][0] > 0 else None}
                rows.append(setting("reflection_probes", f"samples={S},ss={sub}", {"samples": S, "supersample": sub},
                                    err, secs, None, rays=dict(meta["rays"]), stage_seconds=dict(meta["seconds"])))
    pareto(rows)
    return {"product": "reflection_probes", "env": "closed_box",
            "error_metric": "solid-angle relative RMSE of the capture vs the closed form (form factor of the "
                            "emissive ceiling)",
            "reference": "Lambert's polygon form factor at the capture's own sub-directions, averaged per texel",
            "lights": f"a {LE:g}-nit emissive ceiling; walls albedo {RHO:g}, no environment, no bounce",
            "time": f"wall seconds of bake.products.reflection_probes.build.bake (every stage), best of "
                    f"{REPEATS[size]}",
            "probes": f"one probe at {list(CENTRE)}, {SIZE}^2 x 6 texels",
            "settings": rows}


def measure(envs, labels, size, draw, say):
    """The report's entry (bake.analysis.report.run): one record; the scene carries its own light."""
    t0 = time.perf_counter()
    rec = sweep(size, say)
    rec["sweep_seconds"] = round(time.perf_counter() - t0, 3)
    rec["figures"] = ["reflection_probes_closed_box_error_time.png"]
    return [(rec, {})]
