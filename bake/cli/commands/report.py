"""`bake report [--env IN ...] [--size small|full] [--json-only] OUT_DIR`: sweep every product's
quality knobs, measure error against the exact reference and time (bake/analysis/report/).

read every IN -> measure (nothing written yet) -> write report.json, report.md and the PNG
figures into OUT_DIR, each file atomically. A bad IN fails before any measurement.
"""

import time
from pathlib import Path

import click

from bake.cli.commands._common import input_options, load_input, require_plots
from bake.errors import ConfigError
from bake.analysis.report.common import SIZES

DEFAULT_ENV = "procedural:sky"


def check_out_dir(out_dir):
    """OUT_DIR: an existing folder, or a new one whose parent exists (created when writing)."""
    p = Path(out_dir)
    if p.exists() and not p.is_dir():
        raise ConfigError(out_dir, "is a file (expected a folder for the report)")
    parent = p if p.exists() else (p.parent if str(p.parent) else Path("."))
    if not parent.exists():
        raise ConfigError(out_dir, f"parent folder {parent} does not exist (expected an existing folder)")
    import os

    if not os.access(parent, os.W_OK):
        raise ConfigError(out_dir, f"folder {parent} is not writable")
    return p


@click.command(name="report")
@click.argument("out_dir", metavar="OUT_DIR")
@click.option("--env", "envs", multiple=True, metavar="IN",
              help=f"Environment to measure the specular and irradiance products on (repeatable) [default: {DEFAULT_ENV}].")
@click.option("--size", type=click.Choice(SIZES), default="small", show_default=True,
              help="small: seconds (CI); full: the machine's quoted figures (minutes).")
@click.option("--json-only", is_flag=True, help="Write report.json only (no Markdown, no figures).")
@click.option("--only", "only", multiple=True, metavar="SECTION",
              help="Measure only this section (repeatable): a product with a sweep (its name: specular, lightmap, ...) "
                   "or one of bake.analysis.report.SECTIONS; an unknown name is refused with the whole list.")
@input_options
def command(out_dir, envs, size, json_only, only, from_layout, nonfinite, colorspace, working_space):
    """Measure what accuracy costs in time: every product's settings, their error against an exact
    reference, their time and the Pareto front; report.json, report.md and plots in OUT_DIR."""
    out = check_out_dir(out_dir)
    if not json_only:
        require_plots(out_dir, "--json-only")
    specs = list(envs) or [DEFAULT_ENV]
    loaded = [load_input(s, from_layout, nonfinite, colorspace, working_space) for s in specs]
    from bake.analysis import report

    t0 = time.perf_counter()

    def say(msg):
        click.echo(f"report: {msg} (at {time.perf_counter() - t0:.1f} s)", err=True)

    rep, figures = report.run(loaded, size, labels=specs, progress=say, draw=not json_only, only=list(only) or None)
    out.mkdir(exist_ok=True)
    files = report.write(out, rep, figures, json_only=json_only)
    for p in rep["presets"]["measured"]:
        env = f" [{p['env']}]" if p["env"] else ""
        click.echo(f"{p['product']}{env} {p['preset']}: {p['setting']}, error {p['error']:.3g}, {p['seconds']:.3g} s")
    click.echo(f"wrote {len(files)} files to {out}")
