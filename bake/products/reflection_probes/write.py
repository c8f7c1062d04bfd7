"""The reflection probes' files, written as one set (bake.fileio.atomic_set):

  OUT.ktx2      a KTX2 cube array (bake.writers.ktx2, kind cube_array): layer k = probe k, its
                GGX chain as the mips (largest first, roughness per mip in <stem>.json); RGBA16F
                (alpha 1) or RGBA32F; key/value "bake.reflection_probes" = the probe names in
                layer order (JSON)
  <stem>.json   per probe: name, layer, position, source, notes, the parallax proxy (box min/max
                or sphere centre/radius), the influence volume with its blend distance, the
                capture's relative standard error; the chain (mapping, sizes, roughness, alpha);
                the conventions (cube faces, world frame, units)
  <stem>.glb / .gltf (+ .bin)   the scene with extras naming them (unless gltf_copy is false):
                scenes[scene].extras.bake_reflection_probes = {"texture": <uri of OUT.ktx2>,
                "description": <uri of the JSON>, "probes": [{name, layer, position, proxy,
                influence}]}, and on a node that placed a probe (extras.reflection_probe)
                extras.bake_reflection_probe = {"layer": k, "texture": uri}. The rest of the
                file is the source's (bake.products.lightmap.gltf's copy machinery: buffers merged,
                images embedded or re-pointed).
"""

import json
import urllib.parse
from pathlib import Path

import numpy as np

from bake.errors import BakeError, ConfigError

CONVENTIONS = {
    "cube": "faces +X,-X,+Y,-Y,+Z,-Z with the OpenGL / KTX2 orientation: texture(cube, d) is the radiance "
            "arriving at the probe from direction d",
    "frame": "glTF world: right-handed, +Y up, metres",
    "units": "radiance in the scene's glTF units (nits where lights are photometric)",
    "parallax": "intersect the reflected ray (from the shaded point) with the proxy, look up the direction "
                "from the probe position to that intersection",
    "influence": "weight 1 inside the volume shrunk by blend_distance, falling linearly to 0 at its boundary",
}


def copy_path(out, scene):
    out = Path(out)
    return out.with_name(f"{out.stem}{Path(scene).suffix.lower()}")


def json_path(out):
    out = Path(out)
    return out.with_name(f"{out.stem}.json")


def planned_files(out, scene, gltf_copy=True):
    from bake.products.lightmap import gltf as copy

    out = Path(out)
    if out.suffix.lower() != ".ktx2":
        raise ConfigError(out, f"unknown reflection-probe output {out.suffix!r} (expected .ktx2: a cube array)")
    files = [out, json_path(out)]
    if gltf_copy:
        files = list(copy.planned_files(copy_path(out, scene))) + files
    return files


def description(meta, error, out):
    probes = []
    for k, pr in enumerate(meta["probes"]):
        probes.append({"name": pr["name"], "layer": k, **{key: pr[key] for key in ("position", "source", "notes", "proxy",
                                                                                   "influence", "enclosed")},
                       "relative_error": error["values"][k] if error else None})
    return {"texture": Path(out).name, "layers": len(probes), "probes": probes, "chain": meta["chain"],
            "capture": {key: meta[key] for key in ("size", "supersample", "samples", "bounces", "environment",
                                                   "sampler", "seed")},
            "conventions": CONVENTIONS, "error_metric": error.get("metric") if error else None}


def write_set(out, arrays, meta, *, fmt="rgba16f", overrange="error", zstd=False, error=None, bc6h=None):
    from bake.fileio import atomic_set
    from bake.writers.ktx2 import write_ktx2

    out = Path(out)
    planned_files(out, meta["scene"], meta.get("gltf_copy", True))
    n = len([k for k in arrays if k.startswith("level")])
    levels = [np.asarray(arrays[f"level{i}"], np.float32) for i in range(n)]
    names = [pr["name"] for pr in meta["probes"]]
    err = error or meta.get("error_summary")
    desc = description(meta, err, out)
    paths = []
    with atomic_set() as files:
        if meta.get("gltf_copy", True):
            paths += write_gltf_copy(meta["scene"], meta, copy_path(out, meta["scene"]), out, json_path(out))
        paths += write_ktx2(out, levels, kind="cube_array", fmt=fmt, overrange=overrange,
                            supercompress="zstd" if zstd else None, bc6h_profile=bc6h,
                            metadata={"bake.reflection_probes": json.dumps(names)})
        text = json.dumps(desc, indent=1, allow_nan=False)
        files.write_text(json_path(out), text + "\n")
        paths.append(str(json_path(out)))
    return [str(p) for p in paths]


def write_gltf_copy(src_path, meta, out_path, texture, desc_path):
    """The scene copy of the module docstring -> the paths written."""
    from bake.fileio import atomic_set
    from bake.products.lightmap import gltf as copy

    out_path = Path(out_path)
    targets = copy.planned_files(out_path)
    src = copy._Source(src_path)
    for t in targets:
        if t.resolve() in src.inputs:
            raise ConfigError(out_path, f"would overwrite the input {t} (expected a copy beside, not over, the scene)")
    doc = src.doc
    doc.setdefault("bufferViews", [])
    out_dir = out_path.parent
    uri = copy._relative_uri(texture, out_dir)
    ref = {"texture": uri, "description": copy._relative_uri(desc_path, out_dir),
           "probes": [{"name": pr["name"], "layer": k, "position": pr["position"], "proxy": pr["proxy"],
                       "influence": pr["influence"]} for k, pr in enumerate(meta["probes"])]}
    scenes = doc.get("scenes") or []
    if scenes:
        s = doc.get("scene", 0)
        extras = scenes[s].get("extras") if isinstance(scenes[s].get("extras"), dict) else {}
        scenes[s]["extras"] = {**extras, "bake_reflection_probes": ref}
    else:
        extras = doc.get("extras") if isinstance(doc.get("extras"), dict) else {}
        doc["extras"] = {**extras, "bake_reflection_probes": ref}
    by_node = {pr["source"][5:]: k for k, pr in enumerate(meta["probes"]) if pr["source"].startswith("node ")}
    for node in doc.get("nodes", []):
        extras = node.get("extras")
        if isinstance(extras, dict) and extras.get("reflection_probe") not in (None, False):
            flag = extras["reflection_probe"]
            name = (flag.get("name") if isinstance(flag, dict) else None) or node.get("name")
            if name in by_node:
                node["extras"] = {**extras, "bake_reflection_probe": {"layer": by_node[name], "texture": uri}}
    ext = out_path.suffix.lower()
    blob = copy._Blob(src)
    copy._images(src, doc, blob, out_dir, embed=ext == ".glb")
    data = bytes(src.blob) + b"\0" * (-len(src.blob) % 4)
    if not doc["bufferViews"]:
        doc.pop("bufferViews")
    try:
        with atomic_set() as fileset:
            if ext == ".glb":
                if data:
                    doc["buffers"] = [{"byteLength": len(data)}]
                fileset.write_bytes(out_path, copy._glb(doc, data))
            else:
                bin_path = targets[1]
                doc["buffers"] = [{"uri": urllib.parse.quote(bin_path.name), "byteLength": len(data)}]
                fileset.write_bytes(bin_path, data)
                fileset.write_bytes(out_path, copy._json(doc, indent=1))
    except OSError as exc:
        raise BakeError(out_path, f"cannot write: {exc.strerror or exc} (no partial file was left)") from exc
    return [str(t) for t in targets]
