"""The bake: read the scene -> place the probes -> capture each cube -> prefilter each into a GGX
chain with bake's specular product (bake.products.specular.prefilter) -> the cache entry."""

import time

import numpy as np

from bake.errors import InputError
from bake.products.reflection_probes import capture as C
from bake.products.reflection_probes import place as P
from bake.scene.product import SceneProduct
from bake.scene.shading import samples_for  # one sub-direction of n: the lightmap's rule

scene_path = SceneProduct.scene_path
sidecar_path = SceneProduct.sidecar_path


def relative_error(value, error, luma):
    """Luminance-weighted relative standard error of a capture: sqrt(sum (Y err)^2 / sum Y^2)."""
    y = value @ luma
    e = error @ luma
    den = float((y * y).sum())
    return float(np.sqrt((e * e).sum() / den)) if den > 0 else 0.0


def bake(s, env):
    """-> (arrays, meta, error) of the module docstring."""
    from bake import runtime
    from bake.envmap import LUMA, REC709, EnvMap
    from bake.products import specular as sp
    from bake.scene.shading import environment
    from bake.scene import gltf
    from bake.scene.rays import TracerPool

    seconds = {}
    t0 = time.perf_counter()
    path = scene_path(s)
    if path.suffix.lower() not in (".gltf", ".glb"):
        raise InputError(path, f"unknown scene extension {path.suffix or '(none)'!r} (expected a glTF 2.0 .gltf or .glb)")
    scene = gltf.read(path, sidecar_path(s))
    nodes = P.probe_nodes(path)
    use_env = env is not None and s.get("environment", True)
    envobj = environment(env) if use_env else None
    luma = env.luma() if env is not None else LUMA[REC709]
    sh = C.Shading(scene, envobj, emissive_luma=luma)
    if not len(sh.F):
        raise InputError(path, "no static triangle to capture (expected static meshes that cast shadows)")
    seconds["read"] = round(time.perf_counter() - t0, 4)
    size, sub = s["size"], s["supersample"]
    samples = samples_for(s["samples"], sub * sub)
    t1 = time.perf_counter()
    stats = []
    with TracerPool(sh.V, sh.F, runtime.thread_count(), where=str(path)) as tracer:
        probes = P.place(scene, tracer, points=s.get("points"), node_probes=nodes, region_cells=s["region_cells"],
                         proxy=s["proxy"], blend_distance=s.get("blend_distance"),
                         check_dirs=C.texel_centres(size).reshape(-1, 3))
        if len(probes) > P_MAX:
            raise InputError(path, f"{len(probes)} reflection probes (expected at most {P_MAX})")
        seconds["place"] = round(time.perf_counter() - t1, 4)
        t2 = time.perf_counter()
        seen = C.background(env if use_env else None, size, sub)
        captures, errors = [], []
        per_probe = 6 * size * size * sub * sub
        for k, pr in enumerate(probes):
            faces, err, st = C.capture(sh, tracer, pr.position, size, sub, samples, bounces=s["bounces"], seed=s["seed"],
                                       sampler=s["sampler"], key_base=k * per_probe, seen=seen)
            captures.append(faces)
            errors.append(err)
            stats.append(st)
        seconds["capture"] = round(time.perf_counter() - t2, 4)
    t3 = time.perf_counter()
    chains = []
    for faces in captures:
        chains.append(sp.prefilter(EnvMap("cube", faces.astype(np.float32), {"source": "reflection probe capture"}), size,
                                   layout="cube", lobe="ggx", quality=s["prefilter_quality"], min_size=s["min_size"],
                                   mapping=s["mapping"], threads=s.get("threads")))
    seconds["prefilter"] = round(time.perf_counter() - t3, 4)
    arrays = {}
    for k, (faces, err) in enumerate(zip(captures, errors)):
        arrays[f"capture.{k}"] = faces.astype(np.float32)
        arrays[f"error.{k}"] = err.astype(np.float32)
    nlev = len(chains[0].levels)
    for i in range(nlev):
        arrays[f"level{i}"] = np.stack([c.levels[i].data for c in chains]).astype(np.float32)
    values = [relative_error(c, e, luma) for c, e in zip(captures, errors)]
    rays = {"capture": sum(st["rays"] for st in stats), "specular": sum(st.get("specular_rays", 0) for st in stats),
            "gather": sum(st.get("gather_rays", 0) for st in stats)}
    meta = {"scene": str(path), "sidecar": None if sidecar_path(s) is None else str(sidecar_path(s)),
            "size": size, "supersample": sub, "samples": s["samples"], "bounces": s["bounces"],
            "environment": bool(use_env), "sampler": s["sampler"], "seed": s["seed"],
            "probes": [pr.describe() for pr in probes],
            "chain": {"lobe": "ggx", "mapping": s["mapping"], "quality": s["prefilter_quality"],
                      "sizes": [lev.width for lev in chains[0].levels], "roughness": chains[0].roughness,
                      "alpha": chains[0].alpha, "samples": chains[0].samples,
                      "error": [c.error for c in chains]},
            "captured": [{"escaped": st["escaped"], "back_faces": st["back_faces"], "hits": st["hits"]} for st in stats],
            "rays": rays, "gltf_copy": bool(s.get("gltf_copy", True)), "seconds": seconds}
    error = {"metric": "luminance-weighted relative standard error of each capture (texel means of the sub-direction "
                       "estimates: the gather's error of E and the GGX samples' i.i.d. variance)",
             "values": [round(v, 6) for v in values]}
    meta["error_summary"] = error
    return arrays, meta, error


P_MAX = 256
