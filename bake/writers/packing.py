"""Float texels -> the bytes of a GPU texel format, with an explicit range policy.

Every container writer (KTX2, DDS) calls `pack_levels`, and every other writer (EXR, HDR, PFM,
TIFF, PNG through bake.writers.image, glTF's RGBD PNGs, the BRDF and SH tables) calls `fit_range`
with the TexelFormat of its container (FORMATS, IMAGE_FORMATS), so the rounding and range rules
live here once:

* NaN can never be stored: always an error (the ingest stage owns the non-finite policy).
* Values outside the format's range (above its largest finite value, below its smallest, i.e.
  below 0 for the unsigned formats, and +-inf) follow `overrange`: "error" (default) raises
  FormatError naming the count and the limit; "clamp" clamps them and logs the count.
* Rounding is to nearest (ties to even for the IEEE-like formats; the E5B9G9R9 encoder follows the
  Khronos algorithm, which rounds half up). Because clamping happens before rounding and the
  maximum is itself representable, no packed value is ever above the format's maximum.

Bit layouts (Vulkan 1.3, section 49 "Formats", and the Khronos Data Format Specification 1.3):

  B10G11R11_UFLOAT_PACK32   bits 0..10 R (11-bit float), 11..21 G (11-bit), 22..31 B (10-bit)
  E5B9G9R9_UFLOAT_PACK32    bits 0..8 R, 9..17 G, 18..26 B mantissas, 27..31 shared exponent
  R16G16B16A16_SFLOAT etc.  IEEE 754 binary16 / binary32 per channel, little-endian, R first
  BC6H_UFLOAT_BLOCK         4x4 RGB texels per 16-byte block, unsigned halves in [0, 65504]
                            (bake.writers.bc6h; a level's size counts whole blocks: level_bytes)

Small unsigned floats (KDF 1.3, section 10.3 "Unsigned 11-bit floating-point numbers" and 10.4
"Unsigned 10-bit"): 5-bit exponent E (bias 15) and an m-bit mantissa M, no sign:
  E = 0: M * 2^(-14-m);  0 < E < 31: 2^(E-15) * (1 + M / 2^m);  E = 31: Inf (M = 0) / NaN.
Largest finite: 11-bit 65024, 10-bit 64512 (binary16: 65504).

Shared exponent (KDF 1.3, section 10.5 "RGB9E5"): N = 9 mantissa bits, B = 15, Emax = 31,
  value = mantissa * 2^(exp - B - N); largest = (2^9 - 1) / 2^9 * 2^16 = 65408.

References:
  Khronos Data Format Specification 1.3.1, sections 10.3-10.5.
  Vulkan 1.3 specification, section 49.1 "Format Definition" (packed formats bit positions).
"""

import logging
from dataclasses import dataclass

import numpy as np

from bake.errors import FormatError

log = logging.getLogger("bake.writers")

OVERRANGE_POLICIES = ("error", "clamp")

HALF_MAX = 65504.0  # (2 - 2^-10) * 2^15
UF11_MAX = 65024.0  # (1 + 63/64) * 2^15
UF10_MAX = 64512.0  # (1 + 31/32) * 2^15
RGB9E5_MAX = 65408.0  # 511/512 * 2^16
FLOAT_MAX = float(np.finfo(np.float32).max)

_EXP_BIAS = 15  # all the 5-bit-exponent formats here
_EXP_MIN = 1 - _EXP_BIAS  # exponent of the smallest normal number, -14
_RGB9E5_N = 9


@dataclass(frozen=True)
class TexelFormat:
    """What a texel format or an image container holds. `lo`/`hi` are the representable range
    per channel (R, G, B, A); `wider` names the --format that keeps what this one cannot (the
    hint of an over-range error), `keep` is that hint when it is not a --format of the same file."""

    name: str
    channels: int  # channels stored (image containers: up to 4, as the data has)
    texel_bytes: int  # bytes of one texel block (block x block texels; 1 x 1 but for BC6H)
    lo: tuple
    hi: tuple
    description: str
    wider: str = None
    keep: str = None
    block: int = 1  # texel block side: 4 for BC6H (KTX 2.0 sec. 3.10 "texel block")


FORMATS = {
    "rgba16f": TexelFormat("rgba16f", 4, 8, (-HALF_MAX,) * 4, (HALF_MAX,) * 4, "RGBA binary16", wider="rgba32f"),
    "rgba32f": TexelFormat("rgba32f", 4, 16, (-FLOAT_MAX,) * 4, (FLOAT_MAX,) * 4, "RGBA binary32"),
    "b10g11r11": TexelFormat("b10g11r11", 3, 4, (0.0,) * 3, (UF11_MAX, UF11_MAX, UF10_MAX),
                             "packed unsigned 11/11/10-bit floats", wider="rgba32f"),
    "e5b9g9r9": TexelFormat("e5b9g9r9", 3, 4, (0.0,) * 3, (RGB9E5_MAX,) * 3,
                            "packed 9-bit mantissas with a shared 5-bit exponent", wider="rgba32f"),
    "rg16f": TexelFormat("rg16f", 2, 4, (-HALF_MAX,) * 2, (HALF_MAX,) * 2, "RG binary16", wider="rg32f"),
    "rg32f": TexelFormat("rg32f", 2, 8, (-FLOAT_MAX,) * 2, (FLOAT_MAX,) * 2, "RG binary32"),
    # BC6H_UF16 (bake.writers.bc6h): 4x4 texels in 16 bytes; unsigned halves, 0..65504
    "bc6h": TexelFormat("bc6h", 3, 16, (0.0,) * 3, (HALF_MAX,) * 3, "BC6H unsigned half-float blocks",
                        wider="rgba32f", block=4),
}
BLOCK_FORMATS = tuple(name for name, f in FORMATS.items() if f.block > 1)


def get_format(name, where="format"):
    if name not in FORMATS:
        raise FormatError(where, f"unknown texel format {name!r} (expected one of {', '.join(FORMATS)})")
    return FORMATS[name]


def level_bytes(fmt, h, w):
    """Bytes of one h x w image (a face of a level) in `fmt`: whole texel blocks, so a 2x2 or 1x1
    level of a block format still takes one block (KTX 2.0 sec. 3.10; DDS block-compressed pitch)."""
    fmt = get_format(fmt) if isinstance(fmt, str) else fmt
    b = fmt.block
    return -(-h // b) * -(-w // b) * fmt.texel_bytes


# ------------------------------------------------------------------------------ image containers
# What each image file bake.writers.image writes can hold, by (extension, pixel type). The pixel
# type is what `--format` picks: rgba16f -> "half", rgba32f -> "float" (PIXEL_TYPES).
#
# Radiance RGBE (.hdr; Ward, "Real Pixels", Graphics Gems II, 1991): value = m * 2^(e - 136),
# m and e bytes. The largest value is m = 255, e = 255: 255/256 * 2^127 = 1.6948e38 (measured
# through OpenImageIO: 1.6947e38 reads back unchanged, 2^127 and 3e38 read back as 0, because
# the exponent byte overflows). There is no sign: a negative value reads back as 0.
RGBE_MAX = 255.0 / 256.0 * 2.0**127
_INF = float("inf")
PIXEL_TYPES = {"rgba16f": "half", "rgba32f": "float", "rg16f": "half", "rg32f": "float"}
_NAMES = {".exr": "EXR", ".tif": "TIFF", ".tiff": "TIFF", ".pfm": "PFM", ".png": "PNG", ".jpg": "JPEG",
          ".jpeg": "JPEG", ".tga": "TGA", ".bmp": "BMP"}


def _image_formats():
    out = {}
    for ext in (".exr", ".tif", ".tiff"):
        out[ext, "half"] = TexelFormat(f"half-float {_NAMES[ext]}", 4, 8, (-HALF_MAX,) * 4, (HALF_MAX,) * 4,
                                       f"{_NAMES[ext]} with binary16 channels", wider="rgba32f")
    for ext in (".exr", ".tif", ".tiff", ".pfm"):
        out[ext, "float"] = TexelFormat(f"float {_NAMES[ext]}", 4, 16, (-FLOAT_MAX,) * 4, (FLOAT_MAX,) * 4,
                                        f"{_NAMES[ext]} with binary32 channels")
    out[".hdr", "float"] = TexelFormat("Radiance RGBE (.hdr)", 3, 4, (0.0,) * 3, (RGBE_MAX,) * 3,
                                       "8-bit mantissas with a shared 8-bit exponent, no sign",
                                       keep="an .exr OUT with --format rgba32f")
    for ext in (".png", ".jpg", ".jpeg", ".tga", ".bmp"):
        for dtype in ("uint8", "uint16"):
            bits = dtype[4:]
            # A preview is tone mapped and clamped to [0, 1] by design: only NaN is refused.
            out[ext, dtype, "preview"] = TexelFormat(f"{bits}-bit {_NAMES[ext]} preview", 4, 4, (-_INF,) * 4, (_INF,) * 4,
                                                     "tone-mapped sRGB preview (values clamped by design)")
            # A linear table (srgb=False) stores [0, 1] as it is.
            out[ext, dtype] = TexelFormat(f"{bits}-bit {_NAMES[ext]}", 4, 4, (0.0,) * 4, (1.0,) * 4,
                                          "linear values in [0, 1]", keep="an .exr OUT")
    return out


IMAGE_FORMATS = _image_formats()


# ------------------------------------------------------------------------------ range policy

def _bounds(fmt, c):
    lo = fmt.lo[:c] if c <= len(fmt.lo) else (fmt.lo[0],) * c
    hi = fmt.hi[:c] if c <= len(fmt.hi) else (fmt.hi[0],) * c
    return np.asarray(lo, np.float64), np.asarray(hi, np.float64)


def _expected(fmt, lo, hi, n_hi, n_lo):
    """`values <= 65504`, `values in [0, 65024/65024/64512 (R/G/B)]`, ... for the error text."""
    top = f"{hi[0]:g}" if len(set(hi.tolist())) == 1 else f"{'/'.join(f'{h:g}' for h in hi)} (R/G/B)"
    if lo[0] == 0.0:
        return f"values in [0, {top}]"
    if n_hi and n_lo:
        return f"values within +-{top}"
    return f"values <= {top}" if n_hi else f"values >= -{top}"


def fit_range(x, fmt, *, overrange="error", where=None):
    """The one over-range policy of every writer. Returns `x` (..., C), in its own dtype, inside
    `fmt`'s range, or raises FormatError:

    * NaN: always an error (the ingest stage owns the repair: --nonfinite).
    * outside the range (above the largest finite value, below the smallest, i.e. below 0 for
      the unsigned formats, and +-inf): an error under "error" (the default) naming the count,
      the limit and the options; clamped, with one logged warning giving the count, under "clamp".

    Values already in range come back as the same array (no copy), so in-range outputs are
    bit-identical with or without the check.
    """
    if overrange not in OVERRANGE_POLICIES:
        raise FormatError(where, f"unknown overrange policy {overrange!r} (expected one of {', '.join(OVERRANGE_POLICIES)})")
    x = np.asarray(x)
    if _in_range(x, fmt):
        return x
    c = x.shape[-1] if x.ndim else 1
    lo, hi = _bounds(fmt, c)
    flat = x.reshape(-1, c)
    mn, mx = flat.min(axis=0), flat.max(axis=0)  # NaN propagates through min/max
    if not np.isnan(mn).any() and np.all(mn >= lo) and np.all(mx <= hi):
        return x
    nan = np.isnan(flat)
    if nan.any():
        raise FormatError(where, f"{int(nan.sum())} NaN values cannot be stored in {fmt.name} "
                                 f"(expected finite values; --nonfinite zero|neighbour repairs an input)")
    n_hi = int((flat > hi).sum())
    n_lo = int((flat < lo).sum())
    parts = []
    if n_hi:
        parts.append(f"{n_hi} values above the maximum {hi[0]:g}" if len(set(hi.tolist())) == 1 else
                     f"{n_hi} values above the maximum {'/'.join(f'{h:g}' for h in hi)} (R/G/B)")
    if n_lo:
        parts.append(f"{n_lo} values below {'0 (unsigned format)' if lo[0] == 0 else f'the minimum {lo[0]:g}'}")
    what = " and ".join(parts)
    if overrange == "error":
        keep = fmt.keep or (f"--format {fmt.wider}" if fmt.wider else None)
        config = 'overrange = "clamp"' + (f', or format = "{fmt.wider}"' if fmt.wider and not fmt.keep else "")
        raise FormatError(where, f"{what} in {fmt.name} (expected {_expected(fmt, lo, hi, n_hi, n_lo)}; "
                                 f"--overrange clamp clamps them{f', {keep} keeps them' if keep else ''}; "
                                 f"in a config: {config})")
    log.warning("%s: clamped %s to fit %s", where or fmt.name, what, fmt.name)
    return np.clip(x, lo, hi).astype(x.dtype, copy=False)


def apply_range_policy(x, fmt, *, overrange="error", where=None):
    """`fit_range` returning float64 (..., fmt.channels), what the texel packers take."""
    return np.asarray(fit_range(np.asarray(x, dtype=np.float64), fmt, overrange=overrange, where=where),
                      dtype=np.float64)


def _float(x):
    """`x` as a float array in its own precision when it is float32 or float64 (no copy), else
    float64. Every bound of FORMATS is a float32 value, so the range policy decides the same on
    a float32 array as on its (exact) float64 widening."""
    x = np.asarray(x)
    return x if x.dtype in (np.float32, np.float64) else x.astype(np.float64)


def _in_range(x, fmt):
    """True when every value of `x` (..., C) is inside `fmt`'s range (fit_range's first test:
    one whole-array min/max, NaN fails it), i.e. fit_range would return it untouched. Non-float
    and empty arrays are in range."""
    if x.size == 0 or x.dtype.kind != "f":
        return True
    lo, hi = _bounds(fmt, x.shape[-1] if x.ndim else 1)
    gmn, gmx = x.min(), x.max()  # whole-array first: ~60x faster than per channel along axis 0 (7 vs 416 ms, 2k cross)
    return bool(not np.isnan(gmn) and gmn >= lo.max() and gmx <= hi.min())


def _clip(x, fmt):
    """`x` clamped to `fmt`'s range in x's own dtype: the bounds are float32 values, so this is
    the float64 clip's result, without the float64 copy."""
    c = x.shape[-1]
    lo, hi = _bounds(fmt, c)
    return np.clip(x, lo.astype(x.dtype), hi.astype(x.dtype))


# ------------------------------------------------------------------------------ scalar codecs

def _round_half_even(x):
    return np.rint(x)  # numpy rounds half to even


def float_to_small_float_bits(x, mbits):
    """Non-negative finite float64 values (already inside the range) -> unsigned 5-bit-exponent
    floats with `mbits` mantissa bits (6: 11-bit float, 5: 10-bit float), round to nearest even.

    The exponent E = floor(log2 x) comes from frexp, exactly; below the smallest normal the
    quantum stays 2^(-14 - mbits) (denormals). Scaling by a power of two is exact, so the one
    rounding step is the only one.
    """
    x = np.asarray(x, dtype=np.float64)
    _, e2 = np.frexp(x)  # x = f * 2^e2, f in [0.5, 1)
    e = np.maximum(e2.astype(np.int64) - 1, _EXP_MIN)
    n = _round_half_even(np.ldexp(x, (mbits - e).astype(np.int32))).astype(np.int64)
    carry = n >= (1 << (mbits + 1))  # rounding overflowed into the next binade
    e = np.where(carry, e + 1, e)
    n = np.where(carry, n >> 1, n)
    normal = n >= (1 << mbits)
    exp_field = np.where(normal, e + _EXP_BIAS, 0)
    mant = np.where(normal, n - (1 << mbits), n)
    return ((exp_field << mbits) | mant).astype(np.uint32)


def float_to_half_bits(x):
    """float64/float32 -> IEEE binary16 bit patterns, round to nearest even (numpy's conversion
    is correctly rounded; the caller has already applied the range policy)."""
    return np.asarray(x).astype(np.float16).view(np.uint16)


def pack_b10g11r11(rgb):
    """(..., 3) non-negative values in range -> uint32 B10G11R11_UFLOAT_PACK32."""
    rgb = np.asarray(rgb, dtype=np.float64)
    r = float_to_small_float_bits(rgb[..., 0], 6)
    g = float_to_small_float_bits(rgb[..., 1], 6)
    b = float_to_small_float_bits(rgb[..., 2], 5)
    return (r | (g << np.uint32(11)) | (b << np.uint32(22))).astype(np.uint32)


def pack_e5b9g9r9(rgb):
    """(..., 3) values -> uint32 E5B9G9R9_UFLOAT_PACK32, the KDF 1.3 section 10.5 encoder:

        c'      = clamp(c, 0, sharedexp_max)
        exp'    = max(-B - 1, floor(log2(max c'))) + 1 + B
        max_s   = floor(max c' / 2^(exp' - B - N) + 0.5);  exp = exp' + (max_s == 2^N)
        c_s     = floor(c' / 2^(exp - B - N) + 0.5)

    floor(log2) is taken from frexp (exact), not from a floating-point log.
    """
    N, B = _RGB9E5_N, _EXP_BIAS
    c = np.clip(np.asarray(rgb, dtype=np.float64), 0.0, RGB9E5_MAX)
    cmax = c.max(axis=-1)
    _, e2 = np.frexp(cmax)
    floor_log2 = np.where(cmax > 0, e2.astype(np.int64) - 1, -B - 1)
    exp_p = np.maximum(-B - 1, floor_log2) + 1 + B
    max_s = np.floor(np.ldexp(cmax, (B + N - exp_p).astype(np.int32)) + 0.5)
    exp = np.where(max_s >= (1 << N), exp_p + 1, exp_p)
    scale = (B + N - exp).astype(np.int32)[..., None]
    m = np.floor(np.ldexp(c, scale) + 0.5).astype(np.uint32)
    m = np.minimum(m, (1 << N) - 1)  # only reachable if exp was already 31 (c' <= max keeps it)
    return (m[..., 0] | (m[..., 1] << np.uint32(9)) | (m[..., 2] << np.uint32(18))
            | (exp.astype(np.uint32) << np.uint32(27))).astype(np.uint32)


# ------------------------------------------------------------------------------ arrays -> bytes

def fit_channels(x, fmt, where=None):
    """(..., C) -> (..., fmt.channels): RGBA formats take 3 or 4 channels (alpha 1 is added);
    RGB formats take 3, or 4 when alpha is 1 everywhere (they cannot store it); RG takes 2."""
    c = x.shape[-1]
    n = fmt.channels
    if c == n:
        return x
    if n == 4 and c == 3:
        return np.concatenate([x, np.ones(x.shape[:-1] + (1,), x.dtype)], axis=-1)
    if n == 3 and c == 4:
        alpha = x[..., 3]
        if np.all(alpha == 1.0):
            return x[..., :3]
        raise FormatError(where, f"{fmt.name} has no alpha channel but alpha is not 1 in "
                                 f"{int((alpha != 1.0).sum())} texels (expected RGB data or alpha 1)")
    raise FormatError(where, f"{fmt.name} stores {n} channels, got {c} (expected {'3 or 4' if n >= 3 else n})")


def pack_texels(x, fmt, *, overrange="error", where=None, bc6h_profile=None):
    """(..., C) float array -> little-endian bytes in `fmt` (a name or TexelFormat), row-major.
    BC6H takes one (H, W, C) image and encodes it with `bc6h_profile` (bake.writers.bc6h)."""
    fmt = get_format(fmt, where) if isinstance(fmt, str) else fmt
    x = _float(x)
    alpha = fmt.channels == 4 and x.shape[-1] == 3  # alpha 1 is added by the packer, not by a copy
    if not alpha:
        x = fit_channels(x, fmt, where)
    # In x's own precision (float32 from check_levels): the bounds are float32 values, so the
    # counts, errors and clamped values are those of a float64 copy (docs/worker.md, Memory).
    x = fit_range(x, fmt, overrange=overrange, where=where)
    if fmt.name in ("rgba16f", "rg16f", "rgba32f", "rg32f"):
        # binary16: float32 -> float16 and float64 -> float16 are both correctly rounded (ties to
        # even) and float32 -> float64 is exact, so converting x directly gives the bits of the
        # old float64 route; binary32: float32 -> float64 -> float32 is the identity
        dtype = "<f2" if fmt.name in ("rgba16f", "rg16f") else "<f4"
        out = np.empty(x.shape[:-1] + (fmt.channels,), dtype)
        out[..., : x.shape[-1]] = x
        if alpha:
            out[..., 3] = 1.0
    elif fmt.name in ("b10g11r11", "e5b9g9r9"):
        out = _pack_small_floats(x, pack_b10g11r11 if fmt.name == "b10g11r11" else pack_e5b9g9r9)
    elif fmt.name == "bc6h":  # a block format packs whole images
        from bake.writers import bc6h

        if x.ndim != 3:
            raise FormatError(where, f"BC6H packs whole (H, W, C) images, got shape {x.shape} (expected pack_levels "
                                     "for a mip chain)")
        return bc6h.encode_image(x, bc6h_profile or bc6h.DEFAULT_PROFILE, where=where)
    else:  # pragma: no cover - FORMATS and this switch are kept together
        raise FormatError(where, f"no packer for {fmt.name}")
    return np.ascontiguousarray(out).tobytes()


PACK_BLOCK = 1 << 14  # texels the small-float packers widen to float64 at a time (0.4 MB, ~2 MB of temporaries)


def _pack_small_floats(x, pack):
    """(..., 3) in range -> "<u4" texels by `pack` (pack_b10g11r11 / pack_e5b9g9r9, which work in
    float64), PACK_BLOCK texels at a time: each texel's bits depend on that texel only, so the
    blocks give the bits of one whole-array call without a float64 copy of the level."""
    flat = x.reshape(-1, x.shape[-1])
    out = np.empty(flat.shape[0], "<u4")
    for i in range(0, flat.shape[0], PACK_BLOCK):
        out[i:i + PACK_BLOCK] = pack(flat[i:i + PACK_BLOCK].astype(np.float64))
    return out.reshape(x.shape[:-1])


# ------------------------------------------------------------------------------ level checks

def check_levels(levels, kind, where=None):
    """Validate a mip chain: a non-empty list (largest first) of float arrays, cube (6, N, N, C)
    or 2d (H, W, C), each level max(1, size >> i). Returns the list as float32 arrays."""
    if kind not in ("cube", "2d"):
        raise FormatError(where, f"unknown texture kind {kind!r} (expected 'cube' or '2d')")
    if not levels:
        raise FormatError(where, "no mip levels given (expected a list, largest first)")
    out = []
    for i, lv in enumerate(levels):
        a = np.asarray(lv, dtype=np.float32)
        if a.ndim == 2 and kind == "2d":
            a = a[:, :, None]
        if kind == "cube" and (a.ndim != 4 or a.shape[0] != 6 or a.shape[1] != a.shape[2]):
            raise FormatError(where, f"cube level {i} has shape {a.shape} (expected (6, N, N, C), faces +X,-X,+Y,-Y,+Z,-Z)")
        if kind == "2d" and a.ndim != 3:
            raise FormatError(where, f"2d level {i} has shape {a.shape} (expected (H, W, C))")
        out.append(a)
    h0, w0 = out[0].shape[-3], out[0].shape[-2]
    if h0 < 1 or w0 < 1:
        raise FormatError(where, f"level 0 is empty ({w0}x{h0})")
    full = int(np.floor(np.log2(max(h0, w0)))) + 1
    if len(out) > full:
        raise FormatError(where, f"{len(out)} mip levels for {w0}x{h0} (expected at most {full})")
    for i, a in enumerate(out):
        want = (max(1, h0 >> i), max(1, w0 >> i))
        if a.shape[-3:-1] != want:
            raise FormatError(where, f"level {i} is {a.shape[-2]}x{a.shape[-3]} (expected {want[1]}x{want[0]}: each level halves, rounding down)")
        if a.shape[-1] != out[0].shape[-1]:
            raise FormatError(where, f"level {i} has {a.shape[-1]} channels, level 0 has {out[0].shape[-1]}")
    return out


def check_bc6h_profile(fmt, profile, where=None):
    """A BC6H profile only goes with the bc6h format; returns the profile to use (or None)."""
    name = fmt if isinstance(fmt, str) else fmt.name
    if profile is not None and name != "bc6h":
        raise FormatError(where, f"a BC6H profile ({profile!r}) applies to the bc6h format, not {name} "
                                 "(expected --format bc6h with --bc6h, or no --bc6h)")
    if name != "bc6h":
        return None
    from bake.writers import bc6h

    return bc6h.check_profile(profile, where)


def pack_levels(levels, fmt, *, overrange="error", where=None, bc6h_profile=None):
    """Pack every level; the range policy counts over the whole chain (one error, one log line).
    A block format (BC6H) encodes every face of every level in one thread pool (bake.writers.bc6h),
    each level's faces in order; `bc6h_profile` picks its quality (default "basic")."""
    fmt = get_format(fmt, where) if isinstance(fmt, str) else fmt
    profile = check_bc6h_profile(fmt, bc6h_profile, where)
    # RGB levels for an RGBA format stay RGB (the packer adds alpha 1, which every RGBA format
    # holds): no 4-channel copy of the chain
    assert all(lo <= 1.0 <= hi for lo, hi in zip(fmt.lo[3:], fmt.hi[3:]))
    fitted = [_float(lv) if fmt.channels == 4 and np.shape(lv)[-1] == 3 else fit_channels(_float(lv), fmt, where)
              for lv in levels]
    if not all(_in_range(f, fmt) for f in fitted):
        # counted over the whole chain: one error, or one log line. In the levels' own precision
        # (float32): the bounds are float32 values, so the counts are those of a float64 copy.
        c = min(f.shape[-1] for f in fitted)
        flat = np.concatenate([f[..., :c].reshape(-1, c) for f in fitted])
        fit_range(flat, fmt, overrange=overrange, where=where)  # raises or logs once
        del flat
        if overrange == "clamp":  # already reported above: clamp per level without a second log line
            fitted = [_clip(f, fmt) for f in fitted]
    if fmt.block > 1:
        from bake.writers import bc6h

        return bc6h.encode_levels(fitted, profile, where=where)
    return [pack_texels(f, fmt, overrange="error", where=where) for f in fitted]
