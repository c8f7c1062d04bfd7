"""EnvMap: radiance over the sphere in one layout, as float32 (faces, h, w, 3) linear RGB."""

from dataclasses import dataclass, field

import numpy as np

from bake import layouts


@dataclass
class EnvMap:
    layout: str
    data: np.ndarray  # (faces, h, w, 3) float32, linear radiance in the working space
    meta: dict = field(default_factory=dict)  # source, colour space, assumptions made on ingest

    def __post_init__(self):
        lay = layouts.get(self.layout)
        self.data = np.ascontiguousarray(self.data, dtype=np.float32)
        if self.data.ndim != 4 or self.data.shape[0] != lay.faces or self.data.shape[3] != 3:
            raise ValueError(f"{self.layout} data must be ({lay.faces}, h, w, 3), got {self.data.shape}")

    @property
    def faces(self):
        return self.data.shape[0]

    @property
    def height(self):
        return self.data.shape[1]

    @property
    def width(self):
        return self.data.shape[2]

    def solid_angles(self):
        """Exact solid angle of every texel, (faces, h, w) float64 (zero outside a disk)."""
        return layouts.get(self.layout).texel_solid_angle(self.height, self.width)

    def mean_radiance(self):
        """Solid-angle-weighted mean radiance over the sphere, float64 RGB."""
        omega = self.solid_angles()
        return np.einsum("fhw,fhwc->c", omega, self.data.astype(np.float64)) / omega.sum()

    def stats(self):
        omega = self.solid_angles()
        valid = omega > 0
        lum = self.data[..., 0] * 0.2126 + self.data[..., 1] * 0.7152 + self.data[..., 2] * 0.0722
        lv = lum[valid]
        pos = lv[lv > 0]
        return {
            "layout": self.layout,
            "faces": self.faces,
            "width": self.width,
            "height": self.height,
            "min": self.data[valid].min(axis=0).tolist(),
            "max": self.data[valid].max(axis=0).tolist(),
            "mean": self.mean_radiance().tolist(),
            "max_luminance": float(lv.max()) if lv.size else 0.0,
            "min_nonzero_luminance": float(pos.min()) if pos.size else 0.0,
            "dynamic_range": float(pos.max() / pos.min()) if pos.size else 0.0,
        }
