"""Fast paths against the general definitions they replace (property / accuracy tests, no timings).

Lat-long SH projection (kernels/sh.py `make_project_latlong`): per-row azimuthal Fourier sums must
give the texel quadrature sum_t Y_i(M d_t) L_t omega_t itself, for every order, odd and even widths,
any frame, and the same bits for any thread count.
"""

import numpy as np
import pytest

from bake.envmap import EnvMap
from bake.products import irradiance as I


def latlong_quadrature(data, order, M):
    """float64 sum_t Y_i(M d_t) L_t omega_t with the texel-centre directions computed in float64."""
    _, h, w, _ = data.shape
    theta = np.pi * (np.arange(h) + 0.5) / h
    phi = 2.0 * np.pi * ((np.arange(w) + 0.5) / w - 0.5)
    T, P = np.meshgrid(theta, phi, indexing="ij")
    d = np.stack([np.sin(T) * np.sin(P), np.cos(T), -np.sin(T) * np.cos(P)], axis=-1).reshape(-1, 3)
    omega = EnvMap("latlong", data).solid_angles().reshape(-1, 1)
    return (I.sh_basis(d @ np.asarray(M).T, order) * omega).T @ data.reshape(-1, 3).astype(np.float64)


def random_rotation(seed):
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


@pytest.mark.parametrize("h,w", [(1, 1), (1, 2), (2, 3), (7, 13), (32, 64), (33, 66)])
def test_latlong_path_is_the_texel_quadrature(h, w):
    data = (np.random.default_rng(h * 100 + w).random((1, h, w, 3)) * 5).astype(np.float32)
    env = EnvMap("latlong", data)
    for frame in ("yup", "zup", "rh", random_rotation(w)):
        M = I.frame_matrix(frame)
        for order in (1, 2, 3, 4):
            got = I.sh_project(env, order, frame)
            ref = latlong_quadrature(data, order, M)
            err = np.abs(got - ref).max() / np.abs(ref).max()
            # same sum, float64 throughout (float32 radiance is exact in float64): rounding only
            assert err < 1e-12, f"{h}x{w} order {order} frame {frame}: {err:.3g}"


def test_latlong_path_matches_texel_table_path():
    data = (np.random.default_rng(9).random((1, 48, 96, 3)) ** 3 * 20).astype(np.float32)
    env = EnvMap("latlong", data)
    for order in (2, 4):
        a = I.sh_project(env, order, "zup")
        b = I.project_texels(env, "sh", order, "zup")
        # the table path reads float32 directions: 1e-6 relative of the largest coefficient
        assert np.abs(a - b).max() <= 1e-6 * np.abs(b).max()


def test_latlong_rotation_frame_equals_rotated_directions():
    """A frame is a change of variables: projecting in frame M equals the band-wise SH rotation
    of the world-frame coefficients (fitted here from point values, exact for each band)."""
    data = (np.random.default_rng(11).random((1, 24, 48, 3))).astype(np.float32)
    env = EnvMap("latlong", data)
    M = random_rotation(3)
    world = I.sh_project(env, 4)
    framed = I.sh_project(env, 4, M)
    q = np.random.default_rng(0).normal(size=(400, 3))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    # Y(M d) = R Y(d): solve for R by least squares on random points
    R = np.linalg.lstsq(I.sh_basis(q, 4), I.sh_basis(q @ M.T, 4), rcond=None)[0].T
    assert np.abs(framed - R @ world).max() < 1e-9 * np.abs(world).max()


@pytest.mark.parametrize("w", [64, 65])
def test_latlong_thread_count_invariant(monkeypatch, w):
    env = EnvMap("latlong", np.random.default_rng(w).random((1, 40, w, 3)).astype(np.float32))
    monkeypatch.setenv("BAKE_THREADS", "1")
    one = [I.sh_project(env, o, "zup") for o in (1, 2, 3, 4)]
    monkeypatch.setenv("BAKE_THREADS", "2")
    two = [I.sh_project(env, o, "zup") for o in (1, 2, 3, 4)]
    for a, b in zip(one, two):
        assert np.array_equal(a, b)


def test_latlong_extreme_range_finite():
    data = np.full((1, 8, 16, 3), 1e-38, np.float32)
    data[0, 3, 5] = 3e38
    L = I.sh_project(EnvMap("latlong", data), 4)
    assert np.isfinite(L).all()


# ----------------------------------------------------------------------- DFG quadrature (kernels/dfg.py)
def test_dfg_error_falls_with_nodes():
    """Product Gauss-Legendre: more nodes, smaller error (geometric, not 1/N) against the float64
    reference at grazing and smooth texels; n = 16 (the default) already inside the 1e-4 bar."""
    from bake.products import dfg
    from tests.reference.brdf_ref import dfg_reference

    nov = np.array([0.5 / 128, 0.03, 0.4, 0.99])
    r = np.array([0.5 / 128, 0.1, 0.5, 0.95])
    A, B, C = dfg_reference(nov[None, :], r[:, None])
    errs = []
    for samples in (3 * 8 * 8, 3 * 16 * 16, 3 * 24 * 24):
        a, b, c = dfg.dfg_values(nov, r, samples)
        errs.append(max(np.abs(a - A).max(), np.abs(b - B).max(), (np.abs(c - C) / np.maximum(C, 1.0)).max()))
    assert errs[2] < errs[0] and errs[1] <= 1e-4, errs


def test_dfg_uniform_white_furnace_limits():
    """n.v = 0: G2/G1 = 1 wherever l is above the horizon, which is every visible normal, so
    A + B = 1 exactly for any roughness (the quadrature's weights must sum to the cap measure)."""
    from bake.products import dfg

    A, B, _ = dfg.dfg_values(np.array([0.0]), np.linspace(0.05, 1.0, 9), 768, cloth=False)
    assert np.abs(A + B - 1.0).max() < 2e-6, A + B
