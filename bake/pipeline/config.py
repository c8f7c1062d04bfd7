"""Run configs: TOML -> validated, defaults filled, products resolved (bake run / plan / batch).

The schema (bake/pipeline/schema/config.schema.json, printed by `bake schema`) is the single statement of
every key, its type and its range; a misspelt key is an error, never ignored. Validation runs in
three steps, each raising one ConfigError that names the key path and what was expected:

  1. TOML syntax                          `configs/x.toml: line 3: ...`
  2. the JSON Schema                      `configs/x.toml: products.spec.sizee: unknown key ...`
  3. cross-references and the facts a     `products.spec.source: unknown source 'hdr' ...`,
     schema cannot state                  `outputs.glb: target gltf needs a power-of-two size ...`

A `[scene]` is turned into products and outputs by bake.pipeline.planner before step 3, so an explicit
config and a planned one are checked by the same code. All paths in a config are relative to the
config file's folder.
"""

import copy
import functools
import json
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from bake.errors import ConfigError
from bake.pipeline.presets import DEFAULT_QUALITY, QUALITY_PRESETS  # noqa: F401 (the config's presets)
from bake.products import option_check

SCHEMA_PATH = Path(__file__).with_name("schema") / "config.schema.json"  # the committed copy of schema()

# Defaults filled into every product come from its Settings dataclass (bake.products); the cache keys
# on the filled values, so `size = 128` written out and left to default hash the same.
# `overrange` (and `format`, when given) belong to the product's write node, not to its cache entry
# (bake.pipeline.graph.build): the range policy of the writers, bake.writers.packing.fit_range.
def defaults():
    """{product type: its filled defaults}, from the registry."""
    from bake import products

    return {name: p.defaults() for name, p in products.registry().items()}


def __getattr__(name):  # DEFAULTS / ENV_PRODUCTS: derived from the registry on first use
    from bake import products

    if name == "DEFAULTS":
        return defaults()
    if name == "ENV_PRODUCTS":  # products that read a source
        return tuple(n for n, p in products.registry().items() if p.reads_source)
    raise AttributeError(name)


SOURCE_DEFAULTS = {"nonfinite": "error", "working_space": "lin_rec709"}


@functools.cache
def schema():
    """The JSON Schema every config is validated against, generated from the product registry
    (bake.pipeline.schema.generate; config.schema.json is its committed copy)."""
    from bake.pipeline.schema import generate

    return generate()


@dataclass
class Config:
    path: Path  # the config file (or a label for a dict config)
    base_dir: Path  # folder relative paths are resolved against
    name: str
    quality: str
    output_dir: Path
    manifest: str
    sources: dict  # name -> {input, from, nonfinite, colorspace, working_space}
    products: dict  # name -> settings (type + filled defaults)
    outputs: dict  # name -> {target, specular, irradiance, path, intensity}
    plan: list = field(default_factory=list)  # planner decisions when the config has a [scene]
    raw: dict = field(default_factory=dict)


def load(path, output_dir=None, source_override=None) -> Config:
    """Read, validate and resolve the config at `path`. `output_dir` overrides [bake].output_dir;
    `source_override` replaces the input of the config's only source (bake batch --envs)."""
    from bake.errors import BakeError
    from bake.gates.inputs import check_file

    path = Path(path)
    try:  # a named pipe or a device would block or never end
        check_file(path, "expected a .toml config file")
    except BakeError as exc:
        raise ConfigError(path, exc.what.replace("file does not exist", "config file does not exist")) from None
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(path, f"not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(path, "not a UTF-8 text file (expected TOML)") from None
    return from_dict(data, path, output_dir=output_dir, source_override=source_override)


NAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


def from_dict(data, path="config", output_dir=None, source_override=None) -> Config:
    path = Path(path)
    data = copy.deepcopy(data)
    refuse_nonfinite(data, path)
    refuse_unavailable(data, path)
    validate_schema(data, path)
    if source_override is not None:
        if len(data["sources"]) != 1:
            raise ConfigError(path, f"sources: --envs needs a config with exactly one source, it has {len(data['sources'])} "
                                    f"({', '.join(data['sources'])})")
        (only,) = data["sources"]
        data["sources"][only]["input"] = str(source_override)
    base = path.parent if path.suffix else Path(".")
    general = data.get("bake", {})
    name = general.get("name", path.stem)
    if not NAME_PATTERN.match(str(name)) or set(str(name)) <= {"."}:
        raise ConfigError(path, f"bake.name: {name!r} is not a plain name (expected letters, digits, _ . - and no "
                                "folder separators: it names the default output folder out/<name>)")
    quality = general.get("quality", DEFAULT_QUALITY)
    if output_dir is not None:
        out = Path(output_dir)
    elif "output_dir" in general:
        out = base / general["output_dir"]
    else:
        out = Path("out") / name
    sources = {k: {**SOURCE_DEFAULTS, **v} for k, v in data["sources"].items()}

    has_products = bool(data.get("products")) or bool(data.get("outputs"))
    decisions = []
    if "scene" in data:
        if has_products:
            raise ConfigError(path, "scene: a config has either [scene] (the planner picks products) or [products]/[outputs], "
                                    "not both")
        from bake.pipeline import planner

        planned = planner.plan(data["scene"], sources, where=path, base_dir=base)
        products, outputs, decisions = planned.products, planned.outputs, planned.decisions
        for sname, over in (planned.sources or {}).items():  # e.g. sun = "keep" where no material sees it
            sources[sname] = {**sources[sname], **over}
    elif has_products:
        products, outputs = data.get("products", {}), data.get("outputs", {})
    else:
        raise ConfigError(path, "nothing to bake (expected a [products.NAME] table, an [outputs.NAME] table, or a [scene])")

    from bake import products as registry

    kinds = registry.registry()
    resolved = {}
    for pname, p in products.items():
        kind = kinds[p["type"]]
        resolved[pname] = kind.resolve({**kind.defaults(), **p}, quality, QUALITY_PRESETS)
    outputs = {k: {"intensity": 1.0, "overrange": "error", **v} for k, v in outputs.items()}
    cfg = Config(path=path, base_dir=base, name=name, quality=quality, output_dir=out,
                 manifest=general.get("manifest", "manifest.json"), sources=sources, products=resolved,
                 outputs=outputs, plan=decisions, raw=data)
    check(cfg)
    return cfg


# ------------------------------------------------------------------------------------ schema
def refuse_unavailable(data, where):
    """A product whose folder exists but does not import (a broken or partial build) is named as
    such, not as an unknown type."""
    from bake.products import unavailable

    missing = unavailable()
    for pname, p in (data.get("products") or {}).items():
        kind = p.get("type") if isinstance(p, dict) else None
        if isinstance(kind, str) and kind in missing:
            raise ConfigError(where, f"products.{pname}: product {kind!r} is not available in this build "
                                     f"({missing[kind]}); remove the product or update bake")


def refuse_nonfinite(data, where, at=()):
    """TOML allows nan and inf, and a JSON Schema range test is false for NaN in both directions:
    refuse every non-finite number anywhere in a config, naming its key path."""
    if isinstance(data, dict):
        for k, v in data.items():
            refuse_nonfinite(v, where, at + (k,))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            refuse_nonfinite(v, where, at + (i,))
    elif isinstance(data, float) and not math.isfinite(data):
        raise ConfigError(where, f"{_key_path(list(at))}: {data} is not a finite number (expected a finite number)")


def validate_schema(data, where):
    """Raise one ConfigError for the first (deepest) schema violation, naming its key path."""
    import jsonschema

    validator = jsonschema.Draft202012Validator(schema())
    errors = sorted(validator.iter_errors(data), key=lambda e: (-len(e.absolute_path), list(map(str, e.absolute_path))))
    if errors:
        raise ConfigError(where, describe(errors[0]))


def _key_path(parts):
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


def describe(err):
    """A jsonschema error as `key.path: what is wrong (expected ...)`."""
    path = list(err.absolute_path)
    v = err.validator
    if v == "additionalProperties":
        allowed = sorted(err.schema.get("properties", {}))
        extra = sorted(set(err.instance) - set(allowed)) if isinstance(err.instance, dict) else []
        key = extra[0] if extra else "?"
        hint = _closest(key, allowed)
        return (f"{_key_path(path + [key])}: unknown key{' (did you mean ' + repr(hint) + '?)' if hint else ''} "
                f"(expected one of: {', '.join(allowed)})")
    if v == "required":
        missing = err.message.split("'")[1] if "'" in err.message else err.message
        return f"{_key_path(path + [missing])}: missing (required)"
    if v == "type":
        return f"{_key_path(path)}: {_show(err.instance)} is a {type(err.instance).__name__} (expected {_type_word(err.validator_value)})"
    if v in ("enum", "const"):
        choices = err.validator_value if v == "enum" else [err.validator_value]
        return f"{_key_path(path)}: {_show(err.instance)} (expected one of: {', '.join(map(str, choices))})"
    if v in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
        op = {"minimum": ">=", "maximum": "<=", "exclusiveMinimum": ">", "exclusiveMaximum": "<"}[v]
        return f"{_key_path(path)}: {_show(err.instance)} is out of range (expected {op} {err.validator_value})"
    if v in ("minItems", "maxItems"):
        return f"{_key_path(path)}: {len(err.instance)} items (expected {'at least' if v == 'minItems' else 'at most'} {err.validator_value})"
    if v == "minProperties":
        return f"{_key_path(path)}: empty (expected at least {err.validator_value} entry)"
    if v == "pattern":
        if path and path[-1] == "output":
            return f"{_key_path(path)}: {_show(err.instance)} has an extension this product cannot write (expected a name matching {err.validator_value})"
        return f"{_key_path(path)}: {_show(err.instance)} does not match {err.validator_value}"
    if v == "propertyNames":
        return f"{_key_path(path)}: {err.message} (names start with a letter: letters, digits, _ . -)"
    if v == "oneOf":
        return f"{_key_path(path)}: {_show(err.instance)} (expected a number in [0, 1] or [min, max])"
    if v == "uniqueItems":
        return f"{_key_path(path)}: repeated items (expected each once)"
    return f"{_key_path(path)}: {err.message}"


def _show(x):
    return json.dumps(x) if not isinstance(x, (dict, list)) else type(x).__name__


def _type_word(t):
    t = t if isinstance(t, list) else [t]
    words = {"integer": "an integer", "number": "a number", "string": "a string", "boolean": "true or false",
             "object": "a table", "array": "a list"}
    return " or ".join(words.get(x, x) for x in t)


def _closest(key, allowed):
    import difflib

    m = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
    return m[0] if m else None


# ------------------------------------------------------------------------- cross-references
def source_path(cfg, spec):
    """A source's input resolved against the config's folder (procedural specs unchanged)."""
    if spec.startswith("procedural:"):
        return spec
    p = Path(spec)
    return str(p if p.is_absolute() else cfg.base_dir / p)


def check(cfg: Config):
    """The facts the schema cannot state: references, files that must exist, sizes per target."""
    from bake.writers.targets import chain_sizes, get_target

    w = cfg.path
    for sname, s in cfg.sources.items():
        spec = s["input"]
        from bake.errors import BakeError
        from bake.gates import inputs

        try:  # the input gate: parameters in range, regular files only, within the memory budget
            inputs.check(source_path(cfg, spec))
        except BakeError as exc:
            named = exc.where and exc.where not in (spec, source_path(cfg, spec))  # a face file, a folder entry
            where = f"{exc.where}: " if named else ("" if spec.startswith("procedural:") else f"{spec} ")
            raise ConfigError(w, f"sources.{sname}.input: {where}{exc.what}") from None
    from bake import products as registry

    kinds = registry.registry()
    for pname, p in cfg.products.items():
        key = f"products.{pname}"
        kind = kinds[p["type"]]
        if kind.reads_source and p["source"] not in cfg.sources:
            raise ConfigError(w, f"{key}.source: unknown source {p['source']!r} (expected one of: {', '.join(cfg.sources)})")
        kind.validate(p, key, w, cfg)
        if "output" in p and p.get("format") and Path(p["output"]).suffix.lower() not in (".ktx2", ".dds", ".json", ".h"):
            from bake.writers.image import pixel_type

            option_check(w, key, lambda: pixel_type(p["output"], p["format"], option="format"))
    for oname, o in cfg.outputs.items():
        key = f"outputs.{oname}"
        t = get_target(o["target"])
        sp = cfg.products.get(o["specular"])
        if sp is None or sp["type"] != "specular":
            raise ConfigError(w, f"{key}.specular: {o['specular']!r} is not a specular product (expected one of: "
                                 f"{', '.join(n for n, q in cfg.products.items() if q['type'] == 'specular') or 'none defined'})")
        if sp["lobe"] != "ggx" or sp["layout"] != "cube" or sp["first_mip"] != 0:
            raise ConfigError(w, f"{key}.specular: target {t.name} needs a full GGX cube chain (products.{o['specular']} has "
                                 f"lobe {sp['lobe']}, layout {sp['layout']}, first_mip {sp['first_mip']})")
        if t.name == "gltf" and sp["size"] & (sp["size"] - 1):
            raise ConfigError(w, f"products.{o['specular']}.size: {sp['size']} is not a power of two (target gltf needs one)")
        if sp["mapping"] != t.roughness_mapping:
            raise ConfigError(w, f"{key}.specular: target {t.name} reads mips with mapping {t.roughness_mapping!r} "
                                 f"(products.{o['specular']}.mapping is {sp['mapping']!r})")
        want = chain_sizes(sp["size"], t)
        if sp["min_size"] != want[-1]:
            raise ConfigError(w, f"{key}.specular: target {t.name} wants the chain to stop at {want[-1]} "
                                 f"(set products.{o['specular']}.min_size = {want[-1]})")
        if t.name == "gltf" and "irradiance" not in o:
            raise ConfigError(w, f"{key}.irradiance: missing (target gltf needs irradiance SH)")
        if "irradiance" in o:
            ip = cfg.products.get(o["irradiance"])
            if ip is None or ip["type"] != "irradiance" or "sh2" not in ip["bases"] or ip["frame"] != "yup":
                raise ConfigError(w, f"{key}.irradiance: {o['irradiance']!r} is not an irradiance product with an sh2 basis "
                                     "in the yup frame")
        if Path(o["path"]).suffix.lower() != t.container and not (t.name == "gltf" and o["path"].endswith(".gltf")):
            raise ConfigError(w, f"{key}.path: target {t.name} writes {t.container} (got {o['path']!r})")
    if not any("output" in p for p in cfg.products.values()) and not cfg.outputs:
        raise ConfigError(w, "no product has an output and there are no [outputs] (expected at least one file to write)")
    check_outputs(cfg)


def planned_files(key, p):
    """Every file a product or target writes, relative to the output folder (side files and
    patterns expanded exactly as the product's writers expand them)."""
    out = p.get("output", p.get("path"))
    if "type" not in p:  # an engine target: one file
        return [out]
    from bake import products

    return products.get(p["type"], key).planned_files(out, p)


def check_outputs(cfg):
    """The output gate for a config: every file it writes (outputs, side files, the manifest and
    bake-run.json) is inside the output folder, none is written twice, none is an input."""
    from bake.errors import BakeError
    from bake.gates import outputs as gate
    from bake.gates.inputs import files_of

    w = cfg.path
    out_dir = Path(cfg.output_dir)
    owner = {}  # normalised relative path -> the key that writes it
    probe = out_dir
    while not probe.exists() and probe != probe.parent:  # the output folder, or what will hold it
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise ConfigError(w, f"bake.output_dir: {probe} is not a folder (expected a folder, or a new name, to write "
                             "the outputs into)")

    def claim(rel, key):
        try:
            norm = gate.confine(rel, out_dir, key)
        except BakeError as exc:
            raise ConfigError(w, f"{key}: {exc.what}") from None
        if norm in owner:
            raise ConfigError(w, f"{key}: output {rel!r} is also written by {owner[norm]} (expected distinct outputs)")
        owner[norm] = key

    claim(cfg.manifest, "bake.manifest")
    claim("bake-run.json", "the run report bake-run.json")
    for pname, p in cfg.products.items():
        if "output" in p:
            for f in planned_files(f"products.{pname}", p):
                claim(f, f"products.{pname}.output")
    for oname, o in cfg.outputs.items():
        claim(o["path"], f"outputs.{oname}.path")
    inputs = [(sname, f) for sname, s in cfg.sources.items() for f in files_of(source_path(cfg, s["input"]))]
    inputs.append(("the config file", cfg.path))
    for norm, key in owner.items():
        target = out_dir / norm
        for sname, f in inputs:
            if gate.same_file(target, f):
                what = sname if sname == "the config file" else f"the input of sources.{sname}"
                raise ConfigError(w, f"{key}: {norm!r} is {what} ({f}) (expected an output that does not overwrite "
                                     "an input)")


def ltc_available():
    """Whether the ltc product is in this build (its folder imports)."""
    from bake import products

    return "ltc" in products.registry()
