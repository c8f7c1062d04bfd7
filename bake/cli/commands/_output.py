"""Options shared by the commands that write images and textures: one vocabulary for the
over-range policy (bake.writers.packing.fit_range), for half / float pixels, and for BC6H.

    --overrange error|clamp   values the output cannot hold: fail naming the count (default), or
                              clamp them with a logged count; a config product's `overrange`
    --format rgba16f|rgba32f  half or float pixels where the container has both (.exr, .tif);
                              a config product's `format`
    --format ... bc6h         (texture_format_option) BC6H blocks in a .ktx2 / .dds OUT
    --bc6h fast|basic|slow|best
                              the BC6H encoder's profile (bake.writers.bc6h.PROFILES: ispc-texcomp's
                              veryfast / basic / slow / veryslow); only with --format bc6h
"""

import click

from bake.writers.bc6h import DEFAULT_PROFILE, PROFILES
from bake.writers.packing import OVERRANGE_POLICIES

IMAGE_PIXEL_FORMATS = ("rgba16f", "rgba32f")
TEXTURE_PIXEL_FORMATS = (*IMAGE_PIXEL_FORMATS, "bc6h")  # a .ktx2 / .dds OUT also takes BC6H blocks
BC6H_PROFILES = tuple(PROFILES)
OVERRANGE_HELP = ("Values the output cannot hold (above 65504 in half floats and BC6H, below 0 in BC6H, above 1.69e38 "
                  "or below 0 in .hdr, inf; NaN is always an error): fail naming the count, or clamp them (logged "
                  "with the count).")
FORMAT_HELP = "Pixels of an .exr / .tif OUT: rgba16f (half, the .exr default) or rgba32f (float: keeps values above 65504)."
TEXTURE_FORMAT_HELP = ("Pixels of the OUT: rgba16f (half, the default) or rgba32f (float: keeps values above 65504); "
                       "bc6h (.ktx2 / .dds: BC6H_UF16 blocks, 1/8 the size of rgba16f, unsigned: no negative values).")
BC6H_HELP = (f"BC6H encoder profile with --format bc6h: {', '.join(PROFILES)} (default {DEFAULT_PROFILE}; "
             f"ispc-texcomp {' / '.join(PROFILES.values())}; cost and error: bench/bench_bc6h.py).")


def overrange_option(f):
    return click.option("--overrange", type=click.Choice(OVERRANGE_POLICIES), default="error", show_default=True,
                        help=OVERRANGE_HELP)(f)


def image_format_option(f):
    return click.option("--format", "fmt", type=click.Choice(IMAGE_PIXEL_FORMATS), default=None, help=FORMAT_HELP)(f)


def texture_format_option(f):
    """--format for a command whose OUT may be a .ktx2 / .dds texture: the image formats and bc6h."""
    return click.option("--format", "fmt", type=click.Choice(TEXTURE_PIXEL_FORMATS), default=None,
                        help=TEXTURE_FORMAT_HELP)(f)


def bc6h_option(f):
    return click.option("--bc6h", "bc6h", type=click.Choice(BC6H_PROFILES), default=None, help=BC6H_HELP)(f)


def check_bc6h(fmt, bc6h, out=None):
    """--bc6h only with --format bc6h, and --format bc6h only for a .ktx2 / .dds OUT (when `out` is
    given): bake.writers.bc6h.check_pairing, the one rule."""
    from bake.writers.bc6h import check_pairing

    check_pairing(fmt, bc6h, out)
