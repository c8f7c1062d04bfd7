"""Plain images through OpenImageIO (EXR, HDR, PFM, TIFF; PNG/JPEG as tone-mapped previews).

Float containers receive linear values as they are, through the one over-range policy
(bake.writers.packing.fit_range with the container's IMAGE_FORMATS entry): NaN is an error,
values the container cannot hold (above 65504 in a half-float EXR, above 1.69e38 or below 0 in
Radiance RGBE, +-inf anywhere) are an error unless `overrange="clamp"` (--overrange clamp), which
clamps them and logs the count; `--format rgba32f` (pixel type "float") keeps what half cannot.
8/16-bit containers receive a preview: exposure-scaled, clamped to [0, 1] and sRGB-encoded, since
they cannot hold HDR radiance; NaN is refused there too.

Every image file bake writes through OpenImageIO -- these plain images, OpenEXR cube / lat-long
maps with their MIP levels (bake.writers.exr), the specular chain's multi-part EXR
(bake.products.specular.write) -- starts from `image_spec` and goes through `write_oiio`.
"""

from pathlib import Path

import numpy as np

from bake.errors import ConfigError, FormatError
from bake.fileio import atomic_path
from bake.writers.packing import IMAGE_FORMATS, PIXEL_TYPES, fit_range

FLOAT_EXTS = {".exr": "half", ".hdr": "float", ".pfm": "float", ".tif": "float", ".tiff": "float"}
PREVIEW_EXTS = {".png": "uint8", ".jpg": "uint8", ".jpeg": "uint8"}


PINNED_DATETIME = "1970:01:01 00:00:00"
# OpenEXR compression of the .exr files bake writes, by pixel type: the lossless codec that is
# both smaller and faster to write for bake's outputs (measured on resampled maps, CPU s of the
# write, OpenEXR 3.5; table and command in docs/worker.md):
#   half   PIZ   512 cube cross 5.39 MB / 0.23 s (ZIP 5.48 / 0.26); 2k lat-long 6.01 / 0.17 (6.19 /
#                0.23); nine 1k panoramas 9.84 MB / 0.39 s (10.08 / 0.50); reads cost the same
#   float  ZIP   512 cube cross 16.7 MB / 0.55 s (PIZ 17.8 / 1.06: wavelets do not pay on full
#                float mantissas); 2k lat-long 23.6 / 0.48 (PIZ 20.1 / 0.95)
# Faster codecs are larger (none 3.5x, rle 1.4x) or lossy (b44, pxr24 for float, dwaa, dwab);
# HTJ2K (smaller still for half) needs OpenEXR >= 3.4 to read, which web engines' loaders are
# not. three.js's and Babylon.js's EXR loaders read PIZ and ZIP.
EXR_COMPRESSION = {"half": "piz", "float": "zip"}


def srgb_encode(x):
    """IEC 61966-2-1 sRGB transfer function (linear -> encoded), for previews."""
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def tonemap_preview(rgb, exposure=0.0):
    """Linear radiance -> display-referred [0, 1] with a plain exposure and sRGB encoding."""
    return srgb_encode(np.asarray(rgb, dtype=np.float64) * (2.0**exposure))


def pixel_type(path, fmt=None, option="--format"):
    """The pixel type of image file `path` for a texel format name (rgba16f -> "half", rgba32f ->
    "float"; None -> the extension's default), refused where the container has no such type."""
    ext = Path(path).suffix.lower()
    if fmt is None:
        return None
    if fmt not in PIXEL_TYPES:
        raise ConfigError(option, f"{fmt!r} is not an image pixel type (expected one of {', '.join(PIXEL_TYPES)})")
    if ext == ".hdr":
        raise ConfigError(option, "Radiance RGBE (.hdr) has one pixel type (expected no --format for .hdr; "
                                  "an .exr OUT with --format rgba32f stores float pixels)")
    if (ext, PIXEL_TYPES[fmt]) not in IMAGE_FORMATS:
        have = [f for f, t in PIXEL_TYPES.items() if (ext, t) in IMAGE_FORMATS and f.startswith("rgba")]
        raise ConfigError(option, f"{ext or 'an image without extension'} has no {PIXEL_TYPES[fmt]} pixels "
                                  f"(expected {' or '.join(have) if have else 'no ' + option} for {ext})")
    return PIXEL_TYPES[fmt]


def image_format(path, dtype=None, srgb=True, bits=None):
    """(TexelFormat of the container, pixel type) for `write_image(path, ..., dtype=, srgb=, bits=)`."""
    ext = Path(path).suffix.lower()
    if ext in FLOAT_EXTS:
        dtype = dtype or FLOAT_EXTS[ext]
        key = (ext, dtype)
    elif ext in PREVIEW_EXTS or ext in (".tga", ".bmp"):
        dtype = dtype or ("uint16" if bits == 16 and ext == ".png" else "uint8")
        key = (ext, dtype, "preview") if srgb else (ext, dtype)
    else:
        raise FormatError(path, f"unknown image extension {ext!r} (expected one of .exr .hdr .pfm .tif .png .jpg)")
    if key not in IMAGE_FORMATS:
        raise FormatError(path, f"{ext} cannot hold {dtype} pixels (expected one of "
                                f"{', '.join(sorted({k[1] for k in IMAGE_FORMATS if k[0] == ext}))})")
    return IMAGE_FORMATS[key], dtype


def fit_pixels(path, pixels, *, dtype=None, srgb=True, bits=None, overrange="error"):
    """`pixels` as `write_image` will store them: checked (and under "clamp" clamped) against
    the container's range. A writer of a set of files calls this on every member first, so a
    value out of range fails before any file of the set exists."""
    fmt, _ = image_format(path, dtype, srgb, bits)
    return fit_range(pixels, fmt, overrange=overrange, where=path)


def image_spec(width, height, channels, pixel_type, *, exr, attrs=None):
    """The one OpenImageIO ImageSpec of bake's image files: the date stamp pinned (OpenImageIO puts
    the wall clock into DateTime otherwise, and the same inputs must give the same bytes),
    EXR_COMPRESSION of its pixel type for OpenEXR, then `attrs`. `pixel_type` is an OpenImageIO type name ("half",
    "float", "uint8", "uint16") or type. Every image writer (write_image, bake.writers.exr, the
    specular multi-part file) starts from it."""
    import OpenImageIO as oiio

    kind = getattr(oiio, pixel_type.upper()) if isinstance(pixel_type, str) else pixel_type
    spec = oiio.ImageSpec(int(width), int(height), int(channels), kind)
    spec.attribute("DateTime", PINNED_DATETIME)
    if exr:
        spec.attribute("compression", EXR_COMPRESSION["half" if spec.format == oiio.HALF else "float"])
    for key, value in (attrs or {}).items():
        spec.attribute(key, value)
    return spec


class RowBands:
    """An image as bands of rows, top to bottom, made one at a time: `make()` yields (h_i, W, C)
    arrays whose heights add up to `shape[0]`. OpenImageIO writes them as scanlines, which gives
    the bytes of one write_image of the whole image (compared for .exr half / float, .hdr, .tif
    and .pfm, bands aligned to compression blocks or not), while only one band exists."""

    def __init__(self, shape, dtype, make):
        self.shape, self.dtype, self.make = tuple(shape), np.dtype(dtype), make


def _write_pixels(out, img):
    if not isinstance(img, RowBands):
        return out.write_image(np.ascontiguousarray(img))
    y = 0
    for band in img.make():
        if band.shape[1:] != img.shape[1:] or band.dtype != img.dtype:
            raise ValueError(f"RowBands: band {band.shape} {band.dtype} (expected (h, {img.shape[1]}, {img.shape[2]}) {img.dtype})")
        if not out.write_scanlines(y, y + band.shape[0], 0, np.ascontiguousarray(band)):
            return False
        y += band.shape[0]
    if y != img.shape[0]:
        raise ValueError(f"RowBands: {y} rows written (expected {img.shape[0]})")
    return True


def write_oiio(path, images, specs, *, mode="subimages", where=None):
    """The one OpenImageIO file writer: `images` ((H, W, C) float32 arrays) with their `specs`
    (image_spec), as one file at `path`. One image is a plain file; several are its subimages
    or its MIP levels:

      "subimages"  OpenEXR multi-part: every part declared when the file is opened, and all parts
                   given the first one's display window (OpenEXR requires one for all parts)
      "mips"       a tiled multi-resolution file, largest first (the specs carry the tile size);
                   OpenImageIO writes OpenEXR MIP levels only for a texture, so a spec without a
                   `textureformat` gets "Plain Texture"

    An image may also be a RowBands (its rows top to bottom, written as scanlines as they come).
    The caller makes the file atomic (path is a temporary of bake.fileio); an error is a
    FormatError naming `where` (default: path)."""
    import OpenImageIO as oiio

    if mode not in ("subimages", "mips"):
        raise ValueError(f"write_oiio: unknown mode {mode!r}")
    where = path if where is None else where
    if len(specs) > 1:
        for spec in specs:
            if mode == "subimages":
                spec.full_width, spec.full_height = specs[0].full_width, specs[0].full_height
            elif not spec.getattribute("textureformat"):
                spec.attribute("textureformat", "Plain Texture")
    out = oiio.ImageOutput.create(str(path))
    if out is None:
        raise FormatError(where, f"cannot write: {oiio.geterror()}")
    append = "AppendSubimage" if mode == "subimages" else "AppendMIPLevel"
    try:
        for i, (img, spec) in enumerate(zip(images, specs)):
            if i == 0:
                opened = out.open(str(path), tuple(specs) if mode == "subimages" and len(specs) > 1 else spec)
            else:
                opened = out.open(str(path), spec, append)
            if not opened or not _write_pixels(out, img):
                level = f" {'part' if mode == 'subimages' else 'level'} {i}" if len(images) > 1 else ""
                raise FormatError(where, f"cannot write{level}: {out.geterror() or oiio.geterror()}")
    finally:
        out.close()


def file_pixels(pixels, dtype, ext=".exr"):
    """Float pixels as the array handed to OpenImageIO for a float container `ext` of pixel type
    `dtype`: float32; for a "half" .exr float16 converted by numpy from float32 (the same bits as
    OpenImageIO's own conversion, round to nearest even: every halfway value of the half range
    was compared, tests/test_process_speed_props.py), so OpenImageIO neither converts nor buffers
    a converted copy (measured 0.31 instead of 0.41 CPU s for a 512 cube cross, zip; 0.22 instead
    of 0.30, piz). Only OpenEXR stores half: OpenImageIO's TIFF writer stores a "half" request as
    float32 of the float32 pixels, so a .tif keeps float32 here. No copy when `pixels` already
    has the returned type."""
    if dtype == "half" and ext == ".exr":
        x = np.asarray(pixels)
        return x if x.dtype == np.float16 else np.asarray(x, dtype=np.float32).astype(np.float16)
    return np.asarray(pixels, dtype=np.float32)


def write_image(path, pixels, *, dtype=None, attrs=None, exposure=0.0, bits=None, srgb=True, overrange="error",
                checked=False):
    """Write an (H, W, C) image atomically. `dtype` overrides the format's default pixel type
    ('half', 'float', 'uint8', 'uint16'); `attrs` are extra header attributes. Integer containers
    get a tone-mapped sRGB preview unless `srgb=False`, which stores values in [0, 1] linearly
    (lookup tables). `overrange` is the range policy (module docstring); `checked=True` says
    `pixels` already came out of `fit_pixels` for this path and type (a float container's
    writer, e.g. write_envmap, checks the map before packing it), so they are not checked again.
    float16 pixels for a "half" .exr are written as they are (file_pixels)."""
    path = Path(path)
    ext = path.suffix.lower()
    if isinstance(pixels, RowBands):
        return _write_bands(path, pixels, dtype=dtype, attrs=attrs, checked=checked)
    pixels = np.asarray(pixels)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    _, dtype = image_format(path, dtype, srgb, bits)
    if not (checked and ext in FLOAT_EXTS):
        pixels = fit_pixels(path, pixels, dtype=dtype, srgb=srgb, bits=bits, overrange=overrange)
    if ext in FLOAT_EXTS:
        data = file_pixels(pixels, dtype, ext)
    else:
        data = pixels.astype(np.float64)
        data = tonemap_preview(data, exposure) if srgb else np.clip(data, 0.0, 1.0)
        data = data.astype(np.float32)
    if ext == ".hdr" and data.shape[2] != 3:
        raise FormatError(path, f"Radiance HDR holds 3 channels, got {data.shape[2]}")
    h, w, c = data.shape
    spec = image_spec(w, h, c, dtype, exr=ext == ".exr", attrs=attrs)
    with atomic_path(path) as tmp:
        write_oiio(tmp, [data], [spec], where=path)


def _write_bands(path, bands, *, dtype, attrs, checked):
    """write_image of a RowBands: float containers only, pixels already checked (fit_pixels)
    and of the file's type (file_pixels), as write_envmap makes them."""
    ext = path.suffix.lower()
    _, dtype = image_format(path, dtype)
    if ext not in FLOAT_EXTS or not checked:
        raise ValueError(f"write_image: row bands are for checked float containers (got {ext}, checked={checked})")
    if bands.dtype != file_pixels(np.zeros((1, 1, 1), np.float32), dtype, ext).dtype:
        raise ValueError(f"write_image: {bands.dtype} row bands for {dtype} pixels (expected file_pixels' type)")
    h, w, c = bands.shape
    if ext == ".hdr" and c != 3:
        raise FormatError(path, f"Radiance HDR holds 3 channels, got {c}")
    spec = image_spec(w, h, c, dtype, exr=ext == ".exr", attrs=attrs)
    with atomic_path(path) as tmp:
        write_oiio(tmp, [bands], [spec], where=path)
