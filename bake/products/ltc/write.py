"""Writers of the LTC tables by OUT's extension (bake/cli/commands/ltc.py's docstring):
.json / .h hold both tables; .exr / .dds / .ktx2 one table each, `{table}` in OUT."""

from pathlib import Path

from bake.errors import FormatError

TABLE_EXTS = (".json", ".h")
TEXTURE_EXTS = (".exr", ".dds", ".ktx2")


def write_tables(out, ltc1, ltc2, meta, fmt="rgba32f", overrange="error"):
    """Write both tables by `out`'s extension (module docstring). Returns the paths written."""
    from bake.writers import tables

    ext = Path(out).suffix.lower()
    conventions = "\n".join(f"{k}: {v}" for k, v in meta["conventions"].items())
    if ext == ".json":
        if "{table}" in out:
            raise FormatError(out, "a JSON file holds both tables (expected no {table} in OUT)")
        tables.write_json(out, {**meta, "ltc_1": ltc1, "ltc_2": ltc2})
        return [out]
    if ext == ".h":
        if "{table}" in out:
            raise FormatError(out, "a header holds both tables (expected no {table} in OUT)")
        tables.write_c_header(out, "bake_ltc", {"ltc_1": ltc1, "ltc_2": ltc2}, conventions)
        return [out]
    if ext not in TEXTURE_EXTS:
        raise FormatError(out, f"unknown extension {ext!r} (expected one of {' '.join(TABLE_EXTS + TEXTURE_EXTS)})")
    if "{table}" not in out:
        raise FormatError(out, "an image or texture holds one table: put {table} in OUT (ltc_{table}.dds -> ltc_1.dds, ltc_2.dds)")
    from bake.writers.image import fit_pixels, pixel_type, write_image
    from bake.writers.packing import fit_range, get_format
    from bake.writers.texture import write_texture

    # Both tables pass the range policy before the first file exists (the pair is one output).
    if ext == ".exr":
        dtype = pixel_type(out, fmt)
        tables_ = [fit_pixels(out, t, dtype=dtype, overrange=overrange) for t in (ltc1, ltc2)]
    else:
        tables_ = [fit_range(t, get_format(fmt, out), overrange=overrange, where=out) for t in (ltc1, ltc2)]
    from bake.fileio import atomic_set

    files = []
    with atomic_set():  # both tables are renamed into place together, or neither is
        for name, table in zip(("1", "2"), tables_):
            path = out.replace("{table}", name)
            if ext == ".exr":
                write_image(path, table, dtype=dtype, overrange=overrange,
                            attrs={"bake:conventions": conventions, "bake:table": f"ltc_{name}"})
            else:
                write_texture(path, [table], kind="2d", fmt=fmt, overrange=overrange,
                              metadata={"bake.ltc": f"ltc_{name}", "bake.conventions": conventions})
            files.append(path)
    return files
