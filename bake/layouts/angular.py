"""Angular map (Debevec's light probe): the centre looks at -Z, the radius on the unit disk is
rho = theta / pi with theta the angle from -Z, and the rim is +Z (Debevec 1998).

d(omega) = sin(theta) d(theta) d(phi) = pi sin(pi rho) / rho dA. The texel solid angle is that
density integrated over the texel clipped to the disk (Gauss-Legendre, bake.layouts.disk).
"""

import functools

import numpy as np

from bake.layouts import Kernels, Layout, register
from bake.layouts.disk import clipped_integral


def density(x, y):
    rho = np.sqrt(x * x + y * y)
    # pi sin(pi rho) / rho, with its limit pi^2 at the centre
    return np.pi * np.pi * np.sinc(rho)


def texel_solid_angle(h, w):
    return clipped_integral(h, w, density)[None]


@functools.cache
def kernels():
    """The warp functions of this layout (the contract: bake.kernels.layouts' docstring): built on
    first use, so importing the layout (ingest, `bake info`, `bake plan`) does not import warp."""
    import warp as wp

    from bake.kernels.layouts import PI
    from bake.layouts.disk import kernels as disk_kernels

    disk_xy, disk_inside = disk_kernels()

    @wp.func
    def angular_to_dir(face: int, u: float, v: float):
        p = disk_xy(u, v)
        rho = wp.length(p)
        theta = PI * rho  # angle from -Z; continues past the rim (rho > 1) onto the far side
        if rho < 1.0e-12:
            return wp.vec3(0.0, 0.0, -1.0)
        st = wp.sin(theta) / rho
        return wp.vec3(st * p[0], st * p[1], -wp.cos(theta))

    @wp.func
    def angular_from_dir(d: wp.vec3):
        theta = wp.acos(wp.clamp(-d[2], -1.0, 1.0))
        s = wp.sqrt(d[0] * d[0] + d[1] * d[1])
        x = 0.0
        y = 0.0
        if s > 1.0e-12:
            r = theta / (PI * s)
            x = d[0] * r
            y = d[1] * r
        elif d[2] > 0.0:
            x = 1.0  # +Z is the whole rim; pick the point at +X
        return wp.vec3(0.0, 0.5 * (x + 1.0), 0.5 * (1.0 - y))

    @wp.func
    def angular_density(face: int, u: float, v: float):
        # rho = theta / pi: d(omega) = sin(theta) d(theta) d(phi) = pi sin(pi rho) / rho dA, dA = 4 du dv
        p = disk_xy(u, v)
        rho = wp.length(p)
        if rho > 1.0:
            return 0.0
        if rho < 1.0e-6:
            return 4.0 * PI * PI  # limit of pi sin(pi rho) / rho
        return 4.0 * PI * wp.sin(PI * rho) / rho

    return Kernels(angular_to_dir, angular_from_dir, angular_density, disk_inside, {})


LAYOUT = register(
    Layout(
        "angular",
        kernels=kernels,
        faces=1,
        face_shape=lambda size: (size, size),
        texel_solid_angle=texel_solid_angle,
        disk=True,
        description="angular map / light probe, square",
    )
)
