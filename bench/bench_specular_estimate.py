"""The specular error estimate against the measured error (issue 15): measured / estimated relative
RMSE per level over every environment of tests/products/test_specular_error.py (procedural sky,
sky with a hard sun, each panorama of ../shared/data), 32 chains from a 64 source at draft,
production and --max-error 0.01, against the exact float64 convolution (quality="reference").

    python bench/bench_specular_estimate.py [--name NAME ...] [--ref-cache DIR] [--json OUT]

Prints the ratio's median, 90th percentile (levels of >= 96 texels) and maximum, how often the
estimate is over 3x the measured error (samples wasted under --max-error), and every level over
the test's bound (1.5x; 2.5x for the 1x1 and 2x2 levels). The load average is printed beside the
figures (the reference's O(n^2) convolution takes ~2-4 s per environment).
"""

import argparse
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
            for lev, lv in enumerate(chain.levels):
                if chain.samples[lev] > 0:
                    rows.append({"name": name, "run": label, "level": lev, "texels": int(lv.data[..., 0].size),
                                 "samples": chain.samples[lev], "estimated": chain.error[lev], "parts": chain.error_parts[lev],
                                 "measured": S.relative_rmse(lv.data, ref[lev], lv.solid_angles())})
        print(f"  {name}", file=sys.stderr, flush=True)
    return rows


def summary(rows):
    ratio = np.array([r["measured"] / r["estimated"] if r["estimated"] > 0 else np.inf for r in rows])
    big = np.array([r["texels"] >= T.BOUND_MIN_TEXELS for r in rows])
    over = np.array([r["estimated"] > 3.0 * r["measured"] for r in rows])
    print(f"{len(rows)} sampled levels: measured / estimated median {np.median(ratio):.2f}, 90th percentile "
          f"{np.percentile(ratio[big], 90):.2f} (>= {T.BOUND_MIN_TEXELS} texels), max {ratio.max():.2f}; estimate "
          f"> 3x measured on {over.sum()} ({100 * over.mean():.1f} %)")
    for r, q, b in zip(rows, ratio, big):
        if q > (T.MEASURED_OVER_ESTIMATE if b else T.TINY_MEASURED_OVER_ESTIMATE):
            print(f"  over the bound: {r['name']} {r['run']} level {r['level']}: measured {100 * r['measured']:.4f} % "
                  f"estimated {100 * r['estimated']:.4f} % ({q:.2f}x) {r['parts']}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--name", nargs="*", default=None, help="environments (default: the test's 25)")
    ap.add_argument("--ref-cache", default=None, help="folder keeping the exact references between runs")
    ap.add_argument("--json", default=None, help="write every level's figures here")
    a = ap.parse_args()
    names = a.name or ["procedural:sky", "sky+sun", *T._panoramas()]
    print(f"load average before: {os.getloadavg()[0]:.1f}")
    rows = measure(names, a.ref_cache)
    summary(rows)
    print(f"load average after: {os.getloadavg()[0]:.1f}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
