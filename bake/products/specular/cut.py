"""The light cut's traversal (light_cut in bake/products/specular/__init__.py has the rule and
its reasons: Walter et al. 2005, "Lightcuts", sec. 3-4)."""

import numpy as np

CUT_CHUNK_PAIRS = 1 << 22  # (tile, cell) pairs held at once: tiles of one chunk x the tree's cells
DENSE_MIN_ALIVE = 0.25  # a level's pairs are a dense block when at least this part of them is alive


def cut_entries(tree, c, tr, w_lobe, peaked, eps):
    """The light cut's (tile, entry) pairs, sorted by tile then entry (the index of a cell in the
    tree's levels one after another), for tiles of centre c (T, 3) and radius tr (T,) (light_cut
    in bake/products/specular/__init__.py: the rule and its reasons).

    Top-down over the tree as a dense (tiles of a chunk) x (cells of a level) pass per level --
    each cell's test depends on the tile and the cell alone -- so a cell is in a tile's cut when
    it passes the horizon test and the merge test and every ancestor passed the horizon test and
    failed the merge test. The same decisions, float for float (the same products summed in the
    same order), as the frontier of (tile, cell) pairs expanded level by level that it replaced
    (bench/bench_light_cut.py keeps it and asserts the same cut): 10^4 lamps in a 256 cube, the
    Charlie cut of a 128 level (~4800 of the lights a tile) 2.97 -> 1.66 s, GGX's 1.10 -> 1.00 s
    (load 2-3)."""
    offsets = np.cumsum([0] + [len(lev["rho"]) for lev in tree])
    n_all, nt, top = int(offsets[-1]), len(tr), len(tree) - 1
    rows = max(1, CUT_CHUNK_PAIRS // max(n_all, 1))
    out_t, out_e = [], []
    for t0 in range(0, nt, rows):
        t1 = min(nt, t0 + rows)
        ct, rt = c[t0:t1], tr[t0:t1, None]
        emit = np.zeros((t1 - t0, n_all), bool)
        alive = np.ones((t1 - t0, len(tree[top]["rho"])), bool)
        for m in range(top, -1, -1):
            lev = tree[m]
            # the alive (tile, cell) pairs: as a dense block over the cells alive in some tile of
            # the chunk, or one by one where few are (a narrow lobe's cut merges most cells early)
            if alive.mean() >= DENSE_MIN_ALIVE:
                cols = np.flatnonzero(alive.any(axis=0))
                d, rho = lev["dir64"][cols], lev["rho"][cols][None]
                dot = ct[:, None, 0] * d[None, :, 0] + ct[:, None, 1] * d[None, :, 1] + ct[:, None, 2] * d[None, :, 2]
                sel, r = (slice(None), cols), rt
                live = alive[:, cols]
            else:
                pt, pc = np.nonzero(alive)
                d, rho = lev["dir64"][pc], lev["rho"][pc]
                dot = ct[pt, 0] * d[:, 0] + ct[pt, 1] * d[:, 1] + ct[pt, 2] * d[:, 2]
                sel, r = (pt, pc), rt[pt, 0]
                live = True
            theta = np.arccos(np.clip(dot, -1.0, 1.0))
            gap = theta - r - rho
            keep = live & (gap < 0.5 * np.pi)  # else every member is below every texel's horizon
            if m == 0:
                ok = np.ones_like(keep)
            else:
                scale = np.maximum(w_lobe, np.maximum(gap, 0.0)) if peaked else w_lobe
                ok = rho <= eps * scale
            block = emit[:, offsets[m] : offsets[m + 1]]
            block[sel] = keep & ok
            if m == 0:
                break
            down = np.zeros(alive.shape, bool)
            down[sel] = keep & ~ok
            alive = down[:, tree[m - 1]["parent"]]  # a child is alive where its parent was passed down
        tt, ee = np.nonzero(emit)  # row-major: by tile, then entry
        out_t.append(tt + t0)
        out_e.append(ee)
    return np.concatenate(out_t), np.concatenate(out_e)
