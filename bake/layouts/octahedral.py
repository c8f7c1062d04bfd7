"""Octahedral map of the full sphere (Engelhardt & Dachsbacher 2008; Cigolle et al. 2014).

The square [-1, 1]^2 (x along u, z along v) folds onto the octahedron |x| + |y| + |z| = 1:
the diamond |x| + |z| <= 1 is the upper half (y >= 0, centre +Y), the four corner triangles
fold under it (y <= 0). Within one octahedron face the map is affine, so the straight edges of
a texel stay straight on the octahedron and project to great-circle arcs: a texel's solid angle
is exactly that of a spherical polygon. For an even size every fold line runs along texel edges
or texel diagonals, so each texel splits into two triangles that each lie on one face.
"""

import functools

import numpy as np

from bake.errors import BakeError
from bake.layouts import Kernels, Layout, register


def octahedron_point(x, z):
    """Point of the octahedron for square coordinates (x, z) in [-1, 1]^2 (float64)."""
    y = 1.0 - np.abs(x) - np.abs(z)
    lower = y < 0.0
    xf = np.where(lower, (1.0 - np.abs(z)) * np.sign(x), x)
    zf = np.where(lower, (1.0 - np.abs(x)) * np.sign(z), z)
    return np.stack([xf, y, zf], axis=-1)


def _triangle_solid_angle(a, b, c):
    # Van Oosterom & Strackee 1983: tan(omega/2) = |a.(b x c)| / (|a||b||c| + (a.b)|c| + (a.c)|b| + (b.c)|a|)
    la, lb, lc = (np.linalg.norm(p, axis=-1) for p in (a, b, c))
    num = np.abs(np.einsum("...i,...i->...", a, np.cross(b, c)))
    den = (
        la * lb * lc
        + np.einsum("...i,...i->...", a, b) * lc
        + np.einsum("...i,...i->...", a, c) * lb
        + np.einsum("...i,...i->...", b, c) * la
    )
    return 2.0 * np.arctan2(num, den)


def texel_solid_angle(h, w):
    if h != w:
        raise BakeError("size", f"octahedral maps are square, got {w}x{h}")
    LAYOUT.check_size(h, w)
    e = -1.0 + 2.0 * np.arange(w + 1, dtype=np.float64) / w
    X, Z = np.meshgrid(e, e)  # [row (z), col (x)]
    P = octahedron_point(X, Z)
    p00, p10 = P[:-1, :-1], P[:-1, 1:]
    p01, p11 = P[1:, :-1], P[1:, 1:]
    # Split along the diagonal parallel to the fold |x| + |z| = 1 in the texel's quadrant.
    xc = 0.5 * (X[:-1, :-1] + X[1:, 1:])
    zc = 0.5 * (Z[:-1, :-1] + Z[1:, 1:])
    same_sign = (xc * zc) > 0.0  # fold runs along the anti-diagonal (x0,z1)-(x1,z0)
    anti = _triangle_solid_angle(p00, p10, p01) + _triangle_solid_angle(p11, p01, p10)
    main = _triangle_solid_angle(p00, p10, p11) + _triangle_solid_angle(p00, p11, p01)
    return np.where(same_sign, anti, main)[None]


@functools.cache
def kernels():
    """The warp functions of this layout (the contract: bake.kernels.layouts' docstring): built on
    first use, so importing the layout (ingest, `bake info`, `bake plan`) does not import warp."""
    import warp as wp

    from bake.kernels.layouts import one_inside

    @wp.func
    def octahedral_to_dir(face: int, u: float, v: float):
        x = 2.0 * u - 1.0
        z = 2.0 * v - 1.0
        # Past the square's edge the map continues mirrored (the octahedral border symmetry).
        if x > 1.0:
            x = 2.0 - x
            z = -z
        elif x < -1.0:
            x = -2.0 - x
            z = -z
        if z > 1.0:
            z = 2.0 - z
            x = -x
        elif z < -1.0:
            z = -2.0 - z
            x = -x
        y = 1.0 - wp.abs(x) - wp.abs(z)
        if y < 0.0:
            # Lower hemisphere: unfold the corner triangles.
            xo = x
            x = (1.0 - wp.abs(z)) * wp.sign(xo)
            z = (1.0 - wp.abs(xo)) * wp.sign(z)
        return wp.normalize(wp.vec3(x, y, z))

    @wp.func
    def octahedral_from_dir(d: wp.vec3):
        n1 = wp.abs(d[0]) + wp.abs(d[1]) + wp.abs(d[2])
        x = d[0] / n1
        z = d[2] / n1
        if d[1] < 0.0:
            xo = x
            x = (1.0 - wp.abs(z)) * wp.where(xo >= 0.0, 1.0, -1.0)
            z = (1.0 - wp.abs(xo)) * wp.where(z >= 0.0, 1.0, -1.0)
        return wp.vec3(0.0, 0.5 * (x + 1.0), 0.5 * (z + 1.0))

    @wp.func
    def octahedral_density(face: int, u: float, v: float):
        # The point P on the octahedron |x|+|y|+|z| = 1 projects to d = P/|P|; per unit (x, z) area
        # d(omega) = 1 / |P|^3 (face normal . P = 1/sqrt3 cancels the sqrt3 area scale), and
        # |P| = 1 / |d|_1.  dx dz = 4 du dv.
        d = octahedral_to_dir(face, u, v)
        n1 = wp.abs(d[0]) + wp.abs(d[1]) + wp.abs(d[2])
        return 4.0 * n1 * n1 * n1

    return Kernels(octahedral_to_dir, octahedral_from_dir, octahedral_density, one_inside, {})


LAYOUT = register(
    Layout(
        "octahedral",
        kernels=kernels,
        faces=1,
        face_shape=lambda size: (size, size),
        texel_solid_angle=texel_solid_angle,
        description="octahedral map, full sphere, square",
        even_size=True,
    )
)
