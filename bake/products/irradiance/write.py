"""Writers of an irradiance product by OUT's extension (bake/cli/commands/irradiance.py's docstring):
the JSON document or the C header of every basis (bake/writers/tables.py) with each requested map
beside it as <stem>.<basis>.exr, or a map alone in OUT (.ktx2 .dds, .exr, .hdr .pfm .tif).

A map goes through the one range policy (--overrange) and is written as a texture where the
container has a cube map (.ktx2 / .dds: a cube, or a 2D octahedral texture; .exr: OpenEXR
envmap=cube, bake.writers.texture) and as a plain image otherwise (.hdr .pfm .tif, and an
octahedral .exr: OpenEXR has no octahedral envmap). `--format bc6h` (.ktx2 / .dds only) stores
BC6H blocks, `bc6h` picking the encoder profile (bake.writers.bc6h.PROFILES).
"""

from pathlib import Path

import numpy as np

from bake.errors import ConfigError
from bake.products import EXR_FORMATS

HEADER_NAME = "bake_irradiance"
IMAGE_EXTS = (".exr", ".hdr", ".pfm", ".tif", ".tiff")
TEXTURE_EXTS = (".ktx2", ".dds")
TABLE_EXTS = (".json", ".h")
MAP_FORMATS = ("rgba16f", "rgba32f", "b10g11r11", "e5b9g9r9", "bc6h")
UNITS = "irradiance E = int L max(n.w, 0) dw, not divided by pi (radiance where named)"


def map_container(out, basis):
    """"texture" (.ktx2 .dds, and .exr for a cube map) or "envmap" (a plain image) for a map in `out`."""
    ext = Path(out).suffix.lower()
    if ext in TEXTURE_EXTS or (ext == ".exr" and basis == "cube"):
        return "texture"
    return "envmap"


def check_output(out, names, fmt=None, zstd=False, dds_header=None, bc6h=None):
    """Every output setting against OUT's extension and the bases, before anything is baked."""
    from bake.products.irradiance import MAP_BASES

    ext = Path(out).suffix.lower()
    maps = [n for n in names if n in MAP_BASES]
    if ext in IMAGE_EXTS or ext in TEXTURE_EXTS:
        if len(names) != 1 or not maps:
            raise ConfigError(out, f"an image holds one irradiance map (expected --basis cube or octahedral, got {','.join(names)})")
        as_texture = map_container(out, maps[0]) == "texture"
    elif ext in TABLE_EXTS:
        as_texture = False
    else:
        raise ConfigError(out, f"unknown output extension {ext!r} (expected .json, .h, or .ktx2/.dds/.exr/.hdr for a map)")
    if (zstd or dds_header) and not as_texture:
        raise ConfigError(out, "--zstd and --dds-header apply to a .ktx2 / .dds map")
    if fmt and not as_texture:
        from bake.writers.image import pixel_type

        if not maps:
            raise ConfigError("--format", "applies to an irradiance map (expected --basis cube or octahedral with it)")
        if fmt not in EXR_FORMATS:
            raise ConfigError("--format", f"an image map holds {' or '.join(EXR_FORMATS)}, not {fmt} "
                                          f"(write .ktx2 or .dds for it)")
        pixel_type(out if ext in IMAGE_EXTS else "map.exr", fmt)
    from bake.writers.texture import check_container_options

    check_container_options(ext, zstd, dds_header)
    if ext == ".exr" and fmt not in (None, "rgba16f", "rgba32f"):
        raise ConfigError("--format", f"OpenEXR holds half or float channels, not {fmt} (expected rgba16f or rgba32f)")
    from bake.writers.bc6h import check_pairing

    check_pairing(fmt, bc6h)


def write_map(out, basis, env, fmt=None, overrange="error", zstd=False, dds_header=None, bc6h=None):
    """Write one irradiance map (an EnvMap, a single mip) by OUT's extension. Returns the paths."""
    from bake.writers.envmap import write_envmap
    from bake.writers.texture import write_texture

    out = str(out)
    if map_container(out, basis) == "envmap":
        return [str(p) for p in write_envmap(out, env, fmt=fmt, overrange=overrange)]
    kind = "cube" if env.layout == "cube" else "2d"
    level = env.data if kind == "cube" else env.data[0]
    opts = {}
    if Path(out).suffix.lower() == ".dds":
        opts["dds_header"] = dds_header or "dx10"
    md = {"bake.product": f"irradiance {basis}", "bake.units": "irradiance E, not divided by pi"}
    return [str(p) for p in write_texture(out, [level], kind=kind, fmt=fmt or "rgba16f", metadata=md,
                                          supercompress="zstd" if zstd else None, overrange=overrange,
                                          bc6h_profile=bc6h, **opts)]


def report_rows(meta):
    """The report of a build with `report` on (bake.products.irradiance.report): its rows, each
    with the seconds its basis took (kept apart in meta["seconds"]: timings are no part of the
    cached entry). None without a report."""
    if "report" not in meta:
        return None
    seconds = meta.get("seconds", {})
    return [dict(row, seconds=seconds.get(row["basis"], 0.0)) for row in meta["report"]]


def write_irradiance(out, maps, meta, *, source_label=None, fmt=None, overrange="error", zstd=False, dds_header=None,
                     report=None, map_names="name", bc6h=None):
    """Write the product: a map alone in OUT, or the table of every basis (`meta["bases"]`) with
    each map of `maps` ({basis: EnvMap}) beside it as <stem>.<basis>.exr. The table names a map
    by its file name (`map_names="name"`: it sits beside the table) or by its path as written
    (`"path"`, the command line's). `report`: rows to add to a .json (bake irradiance --report).
    Every file of the set is renamed into place together, or none is. `bc6h`: the BC6H encoder's
    profile with fmt "bc6h" (bake.writers.bc6h.PROFILES; default basic). Returns the paths."""
    from bake.fileio import atomic_set
    from bake.writers import tables

    given, out = str(out), Path(out)
    ext = out.suffix.lower()
    doc = {"input": source_label or "", **{k: v for k, v in meta.items() if k not in ("maps", "report", "seconds")}}
    doc["bases"] = {n: dict(b) for n, b in meta["bases"].items()}  # the "file" of a map goes in the copy
    files = []
    with atomic_set():
        for name, env in maps.items():
            target = Path(given) if ext not in TABLE_EXTS else out.with_name(f"{out.stem}.{name}.exr")
            files += write_map(given if ext not in TABLE_EXTS else target, name, env, fmt, overrange, zstd, dds_header,
                               bc6h)
            doc["bases"][name]["file"] = target.name if map_names == "name" else str(target)
        if ext == ".json":
            if report is not None:
                doc["report"] = report
            tables.write_json(out, doc)
            files.append(given)
        elif ext == ".h":
            h_arrays, notes = header_arrays(doc)
            tables.write_c_header(out, HEADER_NAME, h_arrays, header_conventions(doc, notes))
            files.append(given)
    return files


def header_arrays(doc):
    """The C header's arrays and their one-line meanings (bake.writers.tables.write_c_header names
    them BAKE_IRRADIANCE_<KEY>, row-major, with _DIM<n> #defines)."""
    arrays, notes = {}, {}

    def put(key, rows, note):
        arrays[key] = np.asarray(rows, dtype=np.float64)
        notes[key] = note

    for name, b in doc["bases"].items():
        if name.startswith("sh"):
            put(f"{name}_radiance", b["radiance"], f"radiance SH L_lm, {b['convention']}")
            put(f"{name}_irradiance", b["irradiance"], f"E_lm = window_l A_l L_lm (window {b['window']['kind']})")
            put(f"{name}_shader", b["shader"]["constants"],
                f"albedo * sum_i c_i p_i(n), p_i = {', '.join(b['shader']['polynomials'])}")
        elif name == "ambient_cube":
            put(name, b["irradiance"], "ambient cube +x -x +y -y +z -z (irradiance, least squares)")
        elif name == "hl2":
            put(f"{name}_irradiance", b["irradiance"], "Half-Life 2 basis E_k at m_k (point-sampled)")
            put(f"{name}_tangent_frame", b["tangent_frame"], "rows: tangent, bitangent, normal in the output frame")
        elif name == "hemisphere":
            put(name, [b["radiance"]["sky"], b["radiance"]["ground"]],
                "rows sky, ground radiance; E = pi((1+cos)/2 sky + (1-cos)/2 ground)")
        elif name == "ahd":
            put(name, [b["ambient"], b["directional"], b["direction"]], "rows ambient E, directional E, direction")
        elif name.startswith("sg"):
            put(f"{name}_weights", b["weights"], f"SG weights, sharpness {b['sharpness']:.9g}")
            put(f"{name}_directions", b["directions"], "SG lobe directions in the output frame")
        elif name.startswith("hbasis"):
            put(name, b["irradiance"], f"H-basis coefficients of E over the hemisphere of normal {b['normal']}")
    return arrays, notes


def header_conventions(doc, notes, prefix=HEADER_NAME):
    lines = ["E = irradiance, NOT divided by pi; Lambert radiance = albedo * E / pi.",
             f"Source: {doc.get('input', '')}; frame: {doc.get('frame', '')} (docs/irradiance.md).", ""]
    lines += [f"{prefix.upper()}_{key.upper()}: {note}" for key, note in notes.items()]
    return "\n".join(lines)
