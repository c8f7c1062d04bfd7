"""The probe-volume bake, stage by stage: a glTF scene (and an environment) -> a grid of probes.

    bake(s, env, reporter=None) -> Baked(arrays, meta, error)

Stages (timed in meta["seconds"]):
  read      bake.scene.gltf.read -> Scene; the box (s["box"] or the scene's bounds), the grid
            (grid.py); the ray scene is the static geometry (dynamic meshes neither block nor
            reflect: they are what the probes light).
  relocate  leaks.relocate from the geometry of each probe's sphere rays (trace.Gatherer with
            geometry_only), when `relocate` is on.
  gather    trace.Gatherer at the (moved) positions: SH L2, the octahedral irradiance and
            distance moments, the back-face share; batches of probes on runtime.thread_count()
            threads (each its own rows: the same bits for any count).
  dilate    validity (back-face share <= backface_threshold), then leaks.dilate of the invalid
            probes' SH and irradiance when `dilate` is on.

Errors (the product's error estimate): the standard error of each probe's irradiance at its
octahedral texel directions, relative to that irradiance (luminance), over valid probes and texels
with E > 0: mean, p95, max; and for the SH irradiance E(n) = sum A_l L_lm Y_lm(n) at the six axis
normals, relative to the probe's mean E over them (a normal facing away from all light has E ~ 0:
relative to itself its error would say nothing).
"""

import time
from dataclasses import dataclass

import numpy as np

from bake.envmap import LUMA, REC709
from bake.errors import InputError, NonFiniteError
from bake.products.probes import leaks, octa
from bake.products.probes.grid import grid_over
from bake.products.probes.trace import Gatherer
from bake.scene import lighting as Lt
from bake.scene.product import SceneProduct

STAGES = ("read", "relocate", "gather", "dilate")
AXES = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])


@dataclass
class Baked:
    arrays: dict
    meta: dict
    error: dict


scene_path = SceneProduct.scene_path
sidecar_path = SceneProduct.sidecar_path


def read_scene(s):
    from bake.scene import gltf

    path = scene_path(s)
    if path.suffix.lower() not in (".gltf", ".glb"):
        raise InputError(path, f"unknown scene extension {path.suffix or '(none)'!r} (expected a glTF 2.0 .gltf or .glb)")
    return gltf.read(path, sidecar_path(s))


def volume_box(s, scene):
    if s.get("box") is not None:
        b = np.asarray(s["box"], np.float64)
        return b[0], b[1]
    if not scene.meshes:
        raise InputError(scene.path, "the scene has no mesh and no box is given (expected geometry to place probes "
                                     "over, or a box [[x0, y0, z0], [x1, y1, z1]])")
    return scene.bounds()


def distances(s, spacing):
    """(min_distance, max_offset, max_distance, normal_bias) in metres from the settings."""
    return (float(s["min_distance"]) * spacing, float(s["max_offset"]) * spacing,
            float(s["max_distance"]) * spacing, float(s["normal_bias"]) * spacing)


def _stats(x):
    x = np.asarray(x, np.float64)
    if not x.size:
        return {"mean": 0.0, "p95": 0.0, "max": 0.0, "count": 0}
    return {"mean": round(float(x.mean()), 6), "p95": round(float(np.percentile(x, 95)), 6),
            "max": round(float(x.max()), 6), "count": int(x.size)}


def bake(s, env, reporter=None):
    from bake import runtime
    from bake.scene.shading import diffuse_albedo, emissive_triangles, environment, scene_offset
    from bake.products.probes.shade import sh_irradiance_at
    from bake.scene.rays import TracerPool

    seconds = {}
    t0 = time.perf_counter()
    scene = read_scene(s)
    lo, hi = volume_box(s, scene)
    grid = grid_over(lo, hi, float(s["spacing"]), int(s["max_probes"]), where="probes.box")
    min_d, max_off, max_d, bias = distances(s, grid.spacing)
    use_env = bool(s.get("environment", True))
    envobj = environment(env) if use_env else None
    luma = env.luma() if env is not None else LUMA[REC709]
    V, F, owner = scene.triangles()
    M = max(float(np.abs(V).max()) if len(V) else 1.0, float(np.abs(np.stack([lo, hi])).max()))
    rho = diffuse_albedo(scene)
    mat_of_mesh = np.array([m.material for m in scene.meshes], np.int64)

    def albedo(prim):
        return rho[mat_of_mesh[owner[np.asarray(prim, np.int64)]]]

    emissive = emissive_triangles(scene)
    seconds["read"] = round(time.perf_counter() - t0, 4)
    P0 = grid.positions()
    keys = np.arange(grid.size, dtype=np.uint64)
    rays, samples, bounces = int(s["rays"]), int(s["rays"]), int(s["bounces"])
    workers = runtime.thread_count()
    with TracerPool(V, F, workers, where=str(scene.path)) as tracer:
        def context():
            return Lt.tracing_context(tracer, environment=envobj, lights=scene.lights, emissive=emissive,
                                      samples=Lt.Samples(surface=rays, environment=samples, area=samples, sun=samples,
                                                         emissive=samples),
                                      bounces=bounces, albedo=albedo if bounces else None, offset=scene_offset(M),
                                      seed=int(s["seed"]), sampler=s["sampler"])

        common = dict(rays=rays, samples=samples, irradiance_res=int(s["irradiance_resolution"]),
                      distance_res=int(s["distance_resolution"]), max_distance=max_d, distance_rays=int(s["distance_rays"]),
                      workers=workers)
        t1 = time.perf_counter()
        offsets, iterations = np.zeros_like(P0), 0
        relocation_rays = 0
        if s["relocate"]:
            geo = Gatherer(context, geometry_only=True, **common)

            def geometry(p, k):
                nonlocal relocation_rays
                g = geo.run(p, k)
                relocation_rays += g.rays["probe"]
                return g

            offsets, iterations = leaks.relocate(geometry, P0, keys, threshold=float(s["backface_threshold"]),
                                                 min_distance=min_d, max_offset=max_off,
                                                 iterations=int(s["relocation_iterations"]))
        seconds["relocate"] = round(time.perf_counter() - t1, 4)
        t2 = time.perf_counter()
        P = P0 + offsets
        traced = Gatherer(context, **common).run(P, keys)
        seconds["gather"] = round(time.perf_counter() - t2, 4)
    t3 = time.perf_counter()
    valid = traced.backface <= float(s["backface_threshold"])
    moved = np.any(offsets != 0.0, axis=1)
    state = np.where(valid, np.where(moved, leaks.RELOCATED, leaks.VALID), leaks.INVALID).astype(np.int8)
    sh, irr = traced.sh, traced.irradiance
    passes = 0
    if s["dilate"] and not valid.all():
        (sh, irr), dilated, passes = leaks.dilate([sh, irr], valid, grid.counts)
        state[dilated] = leaks.DILATED
    seconds["dilate"] = round(time.perf_counter() - t3, 4)

    arrays = {"sh": sh, "sh_error": traced.sh_error, "irradiance": irr, "irradiance_error": traced.irradiance_error,
              "moments": traced.moments, "positions": P, "offsets": offsets, "valid": valid, "state": state,
              "backface": traced.backface}
    for k, v in arrays.items():
        if v.dtype.kind == "f" and not np.isfinite(v).all():
            raise NonFiniteError(scene.path, f"{k}: {int((~np.isfinite(v)).sum())} values are not finite (expected "
                                             "finite probe values: a bug, please report the scene)")
    # errors: relative standard errors of the irradiance a shader reads, over valid probes
    y = np.asarray(luma, np.float64)
    E = traced.irradiance[valid] @ y
    Ee = np.sqrt((traced.irradiance_error[valid] ** 2) @ (y * y))
    pos = E > 0
    shE = np.stack([sh_irradiance_at(traced.sh[valid], np.broadcast_to(a, (int(valid.sum()), 3))) for a in AXES], 1)
    # the SH irradiance is linear in L: its variance is sum_i (A_i Y_i(n))^2 var(L_i)
    from bake.products.probes.shade import SH_A
    from bake.products.irradiance import sh_basis

    coef = (sh_basis(AXES, 2) * SH_A)  # (6, 9)
    shVar = np.einsum("ai,pic->pac", coef * coef, traced.sh_error[valid] ** 2)
    shL = (shE @ y).mean(axis=1, keepdims=True)  # the probe's mean irradiance over the six axes
    shLe = np.sqrt(shVar @ (y * y))
    spos = np.broadcast_to(shL > 0, shLe.shape)
    shL = np.broadcast_to(shL, shLe.shape)
    error = {"metric": "standard error of each probe's irradiance (luminance), over valid probes: octahedral texels "
                       "relative to their E (E > 0); the SH L2 irradiance at the six axis normals relative to the "
                       "probe's mean over them",
             "values": {"octahedral": _stats(Ee[pos] / E[pos]), "sh_l2": _stats(shLe[spos] / shL[spos])}}
    counts = {leaks.STATES[k]: int((state == k).sum()) for k in leaks.STATES}
    meta = {"product": "probes", "scene": str(scene.path),
            "grid": {"origin": [float(v) for v in grid.origin], "spacing": grid.spacing, "counts": list(grid.counts),
                     "box": [[float(v) for v in lo], [float(v) for v in hi]], "box_source": "box" if s.get("box") is not None
                     else "scene bounds"},
            "rays": int(rays), "bounces": bounces, "sampler": s["sampler"], "seed": int(s["seed"]),
            "environment": envobj is not None, "lights": len(scene.lights), "emissive": emissive is not None,
            "sh_order": int(s["sh_order"]), "irradiance_resolution": int(s["irradiance_resolution"]),
            "distance_resolution": int(s["distance_resolution"]), "distance_rays": int(s["distance_rays"]),
            "distances": {"min_distance": min_d, "max_offset": max_off, "max_distance": max_d, "normal_bias": bias},
            "leaks": {"backface_threshold": float(s["backface_threshold"]), "relocate": bool(s["relocate"]),
                      "relocation_iterations": iterations, "dilate": bool(s["dilate"]), "dilation_passes": passes,
                      "states": counts},
            "ray_counts": {**traced.rays, "relocation": relocation_rays},
            "errors": error["values"], "seconds": seconds}
    return Baked(arrays, meta, error)


def volume(arrays, meta):
    """The dict shade.evaluate reads, from a cache entry's arrays and meta."""
    from bake.products.probes.grid import Grid

    g = meta["grid"]
    return {"grid": Grid(np.asarray(g["origin"], np.float64), float(g["spacing"]), tuple(g["counts"])),
            "sh": np.asarray(arrays["sh"], np.float64), "valid": np.asarray(arrays["valid"], bool),
            "positions": np.asarray(arrays["positions"], np.float64),
            "moments": octa.with_border(np.asarray(arrays["moments"], np.float64)),
            "irradiance": octa.with_border(np.asarray(arrays["irradiance"], np.float64)),
            "normal_bias": float(meta["distances"]["normal_bias"]), "state": np.asarray(arrays["state"])}
