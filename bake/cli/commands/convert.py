"""bake convert IN OUT --to LAYOUT [--size N]: change an environment's layout."""

import json
import time

import click

from bake.cli.commands._common import InputSpec, OutputPath, input_options, load_input
from bake.cli.commands._output import image_format_option, overrange_option
from bake.layouts.cube import PACKINGS
from bake.writers.envmap import TARGETS

CUBE_FORMS = (*PACKINGS, "faces")  # --to values that write a cube


def default_size(env, to):
    """A destination size that keeps about the source's texel solid angle."""
    import numpy as np

    texels = env.faces * env.width * env.height
    per_face = {"cube": 6, "paraboloid": 2 * np.pi / 4, "sphere": np.pi / 4, "angular": np.pi / 4, "octahedral": 1}
    layout = "cube" if to in CUBE_FORMS else to
    if layout == "latlong":
        n = int(round(np.sqrt(2 * texels)))
    else:
        n = int(round(np.sqrt(texels / per_face[layout])))
    if layout == "octahedral":
        n += n % 2
    return max(n, 2 if layout == "octahedral" else 1)


@click.command(name="convert")
@click.argument("src", metavar="IN", type=InputSpec())
@click.argument("out", metavar="OUT", type=OutputPath())
@click.option("--to", "to", type=click.Choice(TARGETS), required=True, help="Destination layout or cube packing.")
@click.option("--size", type=click.IntRange(min=1), default=None,
              help="Face width (lat-long: full width). Default keeps the source's texel density.")
@click.option("--density", type=click.FloatRange(1.0, 16.0), default=2.0, show_default=True,
              help="Sub-samples per source texel side inside each destination texel's footprint.")
@click.option("--exposure", type=float, default=0.0, show_default=True, help="Stops, for PNG/JPEG previews only.")
@image_format_option
@overrange_option
@click.option("--json", "as_json", is_flag=True, help="Print what was done as JSON.")
@input_options
def command(src, out, to, size, density, exposure, fmt, overrange, as_json, from_layout, nonfinite, colorspace,
            working_space):
    """Convert IN to another layout, filtered by each destination texel's footprint.

    OUT's extension picks the format (EXR, HDR, PFM, TIFF; PNG/JPEG as tone-mapped previews).
    Use {face} in OUT for one file per cube face (px nx py ny pz nz) or paraboloid face.
    Values OUT cannot hold fail (--overrange clamp clamps them; --format rgba32f keeps them in EXR).
    """
    from bake.resample import resample
    from bake.writers.envmap import write_envmap
    from bake.writers.image import pixel_type

    from bake.fileio import check_writable

    check_writable(out)
    pixel_type(out, fmt)  # a --format OUT cannot have fails before any work
    t0 = time.perf_counter()
    env = load_input(src, from_layout, nonfinite, colorspace, working_space)
    t1 = time.perf_counter()
    layout = "cube" if to in CUBE_FORMS else to
    size = size or default_size(env, to)
    result = resample(env, layout, size, density=density)
    t2 = time.perf_counter()
    files = write_envmap(out, result, packing=to if layout == "cube" and to != "cube" else None, exposure=exposure,
                         fmt=fmt, overrange=overrange)
    t3 = time.perf_counter()
    before, after = env.mean_radiance(), result.mean_radiance()
    summary = {
        "input": src,
        "from": env.layout,
        "to": to,
        "size": size,
        "files": files,
        "mean_radiance_in": before.tolist(),
        "mean_radiance_out": after.tolist(),
        "seconds": {"read": round(t1 - t0, 4), "resample": round(t2 - t1, 4), "write": round(t3 - t2, 4)},
    }
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        click.echo(f"{src} ({env.layout} {env.width}x{env.height}) -> {', '.join(files)} ({to} {size}) in {t3 - t0:.2f} s")
