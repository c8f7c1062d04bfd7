"""Fitted lookups into a GGX prefiltered chain: per (roughness, n.v), where and how blurred a shader
should read the chain so that the split sum matches the full BRDF with the real view direction.

The split sum (Karis 2013, "Real Shading in Unreal Engine 4", eq. 4-5) reads the chain at the mirror
direction R = reflect(-v, n) and at the level of the pixel's roughness, which assumes n = v = R. The
real lobe f(v, l) (n.l) leans from R towards n and narrows / widens with n.v (the notes' "Asymmetric
and Anisotropic Lobes": Kautz & McCool's better lobe per view direction; Iwanicki & Pesce's
Nelder-Mead-fitted approximations for GGX and cube maps). This product fits, per table cell, the
lookup itself and keeps the DFG scale:

    shade = L_pre(dir, lod) * (f0 A + f90 B)              (A, B: bake.products.dfg, unchanged)
    dir   = normalize(mix(R, N, t))                       t in [0, 1] (0: R, the plain lookup)
    lod   = roughness_lod(clamp(r + dr, 0, 1), L, mapping)   dr: a level offset in roughness units
    two taps (taps = 2): 0.5 (L_pre(dir(t1), lod) + L_pre(dir(t2), lod)), t1 <= t2

Table. (N, N, C) float32, the DFG table's axes (bake.products.dfg): column i n.v = (i + 0.5) / N,
row j roughness r = (j + 0.5) / N, read bilinearly with clamp-to-edge at uv = (n.v, r); channels
(t, dr) or (t1, t2, dr).

Target (what is fitted against). For a cell (r, mu = n.v), frames k = (n_k, v_k) with n_k.v_k = mu
(spherical Fibonacci normals, each with its own view azimuth about n; in an environment with bright
texels SUN_FRAMES of them aim the mirror direction at the brightest light, `light_frames`) over every
environment e of the fitting set, the exact integral of the full GGX BRDF with F = 1:

    I_ek = int L_e(l) D(h) V(v, l) (n.l) dl       GGX D (Walter 2007), height-correlated Smith
                                                   V = G2 / (4 n.v n.l) (Heitz 2014 eq. 99)

on a Gauss-Legendre rule in half-vector space (`target_rule`: the LTC fitter's construction,
kernels/ltc_fit.py, in float64 and over the full azimuth), plus the environment's bright texels as
point lights through the same BRDF for lobes wide enough (bake.products.specular.split_lights and
its LIGHT_MIN_TEXELS rule, as the preview's brute force does). Fresnel is not in the fit: F = 1,
and the shader's DFG term scales the fitted lookup by f0 A + f90 B. The fit's own albedo
E = int f (n.l) dl (the rule's weight sum) is the scale in the objective (it equals A + B to ~1e-5).

Objective per cell: the mean over environments of the relative L1 error the preview measures,

    J(p) = mean_e [ sum_k |E L_pre,e(dir_k(p), lod(p)) - I_ek|_1 / sum_k |I_ek|_1 ] + REG |p|^2

with L_pre,e read from the environment's own prefiltered chain (bake.products.specular.prefilter)
through the same trilinear reads as a shader, tabulated once per cell along the R -> N arc at
T_NODES nodes t_m = (m / (T - 1))^2 (interpolated with Catmull-Rom in s = sqrt(t)) and exactly
linear between levels. REG keeps the lookup at R (p = 0) where J is flat (n.v -> 1: R = N).

Optimiser: a grid search over the arc nodes x DR_GRID offsets, then Nelder-Mead (Nelder & Mead 1965)
from the best grid point, per cell: the LTC fitter's (kernels/ltc_fit.py: coefficients 1, 2, 0.5,
0.5, its stop rule) in float64 numpy, the cells of a roughness row in lockstep (`nelder_mead`).
Cells are independent; everything is float64 numpy, so the table is bit-identical for any thread
count of the warp lookups (each lookup is one thread's).
"""

import math
import time

import numpy as np

from bake.brdf import ggx_d, ggx_v, roughness_to_alpha
from bake.brdf.sampling import orthonormal_basis
from bake.errors import ConfigError

DEFAULT_SIZE = 32
MAX_SIZE = 128
TAPS = (1, 2)
# The chain the table is fitted for: the preview's (bake.analysis.preview SPEC_SIZE / SPEC_QUALITY)
# and `bake specular`'s defaults. dr is in roughness units, so the table reads any chain's levels.
CHAIN_SIZE = 128
CHAIN_QUALITY = "production"
MAPPING = "linear"
# Every fitting environment is read as a lat-long of this width (files are resampled down to it):
# the fit is about lobe shapes, not texel detail, and its cost grows with the lookups.
ENV_SIZE = 256
# Procedural environments with structure, always available (so the default table is the same on
# every machine): the default sky (a sun at 35 degrees), a low sun behind, the sun-free sky, a soft
# disk light (a window), and the six coloured axes (hard edges in every direction).
FIT_ENVS = (
    "procedural:sky",
    "procedural:sky:elevation=8,azimuth=150,sun=2e4",
    "procedural:sky:sun=0",
    "procedural:direction:elevation=20,azimuth=-70,radius=12,intensity=40",
    "procedural:axes",
)
FRAMES = 24  # (normal, view) frames per environment and cell
SUN_FRAMES = 8  # of which aimed at the brightest light, in an environment that has lights (light_frames)
LIGHT_SPREAD = 1.0  # their mirror directions within LIGHT_SPREAD alpha radians of the light
RULE_ORDER = 12  # target rule: RULE_ORDER^2 Gauss-Legendre nodes per segment (2 segments), see target_rule
T_NODES = 21  # arc nodes t_m = (m / (T - 1))^2 of the tabulated chain reads
DR_MAX = 0.2  # |dr| <= DR_MAX (roughness units): 1.4 levels of a 128 chain either way
DR_GRID = 11  # offsets of the grid search over [-DR_MAX, DR_MAX]
REG = 1.0e-2  # weight of |p|^2 = s^2 (+ s2^2) + (dr / DR_MAX)^2 in J (relative error units)
# Nelder-Mead stop (the LTC fitter's rule, kernels/ltc_fit.py): the simplex's spread of J below
# NM_TOL |J| + NM_ATOL (J ~ 0.01 .. 1 relative error: 1e-6 is far below what the table's bilinear
# reads resolve), or NM_MAX_ITERS iterations.
NM_TOL = 1.0e-6
NM_ATOL = 1.0e-9
NM_MAX_ITERS = 200


def texel_centres(n):
    """(i + 0.5) / n, i = 0 .. n - 1 (the DFG table's nodes)."""
    return (np.arange(n, dtype=np.float64) + 0.5) / n


def channels(taps):
    return ("t", "dr") if int(taps) == 1 else ("t1", "t2", "dr")


def validate(size, taps=1, envs=None, chain_size=CHAIN_SIZE, mapping=MAPPING):
    from bake.products.specular import MAPPINGS

    if not 2 <= int(size) <= MAX_SIZE:
        raise ConfigError("--size", f"{size} is out of range (expected 2 .. {MAX_SIZE})")
    if int(taps) not in TAPS:
        raise ConfigError("--taps", f"{taps} taps (expected one of {', '.join(map(str, TAPS))})")
    if not 8 <= int(chain_size) <= 1024 or int(chain_size) & (int(chain_size) - 1):
        raise ConfigError("--chain-size", f"{chain_size} (expected a power of two, 8 .. 1024)")
    if mapping not in MAPPINGS:
        raise ConfigError("--mapping", f"unknown mapping {mapping!r} (expected one of {', '.join(MAPPINGS)})")
    if envs is not None and len(envs) == 0:
        raise ConfigError("--env", "no fitting environment (expected at least one)")


# ---------------------------------------------------------------------------- the target rule
def target_rule(nov, alpha, order=RULE_ORDER):
    """Gauss-Legendre rule of int f(v, l) (n.l) g(l) dl in the local frame n = +z, v = (sin, 0, cos)
    for each n.v of `nov` (P,): -> l (P, Q, 3), weights w (P, Q) (w sums to the albedo E, F = 1).

    Half vectors in the GGX variable u = tan^2 / (alpha^2 + tan^2) of theta_h, in which D cos dw_h =
    du dphi / (2 pi) (Walter 2007 eq. 35), and l = reflect(-v, h), dl = 4 (v.h) dw_h (eq. 14):

        f (n.l) dl = 4 V (n.l) (v.h) / cos(theta_h) du dphi / (2 pi).

    u is split at theta_h = pi/4 - theta_v/2 (below it every azimuth reflects above the horizon)
    and theta_h = pi/4 + theta_v/2 (above it none does); phi spans |phi| < phi_max(theta_h), the
    closed-form azimuth of the horizon (kernels/ltc_fit.py, phi_max_of), so the rule integrates a
    smooth integrand on g's support. 2 * order^2 nodes."""
    from numpy.polynomial.legendre import leggauss

    mu = np.clip(np.asarray(nov, np.float64).reshape(-1), 1e-6, 1.0)
    a = float(alpha)
    a2 = a * a
    x, wx = leggauss(int(order))
    x, wx = 0.5 * (x + 1.0), 0.5 * wx
    # the smoothstep s(x) = x^2 (3 - 2 x) on both axes (as kernels/dfg.py): n.l, hence V (n.l), rises
    # like a square root from the horizon cut at the segment ends and at +-phi_max; the substitution
    # flattens both ends so that the rule converges fast (see RULE_ORDER)
    x, wx = x * x * (3.0 - 2.0 * x), 6.0 * x * (1.0 - x) * wx
    theta_v = np.arccos(mu)
    sin_v = np.sqrt(np.maximum(1.0 - mu * mu, 0.0))

    def u_of(theta):
        tn2 = np.tan(theta) ** 2
        return tn2 / (a2 + tn2)

    kinks = [np.zeros_like(mu), u_of(0.25 * np.pi - 0.5 * theta_v), u_of(0.25 * np.pi + 0.5 * theta_v)]
    ls, ws = [], []
    for seg in range(2):
        u0, u1 = kinks[seg][:, None], kinks[seg + 1][:, None]
        du = u1 - u0
        u = u0 + du * x[None, :]  # (P, n)
        # tan^2 = a^2 u / (1 - u): sin and cos of theta_h without 1 - cos^2
        den = np.sqrt(np.maximum(1.0 - u, 0.0) + a2 * u)
        sin_h = a * np.sqrt(u) / den
        cos_h = np.sqrt(np.maximum(1.0 - u, 0.0)) / den
        num = mu[:, None] * (sin_h * sin_h - cos_h * cos_h)
        dn = 2.0 * sin_v[:, None] * sin_h * cos_h
        with np.errstate(divide="ignore", invalid="ignore"):
            c = np.where(dn > 0.0, num / np.where(dn > 0.0, dn, 1.0), np.where(num < 0.0, -1.0, 1.0))
        pmax = np.arccos(np.clip(c, -1.0, 1.0))  # (P, n)
        phi = pmax[:, :, None] * (2.0 * x[None, None, :] - 1.0)  # (P, n_u, n_phi)
        cp, sp = np.cos(phi), np.sin(phi)
        sh, ch = sin_h[:, :, None], cos_h[:, :, None]
        h = np.stack([sh * cp, sh * sp, np.broadcast_to(ch, phi.shape)], axis=-1)
        voh = sin_v[:, None, None] * sh * cp + mu[:, None, None] * ch
        l = 2.0 * voh[..., None] * h
        l[..., 0] -= sin_v[:, None, None]
        l[..., 2] -= mu[:, None, None]
        nol = l[..., 2]
        ok = (nol > 0.0) & (ch > 0.0)
        safe_nol = np.where(ok, nol, 1.0)
        dens = 4.0 * ggx_v(mu[:, None, None], safe_nol, a) * safe_nol * voh / np.where(ch > 0.0, ch, 1.0)
        # du dphi / (2 pi) with phi = pmax (2 x - 1): dphi = 2 pmax dx
        w = np.where(ok, dens, 0.0) * (du * wx[None, :])[:, :, None] * (pmax[:, :, None] / np.pi) * wx[None, None, :]
        ls.append(l.reshape(mu.size, -1, 3))
        ws.append(w.reshape(mu.size, -1))
    return np.concatenate(ls, axis=1), np.concatenate(ws, axis=1)


# ---------------------------------------------------------------------------- frames
GOLDEN = (1.0 + math.sqrt(5.0)) / 2.0


def frames(count, salt=0):
    """`count` normals (K, 3) (spherical Fibonacci, turned about +Y by `salt` golden angles) and a
    view azimuth psi (K,) each (an additive recurrence in sqrt(2)); salt 0 is the fitting set,
    other salts are held out."""
    k = np.arange(int(count), dtype=np.float64)
    z = 1.0 - (2.0 * k + 1.0) / count
    phi = 2.0 * np.pi * np.mod(k / GOLDEN + salt * 0.3819660112501051, 1.0)
    s = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    n = np.stack([s * np.cos(phi), z, s * np.sin(phi)], axis=-1)  # z-axis of the set along +Y
    psi = 2.0 * np.pi * np.mod((k + 0.5 + 7.0 * salt) * math.sqrt(2.0), 1.0)
    return n, psi


def view_vectors(n, psi, nov):
    """v (P, 3) with n.v = nov, its tangential part along e1 = cos psi t + sin psi b ((t, b) =
    bake.brdf.orthonormal_basis(n)); returns (v, e1, e2 = n x e1)."""
    n = np.asarray(n, np.float64)
    t, b = orthonormal_basis(n)
    e1 = np.cos(psi)[..., None] * t + np.sin(psi)[..., None] * b
    e2 = np.cross(n, e1)
    mu = np.asarray(nov, np.float64)[..., None]
    v = np.sqrt(np.maximum(1.0 - mu * mu, 0.0)) * e1 + mu * n
    return v, e1, e2


def local_frame(n, v):
    """(e1, e2, n, n.v) with v = sin e1 + cos n (e1 any tangent where v = n)."""
    n = np.asarray(n, np.float64)
    v = np.asarray(v, np.float64)
    mu = np.sum(n * v, axis=-1)
    tv = v - mu[..., None] * n
    ln = np.linalg.norm(tv, axis=-1)
    t, _ = orthonormal_basis(n)
    e1 = np.where(ln[..., None] > 1e-12, tv / np.maximum(ln, 1e-300)[..., None], t)
    return e1, np.cross(n, e1), n, mu


# ---------------------------------------------------------------------------- environments
class FitEnv:
    """One environment of a fit or a measurement: the map (a lat-long), its level-0 chain for
    the target's reads, its bright texels as lights, and its prefiltered GGX chain."""

    def __init__(self, env, label, chain=None, chain_size=CHAIN_SIZE, quality=CHAIN_QUALITY, mapping=MAPPING):
        from bake.products import specular
        from bake.resample.chain import build_chain

        self.env = env
        self.label = label
        self.source = build_chain(env)
        residual, self.light_dirs, self.light_power = specular.split_lights(env)
        self.residual = build_chain(residual) if residual is not env else self.source
        self.texel = 4.0 * np.pi / (env.faces * env.width * env.height)
        self.chain = chain if chain is not None else specular.prefilter(env, chain_size, quality=quality, mapping=mapping)
        self.levels = [build_chain(lev) for lev in self.chain.levels]

    def uses_lights(self, alpha):
        """The preview's rule: bright texels are point lights for lobes of >= LIGHT_MIN_TEXELS texels."""
        from bake.products import specular

        if alpha <= 0.0 or len(self.light_dirs) == 0:
            return False
        norm, peak = specular.lobe_norm("ggx", float(alpha))
        return norm / peak >= specular.LIGHT_MIN_TEXELS * self.texel


def load_env(spec, size=ENV_SIZE):
    """A fitting environment as a lat-long `size` wide: procedural specs rendered at that size,
    files read and resampled down to it (never up)."""
    from bake.ingest import load
    from bake.resample import resample

    spec = str(spec)
    if spec.startswith("procedural:"):
        return load(spec, size=size)
    env = load(spec)
    if env.layout != "latlong" or env.width > size:
        env = resample(env, "latlong", min(size, max(env.width, 2)) if env.layout == "latlong" else size)
    return env


def _lookup(chain, layout, dirs):
    from bake.resample import lookup

    flat = np.ascontiguousarray(dirs.reshape(-1, 3), np.float32)
    return lookup(chain, layout, flat, 0.0).astype(np.float64).reshape(dirs.shape)


def target_directions(n, v, alpha, order=RULE_ORDER):
    """The target rule of every pixel in the world: (l (P, Q, 3), w (P, Q), n (P, 3), n.v (P,))."""
    e1, e2, nn, mu = local_frame(n, v)
    l, w = target_rule(mu, alpha, order)
    world = l[..., 0:1] * e1[:, None, :] + l[..., 1:2] * e2[:, None, :] + l[..., 2:3] * nn[:, None, :]
    return world, w, nn, mu


def exact_radiance(fenv, n, v, alpha, order=RULE_ORDER, rule=None):
    """I = int L(l) f(v, l) (n.l) dl (F = 1) per pixel (P, 3) float64 for normals n, views v (P, 3)
    and one alpha: the target rule on the map (bilinear reads of its level 0) and its bright texels
    as point lights when the lobe is wide enough (FitEnv.uses_lights). Also returns E (P,).
    `rule`: target_directions(n, v, alpha, order), when several environments share it."""
    world, w, nn, mu = target_directions(n, v, alpha, order) if rule is None else rule
    lights = fenv.uses_lights(alpha)
    rad = _lookup(fenv.residual if lights else fenv.source, fenv.env.layout, world)
    out = np.einsum("pq,pqc->pc", w, rad)
    if lights:
        out += point_lights(fenv.light_dirs, fenv.light_power, nn, np.asarray(v, np.float64), mu, alpha)
    return out, w.sum(axis=1)


def point_lights(ldir, power, n, v, mu, alpha):
    """sum_i f(v, l_i) (n.l_i) P_i (F = 1) per pixel: D(h) V (n.l) with h = normalize(v + l)."""
    ldir = np.asarray(ldir, np.float64)
    nol = n @ ldir.T  # (P, K)
    h = v[:, None, :] + ldir[None, :, :]
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    noh = np.sum(h * n[:, None, :], axis=-1)
    ok = nol > 0.0
    fl = np.where(ok, ggx_d(noh, alpha) * ggx_v(mu[:, None], np.where(ok, nol, 1.0), alpha) * nol, 0.0)
    return fl @ np.asarray(power, np.float64)


# ---------------------------------------------------------------------------- chain reads
def lod_of(roughness, levels, mapping=MAPPING):
    from bake.products.specular import roughness_lod

    return np.clip(roughness_lod(np.clip(roughness, 0.0, 1.0), levels, mapping), 0.0, levels - 1)


def read_levels(level_chains, layout, dirs, lod):
    """Trilinear read (bilinear in each level, linear between levels) at per-direction lod."""
    L = len(level_chains)
    dirs = np.asarray(dirs, np.float64).reshape(-1, 3)
    lod = np.broadcast_to(np.clip(np.asarray(lod, np.float64), 0.0, L - 1), (dirs.shape[0],))
    l0 = np.minimum(np.floor(lod).astype(int), L - 1)
    l1 = np.minimum(l0 + 1, L - 1)
    f = lod - l0
    out = np.zeros((dirs.shape[0], 3))
    for lev in np.unique(np.concatenate([l0, l1[f > 0.0]])):
        w = np.where(l0 == lev, 1.0 - f, 0.0) + np.where((l1 == lev) & (l1 != l0), f, 0.0)
        m = w > 0.0
        if m.any():
            out[m] += w[m, None] * _lookup(level_chains[lev], layout, dirs[m])
    return out


def bent(R, N, t):
    d = (1.0 - t)[..., None] * R + t[..., None] * N
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


# ---------------------------------------------------------------------------- the fit
def arc_nodes(count=T_NODES):
    """s_m = m / (T - 1), t_m = s_m^2: the tabulated points of the R -> N arc."""
    s = np.arange(count, dtype=np.float64) / (count - 1)
    return s, s * s


def catmull_rom(x, n):
    """Indices (..., 4) and weights (..., 4) of the Catmull-Rom interpolant at x in [0, n - 1]
    (clamped end nodes): it passes through the nodes and has a continuous slope."""
    x = np.asarray(x, np.float64)
    i = np.clip(np.floor(x).astype(int), 0, n - 2)
    f = (x - i)[..., None]
    w = np.concatenate([((-f + 2.0) * f - 1.0) * f * 0.5, ((3.0 * f - 5.0) * f * f + 2.0) * 0.5,
                        ((-3.0 * f + 4.0) * f + 1.0) * f * 0.5, (f - 1.0) * f * f * 0.5], axis=-1)
    idx = np.clip(i[..., None] + np.arange(-1, 3), 0, n - 1)
    return idx, w


class Row:
    """The tabulated reads and targets of the M cells (r, n.v_i) of one roughness row, batched:

        C (M, T, Lw, E, K * 3)  chain reads along the arc nodes at levels lev0 .. lev0 + Lw - 1
        I (M, E, K * 3)         the exact integrals (target_rule + lights)
        albedo (M,)             E = int f (n.l) dl, the rule's weight sum (F = 1)
        norm (M, E)             sum_k |I|_1 per environment
    """

    def __init__(self, r, C, I, albedo, lev0, levels, mapping):
        from bake.products.specular import MAPPINGS

        self.r = float(r)
        self.C = np.ascontiguousarray(C)
        self.I = np.ascontiguousarray(I)
        self.albedo = np.asarray(albedo, np.float64)
        self.lev0, self.levels, self.mapping = lev0, levels, mapping
        self.M, self.T, self.Lw = self.C.shape[:3]
        self.norm = np.maximum(np.abs(self.I).sum(axis=2), 1e-300)
        self._flat = self.C.reshape(self.M * self.T * self.Lw, -1)  # rows (cell, arc node, level)
        self._base = (np.arange(self.M) * (self.T * self.Lw))[:, None]
        self._inv = 1.0 / (self.norm * self.norm.shape[1])
        self._lod = MAPPINGS[mapping][1]  # roughness -> lod / (L - 1)
        self.lo = max(-DR_MAX, -self.r)
        self.hi = min(DR_MAX, 1.0 - self.r)

    def _levels(self, dr):
        lod = self._lod(np.clip(self.r + dr, 0.0, 1.0)) * (self.levels - 1) - self.lev0
        lod = np.clip(lod, 0.0, self.Lw - 1.0)
        l0 = np.minimum(np.floor(lod).astype(int), self.Lw - 1)
        return l0, np.minimum(l0 + 1, self.Lw - 1), lod - l0

    def read(self, s, dr):
        """L_pre (M, E, K * 3) at arc parameters s (M,) (t = s^2) and offsets dr (M,), from the
        tabulated reads: Catmull-Rom along the arc, linear between levels (a trilinear read)."""
        idx, wt = catmull_rom(np.clip(s, 0.0, 1.0) * (self.T - 1), self.T)  # (M, 4)
        l0, l1, f = self._levels(np.asarray(dr, np.float64))
        rows = (idx[:, :, None] * self.Lw + np.stack([l0, l1], axis=-1)[:, None, :]).reshape(self.M, 8)
        w = (wt[:, :, None] * np.stack([1.0 - f, f], axis=-1)[:, None, :]).reshape(self.M, 8)
        sub = self._flat[(rows + self._base).ravel()].reshape(self.M, 8, -1)  # (M, 8, E K3)
        return np.einsum("mk,mkx->mx", w, sub).reshape(self.I.shape)

    def error(self, pred):
        """(M,) mean over environments of sum_k |E pred - I|_1 / sum_k |I|_1."""
        d = np.abs(self.albedo[:, None, None] * pred - self.I).sum(axis=2)
        return np.sum(d * self._inv, axis=1)

    def predict(self, p, taps):
        s = np.clip(p[:, :taps], 0.0, 1.0)
        dr = np.clip(p[:, taps], self.lo, self.hi)
        pred = self.read(s[:, 0], dr)
        for k in range(1, taps):
            pred = pred + self.read(s[:, k], dr)
        return pred / taps, s, dr

    def objective(self, p, taps):
        """J (M,) at p (M, taps + 1) = (s..., dr) per cell, clamped to the bounds (s in [0, 1],
        r + dr in [0, 1], |dr| <= DR_MAX): outside them J is its value on the bound."""
        pred, s, dr = self.predict(np.asarray(p, np.float64), taps)
        return self.error(pred) + REG * (np.sum(s * s, axis=1) + (dr / DR_MAX) ** 2)

    def grid_start(self):
        """The best (s, dr) per cell over the arc nodes x DR_GRID offsets (tabulated reads, exact)."""
        s_nodes, _ = arc_nodes(self.T)
        best = np.full(self.M, np.inf)
        s0 = np.zeros(self.M)
        dr0 = np.zeros(self.M)
        for dr in np.linspace(self.lo, self.hi, DR_GRID):
            l0, l1, f = self._levels(np.full(self.M, dr))
            m = np.arange(self.M)
            pred = self.C[m, :, l0] * (1.0 - f)[:, None, None, None] + self.C[m, :, l1] * f[:, None, None, None]
            d = np.abs(self.albedo[:, None, None, None] * pred - self.I[:, None]).sum(axis=3)  # (M, T, E)
            errs = np.sum(d * self._inv[:, None, :], axis=2) + REG * (s_nodes ** 2 + (dr / DR_MAX) ** 2)
            k = np.argmin(errs, axis=1)
            e = errs[m, k]
            better = e < best
            best = np.where(better, e, best)
            s0 = np.where(better, s_nodes[k], s0)
            dr0 = np.where(better, dr, dr0)
        return s0, dr0


def nelder_mead(fun, simplex, tol=NM_TOL, atol=NM_ATOL, max_iters=NM_MAX_ITERS):
    """Minimise M independent problems at once from their start simplices (M, d + 1, d); fun maps
    points (M, d) to values (M,). The LTC fitter's Nelder-Mead (kernels/ltc_fit.py, nelder_mead:
    reflection 1, expansion 2, contraction 0.5, shrink 0.5; a problem stops when its simplex's
    spread of values is <= tol |f_best| + atol, or after max_iters iterations), in float64 and in
    lockstep: every problem takes its own branch; a stopped problem is left unchanged. Returns
    (best points (M, d), their values (M,), iterations run (M,))."""
    sx = np.array(simplex, np.float64)
    M, npts, d = sx.shape
    fx = np.stack([fun(sx[:, i]) for i in range(npts)], axis=1)
    m = np.arange(M)
    active = np.ones(M, bool)
    iters = np.zeros(M, int)
    for _ in range(max_iters):
        order = np.argsort(fx, axis=1, kind="stable")
        ib, iw, isw = order[:, 0], order[:, -1], order[:, -2]
        fb, fw, fsw = fx[m, ib], fx[m, iw], fx[m, isw]
        active &= ~(fw - fb <= tol * np.abs(fb) + atol)
        if not active.any():
            break
        iters += active
        xw = sx[m, iw]
        cen = (sx.sum(axis=1) - xw) / (npts - 1)
        xr = cen + (cen - xw)
        fr = fun(xr)
        xe = cen + 2.0 * (cen - xw)
        expand = fr < fb
        fe = np.where(expand, fun(np.where(expand[:, None], xe, xr)), np.inf)
        contract = ~expand & ~(fr < fsw)
        xc = cen + 0.5 * (np.where((fr < fw)[:, None], xr, xw) - cen)
        fc = np.where(contract, fun(np.where(contract[:, None], xc, xr)), np.inf)
        new_x = np.where((expand & (fe < fr))[:, None], xe, xr)
        new_f = np.where(expand & (fe < fr), fe, fr)
        shrink = contract & ~(fc < np.minimum(fr, fw))
        take_c = contract & ~shrink
        new_x = np.where(take_c[:, None], xc, new_x)
        new_f = np.where(take_c, fc, new_f)
        upd = active & ~shrink
        sx[m[upd], iw[upd]] = new_x[upd]
        fx[m[upd], iw[upd]] = new_f[upd]
        sh = active & shrink
        if sh.any():
            xb = sx[m, ib]
            for i in range(npts):
                moved = sh & (i != ib)
                if moved.any():
                    pts = np.where(moved[:, None], xb + 0.5 * (sx[:, i] - xb), sx[:, i])
                    sx[moved, i] = pts[moved]
                    fx[moved, i] = fun(pts)[moved]
    ib = np.argmin(fx, axis=1)
    return sx[m, ib], fx[m, ib], iters


def fit_row(row, taps):
    """Nelder-Mead from each cell's best grid point: -> (params (M, taps + 1) = (t..., dr), fitted
    error (M,), plain error (M,), iterations (M,)); the errors are J without REG."""
    s0, dr0 = row.grid_start()
    step_s = 1.0 / (row.T - 1)
    step_dr = (row.hi - row.lo) / (DR_GRID - 1)
    if taps == 1:
        x0 = np.stack([s0, dr0], axis=1)
    else:
        x0 = np.stack([np.maximum(s0 - 0.5 * step_s, 0.0), np.minimum(s0 + 0.5 * step_s, 1.0), dr0], axis=1)
    steps = np.array([step_s] * taps + [step_dr])
    simplex = np.stack([x0] + [x0 + np.eye(taps + 1)[k] * steps[k] for k in range(taps + 1)], axis=1)
    p, _, iters = nelder_mead(lambda q: row.objective(q, taps), simplex)
    pred, s, dr = row.predict(p, taps)
    s = np.sort(s, axis=1)
    plain = row.error(row.read(np.zeros(row.M), np.zeros(row.M)))
    return np.concatenate([s * s, dr[:, None]], axis=1), row.error(pred), plain, iters


def light_frames(fenv, novs, count, alpha, salt=0):
    """`count` frames per n.v of `novs` (M * count, 3) whose mirror direction R falls on the lobe
    around the environment's brightest light l: R = l turned by up to LIGHT_SPREAD alpha radians
    (a Fibonacci disk), n at theta_v = acos(n.v) from R about it, v = 2 (n.v) n - R. Uniform frames
    would see a sun in a lobe of r = 0.3 about once in 100: these make the sun's highlight part of
    the fit in proportion to what it weighs in a rendering's error."""
    l = fenv.light_dirs[int(np.argmax(fenv.light_power @ fenv.env.luma()))]
    k = np.arange(count, dtype=np.float64)
    rho = LIGHT_SPREAD * alpha * np.sqrt((k + 0.5) / count)
    phi = 2.0 * np.pi * np.mod(k / GOLDEN + 0.1 * salt, 1.0)
    a, b = orthonormal_basis(l)
    R = np.cos(rho)[:, None] * l + np.sin(rho)[:, None] * (np.cos(phi)[:, None] * a + np.sin(phi)[:, None] * b)
    ta, tb = orthonormal_basis(R)
    psi = 2.0 * np.pi * np.mod((k + 0.25 + 3.0 * salt) * math.sqrt(2.0), 1.0)
    side = np.cos(psi)[:, None] * ta + np.sin(psi)[:, None] * tb
    mu = np.repeat(np.asarray(novs, np.float64), count)[:, None]
    Rm = np.tile(R, (len(novs), 1))
    n = mu * Rm + np.sqrt(np.maximum(1.0 - mu * mu, 0.0)) * np.tile(side, (len(novs), 1))
    return n, 2.0 * mu * n - Rm


def fit_row_data(fenvs, r, novs, n_frames=FRAMES, salt=0, mapping=MAPPING, order=RULE_ORDER, sun_frames=None):
    """The Row of roughness r (one cell per n.v of `novs`): frames, targets, tabulated reads. In an
    environment with bright texels (split_lights), the last `sun_frames` (default SUN_FRAMES) frames
    of every cell are light_frames."""
    sun_frames = SUN_FRAMES if sun_frames is None else sun_frames
    alpha = roughness_to_alpha(r)
    levels = len(fenvs[0].levels)
    lo = float(lod_of(r - DR_MAX, levels, mapping))
    hi = float(lod_of(r + DR_MAX, levels, mapping))
    lev0, lev1 = int(math.floor(lo)), min(int(math.ceil(hi)), levels - 1)
    _, t_nodes = arc_nodes()
    n0, psi = frames(n_frames, salt)
    M = len(novs)
    nrm = np.tile(n0, (M, 1))
    mu = np.repeat(np.asarray(novs, np.float64), n_frames)
    v, _, _ = view_vectors(nrm, np.tile(psi, M), mu)
    rule = target_directions(nrm, v, alpha, order)
    Cs, Is, albedo = [], [], None
    for fe in fenvs:
        if len(fe.levels) != levels:
            raise ConfigError("chain", f"{fe.label}: {len(fe.levels)} levels (expected {levels}, like the first environment)")
        n_e, v_e, rule_e = nrm, v, rule
        S = min(sun_frames, n_frames) if len(fe.light_dirs) else 0
        if S:  # the last S frames of every cell aim at the brightest light instead
            n_s, v_s = light_frames(fe, novs, S, alpha, salt)
            keep = np.tile(np.arange(n_frames) < n_frames - S, M)
            n_e, v_e = nrm.copy(), v.copy()
            n_e[~keep], v_e[~keep] = n_s, v_s
            rule_s = target_directions(n_s, v_s, alpha, order)
            rule_e = tuple(np.concatenate([a[keep], b]) for a, b in zip(rule, rule_s))
            order_e = np.argsort(np.concatenate([np.flatnonzero(keep), np.flatnonzero(~keep)]), kind="stable")
            rule_e = tuple(a[order_e] for a in rule_e)
        I, E = exact_radiance(fe, n_e, v_e, alpha, order, rule_e)
        albedo = E.reshape(M, n_frames)[:, 0] if albedo is None else albedo
        R = 2.0 * mu[:, None] * n_e - v_e
        arc = bent(R[:, None, :], n_e[:, None, :], np.broadcast_to(t_nodes, (R.shape[0], t_nodes.size)))  # (P, T, 3)
        C = np.stack([_lookup(fe.levels[lv], fe.chain.layout, arc) for lv in range(lev0, lev1 + 1)], axis=2)
        Cs.append(C.reshape(M, n_frames, t_nodes.size, lev1 - lev0 + 1, 3))
        Is.append(I.reshape(M, n_frames, 3))
    C = np.stack(Cs, axis=1)  # (M, E, K, T, Lw, 3)
    C = C.transpose(0, 3, 4, 1, 2, 5).reshape(M, t_nodes.size, lev1 - lev0 + 1, len(fenvs), n_frames * 3)
    I = np.stack(Is, axis=1).reshape(M, len(fenvs), n_frames * 3)
    return Row(r, C, I, albedo, lev0, levels, mapping)


def fit(fenvs, size=DEFAULT_SIZE, taps=1, mapping=MAPPING, n_frames=FRAMES):
    """Fit the table: (table (size, size, C) float32, stats: fitted and plain J per cell, iterations)."""
    axis = texel_centres(size)
    table = np.zeros((size, size, len(channels(taps))))
    j_fit = np.zeros((size, size))
    j_plain = np.zeros((size, size))
    iters = 0
    for j, r in enumerate(axis):
        row = fit_row_data(fenvs, float(r), axis, n_frames, 0, mapping)
        table[j], j_fit[j], j_plain[j], it = fit_row(row, int(taps))
        iters += int(it.sum())
    return table.astype(np.float32), {"fit_error": j_fit, "plain_error": j_plain, "iterations": iters}


def build(size=DEFAULT_SIZE, taps=1, envs=FIT_ENVS, chain_size=CHAIN_SIZE, mapping=MAPPING, files=None):
    """Prepare the fitting environments (chains) and fit. Returns (table, meta, stats)."""
    envs = list(envs)
    validate(size, taps, envs, chain_size, mapping)
    t0 = time.perf_counter()
    fenvs = []
    file_iter = iter(files or [])
    for spec in envs:
        src = spec if str(spec).startswith("procedural:") else next(file_iter, spec)
        fenvs.append(FitEnv(load_env(src), str(spec), chain_size=chain_size, mapping=mapping))
    t1 = time.perf_counter()
    table, stats = fit(fenvs, size, int(taps), mapping)
    t2 = time.perf_counter()
    if not np.all(np.isfinite(table)):
        from bake.errors import BakeError

        raise BakeError("lookup", "the fit produced a non-finite table entry")
    meta = {
        "product": "lookup",
        "kind": f"ggx_{int(taps)}tap",
        "size": int(size),
        "taps": int(taps),
        "channels": list(channels(taps)),
        "envs": [str(e) for e in envs],
        "chain": {"size": int(chain_size), "quality": CHAIN_QUALITY, "mapping": mapping, "env_size": ENV_SIZE},
        "fit": {"frames": FRAMES, "rule_nodes": 2 * RULE_ORDER * RULE_ORDER, "arc_nodes": T_NODES,
                "dr_max": DR_MAX, "reg": REG, "iterations": int(stats["iterations"]),
                "median_fit_error": round(float(np.median(stats["fit_error"])), 6),
                "median_plain_error": round(float(np.median(stats["plain_error"])), 6)},
        "seconds": {"prepare": round(t1 - t0, 3), "fit": round(t2 - t1, 3)},
        "conventions": conventions(int(taps), mapping),
    }
    return table, meta, stats


def conventions(taps=1, mapping=MAPPING):
    two = int(taps) == 2
    return {
        "layout": "table[row j][column i][channel]; row 0 first in memory (top row of an image file)",
        "u_axis": "column i: n.v = (i + 0.5) / N (texel centres)",
        "v_axis": "row j: perceptual roughness r = (j + 0.5) / N; alpha = r^2 (bake.brdf.roughness_to_alpha)",
        "lookup": "texture(lookup, vec2(NoV, roughness)) with bilinear filtering and clamp-to-edge",
        "channels": "(t1, t2, dr)" if two else "(t, dr)",
        "direction": ("dir_k = normalize(mix(R, N, t_k)), R = reflect(-V, N); radiance = 0.5 (L(dir_1) + L(dir_2))"
                      if two else "dir = normalize(mix(R, N, t)), R = reflect(-V, N)"),
        "level": f"lod = roughness_lod(clamp(r + dr, 0, 1), levels, {mapping!r}) (bake.products.specular), "
                 "read trilinearly (textureLod)",
        "shade": "spec = prefiltered(dir, lod) * (f0 A + f90 B) with the DFG table (bake.products.dfg, unchanged)",
        "fit": "Nelder-Mead per cell against the exact GGX integral (height-correlated Smith, F = 1, real view "
               "direction), relative L1 error over an environment set (bake.products.lookup)",
    }


# ---------------------------------------------------------------------------- shading
def _dfg_table():
    from bake.products import dfg

    key = "single64"
    if key not in _DFG:
        _DFG[key] = dfg.build(size=64, kind="single")[0]
    return _DFG[key]


_DFG = {}


def _prepare(chain, n, v, roughness):
    from bake.resample.chain import build_chain

    n = np.asarray(n, np.float64).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    v = np.broadcast_to(np.asarray(v, np.float64), n.shape)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    r = np.broadcast_to(np.asarray(roughness, np.float64), (n.shape[0],))
    mu = np.sum(n * v, axis=1)
    R = 2.0 * mu[:, None] * n - v
    return n, v, r, np.clip(mu, 0.0, 1.0), R, [build_chain(lev) for lev in chain.levels]


def lookup_params(table, nov, roughness):
    """(t (P, taps), dr (P,)) read from the table at (n.v, roughness) as a shader does."""
    from bake.analysis.lut import read_bilinear

    p = read_bilinear(np.asarray(table, np.float64), nov, roughness)
    return p[..., :-1], p[..., -1]


def prefiltered(chain, n, v, roughness, table):
    """L_pre at the fitted lookup (P, 3) float64: normals n (P, 3), views v (P, 3) or (3,), roughness
    scalar or (P,); `table` a lookup table (N, N, 2 or 3). The replacement of the plain R read."""
    n, v, r, mu, R, lv = _prepare(chain, n, v, roughness)
    t, dr = lookup_params(table, mu, r)
    lod = lod_of(r + dr, len(lv), chain.mapping)
    out = np.zeros((n.shape[0], 3))
    for k in range(t.shape[1]):
        out += read_levels(lv, chain.layout, bent(R, n, t[:, k]), lod)
    return out / t.shape[1]


def prefiltered_plain(chain, n, v, roughness, table=None):
    """L_pre at R and lod(r): the plain split-sum read (bake.analysis.preview.read_chain). `table`
    is ignored (the same signature as `prefiltered`)."""
    n, v, r, mu, R, lv = _prepare(chain, n, v, roughness)
    return read_levels(lv, chain.layout, R, lod_of(r, len(lv), chain.mapping))


def shade(chain, n, v, roughness, table, f0=1.0, f90=1.0, dfg_table=None):
    """Specular radiance (P, 3) of the fitted lookup: prefiltered(...) * (f0 A + f90 B), the DFG
    table (single kind; default a 64^2 one) read at (n.v, roughness). f0 scalar or (3,)."""
    return _scale(prefiltered(chain, n, v, roughness, table), n, v, roughness, f0, f90, dfg_table)


def shade_plain(chain, n, v, roughness, table=None, f0=1.0, f90=1.0, dfg_table=None):
    """The plain split sum with the same signature as `shade` (`table` ignored)."""
    return _scale(prefiltered_plain(chain, n, v, roughness), n, v, roughness, f0, f90, dfg_table)


def _scale(pre, n, v, roughness, f0, f90, dfg_table):
    from bake.analysis.lut import read_bilinear

    n = np.asarray(n, np.float64).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    v = np.broadcast_to(np.asarray(v, np.float64), n.shape)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    mu = np.clip(np.sum(n * v, axis=1), 0.0, 1.0)
    r = np.broadcast_to(np.asarray(roughness, np.float64), (n.shape[0],))
    ab = read_bilinear(_dfg_table() if dfg_table is None else dfg_table, mu, r)
    return pre * (np.asarray(f0, np.float64) * ab[:, 0:1] + float(f90) * ab[:, 1:2])


# ---------------------------------------------------------------------------- measurement
def frame_errors(fenv, table, roughness, novs, n_frames=FRAMES, salt=1, dfg_table=None):
    """Relative L1 error sum |shade - I| / sum |I| of the fitted and the plain lookup against the
    exact integral (F = 1, f0 = f90 = 1 through the DFG table), per roughness of `roughness`, on
    n_frames frames of the held-out set `salt` at every n.v of `novs`: -> (fitted (R,), plain (R,))."""
    n0, psi = frames(n_frames, salt)
    M = len(novs)
    nrm = np.tile(n0, (M, 1))
    mu = np.repeat(np.asarray(novs, np.float64), n_frames)
    v, _, _ = view_vectors(nrm, np.tile(psi, M), mu)
    fitted, plain = [], []
    for r in np.atleast_1d(roughness):
        I, _ = exact_radiance(fenv, nrm, v, roughness_to_alpha(float(r)))
        den = max(np.abs(I).sum(), 1e-300)
        fitted.append(np.abs(shade(fenv.chain, nrm, v, r, table, dfg_table=dfg_table) - I).sum() / den)
        plain.append(np.abs(shade_plain(fenv.chain, nrm, v, r, dfg_table=dfg_table) - I).sum() / den)
    return np.array(fitted), np.array(plain)


# ---------------------------------------------------------------------------- the preview's table
CACHE_BYTES = 16 << 20  # the kept default tables (a 32^2 table is ~20 KB of JSON)


def cached_table(size=DEFAULT_SIZE, taps=1):
    """The default fit (FIT_ENVS, CHAIN_SIZE, MAPPING) at `size` / `taps`, kept in
    $BAKE_CACHE_DIR/lookup keyed by the settings and the code version of this package's import
    closure (bake.codeversion), so that `bake preview --lookup fitted` fits once (~20 s) and then
    reads ~1 ms. A damaged or stale entry is fitted again; a read-only cache only costs the fit."""
    from bake import cache
    from bake.codeversion import code_version
    from bake.runtime import cache_dir

    validate(size, taps)
    store = cache.Store(cache_dir() / "lookup", ".json", CACHE_BYTES)
    key = ("table", int(size), int(taps), FIT_ENVS, CHAIN_SIZE, CHAIN_QUALITY, MAPPING, ENV_SIZE)
    path = store.path(code_version((__name__,)), key)
    try:
        doc = cache.unseal(path.read_bytes())
    except OSError:
        doc = None
    if doc is not None and doc.get("key") == repr(key):
        cache.used(path)
        return np.array(doc["table"], np.float32).reshape(doc["shape"])
    table, _, _ = build(size=size, taps=taps)
    try:
        store.publish(path, [cache.seal({"key": repr(key), "shape": list(table.shape), "table": table.ravel().tolist()})])
    except OSError:
        pass
    return table
