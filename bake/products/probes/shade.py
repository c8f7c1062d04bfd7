"""How a shader reads a probe volume: the numpy statement of what the JSON's `shader` sentence
says, used by the tests and the report to measure the volume as an engine would see it.

For a shaded point x with unit normal n, over the 8 probes k of x's grid cell (grid.corners):

    E(x, n) = sum_k w_k E_k(n) / sum_k w_k,     w_k = t_k  v_k  c_k                       (1)

  t_k  the trilinear weight of probe k's grid position;
  v_k  validity: 1 for a valid probe, 0 for an invalid one (dilated ones included: their values
       are their neighbours', a shader that skips v reads them) when `validity`, else 1;
  c_k  the Chebyshev visibility (Majercik et al. 2019, sec. 5.3) when `visibility`, else 1:
       from the probe's (relocated) position p_k to x' = x + normal_bias n, r = |x' - p_k|,
       (mu_1, mu_2) = the distance moments fetched bilinearly in direction (x' - p_k) / r;
       c = 1 when r <= mu_1, else (s^2 / (s^2 + (r - mu_1)^2))^3, s^2 = |mu_2 - mu_1^2|
       (the cube sharpens the bound, as DDGI's shader does);
  E_k(n) the probe's irradiance: SH L2, E = sum_lm A_l L_lm Y_lm(n) (A_0 = pi, A_1 = 2 pi / 3,
       A_2 = pi / 4; R&H 2001 eq. 8), or the octahedral irradiance map fetched bilinearly at n.
When every w_k is 0 (all eight probes invalid or hidden) E = 0: no light rather than a leak.
"""

import numpy as np

from bake.products.irradiance import sh_basis, sh_irradiance
from bake.products.probes import octa
from bake.products.probes.grid import Grid, corners

SH_A = sh_irradiance(np.ones((9, 1)), 2)[:, 0]  # A_l per coefficient


def sh_irradiance_at(L, n):
    """E(n) (M, 3) from radiance SH L (M, 9, 3) (or 4 for L1) and unit normals n (M, 3)."""
    L = np.asarray(L, np.float64)
    Y = sh_basis(np.asarray(n, np.float64), 2)[:, :L.shape[1]]
    return np.einsum("mi,mic->mc", Y * SH_A[None, :L.shape[1]], L)


def chebyshev(r, mu1, mu2):
    var = np.abs(mu2 - mu1 * mu1)
    d = r - mu1
    with np.errstate(invalid="ignore", divide="ignore"):
        c = np.where(d > 0, var / np.where(var + d * d > 0, var + d * d, 1.0), 1.0)
    return np.where(r <= mu1, 1.0, c ** 3)


def evaluate(volume, x, n, *, validity=True, visibility=True, source="sh", sh_order=2, normal_bias=None):
    """E(x, n) (M, 3) of eq. (1). `volume`: a dict with grid (Grid), sh (N, 9, 3), valid (N,) bool,
    positions (N, 3) (relocated), moments (N, m + 2, m + 2, 2) and irradiance (N, n + 2, n + 2, 3)
    bordered tiles, and normal_bias (metres)."""
    grid: Grid = volume["grid"]
    x = np.asarray(x, np.float64).reshape(-1, 3)
    n = np.asarray(n, np.float64).reshape(-1, 3)
    idx, tri = corners(grid, x)
    bias = volume["normal_bias"] if normal_bias is None else normal_bias
    xb = x + bias * n
    num = np.zeros((len(x), 3))
    den = np.zeros(len(x))
    for c in range(idx.shape[1]):
        k = idx[:, c]
        w = tri[:, c].copy()
        if validity:
            w *= np.asarray(volume["valid"], np.float64)[k]
        if visibility:
            v = xb - volume["positions"][k]
            r = np.linalg.norm(v, axis=-1)
            d = np.where(r[:, None] > 0, v / np.where(r > 0, r, 1.0)[:, None], np.array([0.0, 1.0, 0.0]))
            mom = octa.sample(volume["moments"][k], d)
            w *= chebyshev(r, mom[:, 0], mom[:, 1])
        if source == "sh":
            L = volume["sh"][k][:, :(sh_order + 1) ** 2]
            E = sh_irradiance_at(L, n)
        else:
            E = octa.sample(volume["irradiance"][k], n)
        num += w[:, None] * E
        den += w
    return np.where(den[:, None] > 0, num / np.where(den > 0, den, 1.0)[:, None], 0.0)
