"""bake info IN: what a file is, what was assumed about it, and its radiance statistics."""

import json

import click

from bake.cli.commands._common import InputSpec, input_options


@click.command(name="info")
@click.argument("src", metavar="IN", type=InputSpec())
@click.option("--json", "as_json", is_flag=True, help="Print machine-readable JSON.")
@input_options
def command(src, as_json, from_layout, nonfinite, colorspace, working_space):
    """Describe IN: detected layout, size, colour space, min/max/mean radiance, dynamic range,
    and the number of non-finite or negative pixels (counted, never an error here)."""
    from bake import ingest

    # Non-finite pixels are counted here, never fatal: `error` reads as `zero` (logged).
    env = ingest.load(src, from_layout=from_layout, nonfinite="zero" if nonfinite == "error" else nonfinite,
                      colorspace=colorspace, working=working_space)
    bad = env.meta.get("nonfinite_fixed", 0)
    report = {"input": src, **env.stats(), "nonfinite_or_negative": bad}
    for key in ("file_format", "pixel_type", "channels", "colorspace", "colorspace_assumed", "working_space", "packing", "layout_detected"):
        if key in env.meta:
            report[key] = env.meta[key]
    if as_json:
        click.echo(json.dumps(report, indent=2))
        return
    rows = [
        ("layout", f"{report['layout']}{' (' + report['packing'] + ')' if 'packing' in report else ''}"
                   f"{' detected from aspect ratio' if report.get('layout_detected') else ''}"),
        ("size", f"{report['faces']} face(s) of {report['width']}x{report['height']}"),
        ("colour space", f"{report.get('colorspace', '?')} ({report.get('colorspace_assumed', '')}) -> {report.get('working_space', '')}"),
        ("min", _fmt(report["min"])),
        ("max", _fmt(report["max"])),
        ("mean (solid-angle weighted)", _fmt(report["mean"])),
        ("dynamic range", f"{report['dynamic_range']:.4g} (max / min non-zero luminance)"),
        ("non-finite or negative", str(bad)),
    ]
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        click.echo(f"{k:<{width}}  {v}")


def _fmt(rgb):
    return " ".join(f"{x:.6g}" for x in rgb)
