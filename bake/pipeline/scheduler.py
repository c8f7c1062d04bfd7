"""The scheduler of the product graph: run a config's graph (bake.pipeline.graph.build) against
the cache, computing only the nodes whose keys it does not hold.

    build(cfg) -> nodes with keys -> what the cache lacks -> waves by depth -> each node computed
    into a cache entry (graph.compute_product / write_product / write_target), sources read once
    on first use -> outputs and manifest as one set (bake.pipeline.manifest)

Nodes of one wave (the same depth: all their inputs computed) run on up to `jobs` threads; the
bytes do not depend on it (bake.runtime splits kernel launches the same way whatever the count).
What a node computes lives in the graph module (in every key's code version); this one only
orders the work, so a change to the scheduling re-keys nothing.

Outputs are copied from cache entries as one set (bake.fileio.atomic_set: every changed file and
then the manifest); a file whose bytes already match is not rewritten, so its mtime stays (make
stays incremental).
"""

import contextlib
import logging
import re
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from bake.errors import BakeError
from bake.pipeline import graph
from bake.pipeline.keys import code_version, uses_warp
from bake.pipeline.manifest import materialize, write_report


@dataclass
class RunResult:
    name: str
    output_dir: Path
    manifest: Path = None
    computed: list = field(default_factory=list)  # node names computed this run
    cached: list = field(default_factory=list)  # node names found in the cache
    loaded: list = field(default_factory=list)  # sources read
    written: list = field(default_factory=list)  # output files (re)written
    unchanged: list = field(default_factory=list)  # output files already up to date
    seconds: float = 0.0
    timings: dict = field(default_factory=dict)
    dry_run: bool = False
    plan: dict = field(default_factory=dict)  # node -> "compute" | "cached" (dry run and real run)

    def summary(self):
        return {"name": self.name, "output_dir": str(self.output_dir), "manifest": str(self.manifest) if self.manifest else None,
                "computed": self.computed, "cached": self.cached, "sources_loaded": self.loaded,
                "written": self.written, "unchanged": self.unchanged, "seconds": round(self.seconds, 3),
                "dry_run": self.dry_run}


def _levels(nodes):
    """Nodes grouped by depth (every node after all its inputs)."""
    depth = {}

    def d(n):
        if n.name not in depth:
            depth[n.name] = 1 + max((d(nodes[i]) for i in n.inputs), default=-1)
        return depth[n.name]

    for n in nodes.values():
        d(n)
    waves = {}
    for n in nodes.values():
        waves.setdefault(depth[n.name], []).append(n)
    return [waves[k] for k in sorted(waves)]


def run(cfg, *args, **kwargs):
    """Bake `cfg` (see `_run`) with the output gate's guard on: nothing the run writes may replace
    a file it read (bake.gates.outputs.guard)."""
    from bake.gates.outputs import guard

    with guard():
        return _run(cfg, *args, **kwargs)


def _run(cfg, cache=None, jobs=1, force=False, dry_run=False, reporter=None, fail_after=None):
    """Bake `cfg`: compute the nodes whose keys are not in the cache, copy outputs, write the
    manifest. `fail_after` (tests) raises inside the named node's write to simulate a kill."""
    from bake.progress import Reporter

    t_start = time.perf_counter()
    reporter = reporter or Reporter(mode="quiet")
    cache = cache if isinstance(cache, graph.Cache) else graph.Cache(cache)
    nodes = graph.build(cfg)
    res = RunResult(cfg.name, cfg.output_dir, dry_run=dry_run)

    todo = plan(nodes, cache, force, res)
    reporter.start(cfg.name, total=len(todo), cached=len(res.cached))
    if dry_run:
        for n in nodes.values():
            if n.cached:
                reporter.node(n.name, "would compute" if n.name in todo else "cached", 0.0)
        res.seconds = time.perf_counter() - t_start
        reporter.finish(res)
        return res

    envs, env_lock, locks = {}, threading.Lock(), {}

    def source(name):
        with env_lock:
            lock = locks.setdefault(name, threading.Lock())
        with lock:
            if name not in envs:
                t0 = time.perf_counter()
                envs[name] = graph.load_source(cfg, nodes[name])
                res.loaded.append(name)
                res.timings[name] = {"status": "read", "seconds": round(time.perf_counter() - t0, 4)}
            return envs[name]

    def do(n):
        t0 = time.perf_counter()
        reporter.node_start(n.name)
        compute_node(cfg, nodes, n, cache, source, force=force, fail_after=fail_after)
        dt = time.perf_counter() - t0
        res.timings[n.name] = {"status": "computed", "seconds": round(dt, 4)}
        reporter.node(n.name, "computed", dt)
        return n.name

    with _renamed_logs(cache.tmp, cfg.output_dir):
        _compute(cfg, nodes, todo, jobs, do, res)
    finish(cfg, nodes, cache, res, reporter, t_start)
    return res


def plan(nodes, cache, force, res):
    """The names of the nodes to compute: every cached node whose entry is missing (all with
    `force`), and nothing else; res.plan and res.cached are filled. Sources are read only when a
    product that needs them is computed."""
    todo = []
    for n in nodes.values():
        if not n.cached:
            continue
        hit = not force and cache.get(n.key) is not None
        res.plan[n.name] = "cached" if hit else "compute"
        if hit:
            res.cached.append(n.name)
        else:
            todo.append(n.name)
    return todo


def compute_node(cfg, nodes, n, cache, source, force=False, fail_after=None):
    """Compute node `n` into its cache entry (published atomically, bake.cache.EntryCache.put) from
    the entries of its inputs; `source(name)` gives a source node's environment. Used by this
    scheduler's threads and by the Dask workers of bake.pipeline.distributed alike."""

    def entry(name):
        return cache.path(nodes[name].key), cache.info(nodes[name].key)

    def fill(folder):
        if n.kind == "write":
            e, info = entry(n.product)
            prod = cfg.products[n.product]
            label = cfg.sources[prod["source"]]["input"] if "source" in prod else None
            out = graph.write_product(n, e, info, folder, source_label=label)
        elif n.kind == "target":
            out = graph.write_target(n, {i: entry(i) for i in n.inputs}, folder)
        else:
            env = source(n.inputs[0]) if n.inputs else None
            out = graph.compute_product(n, env, folder)
        if fail_after == n.name:
            raise KeyboardInterrupt(f"simulated kill inside {n.name}")
        return out

    try:
        cache.put(n.key, fill, replace=force)
    except BakeError as exc:
        # Name the output file, not the cache folder it was being written in.
        if exc.where and "/files/" in exc.where and str(cache.tmp) in exc.where:
            exc.where = str(Path(cfg.output_dir) / exc.where.split("/files/", 1)[1])
            exc.args = (exc.line(),)
        raise


def finish(cfg, nodes, cache, res, reporter, t_start):
    """After every node of res's plan is in the cache: the cached nodes' timings, then the outputs
    and the manifest as one set (bake.pipeline.manifest.materialize) and bake-run.json."""
    for name in res.cached:
        info = cache.info(nodes[name].key)
        res.timings[name] = {"status": "cached", "seconds": 0.0, "computed_seconds": info.get("seconds")}
        reporter.node(name, "cached", 0.0)
    res.computed.sort(key=list(nodes).index)
    materialize(cfg, nodes, cache, res, {n.kind: code_version(n.kind) for n in nodes.values() if n.cached})
    res.seconds = time.perf_counter() - t_start
    write_report(cfg, res)
    reporter.finish(res)


def _compute(cfg, nodes, todo, jobs, do, res):
    from concurrent.futures import ThreadPoolExecutor

    from bake import runtime

    if not todo:
        return
    # Initialise warp once, here, before the worker threads: wp.init() silences file descriptor 2
    # for its duration (bake.runtime), which would swallow another thread's log lines. Which kinds
    # need it comes from their code (keys.uses_warp), never a list here; a source, write or target
    # node runs numpy only.
    if any(nodes[t].kind not in ("source", "write", "target") and uses_warp(nodes[t].kind) for t in todo):
        runtime.warp()
    for wave in _levels({k: v for k, v in nodes.items()}):
        names = [n for n in wave if n.name in todo]
        if not names:
            continue
        if jobs > 1 and len(names) > 1:
            with ThreadPoolExecutor(max_workers=jobs) as pool:
                done = list(pool.map(do, names))
        else:
            done = [do(n) for n in names]
        res.computed += done


class _OutputNames(logging.Filter):
    """Log records name the output file, not the cache folder it is being written in."""

    def __init__(self, tmp, out_dir):
        super().__init__()
        self.pattern = re.compile(re.escape(str(tmp)) + r"/[^/\s]+/files/")
        self.out = str(out_dir).rstrip("/") + "/"

    def filter(self, record):
        msg = record.getMessage()
        if self.pattern.search(msg):
            record.msg, record.args = self.pattern.sub(self.out, msg), ()
        return True


@contextlib.contextmanager
def _renamed_logs(tmp, out_dir):
    f = _OutputNames(tmp, out_dir)
    handlers = [h for lg in (logging.getLogger(), logging.getLogger("bake")) for h in lg.handlers]
    for h in handlers:
        h.addFilter(f)
    try:
        yield
    finally:
        for h in handlers:
            h.removeFilter(f)
