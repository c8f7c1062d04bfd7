"""bake batch when items fail or collide: failures stop what has not started (reported `not run`,
which is not a failure), the report is always written, and items that would write one folder are
refused before any work, naming both."""

import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # end to end, several seconds each: `make test-fast` leaves it out

BAKE = [sys.executable, "-m", "bake"]
GOOD = ('[bake]\nquality = "draft"\n{extra}[sources.sky]\ninput = "procedural:uniform:size=16"\n'
        '[products.dfg]\ntype = "dfg"\nsize = 8\nsamples = 48\noutput = "dfg.json"\n')
BAD = '[sources.sky]\ninput = "procedural:sky"\n[products.x]\ntype = "dfg"\nsise = 8\n'


def batch(tmp_path, *args, timeout=240):
    return subprocess.run([*BAKE, "batch", *map(str, args), "--cache-dir", str(tmp_path / "cache")],
                          capture_output=True, text=True, timeout=timeout, cwd=tmp_path)


def one_error_line(out):
    lines = out.stderr.strip().splitlines()
    assert "Traceback" not in out.stderr, out.stderr
    assert lines and lines[-1].startswith("error: "), out.stderr
    return lines[-1]


def configs(tmp_path, names, bad=()):
    paths = []
    for n in names:
        p = tmp_path / f"{n}.toml"
        p.write_text(BAD if n in bad else GOOD.format(extra=""))
        paths.append(p)
    return paths


@pytest.mark.parametrize("jobs", [1, 2])
def test_failure_without_keep_going_reports_not_run(tmp_path, jobs):
    """The first item fails; without --keep-going the items not yet started are `not run`: a report
    is written, counted apart from the failure, and there is no traceback (was CancelledError)."""
    names = ["a_bad", *(f"g{i}" for i in range(7))]
    paths = configs(tmp_path, names, bad={"a_bad"})
    out = batch(tmp_path, *paths, "--jobs", jobs, "--out", tmp_path / "o")
    assert out.returncode == 1, out.stderr
    last = one_error_line(out)
    assert "1 of 8 failed" in last and "a_bad (" in last and "not run" in last, last
    rep = json.loads((tmp_path / "o" / "batch-report.json").read_text())
    status = {r["item"]: r["status"] for r in rep["items"]}
    assert status["a_bad"] == "failed"
    assert rep["failed"] == 1 and rep["ok"] + rep["not_run"] == 7, rep
    assert rep["not_run"] >= (7 if jobs == 1 else 1), rep  # 2 workers: up to 5 items are already queued to them
    for r in rep["items"]:
        assert r["status"] in ("ok", "failed", "not run")
        assert (tmp_path / "o" / r["item"] / "dfg.json").exists() == (r["status"] == "ok"), r
    assert f"{rep['ok']} ok, 1 failed, {rep['not_run']} not run" in out.stdout


def test_keep_going_runs_everything(tmp_path):
    paths = configs(tmp_path, ["a", "b_bad", "c"], bad={"b_bad"})
    out = batch(tmp_path, *paths, "--jobs", 2, "--keep-going", "--out", tmp_path / "o")
    assert out.returncode == 1
    rep = json.loads((tmp_path / "o" / "batch-report.json").read_text())
    assert (rep["ok"], rep["failed"], rep["not_run"]) == (2, 1, 0)
    assert "1 of 3 failed: b_bad (" in one_error_line(out)


def test_all_ok_exit_zero(tmp_path):
    paths = configs(tmp_path, ["a", "b"])
    out = batch(tmp_path, *paths, "--jobs", 2, "--out", tmp_path / "o")
    assert out.returncode == 0, out.stderr
    rep = json.loads((tmp_path / "o" / "batch-report.json").read_text())
    assert (rep["ok"], rep["failed"], rep["not_run"]) == (2, 0, 0)


@pytest.mark.parametrize("dirs", [("shared", "shared"), ("shared", "./shared/"), ("shared", "shared/inner")],
                         ids=["same", "same-spelt-differently", "nested"])
def test_configs_sharing_an_output_folder_are_refused(tmp_path, dirs):
    paths = []
    for n, d in zip(("one", "two"), dirs):
        p = tmp_path / f"{n}.toml"
        p.write_text(GOOD.format(extra=f'output_dir = "{d}"\n'))
        paths.append(p)
    out = batch(tmp_path, *paths, "--jobs", 1, "--report", tmp_path / "rep.json")
    assert out.returncode == 1
    last = one_error_line(out)
    assert "one.toml" in last and "two.toml" in last and "folder" in last, last
    assert not (tmp_path / "shared").exists()  # refused before any work
    assert not (tmp_path / "rep.json").exists()


def test_envs_with_one_stem_are_refused(tmp_path):
    from bake import ingest
    from bake.writers.envmap import write_envmap

    envs = tmp_path / "envs"
    envs.mkdir()
    env = ingest.load("procedural:uniform:size=8")
    write_envmap(str(envs / "sky.exr"), env)
    write_envmap(str(envs / "sky.hdr"), env)
    cfg = tmp_path / "c.toml"
    cfg.write_text(GOOD.format(extra=""))
    out = batch(tmp_path, "--envs", envs, "--config", cfg, "--out", tmp_path / "o")
    assert out.returncode == 1
    last = one_error_line(out)
    assert "sky.exr" in last and "sky.hdr" in last, last
    assert not (tmp_path / "o").exists()


def test_report_inside_an_item_folder_or_over_an_input_is_refused(tmp_path):
    paths = configs(tmp_path, ["a", "b"])
    out = batch(tmp_path, *paths, "--out", tmp_path / "o", "--report", tmp_path / "o" / "a" / "r.json")
    assert out.returncode == 1 and "output folder" in one_error_line(out)
    out = batch(tmp_path, *paths, "--out", tmp_path / "o", "--report", paths[1])
    assert out.returncode == 1 and "overwrite the input" in one_error_line(out)
    assert paths[1].read_text() == GOOD.format(extra="")
    assert not (tmp_path / "o").exists()


def test_envs_skips_hidden_and_temporary_files_and_refuses_a_fifo(tmp_path):
    """An interrupted run's `.NAME.*.part.*` temporaries and other hidden files are never baked;
    a FIFO with an image name is refused (reading it would hang)."""
    from bake import ingest
    from bake.writers.envmap import write_envmap

    envs = tmp_path / "envs"
    envs.mkdir()
    write_envmap(str(envs / "sky.exr"), ingest.load("procedural:sky:size=16"))
    (envs / ".sky.bk4242-1-0123abcd-abcdefgh.part.exr").write_bytes(b"\x76\x2f\x31\x01 truncated")
    (envs / ".sky.x1y2z3_4.part.exr").write_bytes(b"partial")  # an older bake's temporary
    (envs / "._sky.exr").write_bytes(b"\0\5\26\7 macOS resource fork")
    cfg = tmp_path / "c.toml"
    cfg.write_text(GOOD.format(extra="").replace("uniform:size=16", "sky"))
    out = batch(tmp_path, "--envs", envs, "--config", cfg, "--jobs", 1, "--out", tmp_path / "o")
    assert out.returncode == 0, out.stderr
    rep = json.loads((tmp_path / "o" / "batch-report.json").read_text())
    assert [r["item"] for r in rep["items"]] == ["sky"]

    os.mkfifo(envs / "pipe.hdr")
    out = batch(tmp_path, "--envs", envs, "--config", cfg, "--jobs", 1, "--out", tmp_path / "o2", timeout=60)
    assert out.returncode == 1 and "pipe.hdr" in one_error_line(out) and "regular file" in out.stderr
    assert not (tmp_path / "o2").exists()
