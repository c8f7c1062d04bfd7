"""Babylon.js renders bake's glTF EXT_lights_image_based light (issue 19): bake preview's sphere
grid shaded in headless Chromium from what Babylon's glTF loader made of the file, against bake's
own split sum of the same view.

tools/engines/babylon_spheres.html loads the .gltf in a right-handed scene (where
test_engine_renders.py found bake's world, useRightHandedSystem) and draws the grid with a
ShaderMaterial that reads only the loader's products: scene.environmentTexture (the RawCubeTexture,
RGBD faces decoded by Babylon into half floats) sampled as Babylon's PBR shader samples it
(reflectionMatrix * R, z negated: REFLECTIONMAP_OPPOSITEZ), at Babylon's linear lod
log2(size) r lodGenerationScale with the scale the loader set ((N - 1) / log2(size), so lod =
r (N - 1): the extension's "mips map evenly to roughness" and bake's linear mapping), and the
diffuse from Babylon's own SH evaluation (ShadersInclude/harmonicsFunctions on
env.sphericalPolynomial.preScaledHarmonics, at reflectionMatrix * n with z negated, as its PBR
shader does). The DFG table is bake's (float texture), as in three_spheres.html.

The reference is bake.analysis.preview.split_sum of the chain as the file holds it (bake's PNGs
decoded here with OpenImageIO and Babylon's fromRGBD formula, the images put back into bake's
table by inverting bake.writers.gltf.gltf_faces) and E from the same radiance SH in bake's frame,
so the comparison is of the filtering and shading, not of the 8-bit RGBD quantisation.

What it found: the irradiance coefficients as first written (glTF axes) were evaluated by
Babylon at (x, y, -z): the dielectric row was off by 76-110 % RMS and matched the z-mirrored E to
0.03 %; bake.writers.gltf now writes them z-mirrored (gltf_sh). And texture2D() of the DFG table
after the shader's early return (outside the spheres) read wrong values on rim pixels whose 2x2
quad neighbour is outside (implicit derivatives in non-uniform control flow are undefined, GLSL
ES 3.00 sec. 8.9): the page reads it with textureLod(.., 0).

Also Babylon's own PBRMaterial on sphere meshes (a looser bound, the differences named below).

Two page runs (the ShaderMaterial grid with the cube read back; the PBRMaterial grid in two
modes): the file takes 19 s + the PBR run (~8 s) on a quiet machine, 47 s measured at load
average 19. Skipped when chromium, node or the validators' node_modules are missing, failed
instead under BAKE_REQUIRE_VALIDATORS=1 (test_engine_renders' fixture, imported).
"""

import dataclasses
import json

import numpy as np
import pytest

from tests.writers.test_engine_renders import SPHERE_COLUMNS, _engines_present, run_page, sphere_rms  # noqa: F401 (autouse fixture)
from tests.writers.test_gltf import fromrgbd_babylon, oiio_png

pytestmark = pytest.mark.slow

CELL, COLUMNS, CHAIN_SIZE, DFG_N = 24, SPHERE_COLUMNS, 128, 32  # 128 .. 16: the glTF profile's 4 levels, r = m / 3
ENV = "procedural:axes"  # no symmetry in x, y or z: a mirrored lookup or SH changes the colours


def file_chain(d, gltf):
    """The specular chain as bake's file holds it: every PNG decoded (OpenImageIO, alpha
    unassociated) with Babylon's fromRGBD, the six images of each level put back into bake's
    OpenGL table (the inverse of bake.writers.gltf.gltf_faces: slots +X, -X, +Z, -Z half-turned,
    +-Z swapped). Returns the levels (6, n, n, 3) and the light."""
    from bake.writers.gltf import gltf_faces

    doc = json.loads((d / gltf).read_text())
    light = doc["extensions"]["EXT_lights_image_based"]["lights"][0]
    rot = lambda a: a[::-1, ::-1]  # noqa: E731
    levels = []
    for faces in light["specularImages"]:
        img = [fromrgbd_babylon(oiio_png(d / doc["images"][i]["uri"])) for i in faces]
        table = np.stack([rot(img[0]), rot(img[1]), img[2], img[3], rot(img[5]), rot(img[4])])
        assert all(np.array_equal(a, b) for a, b in zip(gltf_faces(table), img)), "not gltf_faces' inverse"
        levels.append(table)
    return levels, light


@pytest.fixture(scope="module")
def babylon_setup(tmp_path_factory):
    """bake's GGX chain (128^2 down to 16^2, linear mapping: the glTF profile) and SH2 radiance of
    the axes environment, written by write_for_target's glTF path (the one `bake specular
    --target gltf` takes); the DFG table and the grid's settings; bake's split sum of the grid
    from the file's own texels, with E = the irradiance of the same 9 radiance coefficients in
    bake's frame, and the two wrong references of the negative controls."""
    from bake.analysis import preview
    from bake.ingest import load
    from bake.products import dfg, irradiance as irr, specular
    from bake.writers.targets import write_for_target

    d = tmp_path_factory.mktemp("babylon_spheres")
    env = load(ENV, size=256)
    chain = specular.prefilter(env, CHAIN_SIZE, quality="draft", min_size=16)
    assert chain.mapping == "linear" and chain.roughness == pytest.approx([0, 1 / 3, 2 / 3, 1])
    L = irr.sh_project(env, 2)
    write_for_target(d / "spheres.gltf", "gltf", [lv.data for lv in chain.levels], irradiance_sh=L,
                     roughness=chain.roughness)
    table, _ = dfg.build(size=DFG_N, kind="single")
    (d / "dfg.bin").write_bytes(np.ascontiguousarray(table, np.float32).tobytes())
    (d / "spheres.json").write_text(json.dumps({
        "cell": CELL, "columns": COLUMNS, "fill": preview.SPHERE_FILL, "dfg_size": DFG_N,
        "metal_f0": list(preview.METAL_F0), "dielectric_f0": preview.DIELECTRIC_F0,
        "albedo": list(preview.DIELECTRIC_ALBEDO)}))
    levels, light = file_chain(d, "spheres.gltf")
    held = dataclasses.replace(chain, levels=[dataclasses.replace(lv, data=x.astype(np.float32))
                                              for lv, x in zip(chain.levels, levels)])
    n, mask, col, row = preview.sphere_grid(CELL, COLUMNS)
    E_of = lambda normals: irr.sh_basis(normals, 2) @ irr.sh_irradiance(L, 2)  # noqa: E731
    E = E_of(n[mask])
    split = preview.split_sum(held, table, E, CELL, COLUMNS)
    wrong = {  # negative controls: bake's filament lod mapping; the SH evaluated z-mirrored
        "filament lod": preview.split_sum(dataclasses.replace(held, mapping="filament"), table, E, CELL, COLUMNS),
        "z-mirrored SH": preview.split_sum(held, table, E_of(n[mask] * [1.0, 1.0, -1.0]), CELL, COLUMNS)}
    # for the PBRMaterial spheres: Babylon's metallic-workflow diffuse, albedo x (1 - 0.04)
    pbr_ref = preview.split_sum(held, table, E, CELL, COLUMNS,
                                albedo=np.asarray(preview.DIELECTRIC_ALBEDO) * (1 - preview.DIELECTRIC_F0))
    return d, split, wrong, mask, col, row, pbr_ref, light


@pytest.fixture(scope="module")
def babylon_render(babylon_setup):
    d = babylon_setup[0]
    r = run_page("babylon_spheres.html", d, "file=spheres.gltf&dump=1")
    return r, np.array(r["rgb"]).reshape(r["h"], r["w"], 3)[::-1]  # rows top first, as bake's grid


# Per sphere (2 rows x 6 columns): RMS of Babylon - bake over the sphere's pixels, over bake's mean.
# Both read the same texels (Babylon's half-float decode of the PNGs, bake's float64 decode of
# them: <= 2^-11 relative apart) with the same DFG table and the same 9 SH numbers, so what
# differs is the filtering: bake.resample's bilinear lookup and linear blend between levels vs
# the GPU's seamless trilinear cube filtering, which differ on the pixels whose footprint crosses a
# face edge (the axes environment steps by whole channels there; OpenGL ES 3.0 sec. 3.8.9.1 leaves
# the seam texels to the implementation). Measured <= 0.21 % (metal, r = 0, the seams at 128^2)
# and <= 0.04 % for the dielectric row; bound 0.5 %. The same render against the filament lod
# mapping differs by up to 21 % (7 spheres above the bound), against the z-mirrored SH by 53-68 %.
TOL = 0.005


def test_babylon_loader_products(babylon_render, babylon_setup):
    """What the loader made of bake's light: 4 levels of 128^2, lodGenerationScale (N - 1) /
    log2(size) = 3 / 7 (the extension's even mapping), RGBD decoded to a half-float cube,
    identity rotation, intensity 1."""
    r, _ = babylon_render
    light = babylon_setup[-1]
    assert r["gl_error"] == 0
    assert (r["size"], r["levels"]) == (light["specularImageSize"], len(light["specularImages"])) == (CHAIN_SIZE, 4)
    assert r["lodGenerationScale"] == pytest.approx(3 / 7) and r["lodGenerationOffset"] == 0
    assert r["textureType"] == 2 and not r["isRGBD"], "Babylon kept the RGBD bytes: the page would read them undecoded"
    assert r["reflectionMatrix"] == [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1] and r["level"] == 1


def test_babylon_cube_holds_bakes_texels(babylon_render, babylon_setup):
    """The cube Babylon made (read back per level and face) is bake's file decoded: each face's
    rows bottom first in memory (the readback's order), within half-float rounding (2^-11
    relative; 2e-3 of the face's maximum with margin for the decode's pow on the GPU)."""
    r, _ = babylon_render
    d, light = babylon_setup[0], babylon_setup[-1]
    doc = json.loads((d / "spheres.gltf").read_text())
    for m, faces in enumerate(light["specularImages"]):
        for f, i in enumerate(faces):
            want = fromrgbd_babylon(oiio_png(d / doc["images"][i]["uri"]))
            got = np.array(r["faces"][m][f], np.float64).reshape(want.shape[0], want.shape[1], 4)[::-1, :, :3]
            assert np.abs(got - want).max() <= 2e-3 * want.max(), (m, f, np.abs(got - want).max())


def test_babylon_spheres_match_bakes_split_sum(babylon_render, babylon_setup):
    _, split, wrong, mask, col, row, _, _ = babylon_setup
    _, img = babylon_render
    assert not img[~mask].any(), "pixels outside the spheres"
    rel = sphere_rms(img, split, mask, col, row)
    print("Babylon vs bake's split sum, per-sphere relative RMS (metal row, dielectric row)\n", np.round(rel, 4))
    assert (rel <= TOL).all(), np.round(rel, 4)


@pytest.mark.parametrize("mistake", ["filament lod", "z-mirrored SH"])
def test_babylon_comparison_sees_a_mistake(babylon_render, babylon_setup, mistake):
    """Negative controls: the same render against bake's split sum read with the filament lod
    mapping (the metal spheres between levels differ), and against E evaluated at (x, y, -z)
    (what Babylon did with the unmirrored coefficients: every dielectric sphere differs)."""
    _, _, wrong, mask, col, row, _, _ = babylon_setup
    _, img = babylon_render
    bad = sphere_rms(img, wrong[mistake], mask, col, row)
    print(mistake, "\n", np.round(bad, 4))
    if mistake == "filament lod":
        assert (bad > TOL).sum() >= 4, np.round(bad, 4)
    else:
        assert (bad[1] > 10 * TOL).all(), np.round(bad, 4)


# ------------------------------------------------------------------------------ Babylon's PBRMaterial
# The same grid as sphere meshes with Babylon's own PBRMaterial (babylon_spheres.html?pbr=...):
# what a Babylon user gets from bake's file. With the loader's settings ("babylon") Babylon's IBL
# is not a split sum: the loader's cube keeps gammaSpace = true, so the PBR shader applies
# pow(x, 2.2) to the (linear) radiance (GAMMAREFLECTION), it mixes the radiance with the SH
# irradiance by alphaG (MIX_IBL_RADIANCE_WITH_IRRADIANCE) and reads lod = log2(size alpha) x
# lodGenerationScale. With those three undone ("gamma,mix,lod") what remains is Babylon's BRDF LUT
# (its own table, not bake's DFG), its dielectric diffuse, base colour x (1 - 0.04)
# (pbrBlockReflectivity: modelled in the reference below), and the 96-segment mesh's interpolated
# normals (the mirror sphere's colour edges move by a pixel; the mesh also misses 96 rim pixels
# of the grid, left out). Measured per sphere (relative RMS, metal row / dielectric row):
# "gamma,mix,lod" <= 3.7 % / 4.5 % (largest: metal r = 1, the LUT, mean -2.7 %; dielectric r = 0,
# the mirror's edges); bound 6 %. With the loader's settings up to 56 % / 15 %.
PBR_TOL = 0.06
PBR_UNDONE = "gamma,mix,lod"


@pytest.fixture(scope="module")
def babylon_pbr(babylon_setup):
    d = babylon_setup[0]
    res = run_page("babylon_spheres.html", d, f"file=spheres.gltf&pbr=babylon|{PBR_UNDONE}")["results"]
    return {mode: (r, np.array(r["rgb"]).reshape(r["h"], r["w"], 3)[::-1]) for mode, r in res.items()}


def test_babylon_pbr_spheres_near_bakes_split_sum(babylon_pbr, babylon_setup):
    _, _, _, mask, col, row, ref, _ = babylon_setup
    r, img = babylon_pbr[PBR_UNDONE]
    assert r["gl_error"] == 0 and not img[~mask].any()
    covered = mask & (img.sum(-1) > 0)
    assert covered.sum() >= mask.sum() - 12 * 10, "the sphere meshes miss more than the rim"
    rel = sphere_rms(np.where(covered[..., None], img, 0), np.where(covered[..., None], ref, 0), covered, col, row)
    print(f"PBRMaterial ({PBR_UNDONE} undone) vs bake's split sum\n", np.round(rel, 4))
    assert (rel <= PBR_TOL).all(), np.round(rel, 4)


def test_babylon_pbr_with_the_loaders_settings_is_not_a_split_sum(babylon_pbr, babylon_setup):
    """Pinned: with the glTF loader's texture as it is, Babylon's PBR reads the radiance through
    pow(2.2) and mixes it with the irradiance (its defines say so), and the metal spheres with
    r > 0 are off by more than the bound. A change in Babylon (the loader setting gammaSpace =
    false, say) shows up here, and docs/writers.md's advice to Babylon users must follow it."""
    _, _, _, mask, col, row, ref, _ = babylon_setup
    r, img = babylon_pbr["babylon"]
    assert r["loader"] == {"gammaSpace": True, "linearSpecularLOD": False}, r["loader"]
    assert {"#define GAMMAREFLECTION", "#define MIX_IBL_RADIANCE_WITH_IRRADIANCE"} <= set(r["defines"])
    covered = mask & (img.sum(-1) > 0)
    rel = sphere_rms(np.where(covered[..., None], img, 0), np.where(covered[..., None], ref, 0), covered, col, row)
    print("PBRMaterial with the loader's settings vs bake's split sum\n", np.round(rel, 4))
    assert (rel[0, 1:] > PBR_TOL).all(), np.round(rel, 4)
