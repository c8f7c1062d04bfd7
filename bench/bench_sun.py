"""Sun extraction time (bake.ingest.sun.extract) on a 4k panorama, beside the peers it is compared to.

    .venv/bin/python bench/bench_sun.py [--width 4096] [--repeat 5]

The 4k map: procedural:sky at --width (4096 x 2048; no 4k file is in ../shared/data), its 0.27-degree
5e4 sun at elevation 35, plus the same sky with the sun moved to the zenith (the pole: whole rows in
the search window) and on the seam (azimuth 180), and the shared 1k sun panoramas when present.
Rows: CPU time (time.process_time, all threads) and wall time, median of --repeat after one
warm-up, of
  * extract          the whole extraction (luminance, sky level, candidates, region, fill, light)
  * luminance pass   one float32 pass Y = luma . RGB over the map: the floor any extraction pays
  * split_lights     the specular prefilter's bright-texel split (bake.products.specular), the
                     peer inside bake that also reads every texel to find the sun
and the ratios extract / each. Target (issue 16): extract <= 0.5 s CPU at 4k.
"""

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from bake import ingest
from bake.ingest import sun

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "latlong"


def timed(fn, repeat):
    fn()
    cpu, wall = [], []
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return statistics.median(cpu), statistics.median(wall)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    from bake.products.specular import split_lights

    envs = [(f"procedural:sky {args.width}", f"procedural:sky:size={args.width}"),
            (f"sun at the zenith {args.width}", f"procedural:sky:size={args.width}:elevation=90"),
            (f"sun on the seam {args.width}", f"procedural:sky:size={args.width}:azimuth=180:elevation=10")]
    for name in ("quarry_01_1k.hdr", "pedestrian_overpass_1k.hdr"):
        if (SHARED / name).exists():
            envs.append((name, str(SHARED / name)))
    print(f"{'environment':<28} {'what':<15} {'cpu s':>8} {'wall s':>8} {'extract / this (cpu)':>21}")
    for label, spec in envs:
        env = ingest.load(spec)
        luma = env.luma().astype(np.float32)
        data = env.data[0]
        ex_cpu, ex_wall = timed(lambda: sun.extract(env), args.repeat)
        lum_cpu, lum_wall = timed(lambda: data @ luma, args.repeat)
        spl_cpu, spl_wall = timed(lambda: split_lights(env), args.repeat)
        ex = sun.extract(env)
        found = f"{len(ex.lights)} light(s)"
        for what, c, w in (("extract", ex_cpu, ex_wall), ("luminance pass", lum_cpu, lum_wall),
                           ("split_lights", spl_cpu, spl_wall)):
            ratio = "" if what == "extract" else f"{ex_cpu / max(c, 1e-9):.2f}"
            print(f"{label:<28} {what:<15} {c:>8.3f} {w:>8.3f} {ratio:>21}")
        print(f"{'':<28} ({found}, {env.width}x{env.height}; target extract <= 0.5 s cpu: "
              f"{'met' if ex_cpu <= 0.5 else 'NOT met'})")


if __name__ == "__main__":
    main()
