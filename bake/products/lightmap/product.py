"""The lightmap product: a glTF scene's lightmapped nodes baked into atlases per basis
(bake.products.lightmap; the stages are build.py's).

The environment is the product's source (`source`); lights, the sun and emissive meshes come from
the scene file. The scene file, its external buffers and its sidecar are the product's extra
input files (`files`), hashed into its cache key: editing the scene re-keys it.

Samples per texel follow the run's quality preset when `samples` is not given: the presets'
`lightmap_samples` (bake.pipeline.presets; SAMPLES_BY_QUALITY is that column).

The cache entry (build) holds every layer as float32 arrays, `<basis>.<atlas>` (H, W, channels of
write.LAYERS), `occlusion.<atlas>`, `error.irradiance.<atlas>` (the standard error of E),
`valid / coverage / position / mesh.<atlas>` (the texel samples; mesh = the scene.meshes index) and the charts (`chart.<k>.xref`,
`.indices`, `.uv`, `.faces`, `.mapped`), so that write() rebuilds the atlas for the glTF copy
without unwrapping again.
"""

from dataclasses import dataclass
from pathlib import Path

from bake.pipeline.presets import QUALITY_PRESETS
from bake.products import EXR_FORMATS, setting
from bake.scene.product import SceneProduct, SettingChecks
from bake.scene.bases import BASES, SH_RECONSTRUCTIONS
from bake.products.lightmap.build import OCCLUSION_CHANNELS
from bake.scene.lighting import SAMPLERS
from bake.writers.packing import OVERRANGE_POLICIES

# Samples per texel and estimator for each quality preset. Measured RMS relative error of E over
# the 81 floor texels of bake.scene.generate.open_box under a uniform sky (the sky seen through an
# opening, F = 0.24 at the centre: the hard visibility case), supersample 2, Sobol: 12 % at 64,
# 5.2 % at 256, 1.5 % at 1024, 0.9 % at 2048, 0.57 % at 4096; an unoccluded plane under the same
# sky: 0.05 % at 1024. The stated standard errors (i.i.d. formula) are ~2x these.
SAMPLES_BY_QUALITY = {q: p["lightmap_samples"] for q, p in QUALITY_PRESETS.items()}
MAX_SAMPLES = 1 << 20
MAX_ATLAS = 8192
OVERRANGE_HELP = ("Values the texel format cannot hold (above 65504 in rgba16f): fail (default) or clamp them "
                  "(lossy, opt-in, logged with a count). NaN always fails.")


def copy_path(out, scene):
    """The glTF copy beside OUT: <stem> + the scene's own extension (.glb or .gltf)."""
    out = Path(out)
    return out.with_name(f"{out.stem}{Path(scene).suffix.lower()}")


def check_settings(p):
    """The ranges and facts of a lightmap's settings, as ConfigErrors naming the command's option
    (option_check turns them into `products.<name>.<key>` in a config)."""
    chk = SettingChecks(p)
    need, integer, positive = chk.need, chk.integer, chk.positive
    bases = p.get("bases")
    need(isinstance(bases, (list, tuple)) and bases and all(b in BASES for b in bases) and len(set(bases)) == len(bases),
         "bases", f"{bases!r} (expected a non-empty list of distinct lightmap bases from: {', '.join(BASES)})")
    occ = p.get("occlusion") or []
    need(isinstance(occ, (list, tuple)) and all(c in OCCLUSION_CHANNELS for c in occ) and len(set(occ)) == len(occ),
         "occlusion", f"{occ!r} (expected distinct occlusion channels from: {', '.join(OCCLUSION_CHANNELS)})")
    chk.scene()
    positive("texel_density")
    integer("atlas_size", 8, MAX_ATLAS)
    integer("atlases", 1, 64)
    integer("padding", 0, 64)
    integer("supersample", 1, 8)
    integer("samples", 2, MAX_SAMPLES)
    integer("bounces", 0, 16)
    integer("max_chart_faces", 1, 10_000_000)
    integer("seed", 0, 2**32 - 1)
    positive("unwrap_timeout")
    positive("ao_distance", optional=True)
    need(p.get("sh_reconstruction") in SH_RECONSTRUCTIONS, "sh_reconstruction",
         f"{p.get('sh_reconstruction')!r} (expected one of {', '.join(SH_RECONSTRUCTIONS)})")
    need(p.get("sampler") in SAMPLERS, "sampler", f"{p.get('sampler')!r} (expected one of {', '.join(SAMPLERS)})")
    need(isinstance(p.get("denoise", False), bool), "denoise", f"{p.get('denoise')!r} (expected true or false)")
    if p.get("denoise"):
        from bake.products.lightmap.build import pyoidn_module

        pyoidn_module()  # the optional extra, before any work


class Lightmap(SceneProduct):
    name = "lightmap"
    rank = 5
    reads_source = True
    output_schema = {"type": "string", "pattern": "\\.(exr|ktx2|dds|json)$"}
    report = "bake.analysis.report.lightmap"

    @dataclass
    class Settings:
        scene: str = setting(type="string", required=True, help="The glTF 2.0 scene (.gltf / .glb), relative to the "
                             "config's folder: its lightmapped nodes are baked, its lights and emissive meshes light them.")
        sidecar: str = setting(type="string", help="TOML sidecar of node flags and area lights (default: <scene stem>"
                               ".bake.toml beside the scene when it exists; bake/scene/gltf.py).")
        bases: list = setting(["irradiance"], help="Lightmap bases (default [irradiance]): irradiance, hl2, sh_l1, ahd "
                              "(bake/scene/bases.py).",
                              schema={"type": "array", "minItems": 1, "uniqueItems": True, "items": {"enum": list(BASES)}})
        occlusion: list = setting([], help="Occlusion channels (default none): ao, bent_normal, sky_visibility.",
                                  schema={"type": "array", "uniqueItems": True, "items": {"enum": list(OCCLUSION_CHANNELS)}})
        texel_density: float = setting(32.0, type="number", exclusive_minimum=0,
                                       help="Texels per metre of nodes without their own texel_density (default 32).")
        atlas_size: int = setting(1024, type="integer", minimum=8, maximum=MAX_ATLAS,
                                  help="Side of each lightmap atlas in texels (default 1024).")
        atlases: int = setting(1, type="integer", minimum=1, maximum=64,
                               help="Most atlases the charts may fill (default 1; more is an error): the planned files "
                                    "list this many, a bake that fills fewer writes fewer.")
        padding: int = setting(2, type="integer", minimum=0, maximum=64,
                               help="Texels between charts (xatlas), filled by dilation (default 2).")
        supersample: int = setting(2, type="integer", minimum=1, maximum=8,
                                   help="Sub-samples per texel side: a texel is the mean over s x s points of its "
                                        "footprint, the samples shared among them (default 2).")
        samples: int = setting(type="integer", minimum=2, maximum=MAX_SAMPLES,
                               help="Samples per texel and estimator: environment, hemisphere, each area light, the sun "
                                    "disk, emissive meshes, occlusion (default from the quality preset: draft 64, "
                                    "production 256, reference 2048).")
        quality: str = setting(fill=False, schema={"$ref": "#/$defs/quality"})  # picks samples (resolve)
        bounces: int = setting(0, type="integer", minimum=0, maximum=16,
                               help="Diffuse bounces with the materials' base colour (default 0: direct light only).")
        ao_distance: float = setting(type="number", exclusive_minimum=0,
                                     help="Ambient occlusion range in metres (default: unbounded, AO = sky visibility).")
        unwrap_timeout: float = setting(60.0, type="number", exclusive_minimum=0,
                                        help="Seconds per xatlas run before a mesh falls back to its TEXCOORD_1 "
                                             "(default 60).")
        max_chart_faces: int = setting(50_000, type="integer", minimum=1, maximum=10_000_000,
                                       help="Faces above which a mesh is not handed to xatlas (default 50000).")
        allow_downscale: bool = setting(False, type="boolean",
                                        help="Let xatlas scale down a mesh too large for one atlas (default false).")
        sh_reconstruction: str = setting("linear", choices=SH_RECONSTRUCTIONS,
                                         help="The sh_l1 shader the bake is made for (default linear).")
        denoise: bool = setting(False, type="boolean", help="Denoise the bases' irradiance layers with Open Image "
                                "Denoise's lightmap filter (default false; needs the optional extra bake[denoise], "
                                "pyoidn; bake/products/lightmap/build.py, Denoising).")
        sampler: str = setting("sobol", choices=SAMPLERS, help="Random numbers: sobol (Owen-scrambled) or random.")
        seed: int = setting(0, type="integer", minimum=0, maximum=2**32 - 1, help="Seed of the random numbers.")
        gltf_copy: bool = setting(True, type="boolean", help="Write the scene with its lightmap UVs (TEXCOORD_1) "
                                  "and image references beside the output, as <stem>.glb / .gltf (default true).")
        environment: bool = setting(True, type="boolean", help="The environment lights the scene (default true; the "
                                    "planner sets false for scene.lights.environment = false).")
        overrange: str = setting("error", choices=OVERRANGE_POLICIES, help=OVERRANGE_HELP)
        format: str = setting(choices=EXR_FORMATS, help="Texel format: rgba16f (half, default) or rgba32f (float; "
                              "irradiance in lux from a sun exceeds half's 65504).")

    def resolve(self, p, quality, presets):
        q = p.pop("quality", quality)
        p.setdefault("samples", presets[q]["lightmap_samples"])
        return p

    check = staticmethod(check_settings)  # SceneProduct.validate runs it

    def plan_scene(self, sc, scene, src, env_light):
        """Needed when a node of the scene file is lightmapped (glTF extras or the sidecar)."""
        if sc is None:
            return False, "no scene file (scene.gltf): no geometry to lightmap", None
        if not sc.lightmapped:
            return False, (f"no node of {scene['gltf']} is lightmapped (extras.bake.lightmapped or the sidecar): "
                           "no unwrap, no rays"), None
        from bake.scene.model import lit_by

        lm = dict(scene.get("lightmap", {}))
        settings = {"type": "lightmap", "source": src, "scene": scene["gltf"], **lm, "output": "lightmap.exr"}
        if "sidecar" in scene:
            settings["sidecar"] = scene["sidecar"]
        if not env_light:
            settings["environment"] = False
        nodes = [m.name for m in sc.lightmapped]
        shown = ", ".join(nodes[:6]) + (f" and {len(nodes) - 6} more" if len(nodes) > 6 else "")
        bounces = int(lm.get("bounces", 0))
        return True, (f"lightmapped nodes ({shown}): xatlas UVs, embree rays; lit by {lit_by(sc, env_light)}; "
                      + ("direct light only (bounces = 0, the default)" if bounces == 0
                         else f"{bounces} diffuse bounce(s)")), settings

    def planned_files(self, out, p):
        from bake.products.lightmap import gltf as copy
        from bake.products.lightmap import write

        files = [str(f) for f in write.planned_files(out, [b for b in BASES if b in p["bases"]], p["atlases"],
                                                       p.get("occlusion") or ())]
        if p.get("gltf_copy", True):
            files = [str(f) for f in copy.planned_files(copy_path(out, p["scene"]))] + files
        return files

    def build(self, s, env, reporter=None):
        from bake.products.lightmap.build import bake

        baked = bake(s, env, reporter=reporter)
        baked.meta["gltf_copy"] = bool(s.get("gltf_copy", True))
        baked.meta["sidecar"] = None if s.get("sidecar") is None else str(Path(s["files"][-1]) if s.get("files")
                                                                           else s["sidecar"])
        return baked.arrays, baked.meta, baked.error

    def load(self, arrays, meta):
        return Lightmaps.of(arrays, meta)

    def write(self, out, arrays, meta, ws, source_label=None):
        """The glTF copy (gltf.write_gltf_copy) and the layers and occlusion channels
        (write.write_lightmaps: one image per basis and atlas, or per layer for .ktx2 / .dds, the
        occlusion channels likewise, then <stem>.json), as one set (bake.fileio.atomic_set): all
        of them or none, the JSON renamed last. `ws`: texel_format (the command's --format) or
        pixel_format (a config's `format`), overrange, zstd, dds_header, bc6h."""
        from bake.fileio import atomic_set
        from bake.products.lightmap import gltf as copy
        from bake.products.lightmap import write

        lm = self.load(arrays, meta)
        fmt = ws.get("texel_format") or ws.get("pixel_format") or "rgba16f"
        layers = {b: lm.layers[b] for b in meta["bases"]}
        occlusion = lm.occlusion_channels()
        paths = []
        with atomic_set():
            if meta.get("gltf_copy", True):
                from bake.scene import gltf

                scene = gltf.read(meta["scene"], meta.get("sidecar"))
                files = {b: [[str(f) for f in group] for group in per_atlas]
                         for b, per_atlas in write.layout(out, meta["bases"], meta["atlas_count"]).items()}
                occ_files = write.occlusion_layout(out, list(occlusion), meta["atlas_count"])
                if occ_files:
                    files[write.OCCLUSION_NAME] = [[str(f) for f in group] for group in occ_files]
                paths += copy.write_gltf_copy(meta["scene"], scene, lm.atlas(scene), files, copy_path(out, meta["scene"]))
            written = write.write_lightmaps(out, layers, {k: v for k, v in meta.items() if k not in _NOT_IN_JSON},
                                            fmt=fmt, overrange=ws.get("overrange", "error"), zstd=ws.get("zstd", False),
                                            dds_header=ws.get("dds_header"), bc6h=ws.get("bc6h"), occlusion=occlusion)
        return paths + written.paths


# meta keys that are the cache's bookkeeping, not the description's (write_lightmaps puts every
# other key under "settings" of <stem>.json)
_NOT_IN_JSON = ("charts", "gltf_copy", "rays")


@dataclass
class Lightmaps:
    """The product's value (load): per basis its atlases (H, W, C) float32, the occlusion
    images, the texel samples' masks and positions, the irradiance's standard error, the meta."""

    layers: dict
    occlusion: list
    valid: list
    coverage: list
    position: list
    error: list
    arrays: dict
    meta: dict

    @classmethod
    def of(cls, arrays, meta):
        n = meta["atlas_count"]
        return cls(layers={b: [arrays[f"{b}.{a}"] for a in range(n)] for b in meta["bases"]},
                   occlusion=[arrays[f"occlusion.{a}"] for a in range(n)] if meta["occlusion"] else [],
                   valid=[arrays[f"valid.{a}"] for a in range(n)], coverage=[arrays[f"coverage.{a}"] for a in range(n)],
                   position=[arrays[f"position.{a}"] for a in range(n)],
                   error=[arrays[f"error.irradiance.{a}"] for a in range(n)], arrays=arrays, meta=meta)

    def occlusion_channels(self):
        """{channel: [(H, W, count) per atlas]} of the occlusion images (write.write_lightmaps'
        `occlusion`): the channels of `occlusion.<atlas>` in meta["occlusion"] order."""
        from bake.products.lightmap.write import OCCLUSION

        out, j = {}, 0
        for c in self.meta.get("occlusion") or []:
            n = OCCLUSION[c].count
            out[c] = [img[..., j:j + n] for img in self.occlusion]
            j += n
        return out

    def atlas(self, scene):
        """The bake.scene.unwrap.Atlas the bake used, its charts' positions and normals gathered
        from `scene` (the scene it was baked from) through each chart's xref."""
        import numpy as np

        from bake.scene.unwrap import Atlas, Chart

        charts = []
        for k, c in enumerate(self.meta["charts"]):
            m = scene.meshes[c["mesh"]]
            xref = self.arrays[f"chart.{k}.xref"]
            charts.append(Chart(mesh=c["mesh"], name=c["name"], atlas=c["atlas"], xref=xref,
                                positions=np.asarray(m.positions, np.float64)[xref],
                                normals=np.asarray(m.normals, np.float64)[xref],
                                indices=self.arrays[f"chart.{k}.indices"], uv=self.arrays[f"chart.{k}.uv"],
                                faces=self.arrays[f"chart.{k}.faces"], mapped=self.arrays[f"chart.{k}.mapped"],
                                source=c["source"], density=c["density"]))
        a0 = self.meta["atlases"][0]
        return Atlas(width=a0["width"], height=a0["height"], count=self.meta["atlas_count"], charts=charts,
                     texel_density=self.meta["texel_density"], fallbacks=[tuple(f) for f in self.meta["fallbacks"]])


PRODUCT = Lightmap()
