"""matplotlib is the optional extra `report`: without it, `bake report` (figures) and a .png `bake
preview` are refused with one error line naming the extra, before any work (and the .exr preview
and --json-only report, which draw nothing, are not refused)."""

import importlib.util

import pytest

from bake.cli import main

pytestmark = pytest.mark.cli


@pytest.fixture
def no_matplotlib(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "matplotlib" else real(name, *a))


@pytest.mark.parametrize("argv,instead", [(["report", "{tmp}/r"], "--json-only"),
                                          (["preview", "procedural:uniform:size=8", "{tmp}/p.png"], "OUT.exr")])
def test_plots_without_matplotlib_are_one_error_line(no_matplotlib, tmp_path, capsys, argv, instead):
    with pytest.raises(SystemExit) as e:
        main([a.format(tmp=tmp_path) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code != 0
    assert err == [f"error: {tmp_path}/{argv[-1].split('/')[-1]}: the figures need matplotlib "
                   f"(expected `pip install bake-ibl[report]`, or {instead})"]
    assert not any(tmp_path.iterdir())  # refused before anything was written
