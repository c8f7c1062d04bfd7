"""Benchmark: 2048x1024 lat-long -> 512 cube and back, bake vs py360convert (bilinear), in one run.

Both are measured against a heavily supersampled reference: an analytic environment (sky
gradient, a 20x20 checker and a 1-degree sun) averaged over each destination texel's own
footprint with 8x8 points. py360convert places its cube samples on a grid that includes the face
edges (linspace(-0.5, 0.5, w)); its reference uses that grid and spacing, so each method is held
to its own texel definition. Both keep the geometry of a pair of shapes for later calls (py360convert's sampler in memory,
bake's resampling plan in memory and on disk): a first call (nothing kept; bake also writes its
plan), a call in a new process after an earlier run (bake reads the plan; for py360convert this
is a first call), and a call in the same process are measured apart. Times are the best of 5 warm runs (wall clock, and the process's
CPU time beside it, which the other engineers' load on the shared cores disturbs less); bake uses
all cores ($BAKE_THREADS), py360convert is single-threaded numpy/scipy. The load average is
printed before and after. Last, bake's forward conversion is broken down by stage on one thread
(CPU ms and ns per output texel), which shows what bounds it.
"""

import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bake.envmap import EnvMap  # noqa: E402
from bake.resample import resample  # noqa: E402
from tests.reference import layouts_ref as ref  # noqa: E402

SUN = np.array([0.3, 0.6, -0.74])
SUN /= np.linalg.norm(SUN)


def f(d):
    """The analytic environment, radiance per direction (..., 3)."""
    theta = np.arccos(np.clip(d[..., 1], -1, 1))
    phi = np.arctan2(d[..., 0], -d[..., 2])
    base = 0.5 + 0.5 * np.maximum(d[..., 1], 0)
    checker = 0.4 * ((np.sin(20 * phi) * np.sin(20 * theta)) > 0)
    sun = 1000.0 * (d @ SUN > np.cos(np.radians(1.0)))
    v = base + checker + sun
    return np.stack([v, 0.9 * v, 0.8 * v], -1)


def box_mean(dir_of, n_texels_shape, offsets):
    """Mean of f over each texel: dir_of(sub-sample offsets) -> directions."""
    acc = np.zeros(n_texels_shape + (3,))
    for oy in offsets:
        for ox in offsets:
            acc += f(dir_of(ox, oy))
    return acc / len(offsets) ** 2


def latlong_source(w=2048, h=1024):
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    off = (np.arange(4) + 0.5) / 4
    return box_mean(lambda ox, oy: ref.latlong_to_dir(0, (xs + ox) / w, (ys + oy) / h), (h, w), off)


def bake_cube_reference(n):
    ys, xs = np.mgrid[0:n, 0:n].astype(np.float64)
    off = (np.arange(8) + 0.5) / 8
    return np.stack([box_mean(lambda ox, oy: ref.cube_to_dir(f_, (xs + ox) / n, (ys + oy) / n), (n, n), off) for f_ in range(6)])


def py360_cube_reference(n):
    """py360convert's cube texels: xyz on linspace(-0.5, 0.5, n); its equirect has z = -ours."""
    import py360convert

    xyz = py360convert.utils.xyzcube(n).astype(np.float64)  # (n, 6n, 3), faces F R B L U D
    step = 1.0 / (n - 1)
    off = (np.arange(8) + 0.5) / 8 - 0.5
    # offset each sample within its face plane: the two axes that vary on that face
    acc = np.zeros(xyz.shape)
    for k in range(6):
        sl = slice(k * n, (k + 1) * n)
        p = xyz[:, sl]
        varying = [a for a in range(3) if np.ptp(p[..., a]) > 0]
        for oy in off:
            for ox in off:
                q = p.copy()
                q[..., varying[0]] += ox * step
                q[..., varying[1]] += oy * step
                d = q / np.linalg.norm(q, axis=-1, keepdims=True)
                acc[:, sl] += f(d * np.array([1, 1, -1]))
    return acc / len(off) ** 2


def rel_rmse(a, b):
    return float(np.sqrt(((a - b) ** 2).mean() / (b**2).mean()))


def best_of(fn, runs=5, setup=None):
    """(result, best wall seconds, best CPU seconds of this process); setup() runs untimed
    before each run."""
    out, best, cpu = None, np.inf, np.inf
    for _ in range(runs):
        if setup is not None:
            setup()
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        best = min(best, time.perf_counter() - t)
        cpu = min(cpu, time.process_time() - c)
    return out, best, cpu


def paired(bake_fn, bake_setup, other_fn, runs=5):
    """best_of for two functions whose runs alternate: (bake result, wall, CPU), (other ...)."""
    a = [None, np.inf, np.inf]
    b = [None, np.inf, np.inf]
    for _ in range(runs):
        for fn, setup, acc in ((bake_fn, bake_setup, a), (other_fn, None, b)):
            out, wall, cpu = best_of(fn, runs=1, setup=setup)
            acc[:] = [out, min(acc[1], wall), min(acc[2], cpu)]
    return tuple(a), tuple(b)


def breakdown(env, size=512, runs=5):
    """One-thread CPU seconds of the stages of bake's lat-long -> cube (best of `runs`): the
    chain build, the plan (corner mapping and per-texel taps: shapes only), applying the plan to
    the chain, and the rest of `resample` (refinement of hot texels, numpy glue), as ns per
    output texel."""
    from bake import resample as rs
    from bake.resample.chain import build_chain

    saved = os.environ.get("BAKE_THREADS")
    os.environ["BAKE_THREADS"] = "1"
    try:
        n = 6 * size * size
        ch, _, c_chain = best_of(lambda: build_chain(env), runs)
        _, _, c_plan = best_of(lambda: rs.make_plan(env, "cube", size, shape=ch), runs)
        rs.resample(env, "cube", size, chain=ch)  # keeps the plan
        _, _, c_all = best_of(lambda: rs.resample(env, "cube", size, chain=ch, refine=False), runs)
        _, _, c_refined = best_of(lambda: rs.resample(env, "cube", size, chain=ch), runs)
    finally:
        if saved is None:
            del os.environ["BAKE_THREADS"]
        else:
            os.environ["BAKE_THREADS"] = saved
    parts = [("chain build", c_chain), ("plan (corners, taps)", c_plan), ("apply the plan + glue", c_all), ("refinement", c_refined - c_all)]
    print("\none-thread CPU of bake's 2048x1024 -> 512 cube, by stage (a kept plan skips the second row):")
    print("| stage | CPU ms | ns per output texel |")
    print("|---|---:|---:|")
    for name, c in parts:
        print(f"| {name} | {c * 1e3:.1f} | {c / n * 1e9:.0f} |")
    total = c_chain + c_plan + c_refined
    print(f"| total | {total * 1e3:.1f} | {total / n * 1e9:.0f} |")


def main():
    import py360convert
    from py360convert.utils import CubeFaceSampler, EquirecSampler

    from bake.resample import store as plan_store
    from bake.resample import clear_plans

    print("building the analytic source and references ...", flush=True)
    src = latlong_source()
    env = EnvMap("latlong", src[None].astype(np.float32))
    ref_bake = bake_cube_reference(512)
    ref_py = py360_cube_reference(512)
    src32 = src.astype(np.float32)

    def e2c(first):
        if first:
            EquirecSampler.from_cubemap.cache_clear()
        return py360convert.e2c(src32, face_w=512, mode="bilinear", cube_format="horizon")

    def c2e(cube, first):
        if first:
            CubeFaceSampler.from_equirec.cache_clear()
        return py360convert.c2e(cube, h=1024, w=2048, mode="bilinear", cube_format="horizon")

    def written(out):
        # a first call's time includes writing its plan and shape tables (on a thread of its
        # own, after the conversion: in a CLI run it overlaps writing the output file)
        plan_store.wait()
        return out

    def forget(mode):
        # "first": nothing kept (the plan is computed, and written for later runs);
        # "disk": a plan kept by an earlier run, nothing in memory (a new process);
        # "memory": everything kept in this process.
        if mode != "memory":
            clear_plans()
        if mode == "first":
            shutil.rmtree(plan_dir, ignore_errors=True)

    resample(resample(env, "cube", 64), "latlong", 128)  # warm the kernel cache
    # plans go to a folder of their own, emptied for the first-call runs
    plan_dir = Path(tempfile.mkdtemp(prefix="bench-plans-")) / "plans"
    os.environ["BAKE_CACHE_DIR"] = str(plan_dir.parent)
    print(f"load average before: {os.getloadavg()[0]:.1f} (2 cores)", flush=True)
    rows = []
    for mode, what in (("first", "first call"), ("disk", "plan from an earlier run"), ("memory", "shapes seen before")):
        # Each side keeps the geometry of a pair of shapes (py360convert's sampler in memory,
        # bake's plan in memory and on disk): py360convert has a first and a later call only,
        # and a new process is a first call for it. The two tools' runs alternate, so that a
        # change in the machine's speed during the run reaches both.
        py_first = mode != "memory"
        (cube_b, t_b, c_b), (cube_p, t_p, c_p) = paired(
            lambda: written(resample(env, "cube", 512)), lambda: forget(mode), lambda: e2c(py_first)
        )
        (back_b, tb_b, cb_b), (back_p, tb_p, cb_p) = paired(
            lambda: written(resample(cube_b, "latlong", 2048)), lambda: forget(mode), lambda: c2e(cube_p, py_first)
        )
        err_b, err_p = rel_rmse(cube_b.data, ref_bake), rel_rmse(cube_p, ref_py)
        # both returned lat-longs use the same raster as the source (their u runs the same way)
        eb_b, eb_p = rel_rmse(back_b.data[0], src), rel_rmse(back_p, src)
        rows.append((f"2048x1024 -> 512 cube, {what}", t_b, t_p, c_b, c_p, err_b, err_p))
        rows.append((f"512 cube -> 2048x1024, {what}", tb_b, tb_p, cb_b, cb_p, eb_b, eb_p))
    shutil.rmtree(plan_dir.parent, ignore_errors=True)
    load_after = os.getloadavg()[0]
    print(f"load average after: {load_after:.1f}")
    print()
    print("| conversion | bake s | py360convert s | speed-up | bake CPU s | py360convert CPU s | CPU ratio | bake rel. RMSE | py360convert rel. RMSE | error ratio |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, tb, tp, cb, cp, eb, ep in rows:
        print(f"| {name} | {tb:.3f} | {tp:.3f} | {tp / tb:.1f}x | {cb:.3f} | {cp:.3f} | {cp / cb:.2f}x | {eb:.4f} | {ep:.4f} | {ep / eb:.2f}x |")
    mean_in = env.mean_radiance()
    print(f"\nmean radiance change through bake's cube: {np.abs(cube_b.mean_radiance() / mean_in - 1).max():.2e}")
    breakdown(env)


if __name__ == "__main__":
    main()
