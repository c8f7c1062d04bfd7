"""BC6H in `bake report`: what each encoder profile costs (bake.writers.bc6h), so a profile is
picked the way a sample count is.

For each report environment: its cube (bake.resample) box-averaged down to 1x1 — the chain an
engine ships as a background or radiance cube (bake's prefiltered specular levels are smoother,
so this is the harder case for the codec) — encoded per profile over every face and level
(`encode_levels`, all threads, best of the size's repeats), decoded by OpenImageIO (an
independent decoder), and compared with the float32 chain per level:

  stops   log2 RMSE, sqrt(mean(log2(d / r)^2)), both floored at 2^-14 (bc6h.stops_error)
  max     the worst texel's |log2(d / r)|
  rel     relative RMSE, sqrt(sum (d - r)^2 / sum r^2) (dominated by the brightest texels)

with RGBA16F's own rounding as the row to beat, and the KTX2 size of the chain (raw and zstd).

What it adds to the split sum: the environment's GGX chain (bake.products.specular, draft, the
same face size) encoded per profile and decoded, shaded by `bake preview`'s split sum (its
sphere grid, 6 roughnesses x metal / dielectric, E from the same SH L2) against the same chain
rounded to half (what an RGBA16F file holds): per sphere, the RMS of the difference over the
half image's mean; the table gives the mean and the worst of the 12 spheres. The DFG table and
E are the same on both sides, so this is BC6H's own share of a shaded pixel's error.
"""

import time

import numpy as np

from bake.analysis.report.common import REPEATS

# Cube face size of the chain per report size ("small" runs in CI in about a second).
FACE = {"small": 32, "full": 256}
FLOOR = 2.0**-14  # the smallest normal half: log2 errors below it are not BC6H's


def box_chain(cube):
    """(6, N, N, 3) -> [level 0, ..., 1x1]: each level the mean of 2x2 texels of the one above."""
    levels = [np.asarray(cube, np.float32)]
    while levels[-1].shape[1] > 1:
        a = levels[-1].astype(np.float64)
        f, n = a.shape[0], a.shape[1] // 2
        levels.append(a.reshape(f, n, 2, n, 2, 3).mean(axis=(2, 4)).astype(np.float32))
    return levels


def decode_level(blocks, level):
    """The faces of one encoded level, decoded (OpenImageIO)."""
    from bake.writers import bc6h

    faces, h, w = level.shape[0], level.shape[1], level.shape[2]
    per = bc6h.image_bytes(h, w)
    return np.stack([bc6h.decode_image(blocks[f * per:(f + 1) * per], h, w) for f in range(faces)])


def errors(decoded, levels):
    """Per level and for the whole chain: stops, max, rel (module docstring)."""
    from bake.writers import bc6h

    per = []
    for d, r in zip(decoded, levels):
        worst = float(np.max(np.abs(np.log2(np.maximum(d, FLOOR) / np.maximum(r, FLOOR)))))
        per.append({"size": int(r.shape[1]), "stops": round(bc6h.stops_error(d, r), 6), "max": round(worst, 5),
                    "rel": float(f"{bc6h.relative_rmse(d, r):.4g}")})
    alld = np.concatenate([d.ravel() for d in decoded])
    allr = np.concatenate([r.ravel() for r in levels])
    return per, {"stops": round(bc6h.stops_error(alld, allr), 6), "rel": float(f"{bc6h.relative_rmse(alld, allr):.4g}")}


SPHERE_PX = {"small": 24, "full": 64}  # pixels per sphere of the split-sum grid


def split_sum_errors(env, size, encoded):
    """{profile: (mean, worst)} over the preview grid's spheres of the split sum from the decoded
    chain against the half chain (module docstring); `encoded(levels, profile)` -> blocks."""
    import dataclasses

    from bake.analysis import preview
    from bake.products import dfg, irradiance as irr, specular
    from bake.writers import bc6h

    chain = specular.prefilter(env, FACE[size], quality="draft")
    table, _ = dfg.build(size=32, kind="single")
    cols, px = 6, SPHERE_PX[size]
    n, mask, col, row = preview.sphere_grid(px, cols)
    L = irr.sh_project(env, 2)
    E = irr.sh_basis(n[mask], 2) @ irr.sh_irradiance(L, 2)

    def shaded(levels):
        c = dataclasses.replace(chain, levels=[dataclasses.replace(lv, data=d) for lv, d in zip(chain.levels, levels)])
        return preview.split_sum(c, table, E, px, cols)

    data = [np.asarray(lv.data[..., :3], np.float32) for lv in chain.levels]
    ref = shaded([d.astype(np.float16).astype(np.float32) for d in data])
    out = {}
    for name in bc6h.PROFILES:
        blocks = encoded(data, name)
        img = shaded([decode_level(b, d) for b, d in zip(blocks, data)])
        rel = []
        for i in range(2):
            for j in range(cols):
                m = mask & (row == i) & (col == j)
                rel.append(float(np.sqrt(np.mean((img[m] - ref[m]) ** 2)) / max(ref[m].mean(), 1e-12)))
        out[name] = (float(f"{np.mean(rel):.4g}"), float(f"{np.max(rel):.4g}"))
    return out


def measure(envs, labels, size):
    """{"available", "profiles": [...], "rows": [per env: sizes and per-profile figures]}."""
    from bake.resample import resample
    from bake.runtime import thread_count
    from bake.writers import bc6h
    from bake.writers.ktx2 import ktx2_bytes

    rows = []
    for env, label in zip(envs, labels):
        levels = box_chain(resample(env, "cube", FACE[size]).data)
        if float(max(lv.max() for lv in levels)) > 65504.0:
            rows.append({"env": label, "skipped": "radiance above 65504 (BC6H's range): the range policy refuses it"})
            continue
        sizes = {f"{fmt}{'+zstd' if sc else ''}": len(ktx2_bytes(levels, fmt=fmt, supercompress=sc))
                 for fmt in ("rgba16f", "bc6h") for sc in (None, "zstd")}
        half = [lv.astype(np.float16).astype(np.float32) for lv in levels]
        per, whole = errors(half, levels)
        out = [{"profile": "rgba16f", "seconds": None, "levels": per, "chain": whole}]
        for name in bc6h.PROFILES:
            best, blocks = np.inf, None
            for _ in range(REPEATS[size]):
                t0 = time.perf_counter()
                blocks = bc6h.encode_levels(levels, name, threads=thread_count())
                best = min(best, time.perf_counter() - t0)
            per, whole = errors([decode_level(b, lv) for b, lv in zip(blocks, levels)], levels)
            out.append({"profile": name, "ispc": bc6h.PROFILES[name], "seconds": round(best, 4), "levels": per,
                        "chain": whole})
        split = split_sum_errors(env, size, lambda lv, name: bc6h.encode_levels(lv, name, threads=thread_count()))
        for p in out[1:]:
            p["split_sum"] = {"mean": split[p["profile"]][0], "worst": split[p["profile"]][1]}
        rows.append({"env": label, "face": FACE[size], "levels": len(levels), "ktx2_bytes": sizes, "profiles": out})
    return {"available": True, "profiles": list(bc6h.PROFILES), "default": bc6h.DEFAULT_PROFILE, "rows": rows}


def markdown(section):
    """The report.md lines of the section."""
    if not section.get("available"):
        return [f"BC6H: not measured ({section.get('reason')})."]
    out = []
    for row in section["rows"]:
        if "skipped" in row:
            out += [f"BC6H on {row['env']}: skipped, {row['skipped']}.", ""]
            continue
        raw = row["ktx2_bytes"]["rgba16f"]
        out += [f"BC6H on {row['env']} ({row['face']} cube, {row['levels']} levels, box-averaged): KTX2 bytes "
                + ", ".join(f"{k} {v} ({v / raw:.3f})" for k, v in row["ktx2_bytes"].items()), "",
                "| profile | encode s | chain stops | chain rel | level 0 stops | worst level stops | worst texel stops "
                "| split sum rel, mean / worst sphere |",
                "|---|---:|---:|---:|---:|---:|---:|---:|"]
        for p in row["profiles"]:
            worst = max(lv["stops"] for lv in p["levels"])
            ss = p.get("split_sum")
            out.append(f"| {p['profile']} | {'-' if p['seconds'] is None else p['seconds']} | {p['chain']['stops']:.5f} | "
                       f"{p['chain']['rel']:.3g} | {p['levels'][0]['stops']:.5f} | {worst:.5f} | "
                       f"{max(lv['max'] for lv in p['levels']):.4f} | "
                       + (f"{ss['mean']:.3g} / {ss['worst']:.3g} |" if ss else "- |"))
        out.append("")
    return out
