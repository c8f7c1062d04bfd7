"""The output gate: every path a run will write, resolved and checked before any work.

- `same_file(a, b)`: the same file by resolved path (symlinks, `./x`, `a/../x`) or, when both
  exist, by device and inode (hard links).
- `check(outputs, inputs)`: no output is an input, no two outputs are the same file.
- `confine(rel, root, where)`: a path a config names is relative, has no `..`, and stays inside
  its output folder after resolving symlinks that already exist.
- `expand(path)`: the files a pattern output names (`{face}`, `{level}`).

Input files are also registered (`protect`) when they are read, and `bake.fileio` refuses to
rename anything over a protected file: the last line of defence for side files (an irradiance
map beside its JSON, a per-level file) that no validation listed.
"""

import os
from pathlib import Path

from bake import fileio
from bake.errors import BakeError

MAX_LEVELS = 20  # {level} expands to at most this many levels (a 2^19 map)


def resolved(path):
    return os.path.realpath(os.path.abspath(str(path)))


def same_file(a, b):
    if resolved(a) == resolved(b):
        return True
    ia, ib = fileio.file_id(a), fileio.file_id(b)
    return ia is not None and ia == ib


def expand(path):
    """Concrete files an output path names: `{face}` -> every face name, `{level}` -> 0..19."""
    path = str(path)
    out = [path]
    if "{face}" in path:
        from bake import layouts

        out = [p.replace("{face}", f) for p in out for f in layouts.face_names()]
    if "{level}" in path:
        out = [p.replace("{level}", str(m)) for p in out for m in range(MAX_LEVELS)]
    return out


def check(outputs, inputs=(), where=None):
    """Refuse outputs that are inputs or that name the same file twice (all patterns expanded)."""
    from bake.gates.inputs import files_of

    ins = [f for spec in inputs for f in files_of(spec)]
    seen = {}
    for out in outputs:
        for o in expand(out):
            for i in ins:
                if same_file(o, i):
                    raise BakeError(where or out, f"output {o} is the input {i} (expected an output that does not "
                                                  "overwrite an input)")
            key = resolved(o)
            if key in seen and seen[key] != out:
                raise BakeError(where or out, f"output {o} is also written as {seen[key]} (expected distinct outputs)")
            seen.setdefault(key, out)


def confine(rel, root, where):
    """`rel` (a path a config names) must stay inside `root`; returns the normalised relative path."""
    p = Path(str(rel))
    if p.is_absolute() or ".." in p.parts or not str(rel).strip():
        raise BakeError(where, f"{str(rel)!r} leaves the output folder (expected a relative path inside it, without '..')")
    norm = os.path.normpath(str(rel))
    root_real = resolved(root)
    target = resolved(Path(root) / norm)
    if os.path.commonpath([root_real, target]) != root_real:
        raise BakeError(where, f"{str(rel)!r} resolves to {target}, outside the output folder {root_real} "
                               "(expected no symbolic link out of it)")
    return norm


# The protected-input registry lives in bake.fileio (the one place every file is written), so that
# fileio depends on no gate; these are its names in the output gate's API.
guard, protect, protected = fileio.guard, fileio.protect, fileio.protected
