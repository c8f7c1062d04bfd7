"""The one cache library: keyed entries, published atomically, verified on every read, bounded.

Three caches use it, each in its own folder of $BAKE_CACHE_DIR (cache_dir() below):

    products/    the product graph (bake/pipeline/graph.py): one folder per node, EntryCache
    plans/       shape-only tables (bake/resample/store.py): one mapped file per table, Store
    procedural/  procedural renderings (bake/ingest/procedural.py): one file each, Store
    code/        the import analysis of bake's own modules (bake/codeversion.py), sealed JSON

What every one of them gets from here:
  - Keys: an entry's name hashes what the caller asks for (its key) with what the bytes come
    from (its fingerprint: bake.codeversion.code_version of the code that computes them, and
    whatever else the bits depend on). Editing that code re-keys the entry; nothing is listed
    by hand.
  - Atomic publish: a folder entry is built in a folder named by bake.fileio.make_temp_dir and
    renamed into place; a file entry is written to a temporary named by bake.fileio (same
    naming, same sweep of a dead process's leftovers) and renamed. An entry is complete or absent.
  - Checksums over data and metadata: a folder entry's info.json lists the sha256 of every file
    and carries the sha256 of its own canonical JSON (INFO_DIGEST); a file entry carries a
    checksum of its header and its payload (the format is the caller's: CRC-32 for the mapped
    tables and the renderings, which must be checked in a few ms). A damaged entry is recomputed,
    never an error.
  - A least-recently-used size bound: reading an entry marks it used (its mtime); after each
    publish the folder is trimmed to its budget, oldest first, never removing an entry this
    process has served or published (EntryCache), so a run never loses what it is using.

Why the plans and renderings are files and not EntryCache folders: they are read in 3-8 ms and
the tables are memory-mapped in place (np.memmap of the file), which a folder with an info.json
to parse and sha256 to compute would cost several times over; they are never served to the user
(a damaged one costs a recomputation), so a CRC-32 is the check they need.
"""

import contextlib
import copy
import hashlib
import json
import os
import shutil
import time
import uuid
import zlib
from pathlib import Path

from bake.errors import BakeError


def cache_dir() -> Path:
    """bake's cache folder: $BAKE_CACHE_DIR, else $XDG_CACHE_HOME/bake, else ~/.cache/bake."""
    root = os.environ.get("BAKE_CACHE_DIR")
    if root:
        return Path(root)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return Path(xdg) / "bake" if xdg else Path.home() / ".cache" / "bake"

STALE_TMP_SECONDS = 3600
INFO_DIGEST = "info_sha256"  # info.json's own checksum: sha256 of canonical() of the rest of it


# ---------------------------------------------------------------------------- checksums
def canonical(obj):
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def sha256_bytes(data):
    return hashlib.sha256(data).hexdigest()


def sha256_file(path):
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def crc32(*buffers, start=0):
    """CRC-32 over the buffers in order (any object exposing the buffer protocol)."""
    crc = start
    for b in buffers:
        crc = zlib.crc32(b, crc)
    return crc


def seal(doc):
    """JSON bytes of `doc` carrying the sha256 of its own canonical form (see unseal)."""
    return json.dumps({**doc, INFO_DIGEST: sha256_bytes(canonical(doc).encode())}, indent=1, sort_keys=True).encode()


def unseal(data):
    """The document sealed in `data`, or None if it does not parse or its digest does not match."""
    try:
        doc = json.loads(data)
        digest = doc.pop(INFO_DIGEST)
    except (ValueError, KeyError, TypeError, AttributeError):
        return None
    return doc if digest == sha256_bytes(canonical(doc).encode()) else None


def entry_name(fingerprint, key, length=32):
    """Hex name of an entry: sha256 of the fingerprint (bytes or str) and repr(key)."""
    h = hashlib.sha256(fingerprint if isinstance(fingerprint, bytes) else str(fingerprint).encode())
    h.update(b"\0")
    h.update(repr(key).encode())
    return h.hexdigest()[:length]


def used(path):
    """Mark an entry used now (the LRU order is the entries' mtimes)."""
    with contextlib.suppress(OSError):
        os.utime(path)


def _size(path):
    if os.path.isdir(path) and not os.path.islink(path):
        total = 0
        for dirpath, _, files in os.walk(path):
            for f in files:
                with contextlib.suppress(OSError):
                    total += os.lstat(os.path.join(dirpath, f)).st_size
        return total
    return os.lstat(path).st_size


def trim(entries, budget, keep=()):
    """Remove the least recently used of `entries` (paths: files or folders) until they hold at
    most `budget` bytes, never one in `keep`. Returns the paths removed. Never raises."""
    rows = []
    for p in entries:
        try:
            rows.append((os.lstat(p).st_mtime, _size(p), Path(p)))
        except OSError:
            continue
    total = sum(s for _, s, _ in rows)
    removed = []
    keep = {Path(k) for k in keep}
    for _, size, p in sorted(rows, key=lambda r: r[0]):
        if total <= budget:
            break
        if p in keep:
            continue
        try:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
            total -= size
            removed.append(p)
        except OSError:
            pass
    return removed


# ---------------------------------------------------------------------------- file entries
class Store:
    """A folder of file entries `<name><suffix>`, kept under `budget` bytes (least recently used
    removed first). The file format (header, payload, checksum) is the caller's."""

    def __init__(self, root, suffix, budget):
        self.root, self.suffix, self.budget = Path(root), suffix, budget

    def path(self, fingerprint, key):
        return self.root / f"{entry_name(fingerprint, key)}{self.suffix}"

    def entries(self):
        return sorted(self.root.glob(f"*{self.suffix}"))

    def publish(self, path, chunks):
        """Write the byte chunks to a temporary beside `path` and rename it into place (a cache
        file needs no fsync: a damaged one fails its checksum and is computed again), then trim
        the folder to its budget. Raises OSError (callers treat the cache as optional)."""
        from bake.fileio import atomic_path

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path, suffix=".tmp") as tmp, open(tmp, "wb") as f:
            for c in chunks:
                f.write(c)
        self.trim(keep=(path,))

    def trim(self, budget=None, keep=()):
        return trim(self.entries(), self.budget if budget is None else budget, keep)


# ---------------------------------------------------------------------------- folder entries
class EntryCache:
    """Content-addressed folder entries `<root>/<key[:2]>/<key>/` (info.json + files), built in
    `<root>/tmp/` and renamed into place; see bake/pipeline/graph.py's docstring for the
    atomicity argument.

    Everything an entry serves is verified before it is used: info.json carries the sha256 of its
    own canonical JSON (INFO_DIGEST) and lists the sha256 of every other file, and the entry must
    hold exactly those files. `get` reads and verifies an entry once, `info` then serves that
    verified copy (never a second read that could differ); a damaged entry is moved aside and
    computed again, never an error. After each `put` the entries are trimmed to `budget` bytes,
    least recently used first (get() marks an entry used), never one this process has served or
    put."""

    def __init__(self, root, budget=None, sweep=()):
        self.root = Path(root)
        self.tmp = self.root / "tmp"
        self.budget = budget
        self._served = {}  # key -> the info verified by get() or written by put() in this process
        try:
            self.tmp.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BakeError(self.root, f"cannot create the cache folder: {exc.strerror or exc}") from None
        self._sweep(sweep)

    def _sweep(self, others):
        from bake import fileio

        # entries being built by a process that is gone (kill -9) at once, and the temporaries of
        # the other folders named (the caches whose files a run may not write again)
        for folder in (self.tmp, *others):
            fileio.sweep(folder)
        now = time.time()
        for p in self.tmp.iterdir():
            with contextlib.suppress(OSError):
                if now - p.stat().st_mtime > STALE_TMP_SECONDS:
                    shutil.rmtree(p, ignore_errors=True)

    def path(self, key):
        return self.root / key[:2] / key

    def get(self, key):
        """The entry folder if it is present and intact, else None (a damaged one is moved aside)."""
        p = self.path(key)
        self._served.pop(key, None)
        for stray in (p.parent, p):  # a file where a folder belongs (hand-made, foreign) is damage too
            if os.path.lexists(stray) and not stray.is_dir():
                self._move_aside(stray, key)
                return None
        if not os.path.lexists(p):
            return None
        doc = self._verified(key)
        if doc is not None:
            self._served[key] = doc
            used(p)
            return p
        self._move_aside(p, key)
        return None

    def _verified(self, key):
        """The info an entry serves if the entry is intact, else None: info.json parses, its own
        digest matches its content, it names `key`, and the folder holds exactly the files it
        lists (plus itself), each with its sha256."""
        p = self.path(key)
        try:
            doc = unseal((p / "info.json").read_bytes())
            if doc is None or doc["key"] != key:
                return None
            hashes = doc["hashes"]
            present = {f.relative_to(p).as_posix() for f in p.rglob("*") if f.is_symlink() or not f.is_dir()}
            if present != {*hashes, "info.json"}:  # a file missing, or one nothing lists
                return None
            if not all(sha256_file(p / rel) == want for rel, want in hashes.items()):
                return None
        except (OSError, ValueError, KeyError, TypeError, AttributeError):  # unreadable, not a dict
            return None
        return doc

    def _move_aside(self, p, key):
        with contextlib.suppress(OSError):
            os.rename(p, self.tmp / f"damaged-{key[:12]}-{uuid.uuid4().hex[:8]}")

    def info(self, key):
        """The entry's info as verified by get() or written by put() in this process (read and
        checked once, then served from memory); an entry not seen yet is verified now."""
        doc = self._served.get(key)
        if doc is None:
            if self.get(key) is None:
                raise BakeError(self.path(key), "cache entry is missing or damaged (expected an entry get() or put() "
                                                "has verified)")
            doc = self._served[key]
        return copy.deepcopy(doc)

    def put(self, key, fill, replace=False):
        """Build an entry: `fill(folder) -> info dict` writes the files; info.json (with their hashes)
        is written last, then the folder is renamed into place. Returns the entry folder."""
        from bake import fileio

        work = fileio.make_temp_dir(self.tmp, key[:12])  # named after its process: swept once that is gone
        try:
            info = fill(work) or {}
            hashes = {}
            for f in sorted(work.rglob("*")):
                if f.is_file():
                    hashes[f.relative_to(work).as_posix()] = sha256_file(f)
            # served as it reads back from info.json (keys sorted: writers iterate some of them)
            info = json.loads(json.dumps({**info, "key": key, "hashes": hashes}, sort_keys=True))
            (work / "info.json").write_bytes(seal(info))
            final = self.path(key)
            final.parent.mkdir(parents=True, exist_ok=True)
            if replace and final.exists():
                with contextlib.suppress(OSError):
                    os.rename(final, self.tmp / f"old-{key[:12]}-{uuid.uuid4().hex[:8]}")
            try:
                os.rename(work, final)
            except OSError:
                if not (final / "info.json").exists():
                    raise
                shutil.rmtree(work, ignore_errors=True)  # another run built the same entry first
                info = self._verified(key) or info  # its info (same files, its own timings)
            self._served[key] = info
        except BaseException:
            shutil.rmtree(work, ignore_errors=True)
            raise
        self.trim()
        return final

    def entries(self):
        return [p for p in self.root.glob("??/*") if p.parent.name != "tmp" and p.is_dir()]

    def trim(self, budget=None):
        """Keep the entries within `budget` bytes (default self.budget; None: no bound)."""
        budget = self.budget if budget is None else budget
        if budget is None:
            return []
        return trim(self.entries(), budget, keep=[self.path(k) for k in self._served])
