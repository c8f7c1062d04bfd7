"""Float64 numpy twins for the LTC tables, written from the maths (no warp, no kernels).

Frame: n = +z, v = (sin theta_v, 0, cos theta_v) in the xz plane. A polygon is an (K, 3) array of
vertices relative to the shading point, counter-clockwise seen from the shading point (so that its
solid-angle integral is positive).

What is here, and the method of each (deliberately different from the kernels in kernels/ltc_fit.py):

* `ltc_polygon(Minv, poly)`: the standard LTC shading of a polygon (Heitz et al. 2016, section 3.2 and
  the demo shader `ltc_quad.fs`): transform the vertices by Minv, clip to the upper hemisphere of the
  transformed space, sum the exact edge integrals of the clamped cosine (Lambert 1760 / Arvo 1995):
      I = 1/(2 pi) sum_edges acos(p_i . p_j) (p_i x p_j / |p_i x p_j|) . z
* `brdf_polygon(nov, alpha, poly)`: brute-force integral of the true f cos (GGX, height-correlated
  Smith, F = 1) over polygon ∩ upper hemisphere, in polar coordinates (rho, psi) around the mirror
  direction: the region is an intersection of half-spaces (one per edge great circle, plus z >= 0),
  so along each azimuth psi it is one exact interval of rho; psi is split at every azimuth where the
  interval's end changes edge; Gauss-Legendre in psi and in beta, with rho = 2 s tan(beta), s the lobe
  width: the GGX lobe ~ rho / (s^2 + rho^2 / 4)^2 becomes smooth (~ sin beta cos beta) in beta, so the
  rule stays accurate down to alpha = 1e-5. Convergence is checked in tests/products/test_ltc.py.
* `sphere_form_factor(z, len)`: the horizon-clipped form factor of a spherical cap, by quadrature over
  the cap (checked against the closed form of Snyder 1996 in the test).

References
  Heitz, Dupuy, Hill, Neubelt 2016, "Real-Time Polygonal-Light Shading with Linearly Transformed
      Cosines" (eq. 1-3: D = D_o(Minv w / |Minv w|) |det Minv| / |Minv w|^3).
  Arvo 1995, "Applications of Irradiance Tensors to the Simulation of Non-Lambertian Phenomena"
      (polygon edge integral).
  Snyder 1996, "Area Light Sources for Real-Time Graphics" (spherical cap under a horizon).
"""

import numpy as np
from numpy.polynomial.legendre import leggauss

from tests.reference.brdf_ref import ggx_brdf_cos

# ----------------------------------------------------------------------------- LTC


def ltc_eval(Minv, l):
    """D(l) = D_o(Minv l / |Minv l|) |det Minv| / |Minv l|^3, D_o = max(z, 0) / pi (per steradian)."""
    Minv = np.asarray(Minv, np.float64)
    lo = l @ Minv.T
    r = np.linalg.norm(lo, axis=-1)
    return np.maximum(lo[..., 2] / r, 0.0) / np.pi * abs(np.linalg.det(Minv)) / r**3


def clip_to_horizon(poly):
    """Sutherland-Hodgman clip of a polygon (K, 3) against the half-space z >= 0."""
    out = []
    k = len(poly)
    for i in range(k):
        a, b = poly[i], poly[(i + 1) % k]
        if a[2] >= 0.0:
            out.append(a)
        if (a[2] >= 0.0) != (b[2] >= 0.0):
            t = a[2] / (a[2] - b[2])
            p = a + t * (b - a)
            p[2] = 0.0
            out.append(p)
    return np.array(out).reshape(-1, 3)


def cosine_polygon(poly):
    """Integral of D_o = max(cos, 0) / pi over a polygon: the clipped edge-integral sum / (2 pi)."""
    p = clip_to_horizon(np.asarray(poly, np.float64))
    if len(p) < 3:
        return 0.0
    p = p / np.linalg.norm(p, axis=1, keepdims=True)
    q = np.roll(p, -1, axis=0)
    c = np.cross(p, q)
    s = np.linalg.norm(c, axis=1)
    ang = np.arctan2(s, np.sum(p * q, axis=1))
    ok = s > 0.0
    return float(np.sum(np.where(ok, ang * c[:, 2] / np.where(ok, s, 1.0), 0.0)) / (2.0 * np.pi))


def ltc_polygon(Minv, poly):
    """The LTC shading integral of a polygon: int_P D(l) dl = cosine_polygon(Minv P)."""
    return cosine_polygon(np.asarray(poly, np.float64) @ np.asarray(Minv, np.float64).T)


# ----------------------------------------------------------------------------- brute force


def frame(p):
    """Orthonormal tangents (t1, t2) of the unit vector p."""
    a = np.array([0.0, 1.0, 0.0]) if abs(p[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    t1 = np.cross(a, p)
    t1 /= np.linalg.norm(t1)
    return t1, np.cross(p, t1)


def _gnomonic_half(func, normals, p, t1, t2, s1, s2, n_psi, n_beta):
    """Integral of func over {q : q . p > 0, normals_k . q >= 0 for all k} in gnomonic coordinates
    around p: q = normalize(p + a t1 + b t2), d(omega) = da db / (1 + a^2 + b^2)^(3/2), with the
    anisotropic polar map (a, b) = r (s1 cos psi, s2 sin psi), r = 2 tan(beta). Each constraint is
    linear along a ray, n.p + r n.d >= 0, so the region is one exact interval of r per psi."""
    cuts = [0.0, 2.0 * np.pi]
    # azimuths where an end of the interval may change constraint: the projections of all pairwise
    # intersections of the constraint great circles that lie in this half (a superset of the vertices)
    for i in range(len(normals)):
        for j in range(i + 1, len(normals)):
            d = np.cross(normals[i], normals[j])
            if np.linalg.norm(d) < 1e-300:
                continue
            d = d if d @ p > 0.0 else -d
            if d @ p <= 0.0:
                continue
            a, b = (d @ t1) / (d @ p), (d @ t2) / (d @ p)
            cuts.append(np.arctan2(b / s2, a / s1) % (2.0 * np.pi))
    cuts = np.unique(np.array(cuts))
    xg, wg = leggauss(n_psi)
    xb, wb = leggauss(n_beta)
    total = 0.0
    for c0, c1 in zip(cuts[:-1], cuts[1:]):
        if c1 - c0 < 1e-13:
            continue
        psi = 0.5 * (c1 - c0) * (xg + 1.0) + c0
        wpsi = 0.5 * (c1 - c0) * wg
        dvec = (s1 * np.cos(psi))[:, None] * t1 + (s2 * np.sin(psi))[:, None] * t2  # (n_psi, 3)
        lo = np.zeros(n_psi)
        hi = np.full(n_psi, np.inf)
        for nrm in normals:
            A = float(nrm @ p)
            B = dvec @ nrm
            with np.errstate(divide="ignore", invalid="ignore"):
                r0 = -A / B
            lo = np.where(B > 0.0, np.maximum(lo, r0), lo)
            hi = np.where(B < 0.0, np.minimum(hi, r0), hi)
            if A < 0.0:
                hi = np.where(B == 0.0, -1.0, hi)
        ok = hi > lo
        if not ok.any():
            continue
        blo = np.arctan(np.where(ok, lo, 0.0) / 2.0)
        bhi = np.where(ok, np.arctan(hi / 2.0), 0.0)
        beta = 0.5 * (bhi - blo)[:, None] * (xb + 1.0) + blo[:, None]
        wbeta = 0.5 * (bhi - blo)[:, None] * wb
        r = 2.0 * np.tan(beta)
        dr = 2.0 / np.cos(beta) ** 2
        q = p + r[..., None] * dvec[:, None, :]
        n2 = np.sum(q * q, axis=-1)
        l = q / np.sqrt(n2)[..., None]
        val = func(l) * s1 * s2 * r * dr / n2**1.5
        inner = np.sum(val * wbeta, axis=1)
        total += float(np.sum(np.where(ok, inner, 0.0) * wpsi))
    return total


def region_integral(func, poly, p, t1, t2, s1, s2, n_psi=32, n_beta=64):
    """Integral of func(l) (vectorised over (..., 3)) over the spherical polygon `poly` (convex,
    counter-clockwise seen from the origin) intersected with z >= 0: the half-sphere around the
    unit vector p with the anisotropic map of widths (s1, s2) along (t1, t2) (the lobe's), plus the
    opposite half with widths 1."""
    poly = np.asarray(poly, np.float64)
    u = poly / np.linalg.norm(poly, axis=1, keepdims=True)
    normals = [np.cross(u[i], u[(i + 1) % len(u)]) for i in range(len(u))]
    normals = [nrm / np.linalg.norm(nrm) for nrm in normals] + [np.array([0.0, 0.0, 1.0])]
    front = _gnomonic_half(func, normals, p, t1, t2, s1, s2, n_psi, n_beta)
    back = _gnomonic_half(func, normals, -p, t1, -t2, 1.0, 1.0, n_psi, n_beta)
    return front + back


def lobeframe(nov, alpha):
    """Centre and widths of the GGX reflection lobe: centred on the mirror direction r; a tilt d of
    h in the plane of incidence moves l by 2d, a tilt out of it by only ~2 (n.v) d, and
    D ~ 1 / (alpha^2 + theta_h^2)^2, so widths (alpha, alpha (n.v + alpha)) in gnomonic coordinates
    make the radial map exact for the NDF part (anisotropic at grazing view)."""
    a = max(alpha, 1e-7)
    r = mirror(nov)
    t1 = np.array([r[2], 0.0, -r[0]])  # in the plane of incidence, perpendicular to r
    t2 = np.array([0.0, 1.0, 0.0])
    return r, t1, t2, a, a * min(1.0, nov + a)


def mirror(nov):
    return np.array([-np.sqrt(max(1.0 - nov * nov, 0.0)), 0.0, nov])


def view(nov):
    return np.array([np.sqrt(max(1.0 - nov * nov, 0.0)), 0.0, nov])


def brdf_polygon(nov, alpha, poly, n_psi=32, n_beta=64):
    """int over poly ∩ {z >= 0} of f(v, l) cos(theta_l) dl, GGX with height-correlated Smith, F = 1."""
    v = view(nov)
    return region_integral(lambda l: ggx_brdf_cos(v, l, alpha), poly, *lobeframe(nov, alpha), n_psi, n_beta)


def brdf_albedo(nov, alpha, n_psi=32, n_beta=64):
    """int f cos over the upper hemisphere with the same integrator (a quad at z = 1 of half-size 1e6
    leaves out only a band of 1e-6 rad above the horizon)."""
    big = np.array([[-1e6, -1e6, 1.0], [1e6, -1e6, 1.0], [1e6, 1e6, 1.0], [-1e6, 1e6, 1.0]])
    return brdf_polygon(nov, alpha, big, n_psi, n_beta)


# ----------------------------------------------------------------------------- test quads


def make_quad(centre, half_w, half_h, tilt, spin):
    """A planar rectangle at unit distance along `centre` (unit), facing the origin up to a tilt
    (radians) about its own x axis, spun by `spin` about its normal; CCW seen from the origin."""
    c = np.asarray(centre, np.float64)
    c = c / np.linalg.norm(c)
    nrm = -c
    t1, t2 = frame(nrm)
    cs, sn = np.cos(spin), np.sin(spin)
    e1 = cs * t1 + sn * t2
    e2 = -sn * t1 + cs * t2
    # tilt: rotate e2 (and the normal) about e1
    e2 = np.cos(tilt) * e2 + np.sin(tilt) * nrm
    corners = [c - half_w * e1 - half_h * e2, c + half_w * e1 - half_h * e2, c + half_w * e1 + half_h * e2,
               c - half_w * e1 + half_h * e2]
    q = np.array(corners)
    # orient counter-clockwise as seen from the origin: (q1 - q0) x (q2 - q0) points at the origin
    if np.dot(np.cross(q[1] - q[0], q[2] - q[0]), q[0]) < 0.0:
        q = q[::-1].copy()
    return q


def test_quads(nov, alpha, count, seed):
    """`count` quads of many sizes and orientations around the GGX lobe of (nov, alpha): centres
    scattered around the mirror direction at 0.3 .. 6 lobe widths (some below the horizon, so that
    their quad straddles it), half-sizes log-uniform over 1/30 .. 3 times that offset."""
    rng = np.random.default_rng(seed)
    r = mirror(nov)
    t1, t2 = frame(r)
    # lobe width in radians, floored: as alpha -> 0 the quads stay those of a 1e-3 lobe, which
    # still contain, cut or miss the near-delta lobe
    s = 2.0 * max(alpha, 1e-3)
    quads = []
    for _ in range(count):
        off = s * np.exp(rng.uniform(np.log(0.3), np.log(6.0)))
        ang = rng.uniform(0.0, 2.0 * np.pi)
        rho = min(off, 2.5)
        c = np.cos(rho) * r + np.sin(rho) * (np.cos(ang) * t1 + np.sin(ang) * t2)
        size = rho * np.exp(rng.uniform(np.log(1.0 / 30.0), np.log(3.0)))
        hw = np.tan(min(size, 1.4))
        hh = hw * np.exp(rng.uniform(np.log(0.25), np.log(4.0)))
        quads.append(make_quad(c, hw, hh, rng.uniform(-1.0, 1.0), rng.uniform(0.0, np.pi)))
    return quads


# ----------------------------------------------------------------------------- sphere table


def sphere_form_factor(z, length, n=96):
    """(1 / pi) int_cap max(cos theta, 0) dw for a cap of sin^2(sigma) = length whose centre has
    cos(elevation from n) = z: Gauss-Legendre over the cap in its own polar coordinates, the
    clamp handled by cutting each azimuth's radial range at the horizon in closed form."""
    if length <= 0.0:
        return 0.0
    sigma = np.arcsin(np.sqrt(min(length, 1.0)))
    c = np.array([np.sqrt(max(1.0 - z * z, 0.0)), 0.0, z])
    t1, t2 = frame(c)
    x, w = leggauss(n)
    psi = np.pi * (x + 1.0)
    wpsi = np.pi * w
    t = np.cos(psi)[:, None] * t1 + np.sin(psi)[:, None] * t2
    # cos(theta(rho)) = cos(rho) z + sin(rho) t.z >= 0 <=> rho <= rho_h
    a, b = z, t[:, 2]
    delta = np.arctan2(b, a)
    hi = np.clip(delta + np.pi / 2, 0.0, sigma)
    lo = np.clip(delta - np.pi / 2, 0.0, sigma)
    rho = 0.5 * (hi - lo)[:, None] * (x + 1.0) + lo[:, None]
    wr = 0.5 * (hi - lo)[:, None] * w
    cos_t = np.cos(rho) * a + np.sin(rho) * b[:, None]
    val = np.maximum(cos_t, 0.0) * np.sin(rho)
    return float(np.sum(np.sum(val * wr, axis=1) * wpsi) / np.pi)


# ----------------------------------------------------------------------------- the shading check

# Polygons that receive less than this fraction of the lobe's albedo are left out of relative
# errors: there the reflected light is < 0.1% of what the same polygon gives on the lobe, and the
# relative error measures a far tail that no table represents (both tables are scored on the same set).
MIN_FRACTION = 1e-3


def shading_errors(nov, alpha, quads, tables, n_psi=32, n_beta=128):
    """Relative errors |E I_ltc - I| / I of polygon shading (F = 1) at one (n.v, alpha) for each
    table: `tables` maps a name to (Minv 3x3, E). Returns (reference integrals, {name: errors}) over
    the quads kept (I >= MIN_FRACTION * albedo)."""
    albedo = brdf_albedo(nov, alpha, n_psi, n_beta)
    ref = np.array([brdf_polygon(nov, alpha, q, n_psi, n_beta) for q in quads])
    keep = ref >= MIN_FRACTION * albedo
    out = {}
    for name, (Minv, E) in tables.items():
        val = np.array([E * ltc_polygon(Minv, q) for q, k in zip(quads, keep) if k])
        out[name] = np.abs(val - ref[keep]) / ref[keep]
    return ref[keep], out


BANDS = ((0.0, 0.1), (0.1, 0.3), (0.3, 0.6), (0.6, 1.0001))
