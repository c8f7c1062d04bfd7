"""bake batch on Dask (bake/pipeline/distributed.py) against a real LocalCluster of 2 worker
processes: the same bytes as the local pool (files and manifests), one execution per content key
across the batch, a worker killed mid-task (SIGKILL) changing nothing, an exception reported as a
local run reports it and not retried, an unreachable scheduler as one clean error, nothing left in
the home or temporary folders.

The cluster of the module is started here, with a worker plugin (Recorder) that appends one line
`<task key> <worker pid>` per task execution to a log file, and can SIGKILL its own worker once:
when the first task whose key starts with a given kind has created its cache entry's temporary
folder (so the kill lands inside the node's write, deterministically). The batches run as `bake
batch --scheduler ADDRESS` subprocesses; the --cluster local:2 path is the home-folder test's.

Every subprocess has a private BAKE_CACHE_DIR whose warp/ links this machine's kernel cache (as in
test_faults.py), so nothing is compiled again.
"""

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

BAKE = [sys.executable, "-m", "bake"]
CONFIG = """[bake]
quality = "draft"
[sources.sky]
input = "procedural:sky:size=32"
[products.spec]
type = "specular"
source = "sky"
size = 8
output = "spec.exr"
[products.irr]
type = "irradiance"
source = "sky"
bases = ["sh2"]
output = "irr.json"
[products.dfg]
type = "dfg"
size = 8
samples = 48
output = "dfg.json"
"""
ELEVATIONS = (10, 35, 60)  # three environments: three specular and irradiance nodes, one dfg shared by all
RECORDS = ("bake-run.json", "batch-report.json")  # timings: differ every run, by design


# ------------------------------------------------------------------------------ fixtures
def _base_env(cache):
    from bake.runtime import cache_dir

    shared = cache_dir() / "warp"
    shared.mkdir(parents=True, exist_ok=True)
    cache.mkdir(parents=True, exist_ok=True)
    if not (cache / "warp").exists():
        (cache / "warp").symlink_to(shared, target_is_directory=True)
    e = {**os.environ, "BAKE_CACHE_DIR": str(cache), "BAKE_PROCEDURAL_CACHE": "0"}
    e.pop("BAKE_THREADS", None)
    return e


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """A folder with the config, three environment files and the subprocesses' environment."""
    from bake import ingest
    from bake.writers.envmap import write_envmap

    root = tmp_path_factory.mktemp("dask")
    (root / "envs").mkdir()
    for i, elev in enumerate(ELEVATIONS):
        write_envmap(str(root / "envs" / f"sky{i}.exr"), ingest.load(f"procedural:sky:elevation={elev},size=32"))
    (root / "c.toml").write_text(CONFIG)
    return {"root": root, "env": _base_env(root / "bakecache")}


@pytest.fixture
def cluster(work, tmp_path):
    """A LocalCluster of 2 worker processes (processes=True), as bake --cluster local:2 starts one;
    one per test: a worker runs the code it imported, and other people edit the working tree while
    the tests run (a task would rightly refuse to run on a worker older than the client's code;
    client.restart() was measured to hang, its workers never returning, on this loaded machine)."""
    distributed = pytest.importorskip("distributed")
    import cloudpickle
    import dask

    cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers need not import the tests
    tmp = tmp_path / "dask-tmp"
    tmp.mkdir()
    saved = {k: os.environ.get(k) for k in ("BAKE_CACHE_DIR", "BAKE_PROCEDURAL_CACHE")}
    os.environ.update({k: work["env"][k] for k in saved})  # the workers inherit the subprocesses' cache
    with dask.config.set({"distributed.scheduler.allowed-failures": 3, "temporary-directory": str(tmp)}):
        c = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                     local_directory=str(tmp), silence_logs=50)
        client = distributed.Client(c, set_as_default=False)
        try:
            yield client
        finally:
            client.close()
            c.close()
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


try:
    from distributed.diagnostics.plugin import WorkerPlugin
except ImportError:  # the extra is absent: the tests that need it skip (cluster fixture)
    WorkerPlugin = object


class Recorder(WorkerPlugin):
    """One line `<key> <pid>` per task execution, appended to `log`; with `kill_kind`, the worker
    running the first task of that kind (across the cluster: `marker` is created exclusively)
    SIGKILLs itself once that task's cache entry folder exists in `cache_tmp`."""

    name = "bake-test-recorder"

    def __init__(self, log, kill_kind=None, marker=None, cache_tmp=None):
        self.log, self.kill_kind, self.marker, self.cache_tmp = str(log), kill_kind, str(marker), str(cache_tmp)

    def transition(self, key, start, finish, **kwargs):
        if finish != "executing" or not isinstance(key, str):
            return
        with open(self.log, "a") as f:
            f.write(f"{key} {os.getpid()}\n")
        if self.kill_kind and key.startswith(f"{self.kill_kind}-"):
            try:
                fd = os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                return  # killed once already
            os.write(fd, f"{key} {os.getpid()}\n".encode())
            os.close(fd)
            threading.Thread(target=self._kill_inside, args=(key.split("-", 1)[1][:12],), daemon=True).start()

    def _kill_inside(self, prefix):
        mine = f"{prefix}.bk{os.getpid()}-"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if any(n.startswith(mine) for n in os.listdir(self.cache_tmp)):
                    os.kill(os.getpid(), signal.SIGKILL)
            except FileNotFoundError:
                pass
            time.sleep(0.001)


def _record(client, log, **kill):
    log.write_text("")
    client.register_plugin(Recorder(log, **kill), name=Recorder.name)


def _executions(log):
    rows = [line.split() for line in log.read_text().splitlines() if line.strip()]
    return [(k, int(p)) for k, p in rows if not k.startswith("warm-")]


STALE = "runs other bake code than the client"


def batch(work, out, *args, cache="cache", env=None, timeout=240):
    """`bake batch --envs ... --config ...`. A Dask batch refused because a module of bake was
    edited between the client's keys and a worker's start (other people edit this working tree
    while the tests run; the refusal is the code-version check doing its job) is run once more,
    with fresh workers for --cluster; any other outcome is returned as it is."""
    r = work["root"]
    for _ in range(2):
        p = subprocess.run([*BAKE, "batch", "--envs", str(r / "envs"), "--config", str(r / "c.toml"), "--out",
                            str(out), "--cache-dir", str(r / cache), *map(str, args)], capture_output=True, text=True,
                           timeout=timeout, cwd=r, env=env or work["env"])
        if STALE not in p.stderr or "--cluster" not in args:
            return p
    return p


def files(folder):
    """Every file under `folder` but the timing records: {relative path: bytes}."""
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(Path(folder).rglob("*"))
            if p.is_file() and p.name not in RECORDS}


class Local:
    """The reference: the same batch on the local process pool (2 workers), run again when the
    source tree changed since (other engineers edit the working tree while the tests run: a
    module edited between two runs is a new code version, so new keys in the manifests)."""

    def __init__(self, work):
        self.work, self.runs = work, 0
        self.run()

    def run(self):
        self.runs += 1
        self.out = self.work["root"] / f"local{self.runs}"
        r = batch(self.work, self.out, "--jobs", 2, cache=f"cache-local{self.runs}")
        assert r.returncode == 0, r.stderr

    def keys(self, out):
        """Every node key the manifests of `out` name: the same keys are the same inputs and code."""
        docs = [json.loads((Path(out) / f"sky{i}" / "manifest.json").read_text()) for i in range(3)]
        return [sorted(v["key"] for part in ("sources", "products") for v in d[part].values()) for d in docs]

    def files(self, out):
        """The reference's files, from a local run of the same code as `out`'s run."""
        for _ in range(3):
            if self.keys(out) == self.keys(self.out):
                break
            self.run()
        return files(self.out)


@pytest.fixture(scope="module")
def local(work):
    return Local(work)


def assert_same_as_local(local, out):
    want, got = local.files(out), files(out)
    assert sorted(got) == sorted(want)
    assert len(want) == 3 * 4  # per item: spec.exr, irr.json, dfg.json, manifest.json
    for rel in want:
        assert got[rel] == want[rel], f"{rel} differs from the local run's"
    assert not [p for p in Path(out).rglob("*") if ".bk" in p.name], "a temporary was left"


def report(out):
    return json.loads((Path(out) / "batch-report.json").read_text())


# ------------------------------------------------------------------------------ tests
@pytest.mark.slow
def test_dask_batch_is_the_local_batch_byte_for_byte_and_runs_each_key_once(work, cluster, local):
    log = work["root"] / "exec-same.log"
    _record(cluster, log)
    out = work["root"] / "dask-same"
    r = batch(work, out, "--scheduler", cluster.scheduler.address, cache="cache-same")
    assert r.returncode == 0, r.stderr
    assert_same_as_local(local, out)
    rep = report(out)
    assert (rep["ok"], rep["failed"], rep["not_run"]) == (3, 0, 0) and rep["dask"]["workers"] == 2
    assert [row["item"] for row in rep["items"]] == [row["item"] for row in report(local.out)["items"]]
    keys = [k for k, _ in _executions(log)]
    # 3 sources + 3 spec + 3 irr + 1 dfg (the items share it) + their 7 writes; each once
    assert len(keys) == len(set(keys)) == 17, keys
    assert sum(k.startswith("dfg-") for k in keys) == 1


@pytest.mark.slow
def test_a_worker_killed_mid_task_changes_nothing(work, cluster, local):
    log, marker = work["root"] / "exec-kill.log", work["root"] / "killed"
    _record(cluster, log, kill_kind="specular", marker=marker, cache_tmp=work["root"] / "cache-kill" / "tmp")
    out = work["root"] / "dask-kill"
    r = batch(work, out, "--scheduler", cluster.scheduler.address, cache="cache-kill")
    assert r.returncode == 0, r.stderr
    key, pid = marker.read_text().split()
    with pytest.raises(ProcessLookupError):
        os.kill(int(pid), 0)  # that worker is gone
    runs = [p for k, p in _executions(log) if k == key]
    assert len(runs) == 2 and runs[0] == int(pid) != runs[1], runs  # run again by another worker process
    assert report(out)["ok"] == 3
    assert_same_as_local(local, out)


@pytest.mark.slow
def test_an_exception_is_reported_as_locally_and_not_retried(work, cluster, tmp_path):
    """A corrupt environment among good ones, --keep-going: its item fails with the line a local
    run gives (bake.cli.commands.batch.run_item, what each local pool worker runs), the others
    complete, one `FAILED` line for it, and no task ran twice."""
    import shutil

    from bake.cli.commands.batch import run_item

    envs = tmp_path / "envs"
    shutil.copytree(work["root"] / "envs", envs)
    (envs / "bad.exr").write_bytes(b"\x76\x2f\x31\x01" + b"\0" * 64)  # an EXR magic, then nothing
    w = {**work, "root": tmp_path}
    (tmp_path / "c.toml").write_text(CONFIG)
    _record(cluster, tmp_path / "exec.log")
    r = batch(w, tmp_path / "dask", "--keep-going", "--scheduler", cluster.scheduler.address, cache="cache-dask")
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("error: bake batch: 1 of 4 failed: bad (") and "bad.exr" in last, last
    assert sum("bad FAILED" in line for line in r.stderr.splitlines()) == 1, r.stderr
    rows = {row["item"]: row for row in report(tmp_path / "dask")["items"]}
    assert [rows[f"sky{i}"]["status"] for i in range(3)] == ["ok"] * 3 and rows["bad"]["status"] == "failed"
    here = run_item({"label": "bad", "config": str(tmp_path / "c.toml"), "env": str(envs / "bad.exr"),
                     "out": str(tmp_path / "local" / "bad"), "cache_dir": str(tmp_path / "cache-local")})
    assert rows["bad"]["error"] == here["error"] and "bad.exr" in here["error"]
    keys = [k for k, _ in _executions(tmp_path / "exec.log")]
    assert len(keys) == len(set(keys)) and sum(k.startswith("source-") for k in keys) == 4, keys


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_is_one_clean_error(work):
    pytest.importorskip("distributed")
    out = work["root"] / "unreachable"
    addr = f"tcp://127.0.0.1:{_free_port()}"
    r = batch(work, out, "--scheduler", addr, timeout=60)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr
    assert lines[-1].startswith(f"error: --scheduler: cannot reach a Dask scheduler at {addr} within 3 s"), lines
    assert sum(line.startswith("error:") for line in lines) == 1, lines
    assert not out.exists()


def test_without_the_extra_the_options_say_so(work):
    """bake without dask installed (the import made to fail): one line naming the extra."""
    r = work["root"]
    code = ("import sys; sys.modules['distributed'] = None; from bake.cli import main; "
            f"main(['batch', '--envs', {str(r / 'envs')!r}, '--config', {str(r / 'c.toml')!r}, '--out', "
            f"{str(r / 'noextra')!r}, '--cluster', 'local:2'])")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=work["env"])
    assert p.returncode == 1
    assert p.stderr.strip().splitlines() == ["error: --cluster needs the optional extra dask (expected pip install "
                                             "'bake-ibl[dask]')"], p.stderr
    assert not (r / "noextra").exists()


def test_bad_cluster_values_are_usage_errors(work):
    for value in ("local:0", "local:x", "remote", "local:"):
        r = batch(work, work["root"] / "bad", "--cluster", value, timeout=60)
        assert r.returncode == 2 and "--cluster" in r.stderr and "Traceback" not in r.stderr, (value, r.stderr)
    r = batch(work, work["root"] / "bad", "--cluster", "local:2", "--jobs", 2, timeout=60)
    assert r.returncode == 2 and "--jobs" in r.stderr


@pytest.mark.slow
def test_local_cluster_leaves_the_home_and_temporary_folders_clean(work, local, tmp_path):
    """bake batch --cluster local:2 with HOME and TMPDIR empty folders: the same bytes as the
    local pool, and both folders empty afterwards (Dask's config, scratch space, worker spill
    folders and locks all went into the run's own temporary folder, removed at the end)."""
    pytest.importorskip("distributed")
    home, tmpdir = tmp_path / "home", tmp_path / "tmpdir"
    home.mkdir()
    tmpdir.mkdir()
    env = {**work["env"], "HOME": str(home), "TMPDIR": str(tmpdir)}
    env.pop("XDG_CONFIG_HOME", None)
    env.pop("DASK_CONFIG", None)
    out = tmp_path / "out"
    r = batch(work, out, "--cluster", "local:2", cache=str(tmp_path / "products"), env=env)
    assert r.returncode == 0, r.stderr
    assert "2 worker process(es)" in r.stderr and "3 allowed failure(s)" in r.stderr, r.stderr
    assert_same_as_local(local, out)
    assert sorted(p.relative_to(home).as_posix() for p in home.rglob("*")) == []
    assert sorted(p.relative_to(tmpdir).as_posix() for p in tmpdir.rglob("*")) == []
    assert not [p for p in (tmp_path / "products").iterdir() if p.name.startswith("dask-probe-")]
    # where the time went (report's dask.timeline): phases in order, and both workers forked from
    # the forkserver that had warmed up (imported Dask, bake, warp), not warmed up themselves
    tl = report(out)["dask"]["timeline"]
    order = ["dask imported", "planned", "submitted", "first task done", "last task done"]
    assert [tl[k] for k in order] == sorted(tl[k] for k in order), tl
    assert tl["cluster up"] <= tl["submitted"] and tl["tasks"] == 17 and tl["task seconds"] > 0, tl
    assert tl["worker 0 forked warm"] is True and tl["worker 1 forked warm"] is True, tl
    assert tl["client cpu seconds"] > 0 and tl["other processes cpu seconds"] > 0, tl


@pytest.mark.slow
def test_local_cluster_of_spawned_workers_is_the_local_batch_too(work, local, tmp_path):
    """BAKE_DASK_FORKSERVER=0: every worker spawned (importing Dask, bake and warp itself, as a
    `dask worker` does); the same bytes, and each worker warmed up in its own process."""
    pytest.importorskip("distributed")
    out = tmp_path / "out"
    r = batch(work, out, "--cluster", "local:2", cache=str(tmp_path / "products"),
              env={**work["env"], "BAKE_DASK_FORKSERVER": "0"})
    assert r.returncode == 0, r.stderr
    assert_same_as_local(local, out)
    tl = report(out)["dask"]["timeline"]
    assert tl["worker 0 forked warm"] is False and tl["worker 1 forked warm"] is False, tl


def test_node_memory_follows_the_sizes():
    """The memory resource a node asks for: the gate's per-texel costs of its sizes (an upper
    bound by construction: a cube of the node's largest size, its whole environment)."""
    from bake.gates import budget
    from bake.pipeline import config as C
    from bake.pipeline import graph
    from bake.pipeline.distributed import node_memory

    def nodes(size, env):
        text = CONFIG.replace("size = 8\noutput = \"spec.exr\"", f"size = {size}\noutput = \"spec.exr\"")
        text = text.replace("procedural:sky:size=32", f"procedural:sky:size={env}")
        cfg = C.from_dict(__import__("tomllib").loads(text))
        return cfg, graph.build(cfg)

    cfg, n = nodes(8, 32)
    env_texels = 32 * 16
    assert node_memory(cfg, n, n["source:sky"]) == env_texels * budget.PER_ENV_TEXEL
    assert node_memory(cfg, n, n["spec"]) == env_texels * budget.PER_ENV_TEXEL + 6 * 8 * 8 * budget.PER_SPECULAR_TEXEL
    assert node_memory(cfg, n, n["write:spec"]) == 6 * 8 * 8 * budget.PER_SPECULAR_TEXEL
    cfg2, n2 = nodes(64, 128)
    for name in ("source:sky", "spec", "write:spec"):
        assert node_memory(cfg2, n2, n2[name]) > node_memory(cfg, n, n[name])
    assert node_memory(cfg2, n2, n2["dfg"]) == node_memory(cfg, n, n["dfg"])  # it reads no environment


@pytest.mark.slow
def test_two_cluster_batches_in_one_process(work, local, tmp_path):
    """Two `bake batch --cluster local:2` in one long-lived process (as `bake worker` runs them):
    the first stops its forkserver and removes its socket folder, the second starts a new one;
    both equal the local pool, and TMPDIR is empty after each and at exit (no hook complaining
    about a folder already removed)."""
    pytest.importorskip("distributed")
    tmpdir = tmp_path / "tmpdir"
    tmpdir.mkdir()
    r = work["root"]
    code = ("import os, sys\nif __name__ == '__main__':\n    from bake.cli.commands.batch import command\n"
            "    for i in range(2):\n"
            f"        command.main(['--envs', {str(r / 'envs')!r}, '--config', {str(r / 'c.toml')!r}, '--out', "
            f"{str(tmp_path)!r} + f'/out{{i}}', '--cache-dir', {str(tmp_path)!r} + f'/c{{i}}', '-q', '--cluster', "
            "'local:2'], standalone_mode=False)\n"
            "        print('tmp', i, sorted(os.listdir(os.environ['TMPDIR'])), flush=True)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env={**work["env"], "TMPDIR": str(tmpdir)}, cwd=r)
    assert p.returncode == 0 and "Traceback" not in p.stderr, p.stderr
    assert [ln for ln in p.stdout.splitlines() if ln.startswith("tmp")] == ["tmp 0 []", "tmp 1 []"], p.stdout
    for i in range(2):
        assert_same_as_local(local, tmp_path / f"out{i}")
    assert list(tmpdir.iterdir()) == []
