"""The comparison set: every product, every layout and every container, baked from procedural
inputs, with the sha256 of each file written. Run it before and after a change that must not
change outputs (a refactor) and compare the two listings:

    .venv/bin/python tools/comparison_set.py /tmp/cmp > before.txt
    ... change ...
    .venv/bin/python tools/comparison_set.py /tmp/cmp > after.txt
    diff before.txt after.txt      # empty: bit-identical

Use the same folder both times: JSON outputs name the files beside them. The folder is emptied
first, but only a new or empty folder or one an earlier run marked (MARKER): any other folder is
refused, so a mistyped path is never deleted.

Each case is one `bake` command line run in-process (bake.cli.main); the listing is
`<sha256>  <file>` sorted by file name, relative to the output folder.
"""

import argparse
import hashlib
import sys
from pathlib import Path

MARKER = ".bake-comparison-set"

SKY = "procedural:sky:size=128"
AXES = "procedural:axes:size=64"
LAYOUTS = ["latlong", "cube", "hcross", "vcross", "hstrip", "vstrip", "sphere", "angular", "paraboloid", "octahedral"]


def cases(out):
    o = str(out)
    for to in LAYOUTS:
        yield ["convert", AXES, f"{o}/convert_{to}.exr", "--to", to, "--size", "16"]
    yield ["convert", AXES, f"{o}/convert_faces_{{face}}.exr", "--to", "faces", "--size", "8"]
    yield ["convert", SKY, f"{o}/convert_sky.hdr", "--to", "latlong", "--size", "32"]
    yield ["convert", SKY, f"{o}/convert_sky.png", "--to", "hcross", "--size", "16"]
    for ext in ("exr", "ktx2", "dds"):
        yield ["specular", SKY, f"{o}/specular.{ext}", "--size", "16", "--quality", "draft"]
    yield ["specular", SKY, f"{o}/specular_oct.ktx2", "--size", "16", "--layout", "octahedral", "--quality", "draft"]
    yield ["specular", SKY, f"{o}/specular_charlie.ktx2", "--size", "16", "--lobe", "charlie", "--quality", "draft"]
    yield ["specular", SKY, f"{o}/specular_{{level}}.exr", "--size", "8", "--quality", "draft"]
    yield ["specular", SKY, f"{o}/specular.gltf", "--size", "16", "--quality", "draft", "--overrange", "clamp"]
    for target in ("filament", "three", "unity", "unreal"):
        ext = {"filament": "ktx2", "three": "ktx2", "unity": "dds", "unreal": "dds"}[target]
        yield ["specular", SKY, f"{o}/target_{target}.{ext}", "--size", "16", "--quality", "draft", "--target", target]
    yield ["irradiance", SKY, f"{o}/irradiance.json", "--basis", "sh2,ambient_cube,hl2,ahd,cube", "--size", "8"]
    yield ["irradiance", SKY, f"{o}/irradiance.h", "--basis", "sh3,hemisphere"]
    yield ["irradiance", SKY, f"{o}/irradiance_oct.ktx2", "--basis", "octahedral", "--size", "8"]
    for ext in ("exr", "json", "h", "ktx2", "dds"):
        yield ["dfg", f"{o}/dfg.{ext}", "--size", "16", "--samples", "48"]
    for ext in ("json", "h"):
        yield ["ltc", f"{o}/ltc.{ext}", "--size", "8"]
    for ext in ("ktx2", "dds", "exr"):
        yield ["pattern", f"{o}/pattern.{ext}", "--size", "8"]


def main(argv):
    from bake.cli import main as bake

    import contextlib
    import io
    import shutil

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out", nargs="?", default="comparison-set", help="output folder (emptied first)")
    out = Path(ap.parse_args(argv[1:]).out)
    if out.exists() and not (out / MARKER).exists() and (not out.is_dir() or any(out.iterdir())):
        print(f"error: {out}: not a comparison-set folder (expected a new or empty folder, or one holding {MARKER})",
              file=sys.stderr)
        return 2
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    (out / MARKER).write_text("written by tools/comparison_set.py; emptied by its next run\n")
    failed = []
    for args in cases(out):
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                bake(args)
        except SystemExit as exc:
            if exc.code:
                failed.append(" ".join(args))
    for f in sorted(p for p in out.rglob("*") if p.is_file() and p.name != MARKER):
        print(f"{hashlib.sha256(f.read_bytes()).hexdigest()}  {f.relative_to(out)}")
    for f in failed:
        print(f"FAILED  {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
