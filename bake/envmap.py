"""EnvMap: radiance over the sphere in one layout, as float32 (faces, h, w, 3) linear RGB."""

from dataclasses import dataclass, field

import numpy as np

from bake import layouts


# CIE Y of one unit of each primary of a working space: the Y row of its RGB -> XYZ matrix, keyed
# by the working-space names bake.ingest records in EnvMap.meta["working_space"]. Rec. 709
# (sRGB primaries, D65): ITU-R BT.709; ACEScg (AP1 primaries, ACES white): Academy S-2014-004.
# tests/ingest/test_ingest_cli.py checks the ACEScg row against OpenColorIO's own conversion.
REC709 = "Linear Rec.709 (sRGB)"
LUMA = {
    REC709: np.array([0.2126, 0.7152, 0.0722]),
    "ACEScg": np.array([0.2722287168, 0.6740817658, 0.0536895174]),
}


def luma_weights(meta=None):
    """Luminance weights of the working space named in `meta` (an EnvMap's; Rec. 709 when it
    names none)."""
    name = (meta or {}).get("working_space", REC709)
    if name not in LUMA:
        raise ValueError(f"no luminance weights for working space {name!r} (expected one of {', '.join(LUMA)})")
    return LUMA[name]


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

    def luma(self):
        """Luminance weights (3,) float64 of this map's working space (luma_weights)."""
        return luma_weights(self.meta)

    def mean_radiance(self):
        """Solid-angle-weighted mean radiance over the sphere, float64 RGB."""
        omega = self.solid_angles()
        return np.einsum("fhw,fhwc->c", omega, self.data.astype(np.float64)) / omega.sum()

    def stats(self):
        omega = self.solid_angles()
        valid = omega > 0
        wr, wg, wb = (float(c) for c in self.luma())
        lum = self.data[..., 0] * wr + self.data[..., 1] * wg + self.data[..., 2] * wb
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
