"""Same inputs and settings give the same bytes: every command's files, written twice in one
folder, are identical (timings belong on stdout and in bake-run.json, never in a file)."""

import hashlib

import pytest

from bake.cli import main

CASES = [
    ["dfg", "{o}/t.json", "--size", "8", "--samples", "24"],
    ["dfg", "{o}/t.h", "--size", "8", "--samples", "24"],
    ["ltc", "{o}/t.json", "--size", "4"],
    ["ltc", "{o}/t.h", "--size", "4"],
    ["irradiance", "procedural:sky:size=64", "{o}/t.json", "--basis", "sh2,cube", "--size", "4"],
    ["convert", "procedural:sky:size=64", "{o}/t.exr", "--to", "cube", "--size", "8"],
    ["specular", "procedural:sky:size=64", "{o}/t.ktx2", "--size", "8", "--quality", "draft"],
    ["specular", "procedural:sky:size=64", "{o}/t.exr", "--size", "8", "--quality", "draft"],
    ["specular", "procedural:sky:size=64", "{o}/t_{level}.exr", "--size", "8", "--quality", "draft"],
    ["irradiance", "procedural:sky:size=64", "{o}/t.exr", "--basis", "cube", "--size", "4"],
]


def _bake(args):
    try:
        main(args)
    except SystemExit as exc:
        assert not exc.code, args


@pytest.mark.parametrize("argv", CASES, ids=lambda a: f"{a[0]}-{a[-1] if a[0] in ('dfg', 'ltc') else a[2][-6:]}")
def test_files_are_identical_run_to_run(tmp_path, argv, capsys):
    """EXR files included: OpenImageIO stamps the wall clock into DateTime unless told otherwise,
    and every EXR writer pins it (one-second resolution: the two writes straddle a second)."""
    import time

    digests = []
    for i in range(2):
        if i:
            time.sleep(1.05)
        _bake([a.replace("{o}", str(tmp_path)) for a in argv])
        digests.append({p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(tmp_path.iterdir())})
    assert digests[0] == digests[1]
