"""A probe-volume bake of the two-room scene, stage by stage, beside its peer: the lightmap
integrator (bake.scene.lighting.gather) at as many surface points with the same sources and
sample counts (issue 18).

    .venv/bin/python bench/bench_probes.py [--rays 128] [--spacing 0.5] [--threads 1,2]

The scene: bake.scene.generate.two_rooms (a 1e5 lux sun, a skylight) under procedural:sky, probes
over its bounds (546 at 0.5 m). Printed per thread count: each stage's seconds (read, relocate,
gather, dilate: bake/products/probes/build.py), the rays traced by kind, rays/s of the gather
stage (its rays over its wall time, the numpy around them included), and the peer: lighting.gather
at the probes' positions with an upward normal, irradiance + sh_l1 bases, the same environment /
surface / sun sample counts: its seconds and rays/s, and the probe gather's seconds over the
peer's (the same points x samples). The probe gather traces more per sample (a closest hit per
sphere ray where the peer's environment-only surface rays are occlusion rays, and 4 rays per
distance texel: 3600 per probe) and projects onto 9 SH + 36 octahedral kernels (the peer: 5).
"""

import argparse
import os
import tempfile
import time

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rays", type=int, default=128)
    ap.add_argument("--spacing", type=float, default=0.5)
    ap.add_argument("--threads", default="1,2")
    a = ap.parse_args()
    from bake import ingest
    from bake.products import get
    from bake.scene.shading import environment
    from bake.products.probes import build
    from bake.scene import generate, gltf
    from bake.scene import lighting as Lt
    from bake.scene.rays import TracerPool

    env = ingest.load("procedural:sky:size=64")
    with tempfile.TemporaryDirectory() as tmp:
        path = generate.two_rooms().write(f"{tmp}/rooms.gltf")
        s = {**get("probes").defaults(), "scene": str(path), "rays": a.rays, "spacing": a.spacing}
        sc = gltf.read(path)
        V, F, _ = sc.triangles()
        rows = []
        for t in [int(x) for x in a.threads.split(",")]:
            os.environ["BAKE_THREADS"] = str(t)
            build.bake(s, env)  # warm-up (imports, first calls)
            t0 = time.perf_counter()
            baked = build.bake(s, env)
            total = time.perf_counter() - t0
            secs = baked.meta["seconds"]
            rays = baked.meta["ray_counts"]
            gather_rays = sum(v for k, v in rays.items() if k != "relocation")
            P = baked.arrays["positions"]
            n = np.tile([0.0, 1.0, 0.0], (len(P), 1))
            with TracerPool(V, F, t) as tr:
                surf = Lt.surface_points(P, n)
                t1 = time.perf_counter()
                g = Lt.gather(surf, tr, bases=("irradiance", "sh_l1"), environment=environment(env), lights=sc.lights,
                              samples=Lt.Samples(surface=a.rays, environment=a.rays, sun=a.rays, area=a.rays,
                                                 emissive=a.rays))
                peer = time.perf_counter() - t1
            peer_rays = sum(g.stats["rays"].values())
            rows.append((t, total, secs, rays, gather_rays / secs["gather"], peer, peer_rays / peer))
    print(f"two_rooms, {len(P)} probes at {a.spacing} m, {a.rays} rays per probe and estimator")
    print("| threads | total s | read | relocate | gather | dilate | gather rays | rays/s | peer s | peer rays/s | "
          "gather s / peer s |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for t, total, secs, rays, rate, peer, prate in rows:
        print(f"| {t} | {total:.2f} | {secs['read']:.2f} | {secs['relocate']:.2f} | {secs['gather']:.2f} | "
              f"{secs['dilate']:.3f} | {sum(v for k, v in rays.items() if k != 'relocation')} | {rate / 1e6:.2f} M | "
              f"{peer:.2f} | {prate / 1e6:.2f} M | {secs['gather'] / peer:.2f} |")
    if len(rows) > 1:
        print(f"\nthreads {rows[-1][0]} vs {rows[0][0]}: total {rows[0][1] / rows[-1][1]:.2f}x, "
              f"gather {rows[0][2]['gather'] / rows[-1][2]['gather']:.2f}x")


if __name__ == "__main__":
    main()
