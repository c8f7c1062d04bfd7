"""Products: one package per product, bake/products/<name>/, each exporting `PRODUCT`.

A product is what the pipeline computes from (at most) one environment and the files it names
(`files`), and caches as arrays + metadata: convert, specular, irradiance, dfg, ltc. Everything a
product kind means lives in its package; the graph and its keys (bake.pipeline.graph, .keys), the
config (bake.pipeline.config), the JSON Schema (bake.pipeline.schema), the report
(bake.analysis.report) and the commands (bake.cli.commands.<name>: read -> build -> write) loop
over `registry()` or call its product, and never name another. Adding a product is adding one
folder here.

The protocol (`Product`), in the order a config run uses it:

    Settings            a dataclass, one `setting(...)` field per config key: default, help,
                        JSON type, choices or range. DEFAULTS and the schema fragment come from it.
    name, rank          the config's `type = "<name>"`; rank orders the registry (schema, report)
    reads_source        True: the product has a `source` key and build() gets its environment
    output_schema       JSON Schema of the product's `output` key (its writable extensions)
    resolve(p, quality, presets)  fill what depends on the run's quality preset (p has the
                        defaults filled; presets = bake.pipeline.config.QUALITY_PRESETS)
    validate(p, key, where, cfg)  the facts the schema cannot state (ConfigError naming `key`)
    planned_files(out, p)         every file a write of `out` creates (side files, patterns)
    files(p, cfg)       the extra input files the product reads besides its environment source (a
                        glTF scene and its buffers, a mask), as paths it opens (resolve a relative
                        one against the config's folder: bake.pipeline.config.source_path(cfg, x)).
                        The node's key hashes each file's name and sha256 (bake.pipeline.keys), so
                        editing one re-keys this product and what reads it, nothing else; build()
                        gets the list again as s["files"] (so no Settings field may be named
                        `files`). BaseProduct: none
    build(s, env)       -> (arrays, meta, error): what the cache entry holds (arrays go to data.npz,
                        meta and the error estimate to info.json). meta["seconds"], if present,
                        holds the build's own timings: the graph moves it out of meta (to the
                        entry's `build_seconds`), so meta is the same for the same inputs; a
                        command reads it for its --json summary. The error may be a function
                        of no arguments that returns it, when computing it costs time a command
                        that does not print it should not spend: callers that record it call
                        `error_of(error)`
    load(arrays, meta)  the product's value from a cache entry (a SpecularChain, a table, ...)
    write(out, arrays, meta, ws, source_label)   its own output file(s) by extension, returning
                        their paths; ws holds the write settings (a config's overrange,
                        pixel_format, packing; a command adds its own: texel_format, zstd,
                        target, ...). A command is read -> build -> write through these two
    report              the module of its `bake report` sweep (bake.analysis.report.<name>), or None
    scene_product       True: a glTF scene (`scene.gltf`) calls for it; it has a [scene.<name>] table
                        of its own settings, and the planner asks its plan_scene (BaseProduct: False)
    plan_scene(sc, scene, src, env_light)   a scene product's decision for `bake plan`:
                        (needed, reason, settings). sc is the bake.scene.model.Scene (None when the
                        config names no scene file), scene the [scene] table (its [scene.<name>]
                        table is scene.get(name, {})), src the source lighting the scene, env_light
                        whether the environment lights it; settings are the product's config entry
                        (type, source, output, ...) when needed
    code_roots          the modules whose import closure is its code version, the code part of its
                        cache key (bake.pipeline.keys; BaseProduct: its own package). Declare
                        more only for code it runs without importing it

A package exports PRODUCT itself or from its `product` module (bake/products/<name>/product.py).
`registry()` discovers the packages with pkgutil over this package's __path__ (a test puts a
folder of its own on that path to add a toy product).
"""

import dataclasses
import importlib
import importlib.util
import pkgutil
import weakref
from typing import Any, Protocol, runtime_checkable

# Pixel formats of an .exr (or .tif) output: half or float channels (bake.writers.image.pixel_type).
EXR_FORMATS = ("rgba16f", "rgba32f")


def setting(default=dataclasses.MISSING, *, help=None, type=None, choices=None, minimum=None, maximum=None,
            exclusive_minimum=None, required=False, fill=True, schema=None):
    """One config key of a product's Settings dataclass.

    default    the value filled into the config when the key is absent (None: left absent)
    help       its description (the schema's `description`, and the CLI help where they agree)
    type       JSON type: "integer", "number", "string", "boolean", "array" (omit with choices)
    choices    the allowed values (a tuple taken from the module's own constant)
    minimum / maximum / exclusive_minimum   the range of a number
    required   the schema requires the key
    fill       False: the default documents the key but is not filled (it is filled elsewhere)
    schema     extra JSON Schema keywords (items, minItems, ...), or a whole {"$ref": ...}
    """
    meta = {"help": help, "type": type, "choices": tuple(choices) if choices is not None else None,
            "minimum": minimum, "maximum": maximum, "exclusive_minimum": exclusive_minimum,
            "required": required, "fill": fill, "schema": schema or {}}
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata={"bake": meta})
    return dataclasses.field(default=None if default is dataclasses.MISSING else default, metadata={"bake": meta})


def _fields(cls):
    return [(f, f.metadata["bake"]) for f in dataclasses.fields(cls) if "bake" in f.metadata]


def _default(f):
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return f.default


def defaults(cls):
    """The config defaults of a Settings dataclass: every filled field with a default."""
    return {f.name: _default(f) for f, m in _fields(cls) if m["fill"] and _default(f) is not None}


def property_schema(f, m):
    """The JSON Schema of one setting."""
    out = {}
    if m["choices"] is not None:
        out["enum"] = list(m["choices"])
    elif m["type"] is not None:
        out["type"] = m["type"]
    for key, word in (("minimum", "minimum"), ("maximum", "maximum"), ("exclusive_minimum", "exclusiveMinimum")):
        if m[key] is not None:
            out[word] = m[key]
    out.update(m["schema"])
    if m["help"] and "$ref" not in m["schema"]:
        out["description"] = m["help"]
    return out


@runtime_checkable
class Product(Protocol):
    name: str
    rank: int
    Settings: type
    reads_source: bool
    output_schema: dict
    report: Any
    code_roots: tuple

    def resolve(self, p: dict, quality: str, presets: dict) -> dict: ...

    def validate(self, p: dict, key: str, where, cfg) -> None: ...

    def planned_files(self, out: str, p: dict) -> list: ...

    def files(self, p: dict, cfg) -> list: ...

    def build(self, s: dict, env) -> tuple: ...

    def load(self, arrays: dict, meta: dict): ...

    def write(self, out, arrays: dict, meta: dict, ws: dict, source_label: str = None) -> None: ...


class BaseProduct:
    """Defaults of the protocol a product may keep: no preset, no extra checks, one file, its own
    package as its code."""

    rank = 100
    reads_source = False
    scene_product = False
    output_schema = {"$ref": "#/$defs/path"}
    report = None

    @property
    def code_roots(self):
        """The package that defines the product (bake/products/<name>/): its import closure is
        everything the product runs, as long as it imports what it runs. A class attribute in a
        product overrides it."""
        import sys

        module = type(self).__module__
        spec = getattr(sys.modules.get(module), "__spec__", None)
        is_package = spec is not None and spec.submodule_search_locations is not None
        return (module if is_package else module.rpartition(".")[0],)

    def defaults(self):
        return defaults(self.Settings)

    def schema(self):
        """This product's $defs fragment: type, source, every setting, output."""
        props = {"type": {"const": self.name}}
        required = ["type"]
        if self.reads_source:
            props["source"] = {"$ref": "#/$defs/name"}
            required.append("source")
        for f, m in _fields(self.Settings):
            props[f.name] = property_schema(f, m)
            if m["required"]:
                required.append(f.name)
        props["output"] = self.output_schema
        return {"type": "object", "additionalProperties": False, "required": required, "properties": props}

    def resolve(self, p, quality, presets):
        return p

    def validate(self, p, key, where, cfg):
        return None

    def planned_files(self, out, p):
        return [out]

    def files(self, p, cfg):
        return []

    def load(self, arrays, meta):
        return arrays

    def __repr__(self):
        return f"<product {self.name}>"


def error_of(error):
    """A build's error estimate, computed now if the build returned it as a function."""
    return error() if callable(error) else error


def mean_error(levels, source):
    """Relative change of the sphere-mean luminance per level from the source's: a normalised,
    rotation-invariant lobe (and a resampling) preserves it, so any change is error."""
    import numpy as np

    luma = source.luma()
    ref = float(np.dot(source.mean_radiance(), luma))
    out = []
    for env in levels:
        m = float(np.dot(env.mean_radiance(), luma))
        out.append(round(abs(m - ref) / ref, 6) if ref > 0 else 0.0)
    return out


def option_check(where, key, fn):
    """Run a product's own validator (which names its CLI option, e.g. --samples), naming the config
    key instead: `products.dfg.samples: ...`."""
    from bake.errors import ConfigError

    try:
        fn()
    except ConfigError as exc:
        opt = (exc.where or "").lstrip("-").replace("-", "_")
        raise ConfigError(where, f"{key}.{opt}: {exc.what}" if opt else f"{key}: {exc.what}") from None


_CHECKED = weakref.WeakSet()  # products that passed _check (an isinstance on a Protocol costs ~0.1 ms)


def _check(mod, obj):
    from bake.errors import BakeError

    if obj in _CHECKED:
        return obj
    if not isinstance(obj, Product) or not dataclasses.is_dataclass(getattr(obj, "Settings", None)):
        raise BakeError(mod, "PRODUCT does not satisfy bake.products.Product (expected name, rank, a Settings "
                             "dataclass, reads_source, output_schema, report, code_roots, resolve, validate, "
                             "planned_files, files, build, load, write)")
    if "files" in {f.name for f in dataclasses.fields(obj.Settings)}:
        raise BakeError(mod, "Settings has a field `files` (expected another name: build() gets the product's "
                             "extra input files as s['files'])")
    _CHECKED.add(obj)
    return obj


def registry():
    """{name: PRODUCT} of every package under bake/products/ (this package's __path__), by rank.
    Discovered each call (cheap: the modules are imported once)."""
    found = []
    _UNAVAILABLE.clear()
    for info in pkgutil.iter_modules(__path__):
        if not info.ispkg:
            continue
        try:
            mod = importlib.import_module(f"{__name__}.{info.name}")
        except ImportError as exc:  # a folder that does not import: named by unavailable(), not served
            _UNAVAILABLE[info.name] = f"bake/products/{info.name}/ does not import: {exc}"
            continue
        obj = getattr(mod, "PRODUCT", None)
        if obj is None and importlib.util.find_spec(f"{mod.__name__}.product") is not None:
            mod = importlib.import_module(f"{mod.__name__}.product")  # the package's product module
            obj = getattr(mod, "PRODUCT", None)
        if obj is not None:
            found.append(_check(mod.__name__, obj))
    found.sort(key=lambda p: (p.rank, p.name))
    return {p.name: p for p in found}


_UNAVAILABLE = {}


def unavailable():
    """{name: why} of the product folders that exist but do not import (filled by registry())."""
    registry()
    return dict(_UNAVAILABLE)


def get(name, where=None):
    from bake.errors import BakeError

    # A product's own package first: a command needs one product, and registry() imports every
    # one of them (0.38 s CPU of a whole `bake convert` process against 0.01 s for its own).
    own = None
    if isinstance(name, str) and name.isidentifier():
        spec = importlib.util.find_spec(f"{__name__}.{name}")
        try:
            if spec is not None and spec.submodule_search_locations is not None:
                mod = importlib.import_module(f"{__name__}.{name}")
                own = getattr(mod, "PRODUCT", None)
                if own is None and importlib.util.find_spec(f"{mod.__name__}.product") is not None:
                    mod = importlib.import_module(f"{mod.__name__}.product")
                    own = getattr(mod, "PRODUCT", None)
        except ImportError:  # registry() names it as unavailable
            own = None
        if own is not None and _check(mod.__name__, own).name == name:
            return own
    products = registry()
    if name not in products:
        raise BakeError(where or name, f"unknown product kind {name!r} (expected one of: {', '.join(products)})")
    return products[name]
