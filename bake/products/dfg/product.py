"""The dfg product: the split-sum DFG table (bake.products.dfg)."""

from dataclasses import dataclass

from bake.products import BaseProduct, option_check, setting
from bake.products import dfg


class DFG(BaseProduct):
    name = "dfg"
    rank = 3
    output_schema = {"type": "string", "pattern": "\\.(exr|png|json|h)$"}
    report = "bake.analysis.report.dfg"

    @dataclass
    class Settings:
        size: int = setting(dfg.DEFAULT_SIZE, type="integer", minimum=2, maximum=dfg.MAX_SIZE)
        samples: int = setting(type="integer", minimum=12, maximum=dfg.MAX_SAMPLES,
                               help="Integrand evaluations per texel (Gauss-Legendre nodes; bake.products.dfg).")
        kind: str = setting("all", choices=dfg.KINDS)
        quality: str = setting(fill=False, schema={"$ref": "#/$defs/quality"})  # picks samples (resolve)

    def resolve(self, p, quality, presets):
        q = p.pop("quality", quality)
        p.setdefault("samples", presets[q]["dfg_samples"])
        return p

    def validate(self, p, key, where, cfg):
        option_check(where, key, lambda: dfg.validate(p["size"], p["samples"], p["kind"]))

    def build(self, s, env):
        table, meta = dfg.build(size=s["size"], samples=s["samples"], kind=s["kind"])
        meta = {k: v for k, v in meta.items() if k != "seconds"}  # timings go to the run report
        return {"table": table}, meta, None

    def load(self, arrays, meta):
        return arrays["table"]

    def write(self, out, arrays, meta, ws, source_label=None):
        from bake.writers.brdf_table import write_table

        return write_table(out, arrays["table"], meta, name=f"bake_dfg_{meta['kind']}", fmt=ws.get("texel_format"),
                           overrange=ws.get("overrange", "error"), zstd=ws.get("zstd", False),
                           dds_header=ws.get("dds_header"))


PRODUCT = DFG()
