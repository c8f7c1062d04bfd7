"""`bake lookup OUT`: the fitted GGX lookup table into a prefiltered chain (fit -> write), and the
shader snippets that read it (OUT's stem + .glsl / .hlsl).

Per (n.v, roughness) cell (the DFG table's axes), the direction bent from R towards N and the level
offset (roughness units) that make the split sum L_pre(dir, lod) * DFG match the full GGX BRDF with
the real view direction over a set of environments (bake/products/lookup/, docs/lookup.md). The
output format follows OUT's extension: .ktx2 / .dds (rg16f for (t, dr), rgba16f for the two-tap
(t1, t2, dr); --format rg32f / rgba32f for float), .exr (half, or float with --format rgba32f),
.json, .h. Every image and texture goes through the one range policy (--overrange).
"""

import click

from bake.cli.commands._common import InputSpec, OutputPath, product_options
from bake.cli.commands._output import overrange_option
from bake.products import lookup
from bake.writers.brdf_table import TEXTURE_EXTS, TEXTURE_FORMATS, check_output, texture_format
from bake.products.lookup.write import EXTS


@click.command()
@click.argument("out", type=OutputPath())
@product_options("lookup", "size", "taps", "chain_size", "mapping")
@click.option("--env", "envs", type=InputSpec(), multiple=True, metavar="SOURCE",
              help="A fitting environment (repeatable; any input `bake convert` reads) "
                   f"[default: {', '.join(lookup.FIT_ENVS)}].")
@click.option("--format", "fmt", type=click.Choice(TEXTURE_FORMATS), default=None,
              help=".ktx2 / .dds texel format [default: rg16f for 1 tap, rgba16f for 2]; .exr: rgba16f (half, "
                   "default) or rgba32f (float).")
@click.option("--zstd", is_flag=True, help="KTX2 only: zstd supercompression.")
@click.option("--dds-header", type=click.Choice(["dx10", "legacy"]), default=None,
              help="DDS only: legacy D3DFMT header (rgba16f/rgba32f) [default: dx10].")
@overrange_option
def command(out, size, taps, chain_size, mapping, envs, fmt, zstd, dds_header, overrange):
    """Fit the GGX lookup table (bent direction, level offset) and write it with GLSL / HLSL snippets."""
    import time

    from bake.fileio import check_writable
    from bake.products import get
    from bake.products.lookup.write import snippet_paths

    ext = check_output(out, EXTS, fmt, zstd, dds_header)
    envs = list(envs) or list(lookup.FIT_ENVS)
    lookup.validate(size, taps, envs, chain_size, mapping)
    if ext in TEXTURE_EXTS:
        texture_format(len(lookup.channels(taps)), fmt, out)
    for path in snippet_paths(out):
        check_writable(path)
    product = get("lookup")
    t0 = time.perf_counter()
    files = [e for e in envs if not e.startswith("procedural:")]
    arrays, stored, _ = product.build({"size": size, "taps": taps, "envs": envs, "chain_size": chain_size,
                                       "mapping": mapping, "files": files}, None)
    seconds = time.perf_counter() - t0
    written = product.write(out, arrays, stored, {"texel_format": fmt, "overrange": overrange, "zstd": zstd,
                                                  "dds_header": dds_header})
    fit = stored["fit"]
    click.echo(f"lookup {taps} tap {size}x{size}, {len(envs)} environments: {seconds:.2f} s, median cell error "
               f"{fit['median_plain_error']:.4f} (plain) -> {fit['median_fit_error']:.4f} (fitted) -> {', '.join(written)}")
