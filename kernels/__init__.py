"""Warp CPU kernels of bake, installed as `bake.kernels`.

Modules here define `@wp.func`s and kernel factories; import them only after
`bake.runtime.warp()` has initialised warp with the project's kernel cache.
"""
