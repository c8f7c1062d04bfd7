"""Writers of a specular chain by OUT's extension (the table in bake/cli/commands/specular.py's
docstring): .ktx2 / .dds textures, glTF / engine targets, one multi-part .exr, or {level} files.
`plan_output` settles every output setting before anything is baked; `write_chain` writes a
chain by the plan (the specular product's write, bake/products/specular/product.py, calls both).
"""

from dataclasses import dataclass, field, replace
from pathlib import Path

from bake.errors import BakeError, ConfigError
from bake.products import specular as spec
from bake.writers.targets import TARGETS

CUBE_PACKINGS = ("hcross", "vcross", "hstrip", "vstrip", "faces")
TEXTURE_EXTS = (".ktx2", ".dds")
GLTF_EXTS = (".gltf", ".glb")
SPEC_FORMATS = ("rgba16f", "rgba32f", "b10g11r11", "e5b9g9r9", "bc6h")
EXR_FORMATS = ("rgba16f", "rgba32f")  # the multi-part EXR: half or float channels
SH_FRAME = spec.SH_FRAME


@dataclass
class Plan:
    """What to write, settled before anything is baked (a bad setting fails in milliseconds)."""

    kind: str  # "levels" ({level} pattern), "exr", "texture", "target"
    mapping: str
    min_size: int
    target: object = None
    fmt: str = None
    options: dict = field(default_factory=dict)


def plan_output(out, *, size, layout, lobe, mapping, min_size, target, fmt, zstd, dds_header, packing,
                intensity, rotation, bc6h=None):
    """Check every output setting against OUT's extension and the target; returns a Plan."""
    ext = Path(out).suffix.lower()
    gltf_only = {"--intensity": intensity is not None, "--rotation": rotation is not None}
    tex_only = {"--zstd": zstd, "--dds-header": dds_header is not None}

    def refuse(flags, why):
        given = [k for k, v in flags.items() if v]
        if given:
            raise ConfigError(out, f"{', '.join(given)} {why}")

    if "{level}" in out or ext == ".exr":
        if target:
            raise ConfigError("--target", f"target {target!r} writes {TARGETS[target].container}, not {ext or out!r}")
        refuse({**gltf_only, **tex_only}, "only apply to .ktx2 / .dds / .gltf / .glb output")
        if "{level}" in out:
            if fmt:
                from bake.writers.image import pixel_type

                if fmt not in EXR_FORMATS:
                    raise ConfigError("--format", f"one file per level holds {' or '.join(EXR_FORMATS)} pixels, not {fmt} "
                                                  f"(write .ktx2 or .dds for it)")
                pixel_type(out, fmt)
            return Plan("levels", mapping or "linear", min_size or 1, fmt=fmt)
        if fmt and fmt not in EXR_FORMATS:
            raise ConfigError("--format", f"the multi-part EXR holds {' or '.join(EXR_FORMATS)}, not {fmt} (write .ktx2 or .dds for it)")
        if "{face}" in out or packing == "faces":
            raise ConfigError(out, "one file per cube face needs {level} in OUT as well (e.g. spec_{level}_{face}.exr)")
        return Plan("exr", mapping or "linear", min_size or 1, fmt=fmt or "rgba16f")
    if packing:
        raise ConfigError("--packing", f"{ext} stores cube faces as a texture (--packing is for .exr and image files)")
    if ext in GLTF_EXTS and not target:
        target = "gltf"  # a glTF IBL is only ever the extension's profile
    if target:
        from bake.writers.targets import chain_sizes, get_target

        t = get_target(target)
        containers = GLTF_EXTS if t.name == "gltf" else (t.container,)
        if ext not in containers:
            raise ConfigError(out, f"target {t.name} writes {' or '.join(containers)} (expected OUT to end in it, got {ext or 'no extension'!r})")
        if layout != "cube":
            raise ConfigError("--layout", f"target {t.name} takes a cube map (expected --layout cube, got {layout})")
        if t.name != "gltf":
            refuse(gltf_only, f"only apply to glTF output (target {t.name})")
        if t.name == "gltf" and (fmt or zstd or dds_header):
            raise ConfigError("--format", "glTF images are RGBD PNGs (no --format, --zstd or --dds-header)")
        if t.name == "gltf" and size & (size - 1):
            raise ConfigError("--size", f"{size} is not a power of two (EXT_lights_image_based requires one)")
        if t.roughness_mapping == "engine":
            if lobe != "ggx":
                raise ConfigError("--lobe", f"target {t.name} prefilters the radiance itself (expected --lobe ggx, got {lobe})")
            if mapping or min_size not in (None, size):
                raise ConfigError("--mapping", f"target {t.name} takes mip 0 only and builds its own chain (no --mapping / --min-size)")
            return Plan("target", "linear", size, target=t, fmt=fmt, options=_tex_options(ext, zstd, dds_header, bc6h))
        if mapping and mapping != t.roughness_mapping:
            raise ConfigError("--mapping", f"target {t.name} reads mips with the {t.roughness_mapping} mapping, not {mapping}")
        return Plan("target", t.roughness_mapping, min_size or chain_sizes(size, t)[-1], target=t, fmt=fmt,
                    options=_tex_options(ext, zstd, dds_header, bc6h))
    if ext in TEXTURE_EXTS:
        refuse(gltf_only, "only apply to .gltf / .glb output")
        return Plan("texture", mapping or "linear", min_size or 1, fmt=fmt or "rgba16f",
                    options=_tex_options(ext, zstd, dds_header, bc6h))
    raise ConfigError(out, f"unknown output extension {ext or '(none)'!r} (expected .ktx2, .dds, .gltf, .glb, .exr, "
                           f"or {{level}} in OUT for one image per level)")


def _tex_options(ext, zstd, dds_header, bc6h):
    from bake.writers.texture import check_container_options

    check_container_options(ext, zstd, dds_header)
    opts = {}
    if zstd:
        opts["supercompress"] = "zstd"
    if dds_header:
        opts["dds_header"] = dds_header
    if bc6h:  # the BC6H encoder's profile (bake.writers.bc6h; only with the bc6h format)
        opts["bc6h_profile"] = bc6h
    return opts


def chain_metadata(chain, radiance_sh):
    """KTX2 key/value data (project keys) describing a chain and its irradiance SH."""
    md = {"bake.lobe": chain.lobe, "bake.roughness_mapping": chain.mapping,
          "bake.roughness": [float(r) for r in chain.roughness], "bake.alpha": [float(a) for a in chain.alpha]}
    md.update(error_metadata(chain))
    if radiance_sh is not None:
        md["bake.sh"] = {"convention": "radiance", "frame": SH_FRAME, "order": 2,
                         "coefficients": [[float(v) for v in row] for row in radiance_sh]}
    return md


def error_metadata(chain):
    """KTX2 key/value data of the chain's estimated relative RMSE per level (bake.products.specular:
    0 for the mirror and the exact convolution) and the --max-error it was baked for; none for a
    chain that does not know its error."""
    if chain.error is None:
        return {}
    md = {"bake.error": [float(e) for e in chain.error]}
    if chain.max_error is not None:
        md["bake.max_error"] = float(chain.max_error)
    return md


def write_chain(out, chain, packing=None, exposure=0.0, *, plan=None, sh=None, overrange="error", intensity=None,
                rotation=None, fmt=None):
    """Write a SpecularChain to `out` (see the module docstring). `sh`: the input's order-2
    radiance SH (9, 3) in SH_FRAME (the specular product stores it with the chain), for the
    key/value data of .ktx2 output, the .json of an engine target and a glTF light's irradiance;
    `fmt` is the texel format when no `plan` is given. Returns the files written."""
    from bake.writers.texture import write_texture
    from bake.writers.targets import write_for_target

    if plan is None:
        plan = plan_output(out, size=chain.levels[0].width, layout=chain.layout, lobe=chain.lobe, mapping=None,
                           min_size=None, target=None, fmt=fmt, zstd=False, dds_header=None, packing=packing,
                           intensity=intensity, rotation=rotation)
    if plan.kind == "levels":
        from bake.writers.envmap import write_envmap
        from bake.writers.image import fit_pixels, pixel_type

        # Every level is checked before the first file is written: the set never stops half done.
        dtype = pixel_type(out, plan.fmt)
        levels = [replace(lv, data=fit_pixels(out, lv.data, dtype=dtype, overrange=overrange)) for lv in chain.levels]
        from bake.fileio import atomic_set

        files = []
        with atomic_set():  # every level (and face) file is renamed into place together, or none is
            for lev, level_env in enumerate(levels):
                files += write_envmap(out.replace("{level}", str(lev)), level_env, packing=packing, exposure=exposure,
                                      fmt=plan.fmt, overrange=overrange)
        return files
    if plan.kind == "exr":
        _write_multipart(out, chain, packing or "hcross", plan.fmt, overrange)
        return [out]
    kind = "cube" if chain.layout == "cube" else "2d"
    levels = chain.arrays() if kind == "cube" else [a[0] for a in chain.arrays()]
    if plan.kind == "texture":
        return [str(p) for p in write_texture(out, levels, kind=kind, fmt=plan.fmt, metadata=chain_metadata(chain, sh),
                                              overrange=overrange, **plan.options)]
    t = plan.target
    if t.name == "gltf":
        from bake.products.irradiance import gltf_irradiance_coefficients

        if sh is None:
            raise ConfigError(out, "a glTF image-based light needs the input's radiance SH for its irradiance")
        return [str(p) for p in write_for_target(
            out, t, levels, irradiance_sh=gltf_irradiance_coefficients(sh, SH_FRAME), sh_convention="ext-irradiance",
            overrange=overrange, intensity=1.0 if intensity is None else intensity,
            rotation=rotation or (0.0, 0.0, 0.0, 1.0),
            extras={"bake": {"lobe": chain.lobe, "roughness": chain.roughness, "sizes": [lv.width for lv in chain.levels]}})]
    md = {"bake.lobe": chain.lobe, "bake.alpha": [float(a) for a in chain.alpha], **error_metadata(chain)}
    return [str(p) for p in write_for_target(out, t, levels, irradiance_sh=sh, roughness=chain.roughness,
                                             sh_convention="radiance", overrange=overrange, fmt=plan.fmt,
                                             metadata=md, **plan.options)]


def _write_multipart(path, chain, packing, fmt="rgba16f", overrange="error"):
    import numpy as np

    from bake.fileio import atomic_path
    from bake.layouts import cube
    from bake.writers.image import image_spec, write_oiio
    from bake.writers.packing import FORMATS, apply_range_policy

    images, specs = [], []
    for lev, env in enumerate(chain.levels):
        img = cube.pack(env.data, packing) if chain.layout == "cube" else env.data[0]
        images.append(np.ascontiguousarray(img, dtype=np.float32))
    # half channels: the same range policy as every other writer (no value silently becomes inf).
    # Its float64 pass only runs when a level is not plainly in range: min/max in float32 are
    # exact for the bounds (NaN fails the comparisons and so takes the full check).
    lo, hi = max(FORMATS[fmt].lo[:3]), min(FORMATS[fmt].hi[:3])
    if not all(lo <= lev.data.min() and lev.data.max() <= hi for lev in chain.levels):
        flat = np.concatenate([im.reshape(-1, 3) for im in images])
        apply_range_policy(flat, FORMATS[fmt], overrange=overrange, where=path)
    if overrange == "clamp":
        hi = FORMATS[fmt].hi[0]
        images = [np.clip(im, -hi, hi) for im in images]
    for lev, img in enumerate(images):
        s = image_spec(img.shape[1], img.shape[0], 3, "half" if fmt == "rgba16f" else "float", exr=True)
        s.attribute("name", f"level{lev}")  # one part per level (write_oiio gives them level 0's display window)
        s.attribute("bake:layout", chain.layout)
        if chain.layout == "cube":
            s.attribute("bake:packing", packing)
        s.attribute("bake:level", lev)
        s.attribute("bake:levels", len(chain.levels))
        s.attribute("bake:roughness", float(chain.roughness[lev]))
        s.attribute("bake:alpha", float(chain.alpha[lev]))
        s.attribute("bake:mapping", chain.mapping)
        s.attribute("bake:lobe", chain.lobe)
        s.attribute("bake:samples", int(chain.samples[lev]))
        if chain.error is not None:  # the level's estimated relative RMSE (bake.products.specular)
            s.attribute("bake:error", float(chain.error[lev]))
        specs.append(s)
    try:
        with atomic_path(path) as tmp:
            write_oiio(tmp, images, specs, mode="subimages", where=path)  # one part per level
    except OSError as exc:
        raise BakeError(path, f"cannot write: {exc.strerror or exc} (no partial file was left)") from exc
