"""`bake preview IN [OUT.png]`: spheres from roughness 0 to 1, metal and dielectric, lit by the baked
products through the split sum, beside a brute-force rendering of the same spheres (bake/analysis/preview.py).

OUT: .png (labelled: split sum | brute force | relative difference, tone mapped x 2^EV, clamp,
sRGB) or .exr (linear radiance in float pixels, split sum | brute force side by side, no labels).
`--json` prints the per-sphere errors and settings on stdout (or writes them to a file with
`--json FILE`). `--sun extract`: the split sum reads the products of the environment with its sun
removed (bake/ingest/sun.py) and shades the sun as an analytic disk light (representative point
for GGX, the exact disk irradiance for Lambert); the brute force still renders the original
environment (the real disk). `--supersample K`: K x K normals per pixel in both renderings. Both renderings pass the one range policy of the writers first (--overrange):
NaN is refused in either format, and +-inf in the EXR unless clamped.
"""

import json
from pathlib import Path

import click

from bake.analysis import preview
from bake.cli.commands._common import InputSpec, OutputPath, input_options, load_input, require_plots
from bake.cli.commands._output import overrange_option
from bake.errors import ConfigError

EXTS = (".png", ".exr")


@click.command()
@click.argument("src", metavar="IN", type=InputSpec())
@click.argument("out", metavar="[OUT]", required=False, default="preview.png", type=OutputPath())
@click.option("--size", default=preview.DEFAULT_SIZE, show_default=True, help="Pixels per sphere cell (side).")
@click.option("--columns", default=preview.DEFAULT_COLUMNS, show_default=True, help="Roughness steps, 0 to 1.")
@click.option("--exposure", type=float, default=None,
              help="Exposure in EV (x 2^EV before clamp + sRGB) [default: the brute force's mean sphere luminance -> 0.18].")
@click.option("--samples", default=preview.SAMPLES, show_default=True, help="Brute-force samples per pixel and lobe.")
@click.option("--spec-size", default=preview.SPEC_SIZE, show_default=True, help="Face width of the prefiltered chain.")
@click.option("--quality", type=click.Choice(["draft", "production", "reference"]), default=preview.SPEC_QUALITY,
              show_default=True, help="Prefilter quality of the chain.")
@click.option("--mapping", type=click.Choice(["linear", "filament", "unity"]), default="linear", show_default=True,
              help="Mip <-> roughness mapping of the chain (and of its lod lookup).")
@click.option("--irradiance", type=click.Choice(preview.IRRADIANCE), default="sh3", show_default=True,
              help="Diffuse term: SH3 with the automatic window, or the exact irradiance.")
@click.option("--supersample", type=click.IntRange(1, 8), default=preview.SUPERSAMPLE, show_default=True,
              help="Normals per pixel side (K x K per pixel in both renderings).")
@click.option("--sun", type=click.Choice(preview.SUN_MODES), default="keep", show_default=True,
              help="keep: the split sum reads the whole environment; extract: its sun as an analytic disk light "
                   "(bake sun) and the residual's products.")
@click.option("--sun-shading", type=click.Choice(preview.SUN_SHADINGS), default="representative_point",
              show_default=True, help="How the split sum shades an extracted sun's GGX lobe.")
@click.option("--lookup", type=click.Choice(preview.LOOKUPS), default="plain", show_default=True,
              help="How the split sum reads the prefiltered chain: plain L_pre(R, lod(r)); fitted: the fitted "
                   "lookup of `bake lookup` (a direction bent towards n and a lod offset per n.v and roughness; "
                   "its default table is fitted once, ~20 s, then cached).")
@click.option("--json", "json_out", is_flag=False, flag_value="-", default=None, metavar="[FILE]",
              help="Per-sphere errors and settings as JSON: on stdout, or into FILE.")
@overrange_option
@input_options
def command(src, out, size, columns, exposure, samples, spec_size, quality, mapping, irradiance, supersample, sun,
            sun_shading, lookup, json_out, overrange, from_layout, nonfinite, colorspace, working_space):
    """Preview spheres (roughness 0..1; metal, dielectric): split sum beside brute force."""
    from bake.fileio import check_writable, write_text

    ext = Path(out).suffix.lower()
    if ext not in EXTS:
        raise ConfigError(out, f"unknown extension {ext or '(none)'!r} (expected one of {' '.join(EXTS)})")
    preview.validate(size, columns, samples, spec_size, preview.DFG_SIZE, irradiance)
    if ext == ".png":
        require_plots(out, "OUT.exr")
    check_writable(out)
    if json_out not in (None, "-"):
        check_writable(json_out)
    env = load_input(src, from_layout, nonfinite, colorspace, working_space)
    result = preview.render(env, size=size, columns=columns, samples=samples, spec_size=spec_size,
                            spec_quality=quality, mapping=mapping, irradiance=irradiance, supersample=supersample,
                            sun=sun, sun_shading=sun_shading, lookup=lookup)
    from bake.writers.image import fit_pixels

    # .png: a tone-mapped preview (only NaN is refused); .exr: float pixels (preview.write)
    for key in ("split", "brute"):
        result[key] = fit_pixels(out, result[key], dtype="float" if ext == ".exr" else None, overrange=overrange)
    preview.write(result, out, exposure)
    doc = preview.summary(result)
    doc["exposure"] = preview.auto_exposure(result) if exposure is None else float(exposure)
    doc["tonemap"] = "x 2^EV, clamp to [0, 1], sRGB encode (bake.writers.image.tonemap_preview)"
    doc["output"] = str(out)
    if json_out == "-":
        click.echo(json.dumps(doc, indent=1))
        return
    if json_out:
        write_text(json_out, json.dumps(doc, indent=1) + "\n")
    err = result["errors"]
    sec = result["seconds"]
    lights = result["products"]["lights"]
    what = f", sun extracted ({len(lights)} light{'s' if len(lights) != 1 else ''})" if sun == "extract" else ""
    click.echo(f"preview {columns}x2 spheres, {size} px{what}: split vs brute mean error metal {err[0].mean():.3f}, "
               f"dielectric {err[1].mean():.3f} ({sum(sec.values()):.2f} s) -> {out}")
