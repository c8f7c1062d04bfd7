"""bake batch on a Dask cluster: every node of every item's product graph is one Dask task, keyed
by its content key (bake.pipeline.keys), so identical work across a batch runs once.

    bake batch --envs hdris/ --config c.toml --cluster local:2         a LocalCluster of 2 processes
    bake batch a.toml b.toml --scheduler tcp://sched:8786              an existing cluster

    client: items -> configs -> graphs -> keys -> what the cache lacks (scheduler.plan)
            -> one task per missing node, key "<kind>-<content key>", depending on its inputs' tasks
    worker: source task   -> the environment (graph.load_source), held in worker memory
            other tasks   -> scheduler.compute_node: the cache entry, built and renamed into place
                             (bake.cache.EntryCache.put: the same atomic publish as a local run)
    client: an item whose every task is done -> scheduler.finish: outputs and manifest copied from
            the cache as one set, exactly as a local run does (so the bytes are the same)

Failure semantics:
  - a worker that dies (kill -9, out of memory) with a task on it: Dask runs the task again on
    another worker; a task whose worker died more than ALLOWED_FAILURES times is reported failed
    (KilledWorker). --cluster sets Dask's `distributed.scheduler.allowed-failures` to it; with
    --scheduler the cluster's own setting applies (read back and printed).
  - an exception in a node is not retried (retries=0): the items that need the node fail with its
    `error:` text, as in a local run; without --keep-going the tasks not finished are cancelled
    and their items reported `not run`.
  - the cache must be one folder every worker sees at the same path (checked before any work:
    a probe file every worker must find); entries are published by rename, which needs a POSIX
    file system (local disk, NFS, Lustre, CephFS). Object stores (s3://...) are not supported.
  - the workers must run the same bake code as the client: each task compares its kind's code
    version (bake.pipeline.keys.code_version) with the client's and fails, naming both, if not.

Memory: each task asks for a `memory` resource, an estimate from the node's sizes with the input
gate's per-texel costs (bake.gates.budget; `node_memory`). --cluster gives each worker the memory
budget as its `memory` resource; with --scheduler the constraint applies when the workers declare
one (`dask worker --resources memory=16e9`), and a request above the largest worker's is lowered
to it (the node then runs alone on that worker) rather than waiting for ever.

Nothing is left behind: the LocalCluster's and Dask's working folders (spill, locks) are a temporary
folder removed at the end; nothing is written in the home folder. Dask is imported here only, when
a batch asks for it (the optional extra `dask`).
"""

import contextlib
import logging
import os
import shutil
import tempfile
import threading
import time
import uuid
from pathlib import Path

from bake.errors import BakeError

EXTRA = "bake-ibl[dask]"
ALLOWED_FAILURES = 3  # a node may lose its worker 3 times; the 4th loss fails its items (KilledWorker)
CONNECT_SECONDS = 3  # an unreachable scheduler is an error after this (a reachable one answers in milliseconds)
WORKER_WAIT_SECONDS = 30  # a reachable cluster with no worker yet: how long to wait for one
MEMORY = "memory"  # the Dask resource name nodes ask for
PROBE_PREFIX = "dask-probe-"
KILLED = "worker process ended before the item finished"
LOST = "the Dask scheduler cancelled the item's tasks (scheduler stopped or connection lost; expected it to run them)"


class NodeFailed(Exception):
    """A node's own error on a worker, as its one line (a BakeError's line, or `Type: text` for a
    bug); it crosses the network as that text only (a BakeError's attributes do not pickle back)."""

    def __init__(self, line):
        super().__init__(line)
        self.line = line

    def __reduce__(self):
        return (NodeFailed, (self.line,))


# ---------------------------------------------------------------------------- options
def parse_cluster(text):
    """`local` or `local:N` -> N (None: one worker per core)."""
    name, colon, count = str(text).partition(":")
    if name == "local" and not colon:
        return None
    if name == "local" and count.isdigit() and int(count) >= 1:
        return int(count)
    raise BakeError("--cluster", f"{text!r} is not a cluster (expected local or local:N with N >= 1 worker processes)")


def _dask(option):
    try:
        import dask  # noqa: F401
        import distributed
    except ImportError:
        raise BakeError(f"{option} needs the optional extra dask (expected pip install '{EXTRA}')") from None
    return distributed


# ---------------------------------------------------------------------------- memory
def _image_texels(path):
    """Pixels of an image file from its header (0 when it cannot be read: the worker reports that)."""
    try:
        import OpenImageIO as oiio

        inp = oiio.ImageInput.open(str(path))
        if inp is None:
            return 0
        spec = inp.spec()
        inp.close()
        return spec.width * spec.height
    except Exception:  # noqa: BLE001 - an estimate; reading the file is the source task's job
        return 0


def _source_texels(cfg, node):
    from bake.gates import budget
    from bake.gates.inputs import files_of
    from bake.ingest import procedural
    from bake.pipeline.config import source_path

    spec = node.settings["input"]
    if spec.startswith("procedural:"):
        try:
            return budget.texels("latlong", max(int(procedural.parse_spec(spec)[2]), 2))
        except BakeError:
            return 0
    return sum(_image_texels(f) for f in files_of(source_path(cfg, spec)))


def _out_texels(node):
    """Texels of a cube of the node's largest size setting (`size`, `*_size`): an upper bound for
    any layout it writes (a lat-long of width s has s*s/2 texels, a cube 6*s*s)."""
    sizes = [v for k, v in node.settings.items() if (k == "size" or k.endswith("_size")) and isinstance(v, int)]
    return 6 * max(sizes) ** 2 if sizes else 0


def node_memory(cfg, nodes, n):
    """Bytes a node holds at once, estimated from its sizes with the input gate's per-texel costs
    (bake.gates.budget): a source, its texels x PER_ENV_TEXEL; a product, its environment's
    texels x PER_ENV_TEXEL + its output's (a cube of its largest size setting) x
    PER_SPECULAR_TEXEL; a write or target node, the outputs of the products it reads x
    PER_SPECULAR_TEXEL. Generous, like the gate's: an upper bound, not a prediction."""
    from bake.gates import budget

    if n.kind == "source":
        return _source_texels(cfg, n) * budget.PER_ENV_TEXEL
    if n.kind in ("write", "target"):
        return sum(_out_texels(nodes[i]) for i in n.inputs) * budget.PER_SPECULAR_TEXEL
    env = sum(_source_texels(cfg, nodes[i]) for i in n.inputs)
    return env * budget.PER_ENV_TEXEL + _out_texels(n) * budget.PER_SPECULAR_TEXEL


# ---------------------------------------------------------------------------- worker side
_caches = {}
_caches_lock = threading.Lock()


def _environment(ctx):
    """The client's cache root, kernel threads and memory budget in a worker's environment."""
    threads = ctx["threads"] or os.environ.get("BAKE_THREADS") or _worker_threads()
    for var, value in (("BAKE_CACHE_DIR", ctx["root"]), ("BAKE_THREADS", threads), ("BAKE_MEMORY_BUDGET", ctx["budget"])):
        if value is not None and os.environ.get(var) != str(value):
            os.environ[var] = str(value)


_warm_span = {}  # wall-clock times (time.time()) of this worker's warm-up: start, end


def _warm():
    _warm_span.setdefault("start", time.time())
    _warm_span.setdefault("pid", os.getpid())  # a forkserver's: its workers inherit the warm-up
    from bake import products, runtime
    from bake.pipeline import graph, scheduler  # noqa: F401
    from bake.pipeline.keys import code_version

    # the code versions a task compares with the client's, computed (once per process) while the
    # client computes its own: the two read the source tree at nearly the same time
    for kind in (*products.registry(), "source", "write", "target"):
        code_version(kind)
    runtime.warp()
    _warm_span.setdefault("end", time.time())


def worker_timeline():
    """When this worker process started (psutil: to about 1 s, the kernel's boot time is whole
    seconds) and warmed up (wall-clock seconds), and whether it inherited the warm-up (forked)."""
    import psutil

    span = dict(_warm_span)
    return {"created": psutil.Process().create_time(), **span, "forked": span.pop("pid", None) not in (None, os.getpid())}


def dask_setup(worker):
    """Dask's preload hook, run as a worker starts (a LocalCluster's, or `dask worker ADDRESS
    --preload bake.pipeline.distributed`): bake's modules imported, the product registry found and
    warp initialised, 0.5-3 s a first task would otherwise pay, while the client reads the items.
    On a thread of its own: the hook runs on the worker's event loop, which must keep answering
    its nanny and the scheduler meanwhile (measured: a loaded machine took over 4 s, and the nanny
    killed the worker as hung). A task that starts before it ends waits on the same locks."""
    threading.Thread(target=_warm, name="bake-warm", daemon=True).start()


def warm(ctx):
    """The same on a worker started without the preload, as its first task (the client's cache root
    set first: warp's kernel cache is in it)."""
    _environment(ctx)
    _warm()
    return os.getpid()


def _enter(ctx, kind):
    """A task's set-up on its worker: the client's cache root, kernel threads and memory budget in
    the environment; the shared cache visible; the same code as the client's."""
    _environment(ctx)
    if not os.path.exists(ctx["probe"]):
        raise NodeFailed(f"{ctx['cache']}: the cache folder is not the client's on worker {_where()} (expected a "
                         f"folder every worker sees at the same path: --cache-dir / $BAKE_CACHE_DIR on a shared file system)")
    from bake.pipeline.keys import code_version

    mine = code_version(kind)
    if mine != ctx["code"][kind]:
        raise NodeFailed(f"worker {_where()}: runs other bake code than the client for {kind} nodes ({mine} vs "
                         f"{ctx['code'][kind]}; expected the same bake version and source on every worker)")
    with _caches_lock:  # one Cache per batch (its probe): what it has served is protected from its trims
        if _caches.get("probe") != ctx["probe"]:
            from bake.pipeline import graph

            _caches.update(probe=ctx["probe"], cache=graph.Cache(ctx["cache"]))
        return _caches["cache"]


def _worker_threads():
    """Kernel threads of a task on a worker of an existing cluster: its host's cores shared by the
    worker's task threads (one worker per host assumed, as `dask worker` starts by default)."""
    import distributed

    try:
        nthreads = distributed.get_worker().state.nthreads
    except (ValueError, AttributeError):
        nthreads = 1
    from bake.runtime import thread_count

    return max(1, thread_count() // max(1, nthreads))


def _where():
    import socket

    return f"{socket.gethostname()} pid {os.getpid()}"


class _Capture(logging.Handler):
    """bake's log records (warnings: repaired pixels, clamped values) of this task's thread, sent
    back to the client, which prints them as a local run would."""

    def __init__(self):
        super().__init__(logging.INFO)
        self.thread = threading.get_ident()
        self.records = []

    def emit(self, record):
        if record.thread == self.thread:
            self.records.append((record.levelno, record.getMessage()))


@contextlib.contextmanager
def _captured():
    log = logging.getLogger("bake")
    h = _Capture()
    log.addHandler(h)
    try:
        yield h.records
    finally:
        log.removeHandler(h)


def _failed(exc):
    if isinstance(exc, NodeFailed):
        return exc
    if isinstance(exc, BakeError):
        return NodeFailed(exc.line())
    return NodeFailed(f"{type(exc).__name__}: {exc}")


def source_task(ctx, cfg, node):
    """A source node on a worker: its environment (kept in the worker's memory for its products)."""
    _enter(ctx, node.kind)
    t0 = time.perf_counter()
    try:
        with _captured() as logs:
            env = _load_source(cfg, node)
    except Exception as exc:  # noqa: BLE001 - every failure is the node's one line
        raise _failed(exc) from None
    return {"env": env, "logs": logs, "seconds": round(time.perf_counter() - t0, 4)}


def _load_source(cfg, node):
    from bake.pipeline import graph

    return graph.load_source(cfg, node)


def node_task(ctx, cfg, nodes, name, src=None, *after):
    """A product, write or target node on a worker: its cache entry, built by the scheduler's own
    compute_node (atomic publish). `src` is its source task's result; `after` the results of the
    tasks it reads through the cache (only their order matters)."""
    from bake.gates.outputs import guard
    from bake.pipeline import scheduler

    n = nodes[name]
    cache = _enter(ctx, n.kind)
    t0 = time.perf_counter()
    try:
        with guard(), _captured() as logs:
            scheduler.compute_node(cfg, nodes, n, cache, lambda _name: src["env"], force=ctx["force"])
    except Exception as exc:  # noqa: BLE001
        raise _failed(exc) from None
    return {"node": name, "seconds": round(time.perf_counter() - t0, 4), "pid": os.getpid(), "logs": logs,
            "source": None if src is None else {"logs": src["logs"], "seconds": src["seconds"]}}


# ---------------------------------------------------------------------------- client side
class _Item:
    """One batch item in the client: its config, graph, plan, and the tasks it waits for."""

    def __init__(self, item):
        self.item, self.cfg, self.nodes, self.res, self.todo = item, None, None, None, []
        self.pending = set()  # task keys not finished
        self.done = False
        self.work_seconds = 0.0


def _row(item, **kw):
    return {"item": item["label"], "config": item["config"], "env": item.get("env"), "ok": False, "status": "failed",
            "error": None, **kw}


def _prepare(it, cache):
    """Config, graph and plan of an item in the client (the keys hash what the sources read, so the
    client must see the inputs too); errors are the item's, as in a local run."""
    from bake.pipeline import config as C
    from bake.pipeline import graph, scheduler

    item = it.item
    it.cfg = C.load(item["config"], output_dir=item.get("out"), source_override=item.get("env"))
    it.nodes = graph.build(it.cfg)
    it.res = scheduler.RunResult(it.cfg.name, it.cfg.output_dir)
    it.todo = scheduler.plan(it.nodes, cache, item.get("force", False), it.res)


def _task_key(n):
    return f"{n.kind}-{n.key}"


def _error_line(exc):
    if isinstance(exc, NodeFailed):
        return exc.line
    name = type(exc).__name__
    if name == "KilledWorker":
        return f"{KILLED} ({name}: {exc})"
    return f"{name}: {exc}"


class Cluster:
    """A Dask client (of an existing scheduler, or of a LocalCluster started here) with its facts:
    workers, the largest `memory` resource, the allowed failures; `close()` leaves nothing.

    An existing scheduler is connected at once (an unreachable one is an error within
    CONNECT_SECONDS); a LocalCluster starts on a thread of its own (2-5 s: its processes import
    Dask), while the client reads the items' configs, and `ready()` waits for it."""

    def __init__(self, scheduler=None, workers=None):
        option = "--scheduler" if scheduler else "--cluster"
        t0 = time.time()
        self.forked = forked = not scheduler and start_forkserver()  # before Dask's import here: the two overlap
        distributed = _dask(option)
        import dask

        self.started = t0  # the phases (`timeline`) are seconds from here
        self.timeline = {"dask imported": round(time.time() - t0, 3)}
        self.tmp = tempfile.mkdtemp(prefix="bake-dask-")
        self.cluster = self.client = self._failure = self._starting = None
        self._config = dask.config.set({
            "temporary-directory": self.tmp,  # spill and lock files of everything started here
            "distributed.scheduler.allowed-failures": ALLOWED_FAILURES,  # a LocalCluster's scheduler (in-process)
            # a LocalCluster's workers get the environment of a local pool's workers: none of Dask's
            # MALLOC_TRIM_THRESHOLD_ (which gives freed memory back at once, so every large numpy
            # array is faulted in again) and single-thread BLAS settings
            "distributed.nanny.pre-spawn-environ": {},
            **({"distributed.worker.multiprocessing-method": "forkserver"} if forked and _own_preload() else {}),
        })
        self._config.__enter__()
        try:
            if scheduler:
                self.kind, self.address = "scheduler", scheduler
                self.client = self._connect(distributed, scheduler)
                self.allowed_failures = self.client.run_on_scheduler(_allowed_failures)
                self.threads = None  # each worker: its host's cores / its own thread count (_enter)
                info = self.client.scheduler_info(n_workers=-1)["workers"]
                self.workers = len(info)
                self.memory = max((w.get("resources", {}).get(MEMORY, 0) for w in info.values()), default=0)
            else:
                from bake.gates import budget
                from bake.runtime import thread_count

                cores = thread_count()
                self.kind, self.address = "LocalCluster", None
                self.workers = workers or cores
                self.threads = max(1, cores // self.workers)  # kernel threads per worker, as the local pool splits them
                self.memory = budget.budget()  # each worker's `memory` resource: the per-process budget
                self.allowed_failures = ALLOWED_FAILURES
                self._starting = threading.Thread(target=self._start_local, args=(distributed,), name="bake-dask-start",
                                                  daemon=True)
                self._starting.start()
        except BaseException:
            self.close()
            raise

    def _start_local(self, distributed):
        try:
            self.cluster = distributed.LocalCluster(
                n_workers=self.workers, threads_per_worker=1, processes=True, dashboard_address=None,
                scheduler_kwargs={"dashboard_address": ":0"},  # its HTTP server on a free port: no warning if 8787 is taken
                local_directory=self.tmp, resources={MEMORY: self.memory}, silence_logs=logging.CRITICAL,
                preload=[__name__], env={"BAKE_THREADS": str(self.threads)})
            self.client = distributed.Client(self.cluster, set_as_default=False)
            self.address = self.cluster.scheduler_address
            self.mark("cluster up")
        except Exception as exc:  # noqa: BLE001 - reported by ready()
            self._failure = exc

    def mark(self, phase):
        """Record `phase` as reached now (seconds since the cluster was asked for)."""
        self.timeline.setdefault(phase, round(time.time() - self.started, 3))

    def ready(self):
        """The client, once the cluster is up (a LocalCluster that failed to start is an error)."""
        if self._starting is not None:
            self._starting.join()
            self._starting = None
            if self._failure is not None:
                raise BakeError("--cluster", f"the Dask LocalCluster did not start ({type(self._failure).__name__}: "
                                             f"{self._failure}) (expected {self.workers} worker processes)")
        return self.client

    def _connect(self, distributed, address):
        try:
            client = distributed.Client(address, timeout=CONNECT_SECONDS, set_as_default=False)
        except Exception as exc:  # noqa: BLE001 - any failure to connect is the option's one line
            raise BakeError("--scheduler", f"cannot reach a Dask scheduler at {address} within {CONNECT_SECONDS} s "
                                           f"({type(exc).__name__}: {exc}) (expected the address of a running "
                                           f"scheduler, tcp://HOST:PORT)") from None
        try:
            client.wait_for_workers(1, timeout=WORKER_WAIT_SECONDS)
        except Exception:  # noqa: BLE001
            client.close()
            raise BakeError("--scheduler", f"the Dask scheduler at {address} has no worker after {WORKER_WAIT_SECONDS} s "
                                           f"(expected a cluster with at least one worker)") from None
        return client

    def close(self):
        t0 = time.time()
        if self._starting is not None:
            self._starting.join()
            self._starting = None
        with contextlib.suppress(Exception):
            if self.client is not None:
                self.client.close(timeout=10)
        if self.cluster is not None:
            # A LocalCluster's workers hold nothing the batch needs any more (every entry is in the
            # shared cache): end their processes at once (0.2 s) instead of Dask's graceful retire
            # (1.5-3 s measured), then close the nannies and the scheduler.
            for nanny in list(getattr(self.cluster, "workers", {}).values()):
                with contextlib.suppress(Exception):
                    nanny.auto_restart = False
                    nanny.process.process.terminate()
            with contextlib.suppress(Exception):
                self.cluster.close(timeout=10)
        self.client = self.cluster = None
        if getattr(self, "kind", None) != "scheduler":  # forked or not: a forkserver that failed to start may have made its folder
            remove_forkserver_folder()
        with contextlib.suppress(Exception):
            self._config.__exit__(None, None, None)
        for _ in range(20):  # a worker still ending may write its last lock file while the folder goes
            shutil.rmtree(self.tmp, ignore_errors=True)
            if not os.path.exists(self.tmp):
                break
            time.sleep(0.1)
        self.timeline["close seconds"] = round(time.time() - t0, 3)

    def describe(self):
        mem = "no memory resource declared" if not self.memory else f"memory resource up to {_human(self.memory)}"
        where = f"a Dask scheduler at {self.address}" if self.kind == "scheduler" else "a Dask LocalCluster"
        return f"{where}: {self.workers} worker process(es), {mem}, {self.allowed_failures} allowed failure(s) per task"


FORKSERVER_PRELOAD = ["bake.pipeline.dask_forkserver"]  # imports Dask's worker, bake and warp; computes the code versions


def start_forkserver():
    """Start the forkserver a LocalCluster's workers are forked from, importing Dask, bake and warp
    once (FORKSERVER_PRELOAD) while the client imports Dask and reads the items; -> whether it runs.
    Without it (no forkserver on this platform, Dask not installed) the workers are spawned and
    import everything themselves, as `dask worker` processes do."""
    import importlib.util
    import multiprocessing

    if os.environ.get("BAKE_DASK_FORKSERVER", "1") == "0":  # spawned workers asked for (bench/bench_dask.py compares)
        return False
    if "forkserver" not in multiprocessing.get_all_start_methods() or importlib.util.find_spec("distributed") is None:
        return False
    from multiprocessing import forkserver

    try:
        _short_socket_folder()
        multiprocessing.get_context("forkserver").set_forkserver_preload(FORKSERVER_PRELOAD)
        forkserver.ensure_running()
    except Exception:  # noqa: BLE001 - spawned workers instead
        return False
    return True


# The forkserver listens on <folder>/listener-XXXXXXXX (a Unix socket), folder = pymp-XXXXXXXX in the
# temporary folder; a socket path has at most 107 bytes on Linux (sun_path). Found by the suite under
# pytest-xdist, whose per-test TMPDIR is long: the bind failed ("AF_UNIX path too long") and every
# worker was spawned instead, silently, leaving the folder behind.
SOCKET_PATH_MAX = 107
SOCKET_NAME_BYTES = len("/pymp-XXXXXXXX/listener-XXXXXXXX")


def _short_socket_folder():
    """Make multiprocessing's own folder (util.get_temp_dir) before the forkserver does, in /tmp
    when the temporary folder's path leaves no room for the socket's name; it is removed as
    get_temp_dir's is (at exit, or by remove_forkserver_folder)."""
    import shutil
    import tempfile
    from multiprocessing import process, util

    if process.current_process()._config.get("tempdir"):
        return
    base = tempfile.gettempdir()
    if len(os.fsencode(base)) + SOCKET_NAME_BYTES <= SOCKET_PATH_MAX or not os.path.isdir("/tmp"):
        return  # get_temp_dir's own folder fits
    folder = tempfile.mkdtemp(prefix="pymp-", dir="/tmp")
    util.Finalize(None, util._remove_temp_dir, args=(shutil.rmtree, folder), exitpriority=-100)
    process.current_process()._config["tempdir"] = folder


def remove_forkserver_folder():
    """Stop the forkserver and remove its socket folder (pymp-* in the temporary folder): bake
    exits without the atexit hook that would remove it. A later batch in the same process (`bake
    worker`) starts a new forkserver in a new folder: multiprocessing forgets the old one here as
    its own exit hook would (that hook cancelled: the folder is gone)."""
    from multiprocessing import forkserver, process, util

    with contextlib.suppress(Exception):
        forkserver._forkserver._stop()  # its workers are gone; it exits when told, the socket unlinked
    folder = process.current_process()._config.get("tempdir")
    if not folder:  # this process made no multiprocessing folder (get_temp_dir would make one)
        return
    shutil.rmtree(folder, ignore_errors=True)
    with contextlib.suppress(Exception):
        for fin in list(util._finalizer_registry.values()):
            if getattr(fin, "_args", None) == (shutil.rmtree, folder):
                fin.cancel()
        process.current_process()._config["tempdir"] = None


def _own_preload():
    """Dask sets its own forkserver preload (every package it knows of) the first time it forks,
    unless told it is set: ours is. False (spawned workers) when this Dask has no such flag."""
    import distributed.utils as du

    if not hasattr(du, "_forkserver_preload_set"):
        return False
    du._forkserver_preload_set = True
    return True


def _allowed_failures(dask_scheduler):
    return dask_scheduler.allowed_failures


def _human(n):
    from bake.gates.budget import human

    return human(int(n))


def _probe_check(path):
    return os.path.exists(path)


def run_batch(cluster, items, cache_dir=None, keep_going=False, record=None):
    """Run batch `items` (bake.cli.commands.batch.items_for) on `cluster` (a Cluster); `record(row)`
    is called once per item as it ends (ok or failed), in the rows' format of a local batch.
    Items not recorded were not run. Returns nothing; raises BakeError when the cluster cannot run
    the batch at all (the cache not shared)."""
    from bake.pipeline import graph
    from bake.pipeline.keys import code_version
    from bake.runtime import cache_dir as bake_cache_dir

    cache = graph.Cache(cache_dir)
    probe = cache.root / f"{PROBE_PREFIX}{uuid.uuid4().hex}"
    probe.write_bytes(b"")
    try:
        ctx = {"root": str(bake_cache_dir().resolve()), "cache": str(cache.root.resolve()), "probe": str(probe.resolve()),
               "threads": cluster.threads, "budget": os.environ.get("BAKE_MEMORY_BUDGET"), "force": False, "code": {}}

        # Every item's graph and plan, in the client, while a LocalCluster starts. Without
        # --keep-going, an item that fails here stops the batch before any task is submitted.
        its = []
        for item in items:
            it = _Item(item)
            try:
                _prepare(it, cache)
            except BakeError as exc:
                record(_row(item, error=exc.line(), seconds=0.0))
                if not keep_going:
                    return
                continue
            except Exception as exc:  # noqa: BLE001 - a bug: reported as the local batch does
                record(_row(item, error=f"{type(exc).__name__}: {exc}", seconds=0.0))
                if not keep_going:
                    return
                continue
            its.append(it)
        for it in its:
            for n in it.nodes.values():
                ctx["code"].setdefault(n.kind, code_version(n.kind))
        cluster.mark("planned")

        client = cluster.ready()
        cluster.mark("ready")
        seen = client.run(_probe_check, str(probe))
        blind = sorted(w for w, ok in seen.items() if not ok)
        if blind:
            raise BakeError(cache.root, f"the cache folder is not visible from worker(s) {', '.join(blind)} (expected a "
                                        f"folder every worker sees at the same path: --cache-dir / $BAKE_CACHE_DIR on a "
                                        f"shared file system)")
        # a worker started without the preload warms up first (for the others it is a no-op)
        warming = [client.submit(warm, ctx, key=f"warm-{uuid.uuid4().hex}", workers=[w], allow_other_workers=False,
                                 pure=False) for w in seen]

        # One task per missing node; a key two items share is one task.
        futures, sources, waiting, names = {}, {}, {}, {}
        for it in its:
            force = it.item.get("force", False)
            c = {**ctx, "force": force}
            for name in it.todo:
                n = it.nodes[name]
                key = _task_key(n)
                it.pending.add(key)
                waiting.setdefault(key, []).append(it)
                names[(id(it), key)] = name
                if key in futures:
                    continue
                src = None
                if n.kind not in ("write", "target") and n.inputs:
                    s = it.nodes[n.inputs[0]]
                    skey = _task_key(s)
                    if skey not in sources:
                        sources[skey] = client.submit(source_task, c, it.cfg, s, key=skey, retries=0,
                                                      resources=_resources(cluster, it.cfg, it.nodes, s))
                    src = sources[skey]
                after = [futures[_task_key(it.nodes[i])] for i in n.inputs
                         if i in it.todo and _task_key(it.nodes[i]) in futures] if src is None else []
                futures[key] = client.submit(node_task, c, it.cfg, it.nodes, name, src, *after, key=key, retries=0,
                                             resources=_resources(cluster, it.cfg, it.nodes, n))
        cluster.mark("submitted")
        cluster.timeline["tasks"] = len(futures) + len(sources)
        sources.clear()  # their tasks are held by the tasks that read them: an environment is released after its last
        for it in its:
            if not it.pending:  # everything cached
                _assemble(it, cache, record)

        distributed = _dask("--cluster")
        stop = False
        work = [0.0]  # seconds the workers spent in bake's code (tasks' own timings)
        with client.as_current():  # as_completed asks for the current client (none is set as default)
            done = distributed.as_completed(list(futures.values()))
        for fut in done:
            key = fut.key
            if fut.status == "cancelled":
                continue
            if fut.status == "error":
                line = _error_line(fut.exception())
                for it in waiting.get(key, []):
                    if not it.done:
                        it.done = True
                        record(_row(it.item, error=line, seconds=round(it.work_seconds, 3)))
                        stop = stop or not keep_going
            else:
                r = fut.result()
                cluster.mark("first task done")
                work[0] += r["seconds"] + (r["source"]["seconds"] if r["source"] is not None else 0.0)
                _relog(r, waiting.get(key, []), cache)
                for it in waiting.get(key, []):
                    name = names[(id(it), key)]
                    it.pending.discard(key)
                    it.work_seconds += r["seconds"]
                    it.res.computed.append(name)
                    it.res.timings[name] = {"status": "computed", "seconds": r["seconds"]}
                    if r["source"] is not None:
                        src_name = it.nodes[name].inputs[0]
                        if src_name not in it.res.loaded:
                            it.res.loaded.append(src_name)
                            it.res.timings[src_name] = {"status": "read", "seconds": r["source"]["seconds"]}
                    if not it.done and not it.pending:
                        _assemble(it, cache, record)
            if stop:
                client.cancel([f for f in futures.values() if not f.done()])
                break
        if not stop:  # tasks cancelled under us (the scheduler or the connection lost): their items failed
            for it in its:
                if not it.done:
                    it.done = True
                    record(_row(it.item, error=LOST, seconds=round(it.work_seconds, 3)))
        cluster.mark("last task done")
        cluster.timeline["task seconds"] = round(work[0], 3)
        cluster.timeline["assembly seconds"] = round(_assembly_seconds(its), 3)
        futures.clear()
        del warming
        _worker_timelines(cluster, client)
    finally:
        with contextlib.suppress(OSError):
            probe.unlink()


def _assembly_seconds(its):
    return sum(getattr(it, "assembly_seconds", 0.0) for it in its)


def _worker_timelines(cluster, client):
    """Each worker's process start and warm-up, in seconds from the cluster's request (the
    report's `dask.timeline`; an existing cluster's workers may predate it: negative)."""
    try:
        import psutil

        me = psutil.Process()
        cluster.timeline["client cpu seconds"] = round(sum(me.cpu_times()[:2]), 3)
        cpu = 0.0
        for p in me.children(recursive=True):  # the forkserver, a LocalCluster's workers
            with contextlib.suppress(psutil.Error):
                cpu += sum(p.cpu_times()[:2])
        cluster.timeline["other processes cpu seconds"] = round(cpu, 3)
        seen = client.run(worker_timeline)
    except Exception:  # noqa: BLE001 - figures only
        return
    for i, (_, w) in enumerate(sorted(seen.items())):
        cluster.timeline[f"worker {i} forked warm"] = w.pop("forked")
        for what, at in w.items():
            cluster.timeline[f"worker {i} {'process started' if what == 'created' else 'warm ' + what}"] = \
                round(at - cluster.started, 3)


def _resources(cluster, cfg, nodes, n):
    if not cluster.memory:
        return None
    return {MEMORY: min(max(node_memory(cfg, nodes, n), 1 << 20), cluster.memory)}


_relogged = set()


def _relog(result, items, cache):
    """Print a task's log records in the client, naming output files as a local run does."""
    from bake.pipeline import scheduler

    recs = list(result["logs"])
    if result["source"] is not None:
        recs = [r for r in result["source"]["logs"] if r not in _relogged] + recs
        _relogged.update(result["source"]["logs"])
    if not recs or not items:
        return
    with scheduler._renamed_logs(cache.tmp, items[0].cfg.output_dir):
        for level, msg in recs:
            logging.getLogger("bake").log(level, msg)


def _assemble(it, cache, record):
    """An item whose every node is in the cache: its outputs and manifest, written by the client
    exactly as a local run writes them (scheduler.finish)."""
    from bake.gates.outputs import guard
    from bake.pipeline import scheduler
    from bake.progress import Reporter

    it.done = True
    t0 = time.perf_counter()
    try:
        with guard():
            scheduler.finish(it.cfg, it.nodes, cache, it.res, Reporter(mode="quiet"), t0)
    except BakeError as exc:
        record(_row(it.item, error=exc.line(), seconds=round(it.work_seconds, 3)))
        return
    res = it.res
    it.assembly_seconds = time.perf_counter() - t0
    record(_row(it.item, ok=True, status="ok", output_dir=str(res.output_dir), manifest=str(res.manifest),
                computed=len(res.computed), cached=len(res.cached), written=len(res.written),
                seconds=round(it.work_seconds + time.perf_counter() - t0, 3)))
