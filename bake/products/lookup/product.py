"""The lookup product: the fitted GGX lookup table into a prefiltered chain (bake.products.lookup)."""

from dataclasses import dataclass

import numpy as np

from bake.products import BaseProduct, option_check, setting
from bake.products import lookup


class Lookup(BaseProduct):
    name = "lookup"
    rank = 5
    output_schema = {"type": "string", "pattern": "\\.(ktx2|dds|exr|json|h)$"}

    @dataclass
    class Settings:
        size: int = setting(lookup.DEFAULT_SIZE, type="integer", minimum=2, maximum=lookup.MAX_SIZE,
                            help="Table width = height (cells of (n.v, roughness)).")
        taps: int = setting(1, type="integer", minimum=1, maximum=2,
                            help="Chain reads per lookup: 1 (t, dr) or 2 (t1, t2, dr), averaged.")
        envs: list = setting(list(lookup.FIT_ENVS), type="array", schema={"items": {"type": "string"}, "minItems": 1},
                             help="The fitting environments (procedural specs or files, read as lat-longs "
                                  f"{lookup.ENV_SIZE} wide).")
        chain_size: int = setting(lookup.CHAIN_SIZE, type="integer", minimum=8, maximum=1024,
                                  help="Face width of the chains the table is fitted for (a power of two).")
        mapping: str = setting(lookup.MAPPING, choices=("linear", "filament", "unity"),
                               help="Mip <-> roughness mapping of the chains (and of the shader's lod).")

    def validate(self, p, key, where, cfg):
        option_check(where, key, lambda: lookup.validate(p["size"], p["taps"], p["envs"], p["chain_size"], p["mapping"]))

    def planned_files(self, out, p):
        from bake.products.lookup.write import snippet_paths

        return [out] + snippet_paths(out)

    def files(self, p, cfg):
        from bake.pipeline.config import source_path

        return [source_path(cfg, e) for e in p.get("envs", lookup.FIT_ENVS) if not str(e).startswith("procedural:")]

    def build(self, s, env):
        table, meta, stats = lookup.build(size=s["size"], taps=s["taps"], envs=s["envs"], chain_size=s["chain_size"],
                                          mapping=s["mapping"], files=s.get("files"))
        meta = {k: v for k, v in meta.items() if k != "seconds"}  # timings go to the run report
        error = {"metric": "relative L1 error of the fitted lookup over the fitting set (J without REG), median cell",
                 "value": float(np.median(stats["fit_error"]))}
        return {"table": table}, meta, error

    def load(self, arrays, meta):
        return arrays["table"]

    def write(self, out, arrays, meta, ws, source_label=None):
        from bake.products.lookup.write import write_lookup

        return write_lookup(str(out), arrays["table"], meta, fmt=ws.get("texel_format"),
                            overrange=ws.get("overrange", "error"), zstd=ws.get("zstd", False),
                            dds_header=ws.get("dds_header"))


PRODUCT = Lookup()
