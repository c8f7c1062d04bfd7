"""Commands import only what they use: `--help`, `info`, `schema` and `plan` never import warp
(0.3-0.5 s of a whole process), nor the kernels. Each case runs in a new interpreter and lists
sys.modules after the command, so nothing imported by an earlier test can hide an import."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

PROBE = (
    "import json, sys\n"
    "from bake.cli import main\n"
    "try:\n"
    "    main(sys.argv[1:])\n"
    "except SystemExit as exc:\n"
    "    code = exc.code\n"
    "mods = sorted(m for m in sys.modules if m == 'warp' or m.startswith(('warp.', 'bake.kernels')))\n"
    "sys.stderr.write('\\nPROBE ' + json.dumps({'code': code, 'mods': mods}) + '\\n')\n"
)

CASES = [
    ["--help"],
    ["convert", "--help"],
    ["specular", "--help"],
    ["info", "procedural:uniform:size=8"],
    ["info", "procedural:sky:size=32", "--json"],
    ["schema"],
    ["plan", str(ROOT / "configs" / "default.toml")],
    ["plan", str(ROOT / "configs" / "default.toml"), "--json"],
]


def probe(argv, cwd, env=None):
    p = subprocess.run([sys.executable, "-c", PROBE, *argv], cwd=cwd, capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})})
    line = next(ln for ln in reversed(p.stderr.splitlines()) if ln.startswith("PROBE "))
    return json.loads(line[len("PROBE "):])


@pytest.mark.parametrize("argv", CASES, ids=lambda a: " ".join(a[:2]).replace(str(ROOT), ""))
def test_command_does_not_import_warp(argv, tmp_path):
    got = probe(argv, tmp_path)
    assert got["code"] in (0, None), got
    assert got["mods"] == [], f"bake {' '.join(argv)} imported {got['mods']}"


def test_the_probe_sees_warp_when_a_command_uses_it(tmp_path):
    """The same probe on a command that runs kernels does list warp (the test above can fail):
    convert with its native launches off (bake.native; tests/test_native.py has them on)."""
    got = probe(["convert", "procedural:uniform:size=8", str(tmp_path / "o.exr"), "--to", "cube", "--size", "4"], tmp_path,
                {"BAKE_NATIVE": "off"})
    assert got["code"] in (0, None) and "warp" in got["mods"], got
