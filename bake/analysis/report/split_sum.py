"""Beyond the split sum in `bake report` (#16): what the sun extraction (bake.ingest.sun) and the
fitted lookup (bake.products.lookup) each take off the split sum's error, and both together.

For each report environment (the first only at --size small), `bake preview`'s sphere grid is
rendered four ways -- plain (the whole map, R lookup), sun extracted (the residual's products plus
the analytic light, shaded by the representative point), fitted lookup, and both -- each against
the same brute force of the original environment (the full BRDF, the real view, the sun as the
real disk), and the table gives the mean relative error per sphere of the metal and dielectric
rows, with the brute force's own noise beside them. The fitted lookup uses the default table
(bake.products.lookup.cached_table: fitted once, ~20 s, then cached; an 8 x 8 grid at --size small).
"""

VARIANTS = (("plain", "keep", "plain"), ("sun extracted", "extract", "plain"), ("fitted lookup", "keep", "fitted"),
            ("both", "extract", "fitted"))
# the fitted lookup's table grid per report size: "small" fits an 8 x 8 grid (~1/16 of the default's
# ~20 s), "full" reads the default table (bake.products.lookup.DEFAULT_SIZE)
LOOKUP = {"small": "fitted:8", "full": "fitted"}
# preview settings per report size ("small": seconds per rendering)
SETTINGS = {"small": dict(size=24, columns=6, samples=64, spec_size=32),
            "full": dict(size=64, columns=6, samples=256, spec_size=128, supersample=2)}


def measure(envs, labels, size):
    """{"available", "rows": [per env: {"env", "variants": [{"name", "metal", "dielectric"}], "noise"}]}."""
    import numpy as np

    from bake.analysis import preview

    rows = []
    for env, label in list(zip(envs, labels))[: 1 if size == "small" else None]:
        out, noise = [], None
        for name, sun, lookup in VARIANTS:
            r = preview.render(env, sun=sun, lookup=LOOKUP[size] if lookup == "fitted" else lookup, **SETTINGS[size])
            e = np.asarray(r["errors"], np.float64)
            out.append({"name": name, "metal": float(f"{e[0].mean():.4g}"), "dielectric": float(f"{e[1].mean():.4g}"),
                        "metal_per_sphere": [float(f"{x:.4g}") for x in e[0]]})
            noise = float(f"{np.asarray(r['brute_noise'], np.float64).mean():.3g}")
        rows.append({"env": label, "variants": out, "brute_noise": noise})
    return {"available": True, "settings": SETTINGS[size], "rows": rows}


def markdown(section):
    if not section.get("available"):
        return [f"Beyond the split sum: not measured ({section.get('reason')}).", ""]
    out = ["Mean relative error per sphere against the brute force (bake.analysis.preview; metal row | "
           "dielectric row), per way of reading the environment:", "",
           "| environment | " + " | ".join(f"{v[0]} metal | {v[0]} diel." for v in VARIANTS) + " | brute noise |",
           "|---|" + "---:|" * (2 * len(VARIANTS) + 1)]
    for row in section["rows"]:
        cells = " | ".join(f"{v['metal']:.3g} | {v['dielectric']:.3g}" for v in row["variants"])
        out.append(f"| {row['env']} | {cells} | {row['brute_noise']:.2g} |")
    return out + [""]
