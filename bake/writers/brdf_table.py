"""Writers of a BRDF table (H, W, C) by OUT's extension (bake/cli/commands/dfg.py's docstring):
.ktx2 / .dds textures, .exr / .png images, .json, .h. The DFG and the fitted-lookup products write
through it, and their commands check OUT with `check_output` before any work."""

from pathlib import Path

import numpy as np

from bake.errors import ConfigError, FormatError

EXTS = (".ktx2", ".dds", ".exr", ".png", ".json", ".h")
TEXTURE_EXTS = (".ktx2", ".dds")
TWO_CHANNEL = ("rg16f", "rg32f")
FOUR_CHANNEL = ("rgba16f", "rgba32f")
TEXTURE_FORMATS = TWO_CHANNEL + FOUR_CHANNEL


def texture_format(channels, fmt=None, where=None):
    """The texel format for a table of `channels` channels: rg16f (<= 2) / rgba16f (3) by default."""
    fmt = fmt or ("rg16f" if channels <= 2 else "rgba16f")
    if fmt not in TEXTURE_FORMATS:
        raise ConfigError("--format", f"a DFG texture is one of {', '.join(TEXTURE_FORMATS)}, not {fmt!r}")
    if channels > 2 and fmt in TWO_CHANNEL:
        raise ConfigError("--format", f"{fmt} holds 2 channels, the table has {channels} (expected rgba16f or rgba32f)")
    return fmt


def texture_texels(table, fmt):
    """Pad the table's channels to what `fmt` stores (zeros; alpha 1 for RGBA)."""
    c = table.shape[2]
    want = 2 if fmt in TWO_CHANNEL else 3
    if c < want:
        table = np.concatenate([table, np.zeros(table.shape[:2] + (want - c,), table.dtype)], axis=2)
    return table


def check_image_options(path, fmt, zstd, dds_header):
    """Texture options on an image / table OUT: --format rgba16f|rgba32f picks .exr pixels; the rest
    (--zstd, --dds-header, packed formats) belongs to .ktx2 / .dds."""
    ext = Path(path).suffix.lower()
    if zstd or dds_header or (fmt and (ext != ".exr" or fmt not in FOUR_CHANNEL)):
        raise ConfigError(path, f"--zstd, --dds-header and --format {'/'.join(TWO_CHANNEL)} apply to .ktx2 / .dds output, "
                                f"--format {'/'.join(FOUR_CHANNEL)} to .exr too, not to {ext}")


def check_output(out, exts, fmt, zstd, dds_header):
    """OUT's extension among `exts` and the texture options that fit it (image options on an
    image or table, --zstd / --dds-header on their container); returns the extension."""
    from bake.writers.texture import check_container_options

    ext = Path(out).suffix.lower()
    if ext not in exts:
        raise ConfigError(out, f"unknown extension {ext or '(none)'!r} (expected one of {' '.join(exts)})")
    if ext not in TEXTURE_EXTS:
        check_image_options(out, fmt, zstd, dds_header)
    check_container_options(ext, zstd, dds_header)
    return ext


def write_table(path, table, meta, name, fmt=None, overrange="error", zstd=False, dds_header=None):
    """Write a BRDF table (H, W, C) float array with its metadata by `path`'s extension.
    Returns the paths written."""
    from bake.writers import tables
    from bake.writers.image import write_image

    path = Path(path)
    ext = path.suffix.lower()
    conventions = "\n".join(f"{k}: {v}" for k, v in meta["conventions"].items())
    if ext in TEXTURE_EXTS:
        from bake.writers.texture import write_texture

        fmt = texture_format(table.shape[2], fmt, path)
        md = {"bake.product": meta.get("product", name), "bake.kind": meta.get("kind", ""),
              "bake.channels": meta.get("channels", []), "bake.conventions": meta["conventions"]}
        opts = {"dds_header": dds_header or "dx10"} if ext == ".dds" else {}
        return [str(p) for p in write_texture(path, [texture_texels(table, fmt)], kind="2d", fmt=fmt, metadata=md,
                                              supercompress="zstd" if zstd else None, overrange=overrange, **opts)]
    check_image_options(path, fmt, zstd, dds_header)
    if ext in (".exr", ".png"):
        pixels = table if table.shape[2] != 2 else np.concatenate([table, np.zeros_like(table[..., :1])], axis=2)
        if ext == ".png":
            write_image(path, pixels, bits=16, srgb=False, overrange=overrange)
        else:
            write_image(path, pixels, dtype="float" if fmt == "rgba32f" else "half", overrange=overrange,
                        attrs={"bake:conventions": conventions})
    elif ext == ".json":
        tables.write_json(path, {**meta, "table": table})
    elif ext == ".h":
        tables.write_c_header(path, name, {"table": table}, conventions)
    else:
        raise FormatError(path, f"unknown extension {ext!r} (expected one of {' '.join(EXTS)})")
    return [str(path)]
