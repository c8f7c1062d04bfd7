"""The probe estimators (bake/products/probes/trace.py) against float64 numpy twins written from the
maths: SH L2 and octahedral irradiance of an environment (a texel quadrature), delta lights with
shadows (exact), one diffuse bounce in a closed box (a direction quadrature of the walls'
radiance), the back-face share and the distance moments of a box (ray-box distances), and
bit-identical results for any batch size and thread count."""

import math

import numpy as np
import pytest

from bake.products.probes import trace
from bake.products.probes.trace import Gatherer
from bake.scene import generate
from bake.scene import lighting as Lt
from bake.scene.model import Light
from bake.scene.rays import Tracer

# Real SH of Ramamoorthi & Hanrahan 2001 (their eq. 3: 0.282095, 0.488603, 1.092548, 0.315392,
# 0.546274), in closed form here.
K0, K1 = 0.5 / math.sqrt(math.pi), math.sqrt(3 / (4 * math.pi))
K2, K3, K4 = 0.5 * math.sqrt(15 / math.pi), 0.25 * math.sqrt(5 / math.pi), 0.25 * math.sqrt(15 / math.pi)


def sh9(d):
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    return np.stack([K0 * np.ones_like(x), K1 * y, K1 * z, K1 * x, K2 * x * y, K2 * y * z, K3 * (3 * z * z - 1),
                     K2 * x * z, K4 * (x * x - y * y)], axis=-1)


def octa_dirs(n):
    """Texel-centre directions of bake's octahedral map (centre +Y, u along +X, v along +Z)."""
    out = np.zeros((n, n, 3))
    for r in range(n):
        for c in range(n):
            x, z = 2 * (c + 0.5) / n - 1, 2 * (r + 0.5) / n - 1
            y = 1 - abs(x) - abs(z)
            if y < 0:
                x, z = (1 - abs(z)) * math.copysign(1, x), (1 - abs(x)) * math.copysign(1, z)
            v = np.array([x, y, z])
            out[r, c] = v / np.linalg.norm(v)
    return out


def gatherer(tracer, *, rays=256, env=None, lights=(), emissive=None, bounces=0, albedo=None, res=6, dres=8,
             drays=4, max_distance=10.0, workers=1, geometry_only=False):
    def ctx():
        s = Lt.Samples(surface=rays, environment=rays, area=rays, sun=rays, emissive=rays)
        return Lt.tracing_context(tracer, environment=env, lights=lights, emissive=emissive, samples=s,
                                  bounces=bounces, albedo=albedo)

    return Gatherer(ctx, rays=rays, samples=rays, irradiance_res=res, distance_res=dres, max_distance=max_distance,
                    distance_rays=drays, workers=workers, geometry_only=geometry_only)


def empty_tracer():
    return Tracer(np.zeros((0, 3)), np.zeros((0, 3), np.int64))


def env_image(H=32):
    """A smooth lat-long with a bright patch: L = 1 + 0.6 cos(theta) + 0.4 sin(theta) cos(phi), and a
    4 x 4 texel patch 20x brighter (importance sampling has something to find)."""
    W = 2 * H
    th = (np.arange(H) + 0.5) * math.pi / H
    ph = 2 * math.pi * ((np.arange(W) + 0.5) / W - 0.5)
    T, P = np.meshgrid(th, ph, indexing="ij")
    L = 1 + 0.6 * np.cos(T) + 0.4 * np.sin(T) * np.cos(P)
    img = np.stack([L, 0.5 * L, 2 * L], axis=-1)
    img[6:10, 40:44] *= 20.0
    return img


def env_quadrature(img, fn, sub=8):
    """sum_texels L_t int_texel fn(w) dw by sub x sub points per texel, uniform in (cos theta, phi)
    (equal solid angle each): the integral of the piecewise-constant environment."""
    H, W = img.shape[:2]
    acc = 0.0
    for a in range(sub):
        for b in range(sub):
            ct = np.cos(np.arange(H) * math.pi / H)
            cb = np.cos((np.arange(H) + 1) * math.pi / H)
            c = ct + (a + 0.5) / sub * (cb - ct)  # cos theta, uniform inside the row
            phi = 2 * math.pi * ((np.arange(W) + (b + 0.5) / sub) / W - 0.5)
            C, P = np.meshgrid(c, phi, indexing="ij")
            S = np.sqrt(1 - C * C)
            d = np.stack([S * np.sin(P), C, -S * np.cos(P)], axis=-1)  # bake's lat-long frame
            dw = (2 * math.pi / W) * (ct - cb)[:, None] / (sub * sub)
            f = fn(d)  # (H, W, J)
            acc = acc + np.einsum("hwj,hwc,hw->jc", f, img, np.broadcast_to(dw, (H, W)))
    return acc


def test_environment_sh_and_octahedral_irradiance_match_the_quadrature():
    img = env_image()
    env = Lt.Environment(img)
    g = gatherer(empty_tracer(), rays=1024, env=env)
    r = g.run(np.array([[0.0, 0.0, 0.0], [5.0, -2.0, 1.0]]), np.arange(2))
    want_sh = env_quadrature(img, sh9)
    dirs = octa_dirs(6).reshape(-1, 3)
    want_E = env_quadrature(img, lambda d: np.maximum(d @ dirs.T, 0.0))
    for p in range(2):  # no geometry: the same radiance at every position
        # tolerance: 5 standard errors (stated by the estimator) + 1e-3 of the quadrature's scale
        # (its error from the sub-grid is ~1e-4 of it)
        tol = 5 * r.sh_error[p] + 1e-3 * np.abs(want_sh).max()
        assert (np.abs(r.sh[p] - want_sh) <= tol).all(), (r.sh[p] - want_sh) / tol
        E = r.irradiance[p].reshape(-1, 3)
        tolE = 5 * r.irradiance_error[p].reshape(-1, 3) + 1e-3 * want_E.max()
        assert (np.abs(E - want_E) <= tolE).all()
    assert r.backface.tolist() == [0.0, 0.0]


def test_uniform_sky_gives_pi_L_everywhere_and_only_L00():
    """Constant in -> constant out: L00 = 2 sqrt(pi) L, every other coefficient 0, E(n) = pi L."""
    env = Lt.Environment(np.full((8, 16, 3), 0.75))
    r = gatherer(empty_tracer(), rays=64, env=env).run(np.zeros((1, 3)), np.arange(1))
    assert np.allclose(r.sh[0, 0], 2 * math.sqrt(math.pi) * 0.75, rtol=1e-12)
    # the higher coefficients: the MC mean of a zero-mean function, within 5 SE
    assert (np.abs(r.sh[0, 1:]) <= 5 * r.sh_error[0, 1:] + 1e-12).all()
    assert (np.abs(r.irradiance[0] - math.pi * 0.75) <= 5 * r.irradiance_error[0]).all()


def _quad(lo, hi, y, facing_up):
    p, f, n = generate.quad_grid([lo, y, lo], [hi - lo, 0, 0], [0, 0, hi - lo]) if not facing_up else \
        generate.quad_grid([lo, y, lo], [0, 0, hi - lo], [hi - lo, 0, 0])
    return p, f


def test_point_light_and_sun_are_exact_and_shadowed():
    I, h = 100.0, 2.0
    point = Light("point", "bulb", np.array([1.0, 0.5, 0.25]), I, position=np.array([0.0, h, 0.0]))
    sun = Light("directional", "sun", np.ones(3), 1000.0, direction=np.array([0.0, 0.0, -1.0]))  # travels -z
    r = gatherer(empty_tracer(), rays=8, lights=[point, sun]).run(np.array([[0.0, 0.0, 0.0]]), np.arange(1))
    want = I / h**2 * np.outer(sh9(np.array([0.0, 1.0, 0.0])), [1.0, 0.5, 0.25]) \
        + 1000.0 * np.outer(sh9(np.array([0.0, 0.0, 1.0])), np.ones(3))  # the sun is seen toward +z
    assert np.allclose(r.sh[0], want, rtol=1e-12, atol=1e-12)
    assert np.all(r.sh_error[0] == 0.0)  # delta lights: no variance
    # a quad at y = 1 shadows the bulb, and nothing shadows the sun
    p, f = _quad(-1.0, 1.0, 1.0, facing_up=False)
    r2 = gatherer(Tracer(p, f), rays=8, lights=[point, sun]).run(np.array([[0.0, 0.0, 0.0]]), np.arange(1))
    assert np.allclose(r2.sh[0], 1000.0 * np.outer(sh9(np.array([0.0, 0.0, 1.0])), np.ones(3)), rtol=1e-12)


def ray_box(o, d, lo, hi):
    """Distance from o inside the box [lo, hi] to its boundary along unit d (slab method)."""
    with np.errstate(divide="ignore"):
        t = np.where(d > 0, (hi - o) / d, np.where(d < 0, (lo - o) / d, np.inf))
    return t.min(axis=-1)


def test_one_bounce_in_a_closed_box_matches_the_walls_radiance():
    """A point light at the centre of a closed grey box (inward faces, albedo rho): bounces = 1
    means the probe sees the walls with L = rho / pi x E_direct(y), E_direct = I cos / r^2."""
    lo, hi, rho, I = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0]), 0.6, 50.0
    V, F, _ = generate.box_faces(lo, hi, inward=True)
    tr = Tracer(V, F)
    c = np.zeros(3)
    light = Light("point", "bulb", np.ones(3), I, position=c)
    probe = np.array([0.3, -0.2, 0.1])
    g = gatherer(tr, rays=2048, lights=[light], bounces=1, albedo=lambda prim: np.full((len(prim), 3), rho))
    r = g.run(probe[None], np.arange(1))
    # twin: the walls' radiance over a spherical Fibonacci lattice of directions (equal weights)
    n = 400_000
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = math.pi * (1 + 5**0.5) * i
    d = np.stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z], -1)
    t = ray_box(probe, d, lo, hi)
    y = probe + t[:, None] * d
    # the wall's inward normal at y: the axis where y touches the box
    k = np.argmax(np.abs(y) / hi, axis=1)
    ny = np.zeros_like(y)
    ny[np.arange(n), k] = -np.sign(y[np.arange(n), k])
    to_l = c - y
    r2 = (to_l**2).sum(1)
    E = I * np.maximum((to_l * ny).sum(1), 0) / np.sqrt(r2) / r2
    L = rho / math.pi * E
    want = (4 * math.pi / n) * (sh9(d) * L[:, None]).sum(0)
    wl = (c - probe) / np.linalg.norm(c - probe)
    want = want + I / ((c - probe) ** 2).sum() * sh9(wl)  # the bulb seen directly
    got = r.sh[0, :, 0]
    tol = 5 * r.sh_error[0, :, 0] + 2e-3 * abs(want[0])
    assert (np.abs(got - want) <= tol).all(), (got - want) / tol


def test_backface_share_and_distance_moments_of_a_box():
    lo, hi = np.array([-1.0, -2.0, -1.5]), np.array([2.0, 1.0, 1.5])
    Vin, Fin, _ = generate.box_faces(lo, hi, inward=True)
    Vout, Fout, _ = generate.box_faces(lo, hi, inward=False)
    probe = np.array([[0.2, -0.3, 0.4]])
    r_in = gatherer(Tracer(Vin, Fin), rays=64, dres=8, drays=64).run(probe, np.arange(1))
    r_out = gatherer(Tracer(Vout, Fout), rays=64, dres=8, drays=64).run(probe, np.arange(1))
    assert r_in.backface[0] == 0.0 and r_out.backface[0] == 1.0  # inside a room / inside a solid
    assert np.isinf(r_in.back_t[0]) and np.isinf(r_out.front_t[0])
    # nearest hits: the faces are 1.2 (-x), 1.8 (+x), 1.7 (-y), 1.3 (+y), 1.9 (-z), 1.1 (+z) away
    assert r_in.front_t[0] == pytest.approx(1.1, abs=0.02) and r_out.back_t[0] == pytest.approx(1.1, abs=0.02)
    # twin: per texel the mean of t and t^2 over a 32 x 32 grid of its square (the estimator jitters 64 rays)
    m = 8
    mu = np.zeros((m, m, 2))
    for rr in range(m):
        for cc in range(m):
            a = (np.arange(32) + 0.5) / 32
            X, Z = np.meshgrid(2 * (cc + a) / m - 1, 2 * (rr + a) / m - 1, indexing="xy")
            Y = 1 - np.abs(X) - np.abs(Z)
            low = Y < 0
            Xf = np.where(low, (1 - np.abs(Z)) * np.sign(X), X)
            Zf = np.where(low, (1 - np.abs(X)) * np.sign(Z), Z)
            d = np.stack([Xf, Y, Zf], -1).reshape(-1, 3)
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            t = np.minimum(ray_box(probe[0], d, lo, hi), 10.0)
            mu[rr, cc] = t.mean(), (t * t).mean()
    # tolerance: 64 stratified rays vs 1024 grid points over a texel where t varies by < 30 %:
    # 3 % of the value (measured ~0.5 %)
    assert np.allclose(r_in.moments[0], mu, rtol=0.03)


def test_same_bits_for_any_batch_and_thread_count(monkeypatch):
    img = env_image(16)
    env = Lt.Environment(img)
    V, F, _ = generate.box_faces([-1, 0, -1], [1, 2, 1], inward=True, skip=("+y",))  # an open box
    sun = Light("directional", "sun", np.ones(3), 10.0, direction=np.array([0.3, -1.0, 0.2]), angular_radius=0.05)
    P = np.random.default_rng(3).uniform(-1.5, 1.5, (40, 3))

    def run(chunk, workers):
        monkeypatch.setattr(trace, "PROBE_CHUNK", chunk)
        g = gatherer(Tracer(V, F), rays=64, env=env, lights=[sun], bounces=1, workers=workers,
                     albedo=lambda prim: np.full((len(prim), 3), 0.5))
        return g.run(P, np.arange(40, dtype=np.uint64))

    a, b, c = run(64, 1), run(7, 2), run(13, 1)
    for name in ("sh", "sh_error", "irradiance", "moments", "backface", "front_t", "back_t"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
        assert np.array_equal(getattr(a, name), getattr(c, name)), name
    assert a.rays == b.rays == c.rays
