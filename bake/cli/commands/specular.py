"""bake specular IN OUT --size N: a prefiltered specular chain, one mip per roughness.

read -> build -> write through the specular product (bake/products/specular/product.py: the
prefiltered chain and the input's radiance SH, then its writers by extension), as a config run
does. The container follows OUT's extension (docs/writers.md):

  .ktx2 / .dds   a cube (or an octahedral 2D texture) with the whole chain, --format rgba16f |
                 rgba32f | b10g11r11 | e5b9g9r9, --zstd (KTX2), --dds-header legacy (DDS,
                 rgba16f/rgba32f). KTX2 key/value data: bake.roughness (one perceptual roughness
                 per mip, JSON), bake.roughness_mapping, bake.alpha, bake.lobe and bake.sh
                 (order-2 radiance SH of IN, {"convention", "frame", "coefficients"}).
  .gltf / .glb   a complete EXT_lights_image_based light: the chain (linear mapping, down to
                 16x16, as the extension asks) as RGBD PNGs plus the irradiance SH in the
                 extension's convention (gltf_irradiance_coefficients), --intensity, --rotation.
  .exr           every level in one multi-part file (part `level<l>`, cube as --packing, default
                 hcross), `bake:roughness`, `bake:alpha`, `bake:mapping`, `bake:lobe` per part.
  {level} in OUT one file per level (any image format; `{face}` as well for one file per face).

--target gltf|filament|three|unity|unreal|generic-ktx2|generic-dds picks container, format,
mapping, chain length and SH convention (bake.writers.targets.TARGETS); OUT's extension must be
the target's container. Every file is written atomically; nothing is written when anything fails.
"""

import json
import os
import re
import time

import click

from bake import runtime
from bake.cli.commands._common import InputSpec, OutputPath, input_options, load_input, product_options
from bake.cli.commands._output import OVERRANGE_HELP, bc6h_option, check_bc6h
from bake.errors import ConfigError
from bake.products import specular as spec
from bake.products.specular.write import SPEC_FORMATS, plan_output
from bake.writers.targets import TARGETS


def _parse_rotation(text):
    """'x,y,z,w' -> a unit quaternion (glTF order)."""
    if text is None:
        return None
    try:
        q = [float(v) for v in re.split(r"[,\s]+", text.strip()) if v]
    except ValueError:
        q = []
    if len(q) != 4:
        raise ConfigError("--rotation", f"{text!r} is not four numbers (expected a quaternion x,y,z,w, e.g. 0,0,0,1)")
    n = sum(v * v for v in q) ** 0.5
    if not 0.999 < n < 1.001:
        raise ConfigError("--rotation", f"{text!r} has length {n:.4g} (expected a unit quaternion x,y,z,w)")
    return tuple(v / n for v in q)


# Generated from the specular product's Settings (bake.products.specular.product): the options whose
# config key has the same name, meaning and default. Declared here: --size (its range is a usage
# error, and the CLI has no first_mip), --quality (a config takes it from the run's preset),
# --min-size / --mapping (their default is the target's), --format (texture formats too).
@click.command(name="specular")
@click.argument("src", metavar="IN", type=InputSpec())
@click.argument("out", metavar="OUT", type=OutputPath())
@click.option("--size", type=click.IntRange(min=1), required=True, help="Face width of mip 0.")
@product_options("specular", "layout", "lobe",
                 lobe={"help": "ggx: specular; charlie: sheen (Estevez & Kulla 2017); lambert: cosine."})
@click.option("--quality", type=click.Choice(tuple(spec.QUALITY)), default="production", show_default=True,
              help="Sample-count preset; reference = exact convolution (slow: small sizes only).")
@product_options("specular", "samples",
                 samples={"type": click.IntRange(min=1),
                          "help": "Base samples per texel S: a level of roughness r gets S * 2^(8 r - 2) (GGX; "
                                  "2^(8 r - 1) for charlie and lambert); overrides --quality."})
@product_options("specular", "max_error", "regions")
@click.option("--min-size", type=click.IntRange(min=1), default=None,
              help="Smallest mip's face width [default: 1, or the target's, e.g. 16 for glTF].")
@click.option("--mapping", type=click.Choice(tuple(spec.MAPPINGS)), default=None,
              help="Mip <-> perceptual roughness mapping (docs/specular.md) [default: linear, or the target's].")
@click.option("--target", type=click.Choice(tuple(TARGETS)), default=None,
              help="Engine profile: container, format, mapping, chain length, SH convention (docs/writers.md).")
@click.option("--format", "fmt", type=click.Choice(SPEC_FORMATS), default=None,
              help="Texel format of .ktx2 / .dds (.exr and {level} images: rgba16f or rgba32f) [default: rgba16f].")
@bc6h_option
@click.option("--zstd", is_flag=True, help="KTX2 only: zstd supercompression.")
@click.option("--dds-header", type=click.Choice(["dx10", "legacy"]), default=None,
              help="DDS only: legacy writes D3DFMT 113/116 without a DX10 header (rgba16f/rgba32f) [default: dx10].")
@product_options("specular", "overrange", overrange={"help": OVERRANGE_HELP})
@click.option("--intensity", type=click.FloatRange(min=0.0), default=None, help="glTF only: the light's intensity [default: 1].")
@click.option("--rotation", default=None, metavar="X,Y,Z,W", help="glTF only: the light's rotation, a unit quaternion [default: 0,0,0,1].")
@product_options("specular", "packing",
                 packing={"help": "Cube packing in an .exr / image file (default hcross; faces needs {face} and {level} "
                                  "in OUT)."})
@click.option("--threads", type=click.IntRange(min=1), default=None, help="Kernel threads (default: $BAKE_THREADS or all cores).")
@click.option("--json", "as_json", is_flag=True, help="Print what was done as JSON.")
@input_options
def command(src, out, size, layout, lobe, quality, samples, max_error, regions, min_size, mapping, target, fmt, bc6h, zstd, dds_header,
            overrange,
            intensity, rotation, packing, threads, as_json, from_layout, nonfinite, colorspace, working_space):
    """Prefilter IN into a specular chain (one mip per roughness) and write it to OUT.

    OUT .ktx2 / .dds: a cube with the whole chain and, in KTX2, the SH and roughness per mip;
    .gltf / .glb: a complete EXT_lights_image_based light; .exr: one part per level.
    Mip 0 is the mirror; level l has perceptual roughness r(l) from --mapping and alpha = r^2.
    Use {level} in OUT for one file per level (and {face} for one file per cube face).
    """
    from bake.products import get

    t0 = time.perf_counter()
    quat = _parse_rotation(rotation)
    # every output setting is checked before the read (a bad one fails in milliseconds); the plan
    # settles the chain's mapping and length (a target's own)
    check_bc6h(fmt, bc6h, out if not target else None)
    plan = plan_output(out, size=size, layout=layout, lobe=lobe, mapping=mapping, min_size=min_size, target=target,
                       fmt=fmt, zstd=zstd, dds_header=dds_header, packing=packing, intensity=intensity, rotation=quat,
                       bc6h=bc6h)
    runtime.preload()  # warp's import overlaps the read
    env = load_input(src, from_layout, nonfinite, colorspace, working_space)
    t1 = time.perf_counter()
    product = get("specular")
    arrays, meta, _ = product.build({"size": size, "layout": layout, "lobe": lobe, "quality": quality, "samples": samples,
                                     "max_error": max_error, "regions": regions, "min_size": plan.min_size, "mapping": plan.mapping, "first_mip": 0,
                                     "threads": threads}, env)
    t2 = time.perf_counter()
    files = product.write(out, arrays, meta, {"target": target, "texel_format": fmt, "bc6h": bc6h, "zstd": zstd,
                                              "dds_header": dds_header,
                                              "packing": packing, "overrange": overrange, "intensity": intensity,
                                              "rotation": quat})
    t3 = time.perf_counter()
    chain = product.load(arrays, meta)
    summary = dict(chain.meta(), input=src, files=files, bytes=[os.path.getsize(f) for f in files],
                   target=plan.target.name if plan.target else None, format=plan.fmt,
                   seconds=dict(meta["seconds"], read=round(t1 - t0, 4), prefilter=round(t2 - t1, 4), write=round(t3 - t2, 4)))
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        sizes = " ".join(str(s) for s in summary["sizes"])
        click.echo(f"{src} -> {', '.join(files) if len(files) <= 3 else files[0] + ' ...'} "
                   f"({lobe} {layout} {sizes}, {chain.quality}) in {t3 - t0:.2f} s")
