"""`bake lightmap SCENE OUT [--env SOURCE]`: a glTF scene's lightmapped nodes baked into atlases.

read -> build -> write through the lightmap product (bake/products/lightmap/product.py), as a
config run does. SCENE is a glTF 2.0 .gltf / .glb (node flags and area lights from its extras or
its TOML sidecar, bake/scene/gltf.py); --env an environment (any input `bake convert` reads, or
procedural:NAME) lighting it from outside; the scene's own lights, sun and emissive meshes light
it too. Without --env only the scene's lights do.

OUT names the set (bake/products/lightmap/write.py): .exr or .json -> <stem>.<basis>.<atlas>.exr,
.ktx2 / .dds -> one texture per layer and atlas; always <stem>.json, the description (conventions,
shader sentences, per-mesh atlases, error estimates), and unless --no-gltf-copy the scene with its
lightmap UVs as TEXCOORD_1 and the image references, <stem>.glb / .gltf (bake/products/lightmap/
gltf.py). Occlusion channels (--occlusion) go to <stem>.occlusion.<atlas>.exr, or one texture
<stem>.<channel>.<atlas>.ktx2 / .dds each (write.py: OCCLUSION). Every file is
checked before any work (not an input: the scene, its buffers, its sidecar) and written as one
set: a failure leaves no partial file.
"""

import json
import sys
import time

import click

from bake.cli.commands._common import InputSpec, OutputPath, input_options, load_input, product_options
from bake.cli.commands._output import bc6h_option
from bake.errors import ConfigError
from bake.pipeline.presets import DEFAULT_QUALITY, QUALITY_PRESETS
from bake.products.lightmap.write import TEXEL_FORMATS


class SceneInput(InputSpec):
    """A glTF scene: a regular file (an InputSpec, so the output gate checks every output against it)."""

    name = "scene"

    def convert(self, value, param, ctx):
        from bake.errors import InputError
        from bake.gates.inputs import check_file

        value = str(value)
        if value.startswith("procedural:"):
            raise InputError(value, "is an environment (expected a glTF scene, .gltf or .glb; the environment goes "
                                    "to --env)")
        check_file(value, "expected a glTF 2.0 scene, .gltf or .glb")
        return value


def _names(text, option, allowed, empty_ok=False):
    """A comma list of distinct names from `allowed` (the config's list settings, `bases` and
    `occlusion`, spelled as one option each)."""
    items = [s.strip() for s in (text or "").split(",") if s.strip()]
    if len(set(items)) != len(items) or any(i not in allowed for i in items) or not (items or empty_ok):
        raise ConfigError(option, f"{text!r} (expected a comma list of distinct names from: {', '.join(allowed)})")
    return items


@click.command(name="lightmap")
@click.argument("scene", metavar="SCENE", type=SceneInput())
@click.argument("out", metavar="OUT", type=OutputPath())
@click.option("--env", "env_spec", type=InputSpec(), default=None, metavar="SOURCE",
              help="Environment lighting the scene from outside (a file or procedural:NAME); default none.")
@click.option("--basis", default="irradiance", show_default=True, metavar="LIST",
              help="Comma list of lightmap bases: irradiance hl2 sh_l1 ahd.")
@click.option("--occlusion", default="", metavar="LIST",
              help="Comma list of occlusion channels: ao bent_normal sky_visibility (<stem>.occlusion.<atlas>.exr, or one "
                   "<stem>.<channel>.<atlas> texture each for .ktx2 / .dds).")
@product_options("lightmap", "sidecar", "texel_density", "atlas_size", "atlases", "padding", "supersample",
                 "samples", "bounces", "ao_distance", "unwrap_timeout", "max_chart_faces", "allow_downscale",
                 "sh_reconstruction", "sampler", "seed", "denoise",
                 allow_downscale={"is_flag": True}, denoise={"is_flag": True},
                 samples={"help": "Samples per texel and estimator (default: from --quality: draft 64, production 256, "
                                  "reference 2048)."})
@click.option("--quality", type=click.Choice(list(QUALITY_PRESETS)), default=DEFAULT_QUALITY, show_default=True,
              help="Quality preset: picks --samples when it is not given.")
@click.option("--gltf-copy/--no-gltf-copy", default=True, show_default=True,
              help="Write the scene with its lightmap UVs and image references beside OUT.")
@click.option("--format", "fmt", type=click.Choice(TEXEL_FORMATS), default=None,
              help="Texel format: rgba16f (half, default), rgba32f (float: irradiance in lux from a sun exceeds 65504), "
                   "or bc6h (.ktx2 / .dds: BC6H_UF16 blocks, unsigned: irradiance, hl2, occlusion, not sh_l1 / ahd).")
@bc6h_option
@click.option("--zstd", is_flag=True, help="KTX2 only: zstd supercompression.")
@click.option("--dds-header", type=click.Choice(["dx10", "legacy"]), default=None, help="DDS only: the header kind.")
@product_options("lightmap", "overrange")
@click.option("--json", "as_json", is_flag=True, help="Print what was done as JSON.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar on a terminal.")
@input_options
def command(scene, out, env_spec, basis, occlusion, sidecar, texel_density, atlas_size, atlases, padding, supersample,
            samples, bounces, ao_distance, unwrap_timeout, max_chart_faces, allow_downscale, sh_reconstruction, sampler,
            seed, denoise, quality, gltf_copy, fmt, bc6h, zstd, dds_header, overrange, as_json, quiet, from_layout, nonfinite,
            colorspace, working_space):
    """Bake the lightmaps of SCENE's lightmapped nodes into OUT (.exr .json .ktx2 .dds) and its JSON."""
    from bake.gates import outputs
    from bake.products import get
    from bake.products.lightmap.build import STAGES
    from bake.products.lightmap.product import check_settings
    from bake.progress import Reporter

    from bake.scene.bases import BASES
    from bake.products.lightmap.build import OCCLUSION_CHANNELS

    product = get("lightmap")
    p = {**product.defaults(), "scene": scene, "bases": _names(basis, "--basis", BASES),
         "occlusion": _names(occlusion, "--occlusion", OCCLUSION_CHANNELS, empty_ok=True),
         "texel_density": texel_density, "atlas_size": atlas_size, "atlases": atlases, "padding": padding,
         "supersample": supersample, "bounces": bounces, "unwrap_timeout": unwrap_timeout,
         "max_chart_faces": max_chart_faces, "allow_downscale": allow_downscale, "sh_reconstruction": sh_reconstruction,
         "sampler": sampler, "seed": seed, "gltf_copy": gltf_copy, "denoise": bool(denoise)}
    for key, value in (("sidecar", sidecar), ("samples", samples), ("ao_distance", ao_distance)):
        if value is not None:
            p[key] = value
    p = product.resolve(p, quality, QUALITY_PRESETS)
    check_settings(p)  # every setting, before any work
    from bake.products.lightmap import write as lw

    lw.check_options(out, fmt or "rgba16f", zstd, dds_header, bc6h)  # the writer's own option rule, before any work
    inputs = product.files(p, None)
    planned = product.planned_files(out, p)
    outputs.check(planned, inputs + ([env_spec] if env_spec else []))
    for f in planned:
        OutputPath().convert(f, None, None)  # each side file's folder exists and is writable

    mode = "rich" if sys.stderr.isatty() and not quiet and not as_json else "quiet"
    reporter = Reporter(mode)
    reporter.start("lightmap", len(STAGES) + 1 + (1 if env_spec else 0), 0)
    t0 = time.perf_counter()
    try:
        env = None
        if env_spec:
            reporter.node_start("environment")
            env = load_input(env_spec, from_layout, nonfinite, colorspace, working_space)
            reporter.node("environment", "computed", time.perf_counter() - t0)
        arrays, meta, error = product.build({**p, "files": inputs}, env, reporter=reporter)
        seconds = dict(meta.pop("seconds", {}))
        t1 = time.perf_counter()
        reporter.node_start("write")
        files = product.write(out, arrays, meta, {"texel_format": fmt, "overrange": overrange, "zstd": zstd,
                                                  "dds_header": dds_header, "bc6h": bc6h})
        seconds["write"] = round(time.perf_counter() - t1, 4)
        reporter.node("write", "computed", seconds["write"])
    except BaseException:
        reporter.stop()  # the bar ends; the CLI's handler prints the error line after it
        raise
    total = time.perf_counter() - t0
    from pathlib import Path

    reporter.stop(files, total, str(Path(out).parent))
    rays = sum(meta["rays"].values())
    summary = {"scene": scene, "environment": env_spec, "bases": meta["bases"], "occlusion": meta["occlusion"],
               "atlases": meta["atlases"], "files": files, "rays": meta["rays"], "error": error, "seconds": seconds,
               "rays_per_second": round(rays / seconds["gather"]) if seconds.get("gather") else None}
    if as_json:
        click.echo(json.dumps(summary, indent=2))
        return
    texels = sum(a["texels"] for a in meta["atlases"])
    click.echo(f"{scene} -> {', '.join(files)} ({','.join(meta['bases'])}; {meta['atlas_count']} atlas(es), {texels} texels, "
               f"{rays} rays) in {total:.2f} s")
