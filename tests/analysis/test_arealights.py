"""Area-light approximations and their brute-force ground truth (bake.analysis.arealights) against the float64
twins of tests/reference/arealights_ref.py, the closed forms, and the limits where the maths says
each approximation is exact (or how it fails)."""

import json

import numpy as np
import pytest

from bake.analysis import arealights as A
from tests.reference import arealights_ref as ref
from tests.reference import ltc_ref
from tests.reference.brdf_ref import dfg_reference, ggx_brdf_cos

Z = np.array([0.0, 0.0, 1.0])


def sphere(centre, radius):
    return {"centre": np.atleast_2d(np.asarray(centre, np.float64)), "radius": np.atleast_1d(np.float64(radius))}


def quad(centre, hw, hh, tilt=0.0, spin=0.0):
    c = np.asarray(centre, np.float64)
    c = c / np.linalg.norm(c)
    return A.make_quads(c[None], np.array([hw]), np.array([hh]), np.array([tilt]), np.array([spin]))


def direction(elev_cos, phi=0.3):
    s = np.sqrt(1.0 - elev_cos**2)
    return np.array([s * np.cos(phi), s * np.sin(phi), elev_cos])


def gt(kind, brdf, light, nov, alpha, points=2048, shifts=6, seed=5):
    return A.ground_truth(kind, brdf, light, np.atleast_1d(np.float64(nov)), np.atleast_1d(np.float64(alpha)),
                          points, shifts, seed)


# Ground-truth agreement: a randomised-QMC estimate is off by a few of its standard errors; 5 of them
# (fixed seeds, so the check is deterministic) plus a 2e-4 relative allowance for the shift-based
# standard error itself being estimated from only 6 shifts.
def within_gt(value, mean, rel_se, k=5.0, floor=2e-4):
    return abs(value - mean) <= (k * rel_se + floor) * abs(mean)


# ----------------------------------------------------------------------------- BRDF and samplers


def test_ggx_matches_reference():
    # same function, different algebra (division-free V vs G2 / (4 n.v n.l)): rounding only, 1e-12
    rng = np.random.default_rng(1)
    l = A.normalize(rng.normal(size=(500, 3)))
    for nov in (0.05, 0.4, 1.0):
        v = A.view_dir(np.full(500, nov))
        for alpha in (1e-3, 0.1, 0.6, 1.0):
            a = A.ggx_fcos(v, l, alpha)
            b = ggx_brdf_cos(v, l, alpha)
            assert np.allclose(a, b, rtol=1e-12, atol=0.0), (nov, alpha)


def test_vndf_samples_follow_their_pdf():
    # the density integrates to 1 over the sphere (it is a density of l, including l below the
    # horizon): a 256 x 256 Gauss-Legendre rule on the sphere, 1e-3 (the lobe at alpha = 0.2, ~0.4 rad
    # wide, is resolved to that; finer lobes are checked through the albedo test below)
    x, w = ref.leggauss(256)
    z = x
    phi = np.pi * (x + 1.0)
    wphi = np.pi * w
    Zz, P = np.meshgrid(z, phi, indexing="ij")
    s = np.sqrt(1 - Zz**2)
    l = np.stack([s * np.cos(P), s * np.sin(P), Zz], -1)
    for nov in (0.3, 0.9):
        v = np.broadcast_to(A.view_dir(np.array(nov)), l.shape)
        pdf = A.ggx_pdf_l(v, l, 0.2)
        assert abs(np.sum(pdf * np.outer(w, wphi)) - 1.0) < 1e-3, nov
        # samples come out where the pdf says: f cos / pdf = G2 / G1 <= 1 for every sample
        u = np.random.default_rng(2).random((2, 4096))
        vs = np.broadcast_to(A.view_dir(np.array(nov)), (4096, 3))
        ls = A.sample_ggx_vndf(vs, 0.2, u[0], u[1])
        ratio = A.ggx_fcos(vs, ls, 0.2) / A.ggx_pdf_l(vs, ls, 0.2)
        assert np.all(ratio <= 1.0 + 1e-12) and np.all(ratio >= 0.0)


def test_arvo_triangle_sampling_is_uniform_and_inside():
    # points lie in the triangle (all three edge planes), and the sample mean of a smooth function
    # matches its integral / area (first moments: the direction centroid) to the QMC error, 2e-3
    rng = np.random.default_rng(4)
    Av, Bv, Cv = (A.normalize(rng.normal(size=3) + [0, 0, 2.0]) for _ in range(3))
    if np.dot(np.cross(Bv - Av, Cv - Av), Av) < 0:
        Bv, Cv = Cv, Bv
    u1, u2 = A.hammersley(8192)
    p = A.sample_spherical_triangle(*(np.broadcast_to(t, (8192, 3)) for t in (Av, Bv, Cv)), u1, u2)
    for a, b in ((Av, Bv), (Bv, Cv), (Cv, Av)):
        assert np.all(p @ np.cross(a, b) >= -1e-12)
    poly = np.array([Av, Bv, Cv, Cv])  # degenerate 4th vertex: the edge sum of the triangle
    omega = A.solid_angle_triangle(Av, Bv, Cv)
    # int_T l . z dl = pi * form factor (edge sum); the sample mean times omega must match
    want = np.pi * A.edge_sum(poly[None])[0]
    assert abs(np.mean(p[:, 2]) * omega - want) < 2e-3 * want


# ----------------------------------------------------------------------------- closed forms


def test_form_factor_of_hemisphere_covering_polygon_is_one():
    # a square at z = 1 of half-size 1e6 leaves out a band of ~1e-6 rad above the horizon: 1 - O(1e-6)
    big = np.array([[[-1e6, -1e6, 1.0], [1e6, -1e6, 1.0], [1e6, 1e6, 1.0], [-1e6, 1e6, 1.0]]])
    assert abs(A.polygon_form_factor(big)[0] - 1.0) < 1e-5
    # the same square below the surface gives nothing; reversing the orientation negates the sum
    assert A.polygon_form_factor(big * [1, 1, -1]) == 0.0
    assert np.isclose(A.edge_sum(big[:, ::-1])[0], -A.edge_sum(big)[0], rtol=1e-14)


def test_form_factor_matches_surface_quadrature():
    # the edge sum against int_A cos cos / r^2 dA: 1e-9 above the horizon (smooth integrand, 200^2
    # Gauss-Legendre nodes); 2e-4 for straddling quads (the clamp's kink, ~ n^-2 convergence)
    rng = np.random.default_rng(7)
    for i in range(12):
        c = direction(rng.uniform(-0.3, 1.0), rng.uniform(0, 6.28))
        q = quad(c, np.exp(rng.uniform(-3, 0.5)), np.exp(rng.uniform(-3, 0.5)), rng.uniform(-1, 1), rng.uniform(0, 3))
        e = np.pi * A.polygon_form_factor(q)[0]
        want = ref.polygon_irradiance_quadrature(q[0], n=200)
        above = np.all(q[0][:, 2] > 0)
        tol = 1e-9 if above else 2e-4
        assert abs(e - want) <= tol * max(want, 1e-3), (i, q.tolist(), e, want)


def test_form_factor_is_rotation_symmetric_and_vector_irradiance_bounds():
    rng = np.random.default_rng(8)
    for _ in range(20):
        q = quad(direction(rng.uniform(-0.4, 1.0)), rng.uniform(0.05, 2), rng.uniform(0.05, 2), rng.uniform(-1, 1))
        ang = rng.uniform(0, 2 * np.pi)
        R = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
        f = A.polygon_form_factor(q)[0]
        assert np.isclose(A.polygon_form_factor(q @ R.T)[0], f, rtol=1e-12, atol=1e-15)
        # the notes: E = n.e only when the light is wholly above the horizon; clipping removes the
        # negative part below it, so n.e <= E_clipped, with equality above the horizon
        light = {"verts": q}
        nde = np.pi * A.edge_sum(q)[0]
        assert nde <= np.pi * f + 1e-14
        if np.all(q[0][:, 2] >= 0):
            assert np.isclose(A.polygon_vector_irradiance(light)[0], np.pi * f, rtol=1e-12)


def test_horizon_clipping_is_continuous():
    # rotate one rigid quad down through the horizon (about the x axis) in steps of 1e-4 rad. A clip
    # that dropped or doubled a vertex at the crossing would jump by a finite amount; smooth motion
    # moves F (<= 0.06 here) by O(step) per step, so no step may exceed 1e-4
    q0 = quad(direction(0.5, 1.2), 0.4, 0.25, 0.3, 0.5)[0]
    ts = np.arange(0.0, 2.0, 1e-4)
    c, s = np.cos(ts), np.sin(ts)
    R = np.zeros((len(ts), 3, 3))
    R[:, 0, 0] = 1.0
    R[:, 1, 1], R[:, 1, 2], R[:, 2, 1], R[:, 2, 2] = c, s, -s, c
    E = A.polygon_form_factor(np.einsum("tij,kj->tki", R, q0))
    assert E[0] > 0.01 and E[-1] == 0.0 and np.any((E > 0) & (E < 1e-4))
    assert np.max(np.abs(np.diff(E))) < 1e-4


def test_line_integral_matches_quadrature():
    # closed form vs Gauss-Legendre along the segment: 1e-10 (smooth integrand, 128 nodes), also the
    # horizon-clipped form used by the tube approximation (split at the crossing: same 1e-10)
    rng = np.random.default_rng(9)
    for _ in range(20):
        p0 = rng.normal(size=3) + [0, 0, 1.2]
        p1 = rng.normal(size=3) + [0, 0, 1.2]
        want = ref.line_irradiance_quadrature(p0, p1)
        q0, q1, empty = A.clip_segment(p0[None], p1[None])
        got = 0.0 if empty[0] else A.line_integral(q0, q1)[0]
        assert abs(got - want) <= 1e-10 * max(want, 1e-6), (p0, p1, got, want)


def test_sphere_closed_forms():
    # fully visible: pi (r/d)^2 cos(theta) (exact, 1e-14); straddling: Snyder's closed form vs the
    # clipped-cap quadrature (400 x 400 nodes, the horizon cut solved per azimuth). 1e-5 of pi s^2:
    # the quadrature's own error where the cut starts, worst for a large cap centred on the horizon
    # (z = 0, s = 0.95: measured 4.5e-6, -4.9e-6, 2.8e-7 absolute at n = 400, 800, 1600)
    for z in (1.0, 0.7, 0.31):
        c = direction(z)
        s = 0.3
        assert np.isclose(A.sphere_irradiance_exact(z, s), ref.sphere_visible_irradiance(c, s), rtol=1e-14)
    for z in (0.29, 0.1, 0.0, -0.2, -0.5):
        for s in (0.05, 0.3, 0.6, 0.95):
            want = ref.sphere_irradiance_quadrature(z, s)
            got = float(A.sphere_irradiance_exact(z, s))
            assert abs(got - want) <= 1e-5 * np.pi * s * s, (z, s, got, want)


# ----------------------------------------------------------------------------- ground truth


def test_ground_truth_sphere_matches_closed_form():
    rng = np.random.default_rng(10)
    C = 16
    z = rng.uniform(-0.6, 1.0, C)
    s = np.exp(rng.uniform(np.log(0.01), np.log(0.9), C))
    light = {"centre": np.array([direction(zz, p) for zz, p in zip(z, rng.uniform(0, 6, C))]), "radius": s}
    m, rel = A.ground_truth("sphere", "lambert", light, np.full(C, 0.5), np.full(C, 0.1), 2048, 6, 3)
    exact = A.sphere_irradiance_exact(z, s)
    for i in range(C):
        if exact[i] > 0:
            assert within_gt(exact[i], m[i], rel[i]), (z[i], s[i], m[i], exact[i], rel[i])
        else:
            assert m[i] == 0.0


def test_ground_truth_sphere_ggx_matches_cap_quadrature():
    # GGX over a sphere against a deterministic polar quadrature of the cap (256 x 256 nodes; the
    # lobes here, alpha >= 0.09, are smooth on the cap's scale so the rule is converged to < 1e-5):
    # within the estimator's 5 standard errors
    rng = np.random.default_rng(14)
    for _ in range(6):
        nov = rng.uniform(0.2, 1.0)
        rough = rng.uniform(0.3, 1.0)
        m_dir = A.mirror_dir(np.array(nov))
        c = A.normalize(m_dir + rng.uniform(0.0, 0.6) * rng.normal(size=3))
        s = np.exp(rng.uniform(np.log(0.05), np.log(0.8)))
        want = ref.sphere_brdf_quadrature(nov, rough * rough, c, s)
        m, rel = gt("sphere", "ggx", sphere(c, s), nov, rough * rough)
        if want > 1e-4:
            assert within_gt(want, m[0], rel[0]), (nov, rough, c, s, want, m, rel)


def test_ground_truth_polygon_matches_form_factor_and_gnomonic_ggx():
    # Lambert: against the exact edge sum. GGX: against ltc_ref.brdf_polygon, a deterministic polar
    # quadrature around the lobe (converged to < 1e-6 per tests/products/test_ltc.py)
    rng = np.random.default_rng(11)
    for i in range(6):
        nov = rng.uniform(0.2, 1.0)
        rough = rng.uniform(0.2, 0.9)
        alpha = rough * rough
        c = A.mirror_dir(np.array(nov)) if i % 2 else direction(rng.uniform(-0.2, 1.0))
        c = A.normalize(c + 0.3 * rng.normal(size=3))
        q = quad(c, rng.uniform(0.1, 1.5), rng.uniform(0.1, 1.5), rng.uniform(-1, 1), rng.uniform(0, 3))
        light = {"verts": q}
        m, rel = gt("polygon", "lambert", light, nov, alpha)
        e = np.pi * A.polygon_form_factor(q)[0]
        if e > 1e-4:
            assert within_gt(e, m[0], rel[0]), (i, e, m, rel)
        m, rel = gt("polygon", "ggx", light, nov, alpha)
        want = ltc_ref.brdf_polygon(nov, alpha, q[0], 32, 64)
        if want > 1e-4:
            assert within_gt(want, m[0], rel[0]), (i, want, m, rel)


def test_ground_truth_ggx_albedo():
    # a polygon covering the hemisphere turns the estimate into the directional albedo int f cos,
    # which brdf_ref's half-vector quadrature gives to 1e-5
    big = np.array([[[-1e6, -1e6, 1.0], [1e6, -1e6, 1.0], [1e6, 1e6, 1.0], [-1e6, 1e6, 1.0]]])
    for nov, r in ((0.9, 0.2), (0.4, 0.5), (0.15, 0.8)):
        A_, B_, _ = dfg_reference(nov, r)
        m, rel = gt("polygon", "ggx", {"verts": big}, nov, r * r)
        assert within_gt(A_ + B_, m[0], rel[0], floor=1e-3), (nov, r, m, A_ + B_)


def test_ground_truth_capsule_limits():
    # (a) a capsule of length ~0 is a sphere of its radius: against Snyder's closed form
    for z, r in ((0.8, 0.3), (0.1, 0.4), (-0.2, 0.5)):
        c = direction(z)
        ax = A.normalize(np.array([0.3, 1.0, 0.2]))
        light = {"p0": (c - 1e-7 * ax)[None], "p1": (c + 1e-7 * ax)[None], "radius": np.array([r])}
        m, rel = gt("tube", "lambert", light, 0.5, 0.1)
        assert within_gt(A.sphere_irradiance_exact(z, r), m[0], rel[0]), (z, r, m)
    # (b) a thin capsule (r = 1e-3, length ~2) is a thin cylinder: 2 r int (n.x^)+ sin(phi) / |x|^2 dx
    # to first order in r / |x|; the caps add O(pi r^2 / (2 r L)) ~ 1e-3 relative; tolerance 3e-3
    rng = np.random.default_rng(12)
    for _ in range(4):
        c = direction(rng.uniform(0.2, 1.0))
        ax = A.normalize(rng.normal(size=3))
        p0, p1 = c - 1.0 * ax, c + 1.0 * ax
        if np.linalg.norm(np.cross(ax, c)) < 0.2:
            continue
        light = {"p0": p0[None], "p1": p1[None], "radius": np.array([1e-3])}
        m, rel = gt("tube", "lambert", light, 0.5, 0.1, points=4096)
        want = ref.thin_cylinder_irradiance(p0, p1, 1e-3)
        assert abs(m[0] - want) <= (3e-3 + 5 * rel[0]) * want, (m, want, rel)


def test_capsule_hit_and_pdf_consistency():
    # every light-sampled direction, traced back, hits the capsule at the sampled point's distance
    light = {"p0": np.array([[-0.5, 0.2, 1.0]]), "p1": np.array([[0.6, -0.1, 1.3]]), "radius": np.array([0.2])}
    u0, u1 = A.hammersley(2048)
    l, pdf = A.light_sample("tube", light, u0[None], u1[None])
    pdf2 = A.light_pdf("tube", light, l)
    ok = pdf > 0
    assert ok.mean() > 0.3
    assert np.allclose(pdf[ok], pdf2[ok], rtol=1e-9)


# ----------------------------------------------------------------------------- approximations


def test_wrap_reduces_to_lambert_at_zero():
    nol = np.linspace(-1, 1, 101)
    assert np.array_equal(A.wrap(nol, 0.0), np.maximum(nol, 0.0))
    # k = r/d -> 0: the sphere wrap is the point light
    light = sphere(direction(0.6), 1e-12)
    assert np.isclose(A.sphere_wrap(light)[0], A.sphere_point_lambert(light)[0], rtol=1e-9)


def test_point_light_is_exact_for_lambert_above_the_horizon():
    # the notes: a point light is exact for a Lambert surface while the sphere is wholly visible
    for z in (1.0, 0.6, 0.35):
        light = sphere(direction(z), 0.3)
        assert np.isclose(A.sphere_point_lambert(light)[0], A.sphere_irradiance_exact(z, 0.3), rtol=1e-13)
    # and wrong below it (the sphere still lights the surface there)
    light = sphere(direction(-0.1), 0.3)
    assert A.sphere_point_lambert(light)[0] == 0.0 < A.sphere_irradiance_exact(-0.1, 0.3)


def test_tube_line_integral_limits():
    # a thin tube seen broadside: the line form is the cylinder's irradiance up to the dropped
    # sin(phi) (here 1 to 1e-6 at the centre, >= 0.94 over the segment) and the caps: within 4%
    p0, p1 = np.array([-0.2, 0.0, 1.0]), np.array([0.2, 0.0, 1.0])
    light = {"p0": p0[None], "p1": p1[None], "radius": np.array([1e-3])}
    want = ref.thin_cylinder_irradiance(p0, p1, 1e-3)
    got = A.tube_line_lambert(light)[0]
    assert 1.0 <= got / want < 1.04
    # end-on, sin(phi) -> 0 is what the line form leaves out: it overestimates (the measured cost)
    p0, p1 = np.array([0.0, 0.05, 1.0]), np.array([0.0, 0.05, 2.0])
    light = {"p0": p0[None], "p1": p1[None], "radius": np.array([1e-3])}
    assert A.tube_line_lambert(light)[0] > 3.0 * ref.thin_cylinder_irradiance(p0, p1, 1e-3)


def test_closest_points_match_dense_search():
    rng = np.random.default_rng(13)
    for _ in range(5):
        nov = rng.uniform(0.2, 1.0)
        r = A.mirror_dir(np.array(nov))
        c = A.normalize(r + 0.5 * rng.normal(size=3)) * 2.0
        p = A.closest_on_sphere(c[None], np.array([0.3]), r[None])[0]
        want, dist = ref.closest_point_on_sphere_to_ray(c, 0.3, r)
        if dist > 1e-3:  # the ray misses: the surface point nearest it (search grid ~ 2e-3)
            assert np.linalg.norm(p - want) < 5e-3
        p0, p1 = c + rng.normal(size=3) * 0.5, c + rng.normal(size=3) * 0.5
        got = A.closest_on_segment_to_ray(p0[None], p1[None], r[None])[0]
        want = ref.closest_point_on_segment_to_ray(p0, p1, r)
        assert np.linalg.norm(got - want) < 1e-5 * np.linalg.norm(p1 - p0) + 1e-12


def test_representative_point_limits():
    # (a) tiny sphere (r/d = 1e-3) at alpha = 0.25: both sphere approximations become the point light
    # f(l_c) cos pi sin^2 sigma; the truth differs from it to first order in sigma / alpha: 1%
    nov, alpha = 0.7, 0.25
    r = A.mirror_dir(np.array(nov))
    light = sphere(A.normalize(r + [0.1, 0.05, 0.0]), 1e-3)
    m, rel = gt("sphere", "ggx", light, nov, alpha)
    for fn in (A.sphere_representative_point, A.sphere_widening):
        assert abs(fn(light, np.array([nov]), np.array([alpha]))[0] / m[0] - 1.0) < 1e-2, fn.__name__
    # (b) alpha -> 0 at normal incidence, the mirror ray inside the sphere: Karis's normalisation
    # gives sin^2 sigma / (4 alpha'^2) -> 1 = the truth (the albedo), off by ~ 2 alpha / alpha'
    light = sphere([0.0, 0.0, 1.0], 0.3)
    a = 1e-3
    m, rel = gt("sphere", "ggx", light, 1.0, a)
    got = A.sphere_representative_point(light, np.array([1.0]), np.array([a]))[0]
    ap = a + 0.15
    assert abs(got - 0.09 / (4 * ap * ap) * (1 + 0.0)) < 1e-2  # its closed form (G2 ~ 1 at alpha 1e-3)
    assert abs(got / m[0] - 1.0) < 2.5 * 2 * a / ap + 1e-2
    # (c) ... and at grazing view the same construction overshoots by 1 / n.v (the lobe's footprint
    # is stretched by the view, which the isotropic normalisation ignores): the measured failure
    for nov in (0.5, 0.25):
        light = sphere(A.mirror_dir(np.array(nov)) * 1.0, 0.3)
        m, rel = gt("sphere", "ggx", light, nov, a)
        got = A.sphere_representative_point(light, np.array([nov]), np.array([a]))[0]
        assert abs(got / m[0] * nov - 1.0) < 0.05, (nov, got, m)


def test_tube_representative_point_limits():
    # the two limits its normalisation is built on (see the docstring)
    # (a) alpha = 1, a short thin tube: a point light of the capsule's power; the power term uses the
    # broadside area pi r^2 + 2 r l_perp (exact for the cylinder seen broadside): within 3%
    nov = 0.8
    c = A.mirror_dir(np.array(nov))
    t = A.normalize(np.cross(c, [0.0, 1.0, 0.0]))
    light = {"p0": (c - 0.02 * t)[None], "p1": (c + 0.02 * t)[None], "radius": np.array([0.01])}
    m, rel = gt("tube", "ggx", light, nov, 1.0)
    got = A.tube_representative_point(light, np.array([nov]), np.array([1.0]))[0]
    assert abs(got / m[0] - 1.0) < 0.03, (got, m)
    # (b) alpha -> 0 at normal incidence with the mirror ray on the tube: the truth is the albedo ~1;
    # the construction gives it up to the widening's own first-order term 2 alpha / alpha' and the
    # capsule's rectangle-vs-lobe shape (a few %): within 6%
    light = {"p0": np.array([[-0.5, 0.0, 1.0]]), "p1": np.array([[0.5, 0.0, 1.0]]), "radius": np.array([0.1])}
    m, rel = gt("tube", "ggx", light, 1.0, 1e-3)
    got = A.tube_representative_point(light, np.array([1.0]), np.array([1e-3]))[0]
    assert abs(got / m[0] - 1.0) < 0.06, (got, m)


# bake's LTC table at the CI size of evaluate("small") (16 x 16: the fit takes ~0.6 s idle)
LTC_N = 16


@pytest.fixture(scope="module")
def table():
    return A.ltc_table(LTC_N)


def test_ltc_matches_twin_and_lookup(table):
    ltc1, ltc2, _ = table
    n = ltc1.shape[0]
    # at node values the bilinear lookup returns the texel exactly
    a, t = 7, 11
    rough = a / (n - 1)
    nov = 1.0 - (t / (n - 1)) ** 2
    Minv, E = A.ltc_lookup(ltc1, ltc2, np.array([rough]), np.array([nov]))
    assert np.allclose([Minv[0, 0, 0], Minv[0, 2, 0], Minv[0, 0, 2], Minv[0, 2, 2]], ltc1[t, a], rtol=1e-12)
    assert np.isclose(E[0], ltc2[t, a, 0], rtol=1e-12)
    # the vectorised transform / clip / edge sum against ltc_ref's per-polygon version: rounding, 1e-10
    light, nov, alpha, rough = A.configurations("polygon", "ggx", 16, 3)
    got = A.polygon_ltc(light, nov, alpha, LTC_N)
    Minv, E = A.ltc_lookup(ltc1, ltc2, rough, nov)
    for i in range(16):
        want = E[i] * ltc_ref.ltc_polygon(Minv[i], light["verts"][i])
        assert abs(got[i] - want) <= 1e-10 * max(abs(want), 1e-8)


def test_ltc_error_against_ground_truth(table):
    # bake's 16 x 16 table on lights near the lobe (truth >= 5% of the light facing the lobe): LTC
    # reproduces the lobe's shape to a few % (docs/ltc.md: medians < 1% for the 64 table on quads
    # centred on the lobe), interpolation in a 16 table and partial overlaps with the lobe's tail
    # widen it; stated bounds: median 5%, 90th percentile 25% (measured 0.4% / 13%; the 32 table
    # 0.5% / 11%)
    light, nov, alpha, rough = A.configurations("polygon", "ggx", 40, 21)
    m, rel = A.ground_truth("polygon", "ggx", light, nov, alpha, 1024, 4, 1)
    f, _ = A.ground_truth("polygon", "ggx", A.face_lobe("polygon", light, "ggx", nov), nov, alpha, 256, 2, 2)
    keep = m >= 0.05 * f
    err = np.abs(A.polygon_ltc(light, nov, alpha, LTC_N) - m)[keep] / m[keep]
    assert keep.sum() >= 15
    assert np.median(err) < 0.05 and np.percentile(err, 90) < 0.25, np.sort(err)


def test_evaluate_small():
    out = A.evaluate("small")
    json.dumps(out)
    names = {(a["name"], a["light"]) for a in out["approximations"]}
    assert len(names) == len(A.APPROXIMATIONS)
    for a in out["approximations"]:
        for k in ("median", "p90", "max"):
            assert np.isfinite(a["error"][k]) and a["error"][k] >= 0.0
        assert a["seconds_per_shade"] > 0.0
    gt_ = out["ground_truth"]
    # the integrator's own error: validated against the closed forms and far below the
    # approximations' errors (the clipped form factor is exact, so its row measures the integrator)
    assert gt_["self_error"]["median"] < 5e-3
    assert gt_["validation"]["sphere_lambert_vs_closed_form"]["p90"] < 5e-3
    rows = {(a["name"], a["light"]): a for a in out["approximations"]}
    assert rows[("form_factor_clipped", "polygon")]["error"]["p90"] < 1e-2
    for a in out["approximations"]:
        assert sum(h["count"] for h in a["by_horizon"].values()) == a["configs"]
    # exact above the horizon by the maths (point light for a Lambert sphere, n.e for a polygon):
    # their measured error there is the ground truth's (p90 < 5e-3); straddling, they lose or keep
    # the wrong part (p90 > 0.1)
    for key in (("point_light", "sphere"), ("vector_irradiance", "polygon")):
        h = rows[key]["by_horizon"]
        assert h["above"]["p90"] < 5e-3 and h["straddling"]["p90"] > 0.1, (key, h)
    for key in (("representative_point", "sphere"), ("line_integral", "tube"), ("ltc", "polygon"),
                ("roughness_widening", "sphere"), ("wrap_sin_sigma", "sphere")):
        assert rows[key]["error"]["p90"] > 10 * gt_["self_error"]["median"], key
