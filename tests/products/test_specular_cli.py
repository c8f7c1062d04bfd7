"""The CLI start-up paths the specular speed work changed: `bake --help` reads each command's
one-line help from its source (bake/cli/__init__.py) instead of importing every command module, and
`bake specular` overlaps warp's import with the read (bake.runtime.preload)."""

import pytest
import importlib
import subprocess
import sys

import click
from click.testing import CliRunner

from bake import cli


def test_help_lists_every_command_as_click_would():
    mods = cli._discover()
    res = CliRunner().invoke(cli.cli, ["--help"])
    assert res.exit_code == 0, res.output
    listed = res.output.split("Commands:\n", 1)[1]
    limit = 80 - 6 - max(len(n) for n in mods)  # click's formatter: width 80 in CliRunner
    for name, module in sorted(mods.items()):
        real = importlib.import_module(f"bake.cli.commands.{module}").command
        assert isinstance(real, click.Command)
        line = next((ln for ln in listed.splitlines() if ln.split()[:1] == [name]), None)
        assert line is not None, f"{name} missing from bake --help"
        assert line.split(None, 1)[1].strip() == real.get_short_help_str(limit), name


def test_help_imports_no_command_module():
    # a fresh interpreter: `bake --help` must not import numpy, warp or any command module
    code = ("import sys; from bake import cli\n"
            "try:\n    cli.main(['--help'])\nexcept SystemExit:\n    pass\n"
            "bad = [m for m in sys.modules if m.startswith('bake.cli.commands.') or m in ('numpy', 'warp')]\n"
            "print('IMPORTED', bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "IMPORTED []" in out, out


def test_command_help_and_unknown_command():
    runner = CliRunner()
    res = runner.invoke(cli.cli, ["specular", "--help"])
    assert res.exit_code == 0 and "--size" in res.output
    res = runner.invoke(cli.cli, ["no-such-command"])
    assert res.exit_code != 0 and "No such command" in res.output


def test_preload_then_warp_initialises_once():
    from bake import runtime

    runtime.preload()
    wp = runtime.warp()
    assert wp is runtime.warp() and wp.is_cpu_available()


@pytest.mark.slow
def test_command_line_exit_status_and_files(tmp_path):
    # the real entry point leaves through os._exit: output flushed, file complete, status kept
    out = tmp_path / "spec.exr"
    ok = subprocess.run([sys.executable, "-m", "bake", "specular", "procedural:uniform", str(out), "--size", "8",
                         "--quality", "draft", "--json"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stderr
    assert '"files"' in ok.stdout and out.stat().st_size > 0
    bad = subprocess.run([sys.executable, "-m", "bake", "specular", str(tmp_path / "missing.hdr"), str(tmp_path / "x.exr"),
                          "--size", "8"], capture_output=True, text=True)
    assert bad.returncode == 1 and bad.stderr.count("\n") == 1 and bad.stderr.startswith("error: ")
    assert not (tmp_path / "x.exr").exists()
