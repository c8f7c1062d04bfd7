"""DFG split-sum lookup tables: GGX single scatter, the multiscatter form, and cloth.

A table is an (N, N, C) float32 array plus a metadata dict; writers (EXR / PNG / JSON / C header
now, KTX2 / DDS later) take both and never recompute anything.

Axes and texel centres (the same for every kind):
    column i (texture u, x) : n.v       = (i + 0.5) / N
    row    j (texture v, y) : roughness = (j + 0.5) / N   (perceptual; alpha = roughness^2)
Row 0 is the first row in memory and the top row of an image file. A shader samples with
bilinear filtering and clamp-to-edge at uv = (n.v, roughness): texel centres then reproduce the
tabulated nodes exactly. n.v is never exactly 0 at a texel centre; the integrals themselves are
finite there too (see `dfg_values`).

Channels per kind:
    single       (A, B)        spec = f0 * A + f90 * B
    multiscatter (B, A + B)    spec = mix(x, y, f0) with f90 = 1; energy compensation
                               spec *= 1 + f0 * (1 / y - 1)   (Fdez-Aguera 2019; Filament)
    cloth        (C,)          sheen = sheen_color * C, Charlie NDF with Neubelt visibility
    all          (B, A + B, C) Filament's dfg layout: multiscatter in xy, cloth in z

The cloth visibility of Neubelt & Pettineo 2013 is not energy conserving: at grazing n.v and
low roughness C exceeds 1 (the lobe sits on the horizon, where V ~ 1 / (4 (n.l + n.v)) is large).
That is the integral of the model, stored as is; an integer container that cannot hold it refuses.
"""

import math
import time

import numpy as np

from bake.brdf import roughness_to_alpha
from bake.errors import ConfigError

KINDS = ("single", "multiscatter", "cloth", "all")
CHANNELS = {
    "single": ("A", "B"),
    "multiscatter": ("B", "A+B"),
    "cloth": ("C",),
    "all": ("B", "A+B", "C"),
}
DEFAULT_SIZE = 128
# Integrand evaluations per texel: the kernels use product Gauss-Legendre rules with n = round(sqrt(
# samples / 3)) nodes per axis (GGX: 3 pieces x n x n, cloth: 2 pieces x n x n; kernels/dfg.py).
# Measured against the float64 quadrature of tests/reference/brdf_ref.py on 16 full rows of the 128^2
# table (bench/bench_brdf.py): n = 16 (768): max |error| of A, B 2.4e-5, 8e-6, cloth 7e-6 of max(C, 1);
# n = 12: 5.9e-5; the error falls geometrically with n (the old Hammersley estimator needed 16384
# points for 1e-4 and fell only as 1/S).
DEFAULT_SAMPLES = 768
MAX_SIZE = 4096
MAX_NODES = 128  # per axis: 3 * 128^2 evaluations per texel is far past convergence
MAX_SAMPLES = 3 * MAX_NODES * MAX_NODES


def texel_centres(n):
    """(i + 0.5) / n for i = 0 .. n-1: the node of each texel along one axis."""
    return (np.arange(n, dtype=np.float64) + 0.5) / n


def nodes_per_axis(samples):
    """Gauss-Legendre nodes per axis for an evaluation budget `samples` per texel."""
    return min(MAX_NODES, max(2, int(round(math.sqrt(int(samples) / 3.0)))))


def quadrature_nodes(n):
    """(zn, pn) float32 (n, 2) tables of the kernels' rules on [0, 1]:
    zn = (s(t_i), s'(t_i) w_i) with the smoothstep s(t) = t^2 (3 - 2 t), which removes the
    square-root kinks at both ends of each piece; pn = (t_i, w_i) plain Gauss-Legendre."""
    from numpy.polynomial.legendre import leggauss

    x, w = leggauss(n)
    t, w = 0.5 * (x + 1.0), 0.5 * w
    zn = np.stack([t * t * (3.0 - 2.0 * t), 6.0 * t * (1.0 - t) * w], axis=-1)
    pn = np.stack([t, w], axis=-1)
    return zn.astype(np.float32), pn.astype(np.float32)


def dfg_values(nov, roughness, samples=DEFAULT_SAMPLES, ggx=True, cloth=True):
    """(A, B, C) float32 arrays of shape (len(roughness), len(nov)) at arbitrary nodes.

    Used by the tables below and by the LTC product (magnitude / Fresnel at its own nodes).
    `samples`: integrand evaluations per texel (see DEFAULT_SAMPLES). Channels not asked for are 0.
    """
    from bake import runtime
    from bake.kernels import dfg as kdfg

    wp = runtime.warp()
    nov = np.asarray(nov, dtype=np.float32).ravel()
    roughness = np.asarray(roughness, dtype=np.float64).ravel()
    alpha = np.maximum(np.asarray(roughness_to_alpha(roughness), dtype=np.float64).ravel(), float(kdfg.ALPHA_MIN))
    zn, pn = quadrature_nodes(nodes_per_axis(samples))
    n = nov.size * alpha.size
    out = wp.zeros((n, 3), dtype=float, device="cpu")
    inputs = [
        wp.array(nov, dtype=float, device="cpu"),
        wp.array(alpha.astype(np.float32), dtype=float, device="cpu"),
        wp.array(zn, dtype=wp.vec2, device="cpu"),
        wp.array(pn, dtype=wp.vec2, device="cpu"),
        int(bool(ggx)),
        int(bool(cloth)),
        out,
    ]
    runtime.launch_split(kdfg.dfg_table, n, inputs)
    abc = out.numpy().reshape(alpha.size, nov.size, 3)
    return abc[..., 0], abc[..., 1], abc[..., 2]


def validate(size, samples, kind):
    if kind not in KINDS:
        raise ConfigError("--kind", f"unknown kind {kind!r} (expected one of {', '.join(KINDS)})")
    if not 2 <= int(size) <= MAX_SIZE:
        raise ConfigError("--size", f"{size} is out of range (expected 2 .. {MAX_SIZE})")
    if not 12 <= int(samples) <= MAX_SAMPLES:
        raise ConfigError("--samples", f"{samples} is out of range (expected 12 .. {MAX_SAMPLES} evaluations per texel)")


def build(size=DEFAULT_SIZE, samples=DEFAULT_SAMPLES, kind="all"):
    """The DFG table of `kind`: returns (table (size, size, C) float32, metadata dict)."""
    validate(size, samples, kind)
    t0 = time.perf_counter()
    axis = texel_centres(size)
    need_ggx = kind != "cloth"
    need_cloth = kind in ("cloth", "all")
    A, B, C = dfg_values(axis, axis, samples, ggx=need_ggx, cloth=need_cloth)
    planes = {"A": A, "B": B, "A+B": A + B, "C": C}
    table = np.stack([planes[c] for c in CHANNELS[kind]], axis=-1).astype(np.float32)
    seconds = time.perf_counter() - t0
    meta = {
        "product": "dfg",
        "kind": kind,
        "size": int(size),
        "samples": int(samples),
        "quadrature": f"product Gauss-Legendre, {nodes_per_axis(samples)} nodes per axis (kernels/dfg.py)",
        "channels": list(CHANNELS[kind]),
        "seconds": round(seconds, 3),
        "conventions": CONVENTIONS,
    }
    return table, meta


CONVENTIONS = {
    "layout": "table[row j][column i][channel]; row 0 first in memory (top row of an image file)",
    "u_axis": "column i: n.v = (i + 0.5) / N (texel centres)",
    "v_axis": "row j: perceptual roughness r = (j + 0.5) / N; alpha = r^2 (bake.brdf.roughness_to_alpha)",
    "lookup": "texture(dfg, vec2(NoV, roughness)) with bilinear filtering and clamp-to-edge",
    "brdf": "GGX D (Walter 2007) x height-correlated Smith G2 (Heitz 2014 eq. 99) / (4 n.v n.l); "
    "cloth: Charlie D (Estevez & Kulla 2017) x Neubelt & Pettineo 2013 visibility 1/(4(n.l+n.v-n.l n.v))",
    "A": "int f/F (1 - (1 - v.h)^5) n.l dl",
    "B": "int f/F (1 - v.h)^5 n.l dl",
    "C": "int D_charlie V_neubelt n.l dl (can exceed 1 at grazing n.v, low roughness)",
    "single": "spec = f0 * A + f90 * B",
    "multiscatter": "(x, y) = (B, A + B); spec = mix(x, y, f0); energy compensation 1 + f0 * (1/y - 1)",
    "all": "(x, y, z) = (B, A + B, C), Filament's dfg layout",
}
