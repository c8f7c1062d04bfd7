"""`bake dfg OUT`: the split-sum DFG lookup table (build -> write).

The output format follows OUT's extension: .ktx2 / .dds (a 2D texture: rg16f / rg32f for the
one- and two-channel kinds, rgba16f / rgba32f for `all`'s three channels; KTX2 key/value data
holds bake.conventions and bake.channels), .exr (half float, or float with --format rgba32f),
.png (16-bit, values in [0, 1] only), .json, .h (bake/writers/tables.py). Every image and texture
goes through the one range policy (--overrange, bake.writers.packing.fit_range). Image files pad a two-channel table with a zero third
channel; textures pad a one-channel table (cloth) with a zero second one.
"""


import click

from bake.cli.commands._common import OutputPath, product_options
from bake.cli.commands._output import OVERRANGE_HELP
from bake.writers.packing import OVERRANGE_POLICIES
from bake.products import dfg

from bake.writers.brdf_table import (EXTS, FOUR_CHANNEL, TEXTURE_EXTS, TEXTURE_FORMATS, TWO_CHANNEL,  # noqa: F401
                                     check_image_options, check_output, texture_format, texture_texels, write_table)


@click.command()
@click.argument("out", type=OutputPath())
@product_options("dfg", "size", "samples", "kind",
                 size={"help": "Table width = height (texels)."},
                 samples={"default": dfg.DEFAULT_SAMPLES,  # a config takes it from its quality preset
                          "help": "Integrand evaluations per texel: a product Gauss-Legendre rule of "
                                  "round(sqrt(samples / 3)) nodes per axis (bake.products.dfg), not random or "
                                  "Hammersley points."})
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
    ext = check_output(out, EXTS, fmt, zstd, dds_header)
    dfg.validate(size, samples, kind)
    if ext in TEXTURE_EXTS:
        texture_format(len(dfg.CHANNELS[kind]), fmt, out)
    import time

    from bake.products import get

    product = get("dfg")
    t0 = time.perf_counter()
    arrays, stored, _ = product.build({"size": size, "samples": samples, "kind": kind}, None)  # no timings in files
    seconds = time.perf_counter() - t0
    files = product.write(out, arrays, stored, {"texel_format": fmt, "overrange": overrange, "zstd": zstd,
                                                "dds_header": dds_header})
    click.echo(f"dfg {kind} {size}x{size}, {samples} samples: {seconds:.2f} s -> {', '.join(files)}")
