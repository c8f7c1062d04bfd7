"""Probe placement: a regular grid over a box, and the cell lookup a shader does.

The box is the scene's bounds (every mesh, static or not: dynamic objects move inside it) or the
configured `box` [[x0, y0, z0], [x1, y1, z1]]. Per axis the grid has

    count = floor(extent / spacing + 1e-9) + 1,   origin = centre - (count - 1) spacing / 2,

so the probes cover the box with its centre at the grid's centre, the outermost ones within
spacing / 2 of its faces (on them when the extent is a multiple of the spacing). An axis whose
extent is below the spacing (a flat scene, a one-probe volume) gets one probe at its centre.
Probe (i, j, k) is at origin + spacing (i, j, k); its linear index is i + nx (j + ny k) (x
fastest), the order of every per-probe array, of the JSON and of the textures' slices.

Not done: placing probes more densely near geometry (an adaptive grid would need a sparse layout
in the textures and the shader); the grid is uniform, and relocation (leaks.py) moves the probes
that land in or on geometry.
"""

from dataclasses import dataclass

import numpy as np

from bake.errors import ConfigError


@dataclass
class Grid:
    origin: np.ndarray  # (3,) world position of probe (0, 0, 0)
    spacing: float  # metres between neighbours along each axis
    counts: tuple  # (nx, ny, nz)

    @property
    def size(self):
        return int(np.prod(self.counts))

    def positions(self):
        """(N, 3) float64 probe positions in linear-index order (x fastest)."""
        nx, ny, nz = self.counts
        k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
        ijk = np.stack([i, j, k], axis=-1).reshape(-1, 3).astype(np.float64)
        return self.origin[None, :] + self.spacing * ijk

    def index(self, i, j, k):
        nx, ny, _ = self.counts
        return i + nx * (j + ny * k)

    def cell(self, x):
        """For points x (M, 3): the base corner (M, 3) int and the fractions (M, 3) of the cell
        that holds them (points outside the grid are clamped to its border cells; an axis of one
        probe has fraction 0)."""
        g = (np.asarray(x, np.float64) - self.origin) / self.spacing
        top = np.maximum(np.asarray(self.counts) - 2, 0)
        base = np.clip(np.floor(g).astype(np.int64), 0, top)
        frac = np.clip(g - base, 0.0, 1.0)
        frac = np.where(np.asarray(self.counts) > 1, frac, 0.0)
        return base, frac


def grid_over(lo, hi, spacing, max_probes, where="probes"):
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()) or (hi < lo).any():
        raise ConfigError(where, f"box {lo.tolist()} - {hi.tolist()} (expected finite corners with min <= max)")
    if not (np.isfinite(spacing) and spacing > 0):
        raise ConfigError(where, f"spacing {spacing!r} (expected a distance > 0 in metres)")
    counts = np.floor((hi - lo) / spacing + 1e-9).astype(np.int64) + 1
    if float(np.prod(counts.astype(np.float64))) > max_probes:
        raise ConfigError(where, f"{' x '.join(str(int(c)) for c in counts)} = {int(np.prod(counts))} probes at spacing "
                                 f"{spacing} m over {(hi - lo).round(3).tolist()} m (expected at most max_probes = "
                                 f"{max_probes}: raise the spacing or max_probes)")
    centre = 0.5 * (lo + hi)
    origin = centre - 0.5 * (counts - 1) * spacing
    return Grid(origin, float(spacing), tuple(int(c) for c in counts))


def corners(grid, x):
    """The 8 (or fewer: 1-probe axes repeat a corner with weight 0) surrounding probes of points
    x (M, 3): indices (M, 8) and trilinear weights (M, 8), corner order (dx, dy, dz) with dx fastest."""
    base, frac = grid.cell(x)
    idx, wts = [], []
    for dz in (0, 1):
        for dy in (0, 1):
            for dx in (0, 1):
                d = np.array([dx, dy, dz])
                c = np.minimum(base + d, np.asarray(grid.counts) - 1)
                w = np.prod(np.where(d == 1, frac, 1.0 - frac), axis=-1)
                idx.append(grid.index(c[:, 0], c[:, 1], c[:, 2]))
                wts.append(w)
    return np.stack(idx, axis=1), np.stack(wts, axis=1)
