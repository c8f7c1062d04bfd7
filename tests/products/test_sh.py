"""SH kernels (kernels/sh.py) against the float64 numpy twin (tests/reference/irradiance_ref.py):
basis values, projection from several layouts, thread-count invariance, orthonormality,
cosine-lobe factors, windows, the published R&H / Orange Book coefficients of the shared probes.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from bake import runtime
from bake.envmap import EnvMap
from bake.products import irradiance as I
from bake.resample import directions
from tests.reference import irradiance_ref as R

DATA = Path(__file__).resolve().parents[3] / "shared" / "data"

# float32 texel directions and radiance feed the float64 sums: 1e-6 relative of the largest
# coefficient covers their rounding (measured worst 2e-7).
TOL_F32 = 1e-6


def rand_dirs(n, seed=0):
    d = np.random.default_rng(seed).normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_basis_matches_legendre_twin():
    """Kernel basis (order 4 covers every band's polynomials) vs the Legendre recurrence."""
    wp = runtime.warp()
    from bake.kernels.sh import make_evaluate

    d = rand_dirs(500)
    kernel, vecn = make_evaluate("sh", 4)
    out = wp.zeros(len(d), dtype=vecn, device="cpu")
    runtime.launch_split(kernel, len(d), [wp.array(d, dtype=wp.vec3d), wp.zeros(1, dtype=wp.vec4), out])
    got, ref = out.numpy(), R.sh_basis(d, 4)
    err = np.abs(got - ref).max()
    assert err < 1e-12, f"worst basis error {err} at {d[np.unravel_index(np.abs(got - ref).argmax(), got.shape)[0]]}"
    # the numpy basis the products use for reconstruction is the same
    assert np.abs(I.sh_basis(d, 4) - ref).max() < 1e-12


def test_rh_signs():
    """R&H prefilter.c: Y1-1 = +0.488603 y, Y21 = +1.092548 xz, Y22 = 0.546274 (x^2 - y^2)."""
    Y = I.sh_basis(np.array([[0.6, 0.0, 0.8], [0.0, 1.0, 0.0]]), 2)
    assert Y[1, 1] == pytest.approx(0.488603, abs=1e-6)
    assert Y[0, 7] == pytest.approx(1.092548 * 0.48, abs=1e-6)
    assert Y[1, 8] == pytest.approx(-0.546274, abs=1e-6)


def test_orthonormal_over_sphere():
    q, w = R.sphere_quadrature(100000)
    Y = I.sh_basis(q, 4)
    G = (Y * w[:, None]).T @ Y
    assert np.abs(G - np.eye(25)).max() < 2e-3  # quadrature error of 1e5 Fibonacci points


def test_cosine_lobe_factors():
    for l in range(5):
        assert I.cosine_lobe_factor(l) == pytest.approx(R.cosine_lobe_factor(l), abs=1e-12)
    assert I.cosine_lobe_factor(4) == pytest.approx(-math.pi / 24)


@pytest.mark.parametrize("layout,size", [("latlong", 64), ("cube", 12), ("angular", 24), ("octahedral", 16)])
def test_projection_matches_twin(layout, size):
    from bake import layouts

    lay = layouts.get(layout)
    h, w = lay.face_shape(size)
    rng = np.random.default_rng(3)
    data = rng.random((lay.faces, h, w, 3)).astype(np.float32) * 5
    env = EnvMap(layout, data)
    d = directions(layout, h, w)
    omega = env.solid_angles()
    M = I.FRAMES["zup"]
    for order in (2, 4):  # the float32 fast path (<= 2) and the generic kernel
        got = I.sh_project(env, order, "zup")
        ref = R.project(data, d, omega, order, M)
        err = np.abs(got - ref).max() / np.abs(ref).max()
        assert err < TOL_F32, f"{layout} order {order}: relative error {err}"
    assert np.allclose(I.sh_project(env, 1, "zup"), I.sh_project(env, 2, "zup")[:4])


def test_disk_outside_domain_is_ignored():
    """Texels outside the angular disk (credit text in real probes) must not count, even NaN."""
    rng = np.random.default_rng(4)
    data = rng.random((1, 16, 16, 3)).astype(np.float32)
    env = EnvMap("angular", data)
    a = I.sh_project(env, 2)
    outside = env.solid_angles()[0] == 0
    data2 = data.copy()
    data2[0][outside] = np.nan
    b = I.sh_project(EnvMap("angular", data2), 2)
    assert np.array_equal(a, b)


def test_thread_count_invariant(monkeypatch):
    rng = np.random.default_rng(5)
    env = EnvMap("latlong", rng.random((1, 32, 64, 3)).astype(np.float32))
    monkeypatch.setenv("BAKE_THREADS", "1")
    one = [I.sh_project(env, o) for o in (2, 4)]
    monkeypatch.setenv("BAKE_THREADS", "2")
    two = [I.sh_project(env, o) for o in (2, 4)]
    for a, b in zip(one, two):
        assert np.array_equal(a, b)


def test_windows():
    assert np.allclose(I.window_weights("hanning", 3), R.hanning(3))
    assert np.allclose(I.window_weights("lanczos", 4), R.lanczos(4))
    assert np.array_equal(I.window_weights("none", 2), np.ones(3))
    assert np.all(np.diff(I.window_weights("heat", 4, 0.1)) < 0)


def test_irradiance_coefficients_match_twin():
    L = np.random.default_rng(6).normal(size=(25, 3))
    w = I.window_weights("hanning", 4)
    assert np.allclose(I.sh_irradiance(L, 4, w), R.sh_irradiance(L, 4, w), atol=1e-12)


def test_gltf_coefficients_convention():
    """EXT_lights_image_based: E_lm = A_l L_lm with the Condon-Shortley phase (odd m negated)."""
    L = np.random.default_rng(7).normal(size=(9, 3))
    E = np.asarray(I.gltf_irradiance_coefficients(L))
    ref = R.sh_irradiance(L, 2) * np.array([1, -1, 1, -1, 1, -1, 1, -1, 1])[:, None]
    assert np.allclose(E, ref)


# ----------------------------------------------------------------------- published coefficients
# Grace Cathedral as printed by R&H 2001 (2 digits) and in the Orange Book shaders (5 digits).
# These are 10 x prefilter.c's output for grace_probe.float (the same factor 10 SOURCES.md notes
# for the Eucalyptus Grove): grace_latlong.exr has prefilter.c's scale, grace_cross.hdr 128 x it.
GRACE_RH = np.array([
    [0.78908, 0.43710, 0.54161], [0.39499, 0.34989, 0.60488], [-0.33974, -0.18236, -0.26940],
    [-0.29213, -0.05562, 0.00944], [-0.11141, -0.05090, -0.12231], [-0.26240, -0.22401, -0.47479],
    [-0.15570, -0.09471, -0.14733], [0.56014, 0.21444, 0.13915], [0.21205, -0.05432, -0.30374],
])
# SOURCES.md tables (Orange Book values, drojdjou/squareroot.js)
EUCALYPTUS = np.array([
    [0.3783264, 0.4260425, 0.4504587], [0.2887813, 0.3586803, 0.4147053], [0.0379030, 0.0295216, 0.0098567],
    [-0.1033028, -0.1031690, -0.0884924], [-0.0621750, -0.0554432, -0.0396779], [0.0077820, -0.0148312, -0.0471301],
    [-0.0935561, -0.1254260, -0.1525629], [-0.0572703, -0.0502192, -0.0363410], [0.0203348, -0.0044201, -0.0452180],
])
ST_PETERS = np.array([
    [0.3623915, 0.2624130, 0.2326261], [0.1759130, 0.1436267, 0.1260569], [-0.0247311, -0.0101253, -0.0010745],
    [0.0346500, 0.0223184, 0.0101350], [0.0198140, 0.0144073, 0.0043987], [-0.0469596, -0.0254485, -0.0117786],
    [-0.0898667, -0.0760911, -0.0740964], [0.0050194, 0.0038841, 0.0001374], [-0.0818750, -0.0321501, 0.0033399],
])

# (file, --from, published table, scale noted in SOURCES.md, frame matrix world -> R&H, tolerance
# as a fraction of max |L00|). Frames: the angular map's centre is world -Z (R&H z) -> "rh";
# crosses are read as inside views with the front (centre) cell looking at world -Z, the same
# frame as the angular map (bake.layouts.cube) -> "rh" too;
# grace_latlong.exr is upside down: x_RH = x, y_RH = -y, z_RH = -z of bake's lat-long directions.
# Tolerances: SOURCES.md's own throw-away projections agreed to 0.09-0.5 % of |L00|; ours uses
# exact texel solid angles and texel centres (prefilter.c: no half-pixel offset, sinc weights),
# which moves each coefficient by up to ~0.3 % of |L00|.
PROBES = [
    ("angular/rnl_probe.hdr", "angular", EUCALYPTUS, 9.9716, I.FRAMES["rh"], 0.004),
    ("cross/rnl_cross.hdr", None, EUCALYPTUS, 9.99, I.FRAMES["rh"], 0.005),
    ("cross/stpeters_cross.hdr", None, ST_PETERS, 9.98, I.FRAMES["rh"], 0.005),
    ("cross/grace_cross.hdr", None, GRACE_RH, 127.96 / 10, I.FRAMES["rh"], 0.007),
    ("latlong/grace_latlong.exr", None, GRACE_RH, 1.0 / 10, np.diag([1.0, -1.0, -1.0]), 0.007),
]


@pytest.mark.slow
@pytest.mark.data
@pytest.mark.parametrize("name,from_layout,table,scale,frame,tol", PROBES, ids=[p[0] for p in PROBES])
def test_published_coefficients(name, from_layout, table, scale, frame, tol):
    path = DATA / name
    if not path.exists():
        pytest.skip(f"{path} not present")
    from bake.ingest import load

    env = load(path, from_layout=from_layout)
    L = I.sh_project(env, 2, frame) / scale
    err = np.abs(L - table)
    worst = np.unravel_index(err.argmax(), err.shape)
    assert err.max() <= tol * np.abs(table[0]).max(), (
        f"{name}: coefficient {worst} = {L[worst]:.5f}, published {table[worst]:.5f} "
        f"(worst {err.max() / np.abs(table[0]).max():.4%} of |L00|)")
    # every sign too (coefficients far enough from zero to have one)
    big = np.abs(table) > 2 * tol * np.abs(table[0]).max()
    assert np.array_equal(np.sign(L[big]), np.sign(table[big])), f"{name}: sign mismatch"
