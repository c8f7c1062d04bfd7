"""Real engines render bake's files: three.js r187 and Babylon.js 9.37 (the shared validators'
node_modules) in headless Chromium, WebGL2 through SwiftShader (tools/engines/run_page.mjs serves
the pages and reads back the JSON each page posts: float render-target pixels in three.js,
8-bit canvas pixels in Babylon.js).

  * axis-coded background (procedural:axes, one colour per +-X, +-Y, +-Z): bake's KTX2 cube as a
    three.js scene.background, and bake's glTF EXT_lights_image_based as a Babylon.js skybox; six
    views along the axes, six sample pixels each (centre, the four edges at NDC 0.97 which show the
    neighbouring faces, one corner), each pixel's colour must be the axis colour of the direction
    the engine's convention says it samples. This catches swapped faces and whole-sphere mirrors
    (a mirror swaps faces); a mirror *inside* one face is invisible to a per-face constant colour.
  * lightmap: bake's open_box floor lit by one off-axis disk (so the floor's pattern has no
    left/right or front/back symmetry), its glTF copy through GLTFLoader, the EXR through EXRLoader
    as material.lightMap on uv1, rendered from above with an unlit white material: the pixels
    must equal bake's lightmap sampled through the copy's TEXCOORD_1 (the convention
    bake/products/lightmap/gltf.py states), and the same page without the EXR row flip (the
    mistake that docstring warns of) must fail the same comparison.
  * spheres: bake's KTX2 specular chain (RGBA16F and BC6H: SwiftShader exposes
    EXT_texture_compression_bptc) and its SH in a three.js ShaderMaterial drawing bake preview's
    sphere grid (three's MeshStandardMaterial would re-filter the chain into its own PMREM), per
    sphere RMS against bake's split sum of the same texels; a wrong lod mapping must fail.

Each page runs in 3-11 s; the file ~40 s on the 2-core machine. Skipped when chromium, node or the validators' node_modules are
missing, except under BAKE_REQUIRE_VALIDATORS=1 (CI), where that is a failure (tests/conftest.py
does the same for test_validators.py by file name; here the fixture fails instead of skipping).
"""

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bake.ingest.procedural import AXIS_COLOURS

ROOT = Path(__file__).resolve().parents[2]
ENGINES = ROOT / "tools" / "engines"
HOME = Path(os.environ.get("VALIDATORS_HOME", Path.home() / ".cache" / "ibl-validators"))
NODE_MODULES = HOME / "node" / "node_modules"
CHROMIUM = os.environ.get("CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
NODE = shutil.which("node")
REQUIRED = os.environ.get("BAKE_REQUIRE_VALIDATORS") == "1"
MISSING = [what for what, ok in (("chromium", CHROMIUM), ("node", NODE),
                                 (f"{NODE_MODULES}/three", (NODE_MODULES / "three").is_dir()),
                                 (f"{NODE_MODULES}/@babylonjs", (NODE_MODULES / "@babylonjs").is_dir())) if not ok]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def _engines_present():  # module scope: checked before the module-scoped bakes and page runs
    if MISSING:
        msg = f"engine renders need {', '.join(MISSING)} (run .ci/validators.sh)"
        if REQUIRED:
            pytest.fail(f"BAKE_REQUIRE_VALIDATORS=1 but {msg}")
        pytest.skip(msg)


def run_page(page, data_dir, query="", timeout=60):
    env = dict(os.environ, CHROMIUM=str(CHROMIUM))
    r = subprocess.run([NODE, str(ENGINES / "run_page.mjs"), page, str(data_dir), str(NODE_MODULES), str(timeout), query],
                       capture_output=True, text=True, timeout=timeout + 30, env=env)
    assert r.returncode == 0, f"{page}?{query}: rc={r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return json.loads(r.stdout.strip().splitlines()[-1])


def bake_cli(*args, cwd):
    r = subprocess.run([sys.executable, "-m", "bake", *map(str, args)], capture_output=True, text=True, cwd=cwd,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    return r


# ------------------------------------------------------------------------------ axis-coded background
def axis_of(d):
    """Index (+X,-X,+Y,-Y,+Z,-Z = 0..5) of the axis dominating d, and its margin (second / first)."""
    a = np.abs(np.asarray(d, float))
    k = int(np.argmax(a))
    return 2 * k + (1 if d[k] < 0 else 0), np.sort(a)[-2] / a[k]


def colour_of(rgb):
    """Index of the axis colour nearest the pixel (normalised by its largest channel) and the distance."""
    c = np.asarray(rgb, float)
    c = c / max(c.max(), 1e-6)  # 8-bit black would be 0/0: the distance then says "no colour"
    dist = np.linalg.norm(AXIS_COLOURS - c, axis=1)
    return int(np.argmin(dist)), float(dist.min())


NAMES = ["+X", "-X", "+Y", "-Y", "+Z", "-Z"]


def check_axes(samples, mapping):
    """Every sample's colour is the axis colour of mapping(dir); returns the mismatches."""
    bad, checked = [], 0
    for s in samples:
        want, margin = axis_of(mapping(np.asarray(s["dir"])))
        if margin > 0.95:  # a pixel within ~3 degrees of a face edge: bilinear blends two colours
            continue
        got, dist = colour_of(s["rgb"])
        checked += 1
        # 0.25: SwiftShader's bilinear blend reaches ~0.05 of the neighbour's colour at NDC 0.97
        # (measured); a wrong face is >= 1 away (the axis colours differ by whole channels)
        if got != want or dist > 0.25:
            bad.append(f"view {s['view']} dir {np.round(s['dir'], 2)}: {NAMES[got]} colour {np.round(s['rgb'], 2)}, "
                       f"expected {NAMES[want]}")
    assert checked >= 30, f"only {checked} unambiguous samples"
    return bad


# The disk environment: black but one disk of 6 degrees around DISK, off every axis and every face
# diagonal, so a mirror inside a face (which the axis colours cannot show) moves the disk.
DISK = np.array([1.0, 0.5, -0.3]) / np.linalg.norm([1.0, 0.5, -0.3])
DISK_SPEC = "procedural:direction:dir=1/0.5/-0.3:radius=6:intensity=5"
# one such disk on each face (major axis +X, -X, +Y, -Y, +Z, -Z), off its axes and diagonals
FACE_DISKS = [(1.0, 0.5, -0.3), (-1.0, 0.3, 0.5), (0.4, 1.0, -0.25), (-0.3, -1.0, 0.45), (0.35, -0.5, 1.0),
              (-0.45, 0.3, -1.0)]
FACE_DISK_SPECS = [f"procedural:direction:dir={x:g}/{y:g}/{z:g}:radius=6:intensity=5" for x, y, z in FACE_DISKS]


@pytest.fixture(scope="module")
def axes_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("axes")
    bake_cli("convert", "procedural:axes", "axes.ktx2", "--to", "cube", "--size", "16", cwd=d)
    bake_cli("specular", "procedural:axes", "axes.gltf", "--target", "gltf", "--size", "32", "--quality", "draft", cwd=d)
    bake_cli("convert", DISK_SPEC, "disk.ktx2", "--to", "cube", "--size", "64", cwd=d)
    # the three target: the engine's own (X-mirrored) table, bake.writers.targets.mirror_x
    bake_cli("specular", "procedural:axes", "axes_three.ktx2", "--target", "three", "--size", "16", cwd=d)
    bake_cli("specular", DISK_SPEC, "disk_three.ktx2", "--target", "three", "--size", "64", cwd=d)
    bake_cli("specular", DISK_SPEC, "disk.gltf", "--target", "gltf", "--size", "64", "--quality", "draft", cwd=d)
    for i, spec in enumerate(FACE_DISK_SPECS):  # one off-axis disk on each face: each face's own orientation
        bake_cli("specular", spec, f"disk{i}.gltf", "--target", "gltf", "--size", "64", "--quality", "draft", cwd=d)
    return d


def peak_direction(result):
    """Luminance-weighted mean direction of the pixels at >= half the brightest (the page's list)."""
    d = np.array([p["dir"] for p in result["peaks"]])
    w = np.array([p["lum"] for p in result["peaks"]])
    assert len(d) >= 10, f"the disk covers {len(d)} pixels"  # 6 degrees at ~1.6 degrees per pixel: ~40
    m = (d * w[:, None]).sum(0)
    return m / np.linalg.norm(m)


def angle_deg(a, b):
    return float(np.degrees(np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))))


# 3 degrees: the views are 64 pixels over 100 degrees (~1.6 degrees a pixel at the centre, less
# at the edges), the cube 64 texels over 90 degrees (1.4); the disk is 12 degrees across, so a
# mirror inside a face moves it by 2 x its angle from the face's axes (>= 30 degrees here)
PEAK_TOL_DEG = 3.0


@pytest.fixture(scope="module")
def three_background(axes_files):
    return run_page("three_background.html", axes_files,
                    "files=axes.ktx2,disk.ktx2,axes_three.ktx2,disk_three.ktx2")["results"]


# three.js samples a CubeTexture (not a render target) at (-x, y, z) of the view direction:
# WebGLBackground.js sets flipEnvMap = -1 and the cube shader reads
# textureCube(envMap, vec3(flipEnvMap * vWorldDirection.x, vWorldDirection.yz)); PMREMGenerator's
# fromCubemap does the same. bake's KTX2 holds the OpenGL table of its world (texture(cube, d) =
# radiance along d, bake/layouts/cube.py), so three shows bake's world mirrored in X.
THREE_CONVENTION = np.diag([-1.0, 1.0, 1.0])


def test_three_background_follows_threes_cube_convention(three_background):
    r = three_background["axes.ktx2"]
    assert r["vkFormat"] == 97 and r["levels"] == 1  # convert writes mip 0 only
    bad = check_axes(r["samples"], lambda d: THREE_CONVENTION @ d)
    assert not bad, "\n".join(bad)
    seen = peak_direction(three_background["disk.ktx2"])
    assert angle_deg(seen, THREE_CONVENTION @ DISK) < PEAK_TOL_DEG, (seen, THREE_CONVENTION @ DISK)


def test_three_target_shows_bakes_world(three_background):
    """--target three writes the X-mirrored table, so three.js shows bake's world: each axis
    colour where its axis is, and the off-axis disk where bake put it (a mirror inside a face
    would move it by >= 30 degrees)."""
    r = three_background["axes_three.ktx2"]
    assert r["vkFormat"] == 97 and r["levels"] == 1  # the three target is radiance only (three prefilters)
    bad = check_axes(r["samples"], lambda d: d)
    assert not bad, "\n".join(bad)
    seen = peak_direction(three_background["disk_three.ktx2"])
    assert angle_deg(seen, DISK) < PEAK_TOL_DEG, (seen, DISK)


# Babylon.js (the extension's reference loader) in a right-handed scene (useRightHandedSystem:
# glTF coordinates unconverted) must show bake's world: bake.writers.gltf writes the faces so
# (its docstring: Babylon reads its cubes at (x, y, -z), each image uploaded top row first). In
# Babylon's default left-handed scene the loader turns the geometry by (x, y, z) -> (-x, y, z) and
# leaves the environment as it is, so bake's world shows turned a half turn about +Y (pinned: a
# change in Babylon or in bake's writer shows up here; docs/writers.md gives the rotation that
# undoes it). Before this orientation (images only mirrored left-right) Babylon showed +-Z
# swapped and each face upside down (right-handed).
BABYLON_SEEN = {"rh": np.eye(3), "lh": np.diag([-1.0, 1.0, -1.0])}


@pytest.fixture(scope="module")
def babylon_pages(axes_files):
    files = ",".join(["axes.gltf"] + [f"disk{i}.gltf" for i in range(len(FACE_DISKS))])
    return run_page("babylon_background.html", axes_files, f"files={files}")["results"]


@pytest.fixture(params=["rh", "lh"])
def babylon_background(request, babylon_pages):
    return request.param, babylon_pages[request.param]


def test_babylon_shows_bakes_world(babylon_background):
    """Each axis colour where its axis is, and each face's off-axis disk where bake put it (a mirror
    or a turn inside a face moves it by >= 30 degrees): in a right-handed scene exactly bake's
    world, in a left-handed one that world turned a half turn about +Y."""
    mode, r = babylon_background
    seen_as = BABYLON_SEEN[mode]
    bad = check_axes(r["axes.gltf"]["samples"], lambda d: seen_as @ d)
    for i, d in enumerate(FACE_DISKS):
        want = seen_as @ (np.array(d) / np.linalg.norm(d))
        seen = peak_direction(r[f"disk{i}.gltf"])
        if angle_deg(seen, want) >= PEAK_TOL_DEG:
            bad.append(f"disk {i} {np.round(want, 3)} seen at {np.round(seen, 3)} ({angle_deg(seen, want):.1f} deg)")
    assert not bad, (mode, "\n".join(bad))


# ------------------------------------------------------------------------------ lightmap in three.js
# One disk of 15 degrees towards (1, 1.2, -0.6) over bake's open box: the +X and -Z walls shade the
# floor beside them, so the floor's pattern has no mirror symmetry (a flip in x or z moves it).
LIGHT_SPEC = "procedural:direction:dir=1/1.2/-0.6:radius=15:intensity=10"
LM_PIXELS = 37  # not a divisor of the floor's 48 texels: pixel centres fall between texel centres (bilinear weights exercised)


@pytest.fixture(scope="module")
def lightmap_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("lightmap")
    r = subprocess.run([sys.executable, "-m", "bake.scene.generate", "open_box", "box.gltf"], cwd=d,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    bake_cli("lightmap", "box.gltf", "lm.exr", "--env", LIGHT_SPEC, "--atlas-size", "64", "--texel-density", "48",
             "--quality", "draft", cwd=d)
    return d


def gltf_floor(path):
    """The lightmapped node's world positions, lightmap UVs, triangles and its reference."""
    g = json.loads(path.read_text())
    blob = (path.parent / g["buffers"][0]["uri"]).read_bytes()

    def accessor(i):
        a = g["accessors"][i]
        v = g["bufferViews"][a["bufferView"]]
        comps = {"SCALAR": 1, "VEC2": 2, "VEC3": 3}[a["type"]]
        dt = {5126: np.float32, 5123: np.uint16, 5125: np.uint32}[a["componentType"]]
        stride = v.get("byteStride", comps * np.dtype(dt).itemsize)
        start = v.get("byteOffset", 0) + a.get("byteOffset", 0)
        raw = np.frombuffer(blob, np.uint8, count=stride * (a["count"] - 1) + comps * np.dtype(dt).itemsize, offset=start)
        rows = np.lib.stride_tricks.as_strided(raw, (a["count"], comps * np.dtype(dt).itemsize), (stride, 1))
        return np.ascontiguousarray(rows).view(dt).reshape(a["count"], comps).astype(np.float64)

    (node,) = [n for n in g["nodes"] if n.get("extras", {}).get("bake", {}).get("lightmap")]
    assert not ({"matrix", "translation", "rotation", "scale"} & set(node)), "the open box's floor has no transform"
    ref = node["extras"]["bake"]["lightmap"]
    (prim,) = g["meshes"][node["mesh"]]["primitives"]
    P = accessor(prim["attributes"]["POSITION"])
    uv = accessor(prim["attributes"][f"TEXCOORD_{ref['texcoord']}"])
    tri = accessor(prim["indices"]).astype(int).reshape(-1, 3)
    return P, uv, tri, ref


def bilinear_top_first(img, uv):
    """The sampler's bilinear read, rows top first (v = 0 at row 0: glTF's UV convention), texel
    centres at (i + 0.5) / W, clamp to edge."""
    H, W = img.shape[:2]
    x = np.clip(uv[:, 0] * W - 0.5, 0, W - 1)
    y = np.clip(uv[:, 1] * H - 0.5, 0, H - 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    x1, y1 = np.minimum(x0 + 1, W - 1), np.minimum(y0 + 1, H - 1)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    return ((img[y0, x0] * (1 - fx) + img[y0, x1] * fx) * (1 - fy) + (img[y1, x0] * (1 - fx) + img[y1, x1] * fx) * fy)


def expected_floor(d, n, half):
    """bake's lightmap E / pi at the centre of each pixel of the top view (row 0 = bottom, as the
    page reads back; image right = +X, image up = -Z), through the copy's TEXCOORD_1; NaN off the
    floor and within a pixel of its edge."""
    import OpenImageIO as oiio

    P, uv, tri, ref = gltf_floor(d / "lm.gltf")
    inp = oiio.ImageInput.open(str(d / ref["files"]["irradiance"][0]))
    E = inp.read_image(format="float")[..., :3].astype(np.float64)  # row 0 = the top line of the file
    inp.close()
    c = (np.arange(n) + 0.5) / n * 2 * half - half
    X, Zr = np.meshgrid(c, c)
    Z = -Zr  # row j (bottom first) at z = +half .. -half: image up is -Z
    q = np.stack([X.ravel(), Z.ravel()], axis=1)
    out = np.full((q.shape[0], 3), np.nan)
    pix = 2 * half / n
    for t in tri:
        a, b, cc = P[t][:, [0, 2]]
        m = np.array([b - a, cc - a]).T
        w = np.linalg.solve(m, (q - a).T).T  # barycentric (w1, w2) in the xz plane
        w0 = 1 - w.sum(1)
        inside = (w >= 0).all(1) & (w0 >= 0)
        uvq = w0[inside, None] * uv[t[0]] + w[inside, 0:1] * uv[t[1]] + w[inside, 1:2] * uv[t[2]]
        out[inside] = bilinear_top_first(E, uvq) / np.pi
    lo, hi = P[:, [0, 2]].min(0) + pix, P[:, [0, 2]].max(0) - pix
    edge = ~((q >= lo) & (q <= hi)).all(1)
    out[edge] = np.nan
    return out.reshape(n, n, 3), X, Z


def render_floor(d, noflip=False):
    r = run_page("three_lightmap.html", d, f"file=lm.gltf&n={LM_PIXELS}&half=0.5" + ("&noflip=1" if noflip else ""))
    assert [m["name"] for m in r["meshes"]] == ["floor"] and r["meshes"][0]["has_uv1"], r["meshes"]
    return np.array(r["rgb"]).reshape(LM_PIXELS, LM_PIXELS, 3)


@pytest.fixture(scope="module")
def floor_views(lightmap_files):
    ref, X, Z = expected_floor(lightmap_files, LM_PIXELS, 0.5)
    return ref, X, Z, render_floor(lightmap_files), render_floor(lightmap_files, noflip=True)


# Per-pixel bound: the GPU's bilinear weights carry 8 fractional bits (the common texture-unit
# precision, SwiftShader's too), so a filtered value can be off by |neighbour difference| / 256
# <= max / 256 on hardware; 0.005 max covers that with margin (the EXR is float32 as the texture
# is). SwiftShader filters in float: measured max error 6e-7 of the maximum.
LM_TOL = 0.005


def test_three_lightmap_matches_bakes_lightmap(floor_views):
    ref, X, Z, got, _ = floor_views
    m = np.isfinite(ref[..., 0])
    assert m.sum() > 0.8 * LM_PIXELS ** 2
    err = np.abs(got[m] - ref[m]).max()
    assert err <= LM_TOL * ref[m].max(), (err, ref[m].max())


def test_three_lightmap_orientation_in_the_world(floor_views):
    """World-space fact, independent of any UV convention: the light comes from +X / -Z, so the
    floor beside the -X / +Z walls is lit and the floor beside the +X / -Z walls is in shadow."""
    ref, X, Z, got, _ = floor_views
    lum = got.sum(-1)
    lit, shade = lum[(X < -0.2) & (Z > 0.2)].mean(), lum[(X > 0.2) & (Z < -0.2)].mean()
    assert lit > 10 * max(shade, 1e-6), (lit, shade)
    # and the two other quadrants differ: a left/right or front/back flip would move the lit one
    q = [lum[(X * sx > 0.2) & (Z * sz > 0.2)].mean() for sx, sz in ((-1, 1), (1, 1), (-1, -1), (1, -1))]
    assert int(np.argmax(q)) == 0, q


def test_three_lightmap_without_the_exr_row_flip_is_wrong(floor_views):
    """Negative control: EXRLoader returns rows bottom first; without repeat.y = -1, offset.y = 1
    the floor reads the lightmap upside down in UV space, and the comparison must see it."""
    ref, X, Z, _, unflipped = floor_views
    m = np.isfinite(ref[..., 0])
    err = np.abs(unflipped[m] - ref[m])
    assert err.max() > 0.2 * ref[m].max() and (err > LM_TOL * ref[m].max()).mean() > 0.3


# ------------------------------------------------------------------------------ three.js spheres
SPHERE_CELL, SPHERE_COLUMNS, CHAIN_SIZE, DFG_N = 24, 6, 32, 32
SPHERE_ENV = "procedural:axes"


@pytest.fixture(scope="module")
def sphere_setup(tmp_path_factory):
    """bake's chain (GGX, 32^2, linear mapping, 6 levels) and SH2 radiance of a sun-less sky,
    written as generic-ktx2 RGBA16F and BC6H; the DFG table and the grid's settings; bake
    preview's split sum of the same grid from the same products (its chain rounded to half, as
    the RGBA16F file holds it), with E from the same 9 SH coefficients (no window)."""
    from bake.analysis import preview
    from bake.ingest import load
    from bake.products import dfg, irradiance as irr, specular
    from bake.writers.targets import write_for_target

    d = tmp_path_factory.mktemp("spheres")
    env = load(SPHERE_ENV, size=256)
    chain = specular.prefilter(env, CHAIN_SIZE, quality="draft")
    L = irr.sh_project(env, 2)
    for fmt in ("rgba16f", "bc6h"):
        write_for_target(d / f"chain_{fmt}.ktx2", "generic-ktx2", [lv.data for lv in chain.levels], irradiance_sh=L,
                         roughness=chain.roughness, fmt=fmt)
    table, _ = dfg.build(size=DFG_N, kind="single")
    (d / "dfg.bin").write_bytes(np.ascontiguousarray(table, np.float32).tobytes())
    (d / "spheres.json").write_text(json.dumps({
        "cell": SPHERE_CELL, "columns": SPHERE_COLUMNS, "fill": preview.SPHERE_FILL, "dfg_size": DFG_N,
        "metal_f0": list(preview.METAL_F0), "dielectric_f0": preview.DIELECTRIC_F0,
        "albedo": list(preview.DIELECTRIC_ALBEDO)}))
    half = dataclasses.replace(chain, levels=[dataclasses.replace(lv, data=lv.data.astype(np.float16).astype(np.float32))
                                              for lv in chain.levels])
    bc6h = dataclasses.replace(chain, levels=[dataclasses.replace(lv, data=faces)
                                              for lv, faces in zip(chain.levels, bc6h_levels(d / "chain_bc6h.ktx2"))])
    n, mask, col, row = preview.sphere_grid(SPHERE_CELL, SPHERE_COLUMNS)
    E = irr.sh_basis(n[mask], 2) @ irr.sh_irradiance(L, 2)
    split = {k: preview.split_sum(c, table, E, SPHERE_CELL, SPHERE_COLUMNS) for k, c in (("rgba16f", half), ("bc6h", bc6h))}
    # the same split sum read with bake's filament lod mapping: the comparison must tell it apart
    wrong = preview.split_sum(dataclasses.replace(half, mapping="filament"), table, E, SPHERE_CELL, SPHERE_COLUMNS)
    return d, split, mask, col, row, wrong


def bc6h_levels(path):
    """The BC6H blocks of a KTX2 cube as the GPU receives them (KTX 2.0 sec. 3-4: 80-byte header,
    level index of (offset, length, uncompressed length) u64 triples; a level holds its 6 faces in
    order), decoded by OpenImageIO (bake.writers.bc6h.decode_image): (6, h, w, 3) per level."""
    import struct

    from bake.writers.bc6h import decode_image

    raw = path.read_bytes()
    vk, _, w0, _, _, _, faces, nlev, sc = struct.unpack_from("<9I", raw, 12)
    assert (vk, faces, sc) == (143, 6, 0)
    out = []
    for m in range(nlev):
        off, length, _ = struct.unpack_from("<3Q", raw, 80 + 24 * m)
        w = max(1, w0 >> m)
        per = length // 6
        out.append(np.stack([decode_image(raw[off + f * per: off + (f + 1) * per], w, w) for f in range(6)]))
    return out


# Per sphere (2 rows x 6 columns): RMS of three - bake over its pixels, over bake's mean. Both
# read the very texels (the RGBA16F reference chain is bake's rounded to half; the BC6H one is
# the file's blocks decoded by OpenImageIO), the DFG table is float32 and the SH the same 9
# numbers, so what differs is the filtering. The axes environment steps by whole channels at
# every face edge, so the seam rules (bake.resample's lookup vs the GPU's seamless cube filter,
# whose edge and corner texels OpenGL ES 3.0 sec. 3.8.9.1 leaves to the implementation) show on
# the pixels whose footprint crosses a seam: measured <= 0.96 % up to roughness 0.6 (levels >=
# 4x4) and 1.25 % / 2.9 % at 0.8 / 1 (the 2x2 and 1x1 levels, all seam), both formats alike.
# Bounds 1.5 % and 4 %. Read with bake's filament lod instead of its linear one, 4+ spheres
# differ by more than the bound (measured up to 22 %): the comparison sees a wrong mapping.
SPHERE_TOL = {f: np.array([0.015] * 4 + [0.04] * 2) for f in ("rgba16f", "bc6h")}


def sphere_rms(img, ref, mask, col, row):
    """Per sphere: RMS over its pixels and channels of (img - ref), over the mean of ref."""
    out = np.zeros((2, SPHERE_COLUMNS))
    for i in range(2):
        for j in range(SPHERE_COLUMNS):
            m = mask & (row == i) & (col == j)
            out[i, j] = np.sqrt(np.mean((img[m] - ref[m]) ** 2)) / ref[m].mean()
    return out


def render_spheres(d, fmt):
    r = run_page("three_spheres.html", d, f"file=chain_{fmt}.ktx2")
    assert r["gl_error"] == 0 and r["levels"] == 6 and r["sh_convention"] == "radiance", r
    return r, np.array(r["rgb"]).reshape(r["h"], r["w"], 3)[::-1]  # rows top first, as bake's grid


@pytest.mark.parametrize("fmt", ["rgba16f", "bc6h"])
def test_three_spheres_match_bakes_split_sum(sphere_setup, fmt):
    d, split, mask, col, row, wrong = sphere_setup
    r, img = render_spheres(d, fmt)
    assert r["bptc"], "SwiftShader's WebGL2 exposes EXT_texture_compression_bptc (measured): BC6H must be tested"
    assert not img[~mask].any(), "pixels outside the spheres"
    rel = sphere_rms(img, split[fmt], mask, col, row)
    print(fmt, "per-sphere relative RMS difference\n", np.round(rel, 4))
    assert (rel <= SPHERE_TOL[fmt]).all(), (fmt, np.round(rel, 4))
    if fmt == "bc6h":
        print("BC6H's own error in the split sum (decoded vs half chain)\n",
              np.round(sphere_rms(split["bc6h"], split["rgba16f"], mask, col, row), 4))
    bad = sphere_rms(img, wrong, mask, col, row)
    print(fmt, "against the filament lod mapping\n", np.round(bad, 4))
    assert (bad > SPHERE_TOL[fmt]).sum() >= 4, ("a wrong lod mapping would pass", np.round(bad, 4))
