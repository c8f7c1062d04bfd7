"""`bake lightmap SCENE OUT [--env SOURCE]` (bake/cli/commands/lightmap.py): it writes exactly the
product's planned files -- the atlases, the JSON description and the glTF copy -- readable by the
scene reader and OpenImageIO; every bad input is one `error:` line, exit status 1, and no file
(nor temporary) left behind, also when the failure comes at the write (an over-range texel)."""

import json

import numpy as np
import pytest

from bake import products
from bake.cli import main
from bake.scene import generate, gltf

P = products.get("lightmap")
SKY = "procedural:sky:size=32"
FAST = ["--samples", "16", "--atlas-size", "32"]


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
def box(tmp_path):
    return str(generate.open_box(density=8).write(tmp_path / "box.glb"))


def test_writes_the_planned_files_the_json_and_the_gltf_copy(tmp_path, box, capsys):
    out = tmp_path / "out"
    out.mkdir()
    code, stdout, err = run(["lightmap", box, str(out / "x.exr"), "--env", SKY, *FAST], capsys)
    assert code == 0, err
    p = {**P.defaults(), "scene": box, "samples": 16, "atlas_size": 32}
    planned = sorted(P.planned_files(str(out / "x.exr"), p))
    assert sorted(str(f) for f in out.iterdir()) == planned == sorted(str(out / n) for n in ("x.glb", "x.irradiance.0.exr", "x.json"))
    doc = json.loads((out / "x.json").read_text())
    assert doc["product"] == "lightmap" and list(doc["bases"]) == ["irradiance"]
    assert doc["bases"]["irradiance"]["files"] == [["x.irradiance.0.exr"]]
    assert [m["name"] for m in doc["meshes"]] == ["floor"] and doc["atlases"] == [{"index": 0, "width": 32, "height": 32}]
    copy = gltf.read(out / "x.glb")
    floor = [m for m in copy.meshes if m.name == "floor"][0]
    assert floor.uv1 is not None and floor.uv1.min() >= 0 and floor.uv1.max() <= 1
    node = [n for n in gltf.load_document(out / "x.glb").raw["nodes"] if n.get("name") == "floor"][0]
    assert node["extras"]["bake"]["lightmap"]["files"] == {"irradiance": ["x.irradiance.0.exr"]}
    import OpenImageIO as oiio

    img = oiio.ImageBuf(str(out / "x.irradiance.0.exr"))
    assert (img.spec().width, img.spec().height, img.spec().nchannels) == (32, 32, 3)
    px = img.get_pixels(oiio.FLOAT)
    assert np.isfinite(px).all() and px.max() > 0
    assert "x.glb" in stdout and "texels" in stdout


def test_json_summary_has_the_stages_and_rays(tmp_path, box, capsys):
    code, stdout, err = run(["lightmap", box, str(tmp_path / "y.ktx2"), "--env", SKY, "--basis", "hl2,sh_l1", "--json",
                             "--no-gltf-copy", *FAST], capsys)
    assert code == 0, err
    s = json.loads(stdout)
    assert set(s["seconds"]) == {"read", "unwrap", "raster", "unocclude", "gather", "post", "write"}
    assert s["rays"]["occluded"] > 0 and s["rays_per_second"] > 0
    assert sorted(s["files"]) == sorted(str(tmp_path / f) for f in (
        "y.hl2_0.0.ktx2", "y.hl2_1.0.ktx2", "y.hl2_2.0.ktx2", "y.sh_l1_0.0.ktx2", "y.sh_l1_1.0.ktx2", "y.sh_l1_2.0.ktx2",
        "y.sh_l1_3.0.ktx2", "y.json"))
    assert sorted(str(f) for f in tmp_path.iterdir() if f.name.startswith("y.")) == sorted(s["files"])
    assert set(s["error"]["values"]) == {"hl2", "sh_l1"}


def _unlit(tmp_path):
    b = generate.Builder()
    p_, f_, n_ = generate.quad_grid([-0.5, 0, -0.5], [0, 0, 1.0], [1.0, 0, 0])
    b.add_mesh("floor", p_, f_, normals=n_, material=generate._grey(b))
    return str(b.write(tmp_path / "unlit.glb"))


BAD = {
    "missing scene": (lambda t, box: [str(t / "nope.glb"), "OUT"], "does not exist"),
    "environment as scene": (lambda t, box: [SKY, "OUT"], "expected a glTF scene"),
    "no lightmapped node": (lambda t, box: [_unlit(t), "OUT"], "no lightmapped node"),
    "unknown basis": (lambda t, box: [box, "OUT", "--basis", "sh2"], "--basis"),
    "one sample": (lambda t, box: [box, "OUT", "--samples", "1"], "--samples"),
    "png output": (lambda t, box: [box, str(t / "out" / "x.png")], "extension"),
    "xatlas times out": (lambda t, box: [box, "OUT", "--unwrap-timeout", "0.001"], "floor: xatlas timed out"),
    "sun beyond half floats": (lambda t, box: [str(generate.two_rooms(density=4).write(t / "rooms.glb")), "OUT",
                                               "--atlas-size", "256"], "65504"),
    "copy over the scene": (lambda t, box: [box, str(t / "box.exr")], "is the input"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_one_error_line_and_no_file(tmp_path, box, capsys, case):
    make, words = BAD[case]
    (tmp_path / "out").mkdir()
    argv = [str(tmp_path / "out" / "x.exr") if a == "OUT" else a for a in make(tmp_path, box)]
    argv += ["--env", SKY] + (["--samples", "8"] if "--samples" not in argv else [])
    before = sorted(tmp_path.rglob("*"))
    code, _, err = run(["lightmap", *argv], capsys)
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and lines[0].startswith("error: "), err
    assert words in lines[0], lines[0]
    assert sorted(tmp_path.rglob("*")) == before  # nothing written, no temporary left


def test_the_command_writes_what_a_config_run_writes(tmp_path, box, capsys):
    """`bake lightmap` and a config run of the same product (the graph: files() keyed, build,
    write node) write the same image bytes and the same glTF copy: the command is its product."""
    from bake.pipeline import config as C
    from bake.pipeline import scheduler

    (tmp_path / "cli").mkdir()
    code, _, err = run(["lightmap", box, str(tmp_path / "cli" / "x.exr"), "--env", SKY, "--basis", "irradiance,ahd",
                        "--occlusion", "ao", *FAST], capsys)
    assert code == 0, err
    cfg = C.from_dict({"bake": {"name": "lm"}, "sources": {"sky": {"input": SKY}},
                       "products": {"lm": {"type": "lightmap", "source": "sky", "scene": "box.glb", "samples": 16,
                                           "atlas_size": 32, "bases": ["irradiance", "ahd"], "occlusion": ["ao"],
                                           "output": "x.exr"}}},
                      tmp_path / "c.toml", output_dir=tmp_path / "cfg")
    res = scheduler.run(cfg, cache=tmp_path / "cache")
    assert sorted(res.written) == sorted(f.name for f in (tmp_path / "cli").iterdir())
    for name in res.written:
        if name != "x.json":  # the JSON names the scene by its path, which differs
            assert (tmp_path / "cfg" / name).read_bytes() == (tmp_path / "cli" / name).read_bytes(), name
    a = json.loads((tmp_path / "cli" / "x.json").read_text())
    b = json.loads((tmp_path / "cfg" / "x.json").read_text())
    a["settings"].pop("scene"), b["settings"].pop("scene")
    assert a == b


def test_denoise_without_the_extra_is_one_error_line(tmp_path, box, capsys, monkeypatch):
    """--denoise without pyoidn: `error: denoise: ...` naming the extra, exit 1, nothing written."""
    import sys

    monkeypatch.setitem(sys.modules, "pyoidn", None)
    (tmp_path / "out").mkdir()
    code, _, err = run(["lightmap", box, str(tmp_path / "out" / "x.exr"), "--env", SKY, "--denoise", *FAST], capsys)
    lines = err.strip().splitlines()
    assert code == 1 and len(lines) == 1 and lines[0].startswith("error: denoise: "), err
    assert "pip install 'bake[denoise]'" in lines[0]
    assert list((tmp_path / "out").iterdir()) == []


def test_occlusion_in_ktx2_and_denoise(tmp_path, box, capsys):
    """--occlusion with a .ktx2 OUT writes one texture per channel (no longer refused); --denoise
    (when pyoidn is installed) is recorded in the JSON with its determinism statement."""
    pytest.importorskip("pyoidn")
    out = tmp_path / "out"
    out.mkdir()
    code, _, err = run(["lightmap", box, str(out / "x.ktx2"), "--env", SKY, "--occlusion", "ao,sky_visibility",
                        "--denoise", "--no-gltf-copy", *FAST], capsys)
    assert code == 0, err
    assert sorted(f.name for f in out.iterdir()) == ["x.ao.0.ktx2", "x.irradiance.0.ktx2", "x.json",
                                                     "x.sky_visibility.0.ktx2"]
    doc = json.loads((out / "x.json").read_text())
    assert list(doc["occlusion"]["channels"]) == ["ao", "sky_visibility"]
    assert "bit-identical" in doc["settings"]["denoise"]["deterministic"]


# --------------------------------------------------------------------------- progress (bake.progress.Reporter.stop)
def settled_threads(want, timeout=5.0):
    """threading.active_count() once it is `want` or the timeout passed: rich's refresh thread is
    told to stop and leaves within its refresh period (it is not joined)."""
    import threading
    import time

    end = time.monotonic() + timeout
    while threading.active_count() != want and time.monotonic() < end:
        time.sleep(0.01)
    return threading.active_count()


def test_reporter_stop_summarises_what_it_saw_and_ends_the_bar():
    """Reporter.stop(written, seconds, output_dir): finish()'s line and JSON event from the nodes the
    reporter saw computed; stop() without a summary (a failed run) prints nothing; a rich bar on
    any stream is stopped (its refresh thread gone), and a second stop() is harmless."""
    import io
    import threading

    from bake.progress import Reporter

    out = io.StringIO()
    r = Reporter("plain", stream=out)
    r.start("lightmap", 3, 0)
    r.node("read", "computed", 0.1)
    r.node("write", "computed", 0.2)
    r.stop(["a.exr", "a.json"], 1.5, "out")
    assert out.getvalue().splitlines()[-1] == "bake lightmap: computed 2, cached 0, wrote 2 file(s), 0 unchanged, in 1.50 s -> out"
    out = io.StringIO()
    r = Reporter("json", stream=out)
    r.start("lightmap", 2, 0)
    r.node("read", "computed", 0.1)
    r.stop(["a.exr"], 0.25, "out")
    assert json.loads(out.getvalue().splitlines()[-1]) == {"event": "finish", "run": "lightmap", "computed": ["read"],
                                                           "written": ["a.exr"], "seconds": 0.25}
    out = io.StringIO()
    r = Reporter("plain", stream=out)
    r.start("lightmap", 2, 0)
    before = out.getvalue()
    r.stop()
    assert out.getvalue() == before  # a failed run: no finish line
    threads = threading.active_count()
    r = Reporter("rich", stream=io.StringIO())
    r.start("lightmap", 2, 0)
    assert r._progress is not None and threading.active_count() == threads + 1  # rich's refresh thread
    r.node("read", "computed", 0.1)
    r.stop()
    r.stop()
    assert r._progress is None and settled_threads(threads) == threads


@pytest.mark.parametrize("fail", [False, True])
def test_the_command_stops_its_bar(tmp_path, box, capsys, monkeypatch, fail):
    """`bake lightmap` with a bar (rich mode forced) ends it through Reporter.stop: with the files
    written on success, with nothing when the write fails (the over-range sun), and the bar's thread
    is gone either way."""
    import io
    import threading

    import bake.progress as progress

    calls = []

    class Recording(progress.Reporter):
        def __init__(self, mode="plain", stream=None):
            super().__init__("rich", stream=io.StringIO())

        def stop(self, written=None, seconds=None, output_dir=None):
            calls.append(written)
            super().stop(written, seconds, output_dir)

    monkeypatch.setattr(progress, "Reporter", Recording)
    threads = threading.active_count()
    (tmp_path / "out").mkdir()
    scene = str(generate.two_rooms(density=4).write(tmp_path / "rooms.glb")) if fail else box
    argv = ["lightmap", scene, str(tmp_path / "out" / "x.exr"), "--env", SKY, "--no-gltf-copy", "--samples", "8"]
    code, _, err = run(argv + (["--atlas-size", "256"] if fail else ["--atlas-size", "32"]), capsys)
    assert settled_threads(threads) == threads
    if fail:
        assert code == 1 and "65504" in err and calls == [None]
    else:
        assert code == 0, err
        assert calls == [[str(tmp_path / "out" / "x.irradiance.0.exr"), str(tmp_path / "out" / "x.json")]]
