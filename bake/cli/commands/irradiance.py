"""bake irradiance IN OUT --basis LIST: diffuse irradiance as SH and the other bases, or the exact
irradiance map; `--report` prints each basis's error against the exact convolution.

read -> build -> write through the irradiance product (bake/products/irradiance/product.py), as a
config run does. OUT by extension: .json (every basis's coefficients and conventions) or .h (a C
header of the same numbers), both through bake/writers/tables.py; or, when the only basis is
`cube` or `octahedral`, the map itself: .ktx2 / .dds (a cube, or a 2D octahedral texture, via
bake.writers.texture.write_texture with --format / --zstd / --dds-header / --overrange), .exr
(cube: OpenEXR envmap=cube via write_texture; octahedral: a plain image), or .hdr .pfm .tif;
`--format bc6h` (.ktx2 / .dds) stores BC6H blocks, `--bc6h` picking the encoder's profile.
With .json / .h, a requested map is written beside OUT as <stem>.<basis>.exr
(bake/products/irradiance/write.py). Every map goes through the one range policy (--overrange;
--format rgba32f for float EXR pixels).
"""

import json
import re
import time

import click

from bake import runtime
from bake.cli.commands._common import InputSpec, OutputPath, input_options, load_input, product_options
from bake.cli.commands._output import OVERRANGE_HELP, bc6h_option
from bake.errors import ConfigError
from bake.products.irradiance.write import MAP_FORMATS, check_output, report_rows


def _parse_normal(text):
    try:
        v = [float(x) for x in re.split(r"[,\s]+", text.strip()) if x]
    except ValueError:
        v = []
    if len(v) != 3:
        raise ConfigError("--normal", f"{text!r} is not three numbers (expected e.g. 0,0,1)")
    return tuple(v)


# Generated from the irradiance product's Settings (bake.products.irradiance.product): the options
# whose config key has the same name, meaning and default (their help is the command's own, and
# --size / --sg-sharpness keep their ranges as usage errors). Declared here: --basis (a comma
# list, or `all`; the config's `bases` is a list), --normal (a text "x,y,z"; the config's a list),
# --format (texture formats too), --bc6h (bake.cli.commands._output's, as every command's),
# --report (prints the report and writes it into a .json: the config's `report` only measures the
# error).
@click.command(name="irradiance")
@click.argument("src", metavar="IN", type=InputSpec())
@click.argument("out", metavar="OUT", type=OutputPath())
@click.option("--basis", "basis", default="sh2", show_default=True, metavar="LIST",
              help="Comma list of: sh1 sh2 sh3 sh4 ambient_cube hl2 hemisphere ahd sgK (e.g. sg12) hbasis4 hbasis6 "
                   "cube octahedral, or 'all'.")
@product_options("irradiance", "window", "frame",
                 window={"help": "SH deringing window; auto = the weakest that makes the irradiance non-negative."},
                 frame={"help": "Axes of the coefficients: yup = bake/glTF world (+Y up, -Z forward), rh = Ramamoorthi & "
                                "Hanrahan prefilter.c (z = forward = world -Z), zup = right-handed Z up."})
@click.option("--normal", default="0,0,1", show_default=True,
              help="Surface normal (in --frame) of the hemispherical bases hl2, hbasis4, hbasis6.")
@product_options("irradiance", "size", "sg_sharpness",
                 size={"type": click.IntRange(min=1)},
                 sg_sharpness={"type": click.FloatRange(min=0.0, min_open=True),
                               "help": "Sharpness lambda of the fixed SG lobes (default K / pi)."})
@click.option("--format", "fmt", type=click.Choice(MAP_FORMATS), default=None,
              help="Texel format of a .ktx2 / .dds map (.exr, .tif and the .exr maps beside a .json / .h: "
                   "rgba16f or rgba32f; bc6h: .ktx2 / .dds only) [default: rgba16f; .tif: rgba32f].")
@bc6h_option
@click.option("--zstd", is_flag=True, help="KTX2 only: zstd supercompression.")
@click.option("--dds-header", type=click.Choice(["dx10", "legacy"]), default=None,
              help="DDS only: legacy writes D3DFMT 113/116 without a DX10 header (rgba16f/rgba32f) [default: dx10].")
@product_options("irradiance", "overrange", overrange={"help": OVERRANGE_HELP})
@click.option("--report", is_flag=True, help="Print relative RMSE, max error and time of every basis vs the exact convolution.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@input_options
def command(src, out, basis, window, frame, normal, size, sg_sharpness, fmt, bc6h, zstd, dds_header, overrange, report,
            as_json, from_layout, nonfinite, colorspace, working_space):
    """Bake diffuse irradiance of IN into OUT (.json, .h, or a map for --basis cube|octahedral:
    .ktx2 .dds .exr .hdr).

    All values are irradiance E (not divided by pi) unless named radiance; see docs/irradiance.md.
    """
    from bake.products import get
    from bake.products import irradiance as P

    names = P.basis_names() if basis.strip().lower() == "all" else P.parse_bases(basis)
    check_output(out, names, fmt, zstd, dds_header, bc6h)  # every output setting, before the read
    normal = _parse_normal(normal)

    t0 = time.perf_counter()
    # warp's import overlaps the read (as in specular), unless the recorded kernels launch
    # without it (bake.native)
    runtime.preload(native_kernels=("bake.kernels.sh",))
    env = load_input(src, from_layout, nonfinite, colorspace, working_space)
    t1 = time.perf_counter()
    product = get("irradiance")
    arrays, meta, _ = product.build({"bases": names, "window": window, "frame": frame, "normal": list(normal),
                                     "size": size, "sg_sharpness": sg_sharpness, "report": report}, env)
    t2 = time.perf_counter()
    rows = report_rows(meta)
    files = product.write(out, arrays, meta, {"texel_format": fmt, "bc6h": bc6h, "overrange": overrange, "zstd": zstd,
                                              "dds_header": dds_header, "report": report, "map_names": "path"},
                          source_label=src)
    t3 = time.perf_counter()
    summary = {"input": src, "bases": names, "files": files,
               "seconds": {"read": round(t1 - t0, 4), "bake": round(t2 - t1, 4), "write": round(t3 - t2, 4)}}
    if rows is not None:
        summary["report"] = rows
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    if rows is not None:
        click.echo(P.format_report(rows))
    click.echo(f"{src} ({env.layout} {env.width}x{env.height}) -> {', '.join(files)} ({','.join(names)}) in {t3 - t0:.2f} s")
