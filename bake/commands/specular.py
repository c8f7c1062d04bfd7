"""bake specular IN OUT --size N: a prefiltered specular chain, one mip per roughness, as EXR.

read -> prefilter (bake/products/specular.py) -> write. OUT with `{level}` writes one file per
level (any image format; `{face}` as well for one file per cube face); otherwise OUT must be an
EXR and gets every level, one part per level (part `level<l>`), with `bake:roughness`,
`bake:alpha`, `bake:mapping`, `bake:lobe` in each part's header.
"""

import json
import time

import click

from bake.commands._common import input_options, load_input
from bake.products import specular as spec

CUBE_PACKINGS = ("hcross", "vcross", "hstrip", "vstrip", "faces")


def write_chain(out, chain, packing=None, exposure=0.0):
    """Write a SpecularChain to `out` (see the module docstring). Returns the files written."""
    from bake.errors import BakeError

    if "{level}" in out:
        from bake.writers.envmap import write_envmap

        files = []
        for lev, env in enumerate(chain.levels):
            files += write_envmap(out.replace("{level}", str(lev)), env, packing=packing, exposure=exposure)
        return files
    if not out.lower().endswith(".exr"):
        raise BakeError(out, "one file with every level needs an .exr (one part per level); use {level} in OUT for one file per level")
    if "{face}" in out or packing == "faces":
        raise BakeError(out, "one file per cube face needs {level} in OUT as well (e.g. spec_{level}_{face}.exr)")
    _write_multipart(out, chain, packing or "hcross")
    return [out]


def _write_multipart(path, chain, packing):
    import numpy as np
    import OpenImageIO as oiio

    from bake.errors import FormatError
    from bake.fileio import atomic_path
    from bake.layouts import cube

    images, specs = [], []
    for lev, env in enumerate(chain.levels):
        img = cube.pack(env.data, packing) if chain.layout == "cube" else env.data[0]
        images.append(np.ascontiguousarray(img, dtype=np.float32))
    full_h, full_w = images[0].shape[:2]
    for lev, img in enumerate(images):
        s = oiio.ImageSpec(img.shape[1], img.shape[0], 3, oiio.HALF)
        # OpenEXR multi-part files share one display window: level 0's
        s.full_width, s.full_height = full_w, full_h
        s.attribute("name", f"level{lev}")
        s.attribute("compression", "zip")
        s.attribute("bake:layout", chain.layout)
        if chain.layout == "cube":
            s.attribute("bake:packing", packing)
        s.attribute("bake:level", lev)
        s.attribute("bake:levels", len(chain.levels))
        s.attribute("bake:roughness", float(chain.roughness[lev]))
        s.attribute("bake:alpha", float(chain.alpha[lev]))
        s.attribute("bake:mapping", chain.mapping)
        s.attribute("bake:lobe", chain.lobe)
        s.attribute("bake:samples", int(chain.samples[lev]))
        specs.append(s)
    with atomic_path(path) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.open(str(tmp), tuple(specs)):
            raise FormatError(path, f"cannot write: {oiio.geterror()}")
        ok = True
        for lev, (img, s) in enumerate(zip(images, specs)):
            if lev > 0:
                ok = ok and out.open(str(tmp), s, "AppendSubimage")
            ok = ok and out.write_image(img)
        out.close()
        if not ok:
            raise FormatError(path, f"cannot write: {out.geterror()}")


@click.command(name="specular")
@click.argument("src", metavar="IN")
@click.argument("out", metavar="OUT")
@click.option("--size", type=click.IntRange(min=1), required=True, help="Face width of mip 0.")
@click.option("--layout", type=click.Choice(spec.LAYOUTS), default="cube", show_default=True)
@click.option("--lobe", type=click.Choice(spec.LOBES), default="ggx", show_default=True,
              help="ggx: specular; charlie: sheen (Estevez & Kulla 2017); lambert: cosine.")
@click.option("--quality", type=click.Choice(tuple(spec.QUALITY)), default="production", show_default=True,
              help="Sample-count preset; reference = exact convolution (slow: small sizes only).")
@click.option("--samples", type=click.IntRange(min=1), default=None,
              help="Samples per texel at level 2 (halved at level 1, doubled per level above); overrides --quality.")
@click.option("--min-size", type=click.IntRange(min=1), default=1, show_default=True, help="Smallest mip's face width.")
@click.option("--mapping", type=click.Choice(tuple(spec.MAPPINGS)), default="linear", show_default=True,
              help="Mip <-> perceptual roughness mapping (docs/specular.md).")
@click.option("--packing", type=click.Choice(CUBE_PACKINGS), default=None,
              help="Cube packing in the file (default hcross; faces needs {face} and {level} in OUT).")
@click.option("--threads", type=click.IntRange(min=1), default=None, help="Kernel threads (default: $BAKE_THREADS or all cores).")
@click.option("--json", "as_json", is_flag=True, help="Print what was done as JSON.")
@input_options
def command(src, out, size, layout, lobe, quality, samples, min_size, mapping, packing, threads, as_json,
            from_layout, nonfinite, colorspace, working_space):
    """Prefilter IN into a specular chain (one mip per roughness) and write it to OUT.

    Mip 0 is the mirror; level l has perceptual roughness r(l) from --mapping and alpha = r^2.
    Use {level} in OUT for one file per level (and {face} for one file per cube face).
    """
    t0 = time.perf_counter()
    env = load_input(src, from_layout, nonfinite, colorspace, working_space)
    t1 = time.perf_counter()
    chain = spec.prefilter(env, size, layout=layout, lobe=lobe, quality=quality, samples=samples,
                           min_size=min_size, mapping=mapping, threads=threads)
    t2 = time.perf_counter()
    files = write_chain(out, chain, packing=packing)
    t3 = time.perf_counter()
    summary = dict(chain.meta(), input=src, files=files,
                   seconds=dict(chain.seconds, read=round(t1 - t0, 4), prefilter=round(t2 - t1, 4), write=round(t3 - t2, 4)))
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    else:
        sizes = " ".join(str(s) for s in summary["sizes"])
        click.echo(f"{src} -> {', '.join(files) if len(files) <= 3 else files[0] + ' ...'} "
                   f"({lobe} {layout} {sizes}, {chain.quality}) in {t3 - t0:.2f} s")
