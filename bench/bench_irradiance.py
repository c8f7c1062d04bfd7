"""SH projection throughput: warp kernels vs vectorised numpy, one run, same 2048x1024 lat-long.

    /work/venv/bin/python bench/bench_irradiance.py [--width 2048] [--repeat 7]

Rows: warp sh2 / sh4 on the lat-long path (per-row azimuthal Fourier sums, kernels/sh.py
`make_project_latlong`: what `sh_project` runs for a lat-long map), the same on one thread, the
direction-table path every other layout takes (sh2: float32 fast kernel, sh4: generic float64
kernel) run on this lat-long for comparison, numpy sh2 with the basis-times-solid-angle matrix
precomputed (one BLAS product per call; the fair best case for numpy), numpy sh2 evaluating the
basis each call. Throughput = texels / median wall time, including the host-side work of each
call (array wrapping, the float64 row sums). Direction and Fourier tables are built once per
(layout, size, frame) and cached. Target (issue 5): >= 150 Mtexel/s for sh2 on 2 cores;
warp-cpu-notes.md measured 174.
"""

import argparse
import statistics
import time

import numpy as np

from bake import runtime
from bake.envmap import EnvMap
from bake.products import irradiance as P


def timed(fn, repeat):
    fn()  # warm-up: compile / load kernels, fill caches
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), min(ts)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=2048)
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    w, h = args.width, args.width // 2
    n = w * h
    rng = np.random.default_rng(0)
    env = EnvMap("latlong", (rng.random((1, h, w, 3)) ** 3 * 10).astype(np.float32))
    dirs, omega = P.texel_tables(env)
    d = dirs.reshape(-1, 3).astype(np.float64)
    o = omega.reshape(-1).astype(np.float64)
    Yw = (P.sh_basis(d, 2) * o[:, None]).astype(np.float32)  # precomputed basis * solid angle
    flat = env.data.reshape(-1, 3)

    rows = []
    threads = runtime.thread_count()
    for order in (2, 4):
        rows.append((f"warp sh{order} lat-long path", threads, *timed(lambda: P.sh_project(env, order), args.repeat)))
        rows.append((f"warp sh{order} lat-long path", 1, *timed(lambda: _one_thread(lambda: P.sh_project(env, order)), args.repeat)))
    rows.append(("warp sh2 texel-table path", threads, *timed(lambda: P.project_texels(env, "sh", 2), args.repeat)))
    rows.append(("warp sh4 texel-table path", threads, *timed(lambda: P.project_texels(env, "sh", 4), args.repeat)))
    rows.append(("numpy sh2, basis precomputed", 1, *timed(lambda: Yw.T @ flat, args.repeat)))
    rows.append(("numpy sh2, basis per call", 1, *timed(lambda: (P.sh_basis(d, 2) * o[:, None]).T @ flat, args.repeat)))

    ref = (P.sh_basis(d, 2) * o[:, None]).T @ flat.astype(np.float64)
    print(f"SH projection of a {w}x{h} lat-long ({n / 1e6:.2f} Mtexel), median of {args.repeat}")
    print(f"{'method':<32}{'threads':>8}{'median ms':>11}{'Mtexel/s':>10}{'best':>8}")
    for name, th, med, best in rows:
        print(f"{name:<32}{th:>8}{1000 * med:>11.1f}{n / med / 1e6:>10.1f}{n / best / 1e6:>8.1f}")
    for name, got in [("lat-long path", P.sh_project(env, 2)), ("texel-table path", P.project_texels(env, "sh", 2))]:
        err = np.abs(got - ref).max() / np.abs(ref).max()
        print(f"warp sh2 {name} vs float64 numpy (float32 directions): max relative difference {err:.1e}")


def _one_thread(fn):
    import os

    old = os.environ.get("BAKE_THREADS")
    os.environ["BAKE_THREADS"] = "1"
    try:
        return fn()
    finally:
        if old is None:
            del os.environ["BAKE_THREADS"]
        else:
            os.environ["BAKE_THREADS"] = old


if __name__ == "__main__":
    main()
