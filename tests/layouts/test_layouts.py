"""Layout mappings (warp) against their float64 numpy twins, and their properties:
round trips, exact texel solid angles summing to 4 pi, seam continuity, known directions."""

import numpy as np
import pytest

from bake import layouts, runtime
from tests.reference import layouts_ref as ref

LAYOUTS = list(ref.LAYOUT_FACES)
RNG = np.random.default_rng(1234)

# float32 kernels vs float64 twins: trig and sqrt in float32 carry ~1e-7 relative error, and
# the mappings amplify it by at most a few (x4 in the sphere map's reflection near the rim).
F32 = 2e-5

_kernels = {}


def _eval_kernels(layout):
    """Test-only kernels that evaluate a layout's warp functions on arbitrary points."""
    if layout in _kernels:
        return _kernels[layout]
    wp = runtime.warp()
    from bake.kernels.layouts import FUNCS

    to_dir, from_dir, density, _ = FUNCS[layout]

    @wp.kernel(module="unique")
    def k_to(fuv: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.vec3), dens: wp.array(dtype=float)):
        i = wp.tid()
        p = fuv[i]
        out[i] = to_dir(int(p[0]), p[1], p[2])
        dens[i] = density(int(p[0]), p[1], p[2])

    @wp.kernel(module="unique")
    def k_from(d: wp.array(dtype=wp.vec3), out: wp.array(dtype=wp.vec3)):
        i = wp.tid()
        out[i] = from_dir(d[i])

    _kernels[layout] = (k_to, k_from)
    return _kernels[layout]


def warp_to_dir(layout, f, u, v):
    wp = runtime.warp()
    k_to, _ = _eval_kernels(layout)
    fuv = wp.array(np.stack([f, u, v], -1).astype(np.float32), dtype=wp.vec3, device="cpu")
    out = wp.zeros(len(u), dtype=wp.vec3, device="cpu")
    dens = wp.zeros(len(u), dtype=float, device="cpu")
    wp.launch(k_to, dim=len(u), inputs=[fuv, out, dens], device="cpu")
    return out.numpy().astype(np.float64), dens.numpy().astype(np.float64)


def warp_from_dir(layout, d):
    wp = runtime.warp()
    _, k_from = _eval_kernels(layout)
    din = wp.array(d.astype(np.float32), dtype=wp.vec3, device="cpu")
    out = wp.zeros(len(d), dtype=wp.vec3, device="cpu")
    wp.launch(k_from, dim=len(d), inputs=[din, out], device="cpu")
    r = out.numpy().astype(np.float64)
    return r[:, 0].round().astype(int), r[:, 1], r[:, 2]


def random_points(layout, n=4000):
    """Random (face, u, v) inside the layout's domain, away from its singular points."""
    f = RNG.integers(0, ref.LAYOUT_FACES[layout], n)
    u, v = RNG.uniform(0.002, 0.998, (2, n))
    keep = ref.inside(layout, u, v)
    if layout in ("sphere", "angular"):  # the rim is one direction: keep clear of it
        x, y = 2 * u - 1, 1 - 2 * v
        keep &= x * x + y * y < 0.9
    return f[keep], u[keep], v[keep]


def random_dirs(n=4000):
    d = RNG.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_to_dir_matches_twin(layout):
    f, u, v = random_points(layout)
    got, dens = warp_to_dir(layout, f, u, v)
    want = ref.TO_DIR[layout](f, u, v)
    np.testing.assert_allclose(got, want, atol=F32)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=F32)
    np.testing.assert_allclose(dens, ref.DENSITY[layout](f, u, v), rtol=F32 * 10)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_from_dir_matches_twin_and_round_trips(layout):
    d = random_dirs()
    if layout == "sphere":
        d = d[d[:, 2] > -0.95]  # -Z is the whole rim
    if layout == "angular":
        d = d[d[:, 2] < 0.95]  # +Z is the whole rim
    f, u, v = warp_from_dir(layout, d)
    rf, ru, rv = ref.FROM_DIR[layout](d)
    assert (f == rf).mean() > 0.999  # ties on face edges may go either way in float32
    same = f == rf
    # lat-long's u wraps at the back (+Z); compare on the circle there
    du = np.abs(u - ru)
    if layout == "latlong":
        du = np.minimum(du, 1 - du)
    assert du[same].max() < 1e-4 and np.abs(v - rv)[same].max() < 1e-4
    back = ref.TO_DIR[layout](rf, ru, rv)
    np.testing.assert_allclose(back, d, atol=1e-9)  # the twin inverts itself to float64 precision
    back32, _ = warp_to_dir(layout, f, u, v)
    # u, v in float32 near the disk rim: the angular map's radius step maps to pi * step of angle
    np.testing.assert_allclose(back32, d, atol=5e-4 if layout in ("angular", "sphere") else 1e-4)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("size", [1, 2, 6, 32, 255, 256])
def test_texel_solid_angles_sum_to_4pi(layout, size):
    lay = layouts.get(layout)
    if layout == "octahedral" and size % 2:
        with pytest.raises(Exception):
            lay.texel_solid_angle(size, size)
        return
    h, w = lay.face_shape(size)
    omega = lay.texel_solid_angle(h, w)
    assert omega.shape == (lay.faces, h, w)
    assert (omega >= 0).all()
    # exact formulas are exact; the quadratures (angular, paraboloid) reach ~1e-10 of the total
    assert abs(omega.sum() - 4 * np.pi) < 1e-9 * 4 * np.pi, omega.sum() - 4 * np.pi


@pytest.mark.parametrize("layout", LAYOUTS)
def test_texel_solid_angle_matches_subdivided_twin(layout):
    """Each texel against the sum of spherical triangles over a 24x24 subdivision of it, mapped
    through the twin. Sub-quads have great-circle edges where the texel edge may not (lat-long
    rows, paraboloid and angular arcs), an error that shrinks as 1/k^2: 2e-3 holds at k = 24."""
    lay = layouts.get(layout)
    n, k = 8, 24
    h, w = lay.face_shape(n)
    omega = lay.texel_solid_angle(h, w)
    est = np.zeros_like(omega)
    g = np.linspace(0, 1, k + 1)
    for f in range(lay.faces):
        for y in range(h):
            for x in range(w):
                uu, vv = np.meshgrid((x + g) / w, (y + g) / h)
                ff = np.full(uu.shape, f)
                d = ref.TO_DIR[layout](ff, uu, vv)
                ins = ref.inside(layout, uu, vv)
                a, b, c, e = d[:-1, :-1], d[:-1, 1:], d[1:, :-1], d[1:, 1:]
                m = ins[:-1, :-1] & ins[:-1, 1:] & ins[1:, :-1] & ins[1:, 1:]
                tri = ref.spherical_triangle_area(a, b, e) + ref.spherical_triangle_area(a, e, c)
                est[f, y, x] = tri[m].sum()
    full = np.array([[ref.inside(layout, np.array([(x + 0.5) / w]), np.array([(y + 0.5) / h]))[0] for x in range(w)] for y in range(h)])
    # rim texels of disk layouts are only partly covered by whole sub-quads: compare interior ones
    interior = np.broadcast_to(full, omega.shape)
    if lay.disk:
        x0 = 2 * (np.arange(w) / w) - 1
        corners = np.maximum(np.abs(x0), np.abs(x0 + 2 / w))
        r = np.hypot(corners[None, :], corners[:, None])
        interior = np.broadcast_to(r <= 1, omega.shape)
    np.testing.assert_allclose(est[interior], omega[interior], rtol=2e-3)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_density_is_the_jacobian(layout):
    """d(omega)/(du dv) equals |d_u x d_v| of the twin's mapping (central differences)."""
    f, u, v = random_points(layout, 500)
    eps = 1e-6
    du = (ref.TO_DIR[layout](f, u + eps, v) - ref.TO_DIR[layout](f, u - eps, v)) / (2 * eps)
    dv = (ref.TO_DIR[layout](f, u, v + eps) - ref.TO_DIR[layout](f, u, v - eps)) / (2 * eps)
    jac = np.linalg.norm(np.cross(du, dv), axis=1)
    fold = np.zeros(len(u), bool)
    if layout == "octahedral":  # the Jacobian jumps across the fold lines; skip points on them
        x, z = 2 * u - 1, 2 * v - 1
        fold = (np.abs(np.abs(x) + np.abs(z) - 1) < 1e-4) | (np.abs(x) < 1e-4) | (np.abs(z) < 1e-4)
    _, dens = warp_to_dir(layout, f, u, v)
    np.testing.assert_allclose(dens[~fold], jac[~fold], rtol=1e-4)


KNOWN = [
    # layout, direction, (face, u, v)
    ("latlong", (0, 0, -1), (0, 0.5, 0.5)),
    ("latlong", (1, 0, 0), (0, 0.75, 0.5)),
    ("latlong", (-1, 0, 0), (0, 0.25, 0.5)),
    ("latlong", (0, 1, 0), (0, None, 0.0)),
    ("cube", (1, 0, 0), (0, 0.5, 0.5)),
    ("cube", (0, -1, 0), (3, 0.5, 0.5)),
    ("cube", (0, 0, -1), (5, 0.5, 0.5)),
    ("cube", (1, 0.5, -0.5), (0, 0.75, 0.25)),  # +X: s = -z, t = -y
    ("sphere", (0, 0, 1), (0, 0.5, 0.5)),
    ("sphere", (1, 0, 0), (0, 0.5 + 0.5 * np.sqrt(0.5), 0.5)),
    ("angular", (0, 0, -1), (0, 0.5, 0.5)),
    ("angular", (0, 1, 0), (0, 0.5, 0.25)),  # 90 degrees from -Z = half the radius, up
    ("paraboloid", (0, 0, -1), (0, 0.5, 0.5)),
    ("paraboloid", (0, 0, 1), (1, 0.5, 0.5)),
    ("paraboloid", (1, 0, 0), (0, 1.0, 0.5)),
    ("octahedral", (0, 1, 0), (0, 0.5, 0.5)),
    ("octahedral", (1, 0, 0), (0, 1.0, 0.5)),
    ("octahedral", (0, 0, 1), (0, 0.5, 1.0)),
]


@pytest.mark.parametrize("layout,d,expect", KNOWN)
def test_known_directions(layout, d, expect):
    d = np.array([d], float) / np.linalg.norm(d)
    f, u, v = warp_from_dir(layout, d)
    ef, eu, ev = expect
    assert f[0] == ef
    if eu is not None:
        assert abs(u[0] - eu) < 1e-6
    assert abs(v[0] - ev) < 1e-6


@pytest.mark.parametrize("layout", LAYOUTS)
def test_mapping_continues_across_seams(layout):
    """Just past a face edge, the continued mapping lands next to the point just inside: a
    texture coordinate step of 2e-4 moves the direction by no more than the Jacobian allows."""
    n = 400
    eps = 1e-4
    t = RNG.uniform(0.01, 0.99, n)
    faces = ref.LAYOUT_FACES[layout]
    worst = 0.0
    for f in range(faces):
        for edge in range(4):
            if layout in ("sphere",):
                continue  # outside the ball the map is clamped to the rim: no continuation
            u_in, v_in, u_out, v_out = {
                0: (1 - eps, t, 1 + eps, t),
                1: (eps, t, -eps, t),
                2: (t, 1 - eps, t, 1 + eps),
                3: (t, eps, t, -eps),
            }[edge]
            if layout in ("angular", "paraboloid"):
                continue  # disk layouts: the square's edge is outside the domain
            ff = np.full(n, f)
            a, _ = warp_to_dir(layout, ff, np.broadcast_to(u_in, n), np.broadcast_to(v_in, n))
            b, _ = warp_to_dir(layout, ff, np.broadcast_to(u_out, n), np.broadcast_to(v_out, n))
            worst = max(worst, np.linalg.norm(a - b, axis=1).max())
    # |dd/du| <= 2 pi (lat-long) and <= 2 elsewhere, so 2 eps of coordinate moves <= ~13 eps
    assert worst < 15 * eps, worst


@pytest.mark.parametrize("layout", ["angular", "paraboloid"])
def test_disk_rims_continue(layout):
    """Across the rim of a disk layout the continued mapping stays continuous."""
    n = 400
    phi = RNG.uniform(0, 2 * np.pi, n)
    eps = 1e-4
    out = []
    for r in (1 - eps, 1 + eps):
        x, y = r * np.cos(phi), r * np.sin(phi)
        d, _ = warp_to_dir(layout, np.zeros(n), (x + 1) / 2, (1 - y) / 2)
        out.append(d)
    assert np.linalg.norm(out[0] - out[1], axis=1).max() < 20 * eps
