"""Fitted GGX LTC tables: ltc_1 (normalised inverse matrix) and ltc_2 (magnitude, Fresnel, 0, sphere).

Axes, packing and lookup follow Heitz's published tables (selfshadow/ltc_code, fitLTC.cpp after
commit fa68f58), so engine shaders (three.js RectAreaLight, Heitz's demo `ltc_quad.fs`) read ours
unchanged:

    texel (column a, row t) of an N x N table, row t first in memory (texture v), column a = texture u
        roughness r       = a / (N - 1)          alpha = max(r^2, 1e-5)  (bake.brdf.roughness_to_alpha)
        sqrt(1 - cos th)  = t / (N - 1)          theta_v clamped to <= 1.57 rad
    lookup:  uv = vec2(roughness, sqrt(1 - NoV)) * (N - 1) / N + 0.5 / N   (nodes on texel centres)
    ltc_1 = (m00, m20, m02, m22) of Minv / Minv[1][1] (row-major), i.e.
            Minv = [[x, 0, z], [0, 1, 0], [y, 0, w]]  = GLSL mat3(vec3(x, 0, y), vec3(0, 1, 0), vec3(z, 0, w))
            in the frame (T1 = normalize(V - N (V.N)), T2 = N x T1, N); polygon vertices p -> Minv p.
    ltc_2 = (E, F, 0, S):  E = int f n.l dl (F = 1),  F = int f n.l (1 - v.h)^5 dl,
            spec = polygon_integral * (f0 * E + (f90 - f0) * F)  (three.js: f0 * x + (1 - f0) * y)
    S     = sphere / horizon clipping: column i: z = 2 i / (N - 1) - 1, row j: len = j / (N - 1) = sin^2 sigma,
            S = (1 / pi) int_cap max(cos, 0) dw / len;  shader: uv = (z * 0.5 + 0.5, len), sum = len * S.

The fit itself (objective, optimiser, parameterisation) is documented in bake/kernels/ltc_fit.py
and docs/ltc.md. E and F come from a graded Gauss-Legendre rule in half-vector space (the fit's
target rule, refined), float64 accumulation.
"""

import time

import numpy as np
from numpy.polynomial.legendre import leggauss

from bake.brdf import roughness_to_alpha
from bake.errors import ConfigError

DEFAULT_SIZE = 64
MAX_SIZE = 256
THETA_MAX = 1.57  # the published clamp of theta_v (keeps n.v = 7.96e-4 > 0 in the last row)
# Target rule of the fit: FIT_ORDER^2 Gauss-Legendre nodes per horizon segment (2 segments), i.e.
# 1568 deterministic nodes on g's support (the published fitter: 32 x 32 stratified midpoint samples
# from each of the BRDF and the LTC).
FIT_ORDER = 28
# Hemisphere rule for int D^2 (a smooth, polynomial-like integrand): COSINE_ORDER^2 nodes.
COSINE_ORDER = 16
# Graded rule for E and F: ALBEDO_ORDER Gauss-Legendre nodes on each of ALBEDO_LEVELS + 1 intervals
# [1 - q^k, 1 - q^(k+1)], q = 1/4: resolves the rise of V n.l over ~n.v next to the horizon cut.
# Measured against tests/reference/brdf_ref.py on the full 64 x 64 table: (8, 5) is within 1.6e-5
# for n.v >= 0.1 but 1.8e-3 below; (16, 9) is within 4e-5 everywhere at 12x the cost, so it is
# used only for the grazing rows n.v < GRAZING_NOV.
ALBEDO_RULES = {"default": (8, 5), "grazing": (16, 9)}
GRAZING_NOV = 0.1


# The tables' GGX width floor: the roughness-0 column is fitted (and read) at this alpha.
ALPHA_MIN = 1e-5


def axes(size):
    """Node values of the N-texel axes: (roughness, alpha, cos_theta) (published conventions)."""
    n = int(size)
    r = np.arange(n, dtype=np.float64) / (n - 1)
    alpha = np.maximum(roughness_to_alpha(r), ALPHA_MIN)
    s = np.arange(n, dtype=np.float64) / (n - 1)
    cos_v = np.maximum(1.0 - s * s, np.cos(THETA_MAX))
    return r, alpha, cos_v


def graded_rule(order, levels, q=0.25):
    """Gauss-Legendre nodes / weights on [0, 1] graded towards 1 (see ALBEDO_LEVELS)."""
    x, w = leggauss(order)
    edges = np.r_[1.0 - q ** np.arange(levels + 1), 1.0]
    xs = [0.5 * (b - a) * (x + 1.0) + a for a, b in zip(edges[:-1], edges[1:])]
    ws = [0.5 * (b - a) * w for a, b in zip(edges[:-1], edges[1:])]
    return np.concatenate(xs), np.concatenate(ws)


def unit_rule(order):
    x, w = leggauss(order)
    return 0.5 * (x + 1.0), 0.5 * w


def cosine_rule(order):
    """(x, y, z, weight) nodes of the hemisphere z > 0, y >= 0 half doubled: int F dw ~ sum w F."""
    z, wz = unit_rule(order)
    p, wp_ = unit_rule(order)
    phi = np.pi * p
    zz, pp = np.meshgrid(z, phi, indexing="ij")
    w = np.outer(wz, wp_ * np.pi) * 2.0
    s = np.sqrt(1.0 - zz * zz)
    return np.stack([s * np.cos(pp), s * np.sin(pp), zz, w], axis=-1).reshape(-1, 4)


def albedo_values(alpha, cos_v):
    """(E, F) float64 arrays (len(alpha), len(cos_v)) by the graded half-vector rule."""
    alpha = np.asarray(alpha, np.float64).ravel()
    cos_v = np.asarray(cos_v, np.float64).ravel()
    E = np.zeros((alpha.size, cos_v.size))
    F = np.zeros_like(E)
    grazing = cos_v < GRAZING_NOV
    for key, cols in (("default", ~grazing), ("grazing", grazing)):
        if cols.any():
            E[:, cols], F[:, cols] = _albedo_rule(alpha, cos_v[cols], *ALBEDO_RULES[key])
    return E, F


def _albedo_rule(alpha, cos_v, order, levels):
    from bake import runtime
    from bake.kernels import ltc_fit as k

    wp = runtime.warp()
    x, w = graded_rule(order, levels)
    n = alpha.size * cos_v.size
    out = wp.zeros((n, 2), dtype=wp.float64, device="cpu")
    f32 = lambda a: wp.array(np.asarray(a, np.float32), dtype=float, device="cpu")  # noqa: E731
    runtime.launch_split(k.albedo_table, n, [f32(cos_v), f32(alpha), f32(x), f32(1.0 - x), f32(w), out])
    ef = out.numpy().reshape(alpha.size, cos_v.size, 2)
    return ef[..., 0], ef[..., 1]


def fit_params(alpha, cos_v, order=FIT_ORDER):
    """Nelder-Mead fit per cell: params (n_a, n_t, 4) = (log A, log B, C, Dz) and J (n_a, n_t)."""
    from bake import runtime
    from bake.kernels import ltc_fit as k

    wp = runtime.warp()
    alpha = np.asarray(alpha, np.float64).ravel()
    cos_v = np.asarray(cos_v, np.float64).ravel()
    x, w = unit_rule(order)
    f32 = lambda a: wp.array(np.asarray(a, np.float32), dtype=float, device="cpu")  # noqa: E731
    nodes = wp.zeros((alpha.size, 2 * order * order), dtype=wp.vec4d, device="cpu")
    params = wp.zeros((alpha.size, cos_v.size), dtype=wp.vec4d, device="cpu")
    value = wp.zeros((alpha.size, cos_v.size), dtype=wp.float64, device="cpu")
    cosine = wp.array(cosine_rule(COSINE_ORDER), dtype=wp.vec4d, device="cpu")
    runtime.launch_split(k.fit_rows, alpha.size, [f32(cos_v), f32(alpha), f32(x), f32(1.0 - x), f32(w), cosine, nodes, params, value])
    return params.numpy(), value.numpy()


def params_to_matrices(params, alpha, cos_v):
    """M = R(zeta) K and Minv (float64), shape (n_a, n_t, 3, 3), from the fitted parameters."""
    p = np.asarray(params, np.float64)
    a = np.asarray(alpha, np.float64)[:, None]
    theta = np.arccos(np.asarray(cos_v, np.float64))[None, :]
    A, B, C, Dz = np.exp(p[..., 0]), np.exp(p[..., 1]), p[..., 2], p[..., 3]
    K = np.zeros(p.shape[:2] + (3, 3))
    K[..., 0, 0] = a * A
    K[..., 1, 1] = a * B
    K[..., 0, 2] = a * C
    K[..., 2, 2] = 1.0
    zeta = -theta + a * Dz
    R = np.zeros_like(K)
    R[..., 0, 0] = np.cos(zeta)
    R[..., 2, 0] = -np.sin(zeta)
    R[..., 1, 1] = 1.0
    R[..., 0, 2] = np.sin(zeta)
    R[..., 2, 2] = np.cos(zeta)
    M = R @ K
    # Minv = K^-1 R^T in closed form (no general inverse of a near-singular M)
    Kinv = np.zeros_like(K)
    Kinv[..., 0, 0] = 1.0 / (a * A)
    Kinv[..., 0, 2] = -C / A
    Kinv[..., 1, 1] = 1.0 / (a * B)
    Kinv[..., 2, 2] = 1.0
    Minv = Kinv @ np.swapaxes(R, -1, -2)
    return M, Minv


def pack_ltc1(Minv):
    """(m00, m20, m02, m22) of Minv / Minv[1][1], row-major: the published ltc_1 texel."""
    Mn = Minv / Minv[..., 1:2, 1:2]
    return np.stack([Mn[..., 0, 0], Mn[..., 2, 0], Mn[..., 0, 2], Mn[..., 2, 2]], axis=-1)


def unpack_ltc1(t):
    """The normalised Minv (..., 3, 3) of ltc_1 texels (..., 4)."""
    t = np.asarray(t, np.float64)
    m = np.zeros(t.shape[:-1] + (3, 3))
    m[..., 0, 0], m[..., 2, 0], m[..., 0, 2], m[..., 2, 2] = t[..., 0], t[..., 1], t[..., 2], t[..., 3]
    m[..., 1, 1] = 1.0
    return m


def cap_irradiance(z, l):
    """E / L of a uniformly bright spherical cap whose centre is at cos(theta) = z from the normal
    and whose size is l = sin^2(sigma) (> 0): pi l z when the whole cap is above the horizon, else
    the horizon-clipped closed form (Snyder 1996; in the form of Lagarde & de Rousiers 2014,
    "Moving Frostbite to PBR", listing 7)."""
    z = np.asarray(z, np.float64)
    l = np.asarray(l, np.float64)
    sin_t = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    full = z * z >= l  # the whole cap on one side of the horizon
    x = np.sqrt(np.maximum(1.0 / np.maximum(l, 1e-300) - 1.0, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        y = np.clip(-x * z / np.where(sin_t > 0.0, sin_t, 1.0), -1.0, 1.0)
        st_y = sin_t * np.sqrt(np.maximum(1.0 - y * y, 0.0))
        # atan(st_y / x) with x = 0 (a hemisphere-sized cap) -> pi / 2
        part = (z * np.arccos(y) - x * st_y) * l + np.arctan2(st_y, x)
    return np.where(full, np.pi * l * np.maximum(z, 0.0), np.maximum(part, 0.0))


def sphere_table(size):
    """S[j, i] = (1 / pi) int_cap max(cos, 0) dw / len, z = 2 i / (N - 1) - 1, len = j / (N - 1)
    = sin^2(sigma): cap_irradiance / (pi len); len = 0 is the limit max(z, 0)."""
    n = int(size)
    z = 2.0 * np.arange(n) / (n - 1) - 1.0
    ln = np.arange(n) / (n - 1)
    zz, ll = np.meshgrid(z, ln, indexing="xy")
    m = ll > 0.0
    l_ = np.where(m, ll, 1.0)
    return np.where(m, cap_irradiance(zz, l_) / (np.pi * l_), np.where(zz > 0.0, zz, 0.0))


def validate(size):
    if not 2 <= int(size) <= MAX_SIZE:
        raise ConfigError("--size", f"{size} is out of range (expected 2 .. {MAX_SIZE})")


def build(size=DEFAULT_SIZE):
    """Fit the tables. Returns (ltc1 (N, N, 4) float32, ltc2 (N, N, 4) float32, metadata, extra)
    with rows t, columns a; `extra` holds float64 M, Minv, params and the fit objective."""
    validate(size)
    t0 = time.perf_counter()
    r, alpha, cos_v = axes(size)
    params, value = fit_params(alpha, cos_v)
    t_fit = time.perf_counter() - t0
    M, Minv = params_to_matrices(params, alpha, cos_v)  # [a, t]
    E, F = albedo_values(alpha, cos_v)  # [a, t]
    ltc1 = np.swapaxes(pack_ltc1(Minv), 0, 1)  # -> [t, a, 4]
    ltc2 = np.zeros_like(ltc1)
    ltc2[..., 0] = E.T
    ltc2[..., 1] = F.T
    ltc2[..., 3] = sphere_table(size)
    bad = ~np.isfinite(ltc1)
    if bad.any():
        from bake.errors import BakeError

        t, a = np.argwhere(bad.any(axis=-1))[0]
        raise BakeError("ltc", f"fit produced a non-finite matrix at roughness {r[a]:.4f}, n.v {cos_v[t]:.3g}")
    seconds = time.perf_counter() - t0
    meta = {
        "product": "ltc",
        "size": int(size),
        "seconds": round(seconds, 3),
        "fit_seconds": round(t_fit, 3),
        "conventions": CONVENTIONS,
    }
    extra = {"M": np.swapaxes(M, 0, 1), "Minv": np.swapaxes(Minv, 0, 1), "params": np.swapaxes(params, 0, 1),
             "objective": value.T, "roughness": r, "alpha": alpha, "cos_theta": cos_v}
    return ltc1.astype(np.float32), ltc2.astype(np.float32), meta, extra


CONVENTIONS = {
    "layout": "table[row t][column a][channel]; row 0 first in memory; the same layout as Heitz's ltc_1 / ltc_2",
    "u_axis": "column a: roughness r = a / (N - 1) (perceptual; alpha = max(r^2, 1e-5))",
    "v_axis": "row t: sqrt(1 - cos(theta_v)) = t / (N - 1), theta_v <= 1.57 rad",
    "lookup": "uv = vec2(roughness, sqrt(1 - NoV)) * (N - 1) / N + 0.5 / N, bilinear, clamp-to-edge",
    "ltc_1": "(x, y, z, w) = (m00, m20, m02, m22) of Minv / Minv[1][1] (row-major); "
    "Minv = [[x, 0, z], [0, 1, 0], [y, 0, w]] = GLSL mat3(vec3(x, 0, y), vec3(0, 1, 0), vec3(z, 0, w)) "
    "in the frame (T1 = normalize(V - N NoV), T2 = cross(N, T1), N)",
    "ltc_2": "(E, F, 0, S): E = int f n.l dl, F = int f n.l (1 - v.h)^5 dl (GGX, height-correlated Smith, F = 1); "
    "spec = polygon_sum * (f0 * E + (f90 - f0) * F)",
    "sphere": "ltc_2.w at uv = (z * 0.5 + 0.5, len) * (N - 1) / N + 0.5 / N: S = (1/pi) int_cap max(cos, 0) dw / len, "
    "z = cos(elevation of the cap centre), len = sin^2(sigma); sum = len * S",
    "polygon_sum": "1/(2 pi) sum over the clipped (z > 0) edges of Minv * polygon of acos(p_i . p_j) normalize(p_i x p_j).z",
}
