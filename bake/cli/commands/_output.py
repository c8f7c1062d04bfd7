"""Options shared by the commands that write images: one vocabulary for the over-range policy
(bake.writers.packing.fit_range) and for half / float pixels.

    --overrange error|clamp   values the output cannot hold: fail naming the count (default), or
                              clamp them with a logged count; a config product's `overrange`
    --format rgba16f|rgba32f  half or float pixels where the container has both (.exr, .tif);
                              a config product's `format`
"""

import click

from bake.writers.packing import OVERRANGE_POLICIES

IMAGE_PIXEL_FORMATS = ("rgba16f", "rgba32f")
OVERRANGE_HELP = ("Values the output cannot hold (above 65504 in half floats, above 1.69e38 or below 0 in .hdr, "
                  "inf; NaN is always an error): fail naming the count, or clamp them (logged with the count).")
FORMAT_HELP = "Pixels of an .exr / .tif OUT: rgba16f (half, the .exr default) or rgba32f (float: keeps values above 65504)."


def overrange_option(f):
    return click.option("--overrange", type=click.Choice(OVERRANGE_POLICIES), default="error", show_default=True,
                        help=OVERRANGE_HELP)(f)


def image_format_option(f):
    return click.option("--format", "fmt", type=click.Choice(IMAGE_PIXEL_FORMATS), default=None, help=FORMAT_HELP)(f)
