"""Resampling plans kept on disk between runs, as warp keeps compiled kernels.

A plan (bake/resample.py) depends on the two layouts' shapes only, and a build system converts
maps of a few sizes again and again, one process each: a plan computed once is read back from
`$BAKE_CACHE_DIR/plans` (~8 ms for a 512 cube's, against ~50 ms to compute it on two cores).

The key covers what the plan's numbers come from: the layout pair and shapes, the filter
settings, the source of the kernels that compute it, the warp version and this CPU's feature
flags (warp compiles for the host CPU, and a plan made elsewhere could differ in its last bits).
A file holds a header line (JSON: format, sizes), the texels' codes and first taps, the steps of
the texels with several taps, and a CRC-32 of all that; it is written to a temporary file and
renamed, read only when its sizes and checksum agree (anything else is computed again), and the
directory is kept under PLAN_STORE_BYTES by removing the least recently used files.
`BAKE_PLAN_CACHE=0` turns it off; plans under MIN_TEXELS texels are not worth a file.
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

log = logging.getLogger("bake.plans")

FORMAT = "bake-plan-1"
PLAN_STORE_BYTES = 1 << 30
MIN_TEXELS = 1 << 16
SOURCES = ("kernels/resample.py", "kernels/layouts.py", "kernels/chain.py")


def enabled() -> bool:
    return os.environ.get("BAKE_PLAN_CACHE", "1") != "0"


def directory() -> Path:
    from bake.runtime import cache_dir

    return cache_dir() / "plans"


@functools.lru_cache(maxsize=1)
def _fingerprint() -> bytes:
    """What a plan's bits depend on besides its key: kernel sources, warp, the host CPU."""
    import warp

    from bake import kernels

    h = hashlib.sha256(FORMAT.encode())
    root = Path(kernels.__file__).parent
    for name in SOURCES:
        h.update((root / Path(name).name).read_bytes())
    h.update(warp.config.version.encode())
    try:
        with open("/proc/cpuinfo") as f:
            flags = next((line for line in f if line.startswith("flags")), "")
    except OSError:
        import platform

        flags = platform.processor() + platform.machine()
    h.update(flags.encode())
    return h.digest()


def path_for(key) -> Path:
    h = hashlib.sha256(_fingerprint())
    h.update(repr(key).encode())
    return directory() / f"{h.hexdigest()[:32]}.plan"


def _multi(code):
    """Texels with more than one tap or a second level (everything not a plain one-tap code)."""
    one = (code & ~7) == ((1 << 3) | (1 << 11))
    return np.nonzero((code >= 0) & ~one)[0].astype(np.int32)


def load(key, n):
    """(code, start, steps, blend) numpy arrays for n texels, or None (absent, damaged, off, or
    anything else gone wrong: a plan can always be computed instead)."""
    if not enabled() or n < MIN_TEXELS:
        return None
    try:
        return _load(path_for(key), n)
    except Exception:  # noqa: BLE001 - the cache is an optimisation, never a failure
        log.debug("plan cache: could not read the plan for %r", key, exc_info=True)
        return None


def _load(path, n):
    try:
        with open(path, "rb") as f:
            head = json.loads(f.readline())
            if head.get("format") != FORMAT or head.get("texels") != n:
                return None
            m = int(head["multi"])
            if not 0 <= m <= n:
                return None
            code = np.empty(n, np.int32)
            start = np.empty((n, 2), np.float32)
            idx = np.empty(m, np.int32)
            msteps = np.empty((m, 4), np.float32)
            mblend = np.empty(m, np.float32)
            crc = 0
            for a in (code, start, idx, msteps, mblend):
                if f.readinto(a) != a.nbytes:
                    return None
                crc = zlib.crc32(a, crc)
            tail = f.read()
        if tail != crc.to_bytes(4, "little") or (m and (idx.min() < 0 or idx.max() >= n)):
            return None
        os.utime(path)  # most recently used
    except (OSError, ValueError, KeyError, TypeError):
        return None
    # one-tap texels' steps and blend are never read (their code says one tap): left unset
    steps = np.empty((n, 4), np.float32)
    blend = np.empty(n, np.float32)
    steps[idx] = msteps
    blend[idx] = mblend
    return code, start, steps, blend


def keep(key, code, start, steps, blend):
    """Write a plan (numpy arrays as `load` returns them). Nothing that goes wrong here is an
    error (a read-only or full cache, ...): the next run computes the plan again."""
    n = code.shape[0]
    if not enabled() or n < MIN_TEXELS:
        return
    try:
        _keep(key, code, start, steps, blend)
    except Exception:  # noqa: BLE001 - the cache is an optimisation, never a failure
        log.debug("plan cache: could not write the plan for %r", key, exc_info=True)


def _keep(key, code, start, steps, blend):
    from bake.fileio import atomic_path

    n = code.shape[0]

    idx = _multi(code)
    parts = [np.ascontiguousarray(a) for a in (code, start, idx, steps[idx], blend[idx])]
    crc = 0
    for a in parts:
        crc = zlib.crc32(a, crc)
    head = json.dumps({"format": FORMAT, "texels": int(n), "multi": int(idx.size), "key": repr(key)}).encode() + b"\n"
    path = path_for(key)
    path.parent.mkdir(parents=True, exist_ok=True)
    # renamed into place when complete (a cache file needs no fsync: a damaged one fails its
    # checksum and is computed again)
    with atomic_path(path, suffix=".tmp") as tmp, open(tmp, "wb") as f:
        f.write(head)
        for a in parts:
            f.write(a.data)
        f.write(crc.to_bytes(4, "little"))
    _trim(path.parent)


_writers = []
_writers_lock = threading.Lock()


def keep_later(key, code, start, steps, blend):
    """`keep` on a thread of its own, so a conversion does not wait for the write. The thread
    is not a daemon: the process (and the CLI) waits for it before exiting, so no plan is cut
    short; a cut one would fail its checksum anyway."""
    t = threading.Thread(target=keep, args=(key, code, start, steps, blend), name="bake-plan-write")
    with _writers_lock:
        _writers[:] = [w for w in _writers if w.is_alive()]
        _writers.append(t)
    t.start()


def wait():
    """Wait for the plans being written (tests, benchmarks)."""
    with _writers_lock:
        pending = list(_writers)
    for t in pending:
        t.join()


def _trim(folder: Path, budget=None):
    """Remove the least recently used plans until the folder holds at most `budget` bytes."""
    budget = PLAN_STORE_BYTES if budget is None else budget
    files = []
    for p in folder.glob("*.plan"):
        try:
            st = p.stat()
        except OSError:
            continue
        files.append((st.st_mtime, st.st_size, p))
    total = sum(s for _, s, _ in files)
    for _, size, p in sorted(files, key=lambda t: t[0]):
        if total <= budget:
            break
        try:
            p.unlink()
            total -= size
        except OSError:
            pass
