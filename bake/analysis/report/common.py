"""Shared pieces of the report: settings records, best-of-N timing, the Pareto front, sizes."""

import time

# What `--size` means for every sweep. "small" runs in CI (seconds), "full" is the machine's
# quoted figures (minutes). Each product module reads its own entries.
SIZES = ("small", "full")

# Best-of-N wall-clock repeats per timed setting.
REPEATS = {"small": 1, "full": 3}


# A setting is not repeated once its repeats have taken this long (a 20 s setting timed once is
# already far above the noise of a shared machine's scheduling).
REPEAT_BUDGET = 10.0


def best_of(fn, repeats):
    """(best wall seconds over up to `repeats` calls of fn(), the last call's result); stops
    repeating after REPEAT_BUDGET seconds."""
    best, out, spent = None, None, 0.0
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        out = fn()
        dt = time.perf_counter() - t0
        best = dt if best is None or dt < best else best
        spent += dt
        if spent > REPEAT_BUDGET:
            break
    return best, out


def setting(product, sid, params, error, seconds, preset=None, **extra):
    """One point of a sweep. `error` is a dict whose "value" is the product's headline metric."""
    rec = {"product": product, "id": sid, "params": params, "preset": preset, "error": error,
           "seconds": float(seconds)}
    rec.update(extra)
    return rec


def pareto(settings):
    """Mark `pareto: True` on every setting no other setting beats in both time and error
    (strictly in one, at least as good in the other). Settings with error 0 (the reference
    itself) are left out: they are what the others are measured against."""
    pts = [s for s in settings if s["error"]["value"] > 0]
    for s in settings:
        s["pareto"] = False
    for s in pts:
        e, t = s["error"]["value"], s["seconds"]
        s["pareto"] = not any((o["error"]["value"] <= e and o["seconds"] <= t) and
                              (o["error"]["value"] < e or o["seconds"] < t) for o in pts if o is not s)
    return settings


def front(settings):
    """The Pareto settings ordered by time."""
    return sorted((s for s in settings if s.get("pareto")), key=lambda s: s["seconds"])


def measure_each(name, envs, labels, size, draw, say, sweep, panels):
    """A per-environment product's report entry: `sweep(env, label, size) -> (record, panel data)`
    on every environment, each record naming its error-vs-time figure and its panels figure,
    `panels(record, panel data, label) -> PNG bytes` drawn when `draw`. [(record, figures)]."""
    out = []
    for i, (env, label) in enumerate(zip(envs, labels)):
        tag = "" if len(envs) == 1 else f"_{i}"
        say(f"{name}: {label}")
        rec, pan = sweep(env, label, size)
        rec["figures"] = [f"{name}_error_time{tag}.png", f"{name}_panels{tag}.png"]
        out.append((rec, {rec["figures"][1]: panels(rec, pan, label)} if draw else {}))
    return out


def measure_once(name, size, say, sweep):
    """An environment-free product's report entry: `sweep(size)` once, naming its figure."""
    say(name)
    rec = sweep(size)
    rec["figures"] = [f"{name}_error_time.png"]
    return [(rec, {})]


def timed_bake(build, s, env, reps):
    """`build.bake(s, env)` timed best of `reps` -> (best wall seconds, the result of that fastest
    call): its stage seconds are the ones the best time is made of (the arrays are the same for
    every call: the scene products' bakes are deterministic)."""
    best = {}

    def once():
        t0 = time.perf_counter()
        out = build.bake(s, env)
        dt = time.perf_counter() - t0
        if not best or dt < best["dt"]:
            best.update(dt=dt, baked=out)
        return out

    secs, _ = best_of(once, reps)
    return secs, best["baked"]


def fmt_number(x, digits=3):
    """A number for the report's tables: 3 significant digits, exponent form outside [1e-2, 1e4)."""
    if x is None:
        return "-"
    if isinstance(x, float):
        if x == 0.0:
            return "0"
        if abs(x) >= 1e-2 and abs(x) < 1e4:
            return f"{x:.{digits}g}"
        return f"{x:.{digits - 1}e}"
    return str(x)
