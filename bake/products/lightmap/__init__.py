"""Lightmaps: a glTF scene's lightmapped nodes baked into texture atlases, per basis of the notes.

The package, one concept per module:
    (the integrator, bake.scene.lighting, and the bases a texel stores, bake.scene.bases, are the
    scene stage's: probes use them too)
    build.py      the bake: read -> unwrap -> raster -> unocclude -> gather -> post (bake.scene.*)
    write.py      the atlas images (EXR / KTX2 / DDS) and their JSON description
    gltf.py       the glTF copy: lightmap UVs as TEXCOORD_1 and the image references
    product.py    PRODUCT: the settings, the cache entry, read -> build -> write for configs and the CLI

Units: irradiance E in the scene's glTF units, not divided by pi (a Lambertian surface of albedo
rho shows rho E / pi). Frame: glTF's, which is bake's environment frame (bake.scene.model).
"""

from bake.scene.bases import BASES, SH_RECONSTRUCTIONS  # noqa: F401
