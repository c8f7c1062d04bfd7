"""Write an EnvMap as image file(s) in its layout, or a cube in one of its file packings.

  cube       -> hcross by default in an image file; hcross, vcross, hstrip, vstrip; or `faces`
                with `{face}` in the path (px nx py ny pz nz), one file per face
  paraboloid -> front and back side by side (2:1), or `{face}` (front, back) for two files
  others     -> one image

Unused cells of a cross are black. Every file is written atomically. `fmt` (rgba16f | rgba32f)
picks half or float pixels where the container has both (EXR, TIFF); `overrange` is the range
policy of bake.writers.image, applied to the whole map before any file of it is written.
"""

from pathlib import Path

import numpy as np

from bake.envmap import EnvMap
from bake.errors import BakeError
from bake import layouts
from bake.layouts import cube
from bake.writers.image import FLOAT_EXTS, RowBands, file_pixels, fit_pixels, image_format, pixel_type, write_image

TARGETS = layouts.forms()  # --to values: every layout, the cube's packings, faces


def write_envmap(path, env: EnvMap, packing=None, exposure=0.0, *, fmt=None, overrange="error"):
    """Write `env`; `packing` picks a cube packing (default hcross, or faces with `{face}`).
    Returns the list of files written."""
    path = str(path)
    dtype = pixel_type(path, fmt)
    # One check of every texel, before any file: a set ({face}) never stops half written.
    data = fit_pixels(path, env.data, dtype=dtype, overrange=overrange)
    opts = {"dtype": dtype, "exposure": exposure}
    if Path(path).suffix.lower() in FLOAT_EXTS:
        # the file's pixel type before packing (a half cross is half the bytes of a float one),
        # and not checked again by write_image
        data = file_pixels(data, image_format(path, dtype)[1], Path(path).suffix.lower())
        opts["checked"] = True
    attrs = {"bake:layout": env.layout}
    if env.layout == "cube":
        packing = packing or ("faces" if "{face}" in path else "hcross")
        if packing == "faces":
            return _per_face(path, cube.view_to_storage(data), cube.FACE_NAMES, attrs, opts)
        if packing not in cube.PACKINGS:
            raise BakeError("--to", f"unknown cube packing {packing!r} (expected one of {', '.join(cube.PACKINGS)}, faces)")
        attrs["bake:packing"] = packing
        image = _packed_bands(data, packing) if opts.get("checked") else cube.pack(data, packing)
        write_image(path, image, attrs=attrs, **opts)
        return [path]
    if env.layout == "paraboloid":
        if "{face}" in path:
            return _per_face(path, data, layouts.get("paraboloid").face_names, attrs, opts)
        write_image(path, np.concatenate([data[0], data[1]], axis=1), attrs=attrs, **opts)
        return [path]
    if "{face}" in path:
        raise BakeError(path, f"{{face}} in the output path needs a cube or paraboloid, not {env.layout}")
    write_image(path, data[0], attrs=attrs, **opts)
    return [path]


def _packed_bands(data, packing):
    """cube.pack(data, packing) as RowBands, one row of faces at a time (the cells of
    cube.CROSS_SLOTS, unused ones black): a 512 cube's float hcross is written holding 12.6 MB of
    it instead of 37.7 MB (tests/test_process_speed_props.py compares the bands with pack)."""
    (cols, rows), slots = cube.CROSS_SLOTS[packing]
    n, c = data.shape[1], data.shape[3]

    def make():
        faces = cube.view_to_storage(data)  # storage -> inside-view faces, as pack does
        for r in range(rows):
            band = np.zeros((n, cols * n, c), dtype=data.dtype)
            for face, (col, row, rot) in zip(faces, slots):
                if row == r:
                    band[:, col * n : (col + 1) * n] = face[::-1, ::-1] if rot else face
            yield band

    return RowBands((rows * n, cols * n, c), data.dtype, make)


def _per_face(pattern, faces, names, attrs, opts):
    if "{face}" not in pattern:
        raise BakeError(pattern, "one file per face needs {face} in the output path (e.g. sky_{face}.exr)")
    from bake.fileio import atomic_set

    paths = [pattern.replace("{face}", n) for n in names]
    with atomic_set():  # the faces are renamed into place together, or none is
        for p, face in zip(paths, faces):
            write_image(p, face, attrs=dict(attrs, **{"bake:face": Path(p).stem}), **opts)
    return paths
