"""Warp start-up, the kernel cache, and splitting launches across the CPU cores.

Warp compiles each kernel module once and keeps the object code in its kernel cache; a warm
start loads it in milliseconds. The cache lives in `$BAKE_CACHE_DIR/warp` (default
`~/.cache/bake/warp`), so a CLI run never recompiles what an earlier run built.

Warp trusts its cache: a truncated or emptied object file or .meta is an exception at load, a
flipped byte in the object code a crash (SIGSEGV) or wrong numbers (all measured). So bake keeps
a manifest of the files of every module folder it has seen warp load (`bake-kernels.json` in
warp's versioned cache folder: sha256, size and stat of each object / .meta file; the .cpp
source is never read when the object exists) and checks it when warp is initialised: a folder
whose files no longer match is removed, so warp compiles it again. See `check_kernel_cache`.

A CPU launch runs on one thread but releases the GIL, so `launch_split` cuts a launch into
contiguous index ranges, one Python thread per range (measured 1.9x on 2 cores; docs/references.md).
Every output element is written by exactly one thread, so the result does not depend on the
thread count.

Kernels made by `factory(module, name, *args)` are recorded at their first launch, so that a
later process can launch them without importing warp (bake.native). Code written for both ways
takes its arguments from an array set: `WARP` (warp arrays over numpy memory, warp structs) or
`NUMPY` (numpy arrays and bake.native.Structs, kernels from their records or falling back to
warp), `arrays_for()` picking the one this process can use.
"""

import contextlib
import functools
import json
import logging
import os
import re
import shutil
import sys
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from bake import cache

_lock = threading.Lock()
_wp = None
log = logging.getLogger("bake.runtime")


cache_dir = cache.cache_dir  # bake's cache folder (bake.cache); warp's kernel cache is its warp/ folder


def thread_count() -> int:
    """Threads used for kernel launches: $BAKE_THREADS, else the number of usable cores."""
    env = os.environ.get("BAKE_THREADS")
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            from bake.errors import ConfigError

            raise ConfigError("BAKE_THREADS", f"{env!r} is not a thread count (expected a positive integer)") from None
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


def preload(native_kernels=()):
    """Start importing warp on a background thread (returns at once).

    `import warp` is 0.3-0.5 s of Python (its builtin table) that a command can overlap with
    reading its input; `warp()` then only initialises. Only the import runs there: wp.init()
    silences file descriptor 2 for a moment and stays on the calling thread. Warp's imports
    never reach bake's modules, so the two threads cannot wait on each other's import locks.

    `native_kernels`: the kernel modules of a command that can launch them without warp
    (bake.native): when they will probably launch natively, warp is not imported at all (an
    import under way would make every launch go through warp) and warp's native libraries are
    made ready on the thread instead.
    """
    global _preload
    if native_kernels:
        from bake import native

        if native.expected(native_kernels):
            return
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
            _guard_kernel_cache(wp)
            _wp = wp
    return _wp


# ------------------------------------------------------------------------------ kernel cache
KERNEL_MANIFEST = "bake-kernels.json"
KERNEL_FORMAT = "bake-kernels-1"
SOURCE_SUFFIXES = (".cpp", ".cu")  # codegen output: never read when the object code exists
RACY_SECONDS = 2.0  # a file changed within this of its record may change again within the same
#                     timestamp tick: its stat is not trusted, its bytes are hashed next time (as
#                     git treats "racily clean" index entries)
_BUILD_FOLDER = re.compile(r"_p\d+_t\d+$")  # warp's build folder of a compile under way (never touched)
_kernels = {"root": None, "modules": {}}  # the manifest in memory: {folder: {file: [sha256, stat]}}
_kernels_lock = threading.Lock()
_seen_binaries = set()  # object files loaded by this process whose folder is in the manifest
kernel_check = {}  # the last check's figures: folders, files hashed, removed, milliseconds


def _stat_key(st, now):
    """What says a file is unchanged without reading it; None while a change could share its tick."""
    if now - st.st_ctime < RACY_SECONDS:
        return None
    return [st.st_size, st.st_ino, st.st_mtime_ns, st.st_ctime_ns]


def _guarded_files(folder):
    """The files of a module folder that warp reads on a cached load (all but the sources)."""
    return sorted(e.name for e in os.scandir(folder) if not e.name.endswith(SOURCE_SUFFIXES)
                  and (e.is_symlink() or not e.is_dir()))


def _plausible(path):
    """A file never recorded (a cache warp built before bake kept a manifest) is taken on first
    sight if it is whole: an ELF object whose section headers lie inside it, a .meta that is a
    JSON object. Catches truncation and emptying, not a flipped byte."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError:
        return False
    if path.endswith(".o"):
        if len(data) < 64 or data[:4] != b"\x7fELF" or data[4] not in (1, 2) or data[5] not in (1, 2):
            return False
        order = "little" if data[5] == 1 else "big"
        off, ent, num = (0x28, 0x3A, 0x3C) if data[4] == 2 else (0x20, 0x2E, 0x30)
        width = 8 if data[4] == 2 else 4
        shoff = int.from_bytes(data[off : off + width], order)
        shentsize, shnum = int.from_bytes(data[ent : ent + 2], order), int.from_bytes(data[num : num + 2], order)
        return shnum > 0 and shentsize > 0 and shoff + shentsize * shnum <= len(data)
    if path.endswith(".meta"):
        try:
            return isinstance(json.loads(data.decode("utf-8")), dict)
        except ValueError:
            return False
    return True


def _record(folder, names, now):
    rec = {}
    for name in names:
        p = os.path.join(folder, name)
        rec[name] = [cache.sha256_file(p), _stat_key(os.stat(p), now)]
    return rec


def _remove_module(root, name):
    """Move a damaged module folder out of warp's sight at once (one rename), then delete it."""
    src = os.path.join(root, name)
    dst = os.path.join(root, f".damaged-{name}-{uuid.uuid4().hex[:8]}")
    try:
        os.rename(src, dst)
    except OSError:
        dst = src
    shutil.rmtree(dst, ignore_errors=True)
    if os.path.exists(src):
        log.warning("%s: damaged kernel cache folder could not be removed", src)


def _read_manifest(root):
    try:
        with open(os.path.join(root, KERNEL_MANIFEST), encoding="utf-8") as f:
            doc = json.load(f)
        if doc.get("format") == KERNEL_FORMAT and isinstance(doc.get("modules"), dict):
            return {name: rec for name, rec in doc["modules"].items() if _well_formed(rec)}
    except (OSError, ValueError, AttributeError):  # absent or damaged: every folder is unknown
        pass
    return {}


def _well_formed(rec):
    """{file: [sha256 hex, stat key or None]}; a damaged record leaves its folder unknown."""
    return isinstance(rec, dict) and all(
        isinstance(v, list) and len(v) == 2 and isinstance(v[0], str)
        and (v[1] is None or (isinstance(v[1], list) and len(v[1]) == 4)) for v in rec.values())


def _write_manifest(root, modules, removed=()):
    """Merge with what other processes recorded meanwhile, write by temp file + rename. A lost
    update only means a folder is taken on first sight again at the next start."""
    merged = {**_read_manifest(root), **modules}
    for name in removed:
        merged.pop(name, None)
    path = os.path.join(root, KERNEL_MANIFEST)
    tmp = f"{path}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp"
    try:
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump({"format": KERNEL_FORMAT, "modules": merged}, f, sort_keys=True, separators=(",", ":"))
        os.replace(tmp, path)
    except OSError:  # a read-only cache: nothing is recorded, nothing breaks
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def _check_folder(folder, rec, now):
    """-> (intact, its record now, files hashed, record changed). Recorded files: stat compared,
    hashed when it differs. Files never recorded: `_plausible`, then recorded."""
    new, hashed, changed = {}, 0, False
    try:
        for fname, (digest, stat) in rec.items():
            p = os.path.join(folder, fname)
            st = os.stat(p)
            if stat != [st.st_size, st.st_ino, st.st_mtime_ns, st.st_ctime_ns]:
                hashed += 1
                if cache.sha256_file(p) != digest:
                    return False, None, hashed, True
                changed |= stat != _stat_key(st, now)
            new[fname] = [digest, _stat_key(st, now)]
        unrecorded = [n for n in _guarded_files(folder) if n not in rec]
        if unrecorded:
            if not all(_plausible(os.path.join(folder, n)) for n in unrecorded):
                return False, None, hashed, True
            new.update(_record(folder, unrecorded, now))
            hashed += len(unrecorded)
            changed = True
    except OSError:  # a recorded file is gone, or unreadable
        return False, None, hashed, True
    return True, new, hashed, changed


def check_kernel_cache(root):
    """Check warp's kernel cache folder `root` against the manifest; remove what does not match.

    A recorded folder must still hold every recorded file with the same bytes: its stat (size,
    inode, mtime, ctime) is compared first and the file hashed only when that differs (any
    write changes the ctime, which no tool sets back). A file that is not recorded, in any
    folder, is taken on first sight if `_plausible`. A folder that fails is removed and warp
    compiles it again on its next load. Returns the figures (also kept in `kernel_check`)."""
    t0 = time.perf_counter()
    root = os.fspath(root)
    now = time.time()
    known = _read_manifest(root)
    modules, removed, hashed, dirty = {}, [], 0, False
    try:
        listing = list(os.scandir(root))
    except OSError:
        listing = []
    entries = [e.name for e in listing if e.is_dir(follow_symlinks=False) and e.name.startswith("wp_")
               and not _BUILD_FOLDER.search(e.name)]
    for e in listing:  # what an earlier removal could not delete
        if e.name.startswith(".damaged-"):
            shutil.rmtree(e.path, ignore_errors=True)
    for name in sorted(entries):
        folder = os.path.join(root, name)
        rec = known.get(name) or {}
        ok, new, n, changed = _check_folder(folder, rec, now)
        if not ok and rec:
            # Another process may have removed and rebuilt this folder since the manifest was read
            # (it drops the old record first): judge it by the record on disk now before removing it.
            fresh = _read_manifest(root).get(name) or {}
            if fresh != rec:
                ok, new, m, changed = _check_folder(folder, fresh, now)
                n += m
        hashed += n
        if ok:
            modules[name] = new
            dirty |= changed
        else:
            _remove_module(root, name)
            removed.append(name)
    gone = [n for n in known if n not in modules and n not in removed]
    if dirty or removed or gone:
        _write_manifest(root, modules, removed=[*removed, *gone])
    with _kernels_lock:
        _kernels["root"], _kernels["modules"] = root, modules
    kernel_check.clear()
    kernel_check.update(folders=len(entries), hashed=hashed, removed=removed, ms=round((time.perf_counter() - t0) * 1e3, 3))
    if removed:
        log.info("kernel cache: %d damaged module folder(s) removed (compiled again): %s", len(removed), ", ".join(removed))
    return dict(kernel_check)


def _note_loaded(binary_path):
    """Record the folder of a module warp has just compiled (or loaded unrecorded) at once, so a
    change to it before the next start is caught."""
    folder = os.path.dirname(binary_path)
    name = os.path.basename(folder)
    with _kernels_lock:
        root = _kernels["root"]
        if root is None or os.path.normpath(os.path.dirname(folder)) != os.path.normpath(root):
            _seen_binaries.add(binary_path)
            return
        rec = _kernels["modules"].get(name) or {}
        try:
            names = _guarded_files(folder)
            missing = [n for n in names if n not in rec]
            if missing:
                rec = {**rec, **_record(folder, missing, time.time())}
                _kernels["modules"][name] = rec
                _write_manifest(root, {name: rec})
        except OSError:
            pass
        _seen_binaries.add(binary_path)


def loaded_kernel_files():
    """The object files of the modules this process has loaded (tests pick one to damage)."""
    with _kernels_lock:
        return sorted(_seen_binaries)


def _guard_kernel_cache(wp):
    """Check the cache (see check_kernel_cache) and have every module load recorded."""
    try:
        check_kernel_cache(wp.config.kernel_cache_dir)
    except Exception:  # noqa: BLE001 - the check must never stop a run; warp then loads as before
        log.debug("kernel cache check failed", exc_info=True)
    module = getattr(wp, "Module", None)
    load = getattr(module, "load", None)
    if load is None or getattr(load, "_bake_records", False):
        return

    @functools.wraps(load)
    def recorded_load(self, *args, **kwargs):
        exe = load(self, *args, **kwargs)
        path = getattr(exe, "binary_path", None)
        if path is not None and path not in _seen_binaries:
            _note_loaded(path)
        return exe

    recorded_load._bake_records = True
    module.load = recorded_load


# ------------------------------------------------------------------------------ kernels and arrays
def factory(module, name, *args):
    """The kernel(s) of `module.name(*args)` (or the kernel `module.name` itself, args empty),
    through warp; remembered as made by this call, so that their first launch records them for
    launches without warp (bake.native)."""
    import importlib

    from bake import native

    warp()
    obj = getattr(importlib.import_module(module), name)
    return native.remember(obj if native.is_kernel(obj) else obj(*args), module, name, args)


class _WarpFallback:
    """A kernel of a process without warp that has no usable record (bake.native): warp is
    imported at its first launch, the factory called, and the numpy arguments wrapped (no copy)
    in the types the kernel declares. Its launch then records it."""

    def __init__(self, module, name, args, index, kernel=None):
        self.key = (module, name, tuple(args), index)
        self.kernel = kernel

    def get(self):
        if self.kernel is None:
            got = factory(self.key[0], self.key[1], *self.key[2])
            self.kernel = got[self.key[3]] if isinstance(got, tuple) else got
        return self.kernel

    def warp_args(self, args):
        from bake import native

        wp, k = warp(), self.get()
        return [native.to_warp(wp, a.type, v) for a, v in zip(k.adj.args, args)]


class WarpArrays:
    """Kernel arguments as warp arrays over numpy memory and warp structs, launched by warp."""

    native = False

    def empty(self, n, kind):
        from bake import native

        return self.view(native.host(n, kind), kind)

    def view(self, a, kind):
        wp = warp()
        t = {"vec2": wp.vec2, "vec3": wp.vec3, "vec4": wp.vec4, "int32": wp.int32, "float64": wp.float64}.get(kind, float)
        return wp.array(a, dtype=t, device="cpu", copy=False)

    def numpy(self, a):
        return a.numpy()

    def struct(self, of, **fields):
        import importlib

        warp()
        s = getattr(importlib.import_module(of[0]), of[1])()
        for k, v in fields.items():
            setattr(s, k, v)
        return s

    def kernels(self, module, name, *args):
        return factory(module, name, *args)


class NumpyArrays(WarpArrays):
    """Kernel arguments as numpy arrays and bake.native.Structs, for a process without warp:
    each kernel launches from its record (bake.native) or, without one, falls back to warp."""

    native = True

    def view(self, a, kind):
        return a

    def numpy(self, a):
        return a

    def struct(self, of, **fields):
        from bake import native

        return native.Struct(of, **fields)

    def kernels(self, module, name, *args):
        from bake import native

        n = native.count(module, name, args)
        if n is None:  # nothing recorded for this call: warp's kernels, taking numpy arguments
            got = factory(module, name, *args)  # (their launches write the records)
            wrap = lambda i, k: _WarpFallback(module, name, args, i, k)  # noqa: E731
            return tuple(wrap(i, k) for i, k in enumerate(got)) if isinstance(got, tuple) else wrap(0, got)
        got = tuple(native.load((module, name, tuple(args), i)) or _WarpFallback(module, name, args, i)
                    for i in range(max(n, 1)))
        return got if n else got[0]


WARP = WarpArrays()
NUMPY = NumpyArrays()


def arrays_for(native_ok=True):
    """The array set a caller uses: numpy's where launches without warp are allowed and warp is
    not imported (bake.native.enabled), else warp's."""
    from bake import native

    return NUMPY if native_ok and native.enabled() else WARP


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

    A kernel is a warp kernel, or one of bake.native's (a recorded kernel launched from its
    object file without warp, with numpy arguments; or one that falls back to warp): the chunks
    are the same either way. A warp kernel made by `factory` is recorded after its
    first launch here.
    """
    from bake import native

    launches = [(k, n, inp, float(c)) for k, n, inp, c in launches if n > 0]
    launches = [(k.get(), n, k.warp_args(inp), c) if isinstance(k, _WarpFallback) else (k, n, inp, c)
                for k, n, inp, c in launches]
    wp = warp() if any(not isinstance(k, native.NativeKernel) for k, _, _, _ in launches) else None

    def launch(kernel, count, args):
        if wp is None or isinstance(kernel, native.NativeKernel):
            kernel.launch(count, args)
        else:
            wp.launch(kernel, dim=count, inputs=args, device="cpu")

    threads = thread_count() if threads is None else max(1, threads)
    if threads == 1:
        for kernel, n, inputs, _ in launches:
            launch(kernel, n, [*inputs, 0])
        _record_native(launches, wp)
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
        launch(kernel, count, [*inputs, start])

    if len(jobs) == 1:
        run(jobs[0])
        _record_native(launches, wp)
        return
    # Load (compile or read from the cache) each module on this thread first, so the chunk
    # threads do not race to compile it; then every chunk runs in the pool.
    if wp is not None:
        for kernel in {id(k): k for k, _, _, _ in launches if not isinstance(k, native.NativeKernel)}.values():
            wp.load_module(kernel.module, device="cpu")
    with ThreadPoolExecutor(max_workers=threads) as pool:
        list(pool.map(run, jobs))
    _record_native(launches, wp)


def _record_native(launches, wp):
    """Record the warp kernels just launched for native launches (bake.native.record)."""
    if wp is None:
        return
    from bake import native

    for kernel in {id(k): k for k, _, _, _ in launches if not isinstance(k, native.NativeKernel)}.values():
        native.record(kernel, wp)
