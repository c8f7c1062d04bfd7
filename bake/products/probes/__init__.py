"""Irradiance probe volumes of a glTF scene (issue 18): a grid of probes traced with embree, stored
as SH L1 / L2 and DDGI-style octahedral irradiance + distance moments, with validity, relocation,
dilation and the visibility test against leaks. product.py is the protocol, build.py the stages."""
