"""DDS writer tests against a reader written here from Microsoft's DDS_HEADER / DDS_HEADER_DXT10
documentation (face-major data, mips inside each face). Texels decode with test_packing's
spec-text decoders. OpenImageIO 3.2 reads no float DXGI format, so there is no OIIO round trip."""

import struct

import numpy as np
import pytest

from bake.cli.commands.pattern import pattern_levels
from bake.errors import FormatError
from bake.writers.dds import dds_bytes, write_dds
from bake.writers.texture import write_texture
from tests.writers.test_packing import decode_b10g11r11, decode_e5b9g9r9, decode_half

# DXGI / D3DFMT -> (texel bytes, channels, decoder)
DXGI = {
    10: (8, 4, lambda b: decode_half(np.frombuffer(b, "<u2")).reshape(-1, 4)),
    2: (16, 4, lambda b: np.frombuffer(b, "<f4").reshape(-1, 4).astype(np.float64)),
    34: (4, 2, lambda b: decode_half(np.frombuffer(b, "<u2")).reshape(-1, 2)),
    16: (8, 2, lambda b: np.frombuffer(b, "<f4").reshape(-1, 2).astype(np.float64)),
    26: (4, 3, lambda b: decode_b10g11r11(np.frombuffer(b, "<u4"))),
    67: (4, 3, lambda b: decode_e5b9g9r9(np.frombuffer(b, "<u4"))),
}
LEGACY = {113: 10, 116: 2}
FMT_DXGI = {"rgba16f": 10, "rgba32f": 2, "rg16f": 34, "rg32f": 16, "b10g11r11": 26, "e5b9g9r9": 67}


def read_dds(data):
    assert data[:4] == b"DDS "
    size, flags, h, w, pitch, depth, mips = struct.unpack_from("<7I", data, 4)
    assert size == 124
    pf_size, pf_flags, fourcc = struct.unpack_from("<3I", data, 76)
    caps, caps2 = struct.unpack_from("<2I", data, 108)
    assert pf_size == 32 and pf_flags & 0x4  # DDPF_FOURCC
    assert flags & 0x1007 == 0x1007  # CAPS | HEIGHT | WIDTH | PIXELFORMAT
    cube = bool(caps2 & 0x200)
    off = 128
    dx10 = None
    if fourcc == struct.unpack("<I", b"DX10")[0]:
        dx10 = struct.unpack_from("<5I", data, 128)
        off = 148
        dxgi = dx10[0]
        assert dx10[1] == 3 and dx10[3] == 1, "TEXTURE2D, arraySize = number of cubes"
        assert bool(dx10[2] & 0x4) == cube
    else:
        dxgi = LEGACY[fourcc]
    tb, nch, decode = DXGI[dxgi]
    assert flags & 0x8 and pitch == w * tb
    nmips = mips if flags & 0x20000 else 1
    if nmips > 1:
        assert caps & 0x400008 == 0x400008  # COMPLEX | MIPMAP
    if cube:
        assert caps2 & 0xFE00 == 0xFE00 and caps & 0x8
    faces = 6 if cube else 1
    out = [np.zeros((faces, max(1, h >> m), max(1, w >> m), nch)) for m in range(nmips)]
    for f in range(faces):  # face-major
        for m in range(nmips):
            mh, mw = max(1, h >> m), max(1, w >> m)
            n = mh * mw * tb
            out[m][f] = decode(data[off:off + n]).reshape(mh, mw, nch)
            off += n
    assert off == len(data), "data length = faces x full chain, no padding"
    return dict(dxgi=dxgi, dx10=dx10 is not None, cube=cube, w=w, h=h), [lv if cube else lv[0] for lv in out]


@pytest.mark.parametrize("fmt", list(FMT_DXGI))
def test_pattern_cube_every_format(tmp_path, fmt):
    nch = DXGI[FMT_DXGI[fmt]][1]
    out = tmp_path / "p.dds"
    write_dds(out, pattern_levels(16, nch), fmt=fmt)
    head, levels = read_dds(out.read_bytes())
    assert head["dxgi"] == FMT_DXGI[fmt] and head["cube"] and len(levels) == 5
    for m, lv in enumerate(levels):
        for f in range(6):
            assert np.all(lv[f, ..., 0] == f + 1) and np.all(lv[f, ..., 1] == m + 0.5), (fmt, m, f)


@pytest.mark.parametrize("fmt,fourcc", [("rgba16f", 113), ("rgba32f", 116)])
def test_legacy_header(fmt, fourcc):
    data = dds_bytes(pattern_levels(8), fmt=fmt, header="legacy")
    assert struct.unpack_from("<I", data, 84)[0] == fourcc and len(data) == 128 + 6 * 8 * sum(
        (8 >> m) ** 2 for m in range(4)) * (2 if fmt == "rgba32f" else 1)
    head, levels = read_dds(data)
    assert not head["dx10"] and levels[3][5, 0, 0, 0] == 6 and levels[3][5, 0, 0, 1] == 3.5


def test_legacy_header_only_for_rgba_float():
    with pytest.raises(FormatError, match="legacy DDS header has no FourCC"):
        dds_bytes(pattern_levels(4, 3), fmt="b10g11r11", header="legacy")


def test_2d_round_trip_values():
    rng = np.random.default_rng(5)
    lut = rng.uniform(0, 1, (16, 32, 2)).astype(np.float32)
    chain = [lut, lut[::2, ::2]]
    head, levels = read_dds(dds_bytes(chain, kind="2d", fmt="rg32f"))
    assert not head["cube"] and (head["w"], head["h"]) == (32, 16)
    assert np.array_equal(levels[0], lut) and np.array_equal(levels[1], lut[::2, ::2])


def test_single_level_has_no_mipmap_flags():
    data = dds_bytes([np.ones((6, 4, 4, 4), np.float32)])
    flags, = struct.unpack_from("<I", data, 8)
    assert not flags & 0x20000
    read_dds(data)


def test_write_texture_dds(tmp_path):
    out = tmp_path / "c.dds"
    write_texture(out, pattern_levels(4), fmt="rgba16f", dds_header="legacy", metadata={"bake.sh": "x"})
    assert not read_dds(out.read_bytes())[0]["dx10"]
    with pytest.raises(FormatError, match="KTX2 feature"):
        write_texture(out, pattern_levels(4), supercompress="zstd")


def test_negative_in_unsigned_format_is_an_error_and_no_file(tmp_path):
    src = pattern_levels(4, 3)
    src[1][0, 0, 0, 2] = -0.5
    with pytest.raises(FormatError, match="below 0"):
        write_dds(tmp_path / "n.dds", src, fmt="e5b9g9r9")
    assert list(tmp_path.iterdir()) == []
