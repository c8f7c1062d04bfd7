"""The study's constants: the GGX width floor, the relative-error floor, the roughness bands and the
sizes of a run."""

# GGX width floor: the roughness axis of the configurations starts at 0.03 (alpha 9e-4), so this only
# guards alpha = 0 passed by a caller (D is a delta there).
ALPHA_MIN = 1e-5

# Relative errors are taken against max(truth, FLOOR * facing), `facing` being the truth for the same
# light turned to face the lobe (normal or mirror direction): a light that has set below the horizon
# but that an approximation still shows counts as error instead of dividing by ~0.
FLOOR = 1e-2

ROUGHNESS_BANDS = ((0.0, 0.1), (0.1, 0.3), (0.3, 0.6), (0.6, 1.0001))

# Configurations per (light, brdf), Hammersley points per shift, shifts (independent randomisations)
SIZES = {
    # small: the CI size; a 16 x 16 LTC table fits in ~0.6 s idle (32: ~2.5 s, 64: ~8 s since the
    # float64 fit), and only the structure of the small result is asserted on
    "small": {"configs": 24, "points": 512, "shifts": 4, "ltc_size": 16, "timing": (4000, 3)},
    "full": {"configs": 160, "points": 4096, "shifts": 8, "ltc_size": 64, "timing": (20000, 5)},
}

CHUNK = 400_000  # (configs x samples) elements per vectorised block (~10 MB per 3-vector)

__all__ = ['ALPHA_MIN', 'FLOOR', 'ROUGHNESS_BANDS', 'SIZES', 'CHUNK']
