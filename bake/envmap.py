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


# Texels per block of weighted_sum: the float64 block (24 bytes a texel) stays in the core's cache.
SUM_BLOCK = 1 << 15


def weighted_sum(weight, rgb, block=SUM_BLOCK):
    """sum_i weight_i * rgb_i (float64 RGB) over texels in storage order, the bits of
    `np.einsum("fhw,fhwc->c", weight, rgb.astype(np.float64))` (a float64 product per texel and
    channel, added one texel after the other, measured equal on every layout's shape) without
    that 8-bytes-a-value copy of the map: each block is widened into one small buffer whose first
    row carries the sum so far with weight 1 (1 * s == s exactly), so the additions stay in the
    same order. 2048x1024: ~20 ms instead of ~35 ms, and 48 MB fewer allocated."""
    w = np.asarray(weight, dtype=np.float64).reshape(-1)
    x = np.asarray(rgb).reshape(-1, 3)
    if w.size != x.shape[0]:
        raise ValueError(f"weighted_sum: {w.size} weights for {x.shape[0]} texels")
    wb, xb = np.empty(block + 1), np.empty((block + 1, 3))
    wb[0], acc = 1.0, np.zeros(3)
    for s in range(0, w.size, block):
        k = min(block, w.size - s)
        xb[0] = acc
        wb[1 : k + 1] = w[s : s + k]
        xb[1 : k + 1] = x[s : s + k]
        acc = np.einsum("n,nc->c", wb[: k + 1], xb[: k + 1])
    return acc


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
        return weighted_sum(omega, self.data) / omega.sum()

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
