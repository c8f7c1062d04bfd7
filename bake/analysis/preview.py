"""`bake preview`: a grid of spheres lit through the split-sum path, beside a brute-force rendering.

What is rendered
    Columns: perceptual roughness r = c / (columns - 1), c = 0 .. columns - 1 (alpha = r^2,
    bake.brdf.roughness_to_alpha). Rows: a metal (f0 = METAL_F0, gold, no diffuse) and a
    dielectric (f0 = 0.04, Lambert albedo DIELECTRIC_ALBEDO). f90 = 1 everywhere.

Camera (bake's world: right-handed, +Y up, forward -Z)
    Orthographic, looking down -Z: every pixel sees along -Z, so the view vector (towards the
    eye) is v = +Z everywhere. Image x grows along +X, image rows grow along -Y (row 0 on top).
    A sphere pixel at (x, y) in the unit disk has the normal n = (x, y, sqrt(1 - x^2 - y^2)):
    the centre reflects the environment behind the camera (+Z), the rim grazes (n.v -> 0)
    and reflects towards -Z.

Split-sum rendering (what an engine does with bake's products; Karis 2013, "Real Shading in
Unreal Engine 4", eq. 4-5)
    spec    = L_pre(R, lod) * (f0 A(n.v, r) + f90 B(n.v, r))    R = 2 (n.v) n - v
              L_pre: the GGX chain of bake.products.specular.prefilter, read bilinearly in each
              level and linearly between levels at lod = roughness_lod(r, levels, mapping);
              (A, B): the DFG table of bake.products.dfg (single), read bilinearly at texel
              centres with clamp-to-edge, the way a shader samples it.
    diffuse = albedo * E(n) / pi, E = the SH irradiance (sh3 with the automatic non-negative
              window by default, bake.products.irradiance) or the exact irradiance (`exact`).

Brute-force rendering (the same spheres, the full BRDF, the actual v: no n = v = R)
    I = int L(l) [f0-Schlick GGX(v, l) + albedo / pi] (n.l) dl
    GGX: D (Walter et al. 2007) x height-correlated Smith G2 (Heitz 2014, "Understanding the
    Masking-Shadowing Function", eq. 99) / (4 n.v n.l), Schlick Fresnel F = f0 + (1 - f0)(1 - v.h)^5.
    Estimated per pixel by kernels/preview.py (warp; float64 twin tests/reference/preview_ref.py)
    with `samples` quasi-random samples per lobe:
      specular  h ~ the visible normals of v (Heitz 2018, "Sampling the GGX Distribution of
                Visible Normals"), l = reflect(-v, h); pdf(l) = G1(v) D(h) / (4 n.v)
                -> weight f (n.l) / pdf = F(v.h) G2(v, l) / G1(v)   (<= 1: no fireflies from f)
      diffuse   l ~ cos / pi (Malley) -> weight albedo
    two independent Cranley-Patterson rotations of a Hammersley set, half the samples each,
    per pixel (hashed from the pixel index, so the result is deterministic). The environment is
    read bilinearly from level 0 of its own chain (at its own resolution). The bright texels (a sun) are
    split off first with the prefilter's own rule (bake.products.specular.split_lights) and
    added exactly as point lights through the full BRDF, for the lobes that cover at least
    LIGHT_MIN_TEXELS (4) source texels (the prefilter's rule; at the default 8 columns every r > 0
    does); narrower lobes sample the unsplit source. r = 0 is the exact mirror,
    F(n.v) L(R), one lookup.
    The brute force's own error is estimated from the two halves: |a - b| / 2 per pixel is the
    standard error of their mean, reported per sphere in the same measure as the comparison
    (`brute_noise`).

Error per sphere
    err = sum over the sphere's pixels and RGB of |split - brute| / sum of |brute|
    (a relative mean absolute error; background pixels excluded), and the same per band of n.v.

References
    Karis 2013, "Real Shading in Unreal Engine 4" (split sum).
    Heitz 2018, "Sampling the GGX Distribution of Visible Normals", JCGT 7(4).
    Heitz 2014, "Understanding the Masking-Shadowing Function in Microfacet-Based BRDFs".
    Cranley & Patterson 1976, "Randomization of number theoretic methods for multiple integration".
"""

import time

import numpy as np

from bake import runtime
from bake.brdf import roughness_to_alpha
from bake.envmap import EnvMap
from bake.errors import ConfigError
from bake.analysis.lut import read_bilinear as sample_dfg  # texel centres, clamp-to-edge: (table, n.v, roughness)
from bake.brdf import hammersley

DEFAULT_SIZE = 128  # sphere cell side in pixels (`bake preview`'s default)
DEFAULT_COLUMNS = 8
SUPERSAMPLE = 2  # `bake preview`'s normals per pixel side (2 x 2; the brute force's samples spread over them)
# render()'s own defaults stay one centred normal per pixel on 48 px cells: its callers (the report,
# the tests' quadratures at pixel-centre normals) pass what they measure
RENDER_SIZE = 48
MIN_SUB_SAMPLES = 16  # brute-force samples per sub-normal at least (8 per half)
SPEC_SIZE = 128  # face width of the prefiltered chain (8 levels, 128 .. 1)
SPEC_QUALITY = "production"
DFG_SIZE = 64
SAMPLES = 256  # brute-force samples per pixel and lobe (two halves of SAMPLES / 2)
IRRADIANCE = ("sh3", "exact")
# Gold, linear Rec. 709 (Filament's material guide, "metal" table: 1.000, 0.766, 0.336).
METAL_F0 = (1.0, 0.766, 0.336)
DIELECTRIC_F0 = 0.04
DIELECTRIC_ALBEDO = (0.50, 0.18, 0.12)  # a brick-red plastic: shows the white specular on top
SPHERE_FILL = 0.9  # sphere radius / half the cell side (a small gap between spheres)
NOV_BANDS = (0.0, 0.25, 0.5, 1.0)  # the n.v bands of `errors_by_nov`
MIDDLE_GREY = 0.18  # the automatic exposure maps the mean sphere luminance here
SUN_MODES = ("keep", "extract")  # --sun: the environment as it is, or its sun as an analytic light
# How the split-sum side shades an extracted sun: GGX by the representative point with Karis's
# normalisation (bake.analysis.arealights.sphere_representative_point, a distant sphere of angular
# radius sigma: r / d = sin sigma), Schlick's Fresnel at the representative point's half vector;
# Lambert by the exact horizon-clipped disk irradiance (bake.ingest.sun.disk_irradiance, Snyder 1996);
# r = 0 is the mirror: F(n.v) L where R falls inside the disk.
SUN_SHADINGS = ("representative_point",)
# how the split sum reads the chain: plain = L_pre(R, lod(r)) (read_chain); fitted = the fitted
# lookup of bake.products.lookup (its default table, fitted once and cached: `bake lookup`)
LOOKUPS = ("plain", "fitted")


# ---------------------------------------------------------------------------- geometry
def sphere_grid(size, columns, rows=2):
    """Normals (H, W, 3) float64, mask (H, W) bool, column and row index (H, W) of every pixel.

    Orthographic camera looking down -Z (v = +Z), image x along +X, rows along -Y."""
    if size < 4:
        raise ConfigError("--size", f"{size} pixels per sphere (expected at least 4)")
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0  # cell coordinates in [-1, 1]
    x = np.tile(c / SPHERE_FILL, columns)
    y = np.tile(-c / SPHERE_FILL, rows)  # row 0 is the top: +Y
    X, Y = np.meshgrid(x, y)
    r2 = X * X + Y * Y
    mask = r2 < 1.0
    Z = np.sqrt(np.maximum(1.0 - r2, 0.0))
    n = np.stack([X, Y, Z], axis=-1)
    n[~mask] = (0.0, 0.0, 1.0)
    col = np.repeat(np.arange(columns), size)[None, :].repeat(rows * size, 0)
    row = np.repeat(np.arange(rows), size)[:, None].repeat(columns * size, 1)
    return n, mask, col, row


def sphere_subgrid(size, columns, rows=2, supersample=SUPERSAMPLE):
    """Sub-pixel normals of the sphere grid: normals (H, W, K, 3), valid (H, W, K) (inside the
    sphere), with K = supersample^2 points on a regular sub-grid of each pixel, plus sphere_grid's
    mask (pixel centre inside), column and row. Every masked pixel has a valid sub-normal (the one
    towards the sphere's centre is nearer to it than the pixel's centre)."""
    n0, mask, col, row = sphere_grid(size, columns, rows)
    k = int(supersample)
    o = ((np.arange(k) + 0.5) / k - 0.5) * (2.0 / size / SPHERE_FILL)  # sub-pixel offsets, sphere units
    ox, oy = np.meshgrid(o, -o, indexing="xy")
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    X = np.tile(c / SPHERE_FILL, columns)[None, :].repeat(rows * size, 0)
    Y = np.tile(-c / SPHERE_FILL, rows)[:, None].repeat(columns * size, 1)
    SX = X[..., None] + ox.ravel()
    SY = Y[..., None] + oy.ravel()
    r2 = SX * SX + SY * SY
    valid = (r2 < 1.0) & mask[..., None]
    n = np.stack([SX, SY, np.sqrt(np.maximum(1.0 - r2, 0.0))], axis=-1)
    n[~valid] = (0.0, 0.0, 1.0)
    return n, valid, mask, col, row


def reflect_view(n):
    """R = 2 (n.v) n - v for v = +Z."""
    r = 2.0 * n[..., 2:3] * n
    r[..., 2] -= 1.0
    return r


# ---------------------------------------------------------------------------- sample points
def pixel_shifts(index, stream):
    """(P, 2) uniform [0, 1) offsets per pixel from an integer hash (splitmix64) of (pixel,
    stream): a Cranley-Patterson rotation per pixel, deterministic."""
    x = (np.asarray(index, np.uint64) * np.uint64(0x9E3779B97F4A7C15)) ^ np.uint64(0xD1B54A32D192ED03 * (stream + 1) & 0xFFFFFFFFFFFFFFFF)
    out = []
    for salt in (0xBF58476D1CE4E5B9, 0x94D049BB133111EB):
        z = x ^ np.uint64(salt)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
        out.append((z >> np.uint64(11)).astype(np.float64) / float(1 << 53))
    return np.stack(out, axis=-1)


def brute_force(env: EnvMap, normals, roughness, f0, albedo, samples=SAMPLES, pixel_ids=None, lights=None,
                chains=None, threads=None):
    """Brute-force radiance (P, 3) float64 towards v = +Z of P pixels with `normals` (P, 3),
    per-pixel roughness, f0 (3,) and albedo (3,) (zeros: no diffuse), by kernels/preview.py;
    also the per-pixel standard-error estimate (P, 3), |a - b| / 2 of the two half estimates.

    `lights`: (residual env, directions, radiance x solid angle) from split_lights (None: split
    here); `chains`: (full, residual) chains of env and the residual (None: built here)."""
    wp = runtime.warp()
    from bake.resample.chain import build_chain
    from bake.kernels.preview import make_brute
    from bake.products import specular

    n = np.asarray(normals, np.float64).reshape(-1, 3)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    P = n.shape[0]
    alpha = np.asarray(roughness_to_alpha(np.broadcast_to(np.asarray(roughness, np.float64), (P,))), np.float64).reshape(P)
    ids = np.arange(P) if pixel_ids is None else np.asarray(pixel_ids).reshape(P)
    residual, ldir, lrad = specular.split_lights(env) if lights is None else lights
    if chains is None:
        full = build_chain(env)
        chains = (full, build_chain(residual) if residual is not env else full)
    half = max(int(samples) // 2, 1)
    shifts = np.stack([pixel_shifts(ids, 0), pixel_shifts(ids, 1), pixel_shifts(ids, 2), pixel_shifts(ids, 3)], axis=1)
    shifts = shifts.reshape(P, 2, 4)  # [spec (x0 y0 x1 y1), diffuse (x0 y0 x1 y1)]

    def arr(a, t):
        return wp.array(np.ascontiguousarray(a, np.float32), dtype=t, device="cpu")

    nl = len(ldir)
    out0 = wp.zeros(P, dtype=wp.vec3, device="cpu")
    out1 = wp.zeros(P, dtype=wp.vec3, device="cpu")
    # The bright texels are lights for the lobes that cover at least LIGHT_MIN_TEXELS source
    # texels (the prefilter's own rule); narrower lobes sample the unsplit source.
    lit = np.zeros(P, np.int32)
    texel = 4.0 * np.pi / (env.faces * env.width * env.height)
    for a in np.unique(alpha[alpha > 0.0]):
        norm, peak = specular.lobe_norm("ggx", float(a))
        lit[alpha == a] = int(norm / peak >= specular.LIGHT_MIN_TEXELS * texel)
    inputs = [arr(n, wp.vec3), arr(alpha, float), wp.array(lit, dtype=wp.int32, device="cpu"), wp.vec3(*np.asarray(f0, np.float32).tolist()),
              wp.vec3(*np.asarray(albedo, np.float32).tolist()), chains[0], chains[1],
              arr(np.stack(hammersley(half), axis=-1), wp.vec2), arr(shifts.reshape(-1, 4), wp.vec4),
              arr(ldir if nl else np.zeros((1, 3)), wp.vec3), arr(lrad if nl else np.zeros((1, 3)), wp.vec3), int(nl),
              out0, out1]
    runtime.launch_split(make_brute(env.layout), P, inputs, threads=threads)
    a = out0.numpy().astype(np.float64)
    b = out1.numpy().astype(np.float64)
    return 0.5 * (a + b), 0.5 * np.abs(a - b)


# ---------------------------------------------------------------------------- split sum
def _lookup(env_or_chain, layout, dirs):
    from bake.resample import lookup

    return lookup(env_or_chain, layout, np.ascontiguousarray(dirs, np.float32), 0.0).astype(np.float64)


def read_chain(chain, R, roughness):
    """L_pre(R, lod): bilinear in each level, linear between the two levels around lod."""
    from bake.products.specular import roughness_lod

    L = len(chain.levels)
    lod = float(np.clip(roughness_lod(roughness, L, chain.mapping), 0.0, L - 1))
    l0 = int(np.floor(lod))
    l1 = min(l0 + 1, L - 1)
    t = lod - l0
    a = _lookup(chain.levels[l0], chain.layout, R)
    if t == 0.0 or l1 == l0:
        return a
    return a * (1.0 - t) + _lookup(chain.levels[l1], chain.layout, R) * t


def irradiance_at(env, normals, kind="sh3"):
    """E(n) (P, 3): SH3 with the automatic window, or the exact cosine convolution."""
    from bake.products import irradiance as irr

    if kind == "sh3":
        L = irr.sh_project(env, 3)
        _, w = irr.auto_window(L, 3)
        return irr.sh_basis(normals, 3) @ irr.sh_irradiance(L, 3, w)
    if kind == "exact":
        return irr.exact_irradiance(env, normals)
    raise ConfigError("--irradiance", f"unknown irradiance {kind!r} (expected one of {', '.join(IRRADIANCE)})")


# ---------------------------------------------------------------------------- the preview
def materials(metal_f0=METAL_F0, albedo=DIELECTRIC_ALBEDO):
    """The two rows: (name, f0 (3,), diffuse albedo (3,))."""
    return [("metal", np.asarray(metal_f0, np.float64), np.zeros(3)),
            ("dielectric", np.full(3, DIELECTRIC_F0), np.asarray(albedo, np.float64))]


def validate(size, columns, samples, spec_size, dfg_size, irradiance):
    if not 4 <= int(size) <= 1024:
        raise ConfigError("--size", f"{size} pixels per sphere (expected 4 .. 1024)")
    if not 2 <= int(columns) <= 32:
        raise ConfigError("--columns", f"{columns} columns (expected 2 .. 32)")
    if not 2 <= int(samples) <= 65536:
        raise ConfigError("--samples", f"{samples} samples (expected 2 .. 65536)")
    if not 4 <= int(spec_size) <= 1024 or int(spec_size) & (int(spec_size) - 1):
        raise ConfigError("--spec-size", f"{spec_size} (expected a power of two, 4 .. 1024)")
    if not 2 <= int(dfg_size) <= 1024:
        raise ConfigError("--dfg-size", f"{dfg_size} (expected 2 .. 1024)")
    if irradiance not in IRRADIANCE:
        raise ConfigError("--irradiance", f"unknown irradiance {irradiance!r} (expected one of {', '.join(IRRADIANCE)})")


def sphere_errors(split, brute, mask, col, row, columns, rows=2, nov=None, noise=None):
    """Per sphere (rows x columns): sum |split - brute| / sum |brute| over its pixels and RGB;
    with `nov`, the same per n.v band; with `noise`, sum noise / sum |brute|."""
    err = np.zeros((rows, columns))
    bands = np.zeros((rows, columns, len(NOV_BANDS) - 1))
    nz = np.zeros((rows, columns))
    d = np.abs(split - brute).sum(axis=-1)
    b = np.abs(brute).sum(axis=-1)
    for i in range(rows):
        for j in range(columns):
            m = mask & (row == i) & (col == j)
            den = max(b[m].sum(), 1e-300)
            err[i, j] = d[m].sum() / den
            if noise is not None:
                nz[i, j] = noise.sum(axis=-1)[m].sum() / den
            if nov is not None:
                for k in range(len(NOV_BANDS) - 1):
                    mb = m & (nov >= NOV_BANDS[k]) & (nov < NOV_BANDS[k + 1] if k < len(NOV_BANDS) - 2 else nov <= 1.0)
                    bands[i, j, k] = d[mb].sum() / max(b[mb].sum(), 1e-300) if mb.any() else 0.0
    return err, bands, nz


def specular_lookup(chain, R, n, nov, roughness, lookup="plain"):
    """What the shader reads from the prefiltered chain for reflection rays R (P, 3) of normals n
    (P, 3) at n.v `nov` (P,) and one roughness: `plain` = L_pre(R, lod(r)) (read_chain); `fitted` =
    bake.products.lookup.prefiltered with its cached default table (per (n.v, r) a direction bent
    from R towards n and a lod offset; docs/lookup.md)."""
    if lookup == "plain":
        return read_chain(chain, R, roughness)
    if lookup == "fitted" or str(lookup).startswith("fitted:"):
        from bake.products import lookup as fitted

        # "fitted:N": the default fit on an N x N grid (the report's small runs); the view is +Z (the
        # orthographic camera); the table bends R towards n and offsets the lod
        size = int(lookup.split(":")[1]) if ":" in lookup else fitted.DEFAULT_SIZE
        return fitted.prefiltered(chain, n, np.array([0.0, 0.0, 1.0]), roughness, fitted.cached_table(size))
    raise ConfigError("--lookup", f"unknown lookup {lookup!r} (expected one of {', '.join(LOOKUPS)})")


def _view_frames(n):
    """Per normal (P, 3) with v = +Z: the shading frame of bake.analysis.arealights (n = +z, v in
    the xz plane: x along v's tangential part; any tangent where n = v). Returns (x, y) (P, 3)."""
    from bake.brdf.sampling import orthonormal_basis

    v = np.array([0.0, 0.0, 1.0])
    t = v[None, :] - n[:, 2:3] * n
    tl = np.linalg.norm(t, axis=1, keepdims=True)
    fallback, _ = orthonormal_basis(n)
    x = np.where(tl > 1e-9, t / np.where(tl > 1e-9, tl, 1.0), fallback)
    return x, np.cross(n, x)


def shade_sun(light, n, roughness, f0, albedo, shading="representative_point"):
    """Split-sum side of an extracted sun (bake.ingest.sun) at normals n (P, 3), v = +Z, one
    roughness: (specular + diffuse) radiance (P, 3). See SUN_SHADINGS."""
    from bake.analysis.arealights import closest_on_sphere, mirror_dir, normalize, sphere_representative_point
    from bake.ingest.sun import disk_irradiance

    if shading not in SUN_SHADINGS:
        raise ConfigError("--sun-shading", f"unknown sun shading {shading!r} (expected one of {', '.join(SUN_SHADINGS)})")
    n = np.asarray(n, np.float64)
    P = n.shape[0]
    L = np.asarray(light["radiance"], np.float64)
    d = np.asarray(light["direction"], np.float64)
    sigma = float(light["angular_radius"])
    f0 = np.asarray(f0, np.float64)
    nov = np.clip(n[:, 2], 1e-6, 1.0)
    diffuse = np.asarray(albedo, np.float64) * disk_irradiance(light, n) / np.pi
    alpha = float(roughness_to_alpha(roughness))
    if alpha == 0.0:  # the mirror: the disk where R falls inside it
        R = reflect_view(n)
        inside = (R @ d >= np.cos(sigma)).astype(np.float64)
        F = f0 + (1.0 - f0) * (1.0 - nov[:, None]) ** 5
        return F * L * inside[:, None] + diffuse
    x, y = _view_frames(n)
    centre = np.stack([x @ d, y @ d, n @ d], axis=-1)  # the sun at distance 1, radius sin(sigma)
    sph = {"centre": centre, "radius": np.full(P, np.sin(sigma))}
    spec = sphere_representative_point(sph, nov, np.full(P, alpha))
    # Schlick at the representative point's half vector (the shortcut itself is for F = 1)
    l_rp = normalize(closest_on_sphere(centre, sph["radius"], mirror_dir(nov)))
    v = np.stack([np.sqrt(np.maximum(1.0 - nov * nov, 0.0)), np.zeros(P), nov], axis=-1)
    h = normalize(v + l_rp)
    voh = np.clip(np.sum(v * h, axis=-1), 0.0, 1.0)
    F = f0 + (1.0 - f0) * (1.0 - voh[:, None]) ** 5
    return spec[:, None] * F * L + diffuse


def shade_split(chain, dfg_table, n, roughness, E, f0, albedo, lights=(), lookup="plain",
                sun_shading="representative_point"):
    """Split-sum radiance (P, 3) at normals n (P, 3) (v = +Z) for one roughness and material:
    L_pre (f0 A + f90 B) + albedo E / pi (Karis 2013, eq. 5-8; f90 = 1), plus each analytic light
    of `lights` (bake.ingest.sun's) shaded by shade_sun."""
    nov = n[:, 2]
    pre = specular_lookup(chain, reflect_view(n), n, nov, roughness, lookup)
    ab = sample_dfg(dfg_table, nov, np.full(n.shape[0], roughness))
    out = pre * (np.asarray(f0) * ab[:, 0:1] + ab[:, 1:2]) + np.asarray(albedo) * E / np.pi
    for light in lights:
        out = out + shade_sun(light, n, roughness, f0, albedo, sun_shading)
    return out


def split_sum(chain, dfg_table, E, size, columns, metal_f0=METAL_F0, albedo=DIELECTRIC_ALBEDO, lights=(),
              lookup="plain"):
    """The split-sum image (H, W, 3) float64 of the grid (one normal per pixel, sphere_grid) from a
    GGX chain, a single-kind DFG table (A, B) and the irradiance E (P, 3) at the grid's sphere
    pixels (mask order), plus analytic `lights` (shade_sun)."""
    n, mask, col, row = sphere_grid(size, columns)
    rough = np.arange(columns) / (columns - 1)
    mats = materials(metal_f0, albedo)
    split = np.zeros(mask.shape + (3,))
    Eimg = np.zeros(mask.shape + (3,))
    Eimg[mask] = E
    for j, r in enumerate(rough):
        for i, (_, f0, alb) in enumerate(mats):
            mi = mask & (col == j) & (row == i)
            split[mi] = shade_split(chain, dfg_table, n[mi], r, Eimg[mi], f0, alb, lights, lookup)
    return split


def render(env: EnvMap, size=RENDER_SIZE, columns=DEFAULT_COLUMNS, samples=SAMPLES, spec_size=SPEC_SIZE,
           spec_quality=SPEC_QUALITY, mapping="linear", dfg_size=DFG_SIZE, irradiance="sh3",
           metal_f0=METAL_F0, albedo=DIELECTRIC_ALBEDO, chain=None, dfg_table=None, supersample=1,
           sun="keep", sun_shading="representative_point", lookup="plain"):
    """Both renderings of the sphere grid of `env`, their per-sphere errors and the settings.

    Every pixel is the mean over supersample^2 sub-pixel normals (sphere_subgrid) in both
    renderings; the brute force spreads its `samples` per pixel over them (samples / K each).
    `sun`: "keep" (the split sum reads the whole environment) or "extract" (bake.ingest.sun: the
    split sum reads the residual's products and shades each extracted light by shade_sun); the
    brute force always renders the original environment, so the sun is the real disk there.
    `lookup`: how the split sum reads the chain (specular_lookup).

    Returns a dict: split, brute (H, W, 3) float64 linear radiance (0 outside the spheres),
    mask (H, W), noise (H, W, 3) (brute-force standard-error estimate), roughness (columns,),
    rows [names], errors (2, columns), errors_by_nov (2, columns, bands), brute_noise (2, columns),
    nov_bands, settings, seconds, products (the chain, the DFG table, E at the pixel centres
    (mask order; the residual's with `extract`), the extracted lights).
    `chain` / `dfg_table`: prebaked products to use instead of baking them here (with
    sun="extract", `chain` must be the residual's)."""
    from bake.products import dfg, specular

    validate(size, columns, samples, spec_size, dfg_size, irradiance)
    if sun not in SUN_MODES:
        raise ConfigError("--sun", f"unknown sun mode {sun!r} (expected one of {', '.join(SUN_MODES)})")
    if str(lookup).split(":")[0] not in LOOKUPS:
        raise ConfigError("--lookup", f"unknown lookup {lookup!r} (expected one of {', '.join(LOOKUPS)})")
    if sun_shading not in SUN_SHADINGS:
        raise ConfigError("--sun-shading", f"unknown sun shading {sun_shading!r} (expected one of {', '.join(SUN_SHADINGS)})")
    if not 1 <= int(supersample) <= 8:
        raise ConfigError("--supersample", f"{supersample} (expected 1 .. 8 normals per pixel side)")
    t0 = time.perf_counter()
    K = int(supersample) ** 2
    nsub, valid, mask, col, row = sphere_subgrid(size, columns, supersample=supersample)
    n = nsub.reshape(-1, 3)  # sub-normals, pixel-major
    rough = np.arange(columns) / (columns - 1)
    mats = materials(metal_f0, albedo)
    lights, extraction = [], None
    shaded_env = env
    if sun == "extract":
        from bake.ingest.sun import extract

        extraction = extract(env)
        lights = extraction.lights
        shaded_env = extraction.residual
    if chain is None:
        chain = specular.prefilter(shaded_env, spec_size, quality=spec_quality, mapping=mapping)
    if dfg_table is None:
        dfg_table, _ = dfg.build(size=dfg_size, kind="single")
    t1 = time.perf_counter()

    H, W = mask.shape
    vflat = valid.reshape(H * W, K)
    pix = np.repeat(np.arange(H * W), K)[vflat.ravel()]  # the pixel of every valid sub-normal
    sub = np.tile(np.arange(K), H * W)[vflat.ravel()]
    weight = 1.0 / vflat.sum(axis=1).clip(min=1)[pix]  # each pixel: the mean of its valid sub-normals
    ns = n[vflat.ravel()]
    colp, rowp = col.ravel()[pix], row.ravel()[pix]

    def to_image(values, squared=False):
        out = np.zeros((H * W, 3))
        w = weight[:, None] ** 2 if squared else weight[:, None]
        np.add.at(out, pix, values * w)
        return (np.sqrt(out) if squared else out).reshape(H, W, 3)

    E_sub = irradiance_at(shaded_env, ns, irradiance)
    split_sub = np.zeros((ns.shape[0], 3))
    for j, r in enumerate(rough):
        for i, (_, f0, alb) in enumerate(mats):
            m = (colp == j) & (rowp == i)
            split_sub[m] = shade_split(chain, dfg_table, ns[m], r, E_sub[m], f0, alb, lights, lookup, sun_shading)
    split = to_image(split_sub)
    t2 = time.perf_counter()

    from bake.resample.chain import build_chain
    from bake.products.specular import split_lights

    point_lights = split_lights(env)
    full = build_chain(env)
    chains = (full, build_chain(point_lights[0]) if point_lights[0] is not env else full)
    brute_sub = np.zeros((ns.shape[0], 3))
    noise_sub = np.zeros((ns.shape[0], 3))
    # samples / K per sub-normal, but never so few that each half is a 1-2 point Hammersley set
    per_sub = int(samples) if K == 1 else max(int(samples) // K, MIN_SUB_SAMPLES)
    for i, (_, f0, alb) in enumerate(mats):
        m = rowp == i
        out, nz = brute_force(env, ns[m], rough[colp[m]], f0, alb, per_sub, pixel_ids=pix[m] * K + sub[m],
                              lights=point_lights, chains=chains)
        brute_sub[m] = out
        noise_sub[m] = nz
    brute = to_image(brute_sub)
    noise = to_image(noise_sub ** 2, squared=True)  # independent sub-estimates: errors add in quadrature
    t3 = time.perf_counter()
    n0 = sphere_grid(size, columns)[0]
    err, bands, bnoise = sphere_errors(split, brute, mask, col, row, columns, nov=n0[..., 2], noise=noise)
    E = irradiance_at(shaded_env, n0[mask], irradiance)
    settings = {
        "size": int(size), "columns": int(columns), "samples": int(samples), "supersample": int(supersample),
        "samples_per_normal": int(per_sub),
        "spec_size": int(chain.levels[0].width), "spec_quality": chain.quality, "spec_levels": len(chain.levels),
        "mapping": chain.mapping, "dfg_size": int(dfg_table.shape[0]), "irradiance": irradiance,
        "metal_f0": [float(x) for x in mats[0][1]], "dielectric_f0": DIELECTRIC_F0,
        "albedo": [float(x) for x in mats[1][2]],
        "camera": "orthographic, looking down -Z (v = +Z), +Y up, image x = +X",
        "source": env.meta.get("source", ""),
        "sun": sun, "lookup": lookup,
    }
    if sun == "extract":
        settings["sun_shading"] = {
            "specular": f"{sun_shading}: bake.analysis.arealights.sphere_representative_point (Karis 2013), a "
                        "distant sphere of the light's angular radius, Schlick F at its half vector; r = 0: the mirror",
            "diffuse": "exact horizon-clipped disk irradiance (bake.ingest.sun.disk_irradiance, Snyder 1996)"}
        settings["lights"] = extraction.as_json(env.luma())["lights"]
        settings["lights_refused"] = [r["reason"] for r in extraction.refused]
    return {
        "split": split,
        "brute": brute,
        "noise": noise,
        "mask": mask,
        "roughness": rough,
        "rows": [name for name, _, _ in mats],
        "errors": err,
        "errors_by_nov": bands,
        "brute_noise": bnoise,
        "nov_bands": list(NOV_BANDS),
        "luma": env.luma(),  # the working space's luminance weights (auto_exposure)
        "settings": settings,
        "products": {"chain": chain, "dfg": dfg_table, "E": E, "lights": lights},
        "seconds": {"products": round(t1 - t0, 3), "split_sum": round(t2 - t1, 3), "brute_force": round(t3 - t2, 3)},
    }


# ---------------------------------------------------------------------------- output
def auto_exposure(result):
    """EV that maps the brute force's mean sphere luminance to MIDDLE_GREY."""
    lum = result["brute"][result["mask"]] @ result["luma"]
    mean = float(lum.mean()) if lum.size else 0.0
    return float(np.log2(MIDDLE_GREY / mean)) if mean > 0 else 0.0


def display(result, exposure=None):
    """(split, brute) tone-mapped display images in [0, 1] (sRGB-encoded): x 2^EV, clamp, sRGB
    (bake.writers.image.tonemap_preview). Background: 0.1 grey. Returns (split, brute, EV)."""
    from bake.writers.image import tonemap_preview

    ev = auto_exposure(result) if exposure is None else float(exposure)
    out = []
    for key in ("split", "brute"):
        img = tonemap_preview(result[key], ev)
        img[~result["mask"]] = 0.1
        out.append(img)
    return out[0], out[1], ev


def figure(result, exposure=None):
    """A matplotlib Figure: split sum (top), brute force (middle), |split - brute| / brute (bottom),
    labelled with roughness, material and the tone mapping."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    split, brute, ev = display(result, exposure)
    mask = result["mask"]
    st = result["settings"]
    H, W = mask.shape
    size, cols = st["size"], st["columns"]
    diff = np.abs(result["split"] - result["brute"]).sum(-1) / np.maximum(np.abs(result["brute"]).sum(-1), 1e-12)
    diff[~mask] = np.nan
    dpi = 100
    scale = max(1.0, 640.0 / W)  # panels at least 640 px wide (nearest-neighbour upscaling)
    pw, ph = W * scale / dpi, H * scale / dpi
    left, right, top, gap, bottom = 1.1, 0.9, 0.55, 0.45, 0.5
    fig = Figure(figsize=(pw + left + right, 3 * ph + 2 * gap + top + bottom), dpi=dpi)
    fw, fh = fig.get_size_inches()
    err = result["errors"]
    sun_note = ""
    if st.get("sun") == "extract":
        k = len(st.get("lights", []))
        sun_note = (f" + {k} extracted sun disk{'s' if k != 1 else ''}"
                    if k else ", sun extract: no source found")
    titles = [f"split sum: {st['spec_size']}-cube GGX chain ({st['spec_levels']} levels, {st['mapping']}), "
              f"DFG {st['dfg_size']}^2, {st['irradiance']} irradiance{sun_note}",
              f"brute force: full BRDF, actual view, {st['samples']} samples/pixel/lobe, "
              f"{st.get('supersample', 1)}x{st.get('supersample', 1)} normals/pixel",
              "|split - brute| / brute per pixel (0 .. 0.5)"]
    for k, img in enumerate((split, brute, diff)):
        y0 = bottom + (2 - k) * (ph + gap)
        ax = fig.add_axes([left / fw, y0 / fh, pw / fw, ph / fh])
        if k < 2:
            ax.imshow(img, interpolation="nearest")
        else:
            im = ax.imshow(img, interpolation="nearest", cmap="magma", vmin=0.0, vmax=0.5)
            cax = fig.add_axes([(left + pw + 0.1) / fw, y0 / fh, 0.15 / fw, ph / fh])
            fig.colorbar(im, cax=cax)
        ax.set_title(titles[k], fontsize=8, loc="left")
        ax.set_xticks((np.arange(cols) + 0.5) * size)
        if k == 2:
            ax.set_xticklabels([f"r={r:.2f}\n{err[0, j]:.3f}\n{err[1, j]:.3f}" for j, r in enumerate(result["roughness"])],
                               fontsize=6)
        else:
            ax.set_xticklabels([f"r={r:.2f}" for r in result["roughness"]], fontsize=6)
        ax.set_yticks((np.arange(len(result["rows"])) + 0.5) * size)
        ax.set_yticklabels(result["rows"], fontsize=7)
    fig.text(0.01, (bottom - 0.45) / fh, "error per sphere\n(metal, dielectric)", fontsize=6, va="bottom")
    fig.suptitle(f"{st['source']}   tone map: x 2^{ev:+.2f} EV, clamp, sRGB   orthographic camera down -Z, +Y up",
                 fontsize=8, y=1.0 - 0.12 / fh, va="top")
    return fig


def write(result, path, exposure=None):
    """Write the preview atomically: .png (labelled, tone mapped) or .exr (linear, split | brute)."""
    from pathlib import Path

    from bake.errors import FormatError
    from bake.fileio import atomic_path

    path = Path(path)
    ext = path.suffix.lower()
    if ext == ".png":
        fig = figure(result, exposure)
        with atomic_path(path) as tmp:
            fig.savefig(str(tmp), format="png", metadata={"Software": None})
    elif ext == ".exr":
        from bake.writers.image import write_image

        # write_image pins DateTime itself (same inputs, same bytes)
        write_image(path, np.concatenate([result["split"], result["brute"]], axis=1), dtype="float")
    else:
        raise FormatError(path, f"unknown extension {ext!r} (expected .png or .exr)")


def summary(result):
    """The JSON-able numbers of a render (no images)."""
    return {
        "roughness": [float(r) for r in result["roughness"]],
        "rows": result["rows"],
        "errors": result["errors"].tolist(),
        "errors_by_nov": result["errors_by_nov"].tolist(),
        "nov_bands": result["nov_bands"],
        "brute_noise": result["brute_noise"].tolist(),
        "error_metric": "sum |split - brute| / sum |brute| over each sphere's pixels and RGB",
        "settings": result["settings"],
        "seconds": result["seconds"],
    }
