"""Shared pieces of the report: settings records, best-of-N timing, the Pareto front, sizes, and
the one numpy reader of bake's 2-D tables (DFG, LTC) as a shader samples them (`read_bilinear`,
also used by bake.arealights and bake.preview)."""

import time

import numpy as np

# What `--size` means for every sweep. "small" runs in CI (seconds), "full" is the machine's
# quoted figures (minutes). Each product module reads its own entries.
SIZES = ("small", "full")

# Best-of-N wall-clock repeats per timed setting.
REPEATS = {"small": 1, "full": 3}


# A setting is not repeated once its repeats have taken this long (a 20 s setting timed once is
# already far above the noise of a shared machine's scheduling).
REPEAT_BUDGET = 10.0


# Where texel i of an n-texel table axis sits on [0, 1] (read_bilinear's `addressing`):
#   texel_centre  x_i = (i + 0.5) / n   a GPU texture as sampled; bake.products.dfg (texel_centres)
#   node_aligned  x_i = i / (n - 1)     first and last texels on 0 and 1; bake.products.ltc (axes). A
#                                       shader reaches the same texel weights through the published
#                                       uv = x (n - 1) / n + 0.5 / n and texel-centre filtering.
ADDRESSING = ("texel_centre", "node_aligned")


def read_bilinear(table, u, v, addressing="texel_centre"):
    """Bilinear read of a table (rows = v, columns = u, channels last) at the points (u, v) in
    [0, 1] (broadcast against each other), clamp-to-edge, float64: -> broadcast shape + (C,).

    `addressing` (ADDRESSING) says where the texels sit on each axis. Outside the first / last
    texel the edge texel is returned, as a GPU's clamp-to-edge sampler does (a lookup past the
    table's range is how a shader reads it, not an input error)."""
    if addressing not in ADDRESSING:
        raise ValueError(f"addressing {addressing!r} (expected one of {ADDRESSING})")
    t = np.asarray(table, np.float64)
    n_v, n_u = t.shape[:2]

    def taps(x, n):
        x = np.asarray(x, np.float64)
        f = x * n - 0.5 if addressing == "texel_centre" else x * (n - 1)
        f = np.clip(f, 0.0, n - 1.0)
        i0 = np.minimum(np.floor(f).astype(int), n - 1)
        i1 = np.minimum(i0 + 1, n - 1)
        return i0, i1, (f - i0)[..., None]

    u, v = np.broadcast_arrays(np.asarray(u, np.float64), np.asarray(v, np.float64))
    u0, u1, fu = taps(u, n_u)
    v0, v1, fv = taps(v, n_v)
    top = t[v0, u0] * (1 - fu) + t[v0, u1] * fu
    bot = t[v1, u0] * (1 - fu) + t[v1, u1] * fu
    return top * (1 - fv) + bot * fv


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
