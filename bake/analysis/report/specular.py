"""Specular sweep: samples per texel, source resolution and plain importance sampling against
the exact convolution (bake.products.specular, quality="reference").

Error of a setting: relative RMSE (solid-angle weighted, `specular.relative_rmse`) of each mip
against the exact convolution of the same environment from the finest working source, at the
error size (`ERROR_SIZE`; the exact reference is O(texels^2)); the headline is the mean over mips
1.. (mip 0 is the mirror copy; its error is listed per mip too). Time: wall seconds of the whole
`prefilter` call (resampling of the working source included) at `TIME_SIZE`, best of N, warm kernel
cache. "plain" is importance sampling without filtering (every sample reads mip 0: lod_bias=-100)
and without the bright-texel lights, as bench/bench_specular.py measures it.
"""

import numpy as np

from bake.products import specular as S
from bake.analysis.report.common import REPEATS, best_of, measure_each, pareto, setting

ERROR_SIZE = {"small": 16, "full": 32}
TIME_SIZE = {"small": 16, "full": 128}
LADDER = {"small": (8, 24, 96, 384), "full": (8, 16, 24, 48, 96, 192, 384, 768)}
PLAIN_LADDER = {"small": (24, 96, 384), "full": (96, 384, 1536, 6144)}
PLAIN = dict(lod_bias=-100.0, lights=False)  # lod clamped to 0: plain importance sampling
PANEL_LEVEL = 1  # mip shown in the image panels (the narrowest filtered lobe: where noise shows)


def _presets_of(samples, scale, kw):
    if kw or scale != 2:
        return None
    for name, n in S.QUALITY.items():
        if n == samples:
            return name
    return None


def sweep(env, label, size="small"):
    """-> (product record, panel arrays)."""
    from bake.resample import resample

    E, T = ERROR_SIZE[size], TIME_SIZE[size]
    reps = REPEATS[size]
    # the working sources, resampled once: 2x (prefilter's default when the input has the detail) and 1x
    src = {(E, 2): resample(env, "cube", 2 * E), (E, 1): resample(env, "cube", E)}
    src[(T, 2)] = src[(E, 2)] if T == E else resample(env, "cube", 2 * T)
    src[(T, 1)] = src[(E, 1)] if T == E else resample(env, "cube", T)
    t_ref, ref = best_of(lambda: S.prefilter(src[(E, 2)], E, quality="reference", source_size=2 * E), reps)
    omega = [lev.solid_angles() for lev in ref.levels]
    panels = {"reference": ref.levels[PANEL_LEVEL].data}

    def errors(chain):
        per = [S.relative_rmse(a.data, b.data, w) for a, b, w in zip(chain.levels, ref.levels, omega)]
        return {"value": float(np.mean(per[1:])), "max": float(max(per[1:])), "per_mip": [float(x) for x in per]}

    rows = []

    def run(method, samples, scale, kw):
        chain = S.prefilter(src[(E, scale)], E, samples=samples, source_size=scale * E, **kw)
        err = errors(chain)
        secs, timed = best_of(lambda: S.prefilter(src[(T, scale)], T, samples=samples, source_size=scale * T, **kw), reps)
        preset = _presets_of(samples, scale, kw)
        if preset in ("draft", "production"):
            panels[preset] = chain.levels[PANEL_LEVEL].data
        rows.append(setting("specular", f"{method} S={samples} src={scale}x", {
            "method": method, "samples": samples, "source_scale": scale, "source_size_error": scale * E,
            "source_size_time": scale * T, "samples_per_level": chain.samples}, err, secs, preset,
            kernel_seconds=float(timed.seconds["kernel"]), family=f"{method} (source {scale}x)"))

    for n in LADDER[size]:
        run("filtered", n, 2, {})
    for n in (S.QUALITY["draft"], S.QUALITY["production"]):
        run("filtered", n, 1, {})
    for n in PLAIN_LADDER[size]:
        run("plain", n, 2, PLAIN)
    rows.append(setting("specular", "reference (exact)", {"method": "exact", "source_scale": 2, "size": E,
                        "source_size_error": 2 * E}, {"value": 0.0, "max": 0.0, "per_mip": [0.0] * len(ref.levels)},
                        t_ref, "reference", timed_at_error_size=True, family="exact"))
    pareto(rows)
    return {
        "product": "specular", "env": label,
        "error_metric": "mean over mips 1.. of the solid-angle-weighted relative RMSE vs the exact convolution",
        "reference": f"quality='reference' (exact convolution, float64) of the {2 * E} working source, {E} chain",
        "time": f"wall seconds of prefilter() for a {T} cube chain from a {2 * T} (or {T}) working source, best of {reps}"
                + ("; the reference row is timed at the error size" if T != E else ""),
        "error_size": E, "time_size": T, "settings": rows,
    }, panels


def _panels(rec, pan, label):
    from bake.analysis.report import plots
    from bake.layouts.cube import pack

    rows = [(f"{p} (S={S.QUALITY[p]})", pack(pan["reference"], "hcross"), pack(pan[p], "hcross"))
            for p in ("draft", "production")]
    return plots.panels(rows, f"specular, {label}: mip {PANEL_LEVEL} of the {rec['error_size']} chain (horizontal cross)")


def measure(envs, labels, size, draw, say):
    """The report's entry (bake.analysis.report.run): this sweep on every environment."""
    return measure_each("specular", envs, labels, size, draw, say, sweep, _panels)
