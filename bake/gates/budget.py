"""The memory budget: sizes whose memory estimate exceeds it are refused before any allocation.

The budget is `$BAKE_MEMORY_BUDGET` (bytes, or a number with K/M/G/T, powers of 1024; the
global option `bake --memory-budget` sets it), else half of the machine's physical memory.
Estimates are deliberately generous per-texel costs measured with `/usr/bin/time -v` on the
commands (peak resident set above the ~300 MB a warm process starts with):

    what                                        measured                 estimate used
    convert, per destination texel              62-90 B                  128 B
    any environment held, per texel             ~54 B (chain, copies)    64 B
    specular, per texel of mip 0                ~160 B                   256 B
    an image file read, per pixel and channel   4 B (float) x 3 copies   16 B

They are upper bounds to refuse the absurd (a 100000-wide cube: 7 TB), not a prediction to
the megabyte.
"""

import os
import re

from bake.errors import BakeError

ENV = "BAKE_MEMORY_BUDGET"
BASE_BYTES = 400 << 20  # a warm process with warp and OpenImageIO loaded
PER_OUTPUT_TEXEL = 128
PER_ENV_TEXEL = 64
PER_SPECULAR_TEXEL = 256
PER_IMAGE_SAMPLE = 16
_UNITS = {"": 1, "b": 1, "k": 1 << 10, "m": 1 << 20, "g": 1 << 30, "t": 1 << 40}


def parse_bytes(text, where="--memory-budget"):
    """'8G', '512M', '1000000' -> bytes."""
    m = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]*)?)\s*([kmgtKMGT]?)i?[bB]?\s*", str(text))
    if not m or float(m.group(1)) <= 0:
        raise BakeError(where, f"{text!r} is not a memory size (expected bytes or a number with K, M, G or T, e.g. 8G)")
    return int(float(m.group(1)) * _UNITS[m.group(2).lower()])


def physical_memory():
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def budget():
    """The budget in bytes (see the module docstring)."""
    raw = os.environ.get(ENV)
    if raw:
        return parse_bytes(raw, ENV)
    return physical_memory() // 2


def human(n):
    for unit, size in (("TB", 1 << 40), ("GB", 1 << 30), ("MB", 1 << 20), ("KB", 1 << 10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n} B"


def check(estimate, where, what):
    """Raise when `estimate` bytes (beyond a warm process) exceed the budget."""
    total = BASE_BYTES + int(estimate)
    limit = budget()
    if total > limit:
        raise BakeError(where, f"{what} needs about {human(total)} of memory, more than the budget of {human(limit)} "
                               f"(expected a smaller size; --memory-budget or ${ENV} raises the budget)")
    return total


def texels(layout, size):
    """Texels of a map in `layout` at `size` (face width; lat-long: the full width)."""
    from bake import layouts

    lay = layouts.get(layout)
    h, w = lay.face_shape(int(size))
    return lay.faces * h * w


def check_layout_size(layout, size, where, what=None, per_texel=PER_OUTPUT_TEXEL, levels=1.0):
    """The size rule of the layout (even sizes where it needs them) and the budget."""
    from bake import layouts

    lay = layouts.get(layout)
    h, w = lay.face_shape(int(size))
    lay.check_size(h, w, where)
    n = lay.faces * h * w
    return check(n * per_texel * levels, where, what or f"a {layout} map of size {size}")
