"""LTC sweep: table size (bake.products.ltc.build) against brute-force shading of square lights.

For every probe (roughness, n.v), off the grid of every table, QUADS square lights around the
lobe are shaded (1) by the LTC read from the table as a shader reads it (bake.analysis.arealights.ltc_lookup:
bilinear on ltc_1's four entries and ltc_2's E with the texel weights of the shader's
uv = (roughness, sqrt(1 - n.v)) * (N - 1) / N + 0.5 / N; bake.analysis.arealights.ltc_shade) and (2) by
brute-force integration of the GGX f n.l over the polygon (bake/analysis/report/polygon.py).
Error: relative |LTC - brute force| / brute force per light (lights whose brute-force value is
below MIN_SHARE of E are dropped: their relative error means nothing); median (headline), 90th
percentile and max. The error holds the LTC model's own error (the floor a large table tends to)
plus the interpolation error of the table size. Time: wall seconds of ltc.build(size), best of N.
"""

import numpy as np

from bake.analysis import arealights
from bake.brdf import roughness_to_alpha
from bake.products import ltc
from bake.analysis.report import polygon
from bake.analysis.report.common import REPEATS, best_of, measure_once, pareto, setting

SIZES = {"small": (4, 8, 16), "full": (8, 16, 32, 64)}
# probe roughness / n.v: off every table's nodes
ROUGHNESS = {"small": (0.2, 0.45, 0.81), "full": (0.12, 0.2, 0.31, 0.43, 0.57, 0.69, 0.83, 0.97)}
ROUGH_SPLIT = 0.3  # errors are also given below / above this roughness (size matters most below)
NOV = {"small": (0.93, 0.61, 0.27), "full": (0.97, 0.83, 0.61, 0.43, 0.27, 0.17)}
QUADS = {"small": 4, "full": 8}
MIN_SHARE = 1e-3


CHECK_EVERY = 3  # the brute force's convergence is checked on every third light (2x panels each way)


def lights(size):
    """[(roughness, n.v, polygon, brute force, brute force at 2x panels or None)] (deterministic)."""
    out = []
    for i, r in enumerate(ROUGHNESS[size]):
        for j, c in enumerate(NOV[size]):
            for q in polygon.quads(c, r, QUADS[size], seed=1000 * i + j):
                check = len(out) % CHECK_EVERY == 0
                alpha = max(float(roughness_to_alpha(r)), polygon.ALPHA_MIN)
                out.append((r, c, q, polygon.brute_force(q, c, r),
                            polygon.brute_force(q, c, r, panels=2 * polygon.panels_for(alpha)) if check else None))
    return out


def sweep(size="small"):
    reps = REPEATS[size]
    from bake.products.dfg import dfg_values

    ls = lights(size)
    # E at the probes (F = 1): what MIN_SHARE is a share of
    albedo = {}
    for r, c, *_ in ls:
        if (r, c) not in albedo:
            A, B, _ = dfg_values([c], [r], cloth=False)
            albedo[(r, c)] = float(A[0, 0] + B[0, 0])
    kept = [x for x in ls if x[3] > MIN_SHARE * albedo[(x[0], x[1])]]
    bf_check = max(abs(x[4] - x[3]) / x[3] for x in kept if x[4] is not None)
    rows = []
    for s in SIZES[size]:
        secs, (l1, l2, meta, _) = best_of(lambda: ltc.build(s), reps)
        Minv, E = arealights.ltc_lookup(l1, l2, [x[0] for x in kept], [x[1] for x in kept])
        bf = np.array([x[3] for x in kept])
        rel = np.abs(arealights.ltc_shade(Minv, E, np.array([x[2] for x in kept])) - bf) / bf
        low = np.array([x[0] < ROUGH_SPLIT for x in kept])
        err = {"value": float(np.median(rel)), "median": float(np.median(rel)), "p90": float(np.percentile(rel, 90)),
               "max": float(rel.max()), f"median_r<{ROUGH_SPLIT}": float(np.median(rel[low])),
               f"median_r>={ROUGH_SPLIT}": float(np.median(rel[~low]))}
        rows.append(setting("ltc", f"{s}x{s}", {"size": s}, err, secs, "default" if s == ltc.DEFAULT_SIZE else None,
                            family="table size"))
    pareto(rows)
    return {
        "product": "ltc", "env": None,
        "error_metric": "median relative error of the LTC-shaded square lights vs brute force (p90, max listed)",
        "reference": f"brute-force GGX (height-correlated Smith, F = 1) over each light's area, {polygon.PANELS}^2 "
                     f"panels (more below alpha {polygon.PANEL_ALPHA}) x {polygon.ORDER}^2 Gauss-Legendre nodes per "
                     f"triangle; max relative change at "
                     f"2x the panels (every {CHECK_EVERY}rd light): {bf_check:.1e}",
        "reference_check": float(bf_check),
        "lights": f"{len(kept)} square lights ({len(ls) - len(kept)} dropped below {MIN_SHARE} of E): roughness "
                  f"{list(ROUGHNESS[size])} x n.v {list(NOV[size])} x {QUADS[size]} each",
        "time": f"wall seconds of ltc.build(size), best of {reps}",
        "settings": rows,
    }


def measure(envs, labels, size, draw, say):
    """The report's entry (bake.analysis.report.run): the sweep, once (no environment)."""
    return measure_once("ltc", size, say, sweep)
