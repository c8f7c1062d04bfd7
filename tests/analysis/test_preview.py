"""bake preview: split sum beside brute force (bake/analysis/preview.py, kernels/preview.py).

Twins: tests/reference/preview_ref.py (float64, no warp): the kernel's estimator with the same
sample points, and an exact texel-sum quadrature of the integral. DFG values: the float64
quadrature of tests/reference/brdf_ref.py.
"""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from bake import ingest
from bake.analysis import preview
from bake.envmap import EnvMap
from reference import brdf_ref, preview_ref

pytestmark = pytest.mark.slow  # end to end, several seconds each: `make test-fast` leaves it out

# Test settings: small spheres, fewer samples than the default (256) to keep the file ~30 s.
SIZE = 24
SAMPLES = 128
COLUMNS = 8
NO_LIGHTS = (np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32))


@pytest.fixture(scope="module")
def sky():
    env = ingest.load("procedural:sky")
    return env, preview.render(env, size=SIZE, samples=SAMPLES, columns=COLUMNS)


@pytest.fixture(scope="module")
def sky_nosun():
    env = ingest.load("procedural:sky:sun=0")
    return env, preview.render(env, size=SIZE, samples=SAMPLES, columns=COLUMNS)


def _smooth(d):
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    return np.stack([1.0 + 0.5 * d[..., 0], 1.0 + 0.3 * d[..., 1] + 0.2 * d[..., 2], 0.5 + 0.4 * d[..., 2] ** 2], -1)


def _normals(count, seed):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(count, 3))
    n[:, 2] = np.abs(n[:, 2]) + 0.05  # facing the camera (n.v > 0), down to grazing
    return n / np.linalg.norm(n, axis=1, keepdims=True)


# ---------------------------------------------------------------------------- kernel vs twins
def test_kernel_matches_float64_twin_sample_for_sample():
    """Same Hammersley points and per-pixel shifts: the warp kernel (float32, bilinear reads of a
    512x256 lat-long) against the float64 estimator reading the analytic function. Tolerance
    5e-5 of the largest value: float32 arithmetic over 32 samples per half (~1e-6) plus the
    bilinear interpolation of this smooth function at half-degree texels (measured 8e-6)."""
    from bake.resample import directions

    d = directions("latlong", 256, 512).astype(np.float64)
    env = EnvMap("latlong", _smooth(d))
    n = _normals(48, 3)
    ids = np.arange(len(n))
    shifts = np.stack([preview.pixel_shifts(ids, k) for k in range(4)], 1).reshape(len(n), 2, 4)
    f0, albedo = np.array(preview.METAL_F0), np.array(preview.DIELECTRIC_ALBEDO)
    for r in (0.1, 0.5, 1.0):
        got, noise = preview.brute_force(env, n, r, f0, albedo, 64, lights=(env, *NO_LIGHTS))
        halves = preview_ref.vndf_estimate(n, r * r, f0, albedo, np.stack(preview.hammersley(32), axis=-1), shifts, _smooth)
        scale = np.abs(halves).max()
        assert np.abs(got - halves.mean(0)).max() < 5e-5 * scale, r
        assert np.abs(noise - 0.5 * np.abs(halves[0] - halves[1])).max() < 5e-5 * scale, r


def test_mirror_is_exact_reflection():
    """r = 0: F(n.v) L(R), R = 2 (n.v) n - v, read from the source (no sampling): the axes
    environment gives each axis's colour where R points along it, to float32 rounding."""
    env = ingest.load("procedural:axes:size=256")
    n = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 1e-6], [np.sqrt(0.5), 0.0, np.sqrt(0.5)], [0.0, np.sqrt(0.5), np.sqrt(0.5)]])
    got, noise = preview.brute_force(env, n, 0.0, np.ones(3), np.zeros(3), 8, lights=(env, *NO_LIGHTS))
    # R: +Z (blue), -Z (yellow, grazing), +X (red), +Y (green); f0 = 1 so F = 1
    want = np.array([[0, 0, 1], [1, 1, 0], [1, 0, 0], [0, 1, 0]], np.float64)
    assert np.abs(got - want).max() < 1e-5
    assert noise.max() == 0.0


def test_brute_force_matches_texel_sum_with_sun():
    """procedural:sky (a 5e4 sun) with its bright texels split off as exact lights, against the
    exact texel sum over a 64 cube of the same sky (float64, sun inside its texels). Rough lobes
    only (r = 0.5, 1: >= 200 cube texels under the lobe, so evaluating f at texel centres is
    accurate). Bound 1.2 % of sum |I| (measured at 1024 spp: 0.45 % at r = 0.5, the texel sum's
    own quadrature error (it stays 0.42 % at 4096 spp), 0.17 % at r = 1, falling to 0.07 % at
    4096 spp: sampling noise)."""
    from bake.products.specular import split_lights
    from bake.resample import directions, resample

    env = ingest.load("procedural:sky:size=512")
    cube = resample(env, "cube", 64)
    dirs = directions("cube", 64, 64)
    n = _normals(24, 5)
    f0, albedo = np.array(preview.METAL_F0), np.array([0.3, 0.3, 0.3])
    lights = split_lights(env)
    assert len(lights[1]) > 0  # the sun really goes through the point-light path
    for r in (0.5, 1.0):
        got, _ = preview.brute_force(env, n, r, f0, albedo, 1024, lights=lights)
        want = preview_ref.texel_sum(n, r * r, f0, albedo, dirs, cube.solid_angles(), cube.data)
        rel = np.abs(got - want).sum() / np.abs(want).sum()
        assert rel < 0.012, (r, rel)


def test_brute_force_is_bit_identical_for_any_thread_count():
    env = ingest.load("procedural:sky:size=256")
    n = _normals(37, 9)
    a = preview.brute_force(env, n, 0.4, np.array(preview.METAL_F0), np.array([0.2, 0.2, 0.2]), 16, threads=1)
    b = preview.brute_force(env, n, 0.4, np.array(preview.METAL_F0), np.array([0.2, 0.2, 0.2]), 16, threads=2)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


# ---------------------------------------------------------------------------- furnace
def test_white_furnace_both_renderings_give_the_directional_albedo():
    """L = 1 everywhere. Exact: metal I = f0 A(n.v, r) + B(n.v, r), dielectric I = 0.04 A + B
    + albedo (Lambert integrates to its albedo), A, B from brdf_ref's float64 quadrature.
    Brute force: within 1.5 % per sphere (sampling noise, measured <= 0.7 % on these 8 px
    spheres at 128 spp; VNDF weights are <= 1 so the noise is small). Split sum: the chain of a
    constant is the constant, the DFG table read bilinearly between texel centres: within 0.2 %
    for r < 1 (measured <= 0.03 %); at r = 1 the table's last row is r = 1 - 0.5 / 64 (clamp to
    edge at texel centres), measured 1.5 %, bound 3 %."""
    env = ingest.load("procedural:uniform:size=64")
    size, columns = 8, 5
    res = preview.render(env, size=size, columns=columns, samples=SAMPLES, spec_size=16)
    n, mask, col, row = preview.sphere_grid(size, columns)
    nov = n[..., 2]
    # n.v depends on the pixel's place in its cell only: the float64 quadrature runs once per
    # distinct value (10 of them at 8 px) and roughness
    cell = nov[:size, :size][mask[:size, :size]]
    uniq = np.unique(cell)
    A, B, _ = brdf_ref.dfg_reference(uniq[:, None], np.asarray(res["roughness"])[None, :])
    want = np.zeros(mask.shape + (3,))
    for j in range(columns):
        m = mask & (col == j)
        k = np.searchsorted(uniq, nov[m])
        for i, (_, f0, alb) in enumerate(preview.materials()):
            sel = row[m] == i
            want[m & (row == i)] = f0 * A[k[sel], j, None] + B[k[sel], j, None] + alb
    for key, bound in (("brute", [0.015] * columns), ("split", [0.002] * (columns - 1) + [0.03])):
        err = preview.sphere_errors(res[key], want, mask, col, row, columns)[0]
        assert (err < np.array(bound)).all(), (key, err)


# ---------------------------------------------------------------------------- split vs brute
# Split sum vs brute force, sum |split - brute| / sum |brute| per sphere at the test settings
# (24 px spheres, 128 spp, the default products: production 128 GGX chain, 8 levels, linear
# mapping; 64^2 DFG; SH3 auto window). Measured (load ~4, see docs/preview.md):
#   procedural:sky        metal      0.001 0.264 0.302 0.332 0.362 0.429 0.505 0.669
#                         dielectric 0.058 0.158 0.168 0.179 0.156 0.131 0.111 0.099
#   procedural:sky:sun=0  metal      0.001 0.020 0.040 0.052 0.063 0.075 0.082 0.099
#                         dielectric 0.008 0.022 0.031 0.029 0.024 0.019 0.016 0.016
# The error is the split sum's own (n = v = R: the lobe is not stretched at grazing view and
# the sun's highlight lands at the wrong place); it grows with roughness and towards the rim.
# Brute-force noise in the same measure is <= 0.015. Bounds: measured x 1.15 + 0.02 (noise and
# platform margin). They fail for a swapped DFG (A <-> B: metal r = 0 becomes 0.46) and for a
# chain read with the wrong mip mapping (filament / unity lod on a linear chain: metal r = 0.29
# becomes 0.51-0.56 with the sun, 0.10-0.12 without), checked below.
SKY_BOUND = {
    "procedural:sky": ([0.02, 0.32, 0.37, 0.40, 0.44, 0.51, 0.60, 0.79], [0.09, 0.20, 0.21, 0.23, 0.20, 0.17, 0.15, 0.14]),
    "procedural:sky:sun=0": ([0.02, 0.043, 0.066, 0.08, 0.093, 0.107, 0.115, 0.134], [0.03, 0.046, 0.056, 0.054, 0.048, 0.043, 0.039, 0.039]),
}


def _within(err, spec):
    metal, diel = (np.array(b) for b in SKY_BOUND[spec])
    return bool((err[0] < metal).all() and (err[1] < diel).all())


@pytest.mark.parametrize("which", ["sky", "sky_nosun"])
def test_split_sum_vs_brute_force_within_bound(which, request):
    env, res = request.getfixturevalue(which)
    spec = env.meta["source"]
    err = res["errors"]
    assert _within(err, spec), (spec, err.round(4).tolist())
    assert (res["brute_noise"] < 0.02).all()
    # the error grows with roughness for the metal (the n = v = R assumption), from ~0 at the mirror
    assert err[0, 0] < 0.01 and err[0, -1] > err[0, 1]
    # and towards grazing view: the rim band of the roughest metal is worse than its centre
    bands = res["errors_by_nov"][0, -1]
    assert bands[0] > bands[-1]


@pytest.mark.parametrize("which", ["sky", "sky_nosun"])
def test_bound_fails_for_deliberate_mistakes(which, request):
    """The same brute force against split sums built with a mistake: each must leave the bound."""
    env, res = request.getfixturevalue(which)
    spec = env.meta["source"]
    _, mask, col, row = preview.sphere_grid(SIZE, COLUMNS)
    chain, table, E = (res["products"][k] for k in ("chain", "dfg", "E"))

    def err(split):
        return preview.sphere_errors(split, res["brute"], mask, col, row, COLUMNS)[0]

    assert _within(err(preview.split_sum(chain, table, E, SIZE, COLUMNS)), spec)  # the control
    assert not _within(err(preview.split_sum(chain, table[..., ::-1], E, SIZE, COLUMNS)), spec)  # A <-> B
    for wrong in ("filament", "unity"):  # lod formula of another mapping on the linear chain
        assert not _within(err(preview.split_sum(dataclasses.replace(chain, mapping=wrong), table, E, SIZE, COLUMNS)), spec)


# ---------------------------------------------------------------------------- CLI
def _bake(*args):
    return subprocess.run([sys.executable, "-m", "bake", *args], capture_output=True, text=True)


QUICK = ["--size", "12", "--columns", "3", "--samples", "16", "--spec-size", "16"]


def test_cli_writes_a_valid_png_and_json(tmp_path):
    import OpenImageIO as oiio

    out = tmp_path / "p.png"
    proc = _bake("preview", "procedural:sky:size=128", str(out), *QUICK, "--json")
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert len(doc["errors"]) == 2 and len(doc["errors"][0]) == 3 and doc["roughness"] == [0.0, 0.5, 1.0]
    assert doc["settings"]["camera"].startswith("orthographic")
    inp = oiio.ImageInput.open(str(out))
    spec = inp.spec()
    px = inp.read_image(format="float")
    inp.close()
    assert spec.width > 3 * 3 * 12 and spec.height > 2 * 12 and spec.nchannels in (3, 4)
    assert np.isfinite(px).all() and px.std() > 0.01


def test_cli_output_is_bit_identical_for_any_thread_count(tmp_path):
    import os

    outs = []
    for threads in ("1", "2"):
        out = tmp_path / f"t{threads}.exr"
        env = {**os.environ, "BAKE_THREADS": threads}
        proc = subprocess.run([sys.executable, "-m", "bake", "preview", "procedural:sky:size=128", str(out), *QUICK],
                              capture_output=True, text=True, env=env)
        assert proc.returncode == 0, proc.stderr
        outs.append(out.read_bytes())
    assert outs[0] == outs[1]


def test_cli_exr_holds_both_renderings(tmp_path):
    import OpenImageIO as oiio

    out = tmp_path / "p.exr"
    proc = _bake("preview", "procedural:uniform:size=64", str(out), *QUICK, "--exposure", "0")
    assert proc.returncode == 0, proc.stderr
    inp = oiio.ImageInput.open(str(out))
    px = inp.read_image(format="float")
    inp.close()
    assert px.shape == (2 * 12, 2 * 3 * 12, 3)
    left, right = px[:, : 3 * 12], px[:, 3 * 12 :]
    inside = left.sum(-1) > 0
    # furnace: the halves agree (16 spp: per-pixel noise up to ~8 % at the rim, 1 % on average)
    assert np.abs(left[inside] - right[inside]).sum() < 0.02 * right[inside].sum()


@pytest.mark.parametrize("args, expect", [
    (["/nonexistent/x.hdr", "OUT"], "x.hdr"),
    (["procedural:sky:size=64", "OUT", "--size", "2"], "--size"),
    (["procedural:nothing", "OUT"], "procedural"),
])
def test_cli_errors_are_one_line_and_leave_no_file(tmp_path, args, expect):
    out = tmp_path / "p.png"
    proc = _bake("preview", *[str(out) if a == "OUT" else a for a in args])
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expect in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists() and not list(tmp_path.iterdir())


def test_cli_bad_extension(tmp_path):
    proc = _bake("preview", "procedural:sky:size=64", str(tmp_path / "p.jpg"))
    assert proc.returncode == 1 and proc.stderr.startswith("error: ") and ".png" in proc.stderr
