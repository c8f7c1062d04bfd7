"""Atomic output: every file is written to a temporary name beside its target and renamed
into place only when complete, so an interrupted or failed run never leaves a partial file."""

import contextlib
import os
import tempfile
from pathlib import Path

from bake.errors import BakeError


def check_writable(path):
    """Fail early, before any work, when `path` cannot be written (missing or read-only folder)."""
    _check_dir(Path(str(path).replace("{face}", "x").replace("{level}", "0")))


def _check_dir(path: Path):
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.exists():
        raise BakeError(path, f"output folder {parent} does not exist (expected an existing folder)")
    if not os.access(parent, os.W_OK):
        raise BakeError(path, f"output folder {parent} is not writable")


@contextlib.contextmanager
def atomic_path(path, suffix=None):
    """Yield a temporary path beside `path`; rename it over `path` if the block succeeds.

    The temporary name keeps the target's extension (OpenImageIO picks the format from it).
    On any exception the temporary file is removed and the exception propagates.
    """
    path = Path(path)
    _check_dir(path)
    suffix = path.suffix if suffix is None else suffix
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".part{suffix}", dir=path.parent or ".")
    os.close(fd)
    try:
        yield Path(tmp)
        # mkstemp creates the file owner-only; give it the usual permissions (0666 less umask)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_bytes(path, data: bytes):
    """Write `data` to `path` atomically (fsync before the rename)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())


def write_text(path, text: str):
    write_bytes(path, text.encode("utf-8"))
