"""The convert product: one environment resampled into another layout (bake.resample)."""
