"""Kernels launched without importing warp (bake.native): the same bytes as warp's launches.

Each command runs in a new interpreter (a process that has imported warp never launches
natively), with a private BAKE_CACHE_DIR whose warp/ folder is the developer's kernel cache (warm:
nothing compiles) and whose native/ records and plans/ start empty. The first run goes through
warp and records its kernels; the next ones launch them from their object files."""

import ctypes
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bake import codeversion, native
from bake.cache import cache_dir

ROOT = Path(__file__).resolve().parents[1]

RUN = (
    "import json, sys\n"
    "from bake.cli import main\n"
    "code = 0\n"
    "try:\n"
    "    main(sys.argv[1:])\n"
    "except SystemExit as exc:\n"
    "    code = exc.code\n"
    "sys.stderr.write('\\nRUN ' + json.dumps({'code': code, 'warp': 'warp' in sys.modules}) + '\\n')\n"
)


@pytest.fixture
def cache(tmp_path):
    root = tmp_path / "cache"
    root.mkdir()
    (root / "warp").symlink_to(cache_dir() / "warp")  # the warm kernel cache, shared
    return root


def run(argv, cache, **env):
    p = subprocess.run([sys.executable, "-c", RUN, *map(str, argv)], capture_output=True, text=True, timeout=300,
                       env={**os.environ, "PYTHONPATH": str(ROOT), "BAKE_CACHE_DIR": str(cache), "BAKE_SERVER": "off",
                            **env})
    line = next((ln for ln in reversed(p.stderr.splitlines()) if ln.startswith("RUN ")), None)
    assert line is not None, p.stderr[-2000:]
    got = json.loads(line[4:])
    assert got["code"] in (0, None), p.stderr[-2000:]
    return got


def records(cache):
    return sorted((cache / "native").rglob("*.json"))


# a lat-long with a sun (its hot texels are refined: the ring kernel and a second apply launch),
# a cube source, a disk layout (its fill kernel computes inner texels too), octahedral out
CASES = [
    ("procedural:sky:size=256", "hcross", 64, ".hdr"),
    ("procedural:axes:size=64", "latlong", 128, ".exr"),
    ("procedural:sky:size=128", "sphere", 96, ".exr"),
    ("procedural:direction:size=128", "octahedral", 64, ".exr"),
]


@pytest.mark.parametrize("src,to,size,ext", CASES, ids=[c[1] for c in CASES])
def test_native_launches_give_warps_bytes(src, to, size, ext, cache, tmp_path):
    if src.startswith("procedural:axes"):  # a cube source: convert the sky to a cube first
        cube = tmp_path / "cube.exr"
        run(["convert", "procedural:sky:size=128", cube, "--to", "hcross", "--size", "32", "--format", "rgba32f"], cache,
            BAKE_NATIVE="off")
        src = cube
    by_warp, by_native, one_thread = (tmp_path / f"{n}{ext}" for n in ("warp", "native", "native1"))
    args = ["convert", src, None, "--to", to, "--size", size]
    got = run([*args[:2], by_warp, *args[3:]], cache, BAKE_NATIVE="off")
    assert got["warp"] and records(cache), "a warp run records the kernels it launched"
    got = run([*args[:2], by_native, *args[3:]], cache)
    assert not got["warp"], "with every kernel recorded, convert does not import warp"
    assert by_native.read_bytes() == by_warp.read_bytes()
    got = run([*args[:2], one_thread, *args[3:]], cache, BAKE_THREADS="1")
    assert not got["warp"] and one_thread.read_bytes() == by_warp.read_bytes()
    # without kept plans and tables (maps this small keep none: bake/resample/store.py MIN_TEXELS,
    # so every run here builds its plan), the plan kernel runs natively too
    import shutil

    shutil.rmtree(cache / "plans", ignore_errors=True)
    fresh = tmp_path / f"fresh{ext}"
    got = run([*args[:2], fresh, *args[3:]], cache)
    assert not got["warp"] and fresh.read_bytes() == by_warp.read_bytes()


def _edit_records(cache, change):
    for p in records(cache):
        rec = json.loads(p.read_text())
        change(rec)
        p.write_text(json.dumps(rec))


@pytest.mark.parametrize("what", ["code", "cpu", "sha256", "object", "format"])
def test_a_record_that_does_not_match_is_never_used(what, cache, tmp_path):
    """Another code version, another CPU kind, an object file whose bytes changed (or gone), another
    record format: the kernel falls back to warp (imported then), the bytes stay, and the
    launch writes a record that matches again."""
    args = ["convert", "procedural:sky:size=128", None, "--to", "hcross", "--size", "32"]
    ref = tmp_path / "ref.exr"
    run([*args[:2], ref, *args[3:]], cache, BAKE_NATIVE="off")
    damaged = tmp_path / "damaged.o"

    def change(rec):
        if what == "code":
            rec["code"] = "0.0.0+0000000000000000"
        elif what == "cpu":
            rec["cpu"] = {"name": "another-cpu", "features": rec["cpu"]["features"]}
        elif what == "sha256":
            rec["sha256"] = "0" * 64
        elif what == "object":  # a copy of the object with one flipped byte: its sha256 differs
            obj = (cache / "warp" / codeversion._warp_version() / rec["object"]).resolve()
            data = bytearray(obj.read_bytes())
            data[len(data) // 2] ^= 0xFF
            damaged.write_bytes(data)
            rec["object"] = os.path.relpath(damaged, (cache / "warp" / codeversion._warp_version()).resolve())
        else:
            rec["format"] = "bake-native-0"

    _edit_records(cache, change)
    out = tmp_path / "out.exr"
    got = run([*args[:2], out, *args[3:]], cache)
    assert got["warp"], f"a record with another {what} was used"
    assert out.read_bytes() == ref.read_bytes()
    again = tmp_path / "again.exr"
    got = run([*args[:2], again, *args[3:]], cache)
    assert not got["warp"] and again.read_bytes() == ref.read_bytes(), "the fallback's launch recorded the kernel again"


def test_native_off_always_uses_warp(cache, tmp_path):
    args = ["convert", "procedural:sky:size=64", tmp_path / "a.exr", "--to", "cube", "--size", "16"]
    run(args, cache)
    assert run(args, cache, BAKE_NATIVE="off")["warp"]
    assert not run(args, cache)["warp"]


def test_host_constant_equals_the_kernels():
    from bake import resample, runtime

    runtime.warp()
    from bake.kernels.resample import ONE_TAP

    assert resample.ONE_TAP == ONE_TAP


def test_layout_check_can_fail():
    """The record-time check (every field's offset and size against warp's own args struct) tells
    layouts apart: a struct with two fields swapped, or one narrower field, differs."""
    specs = [{"kind": "array", "ndim": 1, "itemsize": 12}, {"kind": "value", "c": "f"}, {"kind": "value", "c": "i"}]
    mine = native._args_type(specs, ["a", "x", "n"])
    same = type("S", (ctypes.Structure,), {"_fields_": [("a", native.ArrayT), ("x", ctypes.c_float), ("n", ctypes.c_int32)]})
    swapped = type("S", (ctypes.Structure,), {"_fields_": [("a", native.ArrayT), ("n", ctypes.c_int32), ("x", ctypes.c_float)]})
    wider = type("S", (ctypes.Structure,), {"_fields_": [("a", native.ArrayT), ("x", ctypes.c_double), ("n", ctypes.c_int32)]})
    assert native._same_layout(mine, same)
    assert not native._same_layout(mine, swapped) and not native._same_layout(mine, wider)


def test_array_packing_refuses_what_the_kernel_would_misread():
    spec = {"kind": "array", "ndim": 1, "itemsize": 12}
    a_t, keep = native.ArrayT(), []
    native._pack_array(a_t, spec, np.zeros((5, 3), np.float32), keep)
    assert (a_t.ndim, a_t.shape[0], a_t.strides[0]) == (1, 5, 12)
    with pytest.raises(TypeError):
        native._pack_array(native.ArrayT(), spec, np.zeros((5, 4), np.float32), [])  # 16-byte elements
    with pytest.raises(TypeError):
        native._pack_array(native.ArrayT(), spec, np.zeros((3, 5), np.float32).T, [])  # elements not contiguous


@pytest.mark.parametrize("basis", ["sh2", "sh4"])
def test_native_sh_projection_gives_warps_bytes(basis, cache, tmp_path):
    """`bake irradiance` of a lat-long (the per-row Fourier kernel, 2D and 3D array arguments)."""
    by_warp, by_native = tmp_path / "warp.json", tmp_path / "native.json"
    src = "procedural:sky:size=128"
    assert run(["irradiance", src, by_warp, "--basis", basis], cache, BAKE_NATIVE="off")["warp"]
    assert not run(["irradiance", src, by_native, "--basis", basis], cache)["warp"]
    assert by_native.read_bytes() == by_warp.read_bytes()


def test_a_call_never_recorded_falls_back_with_numpy_arguments(cache, tmp_path):
    """Records of other kernels exist (so convert does not start warp's import), but not of this
    layout pair's: its kernels come from warp, and the numpy arguments are wrapped for them."""
    run(["convert", "procedural:sky:size=128", tmp_path / "a.exr", "--to", "hcross", "--size", "32"], cache)
    args = ["convert", "procedural:sky:size=128", None, "--to", "octahedral", "--size", "32"]
    got = run([*args[:2], tmp_path / "native.exr", *args[3:]], cache)
    assert got["warp"], "a call with no record imports warp"
    run([*args[:2], tmp_path / "warp.exr", *args[3:]], cache, BAKE_NATIVE="off")
    assert (tmp_path / "native.exr").read_bytes() == (tmp_path / "warp.exr").read_bytes()
    assert not run([*args[:2], tmp_path / "again.exr", *args[3:]], cache)["warp"], "and is recorded then"
