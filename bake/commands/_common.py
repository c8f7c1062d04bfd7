"""Options shared by the commands that read an environment."""

import click

from bake.ingest import FROM_CHOICES, NONFINITE_POLICIES, WORKING_SPACES


def input_options(f):
    """--from, --nonfinite, --colorspace, --working-space for a command with an IN argument."""
    f = click.option("--working-space", type=click.Choice(sorted(WORKING_SPACES)), default="lin_rec709", show_default=True,
                     help="Colour space everything is converted into.")(f)
    f = click.option("--colorspace", default=None, metavar="NAME",
                     help="Colour space of the input (an OCIO name); default: linear for float files, sRGB for 8/16-bit.")(f)
    f = click.option("--nonfinite", type=click.Choice(NONFINITE_POLICIES), default="error", show_default=True,
                     help="NaN, infinite or negative pixels: fail, or replace (logged with a count).")(f)
    f = click.option("--from", "from_layout", type=click.Choice(FROM_CHOICES), default=None,
                     help="Layout of IN (default: detected from the aspect ratio).")(f)
    return f


def load_input(src, from_layout, nonfinite, colorspace, working_space):
    from bake import ingest

    return ingest.load(src, from_layout=from_layout, nonfinite=nonfinite, colorspace=colorspace, working=working_space)
