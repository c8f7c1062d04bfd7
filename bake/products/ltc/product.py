"""The ltc product: fitted GGX LTC tables ltc_1, ltc_2 (bake.products.ltc)."""

from dataclasses import dataclass

import numpy as np

from bake.products import BaseProduct, option_check, setting
from bake.products import ltc


class LTC(BaseProduct):
    name = "ltc"
    rank = 4
    output_schema = {"type": "string", "pattern": "\\.(json|h)$"}
    report = "bake.analysis.report.ltc"

    @dataclass
    class Settings:
        size: int = setting(ltc.DEFAULT_SIZE, type="integer", minimum=2, maximum=ltc.MAX_SIZE)

    def validate(self, p, key, where, cfg):
        option_check(where, key, lambda: ltc.validate(p["size"]))

    def build(self, s, env):
        ltc1, ltc2, meta, extra = ltc.build(size=s["size"])
        meta = {k: v for k, v in meta.items() if k not in ("seconds", "fit_seconds")}
        obj = np.asarray(extra.get("objective", np.zeros(1)), np.float64)
        error = {"metric": "LTC fit objective, max over the table", "value": float(np.nanmax(obj))}
        return {"ltc_1": ltc1, "ltc_2": ltc2}, meta, error

    def write(self, out, arrays, meta, ws, source_label=None):
        from bake.products.ltc.write import write_tables

        return write_tables(str(out), arrays["ltc_1"], arrays["ltc_2"], meta, fmt=ws.get("texel_format") or "rgba32f",
                            overrange=ws.get("overrange", "error"))


PRODUCT = LTC()
