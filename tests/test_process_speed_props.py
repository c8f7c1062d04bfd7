"""Properties of the warm convert path's fast routes (docs/worker.md): each gives what the
slow route it replaced gives, to the bit, and one in-process convert holds at most twice the
images it works on.

- ingest.policy.all_clean against the per-pixel masks (the twin: np.isfinite / < 0 per texel).
- envmap.weighted_sum against einsum over a float64 copy (the same bits), and against an exact
  sum (math.fsum) within the rounding a sequential float64 sum may gather.
- writers.image.file_pixels' float16 against OpenImageIO's own float -> half conversion.
- writers.envmap's row bands against cube.pack, and the files written either way.
- tracemalloc's peak of an in-process `bake convert` against the images held.
"""

import contextlib
import io
import math
import tracemalloc

import numpy as np
import pytest

from bake import layouts
from bake.envmap import EnvMap, weighted_sum
from bake.errors import NonFiniteError
from bake.ingest.policy import CHECK_BLOCK, all_clean, apply_policy
from bake.layouts import cube


def _mask_twin(pixels):
    """The per-pixel test apply_policy always ran before all_clean: a pixel is bad when any
    channel is NaN, infinite or negative."""
    return ~np.isfinite(pixels).all(axis=2) | (pixels < 0).any(axis=2)


BAD_VALUES = [np.nan, np.inf, -np.inf, -1.0, -1e-45, np.float32(-3.4e38)]


@pytest.mark.parametrize("shape", [(1, 1, 3), (7, 13, 3), (256, 512, 3), (300, 700, 3)])
def test_all_clean_matches_the_masks(shape):
    rng = np.random.default_rng(sum(shape))
    base = (rng.random(shape, dtype=np.float32) * 1e4).astype(np.float32)
    base.reshape(-1)[:: max(1, base.size // 50)] = 0.0
    base.reshape(-1)[1 :: max(1, base.size // 30)] = -0.0  # -0.0 >= 0: clean, as np.isfinite & >= 0 say
    assert all_clean(base) == (not _mask_twin(base).any()), "clean map"
    flat_n = base.size
    # a bad value at the first and the last value, at block edges, and at random places
    spots = {0, flat_n - 1, min(flat_n - 1, CHECK_BLOCK - 1), min(flat_n - 1, CHECK_BLOCK)}
    spots |= set(rng.integers(0, flat_n, 6).tolist())
    for spot in sorted(spots):
        for v in BAD_VALUES:
            x = base.copy()
            x.reshape(-1)[spot] = v
            twin = _mask_twin(x)
            assert all_clean(x) == (not twin.any()), f"value {v} at flat index {spot} of {shape}"


def test_apply_policy_error_line_unchanged():
    """The error names the same count and first texel as the masks give."""
    rng = np.random.default_rng(5)
    x = rng.random((64, 128, 3), dtype=np.float32)
    x[10, 20, 1], x[3, 100, 0], x[63, 127, 2] = np.nan, -2.0, np.inf
    twin = _mask_twin(x)
    y, xx = map(int, np.argwhere(twin)[0])
    with pytest.raises(NonFiniteError) as exc:
        apply_policy(x, "error", "in.exr")
    assert f"{int(twin.sum())} pixel(s)" in str(exc.value) and f"first at x={xx} y={y}" in str(exc.value)
    out, n = apply_policy(x, "zero", "in.exr")
    assert n == int(twin.sum()) and not _mask_twin(out).any()
    clean = np.abs(x[:4])
    clean[~np.isfinite(clean)] = 1.0
    same, n = apply_policy(clean, "error", "in.exr")
    assert n == 0 and same is clean  # a clean map is returned as it is, no copy


def _layout_shapes():
    for name in layouts.names():
        lay = layouts.get(name)
        for size in (8, 66, 334):
            yield name, lay.faces, *lay.face_shape(size)


@pytest.mark.parametrize("name,faces,h,w", list(_layout_shapes()))
def test_weighted_sum_is_the_einsum(name, faces, h, w):
    rng = np.random.default_rng(h * w + faces)
    # radiance over 8 decades (a sun and a night sky), where the order of additions shows
    data = (rng.random((faces, h, w, 3)) ** 8 * 1e5).astype(np.float32)
    env = EnvMap(name, data)
    omega = env.solid_angles()
    old = np.einsum("fhw,fhwc->c", omega, data.astype(np.float64))
    new = weighted_sum(omega, data, block=97)  # a block size that cuts rows anywhere
    assert np.array_equal(old, new), f"{name} {faces}x{h}x{w}: {old} vs {new}"
    assert np.array_equal(env.mean_radiance(), old / omega.sum())
    # the exact sum of the same float64 products: a sequential sum of n terms is within
    # n * eps of it relative to the sum of magnitudes (Higham, "Accuracy and Stability of
    # Numerical Algorithms", 2nd ed., eq. 4.4); all terms are >= 0 here
    prod = omega.reshape(-1, 1) * data.reshape(-1, 3).astype(np.float64)
    n = prod.shape[0]
    for c in range(3):
        exact = math.fsum(prod[:, c])
        assert abs(new[c] - exact) <= n * np.finfo(np.float64).eps * exact, f"{name} channel {c}"


def test_weighted_sum_refuses_mismatched_shapes():
    with pytest.raises(ValueError):
        weighted_sum(np.ones(4), np.ones((5, 3), np.float32))


def test_file_pixels_half_is_openimageio_conversion(tmp_path):
    """numpy's float32 -> float16 gives the bytes of OpenImageIO converting the float32 pixels
    itself: every finite non-negative half, every halfway point between two halves (ties go to
    even) and their float32 neighbours, subnormals included."""
    import OpenImageIO as oiio

    from bake.writers.image import file_pixels, image_spec

    h = np.arange(0, 0x7BFF, dtype=np.uint16).view(np.float16)
    lo = h.astype(np.float32)
    hi = np.nextafter(h, np.float16(np.inf)).astype(np.float32)
    mid = ((lo.astype(np.float64) + hi.astype(np.float64)) / 2).astype(np.float32)
    vals = np.concatenate([lo, mid, np.nextafter(mid, np.float32(0)), np.nextafter(mid, np.float32(np.inf))])
    vals = vals[vals <= 65504]
    w = 512
    rows = -(-vals.size // (w * 3))
    img = np.zeros(rows * w * 3, np.float32)
    img[: vals.size] = vals
    img = img.reshape(rows, w, 3)
    got = []
    for name, px in (("oiio", img), ("numpy", file_pixels(img, "half"))):
        p = tmp_path / f"{name}.exr"
        out = oiio.ImageOutput.create(str(p))
        assert out.open(str(p), image_spec(w, rows, 3, "half", exr=True)) and out.write_image(px)
        out.close()
        got.append(p.read_bytes())
    assert got[0] == got[1]
    assert file_pixels(img, "float") is img  # float32 stays as it is, no copy
    assert file_pixels(img, "half", ".tif") is img  # OpenImageIO's TIFF writer stores float32


def test_half_tiff_keeps_float32_pixels(tmp_path):
    """A "half" TIFF is float32 of the float32 pixels in OpenImageIO's TIFF writer (measured):
    write_envmap must not round them to half first."""
    import OpenImageIO as oiio

    from bake.writers.envmap import write_envmap

    data = (np.random.default_rng(4).random((6, 16, 16, 3)) * 3 + 1e-3).astype(np.float32)
    p = tmp_path / "c.tif"
    write_envmap(str(p), EnvMap("cube", data), packing="hcross", fmt="rgba16f")
    inp = oiio.ImageInput.open(str(p))
    back = inp.read_image(format="float")
    inp.close()
    assert np.array_equal(back, cube.pack(data, "hcross"))


@pytest.mark.parametrize("packing", cube.PACKINGS)
@pytest.mark.parametrize("dtype", [np.float32, np.float16])
def test_row_bands_are_the_packed_cube(packing, dtype):
    from bake.writers.envmap import _packed_bands

    data = np.random.default_rng(1).random((6, 24, 24, 3)).astype(dtype)
    bands = _packed_bands(data, packing)
    whole = np.concatenate(list(bands.make()))
    want = cube.pack(data, packing)
    assert whole.dtype == want.dtype and whole.shape == want.shape == bands.shape
    assert np.array_equal(whole.view(np.uint8), want.view(np.uint8))


@pytest.mark.parametrize("ext,fmt", [(".exr", None), (".exr", "rgba32f"), (".hdr", None), (".tif", None),
                                     (".tif", "rgba16f"), (".pfm", None)])
@pytest.mark.parametrize("packing", ["hcross", "vcross"])
def test_banded_write_same_bytes(tmp_path, ext, fmt, packing):
    """write_envmap (row bands) writes the bytes of one write_image of the packed cube."""
    from bake.writers.envmap import write_envmap
    from bake.writers.image import file_pixels, image_format, pixel_type, write_image

    # 100-texel faces: bands not aligned with OpenEXR's 16- and 32-line blocks
    data = (np.random.default_rng(2).random((6, 100, 100, 3)) * 50).astype(np.float32)
    a, b = tmp_path / f"a{ext}", tmp_path / f"b{ext}"
    write_envmap(str(a), EnvMap("cube", data), packing=packing, fmt=fmt)
    dtype = image_format(str(b), pixel_type(str(b), fmt))[1]
    write_image(b, cube.pack(file_pixels(data, dtype, ext), packing), dtype=dtype,
                attrs={"bake:layout": "cube", "bake:packing": packing})
    assert a.read_bytes() == b.read_bytes()


def _images_held(h, w, to_faces, size):
    """Bytes of the images a lat-long -> cube convert works on: the float32 input, the resample
    chain (every padded level, vec3 float32) and the float32 output."""
    from bake.resample.chain import PAD, level_layout

    shapes, offsets = level_layout(1, h, w)
    lh, lw = shapes[-1]
    chain = (offsets[-1] + (lh + 2 * PAD) * (lw + 2 * PAD)) * 12
    return h * w * 12 + chain + to_faces * size * size * 12


@pytest.mark.parametrize("out,to", [("o.hdr", "hcross"), ("o.exr", "hcross"), ("o.exr", "cube"), ("o.ktx2", "cube"),
                                    ("o.dds", "cube"), ("o.ktx2 rgba32f", "cube"), ("o.ktx2 bc6h", "cube")])
def test_convert_peak_within_twice_the_images(tmp_path, out, to):
    """tracemalloc's peak (numpy and warp's numpy-backed arrays report to it) of one warm
    in-process `bake convert` of a 1024x512 lat-long -> 256 cube stays within 2x the images it
    holds (input + chain + output). Measured: ~1.1x; .ktx2 / .dds 1.1-1.9x since the packers
    no longer widen a level to float64 (2.2-2.5x before; docs/worker.md)."""
    import OpenImageIO as oiio

    from bake.cli import main as bake_main

    h, w, size = 512, 1024, 256
    rng = np.random.default_rng(3)
    src = tmp_path / "in.hdr"
    pix = (rng.random((h, w, 3), dtype=np.float32) * 4).astype(np.float32)
    o = oiio.ImageOutput.create(str(src))
    assert o.open(str(src), oiio.ImageSpec(w, h, 3, "float")) and o.write_image(pix)
    o.close()
    out, *fmt = out.split()
    argv = ["convert", str(src), str(tmp_path / out), "--to", to, "--size", str(size)] + [a for f in fmt for a in ("--format", f)]

    def run():
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
            try:
                bake_main(argv)
            except SystemExit as exc:
                assert not exc.code, buf.getvalue()

    run()  # warm: kernels loaded, plan and shape tables kept, as in a worker's later requests
    tracemalloc.start()
    try:
        run()
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    held = _images_held(h, w, 6, size)
    print(f"traced peak {peak / held:.2f}x of {held / 2**20:.1f} MiB held")
    assert peak <= 2 * held, f"peak {peak / 2**20:.1f} MiB > 2 x {held / 2**20:.1f} MiB held"
