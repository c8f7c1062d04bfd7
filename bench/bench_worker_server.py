"""Benchmark: issue 20's job through `bake worker` and through `bake server`, request by request.

Job: a 2048x1024 lat-long .hdr -> 512 cube cross .hdr (`convert IN OUT --to hcross --size 512`),
the input a 1k panorama of ../shared/data upsampled 2x by pixel repetition. Both run a copy of the code (bake/, kernels/ copied to a temporary folder,
PYTHONPATH) so that edits to the checkout do not stop the server mid-run; `CODE=DIR` runs the
copy in DIR instead (e.g. a `git archive` of an older commit, for a before/after).

- worker: one `bake worker --persistent_worker`, one warm-up request, then RUNS requests (best
  of RUNS): wall = the round trip of one WorkRequest, CPU = the worker's utime + stime over it.
- server: one `bake server start`, one warm-up request (then the server's idle warm-up is waited
  for: `bake server status`), then RUNS client processes one after the other (best of RUNS):
  wall = the client process's life, CPU = the client's + the request's (the server's cutime +
  cstime: the request is its child).

- cmft (the issue's C++ peer, docs/peers.md), when found ($BAKE_CMFT, else where
  tools/build_cmft.sh builds it, else the PATH): the same job as RUNS cmft processes after one
  warm-up (`cmft --input IN --filter none --dstFaceSize 512 --output0params hdr,rgbe,hcross`, best
  of RUNS; CPU = the child's utime + stime); the worker's and server's times are then also given as
  ratios to it (< 1: faster than cmft's process).

Outputs are compared with a BAKE_SERVER=off process's (byte-identical). The load average (2
shared cores) is printed before and after.

  .venv/bin/python bench/bench_worker_server.py        (BENCH_RUNS, default 5; CODE=DIR)
"""

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("BAKE_SHARED_DATA", ROOT.parent / "shared" / "data"))
RUNS = int(os.environ.get("BENCH_RUNS", "5"))
PY = sys.executable
CLIENT = [PY, "-P", "-c", "import sys; sys.argv[0] = 'bake'; from bake.client import main; main()"]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _peers import cmft_argv, cmft_commit, find_cmft  # noqa: E402


def _cpu_of(pid, children=False):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    idx = (11, 12) if not children else (13, 14)  # utime stime / cutime cstime (fields 14-17; [0] is the state)
    return sum(int(fields[i]) for i in idx) / ticks


def _make_input(path):
    import numpy as np
    import OpenImageIO as oiio

    src = DATA / "latlong" / "empty_warehouse_01_1k.hdr"
    img = oiio.ImageInput.open(str(src))
    a = img.read_image(format="float")[..., :3]
    img.close()
    big = np.ascontiguousarray(np.repeat(np.repeat(a, 2, 0), 2, 1), np.float32)
    o = oiio.ImageOutput.create(str(path))
    o.open(str(path), oiio.ImageSpec(big.shape[1], big.shape[0], 3, "float"))
    o.write_image(big)
    o.close()


def worker_rows(env, argv_for):
    p = subprocess.Popen([*CLIENT, "worker", "--persistent_worker"], env=env, stdin=subprocess.PIPE,
                         stdout=subprocess.PIPE, text=True)
    got = []
    try:
        for i in range(RUNS + 1):
            c0, t0 = _cpu_of(p.pid), time.perf_counter()
            p.stdin.write(json.dumps({"arguments": argv_for(f"w{i}"), "requestId": 0}) + "\n")
            p.stdin.flush()
            resp = json.loads(p.stdout.readline())
            w, c = time.perf_counter() - t0, _cpu_of(p.pid) - c0
            if resp.get("exitCode"):
                raise RuntimeError(resp.get("output"))
            if i:
                got.append((w, c))
    finally:
        p.stdin.close()
        p.wait(timeout=60)
    return got


def server_rows(env, argv_for):
    r = subprocess.run([*CLIENT, "server", "start", "--idle-timeout", "600"], env=env, capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError(r.stdout + r.stderr)
    status = lambda: json.loads(subprocess.run([*CLIENT, "server", "status", "--json"], env=env,  # noqa: E731
                                               capture_output=True, text=True).stdout)
    pid = status()["pid"]
    got = []
    try:
        for i in range(RUNS + 1):
            c0 = _cpu_of(pid, children=True)
            t0 = time.perf_counter()
            r0 = os.times()
            r = subprocess.run([*CLIENT, *argv_for(f"s{i}")], env={**env, "BAKE_SERVER": "require"}, capture_output=True,
                               text=True)
            w = time.perf_counter() - t0
            r1 = os.times()
            if r.returncode:
                raise RuntimeError(r.stderr)
            client = (r1.children_user - r0.children_user) + (r1.children_system - r0.children_system)
            # the request is reaped right after the client has its status: give the parent a moment
            for _ in range(100):
                c = _cpu_of(pid, children=True) - c0
                if c > 0:
                    break
                time.sleep(0.01)
            if i:
                got.append((w, client + c))
            else:
                t1 = time.monotonic()
                while status().get("warm_up_pending", 0) and time.monotonic() - t1 < 60:
                    time.sleep(0.1)
        st = status()
    finally:
        subprocess.run([*CLIENT, "server", "stop"], env=env, capture_output=True)
    return got, st


def cmft_rows(cmft, src, tmp):
    """RUNS cmft processes of the job after one warm-up: [(wall, CPU)]."""
    got = []
    for i in range(RUNS + 1):
        out = tmp / f"c{i}"
        r0, t0 = os.times(), time.perf_counter()
        r = subprocess.run(cmft_argv(cmft, src, out, face=512, params="hdr,rgbe,hcross"), capture_output=True, text=True)
        w, r1 = time.perf_counter() - t0, os.times()
        if r.returncode or not (tmp / f"c{i}.hdr").is_file():
            raise RuntimeError(f"cmft failed ({r.returncode}): {r.stdout.strip()[-300:]} {r.stderr.strip()[-300:]}")
        if i:
            got.append((w, (r1.children_user - r0.children_user) + (r1.children_system - r0.children_system)))
    return got


def main():
    tmp = Path(tempfile.mkdtemp(prefix="bench-ws-"))
    folder = None
    try:
        code = Path(os.environ["CODE"]) if os.environ.get("CODE") else tmp / "code"
        if not os.environ.get("CODE"):
            for d in ("bake", "kernels"):
                shutil.copytree(ROOT / d, code / d, ignore=shutil.ignore_patterns("__pycache__"))
        folder = Path(tempfile.mkdtemp(prefix="bkb-", dir="/tmp"))
        os.chmod(folder, 0o700)
        env = {**os.environ, "PYTHONPATH": str(code), "BAKE_SERVER_DIR": str(folder), "BAKE_SERVER": "off"}
        src = tmp / "in2k.hdr"
        _make_input(src)
        argv_for = lambda name: ["convert", str(src), str(tmp / f"{name}.hdr"), "--to", "hcross", "--size", "512"]  # noqa: E731
        subprocess.run([*CLIENT, *argv_for("off")], env=env, check=True, capture_output=True)  # fills the disk caches
        print(f"code: {code}; load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())} (2 cores); "
              f"best of {RUNS} after one warm-up request")
        w = worker_rows(env, argv_for)
        load_mid = os.getloadavg()
        s, st = server_rows(env, argv_for)
        cmft = find_cmft()
        c = cmft_rows(cmft, src, tmp) if cmft else None
        same = all((tmp / f"{n}.hdr").read_bytes() == (tmp / "off.hdr").read_bytes()
                   for n in [f"w{i}" for i in range(RUNS + 1)] + [f"s{i}" for i in range(RUNS + 1)])
        print()
        print("| 2048x1024 .hdr -> 512 hcross .hdr, warm | wall s (best) | CPU s of that run | CPU s min / median | "
              "wall s, all runs | best wall / cmft's | CPU min / cmft's |")
        print("|---|---:|---:|---:|---|---:|---:|")
        table = [("`bake worker` request (round trip)", w), ("`bake server` client process (client + request)", s)]
        if c:
            table.append((f"cmft process ({cmft_commit(cmft)})", c))
        for name, rows in table:
            bw, bc = min(rows)
            cpus = sorted(x for _, x in rows)
            vs = "- | -" if not c else f"{bw / min(c)[0]:.2f}x | {cpus[0] / min(x for _, x in c):.2f}x"
            print(f"| {name} | {bw:.3f} | {bc:.3f} | {cpus[0]:.3f} / {cpus[len(cpus) // 2]:.3f} | "
                  f"{', '.join(f'{x:.3f}' for x, _ in rows)} | {vs} |")
        if not c:
            print("| cmft process | - (no cmft binary: tools/build_cmft.sh, or BAKE_CMFT=...) | | | | | |")
        print(f"\nserver warm-up: {st.get('warmed_modules')} kernel module(s), {st.get('warmed_plans', '-')} plan(s) "
              f"({(st.get('warmed_plan_bytes') or 0) / 2**20:.1f} MiB); RSS of the parent {st.get('rss_kib', 0) / 1024:.0f} MiB")
        print(f"outputs byte-identical to the BAKE_SERVER=off process: {same}")
        print(f"load average after the worker: {load_mid[0]:.2f}, after the server and cmft: {os.getloadavg()[0]:.2f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if folder is not None:
            shutil.rmtree(folder, ignore_errors=True)  # the server's runtime folder (it has stopped)


if __name__ == "__main__":
    main()
