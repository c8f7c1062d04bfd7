"""The constants of the BRDF library, defined once: read by the numpy side (bake.brdf) and by the
warp side (kernels/brdf.py, as `wp.constant`s of these very Python floats).

PI is the float64 nearest to pi; in a float32 kernel warp rounds it to the float32 nearest to pi.
"""

PI = 3.14159265358979323846
TWO_PI = 6.28318530717958647692
INV_PI = 0.31830988618379067154

# Smith Lambda's guard: (n.w)^2 is floored here so that Lambda stays finite at n.w = 0 (grazing
# directions, where Lambda -> inf and G1 -> 0). Callers only evaluate it for n.w > 0; the floor
# changes nothing above n.w = 1e-6.
LAMBDA_COS2_MIN = 1.0e-12

# Below |x| < EXPM1_SERIES, exp(x) - 1 is taken as its 3-term series (relative error < x^3 / 24):
# used by the Charlie sampler's cos^2 = -expm1(2 ln s), which keeps its digits as s -> 1.
EXPM1_SERIES = 1.0e-3
