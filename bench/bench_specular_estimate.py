"""The specular error estimate against the measured error (issue 15): measured / estimated relative
RMSE per level over every environment of tests/products/test_specular_error.py (procedural sky,
sky with a hard sun, each panorama of ../shared/data), 32 chains from a 64 source at draft,
production and --max-error 0.01, against the exact float64 convolution (quality="reference").

    python bench/bench_specular_estimate.py [--name NAME ...] [--ref-cache DIR] [--json OUT] [--before]

Prints the ratio's median, 90th percentile (levels of >= 96 texels) and maximum, how often the
estimate is over 3x the measured error (samples wasted under --max-error), and every level over
the test's bound (1.5x; 2.5x for the 1x1 and 2x2 levels); the same for level 1 alone. The load
average is printed beside the figures (the reference's O(n^2) convolution takes ~2-4 s per
environment). `--before`: the estimate as it was before session 8 (no lights' normaliser term,
normaliser.NORM_TERM; no whole-level replica subset, REPLICA_WHOLE 0), for the before / after
table. `--json` keeps every level's figures and each chain's sha256 of its output arrays, so two
runs can be compared for the bytes the chains wrote.

    python bench/bench_specular_estimate.py --cost [NAME ...] [--reps N]

The cost of the session-8 terms on the production 256 chain (from a 256 working source, as bake
runs it): kernel CPU seconds (prefilter's `kernel_cpu`, which holds the estimate's numpy work) with
and without them, alternated within each repeat, min and median of N, and the CPU seconds spent in
the normaliser term itself (normaliser.LevelNormaliser and SourceGrid, the calling thread's CPU time
around their calls: process time would count the BLAS threads' spinning); BAKE_THREADS as set.
"""

import argparse
import hashlib
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "tests"))
sys.path.insert(0, os.path.join(HERE, ".."))

from bake.products import specular as S  # noqa: E402
from tests.products import test_specular_error as T  # noqa: E402

RUNS = (("draft", {"quality": "draft"}), ("production", {"quality": "production"}),
        ("max_error", {"quality": "production", "max_error": 0.01}))


def measure(names, ref_cache=None):
    rows = []
    for name in names:
        src = T._source(name, 64)
        path = None if ref_cache is None else os.path.join(ref_cache, name.replace("/", "_").replace(":", "_") + ".npz")
        if path and os.path.exists(path):
            z = np.load(path)
            ref = [z[f"l{i}"] for i in range(len(z.files))]
        else:
            ref = [lv.data for lv in S.prefilter(src, 32, quality="reference").levels]
            if path:
                os.makedirs(ref_cache, exist_ok=True)
                np.savez(path, **{f"l{i}": a for i, a in enumerate(ref)})
        for label, kw in RUNS:
            chain = S.prefilter(src, 32, **kw)
            sha = hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in chain.arrays())).hexdigest()
            for lev, lv in enumerate(chain.levels):
                if chain.samples[lev] > 0:
                    rows.append({"name": name, "run": label, "level": lev, "texels": int(lv.data[..., 0].size),
                                 "samples": chain.samples[lev], "estimated": chain.error[lev], "parts": chain.error_parts[lev],
                                 "sha256": sha,
                                 "measured": S.relative_rmse(lv.data, ref[lev], lv.solid_angles())})
        print(f"  {name}", file=sys.stderr, flush=True)
    return rows


def summary(rows, label="all"):
    ratio = np.array([r["measured"] / r["estimated"] if r["estimated"] > 0 else np.inf for r in rows])
    big = np.array([r["texels"] >= T.BOUND_MIN_TEXELS for r in rows])
    over = np.array([r["estimated"] > 3.0 * r["measured"] for r in rows])
    print(f"{label}: {len(rows)} sampled levels: measured / estimated median {np.median(ratio):.2f}, 90th percentile "
          f"{np.percentile(ratio[big], 90):.2f} (>= {T.BOUND_MIN_TEXELS} texels), max {ratio.max():.2f}; estimate "
          f"> 3x measured on {over.sum()} ({100 * over.mean():.1f} %)")
    for r, q, b in zip(rows, ratio, big) if label == "all" else ():
        if q > (T.MEASURED_OVER_ESTIMATE if b else T.TINY_MEASURED_OVER_ESTIMATE):
            print(f"  over the bound: {r['name']} {r['run']} level {r['level']}: measured {100 * r['measured']:.4f} % "
                  f"estimated {100 * r['estimated']:.4f} % ({q:.2f}x) {r['parts']}")


def cost(names, reps):
    import time

    from bake import ingest
    from bake.products.specular import normaliser
    from bake.resample import resample

    spent = [0.0]

    def timed(f):
        def g(*a, **k):
            c = time.thread_time()
            try:
                return f(*a, **k)
            finally:
                spent[0] += time.thread_time() - c
        return g

    normaliser.LevelNormaliser.__init__ = timed(normaliser.LevelNormaliser.__init__)
    normaliser.LevelNormaliser.error = timed(normaliser.LevelNormaliser.error)
    normaliser.SourceGrid.__init__ = timed(normaliser.SourceGrid.__init__)
    for name in names:
        src = resample(ingest.load(os.path.join(T.DATA, name), nonfinite="zero"), "cube", 256)
        cpu = {False: [], True: []}
        term = []
        S.prefilter(src, 256, quality="production")  # warm-up (kernels, tables)
        for rep in range(reps):
            for on in ((False, True) if rep % 2 == 0 else (True, False)):
                normaliser.NORM_TERM = on
                S.REPLICA_WHOLE = 1536 if on else 0
                spent[0] = 0.0
                ch = S.prefilter(src, 256, quality="production")
                cpu[on].append(ch.seconds["kernel_cpu"])
                if on:
                    term.append(spent[0])
                    parts = ch.error_parts
        off, on = np.array(cpu[False]), np.array(cpu[True])
        print(f"{name}: kernel CPU-s without {off.min():.3f} (median {np.median(off):.3f}), with {on.min():.3f} "
              f"(median {np.median(on):.3f}); normaliser term {1e3 * np.median(term):.1f} ms median "
              f"({100 * np.median(term) / off.min():.2f} % of the min); level 1 parts {parts[1]}; load {os.getloadavg()[0]:.1f}",
              flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--name", nargs="*", default=None, help="environments (default: the test's 25)")
    ap.add_argument("--ref-cache", default=None, help="folder keeping the exact references between runs")
    ap.add_argument("--json", default=None, help="write every level's figures here")
    ap.add_argument("--cost", action="store_true", help="the session-8 terms' cost on the production 256 chain")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--before", action="store_true", help="the estimate before session 8 (no normaliser term, no whole-level subset)")
    a = ap.parse_args()
    if a.cost:
        print(f"load average before: {os.getloadavg()[0]:.1f}")
        cost(a.name or ["latlong/quarry_01_1k.hdr", "latlong/empty_warehouse_01_1k.hdr", "latlong/studio_small_09_1k.hdr",
                        "latlong/venice_sunset_1k.hdr"], a.reps)
        return
    if a.before:
        from bake.products.specular import normaliser

        normaliser.NORM_TERM = False
        S.REPLICA_WHOLE = 0
    names = a.name or ["procedural:sky", "sky+sun", *T._panoramas()]
    print(f"load average before: {os.getloadavg()[0]:.1f}")
    rows = measure(names, a.ref_cache)
    summary(rows)
    summary([r for r in rows if r["level"] == 1], "level 1")
    print(f"load average after: {os.getloadavg()[0]:.1f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
