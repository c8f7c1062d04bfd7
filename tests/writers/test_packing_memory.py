"""pack_levels / pack_texels without a float64 copy of the levels give the bytes of the float64
route they replaced (the twin below is that route, written from the old code's steps: widen to
float64, add alpha 1, range policy over the whole chain, clip in float64, pack).

Why the bytes can be equal: float32 -> float64 is exact; float32 -> float16 and float64 -> float16
are each correctly rounded (ties to even), so both give the half nearest the same value; every
bound of FORMATS is a float32 value, so a float32 clip or comparison gives the float64 one's
result; the small-float packers work per texel, so row blocks give the whole array's bits.
"""

import logging

import numpy as np
import pytest

from bake.errors import FormatError
from bake.writers import packing
from bake.writers.packing import FORMATS, pack_levels, pack_texels


def _twin_levels(levels, fmt_name, overrange):
    """The old float64 route (bake/writers/packing.py before the memory change)."""
    fmt = FORMATS[fmt_name]
    wide = []
    for lv in levels:
        a = np.asarray(lv, np.float64)
        if fmt.channels == 4 and a.shape[-1] == 3:
            a = np.concatenate([a, np.ones(a.shape[:-1] + (1,))], axis=-1)
        elif fmt.channels == 3 and a.shape[-1] == 4:
            a = a[..., :3]
        wide.append(a)
    lo = np.asarray(fmt.lo[: fmt.channels], np.float64)
    hi = np.asarray(fmt.hi[: fmt.channels], np.float64)
    flat = np.concatenate([a.reshape(-1, fmt.channels) for a in wide])
    if np.isnan(flat).any() or ((flat < lo) | (flat > hi)).any():
        if overrange == "error":
            return "error"
        wide = [np.clip(a, lo, hi) for a in wide]
    out = []
    for a in wide:
        if fmt_name in ("rgba16f", "rg16f"):
            out.append(a.astype("<f2").tobytes())
        elif fmt_name in ("rgba32f", "rg32f"):
            out.append(a.astype("<f4").tobytes())
        elif fmt_name == "b10g11r11":
            out.append(packing.pack_b10g11r11(a).astype("<u4").tobytes())
        elif fmt_name == "e5b9g9r9":
            out.append(packing.pack_e5b9g9r9(a).astype("<u4").tobytes())
    return out


def _half_edges():
    """float32 values at and around every halfway point between two finite halves (ties), every
    half itself, both signs, subnormals included."""
    h = np.arange(0, 0x7BFF, dtype=np.uint16).view(np.float16)
    lo = h.astype(np.float64)
    hi = np.nextafter(h, np.float16(np.inf)).astype(np.float64)
    mid = ((lo + hi) / 2).astype(np.float32)  # exact: a half has 11 significant bits
    v = np.concatenate([lo.astype(np.float32), mid, np.nextafter(mid, np.float32(0)),
                        np.nextafter(mid, np.float32(np.inf))])
    v = v[np.abs(v) <= packing.HALF_MAX]
    return np.concatenate([v, -v])


def test_half_from_float32_is_half_from_float64():
    v = _half_edges()
    rng = np.random.default_rng(11)
    bits = rng.integers(0, 1 << 32, 1 << 20, dtype=np.uint64).astype(np.uint32).view(np.float32)
    v = np.concatenate([v, bits[np.isfinite(bits)]])  # beyond the half range too: both give inf
    with np.errstate(over="ignore"):
        assert np.array_equal(v.astype(np.float16).view(np.uint16), v.astype(np.float64).astype(np.float16).view(np.uint16))


def _levels(rng, size, channels, scale, shift=0.0, special=False):
    out, s = [], size
    while s >= 1:
        a = (rng.random((6, s, s, channels)) ** 6 * scale - shift).astype(np.float32)
        if channels == 4:
            a[..., 3] = 1.0
        if special and s >= 16:
            f = a.reshape(-1)
            e = _half_edges()
            e = e[e >= 0][: f.size // 2]
            f[: e.size] = e
            f[-4:] = [65504.0, 65024.0, -0.0, 64512.0]
        out.append(a)
        s //= 2
    return out


CASES = {  # name: (size, channels, scale, shift, special)
    "in range, ties": (64, 3, 3e4, 0.0, True),
    "rgba": (32, 4, 100.0, 0.0, False),
    "negative": (32, 3, 100.0, 2.0, False),
    "over": (32, 3, 2e5, 0.0, False),
}


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("fmt", ["rgba16f", "rgba32f", "b10g11r11", "e5b9g9r9"])
@pytest.mark.parametrize("overrange", ["error", "clamp"])
def test_pack_levels_is_the_float64_route(case, fmt, overrange, monkeypatch):
    size, channels, scale, shift, special = CASES[case]
    levels = _levels(np.random.default_rng(len(case) * 7 + channels), size, channels, scale, shift, special)
    monkeypatch.setattr(packing, "PACK_BLOCK", 1000)  # blocks that cut faces and rows anywhere
    want = _twin_levels(levels, fmt, overrange)
    if want == "error":
        with pytest.raises(FormatError):
            pack_levels(levels, fmt, overrange=overrange, where="x")
        return
    got = pack_levels(levels, fmt, overrange=overrange, where="x")
    assert [bytes(g) for g in got] == want


def test_nan_is_an_error_in_every_format():
    lv = np.ones((6, 4, 4, 3), np.float32)
    lv[2, 1, 3, 0] = np.nan
    for fmt in FORMATS:
        if FORMATS[fmt].channels < 3:
            continue
        for overrange in ("error", "clamp"):
            with pytest.raises(FormatError, match="1 NaN values"):
                pack_levels([lv], fmt, overrange=overrange, where="x")


def test_clamp_logs_once_over_the_chain(caplog):
    levels = _levels(np.random.default_rng(3), 16, 3, 2e5)
    with caplog.at_level(logging.WARNING, logger="bake.writers"):
        pack_levels(levels, "rgba16f", overrange="clamp", where="x")
    lines = [r for r in caplog.records if "clamped" in r.getMessage()]
    flat = np.concatenate([lv.reshape(-1) for lv in levels])
    assert len(lines) == 1 and f"clamped {int((flat > 65504).sum())} values" in lines[0].getMessage()


@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.float16])
def test_pack_texels_any_float_dtype(dtype):
    x = (np.random.default_rng(5).random((7, 9, 3)) * 100).astype(dtype)
    for fmt in ("rgba16f", "rgba32f", "b10g11r11", "e5b9g9r9"):
        assert pack_texels(x, fmt) == _twin_levels([x.astype(np.float64)], fmt, "error")[0]


def test_in_range_levels_are_not_copied_to_float64(monkeypatch):
    """The in-range route never widens a level: np.asarray/astype to float64 of a whole level
    would be the 2.2x peak of docs/worker.md (Memory)."""
    import tracemalloc

    lv = np.random.default_rng(9).random((6, 256, 256, 3)).astype(np.float32)
    for fmt, limit in (("rgba16f", 1.5), ("rgba32f", 2.8), ("b10g11r11", 0.9)):
        pack_levels([lv], fmt)  # warm
        tracemalloc.start()
        pack_levels([lv], fmt)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        # rgba16f: the half texels + their bytes (2 x 2/3 of the float32 level); rgba32f: 2 x 4/3;
        # b10g11r11: the uint32 texels + bytes (2 x 1/3) and one float64 block. A float64 copy
        # of the level adds 2x (the old route: 4.0x, 5.3x, 3.3x)
        assert peak <= limit * lv.nbytes, f"{fmt}: peak {peak / lv.nbytes:.2f}x the level"
