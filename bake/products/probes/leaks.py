"""Leak prevention, in the order the bake applies it.

validity    a probe is invalid when more than `backface_threshold` of its sphere rays first meet
            a back face (trace.py): it sits inside geometry (a closed wall, under a floor seen
            from below), and what it sees there is no light a visible point receives. The share is
            stored per probe; the textures carry validity 1 / 0 in the SH alpha.
relocation  (Majercik et al. 2019 and its follow-up, Majercik, Marrs, Spjut & McGuire 2021,
            "Scaling Probe-Based Real-Time Dynamic Global Illumination for Production", JCGT
            10(2), sec. 4.1: probe relocation). Per iteration, from the geometry of the probe's
            sphere rays: an invalid probe moves through its nearest back face, to that hit and
            then `min_distance` along the face's normal (out of the wall on the side the back face
            looks at); a valid probe nearer than `min_distance` to the plane of its nearest front
            face (a probe on or at a surface) moves out along that face's normal to that distance. The total offset stays within +-max_offset per
            axis (0.45 spacing by default: a probe stays inside its own cell, so the grid order and
            trilinear interpolation still hold). Iterates until nothing moves or `iterations`.
            The offsets are stored: a shader's visibility test measures from the moved position.
dilation    probes still invalid after relocation take the mean of their valid (or already
            dilated) neighbours among the 26 around them, pass after pass (in index order, each
            pass from the previous pass's values), so a shader that does not weight by validity
            reads its neighbours' light rather than the black inside a wall. A probe with no valid
            probe anywhere keeps zero. States: 0 invalid (not reached), 1 valid, 2 relocated and
            valid, 3 dilated.
visibility  the shader's Chebyshev test on the distance moments (shade.py); the bake stores the
            moments, it does not apply it.
"""

import numpy as np

INVALID, VALID, RELOCATED, DILATED = 0, 1, 2, 3
STATES = {INVALID: "invalid", VALID: "valid", RELOCATED: "relocated", DILATED: "dilated"}


def relocate(geometry, positions, keys, *, threshold, min_distance, max_offset, iterations):
    """-> (offsets (N, 3), iterations run). `geometry(positions, keys)` -> trace.Traced (the
    sphere rays' geometry only)."""
    P = np.asarray(positions, np.float64)
    off = np.zeros_like(P)
    runs = 0
    for _ in range(int(iterations)):
        g = geometry(P + off, keys)
        runs += 1
        invalid = g.backface > threshold
        move = np.zeros_like(P)
        through = invalid & np.isfinite(g.back_t)
        # to the back face's hit point, then min_distance out along its normal (its front side)
        move[through] = (g.back_dir[through] * g.back_t[through, None] + g.back_ng[through] * min_distance)
        # the distance to the nearest front face's plane, h = t |d . n_g|; out along n_g to min_distance
        hit = np.isfinite(g.front_t)
        h = np.where(hit, np.where(hit, g.front_t, 0.0) * np.abs(np.sum(g.front_dir * g.front_ng, axis=1)), np.inf)
        near = ~invalid & hit & (h < min_distance)
        move[near] = g.front_ng[near] * (min_distance - h[near])[:, None]
        new = np.clip(off + move, -max_offset, max_offset)
        if np.array_equal(new, off):
            break
        off = new
    return off, runs


def neighbours(counts):
    """(N, 26) indices of each probe's neighbours (-1 outside the grid), in a fixed order."""
    nx, ny, nz = counts
    k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
    i, j, k = i.reshape(-1), j.reshape(-1), k.reshape(-1)
    out = []
    for dz in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if dx == dy == dz == 0:
                    continue
                a, b, c = i + dx, j + dy, k + dz
                inside = (a >= 0) & (a < nx) & (b >= 0) & (b < ny) & (c >= 0) & (c < nz)
                out.append(np.where(inside, a + nx * (b + ny * c), -1))
    return np.stack(out, axis=1)


def dilate(arrays, valid, counts, max_passes=None):
    """Fill the invalid probes of each (N, ...) array in `arrays` from their neighbours (the
    module docstring) -> (filled arrays, dilated mask (N,), passes)."""
    nb = neighbours(counts)
    have = np.asarray(valid, bool).copy()
    dilated = np.zeros(len(have), bool)
    out = [np.array(a, np.float64, copy=True) for a in arrays]
    passes = 0
    limit = max_passes if max_passes is not None else sum(counts)
    while not have.all() and passes < limit:
        ok = (nb >= 0) & have[np.maximum(nb, 0)]
        todo = ~have & ok.any(axis=1)
        if not todo.any():
            break
        rows = np.flatnonzero(todo)
        for a in out:
            acc = np.zeros((len(rows),) + a.shape[1:])
            cnt = np.zeros(len(rows))
            for c in range(nb.shape[1]):  # neighbours in a fixed order
                m = ok[rows, c]
                acc[m] += a[nb[rows[m], c]]
                cnt += m
            a[rows] = acc / cnt.reshape((-1,) + (1,) * (a.ndim - 1))
        have[rows] = True
        dilated[rows] = True
        passes += 1
    return out, dilated, passes
