"""bake warmup: fill warp's kernel cache before the first real run (CI images, `make install`).

The first run of a command on an empty cache compiles its kernels (5-7 s on top of the warm
time, issue 20). Kernels here are built by factories per layout, lobe, basis and order
(kernels/resample.py, prefilter.py, sh.py, ...), so "every kernel" is the set the products build:
warmup runs every product of the registry (bake.products.registry) on a small procedural
environment in every layout (bake.layouts.names()), once with its defaults (the draft quality
preset, sizes cut to SIZE) and once more for each value of each of its settings that has choices
(one at a time), and array settings take every value their schema names. Nothing is listed by
hand: a new product, layout or choice is warmed up without editing this file.

The scene products (bake.pipeline.planner.scene_products: lightmap, probes, reflection_probes,
whatever declares `scene_product`) read a glTF scene: they are built on a tiny procedural one
(SCENE: bake.scene.generate's open_box at SCENE_DENSITY texels per metre, written once into a
temporary folder), with their defaults in every layout and each choice once from the lat-long
source: what a scene product does with its environment's layout is read it once (resampled to a
lat-long or a cube, the kernels the layouts' builds compile), and its choices act on the scene's
rays and the captures after that. Their sizes are cut to SIZE like any product's (`atlas_size`
32 holds the tiny scene's charts), their work counts (WORK_COUNTS: `samples`, `rays`, ...) to
the schema minimum: kernels depend on neither. A product that still cannot be built from settings alone is
reported as skipped; its kernels compile on its first run.

A complete warmup leaves a stamp (`bake-warmup.json` in the cache: a key over the code of the
products (the scene products' bake.scene modules with them), resampling, ingest and the scene
generator (bake.codeversion), the scene it builds on, warp's version, the CPU's architecture and
feature flags and the build list, and the module folders the builds loaded); a later warmup with
the same key whose modules are all still there has nothing to do (--force runs it anyway).

The builds run in PROCESSES worker processes (default: the usable cores), each with one kernel
thread, spread so that different processes tend to compile different modules; two processes
compiling the same module is safe (warp builds in a private folder and renames) but wasted.

Warp keys a CPU object by its module's content hash and, in the object's file name, a hash of the
LLVM version, the target triple and (with -march=native, warp's default) the host's ISA features
(warp/_src/context.py, _get_cpu_target_hash). A cache folder copied from a machine of the same
CPU kind is therefore loaded as is; one from another kind holds objects under other names, which
warp does not look at: it compiles its own beside them (tests/cli/test_warmup.py simulates it).
"""

import dataclasses
import itertools
import json
import os
import re
import sys
import tempfile
import time

import click

SIZE = 32  # the largest output size a warmup build uses: kernels do not depend on sizes
SOURCE_SIZE = 32  # the procedural source, before it is resampled into each layout
SCENE = "open_box"  # the scene products' scene (bake.scene.generate.SCENES): a 1 m box open at the top
SCENE_DENSITY = 8.0  # its texels per metre: the lightmapped floor is 8 x 8 texels
SCENE_FILE = "<warmup scene>"  # the `scene` setting of the builds (and the stamp); the file's path in a worker
SCENE_LAYOUT = "latlong"  # the source of a scene product's choice builds (the procedural sky's own)
# integer settings of a scene product taken at their schema minimum: how much work, not which kernels
WORK_COUNTS = ("samples", "rays", "supersample", "region_cells")


def _array_values(meta):
    """Every value an array setting's schema names: its items' enum, or the literal alternatives
    of its items' pattern (`^(a|b|c)$`)."""
    items = (meta.get("schema") or {}).get("items") or {}
    if "enum" in items:
        return list(items["enum"])
    m = re.fullmatch(r"\^\((.*)\)\$", items.get("pattern", ""))
    if m:
        return [alt for alt in m.group(1).split("|") if re.fullmatch(r"[A-Za-z0-9_]+", alt)]
    return None


def _scene_product(product):
    from bake.pipeline.planner import scene_products

    return product.name in scene_products()


def variants(product):
    """The settings of every warmup build of `product`: the defaults, then one choice changed at a
    time. -> list of dicts, or a string saying why the product cannot be warmed up."""
    from bake.pipeline.config import QUALITY_PRESETS
    from bake.products import _fields

    base = product.defaults()
    choices = []
    scene = _scene_product(product)
    if scene:
        base["scene"] = SCENE_FILE
    for f, m in _fields(product.Settings):
        if scene and m["type"] == "integer" and f.name in WORK_COUNTS and m["minimum"] is not None:
            base[f.name] = m["minimum"]
        if m["choices"] is not None:
            choices += [(f.name, c) for c in m["choices"] if c != base.get(f.name)]
            base.setdefault(f.name, m["choices"][0])
        elif m["type"] == "integer" and f.name.endswith("size") and (base.get(f.name) or SIZE + 1) > SIZE:
            base[f.name] = SIZE
        elif m["required"] and f.name not in base:
            values = _array_values(m) if m["type"] in (None, "array") else None
            if not values:
                return f"setting {f.name!r} has no default to build with"
            base[f.name] = values
    out = []
    for name, value in [(None, None), *choices]:
        p = dict(base) if name is None else {**base, name: value}
        try:
            out.append(product.resolve(p, "draft", QUALITY_PRESETS))
        except Exception as exc:  # noqa: BLE001 - a combination the product refuses is not a warmup
            if name is None:
                return f"its defaults do not resolve: {exc}"
    return out


def jobs():
    """[(product name, settings, source layout or None)] of every build, and {product: why skipped}."""
    from bake import layouts
    from bake.products import registry

    found, skipped = [], {}
    for name, product in registry().items():
        got = variants(product)
        if isinstance(got, str):
            skipped[name] = got
            continue
        sources = layouts.names() if product.reads_source else [None]
        if _scene_product(product) and product.reads_source:  # the defaults in every layout, each choice once
            found += [(name, got[0], src) for src in sources] + [(name, p, SCENE_LAYOUT) for p in got[1:]]
        else:
            found += [(name, p, src) for src in sources for p in got]
    # round-robin over the sources: neighbours in the list (run at the same time) differ in layout
    by_src = {}
    for j in found:
        by_src.setdefault(j[2], []).append(j)
    order = [j for group in itertools.zip_longest(*by_src.values()) for j in group if j is not None]
    return order, skipped


_envs = {}


def _source(layout):
    if layout not in _envs:
        from bake import ingest
        from bake.resample import resample

        sky = ingest.load(f"procedural:sky:size={SOURCE_SIZE}")
        _envs[layout] = sky if sky.layout == layout else resample(sky, layout, SIZE // 2 if layout == "cube" else SIZE)
    return _envs[layout]


def write_scene(folder):
    """The scene products' scene, SCENE at SCENE_DENSITY, as <folder>/warmup-scene.glb."""
    from pathlib import Path

    from bake.scene import generate

    path = Path(folder) / "warmup-scene.glb"
    generate.SCENES[SCENE](density=SCENE_DENSITY).write(path)
    return str(path)


_scene_path = None


def _build(job):
    """Run one build in a worker process: -> (job index, seconds, error text or None)."""
    i, (name, p, src) = job
    from bake.products import get

    t0 = time.perf_counter()
    p = dict(p)
    if p.get("scene") == SCENE_FILE:
        p["scene"] = _scene_path
    try:
        get(name).build(p, _source(src) if src else None)
        err = None
    except Exception as exc:  # noqa: BLE001 - reported per build; the others still warm up
        err = f"{type(exc).__name__}: {' '.join(str(exc).split())}"
    from bake import runtime

    loaded = sorted({os.path.basename(os.path.dirname(f)) for f in runtime.loaded_kernel_files()})
    return i, time.perf_counter() - t0, err, loaded


def _init_process(scene=None):
    global _scene_path
    _scene_path = scene
    os.environ["BAKE_THREADS"] = "1"  # parallel over processes; each build's launches on one thread
    from bake import runtime

    runtime.warp()


def _modules(root):
    try:
        return {e.name for e in os.scandir(root) if e.is_dir() and e.name.startswith("wp_")}
    except OSError:
        return set()


STAMP = "bake-warmup.json"  # in warp's versioned cache folder: what the last complete warmup loaded


def _machine():
    """What the objects are built for, as far as a process can tell without compiling: the
    architecture and the CPU's feature flags (warp compiles with -march=native)."""
    import platform

    flags = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            flags = next((ln.split(":", 1)[1] for ln in f if ln.startswith(("flags", "Features"))), "")
    except OSError:
        pass
    return f"{platform.machine()} {' '.join(sorted(flags.split()))}"


def _stamp_key(todo, skipped):
    """The code of everything warmup builds, warp's version, the CPU kind and the build list."""
    import hashlib

    from bake.codeversion import code_version

    doc = {"code": code_version(("bake.products", "bake.resample", "bake.ingest", "bake.scene.generate")),
           "machine": _machine(), "builds": [[n, p, s] for n, p, s in todo], "skipped": skipped,
           "scene": [SCENE, SCENE_DENSITY]}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def _warm_already(root, key):
    """The modules of the last warmup with this key, when every one of them is still there."""
    try:
        with open(os.path.join(root, STAMP), encoding="utf-8") as f:
            doc = json.load(f)
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("key") != key or not isinstance(doc.get("modules"), list):
        return None
    present = _modules(root)
    return doc["modules"] if all(m in present for m in doc["modules"]) else None


def run(processes=None, log=None, force=False):
    """Run every warmup build; -> summary dict (also what --json prints)."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from bake import runtime

    wp = runtime.warp()
    root = wp.config.kernel_cache_dir
    before = _modules(root)
    todo, skipped = jobs()
    key = _stamp_key(todo, skipped)
    done_before = None if force else _warm_already(root, key)
    if done_before is not None:
        return {"cache": str(root), "builds": 0, "processes": 0, "seconds": 0.0, "modules": len(before),
                "compiled": 0, "failed": [], "skipped": skipped, "warm": True}
    processes = max(1, processes or runtime.thread_count())
    t0 = time.perf_counter()
    failed, loaded = [], set()
    ctx = multiprocessing.get_context("spawn")  # a fresh interpreter each: no threads forked mid-state
    with tempfile.TemporaryDirectory(prefix="bake-warmup-") as tmp, \
            ProcessPoolExecutor(max_workers=processes, mp_context=ctx, initializer=_init_process,
                                initargs=(write_scene(tmp) if any(p.get("scene") == SCENE_FILE for _, p, _ in todo)
                                          else None,)) as pool:
        for done, (i, seconds, err, mods) in enumerate(pool.map(_build, enumerate(todo)), 1):
            loaded.update(mods)
            name, p, src = todo[i]
            if err is not None:
                failed.append({"product": name, "source": src, "settings": p, "error": err})
            if log is not None:
                log(f"[{done}/{len(todo)}] {name} from {src or '-'}: {'failed: ' + err if err else f'{seconds:.2f} s'}")
    after = _modules(root)
    if not failed:  # a later warmup with the same code, machine and list has nothing to do
        from bake import fileio

        try:
            fileio.write_text(os.path.join(root, STAMP), json.dumps({"key": key, "modules": sorted(loaded)}, indent=1))
        except OSError:  # a read-only cache: the next warmup runs the builds again
            pass
    return {"cache": str(root), "builds": len(todo), "processes": processes,
            "seconds": round(time.perf_counter() - t0, 2), "modules": len(after),
            "compiled": len(after - before), "loaded": len(loaded), "failed": failed, "skipped": skipped,
            "warm": False}


@click.command(name="warmup")
@click.option("--processes", "-j", type=click.IntRange(min=1), default=None,
              help="Worker processes (default: the usable cores, or $BAKE_THREADS).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
@click.option("--verbose", "-v", is_flag=True, help="One line per build on stderr.")
@click.option("--force", is_flag=True, help="Run the builds even when the last warmup of this code on this "
                                             "machine kind is complete.")
def command(processes, as_json, verbose, force):
    """Compile every kernel bake builds into the kernel cache (for CI images and `make install`):
    every product in every layout and every choice, in parallel over the cores."""
    summary = run(processes, log=(lambda line: click.echo(line, err=True)) if verbose else None, force=force)
    if as_json:
        click.echo(json.dumps(summary, indent=2))
    elif summary["warm"]:
        click.echo(f"warmup: the kernel cache is warm for this code and machine kind ({summary['modules']} "
                   f"module(s) in {summary['cache']}; --force runs the builds again)")
    else:
        click.echo(f"warmup: {summary['builds']} builds on {summary['processes']} process(es) in "
                   f"{summary['seconds']:.1f} s; {summary['compiled']} kernel module(s) compiled, "
                   f"{summary['modules']} in {summary['cache']}")
        for name, why in summary["skipped"].items():
            click.echo(f"  skipped {name}: {why} (its kernels compile on its first run)")
    for f in summary["failed"]:
        click.echo(f"warning: warmup: {f['product']} from {f['source']} {f['settings']}: {f['error']}", err=True)
    if summary["failed"]:
        sys.exit(1)
