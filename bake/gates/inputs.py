"""The input gate: what may be read, checked before it is opened.

`check(spec)` accepts a procedural spec (validated by `bake.ingest.procedural.parse_spec` without
rendering), a regular file, a folder (of faces) or a path with `{face}`; anything else that
exists -- a named pipe, a character or block device, a socket -- is refused, since opening it
would block forever or read without end. Symbolic links are followed (`os.stat`), so a link to
/dev/zero is refused as the device it names. Nothing is opened here: `os.stat` of a FIFO does
not block.
"""

import os
import stat
from pathlib import Path

from bake.errors import InputError

_KINDS = ((stat.S_ISFIFO, "a named pipe"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))
EXPECTED = "expected an image file, a folder of faces or procedural:NAME"


def kind_of(mode):
    for test, word in _KINDS:
        if test(mode):
            return word
    return "not a regular file"


def _stat(path, expected, where=None):
    """os.stat of `path` (links followed, nothing opened), or the one error line saying why not."""
    try:
        return os.stat(path)
    except FileNotFoundError:
        raise InputError(where or path, f"file does not exist ({expected})") from None
    except OSError as exc:
        raise InputError(where or path, f"cannot be read: {exc.strerror or exc} ({expected})") from None


def check_file(path, expected="expected a regular file"):
    """`path` exists and is a regular file (after symlinks); returns its os.stat_result."""
    st = _stat(path, expected)
    if not stat.S_ISREG(st.st_mode):
        if stat.S_ISDIR(st.st_mode):
            raise InputError(path, f"is a folder ({expected})")
        raise InputError(path, f"is {kind_of(st.st_mode)} ({expected})")
    return st


def check(spec, where=None, size=None):
    """Validate an input spec before anything reads it (see the module docstring). `size` is the
    default size of a procedural spec (its own `size=` wins)."""
    spec = str(spec)
    where = where or spec
    if spec.startswith("procedural:"):
        from bake.ingest import procedural
        from bake.gates import budget

        size = procedural.parse_spec(spec, size=size)[2]
        budget.check(budget.texels("latlong", max(int(size), 2)) * budget.PER_ENV_TEXEL, where,
                     f"a procedural environment of size {size}")
        return
    if "{face}" in spec:
        folder = Path(spec).parent
        if not folder.is_dir():
            raise InputError(where, f"folder {folder} does not exist (expected the faces' folder)")
        for p in folder.iterdir():
            if _matches(p.name, Path(spec).name):
                check_file(p, "expected one regular image file per face")
        return
    st = _stat(spec, EXPECTED, where)
    if stat.S_ISDIR(st.st_mode):
        for p in Path(spec).iterdir():
            if not p.name.startswith("."):
                try:
                    m = os.stat(p).st_mode
                except OSError:
                    continue
                if not (stat.S_ISREG(m) or stat.S_ISDIR(m)):
                    raise InputError(p, f"is {kind_of(m)} (expected a folder of regular image files)")
        return
    if not stat.S_ISREG(st.st_mode):
        raise InputError(where, f"is {kind_of(st.st_mode)} ({EXPECTED})")


def _matches(name, pattern):
    pre, _, post = pattern.partition("{face}")
    return name.startswith(pre) and name.endswith(post) and len(name) > len(pre) + len(post) - 1


def files_of(spec):
    """The files an input spec reads (for the output gate's overwrite check), resolved; empty for
    procedural specs. A folder's files, a `{face}` pattern's matches, or the file itself."""
    spec = str(spec)
    if spec.startswith("procedural:"):
        return []
    p = Path(spec)
    if "{face}" in spec:
        folder = p.parent
        if not folder.is_dir():
            return []
        return [q for q in folder.iterdir() if _matches(q.name, p.name)]
    if p.is_dir():
        return [q for q in p.iterdir() if q.is_file()]
    return [p]
