"""Built-in procedural environments, usable wherever a file is expected:

  procedural:sky[:k=v,...]        analytic sky: zenith-to-horizon gradient, a warm glow around
                                  the sun, a ground of constant radiance and a sun disk.
                                  elevation, azimuth (degrees), radius (sun angular radius,
                                  degrees, default 0.27), sun (disk radiance, default 5e4),
                                  sky (scale of the sky dome, default 1), ground (default 0.3).
  procedural:uniform[:value=V]    constant radiance V (or value=r/g/b).
  procedural:direction[:k=v,...]  black, with one small disk of radiance `intensity` (default
                                  100) and angular radius `radius` (degrees, default 5) around
                                  elevation/azimuth or dir=x/y/z.
  procedural:axes                 each of +X,-X,+Y,-Y,+Z,-Z in its own colour (the face whose
                                  axis dominates): +X red, -X cyan, +Y green, -Y magenta,
                                  +Z blue, -Z yellow. For orientation checks.

Azimuth is measured from -Z (forward) towards +X; elevation from the horizon towards +Y.
All are rendered into a lat-long (`size` = width, default 1024) with every texel averaged
over a 2x2 grid of sub-samples; texels that the sun or the direction disk touches get a 32x32
grid, so a disk of a fraction of a texel keeps its exact power (its solid angle times its
radiance) to ~0.1%.

Every parameter is checked by `parse_spec` before anything is rendered, and a bad one is one
InputError naming it and its range: radiances (value, intensity, sun, sky, ground) finite,
>= 0 and <= MAX_RADIANCE; radius (the sun's too) in (0, 180) degrees; elevation in [-90, 90];
azimuth finite; dir three finite numbers, not all zero (and not with elevation/azimuth); size
an even integer >= 2 (a lat-long is twice as wide as it is high); unknown or repeated keys are
refused. The rendering then passes the non-finite check files pass (bake.ingest.apply_policy).
"""

import io
import os
import re
import zlib
from dataclasses import dataclass

import numpy as np

from bake.envmap import EnvMap
from bake.errors import InputError

DEFAULT_SIZE = 1024
AXIS_COLOURS = np.array(
    [[1, 0, 0], [0, 1, 1], [0, 1, 0], [1, 0, 1], [0, 0, 1], [1, 1, 0]], dtype=np.float64
)  # +X -X +Y -Y +Z -Z


def direction_from_angles(elevation_deg, azimuth_deg):
    el, az = np.radians(elevation_deg), np.radians(azimuth_deg)
    return np.array([np.cos(el) * np.sin(az), np.sin(el), -np.cos(el) * np.cos(az)])


def _latlong_dirs(u, v):
    theta, phi = np.pi * v, 2.0 * np.pi * (u - 0.5)
    st = np.sin(theta)
    return np.stack([st * np.sin(phi), np.cos(theta), -st * np.cos(phi)], axis=-1)


# ------------------------------------------------------------------------------ parameters
# Every parameter is parsed and range-checked here, before anything is rendered or allocated:
# `parse_spec` is the whole validation (config checks and the memory budget call it alone).
MAX_RADIANCE = 1e30  # far above any physical radiance (the sun's disk is ~1.6e9 W/(sr m^2)) and
#                      far enough below float32's 3.4e38 that no generator's sums overflow it
SIZE_RULE = "an even integer >= 2, as a lat-long is size x size/2 texels (width = 2 x height)"


@dataclass(frozen=True)
class Param:
    """One parameter: how it is read ("number", "rgb" = one number or r/g/b, "dir" = x/y/z),
    its default (None: absent unless given) and its range [lo, hi] (open ends where stated)."""

    kind: str
    default: object
    lo: float = -np.inf
    hi: float = np.inf
    open_lo: bool = False
    open_hi: bool = False
    expected: str = "a finite number"


def _radiance(default, rgb=False):
    what = "one radiance or r/g/b, each" if rgb else "a radiance"
    return Param("rgb" if rgb else "number", default, 0.0, MAX_RADIANCE,
                 expected=f"{what} finite, >= 0 and <= {MAX_RADIANCE:g}")


def _radius(default):
    return Param("number", default, 0.0, 180.0, open_lo=True, open_hi=True,
                 expected="an angular radius in degrees, > 0 and < 180")


_ELEVATION = Param("number", 35.0, -90.0, 90.0, expected="degrees above the horizon, from -90 to 90")
_AZIMUTH = Param("number", 30.0, expected="a finite number of degrees")
_DIR = Param("dir", None, expected="a non-zero finite direction x/y/z")

PARAMS = {
    "sky": {"elevation": _ELEVATION, "azimuth": _AZIMUTH, "radius": _radius(0.27), "sun": _radiance(5.0e4),
            "sky": _radiance(1.0), "ground": _radiance(0.3)},
    "uniform": {"value": _radiance((1.0, 1.0, 1.0), rgb=True)},
    "direction": {"dir": _DIR, "elevation": _ELEVATION, "azimuth": _AZIMUTH, "radius": _radius(5.0),
                  "intensity": _radiance((100.0, 100.0, 100.0), rgb=True)},
    "axes": {},
}


def _shown(text, limit=40):
    """A value as the error quotes it (a 5000-digit string is cut)."""
    text = str(text)
    return repr(text) if len(text) <= limit else repr(text[:limit]) + f"... ({len(text)} characters)"


def _numbers(text):
    """'1/2/3' -> [1.0, 2.0, 3.0]; None when a part is not a number."""
    try:
        return [float(p) for p in text.split("/")]
    except ValueError:  # also a decimal string longer than Python converts
        return None


def _value(key, raw, p, where):
    """Parse and range-check one parameter's text."""
    bad = f"{key}={_shown(raw)}"
    parts = _numbers(raw)
    counts = {"number": (1,), "rgb": (1, 3), "dir": (3,)}[p.kind]
    if parts is None or len(parts) not in counts:
        shape = {"number": "is not a number", "rgb": "is not a number or r/g/b", "dir": "is not x/y/z"}[p.kind]
        raise InputError(where, f"{bad} {shape} (expected {key}: {p.expected})")
    a = np.array(parts, dtype=np.float64)
    if not np.isfinite(a).all():
        raise InputError(where, f"{bad} is not finite (expected {key}: {p.expected})")
    if p.kind == "dir":
        if not np.abs(a).max() > 0:
            raise InputError(where, f"{bad} has no direction (expected {key}: {p.expected})")
        with np.errstate(over="ignore", under="ignore"):
            norm = np.linalg.norm(a)
        if not (np.isfinite(norm) and norm > 0):  # 1e308/1e308/0, 1e-300/0/0: scale first
            a = a / np.abs(a).max()
            norm = np.linalg.norm(a)
        return a / norm
    low = a <= p.lo if p.open_lo else a < p.lo
    high = a >= p.hi if p.open_hi else a > p.hi
    if (low | high).any():
        raise InputError(where, f"{bad} is out of range (expected {key}: {p.expected})")
    if p.kind == "rgb":
        return np.array(parts * 3 if len(parts) == 1 else parts)
    return parts[0]


def _size(raw, where):
    """A lat-long width: an even integer >= 2 (text or number)."""
    text = str(raw).strip()
    try:
        n = int(text)  # exact for any integer text Python converts (4300 digits)
    except ValueError:
        parts = _numbers(text)  # '1e3', '512.0'
        x = parts[0] if parts is not None and len(parts) == 1 else float("nan")
        n = int(x) if np.isfinite(x) and x == int(x) else None
    if n is None or n < 2 or n % 2:
        raise InputError(where, f"size={_shown(raw)} is not valid (expected size: {SIZE_RULE})")
    return n


def _split(text, where):
    """'a=1,b=2:c=3' -> {'a': '1', 'b': '2', 'c': '3'}; a key given twice or without a value is refused."""
    out = {}
    for part in re.split(r"[,:]", text or ""):
        if not part.strip():
            continue
        key, eq, value = part.partition("=")
        key = key.strip()
        if not eq or not key:
            raise InputError(where, f"parameter {_shown(part)} is not key=value (expected key=value, separated by commas)")
        if key in out:
            raise InputError(where, f"parameter {key} is given twice (expected each parameter once)")
        out[key] = value.strip()
    return out


def parse_spec(spec, size=None):
    """Validate `procedural:NAME[:k=v,...]` without rendering anything: -> (name, params, size).

    `params` holds every parameter the generator reads, parsed (floats; r/g/b as three-vectors;
    dir as a unit vector) with the defaults filled in; `size` is the lat-long width (the spec's
    own size= wins over the argument, then DEFAULT_SIZE). Any parameter that is unknown, not a
    number, non-finite or out of its range raises one InputError naming it and its range."""
    spec = str(spec)
    where = spec if len(spec) <= 200 else spec[:120] + f"... ({len(spec)} characters)"
    if not spec.startswith("procedural:"):
        raise InputError(where, f"not a procedural spec (expected procedural:NAME, NAME one of {', '.join(GENERATORS)})")
    name, _, rest = spec[len("procedural:"):].partition(":")
    if name not in GENERATORS:
        raise InputError(where, f"unknown procedural environment {_shown(name)} (expected one of {', '.join(GENERATORS)})")
    raw = _split(rest, where)
    allowed = PARAMS[name]
    unknown = sorted(k for k in raw if k not in allowed and k != "size")
    if unknown:
        known = ", ".join([*allowed, "size"])
        raise InputError(where, f"unknown parameter(s) {', '.join(unknown)} for procedural:{name} (expected {known})")
    if name == "direction" and "dir" in raw and ({"elevation", "azimuth"} & set(raw)):
        raise InputError(where, "dir= and elevation=/azimuth= are both given (expected one way of naming the direction)")
    params = {}
    for key, p in allowed.items():
        if key in raw:
            params[key] = _value(key, raw[key], p, where)
        elif p.default is not None and not (key in ("elevation", "azimuth") and "dir" in raw):
            params[key] = np.array(p.default, dtype=np.float64) if p.kind == "rgb" else float(p.default)
    size = _size(raw["size"] if "size" in raw else (DEFAULT_SIZE if size is None else size), where)
    return name, params, size


def _render(size, smooth, disk=None):
    """Lat-long of `size` x size/2 averaging `smooth(dirs)` (+ a disk's radiance) per texel."""
    w, h = size, max(size // 2, 1)

    def average(ys, xs, n, fn):
        # mean of fn over an n x n grid inside each texel (ys, xs)
        o = (np.arange(n) + 0.5) / n
        u = (xs[:, None, None] + o[None, None, :]) / w
        v = (ys[:, None, None] + o[None, :, None]) / h
        u, v = np.broadcast_arrays(u, v)
        return fn(_latlong_dirs(u, v)).mean(axis=(1, 2))

    # The smooth part on a 2x2 grid per texel. Lat-long directions are separable (theta per
    # sub-row, phi per sub-column), so the trigonometry is two small tables, not one per sample.
    n = 2
    o = (np.arange(n) + 0.5) / n
    phi = 2.0 * np.pi * (((np.arange(w)[:, None] + o[None, :]) / w).ravel() - 0.5)
    sphi, cphi = np.sin(phi), np.cos(phi)
    out = np.empty((h, w, 3))
    rows = max(1, 32768 // w)  # texel rows per block: keeps the temporaries in cache
    for y0 in range(0, h, rows):
        y1 = min(h, y0 + rows)
        theta = np.pi * ((np.arange(y0, y1)[:, None] + o[None, :]) / h).ravel()
        st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
        d = np.empty((theta.size, phi.size, 3))
        d[..., 0] = st * sphi
        d[..., 1] = ct
        d[..., 2] = -st * cphi
        out[y0:y1] = smooth(d).reshape(y1 - y0, n, w, n, 3).mean(axis=(1, 3))
    out = out.reshape(h * w, 3)
    if disk is not None:
        ys, xs = np.mgrid[0:h, 0:w]
        ys, xs = ys.ravel().astype(np.float64), xs.ravel().astype(np.float64)
        centre, radius, radiance = disk
        cos_r = np.cos(radius)
        inside = lambda d: (d @ centre >= cos_r)[..., None] * radiance  # noqa: E731
        # texels within a texel's reach of the disk: re-integrate the disk on a 32x32 grid
        d = _latlong_dirs((xs + 0.5) / w, (ys + 0.5) / h)
        # a texel's centre is within its diagonal (at most) of any of its points
        reach = np.hypot(np.pi / h, 2.0 * np.pi / w)
        near = d @ centre >= np.cos(min(radius + reach, np.pi))
        idx = np.nonzero(near)[0]
        for s in range(0, idx.size, 4096):
            j = idx[s : s + 4096]
            out[j] += average(ys[j], xs[j], 32, inside)
    return EnvMap("latlong", out.reshape(1, h, w, 3).astype(np.float32))


# ------------------------------------------------------------------------------ generators
# Each takes the parameters parse_spec returns (validated, defaults filled in).
def sky(params, size, where):
    sun_dir = direction_from_angles(params["elevation"], params["azimuth"])
    radius = np.radians(params["radius"])
    sun = params["sun"]
    scale = params["sky"]
    ground = params["ground"]
    zenith = np.array([0.18, 0.32, 0.80]) * scale
    horizon = np.array([0.75, 0.80, 0.92]) * scale
    glow = np.array([1.0, 0.75, 0.45]) * scale

    below = ground * np.array([1.0, 0.9, 0.8])
    g = 0.8  # Henyey-Greenstein-shaped glow around the sun, sky half only

    def smooth(d):
        t = np.sqrt(np.clip(d[..., 1:2], 0.0, 1.0))
        c = np.clip(d @ sun_dir, -1.0, 1.0)[..., None]
        x = 1 + g * g - 2 * g * c
        hg = (1 - g * g) / (4 * np.pi) / (x * np.sqrt(x))  # x^1.5
        dome = horizon + (zenith - horizon) * t + (0.5 * glow) * hg
        return np.where(d[..., 1:2] >= 0.0, dome, below)

    return _render(size, smooth, (sun_dir, radius, sun * np.array([1.0, 0.95, 0.88])))


def uniform(params, size, where):
    value = params["value"]
    h = max(size // 2, 1)
    return EnvMap("latlong", np.broadcast_to(value, (1, h, size, 3)).astype(np.float32))


def direction(params, size, where):
    centre = params["dir"] if "dir" in params else direction_from_angles(params["elevation"], params["azimuth"])
    radius = np.radians(params["radius"])
    intensity = params["intensity"]
    return _render(size, lambda d: np.zeros(d.shape[:-1] + (3,)), (centre, radius, intensity))


def axes(params, size, where):
    def colour(d):
        a = np.abs(d)
        axis = np.argmax(a, axis=-1)  # ties go to X, then Y, then Z, like the cube lookup
        sign = np.take_along_axis(d, axis[..., None], -1)[..., 0] < 0
        return AXIS_COLOURS[2 * axis + sign]

    return _render(size, colour)


GENERATORS = {"sky": sky, "uniform": uniform, "direction": direction, "axes": axes}


# ------------------------------------------------------------------------------ cache
# A kept rendering is a .npy file followed by a trailer: TRAILER_MAGIC and the CRC-32 of the file
# name (the key) and the .npy bytes, so a truncated, flipped, emptied or hand-edited file -- or a
# valid rendering of another spec copied under this name -- fails the check and is rendered again.
# (CRC-32, as the plan store uses: a 1024 sky's 6 MB are checked in ~3 ms here, sha256 took ~5.)
TRAILER_MAGIC = b"bake-crc32:"
_TRAILER_BYTES = len(TRAILER_MAGIC) + 4


CACHE_BYTES = 1 << 30  # least recently used renderings are removed beyond this (bake.cache.Store)
CODE_ROOTS = (__name__,)  # what renders (its import closure, bake.codeversion, is part of the key)


def _store():
    from bake.cache import Store
    from bake.runtime import cache_dir

    return Store(cache_dir() / "procedural", ".npy", CACHE_BYTES)


def _cache_file(spec, size):
    """Where a rendering of (spec, size) is kept (bake.cache.Store): keyed by the import closure of
    this module too, so editing a generator (or anything it runs) never serves an old rendering.
    None when caching is off (BAKE_PROCEDURAL_CACHE=0)."""
    if os.environ.get("BAKE_PROCEDURAL_CACHE", "1") == "0":
        return None
    return _store().path(_source(), (spec, size))


def _source():
    """The code part of the key: bake.codeversion over CODE_ROOTS (computed once per process)."""
    from bake.codeversion import code_version

    return code_version(CODE_ROOTS)


def _digest(path, payload):
    return zlib.crc32(payload, zlib.crc32(path.name.encode())).to_bytes(4, "little")


def _cached(path, size):
    """The kept rendering at `path` if it is intact and of the expected shape, else None. The
    array is a view of the bytes read (one read, no copy)."""
    try:
        with open(path, "rb") as f:
            raw = bytearray(os.fstat(f.fileno()).st_size)
            if f.readinto(raw) != len(raw):
                return None
    except OSError:  # absent (or unreadable): render again
        return None
    from bake.cache import used

    used(path)  # most recently used (the store's bound removes the oldest first)
    n = len(raw) - _TRAILER_BYTES
    if n <= 0 or raw[n : n + len(TRAILER_MAGIC)] != TRAILER_MAGIC:
        return None
    payload = memoryview(raw)[:n]
    if _digest(path, payload) != raw[n + len(TRAILER_MAGIC) :]:
        return None
    shape = (1, size // 2, size, 3)
    try:  # the .npy header: cannot fail on a file that passed its checksum, unless bake wrote it wrong
        head = io.BytesIO(payload[: min(n, 1 << 16)])
        version = np.lib.format.read_magic(head)
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        got, fortran, dtype = read_header(head)
    except (ValueError, EOFError):
        return None
    offset = head.tell()
    if got != shape or fortran or dtype != np.dtype("<f4") or n - offset != 4 * int(np.prod(shape)):
        return None
    return np.frombuffer(raw, np.float32, int(np.prod(shape)), offset).reshape(shape)


def _keep(path, data):
    buf = io.BytesIO()
    np.save(buf, data, allow_pickle=False)
    payload = buf.getvalue()
    try:
        _store().publish(path, [payload, TRAILER_MAGIC, _digest(path, payload)])
    except OSError:  # a read-only cache is not an error: the next run renders again
        pass


def _check_rendered(data, where):
    """A generator given valid parameters never makes a NaN, infinite or negative texel; if one
    ever did, the input gate's own policy check refuses it (never written, never kept)."""
    from bake.ingest.policy import apply_policy

    apply_policy(data.reshape(-1, data.shape[-2], 3), "error", where)


def make(spec, size=None):
    """Render `spec` (see the module docstring), validated first by parse_spec. A rendering is
    kept in $BAKE_CACHE_DIR/procedural (the sky takes ~0.4 s to render, ~7 ms to load and check)
    with a checksum that is verified on every load; only renderings that passed the non-finite check
    are kept."""
    name, params, size = parse_spec(spec, size)
    path = _cache_file(spec, size)
    data = _cached(path, size) if path is not None else None
    if data is None:
        data = GENERATORS[name](params, size, spec).data
        _check_rendered(data, spec)
        if path is not None and name != "uniform":  # uniform is a broadcast: nothing to save
            _keep(path, np.ascontiguousarray(data, np.float32))
    env = EnvMap("latlong", data)
    env.meta.update(source=spec, colorspace="Linear Rec.709 (sRGB)", colorspace_assumed="procedural (linear)")
    return env
