"""The JSON Schema of run configs, generated: the fixed parts below (run settings, sources,
engine outputs, the scene) + one fragment per product of the registry (bake.products, each
from its Settings dataclass). Every enum is taken from the constant the code checks against.

config.schema.json beside this file is the committed copy (for editors: taplo's
`#:schema ./config.schema.json`); `bake schema --write` regenerates it and
tests/pipeline/test_schema_generated.py proves it equal to `generate()`. Validation uses `generate()`,
so a product added as a folder is validated without touching this file.
"""

import json
from pathlib import Path

PATH = Path(__file__).with_name("config.schema.json")

AREA_LIGHTS = ("rect", "disk", "sphere", "line", "polygon")  # the shapes bake.analysis.arealights studies


def config_targets():
    """Engine targets a config can name: those reading bake's chain (an 'engine' target
    prefilters mip 0 itself and is a `bake specular --target` only)."""
    from bake.writers.targets import TARGETS

    return [name for name, t in TARGETS.items() if t.roughness_mapping != "engine"]


def generate(products=None):
    """The whole schema as a dict: fixed parts + the registry's product fragments."""
    from bake import products as registry
    from bake.ingest import FROM_CHOICES, NONFINITE_POLICIES, WORKING_SPACES
    from bake.ingest.sun import SUN_MODES
    from bake.pipeline.presets import QUALITY_PRESETS
    from bake.writers.packing import OVERRANGE_POLICIES

    products = registry.registry() if products is None else products
    targets = config_targets()
    defs = {
        "name": {"type": "string", "pattern": "^[A-Za-z][A-Za-z0-9_.-]*$"},
        "quality": {"enum": list(QUALITY_PRESETS)},
        "path": {"type": "string", "minLength": 1},
        "source": {"type": "object", "additionalProperties": False, "required": ["input"], "properties": {
            "input": {"type": "string", "minLength": 1, "description": "An image file, a folder of faces, a {face} pattern, "
                      "or procedural:sky|uniform|direction|axes[:k=v,...]."},
            "from": {"enum": list(FROM_CHOICES)},
            "nonfinite": {"enum": list(NONFINITE_POLICIES)},
            "colorspace": {"type": "string"},
            "working_space": {"enum": list(WORKING_SPACES)},
            "sun": {"enum": list(SUN_MODES), "description": "extract: the products read the environment with its compact "
                    "dominant sources removed (bake.ingest.sun); keep (default): as it is."}}},
        "product": {"type": "object", "required": ["type"], "properties": {"type": {"enum": list(products)}},
                    "allOf": [{"if": {"properties": {"type": {"const": n}}}, "then": {"$ref": f"#/$defs/{n}"}}
                              for n in products]},
    }
    for name, p in products.items():
        defs[name] = p.schema()
    defs.update({
        "output": {"type": "object", "additionalProperties": False, "required": ["target", "specular", "path"], "properties": {
            "target": {"enum": targets},
            "specular": {"$ref": "#/$defs/name", "description": "A specular product (ggx, cube)."},
            "irradiance": {"$ref": "#/$defs/name", "description": "An irradiance product with an sh2 basis."},
            "path": {"$ref": "#/$defs/path"},
            "intensity": {"type": "number", "exclusiveMinimum": 0},
            "overrange": {"enum": list(OVERRANGE_POLICIES),
                          "description": "Texels above the format's range: fail (default) or clamp (lossy, opt-in)."}}},
        "roughness": {"description": "Perceptual roughness, one value or [min, max].", "oneOf": [
            {"type": "number", "minimum": 0, "maximum": 1},
            {"type": "array", "items": {"type": "number", "minimum": 0, "maximum": 1}, "minItems": 2, "maxItems": 2}]},
        "material": {"type": "object", "additionalProperties": False, "required": ["name"], "properties": {
            "name": {"type": "string"},
            "roughness": {"$ref": "#/$defs/roughness"},
            "sheen": {"type": "boolean", "description": "Has a sheen (cloth) lobe: Charlie chain and cloth DFG."},
            "sheen_roughness": {"$ref": "#/$defs/roughness"},
            "diffuse_only": {"type": "boolean", "description": "No specular lobe at all."},
            "metal": {"type": "boolean", "description": "No diffuse lobe."}}},
        "scene": _scene(targets, OVERRANGE_POLICIES, products),
    })
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "https://github.com/bake-ibl/bake/config.schema.json",
        "title": "bake run configuration",
        "description": "A bake config (TOML): sources, then either explicit products and outputs, or a scene the planner "
                       "derives them from. Paths are relative to the config file's folder. See docs/pipeline.md.",
        "type": "object", "additionalProperties": False, "required": ["sources"],
        "properties": {
            "bake": {"description": "Run-wide settings.", "type": "object", "additionalProperties": False, "properties": {
                "name": {"type": "string", "description": "Name shown in logs and the manifest (default: the config file's stem)."},
                "quality": {"$ref": "#/$defs/quality",
                            "description": "Preset every product inherits unless it sets its own (default: production)."},
                "output_dir": {"type": "string", "description": "Folder of the outputs, relative to the config file "
                               "(default: ./out/<config stem> in the working folder)."},
                "manifest": {"type": "string", "pattern": "\\.json$",
                             "description": "Manifest file name inside output_dir (default: manifest.json)."}}},
            "sources": {"description": "Environments by name.", "type": "object", "minProperties": 1,
                        "propertyNames": {"$ref": "#/$defs/name"}, "additionalProperties": {"$ref": "#/$defs/source"}},
            "products": {"description": "Explicit products by name (alternative to [scene]).", "type": "object",
                         "propertyNames": {"$ref": "#/$defs/name"}, "additionalProperties": {"$ref": "#/$defs/product"}},
            "outputs": {"description": "Engine-target files combining products (e.g. a glTF light from a specular chain "
                                       "and SH).", "type": "object",
                        "propertyNames": {"$ref": "#/$defs/name"}, "additionalProperties": {"$ref": "#/$defs/output"}},
            "scene": {"$ref": "#/$defs/scene"}},
        "$defs": defs,
    }


def _scene(targets, overrange, products):
    from bake.pipeline.planner import DEFAULT_LUT_SIZE, DEFAULT_SIZE, LTC_SIZE, scene_product_tables

    return {
        "description": "What the scene needs; the planner derives the minimal product set (bake plan).",
        "type": "object", "additionalProperties": False, "properties": {
            "gltf": {"$ref": "#/$defs/path", "description": "A glTF 2.0 scene (.gltf / .glb): its materials, lights and "
                     "lightmapped nodes (bake.scene.gltf). Relative to the config's folder."},
            "sidecar": {"$ref": "#/$defs/path", "description": "A TOML sidecar of node flags and area lights "
                        "(default: <scene>.bake.toml beside the scene when present)."},
            **scene_product_tables(products),
            "source": {"$ref": "#/$defs/name", "description": "The environment (default: the only source)."},
            "size": {"type": "integer", "minimum": 1, "maximum": 8192,
                     "description": f"Specular face width of mip 0 (default {DEFAULT_SIZE})."},
            "lut_size": {"type": "integer", "minimum": 2, "maximum": 4096,
                         "description": f"DFG table width = height (default {DEFAULT_LUT_SIZE})."},
            "ltc_size": {"type": "integer", "minimum": 2, "maximum": 256,
                         "description": f"LTC table width = height (default {LTC_SIZE}, the published size; the fit costs "
                                        "about 0.1 s per texel row on 2 cores)."},
            "bases": {"type": "array", "minItems": 1, "items": {"type": "string"},
                      "description": "Irradiance bases (default [\"sh2\"])."},
            "background": {"type": "boolean", "description": "The environment is seen directly (a sky box): bake a cube of it."},
            "targets": {"type": "array", "minItems": 1, "uniqueItems": True, "items": {"enum": ["exr", *targets]},
                        "description": "exr = bake's own files (default); others: engine files via bake.writers.targets."},
            "overrange": {"enum": list(overrange), "description": "Engine targets whose format has a finite range (glTF "
                          "RGBD: 255): fail on brighter texels, or clamp them (lossy, opt-in; default error)."},
            "materials": {"type": "array", "minItems": 1, "items": {"$ref": "#/$defs/material"}},
            "lights": {"type": "object", "additionalProperties": False, "properties": {
                "environment": {"type": "boolean", "description": "The environment lights the scene (default true)."},
                "area": {"type": "array", "uniqueItems": True, "items": {"enum": list(AREA_LIGHTS)}}}},
        }}


def text(doc=None):
    """The committed file's text: the schema as indented JSON (the same form `bake schema` prints)."""
    return json.dumps(generate() if doc is None else doc, indent=2) + "\n"


def write(path=PATH):
    """Regenerate config.schema.json; returns True when its bytes changed."""
    new = text()
    old = path.read_text(encoding="utf-8") if path.exists() else None
    if old != new:
        path.write_text(new, encoding="utf-8")
    return old != new
