"""DirectDraw Surface writer: cube maps and 2D textures with mip chains.

Layout (Microsoft, "DDS" programming guide: DDS_HEADER, DDS_PIXELFORMAT, DDS_HEADER_DXT10):

    "DDS "  DDS_HEADER (124 bytes)  [DDS_HEADER_DXT10 (20 bytes) when the FourCC is "DX10"]  data

Data is face-major: face 0 mips 0..N-1, then face 1, ... (+X,-X,+Y,-Y,+Z,-Z), rows top first, no
padding. The cube-face images are the same as KTX2's (Direct3D and OpenGL/Vulkan use the same
face order and face-image orientation for cube maps), so one set of levels serves both.

Header choices:
  * cube: caps = TEXTURE | COMPLEX | MIPMAP, caps2 = CUBEMAP | all six faces (0xFE00); DX10
    header resourceDimension = TEXTURE2D (3), miscFlag = TEXTURECUBE (0x4), arraySize = 1 (the
    number of cubes, not 6).
  * pitch: width * bytes per texel with DDSD_PITCH; for the block-compressed BC6H, the linear
    size instead (DDSD_LINEARSIZE: "the total number of bytes in the top level texture for a
    compressed texture", DDS_HEADER dwPitchOrLinearSize), ceil(w/4) * ceil(h/4) * 16, and every
    level (2x2 and 1x1 too) stores whole 4x4 blocks (bake.writers.bc6h).
  * 3d: DDSD_DEPTH, dwDepth = D, caps COMPLEX, caps2 = VOLUME (0x200000), DX10 TEXTURE3D (4);
    2d_array: DX10 arraySize = the layer count (no legacy form). One level each: the slices or
    layers follow one another, rows top first (the volume layout of the programming guide).
  * header="legacy" writes RGBA16F / RGBA32F with the D3DFMT FourCCs 113 / 116 and no DX10
    header, for readers that reject DX10 (older engine importers).

DXGI_FORMAT values (dxgiformat.h): R32G32B32A32_FLOAT 2, R16G16B16A16_FLOAT 10,
R32G32_FLOAT 16, R11G11B10_FLOAT 26, R16G16_FLOAT 34, R9G9B9E5_SHAREDEXP 67, BC6H_UF16 95.
The bit layouts match the Vulkan packed formats bit for bit (R in the low bits).

References:
  Microsoft Learn, "DDS_HEADER structure", "DDS_PIXELFORMAT", "DDS_HEADER_DXT10",
  "Programming Guide for DDS" (cube map and mip layout; pitch of block-compressed formats).
  Microsoft Learn, "DXGI_FORMAT enumeration"; D3DFORMAT (D3DFMT_A16B16G16R16F = 113,
  D3DFMT_A32B32G32R32F = 116).
"""

import struct

from bake.errors import FormatError
from bake.writers.ktx2 import VOLUME_KINDS, volume_level
from bake.writers.packing import check_levels, get_format, level_bytes, pack_levels

DXGI_FORMATS = {"rgba32f": 2, "rgba16f": 10, "rg32f": 16, "b10g11r11": 26, "rg16f": 34, "e5b9g9r9": 67,
                "bc6h": 95}
D3DFMT_LEGACY = {"rgba16f": 113, "rgba32f": 116}
HEADERS = ("dx10", "legacy")

_DDSD_CAPS, _DDSD_HEIGHT, _DDSD_WIDTH, _DDSD_PITCH = 0x1, 0x2, 0x4, 0x8
_DDSD_PIXELFORMAT, _DDSD_MIPMAPCOUNT, _DDSD_LINEARSIZE = 0x1000, 0x20000, 0x80000
_DDPF_FOURCC = 0x4
_DDSCAPS_COMPLEX, _DDSCAPS_TEXTURE, _DDSCAPS_MIPMAP = 0x8, 0x1000, 0x400000
_DDSCAPS2_CUBEMAP_ALLFACES = 0x200 | 0xFC00  # CUBEMAP | +X -X +Y -Y +Z -Z
_D3D10_RESOURCE_DIMENSION_TEXTURE2D = 3
_D3D10_RESOURCE_DIMENSION_TEXTURE3D = 4
_DDSD_DEPTH = 0x800000
_DDSCAPS2_VOLUME = 0x200000
_D3D11_RESOURCE_MISC_TEXTURECUBE = 0x4


def dds_bytes(levels, *, kind="cube", fmt="rgba16f", header="dx10", overrange="error", where=None,
              bc6h_profile=None):
    """Build a DDS file in memory. `levels`: largest first; cube (6, N, N, C), 2d (H, W, C); 3d
    (dwDepth D, caps2 VOLUME, DX10 TEXTURE3D) and 2d_array (DX10 arraySize D) one level (D, H, W, C).
    `bc6h_profile`: the BC6H encoder's quality for fmt "bc6h" (bake.writers.bc6h.PROFILES)."""
    if fmt not in DXGI_FORMATS:
        raise FormatError(where, f"DDS writer has no DXGI format for {fmt!r} (expected one of {', '.join(DXGI_FORMATS)})")
    if header not in HEADERS:
        raise FormatError(where, f"unknown DDS header {header!r} (expected one of {', '.join(HEADERS)})")
    if header == "legacy" and fmt not in D3DFMT_LEGACY:
        raise FormatError(where, f"the legacy DDS header has no FourCC for {fmt} (expected rgba16f or rgba32f, or header='dx10')")
    if kind in VOLUME_KINDS:  # one level (D, H, W, C): a 3D texture or a 2D array, row-major
        if kind == "2d_array" and header == "legacy":
            raise FormatError(where, "a 2d_array texture needs the DX10 header (expected header='dx10')")
        levels, n_slices = volume_level(levels, kind, fmt, where)
    else:
        levels = check_levels(levels, kind, where)
        n_slices = 1
    tf = get_format(fmt)
    n = len(levels)
    h0, w0 = levels[0].shape[-3], levels[0].shape[-2]

    flags = _DDSD_CAPS | _DDSD_HEIGHT | _DDSD_WIDTH | _DDSD_PIXELFORMAT
    if tf.block > 1:
        flags |= _DDSD_LINEARSIZE
        pitch_or_linear_size = level_bytes(tf, h0, w0)  # bytes of the top level (one face)
    else:
        flags |= _DDSD_PITCH
        pitch_or_linear_size = w0 * tf.texel_bytes
    caps = _DDSCAPS_TEXTURE
    if n > 1:
        flags |= _DDSD_MIPMAPCOUNT
        caps |= _DDSCAPS_COMPLEX | _DDSCAPS_MIPMAP
    caps2 = 0
    if kind == "3d":
        flags |= _DDSD_DEPTH
        caps |= _DDSCAPS_COMPLEX
        caps2 = _DDSCAPS2_VOLUME
    if kind == "cube":
        caps |= _DDSCAPS_COMPLEX
        caps2 = _DDSCAPS2_CUBEMAP_ALLFACES
    fourcc = struct.unpack("<I", b"DX10")[0] if header == "dx10" else D3DFMT_LEGACY[fmt]
    pixel_format = struct.pack("<8I", 32, _DDPF_FOURCC, fourcc, 0, 0, 0, 0, 0)
    head = struct.pack("<7I", 124, flags, h0, w0, pitch_or_linear_size, n_slices if kind == "3d" else 0,
                       n if n > 1 else 0)
    head += b"\0" * (11 * 4) + pixel_format + struct.pack("<5I", caps, caps2, 0, 0, 0)
    assert len(head) == 124
    out = bytearray(b"DDS " + head)
    if header == "dx10":
        misc = _D3D11_RESOURCE_MISC_TEXTURECUBE if kind == "cube" else 0
        dim = _D3D10_RESOURCE_DIMENSION_TEXTURE3D if kind == "3d" else _D3D10_RESOURCE_DIMENSION_TEXTURE2D
        out += struct.pack("<5I", DXGI_FORMATS[fmt], dim, misc, n_slices if kind == "2d_array" else 1, 0)

    packed = pack_levels(levels, fmt, overrange=overrange, where=where,  # per level: faces in order
                         bc6h_profile=bc6h_profile)
    if kind == "cube":
        for f in range(6):  # face-major: every mip of face f, then face f + 1
            for lv, raw in zip(levels, packed):
                face_bytes = len(raw) // 6
                out += raw[f * face_bytes:(f + 1) * face_bytes]
    else:
        for raw in packed:
            out += raw
    return bytes(out)


def write_dds(path, levels, *, kind="cube", fmt="rgba16f", header="dx10", overrange="error", bc6h_profile=None):
    """Write a DDS file atomically; returns the list of paths written."""
    from bake.fileio import write_output

    write_output(path, dds_bytes(levels, kind=kind, fmt=fmt, header=header, overrange=overrange, where=path,
                                 bc6h_profile=bc6h_profile))
    return [path]
