"""The probes product: irradiance probe volumes of a glTF scene, for what the lightmaps do not
light (dynamic objects). The stages are build.py's, the files write.py's, the shader shade.py's.

The environment is the product's source; the scene's lights, sun and emissive meshes light the
probes too, through the static geometry (bake.scene.lighting via trace.py). The scene file, its
buffers and its sidecar are the extra input files, hashed into the cache key.

Rays per probe follow the run's quality preset when `rays` is not given (RAYS_BY_QUALITY: the
measured SH L2 probe error vs rays is in docs/probes.md and `bake report`).

The planner (plan_scene) asks for probe volumes when the scene has dynamic objects (meshes under
nodes that are not static: extras.bake.static = false or the sidecar), or when the config asks
([scene.probes], any keys) or the scene does (its extras or sidecar [scene]: `probes = true`, or a
table of these settings).
"""

import math
from dataclasses import dataclass

from bake.products import EXR_FORMATS, setting
from bake.scene.product import SceneProduct, SettingChecks
from bake.products.probes.write import MAX_HEADER_PROBES
from bake.scene.lighting import SAMPLERS
from bake.writers.packing import OVERRANGE_POLICIES

# Rays per probe and estimator by quality preset; docs/probes.md ("Error vs rays") measures the
# SH L2 interpolation error they give on the test scenes.
RAYS_BY_QUALITY = {"draft": 128, "production": 512, "reference": 4096}
MAX_RAYS = 1 << 20
MAX_PROBES = 1 << 22
SH_ORDERS = (1, 2)


def check_settings(p):
    """Ranges and facts of the settings, as ConfigErrors naming the command's option."""
    chk = SettingChecks(p)
    need, number, integer = chk.need, chk.number, chk.integer
    chk.scene()
    number("spacing", 0.0, 1e6, lo_open=True)
    box = p.get("box")
    if box is not None:
        ok = (isinstance(box, (list, tuple)) and len(box) == 2 and all(isinstance(c, (list, tuple)) and len(c) == 3 for c in box)
              and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for c in box for v in c))
        need(ok and all(box[0][i] <= box[1][i] for i in range(3)), "box",
             f"{box!r} (expected [[x0, y0, z0], [x1, y1, z1]] with finite numbers, x0 <= x1, y0 <= y1, z0 <= z1)")
    integer("max_probes", 1, MAX_PROBES)
    integer("rays", 2, MAX_RAYS)
    integer("bounces", 0, 16)
    integer("sh_order", 1, 2)
    for key in ("irradiance_resolution", "distance_resolution"):
        integer(key, 2, 64)
        need(p[key] % 2 == 0, key, f"{p[key]} (expected an even size: bake's octahedral maps have even sides)")
    number("backface_threshold", 0.0, 1.0)
    integer("relocation_iterations", 1, 16)
    integer("distance_rays", 1, 1024)
    number("min_distance", 0.0, 0.5)
    number("max_offset", 0.0, 0.5)
    number("max_distance", 0.0, 1e3, lo_open=True)
    number("normal_bias", 0.0, 1.0)
    for key in ("relocate", "dilate", "environment", "c_header"):
        need(isinstance(p.get(key), bool), key, f"{p.get(key)!r} (expected true or false)")
    need(p.get("sampler") in SAMPLERS, "sampler", f"{p.get('sampler')!r} (expected one of {', '.join(SAMPLERS)})")
    integer("seed", 0, 2**32 - 1)


def scene_asks(sc):
    """What the scene file says about probes (extras / sidecar [scene] `probes`): None, True/False,
    or a table of settings."""
    ex = sc.extras or {}
    v = ex.get("probes", (ex.get("bake") or {}).get("probes") if isinstance(ex.get("bake"), dict) else None)
    return v


def estimate_counts(lo, hi, spacing):
    return [int(math.floor((b - a) / spacing + 1e-9)) + 1 for a, b in zip(lo, hi)]


class Probes(SceneProduct):
    name = "probes"
    rank = 6
    reads_source = True
    output_schema = {"type": "string", "pattern": "\\.(ktx2|dds)$"}
    report = "bake.analysis.report.probes"
    check = staticmethod(check_settings)  # SceneProduct.validate runs it

    @dataclass
    class Settings:
        scene: str = setting(type="string", required=True, help="The glTF 2.0 scene (.gltf / .glb), relative to the "
                             "config's folder: its static meshes block and reflect light, its lights and emissive "
                             "meshes light the probes.")
        sidecar: str = setting(type="string", help="TOML sidecar of node flags and area lights (default: <scene stem>"
                               ".bake.toml beside the scene when it exists; bake/scene/gltf.py).")
        spacing: float = setting(1.0, type="number", exclusive_minimum=0, help="Metres between neighbouring probes "
                                 "(default 1).")
        box: list = setting(help="The volume [[x0, y0, z0], [x1, y1, z1]] in metres (default: the scene's bounds).",
                            schema={"type": "array", "minItems": 2, "maxItems": 2,
                                    "items": {"type": "array", "minItems": 3, "maxItems": 3, "items": {"type": "number"}}})
        max_probes: int = setting(65536, type="integer", minimum=1, maximum=MAX_PROBES,
                                  help="Most probes the grid may have (default 65536; more is an error).")
        rays: int = setting(type="integer", minimum=2, maximum=MAX_RAYS,
                            help="Rays per probe and estimator: sphere directions, environment, each area light, the "
                                 "sun disk, emissive meshes (default from the quality preset: draft 128, production "
                                 "512, reference 4096).")
        quality: str = setting(fill=False, schema={"$ref": "#/$defs/quality"})  # picks rays (resolve)
        bounces: int = setting(0, type="integer", minimum=0, maximum=16,
                               help="Diffuse bounces with the materials' base colour (default 0: the probes see the "
                                    "sources directly, surfaces black).")
        sh_order: int = setting(2, type="integer", minimum=1, maximum=2,
                                help="SH order written: 2 (L2, 9 coefficients, default) or 1 (L1, 4).")
        irradiance_resolution: int = setting(6, type="integer", minimum=2, maximum=64,
                                             help="Interior side of each probe's octahedral irradiance map (default 6, "
                                                  "DDGI's; even).")
        distance_resolution: int = setting(30, type="integer", minimum=2, maximum=64,
                                           help="Interior side of each probe's distance-moments map (default 30; "
                                                "even). DDGI's 14 let 14 % of the lit room into the dark one on the "
                                                "two-room test, 30 0.14 % (docs/probes.md).")
        distance_rays: int = setting(4, type="integer", minimum=1, maximum=1024,
                                     help="Rays per distance texel, jittered inside it (default 4).")
        backface_threshold: float = setting(0.25, type="number", minimum=0, maximum=1,
                                            help="Share of a probe's rays that may hit back faces before it is invalid "
                                                 "(default 0.25).")
        relocate: bool = setting(True, type="boolean", help="Move invalid probes out of geometry and probes on "
                                 "surfaces away from them (default true).")
        relocation_iterations: int = setting(3, type="integer", minimum=1, maximum=16,
                                             help="Relocation passes (default 3).")
        min_distance: float = setting(0.1, type="number", minimum=0, maximum=0.5,
                                      help="Distance a probe keeps from surfaces, in spacings (default 0.1).")
        max_offset: float = setting(0.45, type="number", minimum=0, maximum=0.5,
                                    help="Largest relocation per axis, in spacings (default 0.45: a probe stays in "
                                         "its cell).")
        dilate: bool = setting(True, type="boolean", help="Fill probes still invalid from their valid neighbours "
                               "(default true).")
        max_distance: float = setting(2.0, type="number", exclusive_minimum=0, maximum=1000,
                                      help="Distance a miss counts for in the distance moments, in spacings "
                                           "(default 2).")
        normal_bias: float = setting(0.05, type="number", minimum=0, maximum=1,
                                     help="The shader's push of the shaded point along its normal before the "
                                          "visibility test, in spacings (default 0.05; stored in the JSON).")
        environment: bool = setting(True, type="boolean", help="The environment lights the probes (default true).")
        sampler: str = setting("sobol", choices=SAMPLERS, help="Random numbers: sobol (Owen-scrambled) or random.")
        seed: int = setting(0, type="integer", minimum=0, maximum=2**32 - 1, help="Seed of the random numbers.")
        c_header: bool = setting(False, type="boolean", help=f"Also write <stem>.h (volumes of at most "
                                 f"{MAX_HEADER_PROBES} probes).")
        overrange: str = setting("error", choices=OVERRANGE_POLICIES, help="Values the texel format cannot hold "
                                 "(above 65504 in rgba16f): fail (default) or clamp them. NaN always fails.")
        format: str = setting(choices=EXR_FORMATS, help="Texel format of the SH and irradiance textures: rgba16f "
                              "(default) or rgba32f (irradiance in lux from a sun exceeds half's 65504).")

    def resolve(self, p, quality, presets):
        q = p.pop("quality", quality)
        p.setdefault("rays", RAYS_BY_QUALITY[q])
        return p

    def plan_scene(self, sc, scene, src, env_light):
        """Needed when the scene has dynamic objects or the config / scene asks for probes."""
        if sc is None:
            return False, "no scene file (scene.gltf): no geometry to place probes in", None
        table = scene.get("probes")
        asks = scene_asks(sc)
        dynamic = [m.name for m in sc.meshes if not m.static]
        from_scene = dict(asks) if isinstance(asks, dict) else {}
        if table is None and asks is False:
            return False, (f"{scene['gltf']} turns probe volumes off (extras / sidecar [scene] probes = false)"), None
        if not dynamic and table is None and not asks:
            return False, (f"no dynamic object in {scene['gltf']} (every node is static: lightmaps and the environment's "
                           "irradiance light it) and neither [scene.probes] nor the scene's extras ask for probe "
                           "volumes"), None
        from bake.scene.model import lit_by

        pr = {**from_scene, **dict(table or {})}
        settings = {"type": "probes", "source": src, "scene": scene["gltf"], **pr, "output": "probes.ktx2"}
        if "sidecar" in scene:
            settings["sidecar"] = scene["sidecar"]
        if not env_light:
            settings["environment"] = False
        why = []
        if dynamic:
            shown = ", ".join(dynamic[:6]) + (f" and {len(dynamic) - 6} more" if len(dynamic) > 6 else "")
            why.append(f"dynamic objects ({shown}) need light where they move")
        if table is not None:
            why.append("[scene.probes] asks for them")
        if asks:
            why.append(f"{scene['gltf']}'s extras ask for them")
        spacing = float(pr.get("spacing", 1.0))
        if "box" in pr:
            lo, hi = pr["box"]
            where = "the configured box"
        else:
            lo, hi = sc.bounds()
            where = "the scene's bounds"
        counts = estimate_counts(lo, hi, spacing)
        bounces = int(pr.get("bounces", 0))
        remedies = [r for r, on in (("relocation", pr.get("relocate", True)), ("dilation", pr.get("dilate", True))) if on]
        return True, ("; ".join(why) + f": a {' x '.join(map(str, counts))} probe grid at {spacing:g} m over {where}, "
                      f"embree rays; lit by {lit_by(sc, env_light)}; "
                      + ("direct light only (bounces = 0, the default)" if bounces == 0 else f"{bounces} diffuse bounce(s)")
                      + f"; SH L{int(pr.get('sh_order', 2))} + octahedral irradiance and distance moments (DDGI); "
                      f"leaks: validity{', ' + ', '.join(remedies) if remedies else ''}, visibility moments for the "
                      "shader"), settings

    def planned_files(self, out, p):
        from bake.products.probes import write

        return [str(f) for f in write.planned_files(out, bool(p.get("c_header", False)))]

    def build(self, s, env, reporter=None):
        from bake.products.probes.build import bake

        baked = bake(s, env, reporter=reporter)
        baked.meta["c_header"] = bool(s.get("c_header", False))
        return baked.arrays, baked.meta, baked.error

    def load(self, arrays, meta):
        from bake.products.probes.build import volume

        return volume(arrays, meta)

    def write(self, out, arrays, meta, ws, source_label=None):
        """The textures, the JSON layout and (c_header) the C header, as one set. `ws`: texel_format
        (the command's --format) or pixel_format (a config's `format`), overrange."""
        from bake.products.probes.write import write_volume

        fmt = ws.get("texel_format") or ws.get("pixel_format") or "rgba16f"
        return write_volume(out, arrays, {**meta, "format": fmt}, overrange=ws.get("overrange", "error"),
                            c_header=bool(ws.get("c_header", meta.get("c_header", False))))


PRODUCT = Probes()
