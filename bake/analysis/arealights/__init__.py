"""Area-light approximations of the notes, measured against brute-force ground truth.

Everything is float64 numpy, vectorised over shade points. Local frame: the shading point is the
origin, n = +z, v = (sin theta_v, 0, cos theta_v); every light has uniform radiance L = 1, so the
"shaded value" is

    diffuse   E  = int_light (n.l)+ dl                         (irradiance; Lambert L_o = rho E / pi)
    specular  Ls = int_light f_ggx(v, l) (n.l)+ dl             (GGX, height-correlated Smith, F = 1)

the same BRDF as bake's DFG and LTC tables (bake.products.ltc: "F = 1"). alpha = roughness^2
(bake.brdf.roughness_to_alpha).

Approximations (formulas and sources at each function; docs/arealights.md has the table):

    sphere, diffuse    point light at the centre (exact above the horizon), the notes' wrap forms
    sphere, specular   roughness widening alpha' = saturate(alpha + r / (2 d)); representative point
                       with Karis's normalisation (alpha / alpha')^2
    tube, diffuse      the closed-form line integral (horizon-clipped) + end caps
    tube, specular     representative point (closest point of the segment to the reflection ray)
    polygon, diffuse   vector irradiance n.e (unclipped) and the clipped edge-sum form factor
    polygon, specular  LTC with bake's own fitted table (bake.products.ltc.build)

Ground truth: multiple importance sampling (balance heuristic, one light sample and one BRDF sample
per index) with randomised quasi-Monte Carlo points (a Hammersley set under independent
Cranley-Patterson shifts); the spread over the shifts gives each configuration's own standard error.

    light sampling   sphere: uniform in the subtended cone (pdf 1 / Omega);
                     capsule: uniform over its surface area (pdf |x|^2 / (A cos theta_x), front faces);
                     polygon: spherical triangles (Arvo 1995), pdf 1 / Omega
    BRDF sampling    GGX visible normals (Heitz 2018, pdf G1(v) D(h) / (4 n.v)), or cosine (pdf n.l / pi)

References
  Karis 2013, "Real Shading in Unreal Engine 4" (SIGGRAPH course notes): widening, representative
      point, sphere normalisation (alpha / alpha')^2, tube lights.
  Akenine-Moller et al. 2018, "Real-Time Rendering", 4th ed., section 10.1 (the notes' source):
      c_light = L r^2 / d^2, wrap lighting, the line integral (eq. 10.15), vector irradiance.
  Lambert 1760 / Arvo 1995, "Applications of Irradiance Tensors ..." (polygon edge integral).
  Arvo 1995, "Stratified Sampling of Spherical Triangles" (SIGGRAPH).
  Heitz, Dupuy, Hill, Neubelt 2016, "Real-Time Polygonal-Light Shading with LTC".
  Heitz 2018, "Sampling the GGX Distribution of Visible Normals".
  Snyder 1996, "Area Light Sources for Real-Time Graphics" (sphere under the horizon, closed form).
  Veach 1997, thesis, ch. 9 (balance heuristic).
"""

# The study in its parts; the package's names are theirs (tests and the report use them).
from bake.analysis.arealights.approximations import *  # noqa: F401,F403
from bake.analysis.arealights.constants import *  # noqa: F401,F403
from bake.analysis.arealights.geometry import *  # noqa: F401,F403
from bake.analysis.arealights.study import *  # noqa: F401,F403
from bake.analysis.arealights.truth import *  # noqa: F401,F403
from bake.brdf import hammersley  # noqa: F401 (the study's sample points)
