"""The study: configurations of lights around each lobe, relative errors against the ground truth by
roughness band and horizon class, and the time of one shade (`evaluate`)."""

import time

import numpy as np

from bake.analysis.arealights.approximations import (
    APPROXIMATIONS, ltc_table, polygon_form_factor_lambert, polygon_ltc)
from bake.analysis.arealights.constants import FLOOR, ROUGHNESS_BANDS, SIZES
from bake.analysis.arealights.geometry import dot, mirror_dir, norm, normalize, onb, sphere_irradiance_exact
from bake.analysis.arealights.truth import ground_truth
from bake.brdf import PI, roughness_to_alpha


def _rotate_towards(w, t, angle):
    """Unit vectors w tilted by `angle` towards the unit tangent t (perpendicular to w)."""
    return np.cos(angle)[:, None] * w + np.sin(angle)[:, None] * t


def _random_tangent(w, rng):
    t1, t2 = onb(w)
    psi = rng.uniform(0.0, 2.0 * PI, len(w))
    return np.cos(psi)[:, None] * t1 + np.sin(psi)[:, None] * t2


def _centres(brdf, nov, alpha, size_ang, rng):
    """Light-centre directions: Lambert: elevation cos uniform in [-0.45, 1] (lights straddling or just
    under the horizon included); GGX: around the mirror direction, offset by up to 1.5 x (the light's
    angular size + 3 alpha, the reflected lobe's width ~ 2 alpha), so that lights on, beside and off
    the lobe appear."""
    C = len(nov)
    if brdf == "lambert":
        z = rng.uniform(-0.45, 1.0, C)
        phi = rng.uniform(0.0, 2.0 * PI, C)
        s = np.sqrt(1.0 - z * z)
        return np.stack([s * np.cos(phi), s * np.sin(phi), z], axis=-1)
    m = mirror_dir(nov)
    off = rng.uniform(0.0, 1.5, C) * (size_ang + 3.0 * alpha + 0.02)
    return _rotate_towards(m, _random_tangent(m, rng), np.minimum(off, 1.4))


def configurations(kind, brdf, count, seed):
    """A fixed, seeded set of (light, n.v, alpha, roughness) over size, distance, orientation and
    roughness. Distances are 1 to the light's centre (only size / distance matters for a light of
    fixed radiance); perceptual roughness is log-uniform in [0.03, 1]; n.v uniform in [0.05, 1]."""
    rng = np.random.default_rng(seed)
    C = count
    rough = np.exp(rng.uniform(np.log(0.03), 0.0, C))
    alpha = roughness_to_alpha(rough)
    nov = rng.uniform(0.05, 1.0, C)
    if kind == "sphere":
        sin_s = np.exp(rng.uniform(np.log(0.005), np.log(0.9), C))  # tiny to large
        w = _centres(brdf, nov, alpha, np.arcsin(sin_s), rng)
        light = {"centre": w, "radius": sin_s}
    elif kind == "tube":
        half = np.exp(rng.uniform(np.log(0.02), np.log(1.5), C))
        r = np.exp(rng.uniform(np.log(0.005), np.log(0.15), C))
        w = _centres(brdf, nov, alpha, np.arctan(half), rng)
        ax = normalize(rng.normal(size=(C, 3)))
        p0, p1 = w - half[:, None] * ax, w + half[:, None] * ax
        # keep the shading point well outside the capsule: else turn the axis across the view
        dseg = norm(np.cross(ax, w))  # distance from the origin to the infinite line (|w| = 1)
        bad = dseg < 3.0 * r
        if bad.any():
            perp = normalize(np.cross(w[bad], _random_tangent(w[bad], rng)))
            p0[bad] = w[bad] - half[bad, None] * perp
            p1[bad] = w[bad] + half[bad, None] * perp
        light = {"p0": p0, "p1": p1, "radius": r}
    elif kind == "polygon":
        hw = np.exp(rng.uniform(np.log(0.02), np.log(2.5), C))
        hh = hw * np.exp(rng.uniform(np.log(0.3), np.log(3.0), C))
        w = _centres(brdf, nov, alpha, np.arctan(np.maximum(hw, hh)), rng)
        light = {"verts": make_quads(w, hw, hh, rng.uniform(-1.1, 1.1, C), rng.uniform(0.0, PI, C))}
    else:
        raise ValueError(kind)
    return light, nov, alpha, rough


def make_quads(w, hw, hh, tilt, spin):
    """Planar rectangles (C, 4, 3) centred at the unit vectors w, half-sizes (hw, hh), spun about
    their normal and tilted about their own first axis (|tilt| < pi/2 keeps the shading point in
    front); vertices ordered for a positive edge sum (see edge_sum)."""
    nrm = -w
    t1, t2 = onb(nrm)
    e1 = np.cos(spin)[:, None] * t1 + np.sin(spin)[:, None] * t2
    e2 = -np.sin(spin)[:, None] * t1 + np.cos(spin)[:, None] * t2
    e2 = np.cos(tilt)[:, None] * e2 + np.sin(tilt)[:, None] * nrm
    a, b = hw[:, None], hh[:, None]
    q = np.stack([w - a * e1 - b * e2, w + a * e1 - b * e2, w + a * e1 + b * e2, w - a * e1 + b * e2], axis=1)
    # orientation of a positive edge sum: (q1 - q0) x (q2 - q0) points away from the origin
    flip = dot(np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]), q[:, 0]) < 0.0
    q[flip] = q[flip][:, ::-1]
    return q


def face_lobe(kind, light, brdf, nov):
    """The same light rigidly rotated so that its centre lies on n (Lambert) or on the mirror
    direction (GGX): the scale for FLOOR."""
    if kind == "sphere":
        c = light["centre"]
    elif kind == "tube":
        c = 0.5 * (light["p0"] + light["p1"])
    else:
        c = light["verts"].mean(axis=1)
    d = norm(c)
    src = c / d[:, None]
    dst = np.tile([0.0, 0.0, 1.0], (len(d), 1)) if brdf == "lambert" else mirror_dir(nov)
    R = rotation_between(src, dst)
    rot = lambda x: np.einsum("cij,c...j->c...i", R, x)  # noqa: E731
    return {k: (rot(val) if val.ndim >= 2 else val) for k, val in light.items()}


def rotation_between(a, b):
    """Rotation matrices (C, 3, 3) taking unit a to unit b (Rodrigues; a = -b turned about a tangent)."""
    v = np.cross(a, b)
    c = dot(a, b)
    K = np.zeros(a.shape[:-1] + (3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    anti = c < -1.0 + 1e-12
    k = np.where(anti, 0.0, 1.0 / np.where(anti, 1.0, 1.0 + c))
    R = np.eye(3)[None] + K + (K @ K) * k[:, None, None]
    if anti.any():
        t, _ = onb(a[anti])
        R[anti] = 2.0 * t[:, :, None] * t[:, None, :] - np.eye(3)[None]
    return R


def horizon_class(kind, light):
    """0 where the light is wholly above the surface's plane, 1 where it straddles it, 2 below it."""
    if kind == "sphere":
        z, r = light["centre"][:, 2], light["radius"]
        lo, hi = z - r, z + r
    elif kind == "tube":
        z0, z1, r = light["p0"][:, 2], light["p1"][:, 2], light["radius"]
        lo, hi = np.minimum(z0, z1) - r, np.maximum(z0, z1) + r
    else:
        z = light["verts"][..., 2]
        lo, hi = z.min(axis=-1), z.max(axis=-1)
    return np.where(lo >= 0.0, 0, np.where(hi > 0.0, 1, 2))


def relative_errors(approx, truth, facing):
    return np.abs(approx - truth) / np.maximum(truth, FLOOR * facing)


def _stats(e):
    return {"median": float(np.median(e)), "p90": float(np.percentile(e, 90)), "max": float(np.max(e))}


def seconds_per_shade(fn, light, nov, alpha, target=20000, repeats=5):
    """Best-of-`repeats` wall time of one vectorised call over >= `target` shade points, per point."""
    reps = max(1, target // len(nov))
    big = {k: np.concatenate([val] * reps) for k, val in light.items()}
    nv, al = np.concatenate([nov] * reps), np.concatenate([alpha] * reps)
    fn(big, nv, al)  # warm (the LTC table is cached before timing)
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(big, nv, al)
        best = min(best, time.perf_counter() - t0)
    return best / len(nv)


def evaluate(size: str = "small") -> dict:
    """Every approximation's error against the brute-force ground truth, and its time per shade.

    size: "small" (CI, a few seconds) or "full" (docs/arealights.md, about a minute). Returns a
    JSON-able dict (see docs/arealights.md)."""
    if size not in SIZES:
        raise ValueError(f"size {size!r} (expected one of {sorted(SIZES)})")
    cfg = SIZES[size]
    t_start = time.perf_counter()
    ltc_size = cfg["ltc_size"]
    ltc_table(ltc_size)
    cases = {}
    seeds = {"sphere": 11, "tube": 23, "polygon": 37}
    self_err = []
    validation = {}
    for kind in ("sphere", "tube", "polygon"):
        for brdf in ("lambert", "ggx"):
            light, nov, alpha, rough = configurations(kind, brdf, cfg["configs"], seeds[kind] + (brdf == "ggx"))
            truth, rel = ground_truth(kind, brdf, light, nov, alpha, cfg["points"], cfg["shifts"], seed=seeds[kind])
            facing, _ = ground_truth(kind, brdf, face_lobe(kind, light, brdf, nov), nov, alpha,
                                     max(256, cfg["points"] // 4), 2, seed=seeds[kind] + 100)
            lit = truth >= FLOOR * facing
            self_err.append(rel[lit])
            cases[(kind, brdf)] = (light, nov, alpha, rough, truth, facing, rel)
            if kind == "sphere" and brdf == "lambert":
                c = light["centre"]
                exact = sphere_irradiance_exact(c[:, 2], light["radius"])
                validation["sphere_lambert_vs_closed_form"] = _stats(relative_errors(truth, exact, facing))
            if kind == "polygon" and brdf == "lambert":
                exact = polygon_form_factor_lambert(light)
                validation["polygon_lambert_vs_closed_form"] = _stats(relative_errors(truth, exact, facing))
    self_err = np.concatenate(self_err)
    out = []
    for name, kind, brdf, fn, formula in APPROXIMATIONS:
        light, nov, alpha, rough, truth, facing, rel = cases[(kind, brdf)]
        call = (lambda lt, nv, al: polygon_ltc(lt, nv, al, ltc_size)) if fn is polygon_ltc else fn
        approx = call(light, nov, alpha)
        err = relative_errors(approx, truth, facing)
        # the overall figures leave out lights wholly below the horizon (truth 0: any error there is
        # a leak, reported in by_horizon["below"]), so that they do not dilute the medians
        cls = horizon_class(kind, light)
        lit = cls < 2
        measured = lit & (truth >= FLOOR * facing)
        bands = []
        if brdf == "ggx":
            for lo, hi in ROUGHNESS_BANDS:
                sel = lit & (rough >= lo) & (rough < hi)
                if sel.any():
                    bands.append({"roughness": [lo, min(hi, 1.0)], "count": int(sel.sum()), **_stats(err[sel])})
        horizon = {key: {"count": int((cls == i).sum()), **(_stats(err[cls == i]) if (cls == i).any() else {})}
                   for i, key in enumerate(("above", "straddling", "below"))}
        out.append({
            "name": name, "light": kind, "brdf": brdf, "formula": formula,
            "configs": int(len(nov)), "error": _stats(err[lit]), "by_roughness": bands, "by_horizon": horizon,
            # the ground truth's own relative standard error on the same configurations (those above the floor)
            "ground_truth_self_error": _stats(rel[measured] if measured.any() else rel),
            "seconds_per_shade": seconds_per_shade(call, light, nov, alpha, *cfg["timing"]),
        })
    points = cfg["points"] * cfg["shifts"]
    return {
        "size": size,
        "ground_truth": {
            "method": "MIS (balance heuristic) of light sampling (sphere: cone, capsule: surface area, polygon: "
                      "spherical triangles, Arvo 1995) and BRDF sampling (GGX visible normals / cosine), "
                      "randomised QMC: Hammersley points under independent Cranley-Patterson shifts",
            "brdf": "GGX, height-correlated Smith, F = 1 (no Fresnel); Lambert shaded value = irradiance E",
            "samples": {"per_config": 2 * points, "points": cfg["points"], "shifts": cfg["shifts"], "strategies": 2},
            "self_error": {"measure": "standard error over the shifts / mean, configurations above the floor",
                           **_stats(self_err)},
            "validation": validation,
        },
        "error_measure": f"|approx - truth| / max(truth, {FLOOR} x truth of the same light facing the lobe); "
                         "'error' and 'by_roughness' over lights not wholly below the horizon",
        "ltc_size": ltc_size,
        "approximations": out,
        "seconds": round(time.perf_counter() - t_start, 3),
    }


__all__ = ['configurations', 'make_quads', 'face_lobe', 'rotation_between', 'horizon_class', 'relative_errors', 'seconds_per_shade', 'evaluate']
