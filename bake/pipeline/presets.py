"""Quality presets: what `quality = ...` (a config's [bake] or a product's own key) means for each
product that has a cost/accuracy knob. specular: bake.products.specular.QUALITY names; dfg:
integrand evaluations per texel (Gauss-Legendre). The config (bake.pipeline.config), its schema
(bake.pipeline.schema) and the report read them here.
"""

QUALITY_PRESETS = {
    "draft": {"specular": "draft", "dfg_samples": 192},
    "production": {"specular": "production", "dfg_samples": 768},
    "reference": {"specular": "reference", "dfg_samples": 12288},
}
DEFAULT_QUALITY = "production"
