"""Irradiance sweep: SH order 1-4 x deringing window, ambient cube, sky/ground, AHD, HL2,
H-basis 4/6, spherical Gaussians and exact irradiance maps, against the exact irradiance.

Error of a setting: bake.products.irradiance.report() of the fitted basis on the module's own
evaluation normals (cube texel centres, EVAL_FACE per side; hemispherical bases over their
surface hemisphere only) against the exact convolution of every source texel: relative RMSE
(solid-angle weighted, headline), max error relative to the peak, and the most negative E
relative to the peak (ringing). Time: the basis's fit as the module times it (`Fitted.seconds`:
the SH projection at that order included; the exact irradiance on the evaluation grid that
ambient cube / sky-ground / AHD / H-basis fit against is *not* included, see the "exact" time),
best of N, each repeat on a fresh context.
"""

import numpy as np

from bake.products import irradiance as I
from bake.analysis.report.common import REPEATS, best_of, measure_each, pareto, setting

# The environment the bases are fitted to: "full" uses the input as read; "small" a lat-long
# resampled to this width, so that every exact convolution is fast.
SMALL_WIDTH = 256
SG_LOBES = (6, 12, 24)
MAP_SIZES = {"small": (4, 8), "full": (4, 8, 16)}
PANEL_SHAPE = (64, 128)  # lat-long image panels
PANEL_BASES = ("sh2", "ambient_cube")
DEFAULT = ("sh2", "none")  # what `bake irradiance` and a run config bake when nothing is asked for


def _settings(size):
    out = []
    for order in (1, 2, 3, 4):
        for win in I.WINDOWS:
            out.append((f"sh{order}", win, {"basis": f"sh{order}", "order": order, "window": win}))
    for b in ("ambient_cube", "hemisphere", "ahd", "hl2", "hbasis4", "hbasis6"):
        out.append((b, "none", {"basis": b}))
    for k in SG_LOBES:
        out.append((f"sg{k}", "none", {"basis": f"sg{k}", "lobes": k}))
    for s in MAP_SIZES[size]:
        out.append(("cube", "none", {"basis": "cube", "map_size": s}))
    return out


def sweep(env, label, size="small"):
    """-> (product record, panel arrays)."""
    if size == "small":
        from bake.resample import resample

        env = resample(env, "latlong", SMALL_WIDTH)
    reps = REPEATS[size]
    master = I.Context(env, I.Settings())
    t_exact, _ = best_of(lambda: I.exact_irradiance(env, I.eval_grid()[0]), reps)
    master.exact()
    rows = []
    fitted = {}
    for name, win, params in _settings(size):
        st = I.Settings(window=win, size=params.get("map_size", 32))

        def fit_once():
            res, _ = I.bake(env, [name], st)
            return res[name]

        fit = fit_once()
        secs = fit.seconds  # the fit's own time (bake.products.irradiance), best of reps
        for _ in range(reps - 1):
            secs = min(secs, fit_once().seconds)
        row = I.report(master, {name: fit})[1]
        sid = name if not name.startswith("sh") else f"{name} {win}"
        if name == "cube":
            sid = f"cube map {params['map_size']}"
        preset = "default" if (name, win) == DEFAULT else None
        err = {"value": row["rel_rmse"], "rel_max": row["rel_max"], "min_over_max": row["min_over_max"],
               "domain": row["domain"]}
        fam = (f"SH, window {win}" if name.startswith("sh") else "SG" if name.startswith("sg")
               else "exact map" if name == "cube" else "fixed bases")
        rows.append(setting("irradiance", sid, params, err, secs, preset, family=fam))
        if name in PANEL_BASES and win == "none":
            fitted[name] = fit
    pareto(rows)
    from bake.resample import directions

    h, w = PANEL_SHAPE
    d = directions("latlong", h, w).reshape(-1, 3).astype(np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    panels = {"reference": master.exact_at(d).reshape(h, w, 3)}
    for name, fit in fitted.items():
        panels[name] = np.asarray(fit.evaluate(d), np.float64).reshape(h, w, 3)
    return {
        "product": "irradiance", "env": label,
        "error_metric": "relative RMSE (solid-angle weighted) of E over the evaluation normals vs the exact irradiance",
        "reference": f"exact cosine convolution of every texel of the {env.layout} {env.width}x{env.height} source "
                     f"({I.EVAL_FACE}x{I.EVAL_FACE} per cube face normals)",
        "time": f"fit seconds as bake.products.irradiance times them, best of {reps}; the exact grid irradiance "
                "(used by grid-fitted bases; exact_seconds) is not included",
        "exact_seconds": float(t_exact), "settings": rows,
    }, panels


def _panels(rec, pan, label):
    from bake.analysis.report import plots

    return plots.panels([(b, pan["reference"], pan[b]) for b in PANEL_BASES], f"irradiance, {label} (lat-long)")


def measure(envs, labels, size, draw, say):
    """The report's entry (bake.analysis.report.run): this sweep on every environment."""
    return measure_each("irradiance", envs, labels, size, draw, say, sweep, _panels)
