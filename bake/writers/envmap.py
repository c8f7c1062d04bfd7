"""Write an EnvMap as image file(s) in its layout, or a cube in one of its file packings.

  cube       -> hcross by default in an image file; hcross, vcross, hstrip, vstrip; or `faces`
                with `{face}` in the path (px nx py ny pz nz), one file per face
  paraboloid -> front and back side by side (2:1), or `{face}` (front, back) for two files
  others     -> one image

Unused cells of a cross are black. Every file is written atomically.
"""

from pathlib import Path

import numpy as np

from bake.envmap import EnvMap
from bake.errors import BakeError
from bake.layouts import cube
from bake.writers.image import write_image

TARGETS = ("latlong", "cube", "hcross", "vcross", "hstrip", "vstrip", "faces", "sphere", "angular", "paraboloid", "octahedral")


def write_envmap(path, env: EnvMap, packing=None, exposure=0.0):
    """Write `env`; `packing` picks a cube packing (default hcross, or faces with `{face}`).
    Returns the list of files written."""
    path = str(path)
    attrs = {"bake:layout": env.layout}
    if env.layout == "cube":
        packing = packing or ("faces" if "{face}" in path else "hcross")
        if packing == "faces":
            return _per_face(path, cube.view_to_storage(env.data), cube.FACE_NAMES, attrs, exposure)
        if packing not in cube.PACKINGS:
            raise BakeError("--to", f"unknown cube packing {packing!r} (expected one of {', '.join(cube.PACKINGS)}, faces)")
        attrs["bake:packing"] = packing
        write_image(path, cube.pack(env.data, packing), attrs=attrs, exposure=exposure)
        return [path]
    if env.layout == "paraboloid":
        if "{face}" in path:
            return _per_face(path, env.data, ("front", "back"), attrs, exposure)
        write_image(path, np.concatenate([env.data[0], env.data[1]], axis=1), attrs=attrs, exposure=exposure)
        return [path]
    if "{face}" in path:
        raise BakeError(path, f"{{face}} in the output path needs a cube or paraboloid, not {env.layout}")
    write_image(path, env.data[0], attrs=attrs, exposure=exposure)
    return [path]


def _per_face(pattern, faces, names, attrs, exposure):
    if "{face}" not in pattern:
        raise BakeError(pattern, "one file per face needs {face} in the output path (e.g. sky_{face}.exr)")
    paths = [pattern.replace("{face}", n) for n in names]
    for p, face in zip(paths, faces):
        write_image(p, face, attrs=dict(attrs, **{"bake:face": Path(p).stem}), exposure=exposure)
    return paths
