"""Angular map (Debevec's light probe): the centre looks at -Z, the radius on the unit disk is
rho = theta / pi with theta the angle from -Z, and the rim is +Z (Debevec 1998).

d(omega) = sin(theta) d(theta) d(phi) = pi sin(pi rho) / rho dA. The texel solid angle is that
density integrated over the texel clipped to the disk (Gauss-Legendre, bake.layouts.disk).
"""

import numpy as np

from bake.layouts import Layout, register
from bake.layouts.disk import clipped_integral


def density(x, y):
    rho = np.sqrt(x * x + y * y)
    # pi sin(pi rho) / rho, with its limit pi^2 at the centre
    return np.pi * np.pi * np.sinc(rho)


def texel_solid_angle(h, w):
    return clipped_integral(h, w, density)[None]


LAYOUT = register(
    Layout(
        "angular",
        faces=1,
        face_shape=lambda size: (size, size),
        texel_solid_angle=texel_solid_angle,
        disk=True,
        description="angular map / light probe, square",
    )
)
