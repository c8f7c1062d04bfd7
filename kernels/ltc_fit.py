"""Fitting linearly transformed cosines to GGX (height-correlated Smith, no Fresnel) times cosine.

Heitz, Dupuy, Hill, Neubelt 2016, "Real-Time Polygonal-Light Shading with Linearly Transformed
Cosines": a distribution D_o(w_o) = max(w_o.z, 0) / pi, transformed by M (w = M w_o / |M w_o|), has

    D(w) = D_o(Minv w / |Minv w|) |det Minv| / |Minv w|^3                              (eq. 1-3)

and its integral over a polygon is the clamped-cosine integral of Minv * polygon (closed form).

Target. g(l) = f(v, l) (n.l) / E, the GGX BRDF times cosine normalised by its albedo E (F = 1), in the
frame n = +z, v = (sin theta_v, 0, cos theta_v).

Parameterisation (per cell). M = R(zeta) K with
    K = [[m11, 0, m13], [0, m22, 0], [0, 0, 1]],  m11 = alpha A,  m22 = alpha B,  m13 = alpha C,
    R(zeta) = columns (X, Y, Z), Z = (sin zeta, 0, cos zeta), X = (cos zeta, 0, -sin zeta), Y = +y,
    zeta = -theta_v + alpha Dz  (the lobe axis, as an offset from the mirror direction).
Scaling by alpha makes the four unknowns (log A, log B, C, Dz) O(1) at every roughness: as alpha -> 0
the lobe becomes a fixed shape scaled by alpha around the mirror direction. It also keeps float32
exact enough at alpha = 1e-5: directions are stored as offsets d = l - r from the mirror direction r
(computed without cancellation), and R^T r = (-sin(alpha Dz), 0, cos(alpha Dz)) in closed form.

Objective: the L2 distance between the two densities over the sphere, up to the constant int g^2,

    J = int D^2 dw - 2 int D g dw.

    int D^2 dw = int D_o(w_o)^2 |K w_o|^3 / det K dw_o    (change of variables w_o -> w; the rotation
                                                           drops out): a smooth integral over the
                                                           w_o hemisphere, Gauss-Legendre in (z, phi).
    int D g dw = sum_k w_k D(l_k)                         over a Gauss-Legendre rule in half-vector
                                                           space, exact on g's support (see below).

Target rule. Half vectors h with the GGX variable u = tan^2 / (alpha^2 + tan^2) of theta_h (in which
D cos dw_h = du dphi / 2 pi), split at the kinks theta_h = pi/4 -+ theta_v/2 of the horizon cut, and
azimuths restricted to |phi| < phi_max(theta_h) where l = reflect(v, h) is above the horizon
(closed form), so the rule integrates a smooth integrand. l = 2 (v.h) h - v, and

    f (n.l) dl = D V (n.l) 4 (v.h) dw_h = 4 V (n.l) (v.h) / cos(theta_h) du dphi / (2 pi).

The y -> -y symmetry of the lobe and of D halves the rule (phi in [0, phi_max], weights x 2).
The same construction on a graded rule gives the magnitude and Fresnel integrals (`albedo_table`).

Precision: the rule's nodes are built in float32 (a fixed rule per cell), the objective and the
simplex are float64. With a float32 objective (last session) the minimum was placed only to
dp ~ 1e-3 (log A = 0.69375 at normal incidence instead of ln 2 for a near-delta lobe), which is
what the polygon test saw at roughness < 0.1.

Optimiser: Nelder-Mead (Nelder & Mead 1965; coefficients 1, 2, 0.5, 0.5) in one thread per
roughness row, sweeping theta_v from the normal to grazing, each cell warm-started from the previous
one; the first cell of a row (theta_v = 0) is isotropic (A = B, C = Dz = 0) and fitted in 1-D from
A = 1, which is close at every roughness thanks to the scaling. Rows are independent, so the launch
splits over threads (bake.runtime.launch_split) and is bit-identical for any thread count.
"""

import warp as wp

from bake.kernels.brdf import INV_PI, PI, PI64, ggx_v

vec5d = wp.types.vector(length=5, dtype=wp.float64)
mat54d = wp.types.matrix(shape=(5, 4), dtype=wp.float64)

# Nelder-Mead knobs. The start simplex offsets each unknown by STEP (log A, log B, C, Dz are O(1));
# a cell stops when the simplex's spread of J falls below TOL relative to |J| + ATOL (near the
# minimum J - J_min ~ |J| dp^2, so 1e-11 places p to ~3e-6: float64 is needed for that, a float32 J
# has ~1e-7 |J| of rounding) or after MAX_ITERS iterations. The cap binds in ~75 of the 4096 cells
# (roughness 0.08 - 0.14 towards grazing), where the simplex walks along a shear / rotation valley
# (C -> -inf, Dz -> +inf) in which the target rule no longer resolves the sharpened LTC (see
# docs/ltc.md, weak points).
NM_STEP = wp.constant(wp.float64(0.08))
NM_TOL = wp.constant(wp.float64(1.0e-11))
NM_ATOL = wp.constant(wp.float64(1.0e-15))
NM_MAX_ITERS = wp.constant(1000)

# alpha = 0 is a delta lobe (every scaled quantity 0/0); the tables' first column uses alpha >= this
# (the published fitter's floor, so that both tables describe the same lobe).
ALPHA_MIN = wp.constant(1.0e-5)


@wp.func
def mirror_offset(nov: float, sin_v: float, cos_h: float, sin_h: float, phi: float):
    """d = l - r for l = reflect(v, h), r = reflect(v, n), h = (sin_h cos phi, sin_h sin phi, cos_h):
    2 [-(n.v) sin^2 n + sin cos ((n.v) t + (v.t) n) + (v.t) sin^2 t], t = (cos phi, sin phi, 0),
    free of the cancellation of l - r at small theta_h."""
    cp = wp.cos(phi)
    sp = wp.sin(phi)
    vt = sin_v * cp
    s2 = sin_h * sin_h
    sc = sin_h * cos_h
    k = sc * nov + vt * s2
    return wp.vec3(2.0 * k * cp, 2.0 * k * sp, 2.0 * (-nov * s2 + sc * vt))


@wp.func
def phi_max_of(nov: float, sin_v: float, cos_h: float, sin_h: float):
    """Largest |phi| of h whose mirror direction is above the horizon:
    cos(phi) > n.v (1 - 2 cos_h^2) / (2 sin_v sin_h cos_h)."""
    num = nov * (sin_h * sin_h - cos_h * cos_h)
    den = 2.0 * sin_v * sin_h * cos_h
    c = float(0.0)
    if den > 0.0:
        c = num / den
    elif num < 0.0:
        c = -1.0
    else:
        c = 1.0
    return wp.acos(wp.clamp(c, -1.0, 1.0))


@wp.func
def target_node(nov: float, sin_v: float, alpha: float, u: float, omu: float, phi_frac: float):
    """The rule point (u, phi = phi_frac phi_max) of g's support, u given with omu = 1 - u (kept
    separately: near u = 1 a float32 u has no digits left for 1 - u). Returns
    (d = l - r, weight density 4 V (n.l) (v.h) / cos_h * phi_max / pi, v.h): phi_max is the phi
    interval's length, 1 / (2 pi) x 2 the y symmetry."""
    # tan^2 = alpha^2 u / (1 - u): sin, cos from it without 1 - cos^2
    den = wp.sqrt(omu + alpha * alpha * u)
    sin_h = alpha * wp.sqrt(u) / den
    cos_h = wp.sqrt(omu) / den
    pmax = phi_max_of(nov, sin_v, cos_h, sin_h)
    phi = pmax * phi_frac
    d = mirror_offset(nov, sin_v, cos_h, sin_h, phi)
    voh = sin_v * sin_h * wp.cos(phi) + nov * cos_h
    nol = 2.0 * voh * cos_h - nov
    w = float(0.0)
    if nol > 0.0 and cos_h > 0.0:
        w = 4.0 * ggx_v(nov, nol, alpha) * nol * voh / cos_h * pmax * INV_PI
    return d, w, voh


@wp.func
def u_kink(k: int, theta_v: float, alpha: float):
    """(u, 1 - u) at the segment ends theta_h = 0, pi/4 - theta_v/2, pi/4 + theta_v/2 (the kinks of
    the horizon cut), u = tan^2 / (alpha^2 + tan^2), 1 - u = alpha^2 / (alpha^2 + tan^2)."""
    if k == 0:
        return wp.vec2(0.0, 1.0)
    t = 0.25 * PI - 0.5 * theta_v
    if k == 2:
        t = 0.25 * PI + 0.5 * theta_v
    tn = wp.tan(t)
    a2 = alpha * alpha
    return wp.vec2(tn * tn / (a2 + tn * tn), a2 / (a2 + tn * tn))


@wp.kernel
def albedo_table(
    cos_v: wp.array(dtype=float),
    alpha: wp.array(dtype=float),
    x: wp.array(dtype=float),
    omx: wp.array(dtype=float),
    xw: wp.array(dtype=float),
    out: wp.array2d(dtype=wp.float64),
    offset: int,
):
    """out[a * n_t + t] = (E, F) = (int f n.l dl, int f n.l (1 - v.h)^5 dl) at (alpha[a], cos_v[t]),
    on the tensor rule of nodes x / weights xw on [0, 1] (graded towards 1, where V n.l rises from 0
    over a width ~ n.v next to the horizon cut), in u on both segments and in phi / phi_max;
    omx = 1 - x, exact from float64."""
    tid = wp.tid() + offset
    n_t = cos_v.shape[0]
    a = tid // n_t
    t = tid % n_t
    nov = cos_v[t]
    al = alpha[a]
    sin_v = wp.sqrt(wp.max(1.0 - nov * nov, 0.0))
    theta_v = wp.acos(nov)
    e = wp.float64(0.0)
    f = wp.float64(0.0)
    n = x.shape[0]
    for seg in range(2):
        k0 = u_kink(seg, theta_v, al)
        k1 = u_kink(seg + 1, theta_v, al)
        du = k1[0] - k0[0]
        if du > 0.0:
            for i in range(n):
                u = k0[0] + du * x[i]
                omu = k1[1] + du * omx[i]
                wu = du * xw[i]
                for j in range(n):
                    d, w, voh = target_node(nov, sin_v, al, u, omu, x[j])
                    w = w * wu * xw[j]
                    fc = 1.0 - voh
                    fc2 = fc * fc
                    e += wp.float64(w)
                    f += wp.float64(w * fc2 * fc2 * fc)
    out[tid, 0] = e
    out[tid, 1] = f


@wp.func
def objective(
    p: wp.vec4d,
    iso: int,
    alpha: wp.float64,
    theta_v: wp.float64,
    nodes: wp.array2d(dtype=wp.vec4d),
    row: int,
    n_nodes: int,
    cosine: wp.array(dtype=wp.vec4d),
):
    """alpha^2 (int D^2 - 2 int D g) for the parameters p = (log A, log B, C, Dz) (module docstring);
    iso != 0 ties B to A (the isotropic lobe at theta_v = 0). Float64 throughout: near the minimum J
    changes by ~|J| dp^2, so a float32 sum (~1e-7 |J| of rounding) cannot place the minimum closer
    than dp ~ 3e-4, which is what the polygon test sees at small roughness."""
    zero = wp.float64(0.0)
    one = wp.float64(1.0)
    A = wp.exp(p[0])
    B = wp.exp(p[1])
    if iso != 0:
        B = A
    C = p[2]
    a2 = alpha * alpha
    # int D^2 = 1 / (pi^2 m11 m22) int z^2 |K w_o|^3 dw_o, |K w_o|^2 = alpha^2 ((A x + C z)^2 + B^2 y^2) + z^2
    t1 = zero
    for k in range(cosine.shape[0]):
        w = cosine[k]
        ax = A * w[0] + C * w[2]
        k2 = a2 * (ax * ax + B * B * w[1] * w[1]) + w[2] * w[2]
        t1 += w[3] * w[2] * w[2] * k2 * wp.sqrt(k2)
    t1 = t1 / (PI64 * PI64 * A * B)
    # int D g = sum_k w_k D(r + d_k); R^T l with zeta = -theta_v + dz: X.r = -sin(dz), Z.r = cos(dz)
    dz = alpha * p[3]
    s = wp.sin(dz)
    c = wp.cos(dz)
    cz = wp.cos(dz - theta_v)
    sz = wp.sin(dz - theta_v)
    inv_aa = one / (alpha * A)
    c_a = C / A
    inv_ab = one / (alpha * B)
    t2 = zero
    for k in range(n_nodes):
        nd = nodes[row, k]
        zl = c + (sz * nd[0] + cz * nd[2])
        if zl > zero:
            xl = -s + (cz * nd[0] - sz * nd[2])
            # K^-1 (xl, yl, zl) = ((xl / alpha - C zl) / A, yl / (alpha B), zl)
            ox = xl * inv_aa - c_a * zl
            oy = nd[1] * inv_ab
            r2 = ox * ox + oy * oy + zl * zl
            t2 += nd[3] * zl / (r2 * r2)
    t2 = t2 / (PI64 * A * B)
    return t1 - wp.float64(2.0) * t2


@wp.func
def nelder_mead(
    start: wp.vec4d,
    dims: int,
    iso: int,
    alpha: wp.float64,
    theta_v: wp.float64,
    nodes: wp.array2d(dtype=wp.vec4d),
    row: int,
    n_nodes: int,
    cosine: wp.array(dtype=wp.vec4d),
):
    """Minimise `objective` over the first `dims` unknowns of p from `start` (the others fixed).
    Returns the best point; the value goes through a second call (cheap)."""
    half = wp.float64(0.5)
    two = wp.float64(2.0)
    sx = mat54d()
    fx = vec5d()
    npts = dims + 1
    for i in range(npts):
        p = start
        if i > 0:
            p[i - 1] = p[i - 1] + NM_STEP
        for j in range(4):
            sx[i, j] = p[j]
        fx[i] = objective(p, iso, alpha, theta_v, nodes, row, n_nodes, cosine)
    for it in range(NM_MAX_ITERS):
        # best, worst, second worst
        ib = int(0)
        iw = int(0)
        for i in range(npts):
            if fx[i] < fx[ib]:
                ib = i
            if fx[i] > fx[iw]:
                iw = i
        isw = ib
        for i in range(npts):
            if i != iw and fx[i] > fx[isw]:
                isw = i
        if fx[iw] - fx[ib] <= NM_TOL * wp.abs(fx[ib]) + NM_ATOL:
            break
        cen = wp.vec4d()
        for i in range(npts):
            if i != iw:
                cen += wp.vec4d(sx[i, 0], sx[i, 1], sx[i, 2], sx[i, 3])
        cen = cen / wp.float64(dims)
        xw = wp.vec4d(sx[iw, 0], sx[iw, 1], sx[iw, 2], sx[iw, 3])
        xr = cen + (cen - xw)
        fr = objective(xr, iso, alpha, theta_v, nodes, row, n_nodes, cosine)
        new_p = xw
        new_f = fx[iw]
        shrink = int(0)
        if fr < fx[ib]:
            xe = cen + two * (cen - xw)
            fe = objective(xe, iso, alpha, theta_v, nodes, row, n_nodes, cosine)
            if fe < fr:
                new_p = xe
                new_f = fe
            else:
                new_p = xr
                new_f = fr
        elif fr < fx[isw]:
            new_p = xr
            new_f = fr
        else:
            xc = cen + half * (xw - cen)
            if fr < fx[iw]:
                xc = cen + half * (xr - cen)
            fc = objective(xc, iso, alpha, theta_v, nodes, row, n_nodes, cosine)
            if fc < wp.min(fr, fx[iw]):
                new_p = xc
                new_f = fc
            else:
                shrink = 1
        if shrink == 0:
            for j in range(4):
                sx[iw, j] = new_p[j]
            fx[iw] = new_f
        else:
            xb = wp.vec4d(sx[ib, 0], sx[ib, 1], sx[ib, 2], sx[ib, 3])
            for i in range(npts):
                if i != ib:
                    p = xb + half * (wp.vec4d(sx[i, 0], sx[i, 1], sx[i, 2], sx[i, 3]) - xb)
                    for j in range(4):
                        sx[i, j] = p[j]
                    fx[i] = objective(p, iso, alpha, theta_v, nodes, row, n_nodes, cosine)
    ib = int(0)
    for i in range(npts):
        if fx[i] < fx[ib]:
            ib = i
    return wp.vec4d(sx[ib, 0], sx[ib, 1], sx[ib, 2], sx[ib, 3])


@wp.kernel
def fit_rows(
    cos_v: wp.array(dtype=float),
    alpha: wp.array(dtype=float),
    x: wp.array(dtype=float),
    omx: wp.array(dtype=float),
    xw: wp.array(dtype=float),
    cosine: wp.array(dtype=wp.vec4d),
    nodes: wp.array2d(dtype=wp.vec4d),
    params: wp.array2d(dtype=wp.vec4d),
    value: wp.array2d(dtype=wp.float64),
    offset: int,
):
    """One thread per roughness row a: for t = 0 .. n_t - 1 fill the row's target rule in
    nodes[a] (d = l - r, normalised weight), fit, store params[a, t] = (log A, log B, C, Dz) and
    value[a, t] = J (scaled by alpha^2). x / omx = 1 - x / xw: the target rule's nodes and weights on [0, 1];
    cosine: (x, y, z, weight) nodes of the w_o hemisphere. The rule's nodes are built in float32
    (a fixed rule per cell: its rounding moves the minimum by ~1e-7, not with p); the objective and
    the simplex are float64."""
    a = wp.tid() + offset
    al = alpha[a]
    al64 = wp.float64(al)
    n = x.shape[0]
    p = wp.vec4d()
    for t in range(cos_v.shape[0]):
        nov = cos_v[t]
        sin_v = wp.sqrt(wp.max(1.0 - nov * nov, 0.0))
        theta_v = wp.acos(nov)
        th64 = wp.acos(wp.float64(nov))
        k = int(0)
        total = wp.float64(0.0)
        for seg in range(2):
            k0 = u_kink(seg, theta_v, al)
            k1 = u_kink(seg + 1, theta_v, al)
            du = k1[0] - k0[0]
            for i in range(n):
                for j in range(n):
                    nd = wp.vec4d()
                    if du > 0.0:
                        d, w, voh = target_node(nov, sin_v, al, k0[0] + du * x[i], k1[1] + du * omx[i], x[j])
                        nd = wp.vec4d(wp.float64(d[0]), wp.float64(d[1]), wp.float64(d[2]),
                                      wp.float64(w) * wp.float64(du * xw[i]) * wp.float64(xw[j]))
                    nodes[a, k] = nd
                    total += nd[3]
                    k += 1
        for i in range(k):
            nd = nodes[a, i]
            nd[3] = nd[3] / total
            nodes[a, i] = nd
        if t == 0:
            p = nelder_mead(wp.vec4d(), 1, 1, al64, th64, nodes, a, k, cosine)
            p[1] = p[0]
        else:
            p = nelder_mead(p, 4, 0, al64, th64, nodes, a, k, cosine)
        params[a, t] = p
        value[a, t] = objective(p, 0, al64, th64, nodes, a, k, cosine)
