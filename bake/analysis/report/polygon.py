"""Polygon lights for the LTC report: brute-force GGX shading of a planar polygon, and the square
lights it is measured on. The GGX integrand, the horizon clip and the LTC shading are
bake.analysis.arealights' (ggx_fcos, clip_horizon, ltc_shade / ltc_lookup), kept there once.

Frame: n = +z, v = (sin theta_v, 0, cos theta_v). A polygon is (K, 3) planar, convex, vertices
relative to the shading point.

Brute force: I = int_P f(v, l) n.l dl with f the GGX microfacet BRDF, height-correlated Smith
G2 (Heitz 2014, eq. 99), F = 1 (what ltc_2's E scales), integrated over the polygon's *area*:
dl = |n_P . x| / |x|^3 dA. The polygon is clipped to z >= 0 (still planar), fanned into
triangles, and each triangle is integrated by the collapsed (Duffy) map
x = a + s (b - a) + s t (c - b), dA = 2 area s ds dt, with a composite Gauss-Legendre rule of
PANELS x PANELS panels (more for narrow lobes, `panels_for`) of ORDER x ORDER nodes on (s, t). The integrand is smooth on the clipped
polygon (it vanishes linearly at the horizon), so the rule converges fast; `brute_force` returns
the value at (panels, order) and the report states its difference at 2 x panels.

LTC (bake.analysis.arealights.ltc_shade): spec = E * int_P D_LTC (Heitz et al. 2016): vertices -> Minv p,
clipped to z >= 0, the closed-form edge sum of the clamped cosine / (2 pi) (Arvo 1995). `quads`
orders its vertices for a positive edge sum ((q1 - q0) x (q2 - q0) = 4 half^2 c points away from
the shading point), and Minv (det > 0) keeps that order.
"""

import numpy as np
from numpy.polynomial.legendre import leggauss

from bake.analysis import arealights
from bake.brdf import roughness_to_alpha
from bake.products.ltc import ALPHA_MIN  # the LTC tables' floor: the brute force matches them

PANELS = 16
ORDER = 6
# Narrow lobes need finer panels: PANELS x ceil(sqrt(PANEL_ALPHA / alpha)) below this alpha
# (the lobe's angular width goes as alpha; sqrt keeps the cost in check, the check at 2x says
# whether it is enough).
PANEL_ALPHA = 0.09


def ggx_fcos(l, nov, alpha):
    """f(v, l) n.l for unit l (..., 3) at v = (sin theta_v, 0, n.v): bake.analysis.arealights.ggx_fcos (GGX D,
    height-correlated Smith G2, F = 1; 0 below n) with the view given by n.v."""
    return arealights.ggx_fcos(arealights.view_dir(nov), l, alpha)


def clip_to_horizon(poly):
    """The part of a polygon (K, 3) with z >= 0, its vertices in order (bake.analysis.arealights.clip_horizon
    of one polygon, compacted)."""
    slots, mask = arealights.clip_horizon(np.asarray(poly, np.float64)[None])
    return slots[0][mask[0]]


def _duffy_rule(panels, order):
    x, w = leggauss(order)
    x, w = 0.5 * (x + 1.0), 0.5 * w
    edges = np.arange(panels) / panels
    s = (edges[:, None] + x[None, :] / panels).ravel()
    ws = np.tile(w / panels, panels)
    S, T = np.meshgrid(s, s, indexing="ij")
    W = np.outer(ws, ws)
    return S.ravel(), T.ravel(), W.ravel()


def panels_for(alpha):
    return PANELS * max(1, int(np.ceil(np.sqrt(PANEL_ALPHA / alpha))))


def brute_force(poly, nov, roughness, panels=None, order=ORDER):
    """int_P f n.l dl over the part of the polygon above the horizon (`panels`: default
    panels_for(alpha))."""
    alpha = max(float(roughness_to_alpha(roughness)), ALPHA_MIN)
    panels = panels_for(alpha) if panels is None else panels
    p = clip_to_horizon(np.asarray(poly, np.float64))
    if len(p) < 3:
        return 0.0
    S, T, W = _duffy_rule(panels, order)
    total = 0.0
    for i in range(1, len(p) - 1):
        a, b, c = p[0], p[i], p[i + 1]
        cr = np.cross(b - a, c - a)
        area2 = np.linalg.norm(cr)
        if area2 == 0.0:
            continue
        n_p = cr / area2
        x = a + S[:, None] * (b - a) + (S * T)[:, None] * (c - b)
        r = np.linalg.norm(x, axis=1)
        l = x / r[:, None]
        dl = np.abs(x @ n_p) / r**3
        total += float(np.sum(ggx_fcos(l, nov, alpha) * dl * area2 * S * W))
    return total


def quads(nov, roughness, count, seed):
    """`count` square lights (tangent to the unit sphere at their centre) of many sizes and
    orientations around the GGX lobe's mirror direction; some straddle the horizon."""
    rng = np.random.default_rng(seed)
    mirror = arealights.mirror_dir(nov)
    alpha = max(float(roughness_to_alpha(roughness)), ALPHA_MIN)
    out = []
    for _ in range(count):
        c = mirror + rng.normal(size=3) * min(0.8, 1.5 * alpha)
        c /= np.linalg.norm(c)
        if c[2] < 0.05:
            c[2] = 0.05
            c /= np.linalg.norm(c)
        half = rng.uniform(0.1, 0.6)
        a = np.array([0.0, 0.0, 1.0]) if abs(c[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        t1 = np.cross(a, c)
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(c, t1)
        psi = rng.uniform(0.0, np.pi / 2)
        u = np.cos(psi) * t1 + np.sin(psi) * t2
        w = np.cross(c, u)
        out.append(np.array([c + half * (u + w), c + half * (-u + w), c + half * (-u - w), c + half * (u - w)]))
    return out
