"""The product graph: nodes with declared inputs, their keys, the cache that holds them, and what
each kind of node computes.

    source:sky ──> specular_ggx ──> write:specular_ggx ──> out/specular_ggx.exr
               ├─> irradiance ───> write:irradiance ────> out/irradiance.json
               │        └──────────┐
               └───────────────────┴> target_gltf ──────> out/gltf.glb
    dfg (no input) ─────────────────> write:dfg ────────> out/dfg.exr

Kinds of node:
  source    an environment; never cached (reading is cheap), keyed by the bytes of its file(s)
            (or its procedural spec) and its ingest settings (load_source).
  product   one per registered product (bake.products: convert, specular, irradiance, dfg, ltc):
            arrays (data.npz) + metadata (info.json), computed by the product itself
            (compute_product).
  write     a product's own output file(s), written by the product (write_product); target: an
            engine file combining products (write_target).

`build` makes the nodes and their keys (bake.pipeline.keys: settings, inputs, and the code each kind
runs, this module's own source included); bake.pipeline.scheduler runs them; bake.pipeline.manifest
copies the outputs out of the cache and writes the manifest.

Cache layout (bake.cache.EntryCache; default $BAKE_CACHE_DIR/products, else ~/.cache/bake/products):
    <root>/<key[:2]>/<key>/info.json, data.npz, files/...   one entry per node
    <root>/tmp/                                             entries being built
An entry is built in a temporary folder under tmp/ named after its process and renamed into place
in one os.rename, so it is either complete or absent: a run killed mid-write leaves only a stray
folder, which a later run removes once its process is gone (bake.fileio.sweep). info.json lists
the sha256 of every file in the entry and carries the sha256 of its own canonical JSON (so the
metadata it serves, the irradiance coefficients among them, is checked too); both are checked on
every read, and a damaged entry is moved aside and rebuilt. Two runs that build the same entry at
once both succeed: the second rename finds the entry present and drops its own copy (the bytes are
the same, see the determinism note in docs/pipeline.md). No lock is needed.
"""

import io
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bake.cache import EntryCache
from bake.pipeline.keys import node_key


# ------------------------------------------------------------------------------------ nodes
@dataclass
class Node:
    name: str  # "source:sky", "specular_ggx", "write:specular_ggx", "target_gltf"
    kind: str  # source | convert | specular | irradiance | dfg | ltc | write | target
    settings: dict
    inputs: list = field(default_factory=list)  # names of the nodes it reads
    product: str = None  # the product a write node writes
    files: list = field(default_factory=list)  # a product's extra input files (Product.files), resolved
    key: str = None

    @property
    def cached(self):
        return self.kind != "source"


# Product keys that only change how its file is written -> their name in the write node's settings
# (whose "format" is the product type). They key the write node, not the product: changing the
# range policy, the pixel type or the BC6H encoder's profile rewrites the file; it does not
# recompute the chain.
WRITE_SETTINGS = {"packing": "packing", "overrange": "overrange", "format": "pixel_format", "bc6h": "bc6h"}


def build(cfg):
    """Config -> {name: Node} in dependency order (sources, products, writes, targets)."""
    from bake import products

    nodes = {}
    for sname, s in cfg.sources.items():
        nodes[f"source:{sname}"] = Node(f"source:{sname}", "source", dict(s))
    for pname, p in cfg.products.items():
        settings = {k: v for k, v in p.items() if k not in ("type", "output", "source", *WRITE_SETTINGS)}
        inputs = [f"source:{p['source']}"] if "source" in p else []
        files = [str(f) for f in products.get(p["type"], pname).files(p, cfg)]
        nodes[pname] = Node(pname, p["type"], settings, inputs, files=files)
    for pname, p in cfg.products.items():
        if "output" in p:
            ws = {"path": p["output"], "format": p["type"]}
            ws.update({w: p[k] for k, w in WRITE_SETTINGS.items() if k in p})
            nodes[f"write:{pname}"] = Node(f"write:{pname}", "write", ws, [pname], product=pname)
    for oname, o in cfg.outputs.items():
        ins = [o["specular"]] + ([o["irradiance"]] if "irradiance" in o else [])
        nodes[oname] = Node(oname, "target", dict(o), ins)
    for n in nodes.values():
        n.key = None
    for n in nodes.values():
        node_key(cfg, nodes, n)
    return nodes


# ------------------------------------------------------------------------------------ cache
def default_cache_dir():
    from bake.runtime import cache_dir

    return cache_dir() / "products"


class Cache(EntryCache):
    """The product graph's entries (bake.cache.EntryCache), in $BAKE_CACHE_DIR/products, bounded
    by $BAKE_PRODUCT_CACHE_BYTES (default PRODUCT_CACHE_BYTES)."""

    def __init__(self, root=None, budget=None):
        from bake.runtime import cache_dir

        if budget is None:
            budget = int(os.environ.get("BAKE_PRODUCT_CACHE_BYTES", PRODUCT_CACHE_BYTES))
        # sweep too the temporaries of the cache files a run may not write again (a plan or
        # procedural rendering whose product entry was completed before a kill)
        super().__init__(Path(root) if root is not None else default_cache_dir(), budget=budget,
                         sweep=(cache_dir() / "plans", cache_dir() / "procedural"))


PRODUCT_CACHE_BYTES = 8 << 30


# ------------------------------------------------------------------------------- products
def _npz_bytes(arrays):
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _save_npz(folder, arrays):
    (folder / "data.npz").write_bytes(_npz_bytes(arrays))


def _load_npz(folder):
    with np.load(folder / "data.npz") as z:
        return {k: z[k] for k in z.files}


def load_source(cfg, node):
    """The environment of a source node (bake.ingest.load with its ingest settings)."""
    from bake import ingest
    from bake.pipeline.config import source_path

    s = node.settings
    env = ingest.load(source_path(cfg, s["input"]), from_layout=s.get("from"), nonfinite=s["nonfinite"],
                      colorspace=s.get("colorspace"), working=s["working_space"])
    if s.get("sun") == "extract":  # the residual feeds every product; the lights ride in its meta
        from bake.ingest.sun import extract

        ex = extract(env)
        env = ex.residual
        env.meta["sun_lights"] = ex.as_json(env.luma())["lights"]
    return env


def compute_product(node, env, folder):
    """Run one product (bake.products registry, by the node's kind) into `folder`; returns its
    info (metadata, error estimate, timings)."""
    from bake import products

    t0 = time.perf_counter()
    product = products.get(node.kind, node.name)
    # its extra input files, resolved, beside the settings (keyed by their bytes, not their paths)
    s = {**node.settings, "files": list(node.files)} if node.files else node.settings
    arrays, meta, error = product.build(s, env)
    error = products.error_of(error)
    stages = meta.pop("seconds", None)  # timings are no part of the entry's value (bake.products)
    _save_npz(folder, arrays)
    # meta twice: as JSON (readable, checked by the entry's digest) and as its text in the product's
    # own key order, which the writers get back (info.json is written with sorted keys, and a
    # table's conventions or bases in the alphabet's order would differ from the command's file)
    info = {"node": node.name, "kind": node.kind, "settings": node.settings, "meta": meta,
            "meta_json": json.dumps(meta, separators=(",", ":")), "error": error,
            "seconds": round(time.perf_counter() - t0, 4)}
    if stages is not None:
        info["build_seconds"] = stages
    return info


def _meta(info):
    """A product entry's metadata in the order its build gave it."""
    return json.loads(info["meta_json"]) if "meta_json" in info else info["meta"]


def _chain_from(entry, info):
    """The SpecularChain of a specular cache entry."""
    from bake import products

    return products.get("specular").load(_load_npz(entry), _meta(info))


def write_product(node, entry, info, folder, source_label=None):
    """Write a product's own output from its cache entry into `folder`/files/<path>, through the
    product's writers and their range policy (the product's `overrange`, and `format` for EXR pixels)."""
    from bake import products

    out = folder / "files" / node.settings["path"]
    out.parent.mkdir(parents=True, exist_ok=True)
    products.get(info["kind"], node.name).write(out, _load_npz(entry), _meta(info), node.settings, source_label)
    return {"node": node.name, "kind": "write", "settings": node.settings}


def write_target(node, entries, folder):
    """An engine file (bake.writers.targets.write_for_target) from a chain and SH."""
    from bake.writers.targets import write_for_target

    o = node.settings
    out = folder / "files" / o["path"]
    out.parent.mkdir(parents=True, exist_ok=True)
    spec_entry, spec_info = entries[o["specular"]]
    chain = _chain_from(spec_entry, spec_info)
    if "irradiance" in o:
        irr_info = entries[o["irradiance"]][1]
        sh = np.asarray(irr_info["meta"]["bases"]["sh2"]["radiance"], np.float64)
    else:  # the source's own SH, stored with the chain
        sh = _load_npz(spec_entry).get("sh")
    extra = {"intensity": o["intensity"]} if o["target"] == "gltf" else {}
    suns = spec_info["meta"].get("sun_lights")
    if suns and o["target"] == "gltf":  # the extracted sun as KHR_lights_punctual beside the IBL
        extra["suns"] = suns
    elif suns:  # other engines: the lights in the file's metadata (KTX2 key/value data, the .json of a DDS),
        # as Filament's LightManager Type::SUN parameters for filament, bake's own description otherwise
        from bake.ingest.sun import filament_sun

        extra["metadata"] = {"bake.suns": [filament_sun(x) for x in suns] if o["target"] == "filament" else suns}
    write_for_target(out, o["target"], chain.arrays(), irradiance_sh=sh, roughness=chain.roughness,
                     overrange=o["overrange"], **extra)
    return {"node": node.name, "kind": "target", "settings": o}
