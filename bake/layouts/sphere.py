"""Sphere map (mirror ball), as photographed by a camera at +Z looking along -Z.

The ball normal n = (x, y, sqrt(1 - x^2 - y^2)) on the unit disk reflects the view ray into
d = 2 n_z n - (0, 0, 1). The reflection doubles the normal's polar angle, which makes the map
equal-area: d(omega) = 4 dA on the disk. The exact solid angle of a texel is therefore four
times the area of the texel's square clipped to the unit disk (computed in closed form).
"""

import functools

from bake.layouts import Kernels, Layout, register
from bake.layouts.disk import clipped_integral


def texel_solid_angle(h, w):
    return 4.0 * clipped_integral(h, w, None)[None]


@functools.cache
def kernels():
    """The warp functions of this layout (the contract: bake.kernels.layouts' docstring): built on
    first use, so importing the layout (ingest, `bake info`, `bake plan`) does not import warp."""
    import warp as wp

    from bake.layouts.disk import kernels as disk_kernels

    disk_xy, disk_inside = disk_kernels()

    @wp.func
    def sphere_to_dir(face: int, u: float, v: float):
        p = disk_xy(u, v)
        r2 = wp.dot(p, p)
        if r2 > 1.0:
            # Outside the ball: continue with the rim, which reflects -Z.
            p = p / wp.sqrt(r2)
            r2 = 1.0
        nz = wp.sqrt(wp.max(1.0 - r2, 0.0))
        # Reflect the view ray (0, 0, -1) about the ball normal n = (x, y, nz).
        return wp.vec3(2.0 * nz * p[0], 2.0 * nz * p[1], 2.0 * nz * nz - 1.0)

    @wp.func
    def sphere_from_dir(d: wp.vec3):
        # The normal halves the angle between the reflected ray and the viewer: n ~ d + (0, 0, 1).
        h = wp.vec3(d[0], d[1], d[2] + 1.0)
        len_h = wp.length(h)
        x = 1.0
        y = 0.0
        if len_h > 1.0e-12:  # d == -Z maps to the whole rim; pick the point at +X
            x = h[0] / len_h
            y = h[1] / len_h
        return wp.vec3(0.0, 0.5 * (x + 1.0), 0.5 * (1.0 - y))

    @wp.func
    def sphere_density(face: int, u: float, v: float):
        # Reflection doubles the normal's polar angle: d(omega) = 4 dA on the unit disk, dA = 4 du dv.
        return 16.0 * disk_inside(face, u, v)

    return Kernels(sphere_to_dir, sphere_from_dir, sphere_density, disk_inside, {})


LAYOUT = register(
    Layout(
        "sphere",
        kernels=kernels,
        faces=1,
        face_shape=lambda size: (size, size),
        texel_solid_angle=texel_solid_angle,
        disk=True,
        description="mirror ball, square",
    )
)
