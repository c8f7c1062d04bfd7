"""`bake reflection-probes SCENE OUT [--env SOURCE]`: local reflection probes of a glTF scene.

read -> build -> write through the reflection_probes product (bake/products/reflection_probes/),
as a config run does. SCENE is a glTF 2.0 .gltf / .glb; --env an environment lighting it from
outside and seen where the capture rays escape; the scene's own lights, sun and emissive meshes
light it too. Probe positions: --point (repeatable), else the scene's extras, else one per
enclosed room (bake/products/reflection_probes/place.py).

OUT is a .ktx2: a cube array of the probes' GGX chains; beside it <stem>.json (positions,
parallax proxies, influence volumes, the chain's roughness per mip) and, unless --no-gltf-copy,
the scene with extras naming them (<stem>.glb / .gltf). Every file is checked before any work and
written as one set.
"""

import json
import time

import click

from bake.cli.commands._common import InputSpec, OutputPath, input_options, load_input, product_options
from bake.cli.commands.lightmap import SceneInput
from bake.cli.commands._output import bc6h_option, check_bc6h
from bake.errors import ConfigError


def _point(text):
    parts = [p.strip() for p in text.split(",")]
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        vals = []
    import math

    if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
        raise ConfigError("--point", f"{text!r} (expected x,y,z: three finite numbers in metres)")
    return vals


@click.command(name="reflection-probes")
@click.argument("scene", metavar="SCENE", type=SceneInput())
@click.argument("out", metavar="OUT", type=OutputPath())
@click.option("--env", "env_spec", type=InputSpec(), default=None, metavar="SOURCE",
              help="Environment lighting the scene from outside (a file or procedural:NAME); default none.")
@click.option("--point", "points", multiple=True, metavar="X,Y,Z",
              help="A probe position in metres (repeatable; default: the scene's extras, else one per room).")
@product_options("reflection_probes", "sidecar", "size", "supersample", "samples", "bounces", "proxy",
                 "blend_distance", "region_cells", "mapping", "min_size", "prefilter_quality", "sampler", "seed")
@click.option("--gltf-copy/--no-gltf-copy", default=True, show_default=True,
              help="Write the scene with extras naming the probes beside OUT.")
@click.option("--format", "fmt", type=click.Choice(["rgba16f", "rgba32f", "bc6h"]), default="rgba16f", show_default=True,
              help="Texel format of the KTX2 cube array (bc6h: BC6H_UF16 blocks, with --bc6h PROFILE).")
@bc6h_option
@click.option("--zstd", is_flag=True, help="zstd supercompression of the KTX2.")
@click.option("--overrange", type=click.Choice(["error", "clamp"]), default="error", show_default=True,
              help="Values the texel format cannot hold (above 65504 in rgba16f): fail or clamp (logged).")
@click.option("--json", "as_json", is_flag=True, help="Print what was done as JSON.")
@input_options
def command(scene, out, env_spec, points, sidecar, size, supersample, samples, bounces, proxy, blend_distance,
            region_cells, mapping, min_size, prefilter_quality, sampler, seed, gltf_copy, fmt, bc6h, zstd, overrange, as_json,
            from_layout, nonfinite, colorspace, working_space):
    """Capture reflection probes of SCENE into OUT (.ktx2 cube array), its JSON and a glTF copy."""
    from bake.gates import outputs
    from bake.products import get
    from bake.products.reflection_probes.product import check_settings

    product = get("reflection_probes")
    p = {**product.defaults(), "scene": scene, "points": [_point(t) for t in points], "size": size,
         "supersample": supersample, "samples": samples, "bounces": bounces, "proxy": proxy,
         "region_cells": region_cells, "mapping": mapping, "min_size": min_size, "prefilter_quality": prefilter_quality,
         "sampler": sampler, "seed": seed, "gltf_copy": gltf_copy}
    for key, value in (("sidecar", sidecar), ("blend_distance", blend_distance)):
        if value is not None:
            p[key] = value
    check_settings(p)
    check_bc6h(fmt, bc6h, out)
    inputs = product.files(p, None)
    planned = product.planned_files(out, p)
    outputs.check(planned, inputs + ([env_spec] if env_spec else []))
    for f in planned:
        OutputPath().convert(f, None, None)

    t0 = time.perf_counter()
    env = load_input(env_spec, from_layout, nonfinite, colorspace, working_space) if env_spec else None
    arrays, meta, error = product.build({**p, "files": inputs}, env)
    seconds = dict(meta.pop("seconds", {}))
    t1 = time.perf_counter()
    files = product.write(out, arrays, meta, {"texel_format": fmt, "overrange": overrange, "zstd": zstd, "bc6h": bc6h})
    seconds["write"] = round(time.perf_counter() - t1, 4)
    total = time.perf_counter() - t0
    summary = {"scene": scene, "environment": env_spec, "probes": meta["probes"], "files": files, "rays": meta["rays"],
               "error": error, "seconds": seconds}
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    for pr in meta["probes"]:
        for note in pr["notes"]:
            click.echo(f"note: {pr['name']}: {note}", err=True)
    names = ", ".join(pr["name"] for pr in meta["probes"])
    click.echo(f"{scene} -> {', '.join(files)} ({len(meta['probes'])} probe(s): {names}; {meta['size']}^2 x 6, "
               f"{len(meta['chain']['sizes'])} mips) in {total:.2f} s")
