"""The irradiance product: SH and the other diffuse bases, and exact irradiance maps.

Written by the output's extension (bake/products/irradiance/write.py): a .json / .h table of every
basis with each map beside it as <stem>.<basis>.exr, or one map alone in a .ktx2 / .dds texture
(bases = ["cube"] or ["octahedral"]), whose `format` may be bc6h (BC6H blocks, `bc6h` the
encoder's profile, bake.writers.bc6h.PROFILES).
"""

from dataclasses import dataclass
from pathlib import Path

from bake.products import EXR_FORMATS, BaseProduct, option_check, setting
from bake.products import irradiance as P
from bake.products.convert.product import OVERRANGE_HELP
from bake.products.irradiance.write import TEXTURE_EXTS, UNITS
from bake.writers.bc6h import DEFAULT_PROFILE as BC6H_DEFAULT
from bake.writers.bc6h import PROFILES as BC6H_PROFILES
from bake.writers.packing import OVERRANGE_POLICIES

# Every basis name the config accepts: basis_names() with sgK for any lobe count K.
BASIS_PATTERN = "^(" + "|".join("sg[0-9]+" if n.startswith("sg") else n for n in P.basis_names()) + ")$"


class Irradiance(BaseProduct):
    name = "irradiance"
    rank = 2
    reads_source = True
    output_schema = {"type": "string", "pattern": "\\.(json|h|ktx2|dds)$"}
    report = "bake.analysis.report.irradiance"

    @dataclass
    class Settings:
        bases: list = setting(["sh2"], schema={"type": "array", "minItems": 1,
                                               "items": {"type": "string", "pattern": BASIS_PATTERN}})
        window: str = setting("none", choices=P.WINDOWS)
        frame: str = setting("yup", choices=tuple(P.FRAMES))
        normal: list = setting([0.0, 0.0, 1.0], schema={"type": "array", "items": {"type": "number"}, "minItems": 3,
                                                        "maxItems": 3})
        size: int = setting(32, type="integer", minimum=1, maximum=4096, help="Face width of cube / octahedral maps.")
        sg_sharpness: float = setting(type="number", exclusive_minimum=0)
        report: bool = setting(True, type="boolean", help="Measure each basis against the exact convolution "
                               "(the manifest's error estimate; default true).")
        overrange: str = setting("error", choices=OVERRANGE_POLICIES, help=OVERRANGE_HELP)
        format: str = setting(choices=(*EXR_FORMATS, "bc6h"), help="Pixels of the maps: those beside a .json / .h "
                              "output (.exr) rgba16f (half, default) or rgba32f (float); a map alone in a .ktx2 / .dds "
                              "output also bc6h (BC6H_UF16 blocks, unsigned).")
        bc6h: str = setting(choices=tuple(BC6H_PROFILES), help="The BC6H encoder's profile with format bc6h (default "
                            f"{BC6H_DEFAULT}; bake.writers.bc6h.PROFILES).")

    def validate(self, p, key, where, cfg):
        from bake.errors import BakeError, ConfigError
        from bake.gates import budget

        try:
            names = P.parse_bases(p["bases"])
        except ConfigError as exc:
            raise ConfigError(where, f"{key}.bases: {exc.what}") from None
        for b in names:
            if b in P.MAP_BASES:
                try:
                    budget.check_layout_size(b, p["size"], f"{key}.size")
                except BakeError as exc:
                    raise ConfigError(where, f"{key}.size: {exc.what}") from None
        self._check_output(p, names, key, where)

    @staticmethod
    def _check_output(p, names, key, where):
        """The output settings against the output's extension, as `bake irradiance` checks its
        options (write.check_output), naming the config's keys: a texture output holds one map,
        format bc6h only there, bc6h only with format bc6h."""
        from bake.errors import ConfigError
        from bake.products.irradiance.write import check_output

        out, fmt, bc6h = p.get("output"), p.get("format"), p.get("bc6h")
        if out is None:
            from bake.writers.bc6h import check_pairing

            option_check(where, key, lambda: check_pairing(fmt, bc6h, fmt_key="format", profile_key="bc6h"))
            return
        if Path(out).suffix.lower() not in TEXTURE_EXTS:  # a table: its maps are .exr files beside it
            if fmt == "bc6h":
                raise ConfigError(where, f"{key}.format: bc6h is a .ktx2 / .dds texture format, and the maps beside "
                                         f"{out} are .exr (expected rgba16f or rgba32f, or a .ktx2 / .dds output "
                                         "holding one map)")
            fmt = None  # rgba16f / rgba32f: both fit the .exr maps beside a table
        try:
            check_output(out, names, fmt, bc6h=bc6h)
        except ConfigError as exc:
            name = {"--format": "format", "--bc6h": "bc6h"}.get(exc.where, "output")
            raise ConfigError(where, f"{key}.{name}: {exc.what}") from None

    def planned_files(self, out, p):
        if Path(out).suffix.lower() in TEXTURE_EXTS:  # the one map is the output itself
            return [out]
        stem = Path(out)
        return [out] + [str(stem.with_name(f"{stem.stem}.{b}.exr")) for b in P.parse_bases(p["bases"]) if b in P.MAP_BASES]

    def build(self, s, env):
        names = P.parse_bases(s["bases"])
        settings = P.Settings(window=s["window"], frame=s["frame"], normal=tuple(s["normal"]), size=s["size"],
                              sg_sharpness=s.get("sg_sharpness"))
        results, ctx = P.bake(env, names, settings, exact=s["report"])
        arrays = {f"map_{n}": results[n].envmap.data for n in names if n in P.MAP_BASES}
        meta = {"layout": env.layout, "size": [env.width, env.height], "frame": s["frame"],
                "frame_matrix": P.frame_matrix(s["frame"]).tolist(), "units": UNITS,
                "bases": {n: r.data for n, r in results.items()},
                "maps": {n: results[n].envmap.layout for n in names if n in P.MAP_BASES}}
        error = None
        if s["report"]:
            rows = P.report(ctx, results)
            error = {"metric": "relative RMSE of E against the exact convolution",
                     "values": {r["basis"]: round(r["rel_rmse"], 6) for r in rows if r["basis"] != "exact"}}
            # the rows without their timings (write.report_rows puts them back from meta["seconds"])
            meta["report"] = [{k: v for k, v in r.items() if k != "seconds"} for r in rows]
            meta["seconds"] = {r["basis"]: r["seconds"] for r in rows}
        return arrays, meta, error

    def write(self, out, arrays, meta, ws, source_label=None):
        """The table (.json / .h) with its maps beside it, or a map alone in OUT (bake irradiance):
        bake/products/irradiance/write.py. `ws`: overrange, the map's format (`texel_format`, or
        `pixel_format` from a config's `format`), bc6h (the BC6H encoder's profile); from the
        command line also zstd, dds_header, report (its rows go into a .json) and map_names."""
        from bake.envmap import EnvMap
        from bake.products.irradiance.write import report_rows, write_irradiance

        maps = {name: EnvMap(layout, arrays[f"map_{name}"]) for name, layout in meta["maps"].items()}
        return write_irradiance(out, maps, meta, source_label=source_label,
                                fmt=ws.get("texel_format") or ws.get("pixel_format"), bc6h=ws.get("bc6h"),
                                overrange=ws.get("overrange", "error"),
                                zstd=ws.get("zstd", False), dds_header=ws.get("dds_header"),
                                report=report_rows(meta) if ws.get("report") else None,
                                map_names=ws.get("map_names", "name"))


PRODUCT = Irradiance()
