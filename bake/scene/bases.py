"""Lightmap bases: what a (directional) lightmap texel stores, which projections of the incident
radiance its fit needs, and how a shader reconstructs irradiance from it.

The integrator (lighting.py) estimates, at a texel with orthonormal frame (t, b, n),

    P_j = int_{H(n)} L_i(w) g_j(w) dw                                                   (1)

for the kernels g_j every requested basis lists (`Basis.kernels`); L_i is zero below the surface.
A basis turns the estimates of its P_j (mean, standard error, and K independent group means) into
what is stored (`Basis.fit`) and reconstructs the irradiance for a (normal-mapped) normal n'
(`Basis.reconstruct`). E is irradiance, NOT divided by pi: a Lambertian surface of albedo rho shows
rho E / pi.

  irradiance  world-free scalar.  g = n.w.  Stores E (RGB).

  hl2         tangent space (t, b, n).  g_k = max(m_k . w, 0) for Valve's three directions
              m_0 = (-1/sqrt6,  1/sqrt2, 1/sqrt3), m_1 = (-1/sqrt6, -1/sqrt2, 1/sqrt3),
              m_2 = (sqrt(2/3), 0, 1/sqrt3)     (McTaggart 2004; the notes, section 3).
              Stores E_k (RGB each): the irradiance a surface facing m_k receives from the light
              above the *texel's* surface (H(n)) -- "the irradiance each direction sees".
              Shader: d_k = max(m_k . n', 0)^2 / sum_j max(m_j . n', 0)^2,  E(n') = sum_k d_k E_k
              (Green 2007, "Efficient Self-Shadowed Radiosity Normal Mapping", sec. 2; n' the
              tangent-space normal-map normal). The weights sum to 1, so E(n') <= max_k E_k.
              Known response (closed forms, tests/products/test_lightmap_bases.py): the flat
              normal reads mean_k E_k, which is (1 + 1/sqrt3)/2 = 0.789 of E(n) under a uniform
              sky and 1/sqrt3 = 0.577 of it for light along n: Valve's basis trades the flat
              response for normal-map detail; the scalar `irradiance` lightmap is the exact one.

  sh_l1       world space (bake's frame: +Y up, -Z forward).  g_i = Y_i(w), i = 0..3, the real SH
              of bake.products.irradiance (R&H 2001 order Y00, Y1-1 ~ y, Y10 ~ z, Y11 ~ x, no
              Condon-Shortley phase).  Stores the radiance projections L_i (RGB each).
              Linear shader (Ramamoorthi & Hanrahan 2001, eq. 8, A_0 = pi, A_1 = 2 pi / 3):
                  E(n') = c0 + c . n',   c0 = (sqrt(pi)/2) L_0,
                  c = sqrt(pi/3) (L_3, L_1, L_2)          (the x, y, z gradient)
              -- per channel the (c, c0) layout of Unity's L0/L1 probe constants (unity_SHAr/g/b:
              xyz gradient, w constant, dotted with (n, 1)); `shader_constants` returns them
              divided by pi (outgoing radiance for albedo 1), in glTF axes (an engine with other
              axes converts the gradient like a normal). Non-linear shader (`geomerics`): the
              Geomerics reconstruction (Hazel, CEDEC 2015, "Reconstructing Diffuse Lighting from
              Spherical Harmonic Data"; Bakery's SH lightmaps use it):
                  R0 = c0, R1 = c / 2, r = |R1| / R0, q = (1 + n'.R1/|R1|) / 2,
                  E = R0 (a + (1 - a)(p + 1) q^p),  p = 1 + 2 r,  a = (1 - r) / (1 + r);
              non-negative, exact for a single direction at n' = that direction. Linear L1 never
              exceeds 3/4 of int L (|c| <= sqrt(pi/3) |L1| and the vector irradiance is at most
              int L), but over-reads grazing light (E = int L (1/4 + cos/2) for one direction).

  ahd         tangent space.  Ambient A (RGB), directional colour D (RGB) and a unit direction h
              (z >= 0), E(n') = A + D max(n' . h, 0).  The fit is the heuristic of the notes /
              RTR4 sec. 10.3.3 ("projected into SH, the optimal linear direction orients the
              cosine lobe, then least squares gives ambient and highlight"), the basis Call of
              Duty used (Iwanicki & Pesce 2015, "Approximate Models for Physically Based
              Rendering", SIGGRAPH PBS course), with one constraint of our own:
                h  = the luminance of the vector irradiance int L w dw (= the SH band-1 direction)
                A, D minimise sum_j w_j (A + D c_j - E(n'_j))^2 over a fixed hemisphere rule of
                normals n'_j (AHD_RINGS Gauss-Legendre rings in cos x AHD_AZIMUTHS azimuths),
                c_j = max(n'_j . h, 0), subject to A + D c_n = E(n) (c_n = h_z):
                  D = sum_j w_j (c_j - c_n)(E_j - E_n) / sum_j w_j (c_j - c_n)^2,  A = E_n - D c_n
              so the flat normal reads exactly the scalar irradiance (the notes, section 7:
              consistency between representations). E(n'_j) are projections (1) with
              g = max(n'_j . w, 0), estimated from the same rays.  A single direction is fitted
              exactly (A = 0, D = its irradiance at normal incidence), a uniform sky exactly
              (h = n, A = D = pi L / 2).

Errors: the linear bases report the standard error of each stored value (from the integrator's
per-sample variance). AHD is non-linear in the projections; its errors are the spread of the
fits of the integrator's K independent sample groups (SE = std / sqrt(K)); the direction's error
is an angle in radians.

References
  McTaggart 2004, "Half-Life 2 / Valve Source Shading", GDC.
  Green 2007, "Efficient Self-Shadowed Radiosity Normal Mapping", SIGGRAPH course.
  Ramamoorthi & Hanrahan 2001, "An Efficient Representation for Irradiance Environment Maps".
  Sloan 2008, "Stupid Spherical Harmonics (SH) Tricks" (the band windows bake.products.irradiance has).
  Hazel (Geomerics) 2015, "Reconstructing Diffuse Lighting from Spherical Harmonic Data", CEDEC.
  Iwanicki & Pesce 2015, "Approximate Models for Physically Based Rendering", SIGGRAPH course.
  Akenine-Moller et al., "Real-Time Rendering" 4th ed., sec. 10.3.3 (AHD), 10.3.2 (HL2), 10.3.1 (SH).
"""

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial.legendre import leggauss

from bake.brdf import PI, TWO_PI
from bake.envmap import LUMA, REC709
from bake.errors import ConfigError
from bake.products.irradiance import HL2_DIRS, hl2_weights, sh_basis, sh_irradiance

BASES = ("irradiance", "hl2", "sh_l1", "ahd")
SH_RECONSTRUCTIONS = ("linear", "geomerics")

# AHD's rule of normals over the hemisphere: E(n') is a cosine convolution (smooth, dominated by
# SH bands <= 2), so 3 Gauss-Legendre rings in cos(theta') x 8 azimuths (24 normals, exact for
# polynomials of degree 5 in cos and 7 in the azimuth) resolve the least-squares integrals.
AHD_RINGS = 3
AHD_AZIMUTHS = 8


def _dot(a, b):
    """a . b over the last axis, written out (the same float order for any batch shape)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _seqsum(x, axis):
    """Sum along `axis` in index order: a scan's last element. numpy's sum may switch between
    pairwise and sequential loops with the array's shape (a batch of one point collapses axes),
    which changes the last bits; the fits must not depend on how texels are batched."""
    return np.take(np.cumsum(x, axis=axis), -1, axis=axis)


@dataclass
class Fit:
    """One basis fitted at N texels: `coeffs` are what is stored (name -> array, leading N),
    `errors` the standard error of each (same shapes)."""

    basis: str
    coeffs: dict
    errors: dict
    space: str
    convention: dict = field(default_factory=dict)


class Basis:
    """Protocol: name, space ("tangent" | "world" | "surface"), count (kernels), kernels(wt, ww),
    fit(mean, se, groups) -> Fit, reconstruct(coeffs, normals) -> E."""

    name = ""
    space = ""
    count = 0

    def convention(self):
        return {"basis": self.name, "space": self.space, "units": "irradiance E (not divided by pi)"}


class Irradiance(Basis):
    name, space, count = "irradiance", "surface", 1

    def kernels(self, wt, ww):
        return np.maximum(wt[..., 2], 0.0)[..., None]

    def fit(self, mean, se, groups):
        return Fit(self.name, {"E": mean[:, 0]}, {"E": se[:, 0]}, self.space, self.convention())

    def reconstruct(self, coeffs, normals=None):
        return coeffs["E"]

    def convention(self):
        return {**super().convention(), "stored": "E = int_H(n) L_i(w) (n . w) dw, RGB"}


class HL2(Basis):
    name, space, count = "hl2", "tangent", 3

    def kernels(self, wt, ww):
        m = HL2_DIRS
        return np.stack([np.maximum(wt[..., 0] * m[k, 0] + wt[..., 1] * m[k, 1] + wt[..., 2] * m[k, 2], 0.0)
                         for k in range(3)], axis=-1)

    def fit(self, mean, se, groups):
        return Fit(self.name, {"E": mean}, {"E": se}, self.space, self.convention())

    def reconstruct(self, coeffs, normals):
        """E(n') for tangent-space normals n' (N, 3) (or (3,)): sum_k d_k E_k (Green 2007)."""
        d = hl2_weights(np.broadcast_to(normals, (len(coeffs["E"]), 3)))
        return np.einsum("nk,nkc->nc", d, coeffs["E"])

    def convention(self):
        return {**super().convention(), "directions_tangent": HL2_DIRS.tolist(),
                "stored": "E_k = int_H(n) L_i(w) max(m_k . w, 0) dw, k = 0, 1, 2, RGB each",
                "eval": "d_k = max(m_k.n',0)^2 / sum_j max(m_j.n',0)^2, E(n') = sum_k d_k E_k, n' tangent space",
                "references": ["McTaggart 2004, Half-Life 2 / Valve Source Shading",
                               "Green 2007, Efficient Self-Shadowed Radiosity Normal Mapping"]}


class SHL1(Basis):
    name, space, count = "sh_l1", "world", 4

    def __init__(self, reconstruction="linear"):
        if reconstruction not in SH_RECONSTRUCTIONS:
            raise ConfigError("sh_reconstruction", f"unknown SH L1 reconstruction {reconstruction!r} "
                              f"(expected one of {', '.join(SH_RECONSTRUCTIONS)})")
        self.reconstruction = reconstruction

    def kernels(self, wt, ww):
        return sh_basis(ww, 1)

    def fit(self, mean, se, groups):
        return Fit(self.name, {"L": mean}, {"L": se}, self.space, self.convention())

    def reconstruct(self, coeffs, normals, reconstruction=None):
        """E(n') for world normals (N, 3) (or (3,)) from the radiance coefficients L (N, 4, 3)."""
        how = reconstruction or self.reconstruction
        c0, c = linear_terms(coeffs["L"])
        n = np.broadcast_to(np.asarray(normals, np.float64), (len(c0), 3))
        if how == "linear":
            return c0 + np.einsum("nk,nkc->nc", n, c)
        return geomerics(c0, c, n)

    def convention(self):
        return {**super().convention(), "frame": "bake world (glTF): +Y up, -Z forward",
                "order": ["L00", "L1-1 (y)", "L10 (z)", "L11 (x)"],
                "stored": "L_i = int_H(n) L_i(w) Y_i(w) dw, real SH in R&H 2001 order and signs, RGB each",
                "eval_linear": "E(n) = sqrt(pi)/2 L00 + sqrt(pi/3) (L11 n_x + L1-1 n_y + L10 n_z)",
                "eval_geomerics": "R0 = c0, R1 = c/2, E = R0 (a + (1-a)(p+1) q^p), q = (1 + n.R1/|R1|)/2, "
                                  "p = 1 + 2|R1|/R0, a = (1 - |R1|/R0)/(1 + |R1|/R0)",
                "reconstruction": self.reconstruction}


def linear_terms(L):
    """(c0 (N, 3), c (N, 3 axes x, y, z, 3 channels)) of the linear L1 irradiance E = c0 + c . n
    (R&H 2001 eq. 8 through bake.products.irradiance.sh_irradiance: E_i = A_l L_i, then
    E(n) = sum_i E_i Y_i(n) = E_0 Y_00 + E_i K_1 (y, z, x))."""
    L = np.asarray(L, np.float64)
    A = sh_irradiance(np.ones((4, 1)), 1)[:, 0]  # A_l per coefficient: pi, 2 pi/3, 2 pi/3, 2 pi/3
    E = L * A[None, :, None]
    k0 = sh_basis(np.zeros(3), 1)[0]  # Y_00 = 1 / (2 sqrt(pi))
    k1 = sh_basis(np.array([1.0, 0.0, 0.0]), 1)[3]  # Y_11 at +x = sqrt(3 / (4 pi))
    c0 = E[:, 0] * k0
    c = np.stack([E[:, 3], E[:, 1], E[:, 2]], axis=1) * k1
    return c0, c


def shader_constants(L):
    """Per channel (x, y, z, w) with E / pi = dot((x, y, z, w), (n, 1)) -> (N, 3 channels, 4):
    the linear L1 terms divided by pi (outgoing Lambert radiance for albedo 1)."""
    c0, c = linear_terms(L)
    return np.concatenate([np.transpose(c, (0, 2, 1)), c0[..., None]], axis=-1) / PI


def geomerics(c0, c, n):
    """Geomerics' non-linear L1 irradiance (Hazel 2015) per channel: c0 (N, 3), c (N, 3 axes, 3),
    n (N, 3) world normals -> (N, 3). Guards: R0 <= 0 means no light (0); |R1| = 0 an isotropic
    field (R0); r is capped at 1, its value for a single direction (|c| <= c0 * 2 holds for any
    non-negative radiance; noise can push it over)."""
    R0 = np.asarray(c0, np.float64)
    R1 = 0.5 * np.asarray(c, np.float64)
    lenR1 = np.sqrt((R1 * R1).sum(axis=1))
    lit = R0 > 0
    safe0 = np.where(lit, R0, 1.0)
    r = np.minimum(lenR1 / safe0, 1.0)
    dirn = R1 / np.where(lenR1 > 0, lenR1, 1.0)[:, None, :]
    q = np.clip(0.5 * (1.0 + np.einsum("nk,nkc->nc", n, dirn)), 0.0, 1.0)
    p = 1.0 + 2.0 * r
    a = (1.0 - r) / (1.0 + r)
    E = R0 * (a + (1.0 - a) * (p + 1.0) * q**p)
    return np.where(lit, np.where(lenR1 > 0, E, R0), 0.0)


def ahd_rule():
    """(normals (J, 3) tangent space, weights (J,) summing to 2 pi): AHD_RINGS Gauss-Legendre nodes
    in cos(theta') over (0, 1) times AHD_AZIMUTHS azimuths, alternate rings rotated half a step."""
    x, wx = leggauss(AHD_RINGS)
    mu, wmu = 0.5 * (x + 1.0), 0.5 * wx
    normals, weights = [], []
    for i, (m, wm) in enumerate(zip(mu, wmu)):
        s = math.sqrt(max(0.0, 1.0 - m * m))
        for k in range(AHD_AZIMUTHS):
            phi = TWO_PI * (k + 0.5 * (i % 2)) / AHD_AZIMUTHS
            normals.append((s * math.cos(phi), s * math.sin(phi), m))
            weights.append(wm * TWO_PI / AHD_AZIMUTHS)
    return np.array(normals), np.array(weights)


class AHD(Basis):
    name, space = "ahd", "tangent"

    def __init__(self, luma=None):
        self.luma = LUMA[REC709] if luma is None else np.asarray(luma, np.float64)
        self.normals, self.weights = ahd_rule()
        # kernels: E(n), the vector irradiance (x, y, z), then E(n'_j)
        self.count = 4 + len(self.normals)

    def kernels(self, wt, ww):
        N = self.normals
        cols = [np.maximum(wt[..., 2], 0.0), wt[..., 0], wt[..., 1], wt[..., 2]]
        cols += [np.maximum(wt[..., 0] * N[j, 0] + wt[..., 1] * N[j, 1] + wt[..., 2] * N[j, 2], 0.0) for j in range(len(N))]
        return np.stack(cols, axis=-1)

    def solve(self, P):
        """(A (N, 3), D (N, 3), h (N, 3)) from projections P (N, count, 3)."""
        En, V, Ej = P[:, 0], P[:, 1:4], P[:, 4:]
        y = self.luma
        v = V[..., 0] * y[0] + V[..., 1] * y[1] + V[..., 2] * y[2]  # (N, 3): luminance of the vector irradiance
        length = np.sqrt(_dot(v, v))
        # no light at all: every direction fits (A = D = 0); take n
        h = np.where((length > 0)[:, None], v / np.where(length > 0, length, 1.0)[:, None], np.array([0.0, 0.0, 1.0]))
        c = np.maximum(_dot(h[:, None, :], self.normals[None]), 0.0)  # (N, J)
        cn = np.maximum(h[:, 2], 0.0)
        dc = c - cn[:, None]
        den = _seqsum(self.weights * dc * dc, 1)
        num = _seqsum((self.weights * dc)[..., None] * (Ej - En[:, None, :]), 1)
        # den > 0 unless every rule normal has c_j = c_n, which no unit h allows (the rule has
        # normals on three rings); guarded so a degenerate input cannot divide by zero
        D = num / np.where(den > 0, den, 1.0)[:, None]
        A = En - D * cn[:, None]
        return A, D, h

    def fit(self, mean, se, groups):
        A, D, h = self.solve(mean)
        K = groups.shape[1]
        fits = [self.solve(groups[:, g]) for g in range(K)]
        Ag = np.stack([f[0] for f in fits], axis=1)
        Dg = np.stack([f[1] for f in fits], axis=1)
        hg = np.stack([f[2] for f in fits], axis=1)
        cr = np.cross(hg, h[:, None, :])
        ang = np.arctan2(np.sqrt(_dot(cr, cr)), _dot(hg, h[:, None, :]))

        def spread(x):  # standard error of the mean of K independent group fits
            if K < 2:
                return np.zeros_like(x[:, 0])
            dev = x - np.expand_dims(_seqsum(x, 1) / K, 1)
            return np.sqrt(_seqsum(dev * dev, 1) / (K * (K - 1)))

        errors = {"A": spread(Ag), "D": spread(Dg),
                  "h": np.sqrt(_seqsum(ang * ang, 1) / (K * (K - 1))) if K > 1 else np.zeros(len(h))}
        return Fit(self.name, {"A": A, "D": D, "h": h}, errors, self.space, self.convention())

    def reconstruct(self, coeffs, normals):
        n = np.broadcast_to(np.asarray(normals, np.float64), coeffs["h"].shape)
        return coeffs["A"] + coeffs["D"] * np.maximum(_dot(n, coeffs["h"]), 0.0)[:, None]

    def convention(self):
        return {**super().convention(),
                "stored": "A (RGB), D (RGB), h (unit, tangent space, z >= 0)",
                "eval": "E(n') = A + D max(n' . h, 0), n' tangent space",
                "fit": "h = luminance vector irradiance; A, D least squares of E over a hemisphere rule "
                       f"({AHD_RINGS} x {AHD_AZIMUTHS} normals) with A + D h_z = E(n)",
                "references": ["Akenine-Moller et al., RTR4 sec. 10.3.3",
                               "Iwanicki & Pesce 2015, Approximate Models for Physically Based Rendering"]}


def make(names, luma=None, sh_reconstruction="linear"):
    """The Basis objects for `names` (a list or a comma-separated string), in BASES order."""
    if isinstance(names, str):
        names = [s.strip() for s in names.split(",") if s.strip()]
    names = list(names)
    bad = [n for n in names if n not in BASES]
    if bad or not names:
        raise ConfigError("bases", f"unknown or no lightmap basis {bad or names!r} (expected some of {', '.join(BASES)})")
    out = []
    for name in BASES:
        if name not in names:
            continue
        out.append({"irradiance": Irradiance, "hl2": HL2, "sh_l1": lambda: SHL1(sh_reconstruction),
                    "ahd": lambda: AHD(luma)}[name]())
    return out


class KernelSet:
    """The concatenated kernels of several bases: `evaluate(wt, ww)` -> (..., J) and each basis's
    slice of the J columns."""

    def __init__(self, bases):
        self.bases = list(bases)
        self.slices, j = {}, 0
        for b in self.bases:
            self.slices[b.name] = slice(j, j + b.count)
            j += b.count
        self.count = j

    def evaluate(self, wt, ww):
        return np.concatenate([b.kernels(wt, ww) for b in self.bases], axis=-1)

    def fit(self, mean, se, groups):
        return {b.name: b.fit(mean[:, self.slices[b.name]], se[:, self.slices[b.name]], groups[:, :, self.slices[b.name]])
                for b in self.bases}
