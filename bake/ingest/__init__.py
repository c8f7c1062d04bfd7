"""Ingest: any image OpenImageIO reads (or a procedural environment) -> EnvMap.

- Float files (.hdr, .exr, .pfm, float TIFF) are taken as linear in the input colour space
  (default linear Rec.709). Integer files (8/16-bit PNG, JPEG, TIFF) are decoded by OpenColorIO
  from their declared colour space (default sRGB) to linear.  Everything then goes through one
  OpenColorIO transform into the working space (linear Rec.709 by default, ACEScg selectable),
  using OCIO's built-in CG config, so nothing must be installed or downloaded.
- Non-finite or negative pixels follow an explicit policy: `error` (default: fail with the count
  and the first location), `zero` or `neighbour` (replace and log how many were changed).
- The layout comes from the aspect ratio (2:1 lat-long, 4:3 / 3:4 crosses, 6:1 / 1:6 strips),
  or from `from_layout`; square images are ambiguous (sphere, angular, octahedral) and need it.
  A folder, or a path with `{face}`, holds one file per face.
"""

from pathlib import Path

import numpy as np

from bake import layouts
from bake.envmap import EnvMap
from bake.errors import InputError
from bake.ingest.policy import NONFINITE_POLICIES, apply_policy  # noqa: F401 (part of ingest's API)
from bake.layouts import cube


OCIO_CONFIG = "ocio://cg-config-latest"
WORKING_SPACES = {"lin_rec709": "Linear Rec.709 (sRGB)", "acescg": "ACEScg"}
DEFAULT_FLOAT_SPACE = "Linear Rec.709 (sRGB)"
DEFAULT_INTEGER_SPACE = "sRGB Encoded Rec.709 (sRGB)"
# --from values: layouts plus the cube's file packings
FROM_CHOICES = layouts.forms()  # --from values: layouts, the cube's file packings, faces
PARABOLOID_FACES = layouts.get("paraboloid").face_names

# Aspect ratio (w, h) reduced -> layout or packing name
_ASPECTS = {(2, 1): "latlong", (4, 3): "hcross", (3, 4): "vcross", (6, 1): "hstrip", (1, 6): "vstrip"}
_EXPECTED = "2:1 lat-long, 4:3 horizontal cross, 3:4 vertical cross, 6:1 / 1:6 strip, or a square map with --from sphere|angular|octahedral"


def load(spec, from_layout=None, nonfinite="error", colorspace=None, working="lin_rec709", size=None) -> EnvMap:
    """Read `spec` (a file, a folder of faces, a `{face}` pattern or `procedural:...`)."""
    spec = str(spec)
    if working not in WORKING_SPACES:
        raise InputError("--working-space", f"unknown working space {working!r} (expected one of {', '.join(WORKING_SPACES)})")
    if nonfinite not in NONFINITE_POLICIES:
        raise InputError("--nonfinite", f"unknown policy {nonfinite!r} (expected one of {', '.join(NONFINITE_POLICIES)})")
    if from_layout is not None and from_layout not in FROM_CHOICES:
        raise InputError("--from", f"unknown layout {from_layout!r} (expected one of {', '.join(FROM_CHOICES)})")
    from bake.gates import inputs

    inputs.check(spec, size=size)
    if spec.startswith("procedural:"):
        from bake.ingest import procedural

        env = procedural.make(spec, size=size)
        if working != "lin_rec709":
            env.data = _ocio(env.data, DEFAULT_FLOAT_SPACE, WORKING_SPACES[working]).astype(np.float32)
        env.meta.update(working_space=WORKING_SPACES[working])
        return env

    path = Path(spec)
    if "{face}" in spec or path.is_dir():
        return _load_faces(spec, from_layout, nonfinite, colorspace, working)
    pixels, info = read_image(path, colorspace, working)
    pixels, fixed = apply_policy(pixels, nonfinite, spec)
    info["nonfinite_fixed"] = fixed
    return _to_envmap(pixels, from_layout, spec, info)


def read_image(path, colorspace=None, working="lin_rec709"):
    """(H, W, 3) float32 linear pixels in the working space and what was assumed about them."""
    import OpenImageIO as oiio

    from bake.gates import budget, inputs, outputs

    path = Path(path)
    st = inputs.check_file(path, "expected an image file, a folder of faces or procedural:NAME")
    if st.st_size == 0:
        raise InputError(path, "file is empty (expected an image OpenImageIO reads)")
    outputs.protect(path)
    try:
        inp = oiio.ImageInput.open(str(path))
    except (UnicodeDecodeError, RuntimeError, ValueError) as exc:  # OIIO's error text is not always UTF-8
        raise InputError(path, f"cannot read image: {_oiio_error(exc)} (expected a format OpenImageIO reads)") from None
    if inp is None:
        raise InputError(path, f"cannot read image: {_oiio_error(_geterror(oiio))} (expected a format OpenImageIO reads)")
    try:
        spec = inp.spec()
        if spec.width < 1 or spec.height < 1 or spec.nchannels < 1:
            raise InputError(path, f"image is {spec.width}x{spec.height} with {spec.nchannels} channel(s) "
                                   "(expected a non-empty image)")
        budget.check(spec.width * spec.height * max(3, min(spec.nchannels, 4)) * budget.PER_IMAGE_SAMPLE, path,
                     f"reading a {spec.width}x{spec.height} image")
        # the channels kept, and no more: RGB of RGBA (no strided copy to drop alpha), the grey
        # channel of grey + alpha
        keep = 3 if spec.nchannels >= 3 else 1
        try:
            pixels = inp.read_image(0, 0, 0, keep, "float")
            err = _geterror(inp)
        except (UnicodeDecodeError, RuntimeError, ValueError) as exc:
            pixels, err = None, str(exc)
        if pixels is None or err:
            raise InputError(path, f"cannot read pixels: {_oiio_error(err or _geterror(oiio))} (file truncated or corrupt?)")
        fmt = str(spec.format)
        is_float = spec.format.basetype in (oiio.FLOAT, oiio.HALF, oiio.DOUBLE)
        declared = spec.getattribute("oiio:ColorSpace")
        file_format = inp.format_name()
    finally:
        inp.close()
    pixels = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, -1)
    channels = min(spec.nchannels, 4)
    if keep == 1:
        pixels = np.repeat(pixels, 3, axis=2)  # grey (and alpha): replicate grey; alpha is not radiance
    if colorspace:
        source = colorspace
        how = "given with --colorspace"
    elif is_float:
        source = DEFAULT_FLOAT_SPACE
        how = "float pixels are taken as linear"
    else:
        source = _ocio_name(declared) or DEFAULT_INTEGER_SPACE
        how = f"declared by the file ({declared})" if _ocio_name(declared) else "default for integer pixels"
    target = WORKING_SPACES[working]
    if source != target:
        pixels = _ocio(pixels, source, target, where=path)
    info = {
        "source": str(path),
        "file_format": file_format,
        "pixel_type": fmt,
        "channels": channels,
        "colorspace": source,
        "colorspace_assumed": how,
        "working_space": target,
    }
    return np.ascontiguousarray(pixels, dtype=np.float32), info


def _geterror(obj):
    """OpenImageIO's error text; it may hold bytes of a corrupt header that are not UTF-8."""
    try:
        return obj.geterror()
    except UnicodeDecodeError as exc:
        return exc.object.decode("utf-8", "replace") if isinstance(exc.object, bytes) else "unreadable error text"


def _oiio_error(msg):
    msg = " ".join(str(msg).split())
    return msg[:200] if msg else "unknown error"


def _ocio_name(declared):
    """OIIO's colour-space tag -> an OCIO colour space of the built-in config, if known."""
    if not declared:
        return None
    d = str(declared).lower()
    if d in ("srgb", "srgb_rec709_scene", "srgb_texture", "srgb rec.709") or d.startswith("srgb"):
        return DEFAULT_INTEGER_SPACE
    if d in ("linear", "lin_rec709", "lin_srgb", "scene_linear") or "linear rec.709" in d:
        return DEFAULT_FLOAT_SPACE
    if "acescg" in d:
        return "ACEScg"
    return None


def _ocio(pixels, source, target, where="--colorspace"):
    import PyOpenColorIO as ocio

    config = ocio.Config.CreateFromFile(OCIO_CONFIG)
    names = set(config.getColorSpaceNames())
    for name in (source, target):
        if name not in names:
            raise InputError(where, f"unknown colour space {name!r} (expected a colour space of OCIO's built-in CG config, e.g. {DEFAULT_INTEGER_SPACE!r})")
    cpu = config.getProcessor(source, target).getDefaultCPUProcessor()
    out = np.ascontiguousarray(pixels, dtype=np.float32).copy()
    cpu.applyRGB(out)
    return out


def detect_layout(h, w, where="input"):
    g = np.gcd(h, w)
    aspect = (w // g, h // g)
    if aspect in _ASPECTS:
        return _ASPECTS[aspect]
    if aspect == (1, 1):
        raise InputError(where, f"{w}x{h} is square, which is ambiguous (sphere, angular or octahedral): pass --from")
    raise InputError(where, f"cannot tell the layout of a {w}x{h} image (expected {_EXPECTED})")


def _to_envmap(pixels, from_layout, where, info):
    h, w = pixels.shape[:2]
    kind = from_layout or detect_layout(h, w, where)
    info["layout_detected"] = from_layout is None
    if kind in cube.PACKINGS:
        faces = cube.unpack(pixels, kind, where)
        info["packing"] = kind
        return EnvMap("cube", faces, info)
    if kind == "latlong":
        if w != 2 * h:
            raise InputError(where, f"{w}x{h} is not a lat-long (expected width = 2 x height)")
        return EnvMap("latlong", pixels[None], info)
    if kind == "paraboloid":
        if w != 2 * h:
            raise InputError(where, f"{w}x{h} is not a dual paraboloid (expected two square faces side by side, 2:1)")
        return EnvMap("paraboloid", np.stack([pixels[:, :h], pixels[:, h:]]), info)
    if kind == "cube":
        packing = detect_layout(h, w, where)
        if packing not in cube.PACKINGS:
            raise InputError(where, f"{w}x{h} is not a cube packing (expected 4:3 / 3:4 cross or 6:1 / 1:6 strip)")
        info["packing"] = packing
        return EnvMap("cube", cube.unpack(pixels, packing, where), info)
    if kind == "faces":
        raise InputError(where, "--from faces needs a folder of six files or a path with {face}")
    if h != w:
        raise InputError(where, f"{w}x{h} is not square (expected a square {kind} map)")
    if kind == "octahedral" and w % 2:
        raise InputError(where, f"{w}x{h} octahedral map has an odd size (expected an even size)")
    return EnvMap(kind, pixels[None], info)


def _face_files(spec, names, aliases):
    """Face name -> path for a `{face}` pattern or a folder holding one file per face."""
    found = {}
    if "{face}" in spec:
        for name in names:
            candidates = [Path(spec.replace("{face}", a)) for a in aliases.get(name, (name,))]
            hit = next((p for p in candidates if p.exists()), None)
            if hit is None:
                raise InputError(spec, f"no file for face {name} (expected {candidates[0]})")
            found[name] = hit
        return found
    folder = Path(spec)
    # hidden files (".px.exr", macOS "._px.exr", bake's own ".px.bk....part.exr" temporaries) are
    # never faces; two files for one face would make the choice depend on the listing order
    files = {}
    for p in sorted(folder.iterdir()):
        if p.name.startswith(".") or not p.is_file():
            continue
        if p.stem.lower() in files and any(p.stem.lower() in aliases.get(n, (n,)) for n in names):
            raise InputError(folder, f"two files for face {p.stem.lower()}: {files[p.stem.lower()].name} and {p.name} "
                                     f"(expected one)")
        files[p.stem.lower()] = p
    for name in names:
        hit = next((files[a] for a in aliases.get(name, (name,)) if a in files), None)
        if hit is None:
            raise InputError(folder, f"no file for face {name} (expected one named {'/'.join(aliases.get(name, (name,)))}.<ext>)")
        found[name] = hit
    return found


def _load_faces(spec, from_layout, nonfinite, colorspace, working):
    if from_layout not in (None, "faces", "cube", "paraboloid"):
        raise InputError(spec, f"a folder or {{face}} pattern holds cube or paraboloid faces, not {from_layout}")
    if from_layout == "paraboloid":
        names, aliases, layout = PARABOLOID_FACES, {}, "paraboloid"
    else:
        names, aliases, layout = cube.FACE_NAMES, cube.FACE_ALIASES, "cube"
    files = _face_files(spec, names, aliases)
    faces, info = [], None
    for name in names:
        pixels, finfo = read_image(files[name], colorspace, working)
        pixels, fixed = apply_policy(pixels, nonfinite, files[name])
        if pixels.shape[0] != pixels.shape[1]:
            raise InputError(files[name], f"face is {pixels.shape[1]}x{pixels.shape[0]} (expected a square face)")
        if faces and pixels.shape != faces[0].shape:
            raise InputError(files[name], f"face is {pixels.shape[1]}x{pixels.shape[0]} (expected {faces[0].shape[1]}x{faces[0].shape[0]} like the others)")
        faces.append(pixels)
        info = info or finfo
        info["nonfinite_fixed"] = info.get("nonfinite_fixed", 0) + fixed
    info["source"] = spec
    info["faces"] = {n: str(files[n]) for n in names}
    info["layout_detected"] = from_layout is None
    data = np.stack(faces)
    return EnvMap(layout, cube.view_to_storage(data) if layout == "cube" else data, info)
