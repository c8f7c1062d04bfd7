"""bake batch on Dask vs the local process pool: one 20-environment batch, whole processes.

    .venv/bin/python bench/bench_dask.py [--items 20] [--workers 2] [--repeat 2]   (make bench-dask)

The batch: ITEMS configs, each a procedural sky with its own elevation, azimuth and sun radiance
(256 wide), baking a GGX chain (32, draft), SH + ambient cube irradiance, a 64 cube and the DFG
table (16, the same in every config: one node the items share). Rows, each a `bake batch`
process timed from start to exit with an empty product cache:

    local pool            bake batch CONFIGS --jobs N               (the default backend)
    Dask LocalCluster     bake batch CONFIGS --cluster local:N      (starts and stops its cluster)
    Dask, running cluster bake batch CONFIGS --scheduler ADDRESS    (a LocalCluster of N processes
                                                                     started here beforehand)

Every run has a private BAKE_CACHE_DIR whose warp/ links this machine's kernel cache (compiled
once by a warm-up batch) and BAKE_PROCEDURAL_CACHE=0, so each run renders its skies and computes
every node. Runs alternate between the rows (the machine's load drifts); the table gives the
median and the fastest of --repeat runs, the ratio of medians to the local pool, and whether the
outputs and manifests are the local pool's bytes. Target (issue 20): Dask LocalCluster within
1.3x of the local pool.
"""

import argparse
import hashlib
import json
import os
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
    out, cache = root / f"out-{tag}", root / f"cache-{tag}"
    shutil.rmtree(out, ignore_errors=True)
    shutil.rmtree(cache, ignore_errors=True)
    for _ in range(3):
        t0 = time.perf_counter()
        r = subprocess.run([*BAKE, "batch", *map(str, cfgs), "--out", str(out), "--cache-dir", str(cache), "-q", *extra],
                           capture_output=True, text=True, env=env, cwd=root)
        dt = time.perf_counter() - t0
        # other people edit this working tree: a module edited between the client's keys and a
        # worker's start is refused by the code-version check; run again (fresh workers)
        if "runs other bake code than the client" not in r.stderr:
            break
        print(f"  {tag}: the source tree changed during the run; again", file=sys.stderr, flush=True)
    if r.returncode != 0:
        sys.exit(f"bench_dask: {tag} failed:\n{r.stderr}")
    return dt, digest(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--items", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    try:
        import distributed
    except ImportError:
        sys.exit("bench_dask: needs the optional extra dask (pip install 'bake-ibl[dask]')")
    n = args.workers
    root = Path(tempfile.mkdtemp(prefix="bench-dask-"))
    try:
        env = environment(root)
        cfgs = configs(root, args.items)
        run(root, env, cfgs[:1], "warmup", ["--jobs", "1"])  # kernels compiled / loaded once, not timed
        rows = {"local pool": ["--jobs", str(n)], "Dask LocalCluster": ["--cluster", f"local:{n}"]}
        saved = {k: os.environ.get(k) for k in ("BAKE_CACHE_DIR", "BAKE_PROCEDURAL_CACHE")}
        os.environ.update({k: env[k] for k in saved})  # the running cluster's workers inherit them
        import dask

        with dask.config.set({"temporary-directory": str(root / "dask-tmp")}):
            cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                               dashboard_address=None, local_directory=str(root / "dask-tmp"),
                                               silence_logs=50, preload=["bake.pipeline.distributed"],
                                               env={"BAKE_THREADS": str(max(1, (os.cpu_count() or 1) // n))})
            client = distributed.Client(cluster, set_as_default=False)
            rows["Dask, running cluster"] = ["--scheduler", cluster.scheduler_address]
            times = {k: [] for k in rows}
            same = {k: {"files": [], "manifests": []} for k in rows}
            try:
                for rep in range(args.repeat):
                    ref = None
                    for name, extra in rows.items():
                        if name == "Dask, running cluster":
                            # fresh workers, not timed: a worker runs the code it imported, and other
                            # people may have edited the working tree since (it would refuse to run)
                            client.restart(wait_for_workers=True)
                            client.run(lambda: __import__("bake.pipeline.distributed").pipeline.distributed._warm())
                        dt, d = run(root, env, cfgs, name.split(",")[0].replace(" ", "-") + str(rep), extra)
                        times[name].append(dt)
                        ref = ref or d  # this round's local pool run
                        same[name]["files"].append(d[0] == ref[0])
                        if d[2] == ref[2]:  # the same code: the manifests must be the same bytes
                            same[name]["manifests"].append(d[1] == ref[1])
                        print(f"  {name:<22} run {rep + 1}: {dt:6.2f} s", file=sys.stderr, flush=True)
            finally:
                client.close()
                cluster.close()
        ref = statistics.median(times["local pool"])
        print(f"\nbake batch, {args.items} procedural environments x (specular 32, irradiance, cube 64, dfg 16), "
              f"{n} worker processes, {os.cpu_count()} cores, empty product cache, {args.repeat} runs each, "
              f"load average {os.getloadavg()[0]:.1f} at the end\n")
        print("| backend | median s | fastest s | ratio to local pool (medians) | files = local pool's | "
              "manifests = local pool's |")
        print("|---|---:|---:|---:|---|---|")
        for name in rows:
            med = statistics.median(times[name])
            files = f"{sum(same[name]['files'])}/{len(same[name]['files'])} runs"
            m = same[name]["manifests"]
            mans = f"{sum(m)}/{len(m)} runs of the same code" if m else "n/a (the tree was edited between runs)"
            print(f"| {name} | {med:.2f} | {min(times[name]):.2f} | {med / ref:.2f}x | {files} | {mans} |")
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
