"""The specular product: a prefiltered chain, one mip per roughness (bake.products.specular)."""

from dataclasses import dataclass

import numpy as np

from bake.products import EXR_FORMATS, BaseProduct, mean_error, setting
from bake.products import specular as sp
from bake.products.convert.product import OVERRANGE_HELP
from bake.products.specular.write import CUBE_PACKINGS
from bake.writers.packing import OVERRANGE_POLICIES


class Specular(BaseProduct):
    name = "specular"
    rank = 1
    reads_source = True
    report = "bake.analysis.report.specular"
    # the chain carries the source's radiance SH (bake.products.irradiance.sh_project): named here
    # as well as imported, so the key's dependence on it is stated where the product is
    code_roots = ("bake.products.specular", "bake.products.irradiance")

    @dataclass
    class Settings:
        size: int = setting(type="integer", minimum=1, maximum=8192, required=True, fill=False,
                            help="Face width of mip 0 of the full chain.")
        layout: str = setting("cube", choices=sp.LAYOUTS)
        lobe: str = setting("ggx", choices=sp.LOBES)
        quality: str = setting(fill=False, schema={"$ref": "#/$defs/quality"})  # the run's preset (resolve)
        samples: int = setting(type="integer", minimum=1, maximum=sp.SAMPLES_MAX)
        max_error: float = setting(type="number", minimum=sp.MAX_ERROR_MIN, maximum=sp.MAX_ERROR_MAX,
                                   help="Target relative RMSE per level (e.g. 0.01): samples per level chosen from a pilot "
                                        "pass to reach it at least cost, at most the preset's cap; a level that cannot "
                                        "is logged as a warning with the estimate it reached. Default: the preset's "
                                        "bound as a guard (production 0.01, draft 0.03: only a level over it is re-run).")
        regions: str = setting("level", choices=sp.REGION_MODES,
                               help="With max_error: one sample count per level (level), or one per cube face / "
                                    "octahedral tile from the pilot's per-region error (face: Neyman allocation; "
                                    "fewer samples for the same error, docs/specular.md \"Per-region sample counts\").")
        min_size: int = setting(1, type="integer", minimum=1)
        mapping: str = setting("linear", choices=tuple(sp.MAPPINGS))
        first_mip: int = setting(0, type="integer", minimum=0, help="Drop the sharpest mips: bake levels first_mip.. "
                                 "of the full chain (their roughness is kept).")
        packing: str = setting(choices=CUBE_PACKINGS)
        overrange: str = setting("error", choices=OVERRANGE_POLICIES, help=OVERRANGE_HELP)
        format: str = setting(choices=EXR_FORMATS, help="Pixels of the .exr output (one part per level, or {level} files): "
                              "rgba16f (half, default) or rgba32f (float: keeps values above 65504).")

    def resolve(self, p, quality, presets):
        p.setdefault("quality", presets[quality]["specular"])
        return p

    def validate(self, p, key, where, cfg):
        from bake.errors import BakeError, ConfigError
        from bake.gates import budget

        try:
            budget.check_layout_size(p["layout"], p["size"], f"{key}.size", per_texel=budget.PER_SPECULAR_TEXEL)
        except BakeError as exc:
            raise ConfigError(where, f"{key}.size: {exc.what}") from None
        if p["layout"] == "octahedral" and p["size"] % 2:
            raise ConfigError(where, f"{key}.size: octahedral maps need an even size, got {p['size']}")
        if p["min_size"] > p["size"]:
            raise ConfigError(where, f"{key}.min_size: {p['min_size']} is larger than the size {p['size']} (expected <= size)")
        me = p.get("max_error")
        if me is not None and not (sp.MAX_ERROR_MIN <= me <= sp.MAX_ERROR_MAX):
            raise ConfigError(where, f"{key}.max_error: {me} (expected a relative RMSE per level in "
                                     f"[{sp.MAX_ERROR_MIN}, {sp.MAX_ERROR_MAX}], e.g. 0.01)")
        levels = len(sp.level_sizes(p["size"], p["layout"], p["min_size"]))
        if p["first_mip"] >= levels:
            raise ConfigError(where, f"{key}.first_mip: {p['first_mip']} but the chain has {levels} levels (expected < {levels})")
        out = p.get("output")
        if out and "{level}" not in out and not out.lower().endswith(".exr"):
            raise ConfigError(where, f"{key}.output: {out!r}: one file with every level needs .exr (or {{level}} in the name)")

    def planned_files(self, out, p):
        if "{level}" not in out:
            return [out]
        from bake.layouts.cube import FACE_NAMES

        n = len(sp.level_sizes(p["size"], p["layout"], p["min_size"])) - p["first_mip"]
        files = [out.replace("{level}", str(m)) for m in range(n)]
        if "{face}" in out:
            files = [f.replace("{face}", face) for f in files for face in FACE_NAMES]
        return files

    def build(self, s, env):
        full = sp.level_sizes(s["size"], s["layout"], s["min_size"])
        k = s["first_mip"]
        rough = sp.level_roughness(len(full), s["mapping"])
        # `threads` is no setting (the chain is bit-identical whatever the count): `bake specular
        # --threads` passes it, a config run leaves it to $BAKE_THREADS
        chain = sp.prefilter(env, full[k], layout=s["layout"], lobe=s["lobe"], quality=s["quality"], samples=s.get("samples"),
                             min_size=s["min_size"], mapping=s["mapping"], roughness=rough[k:] if k else None,
                             threads=s.get("threads"), max_error=s.get("max_error"), regions=s.get("regions") or "level")
        # The input's radiance SH (L2) travels with the chain: an engine target without an
        # irradiance product still carries the SH that `bake specular OUT.ktx2` would give it.
        from bake.products.irradiance import sh_project

        arrays = {**{f"level{i}": lev.data for i, lev in enumerate(chain.levels)},
                  "sh": np.asarray(sh_project(env, 2, sp.SH_FRAME), np.float64)}
        meta = {**chain.meta(), "first_mip": k, "full_sizes": full, "seconds": chain.seconds}
        if env.meta.get("sun_lights"):  # a residual (sun = "extract"): its lights go with the chain to the targets
            meta["sun_lights"] = env.meta["sun_lights"]
        # the sphere-mean change (a normalised lobe preserves it: any change is error) and, beside
        # it, the chain's own estimate of its relative RMSE per level (bake.products.specular:
        # replica noise and blur bias; 0 for the mirror and the exact convolution)
        error = {"metric": "relative change of the sphere-mean luminance per level (a normalised lobe preserves it)",
                 "values": mean_error(chain.levels, env),
                 "rmse_estimate": {"metric": "estimated relative RMSE per level (solid-angle weighted, RGB): "
                                             "sqrt(noise^2 + blur^2), noise from a replica pass, blur from a probe pass",
                                   "values": chain.error, "max_error": chain.max_error}}
        return arrays, meta, error

    def load(self, arrays, meta):
        """The SpecularChain of a cache entry."""
        from bake.envmap import EnvMap

        m = meta
        levels = [EnvMap(m["layout"], arrays[f"level{i}"]) for i in range(len(m["sizes"]))]
        return sp.SpecularChain(layout=m["layout"], lobe=m["lobe"], mapping=m["mapping"], quality=m["quality"],
                                levels=levels, roughness=m["roughness"], alpha=m["alpha"], samples=m["samples"],
                                source_size=m["source_size"], error=m.get("error"), max_error=m.get("max_error"),
                                error_parts=m.get("error_parts"),
                                region_samples={int(k): v for k, v in m["region_samples"].items()} if m.get("region_samples") else None)

    def write(self, out, arrays, meta, ws, source_label=None):
        """Every container of bake/products/specular/write.py by OUT's extension. `ws`: overrange,
        packing, and the texel format (`texel_format`, or `pixel_format` from a config's `format`);
        from `bake specular` also target, zstd, dds_header, intensity, rotation. The chain's own
        radiance SH (arrays["sh"]) goes into .ktx2 key/value data, engine targets and glTF."""
        from bake.products.specular.write import plan_output, write_chain

        out, chain = str(out), self.load(arrays, meta)
        # mapping and min_size were settled before the build (plan_output on the command line;
        # the config's own keys); here the plan picks the container and checks its options
        plan = plan_output(out, size=chain.levels[0].width, layout=chain.layout, lobe=chain.lobe, mapping=None,
                           min_size=None, target=ws.get("target"), fmt=ws.get("texel_format") or ws.get("pixel_format"),
                           zstd=ws.get("zstd", False), dds_header=ws.get("dds_header"), packing=ws.get("packing"),
                           intensity=ws.get("intensity"), rotation=ws.get("rotation"), bc6h=ws.get("bc6h"))
        return write_chain(out, chain, packing=ws.get("packing"), plan=plan, sh=arrays.get("sh"),
                           overrange=ws.get("overrange", "error"), intensity=ws.get("intensity"),
                           rotation=ws.get("rotation"))


PRODUCT = Specular()
