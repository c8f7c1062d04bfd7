"""The code part of every cache key, computed from the imports: never a hand-kept file list.

A cache entry (a product, a resampling plan, a procedural rendering) is valid only for the code
that made it. `code_version(roots)` is the sha256 of the source of every module in the import
closure of `roots` within the project, plus bake.__version__ and the warp version:

    closure(roots) = the smallest set of project modules that holds the roots and, for each
                     module in it, every project module its source imports (below).

Project modules are `bake` and everything below it, `bake.kernels` (the top-level kernels/
folder) included: a name is resolved to its file the way the import system would (the finders
on sys.meta_path, each parent package's __path__), without importing anything, so an editable
install, an installed wheel and any other way of making `bake.kernels` importable all give the
same files.

What counts as an import (static analysis of each module's source with `ast`, anywhere in the
module: module level, in functions, under `if`/`try`):
  - `import a.b.c`: a, a.b and a.b.c (importing a.b.c runs the two package __init__s first);
  - `from a.b import c` (and relative `from . import c`, `from ..x import y`): a, a.b, and a.b.c
    when c is a module rather than a name;
  - `importlib.import_module("literal"[, package])` and `__import__("literal")`;
  - `importlib.import_module(f"{__name__}.{...}")` (a package discovering its own modules, as
    bake/layouts/__init__.py does): every module of that package.
Any other computed import cannot be followed: it is listed in `Closure.dynamic`, and the tests
require product closures to have none.

Excluded by construction (EXCLUDED): the CLI, `bake.cli` and below (arguments, help texts and
printing: nothing below the CLI may import it, so no product runs it -- a help-text edit must
re-key nothing), and `bake.progress` (the progress reporter: it prints, it never touches data).
The closure never enters an excluded module through an import. A root may still name one
explicitly (write nodes, while some writers still live in command modules): it contributes its
own source and the closure of its imports outside the excluded set, never its parent package
or other CLI modules. tests/pipeline/test_cache_keys.py runs every product under a profiler and proves
that each project module that executed while computing it is in its closure.

The closure and its digest are computed once per process per set of roots (~ms; measured in
tests/pipeline/test_cache_keys.py); `_read_source` is the one place a module's bytes are read.
"""

import ast
import functools
import hashlib
import importlib.machinery
import sys
import threading
from dataclasses import dataclass
from pathlib import Path

import bake

PROJECT = "bake"
DISCOVERS = "discovers:"  # marks, among a module's imports, a package that discovers its own modules
EXCLUDED = ("bake.cli", "bake.progress")
FORMAT = "bake-code-2"  # bump to re-key every entry if the digest's layout changes


def in_project(name):
    return name == PROJECT or name.startswith(PROJECT + ".")


def excluded(name):
    return any(name == e or name.startswith(e + ".") for e in EXCLUDED)


def _parents(name):
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


# ---------------------------------------------------------------------------- resolution
_lock = threading.RLock()


@functools.lru_cache(maxsize=None)
def spec_of(name):
    """The module spec of project module `name` (None if it is not a module), found through the
    import system's finders without executing anything not already imported."""
    mod = sys.modules.get(name)
    if mod is not None and getattr(mod, "__spec__", None) is not None:
        return mod.__spec__
    if "." not in name:
        return importlib.machinery.PathFinder.find_spec(name) if name not in sys.modules else None
    parent = spec_of(name.rpartition(".")[0])
    if parent is None or parent.submodule_search_locations is None:
        return None
    path = list(parent.submodule_search_locations)
    for finder in sys.meta_path:
        find = getattr(finder, "find_spec", None)
        if find is None:
            continue
        try:
            spec = find(name, path)
        except (ImportError, ValueError, AttributeError):
            spec = None
        if spec is not None:
            return spec
    return None


def file_of(name):
    spec = spec_of(name)
    if spec is None or not spec.has_location or not spec.origin or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin)


def is_package(name):
    spec = spec_of(name)
    return spec is not None and spec.submodule_search_locations is not None


def submodules(name, deep=False):
    """Every module directly inside package `name` (files and subpackages of its __path__); with
    `deep`, the modules of those subpackages too."""
    spec = spec_of(name)
    out = set()
    for loc in (spec.submodule_search_locations or []) if spec else []:
        for p in Path(loc).iterdir():
            if p.suffix == ".py" and p.stem != "__init__" and p.stem.isidentifier():
                out.add(f"{name}.{p.stem}")
            elif p.is_dir() and (p / "__init__.py").is_file() and p.name.isidentifier():
                out.add(f"{name}.{p.name}")
                if deep:
                    out.update(submodules(f"{name}.{p.name}", deep=True))
    return sorted(out)


# ---------------------------------------------------------------------------- sources
def _read_source(path):
    """A module's bytes: the one place they are read (tests monkeypatch it to simulate an edit)."""
    with open(path, "rb") as f:
        return f.read()


def _resolve_relative(module, level, target):
    pkg = module if is_package(module) else module.rpartition(".")[0]
    parts = pkg.split(".")
    if level - 1 > len(parts) - 1:
        return None
    base = ".".join(parts[: len(parts) - (level - 1)])
    return f"{base}.{target}" if target else base


def _literal(node):
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


def _is_import_module(func):
    return ((isinstance(func, ast.Attribute) and func.attr == "import_module")
            or (isinstance(func, ast.Name) and func.id in ("import_module", "__import__")))


_BLOCKS = ("body", "orelse", "finalbody", "handlers", "cases")


def _statements(body):
    """Every statement of a module, nested ones (in functions, classes, if/try/with/for) included."""
    for node in body:
        yield node
        for block in _BLOCKS:
            inner = getattr(node, block, None)
            if inner:
                yield from _statements(inner)


def imports_of(module, source):
    """(names a module's source imports, descriptions of the imports it computes at run time).

    Import statements are found by walking the statements (nested ones included); calls to
    import_module / __import__ by walking every expression, only in the modules whose text
    names one (a full walk of every module costs ~10x more)."""
    tree = ast.parse(source, filename=str(file_of(module) or module))
    names, dynamic = set(), []
    for node in _statements(tree.body):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = _resolve_relative(module, node.level, node.module) if node.level else node.module
            if base is None:
                continue
            names.add(base)
            names.update(f"{base}.{a.name}" for a in node.names if a.name != "*")
    if b"import_module" not in source and b"__import__" not in source:
        return names, dynamic
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and _is_import_module(node.func) and node.args):
            continue
        arg = node.args[0]
        lit = _literal(arg)
        if lit is not None:
            if lit.startswith("."):
                pkg = _literal(node.args[1]) if len(node.args) > 1 else None
                level = len(lit) - len(lit.lstrip("."))
                lit = _resolve_relative(pkg, level, lit.lstrip(".")) if pkg else None
            if lit:
                names.add(lit)
        elif (isinstance(arg, ast.JoinedStr) and len(arg.values) >= 2
              and isinstance(arg.values[0], ast.FormattedValue) and isinstance(arg.values[0].value, ast.Name)
              and arg.values[0].value.id == "__name__" and (_literal(arg.values[1]) or "").startswith(".")):
            pkg = module if is_package(module) else module.rpartition(".")[0]
            names.add(DISCOVERS + pkg)  # the package imports its own modules by discovery
        else:
            dynamic.append(f"{module}:{node.lineno}")
    return names, dynamic


_memo = {}  # "module:sha256 of its source" -> [names, dynamic], this process (and MEMO_FILE)
_memo_state = {"loaded": False, "dirty": False}
MEMO_ENTRIES = 4096


def _memo_file():
    from bake.cache import cache_dir

    return cache_dir() / "code" / f"imports-{FORMAT}.json"


def _imports(module, source):
    """imports_of, remembered by the module's name and the sha256 of its source: in this process,
    and on disk (MEMO_FILE, sealed with its own sha256: parsing every module costs ~0.3 s, reading
    the memo ~2 ms). A memo that fails its check is ignored, never an error."""
    from bake import cache

    if not _memo_state["loaded"]:
        _memo_state["loaded"] = True
        try:
            doc = cache.unseal(_memo_file().read_bytes())
        except OSError:
            doc = None
        if doc is not None and doc.get("format") == FORMAT and isinstance(doc.get("imports"), dict):
            _memo.update(doc["imports"])
    key = f"{module}:{hashlib.sha256(source).hexdigest()}"
    if key not in _memo:
        names, dynamic = imports_of(module, source)
        _memo[key] = [sorted(names), list(dynamic)]
        _memo_state["dirty"] = True
    names, dynamic = _memo[key]
    return set(names), list(dynamic)


def _save_memo():
    from bake import cache

    if not _memo_state["dirty"]:
        return
    _memo_state["dirty"] = False
    items = list(_memo.items())[-MEMO_ENTRIES:]
    try:
        cache.Store(_memo_file().parent, ".json", 1 << 26).publish(
            _memo_file(), [cache.seal({"format": FORMAT, "imports": dict(items)})])
    except OSError:  # a read-only cache: the next process parses again
        pass


@dataclass(frozen=True)
class Closure:
    roots: tuple
    modules: tuple  # sorted module names
    files: dict  # module name -> Path
    dynamic: tuple  # computed imports that could not be followed ("module:line")
    digest: str  # sha256 hex over the sources, bake.__version__ and the warp version


@functools.lru_cache(maxsize=1)
def _warp_version():
    """warp's version without importing warp (0.3-0.5 s): from its distribution's folder name
    beside the package (importlib.metadata scans every distribution: ~90 ms); else from warp."""
    spec = importlib.machinery.PathFinder.find_spec("warp")
    if spec is not None and spec.origin:
        site = Path(spec.origin).parent.parent
        found = sorted(site.glob("warp_lang-*.dist-info"))
        if len(found) == 1:
            return found[0].name[len("warp_lang-"):-len(".dist-info")]
    import warp

    return warp.config.version


def function_imports(module, function):
    """The project modules a top-level function of `module` imports (sorted): in its own body, in
    the bodies of the module's functions it calls (transitively), and at the module's top level.
    The roots of a dispatcher whose imports are inside its functions, derived, never listed."""
    source = _read_source(file_of(module))
    key = f"{module}#{function}:{hashlib.sha256(source).hexdigest()}"
    _imports(module, source)  # loads the memo
    if key not in _memo:
        tree = ast.parse(source)
        defs = {n.name: n for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}
        if function not in defs:
            raise ValueError(f"{module} has no function {function!r}")
        # the function and the module's functions it calls, transitively (its helpers)
        # and the module-level imports (names the functions use)
        todo, body = [function], [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
        seen_fns = set()
        while todo:
            f = todo.pop()
            if f in seen_fns:
                continue
            seen_fns.add(f)
            body.extend(defs[f].body)
            todo.extend(n.id for n in ast.walk(defs[f]) if isinstance(n, ast.Name) and n.id in defs)
        names, dynamic = imports_of(module, ast.unparse(ast.Module(body=body, type_ignores=[])).encode())
        _memo[key] = [sorted(names), list(dynamic)]
        _memo_state["dirty"] = True
        _save_memo()
    return tuple(sorted(n for n in _memo[key][0] if in_project(n) and file_of(n) is not None))


def closure(roots, own=()):
    """The Closure of `roots` (module names); see the module docstring for the rule. `own`:
    modules that contribute their own source only (a dispatcher such as the product graph,
    whose imports are the roots)."""
    return _closure(tuple(sorted(set(roots))), tuple(sorted(set(own))))


PARENT = "<parent>"  # a module reached as the parent package of another one


def _registry_use(pkg, via):
    """Whether reaching `pkg` this way runs its discovery of its own modules: as a root, or
    imported by a module outside it -- not as the parent package of one of its modules (that
    runs its __init__, not the function that discovers), nor imported by one of its own modules
    (a member of a registry does not use the registry)."""
    return via is None or (via != PARENT and via != pkg and not via.startswith(pkg + "."))


@functools.lru_cache(maxsize=None)
def _closure(roots, own=()):
    with _lock:
        seen, files, dynamic, src = set(), {}, [], {}
        stack = []
        for r in roots:
            if not in_project(r) or file_of(r) is None:
                raise ValueError(f"code_version: {r!r} is not a module of the project")
            stack.append((r, None))
        discovering, used, expanded = set(), set(), set()  # see _registry_use
        while stack:
            name, via = stack.pop()
            if not in_project(name) or (excluded(name) and via is not None):
                continue
            if _registry_use(name, via):
                used.add(name)
            if name not in seen:
                path = file_of(name)
                if path is None:  # `from pkg import name`: a name, not a module
                    continue
                seen.add(name)
                files[name] = path
                if not excluded(name):  # an explicit CLI root brings neither its package nor other CLI modules
                    stack.extend((p, PARENT) for p in _parents(name))
                src[name] = _read_source(path)
                names, dyn = _imports(name, src[name])
                dynamic.extend(dyn)
                for n in sorted(names):
                    if n == DISCOVERS + name:
                        discovering.add(name)
                    elif not n.startswith(DISCOVERS):
                        stack.extend((p, PARENT) for p in _parents(n) if in_project(p))
                        stack.append((n, name))
            for pkg in (discovering & used) - expanded:
                expanded.add(pkg)
                # a discovered package is its folder: every module in it (a product package
                # loads its `product` module by a computed name)
                stack.extend((m, pkg) for m in submodules(pkg, deep=True))
        for name in own:  # their own source; their imports only if something in the closure imports them
            if not in_project(name) or file_of(name) is None:
                raise ValueError(f"code_version: {name!r} is not a module of the project")
            seen.add(name)
            files[name] = file_of(name)
        _save_memo()
        h = hashlib.sha256(FORMAT.encode())
        h.update(f"\0bake {bake.__version__}\0warp {_warp_version()}\0".encode())
        for name in sorted(seen):
            data = src[name] if name in src else _read_source(files[name])
            h.update(f"{name}\0{len(data)}\0".encode())
            h.update(data)
        return Closure(roots, tuple(sorted(seen)), files, tuple(sorted(dynamic)), h.hexdigest())


def code_version(roots, own=()):
    """'<bake version>+<16 hex>': the code part of a cache key for code rooted at `roots` (and
    the own source of the modules in `own`), see closure()."""
    return f"{bake.__version__}+{closure(roots, own).digest[:16]}"


def clear():
    """Forget every closure computed in this process (tests that simulate an edit)."""
    _closure.cache_clear()
