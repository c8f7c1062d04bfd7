"""BRDF-table benchmark: DFG time and error per evaluation budget (samples = integrand evaluations
per texel; product Gauss-Legendre with `nodes` per axis, kernels/dfg.py), printed as a table.

    /work/venv/bin/python bench/bench_brdf.py [--size 128] [--rows 17]

Error = max |kernel - float64 quadrature| (tests/reference/brdf_ref.py) over `rows` full rows of the
table (both edges, the grazing rows and an even spread), per channel; the ratio column compares
each error with the issue's 1e-4 bar. Time is the whole table (all kinds, 2 threads by default).
The LTC part (fit time, polygon errors vs the published table) is bench/bench_ltc.py.
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bake.products import dfg  # noqa: E402
from tests.reference.brdf_ref import dfg_reference  # noqa: E402

BAR = 1e-4


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=dfg.DEFAULT_SIZE)
    ap.add_argument("--rows", type=int, default=17)
    ap.add_argument("--samples", type=int, nargs="*", default=[192, 432, 768, 1200])
    args = ap.parse_args()
    n = args.size
    axis = dfg.texel_centres(n)
    rows = np.unique(np.r_[0, 1, 2, np.linspace(0, n - 1, args.rows - 3).round().astype(int)])
    t0 = time.perf_counter()
    ref = [np.concatenate(z, 0) for z in zip(*[dfg_reference(axis[None, :], axis[j : j + 1, None]) for j in rows])]
    t_ref = time.perf_counter() - t0
    dfg.dfg_values(axis[:2], axis[:2], 64)  # compile / load the kernels outside the timings
    print(f"DFG {n}x{n}: reference quadrature on {rows.size} rows took {t_ref:.1f} s\n")
    print(f"{'samples':>8} {'nodes':>6} {'time s':>8} {'max|dA|':>10} {'max|dB|':>10} {'max|dC|/max(C,1)':>17} {'A/bar':>6} {'B/bar':>6}")
    for s in args.samples:
        t0 = time.perf_counter()
        A, B, C = dfg.dfg_values(axis, axis, s)
        dt = time.perf_counter() - t0
        ea = np.abs(A[rows] - ref[0]).max()
        eb = np.abs(B[rows] - ref[1]).max()
        ec = (np.abs(C[rows] - ref[2]) / np.maximum(ref[2], 1.0)).max()
        print(f"{s:>8} {dfg.nodes_per_axis(s):>6} {dt:>8.2f} {ea:>10.2e} {eb:>10.2e} {ec:>17.2e} {ea / BAR:>6.2f} {eb / BAR:>6.2f}")
    print(f"\nA + B max over the reference rows: {(ref[0] + ref[1]).max():.9f};  C max: {ref[2].max():.3f}")
    print("LTC: see bench/bench_ltc.py (make bench-ltc)")


if __name__ == "__main__":
    main()
