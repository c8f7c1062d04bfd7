"""The hostile-input matrix: every command x every class of bad input x every output format.

Each case must end in exactly one `error: ...` line on stderr and a non-zero exit status (1 for
bad input, 2 for usage errors; never 70, an internal error), within a timeout (nothing hangs),
leave no file behind in the output folder, and leave every input byte-identical. Cases are
generated from the lists below, not written out one by one, so a new command, input class or
format is covered by adding one entry.

Commands run in-process through bake.cli.main (the gates refuse bad input before any kernel
runs, so the matrix costs seconds); a FIFO that a regression opened would block, which the
per-test timeout turns into a failure instead of a hang.
"""

import hashlib
import io
import os
import re
import stat
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest

from bake.cli import main

pytestmark = pytest.mark.timeout(120)


def run_cli(*args, env=None):
    out, err = io.StringIO(), io.StringIO()
    saved = {}
    for k, v in (env or {}).items():
        saved[k] = os.environ.get(k)
        os.environ[k] = v
    try:
        with redirect_stdout(out), redirect_stderr(err):
            try:
                main([str(a) for a in args])
                code = 0
            except SystemExit as exc:
                code = exc.code
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return code, out.getvalue(), err.getvalue()


def one_error_line(code, err, expect_code=1):
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("warning: ")]
    assert code == expect_code, (code, err)
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err and "internal error" not in err, err
    return lines[0]


def _oiio_write(path, px):
    import OpenImageIO as oiio

    spec = oiio.ImageSpec(px.shape[1], px.shape[0], px.shape[2], oiio.FLOAT)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec)
    assert out.write_image(np.ascontiguousarray(px, np.float32))
    out.close()


def _good(h=8):
    rng = np.random.default_rng(1)
    return rng.uniform(0.1, 2.0, (h, 2 * h, 3)).astype(np.float32)


# --------------------------------------------------------------------- bad inputs (generated)
def _missing(d):
    return d / "nope.exr"


def _empty(d):
    (d / "empty.exr").write_bytes(b"")
    return d / "empty.exr"


def _text(d):
    (d / "text.exr").write_text("this is not an image\n" * 10)
    return d / "text.exr"


def _truncated(d):
    _oiio_write(d / "full.exr", _good(32))
    data = (d / "full.exr").read_bytes()
    (d / "full.exr").unlink()
    (d / "trunc.exr").write_bytes(data[: len(data) // 2])
    return d / "trunc.exr"


def _corrupt_header(d):
    _oiio_write(d / "full.exr", _good())
    data = bytearray((d / "full.exr").read_bytes())
    (d / "full.exr").unlink()
    at = data.find(b"channels")
    data[at:at + 8] = b"\xff\xfe\xc3\x28\xa0\xa1\xe2\x28"  # an attribute name that is not UTF-8
    (d / "badhdr.exr").write_bytes(bytes(data))
    return d / "badhdr.exr"


def _huge_header(d):
    (d / "huge.hdr").write_bytes(b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 30000 +X 60000\n" + b"\x00" * 64)
    return d / "huge.hdr"


def _over_budget(d):
    """A valid 512x256 image: 6 MB of pixels, over the 401 MB budget these cases run with (400 MB is
    the base a warm process is counted at)."""
    _oiio_write(d / "big.exr", np.ones((256, 512, 3), np.float32))
    return d / "big.exr"


def _nan_pixel(d):
    px = _good()
    px[3, 5, 1] = np.nan
    _oiio_write(d / "nan.exr", px)
    return d / "nan.exr"


def _inf_pixel(d):
    px = _good()
    px[2, 2, 0] = np.inf
    _oiio_write(d / "inf.exr", px)
    return d / "inf.exr"


def _negative_pixel(d):
    px = _good()
    px[1, 1, 2] = -1.0
    _oiio_write(d / "neg.exr", px)
    return d / "neg.exr"


def _bad_aspect(d):
    _oiio_write(d / "aspect.exr", np.ones((5, 3, 3), np.float32))
    return d / "aspect.exr"


def _fifo(d):
    os.mkfifo(d / "pipe.exr")
    return d / "pipe.exr"


def _chardev(d):
    return Path("/dev/zero")


def _link_to_chardev(d):
    (d / "zero.exr").symlink_to("/dev/zero")
    return d / "zero.exr"


def _empty_folder(d):
    (d / "faces").mkdir()
    return d / "faces"


def _folder_with_fifo(d):
    (d / "faces2").mkdir()
    for f in ("px", "nx", "py", "ny", "pz"):
        _oiio_write(d / "faces2" / f"{f}.exr", np.ones((4, 4, 3), np.float32))
    os.mkfifo(d / "faces2" / "nz.exr")
    return d / "faces2"


def _face_pattern_missing(d):
    (d / "set").mkdir()
    _oiio_write(d / "set" / "sky_px.exr", np.ones((4, 4, 3), np.float32))
    return d / "set" / "sky_{face}.exr"


BAD_INPUTS = {
    "missing": _missing, "empty": _empty, "text": _text, "truncated": _truncated, "corrupt header": _corrupt_header,
    "huge header": _huge_header, "over the budget": _over_budget, "nan pixel": _nan_pixel, "inf pixel": _inf_pixel, "negative pixel": _negative_pixel,
    "bad aspect": _bad_aspect, "fifo": _fifo, "char device": _chardev, "link to char device": _link_to_chardev,
    "empty folder": _empty_folder, "folder with a fifo": _folder_with_fifo, "missing face": _face_pattern_missing,
}
BAD_INPUT_SAYS = {  # what the one error line must say for each class (so no case passes for another reason)
    "missing": "does not exist", "empty": "empty", "text": "cannot read", "truncated": "cannot read",
    "corrupt header": "cannot read", "huge header": "cannot read", "over the budget": "budget", "nan pixel": "NaN, infinite or negative",
    "inf pixel": "NaN, infinite or negative", "negative pixel": "NaN, infinite or negative", "bad aspect": "layout",
    "fifo": "named pipe", "char device": "character device", "link to char device": "character device",
    "empty folder": "no file for face", "folder with a fifo": "named pipe", "missing face": "no file for face",
}
PIXEL_CLASSES = {"nan pixel", "inf pixel", "negative pixel"}  # readable files with bad radiance
BAD_PROCEDURAL = [
    "procedural:nope", "procedural:uniform:value=nan", "procedural:uniform:value=-1", "procedural:uniform:value=inf",
    "procedural:uniform:value=1/nan/1", "procedural:sky:sun=-5", "procedural:sky:radius=0", "procedural:sky:radius=nan",
    "procedural:sky:elevation=1e9", "procedural:direction:dir=0/0/0", "procedural:direction:intensity=-1",
    "procedural:sky:turbidity=3", "procedural:uniform:size=1", "procedural:uniform:size=abc",
    "procedural:uniform:size=10000000",
]

# command -> (argv builder from IN and an output path, output extensions)
COMMANDS = {
    "info": (lambda src, out: ["info", src], [None]),
    "convert": (lambda src, out: ["convert", src, out, "--to", "cube", "--size", "8"],
                [".exr", ".hdr", ".pfm", ".tif", ".png"]),
    "specular": (lambda src, out: ["specular", src, out, "--size", "8", "--quality", "draft"], [".exr", ".ktx2", ".dds"]),
    "irradiance": (lambda src, out: ["irradiance", src, out, "--basis", "sh2"], [".json", ".h"]),
    "preview": (lambda src, out: ["preview", src, out], [".png"]),
    "sun": (lambda src, out: ["sun", src, out], [".json"]),
}
CASES = [(c, ext) for c, (_, exts) in COMMANDS.items() for ext in exts]


def _snapshot(root):
    """sha256 of every file under root (inputs must not change)."""
    out = {}
    for p in sorted(Path(root).rglob("*")):
        try:
            mode = os.lstat(p).st_mode
        except OSError:
            continue
        if stat.S_ISREG(mode):
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.mark.parametrize("bad", sorted(BAD_INPUTS))
@pytest.mark.parametrize("command,ext", CASES, ids=[f"{c}{e or ''}" for c, e in CASES])
def test_bad_file_input(tmp_path, command, ext, bad):
    ins, outs = tmp_path / "in", tmp_path / "out"
    ins.mkdir()
    outs.mkdir()
    src = BAD_INPUTS[bad](ins)
    before = _snapshot(ins)
    argv, _ = COMMANDS[command]
    code, out, err = run_cli(*argv(str(src), str(outs / f"result{ext}")), env={"BAKE_MEMORY_BUDGET": "401M"})
    if command == "info" and bad in PIXEL_CLASSES:  # info counts bad pixels: that is its correct output
        assert code == 0 and re.search(r"non-finite or negative\s+1$", out, re.M), (code, out, err)
    else:
        assert BAD_INPUT_SAYS[bad] in one_error_line(code, err)
    assert list(outs.iterdir()) == [], "an output was left behind"
    assert _snapshot(ins) == before, "an input changed"


@pytest.mark.parametrize("spec", BAD_PROCEDURAL)
@pytest.mark.parametrize("command,ext", CASES, ids=[f"{c}{e or ''}" for c, e in CASES])
def test_bad_procedural_input(tmp_path, command, ext, spec):
    argv, _ = COMMANDS[command]
    code, _, err = run_cli(*argv(spec, str(tmp_path / f"result{ext}")))
    one_error_line(code, err)
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- outputs that would lose data
def _as_itself(src, d):
    return src


def _dot_slash(src, d):
    return os.path.join(os.path.dirname(src), ".", os.path.basename(src))


def _dotdot(src, d):
    return os.path.join(os.path.dirname(src), "..", os.path.basename(os.path.dirname(src)), os.path.basename(src))


def _symlink(src, d):
    (d / "link.exr").symlink_to(src)
    return d / "link.exr"


def _hardlink(src, d):
    os.link(src, d / "hard.exr")
    return d / "hard.exr"


OVERWRITES = {"itself": _as_itself, "./itself": _dot_slash, "a/../itself": _dotdot, "symlink": _symlink,
              "hard link": _hardlink}


@pytest.mark.parametrize("how", sorted(OVERWRITES))
@pytest.mark.parametrize("command", ["convert", "specular"])
def test_output_that_is_the_input_is_refused(tmp_path, command, how):
    src = tmp_path / "env.exr"
    _oiio_write(src, _good())
    before = _snapshot(tmp_path)
    out = OVERWRITES[how](str(src), tmp_path)
    before = _snapshot(tmp_path)
    argv, _ = COMMANDS[command]
    args = argv(str(src), str(out))
    if command == "convert":
        args[args.index("cube")] = "latlong"
    code, _, err = run_cli(*args)
    line = one_error_line(code, err)
    assert "input" in line, line
    assert _snapshot(tmp_path) == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "a temporary was left"


def test_output_face_set_overlapping_the_input_faces_is_refused(tmp_path):
    (tmp_path / "faces").mkdir()
    for f in ("px", "nx", "py", "ny", "pz", "nz"):
        _oiio_write(tmp_path / "faces" / f"{f}.exr", np.full((4, 4, 3), 0.5, np.float32))
    before = _snapshot(tmp_path)
    code, _, err = run_cli("convert", tmp_path / "faces", tmp_path / "faces" / "{face}.exr", "--to", "faces")
    assert "input" in one_error_line(code, err)
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize("target", ["folder", "fifo", "missing folder", "empty name"])
def test_output_that_is_not_a_file_is_refused(tmp_path, target):
    out = {"folder": tmp_path / "adir", "fifo": tmp_path / "p.exr", "missing folder": tmp_path / "no" / "x.exr",
           "empty name": ""}[target]
    if target == "folder":
        out.mkdir()
    if target == "fifo":
        os.mkfifo(out)
    code, _, err = run_cli("convert", "procedural:uniform:size=16", out, "--to", "latlong", "--size", "8")
    one_error_line(code, err)
    if target == "fifo":
        assert stat.S_ISFIFO(os.lstat(out).st_mode)


# ------------------------------------------------------------------ sizes, options, usage errors
@pytest.mark.parametrize("argv", [
    ["convert", "procedural:uniform:size=16", "{out}.exr", "--to", "cube", "--size", "100000"],
    ["convert", "procedural:uniform:size=16", "{out}.exr", "--to", "latlong", "--size", "3"],
    ["convert", "procedural:uniform:size=16", "{out}.exr", "--to", "octahedral", "--size", "7"],
    ["specular", "procedural:uniform:size=16", "{out}.ktx2", "--size", "100000"],
    ["dfg", "{out}.exr", "--size", "100000"],
    ["ltc", "{out}.json", "--size", "100000"],
    ["irradiance", "procedural:uniform:size=16", "{out}.json", "--basis", "cube", "--size", "100000"],
    ["pattern", "{out}.ktx2", "--size", "131072"],
    ["specular", "procedural:uniform:size=16", "{out}.ktx2", "--size", "8", "--samples", "100000000"],
], ids=["cube 1e5", "latlong odd", "octahedral odd", "specular 1e5", "dfg 1e5", "ltc 1e5", "irradiance 1e5",
        "pattern 2^17", "samples 1e8"])
def test_sizes_refused_before_any_allocation(tmp_path, argv):
    code, _, err = run_cli(*[a.replace("{out}", str(tmp_path / "o")) for a in argv])
    one_error_line(code, err)
    assert list(tmp_path.iterdir()) == []


def test_memory_budget_is_stated_and_overridable(tmp_path):
    args = ["convert", "procedural:uniform:size=16", tmp_path / "o.exr", "--to", "cube", "--size", "512"]
    code, _, err = run_cli("--memory-budget", "100M", *args)
    line = one_error_line(code, err)
    assert "budget" in line and "--memory-budget" in line
    code, _, err = run_cli("--memory-budget", "lots", *args)
    one_error_line(code, err, expect_code=2)
    code, _, err = run_cli(*args, env={"BAKE_MEMORY_BUDGET": "64G"})
    assert code == 0, err


@pytest.mark.parametrize("argv", [
    ["convert"], ["convert", "procedural:sky", "b.exr"], ["convert", "a", "b", "--to", "nope"], ["nope"], ["convert", "--nope"],
    ["specular", "procedural:sky", "x.exr"], ["specular", "procedural:sky", "x.exr", "--size", "-4"],
    ["dfg", "x.exr", "--size", "many"], ["irradiance", "procedural:sky", "x.json", "--basis"],
])
def test_usage_errors_are_one_line_with_status_2(tmp_path, argv):
    os.chdir(tmp_path)
    code, _, err = run_cli(*argv)
    line = one_error_line(code, err, expect_code=2)
    assert "--help" in line
    assert list(tmp_path.iterdir()) == []


def test_every_command_argument_goes_through_the_gates():
    """Every IN-like argument of every command is an InputSpec and every OUT an OutputPath, so a
    new command cannot skip the gates (the list of commands is derived from bake/cli/commands)."""
    import importlib

    import click

    from bake.cli import _discover
    from bake.cli.commands._common import InputSpec, OutputPath

    names = {"src": InputSpec, "out": OutputPath}
    for name, module in _discover().items():
        cmd = importlib.import_module(f"bake.cli.commands.{module}").command
        for p in cmd.params:
            if isinstance(p, click.Argument) and p.name in names:
                assert isinstance(p.type, names[p.name]), (name, p.name, p.type)


# -------------------------------------------------------------------------- configs (generated)
BASE = {
    "bake": {"name": "h", "output_dir": "out"},
    "sources": {"sky": {"input": "procedural:uniform:size=16"}},
    "products": {
        "conv": {"type": "convert", "source": "sky", "to": "latlong", "size": 8, "output": "conv.exr"},
        "irr": {"type": "irradiance", "source": "sky", "bases": ["sh2", "cube"], "size": 4, "output": "irr.json"},
        "dfg": {"type": "dfg", "size": 8, "samples": 24, "output": "dfg.json"},
    },
}


def _numbers(d, at=()):
    if isinstance(d, dict):
        for k, v in d.items():
            yield from _numbers(v, at + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _numbers(v, at + (i,))
    elif isinstance(d, (int, float)) and not isinstance(d, bool):
        yield at


def _set(d, at, value):
    for k in at[:-1]:
        d = d[k]
    d[at[-1]] = value


def _toml_value(v):
    import json

    if isinstance(v, float) and not np.isfinite(v):
        return "nan" if np.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(v)


def _toml(d):
    """A config dict as TOML (tables for nested dicts, inline tables inside lists)."""
    lines = []

    def table(prefix, t):
        if prefix:
            lines.append(f"[{prefix}]")
        for k, v in t.items():
            if not isinstance(v, dict):
                lines.append(f"{k} = {_toml_value(v)}")
        for k, v in t.items():
            if isinstance(v, dict):
                table(f"{prefix}.{k}" if prefix else k, v)

    table("", d)
    return "\n".join(lines) + "\n"


def _config_mutations():
    import copy

    out = {}
    for at in _numbers(BASE):
        for bad in (float("nan"), float("inf"), float("-inf")):
            d = copy.deepcopy(BASE)
            _set(d, at, bad)
            out[f"{'.'.join(map(str, at))}={bad}"] = (d, "not a finite number")

    def m(name, fn, needle):
        d = copy.deepcopy(BASE)
        fn(d)
        out[name] = (d, needle)

    m("manifest absolute", lambda d: d["bake"].update(manifest="/tmp/bake-hostile-manifest.json"), 'leaves the output folder')
    m("manifest ..", lambda d: d["bake"].update(manifest="../../x.json"), 'leaves the output folder')
    m("manifest is an output", lambda d: d["bake"].update(manifest="irr.json"), 'is also written by')
    m("name ..", lambda d: d["bake"].update(name="../../x"), 'not a plain name')
    m("name with a slash", lambda d: d["bake"].update(name="a/b"), 'not a plain name')
    m("name dots", lambda d: d["bake"].update(name=".."), 'not a plain name')
    m("output ./ twin", lambda d: d["products"]["dfg"].update(output="./irr.json"), 'is also written by')
    m("output a/../ twin", lambda d: d["products"]["dfg"].update(output="sub/../irr.json"), 'leaves the output folder')
    m("output is the manifest", lambda d: d["products"]["dfg"].update(output="manifest.json"), 'is also written by')
    m("output is the run report", lambda d: d["products"]["dfg"].update(output="bake-run.json"), 'is also written by')
    m("output is a side file", lambda d: d["products"]["conv"].update(output="irr.cube.exr"), 'is also written by')
    m("output absolute", lambda d: d["products"]["dfg"].update(output="/tmp/bake-hostile.json"), 'output')
    m("output ..", lambda d: d["products"]["dfg"].update(output="../dfg.json"), 'output')
    m("source is a fifo", lambda d: d["sources"]["sky"].update(input="pipe.exr"), 'named pipe')
    m("source is a char device", lambda d: d["sources"]["sky"].update(input="/dev/zero"), 'character device')
    m("source missing", lambda d: d["sources"]["sky"].update(input="nope.exr"), 'does not exist')
    m("source procedural nan", lambda d: d["sources"]["sky"].update(input="procedural:uniform:value=nan"), 'value')
    m("source procedural huge", lambda d: d["sources"]["sky"].update(input="procedural:uniform:size=1000000"), 'budget')
    m("size over the schema", lambda d: d["products"]["conv"].update(size=100000), 'out of range')
    m("size over the budget", lambda d: d["products"]["conv"].update(to="cube", size=8192), 'budget')
    m("latlong size odd", lambda d: d["products"]["conv"].update(size=3), 'even size')
    m("output_dir is a file", lambda d: d["bake"].update(output_dir="env.exr"), "is not a folder")
    m("output_dir below a file", lambda d: d["bake"].update(output_dir="env.exr/out"), "is not a folder")
    m("format an .hdr cannot hold", lambda d: d["products"]["conv"].update(output="conv.hdr", format="rgba16f"),
      "pixel type")
    m("irradiance map over the budget", lambda d: d["products"]["irr"].update(size=4096), 'budget')
    m("reversed roughness", lambda d: (d.pop("products"), d.update(scene={"materials": [
        {"name": "m", "roughness": [1.0, 0.0]}]})), 'not a range')
    m("nan roughness", lambda d: (d.pop("products"), d.update(scene={"materials": [
        {"name": "m", "roughness": float("nan")}]})), 'not a finite number')
    m("output is the source", lambda d: (d["sources"]["sky"].update(input="env.exr"),
                                         d["products"]["conv"].update(output="env.exr"),
                                         d["bake"].update(output_dir=".")), 'input')
    m("output is the config", lambda d: (d["products"]["dfg"].update(output="cfg.json"),
                                         d["bake"].update(output_dir=".")), 'input')
    return out


CONFIG_MUTATIONS = _config_mutations()


@pytest.mark.parametrize("command", ["run", "plan", "run --dry-run"])
@pytest.mark.parametrize("name", sorted(CONFIG_MUTATIONS))
def test_bad_config(tmp_path, name, command):
    d, needle = CONFIG_MUTATIONS[name]
    os.mkfifo(tmp_path / "pipe.exr")
    _oiio_write(tmp_path / "env.exr", _good())
    cfg = tmp_path / "cfg.json"  # TOML inside; the name lets a product output claim it
    cfg.write_text(_toml(d))
    before = _snapshot(tmp_path)
    cache = [] if command == "plan" else ["--cache-dir", tmp_path / "cache"]
    code, _, err = run_cli(*command.split(), cfg, *cache, env={"BAKE_MEMORY_BUDGET": "2G"})
    assert needle in one_error_line(code, err)
    assert _snapshot(tmp_path) == before
    assert not (tmp_path / "out").exists() and not Path("/tmp/bake-hostile.json").exists()


def test_side_file_that_is_the_input_is_refused(tmp_path):
    """An irradiance map written beside OUT.json as OUT.cube.exr: named by no argument, still
    never written over the input it was computed from (the write-time guard in bake.fileio)."""
    src = tmp_path / "sky.cube.exr"
    _oiio_write(src, _good(16))
    before = _snapshot(tmp_path)
    code, _, err = run_cli("irradiance", src, tmp_path / "sky.json", "--basis", "cube", "--size", "4")
    line = one_error_line(code, err)
    assert "input" in line, line
    assert _snapshot(tmp_path) == before


@pytest.mark.parametrize("policy", [None, "clamp"])
def test_scene_overrange_reaches_every_planned_image(tmp_path, policy):
    """A [scene] config's overrange applies to every planned product that writes an image: by
    default a sun beyond half-float range is an error naming the file; with clamp every file is
    finite and within range."""
    import OpenImageIO as oiio

    lines = ['[bake]', 'output_dir = "out"', '[sources.sky]', 'input = "procedural:sky:sun=1e9,size=256"', '[scene]',
             'background = true', 'size = 16', 'materials = [{name = "m", roughness = 0.5}]']
    if policy:
        lines.insert(-2, f'overrange = "{policy}"')
    (tmp_path / "scene.toml").write_text("\n".join(lines) + "\n")
    code, _, err = run_cli("run", tmp_path / "scene.toml", "-q", "--cache-dir", tmp_path / "cache")
    if policy is None:
        assert "65504" in one_error_line(code, err)
        return
    assert code == 0, err
    exrs = sorted((tmp_path / "out").glob("*.exr"))
    assert {p.name for p in exrs} >= {"background.exr", "specular_ggx.exr"}
    for p in exrs:
        px = oiio.ImageBuf(str(p)).get_pixels(oiio.FLOAT)
        assert np.isfinite(px).all() and px.max() <= 65504.0, p


def test_generated_cli_options_offer_what_a_config_offers():
    """Options generated from a product's Settings (bake.cli.commands._common.product_options) have
    the setting's choices and, unless the CLI overrides it, its default."""
    import dataclasses
    import importlib

    import click

    from bake.products import get

    cases = {"dfg": ("dfg", ["size", "kind"]), "ltc": ("ltc", ["size"]), "specular": ("specular", ["layout"])}
    for command, (product, names) in cases.items():
        cmd = importlib.import_module(f"bake.cli.commands.{command}").command
        params = {p.name: p for p in cmd.params}
        fields = {f.name: f for f in dataclasses.fields(get(product).Settings)}
        for n in names:
            meta = fields[n].metadata["bake"]
            if meta["choices"] is not None:
                assert isinstance(params[n].type, click.Choice) and tuple(params[n].type.choices) == meta["choices"]
            assert params[n].default == fields[n].default, (command, n)



@pytest.mark.parametrize("value", ["abc", "1.5", ""])
def test_bad_environment_settings_are_one_error_line(tmp_path, value):
    """Settings read from the environment are checked like options: one error line, exit 1."""
    code, _, err = run_cli("convert", "procedural:uniform:size=16", tmp_path / "o.exr", "--to", "cube", "--size", "4",
                           env={"BAKE_THREADS": value} if value else {"BAKE_MEMORY_BUDGET": "lots"})
    assert "BAKE_" in one_error_line(code, err)
    assert list(tmp_path.iterdir()) == []
