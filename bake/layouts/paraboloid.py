"""Dual paraboloid map, Heidrich & Seidel 1998: face 0 is the hemisphere around -Z (front),
face 1 around +Z (back), each seen from inside with +Y up.

(x, y) = (l_x, l_y) / (1 + l_z) in the face's frame; the inverse is the stereographic map
l = (2x, 2y, 1 - r^2) / (1 + r^2), so d(omega) = 4 / (1 + r^2)^2 dA on the unit disk. Files hold
the two faces side by side (front left, back right, 2:1) or as two files.
"""

import numpy as np

from bake.layouts import Layout, register
from bake.layouts.disk import clipped_integral


def density(x, y):
    q = 1.0 + x * x + y * y
    return 4.0 / (q * q)


def texel_solid_angle(h, w):
    one = clipped_integral(h, w, density)
    return np.stack([one, one])


LAYOUT = register(
    Layout(
        "paraboloid",
        faces=2,
        face_shape=lambda size: (size, size),
        texel_solid_angle=texel_solid_angle,
        disk=True,
        description="dual paraboloid, two square faces (side by side 2:1, or two files)",
    )
)
