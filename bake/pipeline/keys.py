"""The key of a node of the product graph (bake.pipeline.graph): what its cache entry depends on.

Key of a node = sha256 of the canonical JSON of

    {kind, settings, code, inputs: [keys of its input nodes]}
      + for a source:  content = sha256 of the bytes of its file(s), or of its procedural spec
      + for a product: files   = sha256 over the name and sha256 of each extra file it reads
                                 (Product.files; the field is absent when there is none)

where `code` is the code version of the node's kind: bake.codeversion.code_version of the kind's
root modules (`code_roots`), the hash of every project module in their import closure (read
statically from the imports, never a hand-kept list; the CLI is never in a key), plus the own
source of the graph module, whose node functions run every kind. The roots:

    source           SOURCE_ROOTS (the ingest stage)
    a product        its `code_roots` (bake.products: by default its own package), read through the
                     registry, and each root's `product` module (what the registry loads by a
                     computed name)
    write, target    the modules that graph.write_product / graph.write_target import

Changing one setting, one file a node reads, or one module a node runs changes that node's key
and the keys of everything downstream, and nothing else (tests/pipeline/test_cache_keys.py,
tests/products/test_products_registry.py).

The same closure says which product kinds run warp (`uses_warp`), so the scheduler can initialise
it before its worker threads without a hand-kept list of kinds.
"""

import functools
import hashlib
from pathlib import Path

from bake import codeversion
from bake.cache import canonical, sha256_bytes, sha256_file
from bake.errors import InputError

GRAPH = "bake.pipeline.graph"  # runs every node kind (its node functions): its own source is in every key
SOURCE_ROOTS = ("bake.ingest", "bake.ingest.sun")  # sun: a source's `sun = "extract"` (graph.load_source)
WRITER_FUNCTIONS = {"write": "write_product", "target": "write_target"}  # node kind -> its function in GRAPH


def code_roots(kind):
    """The root modules of a node kind's code version."""
    if kind == "source":
        return SOURCE_ROOTS
    if kind in WRITER_FUNCTIONS:
        return codeversion.function_imports(GRAPH, WRITER_FUNCTIONS[kind])
    import bake.products

    return _product_roots(kind, tuple(bake.products.__path__))


@functools.lru_cache(maxsize=None)
def _product_roots(kind, search_path):
    """A product's roots, once per process and products search path (the registry's discovery
    costs ~0.5 ms, and a run asks for every kind's code version)."""
    from bake import products

    roots = tuple(products.get(kind).code_roots)
    return roots + tuple(f"{r}.product" for r in roots if codeversion.file_of(f"{r}.product") is not None)


def code_version(kind):
    """bake.__version__ + a hash of the import closure of the kind's roots and of the graph module
    (the dispatcher that runs them): the code part of a key. Cached per process."""
    return codeversion.code_version(code_roots(kind), own=(GRAPH,))


# The modules that manage warp without running a kernel: bake.runtime imports it to initialise it,
# bake.codeversion to read its version. Every other project module that imports warp defines or
# launches kernels (kernels/, the layouts' @wp.func triads, the products' launches).
WARP_MANAGERS = ("bake.runtime", "bake.codeversion")


def uses_warp(kind):
    """Whether a product kind runs warp: a module of its code closure (the closure of its key, so
    the same contract: a product imports what it runs, or declares it in code_roots) other than
    WARP_MANAGERS imports `warp`. Write and target nodes are not asked: they reach every product
    through the registry, so their closure cannot tell, and their writers are numpy only."""
    c = codeversion.closure(code_roots(kind), own=(GRAPH,))
    return bool(_warp_modules(c.digest, tuple(sorted(c.files.items()))))


@functools.lru_cache(maxsize=None)
def _warp_modules(digest, files):
    """The modules of a closure (by its digest: an edit is a new entry) that import warp. The
    imports are codeversion's, memoised by each module's source (no second parse)."""
    return tuple(m for m, path in files if m not in WARP_MANAGERS
                 and "warp" in codeversion._imports(m, codeversion._read_source(path))[0])


def files_digest(paths, reader):
    """sha256 over the name and the sha256 of each file, in the order given (a source's files, a
    product's extra inputs). A file that cannot be read is an InputError naming it and `reader`."""
    h = hashlib.sha256()
    for f in paths:
        f = Path(f)
        try:
            digest = sha256_file(f)
        except OSError as exc:
            raise InputError(f, f"cannot read it: {exc.strerror or exc} (expected a readable file; {reader} "
                                f"reads it)") from None
        h.update(f.name.encode())
        h.update(digest.encode())
    return h.hexdigest()


def source_content(cfg, s):
    """sha256 of what a source reads: its procedural spec, or the bytes of its file(s)."""
    from bake.pipeline.config import source_path

    spec = s["input"]
    if spec.startswith("procedural:"):
        return sha256_bytes(spec.encode())
    p = Path(source_path(cfg, spec))
    if "{face}" in spec:
        files = sorted(p.parent.glob(p.name.replace("{face}", "*")))
    elif p.is_dir():
        files = sorted(f for f in p.iterdir() if f.is_file())
    else:
        files = [p]
    return files_digest(files, f"source {spec}")


def node_key(cfg, nodes, n):
    """The key of node `n` (and, first, of every node it reads), stored on the nodes."""
    if n.key is not None:
        return n.key
    doc = {"kind": n.kind, "settings": n.settings, "code": code_version(n.kind),
           "inputs": [node_key(cfg, nodes, nodes[i]) for i in n.inputs]}
    if n.kind == "source":
        doc["settings"] = {k: v for k, v in n.settings.items() if k != "input"}
        doc["content"] = source_content(cfg, n.settings)
    elif n.files:  # a product's extra inputs; absent when none, so such a product keeps its key
        doc["files"] = files_digest(n.files, f"products.{n.name}")
    n.key = sha256_bytes(canonical(doc).encode())
    return n.key
