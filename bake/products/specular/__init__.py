"""Prefiltered specular chains: one mip per roughness (GGX), or the Charlie sheen / Lambert lobes.

Pipeline (what `prefilter` does):

  1. working source: the input in the output layout, at the output size or up to twice it when
     the input has that much detail (a mip-0 sized copy would blur the narrow lobes of mip 1);
  2. its padded, solid-angle-weighted, seam-continuous mip chain (bake/resample/chain.py);
  3. per output level l: perceptual roughness r_l from the selected mip <-> roughness mapping,
     alpha_l = roughness_to_alpha(r_l) (bake/brdf/__init__.py, alpha = r^2), then
       GGX mip 0        the mirror: the working source resampled to the output size;
       other levels     filtered importance sampling with a per-roughness sample table
                        (kernels/prefilter.py), or the exact convolution (`quality="reference"`);
                        the texels above 16x the mean luminance (all of them) added exactly as
                        point lights, each 8x8 output tile reading a light cut of them beyond 64
                        (Walter et al. 2005, "Lightcuts"; section "light cut" below).

Mip <-> roughness mappings, t = level / (levels - 1) (docs/specular.md lists the engines):

  linear    r = t                      lod = r (L - 1)             glTF Sample Viewer, glTF-IBL-Sampler
  filament  r = 1 - sqrt(1 - t)        lod = (L - 1) r (2 - r)     Filament (perceptualRoughnessToLod)
  unity     r = (1.7 - sqrt(2.89 - 2.8 t)) / 1.4
                                       lod = (L - 1) r (1.7 - 0.7 r)   Unity (UNITY_SPECCUBE_LOD_STEPS = L - 1)

Sample tables (built once per level, float64, then float32). With n = v = r and S samples:

  GGX, sampler "karis"  h ~ D(h) (n.h) (Walter et al. 2007, eq. 35-36: cos^2 theta_h =
                        (1 - xi) / (1 + (alpha^2 - 1) xi)), l = reflect(-n, h); only xi < 1/(1 + alpha^2)
                        (n.l > 0) is stratified, so no sample is wasted below the horizon.
                        pdf(l) = D(h) (n.h) / (4 v.h) = D(h) / 4, weight = n.l  (Karis 2013, p. 4).
  any lobe, "lobe"      l ~ W(n.l) exactly, by inverting the lobe's tabulated CDF in c = n.l;
                        pdf(l) = W / int W, weight 1. Default for Charlie (whose D peaks at grazing h,
                        so half-vector sampling puts almost every sample below the horizon) and Lambert.

  xi_k = (k + 1/2) / S stratifies the polar angle, the azimuth is 2 pi radical_inverse_2(k)
  (Hammersley); each texel turns the whole pattern about n by its own hashed angle.
  lod0_k = 1/2 log2(Omega_s / Omega_texel) + bias, Omega_s = 1 / (S pdf(l_k))   (Krivanek & Colbert
  2008, eq. 11), with Omega_texel's mean part here and its variation across the map
  (-1/2 log2 density at the sample's direction) in the kernel.

Error estimate (SpecularChain.error, per level; the section "error estimate" below): relative RMSE
sqrt(e_noise^2 + e_blur^2 [+ floor^2]) from passes over a fixed subset of each level's texels --
a replica with another seed (the noise), a blur probe one lod coarser (the lookups' bias), and
under max_error the exact convolution at a few texels of the narrowest lobes (the rest). With
max_error E, a pilot at S/4 per level gives each level the count that reaches E (at most the cap;
a level that cannot is a logged warning with its estimate).
"""

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from bake import layouts, runtime
from bake.brdf import charlie_lobe_nv, ggx_d, ggx_dcos_cos2, ggx_lobe_nv, hammersley, radical_inverse_2, roughness_to_alpha  # noqa: F401
from bake.envmap import EnvMap
from bake.errors import BakeError, ConfigError
from bake.products.specular.cut import cut_entries
from bake.products.specular.regions import (REGION_MODES, allocate, level_tables, region_grid, region_parts,
                                            region_texels, use_regions)

LOBES = ("ggx", "charlie", "lambert")
LAYOUTS = ("cube", "octahedral")
# The frame of the L2 SH that travels with a chain (KTX2 / DDS metadata, glTF, the pipeline's
# cache): bake's world axes = glTF's (+Y up, right-handed); the cube faces use them too.
SH_FRAME = "yup"

log = logging.getLogger("bake.specular")

# Samples per texel of each preset ("reference" is the exact convolution). Measured error and
# time of each: docs/specular.md (bench/bench_specular.py).
QUALITY = {"draft": 24, "production": 96, "reference": None}
# The error each preset promises per level (relative RMSE; issue #15's bounds: production <= 1 %
# on every level, draft <= 3 %): its default --max-error, as a guard. The preset's counts run
# first, and only a level whose estimate is over its bound is re-run with the count that reaches
# it (the max-error step below, never above the cap), so a chain inside the bound -- every chain
# of the comparison set, the procedural sky, the sunset and the interior panoramas -- keeps its
# bytes and its cost; `--max-error E` replaces the bound (and its pilot may spend less); an
# explicit --samples count has none.
QUALITY_BOUND = {"draft": 0.03, "production": 0.01}
# Samples per level: a function of the level's perceptual roughness r (and the preset's S), never
# of its index, so every chain shape -- cut short by --min-size or a target's last mip, started
# at first_mip, any mapping -- gets the same count, hence the same error, at the same roughness:
#
#     S(r) = S * 2^(SAMPLE_DOUBLINGS r + SAMPLE_OFFSET[lobe]),  at least S_MIN, at most max(S_MAX, S)
#
# The wider lobe of a rougher level reads coarser, noisier-per-sample mips, so its count grows.
# SAMPLE_DOUBLINGS = 8 and the offsets are the counts the full 256 chain (9 levels, linear: r_l =
# l / 8) had when they followed the level index (S_l = S 2^(l - 2), Charlie and Lambert one level
# ahead): that chain keeps its bytes, its cost stays within 2x that of level 1 (each level has 1/4
# of the texels of the one above), and its level 1 (r = 1/8: 3/4 of all sampled texels, a lobe
# only a few source texels wide) gets S / 2. A shorter chain carries its rough levels at larger
# sizes, so it costs more for the same error: the five-level 256 chain (--min-size 16, the shape
# of the glTF and Filament targets) takes 1.36 kernel CPU-s at production against the full
# chain's 0.33 (procedural sky; 0.31 when its counts followed the index, at 1.5-7.5x the error
# of the full chain at r 0.25 .. 1 on the sky and the sunset panorama).
SAMPLE_DOUBLINGS = 8.0
SAMPLE_OFFSET = {"ggx": -2.0, "charlie": -1.0, "lambert": -1.0}
S_MIN = 8
S_MAX = 8192
SAMPLES_MAX = 1 << 16  # a --samples count beyond this is a typo (reference mode integrates exactly)


def level_samples(base, roughness, lobe="ggx"):
    """Samples per texel of a level of perceptual `roughness` for a preset or --samples count
    `base` (see SAMPLE_DOUBLINGS)."""
    n = base * 2.0 ** (SAMPLE_DOUBLINGS * roughness + SAMPLE_OFFSET[lobe])
    return int(min(max(round(n), S_MIN), max(S_MAX, base)))

# lod bias of every filtered sample (Krivanek & Colbert 2008 use +1): blur traded for noise,
# measured best (0 against -0.5, 0.25, 0.5, 1) for draft and production on the bench panoramas.
LOD_BIAS = 0.0

# Charlie's D ~ sin(theta_h)^(1/alpha) has no alpha -> 0 limit: under n = v its lobe becomes a
# ring at the horizon thinner than any texel (alpha = 0.01: ~0.02 rad). Its width is clamped here,
# as Filament clamps cloth roughness; at 0.1 the ring is ~0.2 rad wide.
CHARLIE_ALPHA_MIN = 0.1

# Bright-texel split (split_lights): texels above LIGHT_KAPPA x the mean luminance become exact
# point lights -- all of them (until issue 15 at most MAX_LIGHTS = 64: an interior's 2487 lamp
# texels kept ~2400 in the sampled map, 4-8 % relative RMSE per level). Used on a level when its
# lobe covers at least LIGHT_MIN_TEXELS source texels (for narrower lobes a texel is no longer a
# point). Up to MAX_LIGHTS lights every texel reads every light (the outputs of a sun-only sky
# are those of the capped split, bit for bit); beyond, a light cut per output tile (light_cut).
LIGHT_KAPPA = 16.0
MAX_LIGHTS = 64
LIGHT_MIN_TEXELS = 4.0
# The prefilter itself has no cap (LIGHTS_CAP = 0: every texel above the threshold is a light);
# beyond MAX_LIGHTS of them each level reads them through a light cut (light_cut below), at or
# under MAX_LIGHTS every texel reads every light, as before the cut existed.
LIGHTS_CAP = 0
LIGHT_T_STEPS = 16  # fixed-point steps of the threshold with many lights (split_lights)
LIGHT_T_RTOL = 0.01

# Below this alpha the texel-size term of a sample's lod is taken once per output texel (at n)
# instead of at each sample's direction: the lobe is too narrow for the term to change across it,
# and a level runs in ~0.75x the time (kernels/prefilter.py make_filtered).
PER_TEXEL_LOD_ALPHA = 0.1

# How each filtered sample reads the chain (kernels/prefilter.py TAPS: trilinear, or bilinear at a
# dithered level); measured in docs/specular.md.
TAPS = "bilinear"

# The working source is at most this many times the output size (see module docstring).
MAX_SOURCE_SCALE = 2


# ---------------------------------------------------------------------------- error estimate
# Each sampled level estimates its own sampling error as it is built. A texel's estimate X is a
# randomised quadrature: the table's stratified pattern turned about n by a hashed angle, its lod
# dither started at a hashed offset (kernels/prefilter.py), both drawn from (level seed, texel).
# A replica pass re-runs the same estimator with another seed on a fixed subset of the level's
# texels, so X and its replica X' are independent draws of one estimator and E|X - X'|^2 = 2 Var X
# (Owen 2013, "Monte Carlo theory, methods and examples", ch. 17: randomised QMC replicates):
#
#     e_noise = sqrt(sum_i omega_i |X_i - X'_i|^2 / 2 / sum_i omega_i |X_i|^2)    (i in the subset, over RGB)
#
# an unbiased variance estimate of the very output written, at the cost of the subset. (Two
# interleaved halves of one texel's samples, even / odd k or any bit of k, do not give it: the
# halves of a stratified pattern differ by structure that does not fall with S -- the
# environment's gradient across the lobe when even / odd k split the azimuth into [0, pi) and
# [pi, 2 pi) -- so that estimate was 3-30x the measured error and did not fall with S.)
# What the replicas cannot see, the estimator's own bias (the filtered lookups' blur), is the
# blur probe's term below.
REPLICA_TEXELS = 1024  # texels of a level's replica subset (all of a smaller level)
# A level smaller than the subset gets up to this many replica passes (seeds REPLICA_SEED + level
# + 64 j), so the estimate of a 1x1 cube rests on 12 differences, not 6; the mean of |X - X'_j|^2
# over j still has the expectation 2 Var X.
REPLICA_PASSES_MAX = 2
REPLICA_SEED = 0x7E71CA  # + level index (+ 64 j): never one of the output seeds (0x5EED + level)
# A narrow lobe's level (narrow_lobe: level 1 of a 32 chain from a 64 source) of at most REPLICA_WHOLE
# texels is its own replica subset: there a lamp's noise sits in the few texels whose lobe reaches it,
# and a subset can miss them (spot1Lux, production level 1 of 1536 texels: the 1024-texel subset read
# 0.0097 % of the level's 0.018 % noise; the whole level 0.023 %). Wider lobes spread it over many
# texels, and larger levels keep REPLICA_TEXELS (their cost: a 256 chain's level 1 has 98304 texels).
REPLICA_WHOLE = 1536


def replica_passes(n):
    """Replica passes of a level of n texels (see REPLICA_PASSES_MAX)."""
    return int(min(REPLICA_PASSES_MAX, max(1, REPLICA_TEXELS // n)))


def replica_texels(n, size=None, whole=False):
    """The replica subset of a level of n texels: m = min(n, size or REPLICA_TEXELS) flat texel
    indices, increasing, the same for every run (with `whole`, a narrow lobe's level, and no `size`:
    all of a level of at most REPLICA_WHOLE texels). All of a level no larger; else the golden-ratio
    (R1) sequence floor(n frac(1/2 + j / phi)) (Roberts 2018), whose columns and rows are spread
    over the face -- evenly strided indices are not: a stride that is a multiple of the face
    width (6144 / 32 = 192) puts every texel of the subset in one column."""
    m = min(n, size or REPLICA_TEXELS)
    if m == n or (whole and size is None and n <= REPLICA_WHOLE):
        return np.arange(n, dtype=np.int32)
    g = 0.6180339887498949  # 1 / phi
    idx = np.floor(n * np.mod(0.5 + g * np.arange(m, dtype=np.float64), 1.0)).astype(np.int64)
    return np.unique(np.clip(idx, 0, n - 1)).astype(np.int32)


def replica_noise(data, replica, index, omega):
    """e_noise of a level from its radiance (faces, h, w, 3), the replica passes' values (m, 3) or
    (passes, m, 3) at the flat texel indices `index`, and the level's texel solid angles (faces, h, w)."""
    x = np.asarray(data, np.float64).reshape(-1, 3)[index]
    rep = np.asarray(replica, np.float64).reshape(-1, len(index), 3)
    d = np.sqrt(np.mean((x[None] - rep) ** 2, axis=0))  # RMS over the passes, per texel and channel
    w = np.asarray(omega, np.float64).reshape(-1)[index, None]
    den = float(np.sum(w * x * x))
    # an all-black level: no relative error to speak of (0, not 0/0)
    return float(np.sqrt(0.5 * np.sum(w * d * d) / den)) if den > 0.0 else 0.0


# The blur bias. A filtered sample reads the chain at the lod where one texel covers its solid
# angle Omega_s = 1 / (S pdf), so the estimator converges to the environment blurred by a
# footprint of area ~ Omega_s, not to the lobe integral itself; the replicas share that blur and
# cannot see it. Probe passes re-read the subset with the same seeds and samples (the same
# directions and lod dither: their noise mostly cancels) at shifted lods, each a finite
# difference of the bias b(lod) of every sample's read:
#
#   up    every lod BLUR_PROBE_LOD coarser. For a smooth L the blurred value is
#         L + sigma^2 / 2 Laplacian(L) + O(sigma^4) (second-order Taylor expansion), so b grows as
#         the footprint's area, 4x per lod, and X_up - X ~ (4^k - 1) b:
#             e_up = rel. RMS(X_up - X) / (4^k - 1)
#   down  every lod BLUR_PROBE_DOWN finer, with the output's seed and the first replica's. The
#         step X - X_down is measured, only the rest below it is taken from the area law,
#         b = (X - X_down) / (1 - 4^-k), and two independent steps (the output's and a
#         replica's: E[d . d'] = |E d|^2) give the square without their noise:
#             e_down^2 = max(0, sum_i omega_i (X - X_down).(X' - X'_down)) / sum_i omega_i |X|^2 / (1 - 4^-k)^2
#
# and e_blur = max(e_up, e_down). Each fails low in its own regime. The up probe where the bias
# does not grow as the area: at r 0.2 from a 64 source it grows 1.6-2.1x per lod (texel-scale
# detail across a lobe a few texels wide blurs with the footprint's width), and the kernel's clamp
# at lod 0 leaves a sample below lod -k unmoved (kloofendal_overcast, draft: e_up 1.35 % for a
# blur of 2.2 % measured with 128 seeds, e_down 2.16 %). The down probe where the level is small and its finer reads
# noisy, or its noise sits in a few texels: the product's spread is then of the order of itself
# (ennis, r 0.6, 96 texels: below 0 for a bias of 0.32 %, e_up 0.41 %; spot1Lux at draft, a
# single lamp: 0.092 % for a bias of 0.009 %), so it counts by its one-sided BLUR_DOWN_SIGMAS
# lower bound (97.7 %: the texels' terms are independent). Where both hold they agree
# (0.88-1.05x of each other on kloofendal's levels 2-5). The down probes run on the levels whose lobe covers
# fewer than SPOT_LOBE_TEXELS source texels (narrow_lobe: level 1 of a 32 chain from a 64 source,
# or of a 256 or 512 chain), where the samples sit at the clamp: over the 25 environments of
# tests/products/test_specular_error.py the down probe's figure was the larger on 9 level-1
# estimates and on 2 others (by 3 % and, on the conservative side, 1.5x), and two passes of a
# subset are cheap on a level of 3/4 of the chain's texels. What neither probe sees is the bias
# of mip 0's bilinear reconstruction against the texel-centre convolution (the spot check below).
BLUR_PROBE_LOD = 1.0
BLUR_PROBE_DOWN = 1.0
BLUR_DOWN_SIGMAS = 2.0


def blur_terms(data, probe, index, omega, replica=None, down=None, replica_down=None):
    """Per texel of the subset (m,), summed over RGB: the squared-blur terms of the larger of the
    two estimates (the docstring of blur_bias), so that sum omega_i t_i / sum omega_i |X_i|^2 =
    e_blur^2. Without the down probes (tests): the up probe's alone."""
    x = np.asarray(data, np.float64).reshape(-1, 3)[index]
    w = np.asarray(omega, np.float64).reshape(-1)[index]
    k = 4.0 ** BLUR_PROBE_LOD - 1.0
    # BLUR_PROBE_LOD = 0 (the probe is the output itself, as a test sets it): the raw difference
    up = np.sum((np.asarray(probe, np.float64) - x) ** 2, axis=1) / (k * k if k > 0.0 else 1.0)
    if down is None:
        return up
    rdown = np.asarray(replica_down, np.float64).reshape(-1, len(index), 3)
    rep = np.asarray(replica, np.float64).reshape(-1, len(index), 3)[: len(rdown)]  # the replicas with a down probe
    d = x - np.asarray(down, np.float64)
    d2 = rep - rdown
    kd = 1.0 - 4.0 ** -BLUR_PROBE_DOWN
    dn = np.mean(np.sum(d[None] * d2, axis=2), axis=0) / (kd * kd if kd > 0.0 else 1.0)
    # the down probe's sum only as far as it is resolved: its one-sided BLUR_DOWN_SIGMAS lower
    # bound, the texels' terms being independent (each texel's rotations are its own)
    u = w * dn
    low = float(np.sum(u) - BLUR_DOWN_SIGMAS * np.sqrt(u.size * np.var(u)))
    if low <= float(np.sum(w * up)):
        return up
    return dn * (low / float(np.sum(u)))


def narrow_lobe(lobe, alpha, texel_mean):
    """A level whose lobe covers fewer than SPOT_LOBE_TEXELS source texels of mean solid angle
    `texel_mean` (int W / max W): the spot check's levels (under max_error) and the down probes'."""
    norm, peak = lobe_norm(lobe, alpha)
    return norm / peak < SPOT_LOBE_TEXELS * texel_mean


def blur_bias(data, probe, index, omega, replica=None, down=None, replica_down=None):
    """e_blur of a level from its radiance (faces, h, w, 3), the up probe's (m, 3) at the flat
    texel indices `index`, its solid angles, and the replica passes (m, 3) or (passes, m, 3) with
    the down probes of the output's seed (m, 3) and of the first replicas' ((k, m, 3), k <= passes;
    none on a level that is not narrow_lobe)."""
    x = np.asarray(data, np.float64).reshape(-1, 3)[index]
    w = np.asarray(omega, np.float64).reshape(-1)[index]
    den = float(np.sum(w[:, None] * x * x))
    if den <= 0.0:  # an all-black level
        return 0.0
    t = blur_terms(data, probe, index, omega, replica, down, replica_down)
    return float(np.sqrt(max(0.0, float(np.sum(w * t))) / den))


# The spot check. For a lobe only a few source texels wide the estimator and the reference part
# ways in a way neither pass sees: the chain's taps integrate the bilinear reconstruction of the
# source, the exact convolution (the reference mode) sums W at the texel centres, and across a
# lobe 1-2 texels wide the two differ (measured at r 0.2 from a 64 source: the texel-centre sum
# and the same convolution of a 2x upsampled source differ by 1.57 % on a lamp-lit interior, 0.13 %
# on an overcast sky; the sampled chain is nearer the latter). Levels whose lobe covers fewer than
# SPOT_LOBE_TEXELS source texels (norm / peak / mean texel solid angle: the top one or two levels)
# compute the exact convolution at SPOT_TEXELS texels of their replica subset (every k-th); the
# level's floor is the part of their error that their own noise and blur terms do not explain
# (spot_floor), and its error is sqrt(e_noise^2 + e_blur^2 + floor^2). Only under max_error: the
# exact convolution costs N_source per texel, ~0.4 CPU-s for 32 texels of a 256 source, more
# than the whole production chain (0.37 s); a chain without it records e_noise and e_blur only.
SPOT_LOBE_TEXELS = 256.0
SPOT_TEXELS = 64


def spot_floor(data, exact, replica, probe, index, spot, omega, down=None, replica_down=None):
    """floor of a level: at the spot texels (positions `spot` within the replica subset `index`),
    the part of the squared error against the exact convolution that the same texels' replica and
    probe terms do not explain, relative to the spot texels' mean square radiance. Per spot
    texel s (summed over RGB)

        t_s = omega_s (|X_s - R_s|^2 - |X_s - X'_s|^2 / 2 - b2_s)

    (b2_s the spot texel's term of the level's blur estimate, blur_terms) and floor^2 =
    max(0, sum t_s) / sum omega_s |X_s|^2. Taken texel by texel, a firefly in the
    subset adds its noise to both sides alike. (A one-sided 2-sigma lower bound on the sum, tried
    so that a pilot's noise would not pass for a floor, removes the real floor of a lamp-lit
    interior too: its lamps sit in a few of the 64 texels, so the terms' spread is as large as
    their sum -- measured 1.18 % against 0.38 % estimated.)"""
    x = np.asarray(data, np.float64).reshape(-1, 3)[index][spot]
    rep = np.asarray(replica, np.float64).reshape(-1, len(index), 3)[:, spot]
    e2 = (x - np.asarray(exact, np.float64)) ** 2
    n2 = np.mean((x[None] - rep) ** 2, axis=0) / 2.0
    b2 = blur_terms(data, probe, index, omega, replica, down, replica_down)[spot]
    w = np.asarray(omega, np.float64).reshape(-1)[index][spot]
    t = w * (np.sum(e2 - n2, axis=1) - b2)
    den = float(np.sum(w[:, None] * x * x))
    if den <= 0.0:  # an all-black level
        return 0.0
    return float(np.sqrt(max(0.0, float(np.sum(t))) / den))


def level_error(noise, blur, floor, cut=0.0, norm=0.0):
    """The level's estimated relative RMSE: sqrt(e_noise^2 + e_blur^2 + max(floor, |e_cut, e_norm|)^2).
    e_cut is the light cut's own error (cut_error), exact at the replica subset; e_norm the lights'
    normaliser against the exact convolution's (normaliser.py: int W against its texel-centre sum),
    deterministic, at the replica subset too; the spot check's floor, where there is one, is measured
    against the exact convolution and so holds both at its own texels already: the larger stands."""
    rest = fixed_floor(floor, cut, norm)
    return float(np.sqrt(noise * noise + blur * blur + rest * rest))


def fixed_floor(floor, cut=0.0, norm=0.0):
    """The part of a level's estimate that no sample count lowers: the spot check's floor, or the
    light cut's and the normaliser's errors together, whichever is larger (level_error)."""
    return max(floor, float(np.hypot(cut, norm)))


# The cut-error pass reads every light, so its cost is texels x lights (the warehouse's 256 chain:
# 15 M light reads at the replica subsets, as many as the cut itself). It runs at the first
# CUT_ERROR_TEXELS texels of the level's R1 sequence (a subset of the replica subset), and is
# completed to the whole replica subset where the cut could be a material part of the level's
# estimate: where its bound (below) is at least CUT_ERROR_SHARE x the rest of it (noise and floor:
# the blur left out, so it completes more often, never less). Below that share, the cut adds at
# most sqrt(1 + 0.5^2) - 1 = 12 % to the level's estimate, whatever the subset's error.
CUT_ERROR_TEXELS = 256
CUT_ERROR_SHARE = 0.5
# e_cut^2 is a ratio estimate over a subset; heavy-tailed (the per-texel terms' coefficient of
# variation is 2-27 on the panoramas measured: the cut's error sits in a few texels by the merged
# cells), so the pass records its one-sided upper bound, the ratio plus CUT_ERROR_SIGMAS standard
# errors (exactly the ratio on a level it covers whole).
CUT_ERROR_SIGMAS = 2.0


def cut_error(data, diff, index, omega, sigmas=None):
    """e_cut of a level: the relative RMS over the texels `index` of `diff` (m, 3), the
    output minus a pass with its own seed and samples that reads every light at every texel (the
    light cut's sum minus every light's: the sampled parts are the same float32 sums and cancel),
    against the level's radiance, as its upper bound from m of the level's n texels:

        R = sum_i q_i / sum_i s_i,  q_i = omega_i |d_i|^2,  s_i = omega_i |x_i|^2
        SE(R)^2 = (1 - m/n) m / (m - 1) sum_i (q_i - R s_i)^2 / (sum_i s_i)^2
        e_cut = sqrt(R + sigmas SE(R))

    (the ratio estimator's linearised standard error with the finite-population correction:
    Cochran 1977, "Sampling Techniques", sec. 6.3-6.4; 0 when m = n). The subset is a
    low-discrepancy sequence, not a random sample, so SE is the random sample's (larger as a
    rule: stratification lowers the variance). sigmas None: CUT_ERROR_SIGMAS."""
    sigmas = CUT_ERROR_SIGMAS if sigmas is None else sigmas
    data = np.asarray(data, np.float64).reshape(-1, 3)
    x = data[index]
    w = np.asarray(omega, np.float64).reshape(-1)[index]
    s = w * np.sum(x * x, axis=1)
    den = float(np.sum(s))
    if den <= 0.0:  # an all-black level
        return 0.0
    q = w * np.sum(np.asarray(diff, np.float64) ** 2, axis=1)
    r = float(np.sum(q)) / den
    m, n = len(s), data.shape[0]
    se = float(np.sqrt((1.0 - m / n) * m / (m - 1) * np.sum((q - r * s) ** 2))) / den if 1 < m < n else 0.0
    return float(np.sqrt(r + sigmas * se))


def cut_error_pass(data, flat, index, omega, rest, threads=None):
    """e_cut of a level (cut_error) from its cut-error pass `flat` = (values (m, 3) warp array at
    the texels cidx, cidx, (kernel, its inputs up to the texel table, cost)), completed to the
    replica subset `index` (a superset of cidx) where the bound is at least CUT_ERROR_SHARE x
    `rest`, the level's other terms: one more launch of the same kernel, seed and samples."""
    vals, cidx, (kernel, args, cost) = flat
    x = np.asarray(data).reshape(-1, 3)
    diff = x[cidx].astype(np.float64) - vals.numpy()
    e = cut_error(data, diff, cidx, omega)
    if len(cidx) >= len(index) or e < CUT_ERROR_SHARE * rest:
        return e
    wp = runtime.warp()
    more = np.setdiff1d(index, cidx).astype(np.int32)
    out = wp.zeros(len(more), dtype=wp.vec3, device="cpu")
    runtime.launch_many([(kernel, len(more), [*args, wp.array(more, dtype=int, device="cpu"), 1, out], cost)],
                        threads=threads)
    both = np.concatenate([cidx, more])
    return cut_error(data, np.concatenate([diff, x[more].astype(np.float64) - out.numpy()]), both, omega)


# --max-error: the pilot runs 1/PILOT_FRACTION of the preset's count; a re-run asks for
# MAX_ERROR_MARGIN x the count the model below gives (the estimate from 1024 texels x RGB has a
# relative spread of ~1.3 % for Gaussian noise, more with fireflies: 1.2x the count is ~10 % in error), and a level
# is re-run at most MAX_ERROR_RERUNS times.
PILOT_FRACTION = 4
MAX_ERROR_MARGIN = 1.2
MAX_ERROR_RERUNS = 3
MAX_ERROR_MIN = 1.0e-4  # a relative RMSE below float32 rounding of a sum of 1e4 samples is no target
MAX_ERROR_MAX = 0.5  # beyond 50 % relative RMSE a level is noise: a typo for a percentage


# ---------------------------------------------------------------------------- mip <-> roughness
def _linear(t):
    return t


def _linear_inv(r):
    return r


def _filament(t):
    return 1.0 - np.sqrt(np.maximum(1.0 - t, 0.0))


def _filament_inv(r):
    return r * (2.0 - r)


def _unity(t):
    return (1.7 - np.sqrt(np.maximum(2.89 - 2.8 * t, 0.0))) / 1.4


def _unity_inv(r):
    return r * (1.7 - 0.7 * r)


# name -> (t = lod / (L - 1) -> roughness, roughness -> t)
MAPPINGS = {
    "linear": (_linear, _linear_inv),
    "filament": (_filament, _filament_inv),
    "unity": (_unity, _unity_inv),
}


def level_roughness(levels: int, mapping: str = "linear"):
    """Perceptual roughness of each of `levels` mips (level 0 = 0, last = 1)."""
    if mapping not in MAPPINGS:
        raise ConfigError("--mapping", f"unknown mapping {mapping!r} (expected one of {', '.join(MAPPINGS)})")
    if levels == 1:
        return [0.0]
    t = np.arange(levels, dtype=np.float64) / (levels - 1)
    return [float(np.clip(x, 0.0, 1.0)) for x in MAPPINGS[mapping][0](t)]


def roughness_lod(roughness, levels: int, mapping: str = "linear"):
    """The lod a renderer should read for perceptual `roughness` (inverse of level_roughness)."""
    return MAPPINGS[mapping][1](np.asarray(roughness, dtype=np.float64)) * (levels - 1)


# ---------------------------------------------------------------------------- sample tables
def lobe_weight(lobe, c, alpha):
    """W(c), c = n.l, up to a constant factor: bake.brdf's lobes (kernels/brdf.py's in the kernels)."""
    c = np.asarray(c, dtype=np.float64)
    pos = c > 0.0
    if lobe == "ggx":
        w = ggx_lobe_nv(c, alpha)
    elif lobe == "charlie":
        w = charlie_lobe_nv(c, alpha)
    elif lobe == "lambert":
        w = c
    else:
        raise ConfigError("--lobe", f"unknown lobe {lobe!r} (expected one of {', '.join(LOBES)})")
    return np.where(pos, w, 0.0)


_GRID = []


def _lobe_grid(lobe, alpha):
    # Grid dense at both ends of [0, 1]: narrow GGX lobes sit at c -> 1, narrow Charlie at c -> 0.
    # The same for every lobe and alpha: built once (its sort is most of a table's cost).
    if not _GRID:
        g = np.geomspace(1.0e-14, 1.0, 40001)
        _GRID.append(np.unique(np.concatenate([[0.0], g, 1.0 - g])))
    c = _GRID[0]
    w = lobe_weight(lobe, c, alpha)
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(c))])
    return c, w, cdf


def lobe_norm(lobe, alpha):
    """(int W d omega, max W) of the lobe as lobe_weight scales it: closed form for GGX, else the
    trapezoid rule in c over the lobe grid."""
    if lobe == "ggx" and 0.0 < alpha <= 1.0:
        # W = c a^2 / t^2, t = A + k c, A = (1 + a^2)/2, k = (a^2 - 1)/2 (A + k = a^2):
        # int_0^1 c / t^2 dc = (x - ln(1 + x)) / k^2 with x = A / a^2 - 1 = -k / a^2, written with
        # log1p, and as its series (1/2 - x/3 + x^2/4) / a^4 where k -> 0 (alpha -> 1) would
        # divide 0 by 0. W grows with c for alpha <= 1 (dW/dc ~ A - k c > 0): max W = W(1) = 1/a^2.
        a2 = alpha * alpha
        k = 0.5 * (a2 - 1.0)
        x = -k / a2
        if abs(k) < 1e-4:
            integral = (0.5 - x / 3.0 + 0.25 * x * x) / (a2 * a2)
        else:
            integral = (x - np.log1p(x)) / (k * k)
        return 2.0 * np.pi * a2 * float(integral), 1.0 / a2
    c, w, cdf = _lobe_grid(lobe, alpha)
    return 2.0 * np.pi * cdf[-1], float(w.max())


def _lobe_inverse_cdf(lobe, alpha, xi):
    """c = n.l with P(n.l > c) = xi under W(c) dc dphi, and the solid-angle pdf at that c."""
    c, w, cdf = _lobe_grid(lobe, alpha)
    total = cdf[-1]
    # xi = 0 is the top of the lobe (c = 1): integrate from c = 1 down.
    ck = np.interp((1.0 - xi) * total, cdf, c)
    pdf = lobe_weight(lobe, ck, alpha) / (2.0 * np.pi * total)
    return ck, pdf


def sample_table(lobe, alpha, count, src_texels, sampler=None, lod_bias=LOD_BIAS):
    """(count, 4) float32 [l_x, l_y, l_z, lod0] in the tangent frame (z = n) and (count,) weights.

    `src_texels` is the number of level-0 source texels per unit (u, v) area of one face (w * h),
    so that a sample's lod is 1/2 log2(Omega_s src_texels) + bias - 1/2 log2(density).
    """
    sampler = sampler or ("karis" if lobe == "ggx" else "lobe")
    k = np.arange(count, dtype=np.float64)
    phi = 2.0 * np.pi * radical_inverse_2(np.arange(count))
    if sampler == "karis":
        if lobe != "ggx":
            raise ConfigError("sampler", f"the karis sampler samples GGX half vectors, not {lobe}")
        a2 = alpha * alpha
        xi = (k + 0.5) / count / (1.0 + a2)  # n.l > 0  <=>  cos^2 theta_h > 1/2  <=>  xi < 1/(1 + a2)
        cos2 = ggx_dcos_cos2(xi, alpha)
        cos_h = np.sqrt(cos2)
        sin_h = np.sqrt(np.maximum(1.0 - cos2, 0.0))
        # l = 2 (n.h) h - n
        lz = 2.0 * cos2 - 1.0
        lr = 2.0 * cos_h * sin_h
        d = ggx_d(cos_h, alpha)
        pdf = d / 4.0  # pdf(l) = D (n.h) / (4 v.h), n = v
        kept = 1.0 / (1.0 + a2)  # probability mass of the stratified part
        omega_s = kept / (count * pdf)
        weight = lz
    elif sampler == "lobe":
        xi = (k + 0.5) / count
        lz, pdf = _lobe_inverse_cdf(lobe, alpha, xi)
        lr = np.sqrt(np.maximum(1.0 - lz * lz, 0.0))
        omega_s = 1.0 / (count * pdf)
        weight = np.ones(count)
    else:
        raise ConfigError("sampler", f"unknown sampler {sampler!r} (expected karis or lobe)")
    lod0 = 0.5 * np.log2(np.maximum(omega_s * src_texels, 1e-30)) + lod_bias
    table = np.stack([lr * np.cos(phi), lr * np.sin(phi), lz, lod0], axis=1)
    return table.astype(np.float32), weight.astype(np.float32)


# ---------------------------------------------------------------------------- bright texels
def split_lights(src: EnvMap, kappa=None, max_lights=None, with_index=False):
    """(residual EnvMap, light directions (K, 3), light radiance * omega (K, 3)[, flat texel
    indices (K,)]).

    Texels brighter than T keep T (colour kept: scaled by T / luminance) and give the rest to a
    point light at their centre, T = max(kappa * mean luminance, luminance of the
    (max_lights + 1)-th brightest texel); max_lights = 0: no cap (every texel above kappa x the
    mean). residual + lights is exactly the source.
    """
    kappa = LIGHT_KAPPA if kappa is None else kappa
    max_lights = MAX_LIGHTS if max_lights is None else max_lights
    data = src.data.astype(np.float64)
    omega = src.solid_angles()
    lum = data @ src.luma()
    mean = float(np.sum(lum * omega) / omega.sum())
    flat = lum.ravel()
    thresh = kappa * mean
    w = omega.ravel()
    if max_lights == 0 and np.count_nonzero(flat > thresh) > MAX_LIGHTS:
        # Many lights (an interior's lamps) make most of the mean themselves, so kappa x the mean
        # leaves lamps in the map and clamps the others at a level far above the rest of it (1000
        # lamps of 1000 x a sky: T = 650 x the sky). The scale is then the mean of the clamped
        # map itself, T = kappa mean(min(L, T)): a fixed point, reached from above (T_0 = kappa x
        # the mean; each step lowers T, and stops when it moves by less than LIGHT_T_RTOL).
        # With at most MAX_LIGHTS texels above kappa x the mean (a sun) T stays that, as before.
        for _ in range(LIGHT_T_STEPS):
            t = kappa * float(np.sum(np.minimum(flat, thresh) * w) / w.sum())
            done = t >= thresh * (1.0 - LIGHT_T_RTOL)
            thresh = min(t, thresh)
            if done:
                break
    if 0 < max_lights < flat.size:
        kth = np.partition(flat, flat.size - max_lights - 1)[flat.size - max_lights - 1]
        thresh = max(thresh, float(kth))
    idx = np.flatnonzero(flat > thresh) if thresh > 0 else np.zeros(0, np.int64)
    if idx.size == 0:
        none = (src, np.zeros((0, 3), np.float32), np.zeros((0, 3), np.float32))
        return (*none, idx) if with_index else none
    scale = np.ones_like(lum)
    np.divide(thresh, lum, out=scale, where=lum > thresh)
    residual = data * scale[..., None]
    extra = (data - residual).reshape(-1, 3)[idx] * omega.reshape(-1)[idx, None]
    dirs = texel_directions(src.layout, src.height, src.width, idx)
    res = EnvMap(src.layout, residual.astype(np.float32), dict(src.meta))
    out = (res, dirs.astype(np.float32), extra.astype(np.float32))
    return (*out, idx) if with_index else out


# ---------------------------------------------------------------------------- light cut
# With more than MAX_LIGHTS bright texels (an interior's lamps, windows, panels: 2487 texels above
# 16x the mean in the 256 working cube of empty_warehouse_01_1k), every one of them stays an exact
# light, but a tile of output texels does not read each of them: it reads a cut through a
# quadtree of the lights over the working source's faces (cells of 2^m x 2^m source texels, m =
# 0 .. log2 size; a cell at m >= 1 is one light with the cell's summed radiance x omega at its
# luminance-weighted mean direction), as lightcuts do (Walter et al. 2005, "Lightcuts: a scalable
# approach to illumination", sec. 3-4). A cell of spread rho (the largest angle from its
# direction to a member) replaces its members when
#
#     rho <= LIGHT_CUT_EPS * max(w_lobe, d),   d = the smallest angle from the tile to the cell,
#
# w_lobe the lobe's angular scale (lobe_half_width: its half-width at half maximum for GGX).
# The error of one merged cluster is its second moment against the lobe's curvature, ~ rho^2 |Laplacian W| / W (Taylor expansion about the
# mean direction, whose first-order term vanishes by construction): W varies on the scale w_lobe
# within the lobe, and as ~ angle^-4 in GGX's tail, |Laplacian W| / W ~ 16 / d^2, so the relative
# error of a cluster is ~ 4 rho^2 / max(w_lobe, d)^2 <= 4 LIGHT_CUT_EPS^2. For a lobe whose peak
# is not at n (Charlie's ring at the horizon) only w_lobe counts. A cell entirely below the
# horizon of the whole tile is left out (its contribution is exactly 0). A tile is
# 2^LIGHT_TILE_SHIFT output texels square.
LIGHT_CUT_EPS = 0.0625
LIGHT_TILE_SHIFT = 3
NO_TILES = 30  # the tile shift of a level without a cut: one tile per face


def lobe_half_width(lobe, alpha):
    """The lobe's angular scale for the light cut: the angle from its peak to the nearer edge of
    {W >= max W / 2}, an edge at the peak itself not counted. GGX and Lambert peak at n, so it
    is their half-width at half maximum; Charlie peaks near the horizon, and its W (= D n.l) falls
    to half within 0.13 rad of the peak on the horizon's side at alpha 0.1 (the far side: 0.23)."""
    c, w, _ = _lobe_grid(lobe, alpha)
    top = c[w >= 0.5 * w.max()]
    theta = np.arccos(np.clip([c[np.argmax(w)], top.max(), top.min()], -1.0, 1.0))  # peak, edge nearer n, farther
    sides = [x for x in (theta[0] - theta[1], theta[2] - theta[0]) if x > 0.0]
    return float(min(sides)) if sides else float(theta[2] - theta[1])


def light_tree(index, ldir, lrad, faces, h, w, luma):
    """The lights' quadtree over the source faces: per level m = 0 .. M a dict with the cells'
    directions (C, 3) float32, radiance x omega (C, 3) float32, spread rho (C,) and parent cell
    at m + 1 (C,). Level 0 is the lights themselves, unchanged."""
    index = np.asarray(index, np.int64)
    f, y, x = index // (w * h), (index // w) % h, index % w
    d64 = ldir.astype(np.float64)
    d64 /= np.linalg.norm(d64, axis=1, keepdims=True)
    wl = np.maximum(lrad.astype(np.float64) @ luma, 1e-30)  # luminance weights (> 0 above the threshold)
    levels, prev = [], None
    top = int(np.ceil(np.log2(max(h, w, 1))))
    for m in range(top + 1):
        key = (f * (h + 1) + (y >> m)) * (w + 1) + (x >> m)
        cells, cid = np.unique(key, return_inverse=True)
        if m == 0:
            cdir, crad, rho = ldir.astype(np.float32), lrad.astype(np.float32), np.zeros(len(cells))
        else:
            s = np.zeros((len(cells), 3))
            np.add.at(s, cid, d64 * wl[:, None])
            s /= np.linalg.norm(s, axis=1, keepdims=True)
            r = np.zeros((len(cells), 3))
            np.add.at(r, cid, lrad.astype(np.float64))
            ang = np.arccos(np.clip(np.sum(d64 * s[cid], axis=1), -1.0, 1.0))
            rho = np.zeros(len(cells))
            np.maximum.at(rho, cid, ang)
            cdir, crad = s.astype(np.float32), r.astype(np.float32)
            # a cell of one light is that light, bit for bit (its float32 direction, not a rounding of it)
            one = np.bincount(cid, minlength=len(cells)) == 1
            member = np.zeros(len(cells), np.int64)
            member[cid] = np.arange(len(cid))
            cdir[one], crad[one] = ldir[member[one]], lrad[member[one]]
        lev = {"dir": cdir, "rad": crad, "rho": rho, "cid": cid, "dir64": (d64 if m == 0 else s)}
        if prev is not None:
            parent = np.zeros(len(prev["rho"]), np.int64)
            parent[prev["cid"]] = cid
            prev["parent"] = parent
        levels.append(lev)
        prev = lev
    prev["parent"] = np.zeros(len(prev["rho"]), np.int64)
    return levels


def light_cut(tree, layout, h, w, w_lobe, peaked, eps=None, shift=LIGHT_TILE_SHIFT):
    """The per-tile light lists of an output level (faces, h, w): (directions (E, 3) float32,
    radiance x omega (E, 3) float32, tile_first (T,), tile_count (T,), shift, tiles_w, tiles_h),
    tiles of 2^shift texels square, face-major. See LIGHT_CUT_EPS (eps None: that). The
    traversal: bake/products/specular/cut.py."""
    eps = LIGHT_CUT_EPS if eps is None else eps
    faces = layouts.get(layout).faces
    tw, th = -(-w >> shift) if w > (1 << shift) else 1, -(-h >> shift) if h > (1 << shift) else 1
    if tw == 1 and th == 1:
        shift = NO_TILES
    d = texel_directions(layout, h, w, np.arange(faces * h * w)).astype(np.float64).reshape(faces, h, w, 3)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    yy, xx = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    tile = (np.arange(faces)[:, None, None] * th + (np.minimum(yy >> min(shift, 20), th - 1))[None]) * tw \
        + np.minimum(xx >> min(shift, 20), tw - 1)[None]
    tile = tile.reshape(-1)
    nt = faces * th * tw
    # (bincount adds in the texels' order, as np.add.at did: the same sums, ~10x faster)
    c = np.stack([np.bincount(tile, weights=d.reshape(-1, 3)[:, k], minlength=nt) for k in range(3)], axis=1)
    cn = np.linalg.norm(c, axis=1, keepdims=True)
    # a tile whose texel directions sum to ~0 (the whole 2x2 octahedral map: its four texels sit
    # symmetrically on the equator) has no centre: any axis, and a radius of pi (every cell kept)
    whole = cn[:, 0] < 1e-6
    c = np.where(whole[:, None], np.array([0.0, 1.0, 0.0]), c / np.where(whole[:, None], 1.0, cn))
    # the tile's radius: its farthest texel centre plus a texel's diagonal in angle, at most
    # 2 sqrt(2) / w (a cube face spans 2 in its plane and at least 2 / w per texel in angle at its
    # centre; an octahedral texel is no wider): conservative, so no member is cut too coarsely
    half = 2.0 * np.sqrt(2.0) / min(h, w)
    tr = np.zeros(nt)
    dd, ct = d.reshape(-1, 3), c[tile]
    np.maximum.at(tr, tile, np.arccos(np.clip(dd[:, 0] * ct[:, 0] + dd[:, 1] * ct[:, 1] + dd[:, 2] * ct[:, 2], -1.0, 1.0)))
    tr += half
    tr[whole] = np.pi
    et, ee = cut_entries(tree, c, tr, w_lobe, peaked, eps)
    alld = np.concatenate([lev["dir"] for lev in tree])
    allr = np.concatenate([lev["rad"] for lev in tree])
    count = np.bincount(et, minlength=nt)
    first = np.concatenate([[0], np.cumsum(count)[:-1]])
    return alld[ee], allr[ee], first.astype(np.int32), count.astype(np.int32), shift, tw, th


# ---------------------------------------------------------------------------- the product
@dataclass
class SpecularChain:
    """A prefiltered chain, largest level first, with what a writer needs to label it."""

    layout: str
    lobe: str
    mapping: str
    quality: str
    levels: list  # [EnvMap], largest first
    roughness: list  # perceptual roughness per level
    alpha: list  # lobe width per level (alpha = roughness^2; 0 for the mirror)
    samples: list  # samples per texel per level: 0 = mirror copy, -1 = exact convolution
    source_size: int  # face width of the working source the levels were filtered from
    # estimated relative RMSE per level (noise and blur bias in quadrature, e = sqrt(e_noise^2 +
    # e_blur^2); 0 for a mirror copy and the exact convolution),
    # None when unknown (a chain read back from a file or cache entry without it)
    error: list = None
    max_error: float = None  # the --max-error target the counts were chosen for (None: the preset's)
    error_parts: list = None  # per sampled level {"noise", "blur"} (the replica and probe terms), else None
    # --regions face: {level: samples per texel of each region (regions.py)} for the split levels
    region_samples: dict = None
    seconds: dict = field(default_factory=dict)

    def arrays(self):
        """Levels as (faces, h, w, 3) float32 arrays, largest first."""
        return [lev.data for lev in self.levels]

    def meta(self):
        return {
            "layout": self.layout,
            "lobe": self.lobe,
            "mapping": self.mapping,
            "quality": self.quality,
            "sizes": [lev.width for lev in self.levels],
            "roughness": self.roughness,
            "alpha": self.alpha,
            "samples": self.samples,
            "source_size": self.source_size,
            "error": self.error,
            "error_parts": self.error_parts,
            "max_error": self.max_error,
            # only when a level was split: a chain with one count per level keeps its metadata
            **({"region_samples": {str(k): v for k, v in self.region_samples.items()}} if self.region_samples else {}),
        }


def level_sizes(size, layout, min_size=1):
    """Face widths of the chain: size, size/2, ... down to min_size (GPU mip sizes, floor)."""
    if size < 1:
        raise ConfigError("--size", f"size {size} is too small (expected at least 1)")
    if min_size < 1 or min_size > size:
        raise ConfigError("--min-size", f"min size {min_size} must be between 1 and the size {size}")
    sizes = []
    s = size
    while s >= min_size:
        if layout == "octahedral" and s % 2:
            if not sizes:
                raise ConfigError("--size", f"octahedral maps need an even size, got {size}")
            break  # an octahedral level must be even: the chain ends at the last even size
        sizes.append(s)
        if s == 1:
            break
        s //= 2
    return sizes


def working_size(env, layout, size):
    """Face width of the working source: the input's own detail, between 1x and 2x the size."""
    texels = env.faces * env.height * env.width
    faces = layouts.get(layout).faces
    native = np.sqrt(texels / faces)
    scale = 2 if native >= 1.5 * size else 1
    scale = min(scale, MAX_SOURCE_SCALE)
    return size * scale


def prefilter(
    env: EnvMap,
    size: int,
    layout: str = "cube",
    lobe: str = "ggx",
    quality: str = "production",
    samples: int = None,
    min_size: int = 1,
    mapping: str = "linear",
    sampler: str = None,
    lod_bias: float = LOD_BIAS,
    source_size: int = None,
    lights: bool = True,
    roughness: list = None,
    threads: int = None,
    taps: str = None,
    max_error: float = None,
    regions: str = "level",
) -> SpecularChain:
    """The prefiltered chain of `env` in `layout` with face width `size`, largest level first."""
    from bake.gates import budget

    if layout in LAYOUTS:  # before any allocation (an unknown layout is refused below)
        budget.check_layout_size(layout, size, "--size", f"a {layout} specular chain of size {size}",
                                 per_texel=budget.PER_SPECULAR_TEXEL)
    wp = runtime.warp()
    from bake.resample.chain import build_chain
    from bake.kernels.prefilter import make_exact, make_filtered, region_table, uniform_regions
    from bake.products.specular import normaliser
    from bake.resample import resample

    if layout not in LAYOUTS:
        raise ConfigError("--layout", f"unknown layout {layout!r} (expected one of {', '.join(LAYOUTS)})")
    if lobe not in LOBES:
        raise ConfigError("--lobe", f"unknown lobe {lobe!r} (expected one of {', '.join(LOBES)})")
    if quality not in QUALITY:
        raise ConfigError("--quality", f"unknown quality {quality!r} (expected one of {', '.join(QUALITY)})")
    if regions not in REGION_MODES:
        raise ConfigError("--regions", f"unknown mode {regions!r} (expected one of {', '.join(REGION_MODES)})")
    if samples is not None and not 1 <= samples <= SAMPLES_MAX:
        raise ConfigError("--samples", f"{samples} samples (expected 1 .. {SAMPLES_MAX} per texel)")
    if max_error is not None and not (np.isfinite(max_error) and MAX_ERROR_MIN <= max_error <= MAX_ERROR_MAX):
        raise ConfigError("--max-error", f"{max_error} (expected a relative RMSE per level in [{MAX_ERROR_MIN}, "
                                         f"{MAX_ERROR_MAX}], e.g. 0.01)")
    exact = samples is None and quality == "reference"
    sizes = level_sizes(size, layout, min_size)
    rough = level_roughness(len(sizes), mapping)
    if roughness is not None:  # explicit roughness per level (tests, custom chains)
        if len(roughness) > len(sizes) or min(roughness) < 0 or max(roughness) > 1:
            raise ConfigError("roughness", f"{len(roughness)} values in [0, 1] expected for at most {len(sizes)} levels")
        sizes, rough = sizes[: len(roughness)], [float(r) for r in roughness]
    t0 = time.perf_counter()

    ws = source_size or working_size(env, layout, size)
    if layout == "octahedral" and ws % 2:
        raise ConfigError("--size", f"octahedral maps need an even size, got {ws}")
    if env.layout == layout and env.width == ws and env.height == layouts.get(layout).face_shape(ws)[0]:
        src = env
    else:
        src = resample(env, layout, ws)
    t1 = time.perf_counter()
    lay = layouts.get(layout)
    texel_mean = 4.0 * np.pi / (lay.faces * src.width * src.height)
    exact_args = []

    def ex_args():
        """The exact kernel's source arrays (float64 directions, solid angles, radiance x omega)."""
        if not exact_args:
            dirs = _directions64(layout, src.height, src.width)
            omega = src.solid_angles().reshape(-1)
            rad = src.data.reshape(-1, 3).astype(np.float64) * omega[:, None]
            exact_args.extend([wp.array(dirs, dtype=wp.vec3d, device="cpu"), wp.array(omega, dtype=wp.float64, device="cpu"),
                               wp.array(rad, dtype=wp.vec3d, device="cpu"), int(omega.size)])
        return exact_args

    base = samples if samples is not None else QUALITY[quality]
    alphas, counts, plan = [], [], []  # plan[lev]: None (mirror), "exact", or (alpha, use_lights, 1 / int W)
    for lev, (s, r) in enumerate(zip(sizes, rough)):
        alpha = roughness_to_alpha(r)
        if lobe == "charlie":
            alpha = max(alpha, CHARLIE_ALPHA_MIN)
        mirror = lobe == "ggx" and r == 0.0
        alphas.append(0.0 if mirror else alpha)
        if mirror:
            counts.append(0)
            plan.append(None)
        elif exact:
            counts.append(-1)
            plan.append("exact")
        else:
            counts.append(level_samples(base, r, lobe))
            norm, peak = lobe_norm(lobe, alpha)
            plan.append((alpha, lights and norm / peak >= LIGHT_MIN_TEXELS * texel_mean, 1.0 / norm,
                         max_error is not None and norm / peak < SPOT_LOBE_TEXELS * texel_mean))
    t2 = time.perf_counter()

    dummy_index = wp.zeros(1, dtype=int, device="cpu")  # the kernels' texel table when they run a whole level

    # Chains: of the clamped residual for the levels that take the bright texels as lights, of
    # the whole source for the others (and for a mirror smaller than the working source).
    chains = {}

    def chain_for(with_lights):
        if with_lights not in chains:
            if with_lights:
                res, ldir, lrad, lidx = split_lights(src, max_lights=LIGHTS_CAP, with_index=True)
                ch = build_chain(res)
                chains[True] = (ch, *level_face_table(ch), (ldir, lrad, lidx))
            else:
                ch = build_chain(src)
                chains[False] = (ch, *level_face_table(ch), None)
        return chains[with_lights]

    trees, flat_lights = [], []

    def lights_for(lev, lights_src):
        """The level's light arrays for make_filtered: every light for every texel when there
        are at most MAX_LIGHTS (the flat list), else the level's light cut (light_cut)."""
        h, w = lay.face_shape(sizes[lev])
        if lights_src is None or len(lights_src[0]) == 0:
            z = wp.zeros(1, dtype=wp.vec3, device="cpu")
            zi = wp.zeros(lay.faces, dtype=int, device="cpu")
            return (z, z, zi, zi, NO_TILES, 1, 1), 0, None
        ldir, lrad, lidx = lights_src
        diff = None  # every light at every texel: no cut, no cut error
        if len(ldir) <= MAX_LIGHTS:
            cut = (ldir, lrad, np.zeros(lay.faces, np.int32), np.full(lay.faces, len(ldir), np.int32), NO_TILES, 1, 1)
        else:
            if not trees:
                trees.append(light_tree(lidx, ldir, lrad, lay.faces, src.height, src.width, src.luma()))
            alpha = plan[lev][0]
            cut = light_cut(trees[0], layout, h, w, lobe_half_width(lobe, alpha), lobe != "charlie")
            if not flat_lights:
                flat_lights.append((wp.array(ldir, dtype=wp.vec3, device="cpu"), wp.array(lrad, dtype=wp.vec3, device="cpu"),
                                    wp.zeros(lay.faces, dtype=int, device="cpu"),
                                    wp.array(np.full(lay.faces, len(ldir), np.int32), dtype=int, device="cpu"), NO_TILES, 1, 1))
            diff = flat_lights[0]  # the cut-error pass reads every light (see run)
        d, r, first, count, shift, tw, th = cut
        args = (wp.array(d, dtype=wp.vec3, device="cpu"), wp.array(r, dtype=wp.vec3, device="cpu"),
                wp.array(first, dtype=int, device="cpu"), wp.array(count, dtype=int, device="cpu"), int(shift), int(tw), int(th))
        return args, int(np.ceil(np.mean(count))), diff

    cuts = {}  # level -> its light arguments (the same for every pass and re-run)
    normalisers, norms, source_grids = {}, {}, []  # level -> its normaliser term (normaliser.py), its e_norm

    def normaliser_for(lev, index, h, w):
        """The level's lights' normaliser term (normaliser.LevelNormaliser), on narrow GGX lobes with
        exact lights (the down probes' levels), else None; kept for the level's re-runs."""
        if lev not in normalisers:
            alpha, use_lights, inv_norm, _ = plan[lev]
            normalisers[lev] = None
            if normaliser.NORM_TERM and lobe == "ggx" and use_lights and cuts[lev][1] > 0 and narrow_lobe(lobe, alpha, texel_mean):
                if not source_grids:
                    source_grids.append(normaliser.SourceGrid(layout, src.height, src.width))
                normalisers[lev] = normaliser.LevelNormaliser(
                    source_grids[0], layout, h, w, index, alpha, 1.0 / inv_norm, lobe_half_width(lobe, alpha),
                    [a.numpy() if hasattr(a, "numpy") else a for a in cuts[lev][0]])
        return normalisers[lev]
    # --regions face under --max-error: the levels with a count per region (regions.py), and
    # after each run their per-region shares of the estimate
    split = {}
    if regions != "level" and max_error is not None:
        for lev, p in enumerate(plan):
            if isinstance(p, tuple):
                h, w = lay.face_shape(sizes[lev])
                n = lay.faces * h * w
                if use_regions(n, len(replica_texels(n)), region_grid(layout, h, w)):
                    split[lev] = True

    def run(levels_counts):
        """Filter the sampled levels {lev: S}, each with its replica pass: {lev: (radiance
        (faces, h, w, 3), e_noise)}. Every level and replica is one launch; they all run on one
        pool (runtime.launch_many), so the small, sample-heavy top levels overlap the large ones
        instead of idling a core after each."""
        tables, firsts, first, runs, tab_len = [], {}, 0, {}, {}
        for lev, n in levels_counts.items():
            # one count, or per-region counts (each region's run of the level's tables: regions.py)
            table, weight, runs[lev] = level_tables(
                lambda c, a=plan[lev][0]: sample_table(lobe, a, c, float(src.width * src.height), sampler, lod_bias), n)
            probe = table.copy()
            probe[:, 3] += BLUR_PROBE_LOD  # the blur probe's table: every sample's lod raised
            tables += [(table, weight), (probe, weight)]
            firsts[lev], tab_len[lev] = first, len(table)
            first += 2 * len(table)
        tab = wp.array(np.concatenate([t for t, _ in tables]), dtype=wp.vec4, device="cpu")
        # the down probes' table: the same samples at the same offsets, every lod BLUR_PROBE_DOWN lower
        down_tab = np.concatenate([t for t, _ in tables])
        down_tab[:, 3] -= BLUR_PROBE_DOWN
        down_tab = wp.array(down_tab, dtype=wp.vec4, device="cpu")
        wts = wp.array(np.concatenate([w for _, w in tables]), dtype=float, device="cpu")
        launches, got = [], {}
        for lev, count in levels_counts.items():
            alpha, use_lights, inv_norm, spot = plan[lev]
            h, w = lay.face_shape(sizes[lev])
            n = lay.faces * h * w
            index = replica_texels(n, whole=narrow_lobe(lobe, alpha, texel_mean))
            out = wp.zeros(n, dtype=wp.vec3, device="cpu")
            passes = replica_passes(n)
            reps = [wp.zeros(len(index), dtype=wp.vec3, device="cpu") for _ in range(passes)]
            blur = wp.zeros(len(index), dtype=wp.vec3, device="cpu")
            ch, lf_size, lf_start, lights_src = chain_for(use_lights)
            light_args, nl, diff = cuts[lev] if lev in cuts else cuts.setdefault(lev, lights_for(lev, lights_src))
            kernel = make_filtered(lobe, layout, taps or TAPS, per_texel_lod=alpha < PER_TEXEL_LOD_ALPHA)
            if runs[lev] is None:
                regs = uniform_regions(lay.faces, count)
            else:  # per-region counts: the launch's cost is their texel-weighted mean
                grid = region_grid(layout, h, w)
                regs = region_table(runs[lev], count, *grid[:3])
                count = int(np.ceil(np.sum(count * region_texels(h, w, lay.faces, grid)) / n))
            args = [ch, lf_size, lf_start, tab, wts, firsts[lev], regs, *light_args, float(alpha), float(inv_norm), w, h]
            launches.append((kernel, n, [*args, 0x5EED + lev, dummy_index, 0, out], count + nl))
            sub = wp.array(index, dtype=int, device="cpu")
            for j, rep in enumerate(reps):
                launches.append((kernel, len(index), [*args, REPLICA_SEED + lev + 64 * j, sub, 1, rep], count + nl))
            # the blur probe: the output's own seed and samples, each read BLUR_PROBE_LOD coarser
            args[5] = firsts[lev] + tab_len[lev]  # (samples' first index: past the level's tables)
            launches.append((kernel, len(index), [*args, 0x5EED + lev, sub, 1, blur], count + nl))
            # the down probes of a narrow lobe: the output's and the first replica's seed and
            # samples, each read BLUR_PROBE_DOWN finer (blur_bias)
            dargs = [*args]
            dargs[3], dargs[5] = down_tab, firsts[lev]
            down_seeds = (0x5EED + lev, REPLICA_SEED + lev) if narrow_lobe(lobe, alpha, texel_mean) else ()
            downs = [wp.zeros(len(index), dtype=wp.vec3, device="cpu") for _ in down_seeds]
            for seed, dn in zip(down_seeds, downs):
                launches.append((kernel, len(index), [*dargs, seed, sub, 1, dn], count + nl))
            spot_out = spot_index = None
            if spot:  # the exact convolution at a few texels of the replica subset (see SPOT_TEXELS)
                # every k-th texel of the R1 subset (a whole-level subset's spot texels are the R1
                # subset's: a stride over a whole level would fall on a few columns of each face)
                base = np.searchsorted(index, replica_texels(n))
                spot_index = base[np.arange(0, len(base), max(1, len(base) // SPOT_TEXELS))[:SPOT_TEXELS]]
                spot_out = wp.zeros(len(spot_index), dtype=wp.vec3, device="cpu")
                launches.append((make_exact(lobe, layout), len(spot_index),
                                 [*ex_args(), float(alpha), w, h, wp.array(index[spot_index], dtype=int, device="cpu"), 1,
                                  spot_out], ex_args()[-1]))
            flat = None
            if diff is not None:
                # the cut-error pass: the output's own seed and samples with every light at every
                # texel, so it differs from the output by the cut alone; at the level's first
                # CUT_ERROR_TEXELS texels of the R1 sequence (cut_error: its sampling error and
                # bound), or at the replica subset where the allocation splits the estimate by
                # region (region_parts reads it there)
                cidx = index if split.get(lev) or len(index) <= CUT_ERROR_TEXELS else replica_texels(n, CUT_ERROR_TEXELS)
                fargs = [*args[:7], *diff, *args[14:]]
                fargs[5] = firsts[lev]
                flat = (wp.zeros(len(cidx), dtype=wp.vec3, device="cpu"), cidx,
                        (kernel, [*fargs, 0x5EED + lev], count + int(diff[3].numpy()[0])))
                csub = sub if cidx is index else wp.array(cidx, dtype=int, device="cpu")
                launches.append((kernel, len(cidx), [*flat[2][1], csub, 1, flat[0]], flat[2][2]))
            got[lev] = (out, reps, blur, index, spot_out, spot_index, h, w, flat, downs)
        runtime.launch_many(launches, threads=threads)
        res = {}
        for lev, (out, reps, blur, index, spot_out, spot_index, h, w, diff, downs) in got.items():
            data = out.numpy().reshape(lay.faces, h, w, 3)
            omega = EnvMap(layout, data).solid_angles()
            rep = np.stack([r.numpy() for r in reps])
            probe = blur.numpy()
            down, rdown = (downs[0].numpy(), downs[1].numpy()[None]) if downs else (None, None)
            floor = 0.0 if spot_out is None else spot_floor(data, spot_out.numpy(), rep, probe, index, spot_index, omega,
                                                            down, rdown)
            noise = replica_noise(data, rep, index, omega)
            cut = None if diff is None else cut_error_pass(data, diff, index, omega, np.hypot(noise, floor), threads)
            res[lev] = (data, noise, blur_bias(data, probe, index, omega, rep, down, rdown), floor, spot_out is not None, cut)
            if normaliser_for(lev, index, h, w) is not None:  # (gated by the rest of the estimate: normaliser.py)
                norms[lev] = normalisers[lev].error(data, omega, level_error(*res[lev][1:4], cut or 0.0))
            if split.get(lev):  # the allocation's per-region shares of this run's estimate (regions.py)
                split[lev] = region_parts(data, rep, probe, index, omega, region_grid(layout, h, w), h, w,
                                          cut=None if diff is None else data.reshape(-1, 3)[index] - diff[0].numpy())
        return res

    out_levels, errors, parts, launches = [None] * len(sizes), [0.0] * len(sizes), [None] * len(sizes), []
    for lev, (s, p) in enumerate(zip(sizes, plan)):
        h, w = lay.face_shape(s)
        if p is None:  # the mirror: a copy (error 0) or a resampling of the working source
            if src.width == s:
                out_levels[lev] = EnvMap(layout, src.data.copy(), dict(env.meta))
            else:
                out_levels[lev] = resample(src, layout, s, chain=chain_for(False)[0])
        elif p == "exact":
            out = wp.zeros(lay.faces * h * w, dtype=wp.vec3, device="cpu")
            launches.append((make_exact(lobe, layout), out.shape[0], [*ex_args(), float(alphas[lev]), w, h, dummy_index, 0, out],
                             ex_args()[-1]))
            out_levels[lev] = (out, h, w)
    k0, c0 = time.perf_counter(), _cpu_seconds()
    if launches:
        runtime.launch_many(launches, threads=threads)
        for lev, x in enumerate(out_levels):
            if isinstance(x, tuple):
                out_levels[lev] = EnvMap(layout, x[0].numpy().reshape(lay.faces, x[1], x[2], 3), dict(env.meta))
    sampled = [lev for lev, p in enumerate(plan) if isinstance(p, tuple)]
    cap = max(S_MAX, base or 0)
    short = []  # (level, estimate) of the levels that miss max_error at the largest count
    # the bound the counts answer to: --max-error, else the preset's guard (QUALITY_BOUND)
    bound = max_error if max_error is not None else (QUALITY_BOUND.get(quality) if samples is None else None)
    done = {}
    if sampled:
        # With max_error: a pilot at 1/PILOT_FRACTION of the preset's count; as a guard, the
        # preset's count itself. With x = S_pilot / S the noise variance falls as x (independent
        # replicates: Owen 2013, "Monte Carlo theory, methods and examples", ch. 17) and the blur
        # bias as x (the footprint area ~ 1/S), so
        #     e(S)^2 = e_noise^2 x + b^2 x^2 = E^2  =>  x = 2 E^2 / (e_noise^2 + sqrt(e_noise^4 + 4 b^2 E^2)),
        #     b^2 = e_blur^2 + floor^2
        # (the root of the quadratic, written without cancellation). A level at or under E keeps
        # its run; the others are re-run from their own latest estimate, MAX_ERROR_RERUNS times
        # at most, never above the cap.
        todo = {lev: (max(S_MIN, counts[lev] // PILOT_FRACTION) if max_error is not None else counts[lev])
                for lev in sampled}
        for attempt in range(1 + (MAX_ERROR_RERUNS if bound is not None else 0)):
            res = run(todo)
            nxt = {}
            for lev, (data, noise, blur, floor, spot, cut) in res.items():
                n = todo[lev]
                done[lev] = (n, data, noise, blur, floor, spot, cut)
                e = level_error(noise, blur, floor, cut or 0.0, norms.get(lev, 0.0))
                # (a non-finite estimate -- NaN radiance -- buys no samples: the writer refuses it)
                if bound is None or not np.isfinite(e) or e <= bound or np.min(n) >= cap or attempt == MAX_ERROR_RERUNS:
                    continue
                # The floor goes with the blur here (falling as x): what a pilot's spot check shows
                # beyond its two terms is mostly blur the probe underestimates at coarse lods
                # (kloofendal, r 0.2, 18 samples: floor 1.24 %, 0.06 % at 8192); a true floor is
                # measured again at the next count, and a level still short at the cap is warned of.
                # (the light cut's error does not fall with S: counted with them, it asks for more
                # samples than needed, never fewer; at eps 1/16 it is < 0.1 % on the bench panoramas)
                b2 = blur * blur + fixed_floor(floor, cut or 0.0, norms.get(lev, 0.0)) ** 2
                e2 = bound * bound
                x = 2.0 * e2 / (noise * noise + np.sqrt(noise ** 4 + 4.0 * b2 * e2))
                need = int(np.ceil(n / x * MAX_ERROR_MARGIN)) if np.ndim(n) == 0 else 0
                nxt[lev] = int(min(max(need, n + 1), cap)) if np.ndim(n) == 0 else None
                if split.get(lev) is not None and split[lev] is not True:
                    # a count per region (regions.py allocate): the same model region by region
                    h, w = lay.face_shape(sizes[lev])
                    grid = region_grid(layout, h, w)
                    sh = split[lev]
                    # (the floor with the blur's shares, the cut with its own: regions.region_parts)
                    top = max(floor, cut or 0.0)
                    rest = (sh["cut"] if sh["cut"] is not None and (cut or 0.0) > floor else sh["blur"]) * top * top
                    nxt[lev] = allocate(np.broadcast_to(n, (grid[3],)), sh["noise"] * noise * noise,
                                        sh["blur"] * blur * blur + rest,
                                        region_texels(h, w, lay.faces, grid), bound, S_MIN, cap, MAX_ERROR_MARGIN)
            if not nxt:
                break
            todo = nxt
    region_counts = {}
    for lev, (n, data, noise, blur, floor, spot, cut) in (done.items() if sampled else ()):
        if np.ndim(n):  # per-region counts: the level's samples per texel is their texel-weighted mean
            h, w = lay.face_shape(sizes[lev])
            t = region_texels(h, w, lay.faces, region_grid(layout, h, w))
            region_counts[lev] = [int(c) for c in n]
            n = int(round(float(np.sum(t * n) / np.sum(t))))
        counts[lev] = n
        out_levels[lev] = EnvMap(layout, data, dict(env.meta))
        errors[lev] = round(level_error(noise, blur, floor, cut or 0.0, norms.get(lev, 0.0)), 6)  # as recorded
        parts[lev] = {"noise": round(noise, 6), "blur": round(blur, 6)}
        if normalisers.get(lev) is not None:  # (0 where the gate left it out)
            parts[lev]["norm"] = round(norms[lev], 6)
        if cut is not None:
            parts[lev]["cut"] = round(cut, 6)
        if spot:
            parts[lev]["floor"] = round(floor, 6)
        if bound is not None and errors[lev] > bound:
            short.append((lev, n, errors[lev]))
    kernel_s, kernel_cpu = time.perf_counter() - k0, _cpu_seconds() - c0
    what = "--max-error" if max_error is not None else f"the {quality} preset's bound"
    for lev, n, e in short:
        log.warning("specular: level %d (roughness %.4g) misses %s %.3g %%: estimated relative RMSE %.3g %% at "
                    "%d samples per texel (at most %d allowed)", lev, rough[lev], what, 100 * bound, 100 * e, n, cap)
    t4 = time.perf_counter()
    return SpecularChain(
        layout=layout,
        lobe=lobe,
        mapping=mapping,
        quality="custom" if samples is not None else quality,
        levels=out_levels,
        roughness=rough,
        alpha=alphas,
        samples=counts,
        source_size=ws,
        error=[float(e) for e in errors],
        error_parts=parts,
        region_samples=region_counts or None,
        max_error=max_error,
        seconds={
            "source": round(t1 - t0, 4),
            "tables": round(t2 - t1, 4),
            "kernel": round(kernel_s, 4),
            "kernel_cpu": round(kernel_cpu, 4),  # CPU seconds of all threads: robust to a shared machine
            "levels": round(t4 - t2, 4),
        },
    )


def _cpu_seconds():
    """User + system CPU seconds of this process (all threads)."""
    try:
        import resource
    except ImportError:  # not Unix
        return time.process_time()
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def level_face_table(ch):
    """The chain addressing of kernels/prefilter.py: per (level, face) of a Chain, (w, h, row)
    as floats and the flat index of its texel (0, 0) past the pad."""
    wp = runtime.warp()
    w = ch.width.numpy().astype(np.int64)
    h = ch.height.numpy().astype(np.int64)
    off = ch.offset.numpy().astype(np.int64)
    p = ch.pad
    row = w + 2 * p
    face = np.arange(ch.faces)
    start = off[:, None] + (face[None, :] * (h[:, None] + 2 * p) + p) * row[:, None] + p
    size = np.stack([w, h, row], axis=-1).astype(np.float32)
    size = np.repeat(size, ch.faces, axis=0)
    return (wp.array(size, dtype=wp.vec3, device="cpu"),
            wp.array(start.reshape(-1).astype(np.int32), dtype=wp.int32, device="cpu"))


def texel_directions(layout, h, w, index):
    """Texel-centre directions (K, 3) float32 of the flat texel indices `index` of a layout."""
    from bake.resample import directions

    return directions(layout, h, w, index)


def _directions64(layout, h, w):
    faces = layouts.get(layout).faces
    d = texel_directions(layout, h, w, np.arange(faces * h * w)).astype(np.float64)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def relative_rmse(test, ref, omega):
    """Solid-angle-weighted relative RMSE sqrt(sum w |t - r|^2 / sum w |r|^2) over texels and RGB."""
    t = np.asarray(test, dtype=np.float64)
    r = np.asarray(ref, dtype=np.float64)
    w = np.asarray(omega, dtype=np.float64)[..., None]
    return float(np.sqrt(np.sum(w * (t - r) ** 2) / np.sum(w * r * r)))
