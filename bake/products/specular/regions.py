"""Per-region sample counts of a specular level under --max-error (`regions="face"`).

With one count per level every texel gets the samples the noisiest part of the map needs. The
pilot's replica and blur-probe differences (bake/products/specular/__init__.py replica_noise,
blur_bias) are sums over the texels of the replica subset, so grouped by region k of the map
(a cube face; for the octahedral map a tile of a REGION_SPLIT x REGION_SPLIT grid) they split the
level's estimate into parts that add up to it:

    e^2(n) = sum_k (A_k / n_k + B_k / n_k^2),   A_k = v_k m_k,   B_k = b_k m_k^2,

v_k, b_k the region's shares of e_noise^2 and e_blur^2 (+ the level's floor / cut term, spread
over the regions by their share of the signal sum omega |X|^2) measured at the pilot's counts
m_k: noise variance falls as 1 / n, the blur bias as 1 / n (footprint area ~ 1 / n), as in the
per-level model of prefilter(). The counts that reach a target E at least cost, cost = sum_k
T_k n_k (T_k texels in region k: every sample of a texel costs the same), minimise the Lagrangian

    sum_k T_k n_k + lambda (sum_k A_k / n_k + B_k / n_k^2 - E^2)
    =>  T_k n_k^3 = lambda (A_k n_k + 2 B_k)                                          (1)

-- without the blur term n_k = sqrt(lambda A_k / T_k) ~ sigma_k / sqrt(cost per texel): the
Neyman allocation (Neyman 1934, "On the two different aspects of the representative method";
Cochran 1977, "Sampling Techniques", sec. 5.5). (1) has one positive root per region for each
lambda, increasing in lambda; clamped to [S_MIN, cap] it is the solution of the box-constrained
problem (each n_k enters the Lagrangian alone), and lambda is found by bisection so that the
error meets E^2. Deterministic: float64 numpy on the run's own figures, no thread in it.
"""

import numpy as np

# Region grid per layout: cube faces (split 1 = a region per face), the octahedral map in 4 x 4
# tiles (its centre is +Y, its corners -Y: the inner four tiles are the upper hemisphere).
REGION_SPLIT = {"cube": 1, "octahedral": 4}
# A level is split only when each region holds at least this many replica texels on average
# (fewer: the regions' variance estimates are noise, and the level keeps one count).
REGION_MIN_REPLICA = 32
# The settings' values: "level" (one count per level, the default) or "face" (per region above).
REGION_MODES = ("level", "face")
NO_SPLIT = 30  # the tile shift of one region per face (kernels/prefilter.py uniform_regions)


def region_grid(layout, h, w, split=None):
    """(shift, cols, rows, regions) of a level of faces (h, w): regions of 2^shift texels square."""
    from bake import layouts

    faces = layouts.get(layout).faces
    split = REGION_SPLIT[layout] if split is None else split
    if split <= 1:
        return NO_SPLIT, 1, 1, faces
    shift = max(0, int(np.floor(np.log2(max(1, min(h, w) // split)))))
    cols, rows = -(-w >> shift), -(-h >> shift)
    return shift, cols, rows, faces * cols * rows


def region_of(index, h, w, grid):
    """Region of each flat texel index of a level (the kernels' formula, kernels/prefilter.py)."""
    shift, cols, rows, _ = grid
    i = np.asarray(index, np.int64)
    x, y, f = i % w, (i // w) % h, i // (w * h)
    s = min(shift, 62)
    return ((f * rows + (y >> s)) * cols + (x >> s)).astype(np.int64)


def region_texels(h, w, faces, grid):
    """Texels per region (T_k)."""
    return np.bincount(region_of(np.arange(faces * h * w), h, w, grid), minlength=grid[3]).astype(np.float64)


def use_regions(n_texels, n_replica, grid):
    """Whether a level of n_texels (n_replica of them in the replica subset) is split."""
    return grid[3] > 1 and n_replica >= REGION_MIN_REPLICA * grid[3]


def region_parts(data, replica, probe, index, omega, grid, h, w, cut=None):
    """Each region's share (summing to 1 over the regions; the signal's share where the level's
    figure is 0) of the level's estimate terms, from the run's own passes at the replica subset
    `index`: "noise" of sum omega |X - X'|^2 (replica_noise), "blur" of sum omega |X_probe - X|^2
    (blur_bias), "cut" of sum omega |X - X_every light|^2 (cut_error; `cut` the (m, 3)
    differences, else None) and "signal" of sum omega |X|^2. (The spot check's floor goes with
    the blur shares: what it finds beyond the two terms is mostly blur the probe underestimates,
    prefilter() says, and its 64 texels, ~10 a face, are too few to place it region by region:
    measured, its per-face shares moved by 10-1000x between runs of one level.)"""
    x = np.asarray(data, np.float64).reshape(-1, 3)[index]
    rep = np.asarray(replica, np.float64).reshape(-1, len(index), 3)
    wgt = np.asarray(omega, np.float64).reshape(-1)[index]
    reg = region_of(index, h, w, grid)
    n = grid[3]
    signal = np.bincount(reg, wgt * np.sum(x * x, axis=1), minlength=n)

    def share(a):
        t = float(a.sum())
        return a / t if t > 0.0 else signal / max(float(signal.sum()), 1e-300)

    noise = np.bincount(reg, wgt * np.sum(np.mean((x[None] - rep) ** 2, axis=0), axis=1), minlength=n)
    blur = np.bincount(reg, wgt * np.sum((np.asarray(probe, np.float64) - x) ** 2, axis=1), minlength=n)
    out = {"noise": share(noise), "blur": share(blur), "signal": share(signal), "cut": None}
    if cut is not None:
        out["cut"] = share(np.bincount(reg, wgt * np.sum(np.asarray(cut, np.float64) ** 2, axis=1), minlength=n))
    return out


def _roots(T, A, B, lam):
    """The positive root n of T n^3 = lam (A n + 2 B) per region (0 where A = B = 0), by
    bisection in log n: f(n) = T n^3 - lam (A n + 2B) is negative below the root, positive above."""
    lo = np.full(T.shape, 1e-6)
    hi = np.full(T.shape, 1e12)
    live = (A > 0.0) | (B > 0.0)
    for _ in range(100):
        mid = np.sqrt(lo * hi)
        f = T * mid ** 3 - lam * (A * mid + 2.0 * B)
        hi = np.where(f > 0.0, mid, hi)
        lo = np.where(f > 0.0, lo, mid)
    return np.where(live, np.sqrt(lo * hi), 0.0)


def allocate(counts, noise2, blur2, texels, target, lo, hi, margin=1.0):
    """Per-region counts (int array) that reach relative RMSE `target` at least cost, from the
    level's last run: its per-region counts `counts`, the per-region parts of its squared error
    (noise2[k], blur2[k]: sum noise2 + sum blur2 = e^2, e.g. shares x e_noise^2), the texels per
    region; each count in [lo, hi], then x `margin` (the per-level rule's MAX_ERROR_MARGIN).
    Where even hi everywhere misses the target, hi everywhere."""
    n0 = np.asarray(counts, np.float64)
    A = np.asarray(noise2, np.float64) * n0
    B = np.asarray(blur2, np.float64) * n0 * n0
    T = np.maximum(np.asarray(texels, np.float64), 1.0)
    e2 = float(target) ** 2

    def alloc(lam):
        return np.clip(_roots(T, A, B, lam), lo, hi)

    def err2(n):
        return float(np.sum(A / n + B / (n * n)))

    if err2(np.full(T.shape, float(hi))) >= e2:
        return np.full(T.shape, int(hi), np.int64)
    # bracket lambda: err2(alloc(lam)) falls from err2(lo) to err2(hi) as lam grows
    a, b = 1e-30, 1.0
    while err2(alloc(b)) > e2:
        a, b = b, b * 1e3
    for _ in range(200):
        m = np.sqrt(a * b)
        if err2(alloc(m)) > e2:
            a = m
        else:
            b = m
        if b <= a * (1.0 + 1e-12):
            break
    n = alloc(b)
    return np.clip(np.ceil(n * margin), lo, hi).astype(np.int64)


def level_cost(counts, texels):
    """Samples of a level: sum_k T_k n_k."""
    return int(np.sum(np.asarray(counts, np.int64) * np.asarray(texels, np.int64)))


def level_tables(make, counts):
    """The sample tables of a level: `make(S)` -> (table, weights) of S samples; `counts` one
    int (the whole level) or per-region counts. (table, weights, first): the tables of the
    distinct counts one after another, smallest first, and each region's run in them (None for
    one count)."""
    if np.ndim(counts) == 0:
        t, w = make(int(counts))
        return t, w, None
    distinct = sorted({int(c) for c in counts})
    parts = [make(c) for c in distinct]
    starts = np.concatenate([[0], np.cumsum([len(t) for t, _ in parts])[:-1]]).astype(np.int64)
    at = dict(zip(distinct, starts))
    first = np.array([at[int(c)] for c in counts], np.int32)
    return np.concatenate([t for t, _ in parts]), np.concatenate([w for _, w in parts]), first
