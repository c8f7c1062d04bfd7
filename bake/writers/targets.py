"""`--target` profiles: what each engine expects, and one `write_for_target` that writes it.

A profile picks the container, the texel format, the face orientation, the mip <-> roughness
mapping (the names of bake.products.specular.MAPPINGS) and the SH convention. Facts looked up in
an engine's source are cited on the line that uses them; anything not verified is marked so.

Face orientation: every profile here consumes the project's own cube faces (+X,-X,+Y,-Y,+Z,-Z,
OpenGL / KTX2 table, bake.kernels.layouts) unchanged in the texture, except glTF, whose images
bake.writers.gltf writes in the frame of the extension's reference loader (Babylon.js), OpenEXR envmap=cube,
which bake.writers.exr reorients to OpenEXR's own table, and three.js, which samples every
CubeTexture at (-x, y, z) of the world direction (WebGLBackground.js flipEnvMap = -1; the cube
shader reads textureCube(envMap, vec3(flipEnvMap * dir.x, dir.yz)); PMREMGenerator's fromCubemap
likewise): its profile writes the X-mirrored table C'(g) = C(-gx, gy, gz), i.e. the +-X faces
swapped and every face mirrored left-right (`mirror_x`), so three.js shows bake's world
(tests/writers/test_engine_renders.py renders it). Engines with other world axes (Unreal's
Z-up, Unity's left-handed Y-up) are reached with the light's rotation, not by re-ordering faces.

SH conventions (9 x 3, order l00, l1-1, l10, l11, l2-2, l2-1, l20, l21, l22):
  radiance          coefficients of radiance L, real orthonormal basis, no Condon-Shortley phase
                    (the project's kernels/sh.py basis; also three.js SphericalHarmonics3, whose
                    getAt uses +0.488603 y for coefficient 1)
  ext-irradiance    irradiance E = A_l L_lm (Ramamoorthi & Hanrahan 2001, eq. 8), with the
                    Condon-Shortley phase of Babylon.js's basis (bake.writers.gltf)
  filament          Filament IndirectLight::Builder::irradiance(3, sh): "pre-convolved by <n.l>,
                    pre-multiplied by the Lambertian 1/pi and pre-scaled by the reconstruction
                    factors" (filament/include/filament/IndirectLight.h)
  none              the engine computes its own diffuse term from the cube map

BC6H: `write_for_target(..., fmt="bc6h", bc6h_profile=...)` writes any texture target's chain as
BC6H blocks (bake.writers.bc6h). No target here defaults to it: a target whose engine expects
BC6H says so in its definition (fmt "bc6h", and bc6h_profile for an encoder profile other than
bake.writers.bc6h.DEFAULT_PROFILE); until one does, BC6H is the caller's choice.
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bake.errors import ConfigError


@dataclass(frozen=True)
class Target:
    name: str
    container: str  # extension of the main output
    fmt: str  # texel format (bake.writers.packing.FORMATS) or "rgbd-png"
    roughness_mapping: str  # bake.products.specular.MAPPINGS name, or "engine" (it prefilters itself)
    sh_convention: str
    face_orientation: str
    min_face: int  # the chain stops at this face size (1 = full chain)
    dds_header: str = "dx10"
    bc6h_profile: str = None  # the BC6H encoder profile when the format is bc6h (None: bc6h.DEFAULT_PROFILE)
    mirror_x: bool = False  # write C'(g) = C(-gx, gy, gz): the engine samples its cubes X-mirrored
    notes: str = ""
    cite: str = ""


TARGETS = {t.name: t for t in (
    Target("gltf", ".glb", "rgbd-png", "linear", "ext-irradiance", "Babylon.js frame: z-mirrored, images upside down", 16,
           notes="EXT_lights_image_based: mips map evenly to roughness 0..1; the smallest mip ~16x16 is roughness 1",
           cite="KhronosGroup/glTF extensions/2.0/Vendor/EXT_lights_image_based/README.md; Babylon.js "
                "EXT_lights_image_based loader: lodGenerationScale = (N - 1) / log2(specularImageSize)"),
    Target("filament", ".ktx2", "rgba16f", "filament", "filament", "OpenGL/KTX2 (unchanged)", 16,
           notes="Filament's IBL reads lod = iblRoughnessOneLevel * r (2 - r); cmgen's chain stops at 16x16 "
                 "(roughness 1). Filament's own tools write KTX1; its ktxreader reads KTX2 (unverified for "
                 "uncompressed float formats)",
           cite="google/filament shaders/src/light_indirect.fs (perceptualRoughnessToLod)"),
    Target("three", ".ktx2", "rgba16f", "engine", "radiance", "X-mirrored: +-X swapped, faces mirrored left-right", 1,
           mirror_x=True,
           notes="three.js builds its own PMREM from an environment (PMREMGenerator); r187 KTX2Loader returns an "
                 "uncompressed KTX2 cube as a 2D DataTexture, so write a lat-long (.exr/.hdr) for it instead; "
                 "SH goes to LightProbe.sh (SphericalHarmonics3)",
           cite="three.js examples/jsm/loaders/KTX2Loader.js (r187); src/math/SphericalHarmonics3.js; "
                "src/renderers/webgl/WebGLBackground.js (flipEnvMap)"),
    Target("unity", ".dds", "rgba16f", "unity", "radiance", "OpenGL/KTX2 (unchanged)", 1,
           notes="Unity reads mip = UNITY_SPECCUBE_LOD_STEPS * r (1.7 - 0.7 r) with LOD_STEPS = 6 (7 mips); "
                 "SH convention of SphericalHarmonicsL2 not verified",
           cite="Unity SRP core ShaderLibrary/ImageBasedLighting.hlsl (PerceptualRoughnessToMipmapLevel)"),
    Target("unreal", ".dds", "rgba16f", "engine", "none", "OpenGL/KTX2 (unchanged); Unreal is Z-up", 1,
           dds_header="legacy",
           notes="A Sky Light / Reflection Capture with a specified cubemap is prefiltered by Unreal itself "
                 "(mip from roughness: ROUGHEST_MIP 1, ROUGHNESS_MIP_SCALE 1.2), so write the unfiltered "
                 "radiance; legacy D3DFMT header for older importers (unverified which UE versions need it)",
           cite="Unreal Engine Shaders/Private/ReflectionEnvironmentShared.ush "
                "(ComputeReflectionCaptureMipFromRoughness)"),
    Target("generic-ktx2", ".ktx2", "rgba16f", "linear", "radiance", "OpenGL/KTX2 (unchanged)", 1,
           notes="KVD keys bake.roughness_mapping, bake.roughness (per mip) and bake.sh describe the content",
           cite="KTX 2.0 specification (KTXorientation rd, face order)"),
    Target("generic-dds", ".dds", "rgba16f", "linear", "radiance", "OpenGL/KTX2 (unchanged)", 1,
           notes="DDS has no metadata block: roughness mapping and SH go to a .json beside it",
           cite="Microsoft DDS programming guide (cube face order)"),
)}


# |K_lm| of the real SH basis, i.e. the polynomial factors in Filament's shader
# (Irradiance_SphericalHarmonics: sh[0] + sh[1] y + sh[2] z + sh[3] x + sh[4] yx + sh[5] yz
#  + sh[6] (3z^2 - 1) + sh[7] zx + sh[8] (x^2 - y^2); filament shaders/src/light_indirect.fs)
_K_ABS = np.array([0.282095, 0.488603, 0.488603, 0.488603, 1.092548, 1.092548, 0.315392, 1.092548, 0.546274])
# Ramamoorthi & Hanrahan 2001, eq. 8
_A_HAT = np.array([np.pi] + [2 * np.pi / 3] * 3 + [np.pi / 4] * 5)


def filament_sh(radiance_sh):
    """Radiance SH (project basis, no Condon-Shortley phase) -> Filament's pre-scaled irradiance
    SH: c_i = L_i A_l / pi |K_i| (CubemapSH::computeSH(irradiance) then preprocessSHForShader,
    filament libs/ibl/src/CubemapSH.cpp; the phase cancels between Filament's basis and its
    signed factors)."""
    L = np.asarray(radiance_sh, dtype=np.float64)
    if L.shape != (9, 3):
        raise ConfigError("irradiance", f"SH coefficients have shape {L.shape} (expected (9, 3))")
    return L * (_A_HAT / np.pi * _K_ABS)[:, None]


def get_target(name):
    if name not in TARGETS:
        raise ConfigError("--target", f"unknown target {name!r} (expected one of {', '.join(TARGETS)})")
    return TARGETS[name]


def chain_sizes(size, target):
    """Face sizes of the specular chain a target wants for a mip-0 face size."""
    t = get_target(target) if isinstance(target, str) else target
    if t.roughness_mapping == "engine":
        return [size]
    out = [size]
    while out[-1] > max(1, t.min_face):
        out.append(out[-1] // 2)
    return out


def target_table_markdown():
    """The README table (docs/writers.md)."""
    rows = ["| target | container | format | faces | roughness mapping | SH | source |", "|---|---|---|---|---|---|---|"]
    for t in TARGETS.values():
        rows.append(f"| `{t.name}` | {t.container} | {t.fmt} | {t.face_orientation} | {t.roughness_mapping} "
                    f"| {t.sh_convention} | {t.cite} |")
    return "\n".join(rows)


def mirror_x(faces):
    """The X-mirrored table of a cube (6, h, w, ...) in bake's face order (+X, -X, +Y, -Y, +Z, -Z;
    OpenGL table: +-X faces have sc = -+z, tc = -y; +-Y sc = x; +Z sc = x; -Z sc = -x): the texel
    at g holds the radiance along (-gx, gy, gz). x -> -x maps face +X to -X and back with the
    same (y, z), where sc changes sign, and keeps every other face, whose sc is +-x: so the +-X
    faces swap and every face's columns reverse."""
    f = np.asarray(faces)
    return np.ascontiguousarray(f[[1, 0, 2, 3, 4, 5]][:, :, ::-1])


def write_for_target(path, target, specular_levels, *, irradiance_sh=None, roughness=None, sh_convention="radiance",
                     overrange="error", fmt=None, supercompress=None, dds_header=None, metadata=None, bc6h_profile=None,
                     **extra):
    """Write a specular chain (+ SH) the way `target` expects. `irradiance_sh` is (9, 3) in
    `sh_convention` ("radiance": the project's basis, converted here where the target needs it);
    `roughness` is the per-mip perceptual roughness the chain was built with. `fmt`,
    `supercompress`, `dds_header` override the profile's texture choices, and `bc6h_profile` the
    BC6H encoder's profile when the format (given, or the profile's) is bc6h (given with another
    format, it is an error: bake.writers.packing.check_bc6h_profile); `metadata` adds keys
    (KTX2 key/value data, the .json beside a generic-dds file). `extra` goes to write_gltf_ibl
    (intensity, rotation, name, extras). Returns the paths."""
    t = get_target(target) if isinstance(target, str) else target
    path = Path(path)
    sh = None if irradiance_sh is None else np.asarray(irradiance_sh, dtype=np.float64)
    if t.name == "gltf":
        from bake.writers.gltf import radiance_sh_to_irradiance, write_gltf_ibl

        if sh is None:
            raise ConfigError("--target gltf", "EXT_lights_image_based needs irradiance SH (expected 9 x 3 coefficients)")
        if sh_convention == "radiance":
            sh = radiance_sh_to_irradiance(sh, condon_shortley=False)
        elif sh_convention != "ext-irradiance":
            raise ConfigError("sh_convention", f"cannot convert {sh_convention!r} for glTF (expected radiance or ext-irradiance)")
        if fmt not in (None, t.fmt) or supercompress or dds_header or bc6h_profile is not None:
            raise ConfigError("--target gltf", f"glTF images are {t.fmt} (no --format, --bc6h, --zstd or --dds-header)")
        return write_gltf_ibl(path, specular_levels, sh, overrange=overrange, **extra)
    if extra:
        raise ConfigError(f"--target {t.name}", f"{', '.join(sorted(extra))} only apply to glTF output")
    if sh is not None and t.sh_convention == "filament":
        if sh_convention != "radiance":
            raise ConfigError("sh_convention", f"cannot convert {sh_convention!r} for Filament (expected radiance)")
        sh, sh_convention = filament_sh(sh), "filament"
    from bake.writers.texture import write_texture

    md = {**(metadata or {}), "bake.roughness_mapping": t.roughness_mapping, "bake.target": t.name}
    if roughness is not None:
        md["bake.roughness"] = [float(r) for r in roughness]
    if sh is not None and t.sh_convention != "none":
        md["bake.sh"] = {"convention": sh_convention, "coefficients": sh.tolist()}
    opts = {"dds_header": dds_header or t.dds_header} if path.suffix.lower() == ".dds" else {}
    fmt = fmt or t.fmt
    if bc6h_profile is None and fmt == "bc6h":
        bc6h_profile = t.bc6h_profile  # the target's own, when its definition names one
    if t.mirror_x:
        specular_levels = [mirror_x(lv) for lv in specular_levels]
    paths = write_texture(path, specular_levels, kind="cube", fmt=fmt, metadata=md, overrange=overrange,
                          supercompress=supercompress, bc6h_profile=bc6h_profile, **opts)
    if path.suffix.lower() == ".dds":
        from bake.fileio import write_output

        side = path.with_suffix(".json")
        write_output(side, (json.dumps(md, indent=1) + "\n").encode("utf-8"))
        paths = paths + [side]
    return paths
