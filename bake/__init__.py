"""bake: an asset-baking pipeline for image-based lighting.

ingest -> layouts -> products -> writers. See README.md for the conventions.
"""

__version__ = "0.1.0"
