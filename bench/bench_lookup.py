"""Fitted-lookup benchmark: fit time, and the split sum's error with the plain R lookup beside the
fitted one (1 tap, 2 taps) on every environment of the report, fitted and held out.

    .venv/bin/python bench/bench_lookup.py [--size 32] [--samples 1024] [--sphere 96] [--quick]

Fit: `bake.products.lookup.build` at the default size over its default (procedural) environment
set, wall and CPU time with the load average before it (the machine is shared), for 1 and 2 taps.

Error, two measures, both at n.v < 0.5 for roughness 0.2 .. 0.8 (the issue's target band):
  spheres  the preview's own measure: a sphere per roughness 0.2, 0.3, .. 0.8 seen by the preview's
           orthographic camera (v = +Z, bake.analysis.preview.sphere_grid), gold metal (f0 = the
           preview's METAL_F0, f90 = 1, the DFG table of the preview), shaded by
           lookup.shade_plain / lookup.shade with the preview's chain (128, production, linear)
           against the preview's brute force (bake.analysis.preview.brute_force, full BRDF, VNDF
           sampling, --samples per pixel, its own sun split); per sphere sum |split - brute| /
           sum |brute| over the pixels with n.v < 0.5, then the mean over the spheres. The brute
           force's noise (its two halves) is printed beside.
  frames   the held-out frames (lookup.frame_errors, salt 1: normals and view azimuths not in the
           fit) against the exact quadrature target (F = 1), n.v = 0.025 .. 0.475.
Environments: procedural:sky, the sun-free sky, the overcast panorama, two sun panoramas (the
report's set), then real panoramas that no fit saw (validation); files in ../shared/data are
skipped when absent. `fit` marks the environments of the default fitting set.
"""

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bake.errors import BakeError  # noqa: E402
from bake.products import lookup  # noqa: E402

DATA = Path(os.environ.get("BAKE_SHARED_DATA", ROOT.parent / "shared" / "data"))
REPORT_ENVS = ["procedural:sky", "procedural:sky:sun=0", "latlong/kloofendal_overcast_1k.hdr",
               "latlong/quarry_01_1k.hdr", "latlong/venice_sunset_1k.hdr"]
HELD_OUT = ["latlong/spruit_sunrise_1k.hdr", "latlong/royal_esplanade_1k.hdr", "latlong/pedestrian_overpass_1k.hdr",
            "latlong/studio_small_09_1k.hdr", "latlong/st_fagans_interior_512x256_dwab.exr", "cross/stpeters_cross.hdr"]
ROUGHNESS = np.round(np.arange(0.2, 0.81, 0.1), 3)
NOV_MAX = 0.5


def resolve(spec):
    if spec.startswith("procedural:"):
        return spec
    p = DATA / spec
    return str(p) if p.exists() else None


def timed_build(size, taps):
    load = os.getloadavg()[0]
    t0, c0 = time.perf_counter(), time.process_time()
    table, meta, stats = lookup.build(size=size, taps=taps)
    return table, meta, stats, time.perf_counter() - t0, time.process_time() - c0, load


def sphere_errors(fenv, tables, samples, size, dfg_table):
    """{name: (mean over spheres, per sphere)} for plain and every table, and the brute noise."""
    from bake.analysis import preview

    n, mask, col, _ = preview.sphere_grid(size, len(ROUGHNESS), rows=1)
    sel = mask & (n[..., 2] < NOV_MAX)
    normals = n[sel]
    rough = ROUGHNESS[col[sel]]
    f0 = np.asarray(preview.METAL_F0)
    ids = np.flatnonzero(sel.ravel())
    brute, noise = preview.brute_force(fenv.env, normals, rough, f0, np.zeros(3), samples, pixel_ids=ids)
    v = np.array([0.0, 0.0, 1.0])
    out = {}
    shaded = {"plain": lookup.shade_plain(fenv.chain, normals, v, rough, f0=f0, dfg_table=dfg_table)}
    for name, table in tables.items():
        shaded[name] = lookup.shade(fenv.chain, normals, v, rough, table, f0=f0, dfg_table=dfg_table)
    for name, img in shaded.items():
        per = []
        for r in ROUGHNESS:
            m = rough == r
            per.append(np.abs(img[m] - brute[m]).sum() / max(np.abs(brute[m]).sum(), 1e-300))
        out[name] = (float(np.mean(per)), per)
    nz = [noise[rough == r].sum() / max(np.abs(brute[rough == r]).sum(), 1e-300) for r in ROUGHNESS]
    return out, float(np.mean(nz))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=lookup.DEFAULT_SIZE)
    ap.add_argument("--samples", type=int, default=1024, help="brute-force samples per pixel")
    ap.add_argument("--sphere", type=int, default=96, help="pixels per sphere cell")
    ap.add_argument("--quick", action="store_true", help="1 tap only, the report's environments only")
    a = ap.parse_args()
    from bake.analysis import preview
    from bake.products import dfg

    tables = {}
    print(f"fit: {a.size} x {a.size} cells, {len(lookup.FIT_ENVS)} procedural environments, {lookup.FRAMES} frames each, "
          f"chain {lookup.CHAIN_SIZE} {lookup.CHAIN_QUALITY} {lookup.MAPPING}")
    print(f"{'taps':>4s} {'wall s':>8s} {'CPU s':>8s} {'prepare s':>10s} {'fit s':>7s} {'load':>5s} {'J plain':>8s} {'J fitted':>8s}  (median cell)")
    for taps in (1,) if a.quick else (1, 2):
        table, meta, stats, wall, cpu, load = timed_build(a.size, taps)
        tables[f"{taps}tap"] = table
        print(f"{taps:4d} {wall:8.2f} {cpu:8.2f} {meta['seconds']['prepare']:10.2f} {meta['seconds']['fit']:7.2f} {load:5.1f} "
              f"{np.median(stats['plain_error']):8.4f} {np.median(stats['fit_error']):8.4f}")
    dfg_table, _ = dfg.build(size=preview.DFG_SIZE, kind="single")
    envs = REPORT_ENVS + ([] if a.quick else HELD_OUT)
    print()
    print(f"mean relative error at n.v < {NOV_MAX}, roughness {ROUGHNESS[0]} .. {ROUGHNESS[-1]}: "
          f"spheres = preview brute force ({a.samples} spp, {a.sphere} px cells), frames = held-out exact quadrature")
    names = list(tables)
    head = f"{'environment':38s} {'set':4s} {'sph plain':>9s} " + " ".join(f"{'sph ' + n:>9s}" for n in names)
    head += f" {'ratio':>6s} {'noise':>6s} {'frm plain':>9s} {'frm 1tap':>9s} {'ratio':>6s}"
    print(head)
    novs = np.linspace(0.025, 0.475, 10)
    rows = []
    for spec in envs:
        path = resolve(spec)
        if path is None:
            print(f"{spec:38s} (absent, skipped)")
            continue
        try:
            fenv = lookup.FitEnv(lookup.load_env(path), spec)
        except BakeError as exc:  # a panorama the default input policy refuses (negative pixels)
            print(f"{spec[-38:]:38s} (skipped: {str(exc.what)[:60]})")
            continue
        sph, noise = sphere_errors(fenv, tables, a.samples, a.sphere, dfg_table)
        f_fit, f_plain = lookup.frame_errors(fenv, tables["1tap"], ROUGHNESS, novs)
        ratio = sph["plain"][0] / sph["1tap"][0]
        mark = "fit" if spec in lookup.FIT_ENVS else "held"
        line = f"{spec[-38:]:38s} {mark:4s} {sph['plain'][0]:9.4f} " + " ".join(f"{sph[n][0]:9.4f}" for n in names)
        line += f" {ratio:6.2f} {noise:6.4f} {f_plain.mean():9.4f} {f_fit.mean():9.4f} {f_plain.mean() / f_fit.mean():6.2f}"
        print(line, flush=True)
        rows.append((spec, sph))
    print()
    print("per sphere, plain -> 1 tap (ratio plain / fitted):")
    print(f"{'environment':38s} " + " ".join(f"{'r=' + format(r, '.1f'):>17s}" for r in ROUGHNESS))
    for spec, sph in rows:
        print(f"{spec[-38:]:38s} " + " ".join(f"{p:.3f}->{f:.3f} {p / f:4.1f}x" for p, f in zip(sph["plain"][1], sph["1tap"][1])))


if __name__ == "__main__":
    main()
