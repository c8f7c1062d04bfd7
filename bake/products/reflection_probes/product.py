"""The reflection-probes product: local cube captures of a glTF scene, prefiltered into GGX chains
(bake.products.reflection_probes; the stages are place.py, capture.py, then the specular
product's prefilter, and write.py).

The environment is the product's source (`source`): it lights the scene and is what an escaping
ray sees. The scene file, its buffers and its sidecar are its extra input files (`files`, hashed
into its key). The cache entry holds per probe k `capture.<k>` (6, N, N, 3) float32 radiance,
`error.<k>` its standard error, and per chain level i `level<i>` (probes, 6, n, n, 3) float32.
"""

import math
from dataclasses import dataclass

from bake.products import setting
from bake.scene.product import SceneProduct, SettingChecks
from bake.products.specular import MAPPINGS, QUALITY  # the prefilter's own choices
from bake.scene.lighting import SAMPLERS
from bake.writers.bc6h import DEFAULT_PROFILE as BC6H_DEFAULT
from bake.writers.bc6h import PROFILES as BC6H_PROFILES

PROXIES = ("box", "sphere")
FORMATS = ("rgba16f", "rgba32f", "bc6h")  # bc6h: BC6H_UF16 blocks (bake.writers.bc6h), radiance is never negative
MAX_SIZE = 1024
MAX_PROBES = 256
MAX_RAYS = 1 << 22  # camera rays per probe (6 N^2 s^2: 512^2 x 6 at s = 1, 256^2 x 6 at s = 2): the capture
# holds every hit point of a probe in memory at once, so a larger probe is refused before any work
# The planner's rule for "a specular material" (plan_scene): a material of any mesh (static or
# moving: a moving glossy object reads the probes too; only static meshes are captured) whose
# perceptual roughness is below ROUGHNESS_MAX and whose specular lobe is not off (specularFactor
# > 0, or metallic > 0: KHR_materials_specular scales the dielectric lobe only). Above 0.6 (alpha
# 0.36) a GGX lobe is wider than the parallax error of a room-sized box proxy is visible through:
# the scene's irradiance (lightmaps, probe volumes) serves it.
ROUGHNESS_MAX = 0.6


def specular_materials(sc):
    """{material name} of the meshes' materials the module comment's rule calls specular."""
    out = set()
    for m in sc.meshes:
        mat = sc.material(m.material)
        if mat.roughness < ROUGHNESS_MAX and (mat.specular > 0 or mat.metallic > 0):
            out.add(mat.name)
    return sorted(out)


def check_settings(p):
    """Ranges of the settings, as ConfigErrors naming the command's option."""
    chk = SettingChecks(p)
    need, integer = chk.need, chk.integer
    chk.scene()
    integer("size", 1, MAX_SIZE)
    integer("supersample", 1, 8)
    integer("samples", 2, 1 << 16)
    integer("bounces", 0, 16)
    integer("region_cells", 2, 128)
    integer("min_size", 1, MAX_SIZE)
    integer("seed", 0, 2**32 - 1)
    rays = 6 * p["size"] ** 2 * p["supersample"] ** 2
    need(rays <= MAX_RAYS, "size", f"{p['size']} with supersample {p['supersample']} is {rays} rays per probe "
         f"(expected at most {MAX_RAYS}: 6 size^2 supersample^2, each a surface point with its own samples)")
    need(p["min_size"] <= p["size"], "min_size", f"{p['min_size']} is larger than the size {p['size']} (expected <= size)")
    need(p.get("proxy") in PROXIES, "proxy", f"{p.get('proxy')!r} (expected one of {', '.join(PROXIES)})")
    need(p.get("sampler") in SAMPLERS, "sampler", f"{p.get('sampler')!r} (expected one of {', '.join(SAMPLERS)})")
    need(p.get("mapping") in MAPPINGS, "mapping", f"{p.get('mapping')!r} (expected one of {', '.join(MAPPINGS)})")
    need(p.get("prefilter_quality") in QUALITY, "prefilter_quality",
         f"{p.get('prefilter_quality')!r} (expected one of {', '.join(QUALITY)})")
    bd = p.get("blend_distance")
    need(bd is None or (isinstance(bd, (int, float)) and not isinstance(bd, bool) and math.isfinite(bd) and bd >= 0),
         "blend_distance", f"{bd!r} (expected a finite distance >= 0 in metres)")
    pts = p.get("points") or []
    need(isinstance(pts, (list, tuple)) and len(pts) <= MAX_PROBES and all(
        isinstance(q, (list, tuple)) and len(q) == 3 and all(
            isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in q) for q in pts),
         "points", f"{pts!r} (expected at most {MAX_PROBES} positions [x, y, z] of finite numbers)")


class ReflectionProbes(SceneProduct):
    name = "reflection_probes"
    rank = 6
    reads_source = True
    output_schema = {"type": "string", "pattern": "\\.ktx2$"}
    @staticmethod
    def check(p):  # SceneProduct.validate runs it
        from bake.writers.bc6h import check_pairing

        check_settings(p)
        check_pairing(p.get("format"), p.get("bc6h"), fmt_key="format", profile_key="bc6h")
    report = "bake.analysis.report.reflection_probes"

    @dataclass
    class Settings:
        scene: str = setting(type="string", required=True, help="The glTF 2.0 scene (.gltf / .glb), relative to the "
                             "config's folder: its static meshes are captured, its lights and emissive meshes light them.")
        sidecar: str = setting(type="string", help="TOML sidecar of node flags and area lights (default: <scene stem>"
                               ".bake.toml beside the scene when it exists; bake/scene/gltf.py).")
        points: list = setting([], help="Probe positions [[x, y, z], ...] in metres (default none: the scene's extras "
                               "reflection_probes, then nodes with extras.reflection_probe, then one per enclosed room; "
                               "bake/products/reflection_probes/place.py).",
                               schema={"type": "array", "maxItems": MAX_PROBES,
                                       "items": {"type": "array", "minItems": 3, "maxItems": 3, "items": {"type": "number"}}})
        size: int = setting(64, type="integer", minimum=1, maximum=MAX_SIZE, help="Face width of each capture and of "
                            "mip 0 of its chain (default 64).")
        supersample: int = setting(2, type="integer", minimum=1, maximum=8,
                                   help="Sub-directions per texel side: a texel is the mean over s x s rays (default 2).")
        samples: int = setting(64, type="integer", minimum=2, maximum=1 << 16,
                               help="Samples per texel and estimator at the surfaces the rays hit, shared among its "
                                    "sub-directions (default 64).")
        bounces: int = setting(0, type="integer", minimum=0, maximum=16,
                               help="Diffuse bounces with the materials' base colour (default 0: direct light only).")
        proxy: str = setting("box", choices=PROXIES, help="Parallax proxy: box (the enclosing room's bounds, default) "
                             "or sphere (about the probe).")
        blend_distance: float = setting(type="number", minimum=0, help="Blend distance of the influence volume in "
                                        "metres (default: 10 % of its smallest side).")
        region_cells: int = setting(24, type="integer", minimum=2, maximum=128,
                                    help="Cells along the scene's longest side when rooms are found automatically "
                                         "(default 24).")
        mapping: str = setting("linear", choices=tuple(MAPPINGS), help="Mip <-> roughness mapping of the chains.")
        min_size: int = setting(1, type="integer", minimum=1, maximum=MAX_SIZE, help="Smallest mip of the chains.")
        prefilter_quality: str = setting("production", choices=tuple(QUALITY),
                                         help="The specular prefilter's quality preset (bake.products.specular).")
        environment: bool = setting(True, type="boolean", help="The environment lights the scene and is seen where "
                                    "rays escape (default true; the planner sets false for scene.lights.environment = "
                                    "false).")
        sampler: str = setting("sobol", choices=SAMPLERS, help="Random numbers: sobol (Owen-scrambled) or random.")
        seed: int = setting(0, type="integer", minimum=0, maximum=2**32 - 1, help="Seed of the random numbers.")
        gltf_copy: bool = setting(True, type="boolean", help="Write the scene with extras naming the probes beside "
                                  "the output, as <stem>.glb / .gltf (default true).")
        format: str = setting(choices=FORMATS, help="Texel format of the KTX2: rgba16f (default), rgba32f or bc6h "
                              "(BC6H_UF16 blocks, 1/8 the size of rgba16f).")
        bc6h: str = setting(choices=tuple(BC6H_PROFILES), help="The BC6H encoder's profile with format bc6h (default "
                            f"{BC6H_DEFAULT}; bake.writers.bc6h.PROFILES).")

    # ------------------------------------------------------------------ planning
    def plan_scene(self, sc, scene, src, env_light):
        """Needed when a mesh has a specular material (ROUGHNESS_MAX, specular / metallic)."""
        if sc is None:
            return False, "no scene file (scene.gltf): no geometry to capture", None
        mats = specular_materials(sc)
        if not mats:
            return False, (f"no mesh of {scene['gltf']} has a specular material (roughness < {ROUGHNESS_MAX:g} "
                           "and specular > 0 or metallic > 0): nothing shows a local reflection"), None
        from bake.scene.model import lit_by

        table = dict(scene.get(self.name, {}))
        settings = {"type": self.name, "source": src, "scene": scene["gltf"], **table, "output": "reflection_probes.ktx2"}
        if "sidecar" in scene:
            settings["sidecar"] = scene["sidecar"]
        if not env_light:
            settings["environment"] = False
        shown = ", ".join(mats[:6]) + (f" and {len(mats) - 6} more" if len(mats) > 6 else "")
        where = ("at the configured points" if table.get("points") else
                 "at the scene's probe extras, else one per enclosed room (or the scene's centre)")
        bounces = int(table.get("bounces", 0))
        return True, (f"specular materials ({shown}; roughness < {ROUGHNESS_MAX:g}) reflect the scene: cube captures "
                      f"{where}, embree rays, GGX chains; lit by {lit_by(sc, env_light)}; "
                      + ("direct light only (bounces = 0, the default)" if bounces == 0 else f"{bounces} diffuse bounce(s)")
                      ), settings

    def planned_files(self, out, p):
        from bake.products.reflection_probes import write

        return [str(f) for f in write.planned_files(out, p["scene"], p.get("gltf_copy", True))]

    # ------------------------------------------------------------------ build
    def build(self, s, env, reporter=None):
        from bake.products.reflection_probes.build import bake

        return bake(s, env)

    def write(self, out, arrays, meta, ws, source_label=None):
        """<out>.ktx2 (the cube array of chains), <stem>.json (probes, proxies, influence, chain),
        and the glTF copy, as one set (bake.fileio.atomic_set)."""
        from bake.products.reflection_probes import write

        from bake.writers.bc6h import check_pairing

        fmt = ws.get("texel_format") or ws.get("pixel_format") or "rgba16f"
        check_pairing(fmt, ws.get("bc6h"), fmt_key="format", profile_key="bc6h")
        return write.write_set(out, arrays, meta, fmt=fmt, overrange=ws.get("overrange", "error"),
                               zstd=ws.get("zstd", False), bc6h=ws.get("bc6h"))


PRODUCT = ReflectionProbes()
