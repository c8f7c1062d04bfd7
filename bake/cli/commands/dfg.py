"""`bake dfg OUT`: the split-sum DFG lookup table (build -> write).

The output format follows OUT's extension: .ktx2 / .dds (a 2D texture: rg16f / rg32f for the
one- and two-channel kinds, rgba16f / rgba32f for `all`'s three channels; KTX2 key/value data
holds bake.conventions and bake.channels), .exr (half float, or float with --format rgba32f),
.png (16-bit, values in [0, 1] only), .json, .h (bake/writers/tables.py). Every image and texture
goes through the one range policy (--overrange, bake.writers.packing.fit_range). Image files pad a two-channel table with a zero third
channel; textures pad a one-channel table (cloth) with a zero second one.
"""

from pathlib import Path

import click
import numpy as np

from bake.cli.commands._common import OutputPath
from bake.cli.commands._output import OVERRANGE_HELP
from bake.errors import ConfigError, FormatError
from bake.writers.packing import OVERRANGE_POLICIES
from bake.products import dfg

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


@click.command()
@click.argument("out", type=OutputPath())
@click.option("--size", default=dfg.DEFAULT_SIZE, show_default=True, help="Table width = height (texels).")
@click.option("--samples", default=dfg.DEFAULT_SAMPLES, show_default=True,
              help="Integrand evaluations per texel: a product Gauss-Legendre rule of round(sqrt(samples / 3)) "
                   "nodes per axis (bake.products.dfg), not random or Hammersley points.")
@click.option("--kind", type=click.Choice(dfg.KINDS), default="all", show_default=True)
@click.option("--format", "fmt", type=click.Choice(TEXTURE_FORMATS), default=None,
              help=".ktx2 / .dds texel format [default: rg16f for 1-2 channels, rgba16f for kind all]; "
                   ".exr: rgba16f (half, default) or rgba32f (float).")
@click.option("--zstd", is_flag=True, help="KTX2 only: zstd supercompression.")
@click.option("--dds-header", type=click.Choice(["dx10", "legacy"]), default=None,
              help="DDS only: legacy D3DFMT header (rgba16f/rgba32f) [default: dx10].")
@click.option("--overrange", type=click.Choice(OVERRANGE_POLICIES), default="error", show_default=True,
              help=OVERRANGE_HELP)
def command(out, size, samples, kind, fmt, zstd, dds_header, overrange):
    """Bake the split-sum DFG table: single (A, B), multiscatter (B, A+B), cloth (C) or all."""
    from bake.writers.texture import check_output_folder

    ext = Path(out).suffix.lower()
    if ext not in EXTS:
        raise ConfigError(out, f"unknown extension {ext or '(none)'!r} (expected one of {' '.join(EXTS)})")
    if ext not in TEXTURE_EXTS:
        check_image_options(out, fmt, zstd, dds_header)
    if zstd and ext != ".ktx2":
        raise ConfigError("--zstd", f"zstd supercompression is a KTX2 feature (expected OUT .ktx2, got {ext})")
    if dds_header and ext != ".dds":
        raise ConfigError("--dds-header", f"applies to .dds output only (got {ext})")
    dfg.validate(size, samples, kind)
    if ext in TEXTURE_EXTS:
        texture_format(len(dfg.CHANNELS[kind]), fmt, out)
    check_output_folder(out)
    table, meta = dfg.build(size=size, samples=samples, kind=kind)
    stored = {k: v for k, v in meta.items() if k != "seconds"}  # a timing in a file would make every bake differ
    files = write_table(out, table, stored, name=f"bake_dfg_{kind}", fmt=fmt, overrange=overrange, zstd=zstd,
                        dds_header=dds_header)
    click.echo(f"dfg {kind} {size}x{size}, {samples} samples: {meta['seconds']:.2f} s -> {', '.join(files)}")
