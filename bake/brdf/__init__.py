"""bake's BRDF and sampling library (numpy, float64), and its one roughness convention.

    bake/brdf/constants.py   PI, TWO_PI, INV_PI and the numerical guards, defined once; the warp
                             side (kernels/brdf.py) reads the same Python floats
    bake/brdf/microfacet.py  GGX D, Lambda, G1, G2, V; the VNDF and D cos triads; Charlie D with
                             Neubelt V and its D cos triad; the N = V = R prefilter lobes
    bake/brdf/sampling.py    the cosine-lobe triad, the Hammersley set
    kernels/brdf.py          the same functions as warp functions (float32), same float order

Every sampler is a triad X_sample / X_pdf / X_invert (pbrt-v4 style); each pdf is a density with
respect to solid angle. tests/brdf/test_brdf_library.py checks both sides against each other and
against the independent twin tests/reference/brdf_ref.py (pdf normalisation, round trips,
chi-square goodness of fit of every sampler).

Roughness.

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

from .constants import INV_PI, PI, TWO_PI  # noqa: F401
from .microfacet import (  # noqa: F401
    charlie_d, charlie_dcos_cos2, charlie_dcos_invert, charlie_dcos_pdf, charlie_dcos_sample, charlie_lobe_nv,
    ggx_d, ggx_dcos_cos2, ggx_dcos_invert, ggx_dcos_pdf, ggx_dcos_sample, ggx_g1, ggx_g2, ggx_g2_over_g1,
    ggx_lambda, ggx_lobe_nv, ggx_v, ggx_vndf_invert, ggx_vndf_pdf, ggx_vndf_sample, mirror_pdf, neubelt_v,
)
from .sampling import cosine_invert, cosine_pdf, cosine_sample, hammersley, radical_inverse_2  # noqa: F401


def roughness_to_alpha(roughness):
    """Perceptual roughness r -> microfacet width alpha = r^2 (scalar or array, same shape)."""
    r = np.asarray(roughness, dtype=np.float64)
    alpha = r * r
    return float(alpha) if alpha.ndim == 0 else alpha
