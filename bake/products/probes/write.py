"""Probe-volume files: textures, the JSON layout, and a C header for small volumes.

OUT = <stem>.ktx2 or <stem>.dds picks the container; the set is

  <stem>.sh.<ext>          3D texture, width nx, height ny, depth K nz (K = 9 for SH L2, 4 for L1):
                           texel (i, j, c nz + k) holds coefficient c of probe (i, j, k) in RGB and
                           the probe's validity (1 / 0) in A; row j is the grid's j (row 0 the
                           lowest y). Slab c is the 3D texture of coefficient c: a shader samples
                           it at z = (c nz + k + 1/2) / (K nz) and clamps inside the slab.
  <stem>.irradiance.<ext>  2D array, one layer per k: the layer is nx x ny tiles of (n + 2)^2
                           texels, probe (i, j, k)'s tile at column i, row j, each the bordered
                           octahedral irradiance map (octa.py: interior n x n, E in RGB, A = 1).
  <stem>.distance.<ext>    2D array like the irradiance, tiles of (m + 2)^2, RG32F = (mu_1, mu_2)
                           the mean and mean-squared distance (metres; 32-bit: mu_2 - mu_1^2 loses
                           every digit in half floats at a metre).
  <stem>.json              the layout: grid origin, spacing, counts, the box; per file its
                           layout; the SH convention and the shader sentence (shade.py); per probe
                           its position (relocated), state, validity, back-face share; the leak
                           remedies applied and what the output carries; errors, rays, timings.
  <stem>.h                 (c_header) the same numbers as C arrays, for volumes of at most
                           MAX_HEADER_PROBES probes.

Every file goes through one bake.fileio.atomic_set: all or none, the JSON renamed last.
"""

from pathlib import Path

import numpy as np

from bake.errors import ConfigError
from bake.products.probes import leaks, octa

CONTAINERS = (".ktx2", ".dds")
FORMATS = ("rgba16f", "rgba32f")
MAX_HEADER_PROBES = 4096
TEXTURES = ("sh", "irradiance", "distance")


def container(out):
    ext = Path(out).suffix.lower()
    if ext not in CONTAINERS:
        raise ConfigError(str(out), f"unknown probe-volume extension {ext or '(none)'!r} (expected .ktx2 or .dds)")
    return ext


def planned_files(out, c_header=False):
    out = Path(out)
    ext = container(out)
    files = [out.with_name(f"{out.stem}.{t}{ext}") for t in TEXTURES]
    if c_header:
        files.append(out.with_name(f"{out.stem}.h"))
    return files + [out.with_name(f"{out.stem}.json")]


def sh_volume(sh, valid, counts, order):
    """(K nz, ny, nx, 4) float32 of the SH 3D texture."""
    nx, ny, nz = counts
    K = (order + 1) ** 2
    c = np.asarray(sh, np.float64)[:, :K].reshape(nz, ny, nx, K, 3)
    a = np.broadcast_to(np.asarray(valid, np.float64).reshape(nz, ny, nx, 1, 1), (nz, ny, nx, K, 1))
    v = np.concatenate([c, a], axis=-1)  # (nz, ny, nx, K, 4)
    return np.ascontiguousarray(np.transpose(v, (3, 0, 1, 2, 4)).reshape(K * nz, ny, nx, 4))


def tile_atlas(tiles, counts):
    """Bordered per-probe tiles (N, t, t, C) -> (nz, ny t, nx t, C) layers of the 2D array."""
    nx, ny, nz = counts
    t, C = tiles.shape[1], tiles.shape[-1]
    v = np.asarray(tiles).reshape(nz, ny, nx, t, t, C)
    return np.ascontiguousarray(np.transpose(v, (0, 1, 3, 2, 4, 5)).reshape(nz, ny * t, nx * t, C))


def texture_bytes(meta):
    """Bytes in GPU memory of the three textures (uncompressed texel sizes)."""
    nx, ny, nz = meta["grid"]["counts"]
    K = (meta["sh_order"] + 1) ** 2
    texel = 8 if meta.get("format", "rgba16f") == "rgba16f" else 16
    n, m = meta["irradiance_resolution"] + 2, meta["distance_resolution"] + 2
    return {"sh": nx * ny * nz * K * texel, "irradiance": nx * ny * nz * n * n * texel, "distance": nx * ny * nz * m * m * 8}


def layout(meta, files):
    nx, ny, nz = meta["grid"]["counts"]
    K = (meta["sh_order"] + 1) ** 2
    n, m = meta["irradiance_resolution"], meta["distance_resolution"]
    return {
        "sh": {"file": files["sh"], "kind": "3d", "size": [nx, ny, K * nz], "format": meta["format"],
               "texel": "(i, j, c * nz + k) = coefficient c of probe (i, j, k): RGB = L_c, A = validity (1 valid, 0 not)",
               "coefficients": K},
        "irradiance": {"file": files["irradiance"], "kind": "2d_array", "layers": nz, "size": [nx * (n + 2), ny * (n + 2)],
                       "format": meta["format"], "tile": n + 2, "interior": n,
                       "texel": "layer k, tile (i, j) at columns [i t, (i + 1) t), rows [j t, (j + 1) t), t = tile: the "
                                "probe's octahedral irradiance E(d) (not divided by pi), one-texel border; A = 1"},
        "distance": {"file": files["distance"], "kind": "2d_array", "layers": nz, "size": [nx * (m + 2), ny * (m + 2)],
                     "format": "rg32f", "tile": m + 2, "interior": m,
                     "texel": "as irradiance: R = mean distance mu_1, G = mean squared distance mu_2 (metres) of the "
                              "probe's rays around that direction"},
    }


def convention(order):
    K = (order + 1) ** 2
    names = ["L00", "L1-1 (y)", "L10 (z)", "L11 (x)", "L2-2 (xy)", "L2-1 (yz)", "L20 (3z^2-1)", "L21 (xz)", "L22 (x^2-y^2)"]
    return {"basis": f"SH L{order}", "frame": "bake world (glTF): +Y up, -Z forward",
            "order": names[:K], "signs": "Ramamoorthi & Hanrahan 2001, no Condon-Shortley phase "
                                          "(bake.products.irradiance.SH_POLYNOMIALS / SH_K)",
            "stored": "L_lm = int_S2 L_i(p, w) Y_lm(w) dw: radiance projections, RGB each",
            "eval": "E(n) = sum_lm A_l L_lm Y_lm(n), A_0 = pi, A_1 = 2 pi / 3, A_2 = pi / 4 (irradiance, not "
                    "divided by pi: a Lambertian surface shows albedo E / pi)",
            "octahedral": "bake's: centre +Y, corners -Y, u along +X, v along +Z; texel (r, c) of an n x n interior "
                          "is the direction of the square point (2 (c + 1/2) / n - 1, 2 (r + 1/2) / n - 1)"}


SHADER = ("E(x, n) = sum_k w_k E_k(n) / sum_k w_k over the 8 probes of x's cell, w_k = trilinear x validity x "
          "Chebyshev visibility: from the probe's stored (relocated) position p_k to x' = x + normal_bias n, "
          "r = |x' - p_k|, (mu_1, mu_2) the distance texels bilinearly in direction (x' - p_k) / r, "
          "c = 1 if r <= mu_1 else (s2 / (s2 + (r - mu_1)^2))^3, s2 = |mu_2 - mu_1^2|; E = 0 where every w_k = 0 "
          "(bake/products/probes/shade.py)")


def description(arrays, meta, files):
    state = np.asarray(arrays["state"])
    return {
        "product": "probes", "scene": meta["scene"], "grid": meta["grid"],
        "index": "probe (i, j, k) is at origin + spacing (i, j, k) before relocation; linear index i + nx (j + ny k)",
        "sh": convention(meta["sh_order"]), "files": layout(meta, files), "shader": SHADER,
        "normal_bias": meta["distances"]["normal_bias"],
        "leaks": {**meta["leaks"], "carried": {
            "validity": "per probe in JSON (valid) and in the SH texture's alpha: weight invalid probes 0",
            "relocation": "applied: positions hold the moved probes (offsets beside them), the bake traced from there",
            "dilation": "applied to the SH and irradiance of probes still invalid (state dilated); their distance "
                        "moments are their own (near zero: the visibility test rejects them)",
            "visibility": "the distance texture for the shader's Chebyshev test (not applied in the bake)"}},
        "states": {str(k): v for k, v in leaks.STATES.items()},
        "probes": {"positions": np.asarray(arrays["positions"], np.float64),
                   "offsets": np.asarray(arrays["offsets"], np.float64),
                   "state": state.astype(np.int64), "valid": np.asarray(arrays["valid"], bool).astype(np.int64),
                   "backface": np.asarray(arrays["backface"], np.float64)},
        "memory_bytes": texture_bytes(meta),
        "settings": {k: meta[k] for k in ("rays", "bounces", "sampler", "seed", "environment", "sh_order",
                                          "irradiance_resolution", "distance_resolution", "distance_rays", "distances")},
        "errors": meta["errors"], "rays": meta["ray_counts"],
    }


def write_volume(out, arrays, meta, *, overrange="error", c_header=False):
    """Write the set of the module docstring -> the paths written."""
    from bake.fileio import atomic_set
    from bake.writers import tables
    from bake.writers.texture import write_texture

    out = Path(out)
    ext = container(out)
    counts = tuple(meta["grid"]["counts"])
    planned = planned_files(out, c_header)
    names = {t: planned[i].name for i, t in enumerate(TEXTURES)}
    fmt = meta["format"]
    md = {"bakeProduct": "probes"}
    paths = []
    with atomic_set():
        vol = sh_volume(arrays["sh"], arrays["valid"], counts, meta["sh_order"])
        paths += write_texture(planned[0], [vol], kind="3d", fmt=fmt, metadata={**md, "bakeLayout": "sh"},
                               overrange=overrange)
        irr = octa.with_border(np.asarray(arrays["irradiance"], np.float64))
        irr = np.concatenate([irr, np.ones(irr.shape[:-1] + (1,))], axis=-1)
        paths += write_texture(planned[1], [tile_atlas(irr, counts)], kind="2d_array", fmt=fmt,
                               metadata={**md, "bakeLayout": "irradiance"}, overrange=overrange)
        mom = octa.with_border(np.asarray(arrays["moments"], np.float64))
        paths += write_texture(planned[2], [tile_atlas(mom, counts)], kind="2d_array", fmt="rg32f",
                               metadata={**md, "bakeLayout": "distance"}, overrange=overrange)
        doc = description(arrays, meta, names)
        if c_header:
            n = len(arrays["state"])
            if n > MAX_HEADER_PROBES:
                raise ConfigError("c_header", f"{n} probes (expected at most {MAX_HEADER_PROBES} for a C header)")
            K = (meta["sh_order"] + 1) ** 2
            g = meta["grid"]
            text = (f"probe volume of {out.stem}: {g['counts']} probes, origin {g['origin']}, spacing {g['spacing']} m.\n"
                    f"SH: {doc['sh']['stored']}; {doc['sh']['eval']}.\nOrder: {', '.join(doc['sh']['order'])}.\n"
                    f"Probe i = x + nx (y + ny z). Shader: {SHADER}")
            tables.write_c_header(planned[3], f"{out.stem}_probes", {
                "origin": np.asarray(g["origin"], np.float64), "spacing": np.array([g["spacing"]]),
                "counts": np.asarray(g["counts"], np.float64), "sh": np.asarray(arrays["sh"])[:, :K],
                "positions": np.asarray(arrays["positions"]), "valid": np.asarray(arrays["valid"], np.float64)}, text)
            paths.append(planned[3])
        tables.write_json(planned[-1], doc)
        paths.append(planned[-1])
    return [str(p) for p in paths]
