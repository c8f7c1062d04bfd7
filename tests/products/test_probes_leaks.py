"""Placement, the octahedral tiles, the leak remedies and the shader's reading of a volume
(bake/products/probes: grid.py, octa.py, leaks.py, shade.py), each as a property or against a
numpy twin."""

import math

import numpy as np
import pytest

from bake.errors import ConfigError
from bake.products.probes import leaks, octa, shade
from bake.products.probes.grid import Grid, corners, grid_over
from bake.products.probes.trace import Gatherer
from bake.scene import generate
from bake.scene import lighting as Lt
from bake.scene.rays import Tracer


def test_grid_covers_the_box_centred():
    g = grid_over([-3, 0, -1.5], [3, 2.5, 1.5], 0.5, 10_000)
    assert g.counts == (13, 6, 7)
    P = g.positions()
    assert np.allclose(P.min(0) + P.max(0), [0, 2.5, 0])  # centred on the box
    assert np.allclose(P[1] - P[0], [0.5, 0, 0]) and np.allclose(P[13] - P[0], [0, 0.5, 0])  # x fastest
    one = grid_over([1, 2, 3], [1.2, 2, 3.1], 1.0, 10)  # a one-probe volume
    assert one.counts == (1, 1, 1) and np.allclose(one.positions(), [[1.1, 2, 3.05]])
    with pytest.raises(ConfigError, match="max_probes"):
        grid_over([0, 0, 0], [10, 10, 10], 0.1, 1000)
    with pytest.raises(ConfigError, match="spacing"):
        grid_over([0, 0, 0], [1, 1, 1], 0.0, 10)


def test_trilinear_corners_reproduce_linear_fields():
    """Trilinear weights sum to 1 and interpolate any affine field exactly inside the grid; a
    one-probe axis reads its probe; points outside clamp to the border cells."""
    g = Grid(np.array([0.5, -1.0, 2.0]), 0.25, (4, 1, 3))
    P = g.positions()
    f = P @ np.array([1.0, 0.0, -2.0]) + 3.0  # affine in x, z; the y axis has one probe
    x = np.random.default_rng(0).uniform([0.5, -3, 2.0], [1.25, 3, 2.5], (200, 3))
    idx, w = corners(g, x)
    assert np.allclose(w.sum(1), 1.0)
    assert np.allclose((w * f[idx]).sum(1), x @ np.array([1.0, 0.0, -2.0]) + 3.0)


def test_octahedral_border_is_the_fold():
    """Each border texel is the interior texel that is its neighbour on the sphere: its centre,
    continued one texel past the edge, folds onto that texel's centre."""
    n = 6
    tiles = np.arange(n * n, dtype=float).reshape(1, n, n, 1)
    b = octa.with_border(tiles)[0, ..., 0]
    for r in range(n + 2):
        for c in range(n + 2):
            if 1 <= r <= n and 1 <= c <= n:
                continue
            x, z = 2 * (c - 1 + 0.5) / n - 1, 2 * (r - 1 + 0.5) / n - 1  # outside [-1, 1] on a side
            # the octahedron's square wraps by reflection through the edge's midpoint
            if abs(x) > 1:
                x, z = math.copysign(2, x) - x, -z
            if abs(z) > 1:
                x, z = -x, math.copysign(2, z) - z
            cc, rr = int((x + 1) / 2 * n), int((z + 1) / 2 * n)
            assert b[r, c] == tiles[0, rr, cc, 0], (r, c)


def test_octahedral_round_trip_and_bilinear_constant():
    d = octa.texel_directions(8).reshape(-1, 3)
    x, z = octa.square(d)
    c = np.floor((x + 1) / 2 * 8).astype(int)
    r = np.floor((z + 1) / 2 * 8).astype(int)
    assert np.array_equal(r * 8 + c, np.arange(64))  # each texel's direction maps back into it
    const = octa.with_border(np.full((3, 8, 8, 2), 1.5))
    u = np.random.default_rng(1).normal(size=(3, 3))
    assert np.allclose(octa.sample(const, u), 1.5)  # constant in -> constant out


def test_chebyshev_bound():
    assert shade.chebyshev(np.array([0.5]), np.array([1.0]), np.array([1.1]))[0] == 1.0  # nearer than the mean
    r, mu, var = 2.0, 1.0, 0.04
    assert shade.chebyshev(np.array([r]), np.array([mu]), np.array([var + mu * mu]))[0] == pytest.approx(
        (var / (var + (r - mu) ** 2)) ** 3)


def test_dilation_fills_from_valid_neighbours():
    counts = (4, 3, 2)
    N = 24
    rng = np.random.default_rng(2)
    vals = rng.uniform(size=(N, 2, 3))
    valid = np.ones(N, bool)
    valid[[5, 6, 17]] = False
    (out,), dil, passes = leaks.dilate([vals], valid, counts)
    assert passes == 1 and dil.tolist() == (~valid).tolist()
    assert np.array_equal(out[valid], vals[valid])  # valid probes untouched
    nb = leaks.neighbours(counts)
    for k in (5, 6, 17):  # twin: the mean of the valid ones among the 26 around
        m = [j for j in nb[k] if j >= 0 and valid[j]]
        assert np.allclose(out[k], vals[m].mean(0))
    const = np.full((N, 3), 2.0)
    (c2,), _, _ = leaks.dilate([const], valid, counts)
    assert np.all(c2 == 2.0)  # constant in -> constant out
    only = np.zeros(N, bool)
    only[0] = True  # one valid probe reaches everything after enough passes
    (c3,), d3, p3 = leaks.dilate([const * np.arange(N)[:, None]], only, counts)
    assert d3.sum() == N - 1 and p3 == 3 and np.all(c3 == 0.0)
    (c4,), d4, _ = leaks.dilate([const], np.zeros(N, bool), counts)  # nothing valid: nothing filled
    assert not d4.any() and np.all(c4 == 2.0)


def _geometry(V, F):
    tr = Tracer(V, F)

    def ctx():
        return Lt.tracing_context(tr)

    g = Gatherer(ctx, rays=256, samples=256, irradiance_res=4, distance_res=4, max_distance=4.0, distance_rays=1,
                 geometry_only=True)
    return g.run


def test_relocation_moves_probes_out_of_a_wall_and_off_surfaces():
    """A solid slab x in [-0.05, 0.05] (outward faces) and a floor y = 0 (facing up): a probe in the
    slab leaves it through its nearest face; a probe on the floor moves up to min_distance; a probe
    in free space stays."""
    Vs, Fs, _ = generate.box_faces([-0.05, -1, -1], [0.05, 1, 1])
    Vf, Ff, _ = generate.quad_grid([-3, 0, -3], [0, 0, 6], [6, 0, 0])
    V = np.concatenate([Vs, Vf])
    F = np.concatenate([Fs, Ff + len(Vs)])
    geo = _geometry(V, F)
    P = np.array([[0.01, 0.5, 0.0], [1.0, 0.0, 0.3], [1.5, 0.7, 0.2]])
    off, runs = leaks.relocate(geo, P, np.arange(3), threshold=0.25, min_distance=0.1, max_offset=0.45, iterations=4)
    g = geo(P + off, np.arange(3))
    assert g.backface[0] <= 0.25 and abs((P + off)[0, 0]) >= 0.05 + 0.09  # out of the slab, ~min_distance clear
    assert off[1, 1] == pytest.approx(0.1, abs=0.01) and abs(off[1, 0]) < 0.02  # up off the floor
    assert np.all(off[2] == 0.0)
    assert np.all(np.abs(off) <= 0.45)


def test_shader_weights_drop_invalid_and_hidden_probes():
    """Two probes on either side of a wall, one lit (E = 1 everywhere) and one dark: a point on the
    dark side reads the dark one once the visibility test rejects the other."""
    g = Grid(np.array([-0.5, 0.0, 0.0]), 1.0, (2, 1, 1))
    m = 4
    # probe 0 at x = -0.5 sees the wall at x = 0 (0.5 m) toward +x, far elsewhere
    d = octa.texel_directions(m).reshape(-1, 3)
    mu0 = np.where(d[:, 0] > 0.5, 0.5 / np.maximum(d[:, 0], 1e-9), 3.0)
    mom0 = np.stack([mu0, mu0 ** 2 + 1e-4], -1).reshape(m, m, 2)
    mom1 = np.stack([np.full(m * m, 3.0), np.full(m * m, 9.0)], -1).reshape(m, m, 2)
    sh = np.zeros((2, 9, 3))
    sh[0, 0] = 1.0 / (math.pi * 0.5 / math.sqrt(math.pi))  # E = pi L00 Y00 = 1
    vol = {"grid": g, "sh": sh, "valid": np.array([True, True]), "positions": g.positions(),
           "moments": octa.with_border(np.stack([mom0, mom1])), "irradiance": octa.with_border(np.zeros((2, 2, 2, 3))),
           "normal_bias": 0.0}
    x = np.array([[0.25, 0.0, 0.0]])
    n = np.array([[0.0, 1.0, 0.0]])
    assert shade.evaluate(vol, x, n, visibility=False)[0, 0] == pytest.approx(0.25)  # trilinear: 1/4 of the lit one
    assert shade.evaluate(vol, x, n, visibility=True)[0, 0] < 1e-6
    vol["valid"] = np.array([False, True])
    assert shade.evaluate(vol, x, n, visibility=False)[0, 0] == 0.0
    vol["valid"] = np.array([False, False])
    assert shade.evaluate(vol, x, n, visibility=False)[0, 0] == 0.0  # nothing to read: no light, no NaN


def test_sh_irradiance_of_a_direction_is_the_addition_theorem():
    """Radiance SH of a delta of irradiance E from l (L_lm = E Y_lm(l)) read at n: by the addition
    theorem sum_m Y_lm(l) Y_lm(n) = (2l + 1) / (4 pi) P_l(l . n), so E(n) = E sum_l A_l (2l + 1) /
    (4 pi) P_l(c) = E (1/4 + c/2 + 5/32 (3 c^2 - 1)) for L2 and E (1/4 + c/2) for L1 (c = l . n):
    written from Legendre polynomials, not from the code's SH constants."""
    from bake.products.irradiance import sh_basis

    rng = np.random.default_rng(4)
    l = rng.normal(size=(50, 3))
    l /= np.linalg.norm(l, axis=1, keepdims=True)
    n = rng.normal(size=(50, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    E = 3.0
    L = E * sh_basis(l, 2)[:, :, None] * np.array([1.0, 0.5, 0.25])
    c = np.sum(l * n, axis=1)
    want2 = E * (0.25 + c / 2 + 5.0 / 32.0 * (3 * c * c - 1))
    want1 = E * (0.25 + c / 2)
    assert np.allclose(shade.sh_irradiance_at(L, n)[:, 0], want2, rtol=1e-12, atol=1e-12)
    assert np.allclose(shade.sh_irradiance_at(L[:, :4], n)[:, 0], want1, rtol=1e-12, atol=1e-12)
    assert np.allclose(shade.sh_irradiance_at(L, n)[:, 2], 0.25 * want2, rtol=1e-12)
