"""Benchmark: the stages of one warm, in-process `bake convert` (the work a `bake worker` request
does), and the whole command called in-process the way the worker calls it.

Job (issue 20): a 2048x1024 lat-long .hdr -> 512 cube cross (`--to hcross --size 512`), .hdr
out; the input is a 1k panorama of ../shared/data upsampled 2x by pixel repetition (written once
per run). Also the same job to .exr (half, the default) and .ktx2 (cube).

Stages (each the function the command calls, in its order):
  read      bake.ingest.read_image (OpenImageIO read + float32 view)
  check     bake.ingest.apply_policy (the non-finite / negative pixel check)
  envmap    bake.ingest._to_envmap (layout detection, the EnvMap)
  resample  bake.resample.resample (plan from memory: warm)
  sums      bake.products.mean_error (the two sphere means of the product's error record)
  write     bake.writers.envmap.write_envmap (range check, packing, OpenImageIO write, rename)

Times are the best of RUNS (default 5) wall-clock runs after one warm-up; the process CPU time of
the best run is printed beside it. The load average (2 shared cores) is printed before and after.
Peak memory: tracemalloc's peak of one whole in-process command (numpy reports its buffers to
it) beside the bytes of the images held (input float32 + output float32 + the resample chain),
and the process's peak RSS (ru_maxrss) beside the RSS after the imports alone.

  .venv/bin/python bench/bench_convert_stages.py
"""

import contextlib
import io
import os
import resource
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DATA = Path(os.environ.get("BAKE_SHARED_DATA", ROOT.parent / "shared" / "data"))
RUNS = int(os.environ.get("BENCH_RUNS", "5"))


def rss_mib():
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def best(fn, runs=RUNS):
    """(best wall seconds, CPU seconds of that run, last result) after one warm-up call."""
    out = fn()
    got = []
    for _ in range(runs):
        c0, t0 = time.process_time(), time.perf_counter()
        out = fn()
        got.append((time.perf_counter() - t0, time.process_time() - c0))
    w, c = min(got)
    return w, c, out


def main():
    import numpy as np
    import OpenImageIO as oiio

    base_rss = rss_mib()
    from bake import ingest, runtime
    from bake.cli import main as bake_main
    from bake.ingest import apply_policy, read_image
    from bake.products import mean_error
    from bake.resample import resample
    from bake.writers.envmap import write_envmap

    runtime.warp()
    import bake.kernels.resample  # noqa: F401
    imports_rss = rss_mib()
    src1k = DATA / "latlong" / "empty_warehouse_01_1k.hdr"
    if not src1k.exists():
        print(f"bench_convert_stages: {src1k} absent (../shared/data): nothing measured")
        return
    tmp = Path(tempfile.mkdtemp(prefix="bench-stages-"))
    img = oiio.ImageInput.open(str(src1k))
    a = img.read_image(format="float")[..., :3]
    img.close()
    big = np.ascontiguousarray(np.repeat(np.repeat(a, 2, 0), 2, 1), np.float32)
    src = tmp / "in2k.hdr"
    o = oiio.ImageOutput.create(str(src))
    o.open(str(src), oiio.ImageSpec(big.shape[1], big.shape[0], 3, "float"))
    o.write_image(big)
    o.close()
    del a, big

    print(f"load average before: {os.getloadavg()[0]:.2f} (2 cores); best of {RUNS}, warm, wall s (CPU s)")
    print(f"OpenImageIO {oiio.__version__}, threads attribute {oiio.get_int_attribute('threads')}; "
          f"BAKE_THREADS {runtime.thread_count()}")
    rows = []
    w, c, (pixels, info) = best(lambda: read_image(src))
    rows.append(("read", w, c))
    w, c, _ = best(lambda: apply_policy(pixels, "error", str(src)))
    rows.append(("check", w, c))
    w, c, env = best(lambda: ingest._to_envmap(pixels, None, str(src), dict(info)))
    rows.append(("envmap", w, c))
    w, c, out = best(lambda: resample(env, "cube", 512))
    rows.append(("resample", w, c))
    w, c, _ = best(lambda: mean_error([out], env))
    rows.append(("sums", w, c))
    dst = tmp / "out.hdr"
    w, c, _ = best(lambda: write_envmap(str(dst), out, packing="hcross"))
    rows.append(("write .hdr", w, c))
    for ext, kw in ((".exr", {}), (".exr rgba32f", {"fmt": "rgba32f"})):
        w, c, _ = best(lambda: write_envmap(str(tmp / "out.exr"), out, packing="hcross", **kw))
        rows.append((f"write {ext}", w, c))

    def command(argv):
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
            try:
                bake_main(argv)
            except SystemExit as exc:
                if exc.code:
                    raise RuntimeError(f"{argv}: {buf.getvalue()}") from None

    jobs = {
        ".hdr": ["convert", str(src), str(tmp / "c.hdr"), "--to", "hcross", "--size", "512"],
        ".exr": ["convert", str(src), str(tmp / "c.exr"), "--to", "hcross", "--size", "512"],
        ".ktx2": ["convert", str(src), str(tmp / "c.ktx2"), "--to", "cube", "--size", "512"],
    }
    whole = []
    for name, argv in jobs.items():
        w, c, _ = best(lambda: command(argv))
        whole.append((name, w, c))

    print()
    print("| stage (2048x1024 lat-long -> 512 cube) | wall s | CPU s |")
    print("|---|---:|---:|")
    for name, w, c in rows:
        print(f"| {name} | {w:.4f} | {c:.3f} |")
    print()
    print("| whole `bake convert` in-process (as a worker request runs it) | wall s | CPU s |")
    print("|---|---:|---:|")
    for name, w, c in whole:
        print(f"| 2048x1024 .hdr -> 512 cube {name} | {w:.4f} | {c:.3f} |")

    # memory: one more command under tracemalloc (numpy reports its buffers to it)
    from bake.resample.chain import PAD, level_layout

    held_in = pixels.nbytes
    held_out = out.data.nbytes
    shapes, offsets = level_layout(env.faces, env.height, env.width)
    lh, lw = shapes[-1]
    held_chain = (offsets[-1] + env.faces * (lh + 2 * PAD) * (lw + 2 * PAD)) * 12  # vec3 float32 texels
    mib = 1 << 20
    print()
    held = held_in + held_out + held_chain
    print(f"images held: input {held_in / mib:.1f} MiB + output {held_out / mib:.1f} MiB + chain {held_chain / mib:.1f} MiB "
          f"= {held / mib:.1f} MiB")
    peaks = {".hdr": jobs[".hdr"], ".ktx2": jobs[".ktx2"],
             ".ktx2 rgba32f": jobs[".ktx2"] + ["--format", "rgba32f"],
             ".dds": ["convert", str(src), str(tmp / "c.dds"), "--to", "cube", "--size", "512"],
             ".ktx2 bc6h": jobs[".ktx2"] + ["--format", "bc6h"]}
    for name, argv in peaks.items():
        command(argv)  # warm (the .ktx2 rgba32f / .dds / bc6h ones have not run yet)
        tracemalloc.start()
        command(argv)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        print(f"traced peak of one in-process {name} convert: {peak / mib:.1f} MiB ({peak / held:.2f}x the images held)")
    print(f"RSS: interpreter + numpy + OpenImageIO {base_rss:.0f} MiB, + bake + warp + kernels {imports_rss:.0f} MiB, "
          f"peak of this run {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    import shutil

    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
