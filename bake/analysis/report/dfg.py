"""DFG sweep: table size and quadrature budget (bake.products.dfg, kind "single": A, B).

Reference: the product's own deterministic Gauss-Legendre quadrature at its largest budget,
dfg.MAX_SAMPLES (128 x 128 nodes on each of 3 pieces; the error of that rule falls geometrically
with the node count, docs/brdf-tables.md), evaluated at the exact points compared. Its own accuracy
is stated in the report as its difference from the 96-node rule at the probe points.

Two errors per setting (both max |error| over A and B):
  node     the table's texels against the reference at the same (n.v, roughness) texel centres
           (a subset of rows/columns for large tables): the quadrature's error alone;
  read     the table read as a shader does (bilinear between texel centres, clamp to edge) at
           PROBES x PROBES off-grid points against the reference there: quadrature plus
           interpolation error. This is the headline.
Time: wall seconds of dfg.build(size, samples, "single"), best of N.
"""

import numpy as np

from bake.analysis.lut import read_bilinear
from bake.products import dfg
from bake.analysis.report.common import REPEATS, best_of, measure_once, pareto, setting

# (size, samples) settings; DEFAULT_SIZE (128) carries the presets in "full"
SAMPLE_LADDER = {"small": (48, 192, 768, 3072, 12288), "full": (48, 192, 768, 3072, 12288)}
PRESET_SIZE = {"small": 32, "full": dfg.DEFAULT_SIZE}
SIZES = {"small": (8, 16), "full": (16, 32, 64, 256)}
PROBES = {"small": 17, "full": 33}
PROBE_RANGE = (1.0 / 16.0, 15.0 / 16.0)  # inside the texel-centre range of an 8-texel table
NODE_POINTS = {"small": 16, "full": 32}  # at most this many rows and columns of a table are compared at its nodes
REF_SAMPLES = dfg.MAX_SAMPLES
CHECK_SAMPLES = 3 * 96 * 96


def bilinear(table, u, v):
    """The table (rows = v, cols = u, C) read as a GPU does (texel centres, bilinear, clamp-to-edge:
    bake.analysis.lut.read_bilinear) on the outer-product grid of u and v: -> (len(v), len(u), C)."""
    return read_bilinear(table, np.asarray(u, np.float64)[None, :], np.asarray(v, np.float64)[:, None])


def _subset(n, size):
    step = max(1, n // NODE_POINTS[size])
    return np.arange(0, n, step)


def _ab(nov, rough, samples):
    A, B, _ = dfg.dfg_values(nov, rough, samples, ggx=True, cloth=False)
    return np.stack([A, B], axis=-1).astype(np.float64)  # (rough, nov, 2)


def sweep(size="small"):
    reps = REPEATS[size]
    from bake.pipeline import config

    presets = {config.QUALITY_PRESETS[q]["dfg_samples"]: q for q in config.QUALITY_PRESETS}
    grid = [(PRESET_SIZE[size], n) for n in SAMPLE_LADDER[size]]
    grid += [(s, dfg.DEFAULT_SAMPLES) for s in SIZES[size]]
    probe = np.linspace(*PROBE_RANGE, PROBES[size])
    ref_probe = _ab(probe, probe, REF_SAMPLES)
    check = float(np.abs(_ab(probe, probe, CHECK_SAMPLES) - ref_probe).max())
    node_refs = {}
    rows = []
    for s, n in sorted(set(grid)):
        if s not in node_refs:
            c = dfg.texel_centres(s)
            node_refs[s] = _ab(c[_subset(s, size)], c[_subset(s, size)], REF_SAMPLES)
        secs, (table, meta) = best_of(lambda: dfg.build(s, n, "single"), reps)
        sub = _subset(s, size)
        node = float(np.abs(table[sub][:, sub].astype(np.float64) - node_refs[s]).max())
        read = bilinear(table, probe, probe) - ref_probe
        err = {"value": float(np.abs(read).max()), "read_max": float(np.abs(read).max()),
               "read_rms": float(np.sqrt(np.mean(read**2))), "node_max": node}
        preset = presets.get(n) if s == PRESET_SIZE[size] else None
        rows.append(setting("dfg", f"{s}x{s} S={n}", {"size": s, "samples": n,
                            "nodes_per_axis": dfg.nodes_per_axis(n)}, err, secs, preset,
                            family=f"samples at {s}x{s}" if s == PRESET_SIZE[size] else f"size at S={n}"))
    pareto(rows)
    return {
        "product": "dfg", "env": None,
        "error_metric": "max |error| of A and B read bilinearly at off-grid probe points vs the reference",
        "reference": f"bake.products.dfg at {REF_SAMPLES} evaluations per texel ({dfg.nodes_per_axis(REF_SAMPLES)} "
                     f"Gauss-Legendre nodes per axis), at the probe points / texel centres; its max difference "
                     f"from the {dfg.nodes_per_axis(CHECK_SAMPLES)}-node rule at the probes: {check:.1e}",
        "reference_check": check,
        "probes": f"{PROBES[size]} x {PROBES[size]} points, n.v and roughness in [{PROBE_RANGE[0]}, {PROBE_RANGE[1]}]",
        "time": f"wall seconds of dfg.build(size, samples, 'single'), best of {reps}",
        "preset_size": PRESET_SIZE[size], "settings": rows,
    }


def measure(envs, labels, size, draw, say):
    """The report's entry (bake.analysis.report.run): the sweep, once (no environment)."""
    return measure_once("dfg", size, say, sweep)
