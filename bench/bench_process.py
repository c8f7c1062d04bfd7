"""Benchmark: bake as a whole process (how build systems and CI call it), warm caches, side by
side with py360convert's process, and through the persistent worker (`bake worker`).

Jobs (issue 20's table), each a fresh process with its interpreter start-up, imports, read, work
and write:
  convert   a 2048x1024 lat-long .hdr -> 512 cube (.hdr cross out)  | py360convert e2c (dice .hdr)
  cross     that 512 cube cross .hdr -> 2048x1024 lat-long .hdr     | py360convert c2e
  sh        SH (sh2) coefficients of a 1k panorama -> .json         | (py360convert has none)
The 2048x1024 input is a 1k panorama of ../shared/data upsampled 2x by pixel repetition (written
once per run, OpenImageIO). py360convert's process reads and writes with OpenImageIO too (the
same reader bake uses), bilinear, single-threaded numpy/scipy. cmft (the C++ reference of the
issue) is timed when a `cmft` binary is on the PATH; it is not on this machine (and cannot be
built here), so its column is then "-".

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
process rows. The load average is printed before and after. Ratios: py360convert's time over
bake's (> 1: bake faster).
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
sys.path.insert(0, str(ROOT))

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


# ---------------------------------------------------------------------------- bake server rows
def _server_cpu(pid):
    """CPU seconds of the server and of the request processes it has reaped (utime, stime, cutime,
    cstime of /proc/<pid>/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return sum(int(x) for x in fields[11:15]) / os.sysconf("SC_CLK_TCK")


def _best_of(fn, runs):
    return min(fn() for _ in range(runs))


def server_rows(jobs, labels, rows, commands, tmp, t_procs, c_procs):
    """The same jobs as whole `bake` processes that are thin clients of one `bake server` (the
    console script, BAKE_SERVER=require, a private BAKE_SERVER_DIR), beside the in-process
    (BAKE_SERVER=off) and py360convert processes of `rows`; the client's own overhead; and the
    50-asset build as 100 client processes. CPU: the client's plus the request's (reaped by the
    server: its cutime/cstime)."""
    folder = tempfile.mkdtemp(prefix="bench-srv-", dir="/tmp")
    env = {**os.environ, "BAKE_SERVER_DIR": folder, "BAKE_SERVER": "require"}
    start = subprocess.run([*BAKE, "server", "start", "--idle-timeout", "900"], env=env, capture_output=True, text=True)
    if start.returncode:
        print(f"\nbake server: did not start: {start.stderr.strip()}")
        return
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
              "py360convert process | py360 / server | in-process / server |")
        print("|---|---:|---:|---:|---:|---:|")
        for name, bw, bc, pw, pc, _, _ in rows:
            sw, sc = via(jobs[name][0])
            py = "-" if pw is None else f"{pw:.3f} ({pc:.2f})"
            print(f"| {labels[name]} | {bw:.3f} ({bc:.2f}) | {sw:.3f} ({sc:.2f}) | {py} | {ratio(pw, sw)} | "
                  f"{ratio(bw, sw)} ({ratio(bc, sc)} CPU) |")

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
        print(f"\noutputs through the server and of the in-process runs byte-identical: {same}")
    finally:
        subprocess.run([*BAKE, "server", "stop"], env=env, capture_output=True)
        shutil.rmtree(folder, ignore_errors=True)


def ratio(a, b):
    return "-" if a is None or b is None else f"{a / b:.2f}x"


def main():
    panos = sorted((DATA / "latlong").glob("*_1k.hdr"))
    if not panos:
        print(f"bench_process: no 1k panoramas in {DATA / 'latlong'} (../shared/data absent): nothing measured")
        return
    import numpy as np
    import OpenImageIO as oiio

    cmft = shutil.which("cmft")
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

        print(f"load average before: {os.getloadavg()[0]:.1f} (2 cores); best of {RUNS}, wall seconds "
              "(CPU seconds of the process)", flush=True)
        w = Worker()
        rows = []
        for name, (b, p) in jobs.items():  # bake process, py360convert process, worker request
            bw, bc = best([*BAKE, *b])
            pw, pc = best([sys.executable, "-c", PY360, *p]) if p else (None, None)
            ww, wc = w.best(b)
            rows.append((name, bw, bc, pw, pc, ww, wc))
        print()
        print(f"| job, warm | bake process | py360convert process | cmft process | py360 / bake | bake worker request "
              f"| bake process / worker |")
        print("|---|---:|---:|---:|---:|---:|---:|")
        labels = {"convert": "2048x1024 lat-long -> 512 cube (.hdr)", "cross": "512 cube cross -> 2048x1024 lat-long",
                  "sh": "SH (sh2) of a 1k panorama"}
        for name, bw, bc, pw, pc, ww, wc in rows:
            py = "-" if pw is None else f"{pw:.3f} ({pc:.2f})"
            print(f"| {labels[name]} | {bw:.3f} ({bc:.2f}) | {py} | {'-' if not cmft else 'see below'} | "
                  f"{ratio(pw, bw)} ({ratio(pc, bc)} CPU) | {ww:.3f} ({wc:.2f}) | {ratio(bw, ww)} ({ratio(bc, wc)} CPU) |")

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
        print()
        print(f"| {ASSETS}-asset build (each: 256 cube .exr + SH .json) | seconds (CPU) | per asset | processes / worker |")
        print("|---|---:|---:|---:|")
        print(f"| {2 * ASSETS} bake processes, one after the other | {t_procs:.2f} ({c_procs:.1f}) | {t_procs / ASSETS:.3f} | 1.00x |")
        print(f"| one bake worker, {2 * ASSETS} requests | {t_worker:.2f} ({c_worker:.1f}) | {t_worker / ASSETS:.3f} | "
              f"{t_procs / t_worker:.2f}x ({c_procs / c_worker:.2f}x CPU) |")
        print(f"| cmft, {ASSETS} processes | {'-' if not cmft else 'not scripted'} | | |")
        print(f"\noutputs of the worker and of the processes byte-identical: {same}")
        server_rows(jobs, labels, rows, commands, tmp, t_procs, c_procs)
        print(f"cmft: {'found at ' + cmft + ' (not scripted here)' if cmft else 'not installed on this machine (no binary, cannot be built here): column left out'}")
        print(f"load average after: {os.getloadavg()[0]:.1f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
