"""Local reflection probes: cube captures of a glTF scene, ray traced from points inside it, then
prefiltered into GGX chains by bake's specular product.

The package, one concept per module:
    place.py      where the probes go (configured points, scene or node extras, one per enclosed
                  room), the inside-a-wall and on-a-surface checks, the parallax proxy and the
                  influence volume
    capture.py    the cube capture: per texel s x s rays; the radiance a ray brings back (the
                  environment, or the surface's emission + Lambert (the lightmap integrator's
                  irradiance, bounces included) + GGX direct light)
    build.py      read -> place -> capture -> prefilter (bake.products.specular.prefilter)
    write.py      the KTX2 cube array, the JSON of proxies and influence volumes, the glTF copy
    product.py    PRODUCT: settings, the planner's decision, read -> build -> write

docs/reflection-probes.md states the rules and the measured accuracy.
"""
