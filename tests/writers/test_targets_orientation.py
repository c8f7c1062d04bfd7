"""Face orientation of the engine targets (bake.writers.targets): the three.js profile's
X-mirrored table against a float64 twin written from the OpenGL cube-map table.

OpenGL ES 3.0 table 3.21 (bake's face order +X, -X, +Y, -Y, +Z, -Z): for a direction d with major
axis ma, (sc, tc) = +X (-z, -y), -X (z, -y), +Y (x, z), -Y (x, -z), +Z (x, -y), -Z (-x, -y);
s = (sc/|ma| + 1)/2 indexes columns, t = (tc/|ma| + 1)/2 rows. The twin looks a direction up
nearest-texel in a cube of random texels, so a wrong face, a transposed or a mirrored face all
change the value read.
"""

import numpy as np

from bake.writers.targets import TARGETS, mirror_x


def lookup(faces, d):
    """Nearest-texel value of cube `faces` (6, n, n) along each direction of d (k, 3)."""
    d = np.asarray(d, np.float64)
    n = faces.shape[1]
    a = np.abs(d)
    axis = a.argmax(1)
    out = np.empty(len(d))
    for i, (x, y, z) in enumerate(d):
        k = axis[i]
        if k == 0:
            f, sc, tc, ma = (0, -z, -y, x) if x > 0 else (1, z, -y, -x)
        elif k == 1:
            f, sc, tc, ma = (2, x, z, y) if y > 0 else (3, x, -z, -y)
        else:
            f, sc, tc, ma = (4, x, -y, z) if z > 0 else (5, -x, -y, -z)
        s, t = 0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0)
        out[i] = faces[f, min(int(t * n), n - 1), min(int(s * n), n - 1)]
    return out


def test_mirror_x_reads_the_mirrored_direction():
    rng = np.random.default_rng(3)
    cube = rng.random((6, 8, 8))
    d = rng.normal(size=(4000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    mirrored = lookup(mirror_x(cube), d)
    want = lookup(cube, d * np.array([-1.0, 1.0, 1.0]))
    # exact: the same texel of the same random cube (directions off texel edges by construction:
    # a random direction lands on an edge with probability 0)
    assert np.array_equal(mirrored, want)
    assert not np.array_equal(lookup(cube, d), want)  # the mirror changes what is read
    assert np.array_equal(mirror_x(mirror_x(cube)), cube)  # an involution


def test_mirror_x_keeps_channels_and_dtype():
    cube = np.arange(6 * 4 * 4 * 4, dtype=np.float16).reshape(6, 4, 4, 4)
    m = mirror_x(cube)
    assert m.dtype == cube.dtype and m.shape == cube.shape and m.flags.c_contiguous
    assert np.array_equal(m[0], cube[1][:, ::-1]) and np.array_equal(m[3], cube[3][:, ::-1])


def test_only_three_mirrors():
    """three.js is the only engine here that samples its cubes X-mirrored (WebGLBackground's
    flipEnvMap); the others read the OpenGL table (tests/writers/test_engine_renders.py)."""
    assert [t.name for t in TARGETS.values() if t.mirror_x] == ["three"]
