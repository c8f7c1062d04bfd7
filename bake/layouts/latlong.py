"""Lat-long (equirectangular) layout, Blinn & Newell 1976.

theta = pi v is the polar angle from +Y, phi = 2 pi (u - 1/2) the azimuth; the centre column
looks at -Z and u = 3/4 at +X (bake.kernels.layouts). A texel between polar angles theta0 and
theta1 spans  omega = (2 pi / W) (cos theta0 - cos theta1)  exactly.
"""

import numpy as np

from bake.layouts import Layout, register


def texel_solid_angle(h, w):
    theta = np.pi * np.arange(h + 1, dtype=np.float64) / h
    band = (2.0 * np.pi / w) * (np.cos(theta[:-1]) - np.cos(theta[1:]))
    return np.broadcast_to(band[None, :, None], (1, h, w)).copy()


LAYOUT = register(
    Layout(
        "latlong",
        faces=1,
        face_shape=lambda size: (max(size // 2, 1), size),
        texel_solid_angle=texel_solid_angle,
        description="equirectangular panorama, 2:1",
        even_size=True,  # width = 2 x height: an odd width would write a file that is not 2:1
    )
)
