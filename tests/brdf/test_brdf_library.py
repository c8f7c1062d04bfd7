"""The BRDF and sampling library: kernels/brdf.py (warp, float32) against bake.brdf (numpy,
float64) and both against the independent twin tests/reference/brdf_ref.py (written from the
papers' definitions), then the properties every term and every sampler must have:

- D normalisation: int D (n.h) dh = 1 (GGX, Charlie); each pdf integrates to 1 over the sphere;
- G1 in [0, 1], G1 = 1 / (1 + Lambda), G2 / G1 and V consistent with G2, G2 and V reciprocal;
- sample -> pdf consistency: pdf(sample(u)) |d omega / d u| = 1 (the Jacobian by central
  differences of the sampler, float64);
- invert(sample(u)) = u, in float64 and in warp;
- a chi-square goodness-of-fit test of every warp sampler (Mitsuba 3's `chi2.py` recipe): the
  sampled directions binned over (cos theta, phi), the expected count of each bin the reference
  pdf integrated over it, Pearson's statistic with the bins of expected count < 5 pooled.

Quadrature: composite Gauss-Legendre in z = cos(theta) on panels graded geometrically towards
both z = 1 (narrow GGX lobes) and z = 0 (narrow Charlie lobes), and in phi.
"""

import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss
from scipy import stats

from bake import brdf, runtime
from tests.reference import brdf_ref as ref

ROUGHNESS = (0.05, 0.3, 1.0)
VIEW_DEG = (0.0, 45.0, 80.0)

# float32 against float64 (warp against bake.brdf): each term is a chain of at most ~20
# float32 operations (eps 6e-8 each) on well-conditioned inputs, and pow(x, k) multiplies the
# relative error of x by k = 1 / (2 alpha) <= 10 for the alpha >= 0.05 used for Charlie here.
RTOL32 = 2e-5
# Unit vectors from float32 samplers: a few float32 ulps of 1, amplified by the stretch 1/alpha
# of the visible-normal map (alpha >= 0.01 in the comparison).
ATOL32_VEC = 2e-5
# Round trips through float32 sampler + inverse: the inverse divides by alpha (VNDF) and by
# s = 0.5 (1 + vh.z) >= 0.5; the worst measured |du| over the cases below is ~1e-5.
ATOL32_U = 1e-4


# ---------------------------------------------------------------------------- warp side
@pytest.fixture(scope="module")
def wk():
    """The warp kernels of this file, built once: `terms` evaluates every term, `sampler` runs
    one sampler (by kind) and its inverse and pdf."""
    wp = runtime.warp()
    from bake.kernels import brdf as K

    @wp.kernel(module="unique", enable_backward=False)
    def terms(cos_a: wp.array(dtype=float), cos_b: wp.array(dtype=float), alpha: wp.array(dtype=float),
              out: wp.array2d(dtype=float)):
        i = wp.tid()
        a = cos_a[i]
        b = cos_b[i]
        al = alpha[i]
        out[i, 0] = K.ggx_d(a, al)
        out[i, 1] = K.ggx_lambda(a, al)
        out[i, 2] = K.ggx_g1(a, al)
        out[i, 3] = K.ggx_g2(a, b, al)
        out[i, 4] = K.ggx_v(a, b, al)
        out[i, 5] = K.ggx_g2_over_g1(a, b, al)
        out[i, 6] = K.charlie_d(a, al)
        out[i, 7] = K.neubelt_v(a, b)
        out[i, 8] = K.ggx_lobe_nv(a, al)
        out[i, 9] = K.charlie_lobe_nv(a, al)
        out[i, 10] = K.ggx_dcos_cos2(b, al)
        out[i, 11] = K.charlie_dcos_cos2(b, al)

    @wp.kernel(module="unique", enable_backward=False)
    def sampler(kind: int, v: wp.vec3, alpha: float, u: wp.array(dtype=wp.vec2), h_out: wp.array(dtype=wp.vec3),
                u_out: wp.array(dtype=wp.vec2), pdf_out: wp.array(dtype=float)):
        i = wp.tid()
        p = u[i]
        h = wp.vec3(0.0)
        back = wp.vec2(0.0)
        pdf = float(0.0)
        if kind == 0:
            h = K.ggx_vndf_sample(v, alpha, p[0], p[1])
            back = K.ggx_vndf_invert(v, h, alpha)
            pdf = K.ggx_vndf_pdf(v, h, alpha)
        elif kind == 1:
            h = K.ggx_dcos_sample(alpha, p[0], p[1])
            back = K.ggx_dcos_invert(h, alpha)
            pdf = K.ggx_dcos_pdf(h, alpha)
        elif kind == 2:
            h = K.charlie_dcos_sample(alpha, p[0], p[1])
            back = K.charlie_dcos_invert(h, alpha)
            pdf = K.charlie_dcos_pdf(h, alpha)
        else:
            h = K.cosine_sample(p[0], p[1])
            back = K.cosine_invert(h)
            pdf = K.cosine_pdf(h)
        h_out[i] = h
        u_out[i] = back
        pdf_out[i] = pdf

    return wp, terms, sampler


KINDS = {"ggx_vndf": 0, "ggx_dcos": 1, "charlie_dcos": 2, "cosine": 3}


def run_sampler(wk, kind, v, alpha, u):
    wp, _, sampler = wk
    n = len(u)
    ua = wp.array(np.ascontiguousarray(u, np.float32), dtype=wp.vec2, device="cpu")
    h = wp.zeros(n, dtype=wp.vec3, device="cpu")
    back = wp.zeros(n, dtype=wp.vec2, device="cpu")
    pdf = wp.zeros(n, dtype=float, device="cpu")
    wp.launch(sampler, dim=n, inputs=[KINDS[kind], wp.vec3(*[float(x) for x in v]), float(alpha), ua, h, back, pdf],
              device="cpu")
    return h.numpy().astype(np.float64), back.numpy().astype(np.float64), pdf.numpy().astype(np.float64)


# ---------------------------------------------------------------------------- numpy side
def np_sample(kind, v, alpha, u1, u2):
    if kind == "ggx_vndf":
        return brdf.ggx_vndf_sample(np.broadcast_to(v, u1.shape + (3,)), alpha, u1, u2)
    if kind == "ggx_dcos":
        return brdf.ggx_dcos_sample(alpha, u1, u2)
    if kind == "charlie_dcos":
        return brdf.charlie_dcos_sample(alpha, u1, u2)
    return brdf.cosine_sample(u1, u2)


def np_pdf(kind, v, alpha, h):
    if kind == "ggx_vndf":
        return brdf.ggx_vndf_pdf(np.broadcast_to(v, h.shape), h, alpha)
    if kind == "ggx_dcos":
        return brdf.ggx_dcos_pdf(h, alpha)
    if kind == "charlie_dcos":
        return brdf.charlie_dcos_pdf(h, alpha)
    return brdf.cosine_pdf(h)


def np_invert(kind, v, alpha, h):
    if kind == "ggx_vndf":
        return brdf.ggx_vndf_invert(np.broadcast_to(v, h.shape), h, alpha)
    if kind == "ggx_dcos":
        return brdf.ggx_dcos_invert(h, alpha)
    if kind == "charlie_dcos":
        return brdf.charlie_dcos_invert(h, alpha)
    return brdf.cosine_invert(h)


def ref_pdf(kind, v, alpha, h):
    if kind == "ggx_vndf":
        return ref.ggx_vndf_pdf(np.broadcast_to(v, h.shape), h, alpha)
    if kind == "ggx_dcos":
        return ref.ggx_dcos_pdf(h, alpha)
    if kind == "charlie_dcos":
        return ref.charlie_dcos_pdf(h, alpha)
    return ref.cosine_pdf(h)


def view(deg):
    t = np.radians(deg)
    return np.array([np.sin(t), 0.0, np.cos(t)])


def alpha_of(r):
    return brdf.roughness_to_alpha(r)


CASES = ([("ggx_vndf", r, d) for r in ROUGHNESS for d in VIEW_DEG] + [("ggx_dcos", r, 0.0) for r in ROUGHNESS]
         + [("charlie_dcos", r, 0.0) for r in ROUGHNESS] + [("cosine", 1.0, 0.0)])
CASE_IDS = [f"{k}-r{r}-v{d:g}" for k, r, d in CASES]


# ---------------------------------------------------------------------------- quadrature
def _panels(edges, order=8):
    """Gauss-Legendre nodes and weights of `order` per panel between consecutive `edges`."""
    x, w = leggauss(order)
    a, b = edges[:-1, None], edges[1:, None]
    return (0.5 * (b - a) * (x + 1.0) + a).ravel(), (0.5 * (b - a) * w).ravel()


def z_edges(extra=()):
    """Panel edges on [0, 1] graded towards both ends (widths down to 1e-13), plus `extra`."""
    g = np.geomspace(1e-13, 0.5, 90)
    return np.unique(np.concatenate([[0.0, 0.5, 1.0], g, 1.0 - g, np.asarray(extra, np.float64)]))


def sphere_nodes(z_lo=0.0, extra=(), phi_panels=64):
    """Nodes (M, 3) and weights (M,) of int over the (upper) sphere in (z, phi); z in [z_lo, 1]."""
    e = z_edges(extra)
    z, wz = _panels(e[e >= z_lo] if z_lo >= 0.0 else np.concatenate([[-1.0], e]))
    phi, wphi = _panels(np.linspace(0.0, 2.0 * np.pi, phi_panels + 1))
    Z, P = np.meshgrid(z, phi, indexing="ij")
    s = np.sqrt(np.maximum(1.0 - Z * Z, 0.0))
    return np.stack([s * np.cos(P), s * np.sin(P), Z], axis=-1).reshape(-1, 3), np.outer(wz, wphi).ravel()


# ---------------------------------------------------------------------------- terms: twins
def test_terms_numpy_match_the_reference_twin():
    rng = np.random.default_rng(0)
    a = rng.uniform(0.02, 1.0, 4000)
    b = rng.uniform(0.02, 1.0, 4000)
    al = rng.uniform(0.003, 1.0, 4000)
    np.testing.assert_allclose(brdf.ggx_d(a, al), ref.ggx_d(a, al), rtol=1e-12)
    np.testing.assert_allclose(brdf.ggx_lambda(a, al), ref.ggx_lambda(a, al), rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(brdf.ggx_g1(a, al), ref.ggx_g1(a, al), rtol=1e-12)
    np.testing.assert_allclose(brdf.ggx_g2(a, b, al), ref.smith_g2_correlated(a, b, al), rtol=1e-12)
    np.testing.assert_allclose(brdf.ggx_v(a, b, al), ref.smith_g2_correlated(a, b, al) / (4.0 * a * b), rtol=1e-12)
    np.testing.assert_allclose(brdf.ggx_g2_over_g1(a, b, al), ref.smith_g2_correlated(a, b, al) / ref.ggx_g1(a, al),
                               rtol=1e-12)
    ac = np.maximum(al, 0.05)
    np.testing.assert_allclose(brdf.charlie_d(a, ac), ref.charlie_d(a, ac), rtol=1e-12)
    np.testing.assert_allclose(brdf.neubelt_v(a, b), ref.neubelt_v(a, b), rtol=1e-14)
    # the N = V = R lobes are pi D c and ~ D c (up to one constant per alpha)
    c = rng.uniform(0.0, 1.0, 4000)
    cos_h = np.sqrt(0.5 * (1.0 + c))
    np.testing.assert_allclose(brdf.ggx_lobe_nv(c, al), np.pi * ref.ggx_d(cos_h, al) * c, rtol=1e-12)
    for alpha in (0.05, 0.3, 1.0):
        ratio = brdf.charlie_lobe_nv(c, alpha) / (ref.charlie_d(cos_h, alpha) * c)
        np.testing.assert_allclose(ratio, ratio[0], rtol=1e-10)


def test_terms_warp_match_numpy(wk):
    wp, terms, _ = wk
    rng = np.random.default_rng(1)
    n = 5000
    a = rng.uniform(0.02, 1.0, n)
    b = rng.uniform(0.02, 0.98, n)
    al = rng.uniform(0.05, 1.0, n)
    out = wp.zeros((n, 12), dtype=float, device="cpu")
    f32 = [wp.array(x.astype(np.float32), dtype=float, device="cpu") for x in (a, b, al)]
    wp.launch(terms, dim=n, inputs=[*f32, out], device="cpu")
    got = out.numpy().astype(np.float64)
    a, b, al = (x.astype(np.float32).astype(np.float64) for x in (a, b, al))  # the inputs warp saw
    want = [brdf.ggx_d(a, al), brdf.ggx_lambda(a, al), brdf.ggx_g1(a, al), brdf.ggx_g2(a, b, al), brdf.ggx_v(a, b, al),
            brdf.ggx_g2_over_g1(a, b, al), brdf.charlie_d(a, al), brdf.neubelt_v(a, b), brdf.ggx_lobe_nv(a, al),
            brdf.charlie_lobe_nv(a, al), brdf.ggx_dcos_cos2(b, al), brdf.charlie_dcos_cos2(b, al)]
    names = ["ggx_d", "ggx_lambda", "ggx_g1", "ggx_g2", "ggx_v", "ggx_g2_over_g1", "charlie_d", "neubelt_v",
             "ggx_lobe_nv", "charlie_lobe_nv", "ggx_dcos_cos2", "charlie_dcos_cos2"]
    for j, (name, w) in enumerate(zip(names, want)):
        # Lambda -> 0 at n.w -> 1: its absolute error is what float32 leaves of sqrt(1 + x) - 1
        atol = 1e-6 if name == "ggx_lambda" else 0.0
        # Charlie: sin^2 = 1 - cos^2 (or 1 - c) carries eps32 / sin^2 relative error, which the power
        # 1 / (2 alpha) multiplies: compared where sin^2 >= 0.19 (cos <= 0.9), i.e. <= 10 eps32 / 0.19
        sel = a <= 0.9 if name.startswith("charlie") and name != "charlie_dcos_cos2" else slice(None)
        np.testing.assert_allclose(got[sel, j], w[sel], rtol=RTOL32, atol=atol, err_msg=name)


# ---------------------------------------------------------------------------- terms: properties
@pytest.mark.parametrize("alpha", [0.0025, 0.09, 0.5, 1.0])
def test_ggx_d_is_normalised(alpha):
    d, w = sphere_nodes(phi_panels=1)
    assert abs(np.sum(brdf.ggx_d(d[:, 2], alpha) * d[:, 2] * w) - 1.0) < 1e-9


@pytest.mark.parametrize("alpha", [0.0025, 0.09, 0.5, 1.0])
def test_charlie_d_is_normalised(alpha):
    d, w = sphere_nodes(phi_panels=1)
    assert abs(np.sum(brdf.charlie_d(d[:, 2], alpha) * d[:, 2] * w) - 1.0) < 1e-9


def test_smith_terms_bounds_and_reciprocity():
    c = np.linspace(0.0, 1.0, 401)
    A, B, Al = np.meshgrid(c, c, [1e-4, 0.0025, 0.09, 0.5, 1.0], indexing="ij")
    g1 = brdf.ggx_g1(A, Al)
    assert np.all((g1 >= 0.0) & (g1 <= 1.0 + 1e-15))
    pos = A > 1e-3
    np.testing.assert_allclose(g1[pos], 1.0 / (1.0 + brdf.ggx_lambda(A[pos], Al[pos])), rtol=1e-12)
    g2 = brdf.ggx_g2(A, B, Al)
    both = (A > 1e-3) & (B > 1e-3)  # at n.w = 0 Lambda's guard leaves G2 ~ 1e-6 where G1 = 0
    assert np.all((g2 >= 0.0) & (g2 <= 1.0))
    assert np.all(g2[both] <= np.minimum(g1, brdf.ggx_g1(B, Al))[both] + 1e-12)
    np.testing.assert_allclose(g2, brdf.ggx_g2(B, A, Al), rtol=1e-15)
    ok = (A > 0.0) & (B > 0.0)
    with np.errstate(divide="ignore"):  # n.v = n.l = 0 is a pole of V, excluded by `ok`
        np.testing.assert_array_equal(brdf.ggx_v(A, B, Al)[ok], brdf.ggx_v(B, A, Al)[ok])
        np.testing.assert_array_equal(brdf.neubelt_v(A, B)[ok], brdf.neubelt_v(B, A)[ok])
    big = ok & (A > 1e-2) & (B > 1e-2)
    np.testing.assert_allclose(brdf.ggx_v(A[big], B[big], Al[big]), g2[big] / (4.0 * A[big] * B[big]), rtol=1e-12)


# ---------------------------------------------------------------------------- samplers: properties
@pytest.mark.parametrize("kind,roughness,view_deg", CASES, ids=CASE_IDS)
def test_pdf_integrates_to_one(kind, roughness, view_deg):
    d, w = sphere_nodes(z_lo=-1.0, phi_panels=64)
    v, alpha = view(view_deg), alpha_of(roughness)
    assert abs(np.sum(np_pdf(kind, v, alpha, d) * w) - 1.0) < 2e-6
    assert abs(np.sum(ref_pdf(kind, v, alpha, d) * w) - 1.0) < 2e-6


@pytest.mark.parametrize("kind,roughness,view_deg", CASES, ids=CASE_IDS)
def test_sample_pdf_jacobian_and_round_trip(kind, roughness, view_deg):
    """pdf(h(u)) |dh/du1 x dh/du2| = 1 (a density per steradian times the area the unit square's
    element maps to), by central differences; and invert(sample(u)) = u."""
    rng = np.random.default_rng(7)
    u1, u2 = rng.uniform(0.02, 0.98, (2, 2000))
    v, alpha = view(view_deg), alpha_of(roughness)
    e = 1e-6
    d1 = (np_sample(kind, v, alpha, u1 + e, u2) - np_sample(kind, v, alpha, u1 - e, u2)) / (2 * e)
    d2 = (np_sample(kind, v, alpha, u1, u2 + e) - np_sample(kind, v, alpha, u1, u2 - e)) / (2 * e)
    h = np_sample(kind, v, alpha, u1, u2)
    jac = np.linalg.norm(np.cross(d1, d2), axis=-1)
    # central differences: O(e^2) truncation and ~1e-16 / e rounding of each derivative
    np.testing.assert_allclose(np_pdf(kind, v, alpha, h) * jac, 1.0, rtol=2e-5)
    b1, b2 = np_invert(kind, v, alpha, h)
    np.testing.assert_allclose(b1, u1, atol=1e-9)
    np.testing.assert_allclose(b2, u2, atol=1e-9)


@pytest.mark.parametrize("kind,roughness,view_deg", CASES, ids=CASE_IDS)
def test_warp_samplers_match_numpy(wk, kind, roughness, view_deg):
    rng = np.random.default_rng(11)
    u = rng.uniform(0.01, 0.99, (4000, 2)).astype(np.float32)
    v, alpha = view(view_deg), alpha_of(roughness)
    v32 = v.astype(np.float32).astype(np.float64)
    a32 = float(np.float32(alpha))
    h, back, pdf = run_sampler(wk, kind, v32, a32, u)
    u64 = u.astype(np.float64)
    want = np_sample(kind, v32, a32, u64[:, 0], u64[:, 1])
    if alpha >= 0.01:
        np.testing.assert_allclose(h, want, atol=ATOL32_VEC)
    else:  # alpha = 0.0025: h is within ~alpha of n; compare its tangential part relatively
        np.testing.assert_allclose(h[:, :2], want[:, :2], atol=ATOL32_VEC * alpha / 0.01)
    np.testing.assert_allclose(back, u64, atol=ATOL32_U)
    # The pdf in float32 at the float32 h, against float64 at the same h. GGX's D takes cos(theta_h):
    # t = cos^2 (a^2 - 1) + 1 ~ a^2 + sin^2 cancels in float32 near the peak, a relative error up
    # to ~eps32 / a^2 (measured 2.7e-3 at alpha = 0.0025, where a^2 = 6e-6).
    rtol = 1e-4 + (2.0 ** -23 / a32 ** 2 if kind.startswith("ggx") else 0.0)
    np.testing.assert_allclose(pdf, np_pdf(kind, v32, a32, h), rtol=rtol)


# ---------------------------------------------------------------------------- chi-square
SAMPLES = 200_000
Z_BANDS = 12  # bands of cos(theta), equal expected mass each (placed from the reference pdf)
PHI_BINS = 16
MIN_EXPECTED = 5.0  # bins expected to hold fewer samples are pooled into one (Pearson's rule of thumb)
SIGNIFICANCE = 1e-2  # over the whole family of cases, by Sidak's correction:
SIDAK = 1.0 - (1.0 - SIGNIFICANCE) ** (1.0 / len(CASES))


def z_band_edges(pdf_fn):
    """cos(theta) edges of Z_BANDS bands of equal reference mass (from the quadrature)."""
    d, w = sphere_nodes(z_lo=-1.0, phi_panels=32)
    mass = pdf_fn(d) * w
    z = d[:, 2]
    order = np.argsort(z, kind="stable")
    cdf = np.cumsum(mass[order])
    cdf /= cdf[-1]
    q = np.interp(np.arange(1, Z_BANDS) / Z_BANDS, cdf, z[order])
    lo = -1.0 if np.any(mass[z < 0.0] > 0.0) else 0.0
    return np.unique(np.concatenate([[lo], q, [1.0]]))


def expected_counts(pdf_fn, zed, n):
    """n x the reference pdf integrated over each (cos theta, phi) bin: (bands, PHI_BINS)."""
    e = z_edges(zed)
    e = e[(e >= zed[0]) & (e <= zed[-1])] if zed[0] >= 0.0 else np.unique(np.concatenate([[-1.0], e, zed]))
    z, wz = _panels(e)
    band = np.clip(np.searchsorted(zed, z, side="right") - 1, 0, len(zed) - 2)
    phi, wphi = _panels(np.linspace(0.0, 2.0 * np.pi, 4 * PHI_BINS + 1))
    pbin = np.minimum((phi / (2.0 * np.pi) * PHI_BINS).astype(int), PHI_BINS - 1)
    Z, P = np.meshgrid(z, phi, indexing="ij")
    s = np.sqrt(np.maximum(1.0 - Z * Z, 0.0))
    d = np.stack([s * np.cos(P), s * np.sin(P), Z], axis=-1)
    m = pdf_fn(d) * np.outer(wz, wphi)
    out = np.zeros((len(zed) - 1, PHI_BINS))
    np.add.at(out, (band[:, None].repeat(len(phi), 1), pbin[None, :].repeat(len(z), 0)), m)
    return out * n


def chi2_test(h, pdf_fn):
    """(p-value, dof) of Pearson's chi-square of directions h (N, 3) against the density pdf_fn."""
    zed = z_band_edges(pdf_fn)
    exp = expected_counts(pdf_fn, zed, len(h))
    phi = np.mod(np.arctan2(h[:, 1], h[:, 0]), 2.0 * np.pi)
    # cos(theta) from the tangential part, in float64: a float32 h.z near 1 is quantised in steps
    # of 6e-8, coarser than a narrow GGX lobe's bands (alpha^2 = 6e-6 at roughness 0.05), while
    # h.x, h.y keep their relative precision. Every sampler here returns the upper hemisphere.
    z = np.sqrt(np.maximum(1.0 - h[:, 0] ** 2 - h[:, 1] ** 2, 0.0))
    zb = np.clip(np.searchsorted(zed, z, side="right") - 1, 0, len(zed) - 2)
    pb = np.minimum((phi / (2.0 * np.pi) * PHI_BINS).astype(int), PHI_BINS - 1)
    obs = np.zeros_like(exp)
    np.add.at(obs, (zb, pb), 1.0)
    e, o = exp.ravel(), obs.ravel()
    low = e < MIN_EXPECTED
    e = np.concatenate([e[~low], [e[low].sum()]]) if low.any() else e
    o = np.concatenate([o[~low], [o[low].sum()]]) if low.any() else o
    keep = e > 0.0
    assert not np.any(o[~keep]), "samples where the pdf is 0"
    e, o = e[keep], o[keep]
    stat = np.sum((o - e) ** 2 / e)
    dof = len(e) - 1
    return float(stats.chi2.sf(stat, dof)), dof


@pytest.mark.parametrize("kind,roughness,view_deg", CASES, ids=CASE_IDS)
def test_chi2_goodness_of_fit(wk, kind, roughness, view_deg):
    """Each warp sampler against the reference pdf (not the library's own) at significance
    SIGNIFICANCE over all CASES (Sidak: each case must reach p >= SIDAK ~ 6.3e-4)."""
    rng = np.random.default_rng(CASES.index((kind, roughness, view_deg)))
    u = rng.random((SAMPLES, 2), dtype=np.float32)
    v, alpha = view(view_deg), alpha_of(roughness)
    h, _, _ = run_sampler(wk, kind, v, alpha, u)
    v32 = v.astype(np.float32).astype(np.float64)
    a32 = float(np.float32(alpha))
    p, dof = chi2_test(h, lambda d: ref_pdf(kind, v32, a32, d))
    print(f"chi2 {kind} roughness={roughness} view={view_deg}: p = {p:.3g} (dof {dof})")
    assert p >= SIDAK, f"{kind} at roughness {roughness}, view {view_deg} deg: p = {p:.3g} < {SIDAK:.3g}"


@pytest.mark.parametrize("kind,alpha,wrong", [("ggx_dcos", 0.09, 0.1), ("ggx_vndf", 0.3, 0.33),
                                              ("charlie_dcos", 0.3, 0.33)])
def test_chi2_rejects_a_wrong_pdf(wk, kind, alpha, wrong):
    """The harness has power: samples of alpha tested against the pdf of an alpha 10 % off fail."""
    rng = np.random.default_rng(3)
    u = rng.random((SAMPLES, 2), dtype=np.float32)
    v = view(45.0)
    h, _, _ = run_sampler(wk, kind, v, alpha, u)
    p, _ = chi2_test(h, lambda d: ref_pdf(kind, v, wrong, d))
    assert p < 1e-6
