"""Warp start-up, the kernel cache, and splitting launches across the CPU cores.

Warp compiles each kernel module once and keeps the object code in its kernel cache; a warm
start loads it in milliseconds. The cache lives in `$BAKE_CACHE_DIR/warp` (default
`~/.cache/bake/warp`), so a CLI run never recompiles what an earlier run built.

A CPU launch runs on one thread but releases the GIL, so `launch_split` cuts a launch into
contiguous index ranges, one Python thread per range (warp-cpu-notes.md: 1.9x on 2 cores).
Every output element is written by exactly one thread, so the result does not depend on the
thread count.
"""

import os
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

_lock = threading.Lock()
_wp = None


def cache_dir() -> Path:
    root = os.environ.get("BAKE_CACHE_DIR")
    if root:
        return Path(root)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return Path(xdg) / "bake" if xdg else Path.home() / ".cache" / "bake"


def thread_count() -> int:
    """Threads used for kernel launches: $BAKE_THREADS, else the number of usable cores."""
    env = os.environ.get("BAKE_THREADS")
    if env:
        return max(1, int(env))
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _init_quietly(wp):
    # Warp's native loader prints a CUDA-driver warning on machines without a GPU; it goes to
    # the C stderr, so silence file descriptor 2 for the duration of wp.init().
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        wp.init()
    finally:
        os.dup2(saved, 2)
        os.close(devnull)
        os.close(saved)


_preload = None


def preload():
    """Start importing warp on a background thread (returns at once).

    `import warp` is 0.3-0.5 s of Python (its builtin table) that a command can overlap with
    reading its input; `warp()` then only initialises. Only the import runs there: wp.init()
    silences file descriptor 2 for a moment and stays on the calling thread. Warp's imports
    never reach bake's modules, so the two threads cannot wait on each other's import locks.
    """
    global _preload
    with _lock:
        if _wp is None and _preload is None and "warp" not in sys.modules:
            _preload = threading.Thread(target=_import_warp, name="bake-warp-import", daemon=True)
            _preload.start()


def _import_warp():
    try:
        import warp  # noqa: F401
    except Exception:  # noqa: BLE001 - warp() imports again on the caller's thread and reports it
        pass


def warp():
    """Import and initialise warp once (CPU only, quiet, project kernel cache)."""
    global _wp
    with _lock:
        if _wp is None:
            if _preload is not None:
                _preload.join()
            import warp as wp

            wp.config.log_level = 40  # errors only: no banner, no per-module load lines
            wp.config.quiet = True
            wp.config.enable_backward = False  # no autodiff anywhere: 2.5x faster cold compile
            wp.config.kernel_cache_dir = str(cache_dir() / "warp")
            _init_quietly(wp)
            _wp = wp
    return _wp


def launch_split(kernel, n, inputs, threads=None):
    """Launch `kernel` over n items as contiguous chunks, a few per thread.

    The kernel's last argument must be an `int` offset added to `wp.tid()`; `inputs` holds all
    the other arguments. Each chunk writes disjoint outputs, so results are bit-identical for
    any thread count. A few chunks per thread balance uneven work (sun pixels, pole rows) at
    ~8 us a launch; more cost more than they balance (measured on the resampler).
    """
    launch_many([(kernel, n, inputs, 1.0)], threads, chunks_per_thread=4)


def launch_many(launches, threads=None, chunks_per_thread=8):
    """Run several independent launches on one pool: `launches` = [(kernel, n, inputs, cost)],
    cost = the work of one item (e.g. samples per texel), each kernel as in `launch_split`.

    Each launch is cut into chunks of about equal work (`chunks_per_thread` per thread over the
    whole set), and the chunks run largest first, so a launch of a few expensive items (the 1x1
    level of a chain) overlaps the others instead of leaving a core idle at the end of its own
    launch. Every output element is still written by one chunk only: bit-identical for any
    thread count.
    """
    wp = warp()
    launches = [(k, n, inp, float(c)) for k, n, inp, c in launches if n > 0]
    threads = thread_count() if threads is None else max(1, threads)
    if threads == 1:
        for kernel, n, inputs, _ in launches:
            wp.launch(kernel, dim=n, inputs=[*inputs, 0], device="cpu")
        return
    total = sum(n * c for _, n, _, c in launches)
    target = max(total / (threads * chunks_per_thread), 1e-30)
    jobs = []
    for kernel, n, inputs, cost in launches:
        chunks = int(min(n, max(1, round(n * cost / target))))
        bounds = [n * i // chunks for i in range(chunks + 1)]
        jobs += [((bounds[i + 1] - bounds[i]) * cost, kernel, inputs, bounds[i], bounds[i + 1] - bounds[i])
                 for i in range(chunks) if bounds[i + 1] > bounds[i]]
    jobs.sort(key=lambda j: -j[0])

    def run(job):
        _, kernel, inputs, start, count = job
        wp.launch(kernel, dim=count, inputs=[*inputs, start], device="cpu")

    if len(jobs) == 1:
        run(jobs[0])
        return
    # Load (compile or read from the cache) each module on this thread first, so the chunk
    # threads do not race to compile it; then every chunk runs in the pool.
    for kernel in {id(k): k for k, _, _, _ in launches}.values():
        wp.load_module(kernel.module, device="cpu")
    with ThreadPoolExecutor(max_workers=threads) as pool:
        list(pool.map(run, jobs))
