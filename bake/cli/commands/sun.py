"""`bake sun IN OUT.json [--residual OUT.exr]`: the compact dominant sources of IN (usually one sun)
as analytic disk lights, and the residual environment with each source's hole filled from the sky
around it (bake/ingest/sun.py: the rules, and why a source is refused).

OUT.json: the lights (direction in bake's world frame, angular radius, radiance, illuminance RGB and
lux, power, fraction of the environment's power), the sources refused and why, and the thresholds.
--residual: the residual as a lat-long image (any image extension bake.writers.envmap writes), its
range checked by --overrange / --format like `bake convert`. Both are written as one set: either
both files are new, or neither changed.
"""

import json

import click

from bake.cli.commands._common import InputSpec, OutputPath, input_options, load_input
from bake.cli.commands._output import image_format_option, overrange_option
from bake.ingest import sun


@click.command(name="sun")
@click.argument("src", metavar="IN", type=InputSpec())
@click.argument("out", metavar="OUT.json", type=OutputPath())
@click.option("--residual", type=OutputPath(), default=None, metavar="OUT.exr",
              help="Also write the residual environment (lat-long; the sources removed and filled).")
@click.option("--max-radius", type=float, default=sun.MAX_RADIUS_DEG, show_default=True,
              help="Compact: a source fits a cap of this angular radius (degrees).")
@click.option("--min-contrast", type=float, default=sun.MIN_CONTRAST, show_default=True,
              help="A source's mean luminance over the median of the ring around it, at least.")
@click.option("--min-fraction", type=float, default=sun.MIN_FRACTION, show_default=True,
              help="A source's share of the environment's luminous power, at least.")
@click.option("--max-sources", type=click.IntRange(1, 16), default=sun.MAX_SOURCES, show_default=True,
              help="Lights extracted at most.")
@image_format_option
@overrange_option
@input_options
def command(src, out, residual, max_radius, min_contrast, min_fraction, max_sources, fmt, overrange, from_layout,
            nonfinite, colorspace, working_space):
    """Extract IN's sun(s) as disk lights (JSON) and, with --residual, the environment without them."""
    import math
    from pathlib import Path

    from bake.errors import ConfigError
    from bake.fileio import atomic_set
    from bake.writers.envmap import write_envmap

    if Path(out).suffix.lower() != ".json":
        raise ConfigError(out, f"unknown extension {Path(out).suffix or '(none)'!r} (expected .json)")
    for name, value, lo in (("--min-contrast", min_contrast, 1.0), ("--min-fraction", min_fraction, 0.0)):
        if not (math.isfinite(value) and value >= lo) or (name == "--min-fraction" and value > 1.0):
            raise ConfigError(name, f"{value} (expected a finite number {'in [0, 1]' if lo == 0.0 else '>= 1'})")
    if not (math.isfinite(max_radius) and 0.0 < max_radius < 45.0):
        raise ConfigError("--max-radius", f"{max_radius} degrees (expected > 0 and < 45)")
    env = load_input(src, from_layout, nonfinite, colorspace, working_space)
    ex = sun.extract(env, max_radius_deg=max_radius, min_contrast=min_contrast, min_fraction=min_fraction,
                     max_sources=max_sources, where=src)
    doc = ex.as_json(env.luma())
    doc["input"] = str(src)
    if residual:
        doc["residual"]["path"] = str(residual)
    text = json.dumps(doc, indent=1, allow_nan=False) + "\n"
    with atomic_set() as files:
        if residual:
            write_envmap(residual, ex.residual, fmt=fmt, overrange=overrange)
        files.write_text(Path(out), text)
    if ex.lights:
        for L in doc["lights"]:
            d = L["direction"]
            click.echo(f"sun: direction ({d[0]:+.4f}, {d[1]:+.4f}, {d[2]:+.4f}), radius {L['angular_radius_deg']:.3f} deg, "
                       f"{L['illuminance_lux']:.4g} lux, {100 * L['fraction_of_power']:.3g} % of the power -> {out}")
    else:
        click.echo(f"no compact dominant source in {src} -> {out}")
    for r in doc["refused"]:
        click.echo(f"not extracted: {r['reason']}")
