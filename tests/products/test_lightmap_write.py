"""The lightmap product's writers (bake/products/lightmap/write.py, gltf.py): the atlases per basis
as OpenEXR / KTX2 / DDS and their JSON, and the glTF copy with the lightmap UVs.

Round trips read back through readers that are not the writer: OpenImageIO for OpenEXR, a KTX2 /
DDS level decoder written here from the specs (header fields, level index, DX10 header), and
bake.scene.gltf.read plus pygltflib for the glTF copy. Precisions: rgba32f and float EXR hold
float32 texels exactly; rgba16f and half EXR hold the binary16 rounding of each value (numpy's
float16 conversion is correctly rounded, so the expected value is x.astype(float16), exactly).
The copy's geometry is compared exactly: the copy holds the source's own float32 vertices
gathered through Chart.xref, and the reader applies the same node transform to them.

The slow tests run the independent readers of ../shared/validators (OpenEXR + OpenImageIO,
ktx-parse + three.js + the Rust ktx2 crate, ddsfile / image_dds / Babylon DDSTools, the Khronos
glTF-Validator) and three.js's GLTFLoader, EXRLoader and KTX2Loader in Node.
"""

import json
import logging
import os
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pygltflib
import pytest

from bake import fileio
from bake.errors import BakeError, ConfigError, FormatError
from bake.scene import bases as B
from bake.products.lightmap import gltf as G
from bake.products.lightmap import write as W
from bake.scene import generate, gltf, unwrap

CONVENTIONS = {b.name: b.convention() for b in B.make(list(B.BASES))}
META = {"conventions": CONVENTIONS, "meshes": [{"name": "plane", "atlas": [0], "error": {"E_rel": 0.004}}],
        "texel_density": 32.0, "seconds": {"lighting": 1.5}}


def random_layers(atlases=2, h=6, w=10, seed=0, scale=10.0):
    """Texels of every basis with signs where the basis has them (SH L1 gradients, AHD h)."""
    rng = np.random.default_rng(seed)
    return {b: [(rng.standard_normal((h, w, W.CHANNELS[b])) * scale).astype(np.float32) for _ in range(atlases)]
            for b in B.BASES}


def read_exr(path):
    """(channel names, (H, W, C) float32) through OpenImageIO."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    assert inp, oiio.geterror()
    spec = inp.spec()
    data = inp.read_image(format="float")
    inp.close()
    return list(spec.channelnames), np.asarray(data)


def exr_texels(path, basis):
    """The basis's texel channels of an EXR, in LAYERS order, by channel name."""
    names, data = read_exr(path)
    want = W._exr_channels(basis)
    assert sorted(names) == sorted(want)
    return data[..., [names.index(n) for n in want]]


def ktx2_level0(data):
    """(vkFormat, (H, W, 4) texels) of a 2D KTX2 (KTX 2.0 spec sec. 3: 12-byte identifier, nine
    uint32 header fields, index, level index of (offset, length, uncompressed length))."""
    assert data[:12] == bytes([0xAB, 0x4B, 0x54, 0x58, 0x20, 0x32, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A])
    vk, _, w, h, depth, layers, faces, levels, scheme = struct.unpack_from("<9I", data, 12)
    assert (depth, layers, faces, levels, scheme) == (0, 0, 1, 1, 0)
    offset, length, _ = struct.unpack_from("<QQQ", data, 80)
    dtype = {97: "<f2", 109: "<f4"}[vk]
    return vk, np.frombuffer(data, dtype, count=h * w * 4, offset=offset).reshape(h, w, 4).astype(np.float32)


def dds_level0(data):
    """(DXGI format, (H, W, 4) texels) of a 2D DDS with a DX10 header (Microsoft DDS_HEADER:
    height and width at bytes 12 and 16 of the file, FourCC at 84, DDS_HEADER_DXT10 at 128)."""
    assert data[:4] == b"DDS "
    h, w = struct.unpack_from("<II", data, 12)
    assert data[84:88] == b"DX10"
    dxgi, dim, misc, size, _ = struct.unpack_from("<5I", data, 128)
    assert (dim, misc, size) == (3, 0, 1)
    dtype = {10: "<f2", 2: "<f4"}[dxgi]
    return dxgi, np.frombuffer(data, dtype, count=h * w * 4, offset=148).reshape(h, w, 4).astype(np.float32)


def listing(folder):
    return sorted(p.name for p in Path(folder).iterdir())


# ---------------------------------------------------------------------------- texel channels

def test_pack_is_the_fit_coefficients_in_layer_order():
    """pack / unpack against each basis's own Fit (bases.py), so a renamed or reshaped
    coefficient fails here; pack's channel j is layer j // 3, channel j % 3."""
    rng = np.random.default_rng(3)
    N, K = 5, 4
    for basis in B.make(list(B.BASES)):
        P = rng.random((N, basis.count, 3)) + 0.1
        fit = basis.fit(P, 0.01 * P, P[:, None] * (1.0 + 0.01 * rng.standard_normal((N, K, 1, 1))))
        texels = W.pack(basis.name, fit.coeffs)
        assert texels.shape == (N, W.CHANNELS[basis.name])
        for j, layer in enumerate(W.LAYERS[basis.name]):
            c = fit.coeffs[layer.coeff]
            assert np.array_equal(texels[:, 3 * j:3 * j + 3], c[:, layer.index] if layer.index is not None else c)
        back = W.unpack(basis.name, texels)
        assert set(back) == set(fit.coeffs)
        for name, value in fit.coeffs.items():
            assert np.array_equal(back[name], value), (basis.name, name)


# ---------------------------------------------------------------------------- images + JSON

@pytest.mark.parametrize("fmt, ptype", [("rgba16f", np.float16), ("rgba32f", np.float32)])
def test_exr_round_trip_and_json_names_the_files(tmp_path, fmt, ptype):
    layers = random_layers()
    out = tmp_path / "lm.exr"
    w = W.write_lightmaps(out, layers, META, fmt=fmt)
    planned = [str(p) for p in W.planned_files(out, list(layers), 2)]
    assert w.paths == planned
    assert listing(tmp_path) == sorted(Path(p).name for p in planned)  # and nothing else (no temporaries)
    for basis in B.BASES:
        for a in range(2):
            got = exr_texels(w.files[basis][a][0], basis)
            assert np.array_equal(got, layers[basis][a].astype(ptype).astype(np.float32)), (basis, a)
    names, _ = read_exr(w.files["irradiance"][0][0])
    assert names == ["R", "G", "B"]  # a one-layer basis keeps bare channel names
    doc = json.loads((tmp_path / "lm.json").read_text())
    in_json = [f for b in doc["bases"].values() for per_atlas in b["files"] for f in per_atlas]
    assert sorted(in_json + ["lm.json"]) == listing(tmp_path)
    assert doc["atlases"] == [{"index": 0, "width": 10, "height": 6}, {"index": 1, "width": 10, "height": 6}]
    assert doc["uv"]["attribute"] == "TEXCOORD_1" and doc["uv"]["v"] == "down"
    assert doc["meshes"] == META["meshes"] and doc["settings"] == {"texel_density": 32.0}  # no timings
    for basis in B.BASES:
        entry = doc["bases"][basis]
        assert entry["convention"] == json.loads(json.dumps(CONVENTIONS[basis]))
        assert entry["shader"] == W.SHADER[basis] and entry["space"] == CONVENTIONS[basis]["space"]
        assert [c for layer in entry["layers"] for c in layer["channels"]] == W._exr_channels(basis)


@pytest.mark.parametrize("ext, fmt", [(".ktx2", "rgba16f"), (".ktx2", "rgba32f"), (".dds", "rgba16f"), (".dds", "rgba32f")])
def test_textures_one_rgba_file_per_layer(tmp_path, ext, fmt):
    layers = random_layers(atlases=1, h=4, w=8, seed=1)
    out = tmp_path / f"lm{ext}"
    w = W.write_lightmaps(out, layers, META, fmt=fmt)
    assert w.paths == [str(p) for p in W.planned_files(out, list(layers), 1)]
    assert listing(tmp_path) == sorted(Path(p).name for p in w.paths)
    ptype = np.float16 if fmt == "rgba16f" else np.float32
    for basis in B.BASES:
        files = w.files[basis][0]
        assert [Path(f).name for f in files] == [f"lm.{layer.name}.0{ext}" for layer in W.LAYERS[basis]]
        for j, f in enumerate(files):
            _, texels = (ktx2_level0 if ext == ".ktx2" else dds_level0)(Path(f).read_bytes())
            want = layers[basis][0][..., 3 * j:3 * j + 3].astype(ptype).astype(np.float32)
            assert np.array_equal(texels[..., :3], want) and np.all(texels[..., 3] == 1.0), (basis, j)
    doc = json.loads((tmp_path / "lm.json").read_text())
    assert doc["container"] == W.CONTAINER_NAMES[ext] and doc["format"] == fmt
    assert [layer["file"] for layer in doc["bases"]["sh_l1"]["layers"]] == [0, 1, 2, 3]


def random_occlusion(atlases=1, h=4, w=8, seed=6, channels=tuple(W.OCCLUSION)):
    """Occlusion channels as the bake stores them: fractions in [0, 1], a unit world-space bent
    normal with signed components."""
    rng = np.random.default_rng(seed)
    out = {}
    for c in channels:
        if c == "bent_normal":
            v = rng.standard_normal((atlases, h, w, 3))
            out[c] = [(x / np.linalg.norm(x, axis=-1, keepdims=True)).astype(np.float32) for x in v]
        else:
            out[c] = [rng.random((h, w, 1)).astype(np.float32) for _ in range(atlases)]
    return out


@pytest.mark.parametrize("ext, fmt", [(".exr", "rgba32f"), (".json", "rgba16f"), (".ktx2", "rgba16f"),
                                      (".ktx2", "rgba32f"), (".dds", "rgba16f")])
def test_occlusion_channels_in_every_container(tmp_path, ext, fmt):
    """The occlusion channels are layers like the bases': one <stem>.occlusion.<atlas>.exr of
    named channels, or one RGBA texture per channel (a scalar in R, repeated in G B; the bent
    normal's signed x y z in R G B); the JSON lists the files, the ranges and the bent normal's
    frame; planned_files is what was written. Exact comparison: half / float store the float16 /
    float32 rounding of each value exactly."""
    layers = {b: random_layers(atlases=2, h=4, w=8)[b] for b in ("irradiance", "hl2")}
    occ = random_occlusion(atlases=2)
    out = tmp_path / f"lm{ext}"
    w = W.write_lightmaps(out, layers, {**META, "ao_distance": 0.5}, fmt=fmt, occlusion=occ)
    assert w.paths == [str(p) for p in W.planned_files(out, list(layers), 2, list(occ))]
    assert listing(tmp_path) == sorted(Path(p).name for p in w.paths)
    ptype = np.float16 if fmt == "rgba16f" else np.float32
    doc = json.loads((tmp_path / "lm.json").read_text())
    entry = doc["occlusion"]
    assert entry["files"] == [[Path(p).name for p in g] for g in w.files["occlusion"]]
    assert entry["channels"]["ao"]["range"] == [0.0, 1.0] == entry["channels"]["sky_visibility"]["range"]
    assert entry["channels"]["ao"]["ao_distance"] == 0.5
    assert "WORLD frame" in entry["channels"]["bent_normal"]["encoding"]
    assert "cosine-weighted fraction" in entry["channels"]["ao"]["meaning"]
    assert "occlusion_channels" not in doc.get("settings", {})
    for a in range(2):
        if ext in (".exr", ".json"):
            (f,) = w.files["occlusion"][a]
            assert Path(f).name == f"lm.occlusion.{a}.exr"
            names, data = read_exr(f)  # OpenEXR stores channels sorted by name: read them by name
            order = ["ao", "bent_normal.X", "bent_normal.Y", "bent_normal.Z", "sky_visibility"]
            assert sorted(names) == order
            want = np.concatenate([occ[c][a] for c in W.OCCLUSION], axis=-1).astype(ptype).astype(np.float32)
            assert np.array_equal(data[..., [names.index(n) for n in order]], want)
            assert [ch for c in entry["channels"].values() for ch in c["channels"]] == order
        else:
            files = w.files["occlusion"][a]
            assert [Path(f).name for f in files] == [f"lm.{c}.{a}{ext}" for c in W.OCCLUSION]
            for j, (f, c) in enumerate(zip(files, W.OCCLUSION)):
                assert entry["channels"][c]["file"] == j
                _, texels = (ktx2_level0 if ext == ".ktx2" else dds_level0)(Path(f).read_bytes())
                want = occ[c][a].astype(ptype).astype(np.float32)
                want = np.repeat(want, 3, axis=-1) if want.shape[-1] == 1 else want
                assert np.array_equal(texels[..., :3], want) and np.all(texels[..., 3] == 1.0), (c, a)
    assert np.min(occ["bent_normal"][0]) < 0  # the signed components really are stored signed


def test_occlusion_subset_and_bad_occlusion(tmp_path):
    """A subset keeps OCCLUSION order in the file; a wrong shape, atlas count or name is one clean
    FormatError, with nothing written."""
    layers = {"irradiance": random_layers(atlases=1, h=4, w=8)["irradiance"]}
    occ = random_occlusion(channels=("sky_visibility", "ao"))
    w = W.write_lightmaps(tmp_path / "a.exr", layers, META, occlusion=occ)
    names, _ = read_exr(w.files["occlusion"][0][0])
    assert names == ["ao", "sky_visibility"]
    assert list(w.description["occlusion"]["channels"]) == ["ao", "sky_visibility"]
    bad = [({"ao": [np.zeros((4, 8, 3), np.float32)]}, r"occlusion ao atlas 0 is float32 \(4, 8, 3\)"),
           ({"ao": occ["ao"] * 2}, "occlusion ao: 2 atlases"),
           ({"cavity": occ["ao"]}, "occlusion channels"),
           ({"ao": [np.zeros((4, 8, 1), np.int32)]}, "expected float")]
    for o, message in bad:
        with pytest.raises(FormatError, match=message):
            W.write_lightmaps(tmp_path / "b.ktx2", layers, META, occlusion=o)
    assert not [n for n in listing(tmp_path) if n.startswith("b.")]


@pytest.mark.parametrize("name", ["lm.json", "lm.ktx2", "lm.dds"])
def test_bytes_are_deterministic(tmp_path, name):
    """The same layers written twice (into two folders) give the same bytes; a .json OUT writes
    OpenEXR images beside it."""
    layers = random_layers(atlases=1)
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    wa = W.write_lightmaps(a / name, layers, META)
    W.write_lightmaps(b / name, layers, META)
    if name.endswith(".json"):
        assert Path(wa.json) == a / "lm.json" and all(p.endswith((".exr", ".json")) for p in wa.paths)
    assert listing(a) == listing(b)
    for name in listing(a):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_overrange_refused_with_one_line_and_nothing_written(tmp_path, caplog):
    layers = random_layers(atlases=2, seed=2)
    layers["hl2"][1][2, 3, 4] = 7.0e4  # above binary16's 65504
    layers["hl2"][1][0, 0, 0] = -1.0e5
    for out in (tmp_path / "lm.exr", tmp_path / "lm.ktx2"):
        with pytest.raises(FormatError) as e:
            W.write_lightmaps(out, layers, META, fmt="rgba16f")
        line = str(e.value)
        assert "\n" not in line and "65504" in line and "--overrange clamp" in line
        if out.suffix == ".exr":  # the one file holding both values: both counted
            assert line.startswith(f"{tmp_path / 'lm.hl2.1.exr'}: 1 values above the maximum 65504 and 1 values below")
        else:  # layer 0 of atlas 1 is checked first
            assert line.startswith(f"{tmp_path / 'lm.hl2_0.1.ktx2'}: 1 values below the minimum -65504")
        assert listing(tmp_path) == []
    # rgba32f keeps them; "clamp" clamps them to +-65504 with one logged count per file
    W.write_lightmaps(tmp_path / "keep.exr", layers, META, fmt="rgba32f")
    assert exr_texels(tmp_path / "keep.hl2.1.exr", "hl2")[2, 3, 4] == 7.0e4
    with caplog.at_level(logging.WARNING, logger="bake.writers"):
        W.write_lightmaps(tmp_path / "clamp.exr", layers, META, fmt="rgba16f", overrange="clamp")
    got = exr_texels(tmp_path / "clamp.hl2.1.exr", "hl2")
    assert got[2, 3, 4] == 65504.0 and got[0, 0, 0] == -65504.0
    assert [r.getMessage() for r in caplog.records if "clamped" in r.getMessage()] == [
        f"{tmp_path / 'clamp.hl2.1.exr'}: clamped 1 values above the maximum 65504 and 1 values below the "
        "minimum -65504 to fit half-float EXR"]
    # NaN is never stored, whatever the policy
    layers = random_layers(atlases=2, seed=2)
    layers["sh_l1"][0][1, 1, 1] = np.nan
    for policy in ("error", "clamp"):
        with pytest.raises(FormatError, match="1 NaN values"):
            W.write_lightmaps(tmp_path / "nan.dds", layers, META, overrange=policy)
    assert not [n for n in listing(tmp_path) if n.startswith("nan")]


@pytest.mark.parametrize("error", [RuntimeError("writer crashed"), OSError(28, "No space left on device")])
def test_failed_write_leaves_the_old_set_and_no_partial_file(tmp_path, monkeypatch, error):
    out = tmp_path / "lm.exr"
    W.write_lightmaps(out, random_layers(seed=4), META)
    before = {n: (tmp_path / n).read_bytes() for n in listing(tmp_path)}
    real, calls = W._write_exr, []

    def third_fails(path, *args):
        calls.append(path)
        if len(calls) == 3:  # two images of the new set are complete temporaries by now
            raise error
        return real(path, *args)

    monkeypatch.setattr(W, "_write_exr", third_fails)
    with pytest.raises(BakeError if isinstance(error, OSError) else RuntimeError) as e:
        W.write_lightmaps(out, random_layers(seed=5), META)
    if isinstance(error, OSError):
        assert str(e.value) == f"{out}: cannot write: No space left on device (no partial file was left)"
    assert len(calls) == 3
    assert {n: (tmp_path / n).read_bytes() for n in listing(tmp_path)} == before
    assert not [n for n in listing(tmp_path) if fileio.is_temporary(n)]


def test_bad_layers_and_options_are_clean_errors(tmp_path):
    good = random_layers(atlases=1)
    cases = [
        ({**good, "hl2": [good["hl2"][0][..., :6]]}, {}, FormatError, r"hl2 atlas 0 has shape \(6, 10, 6\) \(expected \(H, W, 9\)"),
        ({**good, "sh_l1": good["sh_l1"] * 2}, {}, FormatError, "expected every basis to have the same number of atlases"),
        ({**good, "sh_l2": good["sh_l1"]}, {}, FormatError, "unknown lightmap basis 'sh_l2'"),
        ({"irradiance": [good["irradiance"][0][:3]], "hl2": good["hl2"]}, {}, FormatError, "sizes differ between bases"),
        (good, {"fmt": "b10g11r11"}, ConfigError, "not a lightmap texel format"),
        (good, {"zstd": True}, ConfigError, "zstd supercompression is a KTX2 feature"),
        ({}, {}, FormatError, "no lightmap layers"),
    ]
    for layers, opts, kind, message in cases:
        with pytest.raises(kind, match=message):
            W.write_lightmaps(tmp_path / "lm.exr", layers, META, **opts)
    with pytest.raises(FormatError, match="no convention for ahd"):
        W.write_lightmaps(tmp_path / "lm.exr", good, {"conventions": {k: v for k, v in CONVENTIONS.items() if k != "ahd"}})
    with pytest.raises(FormatError, match=r"mesh 'plane': atlas \[3\]"):
        W.write_lightmaps(tmp_path / "lm.exr", good, {**META, "meshes": [{"name": "plane", "atlas": 3}]})
    with pytest.raises(ConfigError, match="unknown lightmap output extension '.png'"):
        W.planned_files(tmp_path / "lm.png", ["irradiance"], 1)
    assert listing(tmp_path) == []


# ---------------------------------------------------------------------------- the glTF copy

def build_scene(folder):
    """A .gltf scene: a lit plane (node 0) instanced by a lit node, a lit mirrored node (negative
    determinant) and an unlit node; a lit cube whose faces land in separate 48-texel atlases; a
    lit plane with its own TEXCOORD_0 / TEXCOORD_1 whose material samples an external occlusion
    PNG through TEXCOORD_1."""
    from bake.writers.image import write_image

    b = generate.plane(n=2)
    mesh = b.gltf.nodes[0].mesh
    lit = {"lightmapped": True, "texel_density": 32.0}
    b.add_node("plane_moved", translation=[3.0, 0.0, 0.0], rotation=[0.0, 0.38268343, 0.0, 0.92387953], mesh=mesh, flags=lit)
    b.add_node("plane_mirrored", translation=[-3.0, 0.0, 0.0], scale=[-1.0, 1.0, 1.0], mesh=mesh, flags=lit)
    b.add_node("plane_unlit", translation=[0.0, 0.0, 5.0], mesh=mesh)
    p, f, n = generate.box_faces([0.0, 1.0, 0.0], [1.0, 2.0, 1.0])
    b.add_mesh("cube", p, f, normals=n, flags={"lightmapped": True, "texel_density": 40.0})
    p, f, n = generate.quad_grid([0.0, 0.0, 3.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], 2, 2)
    uv = p[:, [2, 0]] - [3.0, 0.0]
    ao = b.add_material("ao")
    b.gltf.materials[ao].occlusionTexture = pygltflib.OcclusionTextureInfo(index=0, texCoord=1)
    b.gltf.images = [pygltflib.Image(uri="ao%20map.png")]
    b.gltf.textures = [pygltflib.Texture(source=0)]
    b.add_mesh("ao_plane", p, f, normals=n, uv0=uv, uv1=uv, material=ao, flags=lit)
    write_image(folder / "ao map.png", np.full((4, 4, 3), 0.5), srgb=False)
    return b.write(folder / "scene.gltf")


@pytest.fixture(scope="module")
def lit(tmp_path_factory):
    """(source path, scene, atlas, Written) shared by the copy tests: one xatlas run (~0.6 s)."""
    folder = tmp_path_factory.mktemp("lightmap_scene")
    src = build_scene(folder)
    scene = gltf.read(src)
    atlas = unwrap.unwrap(scene.meshes, texel_density=32.0, atlas_size=48)
    layers = {b: [np.zeros((atlas.height, atlas.width, W.CHANNELS[b]), np.float32)] * atlas.count
              for b in ("irradiance", "hl2")}
    maps = folder / "maps"
    maps.mkdir()
    written = W.write_lightmaps(maps / "lm.exr", layers, {"conventions": CONVENTIONS})
    return src, scene, atlas, written


def read_copy(path, monkeypatch):
    """bake.scene.gltf.read of the copy (the reader takes extras.bake.lightmap as a known key)."""
    return gltf.read(path)


def copy_json(path):
    data = Path(path).read_bytes()
    if data[:4] == b"glTF":
        n, = struct.unpack_from("<I", data, 12)
        return json.loads(data[20:20 + n])
    return json.loads(data)


def face_normals(tri):
    return np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])


@pytest.mark.parametrize("name", ["copy.glb", "sub/copy.gltf"])
def test_copy_reads_back_with_the_same_geometry_and_uv1(lit, tmp_path, monkeypatch, name):
    src, scene, atlas, written = lit
    out = tmp_path / name
    out.parent.mkdir(exist_ok=True)
    paths = G.write_gltf_copy(src, scene, atlas, written.files, out)
    assert paths == [str(p) for p in G.planned_files(out)]
    assert listing(out.parent) == sorted(Path(p).name for p in paths)
    copy_scene = read_copy(out, monkeypatch)
    doc = copy_json(out)
    for i, m in enumerate(scene.meshes):
        charts = [c for c in atlas.charts if c.mesh == i]
        mine = [c for c in copy_scene.meshes if c.node == m.node or doc["nodes"][c.node].get("name", "").startswith(
            f"{doc['nodes'][m.node].get('name')}#lightmap")]
        if not m.lightmapped:  # untouched: same vertices, no lightmap UVs
            assert len(mine) == 1 and np.array_equal(mine[0].positions, m.positions) and mine[0].uv1 is None
            continue
        # one copy instance per atlas the instance landed in, in atlas order
        assert len(mine) == len(charts), m.name
        for c, cm in zip(charts, mine):
            tri_copy = cm.positions[cm.indices]
            tri_src = m.positions[m.indices[c.faces]]
            assert np.array_equal(np.sort(tri_copy, axis=1), np.sort(tri_src, axis=1)), m.name  # exact (docstring)
            assert np.all(np.einsum("ij,ij->i", face_normals(tri_copy), face_normals(tri_src)) > 0), m.name  # winding
            assert np.array_equal(cm.normals, m.normals[c.xref]), m.name
            ref = doc["nodes"][cm.node]["extras"]["bake"]["lightmap"]
            assert ref["atlas"] == c.atlas and ref["scale_offset"] == [1, 1, 0, 0]
            if m.name == "ao_plane":  # TEXCOORD_1 is its material's (test_material_on_texcoord_1_...)
                assert ref["texcoord"] == 2 and np.array_equal(cm.uv1, m.uv1[c.xref])
            else:
                assert ref["texcoord"] == 1 and np.array_equal(cm.uv1, c.uv.astype(np.float32)), m.name
            assert set(ref["files"]) == {"irradiance", "hl2"}
            for basis, uris in ref["files"].items():
                assert [os.path.normpath(out.parent / u) for u in uris] == written.files[basis][c.atlas]
    # pygltflib (an independent parser) reads it, with the same node count as the JSON
    g = pygltflib.GLTF2.load(str(out))
    assert len(g.nodes) == len(doc["nodes"]) and len(g.buffers) == 1


def test_instanced_and_mirrored_nodes_get_their_own_meshes(lit, tmp_path):
    src, scene, atlas, written = lit
    out = tmp_path / "copy.gltf"
    G.write_gltf_copy(src, scene, atlas, written.files, out)
    source, doc = json.loads(Path(src).read_text()), copy_json(out)
    names = {n["name"]: n for n in doc["nodes"]}
    # the unlit instance keeps the original mesh, untouched; each lit instance has a mesh of its own
    assert names["plane_unlit"]["mesh"] == source["nodes"][3]["mesh"] == 0
    assert doc["meshes"][0] == source["meshes"][0]
    lit_meshes = [names[k]["mesh"] for k in ("plane", "plane_moved", "plane_mirrored")]
    assert len(set(lit_meshes)) == 3 and 0 not in lit_meshes
    # the cube (its own mesh, used by one node) is rewritten in place and split by atlas
    cube = names["cube"]
    children = [doc["nodes"][c] for c in cube.get("children", [])]
    cube_atlases = sorted(c.atlas for c in atlas.charts if c.name == "cube")
    assert cube["mesh"] == source["nodes"][4]["mesh"] and len(cube_atlases) > 1
    assert [cube["extras"]["bake"]["lightmap"]["atlas"]] + [c["extras"]["bake"]["lightmap"]["atlas"] for c in children] == cube_atlases
    assert [c["name"] for c in children] == [f"cube#lightmap{k}" for k in cube_atlases[1:]]
    assert cube["extras"]["bake"]["lightmapped"] is True  # the node's own extras are kept


def test_material_on_texcoord_1_keeps_it_and_images(lit, tmp_path, monkeypatch):
    """ao_plane's material samples its occlusion map through TEXCOORD_1: the lightmap UVs go to
    TEXCOORD_2 and the source TEXCOORD_1 is kept. The external PNG is embedded in a .glb and
    re-pointed (percent-encoded, relative) from a .gltf in another folder."""
    src, scene, atlas, written = lit
    for out in (tmp_path / "copy.glb", tmp_path / "sub" / "copy.gltf"):
        out.parent.mkdir(exist_ok=True)
        G.write_gltf_copy(src, scene, atlas, written.files, out)
        doc = copy_json(out)
        node = next(n for n in doc["nodes"] if n["name"] == "ao_plane")
        assert node["extras"]["bake"]["lightmap"]["texcoord"] == 2
        prim = doc["meshes"][node["mesh"]]["primitives"][0]
        assert {"TEXCOORD_0", "TEXCOORD_1", "TEXCOORD_2"} <= set(prim["attributes"])
        g = pygltflib.GLTF2.load(str(out))
        image = doc["images"][0]
        if out.suffix == ".glb":
            view = doc["bufferViews"][image["bufferView"]]
            blob = g.binary_blob()
            assert image["mimeType"] == "image/png" and "uri" not in image
            assert blob[view["byteOffset"]:view["byteOffset"] + view["byteLength"]] == (Path(src).parent / "ao map.png").read_bytes()
        else:
            assert image["uri"] == os.path.relpath(Path(src).parent / "ao map.png", out.parent).replace(" ", "%20")
    copy_scene = read_copy(tmp_path / "copy.glb", monkeypatch)
    m_src = next(m for m in scene.meshes if m.name == "ao_plane")
    m_copy = next(m for m in copy_scene.meshes if m.name == "ao_plane")
    chart = next(c for c in atlas.charts if c.name == "ao_plane")
    assert np.array_equal(m_copy.uv1, m_src.uv1[chart.xref])  # the material's own UVs, gathered


def test_copy_is_deterministic_and_never_replaces_its_source(lit, tmp_path):
    src, scene, atlas, written = lit
    a = G.write_gltf_copy(src, scene, atlas, written.files, tmp_path / "a.glb")
    b = G.write_gltf_copy(src, scene, atlas, written.files, tmp_path / "b.glb")
    assert Path(a[0]).read_bytes() == Path(b[0]).read_bytes()
    with pytest.raises(ConfigError, match="would overwrite the input"):
        G.write_gltf_copy(src, scene, atlas, written.files, src)
    with pytest.raises(ConfigError, match="must end in .gltf or .glb"):
        G.write_gltf_copy(src, scene, atlas, written.files, tmp_path / "copy.obj")


def test_copy_refuses_an_atlas_of_another_scene(lit, tmp_path):
    src, scene, atlas, written = lit
    other = unwrap.Atlas(atlas.width, atlas.height, atlas.count, [c for c in atlas.charts if c.name != "cube"],
                         atlas.texel_density)
    with pytest.raises(BakeError, match="cube: lightmapped but the atlas has no chart"):
        G.write_gltf_copy(src, scene, other, written.files, tmp_path / "copy.glb")
    with pytest.raises(BakeError, match="files for 1 atlases"):
        G.write_gltf_copy(src, scene, atlas, {"irradiance": written.files["irradiance"][:1]}, tmp_path / "copy.glb")
    assert listing(tmp_path) == []


def test_glb_source_copy(tmp_path, monkeypatch):
    """A .glb source (buffer 0 = the BIN chunk) copied to a .gltf with its .bin."""
    b = generate.plane(n=3)
    src = b.write(tmp_path / "plane.glb")
    scene = gltf.read(src)
    atlas = unwrap.unwrap(scene.meshes, texel_density=32.0, atlas_size=64)
    files = W.write_lightmaps(tmp_path / "lm.exr", {"irradiance": [np.ones((64, 64, 3), np.float32)] * atlas.count},
                              {"conventions": CONVENTIONS}).files
    out = tmp_path / "copy.gltf"
    G.write_gltf_copy(src, scene, atlas, files, out)
    m, c = scene.meshes[0], read_copy(out, monkeypatch).meshes[0]
    assert np.array_equal(np.sort(c.positions[c.indices], axis=1), np.sort(m.positions[m.indices[atlas.charts[0].faces]], axis=1))
    assert np.array_equal(c.uv1, atlas.charts[0].uv.astype(np.float32))
    assert copy_json(out)["buffers"] == [{"uri": "copy.bin", "byteLength": (tmp_path / "copy.bin").stat().st_size}]


def test_reader_accepts_the_reference(lit, tmp_path):
    src, scene, atlas, written = lit
    G.write_gltf_copy(src, scene, atlas, written.files, tmp_path / "copy.glb")
    assert len(gltf.read(tmp_path / "copy.glb").lightmapped) > len(scene.lightmapped)  # + the cube's children


# ---------------------------------------------------------------------------- independent readers (slow)

VALIDATORS = Path(__file__).resolve().parents[2].parent / "shared" / "validators"
HOME = Path(os.environ.get("VALIDATORS_HOME", Path.home() / ".cache" / "ibl-validators"))
NODE_MODULES = HOME / "node" / "node_modules"
needs_validators = pytest.mark.skipif(not (HOME.is_dir() and (VALIDATORS / "validate_gltf.sh").is_file()),
                                      reason=f"validators not set up ({HOME}; run .ci/validators.sh)")


def validate(kind, path):
    r = subprocess.run([str(VALIDATORS / f"validate_{kind}.sh"), str(path)], capture_output=True, text=True, timeout=120)
    return r.returncode, r.stdout + r.stderr


@pytest.mark.slow
@needs_validators
def test_validators_read_images_and_copies(lit, tmp_path):
    src, scene, atlas, written = lit
    layers = random_layers(atlases=1, h=8, w=16, seed=6)
    outs = {ext: W.write_lightmaps(tmp_path / f"lm{ext}", layers, META) for ext in (".exr", ".ktx2", ".dds")}
    checks = [("exr", outs[".exr"].files["sh_l1"][0][0], "RESULT exr-readers PASS"),
              ("ktx2", outs[".ktx2"].files["ahd"][0][2], "RESULT ktx-parse+three PASS"),
              ("ktx2", outs[".ktx2"].files["hl2"][0][1], "RESULT rust-ktx2 PASS"),
              ("dds", outs[".dds"].files["sh_l1"][0][3], "RESULT rust-image_dds PASS"),
              ("dds", outs[".dds"].files["irradiance"][0][0], "RESULT node-dds PASS")]
    for name in ("copy.glb", "copy.gltf"):
        G.write_gltf_copy(src, scene, atlas, written.files, tmp_path / name)
        checks.append(("gltf", tmp_path / name, "RESULT gltf-validator PASS"))
    for kind, path, expect in checks:
        rc, log = validate(kind, path)
        assert rc == 0 and expect in log, f"{path}: rc={rc}\n{log[-2500:]}"
    # the OpenEXR reference bindings see the layers, RGB each, with the texels written (half)
    py = HOME / "venv" / "bin" / "python"
    code = ("import sys, json, OpenEXR\nf = OpenEXR.File(sys.argv[1])\n"
            "print(json.dumps({k: v.pixels.astype('float64').tolist() for k, v in f.channels().items()}))")
    got = json.loads(subprocess.run([str(py), "-c", code, str(outs[".exr"].files["sh_l1"][0][0])], capture_output=True,
                                    text=True, check=True, timeout=60).stdout)
    assert sorted(got) == [f"sh_l1_{i}" for i in range(4)]
    for i in range(4):
        want = layers["sh_l1"][0][..., 3 * i:3 * i + 3].astype(np.float16).astype(np.float64)
        assert np.array_equal(np.asarray(got[f"sh_l1_{i}"]), want)


THREE_CHECK = """
import { readFileSync } from 'node:fs';
import { FloatType, Texture } from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';
import { EXRLoader } from 'three/examples/jsm/loaders/EXRLoader.js';
import { KTX2Loader } from 'three/examples/jsm/loaders/KTX2Loader.js';
const ab = (p) => { const b = readFileSync(p); return b.buffer.slice(b.byteOffset, b.byteOffset + b.byteLength); };
const [glb, exr, ktx2] = process.argv.slice(2);
const out = { meshes: [] };
// Node has no image decoder: material textures load as empty Textures (the geometry is what is checked)
const gltf = await new GLTFLoader().register(() => ({ name: 'stub_textures', loadTexture: () => Promise.resolve(new Texture()) }))
  .parseAsync(ab(glb), '');
gltf.scene.traverse((o) => {
  if (!o.isMesh) return;
  const owner = o.userData.bake ? o : o.parent;
  const lightmap = (owner.userData.bake || {}).lightmap || null;
  const uv = lightmap ? o.geometry.attributes[lightmap.texcoord === 0 ? 'uv' : 'uv' + lightmap.texcoord] : null;
  out.meshes.push({ name: owner.name, lightmap, uv: uv ? Array.from(uv.array) : null,
    vertices: o.geometry.attributes.position.count });
});
const e = new EXRLoader().setDataType(FloatType).parse(ab(exr));
out.exr = { width: e.width, height: e.height, row0: Array.from(e.data.slice(0, 4 * e.width)) };
const loader = new KTX2Loader();
loader.workerConfig = { astcSupported: false, astcHDRSupported: false, etc1Supported: false, etc2Supported: false,
  dxtSupported: true, bptcSupported: true, pvrtcSupported: false };
const t = await loader._createTexture(ab(ktx2));
out.ktx2 = { width: t.image.width, row0: Array.from(t.mipmaps[0].data.slice(0, 4 * t.image.width)) };
console.log(JSON.stringify(out));
"""


@pytest.mark.slow
@pytest.mark.skipif(not NODE_MODULES.joinpath("three").is_dir() or not shutil.which("node"),
                    reason="three.js (validators' node_modules) or node missing")
def test_three_js_loads_the_copy_and_the_row_order_stated(lit, tmp_path):
    """three.js r187 in Node: GLTFLoader gives each lit mesh the chart UVs in the attribute the
    reference's texcoord names (uv1; uv2 for ao_plane) and the reference in userData; EXRLoader returns an EXR's rows bottom first, KTX2Loader top first
    (the gltf.py docstring's instructions rest on these two)."""
    src, scene, atlas, written = lit
    G.write_gltf_copy(src, scene, atlas, written.files, tmp_path / "copy.glb")
    rows = np.zeros((4, 8, 3), np.float32)
    rows[0], rows[-1] = 1.0, 2.0  # top row 1, bottom row 2
    exr = W.write_lightmaps(tmp_path / "rows.exr", {"irradiance": [rows]}, META).files["irradiance"][0][0]
    ktx2 = W.write_lightmaps(tmp_path / "rows.ktx2", {"irradiance": [rows]}, META, fmt="rgba32f").files["irradiance"][0][0]
    (tmp_path / "node_modules").symlink_to(NODE_MODULES)
    (tmp_path / "check.mjs").write_text(THREE_CHECK)
    r = subprocess.run(["node", str(tmp_path / "check.mjs"), str(tmp_path / "copy.glb"), exr, ktx2],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["exr"]["row0"][::4] == [2.0] * 8  # the file's bottom row comes first
    assert got["ktx2"]["row0"][::4] == [1.0] * 8  # the file's top row comes first
    by_name = {}
    for m in got["meshes"]:
        by_name.setdefault(m["name"], []).append(m)
    for i, m in enumerate(scene.meshes):
        if not m.lightmapped:
            continue
        charts = [c for c in atlas.charts if c.mesh == i]
        c = charts[0]
        (three,) = by_name[m.name]
        assert three["lightmap"]["atlas"] == c.atlas and three["vertices"] == len(c.xref)
        uv = np.asarray(three["uv"], np.float32).reshape(-1, 2)
        assert np.array_equal(uv, c.uv.astype(np.float32)), m.name
