"""Sphere map (mirror ball), as photographed by a camera at +Z looking along -Z.

The ball normal n = (x, y, sqrt(1 - x^2 - y^2)) on the unit disk reflects the view ray into
d = 2 n_z n - (0, 0, 1). The reflection doubles the normal's polar angle, which makes the map
equal-area: d(omega) = 4 dA on the disk. The exact solid angle of a texel is therefore four
times the area of the texel's square clipped to the unit disk (computed in closed form).
"""

from bake.layouts import Layout, register
from bake.layouts.disk import clipped_integral


def texel_solid_angle(h, w):
    return 4.0 * clipped_integral(h, w, None)[None]


LAYOUT = register(
    Layout(
        "sphere",
        faces=1,
        face_shape=lambda size: (size, size),
        texel_solid_angle=texel_solid_angle,
        disk=True,
        description="mirror ball, square",
    )
)
