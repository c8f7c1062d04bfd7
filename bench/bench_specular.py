"""Specular chain bench: time of a full 256 cube chain per preset, error per mip against the
exact convolution, plain (unfiltered) importance sampling at equal error, and the whole
`bake specular` process.

    python bench/bench_specular.py [--size 256] [--error-size 64] [--error-scale 2]
                                   [--panorama NAME ...] [--reps 3] [--process-reps 5]
                                   [--ref-cache DIR] [--no-plain] [--no-process]
                                   [--class-panoramas NAME ...] [--only-classes]
                                   [--class-methods NAME ...]
                                   [--only-cost] [--cost-panorama NAME] [--cost-rounds 5]

Time: the full chain at --size from the panorama resampled to a --size cube (kernel seconds as
`prefilter` reports them, the kernels' CPU seconds over all threads -- half of it is the kernel
time of an idle 2-core machine --, wall seconds of the whole call), best of --reps, warm kernel
cache, all cores. Error: relative RMSE per mip (solid-angle weighted, bake.products.specular.
relative_rmse) of an --error-size chain from an (--error-scale x --error-size) working source
against quality="reference" (the exact convolution; O(n^2), hence the smaller size; --ref-cache
keeps it between runs). Rows:

  draft, production     the presets (one bilinear tap per sample at a dithered mip level)
  production trilinear  the same samples read with two blended levels (what the stochastic
                        level replaced: the speed / error trade, side by side)
  plain IS              Karis-style importance sampling without filtering (every sample reads
                        mip 0) and without the bright-texel lights; its sample count is doubled
                        until it matches production's mean error (or 8192), and its --size time
                        is then measured at that count.

Bright texels (--lights-panorama, default the lamp-lit interior empty_warehouse_01_1k): the
production --size chain with the old cap of 64 lights (S.LIGHTS_CAP = 64) and with every lamp a
light read through the light cut (the default), each with its kernel CPU seconds, the seconds of
building the lights' tree and every level's cut (numpy, one thread, outside the kernel time) and
the chain's own error estimate per level (no reference: the 256 exact convolution is too slow for
a bench; docs/specular.md has the measured figures).

Cost (--only-cost: this section alone; --cost-panorama, default empty_warehouse_01_1k; --cost-
rounds, default 5): the production --size chain with the cap of 64 lights and no guard (the method
of before issue 15) against the chain as bake runs it (every bright texel a light, through the
light cut), alternated round by round with the order swapping: kernel CPU-s and wall s per round,
the cut's numpy seconds (the lights' tree and every level's cut, main thread, inside the kernel
window), the load average; medians, minima and the ratios cut / cap (docs/specular.md, "Cost of
the light cut on interiors (session 8)").

Per class (--class-panoramas, default one panorama per class of docs/specular.md "Error against
time per class": venice_sunset_1k (sky; procedural:sky when absent), quarry_01_1k (sun),
empty_warehouse_01_1k (interior); each one's class by the report's rule, bake.analysis.report.
specular_classes.classify): the production --size chain with the chosen method (the light cut,
the preset's bound as a guard: quality="production" as bake runs it) against today's method
before issue 15 (the cap of 64 lights, no bound: S.LIGHTS_CAP = 64, S.QUALITY_BOUND = {}), in
one run, the two alternated within each repeat so they see the same load: kernel wall and CPU
seconds (best of --reps) and the error per level of an --error-size chain against the exact
reference (mean and worst level), with the ratios chosen / before. Both run in today's code, so
both carry the error estimate's passes (0.31 -> 0.52-0.66 CPU-s of the 256 chain of before).
--class-methods puts other methods side by side: chosen, before, or a name of the report's
specular_classes.METHODS (its constants, with the preset's guard: quality="production"), e.g.
--class-methods "8x mean" "cut eps 1/8" chosen; every method's kernel wall and CPU seconds are
each the best of --reps, the methods' order rotating per repeat, the ratios against the last one
listed.

Process: `bake specular IN out.exr --size N` as a subprocess (the installed entry point of
this interpreter), one warm-up then best of --process-reps, with the stages the command itself
reports (--json) and the start-up floor (`import numpy`, `import warp` in fresh interpreters).
The machine's load average is printed before and after: the machine is shared, so compare the
ratios within one run.
"""

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

from bake.envmap import EnvMap
from bake.products import specular as S
from bake.resample import resample

DATA = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data", "latlong")
PLAIN = dict(lod_bias=-100.0, lights=False)  # lod -> clamped to 0: plain importance sampling
PLAIN_MAX = 8192


@contextlib.contextmanager
def capped_64():
    """The method of before issue 15 in today's code: at most 64 exact lights, no quality bound."""
    old = (S.LIGHTS_CAP, S.QUALITY_BOUND)
    S.LIGHTS_CAP, S.QUALITY_BOUND = 64, {}
    try:
        yield
    finally:
        S.LIGHTS_CAP, S.QUALITY_BOUND = old


def load(name):
    import OpenImageIO as oiio

    px = oiio.ImageBuf(os.path.join(DATA, name)).get_pixels(oiio.FLOAT)[..., :3]
    return EnvMap("latlong", px[None])


def reference(name, small, size, scale, cache):
    path = os.path.join(cache, f"specular_ref_{name}_{size}_{scale}.npz") if cache else None
    if path and os.path.exists(path):
        z = np.load(path)
        return [z[f"l{i}"] for i in range(len(z.files))], 0.0
    t = time.perf_counter()
    ref = [lev.data for lev in S.prefilter(small, size, quality="reference").levels]
    secs = time.perf_counter() - t
    if path:
        os.makedirs(cache, exist_ok=True)
        np.savez(path, **{f"l{i}": a for i, a in enumerate(ref)})
    return ref, secs


def errors(src, size, ref, **kw):
    ch = S.prefilter(src, size, **kw)
    return [S.relative_rmse(a.data, b, a.solid_angles()) for a, b in zip(ch.levels, ref)][1:]


def timed(src, size, reps=3, **kw):
    best = None
    for _ in range(reps):
        t = time.perf_counter()
        ch = S.prefilter(src, size, **kw)
        wall = time.perf_counter() - t
        if best is None or wall < best[1]:
            best = (ch.seconds["kernel"], wall, ch.seconds["kernel_cpu"])
    return best


def row(label, k, w, c, e):
    per = " ".join(f"{100 * x:.2f}" for x in e)
    print(f"{label:>24} {k:9.3f} {c:8.3f} {w:7.3f} {100 * np.mean(e):7.2f} {100 * max(e):6.2f}  {per}", flush=True)


def bench_panorama(name, args):
    env = load(name)
    big = resample(env, "cube", args.size)
    small = resample(env, "cube", args.error_scale * args.error_size)
    ref, secs = reference(name, small, args.error_size, args.error_scale, args.ref_cache)
    made = f"computed in {secs:.1f} s" if secs else "from the cache"
    print(f"\n{name}: {args.size} chain timed; errors of the {args.error_size} chain from a "
          f"{args.error_scale * args.error_size} source, exact reference {made}")
    print(f"{'setting':>24} {'kernel s':>9} {'cpu s':>8} {'wall s':>7} {'mean %':>7} {'max %':>6}  error per mip 1.. (%)")
    rows = {}
    for label, kw in (("draft", dict(quality="draft")), ("production", dict(quality="production")),
                      ("production trilinear", dict(quality="production", taps="trilinear"))):
        e = errors(small, args.error_size, ref, **kw)
        k, w, c = timed(big, args.size, reps=args.reps, **kw)
        rows[label] = (k, w, c, e)
        row(label, k, w, c, e)
    pk, pw, pc, pe = rows["production"]
    tk, tw, tc, te = rows["production trilinear"]
    print(f"{'trilinear / production':>24} {tk / pk:8.2f}x {tc / pc:7.2f}x {tw / pw:6.2f}x {np.mean(te) / np.mean(pe):6.2f}x"
          f"  (error ratio)")
    if args.no_plain:
        return
    target = np.mean(pe)
    n = S.QUALITY["production"]
    while True:
        e = errors(small, args.error_size, ref, samples=n, **PLAIN)
        if np.mean(e) <= target or n >= PLAIN_MAX:
            break
        n *= 2
    k, w, c = timed(big, args.size, reps=1, samples=n, **PLAIN)
    reached = "" if np.mean(e) <= target else "  (never reaches production's error)"
    row(f"plain IS, S={n}", k, w, c, e)
    print(f"{'plain / production':>24} {k / pk:8.1f}x {c / pc:7.1f}x {w / pw:6.1f}x{reached}")


def run_once(argv, env):
    t = time.perf_counter()
    res = subprocess.run(argv, capture_output=True, text=True, env=env)
    wall = time.perf_counter() - t
    if res.returncode:
        raise SystemExit(f"{' '.join(argv)} failed: {res.stderr.strip()}")
    return wall, res.stdout


def bench_process(inputs, args):
    bake = [sys.executable, "-m", "bake"]
    env = dict(os.environ)
    print(f"\nwhole process: bake specular IN out.exr --size {args.size} (production), best of {args.process_reps}, "
          f"after one warm-up run")
    floor = {}
    for what, code in (("python", "pass"), ("import numpy", "import numpy"), ("import warp", "import numpy, warp")):
        floor[what] = min(run_once([sys.executable, "-c", code], env)[0] for _ in range(args.process_reps))
    print(f"start-up floor (fresh interpreters, best of {args.process_reps}): python {floor['python']:.3f} s, "
          f"+ numpy {floor['import numpy'] - floor['python']:.3f} s, + warp {floor['import warp'] - floor['import numpy']:.3f} s")
    print(f"{'input':>28} {'wall s':>7} {'read':>6} {'source':>7} {'kernel':>7} {'(cpu)':>6} {'other':>6} {'write':>6} "
          f"{'rest':>6}")
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "out.exr")
        for src in inputs:
            argv = [*bake, "specular", src, out, "--size", str(args.size), "--json"]
            run_once(argv, env)  # warm-up: kernel cache, file cache
            best = min((run_once(argv, env) for _ in range(args.process_reps)), key=lambda r: r[0])
            s = json.loads(best[1])["seconds"]
            other = s["prefilter"] - s["source"] - s["kernel"]
            rest = best[0] - s["read"] - s["prefilter"] - s["write"]
            label = os.path.basename(src)
            print(f"{label:>28} {best[0]:7.3f} {s['read']:6.3f} {s['source']:7.3f} {s['kernel']:7.3f} {s['kernel_cpu']:6.3f} "
                  f"{other:6.3f} {s['write']:6.3f} {rest:6.3f}", flush=True)
    print("read: input decode; source: resampling to the working cube; kernel: filtered-IS launches; other: the rest "
          "of prefilter (warp init, tables, chains, lights); write: EXR; rest: interpreter, imports, CLI")


def bench_lights(name, args):
    env = load(name)
    big = resample(env, "cube", args.size)
    print(f"\n{name}: bright texels, production {args.size} chain (estimated error per level, %)")
    print(f"{'setting':>24} {'kernel s':>9} {'cpu s':>8} {'wall s':>7} {'cut s':>6} {'lights':>6}  estimate per mip 1..")
    for label, cap in (("cap 64 (before)", 64), ("light cut", S.LIGHTS_CAP)):
        old = S.LIGHTS_CAP
        S.LIGHTS_CAP = cap
        try:
            k, w, c = timed(big, args.size, reps=args.reps, quality="production")
            ch = S.prefilter(big, args.size, quality="production")
        finally:
            S.LIGHTS_CAP = old
        _, ldir, lrad, lidx = S.split_lights(big, max_lights=cap, with_index=True)
        t = time.perf_counter()
        if len(ldir) > S.MAX_LIGHTS:
            tree = S.light_tree(lidx, ldir, lrad, 6, big.height, big.width, big.luma())
            for lev, a in zip(ch.levels[1:], ch.alpha[1:]):
                S.light_cut(tree, "cube", lev.height, lev.width, S.lobe_half_width("ggx", a), True)
        cut_s = time.perf_counter() - t
        est = " ".join(f"{100 * e:.2f}" for e in ch.error[1:])
        print(f"{label:>24} {k:9.3f} {c:8.3f} {w:7.3f} {cut_s:6.3f} {len(ldir):6d}  {est}", flush=True)


def light_reads(big, ch):
    """(M light evaluations of the output pass of levels 1.., M of the cut-error pass): with more
    than S.MAX_LIGHTS lights, the light cut's entries per tile x the tile's texels, and the cut-
    error pass's every light at each of the level's S.CUT_ERROR_TEXELS texels (the first pass: a
    level where the cut is a material part of the estimate is completed to the replica subset,
    not counted here); else every light at every texel and no cut-error pass. A load-free count
    of the lights' part of the kernel work (the samples: ~12.5 M reads for the production 256
    chain)."""
    _, ldir, lrad, lidx = S.split_lights(big, max_lights=S.LIGHTS_CAP, with_index=True)
    texels = [6 * lev.height * lev.width for lev in ch.levels[1:]]
    if len(ldir) <= S.MAX_LIGHTS:
        return sum(texels) * len(ldir) / 1e6, 0.0
    tree = S.light_tree(lidx, ldir, lrad, 6, big.height, big.width, big.luma())
    out = 0
    for lev, a in zip(ch.levels[1:], ch.alpha[1:]):
        *_, count, shift, tw, th = S.light_cut(tree, "cube", lev.height, lev.width, S.lobe_half_width("ggx", a), True)
        side = min(1 << shift, lev.height)
        out += int(count.sum()) * side * side
    return out / 1e6, sum(min(n, S.CUT_ERROR_TEXELS) for n in texels) * len(ldir) / 1e6


def bench_cost(args):
    """The light cut's cost on an interior (docs/specular.md, "Cost of the light cut on interiors"):
    the production --size chain of --cost-panorama with the cap of 64 lights and no guard (the
    method of before, S.LIGHTS_CAP = 64, S.QUALITY_BOUND = {}) and as bake runs it (the cut),
    alternated --cost-rounds times (the order swapping each round) so both see the same load:
    per round each one's kernel CPU-s (prefilter's kernel_cpu: the launches and, inside that
    window, the lights' tree and cuts and the estimate's numpy) and wall s, the cut's numpy
    seconds (tree + cuts, timed around S.light_tree / S.light_cut) and the load average; then
    medians and minima, and the ratios cut / cap of both and the median of the per-round ratios."""
    import contextlib
    import statistics

    name = args.cost_panorama
    env = load(name)
    big = resample(env, "cube", args.size)

    numpy_s = [0.0]

    def timed_fn(fn):
        def wrapped(*a, **k):
            t = time.process_time()
            try:
                return fn(*a, **k)
            finally:
                numpy_s[0] += time.process_time() - t
        return wrapped

    methods = [("cap 64 (before)", capped_64), ("cut (chosen)", contextlib.nullcontext)]
    lt, lc = S.light_tree, S.light_cut
    S.light_tree, S.light_cut = timed_fn(lt), timed_fn(lc)
    rows = {m: [] for m, _ in methods}
    print(f"\ncost: {name}, production {args.size} chain, {args.cost_rounds} interleaved rounds; kernel CPU-s "
          f"(prefilter's kernel_cpu), wall s; cut numpy s: tree + cuts (main thread, inside kernel_cpu)")
    print(f"{'round':>5} {'method':>16} {'cpu s':>7} {'wall s':>7} {'cut numpy s':>11}  load average")
    try:
        with methods[1][1]():
            S.prefilter(big, args.size, quality="production")  # warm-up: kernel cache, first-use definitions
        for rnd in range(args.cost_rounds):
            for label, ctx in (methods if rnd % 2 == 0 else methods[::-1]):
                numpy_s[0] = 0.0
                with ctx():
                    t = time.perf_counter()
                    ch = S.prefilter(big, args.size, quality="production")
                    wall = time.perf_counter() - t
                rows[label].append((ch.seconds["kernel_cpu"], wall, numpy_s[0], ch.error))
                print(f"{rnd:5d} {label:>16} {ch.seconds['kernel_cpu']:7.3f} {wall:7.3f} {numpy_s[0]:11.3f}  "
                      f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)
    finally:
        S.light_tree, S.light_cut = lt, lc
    (a, _), (b, _) = methods
    for label, _ in methods:
        r = rows[label]
        cpu, wall, nps = ([x[i] for x in r] for i in range(3))
        print(f"{label:>16}: cpu median {statistics.median(cpu):.3f} min {min(cpu):.3f}; wall median "
              f"{statistics.median(wall):.3f} min {min(wall):.3f}; cut numpy median {statistics.median(nps):.3f}; "
              f"estimate per level 1.. (%) {' '.join(f'{100 * e:.3f}' for e in r[0][3][1:])}")
    ca, cb = [x[0] for x in rows[a]], [x[0] for x in rows[b]]
    print(f"cut / cap CPU: of the medians {statistics.median(cb) / statistics.median(ca):.2f}x, of the minima "
          f"{min(cb) / min(ca):.2f}x, median of the per-round ratios "
          f"{statistics.median([y / x for x, y in zip(ca, cb)]):.2f}x; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}", flush=True)


def bench_classes(args):
    import contextlib

    from bake.analysis.report import specular_classes as C

    def named(name):  # a method of the report's per-class section (its constants), as the preset runs it
        if name not in C.METHODS or C.METHODS[name][2]:
            raise SystemExit(f"error: --class-methods: {name!r} (expected one of: chosen, before, "
                             + ", ".join(k for k, v in C.METHODS.items() if not v[2]) + ")")

        @contextlib.contextmanager
        def ctx():
            with C.method(name):
                yield
        return name, ctx

    methods = [("cut (chosen)", contextlib.nullcontext) if m == "chosen" else ("cap 64 (before)", capped_64)
               if m == "before" else named(m) for m in args.class_methods]
    last = methods[-1][0]
    print(f"\nper class: production {args.size} chain, methods {', '.join(m for m, _ in methods)}; "
          f"kernel seconds best of {args.reps} (alternated within each repeat), error of the {args.error_size} chain from a "
          f"{args.error_scale * args.error_size} source vs the exact reference, per level 1.. (%)")
    print("reads M: light evaluations (millions) of the output pass + the cut-error pass (every light at the "
          "replica subset), levels 1.. (light_reads)")
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{'method':>16} {'kernel s':>9} {'cpu s':>7} {'mean %':>7} {'worst %':>7} "
          f"{'lights':>6} {'reads M':>11}  samples per level 1..; error per level 1.. (%)")
    for name in args.class_panoramas:
        if name.startswith("procedural:"):
            from bake.ingest import load as load_spec

            env = load_spec(name)
        elif os.path.exists(os.path.join(DATA, name)):
            env = load(name)
        else:
            print(f"{name}: not in {DATA}, skipped")
            continue
        cls, b = C.classify(env)
        big = resample(env, "cube", args.size)
        small = resample(env, "cube", args.error_scale * args.error_size)
        ref, secs = reference(name.replace(":", "_"), small, args.error_size, args.error_scale, args.ref_cache)
        best = {}
        for rep in range(args.reps):  # the order rotates per repeat: no method always runs first
            for label, ctx in methods[rep % len(methods):] + methods[:rep % len(methods)]:
                with ctx():
                    t = time.perf_counter()
                    ch = S.prefilter(big, args.size, quality="production")
                    wall = time.perf_counter() - t
                k, c = ch.seconds["kernel"], ch.seconds["kernel_cpu"]
                r = best.setdefault(label, {"kernel": k, "cpu": c, "wall": wall, "samples": ch.samples[1:]})
                r.update(kernel=min(k, r["kernel"]), cpu=min(c, r["cpu"]), wall=min(wall, r["wall"]))
        for label, ctx in methods:
            with ctx():
                best[label]["err"] = errors(small, args.error_size, ref, quality="production")
                best[label]["lights"] = len(S.split_lights(big, max_lights=S.LIGHTS_CAP)[1])
                best[label]["reads"] = light_reads(big, S.prefilter(big, args.size, quality="draft"))
        print(f"{cls}: {name} (bright texels of a {C.CLASS_CUBE} cube: {b['count']}, power share {b['share']:.2f}, "
              f"concentration R {b['concentration']:.2f})")
        for label, _ in methods:
            r = best[label]
            print(f"{label:>16} {r['kernel']:9.3f} {r['cpu']:7.3f} {100 * np.mean(r['err']):7.3f} "
                  f"{100 * max(r['err']):7.3f} {r['lights']:6d} {r['reads'][0]:5.1f}+{r['reads'][1]:<5.1f}  "
                  f"{' '.join(map(str, r['samples']))}; "
                  f"{' '.join(f'{100 * x:.3f}' for x in r['err'])}", flush=True)
        z = best[last]
        for label, _ in methods[:-1]:  # ratios against the last method listed
            a = best[label]
            print(f"{label + ' / ' + last:>16} {a['kernel'] / z['kernel']:8.2f}x {a['cpu'] / z['cpu']:6.2f}x "
                  f"{np.mean(a['err']) / np.mean(z['err']):6.2f}x {max(a['err']) / max(z['err']):6.2f}x", flush=True)
        print(f"  (reference {'computed in %.1f s' % secs if secs else 'from the cache'}; load average "
              f"{' '.join(f'{x:.2f}' for x in os.getloadavg())})", flush=True)
    print(f"load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--error-size", type=int, default=64)
    ap.add_argument("--error-scale", type=int, default=2, help="working source of the error chain = scale x error size")
    ap.add_argument("--panorama", nargs="*", default=["venice_sunset_1k.hdr", "pedestrian_overpass_1k.hdr"])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--process-reps", type=int, default=5)
    ap.add_argument("--ref-cache", default=None, help="folder keeping the exact references between runs")
    ap.add_argument("--no-plain", action="store_true", help="skip plain importance sampling (its search is slow)")
    ap.add_argument("--no-process", action="store_true", help="skip the whole-process timing")
    ap.add_argument("--lights-panorama", default="empty_warehouse_01_1k.hdr",
                    help="the bright-texel section's panorama (many lamps); '' skips it")
    ap.add_argument("--class-panoramas", nargs="*",
                    default=["venice_sunset_1k.hdr", "quarry_01_1k.hdr", "empty_warehouse_01_1k.hdr"],
                    help="one panorama per class (sky, sun, interior) for the per-class section; none skips it; "
                         "procedural:... specs are read as such")
    ap.add_argument("--only-classes", action="store_true", help="run the per-class section alone")
    ap.add_argument("--class-methods", nargs="+", default=["chosen", "before"],
                    help="the per-class section's methods: chosen (the defaults), before (cap 64, no guard) or a "
                         "method of bake.analysis.report.specular_classes.METHODS (its constants, the preset's "
                         "guard kept); ratios are against the last one listed")
    ap.add_argument("--only-cost", action="store_true",
                    help="run the light cut's cost section alone (cap 64 against the cut, interleaved rounds)")
    ap.add_argument("--cost-panorama", default="empty_warehouse_01_1k.hdr", help="the cost section's panorama")
    ap.add_argument("--cost-rounds", type=int, default=5, help="interleaved rounds of the cost section")
    args = ap.parse_args()
    if not os.path.exists(os.path.join(DATA, "venice_sunset_1k.hdr")) and "venice_sunset_1k.hdr" in args.class_panoramas:
        args.class_panoramas[args.class_panoramas.index("venice_sunset_1k.hdr")] = "procedural:sky:sun=0"
    print(f"load average at start: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (1, 5, 15 min) on {os.cpu_count()} cores")
    if args.only_cost:
        bench_cost(args)
        print(f"\nload average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        return
    if args.class_panoramas:
        bench_classes(args)
    if args.only_classes:
        print(f"\nload average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        return
    present = [p for p in args.panorama if os.path.exists(os.path.join(DATA, p))]
    for name in present:
        bench_panorama(name, args)
    if args.lights_panorama and os.path.exists(os.path.join(DATA, args.lights_panorama)):
        bench_lights(args.lights_panorama, args)
    if not args.no_process:
        bench_process(["procedural:sky", *[os.path.join(DATA, p) for p in present[:1]]], args)
    print(f"\nload average at end: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
