"""bake convert IN OUT --to LAYOUT [--size N]: change an environment's layout.

OUT by extension: an image (.exr .hdr .pfm .tif, PNG/JPEG previews; bake.writers.envmap), or a
.ktx2 / .dds texture (bake.writers.texture, one mip level: a cube map for --to cube, a 2D texture
for a one-face layout), whose --format may be bc6h (--bc6h: the encoder's profile). read -> build
-> write through the convert product (bake/products/convert/product.py), as a config run does.
"""

import json
import time

import click

from bake import runtime
from bake.cli.commands._common import InputSpec, OutputPath, input_options, load_input
from bake.cli.commands._output import bc6h_option, check_bc6h, overrange_option, texture_format_option
from bake.writers.envmap import TARGETS


def default_size(env, to):
    """A destination size that keeps about the source's texel solid angle. How many texels a layout
    has per size^2 follows from its module (faces, face shape, pi/4 for the disk layouts), and the
    size keeps the layout's size rule (even where it needs one)."""
    import numpy as np

    from bake import layouts
    from bake.products.convert.product import layout_of

    lay = layouts.get(layout_of(to))
    probe = 1024
    h, w = lay.face_shape(probe)
    per_size2 = lay.faces * h * w / probe**2 * (np.pi / 4 if lay.disk else 1.0)
    n = int(round(np.sqrt(env.faces * env.width * env.height / per_size2)))
    if lay.even_size:
        n += n % 2
    return max(n, 2 if lay.even_size else 1)


@click.command(name="convert")
@click.argument("src", metavar="IN", type=InputSpec())
@click.argument("out", metavar="OUT", type=OutputPath())
@click.option("--to", "to", type=click.Choice(TARGETS), required=True, help="Destination layout or cube packing.")
@click.option("--size", type=click.IntRange(min=1), default=None,
              help="Face width (lat-long: full width). Default keeps the source's texel density.")
@click.option("--density", type=click.FloatRange(1.0, 16.0), default=2.0, show_default=True,
              help="Sub-samples per source texel side inside each destination texel's footprint.")
@click.option("--exposure", type=float, default=0.0, show_default=True, help="Stops, for PNG/JPEG previews only.")
@texture_format_option
@bc6h_option
@overrange_option
@click.option("--json", "as_json", is_flag=True, help="Print what was done as JSON.")
@input_options
def command(src, out, to, size, density, exposure, fmt, bc6h, overrange, as_json, from_layout, nonfinite, colorspace,
            working_space):
    """Convert IN to another layout, filtered by each destination texel's footprint.

    OUT's extension picks the format (EXR, HDR, PFM, TIFF; PNG/JPEG as tone-mapped previews;
    KTX2 / DDS: a cube map for --to cube, a 2D texture for a one-face layout; --format bc6h there).
    Use {face} in OUT for one file per cube face (px nx py ny pz nz) or paraboloid face.
    Values OUT cannot hold fail (--overrange clamp clamps them; --format rgba32f keeps them in EXR).
    """
    from pathlib import Path

    from bake.products import get
    from bake.products.convert.product import TEXTURE_EXTS, texture_kind

    # every output setting fails before any work: --bc6h / --format bc6h against OUT, and what
    # the OUT's container can hold (a texture: the layout; an image: the pixel type)
    check_bc6h(fmt, bc6h, out)
    ext = Path(out).suffix.lower()
    if ext in TEXTURE_EXTS:
        texture_kind(to, ext, "--to")
    else:
        from bake.writers.image import pixel_type

        pixel_type(out, fmt)
    t0 = time.perf_counter()
    # warp's import overlaps the read (as in specular), unless the kernels recorded by an earlier
    # run launch without it (bake.native)
    runtime.preload(native_kernels=("bake.kernels.resample", "bake.kernels.chain"))
    env = load_input(src, from_layout, nonfinite, colorspace, working_space)
    t1 = time.perf_counter()
    size = size or default_size(env, to)
    product = get("convert")  # read -> build -> write through the product, as a config run does
    arrays, meta, _ = product.build({"to": to, "size": size, "density": density}, env)
    result = product.load(arrays, meta)
    t2 = time.perf_counter()
    files = product.write(out, arrays, meta, {"pixel_format": fmt, "bc6h": bc6h, "overrange": overrange,
                                              "exposure": exposure})
    t3 = time.perf_counter()
    if as_json:  # the means only where they are printed: ~70 ms each for a 2k map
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
        click.echo(json.dumps(summary, indent=2))
    else:
        click.echo(f"{src} ({env.layout} {env.width}x{env.height}) -> {', '.join(files)} ({to} {size}) in {t3 - t0:.2f} s")
