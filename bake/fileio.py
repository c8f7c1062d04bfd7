"""Atomic output: every file is written to a temporary name beside its target and renamed
into place only when complete, so an interrupted or failed run never leaves a partial file.

    atomic_path(target)   one file: yield a temporary path, rename it over the target on success
    write_bytes / write_text   the same for bytes already in memory (fsync before the rename)
    atomic_set()          several files as a set: every temporary is written first, then all are
                          renamed; on any failure before the renames every temporary is removed
                          and no target is touched

Temporaries are named so that a later run can tell they are bake's and whether their writer is
gone (kill -9, a power cut, CI's `timeout` escalating to SIGKILL):

    .<stem>.bk<pid>-<start>-<host>-<random>.part<ext>

`pid` and `start` (the process start time in clock ticks since boot, /proc/<pid>/stat field 22)
name the writing process exactly (a pid reused later has another start time); `host` is the
first 8 hex digits of the kernel's boot id (a new one after every reboot), or of the host name
where there is no /proc. The target's extension stays last: OpenImageIO picks the format from it.

The first time a process writes into a folder it sweeps that folder (one listdir, names matching
the pattern only): a temporary whose writer is gone is removed at once; one written on another
host or boot (the writer cannot be checked) once it is STALE_SECONDS old; temporaries of earlier
bake versions (`.<stem>.<8 random>.part<ext>`) once they are STALE_SECONDS old. A live writer's
temporaries are never touched, so concurrent runs into one folder are safe.

A temporary is registered from before it exists until it is renamed or removed; `remove_live()`
removes whatever a signal left registered (bake/cli/__init__.py calls it when SIGTERM / SIGHUP / Ctrl-C
unwinds a command).
"""

import contextlib
import os
import re
import secrets
import threading
import time
from pathlib import Path

from bake.errors import BakeError

STALE_SECONDS = 3600  # a temporary whose writer cannot be checked (other host or boot) is stale after this
_STEM_MAX = 96  # characters of the target's stem kept in a temporary's name (names are limited to 255 bytes)

TEMP_RE = re.compile(r"^\.(?P<stem>.*)\.bk(?P<pid>\d+)-(?P<start>\d+)-(?P<host>[0-9a-f]{8})-[0-9a-z]{8}\.part(?P<ext>\.[^/]*)?$")
LEGACY_TEMP_RE = re.compile(r"^\..*\.[a-z0-9_]{8}\.part(\.[^./]*)?$")  # tempfile.mkstemp names of bake <= 0.x
DIR_TEMP_RE = re.compile(r"^(?P<stem>[^.]*)\.bk(?P<pid>\d+)-(?P<start>\d+)-(?P<host>[0-9a-f]{8})-[0-9a-z]{8}\.tmpdir$")

_lock = threading.Lock()
_live = set()  # temporaries of this process that exist (or are about to)
_swept = set()  # folders this process has swept
_ident = None


def _start_time(pid):
    """Start time of `pid` in clock ticks since boot, None when there is no such process, 0 when
    it cannot be read (no /proc)."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            stat = fh.read()
    except FileNotFoundError:
        return None
    except OSError:
        return 0
    # field 2 (comm) is in parentheses and may hold spaces: split after its closing parenthesis
    return int(stat[stat.rindex(b")") + 2:].split()[19])


def _host():
    try:
        with open("/proc/sys/kernel/random/boot_id", encoding="ascii") as fh:
            return fh.read().strip().replace("-", "")[:8]
    except OSError:
        import hashlib

        return hashlib.sha256(os.uname().nodename.encode()).hexdigest()[:8]  # socket.gethostname's value


def _identity():
    """(pid, start, host) of this process; recomputed after a fork (the pid changes)."""
    global _ident
    pid = os.getpid()
    if _ident is None or _ident[0] != pid:
        _ident = (pid, _start_time(pid) or 0, _host())
    return _ident


def temp_name(target: Path, suffix=None):
    """The name of a new temporary for `target` (same folder, target's extension last)."""
    pid, start, host = _identity()
    suffix = target.suffix if suffix is None else suffix
    rand = "".join(secrets.choice("abcdefghijklmnopqrstuvwxyz0123456789") for _ in range(8))
    return f".{target.stem[:_STEM_MAX]}.bk{pid}-{start}-{host}-{rand}.part{suffix}"


def is_temporary(name):
    """True when `name` (a file name, no folder) is one of bake's temporaries, of any version."""
    return bool(TEMP_RE.match(name) or LEGACY_TEMP_RE.match(name) or DIR_TEMP_RE.match(name))


def _owner_gone(m, age):
    """For a match of TEMP_RE / DIR_TEMP_RE: True when its writer has certainly ended, or (other
    host or boot: it cannot be checked) when it is older than STALE_SECONDS."""
    pid, start, host = int(m["pid"]), int(m["start"]), m["host"]
    if host != _identity()[2]:
        return age > STALE_SECONDS
    if pid == os.getpid():
        return False  # ours (another thread's write in progress)
    now = _start_time(pid)
    if now is None:
        return True  # no such process
    if now == 0 or start == 0:  # no /proc here: a pid that exists is taken to be the writer
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        except OSError:
            pass
        return False
    return now != start  # the pid was reused by another process


def stale(entry_name, mtime, now=None):
    """True when the temporary `entry_name` (modified at `mtime`) may be removed."""
    age = (time.time() if now is None else now) - mtime
    m = TEMP_RE.match(entry_name) or DIR_TEMP_RE.match(entry_name)
    if m:
        return _owner_gone(m, age)
    return bool(LEGACY_TEMP_RE.match(entry_name)) and age > STALE_SECONDS


def sweep(folder, force=False):
    """Remove the stale temporaries in `folder` (not below it). Once per folder and process unless
    `force`. Returns the names removed. Never raises (a folder that cannot be listed is skipped)."""
    import shutil

    folder = Path(folder) if str(folder) else Path(".")
    try:
        key = str(folder.resolve())
    except OSError:
        return []
    with _lock:
        if key in _swept and not force:
            return []
        _swept.add(key)
    removed = []
    now = time.time()
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        if not is_temporary(e.name):
            continue
        with contextlib.suppress(OSError):
            if not stale(e.name, e.stat(follow_symlinks=False).st_mtime, now):
                continue
            if e.is_dir(follow_symlinks=False):
                shutil.rmtree(e.path)
            else:
                os.unlink(e.path)
            removed.append(e.name)
    return removed


def make_temp_dir(parent, prefix):
    """A new folder `<prefix>.bk<pid>-...tmpdir` in `parent`, swept like the temporary files once
    its writer is gone (for caches that build an entry as a folder and rename it into place)."""
    parent = Path(parent)
    sweep(parent)
    pid, start, host = _identity()
    for _ in range(100):
        rand = "".join(secrets.choice("abcdefghijklmnopqrstuvwxyz0123456789") for _ in range(8))
        p = parent / f"{prefix.replace('.', '_')}.bk{pid}-{start}-{host}-{rand}.tmpdir"
        try:
            os.mkdir(p, 0o700)
            return p
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary folder name in {parent}")


def remove_live():
    """Remove every temporary this process still has registered (after a signal unwound a write
    at a point where its own cleanup could not run). Returns how many files were removed."""
    with _lock:
        names = list(_live)
        _live.clear()
    n = 0
    for p in names:
        with contextlib.suppress(OSError):
            os.unlink(p)
            n += 1
    return n


# ------------------------------------------------------------------ inputs no write may replace
_protected = {}  # resolved path -> (st_dev, st_ino) of every input read inside a guard
_depth = [0]


def file_id(path):
    """(st_dev, st_ino) of `path`, or None when it does not exist."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (st.st_dev, st.st_ino)


@contextlib.contextmanager
def guard():
    """While active (a CLI command, a config run; re-entrant), every input read is protected from
    being written over; leaving the outermost guard forgets them, so one long-lived process may
    run independent requests (and library callers outside a guard are not restricted)."""
    with _lock:
        _depth[0] += 1
    try:
        yield
    finally:
        with _lock:
            _depth[0] -= 1
            if _depth[0] == 0:
                _protected.clear()


def protect(path):
    """Register a file read as an input: nothing in this process may be written over it."""
    if not _depth[0]:
        return
    ident = file_id(path)
    with _lock:
        _protected[os.path.realpath(os.path.abspath(str(path)))] = ident


def protected(path):
    """The input `path` would overwrite (by resolved path or inode), or None."""
    if not _protected:
        return None
    key = os.path.realpath(os.path.abspath(str(path)))
    ident = file_id(path)
    with _lock:
        for p, i in _protected.items():
            if p == key or (ident is not None and i == ident):
                return p
    return None


def check_writable(path):
    """Fail early, before any work, when `path` cannot be written (missing or read-only folder)."""
    _check_dir(Path(str(path).replace("{face}", "x").replace("{level}", "0")))


def _check_dir(path: Path):
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise BakeError(path, f"output folder {parent} does not exist (expected an existing folder)")
    if not parent.is_dir():
        raise BakeError(path, f"{parent} is not a folder (expected an existing folder)")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise BakeError(path, f"output folder {parent} is not writable")


def _new_temp(path: Path, suffix):
    """Create (O_EXCL) and register a temporary beside `path`; returns its path. Refuses a target
    that this process has read as an input (bake.gates.outputs.protect), whatever wrote it."""
    hit = protected(path)
    if hit is not None:
        raise BakeError(path, f"would overwrite the input {hit} (expected an output that is not an input)")
    _check_dir(path)
    folder = path.parent if str(path.parent) else Path(".")
    sweep(folder)
    for _ in range(100):
        tmp = folder / temp_name(path, suffix)
        with _lock:
            _live.add(str(tmp))
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)  # 0666 less umask, as open() gives
        except FileExistsError:
            with _lock:
                _live.discard(str(tmp))
            continue
        except BaseException:  # a signal just after the file was created: it is ours, remove it
            _drop(tmp)
            raise
        os.close(fd)
        return tmp
    raise FileExistsError(f"no free temporary name beside {path}")


def _drop(tmp):
    with contextlib.suppress(FileNotFoundError):
        os.unlink(tmp)
    with _lock:
        _live.discard(str(tmp))


def _commit(tmp, path):
    os.replace(tmp, path)
    with _lock:
        _live.discard(str(tmp))


@contextlib.contextmanager
def atomic_path(path, suffix=None):
    """Yield a temporary path beside `path`; rename it over `path` if the block succeeds.

    The temporary name keeps the target's extension (OpenImageIO picks the format from it).
    On any exception (KeyboardInterrupt and the signals bake.cli turns into it included) the
    temporary file is removed and the exception propagates.
    """
    path = Path(path)
    ambient = getattr(_current, "files", None)
    if ambient is not None:  # inside `with atomic_set():` on this thread: renamed with the set
        tmp = ambient.path(path, suffix)
        try:
            yield tmp
        except BaseException:
            ambient.forget(path)
            raise
        return
    tmp = _new_temp(path, suffix)
    try:
        yield tmp
        _commit(tmp, path)
    except BaseException:
        _drop(tmp)
        raise


_current = threading.local()  # the atomic_set active on this thread, if any


def _write_synced(tmp, data):
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def write_bytes(path, data: bytes):
    """Write `data` to `path` atomically (fsync before the rename)."""
    with atomic_path(path) as tmp:
        _write_synced(tmp, data)


def write_text(path, text: str):
    write_bytes(path, text.encode("utf-8"))


def write_output(path, data: bytes):
    """`write_bytes` for a product's file: an OSError (disk full, permissions, a path too long)
    becomes one BakeError naming the file."""
    try:
        write_bytes(path, data)
    except OSError as exc:
        raise BakeError(path, f"cannot write: {exc.strerror or exc} (no partial file was left)") from exc


class FileSet:
    """Files written as a set (see atomic_set). Targets are compared after resolving, so `x.json`
    and `./x.json` are one target and naming it twice is refused."""

    def __init__(self):
        self._temps = {}  # resolved target -> (target as given, temporary)
        self._discard = []
        self.committed = False

    def path(self, target, suffix=None):
        """A temporary for `target`; write the target's content there."""
        target = Path(target)
        key = Path(os.path.abspath(target))
        if key in self._temps:
            raise BakeError(target, f"written twice in one set (also as {self._temps[key][0]}; expected distinct outputs)")
        tmp = _new_temp(target, suffix)
        self._temps[key] = (target, tmp)
        return tmp

    def write_bytes(self, target, data: bytes):
        _write_synced(self.path(target), data)

    def write_text(self, target, text: str):
        self.write_bytes(target, text.encode("utf-8"))

    def discard_first(self, path):
        """Remove `path` at the start of the commit, before any target is replaced: an index of
        the set (a manifest) that would disagree with a half-replaced set. Put its new version in
        the set last: it is renamed after every other target."""
        self._discard.append(Path(path))

    def targets(self):
        return [t for t, _ in self._temps.values()]

    def commit(self):
        """Rename every temporary over its target, in the order they were added."""
        for p in self._discard:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(p)
        for target, tmp in list(self._temps.values()):
            _commit(tmp, target)
        self.committed = True

    def abort(self):
        """Remove every temporary not yet renamed."""
        for _, tmp in self._temps.values():
            _drop(tmp)

    def forget(self, target):
        """Drop the temporary of `target` (its writer failed); the set goes on without it."""
        key = Path(os.path.abspath(Path(target)))
        entry = self._temps.pop(key, None)
        if entry is not None:
            _drop(entry[1])


@contextlib.contextmanager
def atomic_set():
    """Write several files as a set:

        with atomic_set() as files:
            write_image(files.path(out / "a.mip0.exr"), ...)   # any writer that takes a path
            files.write_bytes(out / "b.bin", data)
            files.discard_first(out / "manifest.json")         # optional: an index of the set
            files.write_text(out / "manifest.json", text)      # ... renamed last

    Inside the block every `atomic_path` (so every writer: write_image, write_bytes, ...) on this
    thread joins the set, so a writer of several files is made atomic as a set by wrapping its
    calls, unchanged; a set opened inside another joins the outer one.

    Every temporary is written (and synced, for write_bytes / write_text) inside the block; the
    renames happen when the block ends without an exception. Guarantee: an exception or signal
    inside the block leaves every target as it was and no temporary behind. The renames
    themselves (a few system calls) are not one atomic step: a kill -9 between two of them
    leaves some targets new and some old, which is why an index of the set is discarded before
    the first rename and renamed in last (so a present index always matches the files beside
    it). A rename that fails removes the temporaries not yet renamed and raises.
    """
    outer = getattr(_current, "files", None)
    if outer is not None:  # a set inside a set is part of the outer one
        yield outer
        return
    files = FileSet()
    _current.files = files
    try:
        try:
            yield files
        finally:
            _current.files = None
        files.commit()
    except BaseException:
        files.abort()
        raise
