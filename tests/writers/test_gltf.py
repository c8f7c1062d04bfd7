"""glTF EXT_lights_image_based writer: structure, RGBD round trip through an independent PNG
decoder (OpenImageIO), the left-right face flip, GLB chunk layout, SH conversion."""

import json
import math
import struct

import numpy as np
import pytest

from bake.cli.commands.pattern import pattern_levels
from bake.errors import FormatError
from bake.writers.gltf import (EXTENSION, RGBD_MAX, gltf_sh, radiance_sh_to_irradiance, rgbd_decode, rgbd_encode,
                               write_gltf_ibl)


def oiio_png(data_or_path, tmp_path=None):
    import OpenImageIO as oiio

    if isinstance(data_or_path, bytes):
        p = tmp_path / "x.png"
        p.write_bytes(data_or_path)
        data_or_path = p
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)  # RGBD alpha is data: no premultiplication on read
    inp = oiio.ImageInput.open(str(data_or_path), config)
    assert inp, oiio.geterror()
    px = np.asarray(inp.read_image(0, 0, 0, 4, "uint8"))
    inp.close()
    return px


def fromrgbd_babylon(rgba8):
    """Babylon.js fromRGBD: toLinearSpace(rgb) / a, with toLinearSpace = pow(x, 2.2)."""
    x = rgba8.astype(np.float64) / 255.0
    return x[..., :3] ** 2.2 / x[..., 3:4]


def chain(n0=32, n_min=8, seed=7):
    rng = np.random.default_rng(seed)
    out, n = [], n0
    while n >= n_min:
        out.append(rng.uniform(0, 200, (6, n, n, 3)).astype(np.float32) * rng.uniform(0, 1, (6, n, n, 1)).astype(np.float32))
        n //= 2
    return out


# OpenGL ES 3.0 table 3.21: face -> (major axis direction, sc axis, tc axis) as vectors, so the
# direction of texel (s, t) in [0, 1]^2 is ma + (2s - 1) sc + (2t - 1) tc.
GL_FACES = [((1, 0, 0), (0, 0, -1), (0, -1, 0)), ((-1, 0, 0), (0, 0, 1), (0, -1, 0)),
            ((0, 1, 0), (1, 0, 0), (0, 0, 1)), ((0, -1, 0), (1, 0, 0), (0, 0, -1)),
            ((0, 0, 1), (1, 0, 0), (0, -1, 0)), ((0, 0, -1), (-1, 0, 0), (0, -1, 0))]


def gl_lookup(cube, d):
    """Nearest texel of an OpenGL-table cube (6, n, n, c) along each direction d (k, 3)."""
    n = cube.shape[1]
    out = []
    for v in d:
        k = int(np.abs(v).argmax())
        f = 2 * k + (v[k] < 0)
        ma, sc, tc = (np.array(a, float) for a in GL_FACES[f])
        m = abs(v[k])
        s, t = 0.5 * (v @ sc / m + 1), 0.5 * (v @ tc / m + 1)
        out.append(cube[f, min(int(t * n), n - 1), min(int(s * n), n - 1)])
    return np.array(out)


def file_image_twin(cube, slot):
    """What image `slot` of bake's EXT_lights_image_based file must hold, from the model of
    Babylon.js measured in tests/writers/test_engine_renders.py: Babylon reads its cube at
    u = (x, y, -z) of the right-handed direction, and a file image's top row is the face's
    t = 1 row (uploaded top row first). So file pixel (row r, column c) of slot f is the face-f
    texel (s, t) = ((c + 1/2)/n, 1 - (r + 1/2)/n) of the cube Babylon holds, which is bake's
    radiance along (ux, uy, -uz)."""
    n = cube.shape[1]
    ma, sc, tc = (np.array(a, float) for a in GL_FACES[slot])
    c, r = np.meshgrid(np.arange(n), np.arange(n))
    s, t = (c + 0.5) / n, 1 - (r + 0.5) / n
    u = ma + (2 * s - 1)[..., None] * sc + (2 * t - 1)[..., None] * tc
    g = u.reshape(-1, 3) * np.array([1.0, 1.0, -1.0])
    return gl_lookup(cube, g).reshape(n, n, -1)


def test_gltf_faces_follow_the_twin():
    """gltf_faces against the direction-by-direction twin: exact, on a cube of random texels (a
    wrong face, a transposed or mirrored image all change the texels read)."""
    from bake.writers.gltf import gltf_faces

    cube = np.random.default_rng(5).random((6, 8, 8, 3))
    for slot, img in enumerate(gltf_faces(cube)):
        assert np.array_equal(img, file_image_twin(cube, slot)), slot


def test_gltf_structure_and_rgbd_round_trip(tmp_path):
    levels = chain()
    sh = np.arange(27, dtype=np.float64).reshape(9, 3) / 10
    paths = write_gltf_ibl(tmp_path / "ibl.gltf", levels, sh, intensity=2.0)
    assert paths[-1].name == "ibl.gltf" and len(paths) == 1 + 6 * len(levels)
    doc = json.loads((tmp_path / "ibl.gltf").read_text())
    assert doc["asset"]["version"] == "2.0" and EXTENSION in doc["extensionsUsed"]
    light = doc["extensions"][EXTENSION]["lights"][0]
    assert light["specularImageSize"] == 32 and light["intensity"] == 2.0
    assert np.allclose(light["irradianceCoefficients"], gltf_sh(sh))  # z-mirrored: test_sh_as_babylon_reads_it
    assert doc["scenes"][0]["extensions"][EXTENSION]["light"] == 0
    assert len(light["specularImages"]) == 3 and all(len(r) == 6 for r in light["specularImages"])
    for m, faces in enumerate(light["specularImages"]):
        for f, idx in enumerate(faces):
            px = oiio_png(tmp_path / doc["images"][idx]["uri"])
            n = 32 >> m
            assert px.shape == (n, n, 4)
            got = fromrgbd_babylon(px)
            want = file_image_twin(levels[m], f).astype(np.float64)  # Babylon's frame (twin above)
            # 8-bit gamma-2.2 quantisation: relative step 2.2/255 at the top of the range, plus the
            # absolute floor of the darkest codes
            err = np.abs(got - want) / (want.max(-1, keepdims=True) + 1e-3)
            assert err.max() < 0.02, (m, f, err.max())


def test_glb_chunks_and_embedded_images(tmp_path):
    levels = chain(16, 4)
    out = tmp_path / "ibl.glb"
    assert write_gltf_ibl(out, levels, np.zeros((9, 3))) == [out]
    data = out.read_bytes()
    magic, version, total = struct.unpack_from("<4sII", data, 0)
    assert (magic, version, total) == (b"glTF", 2, len(data))
    jlen, jtype = struct.unpack_from("<I4s", data, 12)
    assert jtype == b"JSON" and jlen % 4 == 0
    doc = json.loads(data[20:20 + jlen])
    blen, btype = struct.unpack_from("<I4s", data, 20 + jlen)
    assert btype == b"BIN\0" and blen == doc["buffers"][0]["byteLength"] and 28 + jlen + blen == len(data)
    blob = data[28 + jlen:]
    view = doc["bufferViews"][doc["images"][6 * 1 + 2]["bufferView"]]  # mip 1, face +Y
    png = blob[view["byteOffset"]:view["byteOffset"] + view["byteLength"]]
    px = oiio_png(png, tmp_path)
    assert px.shape == (8, 8, 4)
    want = file_image_twin(levels[1], 2)
    assert (np.abs(fromrgbd_babylon(px) - want) / (want.max(-1, keepdims=True) + 1e-3)).max() < 0.02


def test_rgbd_encode_matches_babylon_formula_and_limits():
    rgb = np.array([[0.0, 0.0, 0.0], [0.5, 0.25, 1.0], [2.0, 1.0, 0.0], [255.0, 1.0, 0.0], [100.0, 50.0, 3.0]])
    enc = rgbd_encode(rgb)
    # D = floor(max(255 / maxRGB, 1)) / 255, saturated
    assert list(enc[:, 3]) == [255, 255, 127, 1, 2]
    # RGBD shares one scale per texel: the error is relative to the texel's largest channel
    err = np.abs(rgbd_decode(enc) - rgb) / np.maximum(rgb.max(-1, keepdims=True), 1e-3)
    assert err.max() < 0.01
    assert rgbd_decode(enc)[3, 0] == RGBD_MAX


def test_overrange_and_negative_policy():
    levels = chain(8, 8)
    levels[0][0, 0, 0, 0] = 300.0
    with pytest.raises(FormatError, match="1 values above the maximum 255"):
        write_gltf_ibl("/tmp/never.glb", levels, np.zeros((9, 3)))
    levels[0][0, 0, 0, 0] = -1.0
    with pytest.raises(FormatError, match="below 0"):
        write_gltf_ibl("/tmp/never.glb", levels, np.zeros((9, 3)))


def test_bad_inputs(tmp_path):
    good = chain(8, 8)
    with pytest.raises(FormatError, match="9 x 3"):
        write_gltf_ibl(tmp_path / "a.glb", good, np.zeros((4, 3)))
    with pytest.raises(FormatError, match="unit quaternion"):
        write_gltf_ibl(tmp_path / "a.glb", good, np.zeros((9, 3)), rotation=(0, 0, 0, 2))
    with pytest.raises(FormatError, match="power of two"):
        write_gltf_ibl(tmp_path / "a.glb", [np.zeros((6, 12, 12, 3))], np.zeros((9, 3)))
    with pytest.raises(FormatError, match=".gltf or .glb"):
        write_gltf_ibl(tmp_path / "a.json", good, np.zeros((9, 3)))
    assert list(tmp_path.iterdir()) == []


def test_radiance_sh_to_irradiance_constant_environment():
    # constant radiance L: L00 = L * sqrt(4 pi); irradiance E = pi L everywhere -> E00 = pi L sqrt(4 pi)
    L = np.zeros((9, 3))
    L[0] = 2.0 * math.sqrt(4 * math.pi)
    E = radiance_sh_to_irradiance(L)
    assert np.allclose(E[0] * 0.5 / math.sqrt(math.pi), math.pi * 2.0)
    L1 = np.zeros((9, 3))
    L1[1] = 1.0
    assert radiance_sh_to_irradiance(L1, condon_shortley=False)[1, 0] == pytest.approx(-2 * math.pi / 3)


def babylon_irradiance(coeffs, n):
    """E(n) as Babylon.js reads a file's irradianceCoefficients in a right-handed scene, written
    from its sources: the basis of Maths/sphericalPolynomial (SH3ylmBasisConstants x
    SH3ylmBasisTrigonometricTerms: real SH with the Condon-Shortley phase) evaluated at
    (x, y, -z) of the normal (pbrBlockReflection: irradianceVector.z *= -1 under
    REFLECTIONMAP_OPPOSITEZ, which a right-handed scene sets for a cube without invertZ)."""
    x, y, z = n[:, 0], n[:, 1], -n[:, 2]
    k0, k1, k2 = math.sqrt(1 / (4 * math.pi)), math.sqrt(3 / (4 * math.pi)), math.sqrt(15 / (4 * math.pi))
    Y = np.stack([np.full_like(x, k0), -k1 * y, k1 * z, -k1 * x, k2 * x * y, -k2 * y * z,
                  math.sqrt(5 / (16 * math.pi)) * (3 * z * z - 1), -k2 * x * z, math.sqrt(15 / (16 * math.pi)) * (x * x - y * y)], -1)
    return Y @ np.asarray(coeffs, np.float64)


def test_sh_as_babylon_reads_it(tmp_path):
    """Twin of what an engine gets: radiance SH L in bake's basis (Ramamoorthi & Hanrahan 2001,
    eq. 3 constants, no Condon-Shortley phase) through write_for_target's glTF path; Babylon's
    evaluation of the written coefficients at a normal n must be the irradiance
    E(n) = sum A_l L_lm Y_lm(n) (R&H eq. 7-8) at the same n of bake's world (to R&H's 6 digits).
    Measured in a real Babylon.js (tests/writers/test_engine_babylon.py): the coefficients as
    first written (glTF axes, not z-mirrored) gave E(x, y, -z), off by 76-110 % on the axes
    environment. Random L has every odd-z term, so a missing mirror or a sign fails here."""
    from bake.writers.targets import write_for_target

    rng = np.random.default_rng(3)
    L = rng.normal(size=(9, 3))
    n = rng.normal(size=(500, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    x, y, z = n.T
    Y = np.stack([np.full_like(x, 0.282095), 0.488603 * y, 0.488603 * z, 0.488603 * x, 1.092548 * x * y,
                  1.092548 * y * z, 0.315392 * (3 * z * z - 1), 1.092548 * x * z, 0.546274 * (x * x - y * y)], -1)
    A = np.array([math.pi] + [2 * math.pi / 3] * 3 + [math.pi / 4] * 5)
    E = Y @ (A[:, None] * L)
    write_for_target(tmp_path / "l.gltf", "gltf", chain(16, 16), irradiance_sh=L)
    light = json.loads((tmp_path / "l.gltf").read_text())["extensions"][EXTENSION]["lights"][0]
    got = babylon_irradiance(light["irradianceCoefficients"], n)
    # R&H's constants are given to 6 digits: 1e-6 relative of the largest |E|
    assert np.abs(got - E).max() < 1e-5 * np.abs(E).max(), np.abs(got - E).max()
    unmirrored = babylon_irradiance(np.asarray(light["irradianceCoefficients"]) * np.array([1, 1, -1, 1, 1, -1, 1, -1, 1])[:, None], n)
    assert np.abs(unmirrored - E).max() > 0.1 * np.abs(E).max()  # the check sees the mirror


def test_pattern_gltf_order(tmp_path):
    levels = [lv[..., :3] for lv in pattern_levels(16)]
    write_gltf_ibl(tmp_path / "p.gltf", levels, np.zeros((9, 3)))
    doc = json.loads((tmp_path / "p.gltf").read_text())
    for m, faces in enumerate(doc["extensions"][EXTENSION]["lights"][0]["specularImages"]):
        for f, idx in enumerate(faces):
            rgb = fromrgbd_babylon(oiio_png(tmp_path / doc["images"][idx]["uri"]))[0, 0]
            held = [0, 1, 2, 3, 5, 4][f]  # the z-mirrored table: slots +Z and -Z hold bake's -Z and +Z
            assert abs(rgb[0] - (held + 1)) < 0.06 and abs(rgb[1] - (m + 0.5)) < 0.06


# ----------------------------------------------------------------- targets

def test_targets_table_and_chain_sizes():
    from bake.writers.targets import TARGETS, chain_sizes, get_target, target_table_markdown

    assert {"gltf", "filament", "three", "unity", "unreal", "generic-ktx2", "generic-dds"} <= set(TARGETS)
    assert chain_sizes(256, "gltf") == [256, 128, 64, 32, 16]
    assert chain_sizes(256, "unreal") == [256]
    assert chain_sizes(8, "generic-ktx2") == [8, 4, 2, 1]
    assert target_table_markdown().count("\n") == len(TARGETS) + 1
    from bake.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown target"):
        get_target("godot")


def test_filament_sh_constant_environment():
    # constant radiance L -> irradiance pi L, Filament stores E / pi pre-scaled: sh[0] = L
    from bake.writers.targets import filament_sh

    L = np.zeros((9, 3))
    L[0] = 3.0 * math.sqrt(4 * math.pi)
    assert np.allclose(filament_sh(L)[0], 3.0, rtol=1e-5)


def test_write_for_target_metadata(tmp_path):
    from bake.writers.targets import write_for_target
    from tests.writers.test_ktx2 import read_ktx2

    out = tmp_path / "f.ktx2"
    write_for_target(out, "generic-ktx2", pattern_levels(4), irradiance_sh=np.ones((9, 3)), roughness=[0, 0.5, 1])
    _, kvd, _ = read_ktx2(out.read_bytes())
    assert kvd["bake.roughness_mapping"] == b"linear\0" and kvd["bake.target"] == b"generic-ktx2\0"
    assert json.loads(kvd["bake.sh"].rstrip(b"\0"))["convention"] == "radiance"
    paths = write_for_target(tmp_path / "u.dds", "generic-dds", pattern_levels(4), roughness=[0, 0.5, 1])
    assert [p.name for p in paths] == ["u.dds", "u.json"]
