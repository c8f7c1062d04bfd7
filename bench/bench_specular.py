"""Specular chain bench: time of a full 256 cube chain per preset, error per mip against the
exact convolution, and plain (unfiltered) importance sampling at equal error.

    python bench/bench_specular.py [--size 256] [--error-size 64] [--panorama NAME ...]

Time: the full chain at --size from the panorama resampled to a --size cube (kernel seconds as
`prefilter` reports them, wall seconds of the whole call), warm kernel cache, all cores.
Error: relative RMSE per mip (solid-angle weighted, bake.products.specular.relative_rmse) of a
--error-size chain against quality="reference" (the exact convolution; O(n^2), hence the smaller
size). "plain" is Karis-style importance sampling without filtering (every sample reads mip 0)
and without the bright-texel lights; its sample count is doubled until it matches production's
mean error (or 8192), and its 256 time is then measured at that count.
"""

import argparse
import os
import time

import numpy as np

from bake.envmap import EnvMap
from bake.products import specular as S
from bake.resample import resample

DATA = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "latlong")
PLAIN = dict(lod_bias=-100.0, lights=False)  # lod -> clamped to 0: plain importance sampling


def load(name):
    import OpenImageIO as oiio

    px = oiio.ImageBuf(os.path.join(DATA, name)).get_pixels(oiio.FLOAT)[..., :3]
    return EnvMap("latlong", px[None])


def errors(src, size, ref, **kw):
    ch = S.prefilter(src, size, **kw)
    return [S.relative_rmse(a.data, b.data, a.solid_angles()) for a, b in zip(ch.levels, ref.levels)][1:]


def timed(src, size, reps=3, **kw):
    best = None
    for _ in range(reps):
        t = time.perf_counter()
        ch = S.prefilter(src, size, **kw)
        wall = time.perf_counter() - t
        if best is None or wall < best[1]:
            best = (ch.seconds["kernel"], wall, ch.samples)
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--error-size", type=int, default=64)
    ap.add_argument("--panorama", nargs="*", default=["venice_sunset_1k.hdr", "pedestrian_overpass_1k.hdr"])
    args = ap.parse_args()
    for name in args.panorama:
        env = load(name)
        big = resample(env, "cube", args.size)
        small = resample(env, "cube", 2 * args.error_size)
        t = time.perf_counter()
        ref = S.prefilter(small, args.error_size, quality="reference")
        print(f"\n{name}: exact reference of the {args.error_size} chain in {time.perf_counter() - t:.1f} s")
        print(f"{'setting':>22} {'kernel s':>9} {'wall s':>7} {'mean %':>7} {'max %':>6}  error per mip 1.. (%)")
        rows = {}
        for q in ("draft", "production"):
            e = errors(small, args.error_size, ref, quality=q)
            k, w, counts = timed(big, args.size, quality=q)
            rows[q] = (k, w, e)
            print(f"{q:>22} {k:9.3f} {w:7.3f} {100 * np.mean(e):7.2f} {100 * max(e):6.2f}  {' '.join(f'{100 * x:.2f}' for x in e)}")
        target = np.mean(rows["production"][2])
        n = S.QUALITY["production"]
        while True:
            e = errors(small, args.error_size, ref, samples=n, **PLAIN)
            if np.mean(e) <= target or n >= 8192:
                break
            n *= 2
        k, w, _ = timed(big, args.size, reps=1, samples=n, **PLAIN)
        pk, pw, _ = rows["production"]
        print(f"{'plain IS, S=' + str(n):>22} {k:9.3f} {w:7.3f} {100 * np.mean(e):7.2f} {100 * max(e):6.2f}  {' '.join(f'{100 * x:.2f}' for x in e)}")
        print(f"{'plain / production':>22} {k / pk:9.1f}x {w / pw:6.1f}x")


if __name__ == "__main__":
    main()
