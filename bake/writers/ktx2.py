"""KTX 2.0 writer (2D textures and cube maps with mip chains), written by hand from the Khronos
KTX 2.0 specification: no pip-installable library writes KTX2 (pyktx needs a prebuilt libktx).

File layout (KTX 2.0 spec, section 3 "File Structure"):

    identifier (12)  header (36)  index (32)  level index (24 per level, level 0 = largest)
    DFD (dfdTotalSize + basic block)  KVD (sorted, each entry padded to 4)
    [SGD: none of the schemes used here has global data]
    mip data, smallest level first; each level starts at a multiple of lcm(texel bytes, 4)
    (no supercompression) or 1 (zstd), with zero padding only.

Inside a level: face (+X,-X,+Y,-Y,+Z,-Z) -> rows top first -> texels left to right, which is
what `KTXorientation = "rd"` (right, down) states. A cube has faceCount 6, pixelDepth 0 and
layerCount 0 (not an array); a cube array (kind "cube_array", levels (L, 6, N, N, C)) has
faceCount 6 and layerCount L, each level layer-major then face (sec. 3.10: for each layer, for each
face, the rows).

The data format descriptor is the Khronos Data Format Specification 1.3 basic block
(versionNumber 2): colour model RGBSDA, primaries BT.709, linear transfer, one sample per channel
(E5B9G9R9: a mantissa and an exponent sample per channel, KDF 1.3 section 5.6 / the Vulkan
appendix), each with bitLength - 1, float/signed/exponent qualifiers and sampleLower/Upper.

Block-compressed BC6H (VK_FORMAT_BC6H_UFLOAT_BLOCK = 143; bake.writers.bc6h): colour model
KHR_DF_MODEL_BC6H (133), texelBlockDimension 4x4x1x1 (stored minus one: 3, 3, 0, 0),
bytesPlane0 = 16 (one block), one sample covering the whole block: bitOffset 0, bitLength 128
(stored 127), channel KHR_DF_CHANNEL_BC6H_COLOR (0) with the FLOAT qualifier and not SIGNED
(UFLOAT), sampleLower 0, sampleUpper 1.0f (KDF 1.3 sec. 5.6 and its BC6H example; the same
descriptor KTX-Software's vk2dfd and the Rust `ktx2` crate's `Basic::from_format` produce).
typeSize is 1 for block-compressed formats (KTX 2.0 sec. 3.4), and a level holds
ceil(w/4) x ceil(h/4) blocks per face: a 2x2 or 1x1 level is one block (sec. 3.10). Level
alignment is lcm(16, 4) = 16 bytes without supercompression (sec. 3.9.7 mipPadding).

References:
  Khronos, "KTX File Format Specification", version 2.0 (2020-2024), sections 3.1-3.12, 4.
  Khronos Data Format Specification 1.3.1, sections 5 (basic descriptor block) and 15 (Vulkan).
"""

import struct
from dataclasses import dataclass

import numpy as np

from bake import __version__
from bake.errors import FormatError
from bake.writers.packing import check_levels, get_format, pack_levels

IDENTIFIER = bytes([0xAB, 0x4B, 0x54, 0x58, 0x20, 0x32, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A])
SUPERCOMPRESSION = {None: 0, "zstd": 2}
ZSTD_LEVEL = 12  # measured: level 19 took 3.4x longer (2.7 s vs 0.8 s, 256 RGBA16F chain) and was not smaller

# KDF 1.3 enums
_MODEL_RGBSDA = 1
_PRIMARIES_BT709 = 1
_TRANSFER_LINEAR = 1
_Q_FLOAT, _Q_SIGNED, _Q_EXPONENT = 0x80, 0x40, 0x20
_CH_R, _CH_G, _CH_B, _CH_A = 0, 1, 2, 15
_ONE_F, _MINUS_ONE_F = 0x3F800000, 0xBF800000  # 1.0f and -1.0f as bits


_MODEL_BC6H = 133  # KHR_DF_MODEL_BC6H
_CH_BC6H_COLOR = 0  # KHR_DF_CHANNEL_BC6H_COLOR


@dataclass(frozen=True)
class VkFormat:
    vk: int
    name: str
    type_size: int  # component size; the pack size for _PACKnn formats; 1 for block formats
    samples: tuple  # (bitOffset, bitLength, channel | qualifiers, lower, upper)
    model: int = _MODEL_RGBSDA


def _sfloat(bits, channels):
    return tuple((i * bits, bits, ch | _Q_FLOAT | _Q_SIGNED, _MINUS_ONE_F, _ONE_F) for i, ch in enumerate(channels))


# Vulkan formats (Vulkan 1.3, section 49) and their KDF 1.3 section 15 descriptors.
VK_FORMATS = {
    "rgba16f": VkFormat(97, "VK_FORMAT_R16G16B16A16_SFLOAT", 2, _sfloat(16, (_CH_R, _CH_G, _CH_B, _CH_A))),
    "rgba32f": VkFormat(109, "VK_FORMAT_R32G32B32A32_SFLOAT", 4, _sfloat(32, (_CH_R, _CH_G, _CH_B, _CH_A))),
    "rg16f": VkFormat(83, "VK_FORMAT_R16G16_SFLOAT", 2, _sfloat(16, (_CH_R, _CH_G))),
    "rg32f": VkFormat(103, "VK_FORMAT_R32G32_SFLOAT", 4, _sfloat(32, (_CH_R, _CH_G))),
    "b10g11r11": VkFormat(122, "VK_FORMAT_B10G11R11_UFLOAT_PACK32", 4, (
        (0, 11, _CH_R | _Q_FLOAT, 0, _ONE_F),
        (11, 11, _CH_G | _Q_FLOAT, 0, _ONE_F),
        (22, 10, _CH_B | _Q_FLOAT, 0, _ONE_F),
    )),
    # each channel: its 9-bit mantissa, then the shared exponent (values as in the KDF 1.3 Vulkan table)
    "e5b9g9r9": VkFormat(123, "VK_FORMAT_E5B9G9R9_UFLOAT_PACK32", 4, tuple(
        s for i, ch in enumerate((_CH_R, _CH_G, _CH_B)) for s in (
            (9 * i, 9, ch, 0, 8448),
            (27, 5, ch | _Q_EXPONENT, 15, 31),
        ))),
    # one 128-bit sample for the whole 4x4 block, unsigned float
    "bc6h": VkFormat(143, "VK_FORMAT_BC6H_UFLOAT_BLOCK", 1, ((0, 128, _CH_BC6H_COLOR | _Q_FLOAT, 0, _ONE_F),),
                     model=_MODEL_BC6H),
}


def data_format_descriptor(fmt):
    """The DFD bytes (dfdTotalSize + one basic descriptor block) for a format name."""
    vf = VK_FORMATS[fmt]
    tf = get_format(fmt)
    block_size = 24 + 16 * len(vf.samples)
    words = struct.pack(
        "<IIBBBBBBBBBBBBBBBB",
        0,  # vendorId 0 (Khronos) | descriptorType 0 (basic) << 17
        2 | (block_size << 16),  # versionNumber 2 (KDF 1.3), descriptorBlockSize
        vf.model, _PRIMARIES_BT709, _TRANSFER_LINEAR, 0,  # flags: alpha straight
        tf.block - 1, tf.block - 1, 0, 0,  # texelBlockDimension0..3, each stored minus 1 (1x1x1x1; BC6H 4x4x1x1)
        tf.texel_bytes, 0, 0, 0, 0, 0, 0, 0,  # bytesPlane0..7 (kept for zstd too: KhronosGroup/DataFormat#27)
    )
    for off, length, ctype, lower, upper in vf.samples:
        words += struct.pack("<HBBBBBBII", off, length - 1, ctype, 0, 0, 0, 0, lower, upper)
    assert len(words) == block_size
    return struct.pack("<I", 4 + block_size) + words


def key_value_data(metadata):
    """KVD bytes: entries sorted by key bytes, each `length | key NUL value` padded to 4.

    `metadata` maps str keys to str (stored NUL-terminated, as the spec requires for KTX* keys)
    or bytes (stored as given). KTXwriter is always written; KTXorientation defaults to "rd".
    """
    items = {}
    for key, value in metadata.items():
        kb = key.encode("utf-8")
        if not kb or b"\0" in kb:
            raise FormatError("metadata", f"key {key!r} is empty or contains NUL (expected a non-empty string)")
        if isinstance(value, str):
            vb = value.encode("utf-8") + b"\0"
        elif isinstance(value, (bytes, bytearray)):
            vb = bytes(value)
        else:
            raise FormatError("metadata", f"value of {key!r} is {type(value).__name__} (expected str or bytes; "
                                          f"encode structured data as JSON)")
        items[kb] = vb
    out = b""
    for kb in sorted(items):
        entry = kb + b"\0" + items[kb]
        out += struct.pack("<I", len(entry)) + entry
        out += b"\0" * (-len(out) % 4)
    return out


# Kinds of one (D, H, W, C) level: a 3D texture (pixelDepth D, faceCount 1, layerCount 0) or a 2D
# array (pixelDepth 0, layerCount D); KTX 2.0 sec. 3.4 and 3.10: a level's data is its layers,
# then its z slices, each image rows top first, so both are the array in row-major order.
VOLUME_KINDS = ("3d", "2d_array")


def volume_level(levels, kind, fmt, where=None):
    """The one level of a 3d / 2d_array texture, checked: ([level float32 (D, H, W, C)], D). No
    mip chain (a probe volume has none) and no block format (BC6H blocks are 2D)."""
    if len(levels) != 1:
        raise FormatError(where, f"a {kind} texture takes one level, got {len(levels)} (expected no mip chain)")
    lv = np.asarray(levels[0], dtype=np.float32)
    if lv.ndim != 4 or min(lv.shape[:3]) < 1:
        raise FormatError(where, f"{kind} level has shape {lv.shape} (expected (D, H, W, C), each >= 1)")
    if get_format(fmt).block > 1:
        raise FormatError(where, f"{fmt} is a block format (expected an uncompressed format for a {kind} texture)")
    return [lv], lv.shape[0]


def _align(n, a):
    return -(-n // a) * a


def ktx2_bytes(levels, *, kind="cube", fmt="rgba16f", metadata=None, supercompress=None,
               overrange="error", where=None, bc6h_profile=None):
    """Build a KTX2 file in memory. `levels`: largest first; cube (6, N, N, C), 2d (H, W, C),
    cube_array (L, 6, N, N, C), 3d / 2d_array one level (D, H, W, C). `bc6h_profile`: the BC6H encoder's quality for fmt "bc6h"
    (bake.writers.bc6h.PROFILES)."""
    if fmt not in VK_FORMATS:
        raise FormatError(where, f"KTX2 writer has no vkFormat for {fmt!r} (expected one of {', '.join(VK_FORMATS)})")
    if supercompress not in SUPERCOMPRESSION:
        raise FormatError(where, f"unknown supercompression {supercompress!r} (expected None or 'zstd')")
    layers = depth = 0
    if kind == "cube_array":  # each layer's chain checked as a cube, then stored layer-major
        levels = [np.asarray(lv, dtype=np.float32) for lv in levels]
        if not levels or any(lv.ndim != 5 or lv.shape[0] != levels[0].shape[0] or lv.shape[0] < 1 for lv in levels):
            raise FormatError(where, "cube array levels must be (L, 6, N, N, C) with the same L >= 1 (expected layers "
                                     "of cubes, faces +X,-X,+Y,-Y,+Z,-Z)")
        layers = levels[0].shape[0]
        for k in range(layers):
            check_levels([lv[k] for lv in levels], "cube", where)
        levels = [lv.reshape((-1,) + lv.shape[2:]) for lv in levels]
    elif kind in VOLUME_KINDS:  # one level (D, H, W, C): z slices (3d) or layers (2d_array), row-major
        levels, n_slices = volume_level(levels, kind, fmt, where)
        depth, layers = (n_slices, 0) if kind == "3d" else (0, n_slices)
    else:
        levels = check_levels(levels, kind, where)
    vf = VK_FORMATS[fmt]
    texel_bytes = get_format(fmt).texel_bytes
    raw = pack_levels(levels, fmt, overrange=overrange, where=where, bc6h_profile=bc6h_profile)

    if supercompress == "zstd":
        import zstandard

        cctx = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        stored = [cctx.compress(r) for r in raw]
        align = 1
    else:
        stored = raw
        align = np.lcm(texel_bytes, 4)

    md = {"KTXorientation": "rd", **(metadata or {}), "KTXwriter": f"bake {__version__}"}
    dfd = data_format_descriptor(fmt)
    kvd = key_value_data(md)
    n = len(levels)
    h0, w0 = levels[0].shape[-3], levels[0].shape[-2]

    dfd_off = 80 + 24 * n
    kvd_off = dfd_off + len(dfd)
    pos = kvd_off + len(kvd)
    offsets = [0] * n
    body = bytearray()
    for i in reversed(range(n)):  # smallest level first in the file
        start = _align(pos, align)
        body += b"\0" * (start - pos)
        offsets[i] = start
        body += stored[i]
        pos = start + len(stored[i])

    header = IDENTIFIER + struct.pack(
        "<9I", vf.vk, vf.type_size, w0, h0, depth,  # pixelDepth: 0, not 3D, or the 3d kind's D
        layers,  # layerCount: 0, not an array, or the cube array's / 2d_array's L
        6 if kind in ("cube", "cube_array") else 1, n, SUPERCOMPRESSION[supercompress])
    index = struct.pack("<IIIIQQ", dfd_off, len(dfd), kvd_off, len(kvd), 0, 0)
    level_index = b"".join(struct.pack("<QQQ", offsets[i], len(stored[i]), len(raw[i])) for i in range(n))
    out = header + index + level_index + dfd + kvd + bytes(body)
    assert len(header) + len(index) == 80 and len(out) == pos
    return out


def write_ktx2(path, levels, *, kind="cube", fmt="rgba16f", metadata=None, supercompress=None,
               overrange="error", bc6h_profile=None):
    """Write a KTX2 file atomically; returns the list of paths written."""
    data = ktx2_bytes(levels, kind=kind, fmt=fmt, metadata=metadata, supercompress=supercompress,
                      overrange=overrange, where=path, bc6h_profile=bc6h_profile)
    from bake.fileio import write_output

    write_output(path, data)
    return [path]
