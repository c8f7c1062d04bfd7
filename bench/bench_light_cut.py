"""The light cut with many lamps: the cut's traversal (bake/products/specular/cut.py) against the
frontier it replaced (kept here as the reference: the same decisions, so the same cut, asserted),
and the whole chain per lobe.

    python bench/bench_light_cut.py [--lamps 10000] [--source 256] [--size 128] [--lobes ggx charlie]

Scene: tests/products/test_specular_lights.py lamps(): a dim sky with `--lamps` texels of ~1e3 x
the sky. Per lobe: the cut of the --size level (r 0: alpha 0.1 for Charlie, its clamp) by both
traversals (seconds, one thread, numpy), the lights a tile reads, and the --size chain at draft
(--min-size 8) with its kernel CPU-s (the cuts included: they run inside the kernel timing) and
wall seconds. Prints the load average: the machine is shared.
"""

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))

from bake import layouts  # noqa: E402
from bake.products import specular as S  # noqa: E402
from tests.products.test_specular_lights import lamps  # noqa: E402


def frontier_cut(tree, layout, h, w, w_lobe, peaked, eps=S.LIGHT_CUT_EPS, shift=S.LIGHT_TILE_SHIFT):
    """light_cut before cut.py: (tile, cell) pairs expanded level by level (the rule's reference)."""
    faces = layouts.get(layout).faces
    tw, th = -(-w >> shift) if w > (1 << shift) else 1, -(-h >> shift) if h > (1 << shift) else 1
    if tw == 1 and th == 1:
        shift = S.NO_TILES
    d = S.texel_directions(layout, h, w, np.arange(faces * h * w)).astype(np.float64).reshape(faces, h, w, 3)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    yy, xx = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
    tile = ((np.arange(faces)[:, None, None] * th + (np.minimum(yy >> min(shift, 20), th - 1))[None]) * tw
            + np.minimum(xx >> min(shift, 20), tw - 1)[None]).reshape(-1)
    nt = faces * th * tw
    c = np.zeros((nt, 3))
    np.add.at(c, tile, d.reshape(-1, 3))
    c /= np.linalg.norm(c, axis=1, keepdims=True)
    tr = np.zeros(nt)
    np.maximum.at(tr, tile, np.arccos(np.clip(np.sum(d.reshape(-1, 3) * c[tile], axis=1), -1.0, 1.0)))
    tr += 2.0 * np.sqrt(2.0) / min(h, w)
    out_t, out_e = [], []
    offsets = np.cumsum([0] + [len(lev["rho"]) for lev in tree])
    top = len(tree) - 1
    pt = np.repeat(np.arange(nt), len(tree[top]["rho"]))
    pc = np.tile(np.arange(len(tree[top]["rho"])), nt)
    for m in range(top, -1, -1):
        lev = tree[m]
        theta = np.arccos(np.clip(np.sum(c[pt] * lev["dir64"][pc], axis=1), -1.0, 1.0))
        gap = theta - tr[pt] - lev["rho"][pc]
        keep = gap < 0.5 * np.pi
        pt, pc, gap = pt[keep], pc[keep], gap[keep]
        scale = np.maximum(w_lobe, np.maximum(gap, 0.0)) if peaked else w_lobe
        ok = (lev["rho"][pc] <= eps * scale) | (m == 0)
        out_t.append(pt[ok])
        out_e.append(offsets[m] + pc[ok])
        if m == 0:
            break
        pt, pc = pt[~ok], pc[~ok]
        child = tree[m - 1]["parent"]
        order = np.argsort(child, kind="stable")
        start = np.searchsorted(child[order], np.arange(len(lev["rho"])))
        count = np.bincount(child, minlength=len(lev["rho"]))
        n = count[pc]
        rep = np.repeat(np.arange(len(pc)), n)
        k = np.arange(rep.size) - np.repeat(np.cumsum(n) - n, n)
        pt, pc = pt[rep], order[start[pc][rep] + k]
    et, ee = np.concatenate(out_t), np.concatenate(out_e)
    o = np.lexsort((ee, et))
    return et[o], ee[o]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--lamps", type=int, default=10000)
    ap.add_argument("--source", type=int, default=256)
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--lobes", nargs="+", default=["ggx", "charlie"])
    a = ap.parse_args()
    env = lamps(a.source, a.lamps)
    _, ldir, lrad, lidx = S.split_lights(env, max_lights=0, with_index=True)
    tree = S.light_tree(lidx, ldir, lrad, 6, a.source, a.source, env.luma())
    print(f"load average {os.getloadavg()[0]:.2f}; {len(ldir)} lights in a {a.source} cube")
    print("| lobe | lights a tile | cut.py s | frontier s | same cut | chain kernel CPU-s | chain wall s |")
    print("|---|---:|---:|---:|---|---:|---:|")
    for lobe in a.lobes:
        alpha = S.CHARLIE_ALPHA_MIN if lobe == "charlie" else S.roughness_to_alpha(0.125)
        wl = S.lobe_half_width(lobe, alpha)
        t0 = time.perf_counter()
        d, r, first, count, *_ = S.light_cut(tree, "cube", a.size, a.size, wl, lobe != "charlie")
        t1 = time.perf_counter()
        et, ee = frontier_cut(tree, "cube", a.size, a.size, wl, lobe != "charlie")
        t2 = time.perf_counter()
        same = np.array_equal(np.bincount(et, minlength=len(count)), count) and np.array_equal(
            np.concatenate([lev["dir"] for lev in tree])[ee], d)
        w0 = time.perf_counter()
        ch = S.prefilter(env, a.size, lobe=lobe, quality="draft", min_size=8)
        print(f"| {lobe} | {count.mean():.0f} | {t1 - t0:.2f} | {t2 - t1:.2f} | {same} | {ch.seconds['kernel_cpu']:.2f} | "
              f"{time.perf_counter() - w0:.1f} |", flush=True)
    print(f"load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
