"""BC6H (bake/writers/bc6h.py) and its containers: KTX2 vkFormat 143, DDS DXGI 95.

Decoding is never bake's: OpenImageIO's DDS reader decodes the blocks, either from bake's DDS
files directly (2D levels, and mip 0 of a cube: OpenImageIO 3.2 mis-sizes cube mips >= 1) or
through bc6h.decode_image, which wraps one image's blocks in a minimal DDS (itself checked here
against OpenImageIO reading bake's own file). The KTX2 and DDS files are walked with the level
index / header parsers below, written from the specifications (KTX 2.0 sec. 3; Microsoft
"DDS_HEADER", "DDS_HEADER_DXT10"), not with bake's writer code. The shared validators
(tests/writers/test_validators.py) add the Rust image_dds decoder and the KTX2 structure readers.

Tolerances:
  * a constant 4x4 block decodes within one binary16 ulp of its value (measured over 800 random
    constant blocks of [2^-14, 65504], every profile: at most one ulp, a relative 2^-10, 0.0014
    stops). Edge padding makes the 1x1 and 2x2 levels constant blocks, and the pattern cube is
    constant per face, so those are held to it too.
  * smooth or sun-lit images: each profile's stated log2-RMSE bound (BOUNDS, with its reasons).
"""

import logging
import math
import struct

import numpy as np
import pytest

from bake.cli.commands.pattern import pattern_levels
from bake.errors import ConfigError, FormatError
from bake.writers import bc6h
from bake.writers.packing import FORMATS, pack_levels, pack_texels
from bake.writers.texture import write_texture

ULP_STOPS = math.log2(1 + 2.0**-10)  # one binary16 ulp at the bottom of a binade, the largest relative step


# ------------------------------------------------------------------------------ test images
def sky_image(h=64, w=64, sun=True):
    """A smooth sky: 6 stops from top to bottom (0.375 stop per block row), a +-30% ripple
    across, a blue tint; `sun`: a 3.5-texel disk of 3e4 with a one-texel soft edge at (40, 20)."""
    v, u = (np.mgrid[0:h, 0:w] + 0.5) / np.array([h, w])[:, None, None]
    L = (np.exp2(4.0 - 6.0 * v) * (1.0 + 0.3 * np.sin(4 * np.pi * u)))[..., None] * np.array([0.6, 0.8, 1.0])
    if sun:
        cover = np.clip(3.5 - np.hypot(u * w - 40.0, v * h - 20.0), 0.0, 1.0)[..., None]
        L = L * (1 - cover) + 3.0e4 * cover
    return L.astype(np.float32)


def smooth(h, w):
    """A crop of the 64x64 smooth sky: any size, with the blocks' spans of the 64x64 image."""
    return np.ascontiguousarray(sky_image(sun=False)[:h, :w])


# Stated bounds of the log2 RMSE (stops) per profile, for sky_image (64x64).
#
# Smooth sky. A block spans S ~ 0.4 stops (0.375 down, the ripple across). The 1-partition modes
# interpolate 16 values (4-bit indices) between two endpoints, linearly in the half's bit pattern,
# which has 1024 codes per stop to within a factor 1.44: the index step is ~S/15, an RMS of
# S/(15 sqrt 12) = 0.0077 stops; the endpoints of mode 13 (12-bit base, 8-bit delta: the mode
# that holds a span up to 2 stops) round to 16 codes, an RMS of 16/1024/sqrt(12) = 0.0045, with
# the curvature of log2 inside a binade on top. Together ~0.009-0.010 stops; measured 0.0128
# (fast), 0.0117 (basic), 0.0116 (slow, best). Bound: 0.016 for fast, 0.015 for the others,
# ~25% over the measurement for encoder builds on other instruction sets (ISPC picks SSE / AVX
# paths at run time).
#
# With the sun. The ~8 blocks on the disk's rim hold sky (~4-16) and sun (3e4) texels, 11 stops
# in one block: the line through two endpoints cannot hold the rim's intermediate values, and
# those texels are off by up to 0.24 stops (basic) / 0.43 (fast), which takes the RMSE to
# 0.0155 (basic .. best) and 0.0235 (fast). Bound 0.020 / 0.030, again ~25% over.
BOUNDS = {False: {"fast": 0.016, "basic": 0.015, "slow": 0.015, "best": 0.015},
          True: {"fast": 0.030, "basic": 0.020, "slow": 0.020, "best": 0.020}}

# The worst texel of the smooth sky, any profile: half an index step (S/30 ~ 0.013 stops) plus
# half an endpoint step (8 codes, ~0.011), each up to 1.44x in stops inside a binade: ~0.035;
# measured 0.050 (fast), 0.055 (basic), 0.052 (slow, best). Bound 0.08. A crop of a few blocks
# is held to this, not to the RMSE bound: the RMSE of a handful of blocks is a small sample.
SMOOTH_TEXEL_MAX = 0.08


def worst_stops(decoded, reference):
    d = np.maximum(np.asarray(decoded, np.float64), 2.0**-14)
    r = np.maximum(np.asarray(reference, np.float64), 2.0**-14)
    return float(np.max(np.abs(np.log2(d / r))))


def half_ulps(decoded, expected):
    """|difference| in binary16 ulps (non-negative halves: the bit pattern is monotonic in value)."""
    a = np.asarray(decoded, np.float32).astype(np.float16).view(np.uint16).astype(np.int64)
    b = np.asarray(expected, np.float32).astype(np.float16).view(np.uint16).astype(np.int64)
    return np.abs(a - b)


def oiio_read_all_mips(path):
    """Every MIP level of subimage 0 of `path`, (h, w, 3) float32, read by OpenImageIO."""
    import OpenImageIO as oiio

    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    out, m = [], 0
    while inp.seek_subimage(0, m):
        out.append(np.asarray(inp.read_image(0, m, 0, 3, oiio.FLOAT), np.float32))
        m += 1
    inp.close()
    return out


# ------------------------------------------------------------------------------ container walkers
def ktx2_walk(data):
    """(header dict, DFD words (uint32), [level bytes, largest first]) from the KTX 2.0 layout:
    identifier (12), 9 uint32 header fields, the index (dfd/kvd offsets and lengths, sgd as
    uint64), then 3 uint64 per level (byteOffset, byteLength, uncompressedByteLength)."""
    assert data[:12] == bytes([0xAB, 0x4B, 0x54, 0x58, 0x20, 0x32, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A])
    names = ("vk", "type_size", "w", "h", "depth", "layers", "faces", "levels", "sc")
    head = dict(zip(names, struct.unpack_from("<9I", data, 12)))
    dfd_off, dfd_len = struct.unpack_from("<II", data, 48)
    dfd = np.frombuffer(data[dfd_off:dfd_off + dfd_len], "<u4")
    levels = []
    for i in range(head["levels"]):
        off, n, ulen = struct.unpack_from("<QQQ", data, 80 + 24 * i)
        raw = data[off:off + n]
        if head["sc"] == 2:
            import zstandard

            raw = zstandard.ZstdDecompressor().decompress(raw, max_output_size=ulen)
        assert len(raw) == ulen
        levels.append((off, raw))
    return head, dfd, levels


def dds_walk(data):
    """(header dict, {(face, mip): bytes}) of a DX10 BC6H DDS: 'DDS ', DDS_HEADER (124 bytes),
    DDS_HEADER_DXT10 (20), then face-major data (every mip of face 0, then face 1, ...)."""
    assert data[:4] == b"DDS "
    size, flags, h, w, linear, depth, mips = struct.unpack_from("<7I", data, 4)
    fourcc = data[84:88]
    caps, caps2 = struct.unpack_from("<II", data, 108)
    dxgi, dim, misc, array, _ = struct.unpack_from("<5I", data, 128)
    head = dict(size=size, flags=flags, h=h, w=w, linear=linear, mips=max(1, mips), fourcc=fourcc, caps=caps,
                caps2=caps2, dxgi=dxgi, dim=dim, misc=misc, array=array)
    faces = 6 if caps2 & 0x200 else 1
    pos, out = 148, {}
    for f in range(faces):
        for m in range(head["mips"]):
            n = bc6h.image_bytes(max(1, h >> m), max(1, w >> m))
            out[f, m] = data[pos:pos + n]
            pos += n
    assert pos == len(data), "data length is not faces x the chain's block sizes"
    return head, out


def decode_faces(level_bytes, faces, h, w):
    per = bc6h.image_bytes(h, w)
    assert len(level_bytes) == faces * per
    return [bc6h.decode_image(level_bytes[f * per:(f + 1) * per], h, w) for f in range(faces)]


# ------------------------------------------------------------------------------ the encoder
def block_colours(by, bx, seed):
    rng = np.random.default_rng(seed)
    return np.exp2(rng.uniform(-14.0, 15.99, (by, bx, 3))).astype(np.float16).astype(np.float32)


def test_encoder_takes_half_rgba_with_stride_width_times_8():
    # The pin: ispc_texcomp's stub says 8-bit RGBA; BC6H reads binary16 RGBA, 8 bytes a texel,
    # rows width x 8 bytes apart. Blocks of distinct constant colours come back (within one ulp)
    # only when the surface is given that way; read as the stub says (stride width x 4) they do not.
    import ispc_texcomp

    colours = block_colours(3, 2, seed=1)  # a 12 x 8 image: 3 block rows, 2 block columns
    img = np.repeat(np.repeat(colours, 4, axis=0), 4, axis=1)
    h, w = img.shape[:2]
    rgba = np.ones((h, w, 4), np.float16)
    rgba[..., :3] = img
    settings = ispc_texcomp.BC6HEncSettings.from_profile("basic")
    surface = ispc_texcomp.RGBASurface(rgba.tobytes(), w, h, w * 8)
    assert (surface.width, surface.height, surface.stride) == (w, h, w * 8)
    blocks = ispc_texcomp.compress_blocks_bc6h(surface, settings)
    assert len(blocks) == (h // 4) * (w // 4) * 16
    assert half_ulps(bc6h.decode_image(blocks, h, w), img).max() <= 1
    assert bc6h.encode_image(img, "basic") == blocks  # bake's call is that call

    eight_bit = ispc_texcomp.compress_blocks_bc6h(ispc_texcomp.RGBASurface(rgba.tobytes(), w, h, w * 4), settings)
    assert half_ulps(bc6h.decode_image(eight_bit, h, w), img).max() > 100


@pytest.mark.parametrize("profile", list(bc6h.PROFILES))
def test_constant_blocks_decode_within_one_half_ulp(profile):
    colours = block_colours(10, 20, seed=2)  # 200 blocks over the whole positive half range
    img = np.repeat(np.repeat(colours, 4, axis=0), 4, axis=1)
    dec = bc6h.decode_image(bc6h.encode_image(img, profile), *img.shape[:2])
    ulps = half_ulps(dec, img)
    assert ulps.max() <= 1, (profile, np.argwhere(ulps > 1)[:5])
    assert worst_stops(dec, img) <= ULP_STOPS  # the same, in stops (normal halves only here)


def test_the_largest_value_and_zero():
    img = np.zeros((4, 8, 3), np.float32)
    img[:, 4:] = bc6h.UF16_MAX
    dec = bc6h.decode_image(bc6h.encode_image(img), 4, 8)
    assert half_ulps(dec, img).max() <= 1 and dec.max() <= bc6h.UF16_MAX


def test_negative_zero_is_stored_as_zero():
    # the encoder reads 0x8000 (-0.0) as a large unsigned code: measured, it decoded as 65504
    img = np.full((4, 4, 3), 0.5, np.float32)
    img[0, 0] = -0.0
    dec = bc6h.decode_image(bc6h.encode_image(img), 4, 4)
    assert dec[0, 0].tolist() == [0.0, 0.0, 0.0] and dec.max() < 0.51


@pytest.mark.parametrize("sun", [False, True], ids=["smooth", "sun"])
@pytest.mark.parametrize("profile", list(bc6h.PROFILES))
def test_error_within_the_profile_bound(profile, sun):
    x = sky_image(sun=sun)
    dec = bc6h.decode_image(bc6h.encode_image(x, profile), *x.shape[:2])
    err = bc6h.stops_error(dec, x)
    half_err = bc6h.stops_error(x.astype(np.float16), x)
    assert half_err < err <= BOUNDS[sun][profile], (profile, sun, err, half_err)
    if not sun:
        assert worst_stops(dec, x) <= SMOOTH_TEXEL_MAX


@pytest.mark.parametrize("sun", [False, True], ids=["smooth", "sun"])
def test_slower_profiles_are_no_worse(sun):
    # not promised by the format, measured: each profile searches a superset of the one before
    x = sky_image(sun=sun)
    err = {p: bc6h.stops_error(bc6h.decode_image(bc6h.encode_image(x, p), 64, 64), x) for p in bc6h.PROFILES}
    assert err["best"] <= err["slow"] <= err["basic"] <= err["fast"], err


def test_metrics_closed_forms():
    x = np.random.default_rng(3).uniform(0.1, 100.0, (8, 8, 3))
    assert bc6h.stops_error(2.0 * x, x) == pytest.approx(1.0, abs=1e-12)
    assert bc6h.stops_error(x, x) == 0.0
    assert bc6h.relative_rmse(1.1 * x, x) == pytest.approx(0.1, rel=1e-12)
    # the floor: values below 2^-14 compare as 2^-14 (binary16's absolute-precision range)
    assert bc6h.stops_error(np.full(3, 1e-9), np.full(3, 2.0**-20)) == 0.0


# ------------------------------------------------------------------------------ padding
@pytest.mark.parametrize("h,w", [(1, 1), (2, 2), (1, 2), (3, 5), (6, 6), (5, 9), (4, 4)])
def test_small_and_odd_sizes_take_whole_blocks(h, w):
    x = smooth(h, w)
    blocks = bc6h.encode_image(x)
    assert len(blocks) == -(-h // 4) * -(-w // 4) * 16 == bc6h.image_bytes(h, w)
    # the padding is the edge texels repeated: the same blocks as the padded image's own
    padded = np.pad(x, ((0, -h % 4), (0, -w % 4), (0, 0)), mode="edge")
    assert bc6h.encode_image(padded) == blocks
    assert worst_stops(bc6h.decode_image(blocks, h, w), x) <= SMOOTH_TEXEL_MAX


@pytest.mark.parametrize("h,w", [(1, 1), (2, 2), (2, 1)])
def test_tiny_levels_are_constant_blocks(h, w):
    # a 2x2 level of one colour, padded by repeating its edge, is a constant 4x4 block
    x = np.broadcast_to(np.array([3.25, 0.125, 700.0], np.float32), (h, w, 3))
    dec = bc6h.decode_image(bc6h.encode_image(x, "fast"), h, w)
    assert half_ulps(dec, x).max() <= 1


def test_dds_2d_chain_of_odd_sizes_read_by_openimageio(tmp_path):
    # 20x12 -> 10x6 -> 5x3 -> 2x1 -> 1x1: every level stores whole blocks; OpenImageIO reads
    # bake's file itself, every MIP level, and agrees with decode_image texel for texel
    shapes = [(12, 20), (6, 10), (3, 5), (1, 2), (1, 1)]
    levels = [smooth(h, w) * np.float32(1 + m) for m, (h, w) in enumerate(shapes)]  # each level its own
    out = tmp_path / "odd.dds"
    write_texture(out, levels, kind="2d", fmt="bc6h")
    data = out.read_bytes()
    head, images = dds_walk(data)
    assert head["dxgi"] == 95 and head["mips"] == 5 and head["flags"] & 0x80000 and not head["flags"] & 0x8
    assert head["linear"] == bc6h.image_bytes(12, 20) == 3 * 5 * 16
    read = oiio_read_all_mips(out)
    assert [r.shape[:2] for r in read] == [lv.shape[:2] for lv in levels]
    for m, (lv, r) in enumerate(zip(levels, read)):
        assert np.array_equal(r, bc6h.decode_image(images[0, m], *lv.shape[:2])), m
        assert worst_stops(r, lv) <= SMOOTH_TEXEL_MAX, m


# ------------------------------------------------------------------------------ containers
def test_ktx2_header_and_dfd_of_bc6h():
    head, dfd, levels = ktx2_walk(write_bytes_ktx2(pattern_levels(8, 3)))
    assert head["vk"] == 143 and head["type_size"] == 1 and head["faces"] == 6 and head["levels"] == 4
    # KDF 1.3 basic block: dfdTotalSize, vendor/type, version | size, model primaries transfer flags,
    # texelBlockDimension0..3, bytesPlane0..7, then one sample of 4 words
    assert dfd[0] == 4 + 24 + 16 and dfd[1] == 0 and dfd[2] == 2 | (40 << 16)
    assert tuple(dfd[3].tobytes()) == (133, 1, 1, 0)  # KHR_DF_MODEL_BC6H, BT.709, linear, straight alpha
    assert tuple(dfd[4].tobytes()) == (3, 3, 0, 0)  # 4x4x1x1 texel block
    assert tuple(dfd[5].tobytes()) == (16, 0, 0, 0) and dfd[6] == 0  # bytesPlane0 = one block
    offset, length, ctype = struct.unpack("<HBB", dfd[7].tobytes())
    assert (offset, length, ctype) == (0, 127, 0x80)  # 128 bits, BC6H_COLOR | FLOAT, not SIGNED
    assert dfd[8] == 0 and dfd[9] == 0 and dfd[10] == 0x3F800000  # positions 0; lower 0, upper 1.0f
    for i, (off, raw) in enumerate(levels):
        n = max(1, 8 >> i)
        assert len(raw) == 6 * bc6h.image_bytes(n, n) and off % 16 == 0  # lcm(16, 4) alignment


def write_bytes_ktx2(levels, **kw):
    from bake.writers.ktx2 import ktx2_bytes

    return ktx2_bytes(levels, fmt="bc6h", **kw)


@pytest.mark.parametrize("container", ["ktx2", "ktx2-zstd", "dds"])
def test_pattern_cube_decodes_face_and_mip(tmp_path, container):
    levels = pattern_levels(16, 3)  # R = face + 1, G = mip + 0.5, B = 0: constant per face
    out = tmp_path / f"p.{container.split('-')[0]}"
    write_texture(out, levels, fmt="bc6h", supercompress="zstd" if container.endswith("zstd") else None)
    data = out.read_bytes()
    if container.startswith("ktx2"):
        head, _, lv = ktx2_walk(data)
        faces = {(f, m): img for m, (_, raw) in enumerate(lv)
                 for f, img in enumerate(decode_faces(raw, 6, 16 >> m, 16 >> m))}
    else:
        head, images = dds_walk(data)
        assert head["caps2"] == 0xFE00 and head["misc"] == 0x4 and head["array"] == 1 and head["dim"] == 3
        faces = {(f, m): bc6h.decode_image(images[f, m], 16 >> m, 16 >> m) for f, m in images}
    assert sorted(faces) == [(f, m) for f in range(6) for m in range(5)]
    for (f, m), img in faces.items():
        expect = np.broadcast_to(np.array([f + 1, m + 0.5, 0.0], np.float32), img.shape)
        assert half_ulps(img, expect).max() <= 1, (container, f, m, img[0, 0])


def test_dds_cube_mip0_read_by_openimageio(tmp_path):
    # OpenImageIO opens bake's cube itself (faces stacked +X,-X,+Y,-Y,+Z,-Z in one 16 x 96 strip)
    out = tmp_path / "p.dds"
    write_texture(out, pattern_levels(16, 3), fmt="bc6h")
    strip = oiio_read_all_mips(out)[0]
    assert strip.shape == (96, 16, 3)
    for f in range(6):
        face = strip[16 * f:16 * (f + 1)]
        assert half_ulps(face[..., 0], np.full((16, 16), f + 1.0)).max() <= 1
        assert half_ulps(face[..., 1], np.full((16, 16), 0.5)).max() <= 1


def test_bc6h_is_an_eighth_of_rgba16f():
    from bake.writers.ktx2 import ktx2_bytes

    levels = pattern_levels(64, 3)
    raw16 = sum(len(r) for r in pack_levels(levels, "rgba16f"))
    raw6 = sum(len(r) for r in pack_levels(levels, "bc6h"))
    # 8 bytes a texel against 16 bytes a 4x4 block: 1/8, plus the 2x2 and 1x1 levels' whole blocks
    assert raw6 == 6 * 16 * sum(max(1, (64 >> m) // 4) ** 2 for m in range(7))
    assert raw6 / raw16 == pytest.approx(1 / 8, rel=0.01)
    assert len(ktx2_bytes(levels, fmt="bc6h")) < len(ktx2_bytes(levels, fmt="rgba16f")) / 7


# ------------------------------------------------------------------------------ range policy
@pytest.mark.parametrize("value,what", [(-1.0, "1 values below 0"), (65505.0, "1 values above the maximum 65504"),
                                        (np.inf, "1 values above the maximum 65504"), (np.nan, "1 NaN")])
@pytest.mark.parametrize("ext", [".ktx2", ".dds"])
def test_values_bc6h_cannot_hold_are_one_clean_error(tmp_path, caplog, value, what, ext):
    levels = [lv.copy() for lv in pattern_levels(8, 3)]
    levels[2][4, 1, 0, 1] = value
    out = tmp_path / f"bad{ext}"
    with pytest.raises(FormatError) as e:
        write_texture(out, levels, fmt="bc6h")
    msg = str(e.value)
    assert what in msg and "bc6h" in msg and "\n" not in msg and str(out) in msg, msg
    assert list(tmp_path.iterdir()) == []
    if np.isnan(value):
        with pytest.raises(FormatError, match="1 NaN"):
            write_texture(out, levels, fmt="bc6h", overrange="clamp")
        return
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="bake.writers"):
        write_texture(out, levels, fmt="bc6h", overrange="clamp")
    logged = [r.getMessage() for r in caplog.records if "clamped" in r.getMessage()]
    assert len(logged) == 1 and logged[0].startswith(f"{out}: clamped {what}") and logged[0].endswith("bc6h"), logged
    data = out.read_bytes()
    if ext == ".dds":
        _, images = dds_walk(data)
        texel = bc6h.decode_image(images[4, 2], 2, 2)[1, 0, 1]
    else:
        _, _, lv = ktx2_walk(data)
        texel = decode_faces(lv[2][1], 6, 2, 2)[4][1, 0, 1]
    # the clamped texel, not its neighbours' 2.5: near 0, or near 65504 (the rim of a block
    # spanning 15 stops, as the sun's rim in BOUNDS: within 0.25 stops)
    assert (0.0 <= texel <= 2.0**-13) if value < 0 else (65504.0 * 2**-0.25 <= texel <= 65504.0), texel


def test_cli_refuses_irradiance_above_the_bc6h_range_in_one_line(tmp_path, capsys):
    # E = pi L = 94248 for a uniform L = 30000: above 65504. (The default cache: a fresh one
    # would recompile the warp kernels, ~10 s.)
    from bake.cli import main

    out = tmp_path / "w" / "irr.ktx2"
    out.parent.mkdir()
    argv = ["irradiance", "procedural:uniform:value=30000", str(out), "--basis", "cube", "--size", "4",
            "--format", "bc6h"]
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 1 and len(err) == 1, err
    assert err[0].startswith(f"error: {out}: 288 values above the maximum 65504 in bc6h"), err[0]
    assert list(out.parent.iterdir()) == []
    with pytest.raises(SystemExit) as e:
        main(argv + ["--overrange", "clamp"])
    assert e.value.code == 0
    _, _, lv = ktx2_walk(out.read_bytes())
    assert all(half_ulps(img, np.full_like(img, 65504.0)).max() <= 1 for img in decode_faces(lv[0][1], 6, 4, 4))


# ------------------------------------------------------------------------------ determinism
def test_bytes_do_not_depend_on_threads_or_bands():
    rng = np.random.default_rng(5)
    levels = [np.exp2(rng.normal(0, 3, (6, n, n, 3))).astype(np.float32) for n in (32, 16, 8, 4, 2, 1)]
    one = bc6h.encode_levels(levels, "fast", threads=1)
    assert bc6h.encode_levels(levels, "fast", threads=4) == one
    faces = [f for lv in levels for f in lv]
    per_block_row = bc6h.encode_images(faces, "fast", threads=3, band_blocks=1)  # one block row a call
    assert b"".join(per_block_row) == b"".join(one)
    assert write_bytes_ktx2(levels) == write_bytes_ktx2(levels)


# ------------------------------------------------------------------------------ options
def test_profile_goes_with_bc6h_only(tmp_path):
    from bake.cli.commands._output import check_bc6h

    lv = pattern_levels(4, 3)
    with pytest.raises(FormatError, match="applies to the bc6h format, not rgba16f"):
        write_texture(tmp_path / "a.ktx2", lv, fmt="rgba16f", bc6h_profile="fast")
    with pytest.raises(FormatError, match="unknown BC6H profile 'ultra'"):
        write_texture(tmp_path / "a.dds", lv, fmt="bc6h", bc6h_profile="ultra")
    with pytest.raises(FormatError, match="OpenEXR holds half or float"):
        write_texture(tmp_path / "a.exr", lv, fmt="bc6h")
    with pytest.raises(FormatError, match="legacy DDS header has no FourCC for bc6h"):
        write_texture(tmp_path / "a.dds", lv, fmt="bc6h", dds_header="legacy")
    with pytest.raises(FormatError, match="whole"):
        pack_texels(np.ones((16, 3)), "bc6h")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ConfigError, match="expected --format bc6h with it"):
        check_bc6h("rgba16f", "best")
    with pytest.raises(ConfigError, match="expected OUT .ktx2 or .dds"):
        check_bc6h("bc6h", None, "x.exr")
    check_bc6h("bc6h", "best", "x.dds")
    assert bc6h.PROFILES == {"fast": "veryfast", "basic": "basic", "slow": "slow", "best": "veryslow"}
    assert FORMATS["bc6h"].lo == (0.0,) * 3 and FORMATS["bc6h"].hi == (65504.0,) * 3


@pytest.mark.parametrize("profile", list(bc6h.PROFILES))
def test_profile_reaches_the_encoder(tmp_path, profile):
    x = sky_image()[16:32, 32:48]  # the sun's disk in it
    write_texture(tmp_path / "p.dds", [x], kind="2d", fmt="bc6h", bc6h_profile=profile)
    _, images = dds_walk((tmp_path / "p.dds").read_bytes())
    assert images[0, 0] == bc6h.encode_image(x, profile)


# ------------------------------------------------------------------------------ products
def test_irradiance_map_in_bc6h(tmp_path):
    from bake.envmap import EnvMap
    from bake.products.irradiance import write as IW

    data = np.broadcast_to(np.arange(1, 7, dtype=np.float32)[:, None, None, None] * [1.0, 2.0, 0.5],
                           (6, 8, 8, 3)).copy()
    out = tmp_path / "irr.dds"
    IW.check_output(str(out), ["cube"], "bc6h", bc6h="slow")
    IW.write_map(str(out), "cube", EnvMap("cube", data), fmt="bc6h", bc6h="slow")
    _, images = dds_walk(out.read_bytes())
    for f in range(6):
        assert half_ulps(bc6h.decode_image(images[f, 0], 8, 8), data[f]).max() <= 1
    for bad in ("irr.exr", "irr.hdr", "irr.json"):
        with pytest.raises(ConfigError):
            IW.check_output(str(tmp_path / bad), ["cube"], "bc6h")
    with pytest.raises(ConfigError, match="--bc6h"):
        IW.check_output(str(out), ["cube"], "rgba16f", bc6h="fast")


def test_lightmap_layers_in_bc6h(tmp_path):
    from bake.scene import bases as B
    from bake.products.lightmap import write as W

    meta = {"conventions": {b.name: b.convention() for b in B.make(list(B.BASES))}}
    x = smooth(12, 20)
    written = W.write_lightmaps(tmp_path / "lm.ktx2", {"irradiance": [x]}, meta, fmt="bc6h", bc6h="fast")
    ktx = [p for p in written.paths if p.endswith(".ktx2")]
    assert len(ktx) == 1
    head, _, lv = ktx2_walk(open(ktx[0], "rb").read())
    assert head["vk"] == 143 and (head["w"], head["h"]) == (20, 12)
    dec = decode_faces(lv[0][1], 1, 12, 20)[0]
    assert dec.tobytes() == bc6h.decode_image(bc6h.encode_image(x, "fast"), 12, 20).tobytes()
    assert worst_stops(dec, x) <= SMOOTH_TEXEL_MAX
    signed = np.full((4, 4, 12), 0.5, np.float32)
    signed[..., 4] = -0.25  # an L1 coefficient: BC6H_UF16 has no sign
    with pytest.raises(FormatError, match="values below 0"):
        W.write_lightmaps(tmp_path / "sh.dds", {"sh_l1": [signed]}, meta, fmt="bc6h")
    with pytest.raises(ConfigError, match="KTX2 / DDS texture format"):
        W.write_lightmaps(tmp_path / "lm.exr", {"irradiance": [x]}, meta, fmt="bc6h")
    assert not list(tmp_path.glob("sh*")) and not list(tmp_path.glob("*.exr"))


def test_convert_writes_textures(tmp_path):
    from bake.products import get

    product = get("convert")
    cube = np.broadcast_to(np.arange(1, 7, dtype=np.float32)[:, None, None, None], (6, 8, 8, 3)).copy()
    meta = {"layout": "cube", "to": "cube", "size": 8}
    files = product.write(tmp_path / "bg.ktx2", {"data": cube}, meta, {"pixel_format": "bc6h", "bc6h": "best"})
    head, _, lv = ktx2_walk(open(files[0], "rb").read())
    assert head["vk"] == 143 and head["faces"] == 6
    for f, img in enumerate(decode_faces(lv[0][1], 6, 8, 8)):
        assert half_ulps(img, cube[f]).max() <= 1
    ll = smooth(16, 32)[None]
    files = product.write(tmp_path / "ll.dds", {"data": ll}, {"layout": "latlong", "to": "latlong", "size": 32},
                          {"pixel_format": "bc6h"})
    head, images = dds_walk(open(files[0], "rb").read())
    assert (head["w"], head["h"]) == (32, 16) and not head["caps2"]
    assert worst_stops(bc6h.decode_image(images[0, 0], 16, 32), ll[0]) <= SMOOTH_TEXEL_MAX
    with pytest.raises(ConfigError, match="not as hcross"):
        product.write(tmp_path / "x.ktx2", {"data": cube}, {"layout": "cube", "to": "hcross", "size": 8}, {})
    with pytest.raises(ConfigError, match="bc6h"):
        product.write(tmp_path / "x.exr", {"data": cube}, meta, {"bc6h": "fast"})
