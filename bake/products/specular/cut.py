"""The light cut's traversal (light_cut in bake/products/specular/__init__.py has the rule and
its reasons: Walter et al. 2005, "Lightcuts", sec. 3-4)."""

import numpy as np

CUT_CHUNK_PAIRS = 1 << 22  # tiles of one chunk x the tree's cells: bounds the (tile, cell) pairs held at once


def children(tree):
    """Per tree level m >= 1, the CSR of each cell's children at m - 1: (start (C_m + 1,), order):
    the children of cell p are tree[m - 1] cells order[start[p] : start[p + 1]]. Built once per
    tree (kept in its level dicts as "kids")."""
    for m in range(1, len(tree)):
        if "kids" not in tree[m]:
            parent = tree[m - 1]["parent"]
            start = np.concatenate([[0], np.cumsum(np.bincount(parent, minlength=len(tree[m]["rho"])))])
            tree[m]["kids"] = (start, np.argsort(parent, kind="stable"))
    return [None] + [tree[m]["kids"] for m in range(1, len(tree))]


def cut_entries(tree, c, tr, w_lobe, peaked, eps):
    """The light cut's (tile, entry) pairs, sorted by tile then entry (the index of a cell in the
    tree's levels one after another), for tiles of centre c (T, 3) and radius tr (T,) (light_cut
    in bake/products/specular/__init__.py: the rule and its reasons).

    Top-down over the tree, as a list of the alive (tile, cell) pairs per level -- each cell's
    test depends on the tile and the cell alone: a cell is in a tile's cut when it passes the
    horizon test and the merge test and every ancestor passed the horizon test and failed the
    merge test; the children of a pair that is passed down (the tree's CSR, `children`) are the
    next level's alive pairs. Work and memory follow the alive pairs, not tiles x cells: the
    dense tile x cell blocks of before (and their final nonzero over tiles x all entries) were
    3/5 of the 128 level's cut on empty_warehouse_01_1k. The same decisions, float for float
    (the same products summed in the same order), as the frontier of (tile, cell) pairs expanded
    level by level that it replaced (bench/bench_light_cut.py keeps it and asserts the same cut)."""
    offsets = np.cumsum([0] + [len(lev["rho"]) for lev in tree])
    n_all, nt, top = int(offsets[-1]), len(tr), len(tree) - 1
    kids = children(tree)
    rows = max(1, CUT_CHUNK_PAIRS // max(n_all, 1))
    keys = []
    n_top = len(tree[top]["rho"])
    for t0 in range(0, nt, rows):
        t1 = min(nt, t0 + rows)
        pt = np.repeat(np.arange(t0, t1), n_top)  # every (tile, top cell) pair is alive
        pc = np.tile(np.arange(n_top), t1 - t0)
        for m in range(top, -1, -1):
            lev = tree[m]
            d, rho = lev["dir64"][pc], lev["rho"][pc]
            dot = c[pt, 0] * d[:, 0] + c[pt, 1] * d[:, 1] + c[pt, 2] * d[:, 2]
            theta = np.arccos(np.clip(dot, -1.0, 1.0))
            gap = theta - tr[pt] - rho
            keep = gap < 0.5 * np.pi  # else every member is below every texel's horizon
            if m == 0:
                keys.append(pt[keep] * n_all + pc[keep])
                break
            scale = np.maximum(w_lobe, np.maximum(gap, 0.0)) if peaked else w_lobe
            ok = rho <= eps * scale
            emit = keep & ok
            keys.append(pt[emit] * n_all + (offsets[m] + pc[emit]))
            down = keep & ~ok
            dt, dc = pt[down], pc[down]
            start, order = kids[m]
            cnt = start[dc + 1] - start[dc]
            # each passed-down pair's children: start[dc] + 0 .. cnt - 1, in order
            pt = np.repeat(dt, cnt)
            pc = order[np.repeat(start[dc] - (np.cumsum(cnt) - cnt), cnt) + np.arange(int(cnt.sum()))]
    key = np.sort(np.concatenate(keys)) if keys else np.zeros(0, np.int64)
    return key // n_all, key % n_all
