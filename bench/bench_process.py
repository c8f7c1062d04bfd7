"""Benchmark: bake as a whole process (how build systems and CI call it), warm caches, side by
side with py360convert's process, and through the persistent worker (`bake worker`).

Jobs (issue 20's table), each a fresh process with its interpreter start-up, imports, read, work
and write:
  convert   a 2048x1024 lat-long .hdr -> 512 cube (.hdr cross out)  | py360convert e2c (dice .hdr)
  cross     that 512 cube cross .hdr -> 2048x1024 lat-long .hdr     | py360convert c2e
  sh        SH (sh2) coefficients of a 1k panorama -> .json         | (py360convert has none)
The 2048x1024 input is a 1k panorama of ../shared/data upsampled 2x by pixel repetition (written
once per run, OpenImageIO). py360convert's process reads and writes with OpenImageIO too (the
same reader bake uses), bilinear, single-threaded numpy/scipy.

cmft (github.com/dariomanesku/cmft, the C++ peer of the issue; build it with tools/build_cmft.sh,
docs/peers.md) is timed when found: $BAKE_CMFT, else <bake's cache folder>/peers/cmft/cmft (where
tools/build_cmft.sh puts it), else `cmft` on the PATH; otherwise its columns are "-". Its jobs:
  convert   cmft --input pano2k.hdr --filter none --dstFaceSize 512 --output0params hdr,rgbe,hcross
  cross     cmft --input <cmft's own 512 hcross .hdr> --filter none --output0params hdr,rgbe,latlong
            (a lat-long out of cmft is 4 x 2 faces: a 512 cube gives 2048x1024)
  sh        cmft --input <1k panorama> --filter shcoeffs (always 25 coefficients, band 4, as a .c file)
  50 assets cmft --filter none --dstFaceSize 256 --output0params dds,rgba32f,cubemap (cmft writes no
            .exr: float32 DDS is its uncompressed float cube) + cmft --filter shcoeffs: 100 processes
each with --silent (cmft prints progress otherwise). cmft writes .hdr without run-length encoding
(a 2048x1536 cross: 12.6 MB), reads with its own RGBE reader, resamples bilinearly on one thread;
the outputs' sizes are checked once (a wrong command line fails the bench, it is not timed).

Worker rows: the same jobs as requests to one `bake worker --persistent_worker` (warm: after one
request of each), the per-request overhead (the round trip of `bake info procedural:uniform:size=8`,
whose own work is ~1 ms in-process, and of a request answered without running anything: a
malformed line), and a 50-asset build (50 1k panoramas, cycled over the 12 in ../shared/data, each
-> 256 cube .exr (float) + SH .json: 100 commands) through one worker vs 100 bake processes, one after the
other both ways.

Server rows (`bake server`, docs/server.md): the same jobs as whole `bake` processes that are
thin clients of one server (BAKE_SERVER=require, a private BAKE_SERVER_DIR) beside the in-process
ones (BAKE_SERVER=off: every other bake row), the client's overhead (`python -c pass`, `import
bake.client`, `bake --version` through the server), and the 50-asset build as 100 client processes.

Times are the best of RUNS wall-clock runs (the load of the other engineers on the 2 shared cores
disturbs medians more than minima); the CPU time (user + sys of the child) is printed beside the
process rows. The load average is printed before and after. Ratios: the peer's time over bake's
(> 1: bake faster). The last table puts every way of running a job side by side, as ratios to
cmft's process (< 1: faster than cmft).

Radiance (only with BENCH_RADIANCE=N: best of N runs; cmft takes ~1 min a run here): `bake
specular` of a 1k panorama at 256 (GGX, production preset, rgba16f .dds, 9 mips) beside cmft's
radiance filter of the same panorama (`--filter radiance --srcFaceSize 256 --dstFaceSize 256
--excludeBase false --mipCount 9 --glossScale 10 --glossBias 1 --lightingModel blinnbrdf
--useOpenCL false --numCpuProcessingThreads <cores>`, dds,rgba16f,cubemap). Time only: cmft's
lobe is a cosine power (Blinn-Phong here, exponent 2^(10 g + 1) / 4 + 1 at glossiness g = 1 -
mip / 8), integrated exactly over the texels inside the lobe's angle; bake's is GGX, importance
sampled; no mapping between the two is applied, so their outputs are not compared.

  .venv/bin/python bench/bench_process.py      (BENCH_RUNS, default 5; BENCH_ASSETS, default 50;
                                               CODE=DIR runs a copy of bake/ and kernels/ in DIR;
                                               BENCH_RADIANCE=N adds the radiance rows)
"""

import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# CODE=DIR: run the bake in DIR (e.g. a `git archive HEAD bake kernels` copy, so that others' edits
# of the checkout do not break or change a long run), through PYTHONPATH for every bake process
CODE = Path(os.environ["CODE"]).resolve() if os.environ.get("CODE") else ROOT
if CODE != ROOT:
    os.environ["PYTHONPATH"] = os.pathsep.join(x for x in (str(CODE), os.environ.get("PYTHONPATH")) if x)
sys.path.insert(0, str(CODE))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _peers import cmft_argv, cmft_commit, find_cmft  # noqa: E402

DATA = Path(os.environ.get("BAKE_SHARED_DATA", ROOT.parent / "shared" / "data"))
BAKE = [str(ROOT / ".venv" / "bin" / "bake")] if (ROOT / ".venv" / "bin" / "bake").exists() else [sys.executable, "-m", "bake"]
RUNS = int(os.environ.get("BENCH_RUNS", "5"))
os.environ["BAKE_SERVER"] = "off"  # the bake process rows are processes (a running `bake server` must not serve them)
ASSETS = int(os.environ.get("BENCH_ASSETS", "50"))

PY360 = r"""
import sys
import numpy as np
import OpenImageIO as oiio
import py360convert
mode, src, dst, size = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
img = oiio.ImageInput.open(src); a = img.read_image(format="float")[..., :3]; img.close()
if mode == "e2c":
    out = py360convert.e2c(a, face_w=size, mode="bilinear", cube_format="dice")
else:
    out = py360convert.c2e(a, h=size // 2, w=size, mode="bilinear", cube_format="dice")
out = np.ascontiguousarray(out, dtype=np.float32)
o = oiio.ImageOutput.create(dst)
o.open(dst, oiio.ImageSpec(out.shape[1], out.shape[0], 3, "float")); o.write_image(out); o.close()
"""


def timed(argv, **kw):
    """(wall seconds, child CPU seconds) of one process; fails loudly on a non-zero status."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(argv, capture_output=True, text=True, **kw)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode:
        raise SystemExit(f"bench: {' '.join(argv)} failed ({p.returncode}): {p.stderr.strip()[-500:]}")
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def best(argv, runs=RUNS):
    got = [timed(argv) for _ in range(runs)]
    return min(w for w, _ in got), min(c for _, c in got)


class Worker:
    def __init__(self):
        self.proc = subprocess.Popen([*BAKE, "worker", "--persistent_worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)

    def raw(self, line: bytes):
        self.proc.stdin.write(line + b"\n")
        self.proc.stdin.flush()
        return json.loads(self.proc.stdout.readline())

    def cpu(self):
        """CPU seconds (user + sys) the worker process has used so far."""
        fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def run(self, argv):
        t0 = time.perf_counter()
        r = self.raw(json.dumps({"arguments": argv, "requestId": 0}).encode())
        if r["exitCode"] != 0 and argv:
            raise SystemExit(f"bench: worker {' '.join(argv)} failed: {r['output'].strip()[-500:]}")
        return time.perf_counter() - t0

    def best(self, argv, runs=RUNS):
        """(best wall seconds, best CPU seconds) of a request, after one to warm it."""
        self.run(argv)  # warm: the first request of a kind loads its modules
        got = []
        for _ in range(runs):
            c0 = self.cpu()
            got.append((self.run(argv), self.cpu() - c0))
        return min(w for w, _ in got), min(c for _, c in got)

    def close(self):
        self.proc.stdin.close()
        self.proc.wait()


def fmt(x):
    return "-" if x is None else f"{x:.3f}"


def cell(wall, cpu):
    return "-" if wall is None else f"{wall:.3f} ({cpu:.2f})"


def side_by_side(labels, rows, peer, srv, build):
    """Every way of running each job in one table, as ratios to cmft's process (< 1: faster than
    cmft; wall time of the best run, the CPU ratio in brackets)."""
    t_procs, c_procs, t_worker, c_worker, t_cmft, c_cmft = build
    srv_jobs, t_srv, c_srv = srv if srv else ({}, None, None)

    def vs(w, c, cw, cc):
        return "-" if w is None else f"{w:.3f} ({c:.2f}) = {ratio(w, cw)} ({ratio(c, cc)} CPU)"

    print()
    print("| job, warm: seconds (CPU) = time / cmft's | bake process | bake through `bake server` | "
          "bake worker request | py360convert process | cmft process |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, bw, bc, pw, pc, ww, wc in rows:
        cw, cc = peer[name]
        sw, sc = srv_jobs.get(name, (None, None))
        print(f"| {labels[name]} | {vs(bw, bc, cw, cc)} | {vs(sw, sc, cw, cc)} | {vs(ww, wc, cw, cc)} | "
              f"{vs(pw, pc, cw, cc)} | {cell(cw, cc)} |")
    print(f"| {ASSETS}-asset build ({2 * ASSETS} commands) | {vs(t_procs, c_procs, t_cmft, c_cmft)} | "
          f"{vs(t_srv, c_srv, t_cmft, c_cmft)} | {vs(t_worker, c_worker, t_cmft, c_cmft)} | - | {cell(t_cmft, c_cmft)} |")


# ---------------------------------------------------------------------------- bake server rows
def _server_cpu(pid):
    """CPU seconds of the server and of the request processes it has reaped (utime, stime, cutime,
    cstime of /proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return sum(int(x) for x in fields[11:15]) / os.sysconf("SC_CLK_TCK")


def _best_of(fn, runs):
    return min(fn() for _ in range(runs))


def server_rows(jobs, labels, rows, commands, tmp, t_procs, c_procs, peer, t_cmft, c_cmft):
    """The same jobs as whole `bake` processes that are thin clients of one `bake server` (the
    console script, BAKE_SERVER=require, a private BAKE_SERVER_DIR), beside the in-process
    (BAKE_SERVER=off) and py360convert processes of `rows`; the client's own overhead; and the
    50-asset build as 100 client processes. CPU: the client's plus the request's (reaped by the
    server: its cutime/cstime). Returns ({job: (wall, CPU)}, 50-asset wall, CPU), or None if the
    server did not start."""
    folder = tempfile.mkdtemp(prefix="bench-srv-", dir="/tmp")
    env = {**os.environ, "BAKE_SERVER_DIR": folder, "BAKE_SERVER": "require"}
    start = subprocess.run([*BAKE, "server", "start", "--idle-timeout", "900"], env=env, capture_output=True, text=True)
    if start.returncode:
        print(f"\nbake server: did not start: {start.stderr.strip()}")
        return None
    pid = int(start.stdout.split("pid ")[1].split(",")[0])
    try:
        def via(argv, runs=RUNS):
            got = []
            for _ in range(runs):
                c0 = _server_cpu(pid)
                w, c = timed([*BAKE, *argv], env=env)
                got.append((w, c + _server_cpu(pid) - c0))
            return min(w for w, _ in got), min(c for _, c in got)

        for b, _ in jobs.values():
            subprocess.run([*BAKE, *b], env=env, check=True, capture_output=True)  # warm: plans, page cache
        print()
        print("| job, warm, whole process | bake in-process (BAKE_SERVER=off) | bake through `bake server` | "
              "py360convert process | cmft process | py360 / server | cmft / server | in-process / server |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|")
        got = {}
        for name, bw, bc, pw, pc, _, _ in rows:
            sw, sc = got[name] = via(jobs[name][0])
            cw, cc = peer[name]
            print(f"| {labels[name]} | {bw:.3f} ({bc:.2f}) | {sw:.3f} ({sc:.2f}) | {cell(pw, pc)} | {cell(cw, cc)} | "
                  f"{ratio(pw, sw)} | {ratio(cw, sw)} ({ratio(cc, sc)} CPU) | {ratio(bw, sw)} ({ratio(bc, sc)} CPU) |")

        n = 4 * RUNS
        py_pass = _best_of(lambda: timed([sys.executable, "-c", "pass"])[0], n)
        py_client = _best_of(lambda: timed([sys.executable, "-c", "import bake.client"])[0], n)
        version_srv = _best_of(lambda: timed([*BAKE, "--version"], env=env)[0], n)
        off = {**env, "BAKE_SERVER": "off"}
        version_off = _best_of(lambda: timed([*BAKE, "--version"], env=off)[0], n)
        tiny = ["info", "procedural:uniform:size=8"]
        tiny_srv = _best_of(lambda: timed([*BAKE, *tiny], env=env)[0], n)
        tiny_off = _best_of(lambda: timed([*BAKE, *tiny], env=off)[0], n)
        nosrv = {**env, "BAKE_SERVER": "", "BAKE_SERVER_DIR": folder + "-none"}
        version_nosrv = _best_of(lambda: timed([*BAKE, "--version"], env=nosrv)[0], n)
        print()
        print(f"| bake server client overhead (best of {n}) | seconds |")
        print("|---|---:|")
        print(f"| `python -c pass` (the interpreter's start-up, site, the editable finder) | {py_pass:.4f} |")
        print(f"| `python -c 'import bake.client'` | {py_client:.4f} |")
        print(f"| `bake --version` through the server (the request's own work ~1 ms: the round trip) | {version_srv:.4f} |")
        print(f"| client overhead over `python -c pass` (= the line above minus the first) | {version_srv - py_pass:.4f} |")
        print(f"| `bake --version` in-process (BAKE_SERVER=off) | {version_off:.4f} |")
        print(f"| `bake --version`, no server running (the failed connect, then in-process) | {version_nosrv:.4f} |")
        print(f"| `bake info procedural:uniform:size=8` through the server / in-process | {tiny_srv:.4f} / {tiny_off:.4f} |")

        t0, c0, c_cli = time.perf_counter(), _server_cpu(pid), 0.0
        for argv in commands("s"):
            c_cli += timed([*BAKE, *argv], env=env)[1]
        t_srv = time.perf_counter() - t0
        c_srv = c_cli + _server_cpu(pid) - c0
        same = all((tmp / f"s{i}_cube.exr").read_bytes() == (tmp / f"p{i}_cube.exr").read_bytes()
                   and (tmp / f"s{i}_sh.json").read_bytes() == (tmp / f"p{i}_sh.json").read_bytes()
                   for i in range(ASSETS))
        print()
        print(f"| {ASSETS}-asset build (each: 256 cube .exr + SH .json) | seconds (CPU) | per asset | processes / server |")
        print("|---|---:|---:|---:|")
        print(f"| {2 * ASSETS} bake processes in-process (above) | {t_procs:.2f} ({c_procs:.1f}) | {t_procs / ASSETS:.3f} | 1.00x |")
        print(f"| {2 * ASSETS} bake processes through one bake server | {t_srv:.2f} ({c_srv:.1f}) | {t_srv / ASSETS:.3f} | "
              f"{t_procs / t_srv:.2f}x ({c_procs / c_srv:.2f}x CPU) |")
        if t_cmft is not None:
            print(f"| {2 * ASSETS} cmft processes (above) | {t_cmft:.2f} ({c_cmft:.1f}) | {t_cmft / ASSETS:.3f} | "
                  f"{t_procs / t_cmft:.2f}x ({c_procs / c_cmft:.2f}x CPU) |")
        print(f"\noutputs through the server and of the in-process runs byte-identical: {same}")
        return got, t_srv, c_srv
    finally:
        subprocess.run([*BAKE, "server", "stop"], env=env, capture_output=True)
        shutil.rmtree(folder, ignore_errors=True)


def ratio(a, b):
    return "-" if a is None or b is None else f"{a / b:.2f}x"


def radiance_rows(cmft, pano, tmp, runs):
    """`bake specular` 256 vs cmft's radiance filter 256 (9 mips) as whole processes, best of runs."""
    cores = str(os.cpu_count() or 1)
    spec = [*BAKE, "specular", str(pano), str(tmp / "b_spec.dds"), "--size", "256", "--format", "rgba16f"]
    rad = [*cmft_argv(cmft, pano, tmp / "c_rad", filter_="radiance", face=256, params="dds,rgba16f,cubemap"),
           "--srcFaceSize", "256", "--excludeBase", "false", "--mipCount", "9", "--glossScale", "10",
           "--glossBias", "1", "--lightingModel", "blinnbrdf", "--useOpenCL", "false",
           "--numCpuProcessingThreads", cores]
    subprocess.run(spec, check=True, capture_output=True)  # warm: kernels, page cache
    bw, bc = best(spec, runs)
    cw, cc = best(rad, runs)
    size = (tmp / "c_rad.dds").stat().st_size
    if size < 6 * 256 * 256 * 8:  # at least mip 0 of a 256 rgba16f cube
        raise SystemExit(f"bench: cmft's c_rad.dds is {size} bytes (expected a 256 rgba16f cube with mips)")
    print()
    print(f"| radiance of a 1k panorama, 256 cube, 9 mips, best of {runs} | seconds (CPU) | cmft / bake |")
    print("|---|---:|---:|")
    print(f"| `bake specular --size 256` (GGX, production, {cores} threads) | {bw:.2f} ({bc:.1f}) | 1.00x |")
    print(f"| cmft `--filter radiance` (blinnbrdf, glossScale 10, glossBias 1, {cores} threads) | {cw:.2f} ({cc:.1f}) | "
          f"{ratio(cw, bw)} ({ratio(cc, bc)} CPU) |")


def check_cmft(tmp):
    """The outputs of the warm-up cmft runs have the sizes the jobs ask for: a command line cmft
    understood differently (it ignores unknown options) fails here, before anything is timed."""
    import OpenImageIO as oiio

    def size(path):
        img = oiio.ImageInput.open(str(path))
        if img is None:
            raise SystemExit(f"bench: cmft wrote no readable {path}")
        spec = img.spec()
        img.close()
        return spec.width, spec.height

    want = {"c_cube.hdr": (2048, 1536), "c_ll.hdr": (2048, 1024), "c_cross.hdr": (2048, 1536)}
    for name, wh in want.items():
        got = size(tmp / name)
        if got != wh:
            raise SystemExit(f"bench: cmft's {name} is {got[0]}x{got[1]} (expected {wh[0]}x{wh[1]})")
    sh = (tmp / "c_sh.c").read_text()
    if sh.count("{") - 1 != 25:  # 25 triples (bands 0-4) inside the array's braces
        raise SystemExit("bench: cmft's c_sh.c does not hold 25 SH coefficients")
    dds = (tmp / "c_a0.dds").stat().st_size
    if dds != 128 + 6 * 256 * 256 * 16:  # header + 6 faces of 256^2 RGBA float32, one mip
        raise SystemExit(f"bench: cmft's c_a0.dds is {dds} bytes (expected a 256 rgba32f cube, one mip)")


def main():
    panos = sorted((DATA / "latlong").glob("*_1k.hdr"))
    if not panos:
        print(f"bench_process: no 1k panoramas in {DATA / 'latlong'} (../shared/data absent): nothing measured")
        return
    import numpy as np
    import OpenImageIO as oiio

    cmft = find_cmft()
    tmp = Path(tempfile.mkdtemp(prefix="bench-process-"))
    try:
        img = oiio.ImageInput.open(str(panos[0]))
        a = img.read_image(format="float")[..., :3]
        img.close()
        big = np.ascontiguousarray(np.repeat(np.repeat(a, 2, 0), 2, 1), np.float32)  # 2048x1024
        src2k = tmp / "pano2k.hdr"
        o = oiio.ImageOutput.create(str(src2k))
        o.open(str(src2k), oiio.ImageSpec(big.shape[1], big.shape[0], 3, "float"))
        o.write_image(big)
        o.close()
        cross = tmp / "cross512.hdr"
        jobs = {
            "convert": (["convert", str(src2k), str(tmp / "b_cube.hdr"), "--to", "hcross", "--size", "512"],
                        ["e2c", str(src2k), str(tmp / "p_cube.hdr"), "512"]),
            "cross": (["convert", str(cross), str(tmp / "b_ll.hdr"), "--to", "latlong", "--size", "2048"],
                      ["c2e", str(tmp / "p_cross.hdr"), str(tmp / "p_ll.hdr"), "2048"]),
            "sh": (["irradiance", str(panos[0]), str(tmp / "b_sh.json"), "--basis", "sh2"], None),
        }
        # the cross inputs (each tool reads its own kind of cross), and one run of everything: warm caches
        subprocess.run([*BAKE, "convert", str(src2k), str(cross), "--to", "hcross", "--size", "512"], check=True,
                       capture_output=True)
        subprocess.run([sys.executable, "-c", PY360, "e2c", str(src2k), str(tmp / "p_cross.hdr"), "512"], check=True)
        for b, p in jobs.values():
            subprocess.run([*BAKE, *b], check=True, capture_output=True)
            if p:
                subprocess.run([sys.executable, "-c", PY360, *p], check=True)
        cmft_jobs = {}
        if cmft:  # cmft reads its own cross (as py360convert does), made once here
            cmft_jobs = {
                "convert": cmft_argv(cmft, src2k, tmp / "c_cube", face=512, params="hdr,rgbe,hcross"),
                "cross": cmft_argv(cmft, tmp / "c_cross.hdr", tmp / "c_ll", params="hdr,rgbe,latlong"),
                "sh": cmft_argv(cmft, panos[0], tmp / "c_sh", filter_="shcoeffs"),
            }
            subprocess.run(cmft_argv(cmft, src2k, tmp / "c_cross", face=512, params="hdr,rgbe,hcross"), check=True,
                           capture_output=True)
            for argv in [*cmft_jobs.values(), cmft_argv(cmft, panos[0], tmp / "c_a0", face=256,
                                                        params="dds,rgba32f,cubemap")]:
                timed(argv)
            check_cmft(tmp)

        print(f"code: {CODE}; cmft: {cmft or '-'}", flush=True)
        print(f"load average before: {os.getloadavg()[0]:.1f} (2 cores); best of {RUNS}, wall seconds "
              "(CPU seconds of the process)", flush=True)
        w = Worker()
        rows, peer = [], {}
        for name, (b, p) in jobs.items():  # bake process, py360convert process, cmft process, worker request
            bw, bc = best([*BAKE, *b])
            pw, pc = best([sys.executable, "-c", PY360, *p]) if p else (None, None)
            peer[name] = best(cmft_jobs[name]) if cmft else (None, None)
            ww, wc = w.best(b)
            rows.append((name, bw, bc, pw, pc, ww, wc))
        print()
        print("| job, warm | bake process | py360convert process | cmft process | py360 / bake | cmft / bake "
              "| bake worker request | bake process / worker | cmft / worker |")
        print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        labels = {"convert": "2048x1024 lat-long -> 512 cube (.hdr)", "cross": "512 cube cross -> 2048x1024 lat-long",
                  "sh": "SH (sh2) of a 1k panorama"}
        for name, bw, bc, pw, pc, ww, wc in rows:
            cw, cc = peer[name]
            print(f"| {labels[name]} | {bw:.3f} ({bc:.2f}) | {cell(pw, pc)} | {cell(cw, cc)} | "
                  f"{ratio(pw, bw)} ({ratio(pc, bc)} CPU) | {ratio(cw, bw)} ({ratio(cc, bc)} CPU) | {ww:.3f} ({wc:.2f}) | "
                  f"{ratio(bw, ww)} ({ratio(bc, wc)} CPU) | {ratio(cw, ww)} ({ratio(cc, wc)} CPU) |")

        # per-request overhead
        tiny = ["info", "procedural:uniform:size=8"]
        w.run(tiny)
        c0 = w.cpu()
        rt = [w.run(tiny) for _ in range(200)]
        rt_cpu = w.cpu() - c0
        t0 = time.perf_counter()
        for _ in range(200):
            w.raw(b"not a request")
        malformed = (time.perf_counter() - t0) / 200
        from bake.cli import main as bake_main

        def inproc():
            import contextlib
            import io

            buf = io.StringIO()
            t = time.perf_counter()
            with contextlib.redirect_stdout(buf):
                try:
                    bake_main(tiny)
                except SystemExit:
                    pass
            return time.perf_counter() - t

        inproc()
        own = statistics.median(inproc() for _ in range(50))
        pw_tiny, _ = best([*BAKE, *tiny])
        print()
        print("| worker per-request overhead | seconds |")
        print("|---|---:|")
        print(f"| round trip of `bake info procedural:uniform:size=8` (median of 200) | {statistics.median(rt):.4f} |")
        print(f"| the same, worker CPU per request (mean of 200) | {rt_cpu / 200:.4f} |")
        print(f"| the same command called in-process (median of 50) | {own:.4f} |")
        print(f"| overhead = round trip - in-process | {statistics.median(rt) - own:.4f} |")
        print(f"| round trip of a malformed line (protocol only, mean of 200) | {malformed:.4f} |")
        print(f"| the same `bake info` as a process (best of {RUNS}) | {pw_tiny:.3f} |")

        # 50 assets: worker vs processes
        assets = [(panos[i % len(panos)], i) for i in range(ASSETS)]

        def commands(prefix):
            out = []
            for src, i in assets:
                out.append(["convert", str(src), str(tmp / f"{prefix}{i}_cube.exr"), "--to", "cube", "--size", "256",
                            "--format", "rgba32f"])
                out.append(["irradiance", str(src), str(tmp / f"{prefix}{i}_sh.json"), "--basis", "sh2"])
            return out

        t0, c0 = time.perf_counter(), w.cpu()
        for argv in commands("w"):
            w.run(argv)
        t_worker, c_worker = time.perf_counter() - t0, w.cpu() - c0
        t0, c_procs = time.perf_counter(), 0.0
        for argv in commands("p"):
            c_procs += timed([*BAKE, *argv])[1]
        t_procs = time.perf_counter() - t0
        same = all((tmp / f"w{i}_cube.exr").read_bytes() == (tmp / f"p{i}_cube.exr").read_bytes()
                   and (tmp / f"w{i}_sh.json").read_bytes() == (tmp / f"p{i}_sh.json").read_bytes() for _, i in assets)
        w.close()
        t_cmft = c_cmft = None
        if cmft:  # the same 50 assets as 100 cmft processes: 256 float cube (.dds) + SH (.c)
            t0, c_cmft = time.perf_counter(), 0.0
            for src, i in assets:
                c_cmft += timed(cmft_argv(cmft, src, tmp / f"c{i}_cube", face=256, params="dds,rgba32f,cubemap"))[1]
                c_cmft += timed(cmft_argv(cmft, src, tmp / f"c{i}_sh", filter_="shcoeffs"))[1]
            t_cmft = time.perf_counter() - t0
        print()
        print(f"| {ASSETS}-asset build (each: 256 cube .exr + SH .json) | seconds (CPU) | per asset | processes / worker |")
        print("|---|---:|---:|---:|")
        print(f"| {2 * ASSETS} bake processes, one after the other | {t_procs:.2f} ({c_procs:.1f}) | {t_procs / ASSETS:.3f} | 1.00x |")
        print(f"| one bake worker, {2 * ASSETS} requests | {t_worker:.2f} ({c_worker:.1f}) | {t_worker / ASSETS:.3f} | "
              f"{t_procs / t_worker:.2f}x ({c_procs / c_worker:.2f}x CPU) |")
        if cmft:
            print(f"| {2 * ASSETS} cmft processes (256 rgba32f .dds cube + SH .c each) | {t_cmft:.2f} ({c_cmft:.1f}) | "
                  f"{t_cmft / ASSETS:.3f} | {t_procs / t_cmft:.2f}x ({c_procs / c_cmft:.2f}x CPU) |")
        else:
            print(f"| cmft, {2 * ASSETS} processes | - (no cmft binary: tools/build_cmft.sh) | | |")
        print(f"\noutputs of the worker and of the processes byte-identical: {same}")
        srv = server_rows(jobs, labels, rows, commands, tmp, t_procs, c_procs, peer, t_cmft, c_cmft)
        side_by_side(labels, rows, peer, srv, (t_procs, c_procs, t_worker, c_worker, t_cmft, c_cmft))
        if cmft and int(os.environ.get("BENCH_RADIANCE", "0")) > 0:
            radiance_rows(cmft, panos[0], tmp, int(os.environ["BENCH_RADIANCE"]))
        print(f"\ncmft: {cmft + ' (' + cmft_commit(cmft) + ')' if cmft else 'not found (BAKE_CMFT, <bake cache>/peers/cmft/cmft, PATH; build it with tools/build_cmft.sh): columns left out'}")
        print(f"load average after: {os.getloadavg()[0]:.1f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
