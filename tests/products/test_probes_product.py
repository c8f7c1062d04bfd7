"""The probes product end to end: `bake probes` files (KTX2 / DDS textures read back texel by texel,
the JSON layout, the C header), bad input, determinism, the planner's decision, the hard cases
(probes inside walls, on surfaces, no enclosed volume, one probe, a volume larger than the scene)
and the two-room leak test."""

import json
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bake.products import get
from bake.products.probes import build, leaks, shade
from bake.scene import generate

BAKE = [sys.executable, "-m", "bake"]
LUMA = np.array([0.2126, 0.7152, 0.0722])


def run(*args, env=None):
    return subprocess.run([*BAKE, *map(str, args)], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, timeout=300)


def settings(path, **over):
    prod = get("probes")
    s = {**prod.defaults(), "scene": str(path), "rays": 16, "spacing": 1.0, **over}
    return s


def ktx2_level0(path):
    """(header fields, level-0 bytes) of a KTX2 file (KTX 2.0 sec. 3.1-3.9), read by hand."""
    data = Path(path).read_bytes()
    assert data[:12] == bytes([0xAB, 0x4B, 0x54, 0x58, 0x20, 0x32, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A])
    vk, ts, w, h, d, layers, faces, levels, sc = struct.unpack_from("<9I", data, 12)
    off, length, _ = struct.unpack_from("<QQQ", data, 80)
    return dict(vk=vk, w=w, h=h, d=d, layers=layers, faces=faces, levels=levels), data[off:off + length]


@pytest.fixture(scope="module")
def sphere_scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("probes")
    return generate.sphere_on_plane(segments=16, rings=8, plane_size=4.0).write(d / "sop.gltf")


def test_cli_writes_the_set_and_the_textures_hold_the_probes(sphere_scene, tmp_path):
    out = tmp_path / "vol.ktx2"
    r = run("probes", sphere_scene, out, "--env", "procedural:uniform:value=1:size=8", "--spacing", "0.8", "--rays", "16",
            "--box", "-1,0,-1,1,1.6,1", "--c-header", "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    names = sorted(Path(f).name for f in summary["files"])
    assert names == ["vol.distance.ktx2", "vol.h", "vol.irradiance.ktx2", "vol.json", "vol.sh.ktx2"]
    doc = json.loads((tmp_path / "vol.json").read_text())
    g = doc["grid"]
    nx, ny, nz = g["counts"]
    assert (nx, ny, nz) == (3, 3, 3) and g["spacing"] == 0.8 and np.allclose(g["origin"], [-0.8, 0.0, -0.8])
    assert doc["sh"]["basis"] == "SH L2" and len(doc["sh"]["order"]) == 9
    assert set(doc["leaks"]["carried"]) == {"validity", "relocation", "dilation", "visibility"}
    N = nx * ny * nz
    assert len(doc["probes"]["state"]) == N and doc["probes"]["positions_shape"] == [N, 3]
    # the cache entry the files were written from (same settings, same bits)
    s = settings(sphere_scene, spacing=0.8, box=[[-1, 0, -1], [1, 1.6, 1]], c_header=True)
    from bake import ingest

    baked = build.bake(s, ingest.load("procedural:uniform:value=1:size=8"))
    hd, raw = ktx2_level0(tmp_path / "vol.sh.ktx2")
    assert (hd["w"], hd["h"], hd["d"], hd["layers"], hd["faces"]) == (nx, ny, 9 * nz, 0, 1)
    vol = np.frombuffer(raw, np.float16).astype(np.float64).reshape(9 * nz, ny, nx, 4)
    sh = baked.arrays["sh"]
    for (i, j, k) in ((0, 0, 0), (2, 1, 0), (1, 2, 2)):
        p = i + nx * (j + ny * k)
        for c in range(9):
            # half floats: 2^-11 relative
            assert np.allclose(vol[c * nz + k, j, i, :3], sh[p, c], rtol=2e-3, atol=1e-3)
        assert vol[k, j, i, 3] == float(baked.arrays["valid"][p])
    hd, raw = ktx2_level0(tmp_path / "vol.distance.ktx2")
    m = doc["files"]["distance"]["tile"]
    assert (hd["w"], hd["h"], hd["d"], hd["layers"]) == (nx * m, ny * m, 0, nz)
    dist = np.frombuffer(raw, np.float32).reshape(nz, ny * m, nx * m, 2)
    p = 1 + nx * (1 + ny * 2)
    tile = dist[2, m:2 * m, m:2 * m]
    assert np.array_equal(tile[1:-1, 1:-1], baked.arrays["moments"][p].astype(np.float32))
    header = (tmp_path / "vol.h").read_text()
    assert "VOL_PROBES_SH[27 * 9 * 3]" in header
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc:
        src = tmp_path / "t.c"
        src.write_text('#include "vol.h"\nint main(void) { return (int)VOL_PROBES_SH[0] * 0; }\n')
        c = subprocess.run([cc, "-fsyntax-only", "-Wall", "-Werror", "-Wno-unused-const-variable", str(src)],
                           capture_output=True, text=True, cwd=tmp_path)
        assert c.returncode == 0, c.stderr


def test_dds_set_and_bad_input(sphere_scene, tmp_path):
    r = run("probes", sphere_scene, tmp_path / "v.dds", "--spacing", "1", "--rays", "8", "--sh-order", "1")
    assert r.returncode == 0, r.stderr
    head = (tmp_path / "v.sh.dds").read_bytes()[:148]
    h, w, depth = struct.unpack_from("<3I", head, 12)[0], struct.unpack_from("<I", head, 16)[0], \
        struct.unpack_from("<I", head, 24)[0]
    nx, ny, nz = json.loads((tmp_path / "v.json").read_text())["grid"]["counts"]
    assert head[:4] == b"DDS " and (w, h, depth) == (nx, ny, 4 * nz)  # SH L1: four coefficient slabs
    assert struct.unpack_from("<I", head, 132)[0] == 4  # DX10 resourceDimension TEXTURE3D
    for args, what in (((tmp_path / "x.png",), "unknown probe-volume extension"),
                       ((tmp_path / "x.ktx2", "--spacing", "0"), "spacing"),
                       ((tmp_path / "x.ktx2", "--spacing", "0.001"), "max_probes"),
                       ((tmp_path / "x.ktx2", "--irradiance-resolution", "5"), "even"),
                       ((tmp_path / "x.ktx2", "--box", "1,2,3"), "six numbers")):
        r = run("probes", sphere_scene, *args)
        assert r.returncode != 0 and what in r.stderr, (args, r.stderr)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in r.stderr
    not_gltf = tmp_path / "s.txt"
    not_gltf.write_text("x")
    r = run("probes", not_gltf, tmp_path / "y.ktx2")
    assert r.returncode == 1 and r.stderr.startswith("error: ")
    assert not list(tmp_path.glob("x*")) and not list(tmp_path.glob("y*"))  # nothing written


def test_same_files_for_one_and_two_threads(sphere_scene, tmp_path):
    outs = []
    for t in ("1", "2"):
        r = run("probes", sphere_scene, tmp_path / f"t{t}.ktx2", "--env", "procedural:sky:size=16", "--rays", "16",
                "--spacing", "0.7", "--bounces", "1", "--format", "rgba32f", env={"BAKE_THREADS": t})
        assert r.returncode == 0, r.stderr
        outs.append({p.name[2:]: p.read_bytes() for p in tmp_path.glob(f"t{t}.*")})
    json0, json1 = json.loads(outs[0].pop(".json")), json.loads(outs[1].pop(".json"))
    assert outs[0] == outs[1]
    assert json0["probes"] == json1["probes"] and json0["errors"] == json1["errors"]


def _builder_with(dynamic=False, extras=None):
    b = generate.plane(size=4.0)
    if dynamic:
        p, f, n = generate.box_faces([-0.2, 0.0, -0.2], [0.2, 0.5, 0.2])
        b.add_mesh("robot", p, f, normals=n, flags={"static": False})
    if extras is not None:
        b.scene_extras = extras
    return b


def test_planner_decides(tmp_path):
    from bake.pipeline import planner

    src = {"sky": {"input": "procedural:sky"}}

    def decide(b, **scene):
        path = b.write(tmp_path / "s.glb")
        if getattr(b, "scene_extras", None) is not None:  # the sidecar's [scene] table is the scene's extras
            (tmp_path / "s.bake.toml").write_text("[scene]\n" + "".join(f"{k} = {json.dumps(v)}\n"
                                                                          for k, v in b.scene_extras.items()))
        elif (tmp_path / "s.bake.toml").exists():
            (tmp_path / "s.bake.toml").unlink()
        plan = planner.plan({"gltf": path.name, **scene}, src, base_dir=tmp_path)
        return {d.name: d for d in plan.decisions}["probes"], plan

    d, _ = decide(_builder_with())
    assert not d.needed and "no dynamic object" in d.reason
    d, plan = decide(_builder_with(dynamic=True))
    assert d.needed and "robot" in d.reason and "probe grid" in d.reason and "bounces = 0" in d.reason
    assert plan.products["probes"]["type"] == "probes" and plan.products["probes"]["source"] == "sky"
    d, plan = decide(_builder_with(), probes={"spacing": 0.5, "bounces": 2})
    assert d.needed and "[scene.probes] asks" in d.reason and "2 diffuse bounce" in d.reason
    assert plan.products["probes"]["spacing"] == 0.5
    d, _ = decide(_builder_with(extras={"probes": True}))
    assert d.needed and "extras ask" in d.reason
    d, _ = decide(_builder_with(dynamic=True, extras={"probes": False}))
    assert not d.needed and "turns probe volumes off" in d.reason


def test_hard_cases(tmp_path):
    """Probes inside a wall and on every surface (two rooms), no enclosed volume and a volume
    larger than the scene (a plane), a one-probe volume."""
    from bake import ingest

    sky = ingest.load("procedural:uniform:value=1:size=8")
    rooms = generate.two_rooms(sun_lux=10.0).write(tmp_path / "rooms.gltf")
    b = build.bake(settings(rooms, spacing=0.5, rays=32, relocate=False, dilate=False), None)
    P = b.arrays["positions"]
    in_wall = np.isclose(P[:, 0], 0.0)
    assert in_wall.sum() == 6 * 7 and not b.arrays["valid"][in_wall].any()  # the wall's layer sees back faces
    b = build.bake(settings(rooms, spacing=0.5, rays=32), None)
    P, st = b.arrays["positions"], b.arrays["state"]
    assert b.arrays["valid"].all() and (st[in_wall] == leaks.RELOCATED).all()
    P0 = build.grid_over(*b.meta["grid"]["box"], 0.5, 10_000).positions()
    inside = in_wall & (P0[:, 1] > 0) & (P0[:, 1] < 2.5) & (np.abs(P0[:, 2]) < 1.5)  # not on the slab's own faces
    assert (np.abs(P[inside, 0]) > 0.015 + 0.04).all()  # out of the 3 cm slab into a room, min_distance clear
    # a plane (no enclosed volume) inside a volume larger than the scene: the layer on the plane is
    # moved up off it, the layer below it sees the plane's back
    plane = generate.plane(size=4.0).write(tmp_path / "plane.gltf")
    s = settings(plane, spacing=0.5, rays=32, box=[[-3, -1, -3], [3, 1, 3]], dilate=False)
    b = build.bake(s, sky)
    P0 = build.grid_over(*np.asarray(s["box"]), 0.5, 10_000).positions()
    on = np.isclose(P0[:, 1], 0.0) & (np.abs(P0[:, 0]) < 2) & (np.abs(P0[:, 2]) < 2)
    assert b.arrays["valid"][on].all() and np.allclose(b.arrays["offsets"][on, 1], 0.05, atol=1e-6)
    # 0.5 m under the plane's middle the plane's back covers ~40 % of the sphere (> 25 %), and 0.45
    # spacing of relocation cannot get through it
    under = (P0[:, 1] == -0.5) & (np.abs(P0[:, 0]) < 1.1) & (np.abs(P0[:, 2]) < 1.1)
    assert under.sum() == 25 and not b.arrays["valid"][under].any()
    out = np.abs(P0[:, 0]) > 2.2  # beyond the plane's edge: open sky, the plane seen edge-on
    assert b.arrays["valid"][out].all()
    vol = get("probes").load(b.arrays, b.meta)
    E = shade.evaluate(vol, np.array([[0.3, 0.25, 0.1]]), np.array([[0.0, 1.0, 0.0]]))
    assert np.isfinite(E).all() and E[0] @ LUMA == pytest.approx(np.pi, rel=0.1)  # pi L above the plane
    b2 = build.bake({**s, "dilate": True}, sky)
    assert (b2.arrays["state"][under] == leaks.DILATED).all()
    # one probe: a box smaller than the spacing
    b = build.bake(settings(plane, spacing=5.0, rays=64, box=[[0, 0.5, 0], [0.1, 0.6, 0.1]]), sky)
    assert b.meta["grid"]["counts"] == [1, 1, 1]
    vol = get("probes").load(b.arrays, b.meta)
    E = shade.evaluate(vol, np.array([[3.0, 2.0, 1.0], [0.0, 0.55, 0.0]]), np.array([[0.0, 1.0, 0.0]] * 2))
    assert np.allclose(E[0], E[1]) and E[0] @ LUMA == pytest.approx(np.pi, rel=0.1)  # one probe lights all


def test_two_rooms_dark_side_stays_dark(tmp_path):
    """Probes on both sides of the shared wall, within one spacing of it (layers at x = -0.25 and
    +0.25, the sun 1e5 lux and a sky through room A's skylight): the irradiance read in the closed
    room B stays <= 2 % of room A's with the remedies, and the test fails without the visibility
    test (trilinear alone leaks)."""
    from bake import ingest
    from bake.analysis.report.probes import BETWEEN

    rooms = generate.two_rooms().write(tmp_path / "rooms.gltf")
    b = build.bake(settings(rooms, spacing=0.5, rays=32, box=BETWEEN),
                   ingest.load("procedural:uniform:value=1000:size=8"))
    assert np.allclose(sorted(set(np.round(b.arrays["positions"][:, 0] - b.arrays["offsets"][:, 0], 6)))[5:7],
                       [-0.25, 0.25])
    vol = get("probes").load(b.arrays, b.meta)
    rng = np.random.default_rng(5)
    n = rng.normal(size=(400, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    xa = rng.uniform([-2.95, 0.05, -1.45], [-0.05, 2.45, 1.45], (400, 3))
    xb = rng.uniform([0.05, 0.05, -1.45], [0.5, 2.45, 1.45], (400, 3))  # within one spacing of the wall
    Ea = shade.evaluate(vol, xa, n) @ LUMA
    Eb = shade.evaluate(vol, xb, n) @ LUMA
    assert Eb.mean() <= 0.02 * Ea.mean()
    Eb_plain = shade.evaluate(vol, xb, n, visibility=False) @ LUMA
    assert Eb_plain.mean() > 0.02 * Ea.mean()  # without the visibility test the wall leaks
    print(f"dark / lit: {Eb.mean() / Ea.mean():.2e} with the remedies, {Eb_plain.mean() / Ea.mean():.2e} without "
          "the visibility test")
