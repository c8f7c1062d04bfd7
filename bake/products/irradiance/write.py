"""Writers of an irradiance product: the JSON document or the C header of every basis
(bake/writers/tables.py), and the maps beside it."""

import numpy as np

HEADER_NAME = "bake_irradiance"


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
