"""The planner: a `[scene]` -> the minimal set of products, each with the reason it is needed,
and every product it skips with the reason it is not (`bake plan`).

Like colour-science's conversion graph, which runs only the functions on the path it needs, the
planner derives products from what the scene's materials, lights and targets call for:

  product            needed when                                        skipped when
  specular_ggx       the environment lights a material with a specular  every material is diffuse-only,
                     lobe; its sharpest mips are dropped when no        or no environment light
                     material is smoother than their roughness
  specular_charlie   a material has sheen (Estevez & Kulla 2017)        no material has sheen
  irradiance         a material has a diffuse lobe, or an engine        every material is a metal and
                     target carries SH                                  no target needs SH
  dfg                a specular (GGX) or sheen lobe under the split     no specular or sheen lobe, or no
                     sum: kind multiscatter, cloth or all               environment light
  ltc                area lights on a specular material (Heitz 2016)    no area lights; or only diffuse
                                                                        materials (the clamped cosine is
                                                                        the identity LTC: no table)
  background         the environment is seen directly (a sky box)       scene.background is false
  target:<name>      each engine target in scene.targets                the scene is diffuse-only (the
                                                                        engine files need a chain)
  sun (a source's    the source says sun = "extract" and a material     every material is diffuse-only
  setting)           has a specular lobe at roughness <= 0.75: the      or rougher than 0.75: the source
                     products read the residual (bake.ingest.sun)       is read whole (sun = "keep")

"No sharp mips": with the chain's mip <-> roughness mapping r(l), the first level kept is the
last one with r(l) <= the smallest roughness of any material using the lobe, so a renderer
reading roughness r_min still interpolates between two baked levels. Engine targets address
mips from roughness 0 at mip 0, so their chains are kept whole (said in the plan).

A scene file. `scene.gltf` names a glTF 2.0 scene (bake.scene.gltf.read): its materials stand in
for `scene.materials` (which, when given too, overrides them), its area lights join
`scene.lights.area`, and its lightmapped nodes call for the lightmap product:

  lightmap           a node is lightmapped (glTF extras or the sidecar)  no node is lightmapped: no
                     (xatlas UVs, embree rays; lit by the environment     unwrap and no rays
                     with visibility, the scene's sun, punctual, area
                     and emissive lights; `scene.lightmap.bounces`,
                     default 0 = direct light only)

glTF material -> planner material: metallic = 1 is a metal (no diffuse lobe); specularFactor = 0
and not metallic is diffuse-only; a sheen colour > 0 is sheen (sheenRoughnessFactor its roughness);
the roughness factor is the material's roughness. glTF's default material (metallic 1, roughness 1)
stands in for a primitive without one.
"""

from dataclasses import asdict, dataclass

from bake.errors import ConfigError

DEFAULT_SIZE = 256
DEFAULT_LUT_SIZE = 128
LTC_SIZE = 64  # the published LTC tables are 64 x 64 (Heitz et al. 2016)


@dataclass
class Decision:
    name: str
    kind: str
    needed: bool
    reason: str
    settings: dict = None

    def as_dict(self):
        return asdict(self)


@dataclass
class Plan:
    products: dict
    outputs: dict
    decisions: list
    sources: dict = None  # {source: settings it overrides}: the planner's say on a source (sun)


def _range(value, default=(0.0, 1.0)):
    if value is None:
        return default
    if isinstance(value, (int, float)):
        return (float(value), float(value))
    lo, hi = float(value[0]), float(value[1])
    if lo > hi:
        raise ConfigError("roughness", f"[{lo:g}, {hi:g}] is not a range (expected [min, max] with min <= max)")
    return (lo, hi)


def first_kept_mip(size, r_min, mapping="linear", layout="cube", min_size=1):
    """Index of the sharpest level a material with roughness >= r_min can read (see module doc)."""
    from bake.products.specular import level_roughness, level_sizes

    levels = len(level_sizes(size, layout, min_size))
    rough = level_roughness(levels, mapping)
    k = 0
    for lev, r in enumerate(rough):
        if r <= r_min + 1e-12:
            k = lev
    return min(k, levels - 2) if levels > 1 else 0  # keep at least two levels to interpolate between


def _names(materials):
    return ", ".join(m["name"] for m in materials)


# glTF area-light kinds -> the shapes of scene.lights.area (bake.analysis.arealights): a tube is
# studied as its axis, a line light.
GLTF_AREA = {"rect": "rect", "disk": "disk", "sphere": "sphere", "tube": "line"}


# Scene-file products (bake.products: `scene_product = True`) pass a [scene.<name>] table through
# to their settings (minus these keys, which the planner fills): the table's schema is the
# product's own.
PLANNED_KEYS = ("type", "source", "output", "scene", "sidecar", "environment")


def scene_products(products=None):
    """{name: product} of the scene products, in registry (rank) order: derived, never listed."""
    if products is None:
        from bake.products import registry

        products = registry()
    return {n: p for n, p in products.items() if getattr(p, "scene_product", False)}


def scene_product_tables(products):
    """{name: schema} of the [scene.<name>] tables: each scene product's settings schema."""
    out = {}
    for name, prod in scene_products(products).items():
        frag = prod.schema()
        props = {k: v for k, v in frag["properties"].items() if k not in PLANNED_KEYS}
        out[name] = {"type": "object", "additionalProperties": False, "properties": props,
                     "description": f"Settings of the {name} product the planner runs for the scene file "
                                    "(bake.products." + name + ")."}
    return out


def read_scene(scene, base_dir, where):
    """The glTF scene `scene.gltf` names (relative to the config's folder), or None."""
    from pathlib import Path

    if "gltf" not in scene:
        return None
    from bake.scene import gltf

    base = Path(base_dir) if base_dir is not None else Path(".")
    path = base / scene["gltf"]
    sidecar = base / scene["sidecar"] if "sidecar" in scene else None
    for key, p in (("gltf", path), ("sidecar", sidecar)):
        if p is not None and not p.is_file():
            raise ConfigError(where, f"scene.{key}: {scene[key]}: no such file (expected a "
                                     + ("glTF scene, .gltf or .glb)" if key == "gltf" else "TOML sidecar)"))
    return gltf.read(path, sidecar=sidecar)


def scene_materials(sc):
    """The planner's materials from a glTF scene's: those some mesh uses (module docstring)."""
    used = sorted({m.material for m in sc.meshes})
    out = []
    for i in used:
        mat = sc.material(i)
        r = float(mat.roughness)
        m = {"name": mat.name or f"material_{i}", "roughness": [r, r]}
        if mat.metallic >= 1.0:
            m["metal"] = True
        elif mat.specular <= 0.0:
            m["diffuse_only"] = True
        if mat.has_sheen:
            m["sheen"] = True
            m["sheen_roughness"] = [float(mat.sheen_roughness)] * 2
        out.append(m)
    return out


def plan(scene, sources, where="config", base_dir=None) -> Plan:
    from bake.writers.targets import chain_sizes, get_target

    sc = read_scene(scene, base_dir, where)
    if "materials" not in scene and sc is None:
        raise ConfigError(where, "scene: no materials (expected scene.materials, or scene.gltf naming a glTF scene file)")
    if sc is not None:
        scene = dict(scene)
        if "materials" not in scene:
            scene["materials"] = scene_materials(sc)
        kinds = [GLTF_AREA[l.kind] for l in sc.lights if l.kind in GLTF_AREA]
        if kinds:
            lights = dict(scene.get("lights", {}))
            lights["area"] = list(dict.fromkeys([*lights.get("area", []), *kinds]))
            scene["lights"] = lights
        if not scene["materials"]:
            raise ConfigError(where, f"scene.gltf: {scene['gltf']} has no mesh (expected at least one triangle mesh)")
    if "source" in scene:
        src = scene["source"]
        if src not in sources:
            raise ConfigError(where, f"scene.source: unknown source {src!r} (expected one of: {', '.join(sources)})")
    elif len(sources) == 1:
        (src,) = sources
    else:
        raise ConfigError(where, f"scene.source: missing (the config has {len(sources)} sources: {', '.join(sources)}; "
                                 "say which one lights the scene)")

    size = scene.get("size", DEFAULT_SIZE)
    lut = scene.get("lut_size", DEFAULT_LUT_SIZE)
    ltc_size = scene.get("ltc_size", LTC_SIZE)
    targets = scene.get("targets", ["exr"])
    lights = scene.get("lights", {})
    env_light = lights.get("environment", True)
    area = lights.get("area", [])
    mats = scene["materials"]
    for i, m in enumerate(mats):  # ranges are [min, max]: a reversed one is a typo, not a range
        for k in ("roughness", "sheen_roughness"):
            v = m.get(k)
            if isinstance(v, list) and len(v) == 2 and v[0] > v[1]:
                raise ConfigError(where, f"scene.materials[{i}].{k}: [{v[0]:g}, {v[1]:g}] is not a range "
                                         "(expected [min, max] with min <= max)")
    specular = [m for m in mats if not m.get("diffuse_only", False)]
    sheen = [m for m in mats if m.get("sheen", False)]
    diffuse = [m for m in mats if not m.get("metal", False)]
    for m in mats:
        if m.get("diffuse_only") and m.get("metal"):
            raise ConfigError(where, f"scene.materials: {m['name']!r} is both diffuse_only and metal (it would reflect nothing)")
    engine = [t for t in targets if t != "exr"]

    products, outputs, decisions = {}, {}, []
    source_overrides = {}

    def need(name, kind, reason, settings):
        if "overrange" in scene and "output" in settings and settings["type"] in ("convert", "specular", "irradiance"):
            settings = {**settings, "overrange": scene["overrange"]}  # the scene's policy reaches every image
        products[name] = settings
        decisions.append(Decision(name, kind, True, reason, dict(settings)))

    def skip(name, kind, reason):
        decisions.append(Decision(name, kind, False, reason))

    # -------------------------------------------------------------- specular chains (GGX)
    chains = {}  # target -> chain product name
    if not env_light:
        skip("specular_ggx", "specular", "no environment light (scene.lights.environment = false)")
    elif not specular:
        skip("specular_ggx", "specular", f"every material is diffuse-only ({_names(mats)}): no specular lobe")
    else:
        r_min = min(_range(m.get("roughness"))[0] for m in specular)
        lows = ", ".join(f"{m['name']} {_range(m.get('roughness'))[0]:g}" for m in specular)
        groups = {}
        if "exr" in targets:
            groups[("linear", 1)] = ["exr"]
        for t in engine:
            tt = get_target(t)
            groups.setdefault((tt.roughness_mapping, chain_sizes(size, tt)[-1]), []).append(t)
        for (mapping, min_size), members in groups.items():
            name = "specular_ggx" if len(groups) == 1 or members == ["exr"] else f"specular_ggx_{members[0]}"
            settings = {"type": "specular", "source": src, "size": size, "lobe": "ggx", "mapping": mapping,
                        "min_size": min(min_size, size)}
            if members == ["exr"]:
                k = first_kept_mip(size, r_min, mapping)
                settings["first_mip"] = k
                settings["output"] = "specular_ggx.exr"
                dropped = "mip 0 is" if k == 1 else f"mips 0..{k - 1} are"
                trim = (f"; no material is smoother than {r_min:g} ({lows}), so {dropped} not baked (first mip kept: {k})"
                        if k else f"; the smoothest roughness {r_min:g} ({lows}) needs mip 0")
            else:
                settings["first_mip"] = 0
                trim = (f"; target {', '.join(members)} reads mips from roughness 0 at mip 0 ({mapping} mapping, "
                        f"down to {settings['min_size']}), so the whole chain is kept")
            need(name, "specular", f"the environment lights specular materials ({_names(specular)}) with GGX{trim}", settings)
            for t in members:
                chains[t] = name

    # -------------------------------------------------------------- sheen (Charlie)
    if not env_light:
        skip("specular_charlie", "specular", "no environment light (scene.lights.environment = false)")
    elif not sheen:
        skip("specular_charlie", "specular", "no material has sheen: no Charlie chain")
    else:
        r_min = min(_range(m.get("sheen_roughness", m.get("roughness")))[0] for m in sheen)
        k = first_kept_mip(size, r_min)
        need("specular_charlie", "specular",
             f"sheen materials ({_names(sheen)}) reflect the environment with the Charlie lobe (Estevez & Kulla 2017)"
             + (f"; first mip kept: {k} (smoothest sheen roughness {r_min:g})" if k else ""),
             {"type": "specular", "source": src, "size": size, "lobe": "charlie", "mapping": "linear", "first_mip": k,
              "output": "specular_charlie.exr"})

    # -------------------------------------------------------------- irradiance
    sh_targets = [t for t in engine if get_target(t).sh_convention != "none"] if specular else []
    bases = list(scene.get("bases", ["sh2"]))
    if not env_light:
        skip("irradiance", "irradiance", "no environment light (scene.lights.environment = false)")
    elif diffuse or sh_targets:
        if sh_targets and "sh2" not in bases:
            bases.insert(0, "sh2")
        why = []
        if diffuse:
            why.append(f"diffuse materials ({_names(diffuse)}) need the environment's irradiance")
        if sh_targets:
            why.append(f"target {', '.join(sh_targets)} carries irradiance SH (sh2)")
        settings = {"type": "irradiance", "source": src, "bases": bases}
        if diffuse or "exr" in targets:
            settings["output"] = "irradiance.json"
        need("irradiance", "irradiance", "; ".join(why), settings)
    else:
        skip("irradiance", "irradiance", f"every material is a metal ({_names(mats)}) and no target needs SH")

    # -------------------------------------------------------------- split-sum DFG table
    kind = None
    if specular and sheen:
        kind = "all"
    elif specular:
        kind = "multiscatter"
    elif sheen:
        kind = "cloth"
    if not env_light:
        skip("dfg", "dfg", "no environment light: the split-sum table is for image-based lighting")
    elif kind is None:
        skip("dfg", "dfg", "diffuse-only materials need no split-sum table (no specular or sheen lobe)")
    else:
        what = {"all": "GGX (B, A+B) and cloth C", "multiscatter": "GGX (B, A+B) only: no sheen, so no cloth channel",
                "cloth": "cloth C only: sheen without a GGX lobe"}[kind]
        need("dfg", "dfg", f"the split sum needs the DFG table: {what}",
             {"type": "dfg", "size": lut, "kind": kind, "output": "dfg.exr"})

    # -------------------------------------------------------------- area lights (LTC)
    if not area:
        skip("ltc", "ltc", "no area lights (scene.lights.area is empty)")
    elif not specular:
        skip("ltc", "ltc", f"area lights ({', '.join(area)}) on diffuse-only materials use the clamped cosine "
                           "(the identity LTC): no table")
    else:
        need("ltc", "ltc", f"area lights ({', '.join(area)}) on specular materials ({_names(specular)}) need LTC tables "
                           "(Heitz et al. 2016)", {"type": "ltc", "size": ltc_size, "output": "ltc.json"})

    # -------------------------------------------------------------- background
    if scene.get("background", False):
        need("background", "convert", "the environment is seen directly (scene.background = true): a cube of it",
             {"type": "convert", "source": src, "to": "hcross", "size": size, "output": "background.exr"})
    else:
        skip("background", "convert", "the environment is not seen directly (scene.background = false)")

    # -------------------------------------------------------------- the sun of the scene's source
    # A source that says sun = "extract" (bake.ingest.sun) has its compact dominant sources turned
    # into analytic lights only when a material would see the difference (sun_matters: a specular
    # lobe at roughness <= SUN_MATTERS_ROUGHNESS); whether the map holds such a source is only
    # known when it is read, so the plan states the material side and the bake the rest.
    src_settings = sources.get(src, {}) if isinstance(sources, dict) else {}
    if src_settings.get("sun") == "extract":
        from bake.ingest.sun import SUN_MATTERS_ROUGHNESS, sharp_materials, sun_matters

        # a stand-in light (found or not is the bake's to say): the rule's material side
        matters, why = sun_matters(mats, {"fraction": 0.0}) if env_light else (False, "no environment light")
        if matters:
            sharp = ", ".join(m.get("name", "?") for m in sharp_materials(mats))
            decisions.append(Decision("sun", "source", True,
                                      f"source {src} says sun = \"extract\" and {sharp} (specular at roughness <= "
                                      f"{SUN_MATTERS_ROUGHNESS:g}) would see the split sum spread a sun: its compact "
                                      "dominant sources become analytic lights (if the map holds any), the products "
                                      "read the residual", {"source": src, "sun": "extract"}))
        else:
            source_overrides[src] = {"sun": "keep"}
            decisions.append(Decision("sun", "source", False,
                                      f"source {src} says sun = \"extract\", but {why}: the map is kept whole"))

    # -------------------------------------------------------------- scene products (glTF scene)
    for name, prod in scene_products().items():
        needed, reason, settings = prod.plan_scene(sc, scene, src, env_light)
        if needed:
            need(name, name, reason, settings)
        else:
            skip(name, name, reason)

    # -------------------------------------------------------------- engine targets
    for t in engine:
        tt = get_target(t)
        name = f"target_{t.replace('-', '_')}"
        if t not in chains:
            skip(name, "output", f"target {t} needs a specular chain and the scene has none "
                                 f"({'no environment light' if not env_light else 'diffuse-only'}); irradiance is written alone")
            continue
        o = {"target": t, "specular": chains[t], "path": f"{t}{tt.container}", "overrange": scene.get("overrange", "error")}
        if tt.sh_convention != "none" and "irradiance" in products:
            o["irradiance"] = "irradiance"
        outputs[name] = o
        decisions.append(Decision(name, "output", True, f"target {t}: {tt.container} from {chains[t]}"
                                  + (" and irradiance sh2" if "irradiance" in o else ""), dict(o)))
    if not products:
        raise ConfigError(where, "scene: the scene needs no product (no environment light, no area lights on specular "
                                 "materials); nothing to bake")
    return Plan(products, outputs, decisions, source_overrides)
