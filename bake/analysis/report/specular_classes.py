"""Specular error against time per panorama class (issue 15): sky, sun, interior.

Each class is one environment; on it every method tried for the bright part of the map is run at
a ladder of sample counts (the per-level counts of `level_samples`, S = the ladder's entry, no
preset bound: the points are the methods themselves, without the production guard's re-runs):

  cut          every texel above 16x the mean an exact light, read through the light cut
               (LIGHTS_CAP = 0, LIGHT_CUT_EPS = 1/16, LIGHT_KAPPA = 16): what bake does (chosen)
  cap 64       at most 64 exact lights, the rest left in the sampled map (LIGHTS_CAP = 64): the
               method before issue 15
  cut eps 1/8  the cut with a coarser merge (LIGHT_CUT_EPS = 1/8)
  8x mean      the threshold at 8x the mean luminance (LIGHT_KAPPA = 8), with the cut
  8x mean eps 1/8  both: LIGHT_KAPPA = 8, LIGHT_CUT_EPS = 1/8
  plain IS     importance sampling without filtering and without lights (lod_bias -100,
               lights=False), as bench/bench_specular.py runs it

A method is a set of module constants of bake.products.specular, set for the duration of a
`with method(name):` block and restored after it (the prefilter reads them at call time). Every
light method states all three (LIGHTS_CAP, LIGHT_CUT_EPS, LIGHT_KAPPA), so none follows a change
of the defaults; the chosen one states the defaults (tests/analysis/test_report.py checks it).
Which one is chosen was decided on the production 256 chain (bench/bench_specular.py
--only-classes --class-methods ...; docs/specular.md "Error against time per class").

Error: relative RMSE (solid-angle weighted, `specular.relative_rmse`) of every level against the
exact convolution (quality="reference", float64) of the same working source at the error size,
mean over levels 1.. (level 0 is the mirror copy) and the worst level. Time: the kernel seconds
the prefilter reports (its launches, the lights' split, tree and cuts included; the source
resampling excluded) and the kernels' CPU seconds over all threads, of a TIME_SIZE chain from a
TIME_SIZE working source, best of N.

Classes. An environment's class follows from its bright part, measured on a CLASS_CUBE cube:
the texels above LIGHT_KAPPA (16) x the mean luminance, their share of the power (luminance x
solid angle) and the concentration of that power in one direction, R = |sum w d| / sum w (w the
texel's power, d its direction; 1 for a single source, near 0 for sources all round):

  sky       share < BRIGHT_SHARE: the bright part is a small part of the light
  sun       share >= BRIGHT_SHARE and R >= SUN_CONCENTRATION: one compact bright source
  interior  share >= BRIGHT_SHARE and R < SUN_CONCENTRATION: bright sources in many directions

Both figures hardly depend on the cube size (count does: x4 per doubling); the thresholds sit in
the gaps the panoramas of ../shared/data leave (docs/specular.md, "Error against time per
class"): shares 0-0.016 (kloofendal, spruit, venice, uffizi) against >= 0.20 (st_fagans) for the
rest; R 0.53-0.66 (warehouse, grace, moonless_golf, st_fagans) against >= 0.947 for the rest.
"""

import contextlib
import os

import numpy as np

from bake.products import specular as S
from bake.analysis.report.common import best_of, pareto, setting

CLASSES = ("sky", "sun", "interior")
CLASS_CUBE = 64
BRIGHT_SHARE = 0.1
SUN_CONCENTRATION = 0.8

# sizes: error chain E from a 2E working source; time chain T from a T working source (the
# production 256 chain at full)
ERROR_SIZE = {"small": 16, "full": 64}
TIME_SIZE = {"small": None, "full": 256}  # None: the error chain is timed
LADDER = {"small": (24, 96, 384), "full": (12, 24, 48, 96, 192, 384)}
PLAIN_LADDER = {"small": (96, 384, 1536), "full": (96, 384, 1536, 6144)}
REPS = {"small": 1, "full": 3}

# name -> (what it is, constants of bake.products.specular, prefilter keywords)
METHODS = {
    "cut": ("every bright texel a light, read through the light cut (LIGHTS_CAP 0, eps 1/16, 16x the mean)",
            {"LIGHTS_CAP": 0, "LIGHT_CUT_EPS": 0.0625, "LIGHT_KAPPA": 16.0}, {}),
    "cap 64": ("at most 64 exact lights, the rest in the sampled map (LIGHTS_CAP 64): before issue 15",
               {"LIGHTS_CAP": 64, "LIGHT_CUT_EPS": 0.0625, "LIGHT_KAPPA": 16.0}, {}),
    "cut eps 1/8": ("the light cut with eps 1/8 (LIGHT_CUT_EPS 0.125)",
                    {"LIGHTS_CAP": 0, "LIGHT_CUT_EPS": 0.125, "LIGHT_KAPPA": 16.0}, {}),
    "8x mean": ("the threshold at 8x the mean luminance (LIGHT_KAPPA 8), with the cut",
                {"LIGHTS_CAP": 0, "LIGHT_CUT_EPS": 0.0625, "LIGHT_KAPPA": 8.0}, {}),
    "8x mean eps 1/8": ("the threshold at 8x the mean with the cut at eps 1/8 (LIGHT_KAPPA 8, LIGHT_CUT_EPS 0.125)",
                        {"LIGHTS_CAP": 0, "LIGHT_CUT_EPS": 0.125, "LIGHT_KAPPA": 8.0}, {}),
    "plain IS": ("importance sampling without filtering or lights (lod_bias -100, lights=False)", {},
                 {"lod_bias": -100.0, "lights": False}),
}
CHOSEN = "cut"
BEFORE = "cap 64"

# the environments of each class: procedural (always there), and at full size the panoramas of
# ../shared/data the bench uses, when present (each classified by the rule, like any --env)
PROCEDURAL = {"sky": "procedural:sky:sun=0", "sun": "procedural:sky", "interior": "interior lamps (built here)"}
DATA = os.path.join(os.path.dirname(__file__), "..", "..", "..", "..", "shared", "data", "latlong")
PANORAMAS = ("venice_sunset_1k.hdr", "quarry_01_1k.hdr", "empty_warehouse_01_1k.hdr")
# the interior: a dim sky (as tests/products/test_specular_lights.py `lamps`) with INTERIOR_LAMPS
# lamps on the ceiling (y > 0.2), each one texel of a 128 cube holding LAMP_POWER x the sky's
# power per texel (0.5 .. 1.5 of it, seeded): ~2/3 of the power in the lamps, as in
# empty_warehouse_01_1k (0.6)
INTERIOR_LAMPS = 100
LAMP_POWER = 400.0
INTERIOR_CUBE = 128


@contextlib.contextmanager
def method(name):
    """Set the method's constants of bake.products.specular; restore them on leaving. Yields the
    method's prefilter keywords."""
    _, consts, kw = METHODS[name]
    old = {k: getattr(S, k) for k in consts}
    try:
        for k, v in consts.items():
            setattr(S, k, v)
        yield dict(kw)
    finally:
        for k, v in old.items():
            setattr(S, k, v)


def interior(seed=11):
    """The procedural interior (INTERIOR_LAMPS lamps on the ceiling of a dim sky), a cube."""
    from bake.envmap import EnvMap

    n = INTERIOR_CUBE
    d = S.texel_directions("cube", n, n, np.arange(6 * n * n)).astype(np.float64)
    base = 0.2 + 0.8 * np.clip(d[:, 1:2], 0.0, 1.0) * np.array([0.5, 0.7, 1.0]) + 0.1
    rng = np.random.default_rng(seed)
    ceiling = np.flatnonzero(d[:, 1] > 0.2)
    at = rng.choice(ceiling, size=INTERIOR_LAMPS, replace=False)
    base[at] = LAMP_POWER * rng.uniform(0.5, 1.5, size=(INTERIOR_LAMPS, 1)) * np.array([1.0, 0.85, 0.6])
    env = EnvMap("cube", base.reshape(6, n, n, 3).astype(np.float32))
    env.meta["source"] = PROCEDURAL["interior"]
    return env


def bright_part(env, size=CLASS_CUBE):
    """{count, share, concentration} of the texels above LIGHT_KAPPA x the mean luminance of
    `env` resampled to a `size` cube (see the module's docstring)."""
    from bake.resample import resample

    c = env if env.layout == "cube" and env.width == size else resample(env, "cube", size)
    lum = (c.data.astype(np.float64) @ c.luma()).reshape(-1)
    w = lum * c.solid_angles().reshape(-1).astype(np.float64)
    total = float(w.sum())
    mean = total / float(c.solid_angles().sum())
    idx = np.flatnonzero(lum > S.LIGHT_KAPPA * mean) if total > 0 else np.zeros(0, np.int64)
    if idx.size == 0:
        return {"count": 0, "share": 0.0, "concentration": 0.0}
    d = S.texel_directions("cube", c.height, c.width, idx).astype(np.float64)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    wb = w[idx]
    return {"count": int(idx.size), "share": float(wb.sum() / total),
            "concentration": float(np.linalg.norm((d * wb[:, None]).sum(axis=0)) / wb.sum())}


def classify(env):
    """(class name, its bright_part figures)."""
    b = bright_part(env)
    if b["share"] < BRIGHT_SHARE:
        return "sky", b
    return ("sun" if b["concentration"] >= SUN_CONCENTRATION else "interior"), b


RULE = (f"texels above {S.LIGHT_KAPPA:g}x the mean luminance of a {CLASS_CUBE} cube: share of the power < "
        f"{BRIGHT_SHARE:g} -> sky; else their power's concentration R = |sum w d| / sum w >= {SUN_CONCENTRATION:g} "
        f"-> sun (one compact source), < {SUN_CONCENTRATION:g} -> interior (sources in many directions)")


def environments(envs, labels, size):
    """[(class, label, env, bright figures, where it came from)] -- one per class -- and every
    environment's classification [{env, class, origin, figures}]. Real panoramas before
    procedural ones: the --env files first (the first of each class), then at full size the
    bench's panoramas in ../shared/data, then procedural --env inputs, then the built-in
    procedural ones for a class still empty; each is classified by the rule, so one that lands
    in another class than its name says is shown where it lands."""
    from bake.ingest import load

    seen, table = {}, []

    def offer(label, env, origin):
        cls, b = classify(env)
        table.append({"env": label, "class": cls, "origin": origin, **b})
        if cls not in seen:
            seen[cls] = (cls, label, env, b, origin)

    given = list(zip(envs, labels))
    procedural = lambda label: str(label).startswith("procedural:")  # noqa: E731
    for env, label in given:
        if not procedural(label):
            offer(label, env, "--env")
    if size == "full" and os.path.isdir(DATA):
        for name in PANORAMAS:
            p = os.path.join(DATA, name)
            if os.path.exists(p):
                offer(name, load(p), "../shared/data")
    for env, label in given:
        if procedural(label):
            offer(label, env, "--env")
    for cls in CLASSES:
        if cls not in seen:
            spec = PROCEDURAL[cls]
            env = interior() if cls == "interior" else load(spec, size=512)
            offer(spec, env, "procedural")
    return [seen[c] for c in CLASSES if c in seen], table


def sweep_class(cls, label, env, size, say):
    """One class: every method x samples -> record. At --size small the error chain is also the
    timed one (one call per point); at full the timed chain is TIME_SIZE from a TIME_SIZE source."""
    from bake.resample import resample

    E, T, reps = ERROR_SIZE[size], TIME_SIZE[size], REPS[size]
    src_e = resample(env, "cube", 2 * E)
    src_t = src_e if T is None else resample(env, "cube", T)
    ref = S.prefilter(src_e, E, quality="reference", source_size=2 * E)
    omega = [lev.solid_angles() for lev in ref.levels]
    lights, rows = {}, []
    for name in METHODS:
        ladder = PLAIN_LADDER[size] if name == "plain IS" else LADDER[size]
        say(f"specular classes: {cls} ({label}), {name}")
        for n in ladder:
            with method(name) as kw:
                timed = {}

                def once(src, size_, source):
                    ch = S.prefilter(src, size_, samples=n, source_size=source, **kw)
                    if not timed or ch.seconds["kernel_cpu"] < timed["cpu"]:
                        timed.update(kernel=ch.seconds["kernel"], cpu=ch.seconds["kernel_cpu"])
                    return ch

                if T is None:
                    wall, chain = best_of(lambda: once(src_e, E, 2 * E), reps)
                else:
                    chain = S.prefilter(src_e, E, samples=n, source_size=2 * E, **kw)
                    wall, _ = best_of(lambda: once(src_t, T, T), reps)
                if name not in lights and kw.get("lights", True):
                    lights[name] = [len(S.split_lights(src_e, max_lights=S.LIGHTS_CAP)[1]),
                                    len(S.split_lights(src_t, max_lights=S.LIGHTS_CAP)[1])]
            per = [S.relative_rmse(a.data, b.data, w) for a, b, w in zip(chain.levels, ref.levels, omega)]
            err = {"value": float(np.mean(per[1:])), "max": float(max(per[1:])), "per_mip": [float(x) for x in per]}
            preset = {S.QUALITY["draft"]: "draft", S.QUALITY["production"]: "production"}.get(n) \
                if name == CHOSEN else None
            # "seconds" (the plotted time, the Pareto front's) is the kernel CPU seconds: on a
            # shared machine the load-robust figure; the kernel's wall seconds beside it
            rows.append(setting("specular", f"{name} S={n}", {"method": name, "samples": n}, err,
                                float(timed["cpu"]), preset, family=name, kernel_wall=float(timed["kernel"]),
                                call_wall=float(wall), chosen=name == CHOSEN))
    pareto(rows)
    chosen = {s["params"]["samples"]: s["error"]["per_mip"] for s in rows if s["chosen"]}
    for s in rows:  # the same chain as the chosen method's at this count (to the last bit of every error)
        s["same_as_chosen"] = not s["chosen"] and chosen.get(s["params"]["samples"]) == s["error"]["per_mip"]
    return {"class": cls, "env": label, "settings": rows, "lights": lights,
            "levels": len(ref.levels), "roughness": [float(r) for r in ref.roughness]}


def beaten_by(settings, target, error_tol, time_tol):
    """The settings that beat `target` by more than the tolerances in both error and time
    (error < target's / error_tol and seconds < target's / time_tol): none = on or near the front."""
    e, t = target["error"]["value"], target["seconds"]
    return [s for s in settings if s is not target and s["error"]["value"] < e / error_tol and s["seconds"] < t / time_tol]


def _timed(size):
    E, T = ERROR_SIZE[size], TIME_SIZE[size]
    return (f"the {E} chain from a {2 * E} working source itself" if T is None else f"a {T} chain from a {T} working source")


def measure(envs, labels, size, draw, say):
    """The report's section: {record}, {figure name: PNG}."""
    picked, table = environments(envs, labels, size)
    classes, figures = [], {}
    for cls, label, env, b, origin in picked:
        rec = sweep_class(cls, label, env, size, say)
        rec.update(bright=b, origin=origin, figure=f"specular_class_{cls}.png" if draw else None)
        classes.append(rec)
        if draw:
            from bake.analysis.report import plots

            figures[rec["figure"]] = plots.error_vs_time(
                {"settings": rec["settings"], "error_metric": "mean rel. RMSE over levels 1.. vs exact"},
                f"specular, {cls}: {label.split('/')[-1]} (--size {size}); {CHOSEN} = chosen",
                xlabel=f"kernel CPU seconds, {_timed(size)} (best of {REPS[size]})", lines="samples",
                chosen=CHOSEN)
    E, T = ERROR_SIZE[size], TIME_SIZE[size]
    return {
        "available": True, "rule": RULE, "classified": table,
        "methods": {k: v[0] for k, v in METHODS.items()}, "chosen": CHOSEN, "before": BEFORE,
        "error_metric": f"mean over levels 1.. of the solid-angle-weighted relative RMSE of a {E} chain from a {2 * E} "
                        f"working source vs the exact convolution (quality='reference', float64) of that source",
        "time": f"kernel CPU seconds (all threads) prefilter() reports, the lights' split, tree and cuts included, of "
                f"{_timed(size)}, best of {REPS[size]} (the plotted time and the Pareto front's: load-robust on a shared "
                f"machine); the kernel's wall seconds beside",
        "error_size": E, "time_size": T, "classes": classes,
    }, figures


def markdown(sec):
    if not sec.get("available"):
        return [f"Not in this report: {sec.get('reason')}.", ""]
    from bake.analysis.report.common import fmt_number as _fmt

    out = [f"- error: {sec['error_metric']}", f"- time: {sec['time']}", f"- class rule: {sec['rule']}",
           "- points: explicit sample counts S (per level S * 2^(8 r - 2)), without the production preset's bound "
           "(its re-runs of a level estimated over 1 %: bench/bench_specular.py's per-class section runs the preset)",
           "- methods: " + "; ".join(f"**{k}**{' (chosen)' if k == sec['chosen'] else ''}: {v}"
                                     for k, v in sec["methods"].items()), "",
           "| environment | origin | bright texels | power share | concentration R | class |",
           "|---|---|---:|---:|---:|---|"]
    for c in sec["classified"]:
        out.append(f"| {c['env']} | {c['origin']} | {c['count']} | {c['share']:.3f} | {c['concentration']:.3f} | "
                   f"{c['class']} |")
    out.append("")
    for rec in sec["classes"]:
        out += [f"### {rec['class']}: {rec['env']}", "",
                "Exact lights per method (error source, timed source): " + ", ".join(
                    f"{k} {v[0]}, {v[1]}" for k, v in rec["lights"].items()), "",
                f"| method | S | mean error | worst level | kernel CPU s | kernel wall s | Pareto | = {sec['chosen']} |",
                "|---|---:|---:|---:|---:|---:|:-:|:-:|"]
        for s in rec["settings"]:
            name = f"**{s['params']['method']}**" if s.get("chosen") else s["params"]["method"]
            out.append(f"| {name} | {s['params']['samples']} | {_fmt(s['error']['value'])} | {_fmt(s['error']['max'])} | "
                       f"{s['seconds']:.3g} | {s['kernel_wall']:.3g} | {'yes' if s.get('pareto') else ''} | "
                       f"{'same' if s.get('same_as_chosen') else ''} |")
        out += ["", f"\"same\": the same chain as {sec['chosen']}'s at that S (every level's error equal to the last "
                "bit): its time differs by noise only.", ""]
        out += [f"![{rec['figure']}]({rec['figure']})", ""] if rec.get("figure") else []
    return out


def docs(sec):
    """docs/report.md's section: the rule, the classification and per class one table of methods
    x samples (error % / CPU s; bold: on the Pareto front)."""
    if not sec.get("available"):
        return [f"Not in this report: {sec.get('reason')}.", ""]
    out = [f"Error: {sec['error_metric']}. Time: {sec['time']}.", "", f"Classes: {sec['rule']}.", "",
           "| environment | bright texels | power share | R | class |", "|---|---:|---:|---:|---|"]
    out += [f"| {c['env']} | {c['count']} | {c['share']:.3f} | {c['concentration']:.3f} | {c['class']} |"
            for c in sec["classified"]]
    for rec in sec["classes"]:
        ss = sorted({s["params"]["samples"] for s in rec["settings"]})
        out += ["", f"**{rec['class']}: {rec['env']}** (mean error % / kernel CPU s; exact lights in the error / timed "
                    "source: " + ", ".join(f"{k} {v[0]} / {v[1]}" for k, v in rec["lights"].items()) + ")", "",
                "| method | " + " | ".join(f"S {n}" for n in ss) + " |", "|---|" + "---:|" * len(ss)]
        for name in sec["methods"]:
            row = {s["params"]["samples"]: s for s in rec["settings"] if s["params"]["method"] == name}
            cells = []
            for n in ss:
                s = row.get(n)
                b = "**" if s and s.get("pareto") else ""
                cells.append(f"{b}{100 * s['error']['value']:.3g} / {s['seconds']:.2g}{b}" if s else "")
            out.append(f"| {name}{' (chosen)' if name == sec['chosen'] else ''} | " + " | ".join(cells) + " |")
    return out + [""]
