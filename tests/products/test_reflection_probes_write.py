"""Reflection probes' files and command: the KTX2 cube array read back by an independent parse of
the KTX 2.0 layout (header, level index, layer-major data), the JSON of proxies and influence
volumes, the glTF copy's extras, `bake reflection-probes` writing exactly the planned files (the
bytes a config run writes), and every bad input one `error:` line with no file left; the shared
validators (../shared/validators) on the KTX2 and the glTF copy when they are set up."""

import json
import os
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from bake.cli import main
from bake.products import get
from bake.scene import gltf
from bake.scene.generate import Builder, box_faces, quad_grid

P = get("reflection_probes")
VALIDATORS = Path(__file__).resolve().parents[2].parent / "shared" / "validators"
HOME = Path(os.environ.get("VALIDATORS_HOME", Path.home() / ".cache" / "ibl-validators"))
FAST = ["--size", "8", "--samples", "8", "--supersample", "1", "--prefilter-quality", "draft"]


def run(argv, capsys):
    try:
        main(argv)
    except SystemExit as exc:
        code = exc.code or 0
    else:
        code = 0
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture
def room(tmp_path):
    """A closed 2 x 2 x 2 room with a chrome ball-ish block and a glossy floor, an emissive ceiling."""
    b = Builder()
    floor = b.add_material("lacquer", base_color=(0.4, 0.3, 0.2), metallic=0.0, roughness=0.2, specular=1.0)
    lamp = b.add_material("lamp", base_color=(0.0,) * 3, specular=0.0, emissive=(1.0, 0.9, 0.8), emissive_strength=5.0)
    p, f, n = box_faces([-1, 0, -1], [1, 2, 1], inward=True, skip=("+y",))
    b.add_mesh("walls", p, f, normals=n, material=floor)
    p, f, n = quad_grid([-1, 2, -1], [2, 0, 0], [0, 0, 2])
    b.add_mesh("ceiling", p, f, normals=n, material=lamp)
    return str(b.write(tmp_path / "room.gltf"))


def read_ktx2(path):
    """An independent KTX 2.0 parse: (header dict, [level arrays (layers, 6, n, n, 4) float16])."""
    data = Path(path).read_bytes()
    assert data[:12] == bytes([0xAB, 0x4B, 0x54, 0x58, 0x20, 0x32, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A])
    vk, type_size, w, h, depth, layers, faces, levels, sc = struct.unpack_from("<9I", data, 12)
    head = {"vkFormat": vk, "typeSize": type_size, "width": w, "height": h, "depth": depth, "layers": layers,
            "faces": faces, "levels": levels, "supercompression": sc}
    out = []
    for i in range(levels):
        off, length, raw = struct.unpack_from("<QQQ", data, 80 + 24 * i)
        n = max(1, w >> i)
        assert length == raw == layers * faces * n * n * 8  # RGBA16F
        out.append(np.frombuffer(data, "<f2", count=length // 2, offset=off).reshape(layers, faces, n, n, 4))
    return head, out


def test_the_cube_array_holds_each_probes_chain_layer_major(room, tmp_path):
    s = {**P.defaults(), "scene": room, "size": 8, "samples": 8, "supersample": 1, "prefilter_quality": "draft",
         "points": [[0.0, 1.0, 0.0], [0.5, 0.5, -0.5]]}
    arrays, meta, error = P.build(s, None)
    out = tmp_path / "o" / "p.ktx2"
    out.parent.mkdir()
    files = P.write(out, arrays, meta, {})
    assert sorted(files) == sorted(P.planned_files(str(out), s))
    assert sorted(str(f) for f in out.parent.iterdir()) == sorted(files)
    head, levels = read_ktx2(out)
    assert head == {"vkFormat": 97, "typeSize": 2, "width": 8, "height": 8, "depth": 0, "layers": 2, "faces": 6,
                    "levels": 4, "supercompression": 0}
    for i, lev in enumerate(levels):
        want = arrays[f"level{i}"]  # (probes, 6, n, n, 3)
        np.testing.assert_allclose(lev[..., :3].astype(np.float32), want, rtol=2 ** -10, atol=1e-6)
        assert np.all(lev[..., 3] == 1.0)
    assert not np.array_equal(levels[0][0], levels[0][1])  # two positions, two different captures
    doc = json.loads((out.parent / "p.json").read_text())
    assert doc["texture"] == "p.ktx2" and doc["layers"] == 2
    assert [(p["name"], p["layer"]) for p in doc["probes"]] == [("probe0", 0), ("probe1", 1)]
    pr = doc["probes"][1]
    assert pr["position"] == [0.5, 0.5, -0.5] and pr["proxy"]["shape"] == "box"
    np.testing.assert_allclose(pr["proxy"]["min"], [-1, 0, -1], atol=1e-6)
    np.testing.assert_allclose(pr["proxy"]["max"], [1, 2, 1], atol=1e-6)
    assert pr["influence"]["blend_distance"] == pytest.approx(0.2, rel=1e-6)
    assert doc["chain"]["sizes"] == [8, 4, 2, 1] and doc["chain"]["roughness"] == pytest.approx([0, 1 / 3, 2 / 3, 1])
    assert pr["relative_error"] == error["values"][1] > 0
    # the glTF copy: the source's scene plus extras naming the texture, the JSON and every probe
    raw = gltf.load_document(out.parent / "p.gltf").raw
    ref = raw["scenes"][raw.get("scene", 0)]["extras"]["bake_reflection_probes"]
    assert ref["texture"] == "p.ktx2" and ref["description"] == "p.json"
    assert [(p["name"], p["layer"]) for p in ref["probes"]] == [("probe0", 0), ("probe1", 1)]
    copy = gltf.read(out.parent / "p.gltf")
    assert [m.name for m in copy.meshes] == ["walls", "ceiling"]
    np.testing.assert_array_equal(copy.meshes[0].positions, gltf.read(room).meshes[0].positions)


def test_command_writes_the_planned_files_and_what_a_config_run_writes(room, tmp_path, capsys):
    from bake.pipeline import config as Cfg
    from bake.pipeline import scheduler

    cli = tmp_path / "cli"
    cli.mkdir()
    code, stdout, err = run(["reflection-probes", room, str(cli / "p.ktx2"), *FAST, "--point", "0,1,0"], capsys)
    assert code == 0, err
    assert sorted(f.name for f in cli.iterdir()) == ["p.bin", "p.gltf", "p.json", "p.ktx2"]
    assert "1 probe(s): probe0" in stdout
    cfg_dir = tmp_path / "cfg"
    p = {"type": "reflection_probes", "scene": room, "size": 8, "samples": 8, "supersample": 1,
         "prefilter_quality": "draft", "points": [[0.0, 1.0, 0.0]], "output": "p.ktx2", "source": "sky",
         "environment": False}
    cfg = Cfg.from_dict({"bake": {"name": "rp"}, "sources": {"sky": {"input": "procedural:uniform:value=0,size=8"}},
                         "products": {"p": p}}, tmp_path / "c.toml", output_dir=cfg_dir)
    scheduler.run(cfg, cache=tmp_path / "cache")
    assert (cli / "p.ktx2").read_bytes() == (cfg_dir / "p.ktx2").read_bytes()
    assert json.loads((cli / "p.json").read_text()) == json.loads((cfg_dir / "p.json").read_text())


def test_bc6h_cube_array_decodes_to_the_half_float_one(room, tmp_path, capsys):
    """--format bc6h: the cube array as BC6H_UF16 blocks (vkFormat 143), layer-major like the half
    one; every face of every level, decoded by OpenImageIO (bake.writers.bc6h.decode_image), is
    within BC6H's error of the RGBA16F file's texels: <= 0.1 stops log2 RMSE per face (the codec's
    ~0.015 on smooth content, up to ~0.06 on 2x2 blocks, docs/writers.md), and the command and a
    config run with format = "bc6h" write the same bytes."""
    from bake.pipeline import config as Cfg
    from bake.pipeline import scheduler
    from bake.writers import bc6h

    args = [room, *FAST, "--point", "0,1,0", "--point", "0.5,1,0.5"]
    for name, extra in (("h", []), ("b", ["--format", "bc6h", "--bc6h", "fast"])):
        (tmp_path / name).mkdir()
        code, _, err = run(["reflection-probes", args[0], str(tmp_path / name / "p.ktx2"), *args[1:], *extra], capsys)
        assert code == 0, err
    _, half = read_ktx2(tmp_path / "h" / "p.ktx2")
    data = (tmp_path / "b" / "p.ktx2").read_bytes()
    vk, _, w, _, _, layers, faces, levels, _ = struct.unpack_from("<9I", data, 12)
    assert (vk, layers, faces, levels) == (143, 2, 6, len(half))
    for i in range(levels):
        off, length, _ = struct.unpack_from("<QQQ", data, 80 + 24 * i)
        n = max(1, w >> i)
        per = bc6h.image_bytes(n, n)
        assert length == layers * faces * per
        for k in range(layers * faces):
            got = bc6h.decode_image(data[off + k * per: off + (k + 1) * per], n, n)
            want = half[i].reshape(layers * faces, n, n, 4)[k, ..., :3].astype(np.float32)
            assert bc6h.stops_error(got, want) <= 0.1, (i, k)
    p = {"type": "reflection_probes", "scene": room, "size": 8, "samples": 8, "supersample": 1,
         "prefilter_quality": "draft", "points": [[0.0, 1.0, 0.0], [0.5, 1.0, 0.5]], "output": "p.ktx2",
         "source": "sky", "environment": False, "format": "bc6h", "bc6h": "fast"}
    cfg = Cfg.from_dict({"bake": {"name": "rp"}, "sources": {"sky": {"input": "procedural:uniform:value=0,size=8"}},
                         "products": {"p": p}}, tmp_path / "c.toml", output_dir=tmp_path / "cfg")
    scheduler.run(cfg, cache=tmp_path / "cache")
    assert (tmp_path / "cfg" / "p.ktx2").read_bytes() == data
    code, _, err = run(["reflection-probes", room, str(tmp_path / "p.ktx2"), *FAST, "--bc6h", "fast"], capsys)
    assert code == 1 and "--bc6h: picks the BC6H encoder's profile" in err, err


def test_the_scene_table_is_planned_and_validated(tmp_path, room):
    from bake.errors import ConfigError
    from bake.pipeline import config

    text = ('[sources.sky]\ninput = "procedural:uniform"\n[scene]\ngltf = "room.gltf"\n'
            '[scene.reflection_probes]\nsize = 8\nsamples = 8\n')
    (tmp_path / "c.toml").write_text(text)
    cfg = config.load(tmp_path / "c.toml")
    assert cfg.products["reflection_probes"]["size"] == 8 and cfg.products["reflection_probes"]["scene"] == "room.gltf"
    (tmp_path / "c.toml").write_text(text.replace("samples = 8", "sampels = 8"))
    with pytest.raises(ConfigError, match="scene.reflection_probes.sampels: unknown key"):
        config.load(tmp_path / "c.toml")


@pytest.mark.parametrize("extra,what", [
    (["--point", "1,2"], "error: --point: '1,2' (expected x,y,z: three finite numbers in metres)"),
    (["--point", "0,1,nan"], "error: --point: '0,1,nan' (expected x,y,z"),
    (["--size", "0"], "error: --size: 0 is out of range (expected an integer from 1 to 1024)"),
])
def test_bad_options_are_one_error_line_and_no_file(room, tmp_path, capsys, extra, what):
    out = tmp_path / "o"
    out.mkdir()
    code, _, err = run(["reflection-probes", room, str(out / "p.ktx2"), *FAST, *extra], capsys)
    assert code != 0 and err.strip().splitlines()[-1].startswith(what), err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert list(out.iterdir()) == []


def test_a_probe_inside_geometry_or_a_wrong_extension_fails_before_writing(tmp_path, capsys):
    b = Builder()
    m = b.add_material("steel", metallic=1.0, roughness=0.1)
    p, f, n = box_faces([-1, 0, -1], [1, 1, 1])
    b.add_mesh("block", p, f, normals=n, material=m)
    scene = str(b.write(tmp_path / "block.glb"))
    out = tmp_path / "o"
    out.mkdir()
    code, _, err = run(["reflection-probes", scene, str(out / "p.ktx2"), *FAST, "--point", "0,0.5,0"], capsys)
    assert code == 1 and err.startswith(f"error: {scene}: reflection probe 'probe0' at [0.0, 0.5, 0.0] is inside geometry")
    assert list(out.iterdir()) == []
    code, _, err = run(["reflection-probes", scene, str(out / "p.exr"), *FAST], capsys)
    assert code == 1 and "expected .ktx2: a cube array" in err and list(out.iterdir()) == []
    code, _, err = run(["reflection-probes", scene, str(tmp_path / "block.glb"), *FAST], capsys)
    assert code != 0 and "error:" in err


def _validators_ready():
    return HOME.is_dir() and (VALIDATORS / "validate_ktx2.sh").is_file()


@pytest.mark.slow
@pytest.mark.skipif(not _validators_ready() and os.environ.get("BAKE_REQUIRE_VALIDATORS") != "1",
                    reason="validators not set up (run .ci/validators.sh)")
def test_the_shared_validators_read_the_cube_array_and_the_gltf_copy(room, tmp_path, capsys):
    # as tests/writers/test_validators.py: CI (BAKE_REQUIRE_VALIDATORS=1) fails instead of skipping
    assert _validators_ready(), f"BAKE_REQUIRE_VALIDATORS=1 but the validators are not set up ({HOME}, {VALIDATORS})"
    out = tmp_path / "o"
    out.mkdir()
    code, _, err = run(["reflection-probes", room, str(out / "p.ktx2"), *FAST, "--point", "0,1,0", "--point",
                        "0.5,1,0.5", "--point", "-0.5,0.5,0"], capsys)
    assert code == 0, err
    for kind, path in (("ktx2", out / "p.ktx2"), ("gltf", out / "p.gltf")):
        r = subprocess.run([str(VALIDATORS / f"validate_{kind}.sh"), str(path)], capture_output=True, text=True,
                           timeout=120)
        failed = [line for line in r.stdout.splitlines() if line.startswith("RESULT") and line.endswith("FAIL")]
        assert r.returncode == 0 and not failed, r.stdout[-3000:] + r.stderr[-2000:]
        assert "PASS" in r.stdout
        if kind == "ktx2":
            assert "layers=3 faces=6" in r.stdout


def test_values_above_half_float_fail_unless_clamped_or_stored_as_float(tmp_path, capsys):
    b = Builder()
    m = b.add_material("mirror", metallic=1.0, roughness=0.05)
    sun = b.add_material("sun", base_color=(0.0,) * 3, specular=0.0, emissive=(1.0, 1.0, 1.0), emissive_strength=1.0e5)
    p, f, n = box_faces([-1, 0, -1], [1, 2, 1], inward=True, skip=("+y",))
    b.add_mesh("walls", p, f, normals=n, material=m)
    p, f, n = quad_grid([-1, 2, -1], [2, 0, 0], [0, 0, 2])
    b.add_mesh("ceiling", p, f, normals=n, material=sun)
    scene = str(b.write(tmp_path / "hot.gltf"))
    out = tmp_path / "o"
    out.mkdir()
    argv = ["reflection-probes", scene, str(out / "p.ktx2"), *FAST, "--point", "0,1,0"]
    code, _, err = run(argv, capsys)
    assert code == 1 and "65504" in err and err.startswith("error: ") and list(out.iterdir()) == []
    code, _, err = run([*argv, "--format", "rgba32f"], capsys)
    assert code == 0, err

    data = (out / "p.ktx2").read_bytes()
    assert struct.unpack_from("<I", data, 12)[0] == 109  # VK_FORMAT_R32G32B32A32_SFLOAT
    code, _, err = run([*argv, "--overrange", "clamp"], capsys)
    assert code == 0 and "clamp" in err.lower(), err


def test_a_probe_too_large_to_hold_is_refused_before_any_work(room, tmp_path, capsys):
    code, _, err = run(["reflection-probes", room, str(tmp_path / "p.ktx2"), "--size", "1024"], capsys)
    assert code == 1 and err.startswith("error: --size: 1024 with supersample 2 is 25165824 rays per probe")
    assert list(tmp_path.glob("p.*")) == []


@pytest.mark.parametrize("extras,what", [
    ({"reflection_probes": [[0, 1]]}, "extras.reflection_probes[0]: [0, 1] (expected a position [x, y, z]"),
    ({"reflection_probes": "hall"}, "extras.reflection_probes: 'hall' (expected a list of"),
])
def test_bad_probe_extras_are_one_error_line_naming_them(tmp_path, capsys, extras, what):
    b = Builder()
    m = b.add_material("steel", metallic=1.0, roughness=0.1)
    p, f, n = box_faces([-1, 0, -1], [1, 2, 1], inward=True)
    b.add_mesh("room", p, f, normals=n, material=m)
    path = b.write(tmp_path / "room.gltf")
    doc = json.loads(Path(path).read_text())
    doc["scenes"][doc.get("scene", 0)]["extras"] = extras
    Path(path).write_text(json.dumps(doc))
    out = tmp_path / "o"
    out.mkdir()
    code, _, err = run(["reflection-probes", str(path), str(out / "p.ktx2"), *FAST], capsys)
    assert code == 1 and err.startswith(f"error: {path}: {what}") and len(err.strip().splitlines()) == 1, err
    assert list(out.iterdir()) == []
