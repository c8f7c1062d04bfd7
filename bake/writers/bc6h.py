"""BC6H (unsigned, UF16) block compression of float RGB texels, through Intel's ISPC texture
compressor (pip `ispc-texcomp`, MIT).

BC6H stores a 4x4 tile of RGB half-float texels in one 16-byte block (Microsoft, "BC6H Format":
two or four endpoints quantized to 6..16 bits of the half's 16-bit pattern, 3- or 4-bit indices
interpolating between them; no alpha). The unsigned variant (DXGI_FORMAT_BC6H_UF16,
VK_FORMAT_BC6H_UFLOAT_BLOCK) holds [0, 65504], the non-negative finite halves: its decoder maps a
16-bit endpoint to (e * 31) >> 6 <= 0x7BFF = 65504 (the "finish unquantize" step of the format).

What this module does, and what it leaves to its caller:

* The range policy is bake.writers.packing's (`pack_levels` applies fit_range with FORMATS["bc6h"]:
  lo 0, hi 65504; NaN, inf, negatives and > 65504 are an error unless clamped, logged). The
  encoder here only checks that nothing outside [0, 65504] reaches it.
* -0.0 becomes +0.0 before encoding: the encoder reads the half's bit pattern as an unsigned
  integer, so -0.0 (0x8000) would decode as 65504 (measured: a -0.0 texel came back as 65504).
* Padding: a level whose width or height is not a multiple of 4 -- including the 2x2 and 1x1
  levels of a mip chain -- still occupies whole 4x4 blocks, ceil(w/4) x ceil(h/4) of them (KTX 2.0
  sec. 3.10 / Vulkan "compressed texel block" size; DDS: "Programming Guide for DDS", pitch of
  block-compressed formats). The texels outside the image are the edge texels repeated: a
  decoder never shows them, and repeating the edge keeps them from pulling the block's
  endpoints away from the real texels (zeros would).
* The encoder takes RGBA binary16 texels, 8 bytes a texel, with a row stride of width x 8 bytes
  (its type stub says 8-bit RGBA; it is not: tests/writers/test_bc6h.py pins it). Alpha is
  ignored by BC6H and written as 1.
* Parallel: every (level, face) image is cut into bands of whole block rows, and the bands are
  padded, converted to binary16 and encoded on a thread pool of bake.runtime.thread_count()
  threads (so a single large lightmap is spread over the cores too, and only the bands in
  flight exist as binary16 copies). The encoder releases the GIL
  (measured: a pure-Python counter thread kept ~60% of its idle rate while the main thread
  encoded, on a loaded 2-core machine; a held GIL would have stopped it). Blocks are encoded
  independently of each other, so the bytes do not depend on the banding or the thread count
  (pinned by a test).

Profiles (`--bc6h`), mapped to ispc-texcomp's BC6HEncSettings.from_profile names:

    fast  -> veryfast    basic -> basic (default)    slow -> slow    best -> veryslow

ISPC's "fast" profile is left out, to keep four names (measured on 256x256 HDR noise: veryfast
4 ms, fast 28 ms, basic 78 ms, slow 0.39 s, veryslow 0.59 s). Cost and error per profile:
bench/bench_bc6h.py. On a 256 cube chain of procedural:sky, slow and best came within 2e-5 stops
of basic's log2 RMSE (0.0028 stops over the chain) at 5x and 11x its time; fast was 0.0041 stops
at 1/13 of it. The bytes are pinned for one machine; whether ISPC's run-time choice of SSE / AVX
paths changes them between CPUs is not tested here.

References:
  Microsoft Learn, "BC6H Format" (Direct3D 11): modes, endpoint quantization, UF16 unquantize.
  Khronos, KTX 2.0 specification, sec. 3.10 (level size of block-compressed formats).
  Khronos Data Format Specification 1.3, sec. 5.6 and the BC6H descriptor (KHR_DF_MODEL_BC6H).
  Intel, ISPCTextureCompressor (GameTechDev), kernel.ispc: CompressBlocksBC6H.
"""

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from bake.errors import FormatError

BLOCK = 4  # texels per block side
BLOCK_BYTES = 16  # one 128-bit block
UF16_MAX = 65504.0  # largest value BC6H_UF16 decodes to (half 0x7BFF)

PROFILES = {"fast": "veryfast", "basic": "basic", "slow": "slow", "best": "veryslow"}
DEFAULT_PROFILE = "basic"

# Blocks per encoder call when a face is cut into bands: about 1 ms of "basic" work (measured
# 78 ms for 4096 blocks), so the call overhead (~20 us) stays under 2% and a 256 face is 4 bands.
BAND_BLOCKS = 1024


def check_profile(profile, where=None):
    """The profile name, or FormatError naming the ones there are."""
    profile = DEFAULT_PROFILE if profile is None else profile
    if profile not in PROFILES:
        raise FormatError(where, f"unknown BC6H profile {profile!r} (expected one of {', '.join(PROFILES)})")
    return profile


TEXTURE_EXTS = (".ktx2", ".dds")  # the containers that hold BC6H blocks


def check_pairing(fmt, profile, out=None, *, fmt_key="--format", profile_key="--bc6h", out_word="OUT"):
    """The one pairing rule of every writer: an encoder profile only with the bc6h format, and the
    bc6h format only in a .ktx2 / .dds output (when `out` is given). A ConfigError naming the
    option (`profile_key` / `fmt_key`: a command's --bc6h / --format, a config's bc6h / format),
    raised before any work."""
    from pathlib import Path

    from bake.errors import ConfigError

    if profile is not None and fmt != "bc6h":
        raise ConfigError(profile_key, f"picks the BC6H encoder's profile (expected {fmt_key} bc6h with it, got "
                                       f"{fmt_key + ' ' + fmt if fmt else 'no ' + fmt_key})")
    if fmt == "bc6h" and out is not None and Path(str(out)).suffix.lower() not in TEXTURE_EXTS:
        raise ConfigError(fmt_key, f"bc6h is a block-compressed texture format (expected {out_word} .ktx2 or .dds, "
                                   f"got {Path(str(out)).suffix or 'no extension'})")


def block_counts(h, w):
    """(block rows, block columns) of an h x w image: partial blocks count whole."""
    return -(-h // BLOCK), -(-w // BLOCK)


def image_bytes(h, w):
    """Bytes of one h x w BC6H image (a face of a level)."""
    by, bx = block_counts(h, w)
    return by * bx * BLOCK_BYTES


def pad_to_blocks(rgb):
    """(H, W, C) -> (4*ceil(H/4), 4*ceil(W/4), C), the edge texels repeated into the padding."""
    h, w = rgb.shape[:2]
    by, bx = block_counts(h, w)
    if (by * BLOCK, bx * BLOCK) == (h, w):
        return rgb
    return np.pad(rgb, ((0, by * BLOCK - h), (0, bx * BLOCK - w), (0, 0)), mode="edge")


def surface_texels(rgb):
    """(H, W, 3|4) float in [0, 65504] -> (H, W, 4) binary16 RGBA, alpha 1, -0.0 made +0.0.

    Adding +0.0 turns -0.0 into +0.0 and leaves every other value unchanged (IEEE 754 sec. 6.3:
    x + 0 = x, and -0 + +0 = +0 in round-to-nearest). The float16 conversion rounds to nearest
    even; 65504 is itself a half, so no value in range becomes inf.
    """
    h, w = rgb.shape[:2]
    out = np.ones((h, w, 4), np.float16)
    out[..., :3] = np.asarray(rgb[..., :3], np.float32) + np.float32(0.0)
    return out


def _check_in_range(rgb, where):
    # The range policy (bake.writers.packing.pack_levels) runs before this; a value outside
    # [0, 65504] here is a caller that skipped it, and would be silently mangled by the encoder.
    x = rgb[..., :3]
    if x.size and not (np.isfinite(x).all() and x.min() >= 0.0 and x.max() <= UF16_MAX):
        raise FormatError(where, "values outside [0, 65504] or non-finite reached the BC6H encoder "
                                 "(expected bake.writers.packing.pack_levels to apply the range policy first)")


def _encode_band(rgb, y0, y1, profile):
    """Block rows y0/4 .. y1/4 of an (H, W, C) image -> their BC6H blocks, row-major. The band is
    padded and converted here, in the worker, so only the bands in flight exist as binary16."""
    import ispc_texcomp

    texels = surface_texels(pad_to_blocks(rgb[y0:min(y1, rgb.shape[0])]))
    h, w = texels.shape[:2]
    raw = np.ascontiguousarray(texels).tobytes()
    surface = ispc_texcomp.RGBASurface(raw, w, h, w * 8)  # stride: width x 8 bytes (RGBA binary16)
    out = ispc_texcomp.compress_blocks_bc6h(surface, ispc_texcomp.BC6HEncSettings.from_profile(PROFILES[profile]))
    assert h == y1 - y0 and len(out) == (h // BLOCK) * (w // BLOCK) * BLOCK_BYTES
    return out


def _bands(h, w, band_blocks=BAND_BLOCKS):
    """(y0, y1) row ranges of bands of whole block rows, each about `band_blocks` blocks; the last
    one ends at the padded height. Repeating the edge band by band gives the padding of the whole
    image: a band's missing bottom rows repeat row h - 1, its right columns column w - 1."""
    by, bx = block_counts(h, w)
    rows = max(1, band_blocks // bx) * BLOCK
    return [(y, min(y + rows, by * BLOCK)) for y in range(0, by * BLOCK, rows)]


def encode_image(rgb, profile=DEFAULT_PROFILE, *, where=None):
    """One (H, W, 3|4) image, values in [0, 65504] -> its BC6H blocks (row-major, rows top first)."""
    return encode_images([rgb], profile, where=where, threads=1)[0]


def encode_images(images, profile=DEFAULT_PROFILE, *, where=None, threads=None, band_blocks=BAND_BLOCKS):
    """Several (H, W, 3|4) images -> their BC6H blocks, one bytes object each, in order.

    The images are padded to whole blocks, cut into bands and encoded on `threads` threads
    (default bake.runtime.thread_count()); the bytes are the same for any thread count."""
    profile = check_profile(profile, where)
    jobs = []  # (image index, image, y0, y1)
    for i, rgb in enumerate(images):
        rgb = np.asarray(rgb)
        if rgb.ndim != 3 or rgb.shape[2] not in (3, 4) or 0 in rgb.shape[:2]:
            raise FormatError(where, f"BC6H image {i} has shape {rgb.shape} (expected (H, W, 3 or 4))")
        _check_in_range(rgb, where)
        jobs += [(i, rgb, y0, y1) for y0, y1 in _bands(rgb.shape[0], rgb.shape[1], band_blocks)]
    if threads is None:
        from bake.runtime import thread_count

        threads = thread_count()
    threads = max(1, min(threads, len(jobs)))

    def run(job):
        return _encode_band(job[1], job[2], job[3], profile)

    if threads == 1:
        encoded = [run(job) for job in jobs]
    else:
        with ThreadPoolExecutor(max_workers=threads, thread_name_prefix="bake-bc6h") as pool:
            encoded = list(pool.map(run, jobs))
    out = [bytearray() for _ in images]
    for (i, *_), blocks in zip(jobs, encoded):  # bands in order: block rows top first
        out[i] += blocks
    return [bytes(b) for b in out]


def encode_levels(levels, profile=DEFAULT_PROFILE, *, where=None, threads=None):
    """A mip chain -> per level, the BC6H blocks of its faces in order (+X,-X,+Y,-Y,+Z,-Z for a
    cube). `levels`: (6, N, N, C) cube levels or (H, W, C) 2d levels, values in [0, 65504];
    every face of every level is encoded in one pool."""
    images, owner = [], []
    for lv, a in enumerate(levels):
        a = np.asarray(a)
        faces = a if a.ndim == 4 else a[None]
        images += list(faces)
        owner += [lv] * len(faces)
    encoded = encode_images(images, profile, where=where, threads=threads)
    out = [bytearray() for _ in levels]
    for lv, blocks in zip(owner, encoded):
        out[lv] += blocks
    return [bytes(b) for b in out]


def decode_image(blocks, h, w):
    """BC6H_UF16 blocks of one h x w image -> (h, w, 3) float32, decoded by OpenImageIO (its DDS
    reader; an independent decoder, for the cost table and the tests). The blocks are wrapped in
    a one-level 2D DX10 DDS (Microsoft, "DDS_HEADER", "DDS_HEADER_DXT10") in a temporary folder."""
    import os
    import struct
    import tempfile

    import OpenImageIO as oiio

    if len(blocks) != image_bytes(h, w):
        raise ValueError(f"{len(blocks)} bytes of BC6H blocks for {w}x{h} (expected {image_bytes(h, w)})")
    flags = 0x1 | 0x2 | 0x4 | 0x1000 | 0x80000  # CAPS HEIGHT WIDTH PIXELFORMAT LINEARSIZE
    head = struct.pack("<7I", 124, flags, h, w, len(blocks), 0, 0) + b"\0" * 44
    head += struct.pack("<8I", 32, 0x4, struct.unpack("<I", b"DX10")[0], 0, 0, 0, 0, 0)  # DDPF_FOURCC "DX10"
    head += struct.pack("<5I", 0x1000, 0, 0, 0, 0)  # DDSCAPS_TEXTURE
    dx10 = struct.pack("<5I", 95, 3, 0, 1, 0)  # BC6H_UF16, TEXTURE2D, no misc, arraySize 1
    with tempfile.TemporaryDirectory(prefix="bake-bc6h-") as tmp:
        path = os.path.join(tmp, "level.dds")
        with open(path, "wb") as f:
            f.write(b"DDS " + head + dx10 + bytes(blocks))
        inp = oiio.ImageInput.open(path)
        if inp is None:
            raise RuntimeError(f"OpenImageIO cannot read a BC6H DDS: {oiio.geterror()}")
        try:
            px = inp.read_image(0, 0, 0, 3, oiio.FLOAT)
        finally:
            inp.close()
    if px is None:
        raise RuntimeError("OpenImageIO could not decode the BC6H blocks")
    return np.asarray(px, np.float32).reshape(h, w, 3)


def stops_error(decoded, reference, floor=2.0**-14):
    """log2 RMSE in stops of `decoded` against `reference` over every texel and channel, both
    floored at `floor` (default the smallest normal half, 2^-14: below it binary16 has absolute,
    not relative, precision, so a ratio there says nothing about the codec)."""
    d = np.maximum(np.asarray(decoded, np.float64), floor)
    r = np.maximum(np.asarray(reference, np.float64), floor)
    return float(np.sqrt(np.mean(np.log2(d / r) ** 2)))


def relative_rmse(decoded, reference):
    """sqrt(sum (d - r)^2 / sum r^2) over every texel and channel (each texel counts once: a texture
    codec stores texels, not solid angle)."""
    d = np.asarray(decoded, np.float64)
    r = np.asarray(reference, np.float64)
    den = float(np.sum(r * r))
    return float(np.sqrt(np.sum((d - r) ** 2) / den)) if den > 0 else float(np.sqrt(np.sum(d * d)))


def chain_blocks_bytes(levels):
    """Bytes of a whole chain in BC6H, every face: for the size column of the cost table."""
    total = 0
    for a in levels:
        a = np.asarray(a)
        faces = a.shape[0] if a.ndim == 4 else 1
        total += faces * image_bytes(a.shape[-3], a.shape[-2])
    return total

