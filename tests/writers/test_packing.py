"""Bit-exact tests of bake.writers.packing against decoders written here from the specs.

References: Khronos Data Format Specification 1.3.1, sections 10.3 (unsigned 11-bit floats),
10.4 (unsigned 10-bit floats), 10.5 (RGB9E5); Vulkan 1.3 section 49.1 (bit positions in
B10G11R11_UFLOAT_PACK32 and E5B9G9R9_UFLOAT_PACK32); IEEE 754 binary16.
"""

import logging

import numpy as np
import pytest

from bake.errors import FormatError
from bake.writers import packing as P


# ----------------------------------------------------------------- reference decoders (spec text)

def decode_small_float(bits, mbits):
    """KDF 10.3/10.4: E = 0 -> M * 2^-14 / 2^m; 0 < E < 31 -> 2^(E-15) (1 + M / 2^m); 31 -> Inf/NaN."""
    bits = np.asarray(bits, dtype=np.int64)
    E = bits >> mbits
    M = bits & ((1 << mbits) - 1)
    val = np.where(E == 0, M * 2.0 ** -14 / 2**mbits, 2.0 ** (E - 15).astype(np.float64) * (1 + M / 2**mbits))
    return np.where(E == 31, np.where(M == 0, np.inf, np.nan), val)


def decode_b10g11r11(word):
    """Vulkan: R bits 0..10, G bits 11..21, B bits 22..31."""
    word = np.asarray(word, dtype=np.int64)
    return np.stack([decode_small_float(word & 0x7FF, 6), decode_small_float((word >> 11) & 0x7FF, 6),
                     decode_small_float((word >> 22) & 0x3FF, 5)], axis=-1)


def decode_e5b9g9r9(word):
    """KDF 10.5: c = mantissa * 2^(exp - B - N), B = 15, N = 9; R bits 0..8, G 9..17, B 18..26, E 27..31."""
    word = np.asarray(word, dtype=np.int64)
    e = (word >> 27) & 0x1F
    scale = 2.0 ** (e - 15 - 9).astype(np.float64)
    return np.stack([(word & 0x1FF) * scale, ((word >> 9) & 0x1FF) * scale, ((word >> 18) & 0x1FF) * scale], axis=-1)


def decode_half(bits):
    """IEEE 754 binary16: sign, 5-bit exponent (bias 15), 10-bit mantissa."""
    bits = np.asarray(bits, dtype=np.int64)
    s = np.where(bits & 0x8000, -1.0, 1.0)
    return s * decode_small_float(bits & 0x7FFF, 10)


def nearest_check(x, code, decode, ncodes):
    """`code` is the nearest finite code to x; ties go to the even code."""
    here = decode(code)
    for nb in (code - 1, code + 1):
        ok = (nb >= 0) & (nb < ncodes)
        other = np.where(ok, decode(np.clip(nb, 0, ncodes - 1)), np.inf)
        d_here, d_other = np.abs(here - x), np.abs(other - x)
        closer = d_other < d_here
        tie_wrong = (d_other == d_here) & (code % 2 == 1)
        bad = closer | tie_wrong
        assert not bad.any(), f"not nearest-even for x={x[bad][:5]}, code={code[bad][:5]}"


# ----------------------------------------------------------------- small floats: exhaustive

@pytest.mark.parametrize("mbits,nfinite", [(6, 31 << 6), (5, 31 << 5)])
def test_small_float_every_finite_code_round_trips(mbits, nfinite):
    codes = np.arange(nfinite)
    vals = decode_small_float(codes, mbits)
    assert np.array_equal(P.float_to_small_float_bits(vals, mbits), codes)


@pytest.mark.parametrize("mbits,nfinite", [(6, 31 << 6), (5, 31 << 5)])
def test_small_float_midpoints_round_to_even(mbits, nfinite):
    codes = np.arange(nfinite - 1)
    lo, hi = decode_small_float(codes, mbits), decode_small_float(codes + 1, mbits)
    mid = (lo + hi) / 2  # exact in float64
    got = P.float_to_small_float_bits(mid, mbits)
    want = np.where(codes % 2 == 0, codes, codes + 1)
    assert np.array_equal(got, want)
    # just either side of the midpoint goes to the nearer code
    assert np.array_equal(P.float_to_small_float_bits(np.nextafter(mid, 0), mbits), codes)
    assert np.array_equal(P.float_to_small_float_bits(np.nextafter(mid, np.inf), mbits), codes + 1)


def test_small_float_random_values_are_nearest():
    rng = np.random.default_rng(1)
    x = (2.0 ** rng.uniform(-26, 16, 20000) * rng.uniform(0, 1, 20000)).astype(np.float32).astype(np.float64)
    for mbits, vmax in ((6, P.UF11_MAX), (5, P.UF10_MAX)):
        xi = np.minimum(x, vmax)
        code = P.float_to_small_float_bits(xi, mbits).astype(np.int64)
        nearest_check(xi, code, lambda c, m=mbits: decode_small_float(c, m), 31 << mbits)


def test_b10g11r11_edges_bit_exact():
    cases = {
        (0.0, 0.0, 0.0): 0x00000000,
        (2.0**-20, 0, 0): 0x00000001,  # smallest R denormal: M=1, E=0
        (0, 2.0**-20, 0): 0x00000001 << 11,
        (0, 0, 2.0**-19): 0x00000001 << 22,  # smallest 10-bit denormal = 2^-14 / 32
        (2.0**-21, 0, 0): 0x00000000,  # half the smallest denormal: tie -> even (0)
        (1.5 * 2.0**-20, 0, 0): 0x00000002,  # tie between 1 and 2 -> even (2)
        (2.0**-14, 0, 0): 1 << 6,  # smallest normal: E=1, M=0
        (1.0, 1.0, 1.0): (15 << 6) | ((15 << 6) << 11) | ((15 << 5) << 22),
        (P.UF11_MAX, P.UF11_MAX, P.UF10_MAX): 0x7BF | (0x7BF << 11) | (0x3DF << 22),
    }
    for rgb, word in cases.items():
        got = int(P.pack_b10g11r11(np.array(rgb)))
        assert got == word, f"{rgb}: got {got:#010x}, expected {word:#010x}"
        assert np.allclose(decode_b10g11r11(got), rgb, rtol=2**-7, atol=2.0**-21)


def test_b10g11r11_bit_positions():
    w = int(P.pack_b10g11r11(np.array([1.0, 2.0, 4.0])))
    assert w & 0x7FF == 15 << 6 and (w >> 11) & 0x7FF == 16 << 6 and (w >> 22) == 17 << 5


# ----------------------------------------------------------------- half

def test_half_every_finite_code_round_trips_and_midpoints_round_even():
    codes = np.arange(0x7C00)  # all non-negative finite halves
    vals = decode_half(codes)
    assert np.array_equal(P.float_to_half_bits(vals), codes)
    mid = (vals[:-1] + vals[1:]) / 2
    want = np.where(codes[:-1] % 2 == 0, codes[:-1], codes[1:])
    assert np.array_equal(P.float_to_half_bits(mid), want)
    neg = P.float_to_half_bits(-vals[1:])
    assert np.array_equal(neg, codes[1:] | 0x8000)


# ----------------------------------------------------------------- E5B9G9R9

def test_e5b9g9r9_edges_bit_exact():
    cases = {
        (0.0, 0.0, 0.0): 0x00000000,
        (2.0**-24, 0, 0): 0x00000001,  # smallest: mantissa 1, exponent 0
        (0, 2.0**-24, 0): 1 << 9,
        (0, 0, 2.0**-24): 1 << 18,
        (P.RGB9E5_MAX,) * 3: 0xFFFFFFFF,  # 511 everywhere, exponent 31
        (1.0, 0.0, 0.0): (256) | (16 << 27),  # 1.0 = 256 * 2^(16-24)
        (1.0, 0.5, 0.25): 256 | (128 << 9) | (64 << 18) | (16 << 27),
    }
    for rgb, word in cases.items():
        got = int(P.pack_e5b9g9r9(np.array(rgb)))
        assert got == word, f"{rgb}: got {got:#010x}, expected {word:#010x}"
        assert np.allclose(decode_e5b9g9r9(got), rgb)


def test_e5b9g9r9_rounding_carries_into_the_exponent():
    # 511.75 * 2^(e-24) rounds up to 512 -> the encoder bumps the exponent and stores 256
    x = 511.75 * 2.0 ** (16 - 24)  # just below 2.0
    got = int(P.pack_e5b9g9r9(np.array([x, 0, 0])))
    assert (got >> 27) == 17 and (got & 0x1FF) == 256
    assert decode_e5b9g9r9(got)[0] == 2.0


def test_e5b9g9r9_random_error_within_half_quantum_and_canonical():
    rng = np.random.default_rng(2)
    rgb = (2.0 ** rng.uniform(-20, 16, (20000, 3)) * rng.uniform(0, 1, (20000, 3)))
    rgb = np.minimum(rgb.astype(np.float32).astype(np.float64), P.RGB9E5_MAX)
    w = P.pack_e5b9g9r9(rgb)
    dec = decode_e5b9g9r9(w)
    e = (w.astype(np.int64) >> 27)
    quantum = 2.0 ** (e - 24).astype(np.float64)
    assert np.all(np.abs(dec - rgb) <= quantum[:, None] / 2), "error above half a quantum"
    assert np.all(dec <= P.RGB9E5_MAX)
    # canonical: the largest channel uses the top half of the mantissa range unless at exponent 0
    mmax = np.max(np.stack([w & 0x1FF, (w >> 9) & 0x1FF, (w >> 18) & 0x1FF]), axis=0)
    assert np.all((mmax >= 256) | (e == 0) | (mmax == 0))
    # re-encoding a decoded value is the identity
    assert np.array_equal(P.pack_e5b9g9r9(dec), w)


# ----------------------------------------------------------------- range / NaN policy

@pytest.mark.parametrize("fmt,above", [("rgba16f", 65520.0), ("b10g11r11", 65100.0), ("e5b9g9r9", 65409.0),
                                       ("rg16f", 1e6)])
def test_above_max_is_an_error_naming_count_and_max(fmt, above):
    n = P.FORMATS[fmt].channels
    x = np.ones((4, n))
    x[1, 0] = above
    x[3, 0] = np.inf
    with pytest.raises(FormatError) as e:
        P.pack_texels(x, fmt)
    msg = str(e.value)
    assert "2 values above the maximum" in msg and f"{P.FORMATS[fmt].hi[0]:g}" in msg


@pytest.mark.parametrize("fmt", ["rgba16f", "b10g11r11", "e5b9g9r9", "rg16f"])
def test_clamp_never_exceeds_max_and_logs_count(fmt, caplog):
    f = P.FORMATS[fmt]
    x = np.full((3, f.channels), 1e9)
    x[2] = np.inf
    with caplog.at_level(logging.WARNING, logger="bake.writers"):
        raw = P.pack_texels(x, fmt, overrange="clamp")
    assert "6 values above" in caplog.text or f"{3 * f.channels} values above" in caplog.text
    if fmt in ("rgba16f", "rg16f"):
        dec = decode_half(np.frombuffer(raw, "<u2"))
        assert np.all(dec == P.HALF_MAX)
    elif fmt == "b10g11r11":
        dec = decode_b10g11r11(np.frombuffer(raw, "<u4"))
        assert np.all(dec == np.array([P.UF11_MAX, P.UF11_MAX, P.UF10_MAX]))
    else:
        dec = decode_e5b9g9r9(np.frombuffer(raw, "<u4"))
        assert np.all(dec == P.RGB9E5_MAX)


def test_half_values_just_above_max_are_over_range():
    # 65504 < x < 65520 would round to 65504 in IEEE, but the policy counts anything above max
    with pytest.raises(FormatError, match="1 values above"):
        P.pack_texels(np.array([[65505.0, 0, 0, 1]]), "rgba16f")
    assert np.frombuffer(P.pack_texels(np.array([[65504.0, -65504.0, 0, 1]]), "rgba16f"), "<u2")[0] == 0x7BFF


@pytest.mark.parametrize("fmt", list(P.FORMATS))
def test_nan_is_always_an_error(fmt):
    x = np.zeros((2, P.FORMATS[fmt].channels))
    x[0, 0] = np.nan
    for policy in ("error", "clamp"):
        with pytest.raises(FormatError, match="1 NaN"):
            P.pack_texels(x, fmt, overrange=policy)


@pytest.mark.parametrize("fmt", ["b10g11r11", "e5b9g9r9"])
def test_negative_in_unsigned_format(fmt):
    x = np.array([[-1.0, 0.5, 0.25], [-0.0, 1, 1]])
    with pytest.raises(FormatError, match=r"1 values below 0 \(unsigned format\)"):
        P.pack_texels(x, fmt)
    raw = np.frombuffer(P.pack_texels(x, fmt, overrange="clamp"), "<u4")
    dec = decode_b10g11r11(raw) if fmt == "b10g11r11" else decode_e5b9g9r9(raw)
    assert dec[0, 0] == 0 and dec[1, 0] == 0  # -0.0 stores as +0 (no sign bit)


def test_float32_inf_is_overrange_and_negative_half_ok():
    with pytest.raises(FormatError):
        P.pack_texels(np.array([[np.inf, 0, 0, 1]]), "rgba32f")
    raw = np.frombuffer(P.pack_texels(np.array([[-2.0, 0.5, 0, 1]]), "rgba16f"), "<u2")
    assert list(raw) == [0xC000, 0x3800, 0x0000, 0x3C00]


def test_channel_fitting():
    out = np.frombuffer(P.pack_texels(np.array([[1.0, 2.0, 3.0]]), "rgba32f"), "<f4")
    assert list(out) == [1, 2, 3, 1]
    with pytest.raises(FormatError, match="no alpha"):
        P.pack_texels(np.array([[1.0, 2.0, 3.0, 0.5]]), "b10g11r11")
    with pytest.raises(FormatError, match="stores 2 channels"):
        P.pack_texels(np.array([[1.0, 2.0, 3.0]]), "rg16f")


def test_check_levels_rejects_wrong_sizes():
    good = [np.zeros((6, 4, 4, 3)), np.zeros((6, 2, 2, 3)), np.zeros((6, 1, 1, 3))]
    assert len(P.check_levels(good, "cube")) == 3
    with pytest.raises(FormatError, match="level 1 is 3x3"):
        P.check_levels([np.zeros((6, 4, 4, 3)), np.zeros((6, 3, 3, 3))], "cube")
    with pytest.raises(FormatError, match=r"expected \(6, N, N, C\)"):
        P.check_levels([np.zeros((5, 4, 4, 3))], "cube")
    with pytest.raises(FormatError, match="at most 3"):
        P.check_levels(good + [np.zeros((6, 1, 1, 3))], "cube")
    assert P.check_levels([np.zeros((2, 8, 2)), np.zeros((1, 4, 2)), np.zeros((1, 2, 2)), np.zeros((1, 1, 2))], "2d")
