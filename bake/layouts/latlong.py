"""Lat-long (equirectangular) layout, Blinn & Newell 1976.

theta = pi v is the polar angle from +Y, phi = 2 pi (u - 1/2) the azimuth; the centre column
looks at -Z and u = 3/4 at +X (bake.kernels.layouts). A texel between polar angles theta0 and
theta1 spans  omega = (2 pi / W) (cos theta0 - cos theta1)  exactly.
"""

import functools

import numpy as np

from bake.layouts import Kernels, Layout, register


def texel_solid_angle(h, w):
    theta = np.pi * np.arange(h + 1, dtype=np.float64) / h
    band = (2.0 * np.pi / w) * (np.cos(theta[:-1]) - np.cos(theta[1:]))
    return np.broadcast_to(band[None, :, None], (1, h, w)).copy()


@functools.cache
def kernels():
    """The warp functions of this layout (the contract: bake.kernels.layouts' docstring): built on
    first use, so importing the layout (ingest, `bake info`, `bake plan`) does not import warp."""
    import warp as wp

    from bake.kernels.layouts import PI, TWO_PI, atan2_fast, one_inside

    @wp.func
    def latlong_to_dir(face: int, u: float, v: float):
        theta = PI * v
        phi = TWO_PI * (u - 0.5)
        st = wp.sin(theta)
        return wp.vec3(st * wp.sin(phi), wp.cos(theta), -st * wp.cos(phi))

    @wp.func
    def latlong_from_dir(d: wp.vec3):
        theta = wp.acos(wp.clamp(d[1], -1.0, 1.0))
        phi = wp.atan2(d[0], -d[2])
        return wp.vec3(0.0, phi / TWO_PI + 0.5, theta / PI)

    @wp.func
    def latlong_density(face: int, u: float, v: float):
        # d(omega) = sin(theta) d(theta) d(phi), theta = pi v, phi = 2 pi u
        return 2.0 * PI * PI * wp.abs(wp.sin(PI * v))

    @wp.func
    def latlong_from_dir_fast(d: wp.vec3):
        """latlong_from_dir with atan2_fast; the polar angle as atan2(rho, y), not acos(y)."""
        theta = atan2_fast(wp.sqrt(d[0] * d[0] + d[2] * d[2]), d[1])
        phi = atan2_fast(d[0], -d[2])
        return wp.vec3(0.0, phi * (1.0 / TWO_PI) + 0.5, theta * (1.0 / PI))

    @wp.func
    def latlong_density_fast(face: int, u: float, v: float):
        """latlong_density without a libm call, to ~1e-7 relative: |sin(pi v)| = |sin(pi t)| for
        t = v - round(v) in [-1/2, 1/2], then sin's Taylor series to x^11 on [-pi/2, pi/2]
        (remainder <= (pi/2)^13 / 13! < 6e-8)."""
        x = PI * (v - wp.round(v))
        z = x * x
        s = x * (1.0 + z * (-1.0 / 6.0 + z * (1.0 / 120.0 + z * (-1.0 / 5040.0 + z * (1.0 / 362880.0 - z * (1.0 / 39916800.0))))))
        return 2.0 * PI * PI * wp.abs(s)

    return Kernels(latlong_to_dir, latlong_from_dir, latlong_density, one_inside, {"from_dir": latlong_from_dir_fast, "from_ray": latlong_from_dir_fast, "density": latlong_density_fast})


LAYOUT = register(
    Layout(
        "latlong",
        kernels=kernels,
        faces=1,
        face_shape=lambda size: (max(size // 2, 1), size),
        texel_solid_angle=texel_solid_angle,
        description="equirectangular panorama, 2:1",
        even_size=True,  # width = 2 x height: an odd width would write a file that is not 2:1
    )
)
