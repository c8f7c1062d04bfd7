"""The glTF 2.0 scene reader: a .gltf / .glb file (and its TOML sidecar) -> bake.scene.model.Scene.

What it reads. Section numbers are those of Khronos, "glTF 2.0 Specification" (2021), cited again
at the point of use:
  container  .gltf JSON with external buffers (relative URIs, percent-decoded, never absolute or
             outside the file's folder) or base64 data: URIs; .glb (sec. 4) with its BIN chunk.
             pygltflib parses the JSON; the GLB container and every accessor are decoded here with
             numpy (componentType, normalized, byteStride, byteOffset, count, type, sparse).
  geometry   the node hierarchy of the default scene, or every root node when `scene` is absent;
             each triangle primitive in world space (float64): positions by the node's world
             matrix, normals by its inverse transpose (renormalised), the winding flipped where
             the determinant is negative so front faces stay counter-clockwise (sec. 3.7.2.1).
             Strips and fans become triangle lists; points and lines are refused. Morph targets
             are applied at the node's (else the mesh's) default weights (sec. 3.7.2.2).
             TEXCOORD_0 / _1 are returned as stored: glTF's (0, 0) is the image's top-left corner.
  materials  metallic-roughness *factors*, emissiveFactor x KHR_materials_emissive_strength,
             KHR_materials_sheen, _clearcoat, _specular (specularFactor), doubleSided. Textures
             are NOT read: a textured material is read as its factors alone. A primitive without a
             material gets index -1, glTF's default material (sec. 3.9.6; model.Material's
             defaults are that material).
  lights     KHR_lights_punctual on nodes: position = the node's world translation, direction =
             the node's world -Z; directional in lux, point and spot in candela; range and cone
             angles as the extension gives them (node scale does not change them).
             Area lights and a sun disk from node extras, see EXTRAS below; area lights with
             explicit placement from the sidecar's [[lights]].
  flags      lightmapped, static, casts_shadows, texel_density (texels per metre) per node,
             inherited down the hierarchy unless a child sets its own. A light's casts_shadows is
             its node's effective flag unless the area-light table sets it.

EXTRAS (node.extras.bake; any other extras key is left alone):
    {"lightmapped": true, "static": true, "casts_shadows": true, "texel_density": 64.0,
     "angular_radius": 0.00465,            # only on a node carrying a KHR directional light
     "light": {"kind": "rect" | "disk" | "sphere" | "tube", "color": [r, g, b], "intensity": nits,
               "width": w, "height": h,      # rect, in the node's XY plane, emitting along -Z
               "radius": r,                  # disk (XY plane, along -Z), sphere, tube
               "length": l,                  # tube, along the node's X axis
               "casts_shadows": true}}       # optional
  Sizes are in the node's local units, so the node's world scale applies (a disk, sphere or
  tube needs a uniform scale over its round axes, or it would not stay round).

SIDECAR (`read(path, sidecar)`, else `<scene stem>.bake.toml` beside the file when present):
    [scene]                    # merged into Scene.extras over the scene's own extras
    [nodes."<node name>"]      # the flag keys above; applies to every node of that name and
    lightmapped = true         # overrides that node's extras (its children still inherit it)
    [[lights]]                 # an area light placed explicitly, world space; also name,
    kind = "rect"              # radius (disk, sphere, tube), length (tube), casts_shadows
    intensity = 500.0          # nits
    color = [1.0, 1.0, 1.0]
    position = [0.0, 3.0, 0.0]
    direction = [0.0, -1.0, 0.0]   # the way it emits
    tangent = [1.0, 0.0, 0.0]      # rect: along the width; tube: the axis (disk, sphere: optional)
    width = 1.0
    height = 0.5
  Unknown tables, node names or keys are ConfigErrors naming them and the valid ones.

Deliberate departures from the letter of the spec:
  - absent normals are area-weighted vertex normals, not the flat normals sec. 3.7.2.1 asks for:
    the lightmap stages want one normal per shared vertex (a flat mesh gets its exact normal
    either way);
  - skins are not applied: a skinned mesh is read in its bind pose under its node (logged);
  - degenerate (zero-area) triangles are kept for the later stages and counted in the log
    (`degenerate_triangles` gives the mask).
Every problem with the file is one InputError(file, "<where>: <what> (expected ...)"), every
problem with the sidecar one ConfigError(sidecar, ...); no traceback for any input.
"""

import base64
import binascii
import difflib
import json
import logging
import math
import posixpath
import re
import struct
import tomllib
import urllib.parse
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pygltflib

from bake.errors import ConfigError, InputError
from bake.scene.model import Light, Material, MeshInstance, Scene

log = logging.getLogger("bake.scene")

# sec. 3.6.2.2, "Accessor Data Types"
COMPONENT_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
COMPONENT_NAMES = {5120: "byte", 5121: "unsigned byte", 5122: "short", 5123: "unsigned short", 5125: "unsigned int", 5126: "float"}
TYPE_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
# sec. 3.11, the normalized-integer table: f = max(c / (2^(b-1) - 1), -1) signed, c / (2^b - 1) unsigned
NORMALIZED_DIVISORS = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}

FLOAT = (5126,)
UNSIGNED_NORMALIZED = (5121, 5123)
INDEX_COMPONENTS = (5121, 5123, 5125)

# sec. 3.7.2.1 topology types
MODE_NAMES = {0: "POINTS", 1: "LINES", 2: "LINE_LOOP", 3: "LINE_STRIP", 4: "TRIANGLES", 5: "TRIANGLE_STRIP", 6: "TRIANGLE_FAN"}

GLB_MAGIC = 0x46546C67  # sec. 4.4.2: ASCII "glTF"
GLB_JSON = 0x4E4F534A  # sec. 4.4.3: "JSON"
GLB_BIN = 0x004E4942  # sec. 4.4.3: "BIN\0"

# Extensions a file may *require* (extensionsRequired): the ones read here, plus the ones that only
# concern textures, which are not read at all. Any other required one changes what the file means.
REQUIRED_OK = (
    "KHR_lights_punctual", "KHR_materials_clearcoat", "KHR_materials_emissive_strength", "KHR_materials_sheen",
    "KHR_materials_specular", "KHR_mesh_quantization", "KHR_texture_basisu", "KHR_texture_transform",
    "EXT_texture_webp", "EXT_texture_avif",
)
MATERIAL_EXTENSIONS_READ = ("KHR_materials_clearcoat", "KHR_materials_emissive_strength", "KHR_materials_sheen", "KHR_materials_specular")

FLAG_KEYS = ("casts_shadows", "lightmapped", "static", "texel_density")
# extras.bake.lightmap is the reference bake's own glTF copy writes (bake.products.lightmap.gltf):
# read back without complaint, not used by the reader.
EXTRAS_KEYS = FLAG_KEYS + ("angular_radius", "light", "lightmap")
AREA_KINDS = ("rect", "disk", "sphere", "tube")
AREA_SIZES = {"rect": ("width", "height"), "disk": ("radius",), "sphere": ("radius",), "tube": ("radius", "length")}
SIDECAR_TABLES = ("lights", "nodes", "scene")
SIDECAR_LIGHT_KEYS = ("casts_shadows", "color", "direction", "height", "intensity", "kind", "length", "name",
                      "position", "radius", "tangent", "width")

# A rotation quaternion must be unit (sec. 3.5.3); JSON writers round to float32 or fewer digits, so
# one within this of unit length is renormalised; farther off it is a broken file, not rounding.
QUATERNION_TOLERANCE = 1e-3
# Relative agreement asked of the scales along a disk's, sphere's or tube's round axes: float32
# matrices hold ~7 digits, so equal scales agree to ~1e-7; 1e-5 leaves room for composed parents.
ROUND_SCALE_TOLERANCE = 1e-5
# A triangle is degenerate when |e1 x e2| <= this x (longest edge)^2, i.e. sin(angle) below it:
# float32 vertices carry relative errors ~6e-8, so a collinear triple lands within ~1e-7 of zero.
DEGENERATE_SINE = 1e-7
# Normals go through the inverse transpose; past this condition number the inverse has no correct
# digits left in float64 (eps 2.2e-16) and the normals would be noise.
SINGULAR_CONDITION = 1e12
# An accessor without a bufferView is zeros of its count (sec. 3.6.2.3), so its count alone sets the
# memory it takes; past 2^26 elements (more vertices than any baked mesh) it is a broken file.
MAX_ZERO_FILLED = 1 << 26


class _Invalid(Exception):
    """A problem found while reading; `read` turns it into InputError(file) or ConfigError(sidecar)."""


@contextmanager
def reporting(error_type, where):
    try:
        yield
    except _Invalid as e:
        raise error_type(where, _one_line(str(e))) from None


def _one_line(text):
    return " ".join(str(text).split())


def _shortlist(names, limit=8):
    names = sorted(set(names))
    if not names:
        return "(none)"
    head = ", ".join(repr(n) for n in names[:limit])
    return head + (f", ... ({len(names) - limit} more)" if len(names) > limit else "")


def _hint(name, names):
    close = difflib.get_close_matches(str(name), [str(n) for n in names], n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


# ---- small typed readers: each raises _Invalid("<what>: <value> (expected ...)") ----

def _is_int(v):
    return isinstance(v, int) and not isinstance(v, bool)


def _index(v, n, what):
    if not _is_int(v) or not 0 <= v < n:
        raise _Invalid(f"{what}: {v!r} is not a valid index (expected an integer in [0, {n}))")
    return v


def _count(v, what, minimum=0):
    if not _is_int(v) or v < minimum:
        raise _Invalid(f"{what}: {v!r} (expected an integer >= {minimum})")
    return v


def _number(v, what, lo=None, hi=None, lo_open=False, hi_open=False, expected=None):
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
    if ok and lo is not None:
        ok = v > lo if lo_open else v >= lo
    if ok and hi is not None:
        ok = v < hi if hi_open else v <= hi
    if not ok:
        if expected is None:
            lo_s = "" if lo is None else f"{'>' if lo_open else '>='} {lo:g}"
            hi_s = "" if hi is None else f"{'<' if hi_open else '<='} {hi:g}"
            expected = "a finite number" + (" " + " and ".join(s for s in (lo_s, hi_s) if s) if lo_s or hi_s else "")
        raise _Invalid(f"{what}: {v!r} (expected {expected})")
    return float(v)


def _vector(v, n, what, lo=None, hi=None):
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise _Invalid(f"{what}: {v!r} (expected {n} numbers)")
    return np.array([_number(x, f"{what}[{k}]", lo, hi) for k, x in enumerate(v)], dtype=np.float64)


def _numbers(v, what):
    if not isinstance(v, list):
        raise _Invalid(f"{what}: {v!r} (expected a list of numbers)")
    return _vector(v, len(v), what)


def _boolean(v, what):
    if not isinstance(v, bool):
        raise _Invalid(f"{what}: {v!r} (expected true or false)")
    return v


def _table(v, what):
    if not isinstance(v, dict):
        raise _Invalid(f"{what}: {v!r} is not an object (expected an object of keys)")
    return v


def _known_keys(table, allowed, what):
    for key in table:
        if key not in allowed:
            raise _Invalid(f"{what}.{key}: unknown key{_hint(key, allowed)} (expected one of: {', '.join(allowed)})")


def _unit(v, what):
    length = float(np.linalg.norm(v))
    if not length > 0.0:  # a zero vector has no direction: a collapsed transform or a typo
        raise _Invalid(f"{what}: {v.tolist()} has zero length (expected a direction)")
    return v / length


# ---- container: .gltf JSON or .glb (sec. 4) ----

@dataclass
class _Doc:
    path: Path
    gltf: pygltflib.GLTF2
    raw: dict  # the JSON object itself, for what pygltflib drops (node.weights)
    bin_chunk: bytes = None
    buffers: dict = field(default_factory=dict)


def load_document(path):
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(path, "no such file (expected a .gltf or .glb scene)") from None
    except OSError as e:
        raise InputError(path, f"cannot be read: {e.strerror or e} (expected a readable .gltf or .glb file)") from None
    bin_chunk = None
    is_glb = len(data) >= 4 and struct.unpack_from("<I", data)[0] == GLB_MAGIC  # sec. 4.4.2
    if path.suffix.lower() == ".glb" and not is_glb:
        raise InputError(path, f"not a GLB file: magic {data[:4]!r} (expected b'glTF')")
    if is_glb:
        text, bin_chunk = _glb_chunks(data, path)
    else:
        text = data
    try:
        text = text.decode("utf-8-sig")  # sec. 2.7: UTF-8; a byte-order mark is tolerated
    except UnicodeDecodeError as e:
        raise InputError(path, f"not a glTF or GLB file: not UTF-8 text at byte {e.start} "
                               "(expected glTF JSON, or a GLB starting with the magic 'glTF')") from None
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(path, f"not a glTF or GLB file: bad JSON at line {e.lineno} column {e.colno}: {e.msg} "
                               "(expected glTF JSON, or a GLB starting with the magic 'glTF')") from None
    except RecursionError:
        raise InputError(path, "not a glTF file: JSON nested too deeply to parse (expected a glTF document)") from None
    if not isinstance(raw, dict):
        raise InputError(path, "not a glTF file: the JSON is not an object (expected a glTF object with an asset)")
    _check_asset(raw, path)
    _check_shape(raw, path)
    try:
        gltf = pygltflib.GLTF2.from_json(text)
    except Exception as e:  # pygltflib raises whatever its dataclass decoder meets on ill-typed JSON
        raise InputError(path, f"not a valid glTF document: {type(e).__name__}: {_one_line(e)} "
                               "(expected the glTF 2.0 schema's property types)") from None
    return _Doc(path=path, gltf=gltf, raw=raw, bin_chunk=bin_chunk)


def _glb_chunks(data, path):
    """(JSON bytes, BIN bytes or None) of a GLB: sec. 4.4.2 header, sec. 4.4.3 chunks."""
    def bad(what):
        return InputError(path, f"not a valid GLB: {what}")

    if len(data) < 20:
        raise bad(f"{len(data)} bytes (expected a 12-byte header and a JSON chunk)")
    _, version, length = struct.unpack_from("<III", data, 0)
    if version != 2:
        raise bad(f"container version {version} (expected 2)")
    if length > len(data):
        raise bad(f"header says {length} bytes but the file has {len(data)} (expected a complete file)")
    chunks, offset = [], 12
    while offset + 8 <= length:
        chunk_length, chunk_type = struct.unpack_from("<II", data, offset)
        if offset + 8 + chunk_length > length:
            raise bad(f"chunk {len(chunks)} runs past the end of the file (expected chunkLength within the file)")
        chunks.append((chunk_type, data[offset + 8: offset + 8 + chunk_length]))
        offset += 8 + chunk_length
    if not chunks or chunks[0][0] != GLB_JSON:
        raise bad("the first chunk is not JSON (expected the JSON chunk first)")
    # sec. 4.4.3: unknown chunk types are ignored; the BIN chunk, if any, is the second one
    bin_chunk = chunks[1][1] if len(chunks) > 1 and chunks[1][0] == GLB_BIN else None
    return chunks[0][1], bin_chunk


_VERSION = re.compile(r"^(0|[1-9][0-9]{0,8})\.(0|[1-9][0-9]{0,8})$")


def _check_asset(raw, path):
    """sec. 3.2: `asset.version` "major.minor" is required; major 2 is read, minVersion at most 2.0."""
    asset = raw.get("asset")
    if not isinstance(asset, dict) or "version" not in asset:
        raise InputError(path, "not a glTF file: no asset.version (expected a glTF 2.0 asset object)")
    version, min_version = asset.get("version"), asset.get("minVersion")
    m = _VERSION.match(version) if isinstance(version, str) else None
    if m is None or m.group(1) != "2":
        raise InputError(path, f"asset.version {version!r} is not supported (expected glTF \"2.x\")")
    if min_version is not None:
        mm = _VERSION.match(min_version) if isinstance(min_version, str) else None
        if mm is None or (int(mm.group(1)), int(mm.group(2))) > (2, 0):
            raise InputError(path, f"asset.minVersion {min_version!r} is not supported (expected at most \"2.0\")")
    required = raw.get("extensionsRequired", [])
    if not isinstance(required, list):
        raise InputError(path, f"extensionsRequired: {required!r} (expected a list of extension names)")
    missing = sorted(str(e) for e in required if e not in REQUIRED_OK)
    if missing:
        raise InputError(path, f"requires extension(s) {', '.join(missing)} that bake does not read "
                               f"(expected only: {', '.join(REQUIRED_OK)})")


TOP_LEVEL_ARRAYS = ("accessors", "animations", "bufferViews", "buffers", "cameras", "images", "materials", "meshes",
                    "nodes", "samplers", "scenes", "skins", "textures")


def _check_shape(raw, path):
    """The JSON's arrays hold objects, and meshes their primitives with an attributes object:
    checked here so a mistyped file gets a message naming the property, not pygltflib's."""
    def show(v):
        return _one_line(json.dumps(v))[:60]

    for name in TOP_LEVEL_ARRAYS:
        items = raw.get(name, [])
        if not isinstance(items, list):
            raise InputError(path, f"{name}: {show(items)} (expected a list of objects)")
        for k, item in enumerate(items):
            if not isinstance(item, dict):
                raise InputError(path, f"{name}[{k}]: {show(item)} (expected an object)")
    for k, mesh in enumerate(raw.get("meshes", [])):
        primitives = mesh.get("primitives")
        if not isinstance(primitives, list) or not primitives:
            raise InputError(path, f"meshes[{k}].primitives: {show(primitives)} (expected a non-empty list of primitives)")
        for p, prim in enumerate(primitives):
            what = f"meshes[{k}].primitives[{p}]"
            if not isinstance(prim, dict) or not isinstance(prim.get("attributes"), dict):
                raise InputError(path, f"{what}: {show(prim)} (expected an object with an attributes object)")
            targets = prim.get("targets", [])
            if not isinstance(targets, list) or not all(isinstance(t, dict) for t in targets):
                raise InputError(path, f"{what}.targets: {show(targets)} (expected a list of objects)")
    if not isinstance(raw.get("extensions", {}), dict):
        raise InputError(path, f"extensions: {show(raw['extensions'])} (expected an object)")


# ---- buffers, buffer views, accessors (sec. 3.6) ----

def _buffer(doc, i):
    """Bytes of buffers[i], at least byteLength long (sec. 3.6.1.1), cut to byteLength."""
    if i in doc.buffers:
        return doc.buffers[i]
    what = f"buffers[{i}]"
    buf = doc.gltf.buffers[i]
    n = _count(buf.byteLength, f"{what}.byteLength", 1)
    uri = buf.uri
    if uri is None:
        # sec. 3.6.1.2: only the first buffer of a GLB may leave its uri out: it is the BIN chunk
        if i != 0 or doc.bin_chunk is None:
            raise _Invalid(f"{what}: no uri and no GLB BIN chunk (expected a uri, or buffer 0 of a .glb with a BIN chunk)")
        data = doc.bin_chunk
        source = "the GLB BIN chunk"
    elif not isinstance(uri, str):
        raise _Invalid(f"{what}.uri: {uri!r} (expected a string)")
    elif uri.startswith("data:"):
        data = _data_uri(uri, what)
        source = "its data: URI"
    else:
        file = _resolve_uri(doc.path, uri, what)
        try:
            data = file.read_bytes()
        except FileNotFoundError:
            raise _Invalid(f"{what}: {uri!r} not found beside the scene (expected {file})") from None
        except OSError as e:
            raise _Invalid(f"{what}: {uri!r} cannot be read: {e.strerror or e} (expected a readable file)") from None
        source = repr(uri)
    if len(data) < n:
        raise _Invalid(f"{what}: {source} holds {len(data)} bytes, short of byteLength {n} (expected at least {n})")
    doc.buffers[i] = memoryview(data)[:n]
    return doc.buffers[i]


def _data_uri(uri, what):
    # sec. 3.6.1.1: a buffer's data: URI is base64 with mediatype application/octet-stream or gltf-buffer
    head, sep, payload = uri.partition(",")
    if not sep or not head.endswith(";base64") or head[5:-7] not in ("application/octet-stream", "application/gltf-buffer"):
        raise _Invalid(f"{what}.uri: {uri[:48]!r}... (expected data:application/octet-stream;base64,...)")
    try:
        return base64.b64decode(payload, validate=True)
    except (binascii.Error, ValueError) as e:
        raise _Invalid(f"{what}.uri: bad base64 data: {e} (expected base64 payload)") from None


_SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")


def _resolve_uri(scene_path, uri, what):
    """sec. 2.8: a relative path, percent-decoded. Absolute paths, schemes (file:, http:, C:) and
    paths that climb out of the scene's folder are refused: a scene must not read arbitrary files."""
    decoded = urllib.parse.unquote(uri)
    relative = posixpath.normpath(decoded.replace("\\", "/"))
    if _SCHEME.match(decoded) or decoded.startswith(("/", "\\")) or relative == ".." or relative.startswith("../"):
        raise _Invalid(f"{what}.uri: {uri!r} is absolute or leaves the scene's folder "
                       "(expected a relative path inside the folder of the scene)")
    return scene_path.parent / relative


def _view(doc, i, what):
    """(bytes of bufferViews[i], byteStride or None), checked to lie inside its buffer."""
    views = doc.gltf.bufferViews
    _index(i, len(views), what)
    bv = views[i]
    b = _index(bv.buffer, len(doc.gltf.buffers), f"bufferViews[{i}].buffer")
    data = _buffer(doc, b)
    offset = _count(bv.byteOffset or 0, f"bufferViews[{i}].byteOffset")
    length = _count(bv.byteLength, f"bufferViews[{i}].byteLength", 1)
    if offset + length > len(data):
        raise _Invalid(f"bufferViews[{i}]: bytes {offset}..{offset + length} run past buffers[{b}] of {len(data)} bytes "
                       "(expected byteOffset + byteLength <= buffer.byteLength)")
    stride = None if bv.byteStride is None else _count(bv.byteStride, f"bufferViews[{i}].byteStride", 1)
    return data[offset: offset + length], stride


def read_accessor(doc, index, what, types, components, normalized=None):
    """accessors[index] as a float64 (count, components) array (sec. 3.6.2).

    `types` / `components` are the accessor types and componentTypes the attribute allows;
    `normalized` True / False demands that flag for integer components, None accepts either."""
    accessors = doc.gltf.accessors
    _index(index, len(accessors), what)
    acc = accessors[index]
    where = f"accessors[{index}] ({what})"
    ctype, atype = acc.componentType, acc.type
    if ctype not in COMPONENT_DTYPES or atype not in TYPE_COMPONENTS:
        raise _Invalid(f"{where}: componentType {ctype!r} type {atype!r} (expected a componentType of "
                       f"{sorted(COMPONENT_DTYPES)} and a type of {sorted(TYPE_COMPONENTS)})")
    if atype not in types or ctype not in components:
        allowed = ", ".join(COMPONENT_NAMES[c] for c in components)
        raise _Invalid(f"{where}: {atype} of {COMPONENT_NAMES[ctype]} (expected {'/'.join(types)} of {allowed})")
    is_normalized = _boolean(acc.normalized, f"{where}.normalized")
    if is_normalized and ctype not in NORMALIZED_DIVISORS:
        raise _Invalid(f"{where}: normalized {COMPONENT_NAMES[ctype]} (expected normalized only on 8/16-bit integers)")
    if ctype != 5126 and normalized is not None and is_normalized != normalized:
        raise _Invalid(f"{where}: normalized={str(is_normalized).lower()} (expected {str(normalized).lower()} here)")
    count = _count(acc.count, f"{where}.count", 1)
    k = TYPE_COMPONENTS[atype]
    dtype = np.dtype(COMPONENT_DTYPES[ctype]).newbyteorder("<")  # sec. 3.6.1.1: little endian
    element = dtype.itemsize * k

    if acc.bufferView is None:
        if count > MAX_ZERO_FILLED:
            raise _Invalid(f"{where}: count {count} without a bufferView (expected at most {MAX_ZERO_FILLED} zero-filled elements)")
        values = np.zeros((count, k), dtype)  # sec. 3.6.2.3: no bufferView -> zeros (then sparse)
    else:
        data, stride = _view(doc, acc.bufferView, f"{where}.bufferView")
        stride = element if stride is None else stride  # sec. 3.6.2.4: no byteStride -> tightly packed
        if stride < element or stride % dtype.itemsize:
            raise _Invalid(f"{where}: byteStride {stride} for {element}-byte elements "
                           f"(expected a multiple of {dtype.itemsize} and at least {element})")
        offset = _count(acc.byteOffset or 0, f"{where}.byteOffset")
        end = offset + stride * (count - 1) + element  # sec. 3.6.2.4: each accessor MUST fit its bufferView
        if end > len(data):
            raise _Invalid(f"{where}: reads bytes {offset}..{end} past bufferViews[{acc.bufferView}] of {len(data)} bytes "
                           "(expected byteOffset + stride * (count - 1) + element size <= bufferView.byteLength)")
        values = np.ndarray((count, k), dtype, buffer=data, offset=offset, strides=(stride, dtype.itemsize)).copy()

    if acc.sparse is not None:
        _apply_sparse(doc, acc.sparse, values, dtype, where)

    out = values.astype(np.float64)
    if is_normalized:  # sec. 3.11 table: signed values clamp at -1, as -128 / 127 < -1
        out /= NORMALIZED_DIVISORS[ctype]
        np.maximum(out, -1.0, out=out)
    return out


def _apply_sparse(doc, sparse, values, dtype, where):
    """sec. 3.6.2.3: replace values[indices] by the sparse values, in place."""
    count, k = values.shape
    n = _count(sparse.count, f"{where}.sparse.count", 1)
    if n > count:
        raise _Invalid(f"{where}.sparse.count: {n} (expected at most the accessor's count {count})")
    idx, val = sparse.indices, sparse.values
    if idx is None or val is None:
        raise _Invalid(f"{where}.sparse: missing indices or values (expected both)")
    if idx.componentType not in INDEX_COMPONENTS:
        raise _Invalid(f"{where}.sparse.indices.componentType: {idx.componentType!r} (expected one of {list(INDEX_COMPONENTS)})")
    idtype = np.dtype(COMPONENT_DTYPES[idx.componentType]).newbyteorder("<")

    def packed(ref, dt, n_items, name):  # sparse data is tightly packed (no byteStride)
        data, _ = _view(doc, ref.bufferView, f"{where}.sparse.{name}.bufferView")
        offset = _count(ref.byteOffset or 0, f"{where}.sparse.{name}.byteOffset")
        if offset + n_items * dt.itemsize > len(data):
            raise _Invalid(f"{where}.sparse.{name}: reads bytes {offset}..{offset + n_items * dt.itemsize} past its "
                           f"bufferView of {len(data)} bytes (expected the {n_items} items inside it)")
        return np.frombuffer(data, dt, count=n_items, offset=offset)

    indices = packed(idx, idtype, n, "indices").astype(np.int64)
    if np.any(np.diff(indices) <= 0) or indices[-1] >= count:
        raise _Invalid(f"{where}.sparse.indices: not strictly increasing below {count} "
                       "(expected strictly increasing indices into the accessor)")
    values[indices] = packed(val, dtype, n * k, "values").reshape(n, k)


# ---- nodes and transforms (sec. 3.5) ----

def _local_matrix(node, what):
    """sec. 3.5.3: `matrix` (column-major) or T * R * S, rotation a unit quaternion (x, y, z, w)."""
    trs = (node.translation, node.rotation, node.scale)
    if node.matrix is not None:
        if any(v is not None for v in trs):
            raise _Invalid(f"{what}: both matrix and translation/rotation/scale (expected one or the other)")
        m = _vector(node.matrix, 16, f"{what}.matrix").reshape(4, 4).T  # column-major -> row-major
        if np.max(np.abs(m[3] - [0.0, 0.0, 0.0, 1.0])) > 1e-6:  # sec. 3.5.3: decomposable to TRS
            raise _Invalid(f"{what}.matrix: last row {m[3].tolist()} (expected an affine matrix, last row 0 0 0 1)")
        m[3] = [0.0, 0.0, 0.0, 1.0]
        return m
    t = np.zeros(3) if node.translation is None else _vector(node.translation, 3, f"{what}.translation")
    s = np.ones(3) if node.scale is None else _vector(node.scale, 3, f"{what}.scale")
    q = np.array([0.0, 0.0, 0.0, 1.0]) if node.rotation is None else _vector(node.rotation, 4, f"{what}.rotation")
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        raise _Invalid(f"{what}.rotation: {q.tolist()} has length {norm:.6g} (expected a unit quaternion x, y, z, w)")
    m = np.eye(4)
    m[:3, :3] = quaternion_matrix(q / norm) * s  # R * S: column j of R scaled by s[j]
    m[:3, 3] = t
    return m


def quaternion_matrix(q):
    """3x3 rotation of the unit quaternion q = (x, y, z, w), w the scalar (glTF's order, sec. 3.5.3)."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def walk(doc):
    """[(node index, world matrix 4x4, parent index or None)] of the scene, depth-first pre-order."""
    gltf = doc.gltf
    nodes = gltf.nodes
    parent = {}
    for i, node in enumerate(nodes):
        children = node.children or []
        if not isinstance(children, list):
            raise _Invalid(f"nodes[{i}].children: {children!r} (expected a list of node indices)")
        for c in children:
            _index(c, len(nodes), f"nodes[{i}].children")
            if c in parent or c == i:  # sec. 3.5.2: disjoint strict trees
                raise _Invalid(f"nodes[{c}]: child of nodes[{parent.get(c, i)}] and nodes[{i}] "
                               "(expected each node to have at most one parent)")
            parent[c] = i
    if gltf.scene is not None:
        s = _index(gltf.scene, len(gltf.scenes), "scene")
        roots = gltf.scenes[s].nodes or []
        if not isinstance(roots, list):
            raise _Invalid(f"scenes[{s}].nodes: {roots!r} (expected a list of node indices)")
        for r in roots:
            _index(r, len(nodes), f"scenes[{s}].nodes")
            if r in parent:  # sec. 3.5.1: scene nodes MUST be root nodes
                raise _Invalid(f"scenes[{s}].nodes: nodes[{r}] is a child of nodes[{parent[r]}] (expected root nodes)")
    else:
        roots = [i for i in range(len(nodes)) if i not in parent]

    # sec. 3.5.2: no cycles. A cycle has no root, so it is whatever no root reaches.
    reached, frontier = set(), [i for i in range(len(nodes)) if i not in parent]
    while frontier:
        i = frontier.pop()
        reached.add(i)
        frontier.extend(nodes[i].children or [])
    if len(reached) < len(nodes):
        cyclic = sorted(set(range(len(nodes))) - reached)
        raise _Invalid(f"nodes{cyclic[:8]}: in a cycle of children (expected a node hierarchy of disjoint trees)")

    out, seen = [], set()
    stack = [(r, np.eye(4), None) for r in reversed(roots)]
    while stack:
        i, parent_world, p = stack.pop()
        if i in seen:  # a root listed twice in the scene
            raise _Invalid(f"nodes[{i}]: listed twice in the scene (expected each root node once)")
        seen.add(i)
        local = _local_matrix(nodes[i], f"nodes[{i}]")
        with np.errstate(over="ignore", invalid="ignore"):  # overflow is tested just below
            world = parent_world @ local  # sec. 3.5.3: parent global x local
        if not np.isfinite(world).all():  # finite factors whose product overflows float64
            raise _Invalid(f"nodes[{i}]: the world transform overflows (expected scales whose product is finite)")
        out.append((i, world, p))
        for c in reversed(nodes[i].children or []):
            stack.append((c, world, i))
    return out


def node_name(doc, i):
    name = doc.gltf.nodes[i].name
    return name if isinstance(name, str) and name else f"nodes[{i}]"


# ---- geometry (sec. 3.7) ----

def triangles_from_mode(mode, vertex_indices, what):
    """(m, 3) triangles of a primitive's index list by its topology (sec. 3.7.2.1)."""
    v = vertex_indices
    n = len(v)
    if mode == 4:  # TRIANGLES: p_i = {v_3i, v_3i+1, v_3i+2}
        if n == 0 or n % 3:
            raise _Invalid(f"{what}: {n} indices for TRIANGLES (expected a non-zero multiple of 3)")
        return v.reshape(-1, 3)
    if mode in (5, 6):
        if n < 3:
            raise _Invalid(f"{what}: {n} indices for {MODE_NAMES[mode]} (expected at least 3)")
        i = np.arange(n - 2)
        if mode == 5:  # TRIANGLE_STRIP: p_i = {v_i, v_i+(1+i%2), v_i+(2-i%2)}
            return np.stack([v[i], v[i + 1 + i % 2], v[i + 2 - i % 2]], axis=1)
        return np.stack([v[i + 1], v[i + 2], np.full(n - 2, v[0])], axis=1)  # FAN: {v_i+1, v_i+2, v_0}
    if mode in MODE_NAMES:
        raise _Invalid(f"{what}: mode {mode} ({MODE_NAMES[mode]}) has no surface to bake (expected triangles: mode 4, 5 or 6)")
    raise _Invalid(f"{what}: unknown primitive mode {mode!r} (expected 0..6; 4, 5 or 6 for triangles)")


def degenerate_triangles(positions, faces):
    """Boolean (m,) mask of zero-area triangles: repeated vertices, or sin(angle) <= DEGENERATE_SINE."""
    p0, p1, p2 = positions[faces[:, 0]], positions[faces[:, 1]], positions[faces[:, 2]]
    cross = np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1)
    longest = np.max([np.einsum("ij,ij->i", e, e) for e in (p1 - p0, p2 - p1, p0 - p2)], axis=0)
    return cross <= DEGENERATE_SINE * longest


def vertex_normals(positions, faces):
    """Area-weighted vertex normals: sum over a vertex's triangles of (p1 - p0) x (p2 - p0), whose
    length is twice the area, normalised. (n, 3) unit, and a count of vertices that got no direction."""
    p0, p1, p2 = positions[faces[:, 0]], positions[faces[:, 1]], positions[faces[:, 2]]
    face_n = np.cross(p1 - p0, p2 - p0)
    n = np.zeros_like(positions)
    for axis in range(3):
        w = np.repeat(face_n[:, axis], 3)
        n[:, axis] = np.bincount(faces.ravel(), weights=w, minlength=len(positions))
    length = np.linalg.norm(n, axis=1)
    # A vertex used by no triangle, or only by zero-area or opposite-facing ones, has no normal of
    # its own; it gets +Y so nothing downstream meets NaN. No texel samples it (its triangles have
    # no area, or it is in none), so the choice never shows; the count is logged.
    lost = ~(length > 0.0)
    n[lost] = [0.0, 1.0, 0.0]
    length[lost] = 1.0
    return n / length[:, None], int(lost.sum())


@dataclass
class _Primitive:
    """One primitive's data in mesh space, shared by every node that instances it."""

    positions: np.ndarray
    normals: np.ndarray
    uv0: np.ndarray
    uv1: np.ndarray
    faces: np.ndarray
    material: int


def _read_primitive(doc, m, p, weights):
    gltf = doc.gltf
    mesh = gltf.meshes[m]
    prim = mesh.primitives[p]
    label = f"meshes[{m}] {mesh.name!r} primitive {p}" if mesh.name else f"meshes[{m}] primitive {p}"
    quantized = "KHR_mesh_quantization" in (gltf.extensionsUsed or [])
    # sec. 3.7.2.1 attribute table (KHR_mesh_quantization widens positions, normals and UVs to integers)
    pos_types = FLOAT + ((5120, 5121, 5122, 5123) if quantized else ())
    nrm_types = FLOAT + ((5120, 5122) if quantized else ())
    uv_types = FLOAT + UNSIGNED_NORMALIZED + ((5120, 5122) if quantized else ())
    # pygltflib wraps a non-empty attributes object in its Attributes class and leaves {} a dict
    attrs = vars(prim.attributes) if isinstance(prim.attributes, pygltflib.Attributes) else dict(prim.attributes or {})
    if attrs.get("POSITION") is None:
        raise _Invalid(f"{label}: no POSITION attribute (expected vertex positions)")
    positions = read_accessor(doc, attrs["POSITION"], f"{label} POSITION", ("VEC3",), pos_types)
    n = len(positions)
    normals = None
    if attrs.get("NORMAL") is not None:
        normals = read_accessor(doc, attrs["NORMAL"], f"{label} NORMAL", ("VEC3",), nrm_types, normalized=True)
    uv = [None, None]
    for k in (0, 1):
        if attrs.get(f"TEXCOORD_{k}") is not None:
            uv[k] = read_accessor(doc, attrs[f"TEXCOORD_{k}"], f"{label} TEXCOORD_{k}", ("VEC2",), uv_types,
                                  normalized=None if quantized else True)
    for name, a in (("NORMAL", normals), ("TEXCOORD_0", uv[0]), ("TEXCOORD_1", uv[1])):
        if a is not None and len(a) != n:  # sec. 3.7.2.1: all attributes of a primitive share one count
            raise _Invalid(f"{label} {name}: {len(a)} values for {n} positions (expected the same count)")

    targets = prim.targets or []
    if not isinstance(targets, list):
        raise _Invalid(f"{label}.targets: {targets!r} (expected a list of morph targets)")
    if weights is not None and len(weights) and targets:  # sec. 3.7.2.2: base + sum_i w_i * target_i
        if len(weights) != len(targets):
            raise _Invalid(f"{label}: {len(weights)} morph weights for {len(targets)} targets (expected one weight per target)")
        for t, (w, target) in enumerate(zip(weights, targets)):
            if w == 0.0 or not isinstance(target, dict):
                continue
            for name, base in (("POSITION", positions), ("NORMAL", normals)):
                if target.get(name) is not None and base is not None:
                    delta = read_accessor(doc, target[name], f"{label} target {t} {name}", ("VEC3",), FLOAT + (5120, 5122))
                    if len(delta) != n:
                        raise _Invalid(f"{label} target {t} {name}: {len(delta)} values for {n} vertices (expected {n})")
                    base += w * delta

    if not np.isfinite(positions).all():  # sec. 3.6.2.2: NaN and infinities MUST NOT be present
        bad = int(np.argwhere(~np.isfinite(positions).all(axis=1))[0, 0])
        raise _Invalid(f"{label} POSITION: vertex {bad} is {positions[bad].tolist()} (expected finite positions)")
    for name, a in (("NORMAL", normals), ("TEXCOORD_0", uv[0]), ("TEXCOORD_1", uv[1])):
        if a is not None and not np.isfinite(a).all():
            raise _Invalid(f"{label} {name}: non-finite values (expected finite numbers)")

    if prim.indices is not None:
        index_values = read_accessor(doc, prim.indices, f"{label} indices", ("SCALAR",), INDEX_COMPONENTS, normalized=False)
        vertex_indices = index_values[:, 0].astype(np.int64)
        if len(vertex_indices) and (vertex_indices.max() >= n):
            raise _Invalid(f"{label} indices: index {int(vertex_indices.max())} out of range for {n} vertices "
                           f"(expected indices below {n})")
    else:
        vertex_indices = np.arange(n, dtype=np.int64)  # sec. 3.7.2.1: no indices -> [0, count)
    mode = prim.mode if prim.mode is not None else 4
    faces = triangles_from_mode(mode, vertex_indices, label)

    material = -1
    if prim.material is not None:
        material = _index(prim.material, len(gltf.materials), f"{label} material")
    return _Primitive(positions, normals, uv[0], uv[1], faces.astype(np.int64), material)


def _instances(doc, i, world, flags, cache, stats):
    """The MeshInstances of node i, in world space."""
    gltf = doc.gltf
    node = gltf.nodes[i]
    if node.mesh is None:
        return []
    m = _index(node.mesh, len(gltf.meshes), f"nodes[{i}].mesh")
    mesh = gltf.meshes[m]
    primitives = mesh.primitives  # a non-empty list, checked at load
    # sec. 3.7.2.2: node.weights (which pygltflib does not keep: read from the JSON) else mesh.weights
    raw_node = doc.raw["nodes"][i]
    weights = None
    if isinstance(raw_node, dict) and raw_node.get("weights") is not None:
        weights = _numbers(raw_node["weights"], f"nodes[{i}].weights")
    elif mesh.weights:
        weights = _numbers(mesh.weights, f"meshes[{m}].weights")
    if node.skin is not None:
        log.warning("%s: nodes[%d] %r is skinned; skinning is not applied (read in its bind pose under the node)",
                    doc.path, i, node_name(doc, i))

    A, t = world[:3, :3], world[:3, 3]
    if not np.any(A):
        # sec. 3.5.3 implementation note: a zero scale on all axes hides a node; it has no surface
        log.warning("%s: nodes[%d] %r has a zero world scale; its mesh is skipped", doc.path, i, node_name(doc, i))
        return []
    condition = np.linalg.cond(A)
    if not condition <= SINGULAR_CONDITION:
        raise _Invalid(f"nodes[{i}] {node_name(doc, i)!r}: world transform singular or nearly so (condition number "
                       f"{condition:.3g}) (expected an invertible scale: normals need the inverse transpose)")
    A_inv_T = np.linalg.inv(A).T
    flip = np.linalg.slogdet(A)[0] < 0.0  # the sign alone: det itself can overflow

    out = []
    for p in range(len(primitives)):
        key = (m, p, () if weights is None else tuple(weights))
        if key not in cache:
            cache[key] = _read_primitive(doc, m, p, weights)
        prim = cache[key]
        name = node_name(doc, i) if len(primitives) == 1 else f"{node_name(doc, i)}/{p}"
        with np.errstate(over="ignore", invalid="ignore"):  # overflow is tested just below
            positions = prim.positions @ A.T + t
        if not np.isfinite(positions).all():  # a huge node scale can overflow what was finite
            raise _Invalid(f"{name}: world positions overflow (expected finite positions after the node transform)")
        # sec. 3.7.2.1: a negative determinant makes the winding clockwise; swap to counter-clockwise
        faces = prim.faces[:, [0, 2, 1]] if flip else prim.faces.copy()
        if prim.normals is not None:
            normals = prim.normals @ A_inv_T.T  # n' = A^-T n, rows
            length = np.linalg.norm(normals, axis=1)
            if not np.all(length > 0.0):  # sec. 3.7.2.1: NORMAL holds normalized vectors
                raise _Invalid(f"{name} NORMAL: {int(np.sum(~(length > 0)))} zero-length normal(s) (expected unit normals)")
            normals = normals / length[:, None]
        else:
            normals, lost = vertex_normals(positions, faces)
            if lost:
                log.info("%s: %s: %d vertex normal(s) without any face area set to +Y", doc.path, name, lost)
        degenerate = int(degenerate_triangles(positions, faces).sum())
        if degenerate:
            stats["degenerate"] += degenerate
            log.info("%s: %s: %d degenerate triangle(s) of %d kept", doc.path, name, degenerate, len(faces))
        out.append(MeshInstance(
            name=name, node=i, mesh=m, primitive=p, positions=positions, normals=normals, indices=faces,
            material=prim.material, uv0=None if prim.uv0 is None else prim.uv0.copy(),
            uv1=None if prim.uv1 is None else prim.uv1.copy(), lightmapped=flags["lightmapped"],
            static=flags["static"], casts_shadows=flags["casts_shadows"], texel_density=flags["texel_density"],
            degenerate=degenerate))
    return out


# ---- materials (sec. 3.9 and the KHR_materials_* extensions) ----

def _material(doc, i):
    mat = doc.gltf.materials[i]
    what = f"materials[{i}]"
    name = mat.name if isinstance(mat.name, str) and mat.name else what
    pbr = mat.pbrMetallicRoughness
    out = Material(name=name)
    if pbr is not None:  # sec. 3.9.2: factors in [0, 1]
        if pbr.baseColorFactor is not None:
            out.base_color = _vector(pbr.baseColorFactor, 4, f"{what}.pbrMetallicRoughness.baseColorFactor", 0.0, 1.0)[:3].copy()
        if pbr.metallicFactor is not None:
            out.metallic = _number(pbr.metallicFactor, f"{what}.pbrMetallicRoughness.metallicFactor", 0.0, 1.0)
        if pbr.roughnessFactor is not None:
            out.roughness = _number(pbr.roughnessFactor, f"{what}.pbrMetallicRoughness.roughnessFactor", 0.0, 1.0)
    if mat.emissiveFactor is not None:
        out.emissive = _vector(mat.emissiveFactor, 3, f"{what}.emissiveFactor", 0.0, 1.0)
    out.double_sided = _boolean(mat.doubleSided if mat.doubleSided is not None else False, f"{what}.doubleSided")
    ext = _table(mat.extensions or {}, f"{what}.extensions")

    def get(ext_name, key, default, lo=0.0, hi=1.0, n=None):
        table = _table(ext.get(ext_name) or {}, f"{what}.extensions.{ext_name}")
        if key not in table:
            return default
        label = f"{what}.extensions.{ext_name}.{key}"
        return _vector(table[key], n, label, lo, hi) if n else _number(table[key], label, lo, hi)

    # KHR_materials_emissive_strength: emissiveStrength >= 0 multiplies emissiveFactor
    out.emissive = out.emissive * get("KHR_materials_emissive_strength", "emissiveStrength", 1.0, hi=None)
    # KHR_materials_sheen: sheenColorFactor [0, 1]^3 (default 0), sheenRoughnessFactor [0, 1] (default 0)
    out.sheen_color = get("KHR_materials_sheen", "sheenColorFactor", np.zeros(3), n=3)
    out.sheen_roughness = get("KHR_materials_sheen", "sheenRoughnessFactor", 0.0)
    # KHR_materials_clearcoat: clearcoatFactor, clearcoatRoughnessFactor in [0, 1] (default 0)
    out.clearcoat = get("KHR_materials_clearcoat", "clearcoatFactor", 0.0)
    out.clearcoat_roughness = get("KHR_materials_clearcoat", "clearcoatRoughnessFactor", 0.0)
    # KHR_materials_specular: specularFactor in [0, 1] (default 1); specularColorFactor not in the model
    out.specular = get("KHR_materials_specular", "specularFactor", 1.0)
    return out


# ---- lights ----

def _punctual_lights(doc):
    """The file's KHR_lights_punctual lights array (validated), empty when the extension is absent."""
    ext = _table(doc.gltf.extensions or {}, "extensions")
    table = ext.get("KHR_lights_punctual")
    if table is None:
        return []
    lights = _table(table, "extensions.KHR_lights_punctual").get("lights", [])
    if not isinstance(lights, list):
        raise _Invalid(f"extensions.KHR_lights_punctual.lights: {lights!r} (expected a list of lights)")
    out = []
    for k, spec in enumerate(lights):
        what = f"extensions.KHR_lights_punctual.lights[{k}]"
        spec = _table(spec, what)
        kind = spec.get("type")
        if kind not in ("directional", "point", "spot"):
            raise _Invalid(f"{what}.type: {kind!r} (expected directional, point or spot)")
        light = {"kind": kind, "name": spec.get("name") if isinstance(spec.get("name"), str) else None,
                 # KHR_lights_punctual: color linear RGB in [0, 1] (default 1), intensity >= 0 (default 1)
                 "color": _vector(spec.get("color", [1.0, 1.0, 1.0]), 3, f"{what}.color", 0.0, 1.0),
                 "intensity": _number(spec.get("intensity", 1.0), f"{what}.intensity", 0.0,
                                      expected="a non-negative intensity (lux for directional, candela for point and spot)")}
        if kind != "directional" and spec.get("range") is not None:  # range > 0, point and spot only
            light["range"] = _number(spec["range"], f"{what}.range", 0.0, lo_open=True)
        if kind == "spot":
            cone = _table(spec.get("spot", {}), f"{what}.spot")
            inner = _number(cone.get("innerConeAngle", 0.0), f"{what}.spot.innerConeAngle", 0.0, math.pi / 2, hi_open=True)
            outer = _number(cone.get("outerConeAngle", math.pi / 4), f"{what}.spot.outerConeAngle", 0.0, math.pi / 2, lo_open=True)
            if not inner < outer:  # the extension: 0 <= inner < outer <= pi / 2
                raise _Invalid(f"{what}.spot: innerConeAngle {inner:g} >= outerConeAngle {outer:g} (expected inner < outer)")
            light["inner_cone"], light["outer_cone"] = inner, outer
        out.append(light)
    return out


def _node_lights(doc, i, world, flags, bake_extras, punctual):
    """The lights node i carries: its KHR_lights_punctual instance and its extras.bake.light."""
    node = doc.gltf.nodes[i]
    what = f"nodes[{i}]"
    name = node_name(doc, i)
    A, position = world[:3, :3], world[:3, 3]
    out = []
    ext = _table(node.extensions or {}, f"{what}.extensions")
    directional = False
    if ext.get("KHR_lights_punctual") is not None:
        ref = _table(ext["KHR_lights_punctual"], f"{what}.extensions.KHR_lights_punctual")
        spec = punctual[_index(ref.get("light"), len(punctual), f"{what}.extensions.KHR_lights_punctual.light")]
        # KHR_lights_punctual: position = the node's world location, direction = the node's -Z
        light = Light(kind=spec["kind"], name=spec["name"] or name, color=spec["color"].copy(), intensity=spec["intensity"],
                      position=position.copy(), direction=_unit(A @ [0.0, 0.0, -1.0], f"{what} world -Z"),
                      range=spec.get("range"), casts_shadows=flags["casts_shadows"])
        if spec["kind"] == "spot":
            light.inner_cone, light.outer_cone = spec["inner_cone"], spec["outer_cone"]
        directional = spec["kind"] == "directional"
        out.append(light)
    if "angular_radius" in bake_extras:
        if not directional:
            raise _Invalid(f"{what}.extras.bake.angular_radius: on a node without a KHR directional light "
                           "(expected it beside extensions.KHR_lights_punctual of a directional light)")
        out[0].angular_radius = _number(bake_extras["angular_radius"], f"{what}.extras.bake.angular_radius", 0.0,
                                        math.pi / 2, hi_open=True, expected="a sun radius in radians in [0, pi/2)")
    if "light" in bake_extras:
        out.append(_node_area_light(bake_extras["light"], f"{what}.extras.bake.light", name, A, position, flags))
    return out


def _area_fields(spec, what, name, allowed):
    spec = _table(spec, what)
    _known_keys(spec, allowed, what)
    kind = spec.get("kind")
    if kind not in AREA_KINDS:
        raise _Invalid(f"{what}.kind: {kind!r} (expected one of: {', '.join(AREA_KINDS)})")
    if "intensity" not in spec:
        raise _Invalid(f"{what}.intensity: missing (expected the radiance in nits, cd/m^2)")
    light = Light(kind=kind, name=spec["name"] if isinstance(spec.get("name"), str) else name,
                  color=_vector(spec.get("color", [1.0, 1.0, 1.0]), 3, f"{what}.color", 0.0),
                  intensity=_number(spec["intensity"], f"{what}.intensity", 0.0, expected="a non-negative radiance in nits"))
    sizes = {}
    for key in AREA_SIZES[kind]:
        if key not in spec:
            raise _Invalid(f"{what}.{key}: missing (expected the {kind} light's {key})")
        sizes[key] = _number(spec[key], f"{what}.{key}", 0.0, lo_open=True)
    for key in ("width", "height", "radius", "length"):
        if key in spec and key not in AREA_SIZES[kind]:
            raise _Invalid(f"{what}.{key}: not a size of a {kind} light (expected only {', '.join(AREA_SIZES[kind])})")
    if "casts_shadows" in spec:
        light.casts_shadows = _boolean(spec["casts_shadows"], f"{what}.casts_shadows")
    return light, sizes


def _node_area_light(spec, what, name, A, position, flags):
    """An extras.bake.light placed by its node: rect / disk in the node's XY plane emitting along
    the node's -Z, a tube along the node's X; sizes scaled by the node's world scale."""
    light, sizes = _area_fields(spec, what, name, ("casts_shadows", "color", "height", "intensity", "kind", "length", "name", "radius", "width"))
    if "casts_shadows" not in spec:
        light.casts_shadows = flags["casts_shadows"]
    X, Y, Z = A[:, 0], A[:, 1], A[:, 2]
    sx, sy, sz = (float(np.linalg.norm(v)) for v in (X, Y, Z))
    light.position = position.copy()
    direction = _unit(-Z, f"{what}: node world -Z")
    tangent = X - np.dot(X, direction) * direction  # glTF nodes do not shear; this only removes rounding
    light.tangent = _unit(tangent, f"{what}: node world X")
    light.direction = direction

    def round_over(axes, scales):
        if max(scales) - min(scales) > ROUND_SCALE_TOLERANCE * max(scales):
            raise _Invalid(f"{what}: {light.kind} light on a node scaled {', '.join(f'{s:.6g}' for s in scales)} along "
                           f"its {axes} axes (expected a uniform scale there, or it would not stay round)")
        return scales[0]

    if light.kind == "rect":
        light.width, light.height = sizes["width"] * sx, sizes["height"] * sy
    elif light.kind == "disk":
        light.radius = sizes["radius"] * round_over("X, Y", (sx, sy))
    elif light.kind == "sphere":
        light.radius = sizes["radius"] * round_over("X, Y, Z", (sx, sy, sz))
    else:  # tube: the axis is the node's X; the direction is kept perpendicular to it
        light.tangent = _unit(X, f"{what}: node world X")
        light.direction = _unit(-Z - np.dot(-Z, light.tangent) * light.tangent, f"{what}: node world -Z")
        light.length = sizes["length"] * sx
        light.radius = sizes["radius"] * round_over("Y, Z", (sy, sz))
    return light


# A sidecar direction and tangent must be perpendicular; a hand-typed [0.7071, 0, 0.7071] is off by
# ~1e-5, so up to this |cos| the tangent is made exactly perpendicular, beyond it the input is wrong.
PERPENDICULAR_TOLERANCE = 1e-3


def _sidecar_light(spec, k):
    what = f"lights[{k}]"
    light, sizes = _area_fields(spec, what, f"lights[{k}]", SIDECAR_LIGHT_KEYS)
    for key in ("position", "direction"):
        if key not in spec:
            raise _Invalid(f"{what}.{key}: missing (expected 3 numbers, world space)")
    light.position = _vector(spec["position"], 3, f"{what}.position")
    light.direction = _unit(_vector(spec["direction"], 3, f"{what}.direction"), f"{what}.direction")
    if "tangent" in spec:
        t = _unit(_vector(spec["tangent"], 3, f"{what}.tangent"), f"{what}.tangent")
        if abs(np.dot(t, light.direction)) > PERPENDICULAR_TOLERANCE:
            raise _Invalid(f"{what}.tangent: {t.tolist()} is not perpendicular to direction {light.direction.tolist()} "
                           "(expected a tangent in the light's plane)")
        light.tangent = _unit(t - np.dot(t, light.direction) * light.direction, f"{what}.tangent")
    elif light.kind in ("rect", "tube"):
        raise _Invalid(f"{what}.tangent: missing (expected the {light.kind} light's {'width' if light.kind == 'rect' else 'axis'} direction)")
    else:  # disk, sphere: any tangent in the plane
        helper = np.array([1.0, 0.0, 0.0]) if abs(light.direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        light.tangent = _unit(np.cross(helper, light.direction), f"{what}.tangent")
    for key, value in sizes.items():
        setattr(light, key, value)
    return light


# ---- flags and the sidecar ----

def _check_flags(table, what, allowed):
    _known_keys(table, allowed, what)
    out = {}
    for key in ("lightmapped", "static", "casts_shadows"):
        if key in table:
            out[key] = _boolean(table[key], f"{what}.{key}")
    if "texel_density" in table:
        out["texel_density"] = _number(table["texel_density"], f"{what}.texel_density", 0.0, lo_open=True,
                                       expected="a positive number of texels per metre")
    return out


def _bake_extras(doc, i):
    extras = doc.gltf.nodes[i].extras
    if not isinstance(extras, dict) or "bake" not in extras:
        return {}
    return _table(extras["bake"], f"nodes[{i}].extras.bake")


def _sidecar_file(path, sidecar):
    if sidecar is not None:
        return Path(sidecar)
    beside = path.with_suffix(".bake.toml")
    return beside if beside.is_file() else None


def _load_sidecar(file):
    try:
        with open(file, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(file, "no such file (expected a TOML sidecar)") from None
    except OSError as e:
        raise ConfigError(file, f"cannot be read: {e.strerror or e} (expected a readable TOML sidecar)") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(file, f"bad TOML: {_one_line(e)} (expected a TOML sidecar)") from None
    with reporting(ConfigError, file):
        _known_keys(data, SIDECAR_TABLES, "(top level)")
        _table(data.get("nodes", {}), "nodes")
        _table(data.get("scene", {}), "scene")
        if not isinstance(data.get("lights", []), list):
            raise _Invalid(f"lights: {data['lights']!r} (expected [[lights]] tables)")
    return data


def _sidecar_nodes(side, names):
    """{node index: flags} from the sidecar's [nodes."<name>"] tables; names maps name -> [node]."""
    out = {}
    for name, table in side.get("nodes", {}).items():
        if name not in names:
            raise _Invalid(f"nodes.{json.dumps(name)}: unknown node{_hint(name, names)} "
                           f"(expected one of the scene's nodes: {_shortlist(names)})")
        flags = _check_flags(_table(table, f"nodes.{json.dumps(name)}"), f"nodes.{json.dumps(name)}", FLAG_KEYS)
        for i in names[name]:
            out[i] = flags
    return out


# ---- the reader ----

def input_files(path, sidecar=None):
    """Every file a read(path, sidecar) opens: the scene, its external buffers (relative URIs, in
    buffer order; data: URIs are inside the file) and the sidecar (the one given, else
    <stem>.bake.toml beside the scene when present). A product keys its cache entry on them."""
    path = Path(path)
    doc = load_document(path)
    out = [path]
    with reporting(InputError, path):
        for i, buf in enumerate(doc.raw.get("buffers", [])):
            uri = buf.get("uri") if isinstance(buf, dict) else None
            if isinstance(uri, str) and not uri.startswith("data:"):
                out.append(_resolve_uri(path, uri, f"buffers[{i}]"))
    side = _sidecar_file(path, sidecar)
    if side is not None:
        out.append(side)
    return out


def read(path, sidecar=None):
    """The Scene of a .gltf / .glb file, with the sidecar applied (see the module docstring)."""
    path = Path(path)
    doc = load_document(path)
    side_file = _sidecar_file(path, sidecar)
    side = _load_sidecar(side_file) if side_file is not None else {}

    with reporting(InputError, path):
        order = walk(doc)
        names = {}
        for i, _, _ in order:
            names.setdefault(node_name(doc, i), []).append(i)
        own = {i: _check_flags(_bake_extras(doc, i), f"nodes[{i}].extras.bake", EXTRAS_KEYS) for i, _, _ in order}
    with reporting(ConfigError, side_file):
        override = _sidecar_nodes(side, names)

    with reporting(InputError, path):
        materials = [_material(doc, k) for k in range(len(doc.gltf.materials))]
        punctual = _punctual_lights(doc)
        defaults = {"lightmapped": False, "static": True, "casts_shadows": True, "texel_density": None}
        effective, meshes, lights, cache, stats = {}, [], [], {}, {"degenerate": 0}
        for i, world, parent in order:  # pre-order: a parent's flags are known before its children's
            flags = dict(defaults if parent is None else effective[parent])
            flags.update(own[i])
            flags.update(override.get(i, {}))
            effective[i] = flags
            meshes += _instances(doc, i, world, flags, cache, stats)
            lights += _node_lights(doc, i, world, flags, _bake_extras(doc, i), punctual)
        extras = {}
        if doc.gltf.scene is not None and isinstance(doc.gltf.scenes[doc.gltf.scene].extras, dict):
            extras.update(doc.gltf.scenes[doc.gltf.scene].extras)
    with reporting(ConfigError, side_file):
        lights += [_sidecar_light(spec, k) for k, spec in enumerate(side.get("lights", []))]
        extras.update(side.get("scene", {}))

    _log_unread(doc)
    if stats["degenerate"]:
        log.info("%s: %d degenerate triangle(s) kept in total", path, stats["degenerate"])
    return Scene(path=str(path), meshes=meshes, materials=materials, lights=lights, extras=extras)


def _log_unread(doc):
    """One line naming what the file has that the reader leaves out (textures, other extensions)."""
    unread = sorted(set(e for e in (doc.gltf.extensionsUsed or []) if isinstance(e, str))
                    - set(REQUIRED_OK) - set(MATERIAL_EXTENSIONS_READ))
    if unread:
        log.info("%s: extensions not read: %s", doc.path, ", ".join(unread))
    if doc.gltf.textures:
        log.info("%s: %d texture(s) not read (materials are their factors)", doc.path, len(doc.gltf.textures))


