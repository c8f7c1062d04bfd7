"""The pipeline: configs, the scene planner, the cached product graph, batch runs.

Sizes are tiny (16-texel cubes, 16-texel tables, draft quality) so the whole file runs in well under a
minute; what is checked is the bookkeeping (which nodes run, which files change), not the pixels.
"""

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from bake.pipeline import config as C
from bake.pipeline import graph, scheduler
from bake.pipeline import planner
from bake.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
BAKE = [sys.executable, "-m", "bake"]


# ------------------------------------------------------------------------------ helpers
def tiny(**over):
    """An explicit config: specular + irradiance from one source, a DFG table, a glTF light."""
    d = {
        "bake": {"quality": "draft"},
        "sources": {"sky": {"input": "procedural:sky:size=32"}},
        "products": {
            "spec": {"type": "specular", "source": "sky", "size": 32, "min_size": 16, "output": "spec.exr"},
            "irr": {"type": "irradiance", "source": "sky", "bases": ["sh2"], "output": "irr.json"},
            "dfg": {"type": "dfg", "size": 16, "samples": 48, "kind": "multiscatter", "output": "dfg.exr"},
        },
        "outputs": {"light": {"target": "gltf", "specular": "spec", "irradiance": "irr", "path": "light.glb",
                              "overrange": "clamp"}},
    }
    for k, v in over.items():
        d[k] = v
    return d


def load(tmp_path, data, out="out"):
    return C.from_dict(data, tmp_path / "c.toml", output_dir=tmp_path / out)


def run(tmp_path, data, cache="cache", out="out", **kw):
    return scheduler.run(load(tmp_path, data, out), cache=tmp_path / cache, **kw)


def scene(materials, **extra):
    return {"size": 64, "lut_size": 16, "ltc_size": 8, "materials": materials, **extra}


def decisions(sc, sources=None):
    p = planner.plan(sc, sources or {"sky": {"input": "procedural:sky"}})
    return {d.name: d for d in p.decisions}, p


# ------------------------------------------------------------------------------ planner
def test_first_kept_mip_follows_the_smallest_roughness():
    # 64 -> 7 levels, linear mapping r(l) = l / 6: the sharpest level kept is the last with r <= r_min
    assert planner.first_kept_mip(64, 0.0) == 0
    assert planner.first_kept_mip(64, 0.25) == 1  # r(1) = 0.167 <= 0.25 < r(2) = 0.333
    assert planner.first_kept_mip(64, 0.5) == 3  # r(3) = 0.5 exactly
    assert planner.first_kept_mip(64, 1.0) == 5  # two levels are always kept to interpolate between


def test_plan_rough_metals_no_sheen_no_area_lights():
    d, p = decisions(scene([{"name": "metal", "roughness": [0.5, 1.0], "metal": True},
                            {"name": "plastic", "roughness": 0.6}]))
    assert d["specular_ggx"].needed and "metal, plastic" in d["specular_ggx"].reason
    assert p.products["specular_ggx"]["first_mip"] == 3 and "first mip kept: 3" in d["specular_ggx"].reason
    assert not d["specular_charlie"].needed and "no material has sheen" in d["specular_charlie"].reason
    assert d["irradiance"].needed and "(plastic)" in d["irradiance"].reason  # the metal has no diffuse lobe
    assert d["dfg"].needed and p.products["dfg"]["kind"] == "multiscatter" and "no cloth" in d["dfg"].reason
    assert not d["ltc"].needed and "no area lights" in d["ltc"].reason
    assert not d["background"].needed
    assert set(p.products) == {"specular_ggx", "irradiance", "dfg"} and not p.outputs


def test_plan_sheen_and_area_lights():
    d, p = decisions(scene([{"name": "silk", "roughness": [0.0, 0.3]},
                            {"name": "velvet", "roughness": 0.8, "sheen": True, "sheen_roughness": 0.5}],
                           lights={"area": ["rect", "disk"]}))
    assert d["specular_ggx"].needed and p.products["specular_ggx"]["first_mip"] == 0
    assert "needs mip 0" in d["specular_ggx"].reason
    assert d["specular_charlie"].needed and "velvet" in d["specular_charlie"].reason
    assert p.products["specular_charlie"]["lobe"] == "charlie" and p.products["specular_charlie"]["first_mip"] == 3
    assert p.products["dfg"]["kind"] == "all"
    assert d["ltc"].needed and "rect, disk" in d["ltc"].reason and p.products["ltc"]["size"] == 8


def test_plan_diffuse_only_is_irradiance_alone():
    d, p = decisions(scene([{"name": "clay", "diffuse_only": True}], lights={"area": ["rect"]}, targets=["exr", "gltf"]))
    assert set(p.products) == {"irradiance"} and not p.outputs
    assert "diffuse-only" in d["specular_ggx"].reason
    assert "no split-sum table" in d["dfg"].reason
    assert "identity LTC" in d["ltc"].reason
    assert not d["target_gltf"].needed and "irradiance is written alone" in d["target_gltf"].reason


def test_plan_engine_target_keeps_the_whole_chain():
    d, p = decisions(scene([{"name": "rough", "roughness": [0.7, 1.0], "metal": True}], targets=["gltf"]))
    s = p.products["specular_ggx"]
    assert s["first_mip"] == 0 and s["min_size"] == 16 and s["mapping"] == "linear" and "output" not in s
    assert "whole chain is kept" in d["specular_ggx"].reason
    # the metal needs no diffuse, but the glTF light carries SH
    assert d["irradiance"].needed and "target gltf carries irradiance SH" in d["irradiance"].reason
    assert p.outputs["target_gltf"] == {"target": "gltf", "specular": "specular_ggx", "path": "gltf.glb",
                                        "irradiance": "irradiance", "overrange": "error"}


def test_plan_two_targets_two_chains():
    d, p = decisions(scene([{"name": "m", "roughness": [0.4, 1.0]}], targets=["exr", "filament"]))
    assert p.products["specular_ggx"]["first_mip"] > 0 and p.products["specular_ggx"]["mapping"] == "linear"
    assert p.products["specular_ggx_filament"]["mapping"] == "filament"
    assert p.outputs["target_filament"]["specular"] == "specular_ggx_filament"


def test_plan_area_lights_without_environment():
    d, p = decisions(scene([{"name": "m", "roughness": 0.3}], lights={"environment": False, "area": ["sphere"]}))
    assert set(p.products) == {"ltc"}
    for name in ("specular_ggx", "specular_charlie", "irradiance", "dfg"):
        assert not d[name].needed and "no environment light" in d[name].reason, (name, d[name].reason)


def test_plan_command_prints_reasons(tmp_path):
    out = subprocess.run([*BAKE, "plan", str(ROOT / "configs" / "default.toml"), "--json"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    got = {r["name"]: r["needed"] for r in doc["decisions"]}
    assert got == {"specular_ggx": True, "irradiance": True, "dfg": True, "specular_charlie": False, "ltc": False,
                   "lightmap": False, "probes": False, "reflection_probes": False, "background": False}
    assert all(r["reason"] for r in doc["decisions"])


# ------------------------------------------------------------------------------ bad configs
BAD = [
    ("unknown key", lambda d: d["products"]["spec"].update(sizee=3), "products.spec.sizee: unknown key (did you mean 'size'?)"),
    ("top-level typo", lambda d: d.update(product={}), "product: unknown key (did you mean 'products'?)"),
    ("wrong type", lambda d: d["products"]["spec"].update(size="big"), 'products.spec.size: "big" is a str (expected an integer)'),
    ("bad enum", lambda d: d["products"]["spec"].update(lobe="phong"), 'products.spec.lobe: "phong" (expected one of: ggx, charlie, lambert)'),
    ("missing key", lambda d: d["products"]["spec"].pop("size"), "products.spec.size: missing (required)"),
    ("impossible size", lambda d: d["products"]["spec"].update(size=0), "products.spec.size: 0 is out of range (expected >= 1)"),
    ("non power of two", lambda d: d["products"]["spec"].update(size=24), "products.spec.size: 24 is not a power of two"),
    ("first mip", lambda d: d["products"]["spec"].update(first_mip=9), "products.spec.first_mip: 9 but the chain has"),
    ("unknown source", lambda d: d["products"]["irr"].update(source="hdr"), "products.irr.source: unknown source 'hdr'"),
    ("missing file", lambda d: d["sources"]["sky"].update(input="nope.hdr"), "sources.sky.input:"),
    ("bad extension", lambda d: d["products"]["dfg"].update(output="dfg.ktx"), "products.dfg.output: \"dfg.ktx\" has an extension"),
    ("mapping vs target", lambda d: d["products"]["spec"].update(mapping="unity"), "target gltf reads mips with mapping 'linear'"),
    ("dfg samples", lambda d: d["products"]["dfg"].update(samples=4), "products.dfg.samples: 4 is out of range"),
    ("same output twice", lambda d: d["products"]["dfg"].update(output="irr.json"), "output 'irr.json' is also written by"),
    ("scene and products", lambda d: d.update(scene={"materials": [{"name": "m"}]}), "not both"),
    ("scene without materials", lambda d: (d.pop("products"), d.pop("outputs"), d.update(scene={"size": 64})),
     "scene: no materials (expected scene.materials, or scene.gltf"),
    ("scene file missing", lambda d: (d.pop("products"), d.pop("outputs"), d.update(scene={"gltf": "nope.glb"})),
     "nope.glb"),
    ("scene table typo", lambda d: (d.pop("products"), d.pop("outputs"),
                                    d.update(scene={"materials": [{"name": "m"}], "lightmapp": {}})),
     "scene.lightmapp: unknown key"),
    ("nothing", lambda d: (d.pop("products"), d.pop("outputs")), "nothing to bake"),
]


@pytest.mark.parametrize("name,mutate,expected", BAD, ids=[b[0] for b in BAD])
def test_bad_config_one_clear_error(tmp_path, name, mutate, expected):
    d = tiny()
    mutate(d)
    with pytest.raises(ConfigError) as err:
        load(tmp_path, d)
    msg = str(err.value)
    assert expected in msg, f"{name}: {msg}"
    assert msg.startswith(str(tmp_path / "c.toml")), msg  # names the file
    assert msg.count("\n") == 0


def test_bad_toml_and_cli_exit_status(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[sources.sky]\ninput = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        C.load(bad)
    out = subprocess.run([*BAKE, "run", str(bad)], capture_output=True, text=True)
    assert out.returncode == 1 and out.stderr.startswith("error: ") and out.stderr.count("\n") == 1


def test_schema_command_is_the_file():
    out = subprocess.run([*BAKE, "schema"], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == json.loads((ROOT / "bake" / "pipeline" / "schema" / "config.schema.json").read_text())


def test_preset_configs_validate():
    for p in sorted((ROOT / "configs").glob("*.toml")):
        cfg = C.load(p)
        assert cfg.products, p


# ------------------------------------------------------------------------------ cache
def test_second_run_computes_nothing_and_a_setting_recomputes_its_dependents(tmp_path):
    d = tiny()
    r1 = run(tmp_path, d)
    every = {"spec", "irr", "dfg", "write:spec", "write:irr", "write:dfg", "light"}
    assert set(r1.computed) == every and r1.cached == []
    assert sorted(r1.written) == ["dfg.exr", "irr.json", "light.glb", "spec.exr"]
    mtime = (tmp_path / "out" / "spec.exr").stat().st_mtime_ns

    r2 = run(tmp_path, d)
    assert r2.computed == [] and set(r2.cached) == every and r2.loaded == []
    assert r2.written == [] and len(r2.unchanged) == 4
    assert (tmp_path / "out" / "spec.exr").stat().st_mtime_ns == mtime  # not rewritten: make stays incremental

    d["products"]["irr"]["bases"] = ["sh2", "sh3"]  # the SH order: irradiance and what reads it
    r3 = run(tmp_path, d)
    assert set(r3.computed) == {"irr", "write:irr", "light"}
    assert sorted(r3.written) == ["irr.json", "light.glb"]

    d["products"]["dfg"]["size"] = 8  # a table with no dependents but its file
    r4 = run(tmp_path, d)
    assert set(r4.computed) == {"dfg", "write:dfg"}

    r5 = run(tmp_path, d, force=True)
    assert set(r5.computed) == every and r5.written == []  # same bytes: files untouched

    dry = run(tmp_path, tiny(), dry_run=True)  # back to the first settings: all cached still
    assert dry.computed == [] and set(dry.plan.values()) == {"cached"}


def test_changed_input_file_invalidates_its_products(tmp_path):
    from bake import ingest
    from bake.writers.envmap import write_envmap

    src = tmp_path / "env.exr"
    write_envmap(str(src), ingest.load("procedural:sky:size=32"))
    d = tiny(sources={"env": {"input": "env.exr"}})  # relative to the config's folder
    for p in ("spec", "irr"):
        d["products"][p]["source"] = "env"
    r1 = run(tmp_path, d)
    assert "source:env" in r1.loaded
    assert run(tmp_path, d).computed == []
    write_envmap(str(src), ingest.load("procedural:uniform:size=32"))
    r3 = run(tmp_path, d)
    assert set(r3.computed) == {"spec", "irr", "write:spec", "write:irr", "light"}  # not the DFG table


def test_killed_inside_a_cache_write_leaves_nothing(tmp_path):
    d = tiny()
    cfg = load(tmp_path, d)
    with pytest.raises(KeyboardInterrupt):
        scheduler.run(cfg, cache=tmp_path / "cache", fail_after="write:spec")
    nodes = graph.build(cfg)
    cache = graph.Cache(tmp_path / "cache")
    assert cache.get(nodes["write:spec"].key) is None
    assert list((tmp_path / "cache" / "tmp").iterdir()) == []
    assert not (tmp_path / "out" / "spec.exr").exists()
    r = scheduler.run(cfg, cache=cache)  # the products done before the kill are reused
    assert "spec" in r.cached and "write:spec" in r.computed


def test_killed_inside_an_output_write_keeps_the_old_file(tmp_path, monkeypatch):
    import bake.fileio

    d = tiny()
    run(tmp_path, d)
    old = (tmp_path / "out" / "irr.json").read_bytes()
    d["products"]["irr"]["bases"] = ["sh3"]
    d["outputs"] = {}
    d["products"]["spec"]["output"] = "spec.exr"

    real_replace = os.replace
    out = str(tmp_path / "out")

    def boom(src, dst):  # the kill lands between writing an output's temp file and its rename
        if str(dst).startswith(out):
            raise KeyboardInterrupt("simulated kill inside an output write")
        return real_replace(src, dst)

    monkeypatch.setattr(bake.fileio.os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        run(tmp_path, d)
    monkeypatch.undo()
    assert (tmp_path / "out" / "irr.json").read_bytes() == old
    assert not [p for p in (tmp_path / "out").iterdir() if ".part" in p.name]
    r = run(tmp_path, d)
    assert r.computed == [] and r.written == ["irr.json"]  # cached; only the copy is redone


def test_damaged_cache_entry_is_rebuilt(tmp_path):
    d = tiny()
    cfg = load(tmp_path, d)
    scheduler.run(cfg, cache=tmp_path / "cache")
    key = graph.build(cfg)["dfg"].key
    npz = tmp_path / "cache" / key[:2] / key / "data.npz"
    npz.write_bytes(npz.read_bytes()[:100])  # truncated
    r = scheduler.run(cfg, cache=tmp_path / "cache")
    assert r.computed == ["dfg"]  # its write node is cached and its bytes unchanged


def test_concurrent_puts_of_one_entry_both_succeed(tmp_path):
    cache = graph.Cache(tmp_path / "cache")
    gate = threading.Barrier(4)

    def fill(folder):
        (folder / "data.bin").write_bytes(b"same bytes")
        gate.wait()  # every thread is inside its temp folder before any rename
        return {"node": "x"}

    errors = []

    def work():
        try:
            cache.put("ab" * 32, fill)
        except Exception as exc:  # pragma: no cover - the assertion below reports it
            errors.append(exc)

    threads = [threading.Thread(target=work) for _ in range(4)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    assert errors == [] and cache.get("ab" * 32) is not None
    assert list((tmp_path / "cache" / "tmp").iterdir()) == []


@pytest.mark.slow
def test_two_processes_share_a_cache(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text((ROOT / "configs" / "default.toml").read_text().replace("size = 64", "size = 16")
                   .replace("lut_size = 32", "lut_size = 8"))
    env = dict(os.environ)
    procs = [subprocess.Popen([*BAKE, "run", str(cfg), "--cache-dir", str(tmp_path / "cache"), "--out",
                               str(tmp_path / f"out{i}"), "-q"], env=env, stderr=subprocess.PIPE, text=True)
             for i in range(2)]
    for p in procs:
        assert p.wait(timeout=120) == 0, p.stderr.read()
    m0, m1 = ((tmp_path / f"out{i}" / "manifest.json").read_bytes() for i in range(2))
    assert m0 == m1
    assert list((tmp_path / "cache" / "tmp").iterdir()) == []


# ------------------------------------------------------------------------------ determinism
def test_manifest_and_outputs_byte_identical_across_runs_and_jobs(tmp_path):
    d = tiny()
    r1 = run(tmp_path, d, cache="c1", out="o1", jobs=1)
    r2 = run(tmp_path, d, cache="c2", out="o2", jobs=3)
    m1, m2 = (tmp_path / "o1" / "manifest.json").read_bytes(), (tmp_path / "o2" / "manifest.json").read_bytes()
    assert m1 == m2
    for f in ("spec.exr", "irr.json", "dfg.exr", "light.glb"):
        assert (tmp_path / "o1" / f).read_bytes() == (tmp_path / "o2" / f).read_bytes(), f
    man = json.loads(m1)
    rows = {r["path"]: r for r in man["outputs"]}
    assert rows["irr.json"]["error"]["values"]["sh2"] < 0.2  # SH2 of a sky: a few percent
    assert rows["spec.exr"]["settings"]["quality"] == "draft" and len(rows["spec.exr"]["sha256"]) == 64
    assert "seconds" not in m1.decode()  # timings live in bake-run.json
    report = json.loads((tmp_path / "o1" / "bake-run.json").read_text())
    assert report["timings"]["spec"]["status"] == "computed"
    assert r1.computed == r2.computed


# ------------------------------------------------------------------------------ batch
@pytest.mark.slow
def test_batch_keep_going_reports_failures(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text('[bake]\nquality = "draft"\n[sources.sky]\ninput = "procedural:uniform:size=16"\n'
                    '[products.dfg]\ntype = "dfg"\nsize = 8\nsamples = 48\noutput = "dfg.json"\n')
    bad = tmp_path / "bad.toml"
    bad.write_text('[sources.sky]\ninput = "procedural:sky"\n[products.x]\ntype = "dfg"\nsise = 8\n')
    out = subprocess.run([*BAKE, "batch", str(bad), str(good), "--keep-going", "--jobs", "2", "--out", str(tmp_path / "o"),
                          "--cache-dir", str(tmp_path / "cache"), "-q"], capture_output=True, text=True)
    assert out.returncode == 1
    assert "1 of 2 failed: bad (" in out.stderr and "products.x.sise: unknown key" in out.stderr
    rep = json.loads((tmp_path / "o" / "batch-report.json").read_text())
    assert [(r["item"], r["ok"]) for r in rep["items"]] == [("bad", False), ("good", True)]
    assert (tmp_path / "o" / "good" / "dfg.json").exists()


@pytest.mark.slow
def test_batch_over_a_folder_of_environments(tmp_path):
    from bake import ingest
    from bake.writers.envmap import write_envmap

    envs = tmp_path / "envs"
    envs.mkdir()
    for name in ("sky", "axes"):
        write_envmap(str(envs / f"{name}.exr"), ingest.load(f"procedural:{name}:size=16"))
    cfg = tmp_path / "one.toml"
    cfg.write_text('[bake]\nquality = "draft"\n[sources.env]\ninput = "procedural:sky"\n'
                   '[products.irr]\ntype = "irradiance"\nsource = "env"\noutput = "irr.json"\n')
    out = subprocess.run([*BAKE, "batch", "--envs", str(envs), "--config", str(cfg), "--jobs", "1", "--out",
                          str(tmp_path / "o"), "--cache-dir", str(tmp_path / "cache")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "axes" in out.stdout and "sky" in out.stdout and "2 ok, 0 failed" in out.stdout
    a = json.loads((tmp_path / "o" / "axes" / "irr.json").read_text())
    s = json.loads((tmp_path / "o" / "sky" / "irr.json").read_text())
    assert a["bases"]["sh2"]["radiance"] != s["bases"]["sh2"]["radiance"]


@pytest.mark.slow
def test_run_json_log_lines(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('[sources.sky]\ninput = "procedural:uniform:size=16"\n'
                   '[products.dfg]\ntype = "dfg"\nsize = 8\nsamples = 48\noutput = "dfg.h"\n')
    out = subprocess.run([*BAKE, "run", str(cfg), "--log-format", "json", "--out", str(tmp_path / "o"),
                          "--cache-dir", str(tmp_path / "cache")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    events = [json.loads(line) for line in out.stderr.splitlines()]
    assert [e["event"] for e in events] == ["start", "node", "node", "finish"]
    assert events[-1]["computed"] == ["dfg", "write:dfg"]
    quiet = subprocess.run([*BAKE, "run", str(cfg), "-q", "--out", str(tmp_path / "o"), "--cache-dir", str(tmp_path / "cache")],
                           capture_output=True, text=True)
    assert quiet.returncode == 0 and quiet.stderr == "" and quiet.stdout == ""


def test_ltc_missing_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "bake.products.ltc", None)  # import fails as if the file were absent
    d = tiny(products={"ltc": {"type": "ltc", "size": 8, "output": "ltc.json"}}, outputs={})
    with pytest.raises(ConfigError, match=r"products\.ltc: product .ltc. is not available in this build"):
        load(tmp_path, d)


def test_bad_procedural_source_fails_before_any_work(tmp_path):
    d = tiny()
    d["sources"]["sky"]["input"] = "procedural:sky:turbidity=3"
    with pytest.raises(ConfigError, match=r"sources\.sky\.input: unknown parameter"):
        load(tmp_path, d)


def test_ktx2_target_without_irradiance_carries_the_sources_sh(tmp_path):
    """An engine target with no irradiance product takes the input's L2 SH stored with the
    chain's cache entry: the KTX2's SH metadata equals sh_project of the same source, as
    `bake specular OUT.ktx2` would write it."""
    import numpy as np

    from bake.ingest import procedural
    from bake.products.specular import SH_FRAME
    from bake.products.irradiance import sh_project
    from bake.writers.targets import get_target

    d = tiny(outputs={"tex": {"target": "generic-ktx2", "specular": "spec", "path": "spec.ktx2", "overrange": "clamp"}})
    d["products"]["spec"]["min_size"] = 1  # the full chain, as the target wants
    r = run(tmp_path, d)
    assert "spec.ktx2" in r.written
    data = (tmp_path / "out" / "spec.ktx2").read_bytes()
    want = sh_project(procedural.make("procedural:sky:size=32"), 2, SH_FRAME)
    kvd = _ktx2_kvd(data)
    assert "bake.sh" in kvd, f"no bake.sh key in {sorted(kvd)} (target {get_target('generic-ktx2').name})"
    doc = json.loads(kvd["bake.sh"])
    assert doc["convention"] == "radiance"
    np.testing.assert_allclose(np.array(doc["coefficients"]), want, rtol=1e-6, atol=1e-9)  # float64 through JSON


def _ktx2_kvd(data):
    import struct

    kvd_off, kvd_len = struct.unpack_from("<II", data, 48 + 8)
    out, p = {}, kvd_off
    while p < kvd_off + kvd_len:
        n, = struct.unpack_from("<I", data, p)
        key, _, value = data[p + 4:p + 4 + n].partition(b"\0")
        out[key.decode()] = value.rstrip(b"\0")
        p += 4 + n + (-n % 4)
    return out
