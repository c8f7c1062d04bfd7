"""The lightmap lighting integrator: incident-radiance projections (irradiance and the bases of
bases.py), ambient occlusion, bent normals and sky visibility at surface points, with shadows
through a ray tracer. Every estimate comes with its standard error.

What is estimated. At a point x with shading frame (t, b, n) (orthonormal, b on the side the
caller's bitangent is) and geometric normal n_g,

    P_j(x) = int_{H(n)} L_i(x, w) g_j(w) dw,      L_i(x, w) = 0 where w . n_g <= 0,      (1)

for the kernels g_j of the requested bases (always including g = n.w, the irradiance E; E is not
divided by pi). L_i is the radiance arriving from the environment, the lights (bake.scene.model.
Light, glTF units) and emissive triangles, direct only (bounces = 0) or after up to `bounces`
Lambertian reflections. Each source is one estimator; they add, and so do their variances.

Sources and estimators (per point; N_* are the `Samples` counts; V = visibility through
`tracer.occluded`; pdfs are densities w.r.t. solid angle):

  environment   lat-long radiance in bake's frame (+Y up, centre column at -Z, u = 3/4 at +X,
                theta = pi v from +Y, phi = 2 pi (u - 1/2), d = (sin t sin p, cos t, -sin t cos p)),
                piecewise constant over texels. Two strategies combined by multiple importance
                sampling with the power heuristic (Veach 1997, sec. 9.2.4, beta = 2, sample counts
                in the weights):
                  env:     a texel with probability lum_t omega_t / sum (pbrt's PiecewiseConstant2D
                           idea, flattened row-major), then uniform in solid angle inside it:
                           p_env(w) = P_t / omega_t, exactly normalised;
                  surface: the cosine lobe about n, mixed with the uniform hemisphere when a basis
                           has kernels that do not vanish like cos at the horizon (HL2, SH L0, AHD:
                           g / cos is unbounded there, the cosine alone has infinite variance):
                           p_s(w) = beta / (2 pi) + (1 - beta) (n.w) / pi,  beta = HEMISPHERE_MIX.
                  F = 1/N_e sum w_e L V g / p_env + 1/N_s sum w_s L V g / p_s,
                  w_e = (N_e p_env)^2 / ((N_e p_env)^2 + (N_s p_s)^2), w_s = 1 - w_e.
  directional   delta: E_perp V g(-dir); with angular_radius alpha: uniform in the cone
                (Pharr et al., PBR 4th ed., sec. A.5.4), L_sun = E_perp / (pi sin^2 alpha) so the
                illuminance at normal incidence is exactly the glTF lux value; L_sun / p =
                E_perp 2 / (1 + cos alpha).
  point, spot   I / r^2 V g(w) times KHR_lights_punctual's recommended range window
                max(min(1 - (r / range)^4, 1), 0) and, for spots, its smooth cone falloff
                clamp(cd s + o, 0, 1)^2, s = 1 / max(0.001, cos(inner) - cos(outer)),
                o = -cos(outer) s, cd = dir . (x - light) / r.
  sphere        uniform in the cone the sphere subtends (Shirley, Wang & Zimmerman 1996; PBR 4th
                ed., sec. 6.2.4): p = 1 / Omega; L / p = L Omega.
  rect          Urena, Fajardo & King 2013, "An Area-Preserving Parametrization for Spherical
                Rectangles" (the form of PBR 4th ed., sec. 6.5.4): p = 1 / Omega; below
                SMALL_RECT sr (where the spherical-rectangle formulas lose digits) area sampling.
                One-sided: emits along `direction`.
  disk, tube    area sampling converted to solid angle, p = r^2 / (A |cos_l|): the disk by the
                concentric map (Shirley & Chiu 1997), the tube as a capsule (cylinder of `length`
                along `tangent` about `position`, hemispherical caps of `radius`) by area, front
                faces only (a convex emitter: exactly the visible points). Disks are one-sided.
  emissive      triangles (vertices, radiance, optionally two-sided) chosen with probability
                ~ area x luminance, then uniform on it (the square-root map, PBR 3rd ed. 13.6.5):
                p = P_i / A_i r^2 / |cos_l|. Their emission reaches x only through this
                estimator (next-event estimation): rays that hit an emitter add its reflection,
                never its emission, so nothing counts twice.
  bounces       a surface ray that hits a front face at y continues a path (PBR 4th ed., ch. 13):
                L_o(y) = rho(y)/pi (E_direct(y) + ...), one light sample per source and one env
                sample per vertex, a cosine continuation (throughput *= rho, MIS against the env
                sample with 1:1 counts), the last vertex's env by its env sample alone. Back faces
                absorb (a ray that meets one is inside geometry). Russian roulette (off by
                default) from RR_START: survive with q = clamp(max throughput, RR_MIN, 1).

Ray origins: `offset(p, ng)` pushes p off its surface along the geometric normal (a parameter; the
default is a relative push, `offset_origin`); rays are only traced toward w . n_g > 0. A shadow
ray toward a point on a light stops SHADOW_EPSILON short of it (pbrt-v3's ShadowEpsilon), so the
emitter's own surface does not shadow it.

Determinism. Random numbers are counter-based: u = F(seed, key, stream, sample index), key = the
caller's per-point key (the texel index), stream = which decision (`stream`), so a point's
estimate does not depend on batching or workers. `sampler="sobol"`: Owen-scrambled, shuffled
Sobol (0, 2)-sequence points per stream (Burley 2020, "Practical Hash-based Owen Scrambling",
listings 1-3); `sampler="random"`: i.i.d. SplitMix64 hashes (Steele, Lea & Flood 2014). Per-point
sums run in sample order in fixed blocks, never in an order that depends on the batch
(`_block_sums`, `_scan_sum`). Sample groups (GROUPS contiguous blocks of each strategy's
samples: blocks of a shuffled Sobol sequence are nets, strided subsets would not be) give
independent estimates for the errors of non-linear fits.

Errors: per projection the standard error of the mean, sum over strategies of
(S2 - S1^2 / N) / (N (N - 1)) (the i.i.d. formula; for Owen-scrambled points it is typically an
over-estimate on smooth integrands, tests/products/test_lightmap_lighting.py measures it).

References
  Veach 1997, "Robust Monte Carlo Methods for Light Transport Simulation", PhD thesis, ch. 9.
  Pharr, Jakob & Humphreys, "Physically Based Rendering", 4th ed.
  Urena, Fajardo & King 2013, "An Area-Preserving Parametrization for Spherical Rectangles", EGSR.
  Shirley & Chiu 1997, "A Low Distortion Map Between Disk and Square".
  Shirley, Wang & Zimmerman 1996, "Monte Carlo Techniques for Direct Lighting Calculations".
  Burley 2020, "Practical Hash-based Owen Scrambling", JCGT 9(4).
  Laine & Karras 2011, "Stratified Sampling for Stochastic Transparency" (the permutation hash).
  Khronos, KHR_lights_punctual (range and spot attenuation).
  Landis 2002, "Production-Ready Global Illumination", SIGGRAPH course (AO, bent normals).
"""

import math
import time
from dataclasses import dataclass, field

import numpy as np

from bake.brdf import INV_PI, PI, TWO_PI, cosine_sample
from bake.brdf.sampling import orthonormal_basis
from bake.envmap import LUMA, REC709
from bake.errors import ConfigError, InputError
from bake.scene.model import LIGHT_KINDS

from bake.scene import bases as B

SHADOW_EPSILON = 1e-4  # pbrt-v3's ShadowEpsilon: shadow rays to a light point end 0.01 % short
GROUPS = 16  # independent sample groups per strategy (errors of non-linear fits: +-18 % at K = 16)
SAMPLE_CHUNK = 32  # samples per block of the per-point scan sums (a fixed block: batch-free sums)
MEMORY = 1 << 21  # float64 elements of the largest per-block temporary (points x samples x J x 3)
HEMISPHERE_MIX = 0.25  # beta: uniform share of the surface strategy when kernels need it (g/p <= 8 pi)
SMALL_RECT = 1e-4  # sr: below, Urena's formulas lose ~1e-12 relative per step; area sampling there
RR_START = 2  # first path vertex where Russian roulette may end a path
RR_MIN = 0.05  # smallest survival probability (bounds the 1/q weight at 20)
SAMPLERS = ("sobol", "random")
OFFSET_SCALE = 2.0**-16  # default origin push: this fraction of max(|p|_inf, OFFSET_FLOOR)
OFFSET_FLOOR = 1e-3  # m: below, the push stops shrinking with |p| (a point at the origin still moves)


def _dot(a, b):
    """a . b over the last axis, written out: the same float order for any batch shape."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _normalize(a):
    n = np.sqrt(_dot(a, a))
    return a / np.where(n > 0, n, 1.0)[..., None]


def _scan_sum(x, axis):
    """Sum along `axis` in index order (a scan's last element): numpy's sum switches between
    pairwise and sequential loops with the array's shape, which would tie the last bits to the
    batch size."""
    return np.take(np.cumsum(x, axis=axis), -1, axis=axis)


def offset_origin(p, ng):
    """Default ray origin: p + ng OFFSET_SCALE max(|p|_inf, OFFSET_FLOOR) (a relative push, as
    float error is relative; bake.scene.rays has the float32-ulp one embree needs)."""
    p = np.asarray(p, np.float64)
    scale = OFFSET_SCALE * np.maximum(np.abs(p).max(axis=-1), OFFSET_FLOOR)
    return p + np.asarray(ng, np.float64) * scale[..., None]


# --------------------------------------------------------------------------- random numbers
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_U32 = np.uint64(0xFFFFFFFF)


def splitmix64(x):
    """SplitMix64's output function (Steele, Lea & Flood 2014) of uint64 x: a bijective 64-bit mix."""
    with np.errstate(over="ignore"):
        x = np.asarray(x, np.uint64) + _GOLDEN
        x = (x ^ (x >> np.uint64(30))) * _MIX1
        x = (x ^ (x >> np.uint64(27))) * _MIX2
        return x ^ (x >> np.uint64(31))


def reverse_bits32(x):
    x = np.asarray(x, np.uint32)
    x = ((x >> np.uint32(1)) & np.uint32(0x55555555)) | ((x & np.uint32(0x55555555)) << np.uint32(1))
    x = ((x >> np.uint32(2)) & np.uint32(0x33333333)) | ((x & np.uint32(0x33333333)) << np.uint32(2))
    x = ((x >> np.uint32(4)) & np.uint32(0x0F0F0F0F)) | ((x & np.uint32(0x0F0F0F0F)) << np.uint32(4))
    x = ((x >> np.uint32(8)) & np.uint32(0x00FF00FF)) | ((x & np.uint32(0x00FF00FF)) << np.uint32(8))
    return (x >> np.uint32(16)) | (x << np.uint32(16))


def laine_karras_permutation(x, seed):
    """Burley 2020, listing 2: flips each bit as a function of the bits below it only (additions and
    products by even constants carry upward), i.e. a nested uniform scramble of the reversed word."""
    with np.errstate(over="ignore"):
        x = np.asarray(x, np.uint32) + np.asarray(seed, np.uint32)
        x ^= x * np.uint32(0x6C50B47C)
        x ^= x * np.uint32(0xB82F1E52)
        x ^= x * np.uint32(0xC7AFE638)
        x ^= x * np.uint32(0x8D22F6E6)
    return x


def nested_uniform_scramble(x, seed):
    """Owen scrambling of a 32-bit fraction (Burley 2020, listing 3)."""
    return reverse_bits32(laine_karras_permutation(reverse_bits32(x), seed))


def _sobol_dim1_tables():
    """Per index byte k, the XOR of the direction numbers v_{8k + j} of its set bits j (256 x 4)."""
    v = np.zeros(32, np.uint32)
    v[0] = 1 << 31
    for j in range(1, 32):
        v[j] = v[j - 1] ^ (v[j - 1] >> np.uint32(1))
    T = np.zeros((4, 256), np.uint32)
    for k in range(4):
        for b in range(256):
            acc = np.uint32(0)
            for j in range(8):
                if b >> j & 1:
                    acc ^= v[8 * k + j]
            T[k, b] = acc
    return T


_SOBOL1 = _sobol_dim1_tables()


def sobol_dim1(i):
    """The second Sobol dimension of 32-bit indices: generator matrix = Pascal's triangle mod 2
    (direction numbers v_0 = 2^31, v_k = v_{k-1} ^ (v_{k-1} >> 1); the first dimension is the
    bit reversal, van der Corput), by a byte-wise table of the XOR of the direction numbers."""
    i = np.asarray(i, np.uint32)
    y = _SOBOL1[0][i & np.uint32(0xFF)]
    for k in (1, 2, 3):
        y = y ^ _SOBOL1[k][(i >> np.uint32(8 * k)) & np.uint32(0xFF)]
    return y


def stream(kind, a=0, b=0):
    """A stream id: which decision a pair of random numbers drives (kind < 2^20, a, b < 2^20)."""
    return (int(kind) << 40) | (int(a) << 20) | int(b)


# stream kinds
S_ENV, S_SURFACE, S_LIGHT, S_EMISSIVE, S_OCCLUSION, S_BOUNCE = 1, 2, 3, 4, 5, 6


class RandomNumbers:
    """u = F(seed, key, stream, sample) in [0, 1)^2, counter-based (see the module docstring)."""

    def __init__(self, kind="sobol", seed=0):
        if kind not in SAMPLERS:
            raise ConfigError("sampler", f"unknown sampler {kind!r} (expected one of {', '.join(SAMPLERS)})")
        self.kind = kind
        self.seed = splitmix64(np.array([int(seed) & 0xFFFFFFFFFFFFFFFF], np.uint64))[0]

    def __call__(self, keys, samples, stream_id):
        """keys (uint64) and samples (integers) broadcast together -> (u0, u1) float64 arrays."""
        keys = np.asarray(keys, np.uint64)
        samples = np.asarray(samples, np.uint64)
        s = splitmix64(splitmix64(self.seed ^ np.uint64(stream_id)) ^ keys)
        if self.kind == "random":
            h = splitmix64(s ^ samples)
            u0 = (splitmix64(h ^ np.uint64(1)) >> np.uint64(11)).astype(np.float64) * 2.0**-53
            u1 = (splitmix64(h ^ np.uint64(2)) >> np.uint64(11)).astype(np.float64) * 2.0**-53
            return np.broadcast_arrays(u0, u1)
        seeds = [(splitmix64(s ^ np.uint64(k)) & _U32).astype(np.uint32) for k in (1, 2, 3)]
        # Burley 2020, listing 3 ("shuffled_scrambled_sobol2d"): shuffle the index, then scramble
        # each coordinate; the first 2^m shuffled indices are one aligned block, so a net
        idx = nested_uniform_scramble((samples & _U32).astype(np.uint32), seeds[0])
        x = nested_uniform_scramble(reverse_bits32(idx), seeds[1])
        y = nested_uniform_scramble(sobol_dim1(idx), seeds[2])
        return np.broadcast_arrays(x.astype(np.float64) * 2.0**-32, y.astype(np.float64) * 2.0**-32)


# --------------------------------------------------------------------------- warps (local frame, z = up)
def sample_uniform_hemisphere(u0, u1):
    """Uniform on z >= 0: z = u0 (PBR 4th ed., sec. A.5.2)."""
    z = u0
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = TWO_PI * u1
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def uniform_hemisphere_pdf(cos_theta):
    return np.where(cos_theta > 0, 1.0 / TWO_PI, 0.0)


def sample_surface(u0, u1, beta):
    """The surface strategy: with probability beta uniform on the hemisphere, else the cosine lobe
    (bake.brdf.cosine_sample); u0 is re-used after the choice. -> (w local, pdf)."""
    if beta <= 0.0:
        w = cosine_sample(u0, u1)
    else:
        uni = u0 < beta
        ua = np.where(uni, u0 / beta, (u0 - beta) / (1.0 - beta))
        w = np.where(uni[..., None], sample_uniform_hemisphere(ua, u1), cosine_sample(ua, u1))
    return w, surface_pdf(w[..., 2], beta)


def surface_pdf(cos_theta, beta):
    """beta / (2 pi) + (1 - beta) cos / pi on the hemisphere, 0 below (solid angle)."""
    c = np.asarray(cos_theta, np.float64)
    return np.where(c > 0, beta / TWO_PI + (1.0 - beta) * np.maximum(c, 0.0) * INV_PI, 0.0)


def sample_uniform_cone(u0, u1, one_minus_cos_max):
    """Uniform in solid angle inside the cone theta <= theta_max about +z, given 1 - cos(theta_max)
    (kept as a difference so tiny cones keep their digits). -> (w local, pdf = 1 / Omega)."""
    om = u0 * one_minus_cos_max  # 1 - cos(theta)
    z = 1.0 - om
    r = np.sqrt(np.maximum(0.0, om * (2.0 - om)))
    phi = TWO_PI * u1
    w = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)
    return w, np.broadcast_to(1.0 / (TWO_PI * one_minus_cos_max), np.shape(z))


def sample_concentric_disk(u0, u1):
    """Shirley & Chiu 1997: the unit square onto the unit disk, area-preserving (PBR 4th ed.,
    sec. A.5.1). -> (x, y)."""
    a, b = 2.0 * u0 - 1.0, 2.0 * u1 - 1.0
    first = np.abs(a) > np.abs(b)
    r = np.where(first, a, b)
    with np.errstate(divide="ignore", invalid="ignore"):
        theta = np.where(first, (PI / 4.0) * b / np.where(a != 0, a, 1.0),
                         PI / 2.0 - (PI / 4.0) * a / np.where(b != 0, b, 1.0))
    theta = np.where((a == 0) & (b == 0), 0.0, theta)
    return r * np.cos(theta), r * np.sin(theta)


def sample_uniform_triangle(u0, u1):
    """Barycentrics (b0, b1) uniform on a triangle: b0 = 1 - sqrt(u0), b1 = u1 sqrt(u0) (PBR 3rd
    ed., sec. 13.6.5)."""
    s = np.sqrt(u0)
    return 1.0 - s, u1 * s


def local_to_world(w, t, b, n):
    return w[..., 0:1] * t + w[..., 1:2] * b + w[..., 2:3] * n


# --------------------------------------------------------------------------- environment
class Environment:
    """A lat-long radiance map (H, W, 3) in bake's frame, piecewise constant over texels, with the
    luminance x solid angle distribution that samples it."""

    def __init__(self, radiance, luma=None, where="environment"):
        L = np.asarray(radiance, np.float64)
        if L.ndim != 3 or L.shape[2] != 3 or L.shape[0] < 1 or L.shape[1] < 1:
            raise InputError(where, f"environment radiance has shape {L.shape} (expected (H, W, 3) lat-long)")
        bad = ~np.isfinite(L).all(axis=-1) | (L < 0).any(axis=-1)
        if bad.any():
            raise InputError(where, f"{int(bad.sum())} texels are negative or not finite "
                             "(expected radiance >= 0: the ingest policy --nonfinite fixes them)")
        self.L = L
        self.H, self.W = L.shape[:2]
        y = LUMA[REC709] if luma is None else np.asarray(luma, np.float64)
        theta = PI * np.arange(self.H + 1, dtype=np.float64) / self.H
        self.cos_edges = np.cos(theta)
        self.cos_edges[0], self.cos_edges[-1] = 1.0, -1.0
        # texel solid angle (bake.layouts.latlong): (2 pi / W) (cos theta0 - cos theta1)
        self.omega_row = (TWO_PI / self.W) * (self.cos_edges[:-1] - self.cos_edges[1:])
        f = (L[..., 0] * y[0] + L[..., 1] * y[1] + L[..., 2] * y[2]) * self.omega_row[:, None]
        total = float(f.sum())
        self.black = not total > 0
        if self.black:  # nothing to sample: no environment light at all
            self.P = np.zeros(f.size)
            self.cdf = np.ones(f.size)
            self.last = 0
        else:
            self.P = f.reshape(-1) / total
            self.cdf = np.cumsum(self.P)
            self.cdf /= self.cdf[-1]
            self.last = int(np.flatnonzero(self.P > 0)[-1])

    def texel(self, w):
        """(row, col) of directions w (..., 3)."""
        theta = np.arccos(np.clip(w[..., 1], -1.0, 1.0))
        phi = np.arctan2(w[..., 0], -w[..., 2])
        row = np.clip(np.floor(theta * (self.H / PI)).astype(np.int64), 0, self.H - 1)
        col = np.floor((phi / TWO_PI + 0.5) * self.W).astype(np.int64) % self.W
        return row, col

    def radiance(self, w):
        row, col = self.texel(w)
        return self.L[row, col]

    def pdf(self, w):
        """p_env(w) = P_t / omega_t (solid angle)."""
        row, col = self.texel(w)
        return self.P[row * self.W + col] / self.omega_row[row]

    def sample(self, u0, u1):
        """-> (w (..., 3), pdf (...), radiance (..., 3)): a texel by its probability, u0's remainder
        for the azimuth, u1 for cos(theta), both uniform inside the texel."""
        i = np.minimum(np.searchsorted(self.cdf, u0, side="right"), self.last)
        prev = np.where(i > 0, self.cdf[np.maximum(i - 1, 0)], 0.0)
        Pi = self.P[i]
        r = np.clip((u0 - prev) / np.where(Pi > 0, Pi, 1.0), 0.0, 1.0 - 2.0**-53)
        row, col = np.divmod(i, self.W)
        phi = TWO_PI * ((col + r) / self.W - 0.5)
        c0, c1 = self.cos_edges[row], self.cos_edges[row + 1]
        ct = c0 - u1 * (c0 - c1)
        st = np.sqrt(np.maximum(0.0, 1.0 - ct * ct))
        w = np.stack([st * np.sin(phi), ct, -st * np.cos(phi)], axis=-1)
        return w, Pi / self.omega_row[row], self.L[row, col]


# --------------------------------------------------------------------------- lights
def _vec3(x, what, where):
    a = np.asarray(x, np.float64).reshape(-1)
    if a.shape != (3,) or not np.isfinite(a).all():
        raise InputError(where, f"{what} {np.asarray(x).tolist()} (expected 3 finite numbers)")
    return a


def _unit(x, what, where):
    a = _vec3(x, what, where)
    n = float(np.sqrt(a @ a))
    if not n > 0:
        raise InputError(where, f"{what} is the zero vector (expected a direction)")
    return a / n


def _positive(x, what, where, allow_zero=False):
    v = float(x) if x is not None else float("nan")
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise InputError(where, f"{what} = {x} (expected a finite number {'>=' if allow_zero else '>'} 0)")
    return v


class LightSource:
    """One light ready to sample. `delta`: a single deterministic sample (evaluate); otherwise
    sample(p, u0, u1) -> (w, dist, value = radiance / pdf) and pdf(p, w)."""

    delta = False

    def __init__(self, light, where):
        self.name = light.name
        self.kind = light.kind
        self.casts_shadows = bool(light.casts_shadows)
        color = _vec3(light.color, "color", where)
        if (color < 0).any():
            raise InputError(where, f"color {color.tolist()} has a negative channel (expected linear RGB >= 0)")
        self.scale = color * _positive(light.intensity, "intensity", where, allow_zero=True)
        self.radiance = self.scale  # area lights: nits; the sun and punctual lights override it


class Directional(LightSource):
    """glTF directional light: `intensity` lux at normal incidence; w = -direction."""

    def __init__(self, light, where):
        super().__init__(light, where)
        self.w = -_unit(light.direction, "direction", where)
        alpha = float(light.angular_radius or 0.0)
        if not (0.0 <= alpha < PI / 2):
            raise InputError(where, f"angular_radius = {alpha} (expected 0 <= radius < pi/2 radians)")
        self.delta = alpha == 0.0
        self.cos_max = math.cos(alpha)
        self.one_minus_cos = 2.0 * math.sin(0.5 * alpha) ** 2  # 1 - cos(alpha) without cancellation
        self.t, self.b = orthonormal_basis(self.w)
        # the disk's uniform radiance: E_perp = L int_cone cos = L pi sin^2(alpha)
        self.radiance = None if self.delta else self.scale / (PI * math.sin(alpha) ** 2)

    def evaluate(self, p):
        shape = np.shape(p)[:-1]
        return (np.broadcast_to(self.w, shape + (3,)), np.full(shape, np.inf), np.broadcast_to(self.scale, shape + (3,)))

    def sample(self, p, u0, u1):
        wl, _ = sample_uniform_cone(u0, u1, self.one_minus_cos)
        w = local_to_world(wl, self.t, self.b, self.w)
        # L_sun / p = E_perp / (pi sin^2 a) * 2 pi (1 - cos a) = E_perp 2 / (1 + cos a)
        value = self.scale * (2.0 / (1.0 + self.cos_max))
        return w, np.full(np.shape(u0), np.inf), np.broadcast_to(value, np.shape(u0) + (3,))

    def pdf(self, p, w):
        """1 / Omega inside the sun's cone; a delta sun has no density (0: no direction hits it)."""
        if self.delta:
            return np.zeros(np.shape(w)[:-1])
        inside = _dot(w, self.w) >= self.cos_max
        return np.where(inside, 1.0 / (TWO_PI * self.one_minus_cos), 0.0)


class Punctual(LightSource):
    """glTF point / spot light: `intensity` candela."""

    delta = True

    def __init__(self, light, where):
        super().__init__(light, where)
        self.position = _vec3(light.position, "position", where)
        self.range = None if light.range is None else _positive(light.range, "range", where)
        self.spot = light.kind == "spot"
        if self.spot:
            self.dir = _unit(light.direction, "direction", where)
            inner, outer = float(light.inner_cone), float(light.outer_cone)
            if not (0.0 <= inner <= outer <= PI / 2):
                raise InputError(where, f"spot cones inner {inner}, outer {outer} (expected 0 <= inner <= outer <= pi/2)")
            # KHR_lights_punctual, "Inner and Outer Cone Angles": 0.001 is the spec's own guard
            self.cone_scale = 1.0 / max(0.001, math.cos(inner) - math.cos(outer))
            self.cone_offset = -math.cos(outer) * self.cone_scale

    def evaluate(self, p):
        d = self.position - p
        r2 = _dot(d, d)
        r = np.sqrt(r2)
        ok = r2 > 0  # a point exactly at the light has no direction to it: it gets nothing
        w = d / np.where(ok, r, 1.0)[..., None]
        att = np.where(ok, 1.0 / np.where(ok, r2, 1.0), 0.0)
        if self.range is not None:
            att = att * np.clip(1.0 - (r / self.range) ** 4, 0.0, 1.0)
        if self.spot:
            cd = -_dot(w, self.dir)
            att = att * np.clip(cd * self.cone_scale + self.cone_offset, 0.0, 1.0) ** 2
        return w, r, att[..., None] * self.scale


class SphereLight(LightSource):
    """A sphere of radiance `intensity` x color (nits)."""

    def __init__(self, light, where):
        super().__init__(light, where)
        self.c = _vec3(light.position, "position", where)
        self.R = _positive(light.radius, "radius", where)

    def _cone(self, p):
        d = self.c - p
        D2 = _dot(d, d)
        D = np.sqrt(D2)
        inside = D2 <= self.R * self.R
        s2 = np.where(inside, 1.0, self.R * self.R / np.where(D2 > 0, D2, 1.0))  # sin^2(sigma)
        omc = s2 / (1.0 + np.sqrt(np.maximum(0.0, 1.0 - s2)))  # 1 - cos(sigma), no cancellation
        return d, D, inside, omc

    def sample(self, p, u0, u1):
        p = np.broadcast_to(p, np.shape(u0) + (3,))
        d, D, inside, omc = self._cone(p)
        axis = d / np.where(D > 0, D, 1.0)[..., None]
        t, b = orthonormal_basis(axis)
        wl, pdf = sample_uniform_cone(u0, u1, np.where(inside, 2.0, omc))  # inside: the whole sphere
        w = local_to_world(wl, t, b, axis)
        # distance to the sphere along w: the near root outside, the far root inside
        bq = _dot(w, d)
        disc = np.sqrt(np.maximum(0.0, bq * bq - (D * D - self.R * self.R)))
        dist = np.where(inside, bq + disc, bq - disc)
        return w, dist, (self.scale * (1.0 / pdf)[..., None])

    def pdf(self, p, w):
        d, D, inside, omc = self._cone(p)
        cosw = _dot(w, d) / np.where(D > 0, D, 1.0)
        return np.where(inside, 1.0 / (4.0 * PI), np.where(1.0 - cosw <= omc, 1.0 / (TWO_PI * omc), 0.0))


class RectLight(LightSource):
    """A one-sided rectangle (nits) centred at `position`, normal `direction`, `width` along the
    tangent (made orthogonal to the normal), `height` along direction x tangent."""

    def __init__(self, light, where):
        super().__init__(light, where)
        self.n = _unit(light.direction, "direction", where)
        t = _vec3(light.tangent, "tangent", where)
        t = t - (t @ self.n) * self.n
        if not np.sqrt(t @ t) > 1e-9:  # a tangent along the normal spans no rectangle
            raise InputError(where, "tangent is parallel to direction (expected a tangent in the light's plane)")
        self.x = t / np.sqrt(t @ t)
        self.y = np.cross(self.n, self.x)
        self.w_len = _positive(light.width, "width", where)
        self.h_len = _positive(light.height, "height", where)
        centre = _vec3(light.position, "position", where)
        self.s = centre - 0.5 * self.w_len * self.x - 0.5 * self.h_len * self.y  # corner
        self.area = self.w_len * self.h_len

    def _local(self, p):
        d = self.s - p
        return _dot(d, self.x), _dot(d, self.y), _dot(d, self.n)

    def solid_angle(self, p):
        """Omega of the rectangle from p (..., 3) by its four interior angles (Urena et al. 2013)."""
        return self._spherical(p)[0]

    def _spherical(self, p):
        x0, y0, z = self._local(p)
        z0 = -np.abs(z)
        x1, y1 = x0 + self.w_len, y0 + self.h_len
        zero = np.zeros_like(x0)
        # normals of the planes through p and each edge: n0 (y = y0), n1 (x = x1), n2 (y = y1), n3 (x = x0)
        n0 = _normalize(np.stack([zero, z0, -y0], -1))
        n1 = _normalize(np.stack([-z0, zero, x1], -1))
        n2 = _normalize(np.stack([zero, -z0, y1], -1))
        n3 = _normalize(np.stack([z0, zero, -x0], -1))

        def angle(a, b):  # angle between -a and b, robust at 0 and pi
            c = _cross(-a, b)
            return np.arctan2(np.sqrt(_dot(c, c)), _dot(-a, b))

        g0, g1, g2, g3 = angle(n0, n1), angle(n1, n2), angle(n2, n3), angle(n3, n0)
        omega = g0 + g1 + g2 + g3 - TWO_PI
        return omega, (x0, y0, z, z0, x1, y1, n0, n2, g0, g1, g2, g3)

    def facing(self, p):
        """Points in front of the emitting side."""
        return self._local(p)[2] < 0  # p - s along n > 0

    def sample(self, p, u0, u1):
        p = np.broadcast_to(p, np.shape(u0) + (3,))
        omega, (x0, y0, z, z0, x1, y1, n0, n2, g0, g1, g2, g3) = self._spherical(p)
        b0, b1 = n0[..., 2], n2[..., 2]
        # Urena et al. 2013, sec. 3 (au = u0 S + k, k = 2 pi - g2 - g3, written as PBR 4th ed.)
        au = u0 * (g0 + g1 - TWO_PI) + (u0 - 1.0) * (g2 + g3)
        sin_au = np.sin(au)
        with np.errstate(divide="ignore", invalid="ignore"):
            fu = (np.cos(au) * b0 - b1) / np.where(sin_au != 0, sin_au, 1e-300)
            cu = np.copysign(1.0 / np.sqrt(fu * fu + b0 * b0), fu)
        cu = np.clip(np.nan_to_num(cu, nan=0.0), -1.0 + 2.0**-52, 1.0 - 2.0**-52)
        xu = np.clip(-(cu * z0) / np.sqrt(np.maximum(1.0 - cu * cu, 2.0**-104)), x0, x1)
        dd = np.sqrt(xu * xu + z0 * z0)
        h0 = y0 / np.sqrt(dd * dd + y0 * y0)
        h1 = y1 / np.sqrt(dd * dd + y1 * y1)
        hv = h0 + u1 * (h1 - h0)
        hv2 = hv * hv
        yv = np.where(hv2 < 1.0 - 1e-12, hv * dd / np.sqrt(np.maximum(1.0 - hv2, 1e-300)), y1)
        x_sph = self.s + (xu - x0)[..., None] * self.x + (yv - y0)[..., None] * self.y
        # area sampling where the rectangle is tiny from p
        x_area = self.s + (u0 * self.w_len)[..., None] * self.x + (u1 * self.h_len)[..., None] * self.y
        small = omega < SMALL_RECT
        x = np.where(small[..., None], x_area, x_sph)
        d = x - p
        dist = np.sqrt(_dot(d, d))
        w = d / np.where(dist > 0, dist, 1.0)[..., None]
        cos_l = -_dot(w, self.n)
        inv_pdf = np.where(small, self.area * np.maximum(cos_l, 0.0) / np.where(dist > 0, dist * dist, 1.0), omega)
        front = (z < 0) & (cos_l > 0) & (omega > 0)
        return w, dist, np.where(front[..., None], self.scale * inv_pdf[..., None], 0.0)

    def pdf(self, p, w):
        """Solid-angle density of `sample` for rays from p along w (0 off the rectangle or behind)."""
        x0, y0, z = self._local(p)
        wn = _dot(w, self.n)
        t = np.where(wn != 0, z / np.where(wn != 0, wn, 1.0), -1.0)  # the plane's distance along w
        hit = (t > 0) & (z < 0)
        xl = t * _dot(w, self.x) - x0
        yl = t * _dot(w, self.y) - y0
        hit &= (xl >= 0) & (xl <= self.w_len) & (yl >= 0) & (yl <= self.h_len)
        omega = self.solid_angle(p)
        area_pdf = np.where(hit, t * t, 0.0) / (self.area * np.where(hit, -wn, 1.0))
        return np.where(hit, np.where(omega < SMALL_RECT, area_pdf, 1.0 / np.where(omega > 0, omega, 1.0)), 0.0)


class DiskLight(LightSource):
    """A one-sided disk (nits), centre `position`, normal `direction`, `radius`; area sampled."""

    def __init__(self, light, where):
        super().__init__(light, where)
        self.c = _vec3(light.position, "position", where)
        self.n = _unit(light.direction, "direction", where)
        self.R = _positive(light.radius, "radius", where)
        self.x, self.y = orthonormal_basis(self.n)
        self.area = PI * self.R * self.R

    def sample(self, p, u0, u1):
        p = np.broadcast_to(p, np.shape(u0) + (3,))
        dx, dy = sample_concentric_disk(u0, u1)
        x = self.c + (self.R * dx)[..., None] * self.x + (self.R * dy)[..., None] * self.y
        d = x - p
        dist = np.sqrt(_dot(d, d))
        w = d / np.where(dist > 0, dist, 1.0)[..., None]
        cos_l = -_dot(w, self.n)
        ok = (cos_l > 0) & (dist > 0)
        inv_pdf = np.where(ok, self.area * cos_l / np.where(ok, dist * dist, 1.0), 0.0)
        return w, dist, self.scale * inv_pdf[..., None]

    def pdf(self, p, w):
        wn = _dot(w, self.n)
        z = _dot(self.c - p, self.n)
        t = np.where(wn != 0, z / np.where(wn != 0, wn, 1.0), -1.0)
        q = p + t[..., None] * w - self.c
        hit = (t > 0) & (wn < 0) & (_dot(q, q) <= self.R * self.R)
        return np.where(hit, t * t, 0.0) / (self.area * np.where(hit, -wn, 1.0))


class TubeLight(LightSource):
    """A capsule (nits): the segment of `length` along `tangent` centred at `position`, `radius`;
    area sampled, front faces only."""

    def __init__(self, light, where):
        super().__init__(light, where)
        c = _vec3(light.position, "position", where)
        self.a = _unit(light.tangent, "tangent", where)
        self.len = _positive(light.length, "length", where, allow_zero=True)
        self.R = _positive(light.radius, "radius", where)
        self.p0, self.p1 = c - 0.5 * self.len * self.a, c + 0.5 * self.len * self.a
        self.b1, self.b2 = orthonormal_basis(self.a)
        self.area_cyl = TWO_PI * self.R * self.len
        self.area = self.area_cyl + 4.0 * PI * self.R * self.R
        self.f_cyl = self.area_cyl / self.area

    def sample(self, p, u0, u1):
        p = np.broadcast_to(p, np.shape(u0) + (3,))
        cyl = u0 < self.f_cyl
        ua = np.where(cyl, u0 / max(self.f_cyl, 1e-300), (u0 - self.f_cyl) / (1.0 - self.f_cyl))
        phi = TWO_PI * u1
        radial = np.cos(phi)[..., None] * self.b1 + np.sin(phi)[..., None] * self.b2
        zc = 1.0 - 2.0 * ua  # caps: a uniform sphere direction about the axis
        sc = np.sqrt(np.maximum(0.0, 1.0 - zc * zc))
        n_cap = sc[..., None] * radial + zc[..., None] * self.a
        nrm = np.where(cyl[..., None], radial, n_cap)
        base = np.where(cyl[..., None], self.p0 + (ua * self.len)[..., None] * self.a,
                        np.where((zc >= 0)[..., None], self.p1, self.p0))
        x = base + self.R * nrm
        d = x - p
        dist = np.sqrt(_dot(d, d))
        w = d / np.where(dist > 0, dist, 1.0)[..., None]
        cos_l = -_dot(w, nrm)
        ok = (cos_l > 0) & (dist > 0)
        inv_pdf = np.where(ok, self.area * cos_l / np.where(ok, dist * dist, 1.0), 0.0)
        return w, dist, self.scale * inv_pdf[..., None]

    def pdf(self, p, w):
        """By the first hit of the capsule along w (Quilez's capsule intersection)."""
        ba = self.p1 - self.p0
        oa = p - self.p0
        baba = ba @ ba
        bard = _dot(w, ba)
        baoa = _dot(oa, ba)
        rdoa = _dot(w, oa)
        oaoa = _dot(oa, oa)
        a = baba - bard * bard
        b = baba * rdoa - baoa * bard
        c = baba * oaoa - baoa * baoa - self.R * self.R * baba
        h = b * b - a * c
        t = np.full(np.shape(h), np.inf)
        nrm = np.zeros(np.shape(h) + (3,))
        with np.errstate(divide="ignore", invalid="ignore"):
            tc = np.where((h >= 0) & (a > 0), (-b - np.sqrt(np.maximum(h, 0.0))) / np.where(a > 0, a, 1.0), np.inf)
            yc = baoa + tc * bard
            on = np.isfinite(tc) & (tc > 0) & (yc > 0) & (yc < baba)
            t = np.where(on, tc, t)
            xc = p + np.where(on, tc, 0.0)[..., None] * w
            axial = self.p0 + (np.clip(np.where(on, yc, 0.0) / max(baba, 1e-300), 0.0, 1.0))[..., None] * ba
            nrm = np.where(on[..., None], _normalize(xc - axial), nrm)
            for end in (self.p0, self.p1):
                oc = p - end
                bb = _dot(w, oc)
                cc = _dot(oc, oc) - self.R * self.R
                hh = bb * bb - cc
                ts = np.where(hh >= 0, -bb - np.sqrt(np.maximum(hh, 0.0)), np.inf)
                better = (~on) & (ts > 0) & (ts < t)
                t = np.where(better, ts, t)
                nrm = np.where(better[..., None], _normalize(p + np.where(better, ts, 0.0)[..., None] * w - end), nrm)
        hit = np.isfinite(t)
        cos_l = np.where(hit, -_dot(w, nrm), 0.0)
        ok = hit & (cos_l > 0)
        tt = np.where(ok, t, 0.0)
        return np.where(ok, tt * tt / (self.area * np.where(ok, cos_l, 1.0)), 0.0)


_LIGHT_CLASSES = {"directional": Directional, "point": Punctual, "spot": Punctual, "sphere": SphereLight,
                  "rect": RectLight, "disk": DiskLight, "tube": TubeLight}


def light_source(light, index=0):
    """A bake.scene.model.Light -> its LightSource (validated: InputError naming the light)."""
    where = f"light {index} ({getattr(light, 'name', '?')})"
    if getattr(light, "kind", None) not in LIGHT_KINDS:
        raise InputError(where, f"kind {getattr(light, 'kind', None)!r} (expected one of {', '.join(LIGHT_KINDS)})")
    return _LIGHT_CLASSES[light.kind](light, where)


class Emissive:
    """Emissive triangles: vertices (m, 3, 3) world space, radiance (m, 3) (nits, linear RGB),
    two_sided (m,) bool or None (front = counter-clockwise, glTF's winding)."""

    def __init__(self, vertices, radiance, two_sided=None, luma=None, where="emissive triangles"):
        V = np.asarray(vertices, np.float64)
        Le = np.asarray(radiance, np.float64)
        if V.ndim != 3 or V.shape[1:] != (3, 3) or Le.shape != (len(V), 3):
            raise InputError(where, f"vertices {V.shape} and radiance {Le.shape} (expected (m, 3, 3) and (m, 3))")
        if not (np.isfinite(V).all() and np.isfinite(Le).all()) or (Le < 0).any():
            raise InputError(where, "vertices or radiance not finite, or radiance negative (expected finite, radiance >= 0)")
        self.V, self.Le = V, Le
        self.two_sided = np.zeros(len(V), bool) if two_sided is None else np.broadcast_to(np.asarray(two_sided, bool), (len(V),))
        cr = _cross(V[:, 1] - V[:, 0], V[:, 2] - V[:, 0])
        self.area = 0.5 * np.sqrt(_dot(cr, cr))
        self.n = _normalize(cr)
        y = LUMA[REC709] if luma is None else np.asarray(luma, np.float64)
        # a triangle of zero area or zero luminance emits no power: it is never chosen, which
        # changes no estimate
        power = self.area * (Le[:, 0] * y[0] + Le[:, 1] * y[1] + Le[:, 2] * y[2]) * np.where(self.two_sided, 2.0, 1.0)
        total = float(power.sum())
        self.empty = not total > 0
        self.pmf = power / total if not self.empty else np.zeros(len(V))
        self.cdf = np.cumsum(self.pmf)
        if not self.empty:
            self.cdf /= self.cdf[-1]
            self.last = int(np.flatnonzero(self.pmf > 0)[-1])

    def sample(self, p, u0, u1):
        p = np.broadcast_to(p, np.shape(u0) + (3,))
        i = np.minimum(np.searchsorted(self.cdf, u0, side="right"), self.last)
        prev = np.where(i > 0, self.cdf[np.maximum(i - 1, 0)], 0.0)
        Pi = self.pmf[i]
        r = np.clip((u0 - prev) / np.where(Pi > 0, Pi, 1.0), 0.0, 1.0 - 2.0**-53)
        b0, b1 = sample_uniform_triangle(r, u1)
        V = self.V[i]
        x = b0[..., None] * V[..., 0, :] + b1[..., None] * V[..., 1, :] + (1.0 - b0 - b1)[..., None] * V[..., 2, :]
        d = x - p
        dist = np.sqrt(_dot(d, d))
        w = d / np.where(dist > 0, dist, 1.0)[..., None]
        cos_l = -_dot(w, self.n[i])
        cos_l = np.where(self.two_sided[i], np.abs(cos_l), cos_l)
        ok = (cos_l > 0) & (dist > 0)
        inv_pdf = np.where(ok, self.area[i] * cos_l / (np.where(ok, dist * dist, 1.0) * np.where(Pi > 0, Pi, 1.0)), 0.0)
        return w, dist, self.Le[i] * inv_pdf[..., None]


# --------------------------------------------------------------------------- surface points
@dataclass
class Surface:
    """Sample points: p, n (shading), t, b (tangent frame, orthonormal with n), ng (geometric),
    keys (uint64 per-point random keys, e.g. texel indices), all (N, ...)."""

    p: np.ndarray
    n: np.ndarray
    t: np.ndarray
    b: np.ndarray
    ng: np.ndarray
    keys: np.ndarray
    fixed_tangents: int = 0  # tangents replaced by a Duff frame (missing, parallel to n, or zero)

    def __len__(self):
        return len(self.p)

    def take(self, sl):
        return Surface(self.p[sl], self.n[sl], self.t[sl], self.b[sl], self.ng[sl], self.keys[sl])


def surface_points(p, n, t=None, b=None, ng=None, keys=None, where="surface points"):
    """Validated, orthonormalised sample points. n, ng are normalised; t is Gram-Schmidt'ed against
    n; b = s (n x t) with s the sign of the given b's side (glTF: bitangent = w (n x t)); a missing
    or degenerate tangent becomes the Duff frame's (counted in `fixed_tangents`)."""
    P = np.asarray(p, np.float64)
    if P.ndim != 2 or P.shape[1] != 3:
        raise InputError(where, f"positions have shape {P.shape} (expected (N, 3))")
    N = len(P)

    def arr(x, what):
        a = np.asarray(x, np.float64)
        if a.shape != (N, 3):
            raise InputError(where, f"{what} have shape {a.shape} (expected ({N}, 3))")
        if not np.isfinite(a).all():
            raise InputError(where, f"{int((~np.isfinite(a).all(1)).sum())} {what} are not finite (expected finite)")
        return a

    P = arr(P, "positions")
    nn = arr(n, "normals")
    length = np.sqrt(_dot(nn, nn))
    if (length == 0).any():
        raise InputError(where, f"{int((length == 0).sum())} normals are zero (expected unit normals)")
    nn = nn / length[:, None]
    g = nn if ng is None else arr(ng, "geometric normals")
    gl = np.sqrt(_dot(g, g))
    if (gl == 0).any():
        raise InputError(where, f"{int((gl == 0).sum())} geometric normals are zero (expected unit normals)")
    g = g / gl[:, None]
    dt, db = orthonormal_basis(nn)
    if t is None:
        T, sign, bad = dt, np.ones(N), np.ones(N, bool)
    else:
        T0 = arr(t, "tangents")
        T = T0 - _dot(T0, nn)[:, None] * nn
        tl = np.sqrt(_dot(T, T))
        bad = tl <= 1e-6 * np.maximum(np.sqrt(_dot(T0, T0)), 1e-300)  # tangent (nearly) along n, or zero
        T = np.where(bad[:, None], dt, T / np.where(tl > 0, tl, 1.0)[:, None])
        sign = np.ones(N) if b is None else np.where(_dot(_cross(nn, T), arr(b, "bitangents")) < 0, -1.0, 1.0)
    Bt = sign[:, None] * _cross(nn, T)
    k = np.arange(N, dtype=np.uint64) if keys is None else np.asarray(keys).astype(np.uint64).reshape(-1)
    if len(k) != N:
        raise InputError(where, f"{len(k)} keys for {N} points (expected one key per point)")
    return Surface(P, nn, T, Bt, g, k, int(bad.sum()) if t is not None else 0)


# --------------------------------------------------------------------------- results
@dataclass
class Samples:
    """Samples per point of each estimator (0 turns one off; a random estimator needs >= 2 for
    its error). Bounce paths start from the surface samples."""

    surface: int = 128  # hemisphere directions (environment MIS partner, bounce paths)
    environment: int = 128  # environment-distribution directions
    area: int = 32  # per area light (sphere, rect, disk, tube)
    sun: int = 16  # per directional light with an angular radius
    emissive: int = 32  # emissive-triangle samples
    occlusion: int = 128  # AO / sky visibility / bent normal directions

    def check(self):
        for name in ("surface", "environment", "area", "sun", "emissive", "occlusion"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 0 or v == 1 or v >= 2**32:
                raise ConfigError(f"samples.{name}", f"{v!r} (expected 0 or an integer from 2 to 2^32 - 1)")


@dataclass
class Estimate:
    value: np.ndarray
    error: np.ndarray  # standard error of the mean, same shape


@dataclass
class Gathered:
    """What `gather` returns: each basis's Fit (bases.Fit: coeffs, errors, space, convention), the
    raw projections (mean, error) and group means when asked for (else None), the kernels, and
    run statistics."""

    fits: dict
    projections: Estimate
    groups: np.ndarray
    kernels: B.KernelSet
    stats: dict = field(default_factory=dict)

    @property
    def irradiance(self):
        f = self.fits["irradiance"]
        return Estimate(f.coeffs["E"], f.errors["E"])


@dataclass
class Strategy:
    name: str
    count: int  # samples per point (1 for a delta light: deterministic)
    random: bool
    run: object  # run(chunk, sample_ids) -> (w world (P, C, 3), f (P, C, 3))


# --------------------------------------------------------------------------- the integrator
class _Context:
    def __init__(self, tracer, environment, lights, emissive, samples, bounces, albedo, russian_roulette, offset, rng,
                 beta, kernels):
        self.tracer = tracer
        self.env = None if environment is None or environment.black else environment
        self.lights = lights
        self.emissive = None if emissive is None or emissive.empty else emissive
        self.samples = samples
        self.bounces = bounces
        self.albedo = albedo
        self.rr = russian_roulette
        self.offset = offset
        self.rng = rng
        self.beta = beta
        self.kernels = kernels
        self.n_env = samples.environment if self.env is not None else 0
        self.n_surf = samples.surface if (self.env is not None or bounces > 0) else 0
        self.rays = {"occluded": 0, "intersect": 0}

    # tracing -------------------------------------------------------------------------------
    def visible(self, o, w, tmax, mask):
        """1.0 where mask and the segment o + s w, s in [0, tmax], is clear, else 0. o broadcasts to w."""
        V = np.zeros(mask.shape)
        idx = np.flatnonzero(mask)
        if len(idx):
            ob = np.broadcast_to(o, w.shape).reshape(-1, 3)[idx]
            wb = w.reshape(-1, 3)[idx]
            tb = np.broadcast_to(tmax, mask.shape).reshape(-1)[idx]
            occ = np.asarray(self.tracer.occluded(ob, wb, np.zeros(len(idx)), tb), bool)
            self.rays["occluded"] += len(idx)
            V.reshape(-1)[idx] = np.where(occ, 0.0, 1.0)
        return V

    def shadowed(self, source, p, o, w, dist, value, ng, n):
        """value V for light samples taken from p along w (dist to the light point, inf for a
        direction): zero below either horizon. A shadow ray to a point x = p + dist w runs from
        the pushed origin o to x and stops SHADOW_EPSILON of that length short (PBR 4th ed.,
        sec. 6.8.6, SpawnRayTo), so neither the push nor the light's own surface can shadow it."""
        mask = (_dot(w, ng) > 0) & (_dot(w, n) > 0) & (value > 0).any(axis=-1)
        if not source.casts_shadows:
            return np.where(mask[..., None], value, 0.0)
        finite = np.isfinite(dist)
        x = p + np.where(finite, dist, 0.0)[..., None] * w
        d = x - o
        length = np.sqrt(_dot(d, d))
        ok = finite & (length > 0)
        ws = np.where(ok[..., None], d / np.where(ok, length, 1.0)[..., None], w)
        tmax = np.where(finite, length * (1.0 - SHADOW_EPSILON), np.inf)
        return value * self.visible(o, ws, tmax, mask)[..., None]

    # one-sample direct irradiance at path vertices ------------------------------------------
    def direct(self, y, ny, keys, ids, depth, mis):
        """One-sample estimate of E_direct(y) (k, 3) at path vertices y with normals ny (k, 3)."""
        o = self.offset(y, ny)
        E = np.zeros(y.shape)
        if self.env is not None:
            u0, u1 = self.rng(keys, ids, stream(S_BOUNCE, depth, 1))
            w, pe, L = self.env.sample(u0, u1)
            c = _dot(w, ny)
            ok = (c > 0) & (pe > 0)
            if mis:  # the continuation (cosine at y, 1 sample) is the MIS partner
                pc = np.maximum(c, 0.0) * INV_PI
                wgt = pe * pe / np.where(ok, pe * pe + pc * pc, 1.0)
            else:
                wgt = np.ones_like(pe)
            f = np.where(ok, wgt * np.maximum(c, 0.0) / np.where(ok, pe, 1.0), 0.0)[..., None] * L
            E += f * self.visible(o, w, np.full(len(y), np.inf), ok & (f > 0).any(-1))[..., None]
        for li, src in enumerate(self.lights):
            if src.delta:
                w, dist, val = src.evaluate(y)
            else:
                u0, u1 = self.rng(keys, ids, stream(S_BOUNCE, depth, 16 + li))
                w, dist, val = src.sample(y, u0, u1)
            E += self.shadowed(src, y, o, w, dist, val, ny, ny) * np.maximum(_dot(w, ny), 0.0)[..., None]
        if self.emissive is not None:
            u0, u1 = self.rng(keys, ids, stream(S_BOUNCE, depth, 2))
            w, dist, val = self.emissive.sample(y, u0, u1)
            E += self.shadowed(_Shadowing, y, o, w, dist, val, ny, ny) * np.maximum(_dot(w, ny), 0.0)[..., None]
        return E

    def path_radiance(self, y, ny, prim, keys, ids):
        """L_o(y -> previous vertex) (k, 3) of paths that reached front faces y (PBR 4th ed.,
        sec. 13.3, with next-event estimation for every source)."""
        k = len(y)
        out = np.zeros((k, 3))
        alive = np.arange(k)
        thr = np.ones((k, 3))
        for depth in range(1, self.bounces + 1):
            rho = self._albedo(prim)
            last = depth == self.bounces
            Ed = self.direct(y, ny, keys, ids, depth, mis=not last)
            out[alive] += thr * rho * INV_PI * Ed
            if last:
                break
            thr = thr * rho  # Lambert: f cos / p = (rho / pi) cos / (cos / pi) = rho
            if self.rr and depth >= RR_START:
                q = np.clip(thr.max(axis=-1), RR_MIN, 1.0)
                u0, _ = self.rng(keys, ids, stream(S_BOUNCE, depth, 3))
                keep = u0 < q
                thr = thr / q[:, None]
            else:
                keep = np.ones(len(y), bool)
            u0, u1 = self.rng(keys, ids, stream(S_BOUNCE, depth, 0))
            t, b = orthonormal_basis(ny)
            wl = cosine_sample(u0, u1)
            w = local_to_world(wl, t, b, ny)
            o = self.offset(y, ny)
            keep &= wl[:, 2] > 0
            hits = self._intersect(o[keep], w[keep])
            sel = np.flatnonzero(keep)
            if self.env is not None:
                miss = hits.prim < 0
                wm = w[sel[miss]]
                pc = np.maximum(wl[sel[miss], 2], 0.0) * INV_PI
                pe = self.env.pdf(wm)
                wgt = pc * pc / np.where(pc > 0, pc * pc + pe * pe, 1.0)  # the env sample's MIS partner
                out[alive[sel[miss]]] += thr[sel[miss]] * self.env.radiance(wm) * wgt[:, None]
            cont = (hits.prim >= 0) & np.asarray(hits.front, bool)  # back faces absorb
            nxt = sel[cont]
            if not len(nxt):
                break
            y = o[nxt] + np.asarray(hits.t, np.float64)[cont, None] * w[nxt]
            ny = _normalize(np.asarray(hits.ng, np.float64)[cont])
            prim = np.asarray(hits.prim)[cont]
            keys, ids, thr, alive = keys[nxt], ids[nxt], thr[nxt], alive[nxt]
        return out

    def _albedo(self, prim):
        rho = np.asarray(self.albedo(prim), np.float64)
        if rho.shape != (len(prim), 3) or not np.isfinite(rho).all() or (rho < 0).any() or (rho > 1).any():
            raise InputError("albedo", f"albedo(prim) gave shape {rho.shape} with values outside [0, 1] or not finite "
                             f"(expected ({len(prim)}, 3) linear base colours in [0, 1])")
        return rho

    def _intersect(self, o, w):
        self.rays["intersect"] += len(o)
        return self.tracer.intersect(o, w, np.zeros(len(o)), np.full(len(o), np.inf))

    # strategies at the points ---------------------------------------------------------------
    def strategies(self):
        out = []
        if self.n_env:
            out.append(Strategy("environment", self.n_env, True, self.run_env))
        if self.n_surf:
            out.append(Strategy("surface", self.n_surf, True, self.run_surface))
        for li, src in enumerate(self.lights):
            if src.delta:
                out.append(Strategy(f"light {li} ({src.name})", 1, False, self._light_runner(li, src)))
            else:
                n = self.samples.sun if isinstance(src, Directional) else self.samples.area
                if n:
                    out.append(Strategy(f"light {li} ({src.name})", n, True, self._light_runner(li, src)))
        if self.emissive is not None and self.samples.emissive:
            out.append(Strategy("emissive", self.samples.emissive, True, self.run_emissive))
        return out

    def run_env(self, ch, ids):
        u0, u1 = self.rng(ch.keys[:, None], ids[None, :], stream(S_ENV))
        w, pe, L = self.env.sample(u0, u1)
        cn = _dot(w, ch.n[:, None])
        ok = (cn > 0) & (_dot(w, ch.ng[:, None]) > 0) & (pe > 0)
        if self.n_surf:
            a = self.n_env * pe
            s = self.n_surf * surface_pdf(cn, self.beta)
            wgt = a * a / np.where(ok, a * a + s * s, 1.0)  # power heuristic (Veach 1997, eq. 9.13)
        else:
            wgt = np.ones_like(pe)
        f = np.where(ok, wgt / np.where(ok, pe, 1.0), 0.0)[..., None] * L
        V = self.visible(ch.o[:, None], w, np.inf, ok & (f > 0).any(-1))
        return w, f * V[..., None]

    def run_surface(self, ch, ids):
        u0, u1 = self.rng(ch.keys[:, None], ids[None, :], stream(S_SURFACE))
        wl, ps = sample_surface(u0, u1, self.beta)
        w = local_to_world(wl, ch.t[:, None], ch.b[:, None], ch.n[:, None])
        up = (_dot(w, ch.ng[:, None]) > 0) & (ps > 0)
        f = np.zeros(w.shape)
        if self.bounces == 0:  # environment only: an occlusion ray
            V = self.visible(ch.o[:, None], w, np.inf, up)
            esc = V > 0
        else:
            idx = np.flatnonzero(up)
            ob = np.broadcast_to(ch.o[:, None], w.shape).reshape(-1, 3)[idx]
            wf = w.reshape(-1, 3)[idx]
            hits = self._intersect(ob, wf)
            esc = np.zeros(up.shape, bool)
            esc.reshape(-1)[idx[hits.prim < 0]] = True
            cont = (hits.prim >= 0) & np.asarray(hits.front, bool)
            if cont.any():
                j = idx[cont]
                keys = np.broadcast_to(ch.keys[:, None], up.shape).reshape(-1)[j]
                sid = np.broadcast_to(ids[None, :], up.shape).reshape(-1)[j]
                y = ob[cont] + np.asarray(hits.t, np.float64)[cont, None] * wf[cont]
                ny = _normalize(np.asarray(hits.ng, np.float64)[cont])
                Lo = self.path_radiance(y, ny, np.asarray(hits.prim)[cont], keys.astype(np.uint64), sid.astype(np.uint64))
                f.reshape(-1, 3)[j] = Lo / ps.reshape(-1)[j, None]
        if self.env is not None:
            pe = self.env.pdf(w)
            s = self.n_surf * ps
            a = self.n_env * pe
            wgt = np.where(esc, s * s / np.where(esc, s * s + a * a, 1.0), 0.0)  # power heuristic
            f = f + np.where(esc, wgt / np.where(esc, ps, 1.0), 0.0)[..., None] * self.env.radiance(w)
        return w, f

    def _light_runner(self, li, src):
        def run(ch, ids):
            if src.delta:
                w, dist, val = src.evaluate(ch.p[:, None])
                w, dist, val = w[:, :1], dist[:, :1], val[:, :1]
            else:
                u0, u1 = self.rng(ch.keys[:, None], ids[None, :], stream(S_LIGHT, li))
                w, dist, val = src.sample(ch.p[:, None], u0, u1)
            return w, self.shadowed(src, ch.p[:, None], ch.o[:, None], w, dist, val, ch.ng[:, None], ch.n[:, None])
        return run

    def run_emissive(self, ch, ids):
        u0, u1 = self.rng(ch.keys[:, None], ids[None, :], stream(S_EMISSIVE))
        w, dist, val = self.emissive.sample(ch.p[:, None], u0, u1)
        return w, self.shadowed(_Shadowing, ch.p[:, None], ch.o[:, None], w, dist, val, ch.ng[:, None], ch.n[:, None])


class _Shadowing:
    """Emissive triangles always cast and receive shadows (they are scene geometry)."""

    casts_shadows = True


@dataclass
class _Chunk:
    p: np.ndarray
    n: np.ndarray
    t: np.ndarray
    b: np.ndarray
    ng: np.ndarray
    keys: np.ndarray
    o: np.ndarray


def sample_blocks(count, groups):
    """[(group, start, stop)]: blocks of <= SAMPLE_CHUNK consecutive sample indices, never across
    a group; group g holds samples [g count // groups, (g + 1) count // groups)."""
    bounds = [(g * count) // groups for g in range(groups + 1)]
    return [(g, a, min(a + SAMPLE_CHUNK, bounds[g + 1])) for g in range(groups) for a in range(bounds[g], bounds[g + 1], SAMPLE_CHUNK)]


def tracing_context(tracer, *, environment=None, lights=(), emissive=None, samples=None, bounces=0, albedo=None,
                    russian_roulette=False, offset=None, seed=0, sampler="sobol"):
    """The integrator's sources, random numbers and tracing (visible, shadowed, direct,
    path_radiance, rays) for a caller that runs its own estimators over another domain than
    gather's hemisphere (the sphere of a light probe: bake.products.probes.trace). The same
    checks as gather; `lights` are bake.scene.model.Light, made LightSources here."""
    samples = samples or Samples()
    samples.check()
    if not isinstance(bounces, (int, np.integer)) or bounces < 0:
        raise ConfigError("bounces", f"{bounces!r} (expected an integer >= 0; 0 = direct light only)")
    if bounces > 0 and albedo is None:
        raise ConfigError("bounces", f"{bounces} bounces without an albedo(prim) callback (expected the materials' base colour)")
    sources = [light_source(l, i) for i, l in enumerate(lights)]
    return _Context(tracer, environment, sources, emissive, samples, bounces, albedo, russian_roulette,
                    offset or offset_origin, RandomNumbers(sampler, seed), 0.0, None)


def gather(surface, tracer, *, bases=("irradiance",), environment=None, lights=(), emissive=None, samples=None,
           bounces=0, albedo=None, russian_roulette=False, offset=None, seed=0, sampler="sobol", luma=None,
           sh_reconstruction="linear", keep_projections=False):
    """Estimate the projections (1) every basis in `bases` needs at the points of `surface`
    (a Surface from `surface_points`) and fit the bases -> Gathered.

    tracer        .occluded(o, d, tmin, tmax) -> (k,) bool and .intersect(...) -> Hits(t, prim,
                  u, v, ng, front) (bake.scene.rays.Tracer's interface; o, d (k, 3), tmin, tmax (k,))
    environment   an Environment (or None); lights: bake.scene.model.Light list; emissive: an
                  Emissive (or None); bounces: 0 = direct only; albedo(prim) -> (k, 3) for bounces
    offset        offset(p, ng) -> ray origins (default `offset_origin`)
    seed, sampler the random-number keying (results are a function of (seed, key, sample))
    keep_projections  also return the raw projections and group means (N x J x 3 and N x K x J x
                  3 floats: for tests and reports, not for whole atlases)
    """
    t_start = time.perf_counter()
    samples = samples or Samples()
    samples.check()
    if not isinstance(bounces, (int, np.integer)) or bounces < 0:
        raise ConfigError("bounces", f"{bounces!r} (expected an integer >= 0; 0 = direct light only)")
    if bounces > 0 and albedo is None:
        raise ConfigError("bounces", f"{bounces} bounces without an albedo(prim) callback (expected the materials' base colour)")
    names = list(bases) if not isinstance(bases, str) else [s.strip() for s in bases.split(",") if s.strip()]
    if "irradiance" not in names:
        names = ["irradiance", *names]  # E is always estimated: every other basis is judged against it
    basis_objs = B.make(names, luma, sh_reconstruction)
    kernels = B.KernelSet(basis_objs)
    needs_mix = any(b.name != "irradiance" for b in basis_objs)
    rng = RandomNumbers(sampler, seed)
    sources = [light_source(l, i) for i, l in enumerate(lights)]
    ctx = _Context(tracer, environment, sources, emissive, samples, bounces, albedo, russian_roulette,
                   offset or offset_origin, rng, HEMISPHERE_MIX if needs_mix else 0.0, kernels)
    if bounces > 0 and not samples.surface:
        raise ConfigError("samples.surface", "0 surface samples with bounces > 0 (expected paths to start from them)")
    if ctx.env is not None and not (ctx.n_env or ctx.n_surf):
        raise ConfigError("samples", "an environment with 0 environment and 0 surface samples (expected either)")
    strategies = ctx.strategies()
    rand = [s for s in strategies if s.random]
    K = min([GROUPS] + [s.count for s in rand]) if rand else 1
    J = kernels.count
    Np = len(surface)
    per_point = SAMPLE_CHUNK * J * 3
    step = max(1, MEMORY // per_point)
    parts, raw = [], []
    for a in range(0, Np, step):
        b = min(a + step, Np)
        s = surface.take(slice(a, b))
        ch = _Chunk(s.p, s.n, s.t, s.b, s.ng, s.keys, ctx.offset(s.p, s.ng))
        m, e, g = _accumulate(ctx, ch, strategies, K, J)
        parts.append(kernels.fit(m, e, g))  # fitted per batch: the (N, K, J, 3) groups never pile up
        if keep_projections:
            raw.append((m, e, g))
    if not parts:  # no points: fit empty arrays so every basis still reports its shapes
        z = np.zeros((0, J, 3))
        parts.append(kernels.fit(z, z, np.zeros((0, K, J, 3))))
    fits = {name: B.Fit(name, {k: np.concatenate([p[name].coeffs[k] for p in parts]) for k in parts[0][name].coeffs},
                        {k: np.concatenate([p[name].errors[k] for p in parts]) for k in parts[0][name].errors},
                        parts[0][name].space, parts[0][name].convention) for name in parts[0]}
    projections = groups = None
    if keep_projections and raw:
        projections = Estimate(np.concatenate([r[0] for r in raw]), np.concatenate([r[1] for r in raw]))
        groups = np.concatenate([r[2] for r in raw])
    stats = {"points": Np, "rays": dict(ctx.rays), "seconds": time.perf_counter() - t_start,
             "strategies": {s.name: s.count for s in strategies}, "groups": K, "sampler": sampler,
             "hemisphere_mix": ctx.beta, "fixed_tangents": surface.fixed_tangents}
    return Gathered(fits, projections, groups, kernels, stats)


def _block_sums(G, f):
    """(sum_c G_cj f_c, sum_c G_cj^2 f_c^2) per point over a block's samples -> (P, J, 3) each,
    summed in sample order (a loop: 3x faster than a scan of the (P, C, J, 3) products, and the
    same order for any batch)."""
    P, C, J = G.shape
    s1 = np.zeros((P, J, 3))
    s2 = np.zeros((P, J, 3))
    G2 = G * G
    f2 = f * f
    for c in range(C):
        s1 += G[:, c, :, None] * f[:, c, None, :]
        s2 += G2[:, c, :, None] * f2[:, c, None, :]
    return s1, s2


def _accumulate(ctx, ch, strategies, K, J):
    """Per-point mean, standard error and K group means of the projections over all strategies."""
    P = len(ch.p)
    mean = np.zeros((P, J, 3))
    var = np.zeros((P, J, 3))
    groups = np.zeros((P, K, J, 3))
    for st in strategies:
        S1 = np.zeros((P, J, 3))
        S2 = np.zeros((P, J, 3))
        blocks = sample_blocks(st.count, K) if st.random else [(None, 0, 1)]
        gsum = np.zeros((P, K, J, 3)) if st.random else None
        gcount = np.zeros(K)
        for g, lo, hi in blocks:
            ids = np.arange(lo, hi, dtype=np.uint64)
            w, f = st.run(ch, ids)
            wt = np.stack([_dot(w, ch.t[:, None]), _dot(w, ch.b[:, None]), _dot(w, ch.n[:, None])], axis=-1)
            G = ctx.kernels.evaluate(wt, w)  # (P, C, J)
            s1, s2 = _block_sums(G, f)
            S1 += s1
            S2 += s2
            if st.random:
                gsum[:, g] += s1
                gcount[g] += hi - lo
        if st.random:
            n = st.count
            mean += S1 / n
            # S2 - S1^2/n is a difference of rounded sums: a zero-variance estimator can come out
            # a few ulps below zero
            var += np.maximum(S2 - S1 * S1 / n, 0.0) / (n * (n - 1))
            groups += gsum / gcount[None, :, None, None]
        else:  # deterministic (a delta light): exact, in every group
            mean += S1
            groups += S1[:, None]
    return mean, np.sqrt(var), groups


# --------------------------------------------------------------------------- occlusion
@dataclass
class Occlusion:
    """Per point: ambient occlusion (cosine-weighted visible fraction within max_distance), sky
    visibility (cosine-weighted fraction that reaches the environment), the bent normal (world,
    unit: the mean unoccluded direction), each with its standard error (the bent normal's as an
    angle in radians)."""

    ao: np.ndarray
    ao_error: np.ndarray
    sky: np.ndarray
    sky_error: np.ndarray
    bent_normal: np.ndarray
    bent_normal_error: np.ndarray
    stats: dict = field(default_factory=dict)


def occlusion(surface, tracer, *, samples=128, max_distance=np.inf, offset=None, seed=0, sampler="sobol"):
    """AO = (1/pi) int_H(n) V_d(w) (n.w) dw with V_d = 1 when nothing lies within max_distance
    (Landis 2002), sky visibility = the same with max_distance = inf, bent normal = the
    normalised mean of the unoccluded cosine-distributed directions; cosine sampling about n,
    directions below the geometric surface (w . n_g <= 0) count as occluded."""
    t_start = time.perf_counter()
    if not isinstance(samples, (int, np.integer)) or samples < 2:
        raise ConfigError("samples.occlusion", f"{samples!r} (expected an integer >= 2)")
    d_max = float(max_distance)
    if not d_max > 0:
        raise ConfigError("max_distance", f"{max_distance!r} (expected a distance > 0, or inf)")
    rng = RandomNumbers(sampler, seed)
    offset = offset or offset_origin
    Np = len(surface)
    S1 = np.zeros((Np, 5))
    S2 = np.zeros((Np, 5))
    rays = 0
    step = max(1, MEMORY // (SAMPLE_CHUNK * 16))
    for a in range(0, Np, step):
        b = min(a + step, Np)
        s = surface.take(slice(a, b))
        o = offset(s.p, s.ng)[:, None]
        for _, lo, hi in sample_blocks(samples, 1):
            ids = np.arange(lo, hi, dtype=np.uint64)
            u0, u1 = rng(s.keys[:, None], ids[None, :], stream(S_OCCLUSION))
            wl = cosine_sample(u0, u1)
            w = local_to_world(wl, s.t[:, None], s.b[:, None], s.n[:, None])
            up = (_dot(w, s.ng[:, None]) > 0) & (wl[..., 2] > 0)
            idx = np.flatnonzero(up)
            clear = np.zeros(up.shape, bool)
            sky = np.zeros(up.shape, bool)
            if len(idx):
                ob = np.broadcast_to(o, w.shape).reshape(-1, 3)[idx]
                wb = w.reshape(-1, 3)[idx]
                occ = np.asarray(tracer.occluded(ob, wb, np.zeros(len(idx)), np.full(len(idx), d_max)), bool)
                rays += len(idx)
                clear.reshape(-1)[idx] = ~occ
                if np.isfinite(d_max):  # the rest of each clear ray, [d_max, inf)
                    jdx = idx[~occ]
                    far = np.asarray(tracer.occluded(np.broadcast_to(o, w.shape).reshape(-1, 3)[jdx], w.reshape(-1, 3)[jdx],
                                                     np.full(len(jdx), d_max), np.full(len(jdx), np.inf)), bool)
                    rays += len(jdx)
                    sky.reshape(-1)[jdx] = ~far
                else:
                    sky = clear
            v = clear.astype(np.float64)
            X = np.stack([v, sky.astype(np.float64), w[..., 0] * v, w[..., 1] * v, w[..., 2] * v], axis=-1)
            S1[a:b] += _scan_sum(X, 1)
            S2[a:b] += _scan_sum(X * X, 1)
    n = samples
    m = S1 / n
    err = np.sqrt(np.maximum(S2 - S1 * S1 / n, 0.0) / (n * (n - 1)))
    vec = m[:, 2:5]
    length = np.sqrt(_dot(vec, vec))
    none = length == 0  # every direction occluded: no mean direction, the bent normal is n
    bent = np.where(none[:, None], surface.n, vec / np.where(none, 1.0, length)[:, None])
    e_vec = np.sqrt(_dot(err[:, 2:5], err[:, 2:5]))
    bent_err = np.where(none, PI, np.minimum(e_vec / np.where(none, 1.0, length), PI))
    stats = {"points": Np, "rays": rays, "seconds": time.perf_counter() - t_start, "fully_occluded": int(none.sum()),
             "sampler": sampler, "max_distance": d_max}
    return Occlusion(m[:, 0], err[:, 0], m[:, 1], err[:, 1], bent, bent_err, stats)
