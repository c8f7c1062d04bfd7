"""Imported once by the forkserver process a `bake batch --cluster` starts (bake.pipeline.distributed,
Cluster): Dask, bake's modules and warp are imported and initialised there, and the code versions
computed, so that every LocalCluster worker forked from it starts with all of that done instead of
importing it again (each worker of a spawned cluster paid 2-3 s of CPU for it, on the same cores as
the client and each other)."""

from bake.pipeline import distributed

try:
    distributed._warm()
except Exception:  # noqa: BLE001 - a forkserver that fails here forks nothing: each worker warms up itself
    pass
