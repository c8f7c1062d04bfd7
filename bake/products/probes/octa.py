"""Per-probe octahedral maps (DDGI's irradiance and distance atlases), in bake's octahedral
convention (bake/layouts/octahedral.py: the square [-1, 1]^2, x along u, z along v, centre +Y,
corners -Y).

A probe's map has n x n interior texels; texel (row r, col c) stands for the direction

    d(r, c) = normalize(octahedron_point(x, z)),  x = 2 (c + 1/2) / n - 1,  z = 2 (r + 1/2) / n - 1

and `square(d)` is the inverse (d / |d|_1 folded back). Stored tiles have a one-texel border
(Majercik et al. 2019, "Dynamic Diffuse Global Illumination with Ray-Traced Irradiance Fields",
JCGT 8(2), sec. 4 and its listing of the border copy): crossing an edge of the square at u lands
on the same edge at 1 - u (the octahedron's fold), so the border row above row 0 is row 0
mirrored left-right, the border column left of column 0 is column 0 mirrored top-bottom, and each
border corner is the diagonally opposite interior corner. A bilinear fetch anywhere inside the
tile's interior area then blends texels that are neighbours on the sphere.
"""

import numpy as np

from bake.layouts.octahedral import octahedron_point


def texel_directions(n):
    """(n, n, 3) unit directions of the interior texel centres."""
    c = (np.arange(n, dtype=np.float64) + 0.5) * (2.0 / n) - 1.0
    z, x = np.meshgrid(c, c, indexing="ij")
    p = octahedron_point(x, z)
    return p / np.linalg.norm(p, axis=-1, keepdims=True)


def square(d):
    """(x, z) in [-1, 1]^2 of directions d (..., 3): d / |d|_1, the lower half folded out."""
    d = np.asarray(d, np.float64)
    p = d / np.sum(np.abs(d), axis=-1, keepdims=True)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    lower = y < 0.0
    sx = np.where(x >= 0.0, 1.0, -1.0)
    sz = np.where(z >= 0.0, 1.0, -1.0)
    return np.where(lower, (1.0 - np.abs(z)) * sx, x), np.where(lower, (1.0 - np.abs(x)) * sz, z)


def with_border(tiles):
    """(..., n, n, C) interior tiles -> (..., n + 2, n + 2, C) with the octahedral border."""
    t = np.asarray(tiles)
    out = np.zeros(t.shape[:-3] + (t.shape[-3] + 2, t.shape[-2] + 2, t.shape[-1]), t.dtype)
    out[..., 1:-1, 1:-1, :] = t
    out[..., 0, 1:-1, :] = t[..., 0, ::-1, :]  # above row 0: row 0 mirrored
    out[..., -1, 1:-1, :] = t[..., -1, ::-1, :]
    out[..., 1:-1, 0, :] = t[..., ::-1, 0, :]  # left of column 0: column 0 mirrored
    out[..., 1:-1, -1, :] = t[..., ::-1, -1, :]
    out[..., 0, 0, :] = t[..., -1, -1, :]  # corners: the opposite interior corner
    out[..., 0, -1, :] = t[..., -1, 0, :]
    out[..., -1, 0, :] = t[..., 0, -1, :]
    out[..., -1, -1, :] = t[..., 0, 0, :]
    return out


def sample(bordered, d):
    """Bilinear fetch of bordered tiles (P, n + 2, n + 2, C) in directions d (P, 3) -> (P, C):
    what a shader's hardware filter reads at the direction's place in the tile's interior."""
    b = np.asarray(bordered, np.float64)
    n = b.shape[-2] - 2
    x, z = square(d)
    fc = (x + 1.0) * 0.5 * n + 0.5  # bordered texel coordinates: interior texel c is at c + 1.5
    fr = (z + 1.0) * 0.5 * n + 0.5
    c0 = np.clip(np.floor(fc).astype(np.int64), 0, n)
    r0 = np.clip(np.floor(fr).astype(np.int64), 0, n)
    ac = np.clip(fc - c0, 0.0, 1.0)[:, None]
    ar = np.clip(fr - r0, 0.0, 1.0)[:, None]
    i = np.arange(len(b))
    v00, v01 = b[i, r0, c0], b[i, r0, c0 + 1]
    v10, v11 = b[i, r0 + 1, c0], b[i, r0 + 1, c0 + 1]
    return (1 - ar) * ((1 - ac) * v00 + ac * v01) + ar * ((1 - ac) * v10 + ac * v11)
