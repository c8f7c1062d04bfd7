"""bake irradiance IN OUT --basis LIST: diffuse irradiance as SH and the other bases, or the exact
irradiance map; `--report` prints each basis's error against the exact convolution.

OUT by extension: .json (every basis's coefficients and conventions) or .h (a C header of the
same numbers), both through bake/writers/tables.py; or, when the only basis is `cube` or
`octahedral`, the map itself: .ktx2 / .dds (a cube, or a 2D octahedral texture, via
bake.writers.texture.write_texture with --format / --zstd / --dds-header / --overrange), .exr
(cube: OpenEXR envmap=cube via write_texture; octahedral: a plain image), or .hdr .pfm .tif.
With .json / .h, a requested map is written beside OUT as <stem>.<basis>.exr. Every map goes
through the one range policy (--overrange; --format rgba32f for float EXR pixels).
"""

import json
import re
import time
from pathlib import Path

import click
import numpy as np

from bake.cli.commands._common import InputSpec, OutputPath, input_options, load_input
from bake.cli.commands._output import IMAGE_PIXEL_FORMATS, OVERRANGE_HELP
from bake.errors import ConfigError
from bake.products.irradiance.write import HEADER_NAME, header_arrays, header_conventions  # noqa: F401
from bake.writers.packing import OVERRANGE_POLICIES

IMAGE_EXTS = (".exr", ".hdr", ".pfm", ".tif", ".tiff")
TEXTURE_EXTS = (".ktx2", ".dds")
TABLE_EXTS = (".json", ".h")
MAP_FORMATS = ("rgba16f", "rgba32f", "b10g11r11", "e5b9g9r9")


def _parse_normal(text):
    try:
        v = [float(x) for x in re.split(r"[,\s]+", text.strip()) if x]
    except ValueError:
        v = []
    if len(v) != 3:
        raise ConfigError("--normal", f"{text!r} is not three numbers (expected e.g. 0,0,1)")
    return tuple(v)


def _check_map_output(out, ext, name):
    """An irradiance map alone in OUT: a texture (.ktx2 .dds, .exr for a cube) or an image."""
    if ext in TEXTURE_EXTS or (ext == ".exr" and name == "cube"):
        return "texture"
    return "envmap"  # .hdr .pfm .tif, and an octahedral .exr (OpenEXR has no octahedral envmap)


def write_map(out, ext, fitted, fmt, overrange, zstd=False, dds_header=None):
    """Write one irradiance map (a single mip) by OUT's extension. Returns the paths."""
    from bake.writers.envmap import write_envmap
    from bake.writers.texture import write_texture

    env = fitted.envmap
    if _check_map_output(out, ext, fitted.name) == "envmap":
        return [str(p) for p in write_envmap(out, env, fmt=fmt, overrange=overrange)]
    kind = "cube" if env.layout == "cube" else "2d"
    level = env.data if kind == "cube" else env.data[0]
    opts = {}
    if ext == ".dds":
        opts["dds_header"] = dds_header or "dx10"
    md = {"bake.product": f"irradiance {fitted.name}", "bake.units": "irradiance E, not divided by pi"}
    return [str(p) for p in write_texture(out, [level], kind=kind, fmt=fmt or "rgba16f", metadata=md,
                                          supercompress="zstd" if zstd else None, overrange=overrange, **opts)]


@click.command(name="irradiance")
@click.argument("src", metavar="IN", type=InputSpec())
@click.argument("out", metavar="OUT", type=OutputPath())
@click.option("--basis", "basis", default="sh2", show_default=True, metavar="LIST",
              help="Comma list of: sh1 sh2 sh3 sh4 ambient_cube hl2 hemisphere ahd sgK (e.g. sg12) hbasis4 hbasis6 "
                   "cube octahedral, or 'all'.")
@click.option("--window", type=click.Choice(["none", "hanning", "lanczos", "auto"]), default="none", show_default=True,
              help="SH deringing window; auto = the weakest that makes the irradiance non-negative.")
@click.option("--frame", type=click.Choice(["yup", "rh", "zup"]), default="yup", show_default=True,
              help="Axes of the coefficients: yup = bake/glTF world (+Y up, -Z forward), rh = Ramamoorthi & "
                   "Hanrahan prefilter.c (z = forward = world -Z), zup = right-handed Z up.")
@click.option("--normal", default="0,0,1", show_default=True,
              help="Surface normal (in --frame) of the hemispherical bases hl2, hbasis4, hbasis6.")
@click.option("--size", type=click.IntRange(min=1), default=32, show_default=True, help="Face width of cube / octahedral maps.")
@click.option("--sg-sharpness", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Sharpness lambda of the fixed SG lobes (default K / pi).")
@click.option("--format", "fmt", type=click.Choice(MAP_FORMATS), default=None,
              help="Texel format of a .ktx2 / .dds map (.exr, .tif and the .exr maps beside a .json / .h: "
                   "rgba16f or rgba32f) [default: rgba16f; .tif: rgba32f].")
@click.option("--zstd", is_flag=True, help="KTX2 only: zstd supercompression.")
@click.option("--dds-header", type=click.Choice(["dx10", "legacy"]), default=None,
              help="DDS only: legacy writes D3DFMT 113/116 without a DX10 header (rgba16f/rgba32f) [default: dx10].")
@click.option("--overrange", type=click.Choice(OVERRANGE_POLICIES), default="error", show_default=True,
              help=OVERRANGE_HELP)
@click.option("--report", is_flag=True, help="Print relative RMSE, max error and time of every basis vs the exact convolution.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@input_options
def command(src, out, basis, window, frame, normal, size, sg_sharpness, fmt, zstd, dds_header, overrange, report, as_json,
            from_layout, nonfinite, colorspace, working_space):
    """Bake diffuse irradiance of IN into OUT (.json, .h, or a map for --basis cube|octahedral:
    .ktx2 .dds .exr .hdr).

    All values are irradiance E (not divided by pi) unless named radiance; see docs/irradiance.md.
    """
    from bake.products import irradiance as P
    from bake.writers import tables
    out_path = Path(out)
    ext = out_path.suffix.lower()
    names = P.basis_names() if basis.strip().lower() == "all" else P.parse_bases(basis)
    maps = [n for n in names if n in P.MAP_BASES]
    if ext in IMAGE_EXTS or ext in TEXTURE_EXTS:
        if len(names) != 1 or not maps:
            raise ConfigError(out, f"an image holds one irradiance map (expected --basis cube or octahedral, got {','.join(names)})")
        as_texture = _check_map_output(out, ext, maps[0]) == "texture"
    elif ext in TABLE_EXTS:
        as_texture = False
    else:
        raise ConfigError(out, f"unknown output extension {ext!r} (expected .json, .h, or .ktx2/.dds/.exr/.hdr for a map)")
    if (zstd or dds_header) and not as_texture:
        raise ConfigError(out, "--zstd and --dds-header apply to a .ktx2 / .dds map")
    if fmt and not as_texture:
        from bake.writers.image import pixel_type

        if not maps:
            raise ConfigError("--format", "applies to an irradiance map (expected --basis cube or octahedral with it)")
        if fmt not in IMAGE_PIXEL_FORMATS:
            raise ConfigError("--format", f"an image map holds {' or '.join(IMAGE_PIXEL_FORMATS)}, not {fmt} "
                                          f"(write .ktx2 or .dds for it)")
        pixel_type(out if ext in IMAGE_EXTS else "map.exr", fmt)
    if zstd and ext != ".ktx2":
        raise ConfigError("--zstd", f"zstd supercompression is a KTX2 feature (expected OUT .ktx2, got {ext})")
    if dds_header and ext != ".dds":
        raise ConfigError("--dds-header", f"applies to .dds output only (got {ext})")
    if ext == ".exr" and fmt not in (None, "rgba16f", "rgba32f"):
        raise ConfigError("--format", f"OpenEXR holds half or float channels, not {fmt} (expected rgba16f or rgba32f)")

    t0 = time.perf_counter()
    env = load_input(src, from_layout, nonfinite, colorspace, working_space)
    t1 = time.perf_counter()
    settings = P.Settings(window=window, frame=frame, normal=_parse_normal(normal), size=size, sg_sharpness=sg_sharpness)
    results, ctx = P.bake(env, names, settings, exact=report)
    t2 = time.perf_counter()

    targets = {}
    for name in maps:
        if ext in TABLE_EXTS:  # beside OUT
            targets[name] = (str(out_path.with_name(f"{out_path.stem}.{name}.exr")), ".exr")
        else:
            targets[name] = (out, ext)
        results[name].data["file"] = targets[name][0]
    rows = P.report(ctx, results) if report else None
    doc = {
        "input": src,
        "layout": env.layout,
        "size": [env.width, env.height],
        "frame": frame,
        "frame_matrix": P.frame_matrix(frame).tolist(),
        "units": "irradiance E = int L max(n.w, 0) dw, not divided by pi (radiance where named)",
        "bases": {name: r.data for name, r in results.items()},
    }
    if rows is not None:
        doc["report"] = rows
    from bake.fileio import atomic_set

    files = []
    with atomic_set():  # the maps and the table that names them are renamed into place together, or none is
        for name in maps:
            target, target_ext = targets[name]
            files += write_map(target, target_ext, results[name], fmt, overrange, zstd, dds_header)
        if ext == ".json":
            tables.write_json(out, doc)
            files.append(out)
        elif ext == ".h":
            arrays, notes = header_arrays(doc)
            tables.write_c_header(out, HEADER_NAME, arrays, header_conventions(doc, notes))
            files.append(out)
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
