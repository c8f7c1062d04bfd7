"""Per-region sample counts (--regions face) against one count per level (--regions level) under
--max-error, side by side: total samples of the final chain, kernel CPU seconds (all passes:
pilot, replicas, probes, re-runs; best of --reps) and the measured error per level against the
exact convolution (quality="reference"); then the same at a --time-size chain (estimated error
only). "work" is the texel-samples of every launch (each pass's texels x its samples + lights;
the spot check's exact convolution counts its source texels), "re-runs" the launch batches after
the pilot.

    python bench/bench_specular_regions.py [--size 64] [--source 128] [--targets 0.01 0.005 0.0025]
                                           [--panorama NAME ...] [--layout cube] [--reps 2]

Panoramas: procedural:sky (a sky), sky+sun (tests' procedural sky with a 1e5 sun), quarry_01_1k
(a hard sun), empty_warehouse_01_1k (a lamp-lit interior), from ../shared/data/latlong.
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))

from bake import ingest, layouts, runtime  # noqa: E402
from bake.products import specular as S  # noqa: E402
from bake.products.specular import regions as R  # noqa: E402
from bake.resample import resample  # noqa: E402

DATA = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "latlong")


def source(name, layout, size):
    if name == "procedural:sky":
        return resample(ingest.load("procedural:sky:size=512"), layout, size)
    if name == "sky+sun":
        from tests.products.test_specular import sky_sun

        return sky_sun(size, sun=1.0e5, layout=layout)
    return resample(ingest.load(os.path.join(DATA, name), nonfinite="zero"), layout, size)


def total_samples(chain):
    """sum over sampled levels of texels x samples per texel (per region where split)."""
    lay = layouts.get(chain.layout)
    tot = 0
    for lev, (x, n) in enumerate(zip(chain.levels, chain.samples)):
        if n <= 0:
            continue
        h, w = x.height, x.width
        if chain.region_samples and lev in chain.region_samples:
            t = R.region_texels(h, w, lay.faces, R.region_grid(chain.layout, h, w))
            tot += int(np.sum(t * np.asarray(chain.region_samples[lev])))
        else:
            tot += lay.faces * h * w * n
    return tot


WORK = []  # per launch batch: (a prefilter run?, texel-samples of its launches: passes, re-runs, spot checks)
_launch_many = runtime.launch_many


def _counting(launches, threads=None, **k):
    WORK.append((len(launches) >= 3, sum(n * c for _, n, _, c in launches)))  # run() batches: level + replica + probe
    return _launch_many(launches, threads=threads, **k)


runtime.launch_many = _counting


def chain(src, size, a, target, mode):
    """The best-of-reps kernel CPU-s, and the last chain with its runs and work."""
    best = None
    for _ in range(a.reps):
        WORK.clear()
        ch = S.prefilter(src, size, layout=a.layout, lobe=a.lobe, max_error=target, regions=mode)
        best = ch.seconds["kernel_cpu"] if best is None else min(best, ch.seconds["kernel_cpu"])
    return ch, best, sum(r for r, _ in WORK) - 1, sum(w for _, w in WORK)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=64)
    ap.add_argument("--source", type=int, default=128)
    ap.add_argument("--targets", type=float, nargs="+", default=[0.01, 0.005, 0.0025])
    ap.add_argument("--panorama", nargs="+", default=["procedural:sky", "sky+sun", "quarry_01_1k.hdr",
                                                       "empty_warehouse_01_1k.hdr"])
    ap.add_argument("--layout", default="cube")
    ap.add_argument("--lobe", default="ggx")
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--time-size", type=int, default=256, help="the chain timed without a reference (0: none)")
    a = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f}; {a.layout} {a.lobe} {a.size} chain from a "
          f"{a.source} source, production preset, --max-error sweep", flush=True)
    S.prefilter(source("sky+sun", a.layout, 16), 8, layout=a.layout, lobe=a.lobe, max_error=0.01, regions="face")  # warm
    print("| panorama | target | mode | samples (M) | work (M) | re-runs | kernel CPU-s | measured max / mean per level | estimated max |")
    print("|---|---:|---|---:|---:|---:|---:|---|---:|")
    for name in a.panorama:
        src = source(name, a.layout, a.source)
        exact = S.prefilter(src, a.size, layout=a.layout, lobe=a.lobe, quality="reference")
        for target in a.targets:
            for mode in ("level", "face"):
                ch, best, reruns, work = chain(src, a.size, a, target, mode)
                meas = [S.relative_rmse(x.data, y.data, x.solid_angles())
                        for x, y, n in zip(ch.levels, exact.levels, ch.samples) if n > 0]
                print(f"| {name} | {100 * target:.2f} % | {mode} | {total_samples(ch) / 1e6:.2f} | {work / 1e6:.1f} | {reruns} | "
                      f"{best:.3f} | {100 * max(meas):.3f} / {100 * np.mean(meas):.3f} % | {100 * max(ch.error):.3f} % |", flush=True)
    if a.time_size:
        print(f"\n{a.time_size} chain from a {a.time_size} source (no reference: estimated error only); load average "
              f"{os.getloadavg()[0]:.2f}")
        print("| panorama | target | mode | samples (M) | work (M) | re-runs | kernel CPU-s | estimated max / mean per level |")
        print("|---|---:|---|---:|---:|---:|---:|---|")
        for name in a.panorama:
            src = source(name, a.layout, a.time_size)
            for target in a.targets:
                for mode in ("level", "face"):
                    ch, best, reruns, work = chain(src, a.time_size, a, target, mode)
                    est = [e for e, n in zip(ch.error, ch.samples) if n > 0]
                    print(f"| {name} | {100 * target:.2f} % | {mode} | {total_samples(ch) / 1e6:.2f} | {work / 1e6:.1f} | "
                          f"{reruns} | {best:.3f} | {100 * max(est):.3f} / {100 * np.mean(est):.3f} % |", flush=True)
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
