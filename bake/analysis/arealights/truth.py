"""The brute-force ground truth: multiple importance sampling (balance heuristic) of the light and the
BRDF with randomised quasi-Monte Carlo points; the spread over the shifts is each configuration's
own standard error."""

import numpy as np

from bake.analysis.arealights.constants import CHUNK
from bake.analysis.arealights.geometry import (
    _capsule_frame, capsule_hit, dot, norm, normalize, onb, sample_spherical_triangle, solid_angle_triangle,
    view_dir)
from bake.brdf import PI, cosine_sample, ggx_d, ggx_g1, ggx_v, ggx_vndf_sample, hammersley


def ggx_fcos(v, l, alpha):
    """f(v, l) (n.l)+ for unit v, l (..., 3), alpha broadcastable to (...); 0 below the horizon."""
    nol = l[..., 2]
    nov = v[..., 2]
    h = v + l
    hn = norm(h)
    ok = (nol > 0.0) & (hn > 0.0)
    cos_h = np.where(ok, h[..., 2] / np.where(hn > 0.0, hn, 1.0), 1.0)
    nl = np.where(ok, nol, 1.0)
    return np.where(ok, ggx_d(cos_h, alpha) * ggx_v(nov, nl, alpha) * nl, 0.0)


def ggx_pdf_l(v, l, alpha):
    """Density (per steradian of l) of visible-normal sampling: G1(v) D(h) / (4 n.v) (Heitz 2018)."""
    nov = v[..., 2]
    h = v + l
    hn = norm(h)
    ok = hn > 0.0
    h = h / np.where(ok, hn, 1.0)[..., None]
    voh = dot(v, h)
    ok = ok & (voh > 0.0) & (h[..., 2] > 0.0)
    return np.where(ok, ggx_g1(nov, alpha) * ggx_d(h[..., 2], alpha) / (4.0 * nov), 0.0)


def sample_ggx_vndf(v, alpha, u1, u2):
    """l = reflect(-v, h), h from the visible normals of v (bake.brdf.ggx_vndf_sample, Heitz 2018)."""
    h = ggx_vndf_sample(v, alpha, u1, u2)
    return 2.0 * dot(v, h)[..., None] * h - v


def light_sample(kind, light, u0, u1):
    """Directions (C, N, 3) sampled on the light and their density per steradian (0: no contribution)."""
    if kind == "sphere":
        c, r = light["centre"], light["radius"]
        d = norm(c)
        w = c / d[..., None]
        s2 = (r / d) ** 2
        omc = s2 / (1.0 + np.sqrt(1.0 - s2))  # 1 - cos(sigma) without cancellation
        omega = 2.0 * PI * omc
        t1, t2 = onb(w)
        om = u0 * omc[:, None]  # 1 - cos(theta), uniform in solid angle
        st = np.sqrt(np.maximum(om * (2.0 - om), 0.0))
        ct = 1.0 - om
        phi = 2.0 * PI * u1
        l = (st * np.cos(phi))[..., None] * t1[:, None] + (st * np.sin(phi))[..., None] * t2[:, None] \
            + ct[..., None] * w[:, None]
        return l, np.broadcast_to((1.0 / omega)[:, None], u0.shape)
    if kind == "tube":
        p0, p1, r, a, b1, b2, length, f_cyl, area = _capsule_frame(light)
        cyl = u0 < f_cyl[:, None]
        ua = np.where(cyl, u0 / f_cyl[:, None], (u0 - f_cyl[:, None]) / (1.0 - f_cyl[:, None]))
        phi = 2.0 * PI * u1
        # cylinder: along the axis by ua; caps: a uniform sphere direction, z = 1 - 2 ua about the axis
        zc = 1.0 - 2.0 * ua
        sc = np.sqrt(np.maximum(1.0 - zc * zc, 0.0))
        radial = np.cos(phi)[..., None] * b1[:, None] + np.sin(phi)[..., None] * b2[:, None]
        n_cap = sc[..., None] * radial + zc[..., None] * a[:, None]
        nrm = np.where(cyl[..., None], radial, n_cap)
        base = np.where(cyl[..., None], p0[:, None] + (ua * length[:, None])[..., None] * a[:, None],
                        np.where((zc >= 0.0)[..., None], p1[:, None], p0[:, None]))
        x = base + r[:, None, None] * nrm
        dist = norm(x)
        l = x / dist[..., None]
        cos_x = -dot(nrm, l)
        ok = cos_x > 0.0  # front faces of a convex emitter: exactly the visible ones
        pdf = np.where(ok, dist * dist / (area[:, None] * np.where(ok, cos_x, 1.0)), 0.0)
        return l, pdf
    if kind == "polygon":
        p = normalize(light["verts"])
        A, B, C, D = p[:, 0], p[:, 1], p[:, 2], p[:, 3]
        o1 = solid_angle_triangle(A, B, C)
        o2 = solid_angle_triangle(A, C, D)
        f1 = (o1 / (o1 + o2))[:, None]
        first = u0 < f1
        uu = np.where(first, u0 / f1, (u0 - f1) / (1.0 - f1))
        uu = np.clip(uu, 0.0, 1.0)
        T2 = np.where(first[..., None], B[:, None], C[:, None])
        T3 = np.where(first[..., None], C[:, None], D[:, None])
        l = sample_spherical_triangle(np.broadcast_to(A[:, None], T2.shape), T2, T3, uu, u1)
        return l, np.broadcast_to((1.0 / (o1 + o2))[:, None], u0.shape)
    raise ValueError(kind)


def light_pdf(kind, light, l):
    """Density per steradian of light_sample at directions l (C, N, 3), 0 where l misses the light."""
    if kind == "sphere":
        c, r = light["centre"], light["radius"]
        d = norm(c)
        s2 = (r / d) ** 2
        omega = 2.0 * PI * s2 / (1.0 + np.sqrt(1.0 - s2))
        cos_t = dot(l, (c / d[:, None])[:, None])
        hit = cos_t >= np.sqrt(1.0 - s2)[:, None]
        return np.where(hit, (1.0 / omega)[:, None], 0.0)
    if kind == "tube":
        t, nrm = capsule_hit(light, l)
        p0, p1, r, a, b1, b2, length, f_cyl, area = _capsule_frame(light)
        hit = np.isfinite(t)
        cos_x = np.where(hit, -dot(nrm, l), 1.0)
        ok = hit & (cos_x > 0.0)
        tt = np.where(ok, t, 0.0)
        return np.where(ok, tt * tt / (area[:, None] * np.where(ok, cos_x, 1.0)), 0.0)
    if kind == "polygon":
        p = normalize(light["verts"])
        o = solid_angle_triangle(p[:, 0], p[:, 1], p[:, 2]) + solid_angle_triangle(p[:, 0], p[:, 2], p[:, 3])
        inside = np.ones(l.shape[:-1], bool)
        for i in range(4):
            e = np.cross(p[:, i], p[:, (i + 1) % 4])
            inside &= dot(l, e[:, None]) >= 0.0
        return np.where(inside, (1.0 / o)[:, None], 0.0)
    raise ValueError(kind)


def integrand(brdf, v, alpha, l):
    if brdf == "lambert":
        return np.maximum(l[..., 2], 0.0)
    return ggx_fcos(v, l, alpha)


def brdf_sample(brdf, v, alpha, u0, u1):
    if brdf == "lambert":
        l = cosine_sample(u0, u1)
        return l, l[..., 2] / PI
    l = sample_ggx_vndf(v, alpha, u0, u1)
    return l, ggx_pdf_l(v, l, alpha)


def brdf_pdf(brdf, v, alpha, l):
    if brdf == "lambert":
        return np.maximum(l[..., 2], 0.0) / PI
    return ggx_pdf_l(v, l, alpha)


def _subset(light, sel):
    return {k: val[sel] for k, val in light.items()}


def ground_truth(kind, brdf, light, nov, alpha, points=4096, shifts=8, seed=0):
    """MIS estimate (balance heuristic) of the shaded value per configuration: (mean, relative
    standard error over the `shifts` independent Cranley-Patterson shifts of a Hammersley set)."""
    C = len(nov)
    ha, hb = hammersley(points)
    rng = np.random.default_rng(seed)
    shift = rng.random((shifts, 2, 2, C))  # (shift, strategy, dim, config)
    est = np.zeros((shifts, C))
    per = max(1, CHUNK // points)
    v_all = view_dir(nov)
    for s in range(shifts):
        for c0 in range(0, C, per):
            sel = slice(c0, min(C, c0 + per))
            lt = _subset(light, sel)
            v = v_all[sel][:, None]
            a = np.asarray(alpha, np.float64)[sel][:, None]
            u = [(ha[None] + shift[s, k, 0, sel][:, None]) % 1.0 for k in range(2)]
            w = [(hb[None] + shift[s, k, 1, sel][:, None]) % 1.0 for k in range(2)]
            # light strategy
            l, pa = light_sample(kind, lt, u[0], w[0])
            f = integrand(brdf, v, a, l)
            pb = brdf_pdf(brdf, v, a, l)
            e_light = np.where(pa > 0.0, f / np.where(pa > 0.0, pa + pb, 1.0), 0.0)
            # BRDF strategy
            l, pb = brdf_sample(brdf, v, a, u[1], w[1])
            pa = light_pdf(kind, lt, l)
            f = integrand(brdf, v, a, l)
            e_brdf = np.where((pa > 0.0) & (pb > 0.0), f / np.where(pb > 0.0, pa + pb, 1.0), 0.0)
            est[s, sel] = np.mean(e_light + e_brdf, axis=-1)
    mean = est.mean(axis=0)
    se = est.std(axis=0, ddof=1) / np.sqrt(shifts) if shifts > 1 else np.zeros(C)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(mean > 0.0, se / mean, 0.0)
    return mean, rel


__all__ = ['ggx_fcos', 'ggx_pdf_l', 'sample_ggx_vndf', 'light_sample', 'light_pdf', 'integrand', 'brdf_sample', 'brdf_pdf', 'ground_truth']
