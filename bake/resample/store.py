"""Tables that depend on shapes only, kept on disk between runs, as warp keeps compiled kernels.

A resampling plan (bake/resample/__init__.py), a layout's texel solid angles and a chain's level weights
(bake/resample/chain.py) depend on the layouts' shapes only, and a build system converts maps of a few
sizes again and again, one process each: what is computed once is read back from
`$BAKE_CACHE_DIR/plans` (a 512 cube's plan in ~8 ms, against ~50 ms to compute it on two cores;
a 2048x1024 chain's level weights in ~3 ms against ~20 ms).

An entry is a set of named numpy arrays under a key, kept with the cache library (bake/cache.py:
a Store of files): its name hashes the key with what the numbers come from -- the import closure
of the code that computes them (bake.codeversion over CODE_ROOTS, warp's version included) and
this CPU's feature flags (warp compiles for the host CPU, and a table made elsewhere could differ
in its last bits). It is published by a temporary file and a rename and the folder is kept under
STORE_BYTES, least recently used first (bake.cache.Store). A file holds a header line (JSON:
format, key, each array's name, dtype and shape), the arrays' bytes and a CRC-32 of the header
and the arrays; it is read only when its names, dtypes, shapes and checksum agree with what the
caller expects (anything else is computed again). The format stays a specialised file rather than
an EntryCache folder because the arrays are memory-mapped in place from it (np.memmap: no copy,
the page cache serves them) and it must be checked in a few ms: a folder, its info.json and a
sha256 per file would cost several times the 3-8 ms a read takes. `BAKE_PLAN_CACHE=0` turns it
off. Nothing that goes wrong here is an error: the tables can always be computed instead.
"""

import functools
import hashlib
import json
import logging
import os
import threading
import zlib
from pathlib import Path

import numpy as np

from bake.cache import crc32, used

log = logging.getLogger("bake.plans")

FORMAT = "bake-tables-2"  # 2: the CRC-32 covers the header line too
STORE_BYTES = 1 << 30
MIN_TEXELS = 1 << 16  # smaller tables are computed faster than a file is read
CODE_ROOTS = ("bake.resample", "bake.resample.chain")  # what computes the tables (bake.codeversion)


def enabled() -> bool:
    return os.environ.get("BAKE_PLAN_CACHE", "1") != "0"


def directory() -> Path:
    from bake.runtime import cache_dir

    return cache_dir() / "plans"


@functools.lru_cache(maxsize=1)
def _fingerprint() -> bytes:
    """What the tables' bits depend on besides their keys: the code (the import closure of
    CODE_ROOTS, bake.codeversion; warp's version is part of it), the host CPU."""
    from bake.codeversion import code_version

    h = hashlib.sha256(FORMAT.encode())
    h.update(code_version(CODE_ROOTS).encode())
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line for line in f if line.startswith("flags")), "")
    except OSError:
        import platform

        flags = platform.processor() + platform.machine()
    h.update(flags.encode())
    return h.digest()


def _store():
    from bake.cache import Store

    return Store(directory(), ".tables", STORE_BYTES)


def path_for(key) -> Path:
    return _store().path(_fingerprint(), key)


def load(key, expect):
    """The arrays kept under `key` as {name: array}, or None (absent, damaged, not what is
    expected, caching off, or anything else gone wrong). `expect` = {name: (dtype, shape)}, a
    shape entry None where any length will do."""
    if not enabled():
        return None
    try:
        return _load(path_for(key), key, expect)
    except Exception:  # noqa: BLE001 - the cache is an optimisation, never a failure
        log.debug("table cache: could not read %r", key, exc_info=True)
        return None


def _load(path, key, expect):
    # The arrays are mapped from the file, not copied (read-only, copy-on-write: the page cache
    # serves them); the file is only ever replaced by a rename or removed, never rewritten in
    # place, so a mapping stays valid for as long as it is used.
    try:
        f = open(path, "rb")
    except OSError:
        return None
    with f:
        line = f.readline()
        head = json.loads(line)
        if head.get("format") != FORMAT or head.get("key") != repr(key):
            return None
        listed = head["arrays"]
        if [name for name, _, _ in listed] != list(expect):
            return None
        size = os.fstat(f.fileno()).st_size
        out, crc, offset = {}, zlib.crc32(line), len(line)
        for name, dtype, shape in listed:
            want_dtype, want_shape = expect[name]
            if np.dtype(dtype) != np.dtype(want_dtype) or len(shape) != len(want_shape):
                return None
            if any(w is not None and s != w for s, w in zip(shape, want_shape)) or min(shape, default=0) < 0:
                return None
            nbytes = int(np.prod(shape, dtype=np.int64)) * np.dtype(dtype).itemsize
            if offset + nbytes + 4 > size:
                return None
            a = np.memmap(f, dtype=dtype, mode="c", offset=offset, shape=tuple(shape)) if nbytes else np.empty(shape, dtype)
            crc = zlib.crc32(a, crc)
            out[name] = a
            offset += nbytes
        if size != offset + 4:
            return None
        f.seek(offset)
        if f.read() != crc.to_bytes(4, "little"):
            return None
    used(path)  # most recently used
    return out


def fetch(key, texels, expect, compute):
    """{name: array}: kept under `key` by an earlier run, else compute() (then written on a
    thread of its own). Tables of fewer than MIN_TEXELS texels are computed, never kept."""
    if texels < MIN_TEXELS:
        return compute()
    got = load(key, expect)
    if got is None:
        got = compute()
        keep_later(key, got)
    return got


def keep(key, arrays):
    """Write {name: array} under `key`. Nothing that goes wrong here is an error (a read-only or
    full cache, ...): the next run computes the tables again."""
    if not enabled():
        return
    try:
        _keep(key, arrays)
    except Exception:  # noqa: BLE001 - the cache is an optimisation, never a failure
        log.debug("table cache: could not write %r", key, exc_info=True)


def _keep(key, arrays):
    parts = [(name, np.ascontiguousarray(a)) for name, a in arrays.items()]
    head = {"format": FORMAT, "key": repr(key), "arrays": [[name, a.dtype.str, list(a.shape)] for name, a in parts]}
    line = json.dumps(head).encode() + b"\n"
    crc = crc32(line, *(a for _, a in parts))
    _store().publish(path_for(key), [line, *(a.data for _, a in parts), crc.to_bytes(4, "little")])


_writers = []
_writers_lock = threading.Lock()


def keep_later(key, arrays):
    """`keep` on a thread of its own, so the caller does not wait for the write. The thread is
    not a daemon: the process (and the CLI, bake/cli/__init__.py) waits for it before exiting, so no file
    is cut short; a cut one would fail its checksum anyway."""
    if not enabled():
        return
    t = threading.Thread(target=keep, args=(key, arrays), name="bake-table-write")
    with _writers_lock:
        _writers[:] = [w for w in _writers if w.is_alive()]
        _writers.append(t)
    t.start()


def wait():
    """Wait for the tables being written (tests, benchmarks, the CLI's exit)."""
    with _writers_lock:
        pending = list(_writers)
    for t in pending:
        t.join()


def _trim(folder: Path, budget=None):
    """Remove the least recently used files until the folder holds at most `budget` bytes."""
    from bake.cache import Store

    Store(folder, ".tables", STORE_BYTES).trim(budget)
