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
# Hammersley points per texel. Measured against the float64 quadrature of tests/reference/brdf_ref.py
# on 17 full rows of the 128^2 table (bench/bench_brdf.py): max |error| of A, B 1.1e-4, 9e-5 at
# 16384; 3.2e-4 at 4096. The error decays roughly as 1/S, so 4x fewer samples cost ~4x the error.
DEFAULT_SAMPLES = 16384
MAX_SIZE = 4096


def texel_centres(n):
    """(i + 0.5) / n for i = 0 .. n-1: the node of each texel along one axis."""
    return (np.arange(n, dtype=np.float64) + 0.5) / n


def charlie_sampling_table(alpha, samples, u0):
    """cos^2(theta_h) of the half vectors h ~ D_charlie(h) / Z, per alpha row and sample, and Z.

    With t = cos(theta_h) and k = 1 / (2 alpha), D ~ (1 - t^2)^k per steradian; substituting
    w = t^2 gives the CDF F(t) = I_{t^2}(1/2, k + 1) (regularised incomplete beta), so
    t^2 = I^-1(1/2, k + 1; u0), and Z = int D d(omega) = (2 + 1/alpha) B(1/2, k + 1) / 2.
    """
    from scipy.special import betaincinv, gammaln

    a = np.asarray(alpha, dtype=np.float64)[:, None]
    k = 0.5 / a
    cos2 = betaincinv(0.5, k + 1.0, np.asarray(u0, dtype=np.float64)[None, :])
    log_beta = gammaln(0.5) + gammaln(k + 1.0) - gammaln(k + 1.5)
    z = (2.0 + 1.0 / a) * 0.5 * np.exp(log_beta)
    return cos2.astype(np.float32), z[:, 0].astype(np.float32)


def dfg_values(nov, roughness, samples=DEFAULT_SAMPLES, ggx=True, cloth=True):
    """(A, B, C) float32 arrays of shape (len(roughness), len(nov)) at arbitrary nodes.

    Used by the tables below and by the LTC product (magnitude / Fresnel at its own nodes).
    Channels not asked for are left at 0.
    """
    from bake import runtime
    from bake.kernels import dfg as kdfg

    wp = runtime.warp()
    samples = int(samples)
    nov = np.asarray(nov, dtype=np.float32).ravel()
    roughness = np.asarray(roughness, dtype=np.float64).ravel()
    alpha = np.maximum(np.asarray(roughness_to_alpha(roughness), dtype=np.float64).ravel(), float(kdfg.ALPHA_MIN))
    points = wp.zeros(samples, dtype=wp.vec4, device="cpu")
    runtime.launch_split(kdfg.sample_points, samples, [samples, points])
    if cloth:
        cos2, z = charlie_sampling_table(alpha, samples, points.numpy()[:, 0])
    else:
        cos2, z = np.zeros((alpha.size, 1), np.float32), np.zeros(alpha.size, np.float32)
    n = nov.size * alpha.size
    out = wp.zeros((n, 3), dtype=float, device="cpu")
    inputs = [
        wp.array(nov, dtype=float, device="cpu"),
        wp.array(alpha.astype(np.float32), dtype=float, device="cpu"),
        points,
        wp.array(cos2, dtype=float, device="cpu"),
        wp.array(z, dtype=float, device="cpu"),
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
    if not 16 <= int(samples) <= 1 << 24:
        raise ConfigError("--samples", f"{samples} is out of range (expected 16 .. {1 << 24})")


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
