"""bake batch on Dask vs the local process pool: one 20-environment batch, whole processes.

    .venv/bin/python bench/bench_dask.py [--items 20] [--workers 2] [--repeat 2]   (make bench-dask)

The batch: ITEMS configs, each a procedural sky with its own elevation, azimuth and sun radiance
(256 wide), baking a GGX chain (32, draft), SH + ambient cube irradiance, a 64 cube and the DFG
table (16, the same in every config: one node the items share). Rows, each a `bake batch`
process timed from start to exit with an empty product cache:

    local pool            bake batch CONFIGS --jobs N               (the default backend)
    Dask LocalCluster     bake batch CONFIGS --cluster local:N      (starts and stops its cluster;
                                                                     workers forked from a forkserver)
    ..., spawned workers  the same with BAKE_DASK_FORKSERVER=0      (each worker spawned, importing
                                                                     Dask, bake and warp itself)
    Dask, running cluster bake batch CONFIGS --scheduler ADDRESS    (a LocalCluster of N processes
                                                                     started here beforehand)

Every run has a private BAKE_CACHE_DIR whose warp/ links this machine's kernel cache (compiled
once by a warm-up batch) and BAKE_PROCEDURAL_CACHE=0, so each run renders its skies and computes
every node. Runs alternate between the rows (the machine's load drifts); the table gives the
median and the fastest of --repeat runs, the ratio of medians to the local pool, and whether the
outputs and manifests are the local pool's bytes, with the CPU seconds of each row; then where a
Dask run's time goes: the medians of the phases its batch-report.json records (`dask.timeline`:
Dask imported, items planned, cluster up, workers warm, first and last task done, the tasks' own
seconds, the client's assembly, CPU). Target (issue 20): Dask LocalCluster within 1.3x of the
local pool.
"""

import argparse
import hashlib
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

BAKE = [sys.executable, "-m", "bake"]
CONFIG = """[bake]
quality = "draft"
[sources.sky]
input = "procedural:sky:elevation={elev},azimuth={azim},sun={sun},size=256"
[products.spec]
type = "specular"
source = "sky"
size = 32
output = "spec.exr"
[products.irr]
type = "irradiance"
source = "sky"
bases = ["sh2", "ambient_cube"]
output = "irr.json"
[products.cube]
type = "convert"
source = "sky"
to = "cube"
size = 64
output = "cube.exr"
[products.dfg]
type = "dfg"
size = 16
output = "dfg.json"
"""
RECORDS = ("bake-run.json", "batch-report.json")


def configs(folder, n):
    paths = []
    for i in range(n):
        p = folder / f"env{i:02d}.toml"
        p.write_text(CONFIG.format(elev=5 + (i * 4) % 80, azim=(i * 37) % 360, sun=f"{1 + i % 5}e4"))
        paths.append(p)
    return paths


def environment(root):
    from bake.runtime import cache_dir

    shared = cache_dir() / "warp"
    shared.mkdir(parents=True, exist_ok=True)
    cache = root / "bakecache"
    cache.mkdir()
    (cache / "warp").symlink_to(shared, target_is_directory=True)
    env = {**os.environ, "BAKE_CACHE_DIR": str(cache), "BAKE_PROCEDURAL_CACHE": "0"}
    env.pop("BAKE_THREADS", None)
    return env


def digest(out):
    """(sha256 of every output file but the manifests, sha256 of the manifests, the code versions
    the manifests name): other people edit the working tree meanwhile, and a module edited
    between two runs re-keys the manifests (not the files), so those are compared only between
    runs of the same code."""
    files, manifests, codes = hashlib.sha256(), hashlib.sha256(), set()
    for p in sorted(Path(out).rglob("*")):
        if not p.is_file() or p.name in RECORDS:
            continue
        h = manifests if p.name == "manifest.json" else files
        h.update(p.relative_to(out).as_posix().encode())
        h.update(p.read_bytes())
        if p.name == "manifest.json":
            codes |= {v["code"] for v in json.loads(p.read_text())["products"].values()}
    return files.hexdigest(), manifests.hexdigest(), frozenset(codes)


def run(root, env, cfgs, tag, extra):
    """One timed `bake batch` -> (seconds, digest, CPU seconds, the report's dask timeline or None).
    CPU: the process and the children it waited for (the local pool's workers); for a Dask run the
    report's own count (client + forkserver + workers, taken just before the cluster stops: the
    forkserver's children are not the client's to wait for)."""
    out, cache = root / f"out-{tag}", root / f"cache-{tag}"
    shutil.rmtree(out, ignore_errors=True)
    shutil.rmtree(cache, ignore_errors=True)
    for _ in range(3):
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        r = subprocess.run([*BAKE, "batch", *map(str, cfgs), "--out", str(out), "--cache-dir", str(cache), "-q", *extra],
                           capture_output=True, text=True, env=env, cwd=root)
        dt = time.perf_counter() - t0
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = c1.ru_utime - c0.ru_utime + c1.ru_stime - c0.ru_stime
        # other people edit this working tree: a module edited between the client's keys and a
        # worker's start is refused by the code-version check; run again (fresh workers)
        if "runs other bake code than the client" not in r.stderr:
            break
        print(f"  {tag}: the source tree changed during the run; again", file=sys.stderr, flush=True)
    if r.returncode != 0:
        sys.exit(f"bench_dask: {tag} failed:\n{r.stderr}")
    timeline = json.loads((out / "batch-report.json").read_text()).get("dask", {}).get("timeline")
    if timeline and "--cluster" in extra:  # its own processes: the client's rusage misses the forked ones
        cpu = timeline.get("client cpu seconds", 0.0) + timeline.get("other processes cpu seconds", 0.0)
    elif timeline:  # --scheduler: the workers are not this process's; the client's own CPU
        cpu = timeline.get("client cpu seconds", cpu)
    return dt, digest(out), cpu, timeline


def _noop(x):
    return 0


class Running:
    """A LocalCluster as a user would run one beside bake (workers preloading bake), for --scheduler."""

    def __init__(self, root, n):
        import dask
        import distributed

        self._cfg = dask.config.set({"temporary-directory": str(root / "dask-tmp")})
        self._cfg.__enter__()
        self.cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                dashboard_address=None, local_directory=str(root / "dask-tmp"),
                                                silence_logs=50, preload=["bake.pipeline.distributed"],
                                                env={"BAKE_THREADS": str(max(1, (os.cpu_count() or 1) // n))})
        self.client = distributed.Client(self.cluster, set_as_default=False)
        self.client.run(lambda: __import__("bake.pipeline.distributed").pipeline.distributed._warm())
        self.address = self.cluster.scheduler_address

    def overhead(self, n=200):
        """Seconds per task of Dask itself: n no-op tasks submitted one by one with keys (as
        run_batch submits), each on the previous one's result, so none overlaps another."""
        prev = None
        t0 = time.perf_counter()
        for i in range(n):
            prev = self.client.submit(_noop, prev, key=f"noop-{i}-{os.getpid()}", pure=False)
        prev.result()
        return (time.perf_counter() - t0) / n

    def close(self):
        self.client.close()
        self.cluster.close()
        self._cfg.__exit__(None, None, None)


PHASES = ("dask imported", "planned", "cluster up", "workers warm", "submitted", "first task done", "last task done",
          "close seconds", "tasks", "task seconds", "assembly seconds", "client cpu seconds",
          "other processes cpu seconds")


def phases(lines):
    """Medians of the Dask rows' report timelines (seconds from the start of the command's cluster
    set-up; `workers warm`: the last worker's warm-up end; CPU: just before the cluster stops)."""
    rows = {k: v for k, v in lines.items() if v}
    if not rows:
        return
    print("\nWhere a Dask batch's time goes (medians of the runs' batch-report.json `dask.timeline`, seconds "
          "from the cluster's request):\n")
    print("| phase | " + " | ".join(rows) + " |")
    print("|---|" + "---:|" * len(rows))
    for ph in PHASES:
        cells = []
        for tls in rows.values():
            vals = []
            for t in tls:
                if ph == "workers warm":
                    ends = [v for k, v in t.items() if k.startswith("worker ") and k.endswith("warm end")]
                    if ends:
                        vals.append(max(ends))
                elif ph in t:
                    vals.append(t[ph])
            cells.append(f"{statistics.median(vals):.2f}" if vals else "-")
        print(f"| {ph} | " + " | ".join(cells) + " |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--items", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    try:
        import distributed  # noqa: F401
    except ImportError:
        sys.exit("bench_dask: needs the optional extra dask (pip install 'bake-ibl[dask]')")
    n = args.workers
    root = Path(tempfile.mkdtemp(prefix="bench-dask-"))
    try:
        env = environment(root)
        cfgs = configs(root, args.items)
        run(root, env, cfgs[:1], "warmup", ["--jobs", "1"])  # kernels compiled / loaded once, not timed
        spawned = {**env, "BAKE_DASK_FORKSERVER": "0"}
        rows = {"local pool": (["--jobs", str(n)], env),
                "Dask LocalCluster": (["--cluster", f"local:{n}"], env),
                "Dask LocalCluster, spawned workers": (["--cluster", f"local:{n}"], spawned),
                "Dask, running cluster": (None, env)}
        saved = {k: os.environ.get(k) for k in ("BAKE_CACHE_DIR", "BAKE_PROCEDURAL_CACHE")}
        os.environ.update({k: env[k] for k in saved})  # the running cluster's workers inherit them
        times, cpus, lines = ({k: [] for k in rows} for _ in range(3))
        same = {k: {"files": [], "manifests": []} for k in rows}
        loads = [os.getloadavg()[0]]
        overheads = []  # seconds per chained no-op task on the running cluster
        for rep in range(args.repeat):
            ref = None
            for name, (extra, e) in rows.items():
                running = None
                if extra is None:
                    # a cluster started for this round, not timed (a worker runs the code it imported,
                    # and other people may have edited the working tree since the last round)
                    running = Running(root, n)
                    extra = ["--scheduler", running.address]
                    overheads.append(running.overhead())
                try:
                    tag = "".join(c if c.isalnum() else "-" for c in name) + str(rep)
                    dt, d, cpu, tl = run(root, e, cfgs, tag, extra)
                finally:
                    if running is not None:
                        running.close()
                times[name].append(dt)
                cpus[name].append(cpu)
                if tl:
                    lines[name].append(tl)
                ref = ref or d  # this round's local pool run
                same[name]["files"].append(d[0] == ref[0])
                if d[2] == ref[2]:  # the same code: the manifests must be the same bytes
                    same[name]["manifests"].append(d[1] == ref[1])
                loads.append(os.getloadavg()[0])
                print(f"  {name:<36} run {rep + 1}: {dt:6.2f} s, {cpu:6.2f} s CPU, load {loads[-1]:.1f}",
                      file=sys.stderr, flush=True)
        ref, fast = statistics.median(times["local pool"]), min(times["local pool"])
        print(f"\nbake batch, {args.items} procedural environments x (specular 32, irradiance, cube 64, dfg 16), "
              f"{n} worker processes, {os.cpu_count()} cores, empty product cache, {args.repeat} runs each, "
              f"load average {min(loads):.1f}-{max(loads):.1f} over the runs\n")
        print("| backend | median s | fastest s | ratio (medians) | ratio (fastest) | CPU s (median) | "
              "files = local pool's | manifests = local pool's |")
        print("|---|---:|---:|---:|---:|---:|---|---|")
        for name in rows:
            med = statistics.median(times[name])
            files = f"{sum(same[name]['files'])}/{len(same[name]['files'])} runs"
            m = same[name]["manifests"]
            mans = f"{sum(m)}/{len(m)} runs of the same code" if m else "n/a (the tree was edited between runs)"
            print(f"| {name} | {med:.2f} | {min(times[name]):.2f} | {med / ref:.2f}x | {min(times[name]) / fast:.2f}x | "
                  f"{statistics.median(cpus[name]):.1f} | {files} | {mans} |")
        phases(lines)
        print(f"\nDask's own cost per task (200 chained no-op tasks on the running cluster, median of "
              f"{len(overheads)} rounds): {1e3 * statistics.median(overheads):.1f} ms; the batch has "
              f"{statistics.median(t['tasks'] for t in lines['Dask LocalCluster']):.0f} tasks")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
