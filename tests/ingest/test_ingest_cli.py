"""Ingest and the convert/info command line: colour handling, the non-finite policy, layout
detection, face sets, and bad input (one error line, non-zero exit, no output file)."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from bake import ingest
from bake.cli import main
from bake.envmap import EnvMap
from bake.errors import InputError, NonFiniteError
from bake.layouts import cube
from bake.writers.envmap import write_envmap
from bake.writers.image import write_image
from tests.conftest import shared


def run_cli(*args):
    """(exit status, stdout, stderr) of `bake ARGS` in-process."""
    import io
    from contextlib import redirect_stderr, redirect_stdout

    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        try:
            main(list(args))
            code = 0
        except SystemExit as exc:
            code = exc.code
    return code, out.getvalue(), err.getvalue()


def assert_one_error_line(err, *needles):
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])


def latlong_file(tmp_path, name="env.exr", h=16, value=None):
    rng = np.random.default_rng(0)
    px = rng.uniform(0.1, 2.0, (h, 2 * h, 3)).astype(np.float32) if value is None else value
    path = tmp_path / name
    if np.isfinite(px).all():
        write_image(path, px, dtype="float")
    else:  # bake's writers refuse NaN / inf (their range policy): a hostile input is written raw
        import OpenImageIO as oiio

        out = oiio.ImageOutput.create(str(path))
        assert out.open(str(path), oiio.ImageSpec(px.shape[1], px.shape[0], px.shape[2], oiio.FLOAT))
        assert out.write_image(np.ascontiguousarray(px, np.float32))
        out.close()
    return path, px


def test_float_file_is_linear_and_detected(tmp_path):
    path, px = latlong_file(tmp_path)
    env = ingest.load(path)
    assert env.layout == "latlong" and env.meta["layout_detected"]
    np.testing.assert_array_equal(env.data[0], px)
    assert "linear" in env.meta["colorspace_assumed"]


def test_srgb_png_decodes_to_linear(tmp_path):
    import OpenImageIO as oiio

    # an 8-bit file holding code 128 everywhere: sRGB decode gives ((128/255 + 0.055)/1.055)^2.4
    path = tmp_path / "ldr.png"
    spec = oiio.ImageSpec(32, 16, 3, oiio.UINT8)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), spec)
    out.write_image(np.full((16, 32, 3), 128, np.uint8))
    out.close()
    env = ingest.load(path)
    want = ((128 / 255 + 0.055) / 1.055) ** 2.4
    np.testing.assert_allclose(env.data, want, rtol=2e-3)  # OCIO's LUT-free sRGB curve, float32
    assert env.meta["colorspace"].startswith("sRGB")


def test_acescg_working_space(tmp_path):
    # linear Rec.709 red in ACEScg (AP1, D60 via Bradford/CAT02 in OCIO's config): ~(0.613, 0.070, 0.021)
    red = np.zeros((8, 16, 3), np.float32)
    red[..., 0] = 1.0
    path, _ = latlong_file(tmp_path, value=red, h=8)
    env = ingest.load(path, working="acescg")
    np.testing.assert_allclose(env.data[0, 0, 0], [0.6131, 0.0701, 0.0206], atol=2e-3)


def test_luminance_follows_the_working_space(tmp_path):
    """Luminance is a property of the light, not of the RGB basis: the three Rec. 709 primaries,
    white and a muted colour brought into ACEScg by OpenColorIO have, under ACEScg's weights
    (bake.envmap LUMA), the luminance Rec. 709's weights give them. OCIO adapts D65 to ACES's
    white with a chromatic adaptation, which keeps Y of the white exactly (1e-5: float32) and of
    other colours only nearly: 2e-3 relative for the muted colour, 5e-3 absolute for the
    saturated primaries (measured 3.5e-3 for blue). Rec. 709's weights on the ACEScg data would
    miss the red primary by 0.03."""
    from bake.envmap import LUMA, REC709

    assert set(LUMA) == set(ingest.WORKING_SPACES.values())
    px = np.zeros((8, 16, 3), np.float32)
    colours = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [0.3, 0.5, 0.2]], np.float32)
    for i, c in enumerate(colours):
        px[:, i] = c
    path, _ = latlong_file(tmp_path, value=px, h=8)
    rec, aces = ingest.load(path), ingest.load(path, working="acescg")
    assert aces.meta["working_space"] == "ACEScg"
    y_rec = rec.data[0, 0, : len(colours)] @ rec.luma()
    y_aces = aces.data[0, 0, : len(colours)] @ aces.luma()
    np.testing.assert_allclose(y_rec, colours @ LUMA[REC709], atol=1e-6)
    np.testing.assert_allclose(y_aces[3], 1.0, atol=1e-5)
    np.testing.assert_allclose(y_aces[4], y_rec[4], rtol=2e-3)
    np.testing.assert_allclose(y_aces[:3], y_rec[:3], atol=5e-3)


def test_nonfinite_policy(tmp_path):
    px = np.ones((8, 16, 3), np.float32)
    px[2, 3, 1] = np.nan
    px[5, 7, 0] = -1.0
    path, _ = latlong_file(tmp_path, value=px, h=8)
    with pytest.raises(NonFiniteError) as info:
        ingest.load(path)
    assert "2 pixel(s)" in str(info.value) and "x=3 y=2" in str(info.value)
    zero = ingest.load(path, nonfinite="zero")
    assert zero.data[0, 2, 3].tolist() == [0, 0, 0] and zero.meta["nonfinite_fixed"] == 2
    near = ingest.load(path, nonfinite="neighbour")
    np.testing.assert_allclose(near.data[0, 2, 3], 1.0)  # mean of its good neighbours
    assert np.isfinite(near.data).all() and (near.data >= 0).all()


@pytest.mark.parametrize("shape,expect", [((12, 18), "cannot tell"), ((16, 16), "ambiguous"), ((10, 33), "cannot tell")])
def test_wrong_or_ambiguous_aspect(tmp_path, shape, expect):
    path = tmp_path / "odd.exr"
    write_image(path, np.ones(shape + (3,), np.float32))
    with pytest.raises(InputError) as info:
        ingest.load(path)
    msg = str(info.value)
    assert expect in msg and "--from" in msg


@pytest.mark.parametrize("packing", cube.PACKINGS)
def test_cube_packings_round_trip(tmp_path, packing):
    rng = np.random.default_rng(1)
    faces = rng.uniform(0, 1, (6, 8, 8, 3)).astype(np.float32)
    env = EnvMap("cube", faces)
    path = tmp_path / f"c_{packing}.exr"
    write_envmap(path, env, packing=packing)
    back = ingest.load(path)
    assert back.meta["packing"] == packing
    np.testing.assert_allclose(back.data, faces, atol=1e-3)  # half-float EXR


def test_face_files_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    faces = rng.uniform(0, 1, (6, 8, 8, 3)).astype(np.float32)
    files = write_envmap(str(tmp_path / "sky_{face}.exr"), EnvMap("cube", faces))
    assert sorted(os.path.basename(f) for f in files) == sorted(f"sky_{n}.exr" for n in cube.FACE_NAMES)
    for src in (str(tmp_path / "sky_{face}.exr"),):
        back = ingest.load(src)
        np.testing.assert_allclose(back.data, faces, atol=1e-3)


def test_view_to_storage_orientation():
    """The inside view of the front face, at its top-right corner, looks up-right-forward:
    (+x, +y, -z); after the flip that texel is where the -Z storage face maps that direction."""
    from tests.reference.layouts_ref import cube_from_dir

    view = np.zeros((6, 4, 4, 3), np.float32)
    view[5, 0, 3] = 1.0  # front (-Z) face seen from inside, top row, rightmost column
    storage = cube.view_to_storage(view)
    f, u, v = cube_from_dir(np.array([[0.9, 0.9, -1.0]]) / np.sqrt(2.62))
    assert f[0] == 5
    y, x = min(int(v[0] * 4), 3), min(int(u[0] * 4), 3)
    assert storage[5, y, x, 0] == 1.0


@pytest.mark.parametrize("bad", ["missing", "empty", "truncated", "garbage"])
def test_bad_input_files(tmp_path, bad):
    path = tmp_path / "in.exr"
    if bad == "empty":
        path.write_bytes(b"")
    elif bad == "truncated":
        good, _ = latlong_file(tmp_path, "good.exr", h=64)
        data = good.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif bad == "garbage":
        path.write_bytes(b"this is not an image" * 10)
    out = tmp_path / "out.exr"
    code, _, err = run_cli("convert", str(path), str(out), "--to", "cube", "--size", "8")
    assert code == 1
    assert_one_error_line(err, str(path))
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if ".part" in p.name]


def test_nonfinite_cli_error_and_opt_in(tmp_path):
    px = np.ones((8, 16, 3), np.float32)
    px[1, 1] = np.inf
    path, _ = latlong_file(tmp_path, value=px, h=8)
    out = tmp_path / "o.exr"
    code, _, err = run_cli("convert", str(path), str(out), "--to", "latlong", "--size", "16")
    assert code == 1 and not out.exists()
    assert_one_error_line(err, "1 pixel(s)", "--nonfinite")
    code, _, err = run_cli("convert", str(path), str(out), "--to", "latlong", "--size", "16", "--nonfinite", "zero")
    assert code == 0 and out.exists()
    assert "replaced 1" in err  # the lossy fix is logged


def test_unwritable_output(tmp_path):
    out = tmp_path / "no" / "such" / "dir" / "o.exr"
    code, _, err = run_cli("convert", "procedural:uniform", str(out), "--to", "cube", "--size", "4")
    assert code == 1
    assert_one_error_line(err, "does not exist")


def test_zero_size_is_rejected():
    code, _, err = run_cli("convert", "procedural:uniform", "x.exr", "--to", "cube", "--size", "0")
    assert code == 2 and "Traceback" not in err  # click's usage error: "Invalid value for '--size'"


def test_unknown_procedural_parameter():
    code, _, err = run_cli("info", "procedural:sky:elevaton=20")
    assert code == 1
    assert_one_error_line(err, "elevaton")


def test_info_json_and_counts_nonfinite(tmp_path):
    px = np.ones((8, 16, 3), np.float32)
    px[0, 0] = np.nan
    path, _ = latlong_file(tmp_path, value=px, h=8)
    code, out, _ = run_cli("info", str(path), "--json")
    assert code == 0
    info = json.loads(out)
    assert info["layout"] == "latlong" and info["nonfinite_or_negative"] == 1 and info["width"] == 16


@pytest.mark.parametrize("to,ext", [("latlong", "exr"), ("hcross", "hdr"), ("octahedral", "exr"), ("paraboloid", "exr"), ("sphere", "png"), ("angular", "exr"), ("vstrip", "exr")])
def test_convert_every_target(tmp_path, to, ext):
    out = tmp_path / f"o.{ext}"
    code, stdout, err = run_cli("convert", "procedural:sky:size=256", str(out), "--to", to, "--size", "32", "--json")
    assert code == 0, err
    summary = json.loads(stdout)
    assert os.path.exists(summary["files"][0])
    if ext != "png":
        back = ingest.load(out, from_layout=to if to in ("sphere", "angular", "octahedral", "paraboloid") else None)
        assert back.layout == ("cube" if to in ("hcross", "vstrip") else to)


def test_help_and_version():
    code, out, _ = run_cli("--version")
    assert code == 0 and "bake" in out
    code, out, _ = run_cli("--help")
    assert code == 0
    for name in ("convert", "info"):
        c, o, _ = run_cli(name, "--help")
        assert c == 0 and "Usage" in o


def test_console_script_exit_status(tmp_path):
    """The installed entry point: a user error exits 1 with one line and no traceback."""
    proc = subprocess.run([sys.executable, "-m", "bake", "info", str(tmp_path / "nope.hdr")], capture_output=True, text=True)
    assert proc.returncode == 1
    assert_one_error_line(proc.stderr, "does not exist")


@pytest.mark.data
def test_ldr_face_folder():
    env = ingest.load(shared("cube/swedish_royal_castle_ldr"))
    assert env.layout == "cube" and env.data.shape == (6, 512, 512, 3)
    assert env.meta["colorspace"].startswith("sRGB") and env.data.max() <= 1.001


def test_procedural_renderings_are_cached_and_revalidated(tmp_path, monkeypatch):
    """A rendering is kept under $BAKE_CACHE_DIR/procedural and served bit-identical; another spec
    misses; a damaged entry is rendered again; BAKE_PROCEDURAL_CACHE=0 keeps nothing; a bad spec
    is never kept (so its error repeats)."""
    from bake.ingest import procedural

    monkeypatch.setenv("BAKE_CACHE_DIR", str(tmp_path))
    folder = tmp_path / "procedural"
    first = procedural.make("procedural:sky:size=64").data
    files = sorted(folder.glob("*.npy"))
    assert len(files) == 1
    calls = []
    monkeypatch.setitem(procedural.GENERATORS, "sky", lambda *a: calls.append(a) or procedural.sky(*a))
    again = procedural.make("procedural:sky:size=64").data
    assert calls == [] and again.tobytes() == first.tobytes()
    procedural.make("procedural:sky:size=64,elevation=10")
    assert len(calls) == 1 and len(list(folder.glob("*.npy"))) == 2
    files[0].write_bytes(b"damaged")
    fixed = procedural.make("procedural:sky:size=64").data
    assert len(calls) == 2 and fixed.tobytes() == first.tobytes()
    with pytest.raises(InputError, match="bogus"):
        procedural.make("procedural:sky:size=64,bogus=1")
    with pytest.raises(InputError, match="bogus"):
        procedural.make("procedural:sky:size=64,bogus=1")
    assert len(list(folder.glob("*.npy"))) == 2
    monkeypatch.setenv("BAKE_PROCEDURAL_CACHE", "0")
    procedural.make("procedural:axes:size=32")
    assert len(list(folder.glob("*.npy"))) == 2
