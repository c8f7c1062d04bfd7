"""Lightmap bases (bake/scene/bases.py): what HL2, SH L1 and AHD store and reconstruct
for known incident radiance -- a single direction and a uniform sky -- against closed forms, the
same through the integrator, energy never created, the AHD errors' calibration, the shader
forms, and the twins (tests/reference/irradiance_ref.hl2, lightmap_ref.sh_l1_basis)."""

import json
import math

import numpy as np
import pytest

from bake.errors import ConfigError
from bake.scene import bases as B
from bake.scene import lighting as Lt
from bake.scene.model import Light
from tests.reference import irradiance_ref
from tests.reference import lightmap_ref as R

SQ3 = math.sqrt(3.0)


def frame():
    """A tilted surface with a non-trivial tangent frame: rows t, b, n (world)."""
    n = np.array([0.3, 0.9, -0.2])
    n /= np.linalg.norm(n)
    t = np.cross([0.0, 0.0, 1.0], n)
    t /= np.linalg.norm(t)
    return np.stack([t, np.cross(n, t), n])


def project(basis, wt, ww, weights):
    """P_j = sum_q weights_q g_j(w_q) (RGB weights (Q, 3)) -> the fit with no group spread."""
    G = basis.kernels(wt, ww)  # (Q, J)
    P = np.einsum("qj,qc->jc", G, weights)[None]
    return basis.fit(P, np.zeros_like(P), np.repeat(P[:, None], 2, axis=1))


def hemisphere_normals(tbn, n=400, seed=0):
    """Random tangent-space normals n' with n'_z > 0, and their world directions."""
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:, 2] = np.abs(v[:, 2])
    return v, v @ tbn


# --------------------------------------------------------------------------- the AHD rule
def test_ahd_rule_integrates_the_hemisphere():
    """sum w_j f(n'_j) = int_H f for cos^k (k <= 5, Gauss-Legendre with 3 nodes) and x^2, y^2 (8
    azimuths are exact for trigonometric degree < 8)."""
    N, w = B.ahd_rule()
    assert len(N) == B.AHD_RINGS * B.AHD_AZIMUTHS
    assert np.allclose(np.linalg.norm(N, axis=1), 1.0) and (N[:, 2] > 0).all()
    for k in range(6):
        assert abs((w * N[:, 2] ** k).sum() - 2 * math.pi / (k + 1)) < 1e-12, k
    for i in (0, 1):  # int_H x^2 = int_H y^2 = 2 pi / 3
        assert abs((w * N[:, i] ** 2).sum() - 2 * math.pi / 3) < 1e-12


# --------------------------------------------------------------------------- a single direction
DIRECTIONS = [np.array([0.0, 0.0, 1.0]), np.array([0.5, -0.3, 0.81]), np.array([-0.7, 0.2, 0.3]), np.array([0.1, 0.95, 0.05])]


@pytest.mark.parametrize("k", range(len(DIRECTIONS)))
def test_single_direction_closed_forms(k):
    """A delta sun of E_perp from tangent direction omega (through the integrator: one exact sample):
      irradiance  E = E_perp omega_z
      HL2         E_j = E_perp max(m_j . omega, 0); E(n') = sum d_j(n') E_j (irradiance_ref.hl2)
      SH L1       L_i = E_perp Y_i(omega world); linear E(n') = E_perp (1/4 + n'.omega / 2);
                  Geomerics E(n') = E_perp ((1 + n'.omega) / 2)^3 (r = 1: p = 3, a = 0)
      AHD         A = 0, D = E_perp, h = omega: E(n') = E_perp max(n'.omega, 0), exact."""
    tbn = frame()
    wt = DIRECTIONS[k] / np.linalg.norm(DIRECTIONS[k])
    ww = wt @ tbn
    Ep = np.array([3.0, 2.0, 1.0])
    sun = Light("directional", "sun", Ep / 3.0, 3.0, direction=-ww)
    s = Lt.surface_points(np.zeros((1, 3)), tbn[2][None], t=tbn[0][None], b=tbn[1][None])
    g = Lt.gather(s, R.BruteTracer(), bases=("hl2", "sh_l1", "ahd"), lights=[sun])
    f = g.fits
    assert np.allclose(f["irradiance"].coeffs["E"][0], Ep * wt[2], rtol=1e-12)
    m = np.array([[-1 / math.sqrt(6), 1 / math.sqrt(2), 1 / SQ3], [-1 / math.sqrt(6), -1 / math.sqrt(2), 1 / SQ3],
                  [math.sqrt(2 / 3), 0.0, 1 / SQ3]])  # McTaggart 2004, written out
    Ek = Ep[None] * np.maximum(m @ wt, 0.0)[:, None]
    assert np.allclose(f["hl2"].coeffs["E"][0], Ek, rtol=1e-12, atol=1e-12)
    nt, nw = hemisphere_normals(tbn)
    for j in range(0, len(nt), 37):
        got = B.HL2().reconstruct(f["hl2"].coeffs, nt[j])
        assert np.allclose(got[0], irradiance_ref.hl2(Ek, nt[j:j + 1])[0], rtol=1e-12, atol=1e-12)
    L = f["sh_l1"].coeffs["L"][0]
    assert np.allclose(L, R.sh_l1_basis(ww)[:, None] * Ep, rtol=1e-12, atol=1e-14)
    sh = B.SHL1()
    c = nw @ ww
    for j in range(0, len(nw), 37):
        coeffs = {"L": L[None]}
        assert np.allclose(sh.reconstruct(coeffs, nw[j]), Ep * (0.25 + 0.5 * c[j]), rtol=1e-12)
        assert np.allclose(sh.reconstruct(coeffs, nw[j], "geomerics"), Ep * ((1 + c[j]) / 2) ** 3, rtol=1e-9)
    A, D, h = (f["ahd"].coeffs[x][0] for x in "ADh")
    assert np.allclose(h, wt, atol=1e-12)
    assert np.allclose(D, Ep, rtol=1e-12) and np.allclose(A, 0.0, atol=1e-12 * Ep.max())
    for fit in f.values():
        for e in fit.errors.values():
            assert (e == 0).all()  # one deterministic sample: no error


# --------------------------------------------------------------------------- a uniform sky
def test_uniform_sky_closed_forms():
    """Uniform radiance L over H(n) (a Gauss-Legendre hemisphere rule, 96 x 192; the clamped
    cosines' kinks limit it to ~1e-5):
      HL2    E_k = pi L (1 + 1/sqrt 3) / 2 (the sky view factor of a plane tilted 54.7 deg); the
             flat normal reads mean E_k = 0.789 pi L, Valve's basis' known loss
      SH L1  linear E(n') = pi L (1 + cos theta') / 2, exact (this field's irradiance is linear)
      AHD    h = n, A = D = pi L / 2: exact for theta' <= 90 deg
      Geomerics at the flat normal: R0 = pi L / 2, r = 1/2: E = 7/6 pi L (an over-read of
             hemispherical data)."""
    tbn = frame()
    Lsky = np.array([0.5, 1.0, 2.0])
    d, w = R.hemisphere_rule(96, 192)
    wts = w[:, None] * Lsky
    ww = d @ tbn
    hl2 = project(B.HL2(), d, ww, wts)
    Ek = math.pi * (1 + 1 / SQ3) / 2 * Lsky
    assert abs(R.hl2_uniform_sky(math.acos(1 / SQ3)) - math.pi * (1 + 1 / SQ3) / 2) < 1e-15
    assert np.allclose(hl2.coeffs["E"][0], Ek, rtol=1e-5)
    flat = B.HL2().reconstruct(hl2.coeffs, np.array([0.0, 0.0, 1.0]))[0]
    assert np.allclose(flat, Ek, rtol=1e-5)  # d_k = 1/3 each
    assert abs(flat[0] / (math.pi * Lsky[0]) - (1 + 1 / SQ3) / 2) < 1e-5
    sh = project(B.SHL1(), d, ww, wts)
    nt, nw = hemisphere_normals(tbn)
    want = math.pi * Lsky * ((1 + nt[:, 2]) / 2)[:, None]
    for j in range(0, len(nw), 41):
        assert np.allclose(B.SHL1().reconstruct(sh.coeffs, nw[j])[0], want[j], rtol=1e-9)
    geo = B.SHL1().reconstruct(sh.coeffs, tbn[2], "geomerics")[0]
    assert np.allclose(geo, 7.0 / 6.0 * math.pi * Lsky, rtol=1e-9)
    ahd = project(B.AHD(), d, ww, wts)
    assert np.allclose(ahd.coeffs["h"][0], [0.0, 0.0, 1.0], atol=1e-12)
    # E(n'_j) kernels are clamped cosines too: the rule's kinks again (1e-5)
    assert np.allclose(ahd.coeffs["A"][0], math.pi * Lsky / 2, rtol=1e-5)
    assert np.allclose(ahd.coeffs["D"][0], math.pi * Lsky / 2, rtol=1e-5)


def test_uniform_sky_through_the_integrator():
    """The same closed forms through `gather` (a uniform environment, no occluders, MIS with 4096
    + 1024 samples): HL2 E_k, the SH coefficients (L00 = 2 pi L Y00, L1 along n = pi L sqrt(3 /
    4 pi)) and AHD's A, D within 1 % and 4 SE; the SH coefficients across n vanish (within 4 SE)."""
    tbn = frame()
    Lsky = np.array([0.5, 1.0, 2.0])
    env = Lt.Environment(np.broadcast_to(Lsky, (16, 32, 3)))
    s = Lt.surface_points(np.zeros((1, 3)), tbn[2][None], t=tbn[0][None], b=tbn[1][None])
    g = Lt.gather(s, R.BruteTracer(), bases=("hl2", "sh_l1", "ahd"), environment=env,
                  samples=Lt.Samples(surface=4096, environment=1024))
    f = g.fits

    def close(got, want, se, what):
        err = np.abs(got - want)
        assert (err <= 0.01 * np.abs(want)).all(), (what, err / np.abs(want))
        assert (err <= 4 * se).all(), (what, err, se)

    Ek = math.pi * (1 + 1 / SQ3) / 2 * Lsky
    close(f["hl2"].coeffs["E"][0], np.broadcast_to(Ek, (3, 3)), f["hl2"].errors["E"][0], "hl2")
    L = f["sh_l1"].coeffs["L"][0]
    Lerr = f["sh_l1"].errors["L"][0]
    k0, k1 = 0.5 / math.sqrt(math.pi), math.sqrt(3 / (4 * math.pi))
    close(L[0], 2 * math.pi * k0 * Lsky, Lerr[0], "L00")
    l1 = np.stack([L[3], L[1], L[2]])  # (x, y, z) x RGB, world
    close(tbn[2] @ l1, math.pi * k1 * Lsky, np.sqrt((tbn[2] ** 2) @ np.stack([Lerr[3], Lerr[1], Lerr[2]]) ** 2), "L1 along n")
    for axis in tbn[:2]:
        across = axis @ l1
        se = np.sqrt((axis**2) @ np.stack([Lerr[3], Lerr[1], Lerr[2]]) ** 2)
        assert (np.abs(across) <= 4 * se + 1e-3 * math.pi * k1 * Lsky).all()
    close(f["ahd"].coeffs["A"][0], math.pi * Lsky / 2, f["ahd"].errors["A"][0] + 1e-3 * Lsky, "A")
    close(f["ahd"].coeffs["D"][0], math.pi * Lsky / 2, f["ahd"].errors["D"][0] + 1e-3 * Lsky, "D")


# --------------------------------------------------------------------------- energy
@pytest.mark.parametrize("seed", range(6))
def test_energy_is_never_created(seed):
    """Random fields on H(n) (a uniform sky plus 1-4 delta lights in random directions): at 400
    random normals n' in H(n) no basis reconstructs more than the integrand's bound int L dw
    (Sum E_perp + 2 pi L_sky, since cos <= 1): HL2 <= max_k E_k <= bound, linear SH <= 3/4 bound,
    Geomerics <= bound, AHD <= bound; and none is negative beyond rounding except linear SH,
    whose ringing is bounded by -1/4 bound."""
    rng = np.random.default_rng(seed)
    tbn = frame()
    d, w = R.hemisphere_rule(48, 96)
    Lsky = rng.uniform(0, 1, 3) * rng.choice([0.0, 1.0])
    k = rng.integers(1, 5)
    dirs = rng.normal(size=(k, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dirs[:, 2] = np.abs(dirs[:, 2]) + 1e-3
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    Ep = rng.uniform(0, 10, (k, 3))
    wt = np.concatenate([d, dirs])
    wts = np.concatenate([w[:, None] * Lsky, Ep])
    ww = wt @ tbn
    bound = Ep.sum(0) + 2 * math.pi * Lsky
    nt, nw = hemisphere_normals(tbn, seed=seed)
    tol = 1e-9 * bound.max()
    hl2 = project(B.HL2(), wt, ww, wts)
    Eh = np.stack([B.HL2().reconstruct(hl2.coeffs, x)[0] for x in nt])
    assert (Eh <= hl2.coeffs["E"][0].max(axis=0) + tol).all() and (Eh <= bound + tol).all() and (Eh >= -tol).all()
    sh = project(B.SHL1(), wt, ww, wts)
    lin = np.stack([B.SHL1().reconstruct(sh.coeffs, x)[0] for x in nw])
    geo = np.stack([B.SHL1().reconstruct(sh.coeffs, x, "geomerics")[0] for x in nw])
    assert (lin <= 0.75 * bound + tol).all() and (lin >= -0.25 * bound - tol).all()
    assert (geo <= bound + tol).all() and (geo >= -tol).all()
    ahd = project(B.AHD(), wt, ww, wts)
    Ea = B.AHD().reconstruct({k_: v.repeat(len(nt), axis=0) for k_, v in ahd.coeffs.items()}, nt)
    assert (Ea <= bound + tol).all()


# --------------------------------------------------------------------------- AHD
def test_ahd_is_consistent_with_the_scalar_irradiance_and_its_errors_are_calibrated():
    """A + D h_z = E(n) to rounding (the fit's constraint); over 20 independent runs (i.i.d.
    samples) the spread of A and D matches their reported group errors (ratio within [0.5, 1.8]:
    a 16-group error estimate has 15 dof, the 20-run spread 19)."""
    from tests.products.test_lightmap_lighting import procedural_sky

    V, F = R.open_top_box(1.0, 1.0)
    tracer = R.BruteTracer(V, F)
    env = Lt.Environment(procedural_sky(16))
    s = Lt.surface_points(np.array([[0.3, 0.0, -0.2]]), np.array([[0.0, 1.0, 0.0]]))
    runs = [Lt.gather(s, tracer, bases=("ahd",), environment=env, samples=Lt.Samples(surface=256, environment=256),
                      sampler="random", seed=k).fits for k in range(20)]
    for f in runs:
        A, D, h = (f["ahd"].coeffs[x][0] for x in "ADh")
        assert np.allclose(A + D * h[2], f["irradiance"].coeffs["E"][0], rtol=1e-12)
    for key in ("A", "D"):
        vals = np.array([f["ahd"].coeffs[key][0, 1] for f in runs])
        se = np.mean([f["ahd"].errors[key][0, 1] for f in runs])
        assert 0.5 < vals.std(ddof=1) / se < 1.8, (key, vals.std(ddof=1), se)


# --------------------------------------------------------------------------- conventions
def test_sh_basis_and_shader_constants():
    """The SH kernels are bake's R&H basis (= the definitions in lightmap_ref.sh_l1_basis and the
    Legendre twin irradiance_ref.sh_basis); shader_constants dotted with (n, 1) give E / pi."""
    d = np.random.default_rng(1).normal(size=(50, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    G = B.SHL1().kernels(None, d)
    assert np.allclose(G, R.sh_l1_basis(d), rtol=1e-14)
    assert np.allclose(G, irradiance_ref.sh_basis(d, 1), rtol=1e-12, atol=1e-14)
    L = np.random.default_rng(2).normal(size=(7, 4, 3))
    C = B.shader_constants(L)  # (N, 3 channels, 4)
    n = d[:7]
    E = B.SHL1().reconstruct({"L": L}, n)
    assert np.allclose(np.einsum("ncx,nx->nc", C[..., :3], n) + C[..., 3], E / math.pi, rtol=1e-12)


def test_geomerics_guards():
    """No light -> 0; an isotropic field (no gradient) -> c0; never NaN, never negative."""
    c0 = np.array([[0.0, 1.0, 2.0]])
    c = np.zeros((1, 3, 3))
    E = B.geomerics(c0, c, np.array([[0.0, 1.0, 0.0]]))
    assert np.array_equal(E, c0)
    c[0, :, 2] = [0.0, 5.0, 0.0]  # a gradient larger than a non-negative field allows (noise)
    E = B.geomerics(c0, c, np.array([[0.0, -1.0, 0.0]]))
    assert np.isfinite(E).all() and (E >= 0).all()


def test_conventions_are_serialisable_and_names_checked():
    s = Lt.surface_points(np.zeros((1, 3)), np.array([[0.0, 1.0, 0.0]]))
    g = Lt.gather(s, R.BruteTracer(), bases="hl2,sh_l1,ahd",
                  lights=[Light("directional", "sun", np.ones(3), 1.0, direction=np.array([0.0, -1.0, 0.0]))])
    assert list(g.fits) == list(B.BASES)
    for fit in g.fits.values():
        json.dumps(fit.convention)
        assert fit.convention["basis"] == fit.basis
    with pytest.raises(ConfigError):
        B.make(["hl3"])
    with pytest.raises(ConfigError):
        B.SHL1("cubic")
