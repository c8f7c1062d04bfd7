"""`bake dfg OUT`: the split-sum DFG lookup table (read -> build -> write).

The output format follows OUT's extension: .exr (half float), .png (16-bit, values in [0, 1]
only), .json, .h. Two-channel kinds are padded with a zero third channel in image files.
"""

from pathlib import Path

import click
import numpy as np

from bake.errors import FormatError
from bake.products import dfg

EXTS = (".exr", ".png", ".json", ".h")


def write_table(path, table, meta, name):
    """Write a BRDF table (H, W, C) float array with its metadata by `path`'s extension."""
    from bake.writers import tables
    from bake.writers.image import write_image

    path = Path(path)
    ext = path.suffix.lower()
    conventions = "\n".join(f"{k}: {v}" for k, v in meta["conventions"].items())
    if ext in (".exr", ".png"):
        pixels = table if table.shape[2] != 2 else np.concatenate([table, np.zeros_like(table[..., :1])], axis=2)
        if ext == ".png":
            lo, hi = float(table.min()), float(table.max())
            if lo < 0.0 or hi > 1.0:
                raise FormatError(path, f"values span [{lo:.4g}, {hi:.4g}]; a PNG holds [0, 1] (use .exr, .json or .h)")
            write_image(path, pixels, bits=16, srgb=False)
        else:
            write_image(path, pixels, dtype="half", attrs={"bake:conventions": conventions})
    elif ext == ".json":
        tables.write_json(path, {**meta, "table": table})
    elif ext == ".h":
        tables.write_c_header(path, name, {"table": table}, conventions)
    else:
        raise FormatError(path, f"unknown extension {ext!r} (expected one of {' '.join(EXTS)})")


@click.command()
@click.argument("out", type=click.Path(dir_okay=False))
@click.option("--size", default=dfg.DEFAULT_SIZE, show_default=True, help="Table width = height (texels).")
@click.option("--samples", default=dfg.DEFAULT_SAMPLES, show_default=True, help="Hammersley points per texel.")
@click.option("--kind", type=click.Choice(dfg.KINDS), default="all", show_default=True)
def command(out, size, samples, kind):
    """Bake the split-sum DFG table: single (A, B), multiscatter (B, A+B), cloth (C) or all."""
    table, meta = dfg.build(size=size, samples=samples, kind=kind)
    write_table(out, table, meta, name=f"bake_dfg_{kind}")
    click.echo(f"dfg {kind} {size}x{size}, {samples} samples: {meta['seconds']:.2f} s -> {out}")
