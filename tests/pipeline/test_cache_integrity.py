"""Cache integrity: whatever a cache serves is verified; a damaged entry is computed again.

For each cache -- product entries (bake/pipeline/graph.py Cache), procedural renderings
(bake/ingest/procedural.py), resampling plans (bake/resample/store.py) and warp's kernel cache
(bake/runtime.py) -- each kind of damage (truncated, a flipped byte, hand-edited metadata, a
foreign file in an entry's place, an emptied file) is applied to a copy of a clean cache, and
the next run must exit 0 with no traceback and give outputs byte-identical to a clean run.

Sizes are tiny and every cache is private (BAKE_CACHE_DIR in tmp_path). Warp's kernel cache is
a copy of the real one (a compile takes seconds): the check itself is tested on the copy
without compiling, and two damages go end to end, in a child process (a damaged object file can
crash the process that loads it).
"""

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from bake import cli, runtime
from bake.resample import store as plan_store
from bake.ingest import procedural

ROOT = Path(__file__).resolve().parents[2]


# ------------------------------------------------------------------------------ damage
def truncate(path):
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def flip(path, at=0.5):
    data = bytearray(path.read_bytes())
    data[min(int(len(data) * at), len(data) - 1)] ^= 0x5A
    path.write_bytes(bytes(data))


def empty(path):
    path.write_bytes(b"")


def _cli(capsys, *argv):
    try:
        cli.main(list(argv))
        code = 0
    except SystemExit as exc:
        code = exc.code or 0
    out, err = capsys.readouterr()
    return code, out, err


def _files(folder, skip=("bake-run.json",)):
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name not in skip}


@pytest.fixture
def private_cache(tmp_path, monkeypatch):
    """BAKE_CACHE_DIR in tmp_path; warp is initialised first, on the real kernel cache."""
    runtime.warp()
    monkeypatch.setenv("BAKE_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


# ------------------------------------------------------------------------------ products
CONFIG = """
[bake]
quality = "draft"
[sources.sky]
input = "procedural:sky:size=32"
[products.irr]
type = "irradiance"
source = "sky"
bases = ["sh2"]
output = "irr.json"
[products.conv]
type = "convert"
source = "sky"
to = "latlong"
size = 16
output = "conv.exr"
overrange = "clamp"
[products.dfg]
type = "dfg"
size = 8
samples = 16
output = "dfg.exr"
"""


def _entries(cache):
    """{(node name, kind): entry folder} of a product cache."""
    out = {}
    for info in cache.glob("??/*/info.json"):
        doc = json.loads(info.read_text())
        out[doc.get("node"), doc.get("kind")] = info.parent
    return out


def _edit_coefficient(path):
    """Change one irradiance coefficient (the first L00 value of the first basis), keep the rest."""
    doc = json.loads(path.read_text())
    basis = doc["meta"]["bases"][sorted(doc["meta"]["bases"])[0]]
    basis["irradiance"][0][0] += 0.125
    path.write_text(json.dumps(doc, indent=1, sort_keys=True))


def _edit_size(path):
    doc = json.loads(path.read_text())
    doc["meta"]["size"] = 17
    path.write_text(json.dumps(doc, indent=1, sort_keys=True))


def _edit_output_json(path):
    path.write_text(path.read_text().replace("0.", "1.", 1))


def _one(fn):
    return lambda path, entries: fn(path)


# target -> (entry to damage, file in it, {damage: function(path, entries)})
PRODUCT_DAMAGE = {
    "irradiance info.json": (("irr", "irradiance"), "info.json", {
        "truncated": _one(truncate), "byte flip": _one(flip), "edited coefficient": _one(_edit_coefficient),
        "empty": _one(empty), "foreign": lambda p, e: shutil.copyfile(e["conv", "convert"] / "info.json", p)}),
    "convert data.npz": (("conv", "convert"), "data.npz", {
        "truncated": _one(truncate), "byte flip": _one(lambda p: flip(p, 0.9)), "empty": _one(empty),
        "edited metadata": _one(lambda p: _edit_size(p.parent / "info.json")),
        "foreign": lambda p, e: shutil.copyfile(e["dfg", "dfg"] / "data.npz", p),
        "stray file": _one(lambda p: (p.parent / "extra.bin").write_bytes(b"not listed"))}),
    "written irr.json": (("write:irr", None), "files/irr.json", {
        "truncated": _one(truncate), "byte flip": _one(flip), "empty": _one(empty), "edited": _one(_edit_output_json),
        "foreign": lambda p, e: shutil.copyfile(e["irr", "irradiance"] / "info.json", p),
        "info.json removed": _one(lambda p: (p.parent.parent / "info.json").unlink())}),
}
PRODUCT_CASES = [(t, d) for t, (_, _, ds) in PRODUCT_DAMAGE.items() for d in ds]


@pytest.fixture
def clean_products(private_cache, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG)
    code, _, err = _cli(capsys, "run", str(cfg), "--out", str(tmp_path / "ref"), "--cache-dir", str(tmp_path / "products"))
    assert code == 0, err
    return cfg, _files(tmp_path / "ref"), tmp_path / "products"


@pytest.mark.parametrize("target, damage", PRODUCT_CASES)
def test_damaged_product_entry_is_recomputed(target, damage, clean_products, tmp_path, capsys):
    cfg, reference, cache = clean_products
    entries = _entries(cache)
    node, rel, damages = PRODUCT_DAMAGE[target]
    entry = next(p for (name, kind), p in entries.items() if name == node[0] and (node[1] is None or kind == node[1]))
    damages[damage](entry / rel, entries)
    if node[1] is not None:  # outputs come from the damaged product: drop what was written from it
        for (name, kind), p in entries.items():
            if kind in ("write", "target") or (name or "").startswith("write:"):
                shutil.rmtree(p)
    code, out, err = _cli(capsys, "run", str(cfg), "--out", str(tmp_path / "again"), "--cache-dir", str(cache))
    assert code == 0 and "Traceback" not in err and "error" not in err, err
    assert _files(tmp_path / "again") == reference
    assert list((cache / "tmp").glob("damaged-*")), "the damaged entry is moved aside"
    from bake.pipeline.graph import Cache

    c = Cache(cache)
    assert c.get(entry.name) is not None and c.info(entry.name)["key"] == entry.name  # rebuilt, intact


def test_info_serves_what_was_verified(private_cache, tmp_path):
    """info() never reads info.json again: a change after get() is not served (the next get()
    finds it and recomputes)."""
    from bake.pipeline.graph import Cache

    c = Cache(tmp_path / "p")

    def fill(folder):
        (folder / "data.npz").write_bytes(b"x")
        return {"meta": {"bases": {"sh2": {"irradiance": [[1.0, 2.0, 3.0]]}}}}

    entry = c.put("ab" * 32, fill)
    assert c.info("ab" * 32)["meta"]["bases"]["sh2"]["irradiance"] == [[1.0, 2.0, 3.0]]
    assert Cache(tmp_path / "p").get("ab" * 32) == entry
    _edit_coefficient(entry / "info.json")
    assert c.info("ab" * 32)["meta"]["bases"]["sh2"]["irradiance"] == [[1.0, 2.0, 3.0]]  # the verified copy
    assert c.get("ab" * 32) is None and not entry.exists()  # moved aside
    fresh = Cache(tmp_path / "p")
    with pytest.raises(Exception, match="missing or damaged"):
        fresh.info("ab" * 32)


# ------------------------------------------------------------------------------ procedural
SPEC = "procedural:sky:size=16"


def _edit_npy_header(path):
    data = path.read_bytes()
    path.write_bytes(data.replace(b"(1, 8, 16, 3)", b"(1, 16, 8, 3)", 1))


def _legacy(path):
    """A plain .npy of the same rendering, as bake wrote before renderings carried a checksum."""
    data = path.read_bytes()
    path.write_bytes(data[: -procedural._TRAILER_BYTES])


def _foreign_rendering(path):
    other = procedural._cache_file("procedural:sky:size=16,elevation=60", 16)
    procedural.make("procedural:sky:size=16,elevation=60")
    shutil.copyfile(other, path)


PROCEDURAL_DAMAGE = {
    "truncated": truncate, "byte flip (data)": lambda p: flip(p, 0.6), "byte flip (header)": lambda p: flip(p, 0.02),
    "byte flip (checksum)": lambda p: flip(p, 0.999), "edited header": _edit_npy_header, "foreign": _foreign_rendering,
    "empty": empty, "no checksum": _legacy,
}


@pytest.mark.parametrize("damage", list(PROCEDURAL_DAMAGE))
def test_damaged_procedural_rendering_is_rendered_again(damage, private_cache, monkeypatch, capsys):
    monkeypatch.setenv("BAKE_PROCEDURAL_CACHE", "0")
    reference = procedural.make(SPEC).data.tobytes()
    _, ref_info, _ = _cli(capsys, "info", SPEC, "--json")
    monkeypatch.delenv("BAKE_PROCEDURAL_CACHE")
    assert procedural.make(SPEC).data.tobytes() == reference
    path = procedural._cache_file(SPEC, 16)
    assert path.is_file()
    calls = []
    real = procedural.GENERATORS["sky"]
    monkeypatch.setitem(procedural.GENERATORS, "sky", lambda *a: calls.append(a[2]) or real(*a))
    assert procedural.make(SPEC).data.tobytes() == reference and not calls  # served from the cache
    PROCEDURAL_DAMAGE[damage](path)
    code, out, err = _cli(capsys, "info", SPEC, "--json")
    assert code == 0 and err == "" and out == ref_info
    assert calls.count(SPEC) == 1, "rendered again"
    assert procedural.make(SPEC).data.tobytes() == reference and calls.count(SPEC) == 1  # and kept, intact


# ------------------------------------------------------------------------------ plans
def _edit_plan_header(path):
    data = path.read_bytes()
    line, rest = data.split(b"\n", 1)
    head = json.loads(line)
    head["arrays"][0][2][0] += 1  # one more row than the arrays hold
    path.write_bytes(json.dumps(head).encode() + b"\n" + rest)


def _foreign_plan(path):
    plan_store.keep(("a foreign table",), {"x": np.arange(1 << 17, dtype=np.float32)})
    shutil.copyfile(plan_store.path_for(("a foreign table",)), path)


PLAN_DAMAGE = {
    "truncated": truncate, "byte flip (arrays)": lambda p: flip(p, 0.5), "byte flip (header)": lambda p: flip(p, 0.001),
    "byte flip (checksum)": lambda p: flip(p, 0.9999), "edited header": _edit_plan_header, "foreign": _foreign_plan,
    "empty": empty,
}
CONVERT = ["convert", "procedural:sky:size=64", None, "--to", "cube", "--size", "128"]  # 98304 texels: plans kept


@pytest.mark.parametrize("damage", list(PLAN_DAMAGE))
def test_damaged_plan_is_computed_again(damage, private_cache, tmp_path, capsys):
    from bake.resample import clear_plans

    clear_plans()  # each run reads the store as a new process would (not this process's memory)
    argv = [str(tmp_path / "ref.exr") if a is None else a for a in CONVERT]
    code, _, err = _cli(capsys, *argv)
    assert code == 0, err
    reference = (tmp_path / "ref.exr").read_bytes()
    tables = sorted((private_cache / "plans").glob("*.tables"))
    assert tables, "the conversion keeps its plan"
    for t in tables:
        PLAN_DAMAGE[damage](t)
    plan_store.wait()
    clear_plans()
    argv = [str(tmp_path / "again.exr") if a is None else a for a in CONVERT]
    code, _, err = _cli(capsys, *argv)
    assert code == 0 and "Traceback" not in err and "error" not in err, err
    assert (tmp_path / "again.exr").read_bytes() == reference
    plan_store.wait()
    for t in tables:  # computed again and kept whole
        assert _key_of(t) is not None and plan_store.load(*_key_of(t)) is not None, t.name
    clear_plans()


def _key_of(path):
    """(key, expect) of a table file, read from its own header (None if it is not one of bake's)."""
    try:
        head = json.loads(path.read_bytes().split(b"\n", 1)[0])
        key = eval(head["key"], {"__builtins__": {}})  # noqa: S307 - repr() of a tuple of plain values
    except Exception:  # noqa: BLE001
        return None
    if plan_store.path_for(key) != path:
        return None
    return key, {name: (dtype, tuple(shape)) for name, dtype, shape in head["arrays"]}


def test_plan_store_refuses_each_damage_directly(private_cache):
    key, arrays = ("test", 1), {"a": np.arange(1 << 16, dtype=np.int32), "b": np.ones((7, 3), np.float64)}
    expect = {n: (a.dtype, a.shape) for n, a in arrays.items()}
    for name, damage in PLAN_DAMAGE.items():
        plan_store.keep(key, arrays)
        got = plan_store.load(key, expect)
        assert got is not None and all(np.array_equal(got[n], arrays[n]) for n in arrays)
        damage(plan_store.path_for(key))
        assert plan_store.load(key, expect) is None, name
        assert plan_store.fetch(key, 1 << 16, expect, lambda: arrays) is arrays, name
        plan_store.wait()


# ------------------------------------------------------------------------------ kernels
def _real_kernel_cache():
    return Path(runtime.warp().config.kernel_cache_dir)


def _module_folders(root):
    """The module folders of a kernel cache, without warp's build folders of a compile under way
    (another test process may be compiling into the real cache: they vanish when it renames them)."""
    return sorted(p for p in root.iterdir() if p.is_dir() and p.name.startswith("wp_")
                  and not runtime._BUILD_FOLDER.search(p.name))


@pytest.fixture
def kernel_copy(tmp_path, monkeypatch):
    """A copy of (up to 6 of) the real kernel cache's module folders, checked once: every folder
    is taken on first sight and recorded."""
    real = _module_folders(_real_kernel_cache())
    if len(real) < 2:
        pytest.skip("the real kernel cache holds fewer than two modules")
    root = tmp_path / "warp" / "1.x"
    root.mkdir(parents=True)
    for p in sorted(real, key=lambda p: sum(f.stat().st_size for f in p.iterdir()))[:6]:
        shutil.copytree(p, root / p.name)
    monkeypatch.setattr(runtime, "RACY_SECONDS", 0.0)  # the copies are seconds old: trust their stat now
    saved = dict(runtime._kernels)  # this process's record of the real cache, restored after
    first = runtime.check_kernel_cache(root)
    assert first["removed"] == [] and first["folders"] == len(_module_folders(root))
    yield root
    runtime._kernels.update(saved)


def _object(folder):
    return next(f for f in folder.iterdir() if f.suffix == ".o")


def _meta(folder):
    return next(f for f in folder.iterdir() if f.suffix == ".meta")


def _edit_meta(path):
    doc = json.loads(path.read_text())
    k = sorted(doc)[0]
    doc[k] = doc[k] + 1 if isinstance(doc[k], (int, float)) else 1
    path.write_text(json.dumps(doc))


KERNEL_DAMAGE = {
    "truncated object": lambda f, o: truncate(_object(f)),
    "byte flip in the object": lambda f, o: flip(_object(f), 0.3),
    "edited .meta": lambda f, o: _edit_meta(_meta(f)),
    "foreign object": lambda f, o: shutil.copyfile(_object(o), _object(f)),
    "empty object": lambda f, o: empty(_object(f)),
    "empty .meta": lambda f, o: empty(_meta(f)),
    "object removed": lambda f, o: _object(f).unlink(),
    "foreign file added": lambda f, o: (f / "stray.o").write_bytes(b"not an object"),
}


@pytest.mark.parametrize("damage", list(KERNEL_DAMAGE))
def test_kernel_cache_check_removes_a_damaged_module(damage, kernel_copy):
    folders = _module_folders(kernel_copy)
    victim, other = folders[0], folders[1]
    KERNEL_DAMAGE[damage](victim, other)
    report = runtime.check_kernel_cache(kernel_copy)
    assert report["removed"] == [victim.name] and not victim.exists()
    assert [p.name for p in _module_folders(kernel_copy)] == [p.name for p in folders[1:]]
    manifest = json.loads((kernel_copy / runtime.KERNEL_MANIFEST).read_text())["modules"]
    assert victim.name not in manifest and set(manifest) == {p.name for p in folders[1:]}
    assert runtime.check_kernel_cache(kernel_copy)["removed"] == []


def test_kernel_cache_check_is_cheap_when_nothing_changed(kernel_copy):
    runtime.check_kernel_cache(kernel_copy)  # records the stat of every file
    report = runtime.check_kernel_cache(kernel_copy)
    assert report["hashed"] == 0 and report["removed"] == []
    print(f"kernel cache check: {report['folders']} module folders in {report['ms']:.2f} ms")


def test_kernel_cache_first_sight_and_what_is_never_touched(kernel_copy):
    folders = _module_folders(kernel_copy)
    (kernel_copy / runtime.KERNEL_MANIFEST).write_text("{ damaged")  # every folder is unknown again
    truncate(_object(folders[0]))  # caught on first sight (its section headers lie past its end)
    empty(_meta(folders[1]))  # caught on first sight (not a JSON object)
    building = kernel_copy / (folders[2].name + "_p123_t456")  # a compile under way in another process
    building.mkdir()
    (building / "half.o").write_bytes(b"\x7fELF")
    report = runtime.check_kernel_cache(kernel_copy)
    assert sorted(report["removed"]) == sorted([folders[0].name, folders[1].name])
    assert building.is_dir() and (building / "half.o").exists()
    assert all(p.is_dir() for p in folders[2:])


def test_a_folder_rebuilt_by_another_process_is_kept(kernel_copy):
    """Process A read the manifest; process B then found a folder damaged, removed it (dropping
    its record), compiled it again: A must judge it by the record on disk now, not remove it."""
    folders = _module_folders(kernel_copy)
    victim = folders[0]
    stale = runtime._read_manifest(str(kernel_copy))
    flip(_object(victim), 0.3)  # B's rebuild: other bytes than A's record ...
    manifest = kernel_copy / runtime.KERNEL_MANIFEST
    doc = json.loads(manifest.read_text())
    del doc["modules"][victim.name]  # ... and B dropped the old record
    manifest.write_text(json.dumps(doc))
    real_read = runtime._read_manifest
    reads = []

    def read(root):  # A's first read is the stale one
        reads.append(root)
        return stale if len(reads) == 1 else real_read(root)

    runtime._read_manifest = read
    try:
        report = runtime.check_kernel_cache(kernel_copy)
    finally:
        runtime._read_manifest = real_read
    assert report["removed"] == [] and victim.is_dir()


CHILD = textwrap.dedent("""
    import json, sys
    from bake import cli, runtime
    try:
        cli.main(sys.argv[2:])
        code = 0
    except SystemExit as exc:
        code = exc.code or 0
    with open(sys.argv[1], "w") as f:
        json.dump({"code": code, "loaded": runtime.loaded_kernel_files(), "check": runtime.kernel_check}, f)
""")


def _child(tmp_path, cache, out):
    # through warp's loader (BAKE_NATIVE=off): what is tested is warp's trust in its cache and bake's
    # check of it; a native launch reads no .meta and checks the object's sha256 itself
    # (tests/test_native.py)
    env = {**os.environ, "BAKE_CACHE_DIR": str(cache), "BAKE_PROCEDURAL_CACHE": "0", "BAKE_PLAN_CACHE": "0",
           "BAKE_NATIVE": "off"}
    report = tmp_path / "child.json"
    proc = subprocess.run([sys.executable, "-c", CHILD, str(report), "convert", "procedural:sky:size=32", str(out),
                           "--to", "cube", "--size", "8"], env=env, cwd=ROOT, capture_output=True, text=True,
                          timeout=300)
    doc = json.loads(report.read_text()) if report.exists() else {"code": proc.returncode}
    return proc, doc


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["byte flip in the object", "truncated .meta"])
def test_damaged_kernel_is_compiled_again_end_to_end(damage, tmp_path):
    """Without the check, warp crashed (SIGSEGV, exit 139) on a flipped object byte and raised
    (exit 70) on a truncated .meta; with it the module is compiled again and the output is the
    same. The smallest module the command loads is damaged, to keep the recompile short."""
    real = _real_kernel_cache()
    cache = tmp_path / "cache"
    shutil.copytree(real, cache / "warp" / real.name, ignore=shutil.ignore_patterns("*_p*_t*", ".damaged-*"))
    proc, first = _child(tmp_path, cache, tmp_path / "ref.exr")
    assert proc.returncode == 0 and first["code"] == 0, proc.stderr
    reference = (tmp_path / "ref.exr").read_bytes()
    loaded = [Path(p) for p in first["loaded"]]
    assert loaded and all(str(p).startswith(str(cache)) for p in loaded)
    victim = min(loaded, key=lambda p: p.stat().st_size)
    if damage == "byte flip in the object":
        flip(victim, 0.3)
    else:
        truncate(_meta(victim.parent))
    proc, again = _child(tmp_path, cache, tmp_path / "again.exr")
    assert proc.returncode == 0 and again["code"] == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert victim.parent.name in again["check"]["removed"]
    assert (tmp_path / "again.exr").read_bytes() == reference
    assert victim.exists()  # compiled again, and recorded
    manifest = json.loads((victim.parent.parent / runtime.KERNEL_MANIFEST).read_text())["modules"]
    assert victim.name in manifest[victim.parent.name]
