"""Dual paraboloid map, Heidrich & Seidel 1998: face 0 is the hemisphere around -Z (front),
face 1 around +Z (back), each seen from inside with +Y up.

(x, y) = (l_x, l_y) / (1 + l_z) in the face's frame; the inverse is the stereographic map
l = (2x, 2y, 1 - r^2) / (1 + r^2), so d(omega) = 4 / (1 + r^2)^2 dA on the unit disk. Files hold
the two faces side by side (front left, back right, 2:1) or as two files.
"""

import functools

import numpy as np

from bake.layouts import Kernels, Layout, register
from bake.layouts.disk import clipped_integral


def density(x, y):
    q = 1.0 + x * x + y * y
    return 4.0 / (q * q)


FACE_NAMES = ("front", "back")  # face 0 around -Z, face 1 around +Z ({face} in a path)


def texel_solid_angle(h, w):
    one = clipped_integral(h, w, density)
    return np.stack([one, one])


@functools.cache
def kernels():
    """The warp functions of this layout (the contract: bake.kernels.layouts' docstring): built on
    first use, so importing the layout (ingest, `bake info`, `bake plan`) does not import warp."""
    import warp as wp

    from bake.layouts.disk import kernels as disk_kernels

    disk_xy, disk_inside = disk_kernels()

    @wp.func
    def paraboloid_to_dir(face: int, u: float, v: float):
        p = disk_xy(u, v)
        r2 = wp.dot(p, p)
        # Inverse of (x, y) = (l_x, l_y) / (1 + l_z); past the rim it continues into the other face.
        inv = 1.0 / (1.0 + r2)
        lx = 2.0 * p[0] * inv
        ly = 2.0 * p[1] * inv
        lz = (1.0 - r2) * inv
        if face == 0:
            return wp.vec3(lx, ly, -lz)
        return wp.vec3(-lx, ly, lz)

    @wp.func
    def paraboloid_from_dir(d: wp.vec3):
        face = 0
        lx = d[0]
        lz = -d[2]
        if d[2] > 0.0:
            face = 1
            lx = -d[0]
            lz = d[2]
        k = 1.0 / (1.0 + lz)  # lz >= 0 on the chosen face, so k <= 1
        return wp.vec3(float(face), 0.5 * (lx * k + 1.0), 0.5 * (1.0 - d[1] * k))

    @wp.func
    def paraboloid_density(face: int, u: float, v: float):
        # d(omega) = 4 / (1 + rho^2)^2 dA (stereographic), dA = 4 du dv
        p = disk_xy(u, v)
        r2 = wp.dot(p, p)
        if r2 > 1.0:
            return 0.0
        q = 1.0 + r2
        return 16.0 / (q * q)

    return Kernels(paraboloid_to_dir, paraboloid_from_dir, paraboloid_density, disk_inside, {})


LAYOUT = register(
    Layout(
        "paraboloid",
        kernels=kernels,
        faces=2,
        face_shape=lambda size: (size, size),
        texel_solid_angle=texel_solid_angle,
        disk=True,
        description="dual paraboloid, two square faces (side by side 2:1, or two files)",
        face_names=FACE_NAMES,
    )
)
