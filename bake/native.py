"""Launch kernels that warp compiled earlier, from its kernel cache, without importing warp.

`import warp` and `wp.init()` cost 0.55-0.9 s of a process, most of it Python holding the GIL
(warp registering its builtins), which is more than a 2k -> 512 conversion's whole work (issue
20). A kernel that warp has compiled and loaded once is an object file in warp's kernel cache
and one C entry point, `<mangled name>_cpu_forward(launch_bounds_t *, args struct *)`. Warp's
own native libraries load such a file (`wp_load_obj`, the LLVM linker in warp-clang.so) and look
the entry point up (`wp_lookup`) in ~30 ms, and ctypes calls it with the GIL released: the same
object code on the same bytes, so the same output bits, without warp's Python side.

Two halves:

- **record** (a process that runs warp, `runtime.launch_many`): the first warp launch of a
  kernel made by `bake.runtime.factory(module, name, *args)` writes a record of it: its object
  file (relative to warp's versioned cache folder) and that file's sha256, the entry point's
  symbol, and the C layout of its arguments (arrays, scalars, structs), read from warp's types
  and checked against the argument struct warp itself built for that launch (every field's
  offset and size): a layout bake would pack differently from warp is never recorded.
- **launch** (`bake.runtime.NUMPY`, the array set a caller uses while warp is not imported):
  kernels are looked up by the same factory call. A record is used only if the code version of the
  kernel's module closure (bake.codeversion: its sources and warp's version), the warp version of
  the native libraries, the host CPU (name and features, as warp-clang reports them: an object
  compiled for another CPU kind is never loaded), and the object file's sha256 all match;
  otherwise that kernel, and only it, falls back to warp (imported then), whose launch writes
  a fresh record. Arrays are numpy arrays throughout, so a fallback wraps them without a copy.

Records live in $BAKE_CACHE_DIR/native/<warp version>/ (one small JSON file per kernel). Set
BAKE_NATIVE=off to always go through warp. The record format is private to one warp version
(its C ABI: `array_t`, `launch_bounds_t<1>`, the args struct); a record written by another warp
version is never read (the folder is per warp version, the code version includes warp's, and the
native libraries' version must equal the record's). tests/test_native.py proves the two paths
bit-identical, and that a record that does not match is never used.

Hand-written because no library does it: warp has no API to launch a cached module without
initialising its Python runtime. It is used by `bake convert` (bake.resample); every other
command still imports warp.
"""

import contextlib
import ctypes
import hashlib
import json
import logging
import os
import sys
import threading
from pathlib import Path

import numpy as np

from bake.cache import sha256_file

FORMAT = "bake-native-1"
ENV = "BAKE_NATIVE"
FOLDER = "native"
log = logging.getLogger("bake.native")

_lock = threading.Lock()
_recorded = set()  # (module, name, args, index) recorded (or found unrecordable) by this process
_factories = {}  # id(kernel) -> (kernel, (module, name, args, index)) for kernels made by factory()


# ------------------------------------------------------------------------------ factory calls
def remember(got, module, name, args):
    """Note the kernel(s) `got` that factory call module.name(*args) returned (bake.runtime.
    factory), so that each one's first warp launch records it. -> got"""
    kernels = got if isinstance(got, tuple) else (got,)
    with _lock:
        for i, k in enumerate(kernels):
            _factories[id(k)] = (k, (module, name, tuple(args), i, len(kernels) if isinstance(got, tuple) else 0))
    return got


def is_kernel(obj):
    return type(obj).__name__ == "Kernel" and hasattr(obj, "adj")


def enabled():
    """Whether native launches may be used in this process: not switched off, and warp not
    imported yet (a process that has warp launches through it; its records are written then)."""
    return os.environ.get(ENV, "on").lower() not in ("off", "0", "no") and "warp" not in sys.modules


# ------------------------------------------------------------------------------ the C layout
_SCALARS = {t._type_: t for t in (ctypes.c_float, ctypes.c_double, ctypes.c_int8, ctypes.c_uint8, ctypes.c_int16,
                                  ctypes.c_uint16, ctypes.c_int32, ctypes.c_uint32, ctypes.c_int64, ctypes.c_uint64,
                                  ctypes.c_bool)}
ARRAY_MAX_DIMS = 4


class ArrayT(ctypes.Structure):
    """warp's `wp::array_t<T>` (warp/native/array.h; warp._src.types.array_t)."""

    _fields_ = (("data", ctypes.c_uint64), ("grad", ctypes.c_uint64), ("shape", ctypes.c_int32 * ARRAY_MAX_DIMS),
                ("strides", ctypes.c_int32 * ARRAY_MAX_DIMS), ("ndim", ctypes.c_uint16), ("flags", ctypes.c_uint16))


class Bounds1(ctypes.Structure):
    """warp's `wp::launch_bounds_t<1>` (warp/native/builtin.h)."""

    _fields_ = (("shape", ctypes.c_uint32 * 1), ("size", ctypes.c_size_t), ("coord_mult", ctypes.c_size_t))


def _spec_of(t):
    """A JSON description of a warp argument type's C layout, or None if bake does not pack it."""
    from warp._src import types as wt

    if wt.is_array(t):
        if type(t).__name__ not in ("array", "_ArrayAnnotation") and not isinstance(t, wt.array):
            return None  # indexed / fabric arrays: another C struct
        return {"kind": "array", "ndim": int(t.ndim), "itemsize": int(wt.type_size_in_bytes(t.dtype))}
    if hasattr(t, "vars") and hasattr(t, "ctype") and type(t).__name__ == "Struct":
        fields = []
        for fname, _ in t.ctype._fields_:
            sub = _spec_of(t.vars[fname].type)
            if sub is None:
                return None
            fields.append([fname, sub])
        return {"kind": "struct", "fields": fields}
    ctype = getattr(t, "_type_", None)
    code = getattr(ctype, "_type_", None)
    if isinstance(code, str) and code in _SCALARS and _SCALARS[code] is ctype:
        return {"kind": "value", "c": code}
    return None


def _ctype_of(spec):
    if spec["kind"] == "array":
        return ArrayT
    if spec["kind"] == "value":
        return _SCALARS[spec["c"]]
    return type("NativeStruct", (ctypes.Structure,), {"_fields_": [(n, _ctype_of(s)) for n, s in spec["fields"]]})


def _args_type(specs, names):
    return type("NativeArgs", (ctypes.Structure,), {"_fields_": [(n, _ctype_of(s)) for n, s in zip(names, specs)]})


def _same_layout(mine, theirs):
    """Whether two ctypes structure types have the same fields at the same offsets and sizes
    (nested structures compared the same way)."""
    if ctypes.sizeof(mine) != ctypes.sizeof(theirs) or len(mine._fields_) != len(theirs._fields_):
        return False
    for (n1, t1), (n2, t2) in zip(mine._fields_, theirs._fields_):
        f1, f2 = getattr(mine, n1), getattr(theirs, n2)
        if n1 != n2 or f1.offset != f2.offset or f1.size != f2.size:
            return False
        if issubclass(t1, ctypes.Structure) != issubclass(t2, ctypes.Structure):
            return False
        if issubclass(t1, ctypes.Structure) and not _same_layout(t1, t2):
            return False
    return True


# ------------------------------------------------------------------------------ records
def _warp_folder():
    from bake import codeversion
    from bake.cache import cache_dir

    return cache_dir() / "warp" / codeversion._warp_version()


def _records():
    """The records' folder: $BAKE_CACHE_DIR/native/<warp version> (beside warp's kernel cache, not
    in it, so that a cache whose warp folder is shared keeps its own records)."""
    from bake import codeversion
    from bake.cache import cache_dir

    return cache_dir() / FOLDER / codeversion._warp_version()


def _record_path(key):
    digest = hashlib.sha256(json.dumps(list(key), sort_keys=True).encode()).hexdigest()[:32]
    return _records() / f"{digest}.json"


def _code(module):
    from bake import codeversion

    return codeversion.code_version((module,), own=("bake.native", "bake.runtime"))


def record(kernel, wp):
    """After warp launched `kernel` on the CPU: write its record if it was made by factory() and
    this process has not written it yet (nothing happens otherwise; every failure is silent)."""
    with _lock:
        made = _factories.get(id(kernel))
        if made is None or made[0] is not kernel or made[1][:4] in _recorded:
            return
        key, count = made[1][:4], made[1][4]
        _recorded.add(key)
    try:
        rec = _make_record(kernel, wp, key, count)
    except Exception as exc:  # noqa: BLE001 - a record is an optimisation: never a failure
        log.debug("native: %s not recorded: %s", key, exc)
        return
    if rec is None:
        return
    from bake.fileio import atomic_path

    path = _record_path(key)
    try:
        if path.exists() and path.read_text() == rec:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            Path(tmp).write_text(rec)
    except OSError as exc:  # a read-only cache: nothing recorded, nothing breaks
        log.debug("native: %s not written: %s", path, exc)


def _make_record(kernel, wp, key, count):
    from warp._src import context as wc

    if getattr(kernel.adj, "kernel_dim", 1) != 1:
        return None
    exe = next((e for e in kernel.module.execs.values()
                if getattr(e, "device", None) is not None and e.device.is_cpu and kernel in e.kernel_names), None)
    if exe is None or not exe.binary_path:
        return None
    specs = [_spec_of(a.type) for a in kernel.adj.args]
    if any(s is None for s in specs):
        return None
    names = [a.label for a in kernel.adj.args]
    mine = _args_type(specs, names)
    theirs = [v[0] for k, v in kernel._invoke_cache.items() if k[1] is False]
    if not theirs or not all(_same_layout(mine, t) for t in theirs):
        return None  # warp packed this launch in another layout than bake would: never launched natively
    folder = _warp_folder()
    binary = Path(exe.binary_path).resolve()
    try:
        rel = binary.relative_to(folder.resolve())
    except ValueError:
        return None
    llvm = wc.runtime.llvm
    return json.dumps({
        "format": FORMAT, "key": list(key), "count": count, "code": _code(key[0]),
        "warp": wp.config.version, "cpu": _cpu_of(llvm), "object": str(rel), "sha256": sha256_file(binary),
        "symbol": exe.kernel_names[kernel] + "_cpu_forward", "legacy_linker": bool(wp.config.legacy_cpu_linker),
        "names": names, "args": specs}, indent=1, sort_keys=True)


def _cpu_of(llvm):
    for f in (llvm.wp_get_host_cpu_name, llvm.wp_get_host_cpu_features):
        f.restype = ctypes.c_char_p
    return {"name": llvm.wp_get_host_cpu_name().decode(), "features": llvm.wp_get_host_cpu_features().decode()}


# ------------------------------------------------------------------------------ native side
class _Libraries:
    """warp.so and warp-clang.so loaded by ctypes (no warp import), the CPU block runtime bound
    as warp binds it, and the modules loaded so far."""

    def __init__(self):
        import importlib.machinery

        spec = importlib.machinery.PathFinder.find_spec("warp")
        if spec is None or not spec.origin:
            raise OSError("warp is not installed")
        binaries = Path(spec.origin).parent / "bin"
        self.core = ctypes.CDLL(str(binaries / "warp.so"))
        self.llvm = ctypes.CDLL(str(binaries / "warp-clang.so"))
        for lib, fn in ((self.core, "wp_version"), (self.llvm, "wp_warp_clang_version")):
            getattr(lib, fn).restype = ctypes.c_char_p
        self.version = self.core.wp_version().decode()
        if self.llvm.wp_warp_clang_version().decode() != self.version:
            raise OSError("warp.so and warp-clang.so differ in version")
        self.core.wp_cpu_block_runtime_get_api.restype = ctypes.c_void_p
        self.llvm.wp_llvm_set_cpu_block_runtime.argtypes = [ctypes.c_void_p]
        self.llvm.wp_llvm_set_cpu_block_runtime.restype = ctypes.c_int
        if not self.llvm.wp_llvm_set_cpu_block_runtime(self.core.wp_cpu_block_runtime_get_api()):
            raise OSError("the CPU block runtime could not be bound")
        self.llvm.wp_load_obj.argtypes = [ctypes.c_char_p, ctypes.c_char_p, ctypes.c_bool]
        self.llvm.wp_load_obj.restype = ctypes.c_int
        self.llvm.wp_lookup.argtypes = [ctypes.c_char_p, ctypes.c_char_p]
        self.llvm.wp_lookup.restype = ctypes.c_uint64
        self.cpu = _cpu_of(self.llvm)
        self.modules = {}  # object path -> handle

    def function(self, path, symbol, legacy):
        with _lock:
            handle = self.modules.get(path)
            if handle is None:
                handle = f"bake_native_{len(self.modules)}_{os.getpid()}"
                if self.llvm.wp_load_obj(str(path).encode(), handle.encode(), legacy) != 0:
                    raise OSError(f"{path}: not loadable")
                self.modules[path] = handle
        addr = self.llvm.wp_lookup(handle.encode(), symbol.encode())
        if not addr:
            raise OSError(f"{path}: no {symbol}")
        return ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(addr)


_libs = None
_libs_failed = False


def _libraries():
    global _libs, _libs_failed
    with _lock:
        if _libs is None and not _libs_failed:
            try:
                _libs = _Libraries()
            except OSError as exc:
                log.debug("native: warp's libraries not loadable: %s", exc)
                _libs_failed = True
    return _libs


class NativeKernel:
    """A recorded kernel loaded from its object file: launch(dim, args) as wp.launch would (args:
    numpy arrays, numbers, Struct)."""

    def __init__(self, rec, fn):
        self.key = tuple(rec["key"])
        self.names, self.specs = rec["names"], rec["args"]
        self.args_type = _args_type(self.specs, self.names)
        self.fn = fn

    def launch(self, dim, args):
        if len(args) != len(self.specs):
            raise TypeError(f"{self.key}: {len(args)} arguments (expected {len(self.specs)})")
        packed = self.args_type()
        keep = []
        for name, spec, value in zip(self.names, self.specs, args):
            _pack_into(packed, name, spec, value, keep)
        bounds = Bounds1()
        bounds.shape[0] = dim
        bounds.size = dim
        bounds.coord_mult = 1
        self.fn(ctypes.addressof(bounds), ctypes.addressof(packed))


def _pack_into(target, name, spec, value, keep):
    kind = spec["kind"]
    if kind == "value":
        setattr(target, name, value)
    elif kind == "array":
        _pack_array(getattr(target, name), spec, value, keep)
    else:
        sub = getattr(target, name)
        for fname, fspec in spec["fields"]:
            _pack_into(sub, fname, fspec, getattr(value, fname), keep)


def _pack_array(a_t, spec, a, keep):
    if not isinstance(a, np.ndarray):
        raise TypeError(f"a numpy array expected, got {type(a).__name__}")
    ndim = spec["ndim"]
    inner = a.shape[ndim:]
    if a.ndim < ndim or a.dtype.itemsize * int(np.prod(inner, dtype=np.int64)) != spec["itemsize"]:
        raise TypeError(f"array of shape {a.shape} and {a.dtype} does not hold {spec['itemsize']}-byte elements")
    step = a.dtype.itemsize
    for extent, stride in zip(reversed(inner), reversed(a.strides[ndim:])):
        if stride != step and extent > 1 and a.size:
            raise TypeError(f"array of shape {a.shape}: its elements are not contiguous")
        step *= extent
    keep.append(a)
    a_t.data = a.ctypes.data if a.size else 0
    a_t.grad = 0
    a_t.ndim = ndim
    a_t.flags = 0
    for i in range(ndim):
        a_t.shape[i] = a.shape[i]
        a_t.strides[i] = a.strides[i]


def load(key):
    """The NativeKernel of factory call `key` (module, name, args, index), or None when its
    record is missing or does not match this code, warp, CPU or object file."""
    libs = _libraries()
    if libs is None:
        return None
    path = _record_path(key)
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    try:
        if (rec.get("format") != FORMAT or tuple(rec["key"][:2]) != tuple(key[:2])
                or rec["key"][2] != list(key[2]) or rec["key"][3] != key[3] or rec["warp"] != libs.version
                or rec["cpu"] != libs.cpu or rec["code"] != _code(key[0])):
            return None
        obj = (_warp_folder() / rec["object"]).resolve()
        if sha256_file(obj) != rec["sha256"]:
            return None
        return NativeKernel(rec, libs.function(obj, rec["symbol"], bool(rec["legacy_linker"])))
    except (OSError, KeyError, TypeError, ValueError) as exc:
        log.debug("native: %s not usable: %s", path, exc)
        return None


def count(module, name, args):
    """How many kernels factory call (module, name, args) returns (0: one bare kernel, not a
    tuple), from its first kernel's record; None when there is none."""
    try:
        rec = json.loads(_record_path((module, name, tuple(args), 0)).read_text())
        return int(rec["count"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def to_warp(wp, t, v):
    """Argument `v` (a numpy array, a Struct, a number) as warp takes it for argument type `t`
    (a numpy array wrapped without a copy)."""
    from warp._src import types as wt

    if wt.is_array(t):
        if not isinstance(v, np.ndarray):
            return v
        return wp.array(v, dtype=t.dtype, device="cpu", copy=False)
    if isinstance(v, Struct):
        s = t()
        for fname in t.vars:
            setattr(s, fname, to_warp(wp, t.vars[fname].type, getattr(v, fname)))
        return s
    return v


class Struct:
    """A warp struct's value for native launches: its fields as attributes (numpy arrays and
    numbers); `of` names the warp struct (module, name) a fallback converts it to."""

    def __init__(self, of, **fields):
        self.of = of
        self.__dict__.update(fields)


def host(n, kind):
    """An uninitialised numpy block of n `kind` elements (vec3: (n, 3) float32). numpy asks the
    kernel for transparent huge pages on large blocks (madvise), so first touching tens of MB
    costs ~2.5x less in page faults than warp's own allocation (measured 14 vs 34 ms for 50 MB)."""
    width = {"vec2": 2, "vec3": 3, "vec4": 4}.get(kind, 1)
    return np.empty((n, width) if width > 1 else n, {"int32": np.int32, "float64": np.float64}.get(kind, np.float32))


def expected(modules=()):
    """Whether this process will probably launch natively (enabled, and some kernel recorded for
    this warp version): a command then does not start warp's import on a thread (runtime.preload),
    which would make every later launch go through warp. When it will, warp's libraries are
    loaded and the code versions of `modules` (the kernel modules the command will launch from)
    computed on a thread meanwhile (~40 + ~30 ms, overlapping the command's read)."""
    if not enabled():
        return False
    try:
        found = any(_records().glob("*.json"))
    except OSError:
        return False
    if found:
        def prepare():
            with contextlib.suppress(Exception):  # only a head start: the launch does it again and reports
                _libraries()
                for m in modules:
                    _code(m)

        threading.Thread(target=prepare, name="bake-native-prepare", daemon=True).start()
    return found
