"""End to end through the CLI (bake.cli.main): `bake specular`, `bake irradiance`, `bake dfg` write
the container OUT's extension names (.ktx2 .dds .exr .gltf .glb .json .h), --target profiles,
the over-range policy, and one `error: ...` line with no partial file for bad input or output.

The files are parsed here from the specifications (KTX 2.0 header, level index and key/value
data; DDS_HEADER / DDS_HEADER_DXT10; the GLB chunks) and, when ../shared/validators is set up,
one specular output per container goes through the readers written by others. Small sizes:
the whole file runs in well under 40 s.
"""

import json
import os
import re
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from bake.cli import main
from bake.envmap import EnvMap
from bake.products import specular as S
from bake.products.irradiance import gltf_irradiance_coefficients, sh_project
from bake.writers.image import write_image
from bake.writers.gltf import gltf_sh

VALIDATORS = Path(__file__).resolve().parents[2].parent / "shared" / "validators"
VALIDATORS_HOME = Path(os.environ.get("VALIDATORS_HOME", Path.home() / ".cache" / "ibl-validators"))
HAVE_VALIDATORS = VALIDATORS_HOME.is_dir() and (VALIDATORS / "validate_ktx2.sh").is_file()

# vkFormat (Vulkan VkFormat enum) and DXGI_FORMAT values the files must carry
VK = {"rgba16f": 97, "rgba32f": 109, "b10g11r11": 122, "e5b9g9r9": 123, "rg16f": 83, "rg32f": 103}
DXGI = {"rgba16f": 10, "rgba32f": 2, "b10g11r11": 26, "e5b9g9r9": 67, "rg16f": 34, "rg32f": 16}
D3DFMT = {"rgba16f": 113, "rgba32f": 116}  # legacy-header FourCC values
HALF_MAX = 65504.0

FAST = ["--quality", "draft"]  # the sample count does not matter for the container


# ----------------------------------------------------------------------------- helpers
def bake(capsys, *args):
    """Run `bake ARGS` in-process; returns (exit status, stdout, stderr)."""
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args])
    out, err = capsys.readouterr()
    return exc.value.code, out, err


def ok(capsys, *args):
    code, out, err = bake(capsys, *args)
    assert code == 0, f"bake {' '.join(map(str, args))} -> {code}\n{out}\n{err}"
    return out


def assert_one_error_line(capsys, *args, match=None):
    """The command fails with status 1 and exactly one `error: ...` line, no traceback."""
    code, out, err = bake(capsys, *args)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 1, f"exit {code}, stderr {err!r}"
    assert len(lines) == 1 and lines[0].startswith("error: "), f"expected one error line, got {err!r}"
    assert "Traceback" not in out + err
    if match:
        assert re.search(match, lines[0]), f"{lines[0]!r} does not match {match!r}"
    return lines[0]


def leftovers(folder):
    """Everything in `folder` that a failed write might have left (temporary .part files too)."""
    return sorted(p.name for p in Path(folder).iterdir() if p.name != "env.exr")


def read_ktx2(path):
    """KTX 2.0 header, level index and key/value data -> (header, kvd, raw level bytes)."""
    data = Path(path).read_bytes()
    assert data[:12] == b"\xabKTX 20\xbb\r\n\x1a\n"
    vk, type_size, w, h, d, layers, faces, nlev, scheme = struct.unpack_from("<9I", data, 12)
    dfd_off, dfd_len, kvd_off, kvd_len = struct.unpack_from("<IIII", data, 48)
    levels = []
    for i in range(nlev):
        off, length, ulen = struct.unpack_from("<QQQ", data, 80 + 24 * i)
        raw = data[off:off + length]
        if scheme == 2:
            import zstandard

            raw = zstandard.ZstdDecompressor().decompress(raw, max_output_size=ulen)
        assert len(raw) == ulen
        levels.append(raw)
    kvd, p = {}, kvd_off
    while p < kvd_off + kvd_len:
        n, = struct.unpack_from("<I", data, p)
        key, _, value = data[p + 4:p + 4 + n].partition(b"\0")
        kvd[key.decode()] = value.rstrip(b"\0").decode()
        p += 4 + n + (-(4 + n) % 4)
    return dict(vk=vk, w=w, h=h, faces=faces, levels=nlev, scheme=scheme), kvd, levels


def ktx2_float_levels(header, raw_levels, dtype):
    out = []
    for i, raw in enumerate(raw_levels):
        n = max(1, header["w"] >> i)
        m = max(1, header["h"] >> i)
        out.append(np.frombuffer(raw, dtype=dtype).reshape(header["faces"], m, n, -1))
    return out


def read_dds(path):
    """DDS_HEADER (+ DDS_HEADER_DXT10) -> dict(dxgi or fourcc, w, h, mips, cube)."""
    data = Path(path).read_bytes()
    assert data[:4] == b"DDS "
    _, flags, h, w, _, _, mips = struct.unpack_from("<7I", data, 4)
    fourcc, = struct.unpack_from("<I", data, 84)
    caps2, = struct.unpack_from("<I", data, 112)
    info = dict(w=w, h=h, mips=mips if flags & 0x20000 else 1, cube=bool(caps2 & 0x200), size=len(data))
    if fourcc == struct.unpack("<I", b"DX10")[0]:
        info["dxgi"], _, misc, array_size, _ = struct.unpack_from("<5I", data, 128)
        info["cube"] = info["cube"] and bool(misc & 0x4) and array_size == 1
    else:
        info["fourcc"] = fourcc
    return info


def read_glb(path):
    data = Path(path).read_bytes()
    magic, version, total = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and total == len(data)
    n, kind = struct.unpack_from("<I4s", data, 12)
    assert kind == b"JSON"
    return json.loads(data[20:20 + n])


def validate(kind, path, *flags):
    r = subprocess.run([str(VALIDATORS / f"validate_{kind}.sh"), str(path), *flags], capture_output=True, text=True,
                       timeout=120)
    results = dict(re.findall(r"^RESULT (\S+) (PASS|FAIL|SKIP)$", r.stdout, re.M))
    return r.returncode, results, r.stdout + r.stderr


# ----------------------------------------------------------------------------- inputs
def _sky(h=32, w=64, peak=200.0):
    """A lat-long sky: smooth gradient plus a small bright sun (RGBD-safe: max < 255)."""
    v = (np.arange(h)[:, None] + 0.5) / h
    u = (np.arange(w)[None, :] + 0.5) / w
    img = np.zeros((h, w, 3), np.float32)
    img[...] = (0.2 + 0.8 * (1 - v))[..., None] * np.array([0.5, 0.7, 1.0]) + 0.1 * u[..., None]
    img[h // 4, w // 3] = peak
    return img


@pytest.fixture(scope="module")
def env_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("env") / "env.exr"
    write_image(path, _sky())
    return path


@pytest.fixture(scope="module")
def env(env_file):
    from bake import ingest

    return ingest.load(str(env_file))


@pytest.fixture
def out_dir(tmp_path, env_file):
    shutil.copy(env_file, tmp_path / "env.exr")
    return tmp_path


# ----------------------------------------------------------------------------- bake specular
def test_specular_ktx2_chain_kvd_and_values(capsys, out_dir, env):
    """rgba32f KTX2 holds exactly the chain prefilter() computes, the SH of the input and the
    roughness of every mip in its key/value data."""
    out = out_dir / "spec.ktx2"
    ok(capsys, "specular", out_dir / "env.exr", out, "--size", 16, "--format", "rgba32f", "--zstd", *FAST)
    header, kvd, raw = read_ktx2(out)
    assert (header["vk"], header["faces"], header["w"], header["levels"], header["scheme"]) == (VK["rgba32f"], 6, 16, 5, 2)
    chain = S.prefilter(env, 16, quality="draft")
    for got, want in zip(ktx2_float_levels(header, raw, "<f4"), chain.arrays()):
        np.testing.assert_array_equal(got[..., :3], want)  # float32 stored exactly
        assert np.all(got[..., 3] == 1.0)
    assert kvd["KTXorientation"] == "rd" and kvd["KTXwriter"].startswith("bake")
    assert json.loads(kvd["bake.roughness"]) == pytest.approx([0, 0.25, 0.5, 0.75, 1.0])
    assert kvd["bake.roughness_mapping"] == "linear" and kvd["bake.lobe"] == "ggx"
    sh = json.loads(kvd["bake.sh"])
    assert sh["convention"] == "radiance" and sh["frame"] == "yup"
    np.testing.assert_allclose(sh["coefficients"], sh_project(env, 2, "yup"), rtol=1e-12)


@pytest.mark.parametrize("ext,fmt,extra", [
    (".ktx2", "b10g11r11", []),
    (".ktx2", "e5b9g9r9", []),
    (".dds", "rgba16f", []),
    (".dds", "e5b9g9r9", []),
    (".dds", "rgba32f", ["--dds-header", "legacy"]),
])
def test_specular_formats(capsys, out_dir, ext, fmt, extra):
    out = out_dir / f"spec{ext}"
    ok(capsys, "specular", out_dir / "env.exr", out, "--size", 8, "--format", fmt, *extra, *FAST)
    if ext == ".ktx2":
        header, _, raw = read_ktx2(out)
        assert (header["vk"], header["faces"], header["levels"]) == (VK[fmt], 6, 4)
        assert len(raw[0]) == 6 * 8 * 8 * 4  # 32-bit packed texels
    else:
        info = read_dds(out)
        assert info["cube"] and info["mips"] == 4 and info["w"] == 8
        assert (info.get("fourcc") == D3DFMT[fmt]) if extra else (info["dxgi"] == DXGI[fmt])


@pytest.mark.parametrize("ext", [".glb", ".gltf"])
def test_specular_gltf_is_a_complete_light(capsys, out_dir, env, ext):
    out = out_dir / f"ibl{ext}"
    ok(capsys, "specular", out_dir / "env.exr", out, "--size", 32, "--intensity", 2.5, "--rotation", "0,0.7071068,0,0.7071068",
       *FAST)
    doc = read_glb(out) if ext == ".glb" else json.loads(out.read_text())
    light = doc["extensions"]["EXT_lights_image_based"]["lights"][0]
    assert light["specularImageSize"] == 32
    assert len(light["specularImages"]) == 2  # 32 and 16: the extension's chain stops near 16x16
    assert light["intensity"] == 2.5
    assert light["rotation"] == pytest.approx([0, 0.7071068, 0, 0.7071068], abs=1e-6)
    # the file holds them z-mirrored, as Babylon.js evaluates them (bake.writers.gltf.gltf_sh)
    np.testing.assert_allclose(light["irradianceCoefficients"], gltf_sh(gltf_irradiance_coefficients(env)), rtol=1e-12)
    assert doc["asset"]["extras"]["bake"]["roughness"] == [0.0, 1.0]
    if ext == ".gltf":
        assert len(list(out_dir.glob("ibl.m*.f*.png"))) == 12


@pytest.mark.parametrize("target,ext,levels,mapping", [
    ("filament", ".ktx2", 2, "filament"),  # 32 -> 16: cmgen's chain stops at 16x16
    ("three", ".ktx2", 1, "engine"),
    ("unity", ".dds", 6, "unity"),
    ("unreal", ".dds", 1, "engine"),
    ("generic-ktx2", ".ktx2", 6, "linear"),
    ("generic-dds", ".dds", 6, "linear"),
])
def test_specular_targets(capsys, out_dir, target, ext, levels, mapping):
    out = out_dir / f"ibl{ext}"
    ok(capsys, "specular", out_dir / "env.exr", out, "--size", 32, "--target", target, *FAST)
    if ext == ".ktx2":
        header, kvd, _ = read_ktx2(out)
        assert header["levels"] == levels and header["vk"] == VK["rgba16f"]
        assert kvd["bake.target"] == target and kvd["bake.roughness_mapping"] == mapping
        assert len(json.loads(kvd["bake.roughness"])) == levels
        want = {"filament": "filament", "three": "radiance"}.get(target, "radiance")
        assert json.loads(kvd["bake.sh"])["convention"] == want
    else:
        info = read_dds(out)
        assert info["mips"] == levels and info["cube"]
        if target == "unreal":
            assert info.get("fourcc") == D3DFMT["rgba16f"]  # the profile's legacy header
        side = json.loads(out.with_suffix(".json").read_text())  # DDS has no metadata block
        assert side["bake.roughness_mapping"] == mapping and len(side["bake.roughness"]) == levels


def test_specular_exr_keeps_multipart(capsys, out_dir):
    import OpenImageIO as oiio

    out = out_dir / "spec.exr"
    ok(capsys, "specular", out_dir / "env.exr", out, "--size", 8, "--format", "rgba32f", *FAST)
    inp = oiio.ImageInput.open(str(out))
    parts = []
    while inp.seek_subimage(len(parts), 0):
        parts.append((inp.spec().width, inp.spec().format == oiio.FLOAT))
    inp.close()
    assert parts == [(32, True), (16, True), (8, True), (4, True)]  # hcross: 4 faces wide


def test_specular_settings_checked_before_baking(capsys, out_dir):
    src = out_dir / "env.exr"
    assert_one_error_line(capsys, "specular", src, out_dir / "a.ktx2", "--size", 8, "--target", "unity", match=r"target unity writes \.dds")
    assert_one_error_line(capsys, "specular", src, out_dir / "a.exr", "--size", 8, "--zstd", match="--zstd")
    assert_one_error_line(capsys, "specular", src, out_dir / "a.ktx2", "--size", 8, "--dds-header", "legacy", match="--dds-header")
    assert_one_error_line(capsys, "specular", src, out_dir / "a.glb", "--size", 12, match="power of two")
    assert_one_error_line(capsys, "specular", src, out_dir / "a.glb", "--size", 16, "--format", "rgba16f", match="RGBD")
    assert_one_error_line(capsys, "specular", src, out_dir / "a.ktx2", "--size", 8, "--intensity", 2, match="--intensity")
    assert_one_error_line(capsys, "specular", src, out_dir / "a.glb", "--size", 16, "--rotation", "1,2,3", match="quaternion")
    assert_one_error_line(capsys, "specular", src, out_dir / "a.ktx2", "--size", 32, "--target", "filament",
                          "--mapping", "linear", match="filament mapping")
    assert_one_error_line(capsys, "specular", src, out_dir / "a.txt", "--size", 8, match="unknown output extension")
    assert leftovers(out_dir) == []


# ----------------------------------------------------------------------------- over-range policy
def test_overrange_error_names_count_and_max_then_clamp(capsys, tmp_path):
    img = _sky(peak=1.0)
    img[:4] = 1.0e5  # a band above half's maximum: survives resampling in the mirror level
    write_image(tmp_path / "hot.exr", img, dtype="float")
    out = tmp_path / "hot.ktx2"
    line = assert_one_error_line(capsys, "specular", tmp_path / "hot.exr", out, "--size", 8, *FAST,
                                 match=r"\d+ values above the maximum 65504 in rgba16f")
    assert "--overrange clamp" in line
    assert leftovers(tmp_path) == ["hot.exr"]
    code, _, err = bake(capsys, "specular", tmp_path / "hot.exr", out, "--size", 8, "--overrange", "clamp", *FAST)
    assert code == 0 and re.search(r"clamped \d+ values above the maximum 65504", err)
    header, _, raw = read_ktx2(out)
    assert float(ktx2_float_levels(header, raw, "<f2")[0].max()) == HALF_MAX  # clamped, never above
    # glTF: RGBD holds up to 255
    assert_one_error_line(capsys, "specular", tmp_path / "hot.exr", tmp_path / "hot.glb", "--size", 16, *FAST,
                          match=r"above the maximum 255 in rgbd-png")
    # irradiance of a uniform 1e5 sky is pi * 1e5 > 65504
    write_image(tmp_path / "flat.exr", np.full((16, 32, 3), 1.0e5, np.float32), dtype="float")
    assert_one_error_line(capsys, "irradiance", tmp_path / "flat.exr", tmp_path / "irr.ktx2", "--basis", "cube",
                          "--size", 4, match=r"values above the maximum 65504")
    ok(capsys, "irradiance", tmp_path / "flat.exr", tmp_path / "irr.ktx2", "--basis", "cube", "--size", 4,
       "--overrange", "clamp")
    ok(capsys, "irradiance", tmp_path / "flat.exr", tmp_path / "irr32.ktx2", "--basis", "cube", "--size", 4,
       "--format", "rgba32f")
    header, _, raw = read_ktx2(tmp_path / "irr32.ktx2")
    np.testing.assert_allclose(ktx2_float_levels(header, raw, "<f4")[0][..., :3], np.pi * 1.0e5, rtol=2e-3)


# ----------------------------------------------------------------------------- bake irradiance
def test_irradiance_tables_through_writers_tables(capsys, out_dir):
    ok(capsys, "irradiance", out_dir / "env.exr", out_dir / "irr.json", "--basis", "sh2,ambient_cube")
    doc = json.loads((out_dir / "irr.json").read_text())
    assert len(doc["bases"]["sh2"]["irradiance"]) == 9 and doc["frame"] == "yup"
    ok(capsys, "irradiance", out_dir / "env.exr", out_dir / "irr.h", "--basis", "sh2,hl2")
    text = (out_dir / "irr.h").read_text()
    assert "static const float BAKE_IRRADIANCE_SH2_IRRADIANCE[9 * 3]" in text
    assert "#define BAKE_IRRADIANCE_SH2_SHADER_DIM0 9" in text
    assert "NOT divided by pi" in text and "BAKE_IRRADIANCE_HL2_TANGENT_FRAME:" in text
    cc = shutil.which("cc")
    if cc:  # the header is valid C
        (out_dir / "use.c").write_text('#include "irr.h"\nfloat f(void) { return BAKE_IRRADIANCE_SH2_SHADER[0]; }\n')
        r = subprocess.run([cc, "-Wall", "-Werror", "-c", "use.c", "-o", "use.o"], cwd=out_dir, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("basis,ext,args", [
    ("cube", ".ktx2", ["--zstd"]),
    ("cube", ".dds", ["--format", "b10g11r11"]),
    ("cube", ".exr", []),
    ("octahedral", ".ktx2", ["--format", "e5b9g9r9"]),
])
def test_irradiance_maps_as_textures(capsys, out_dir, basis, ext, args):
    out = out_dir / f"irr{ext}"
    ok(capsys, "irradiance", out_dir / "env.exr", out, "--basis", basis, "--size", 8, *args)
    if ext == ".ktx2":
        header, kvd, _ = read_ktx2(out)
        assert header["faces"] == (6 if basis == "cube" else 1) and header["levels"] == 1 and header["w"] == 8
        assert kvd["bake.product"] == f"irradiance {basis}"
    elif ext == ".dds":
        info = read_dds(out)
        assert info["cube"] and info["dxgi"] == DXGI["b10g11r11"]
    else:
        import OpenImageIO as oiio

        spec = oiio.ImageInput.open(str(out)).spec()
        assert (spec.width, spec.height) == (8, 48)  # envmap=cube: w x 6w
        assert spec.getattribute("textureformat") == "CubeFace Environment"


# ----------------------------------------------------------------------------- bake dfg
@pytest.mark.parametrize("name,kind,args,fmt", [
    ("all.ktx2", "all", [], "rgba16f"),
    ("ms.ktx2", "multiscatter", ["--format", "rg32f", "--zstd"], "rg32f"),
    ("single.dds", "single", [], "rg16f"),
    ("cloth.dds", "cloth", [], "rg16f"),
])
def test_dfg_textures(capsys, tmp_path, name, kind, args, fmt):
    out = tmp_path / name
    ok(capsys, "dfg", out, "--size", 16, "--samples", 64, "--kind", kind, *args)
    if out.suffix == ".ktx2":
        header, kvd, raw = read_ktx2(out)
        assert (header["vk"], header["faces"], header["w"], header["h"], header["levels"]) == (VK[fmt], 1, 16, 16, 1)
        assert json.loads(kvd["bake.channels"]) == {"all": ["B", "A+B", "C"], "multiscatter": ["B", "A+B"]}[kind]
        assert "n.v" in json.loads(kvd["bake.conventions"])["u_axis"]
        px = ktx2_float_levels(header, raw, "<f4" if fmt == "rg32f" else "<f2")[0][0]
        assert np.all(np.isfinite(px)) and 0 <= px[..., :2].min() and px[..., :2].max() <= 1.0
    else:
        info = read_dds(out)
        assert not info["cube"] and info["dxgi"] == DXGI[fmt] and (info["w"], info["h"]) == (16, 16)
    assert_one_error_line(capsys, "dfg", tmp_path / "x.ktx2", "--size", 16, "--kind", "all", "--format", "rg16f",
                          match="holds 2 channels")


# ----------------------------------------------------------------------------- bad input / output
@pytest.mark.parametrize("cmd", [
    ["specular", "{src}", "{out}.ktx2", "--size", "8"],
    ["irradiance", "{src}", "{out}.json"],
    ["dfg", "{out}.ktx2", "--size", "16", "--samples", "64"],
])
def test_bad_input_and_unwritable_output_one_error_line_no_file(capsys, tmp_path, env_file, cmd, monkeypatch):
    data = env_file.read_bytes()
    (tmp_path / "trunc.exr").write_bytes(data[: len(data) // 2])
    (tmp_path / "afile").write_text("not a folder")

    def run(src, out):
        return [a.format(src=src, out=out) for a in cmd]

    if "{src}" in " ".join(cmd):  # truncated input
        assert_one_error_line(capsys, *run(tmp_path / "trunc.exr", tmp_path / "o"), match=r"trunc\.exr: .*(truncated|corrupt)")
    # missing folder, a file in place of the folder
    assert_one_error_line(capsys, *run(env_file, tmp_path / "missing" / "o"), match="does not exist")
    assert_one_error_line(capsys, *run(env_file, tmp_path / "afile" / "o"), match="not a folder")
    if os.geteuid() != 0:  # root writes into read-only folders
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        try:
            assert_one_error_line(capsys, *run(env_file, ro / "o"), match="not writable")
        finally:
            ro.chmod(0o700)
    # the disk fills up while the file is written: no partial file, no temporary left behind
    import bake.fileio

    def full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(bake.fileio.os, "fsync", full)
    assert_one_error_line(capsys, *run(env_file, tmp_path / "o"), match="No space left on device")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "trunc.exr"]


# ----------------------------------------------------------------------------- independent readers
@pytest.mark.skipif(not HAVE_VALIDATORS, reason=f"validators not set up ({VALIDATORS_HOME}; run .ci/validators.sh)")
@pytest.mark.parametrize("ext,kind,flags,required", [
    (".ktx2", "ktx2", [], ["ktx-parse+three", "rust-ktx2"]),
    (".dds", "dds", [], ["rust-ddsfile", "rust-image_dds", "node-dds"]),
    (".glb", "gltf", ["--strict"], ["gltf-validator"]),
])
def test_specular_outputs_pass_validators(capsys, out_dir, ext, kind, flags, required):
    out = out_dir / f"spec{ext}"
    ok(capsys, "specular", out_dir / "env.exr", out, "--size", 32, *FAST)
    rc, results, log = validate(kind, out, *flags)
    failed = [t for t, s in results.items() if s == "FAIL"]
    assert rc == 0 and not failed, f"{out.name}: rc={rc} failed={failed}\n{log[-3000:]}"
    missing = [t for t in required if results.get(t) != "PASS"]
    assert not missing, f"{out.name}: expected PASS from {missing}, got {results}\n{log[-3000:]}"


def test_real_entry_point_prints_one_error_line(tmp_path, env_file):
    """The same through `python -m bake` in a fresh process: no traceback reaches the terminal."""
    import sys

    data = env_file.read_bytes()
    (tmp_path / "trunc.exr").write_bytes(data[: len(data) // 3])
    r = subprocess.run([sys.executable, "-m", "bake", "specular", str(tmp_path / "trunc.exr"), str(tmp_path / "o.glb"),
                        "--size", "16"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and r.stderr.startswith("error: "), r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["trunc.exr"]
