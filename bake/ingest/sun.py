"""Sun extraction: the compact dominant sources of an environment as analytic lights + a residual.

What is found
    A *source* is a connected region of texels far above the sky around it that fits in a cap of
    MAX_RADIUS_DEG and holds at least MIN_FRACTION of the environment's luminous power. Usually one
    sun, possibly none, at most MAX_SOURCES. Luminance Y = the working space's luminance weights
    (bake.envmap.luma_weights) . RGB.

    1. Sky level B: the solid-angle-weighted median of Y over blocks of BLOCK x BLOCK texels (a
       robust level the sun cannot move; blocks keep it cheap at 4k).
    2. Candidates, brightest first: the brightest texel not yet visited with Y >= SEED_CONTRAST B.
    3. Its region: the texels connected to it (8-neighbours, across the lat-long seam and around
       each pole: every texel of the top row touches every other at the pole) with Y >= T, T from
       SEED_CONTRAST B doubling, then halving its gap to the peak (T_k = min(T_0 2^k, peak - (peak -
       T_0) / 2^k)), until the region fits the compact cap (centroid c, rho_max = the largest angle
       from c to a region texel centre, rho_max + margin <= MAX_RADIUS_DEG); never fitting:
       "larger than the compact limit". Then higher thresholds while the region keeps CORE_KEEP of
       that region's excess over the sky, sum (Y - B) Omega: the tightest core (a sun's faint wide
       glow stays in the residual).
    4. Contrast: the region's Omega-weighted mean Y over the median Y of the ring of texels between
       rho_hole and 2 rho_hole + margin from c must reach MIN_CONTRAST; else "soft" (a large glow
       whose brightest compact core is not far above what surrounds it).
    5. Hole = the texels within rho_hole = rho_max + margin of c (a cap: seam and poles need no
       special case). Fill: the harmonic function (Laplace's equation) that takes the surrounding
       sky's values, solved on a gnomonic grid tangent at c (nearly conformal for caps of a few
       degrees) with the ring as its Dirichlet boundary, read back bilinearly at the hole's texels,
       per channel no brighter than the original texel (so the light is never negative).
    6. The light is what the hole lost, p = (original - fill) Omega per texel and channel:
         power         P_c = sum p_c                                        (integral of L, W/m^2)
         direction     d = m_Y / |m_Y|,  m = sum p l   (the vector irradiance; l = texel direction)
         illuminance   E_c = m_c . d      (at normal incidence; equals sum_l max(n.l, 0) p_c for
                                           n = d while the hole is above n's horizon)
         radius        sigma: fitted (fit_radius) among radii around the moments below, the disk
                       whose irradiance best matches what it replaces (terminators included);
                       the moments: 1 - cos sigma = 2 <1 - l.d>_p  (a uniform cap of radius sigma has
                       <1 - cos> = (1 - cos sigma) / 2: the moment gives the disk of the same spread),
                       at least SIGMA_MIN (the disk of the map's spread: it matches the map's
                       irradiance at the terminator); source_radius: the same less the texels' own
                       spread (a_theta^2 + a_phi^2) / 24 (<angle^2> / 2 of a texel of sides
                       a_theta x a_phi), the source's own size for an engine that draws it
         radiance      L_c = E_c / (pi sin^2 sigma)   (a uniform disk: E = L pi sin^2 sigma)
         lux           683 lm/W x (luma . E) (the luminous efficacy of 555 nm light, with the working
                       space's luminance weights; meaningful when the map is in W/(sr m^2))
       Residual + light carry the original energy: the residual is the original outside the hole
       and the fill inside; the light's power is removed - fill; its irradiance at a normal n is
       the disk's (bake.products.ltc.cap_irradiance, horizon-clipped), which equals the removed
       minus fill irradiance exactly while the hole is above n's horizon (linearity of n.l), and
       to second order in the hole's size near it: checked (disk_miss) at 217 normals around and
       facing the light, a source whose disk misses by more than ENERGY_TOL of the total irradiance
       is refused as "not disk-like" (a softbox, an elongated window; also a disk drawn over only a
       few texels: on 0.7-degree texels a 2-degree disk's texel-centre irradiance differs from the
       disk's by 1 % at its terminator).

Layouts: the search runs on lat-long (texel solid angles and directions from bake.layouts.latlong's
convention); any other layout is resampled to a lat-long of the same texel density first
(bake.resample.resample), and the residual is that lat-long.

`sun_matters(materials, light)` is the planner's rule for `sun = "extract"` (its docstring).

References
    Debevec 2008 / Stumpfel et al. 2004, "Direct HDR capture of the sun and sky" (sun as a disk
        light, sky residual).
    Snyder 1996, "Area Light Sources for Real-Time Graphics" (horizon-clipped disk irradiance).
    Bertalmio et al. 2000, "Image Inpainting" / harmonic (Laplace) interpolation of a hole.
"""

import math

import numpy as np

from bake.envmap import EnvMap
from bake.errors import InputError

SUN_MODES = ("keep", "extract")  # a config source's `sun`: as it is, or the residual of extract()
SEED_CONTRAST = 50.0  # a texel this many times the sky level B can seed a source
MIN_CONTRAST = 20.0  # the region's mean / its ring's median: "far above the surroundings"
MAX_RADIUS_DEG = 5.0  # compact: the region and its margin fit a cap of this angular radius (0.024 sr)
MIN_FRACTION = 0.10  # a source holds at least this share of the environment's luminous power ("dominant")
MAX_SOURCES = 4  # lights extracted at most
MAX_CANDIDATES = 12  # candidates examined at most (extracted or refused)
ENERGY_TOL = 0.005  # a light's disk reproduces what it replaces within this share of the total irradiance
DENOM_BLOCKS = 64  # the disk check's denominator: the map by blocks, this many block rows
RADIUS_CANDIDATES = 13  # radii fit_radius tries (geometric steps)
MISS_FLOOR = 1e-2  # disk_miss's denominator at least this share of the irradiance facing the light
CORE_KEEP = 0.95  # the region: the tightest core above a threshold keeping this share of the excess
MAX_STEPS = 40  # thresholds tried per candidate (the gap to the peak halves 2^-40 at the last)
MARGIN_TEXELS = 1.5  # hole = region + this many texel heights (pi / H): the partly covered edge texels
BLOCK = 8  # texels per side of the blocks of the sky level's median
FILL_NODES = 97  # gnomonic fill grid: at most this many nodes across (about one per texel below it)
LUMINOUS_EFFICACY = 683.0  # lm / W (the definition of the candela at 540 THz)
SIGMA_MIN = 1e-4  # radians (0.0057 degrees, 1/47 of the sun's): the radius of a source no texel resolves
SUN_MATTERS_ROUGHNESS = 0.75  # sun_matters: a specular lobe up to this roughness sees the sun's shape


# ------------------------------------------------------------------------------------ geometry
def latlong_dirs(rows, cols, h, w):
    """Unit directions (..., 3) of texel centres (rows, cols) of an h x w lat-long (the layout's
    convention: theta = pi v from +Y, phi = 2 pi (u - 1/2), u = 3/4 at +X)."""
    theta = np.pi * (np.asarray(rows, np.float64) + 0.5) / h
    phi = 2.0 * np.pi * ((np.asarray(cols, np.float64) + 0.5) / w - 0.5)
    st = np.sin(theta)
    return np.stack(np.broadcast_arrays(st * np.sin(phi), np.cos(theta), -st * np.cos(phi)), axis=-1)


def dir_to_latlong(d, h, w):
    """Continuous texel coordinates (row, col) of directions d (..., 3): texel centres at +0.5."""
    d = np.asarray(d, np.float64)
    theta = np.arccos(np.clip(d[..., 1], -1.0, 1.0))
    phi = np.arctan2(d[..., 0], -d[..., 2])
    return theta / np.pi * h, (phi / (2.0 * np.pi) + 0.5) * w


def row_solid_angles(h, w):
    """Exact solid angle of a texel of each row (bake.layouts.latlong)."""
    from bake.layouts import latlong

    return latlong.texel_solid_angle(h, w)[0, :, 0]


def cap_window(c, radius, h, w):
    """Rows (R,) and columns (C,) of the lat-long texels that can lie within `radius` (radians) of
    the unit direction c, and whether the window is whole rows (then the seam is inside it)."""
    theta_c = math.acos(max(-1.0, min(1.0, float(c[1]))))
    dt = math.pi / h
    r0 = max(0, int(math.floor((theta_c - radius) / dt)) - 1)
    r1 = min(h, int(math.ceil((theta_c + radius) / dt)) + 1)
    rows = np.arange(r0, r1)
    lo, hi = theta_c - radius, theta_c + radius
    if lo <= dt or hi >= math.pi - dt or math.sin(radius) >= math.sin(min(max(lo, dt), math.pi - dt)):
        return rows, np.arange(w), True
    # the widest azimuth of a cap of radius rho around polar angle theta_c: asin(sin rho / sin theta_c)
    half = math.asin(min(1.0, math.sin(radius) / max(math.sin(theta_c), 1e-300)))
    phi_c = math.atan2(float(c[0]), -float(c[2]))
    u_c = (phi_c / (2.0 * math.pi) + 0.5) * w
    span = half / (2.0 * math.pi) * w
    c0 = int(math.floor(u_c - span)) - 1
    c1 = int(math.ceil(u_c + span)) + 1
    if c1 - c0 >= w:
        return rows, np.arange(w), True
    return rows, np.arange(c0, c1) % w, False


# ------------------------------------------------------------------------------------ connectivity
def label_sphere(mask, full_width, top_pole, bottom_pole):
    """Connected components (8-neighbours) of a lat-long window `mask` (R, C): scipy's labels,
    merged across the seam (column 0 touches column C - 1) when the window is whole rows, and across
    a pole (every texel of the pole's row touches every other) when the window holds that row.
    Returns (labels (R, C) int, 0 = background)."""
    from scipy import ndimage

    lab, n = ndimage.label(mask, structure=np.ones((3, 3), bool))
    if n == 0 or not (full_width or top_pole or bottom_pole):
        return lab
    parent = np.arange(n + 1)

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    def union(a, b):
        if a and b:
            ra, rb = find(a), find(b)
            if ra != rb:
                parent[max(ra, rb)] = min(ra, rb)

    if full_width:
        left, right = lab[:, 0], lab[:, -1]
        for dr in (-1, 0, 1):  # column 0, row i touches column C - 1, rows i - 1 .. i + 1
            a = left[max(0, -dr): len(left) - max(0, dr)]
            b = right[max(0, dr): len(right) - max(0, -dr)]
            for x, y in set(zip(a[(a > 0) & (b > 0)].tolist(), b[(a > 0) & (b > 0)].tolist())):
                union(x, y)
    for flag, row in ((top_pole, lab[0]), (bottom_pole, lab[-1])):
        if flag:
            ids = np.unique(row[row > 0])
            for x in ids[1:]:
                union(int(ids[0]), int(x))
    roots = np.array([find(i) for i in range(n + 1)])
    return roots[lab]


# ------------------------------------------------------------------------------------ statistics
def luminance(data, weights):
    """Y = weights . RGB of (..., 3) data, float64."""
    return np.asarray(data, np.float64) @ np.asarray(weights, np.float64)


def sky_level(Y, omega_rows, block=BLOCK):
    """B: the solid-angle-weighted median of the block means of Y (h, w) (blocks of block x block
    texels, Omega-weighted; a partial last block row / column is dropped)."""
    h, w = Y.shape
    b = max(1, min(block, h, w))
    hb, wb = h // b, w // b
    Yc = Y[: hb * b, : wb * b]
    om = omega_rows[: hb * b]
    wsum = (Yc * om[:, None]).reshape(hb, b, wb, b).sum(axis=(1, 3))
    osum = np.broadcast_to(om.reshape(hb, b).sum(axis=1)[:, None] * b, (hb, wb))
    return weighted_median((wsum / osum).ravel(), osum.ravel())


def weighted_median(values, weights):
    """The smallest value whose cumulative weight (ascending order) reaches half the total."""
    values = np.asarray(values, np.float64).ravel()
    weights = np.asarray(weights, np.float64).ravel()
    order = np.argsort(values, kind="stable")
    cw = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cw, 0.5 * cw[-1])])


def light_from_removed(p, dirs, luma, texel_var=None):
    """The light's statistics from what the hole lost: p (N, 3) = (original - fill) Omega per texel
    and channel, dirs (N, 3) the texel directions, texel_var (N,) each texel's own angular variance
    (a_theta^2 + a_phi^2) / 12 of its sides (None: 0). Returns a dict (module docstring, step 6)."""
    p = np.asarray(p, np.float64)
    power = p.sum(axis=0)
    m = p.T @ dirs  # (3 channels, 3 axes): the vector irradiance per channel
    mY = luma @ m
    d = mY / np.linalg.norm(mY)
    E = m @ d
    wY = p @ luma
    mu = float(np.sum(wY * (1.0 - dirs @ d)) / wY.sum())
    # the light's radius: the disk of the map's own spread (the irradiance of the map at texel
    # centres is what it must match, terminators included); the disk without the texels' spread
    # (<1 - cos> ~ <angle^2> / 2, a pixelated disk's <angle^2> = the disk's + its texels') is the
    # estimate of the source's own size, for an engine that draws it
    sigma = max(math.acos(max(-1.0, 1.0 - 2.0 * max(mu, 0.0))), SIGMA_MIN)
    mu0 = mu - (0.5 * float(np.sum(wY * texel_var) / wY.sum()) if texel_var is not None else 0.0)
    sigma0 = max(math.acos(max(-1.0, 1.0 - 2.0 * max(mu0, 0.0))), SIGMA_MIN)
    L = E / (math.pi * math.sin(sigma) ** 2)
    return {"direction": d, "power": power, "illuminance": E, "angular_radius": sigma, "radiance": L,
            "source_radius": sigma0}


# ------------------------------------------------------------------------------------ fill
def _bilinear_latlong(img, rows, cols):
    """Bilinear read of img (h, w, 3) at continuous texel coordinates (texel centres at +0.5),
    wrapping in azimuth and clamping in rows."""
    h, w = img.shape[:2]
    y = np.clip(rows - 0.5, 0.0, h - 1.0)
    x = cols - 0.5
    y0 = np.minimum(np.floor(y).astype(np.int64), h - 2 if h > 1 else 0)
    ty = (y - y0)[..., None]
    x0 = np.floor(x).astype(np.int64)
    tx = (x - x0)[..., None]
    y1 = np.minimum(y0 + 1, h - 1)
    xa, xb = x0 % w, (x0 + 1) % w
    return ((img[y0, xa] * (1 - tx) + img[y0, xb] * tx) * (1 - ty)
            + (img[y1, xa] * (1 - tx) + img[y1, xb] * tx) * ty)


def harmonic_fill(img, c, rho_hole, hole_dirs):
    """Fill values (N, 3) at hole_dirs from the harmonic interpolation of img (h, w, 3) around the
    cap of radius rho_hole at c: Laplace's equation on a gnomonic grid tangent at c, Dirichlet
    values read bilinearly from img outside rho_hole + one texel diagonal (bilinear reads there do
    not touch a hole texel)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.linalg import spsolve

    from bake.brdf.sampling import orthonormal_basis

    h, w = img.shape[:2]
    texel = math.pi / h
    reach = rho_hole + 1.5 * texel  # unknown nodes: within reach of c
    t1, t2 = orthonormal_basis(c)
    extent = math.tan(reach + 3.0 * max(texel, 0.0))
    n = int(min(FILL_NODES, max(9, 2 * math.ceil(extent / math.tan(texel)) + 1)))
    spacing = 2.0 * extent / (n - 1)
    extent = max(extent, 2.5 * spacing + math.tan(reach))  # two known rings at least around the unknowns
    spacing = 2.0 * extent / (n - 1)
    g = -extent + spacing * np.arange(n)
    X, Yg = np.meshgrid(g, g, indexing="xy")
    nd = c[None, None, :] + X[..., None] * t1 + Yg[..., None] * t2
    nd /= np.linalg.norm(nd, axis=-1, keepdims=True)
    unknown = nd @ c > math.cos(reach)
    r, q = dir_to_latlong(nd[~unknown], h, w)
    vals = np.zeros((n, n, 3))
    vals[~unknown] = _bilinear_latlong(img, r, q)
    idx = -np.ones((n, n), np.int64)
    idx[unknown] = np.arange(int(unknown.sum()))
    U = int(unknown.sum())
    ui, uj = np.nonzero(unknown)
    rows_, cols_, data = [np.arange(U)], [np.arange(U)], [np.full(U, 4.0)]
    rhs = np.zeros((U, 3))
    for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        ni, nj = ui + di, uj + dj  # unknowns are interior: two known rings around them
        k = idx[ni, nj]
        inner = k >= 0
        rows_.append(np.arange(U)[inner])
        cols_.append(k[inner])
        data.append(-np.ones(int(inner.sum())))
        rhs[~inner] += vals[ni[~inner], nj[~inner]]
    A = coo_matrix((np.concatenate(data), (np.concatenate(rows_), np.concatenate(cols_))), shape=(U, U)).tocsc()
    sol = spsolve(A, rhs)
    vals[unknown] = sol.reshape(U, 3)
    # bilinear read of the grid at the hole texels' gnomonic coordinates
    z = hole_dirs @ c
    gx = (hole_dirs @ t1 / z + extent) / spacing
    gy = (hole_dirs @ t2 / z + extent) / spacing
    x0 = np.clip(np.floor(gx).astype(np.int64), 0, n - 2)
    y0 = np.clip(np.floor(gy).astype(np.int64), 0, n - 2)
    tx = (gx - x0)[:, None]
    ty = (gy - y0)[:, None]
    return ((vals[y0, x0] * (1 - tx) + vals[y0, x0 + 1] * tx) * (1 - ty)
            + (vals[y0 + 1, x0] * (1 - tx) + vals[y0 + 1, x0 + 1] * tx) * ty)


def luminance_blocks(Y, omega_rows, blocks_across=DENOM_BLOCKS):
    """The luminous power per block (hb, wb) of a lat-long's Y (h, w), blocks of b x b texels with
    b = max(1, h // blocks_across) (a partial last block row / column is dropped), their
    Omega-weighted directions (hb, wb, 3) and b. The disk check's denominator."""
    h, w = Y.shape
    b = max(1, h // blocks_across)
    hb, wb = h // b, w // b
    om = omega_rows[: hb * b]
    rowsum = Y[: hb * b, : wb * b].reshape(hb, b, wb, b).sum(axis=3, dtype=np.float64)
    P = (rowsum * om.reshape(hb, b)[:, :, None]).sum(axis=1)
    rows = np.arange(hb * b).reshape(hb, b).mean(axis=1)
    cols = np.arange(wb * b).reshape(wb, b).mean(axis=1)
    return P, latlong_dirs(rows[:, None], cols[None, :], h, w), b


def fit_radius(light, p, dirs, img, omega_rows, rho_hole, luma):
    """Set the light's angular radius (and radiance, E fixed) to the disk that best reproduces the
    irradiance of what it replaces (disk_miss), among RADIUS_CANDIDATES radii from half the source
    radius to 1.5 x the map's spread; returns that disk's miss."""
    lo = max(SIGMA_MIN, 0.5 * light["source_radius"])
    hi = max(1.5 * light["angular_radius"], lo * 1.01)
    cands = np.unique(np.concatenate([np.geomspace(lo, hi, RADIUS_CANDIDATES),
                                      [light["source_radius"], light["angular_radius"]]]))
    parts = disk_miss_parts(light, p, dirs, img, omega_rows, rho_hole, luma)
    misses = [disk_miss_at(parts, light, float(c), luma) for c in cands]
    k = int(np.argmin(misses))  # ties: the smallest radius (np.unique sorts)
    light["angular_radius"] = float(cands[k])
    light["radiance"] = np.asarray(light["illuminance"]) / (math.pi * math.sin(light["angular_radius"]) ** 2)
    return float(misses[k])


def disk_miss_at(parts, light, sigma, luma):
    nrm, removed, floor_total = parts
    trial = dict(light, angular_radius=sigma, radiance=np.asarray(light["illuminance"]) / (math.pi * math.sin(sigma) ** 2))
    disk = disk_irradiance(trial, nrm) @ luma
    return float(np.max(np.abs(removed - disk) / floor_total))


def disk_miss(light, p, dirs, img, omega_rows, rho_hole, luma):
    """disk_miss_parts + disk_miss_at for the light's own radius."""
    return disk_miss_at(disk_miss_parts(light, p, dirs, img, omega_rows, rho_hole, luma), light,
                        float(light["angular_radius"]), luma)


def disk_miss_parts(light, p, dirs, img, omega_rows, rho_hole, luma):
    """How far the light's disk misses the irradiance of what it replaces, p (N, 3) at the texel
    centres dirs (N, 3) (the quadrature of bake's irradiance products and of the tests),
    as a share of the whole map's irradiance: max over normals around its terminator (and facing
    it) of |E_removed - E_disk| / E_total, luminance. E_total: the map with its sources in place,
    its hole's texels exactly and the rest by luminance_blocks (h / DENOM_BLOCKS texels a side: a smooth sky's irradiance to ~1e-3, a
    denominator), at least MISS_FLOOR x E_total facing the light."""
    from bake.brdf.sampling import orthonormal_basis

    d = np.asarray(light["direction"], np.float64)
    t1, t2 = orthonormal_basis(d)
    phi = 2.0 * np.pi * np.arange(24) / 24.0
    tang = np.cos(phi)[:, None] * t1 + np.sin(phi)[:, None] * t2
    a = np.linspace(-1.0, 1.0, 9) * min(2.0 * rho_hole, 0.5 * np.pi)
    nrm = (np.cos(a)[:, None, None] * tang[None] + np.sin(a)[:, None, None] * d).reshape(-1, 3)
    nrm = np.concatenate([nrm, d[None]])
    pY = p @ luma
    # img still holds what p removes: its blocks give E_total with the source in place
    removed = np.maximum(nrm @ dirs.T, 0.0) @ pY
    # img: (block power, block directions, block size, hole rows, hole cols, hole luminance (N,)):
    # the map with its sources in place by blocks, the hole's own texels exactly
    P, D, b, gr, gc, yh = img
    P = P.copy()
    bi, bj = gr // b, gc // b
    inside = (bi < P.shape[0]) & (bj < P.shape[1])
    om = omega_rows[gr]
    np.subtract.at(P, (bi[inside], bj[inside]), (yh * om)[inside])
    total = np.maximum(nrm @ D.reshape(-1, 3).T, 0.0) @ P.reshape(-1) + np.maximum(nrm @ dirs.T, 0.0) @ (yh * om)
    # relative to max(E_total, MISS_FLOOR x E_total facing the light): a normal that sees nothing
    # (a black sky behind the light) counts its error against what the light gives, not against 0
    return nrm, removed, np.maximum(total, MISS_FLOOR * max(total[-1], 1e-300))


# ------------------------------------------------------------------------------------ extraction
class Extraction:
    """lights: list of dicts (light_from_removed + hole, contrast, fraction), refused: list of
    dicts (where, why), residual: EnvMap (lat-long), sky_level: B, settings: the thresholds."""

    def __init__(self, lights, refused, residual, sky, total_power, settings):
        self.lights, self.refused, self.residual = lights, refused, residual
        self.sky_level, self.total_power, self.settings = sky, total_power, settings

    def as_json(self, luma):
        """The JSON light description (every number finite; module docstring for each field)."""
        def light(L):
            E = np.asarray(L["illuminance"])
            return {
                "type": "directional disk",
                "direction": [float(x) for x in L["direction"]],
                "direction_to_light": "towards the light, bake's world frame (+Y up, forward -Z)",
                "angular_radius_deg": math.degrees(L["angular_radius"]),
                "source_radius_deg": math.degrees(L["source_radius"]),
                "solid_angle_sr": 2.0 * math.pi * (1.0 - math.cos(L["angular_radius"])),
                "radiance_rgb": [float(x) for x in L["radiance"]],
                "illuminance_rgb": [float(x) for x in E],
                "power_rgb": [float(x) for x in L["power"]],
                "illuminance_lux": float(LUMINOUS_EFFICACY * float(luma @ E)),
                "luminous_efficacy_lm_per_w": LUMINOUS_EFFICACY,
                "luminance_weights": [float(x) for x in luma],
                "fraction_of_power": float(L["fraction"]),
                "contrast": float(L["contrast"]) if math.isfinite(L["contrast"]) else None,
                "hole_radius_deg": math.degrees(L["hole_radius"]),
                "hole_texels": int(L["hole_texels"]),
                "fill_power_rgb": [float(x) for x in L["fill_power"]],
                "removed_power_rgb": [float(x) for x in L["removed_power"]],
                "filament": filament_sun(L),
            }

        return {
            "lights": [light(L) for L in self.lights],
            "refused": [{"direction": [float(x) for x in r["direction"]], "reason": r["reason"]} for r in self.refused],
            "sky_level": float(self.sky_level),
            "environment_power": float(self.total_power),
            "residual": {"layout": self.residual.layout, "width": self.residual.width, "height": self.residual.height},
            "settings": dict(self.settings),
            "units": "radiance in the input's units (W/(sr m^2) when calibrated); illuminance = radiance x sr; "
                     "lux = 683 lm/W x luminance",
        }


def to_latlong(env: EnvMap):
    """env itself if lat-long, else a lat-long of about the same texel density."""
    if env.layout == "latlong":
        return env
    from bake.resample import resample

    texels = env.faces * env.width * env.height
    h = max(2, int(round(math.sqrt(texels / 2.0))))
    out = resample(env, "latlong", 2 * h)
    out.meta = dict(env.meta)
    return out


def extract(env: EnvMap, max_radius_deg=MAX_RADIUS_DEG, min_contrast=MIN_CONTRAST, min_fraction=MIN_FRACTION,
            seed_contrast=SEED_CONTRAST, max_sources=MAX_SOURCES, where="input") -> Extraction:
    """Find and remove the compact dominant sources of env (module docstring). Deterministic: numpy
    float64 throughout, no threads."""
    if not (0.0 < max_radius_deg < 45.0):
        raise InputError("--max-radius", f"{max_radius_deg} degrees (expected > 0 and < 45)")
    ll = to_latlong(env)
    luma = ll.luma()
    h, w = ll.height, ll.width
    img = ll.data[0]
    Y = img[..., 0] * np.float32(luma[0]) + img[..., 1] * np.float32(luma[1]) + img[..., 2] * np.float32(luma[2])
    om_rows = row_solid_angles(h, w)
    total = float((Y.astype(np.float64).sum(axis=1) * om_rows).sum())
    B = sky_level(Y, om_rows)
    settings = {"max_radius_deg": float(max_radius_deg), "min_contrast": float(min_contrast),
                "min_fraction": float(min_fraction), "seed_contrast": float(seed_contrast),
                "max_sources": int(max_sources), "margin_texels": MARGIN_TEXELS}
    residual = None  # a copy, made at the first extraction
    blocks = None
    lights, refused = [], []
    ymax = float(Y.max()) if Y.size else 0.0
    # a black sky (B = 0): any texel above a millionth of the peak may seed
    seed = seed_contrast * B if B > 0.0 else 1e-6 * ymax
    if ymax <= 0.0 or total <= 0.0:
        return Extraction([], [], ll, B, total, settings)
    visit = Y.copy()  # candidates: texels not yet visited
    texel = math.pi / h
    margin = MARGIN_TEXELS * texel
    rmax = math.radians(max_radius_deg)
    for _ in range(MAX_CANDIDATES):
        if len(lights) >= max_sources:
            break
        k = int(np.argmax(visit))
        pr, pc = divmod(k, w)
        if visit[pr, pc] < seed:
            break
        peak = float(Y[pr, pc]) if residual is None else float(luminance(residual[pr, pc], luma))
        cdir = latlong_dirs(pr, pc, h, w)
        rows, cols, full = cap_window(cdir, rmax + 4.0 * texel, h, w)
        cur = img if residual is None else residual
        wimg = cur[rows][:, cols].astype(np.float64)
        wY = wimg @ luma
        wdirs = latlong_dirs(rows[:, None], cols[None, :], h, w)
        wom = np.broadcast_to(om_rows[rows][:, None], wY.shape)
        ir, ic = int(np.searchsorted(rows, pr)), int(np.nonzero(cols == pc)[0][0])
        # the window's edge (not a pole's row, nor the seam of whole rows): a region touching it is
        # cut by the window, so it is not known to fit
        edge = np.zeros(wY.shape, bool)
        edge[0, :] |= rows[0] != 0
        edge[-1, :] |= rows[-1] != h - 1
        if not full:
            edge[:, 0] = edge[:, -1] = True
        ew = (wY - B) * wom
        wp = wY * wom
        region, first_size = None, None
        for step in range(MAX_STEPS):
            # doubling from the seed while far below the peak, then halving the gap to the peak: a
            # sun keeps its glow above the lowest threshold that fits, a wide glow shrinks to its core
            T = min(seed * 2.0 ** step, peak - (peak - seed) / 2.0 ** step)
            lab = label_sphere(wY >= T, full, full and rows[0] == 0, full and rows[-1] == h - 1)
            reg = lab == lab[ir, ic]
            pw = wp[reg]
            cen = (pw[:, None] * wdirs[reg]).sum(axis=0)
            cen /= np.linalg.norm(cen)
            rho = float(np.arccos(np.clip(wdirs[reg] @ cen, -1.0, 1.0)).max())
            if first_size is None:
                first_size = (float(wom[reg].sum()), rho)
            if rho + margin <= rmax and not (reg & edge).any():
                region = (reg, cen, rho)
                break
        if region is not None:
            # then the tightest core that keeps CORE_KEEP of the fitting region's excess over the sky
            # (a sun's faint wide glow stays in the residual: a smaller hole, a truer disk)
            def excess(r):
                return float(ew[r].sum())

            keep = CORE_KEEP * excess(region[0])
            # the region only shrinks: label inside its bounding box (whole rows if it crosses the seam)
            rr = np.nonzero(region[0].any(axis=1))[0]
            cc = np.nonzero(region[0].any(axis=0))[0]
            r0, r1 = max(int(rr[0]) - 1, 0), min(int(rr[-1]) + 2, wY.shape[0])
            wrap = full and (cc[0] == 0 or cc[-1] == wY.shape[1] - 1)
            c0, c1 = (0, wY.shape[1]) if wrap else (max(int(cc[0]) - 1, 0), min(int(cc[-1]) + 2, wY.shape[1]))
            sY = wY[r0:r1, c0:c1]
            for step2 in range(step + 1, MAX_STEPS):
                T = min(seed * 2.0 ** step2, peak - (peak - seed) / 2.0 ** step2)
                lab = label_sphere(sY >= T, wrap, wrap and rows[r0] == 0, wrap and rows[r1 - 1] == h - 1)
                reg = np.zeros_like(region[0])
                reg[r0:r1, c0:c1] = lab == lab[ir - r0, ic - c0]
                if not reg[ir, ic] or excess(reg) < keep:
                    break
                pw = wp[reg]
                cen = (pw[:, None] * wdirs[reg]).sum(axis=0)
                cen /= np.linalg.norm(cen)
                region = (reg, cen, float(np.arccos(np.clip(wdirs[reg] @ cen, -1.0, 1.0)).max()))
        omega0, rho0 = first_size
        large = (f"larger than the compact limit: the region above {seed:.4g} ({seed_contrast:g} x the sky level) "
                 f"spans {math.degrees(rho0):.2f} degrees from its centre ({omega0:.4g} sr; the limit is "
                 f"{max_radius_deg:g} degrees)")
        if region is None:
            refused.append({"direction": cdir, "reason": large + " and no brighter core fits it"})
            visit[np.ix_(rows, cols)] = np.where(wY >= seed, -1.0, visit[np.ix_(rows, cols)])
            continue
        reg, cen, rho = region
        rho_hole = rho + margin
        cosang = wdirs @ cen
        hole = cosang >= math.cos(rho_hole)
        ring_r = 2.0 * rho_hole + margin
        if ring_r <= rmax + 3.0 * texel:  # inside the window
            ring = (cosang < math.cos(rho_hole)) & (cosang >= math.cos(ring_r))
            ring_Y = wY[ring]
        else:  # its own window
            qr, qc, _ = cap_window(cen, ring_r, h, w)
            qcos = latlong_dirs(qr[:, None], qc[None, :], h, w) @ cen
            ring_Y = (cur[qr][:, qc].astype(np.float64) @ luma)[(qcos < math.cos(rho_hole)) & (qcos >= math.cos(ring_r))]
        ring_med = float(np.median(ring_Y)) if ring_Y.size else 0.0
        core = float((wY * wom)[reg].sum() / wom[reg].sum())
        contrast = core / ring_med if ring_med > 0.0 else math.inf
        if contrast < min_contrast:
            soft = (f"soft: its brightest compact part ({math.degrees(rho):.2f} degrees) is only {contrast:.3g} x "
                    f"the sky around it (expected at least {min_contrast:g} x)")
            why = f"{large}, and {soft}" if rho0 + margin > rmax else soft
            refused.append({"direction": cen, "reason": why})
            visit[np.ix_(rows, cols)] = np.where(hole | reg | (wY >= seed), -1.0, visit[np.ix_(rows, cols)])
            continue
        hr, hc = np.nonzero(hole)
        gr, gc = rows[hr], cols[hc]
        hdirs = wdirs[hr, hc]
        orig = wimg[hr, hc]
        fill = np.minimum(harmonic_fill(cur, cen, rho_hole, hdirs), orig)
        fill = np.maximum(fill, 0.0)
        omh = om_rows[gr][:, None]
        p = (orig - fill) * omh
        frac = float((p @ luma).sum()) / total
        if frac < min_fraction:
            why = (f"not dominant: holds {100 * frac:.3g} % of the environment's luminous power (expected at "
                   f"least {100 * min_fraction:g} %)")
            refused.append({"direction": cen, "reason": why})
            visit[np.ix_(rows, cols)] = np.where(hole | reg, -1.0, visit[np.ix_(rows, cols)])
            continue
        a_phi = 2.0 * math.pi / w * np.sin(np.pi * (gr + 0.5) / h)
        L = light_from_removed(p, hdirs, luma, (texel * texel + a_phi * a_phi) / 12.0)
        if blocks is None:  # the denominator of the disk check: the original map by blocks, once
            blocks = luminance_blocks(Y, om_rows)
        miss = fit_radius(L, p, hdirs, (*blocks, gr, gc, orig @ luma), om_rows, rho_hole, luma)
        if miss > ENERGY_TOL:
            why = (f"not disk-like: a disk of its radius ({math.degrees(L['angular_radius']):.2f} degrees) misses its "
                   f"irradiance by {100 * miss:.3g} % of the total near its terminator (expected at most "
                   f"{100 * ENERGY_TOL:g} %)")
            refused.append({"direction": cen, "reason": why})
            visit[np.ix_(rows, cols)] = np.where(hole | reg, -1.0, visit[np.ix_(rows, cols)])
            continue
        L.update(fraction=frac, contrast=contrast, hole_radius=rho_hole, hole_texels=int(hole.sum()),
                 fill_power=(fill * omh).sum(axis=0), removed_power=(orig * omh).sum(axis=0))
        lights.append(L)
        if residual is None:
            residual = img.copy()
        residual[gr, gc] = fill.astype(np.float32)
        visit[gr, gc] = -1.0
        visit[np.ix_(rows, cols)] = np.where(reg, -1.0, visit[np.ix_(rows, cols)])
    out = ll if residual is None else EnvMap("latlong", residual[None], dict(ll.meta))
    if lights:
        out.meta["sun_extracted"] = len(lights)
    return Extraction(lights, refused, out, B, total, settings)


def filament_sun(light):
    """Filament's LightManager::Builder parameters for the light as Type::SUN
    (google/filament include/filament/LightManager.h): direction = the way the light travels (-d),
    color linear RGB in [0, 1], intensity in lux, sunAngularRadius in degrees (Filament's default
    0.545; here the source's own size, its texels' spread removed; it draws the disk and its halo with sunHaloSize / sunHaloFalloff, left at Filament's
    defaults 10 / 80). color x intensity = 683 lm/W x E per channel, as in bake.writers.gltf.
    `light`: one of Extraction.lights, or its JSON (Extraction.as_json)."""
    # a light or its JSON (as_json: *_rgb and *_deg keys)
    E = np.asarray(light["illuminance"] if "illuminance" in light else light["illuminance_rgb"], np.float64)
    peak = float(E.max())
    if "angular_radius" in light:
        radius_deg = math.degrees(light.get("source_radius", light["angular_radius"]))
    else:
        radius_deg = float(light.get("source_radius_deg", light["angular_radius_deg"]))
    return {"type": "SUN", "direction": [float(-x) for x in light["direction"]],
            "color": [float(x) for x in (E / peak if peak > 0 else np.ones(3))],
            "intensity": LUMINOUS_EFFICACY * peak,
            "sunAngularRadius": radius_deg,
            "sunHaloSize": 10.0, "sunHaloFalloff": 80.0}


# ------------------------------------------------------------------------------------ the light's shading
def disk_irradiance(light, normals):
    """E(n) (P, 3) of an extracted light: its radiance x the horizon-clipped irradiance of a uniform
    disk of its angular radius (bake.products.ltc.cap_irradiance, Snyder 1996)."""
    from bake.products.ltc import cap_irradiance

    n = np.asarray(normals, np.float64)
    z = n @ np.asarray(light["direction"], np.float64)
    s2 = math.sin(light["angular_radius"]) ** 2
    return cap_irradiance(z, np.full_like(z, s2))[:, None] * np.asarray(light["radiance"], np.float64)[None, :]


def sharp_materials(materials):
    """The materials whose specular lobe sees a sun's shape: not diffuse-only, smallest roughness
    <= SUN_MATTERS_ROUGHNESS (the material side of sun_matters)."""
    return [m for m in materials if not m.get("diffuse_only")
            and float(np.atleast_1d(m.get("roughness", [0.0, 1.0]))[0]) <= SUN_MATTERS_ROUGHNESS]


def sun_matters(materials, light):
    """Whether `sun = "extract"` changes what a scene's materials show, and why: (bool, reason).

    Rule: an extracted light (light not None) matters when some material has a specular lobe up to
    roughness SUN_MATTERS_ROUGHNESS (its min roughness), diffuse-only or not: below that roughness
    the split sum spreads the sun over the lobe as if n = v = R (the error the preview measures,
    docs/sun.md), while a Lambert lobe integrates the sun's power exactly from SH or the exact
    irradiance either way. `materials`: the planner's dicts (name, roughness [lo, hi], metal,
    diffuse_only, sheen). `light`: one of Extraction.lights (or its JSON), or None."""
    if light is None:
        return False, "no compact dominant source was found (nothing to extract)"
    if not any(not m.get("diffuse_only") for m in materials):
        return False, "every material is diffuse-only (the irradiance carries the sun's power exactly)"
    sharp = sharp_materials(materials)
    if not sharp:
        return False, (f"every specular material is rougher than {SUN_MATTERS_ROUGHNESS:g} (the split sum's sun "
                       "error is small there)")
    names = ", ".join(m.get("name", "?") for m in sharp)
    frac = light.get("fraction", light.get("fraction_of_power", 0.0)) if isinstance(light, dict) else 0.0
    return True, (f"{names}: specular at roughness <= {SUN_MATTERS_ROUGHNESS:g} sees a sun holding "
                  f"{100 * float(frac):.3g} % of the environment's power")
