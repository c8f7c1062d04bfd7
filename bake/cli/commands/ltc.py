"""`bake ltc OUT [--size 64]`: fitted GGX LTC tables (fit -> pack -> write).

Two tables, ltc_1 (normalised inverse matrix) and ltc_2 (magnitude, Fresnel, 0, sphere form factor),
laid out like Heitz's published ones (bake/products/ltc.py states the conventions). By OUT's extension:

    .json / .h         both tables in one file (keys ltc_1, ltc_2), conventions in the file
    .exr               RGBA float (full precision), needs `{table}` in OUT (one file per table)
    .dds / .ktx2       RGBA float 2D texture, `{table}` in OUT; --format rgba32f (default) or rgba16f

Both tables of an image / texture OUT are checked against the format's range (--overrange) before
either file is written.
"""

from pathlib import Path

import click

from bake.cli.commands._common import OutputPath, product_options

from bake.cli.commands._output import overrange_option
from bake.products import ltc

from bake.products.ltc.write import TABLE_EXTS, TEXTURE_EXTS, write_tables  # noqa: F401


@click.command()
@click.argument("out", type=OutputPath())
@product_options("ltc", "size", size={"help": "Table width = height (texels)."})
@click.option("--format", "fmt", type=click.Choice(["rgba32f", "rgba16f"]), default="rgba32f", show_default=True,
              help="Texel format of .exr / .dds / .ktx2 outputs.")
@overrange_option
def command(out, size, fmt, overrange):
    """Fit the GGX LTC tables (ltc_1 = normalised Minv, ltc_2 = magnitude, Fresnel, 0, sphere)."""
    import time

    from bake.products import get

    product = get("ltc")
    t0 = time.perf_counter()
    arrays, stored, _ = product.build({"size": size}, None)  # no timings in the files: they stay bit-identical
    seconds = time.perf_counter() - t0
    files = product.write(out, arrays, stored, {"texel_format": fmt, "overrange": overrange})
    click.echo(f"ltc {size}x{size}: {seconds:.2f} s -> {', '.join(files)}")
