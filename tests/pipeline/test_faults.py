"""Faults: kill -9 and SIGTERM at seeded random points of `bake run`, `bake batch` and `bake report`,
then a rerun that must be byte-identical to an uninterrupted run, with no bake temporary left
anywhere under the output and cache folders; the temporaries' naming and sweeping (bake/fileio.py);
file sets written atomically; hidden files never read as inputs.

Each test has a private BAKE_CACHE_DIR whose warp/ is a link to the kernel cache of this
environment (bake.runtime.cache_dir() / "warp"), so nothing is compiled twice. Kill points are
fractions of the uninterrupted run's measured duration drawn from random.Random(SEED) (so a
failure names its point and repeats), plus points triggered by what appears on disk (the first
cache entry, the first output temporary).
"""

import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bake import fileio

pytestmark = pytest.mark.slow  # end to end, several seconds each: `make test-fast` leaves it out

ROOT = Path(__file__).resolve().parents[2]
BAKE = [sys.executable, "-m", "bake"]
SEED = 13
KILLS = {"SIGKILL": signal.SIGKILL, "SIGTERM": signal.SIGTERM}


# ------------------------------------------------------------------------------ helpers
@pytest.fixture
def env(tmp_path):
    """Environment for bake subprocesses: a private cache sharing this machine's warp kernels."""
    from bake.runtime import cache_dir

    shared = cache_dir() / "warp"
    shared.mkdir(parents=True, exist_ok=True)
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "warp").symlink_to(shared, target_is_directory=True)
    e = {**os.environ, "BAKE_CACHE_DIR": str(cache)}
    e.pop("BAKE_THREADS", None)
    return e


def small_default(folder):
    """configs/default.toml with every size reduced (same products, seconds instead of minutes)."""
    text = (ROOT / "configs" / "default.toml").read_text()
    text = text.replace("procedural:sky:size=128", "procedural:sky:size=32")
    text = text.replace("size = 64 ", "size = 16 ").replace("lut_size = 32", "lut_size = 16")
    assert "size=32" in text and "size = 16 " in text and "lut_size = 16" in text
    p = folder / "default.toml"
    p.write_text(text)
    return p


def temporaries(*roots):
    """Every bake temporary under `roots` (the warp link is not followed): files and folders named
    as bake.fileio names them (this version's and older ones), and anything in the product
    cache's tmp/ (entries being built)."""
    found = []
    for root in roots:
        for folder, dirs, files in os.walk(root):
            for name in dirs + files:
                p = Path(folder) / name
                if fileio.is_temporary(name) or (name.startswith(".") and ".part" in name) or p.parent.name == "tmp":
                    found.append(p)
    return sorted(found)


def source_digest():
    """sha256 of bake's own source files: keys (and so manifests) change when they do, so a test
    comparing with a reference it made earlier says so when they changed under it."""
    import importlib.util

    import bake

    h = hashlib.sha256()
    kernels = importlib.util.find_spec("bake.kernels").submodule_search_locations
    for folder in sorted({Path(bake.__file__).parent, *map(Path, kernels)}):
        for p in sorted(folder.rglob("*.py")):
            h.update(p.read_bytes())
    return h.hexdigest()


def same_as(got, expect, point, digest):
    changed = source_digest() != digest
    assert got == expect, point + (" (bake's sources changed during the test: rerun it)" if changed else "")


def snapshot(root, skip=("bake-run.json", "batch-report.json")):
    """relative path -> sha256 of every file under `root` (timing files skipped)."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(Path(root).rglob("*")) if p.is_file() and p.name not in skip}


def start(args, env, **kw):
    return subprocess.Popen([*BAKE, *map(str, args)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, **kw)


def run_ok(args, env, timeout=240):
    t0 = time.perf_counter()
    out = subprocess.run([*BAKE, *map(str, args)], env=env, capture_output=True, text=True, timeout=timeout)
    assert out.returncode == 0, out.stderr
    return time.perf_counter() - t0


# A signal reaches bake's handler only between Python bytecodes: a cold warp kernel compile (one C++
# call; the tests run on an empty cache) can hold it off for tens of seconds on two busy cores
# (a .ci/run on two xdist workers took over 60 s once). The tests check what a kill leaves and
# what a rerun makes, not how fast a process dies, so the wait is generous.
KILL_WAIT = 300


def wait_group_gone(proc, timeout=KILL_WAIT):
    """Wait for `proc` and every process of its session (batch workers) to end; its stderr."""
    _, err = proc.communicate(timeout=timeout)
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            return err
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    raise AssertionError(f"processes of {proc.args} still running {timeout} s after it was killed")


def kill_at(proc, sig, delay=None, when=None, group=False, poll=0.0005, limit=120):
    """Send `sig` to `proc` (its whole process group with `group`) after `delay` seconds, or as soon
    as `when()` is true (or it ends by itself). Returns a description of the point, for messages."""
    t0 = time.perf_counter()
    if delay is not None:
        try:
            proc.wait(timeout=delay)
        except subprocess.TimeoutExpired:
            pass
    else:
        while proc.poll() is None and not when() and time.perf_counter() - t0 < limit:
            time.sleep(poll)
    ended = proc.poll() is not None
    if not ended:
        (os.killpg if group else os.kill)(proc.pid, sig)
    return f"{signal.Signals(sig).name} at {time.perf_counter() - t0:.3f} s" + (" (had already ended)" if ended else "")


def check_killed(proc, sig, point, handled=False):
    """The killed process (and its workers) ended as `sig` should end it: -9 for SIGKILL; 143 for
    SIGTERM once bake has started (-15 before its handler is installed, unless `handled`)."""
    err = wait_group_gone(proc)
    rc = proc.returncode
    if "had already ended" in point:
        assert rc == 0, f"{point}: {err}"
        return
    if sig == signal.SIGKILL:
        assert rc == -signal.SIGKILL, f"{point}: exit {rc}"
    else:
        ok = (143,) if handled else (143, -signal.SIGTERM)
        assert rc in ok, f"{point}: exit {rc}, expected {' or '.join(map(str, ok))}: {err}"
    assert "Traceback" not in err, f"{point}: {err}"


def any_in(folder, pred):
    def check():
        try:
            return any(pred(e.name) for e in os.scandir(folder))
        except FileNotFoundError:
            return False
    return check


def cache_entry_built(cache):
    products = cache / "products"

    def check():
        try:
            return any(d.name != "tmp" for d in os.scandir(products))
        except FileNotFoundError:
            return False
    return check


# ------------------------------------------------------------------------------ fileio units
def _dead_pid():
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid  # reaped: no such process (unless reused within microseconds)


def test_temporary_names_are_recognised_and_keep_the_extension(tmp_path):
    name = fileio.temp_name(tmp_path / "specular.mip3.exr")
    m = fileio.TEMP_RE.match(name)
    assert m and m["pid"] == str(os.getpid()) and name.endswith(".part.exr") and name.startswith(".specular.mip3.")
    assert fileio.is_temporary(name) and fileio.is_temporary(".a.x1y2z3_4.part.exr")  # this and older versions
    for other in ("specular.exr", ".hidden.exr", ".a.part", "a.bk1-2-0123abcd-abcdefgh.part.exr"):
        assert not fileio.is_temporary(other), other
    long = fileio.temp_name(tmp_path / ("x" * 250 + ".exr"))
    assert len(long) < 200  # a name near the 255-byte limit still gets a temporary


def test_sweep_removes_only_temporaries_whose_writer_is_gone(tmp_path):
    pid, start, host = fileio._identity()
    dead = _dead_pid()
    old = time.time() - fileio.STALE_SECONDS - 60
    names = {
        f".a.bk{dead}-{start}-{host}-aaaaaaaa.part.exr": True,  # writer gone
        f".b.bk{os.getppid()}-1-{host}-bbbbbbbb.part.exr": True,  # pid reused: another start time
        f".c.bk{pid}-{start}-{host}-cccccccc.part.exr": False,  # this process: a write in progress
        f".d.bk{os.getppid()}-{fileio._start_time(os.getppid())}-{host}-dddddddd.part.json": False,  # live writer
        f".e.bk{dead}-{start}-ffffffff-eeeeeeee.part.exr": False,  # other host or boot, young
        f".f.bk{dead}-{start}-ffffffff-ffffffff.part.exr": "old",  # other host or boot, an hour old
        ".g.x1y2z3_4.part.exr": "old",  # an older bake's mkstemp name, an hour old
        ".h.x1y2z3_4.part.exr": False,  # ... young
        ".hidden.exr": "old-kept", "out.exr": "old-kept",  # not bake's: never touched
    }
    for n, how in names.items():
        (tmp_path / n).write_bytes(b"x")
        if isinstance(how, str):
            os.utime(tmp_path / n, (old, old))
    d = tmp_path / f"key.bk{dead}-{start}-{host}-gggggggg.tmpdir"
    (d / "files").mkdir(parents=True)
    removed = fileio.sweep(tmp_path)
    expect = {n for n, how in names.items() if how is True or how == "old"} | {d.name}
    assert set(removed) == expect
    assert {p.name for p in tmp_path.iterdir()} == set(names) - expect
    assert fileio.sweep(tmp_path) == []  # once per folder and process


def test_atomic_set_failure_leaves_old_files_and_no_temporary(tmp_path):
    (tmp_path / "a.bin").write_bytes(b"old a")
    (tmp_path / "index.json").write_text("old index")
    with pytest.raises(RuntimeError):
        with fileio.atomic_set() as files:
            files.write_bytes(tmp_path / "a.bin", b"new a")
            files.write_bytes(tmp_path / "b.bin", b"new b")
            files.discard_first(tmp_path / "index.json")
            raise RuntimeError("the third file cannot be made")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.bin", "index.json"]
    assert (tmp_path / "a.bin").read_bytes() == b"old a" and (tmp_path / "index.json").read_text() == "old index"
    with fileio.atomic_set() as files:
        files.write_bytes(tmp_path / "a.bin", b"new a")
        files.write_bytes(tmp_path / "b.bin", b"new b")
        files.discard_first(tmp_path / "index.json")
        files.write_text(tmp_path / "index.json", "new index")
    assert [(p.name, p.read_bytes()) for p in sorted(tmp_path.iterdir())] == [
        ("a.bin", b"new a"), ("b.bin", b"new b"), ("index.json", b"new index")]
    from bake.errors import BakeError

    with pytest.raises(BakeError, match="written twice"):
        with fileio.atomic_set() as files:
            files.write_bytes(tmp_path / "c.bin", b"1")
            files.write_bytes(tmp_path / "." / "c.bin", b"2")
    assert not (tmp_path / "c.bin").exists() and not temporaries(tmp_path)


def test_a_failed_output_set_keeps_the_old_outputs_and_manifest(tmp_path, monkeypatch):
    """manifest.materialize writes outputs + manifest as one set: a failure on the last copy leaves
    every old output and the old manifest in place, and no temporary."""
    from bake.pipeline import config as C
    from bake.pipeline import scheduler

    cfg = small_default(tmp_path)
    out = tmp_path / "out"
    c1 = C.load(cfg, output_dir=out)
    scheduler.run(c1, cache=tmp_path / "pc")
    before = snapshot(out)
    text = cfg.read_text().replace('quality = "draft"', 'quality = "production"')
    cfg.write_text(text)
    calls = []
    real = fileio.FileSet.write_bytes

    def failing(self, target, data):
        calls.append(Path(target).name)
        if Path(target).name == "manifest.json":
            raise OSError(28, "No space left on device", str(target))
        return real(self, target, data)

    monkeypatch.setattr(fileio.FileSet, "write_bytes", failing)
    with pytest.raises(OSError):
        scheduler.run(C.load(cfg, output_dir=out), cache=tmp_path / "pc")
    assert len(calls) >= 2, calls  # new outputs were written (as temporaries) before the failure
    assert snapshot(out) == before
    assert not temporaries(out)


def test_stale_temporaries_are_swept_from_output_and_cache_folders(tmp_path, env):
    """Temporaries a kill -9 left (their writer gone) in the output folder, the product cache's
    tmp/ and the plan / procedural caches are removed by the next run; a live writer's are kept."""
    cfg = small_default(tmp_path)
    out, cache = tmp_path / "out", Path(env["BAKE_CACHE_DIR"])
    run_ok(["run", cfg, "--out", out, "-q"], env)
    _, start, host = fileio._identity()
    dead = _dead_pid()
    planted = []
    for folder in (out, cache / "plans", cache / "procedural", cache / "products" / "tmp"):
        folder.mkdir(parents=True, exist_ok=True)
        p = folder / f".specular_ggx.bk{dead}-{start}-{host}-zzzzzzzz.part.exr"
        p.write_bytes(b"partial")
        planted.append(p)
    d = cache / "products" / "tmp" / f"0123456789ab.bk{dead}-{start}-{host}-yyyyyyyy.tmpdir"
    (d / "files").mkdir(parents=True)
    live = out / f".x.bk{os.getpid()}-{start}-{host}-wwwwwwww.part.exr"
    live.write_bytes(b"being written")
    run_ok(["run", cfg, "--out", out, "-q"], env)
    assert temporaries(out, cache) == [live]


def test_hidden_files_are_not_faces(tmp_path):
    """A face folder with hidden files (a temporary of an interrupted write, macOS `._` files) reads
    the same as without them; two files for one face are refused."""
    import numpy as np

    from bake import ingest
    from bake.errors import InputError
    from bake.writers.image import write_image

    faces = tmp_path / "faces"
    faces.mkdir()
    rng = np.random.default_rng(SEED)
    for name in ("px", "nx", "py", "ny", "pz", "nz"):
        write_image(str(faces / f"{name}.exr"), rng.uniform(0.1, 2.0, (4, 4, 3)).astype(np.float32), dtype="float")
    clean = ingest.load(str(faces))
    (faces / f".px.bk{_dead_pid()}-1-0123abcd-abcdefgh.part.exr").write_bytes(b"\x76\x2f\x31\x01 cut")
    (faces / "._px.exr").write_bytes(b"\0\5\26\7")
    (faces / ".nz.exr").write_bytes(b"junk")
    again = ingest.load(str(faces))
    assert (again.data == clean.data).all()
    (faces / "px.hdr").write_bytes(b"#?RADIANCE\n")
    with pytest.raises(InputError, match="two files for face px"):
        ingest.load(str(faces))


# ------------------------------------------------------------------------------ bake convert
def test_sigterm_during_convert_leaves_no_output_and_no_temporary(tmp_path, env):
    out = tmp_path / "big.exr"
    proc = start(["convert", "procedural:sky:size=256", out, "--to", "latlong", "--size", "2048"], env)
    point = kill_at(proc, signal.SIGTERM, when=any_in(tmp_path, fileio.is_temporary), poll=0.0002)
    proc.communicate(timeout=120)
    assert "had already ended" not in point, "the write was never seen: make the output larger"
    assert proc.returncode == 143, f"{point}: exit {proc.returncode}: {proc.stderr}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache"], point
    assert not temporaries(tmp_path / "cache")


# ------------------------------------------------------------------------------ bake run
@pytest.mark.slow
def test_run_killed_at_random_points_then_rerun_is_identical(tmp_path, env):
    cfg = small_default(tmp_path)
    ref, ref_cache = tmp_path / "ref", tmp_path / "ref-cache"
    ref_env = {**env, "BAKE_CACHE_DIR": str(ref_cache)}
    ref_cache.mkdir()
    (ref_cache / "warp").symlink_to(Path(env["BAKE_CACHE_DIR"]) / "warp")
    digest = source_digest()
    t_ref = run_ok(["run", cfg, "--out", ref, "-q"], ref_env)
    expect = snapshot(ref)
    assert {"manifest.json", "specular_ggx.exr", "irradiance.json", "dfg.exr"} <= set(expect)
    rng = random.Random(SEED)
    points = [("SIGKILL", {"delay": rng.uniform(0.3, 1.0) * t_ref}), ("SIGTERM", {"delay": rng.uniform(0.3, 1.0) * t_ref}),
              ("SIGKILL", {"when": "entry"}), ("SIGTERM", {"when": "output"})]
    for i, (sig_name, how) in enumerate(points):
        cache = tmp_path / f"cache{i}"
        cache.mkdir()
        (cache / "warp").symlink_to(Path(env["BAKE_CACHE_DIR"]) / "warp")
        e = {**env, "BAKE_CACHE_DIR": str(cache)}
        out = tmp_path / f"out{i}"
        proc = start(["run", cfg, "--out", out, "-q"], e)
        when = {"entry": cache_entry_built(cache), "output": any_in(out, fileio.is_temporary)}.get(how.get("when"))
        point = kill_at(proc, KILLS[sig_name], delay=how.get("delay"), when=when)
        point = f"seed {SEED} point {i} ({how}): {point}"
        check_killed(proc, KILLS[sig_name], point, handled=how.get("when") == "output")
        print(point)
        if KILLS[sig_name] == signal.SIGTERM:
            assert not temporaries(out, cache), f"{point}: SIGTERM left temporaries"
        if out.exists() and (out / "manifest.json").exists():  # a manifest present always matches its files
            man = json.loads((out / "manifest.json").read_text())
            got = snapshot(out)
            assert all(got.get(r["path"]) == r["sha256"] for r in man["outputs"]), point
        run_ok(["run", cfg, "--out", out, "-q"], e)
        same_as(snapshot(out), expect, point, digest)
        assert not temporaries(out, cache), point


# ------------------------------------------------------------------------------ bake batch
BATCH_CONFIGS = {
    "dfg": '[bake]\nquality = "draft"\n[sources.sky]\ninput = "procedural:uniform:size=16"\n'
           '[products.dfg]\ntype = "dfg"\nsize = 16\nsamples = 48\noutput = "dfg.exr"\n',
    "irr": '[bake]\nquality = "draft"\n[sources.sky]\ninput = "procedural:sky:size=32"\n'
           '[products.irr]\ntype = "irradiance"\nsource = "sky"\nbases = ["sh2"]\noutput = "irr.json"\n',
}


@pytest.mark.slow
def test_batch_killed_at_random_points_then_rerun_is_identical(tmp_path, env):
    """kill -9 of `bake batch` (its workers must stop by themselves), SIGTERM of it alone (it stops
    its workers) and SIGTERM of its process group (CI's `timeout`), each at a seeded random point."""
    paths = [small_default(tmp_path)]
    for name, text in BATCH_CONFIGS.items():
        paths.append(tmp_path / f"{name}.toml")
        paths[-1].write_text(text)
    digest = source_digest()
    t_ref = run_ok(["batch", *paths, "--jobs", 2, "--out", tmp_path / "ref", "-q"], env)
    expect = snapshot(tmp_path / "ref")
    assert len(expect) >= 6, expect
    rng = random.Random(SEED + 1)
    points = [("SIGKILL", False), ("SIGTERM", False), ("SIGTERM", True)]
    for i, (sig_name, group) in enumerate(points):
        cache = tmp_path / f"cache{i}"
        cache.mkdir()
        (cache / "warp").symlink_to(Path(env["BAKE_CACHE_DIR"]) / "warp")
        e = {**env, "BAKE_CACHE_DIR": str(cache)}
        out = tmp_path / f"out{i}"
        args = ["batch", *paths, "--jobs", 2, "--out", out, "-q"]
        frac = rng.uniform(0.4, 0.9)
        proc = start(args, e)
        point = kill_at(proc, KILLS[sig_name], delay=frac * t_ref, group=group)
        point = f"seed {SEED + 1} point {i} ({sig_name}{' to the group' if group else ''} at {frac:.2f} of {t_ref:.1f} s): {point}"
        check_killed(proc, KILLS[sig_name], point)  # waits for the workers too: none may run on
        print(point)
        if KILLS[sig_name] == signal.SIGTERM:
            assert not temporaries(out, cache), f"{point}: SIGTERM left temporaries"
        run_ok(args, e)
        same_as(snapshot(out), expect, point, digest)
        assert not temporaries(out, cache), point


# ------------------------------------------------------------------------------ bake report
def _deterministic(report):
    """report.json without what depends on the clock or the machine (timings, and the Pareto
    flags and the machine facts that follow from them)."""
    if isinstance(report, dict):
        return {k: _deterministic(v) for k, v in report.items()
                if not any(w in k for w in ("seconds", "time", "machine", "pareto", "speed", "per_second"))}
    if isinstance(report, list):
        return [_deterministic(v) for v in report]
    return report


REPORT_ARGS = ["--size", "small", "--json-only", "--only", "specular", "--only", "dfg", "--only", "bc6h"]


@pytest.mark.slow
def test_report_killed_then_rerun_is_identical(tmp_path, env):
    """`bake report --size small --json-only` (three sections: a kernel sweep, a quadrature sweep and
    the encoder table; the whole report runs in tests/analysis/test_report.py): kill -9, then
    SIGTERM, at seeded random points into one folder, then a rerun; its report equals an
    uninterrupted one's (timing fields aside)."""
    digest = source_digest()
    t_ref = run_ok(["report", *REPORT_ARGS, tmp_path / "ref"], env, timeout=400)
    expect = _deterministic(json.loads((tmp_path / "ref" / "report.json").read_text()))
    rng = random.Random(SEED + 2)
    cache = Path(env["BAKE_CACHE_DIR"])
    out = tmp_path / "out"
    for sig_name in ("SIGKILL", "SIGTERM"):
        frac = rng.uniform(0.2, 0.7)
        proc = start(["report", *REPORT_ARGS, out], env)
        point = kill_at(proc, KILLS[sig_name], delay=frac * t_ref)
        point = f"seed {SEED + 2} {sig_name} at {frac:.2f} of {t_ref:.1f} s: {point}"
        check_killed(proc, KILLS[sig_name], point)
        print(point)
        if KILLS[sig_name] == signal.SIGTERM:
            assert not temporaries(out, cache), f"{point}: SIGTERM left temporaries"
        if (out / "report.json").exists():  # a file present is a whole one
            json.loads((out / "report.json").read_text())
    run_ok(["report", *REPORT_ARGS, out], env, timeout=400)
    same_as(_deterministic(json.loads((out / "report.json").read_text())), expect, f"seed {SEED + 2} rerun", digest)
    assert sorted(p.name for p in out.iterdir()) == ["report.json"]
    assert not temporaries(out, cache)
