"""`bake warmup`: the builds it runs are derived (every product, layout and choice), and a kernel
cache folder copied between machines is reused when the CPU kind matches and rebuilt, never an
error, when it does not (warp names CPU objects by a hash of the LLVM version, the target triple
and the host's ISA features; bake/cli/commands/warmup.py)."""

import functools
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def test_the_builds_cover_every_product_layout_and_choice():
    from bake import layouts
    from bake.cli.commands.warmup import jobs
    from bake.products import _fields, registry

    todo, skipped = jobs()
    for name, product in registry().items():
        if name in skipped:
            assert skipped[name], name  # a reason is given
            continue
        mine = [(p, src) for n, p, src in todo if n == name]
        want = set(layouts.names()) if product.reads_source else {None}
        assert {src for _, src in mine} == want, name
        for f, m in _fields(product.Settings):
            for c in m["choices"] or ():
                assert any(p.get(f.name) == c for p, _ in mine), (name, f.name, c)
    assert set(registry()) - set(skipped), "nothing would be warmed up"


def _run(cache, argv, cwd):
    env = {**os.environ, "BAKE_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "bake", *argv], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=900)


def _objects(cache):
    return {p.relative_to(cache) for p in Path(cache).rglob("wp_*/*.o")}


@pytest.mark.slow
def test_a_copied_cache_is_reused_or_rebuilt(tmp_path):
    """A: cold run compiles. B = a copy of A (same machine kind): nothing compiled. C = a copy whose
    objects carry another target hash (what another CPU kind leaves): the run succeeds, its own
    objects are compiled beside the foreign ones, and the output bytes are the same."""
    argv = ["irradiance", "procedural:sky:size=16", "out.json", "--basis", "sh2"]  # one kernel module
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    for d in (a, b, c):
        (d / "work").mkdir(parents=True)
    r = _run(a, argv, a / "work")
    assert r.returncode == 0, r.stderr
    built = _objects(a)
    assert built and all(re.search(r"\.cpu[0-9a-f]{8}\.o$", str(p)) for p in built), built
    shutil.copytree(a / "warp", b / "warp")
    r = _run(b, argv, b / "work")
    assert r.returncode == 0, r.stderr
    assert _objects(b) == built  # loaded as is
    shutil.copytree(a / "warp", c / "warp")
    other = functools.partial(re.sub, r"\.cpu[0-9a-f]{8}\.o$", ".cpu0badc0de.o")
    for p in _objects(c):
        (c / p).rename(c / other(str(p)))
    for manifest in c.rglob("bake-kernels.json"):  # as bake recorded the folders on that machine
        doc = json.loads(manifest.read_text())
        doc["modules"] = {m: {other(f): v for f, v in rec.items()} for m, rec in doc["modules"].items()}
        manifest.write_text(json.dumps(doc))
    foreign = _objects(c)
    r = _run(c, argv, c / "work")
    assert r.returncode == 0 and "error" not in r.stderr, r.stderr
    assert _objects(c) >= foreign | built  # its own objects compiled, the foreign ones left alone
    assert (c / "work" / "out.json").read_bytes() == (a / "work" / "out.json").read_bytes()


def test_a_stamp_with_the_same_key_and_every_module_present_means_warm(tmp_path):
    from bake.cli.commands import warmup as W

    for m in ("wp_a_1", "wp_b_2"):
        (tmp_path / m).mkdir()
    (tmp_path / W.STAMP).write_text(json.dumps({"key": "k1", "modules": ["wp_a_1", "wp_b_2"]}))
    assert W._warm_already(str(tmp_path), "k1") == ["wp_a_1", "wp_b_2"]
    assert W._warm_already(str(tmp_path), "k2") is None  # other code, machine or build list
    (tmp_path / "wp_b_2").rmdir()  # a module removed (by bake's cache check, or by hand)
    assert W._warm_already(str(tmp_path), "k1") is None
    (tmp_path / W.STAMP).write_text("{not json")
    assert W._warm_already(str(tmp_path), "k1") is None


def test_the_stamp_key_changes_with_the_machine_and_the_builds(monkeypatch):
    from bake.cli.commands import warmup as W

    todo, skipped = W.jobs()
    k = W._stamp_key(todo, skipped)
    assert W._stamp_key(todo[:-1], skipped) != k
    monkeypatch.setattr(W, "_machine", lambda: "other-arch avx9")
    assert W._stamp_key(todo, skipped) != k


def test_the_scene_products_are_built_on_the_generated_scene_not_skipped(monkeypatch):
    """Every scene product of the registry (planner.scene_products) is in the build list: its
    defaults from every layout, each choice once, `scene` the placeholder the workers replace by
    the generated file (so the stamp key never holds a temporary path), work counts at their
    schema minimum."""
    from bake import layouts
    from bake.cli.commands import warmup as W
    from bake.pipeline.planner import scene_products
    from bake.products import _fields

    todo, skipped = W.jobs()
    scenes = scene_products()
    assert scenes and not set(scenes) & set(skipped), skipped
    for name, product in scenes.items():
        mine = [(p, src) for n, p, src in todo if n == name]
        assert all(p["scene"] == W.SCENE_FILE for p, _ in mine), name
        assert {src for p, src in mine if p == mine[0][0]} == set(layouts.names()), name  # the defaults everywhere
        assert len(mine) == len(layouts.names()) + len(W.variants(product)) - 1, name  # each choice once
        for f, m in _fields(product.Settings):
            if f.name in W.WORK_COUNTS and m["minimum"] is not None:
                assert all(p[f.name] == m["minimum"] for p, _ in mine), (name, f.name)
    key = W._stamp_key(todo, skipped)
    assert W._stamp_key(*W.jobs()) == key  # no temporary path, no time in it
    monkeypatch.setattr(W, "SCENE_DENSITY", W.SCENE_DENSITY * 2)
    assert W._stamp_key(todo, skipped) != key  # another scene: warmed again


def test_each_scene_product_builds_on_the_warmup_scene(tmp_path, monkeypatch):
    """The scene products' default builds, as a warmup worker runs them, on the scene written by
    write_scene: each succeeds (an error would leave its kernels to its first run)."""
    from bake.cli.commands import warmup as W
    from bake.pipeline.planner import scene_products

    monkeypatch.setenv("BAKE_THREADS", "1")
    path = W.write_scene(tmp_path)
    assert path.endswith(".glb") and os.path.getsize(path) > 0
    monkeypatch.setattr(W, "_scene_path", path)
    todo, _ = W.jobs()
    for name in scene_products():
        i, job = next((i, j) for i, j in enumerate(todo) if j[0] == name and j[2] == W.SCENE_LAYOUT)
        _, seconds, err, _ = W._build((i, job))
        assert err is None, (name, err)
