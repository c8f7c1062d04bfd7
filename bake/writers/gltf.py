"""glTF 2.0 image-based light with EXT_lights_image_based: the specular cube chain as RGBD PNGs
(one per face and mip) plus 9 x 3 irradiance SH coefficients, in a .gltf (+ PNG files beside it)
or a single .glb.

What the extension asks for (KhronosGroup/glTF, extensions/2.0/Vendor/EXT_lights_image_based,
README and schema):
  * `specularImages`: N x 6 glTF image indices, faces +X,-X,+Y,-Y,+Z,-Z, each image square and
    power of two, halving per mip; `specularImageSize` = mip 0 size. "The entire mip chain should
    not be provided": the smallest given mip should be about 16 x 16 and hold roughness 1, and
    "the various mip levels evenly map to roughness values from 0 to 1", i.e. mip m of N holds
    perceptual roughness m / (N - 1) (Babylon.js: lodGenerationScale = (N - 1) / log2(size)).
  * faces "adhere to the standard orientations" and "each saved image must be flipped about its
    vertical axis" (glTF texture space). The words leave the frame open; bake writes what the
    extension's reference loader, Babylon.js, shows as bake's world in a right-handed scene
    (scene.useRightHandedSystem, glTF coordinates unconverted), measured in headless Chromium
    (tests/writers/test_engine_renders.py, an off-axis disk on each of the six faces). Babylon
    samples its cubes at (x, y, -z) of a right-handed direction (its cubes are left-handed) and
    uploads each image top row first, so the file holds the z-mirrored table, each image upside
    down: faces [rot180(+X), rot180(-X), +Y, -Y, rot180(-Z), rot180(+Z)] of bake's OpenGL table
    (`gltf_faces`). In Babylon's default left-handed scene the loader turns the geometry by
    (x, y, z) -> (-x, y, z) but not the environment, which then shows turned 180 degrees about +Y:
    `rotation` [0, 1, 0, 0] (a half turn about Y; Babylon inverts rotations in left-handed scenes,
    and a half turn is its own inverse) puts it back.
  * PNG with 4 channels = RGBD HDR; JPEG / 3-channel PNG = LDR. KTX2 or EXR are not allowed.
  * `irradianceCoefficients`: "spherical harmonic coefficients for irradiance up to l=2, a 9x3
    array", citing Ramamoorthi & Hanrahan 2001. Here: E(n) = sum_i c_i Y_i(n), the irradiance
    (radiance convolved with max(cos, 0), Ramamoorthi & Hanrahan 2001, eq. 7-8), in the real SH
    basis with the Condon-Shortley phase that Babylon.js (the extension's reference loader,
    Maths/sphericalPolynomial SH3ylmBasisConstants) uses, order l00, l1-1, l10, l11, l2-2, l2-1,
    l20, l21, l22, directions in glTF axes (+Y up, right-handed). `radiance_sh_to_irradiance`
    converts plain radiance coefficients. The file holds them z-mirrored like the faces
    (`gltf_sh`): Babylon.js evaluates them at (x, y, -z) of a right-handed normal
    (pbrBlockReflection: irradianceVector.z *= -1, REFLECTIONMAP_OPPOSITEZ), measured in
    tests/writers/test_engine_babylon.py.
  * `intensity` is always written (Babylon.js multiplies the SH by it unconditionally).

Extracted suns (bake.ingest.sun) go beside the image-based light as KHR_lights_punctual directional
lights (KhronosGroup/glTF extensions/2.0/Khronos/KHR_lights_punctual): a directional light shines
along its node's local -Z, so the node's rotation takes +Z to the direction towards the sun d;
`intensity` is in lux and `color` linear in [0, 1]: color = E / max(E), intensity = 683 lm/W x
max(E) x the light's `intensity` scale, so color x intensity = 683 E per channel (luminance = the
sun's illuminance in lux when the map's radiance is in W/(sr m^2); the image-based light's values
are the same radiance x its own `intensity`: at intensity 1 it is 683 times dimmer than the sun in
these units, so a viewer that reads the map as nits sets the image-based light's intensity to 683,
or divides the sun's by 683; both numbers are kept in the light's extras). The angular radius
(KHR_lights_punctual has none) is kept in extras too.

RGBD (Babylon.js helperFunctions `toRGBD` / `fromRGBD`, rgbdMaxRange = 255, gamma 2.2):
    D = clamp(floor(max(255 / maxRGB, 1)) / 255, 0, 1);  stored = ((rgb * D)^(1/2.2), D)
    decoded = stored.rgb^2.2 / D        -> largest storable value 255
"""

import json
import math
import struct
import zlib
from pathlib import Path

import numpy as np

from bake import __version__
from bake.errors import BakeError, FormatError
from bake.fileio import atomic_set
from bake.writers.packing import TexelFormat, apply_range_policy, check_levels

EXTENSION = "EXT_lights_image_based"
PUNCTUAL = "KHR_lights_punctual"
LUMINOUS_EFFICACY = 683.0  # lm / W, as bake.ingest.sun states it
RGBD_MAX = 255.0  # Babylon.js rgbdMaxRange
RGBD_GAMMA = 2.2  # Babylon.js LinearEncodePowerApprox
# E'(x, y, z) = E(x, y, -z): the terms odd in z (l10 = z, l2-1 = yz, l21 = xz) change sign
SH_Z_MIRROR = np.array([1.0, 1.0, -1.0, 1.0, 1.0, -1.0, 1.0, -1.0, 1.0])
_RGBD = TexelFormat("rgbd-png", 3, 4, (0.0,) * 3, (RGBD_MAX,) * 3, "RGBD in 8-bit RGBA PNG")
# Ramamoorthi & Hanrahan 2001, eq. 8: A_0 = pi, A_1 = 2 pi / 3, A_2 = pi / 4
_A_HAT = np.array([math.pi] + [2 * math.pi / 3] * 3 + [math.pi / 4] * 5)


def radiance_sh_to_irradiance(radiance_sh, condon_shortley=True):
    """(9, 3) radiance SH (real orthonormal basis, order l00, l1-1, l10, l11, l2-2 .. l22) ->
    the extension's irradiance coefficients. `condon_shortley=False` means the input basis has no
    (-1)^m phase (Sloan's / Filament's convention: Y1-1 = +0.4886 y); odd-m terms flip sign."""
    L = np.asarray(radiance_sh, dtype=np.float64)
    if L.shape != (9, 3):
        raise FormatError("irradiance", f"SH coefficients have shape {L.shape} (expected (9, 3))")
    E = L * _A_HAT[:, None]
    if not condon_shortley:
        E = E * np.array([1, -1, 1, -1, 1, -1, 1, -1, 1])[:, None]
    return E


def gltf_sh(irradiance_sh):
    """(9, 3) coefficients in glTF axes -> as the file holds them (module docstring): z-mirrored."""
    return np.asarray(irradiance_sh, dtype=np.float64) * SH_Z_MIRROR[:, None]


def rgbd_encode(rgb):
    """(..., 3) linear values in [0, 255] -> (..., 4) uint8 RGBD (Babylon.js toRGBD, quantised
    to 8 bits; D = k / 255 with the integer k = floor(255 / maxRGB) in [1, 255])."""
    rgb = np.asarray(rgb, dtype=np.float64)
    max_rgb = np.maximum(rgb.max(axis=-1), 1e-7)  # maxEps
    k = np.clip(np.floor(np.maximum(RGBD_MAX / max_rgb, 1.0)), 1, 255)
    d = k / 255.0
    enc = np.clip(rgb * d[..., None], 0.0, 1.0) ** (1.0 / RGBD_GAMMA)
    out = np.empty(rgb.shape[:-1] + (4,), np.uint8)
    out[..., :3] = np.rint(enc * 255.0)
    out[..., 3] = k
    return out


def rgbd_decode(rgbd):
    """Babylon.js fromRGBD on 8-bit data: (rgb / 255)^2.2 / (a / 255)."""
    rgbd = np.asarray(rgbd, dtype=np.float64) / 255.0
    return rgbd[..., :3] ** RGBD_GAMMA / rgbd[..., 3:4]


def png_bytes(rgba8):
    """(H, W, 4) uint8 -> an 8-bit RGBA PNG (ISO/IEC 15948: signature, IHDR, IDAT, IEND)."""
    h, w, _ = rgba8.shape

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    raw = b"".join(b"\0" + rgba8[y].tobytes() for y in range(h))  # filter type 0 per row
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0)  # 8 bits, colour type 6 (RGBA)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b"")


def gltf_faces(faces):
    """bake's cube (6, h, w, ...) in the OpenGL table -> the six images as the file holds them (module
    docstring): the z-mirrored table (C'(g) = C(gx, gy, -gz): +-Z swapped, columns of +-X and +-Z
    reversed, rows of +-Y reversed), each image then stored top row last (rows reversed)."""
    f = np.asarray(faces)
    rot = lambda a: a[::-1, ::-1]  # noqa: E731 (a half turn of one image)
    return [rot(f[0]), rot(f[1]), f[2], f[3], rot(f[5]), rot(f[4])]


def gltf_face_images(levels, overrange="error", where=None):
    """Cube chain -> per mip, per face PNG bytes (gltf_faces' orientation, RGBD)."""
    flat = np.concatenate([lv[..., :3].reshape(-1, 3) for lv in levels])
    apply_range_policy(flat, _RGBD, overrange=overrange, where=where)
    out = []
    for lv in levels:
        rgb = np.clip(lv[..., :3], 0.0, RGBD_MAX)
        out.append([png_bytes(rgbd_encode(np.ascontiguousarray(img))) for img in gltf_faces(rgb)])
    return out


def _light(n_levels, size, irradiance_sh, intensity, rotation, name, image_index):
    sh = np.asarray(irradiance_sh, dtype=np.float64)
    if sh.shape != (9, 3) or not np.all(np.isfinite(sh)):
        raise FormatError("irradiance", f"irradianceCoefficients must be 9 x 3 finite numbers, got shape {sh.shape}")
    q = np.asarray(rotation, dtype=np.float64)
    if q.shape != (4,) or not np.all(np.isfinite(q)) or abs(np.linalg.norm(q) - 1) > 1e-6:
        raise FormatError("rotation", f"rotation must be a unit quaternion [x, y, z, w], got {list(q)}")
    if not (math.isfinite(intensity) and intensity >= 0):
        raise FormatError("intensity", f"intensity {intensity} (expected a finite number >= 0)")
    return {
        "name": name,
        "rotation": [float(v) for v in q],
        "intensity": float(intensity),
        "irradianceCoefficients": [[float(v) for v in row] for row in gltf_sh(sh)],
        "specularImageSize": int(size),
        "specularImages": [[image_index(m, f) for f in range(6)] for m in range(n_levels)],
    }


def rotation_z_to(d):
    """Unit quaternion [x, y, z, w] rotating +Z onto the unit direction d (half-way form:
    axis z x d, w = 1 + z.d, normalised; 180 degrees about X when d = -Z)."""
    d = np.asarray(d, np.float64)
    d = d / np.linalg.norm(d)
    q = np.array([-d[1], d[0], 0.0, 1.0 + d[2]])
    if q[3] < 1e-12:
        return [1.0, 0.0, 0.0, 0.0]
    return [float(v) for v in q / np.linalg.norm(q)]


def punctual_sun(light, scale=1.0, name="sun"):
    """(KHR_lights_punctual light, node) of an extracted sun (a bake.ingest.sun light or its JSON:
    direction, illuminance, angular radius)."""
    E = np.asarray(light.get("illuminance_rgb", light.get("illuminance")), np.float64)
    d = np.asarray(light["direction"], np.float64)
    radius = light.get("angular_radius_deg")
    if radius is None:
        radius = math.degrees(float(light["angular_radius"]))
    if E.shape != (3,) or not np.all(np.isfinite(E)) or E.min() < 0 or not np.all(np.isfinite(d)) or not np.linalg.norm(d) > 0:
        raise FormatError("sun", f"a sun needs a finite direction and illuminance >= 0 (got {d.tolist()}, {E.tolist()})")
    peak = float(E.max())
    colour = (E / peak).tolist() if peak > 0 else [1.0, 1.0, 1.0]
    lux = LUMINOUS_EFFICACY * peak * float(scale)
    out = {"type": "directional", "name": name, "color": [float(c) for c in colour], "intensity": lux,
           "extras": {"bake": {"illuminance_rgb": [float(e) for e in E], "luminous_efficacy_lm_per_w": LUMINOUS_EFFICACY,
                               "angular_radius_deg": float(radius), "direction_to_light": [float(x) for x in d],
                               "intensity_in_map_units": peak * float(scale)}}}
    node = {"name": name, "rotation": rotation_z_to(d), "extensions": {PUNCTUAL: {"light": None}}}
    return out, node


def write_gltf_ibl(path, specular_levels, irradiance_sh, *, intensity=1.0, rotation=(0.0, 0.0, 0.0, 1.0),
                   name="bake image-based light", overrange="error", extras=None, suns=()):
    """Write an EXT_lights_image_based light. `specular_levels`: list (largest first) of
    (6, N, N, 3|4) float arrays, faces +X..-Z in the project's orientation, N a power of two;
    `irradiance_sh`: (9, 3) in the extension's convention (see module docstring).
    .gltf writes `<stem>.m<mip>.f<face>.png` beside it; .glb embeds them. `suns`: extracted suns
    (bake.ingest.sun), written as KHR_lights_punctual directional lights on nodes of the scene
    (module docstring: their units). Returns the paths."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in (".gltf", ".glb"):
        raise FormatError(path, f"glTF output must end in .gltf or .glb, not {ext!r}")
    levels = check_levels(specular_levels, "cube", path)
    size = levels[0].shape[1]
    if size & (size - 1):
        raise FormatError(path, f"specular size {size} is not a power of two (the extension requires one)")
    pngs = gltf_face_images(levels, overrange, path)
    light = _light(len(levels), size, irradiance_sh, intensity, rotation, name, lambda m, f: 6 * m + f)
    doc = {
        "asset": {"version": "2.0", "generator": f"bake {__version__}"},
        "extensionsUsed": [EXTENSION],
        "extensions": {EXTENSION: {"lights": [light]}},
        "scene": 0,
        "scenes": [{"name": name, "extensions": {EXTENSION: {"light": 0}}}],
    }
    if extras:
        doc["asset"]["extras"] = extras
    if suns:
        lights, nodes = [], []
        for k, sun in enumerate(suns):
            light, node = punctual_sun(sun, intensity, name="sun" if len(suns) == 1 else f"sun {k}")
            node["extensions"][PUNCTUAL]["light"] = k
            lights.append(light)
            nodes.append(node)
        doc["extensionsUsed"].append(PUNCTUAL)
        doc["extensions"][PUNCTUAL] = {"lights": lights}
        doc["nodes"] = nodes
        doc["scenes"][0]["nodes"] = list(range(len(nodes)))
    files = {}
    if ext == ".gltf":
        doc["images"] = []
        for m, faces in enumerate(pngs):
            for f, data in enumerate(faces):
                uri = f"{path.stem}.m{m}.f{f}.png"
                doc["images"].append({"uri": uri, "mimeType": "image/png"})
                files[path.with_name(uri)] = data
        files[path] = json.dumps(doc, indent=1).encode("utf-8")
    else:
        blob, views, images = bytearray(), [], []
        for faces in pngs:
            for data in faces:
                views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)})
                images.append({"bufferView": len(views) - 1, "mimeType": "image/png"})
                blob += data + b"\0" * (-len(data) % 4)
        doc.update(buffers=[{"byteLength": len(blob)}], bufferViews=views, images=images)
        js = json.dumps(doc, separators=(",", ":")).encode("utf-8")
        js += b" " * (-len(js) % 4)  # JSON chunk padded with spaces, BIN with zeros (glTF 2.0, 4.4.3)
        total = 12 + 8 + len(js) + 8 + len(blob)
        files[path] = (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
                       + struct.pack("<I4s", len(blob), b"BIN\0") + bytes(blob))
    try:
        with atomic_set() as fileset:  # all files are renamed into place only if all were written
            for target, data in files.items():
                fileset.write_bytes(target, data)
    except OSError as exc:
        raise BakeError(path, f"cannot write: {exc.strerror or exc} (no partial file was left)") from exc
    return list(files)
