"""`bake probes SCENE OUT [--env SOURCE] [--spacing M]`: an irradiance probe volume of a glTF scene.

read -> build -> write through the probes product (bake/products/probes/product.py), as a config
run does. SCENE is a glTF 2.0 .gltf / .glb (node flags and area lights from its extras or its TOML
sidecar, bake/scene/gltf.py); --env an environment (any input `bake convert` reads, or
procedural:NAME) lighting it from outside; the scene's own lights, sun and emissive meshes light
it too.

OUT (.ktx2 or .dds) names the set (bake/products/probes/write.py): <stem>.sh / .irradiance /
.distance textures, <stem>.json (grid, SH convention, per-probe validity and positions, the
shader), and with --c-header <stem>.h. Every file is checked before any work and written as one
set: a failure leaves no partial file.
"""

import json
import sys
import time

import click

from bake.cli.commands._common import InputSpec, OutputPath, input_options, load_input, product_options
from bake.cli.commands.lightmap import SceneInput
from bake.errors import ConfigError
from bake.pipeline.presets import DEFAULT_QUALITY, QUALITY_PRESETS


def _box(text):
    if text is None:
        return None
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 6:
        raise ConfigError("--box", f"{text!r} (expected six numbers x0,y0,z0,x1,y1,z1 in metres)")
    return [v[:3], v[3:]]


@click.command(name="probes")
@click.argument("scene", metavar="SCENE", type=SceneInput())
@click.argument("out", metavar="OUT", type=OutputPath())
@click.option("--env", "env_spec", type=InputSpec(), default=None, metavar="SOURCE",
              help="Environment lighting the scene from outside (a file or procedural:NAME); default none.")
@click.option("--box", "box_text", default=None, metavar="X0,Y0,Z0,X1,Y1,Z1",
              help="The volume in metres (default: the scene's bounds).")
@product_options("probes", "sidecar", "spacing", "max_probes", "rays", "bounces", "sh_order", "irradiance_resolution",
                 "distance_resolution", "distance_rays", "backface_threshold", "relocation_iterations", "min_distance",
                 "max_offset", "max_distance", "normal_bias", "sampler", "seed",
                 rays={"help": "Rays per probe and estimator (default: from --quality: draft 128, production 512, "
                               "reference 4096)."})
@click.option("--relocate/--no-relocate", default=True, show_default=True,
              help="Move invalid probes out of geometry and probes on surfaces away from them.")
@click.option("--dilate/--no-dilate", default=True, show_default=True,
              help="Fill probes still invalid from their valid neighbours.")
@click.option("--c-header", is_flag=True, help="Also write <stem>.h (small volumes).")
@click.option("--quality", type=click.Choice(list(QUALITY_PRESETS)), default=DEFAULT_QUALITY, show_default=True,
              help="Quality preset: picks --rays when it is not given.")
@click.option("--format", "fmt", type=click.Choice(["rgba16f", "rgba32f"]), default=None,
              help="Texel format of the SH and irradiance textures: rgba16f (default) or rgba32f.")
@product_options("probes", "overrange")
@click.option("--json", "as_json", is_flag=True, help="Print what was done as JSON.")
@input_options
def command(scene, out, env_spec, box_text, sidecar, spacing, max_probes, rays, bounces, sh_order, irradiance_resolution,
            distance_resolution, distance_rays, backface_threshold, relocation_iterations, min_distance, max_offset,
            max_distance, normal_bias, sampler, seed, relocate, dilate, c_header, quality, fmt, overrange, as_json,
            from_layout, nonfinite, colorspace, working_space):
    """Bake an irradiance probe volume of SCENE into OUT (.ktx2 / .dds textures) and its JSON."""
    from bake.gates import outputs
    from bake.products import get
    from bake.products.probes.product import check_settings
    from bake.products.probes.write import container

    product = get("probes")
    p = {**product.defaults(), "scene": scene, "spacing": spacing, "max_probes": max_probes, "bounces": bounces,
         "sh_order": sh_order, "irradiance_resolution": irradiance_resolution, "distance_resolution": distance_resolution,
         "distance_rays": distance_rays, "backface_threshold": backface_threshold,
         "relocation_iterations": relocation_iterations, "min_distance": min_distance, "max_offset": max_offset,
         "max_distance": max_distance, "normal_bias": normal_bias, "sampler": sampler, "seed": seed,
         "relocate": relocate, "dilate": dilate, "c_header": c_header}
    box = _box(box_text)
    for key, value in (("sidecar", sidecar), ("rays", rays), ("box", box)):
        if value is not None:
            p[key] = value
    p = product.resolve(p, quality, QUALITY_PRESETS)
    check_settings(p)  # every setting, before any work
    container(out)
    inputs = product.files(p, None)
    planned = product.planned_files(out, p)
    outputs.check(planned, inputs + ([env_spec] if env_spec else []))
    for f in planned:
        OutputPath().convert(f, None, None)  # each side file's folder exists and is writable

    t0 = time.perf_counter()
    env = load_input(env_spec, from_layout, nonfinite, colorspace, working_space) if env_spec else None
    arrays, meta, error = product.build({**p, "files": inputs}, env)
    seconds = dict(meta.pop("seconds", {}))
    t1 = time.perf_counter()
    files = product.write(out, arrays, meta, {"texel_format": fmt, "overrange": overrange, "c_header": c_header})
    seconds["write"] = round(time.perf_counter() - t1, 4)
    total = time.perf_counter() - t0
    summary = {"scene": scene, "environment": env_spec, "grid": meta["grid"], "states": meta["leaks"]["states"],
               "files": files, "rays": meta["ray_counts"], "error": error, "seconds": seconds}
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    g = meta["grid"]
    st = meta["leaks"]["states"]
    click.echo(f"{scene} -> {', '.join(files)} ({' x '.join(map(str, g['counts']))} probes at {g['spacing']:g} m; "
               f"{st['valid']} valid, {st['relocated']} relocated, {st['dilated']} dilated, {st['invalid']} invalid; "
               f"{sum(meta['ray_counts'].values())} rays) in {total:.2f} s", file=sys.stdout)
