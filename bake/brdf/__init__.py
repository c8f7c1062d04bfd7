"""The one roughness convention of bake.

Every product (specular chains, DFG tables, LTC tables) and every kernel takes *perceptual*
roughness r in [0, 1] from the user and converts it here, once:

    alpha = r^2        (Burley 2012, "Physically-Based Shading at Disney", section 5.4;
                        Karis 2013, "Real Shading in Unreal Engine 4")

alpha is the GGX / Trowbridge-Reitz width (the "alpha_g" of Walter et al. 2007) and, for the
cloth lobe, the exponent parameter of the Charlie NDF (Estevez & Kulla 2017), as Filament does.
No clamping happens here: guards against alpha = 0 belong to the integrators that need them and
are documented there.
"""

import numpy as np


def roughness_to_alpha(roughness):
    """Perceptual roughness r -> microfacet width alpha = r^2 (scalar or array, same shape)."""
    r = np.asarray(roughness, dtype=np.float64)
    alpha = r * r
    return float(alpha) if alpha.ndim == 0 else alpha
