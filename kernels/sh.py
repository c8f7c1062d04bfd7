"""Real spherical harmonics to band 4 and the projection kernel built from them.

Basis (real, orthonormal over the sphere, *no* Condon-Shortley phase: the sign convention of
Ramamoorthi & Hanrahan 2001 `prefilter.c`, so Y_1,-1 = +0.488603 y). Index i = l (l + 1) + m,
bands in order l = 0..4, m = -l..l within a band:

    l=0  K00                          l=1  K1 (y, z, x)
    l=2  K2 xy, K2 yz, K20 (3z^2-1), K2 xz, K22 (x^2-y^2)
    l=3  the seven cubics of `sh_band3`, l=4 the nine quartics of `sh_band4`
         (Wikipedia "Table of spherical harmonics", real form; Sloan 2008, "Stupid Spherical
         Harmonics (SH) Tricks", appendix A2 with the (-1)^m phase removed)

(x, y, z) is the unit direction in the frame the caller picks (the kernel takes a 3x3 matrix
M, d_frame = M d_world, so the same kernel serves every `--frame`).

Projection (the notes' k_Lj = sum_t f_j(r[t]) L[t] dw[t], with exact texel solid angles):

    L_i = sum_t Y_i(M d_t) L_t omega_t

`make_project(basis, n)` specialises one kernel per basis function family (SH order, or a
fixed set of spherical Gaussian lobes whose parameters come in as an array). The layout enters
only through the per-texel direction table (built by the layout's `to_dir`, kernels/resample
`make_directions`) and the exact solid angles, so no kernel is written per layout. The one
specialisation is the lat-long layout (`make_project_latlong`), whose separable geometry turns
the projection into per-row azimuthal Fourier sums: no direction table, no frame multiply,
the same quadrature sum to rounding.

Texels outside a disk layout's domain have zero solid angle; the caller zeroes their radiance
(they may hold anything, even NaN) so the loops need no branch (a branch costs 2x here: every
accumulator becomes a select).

Reduction: one thread per texel row, each writing its own partial sums (float64) into a
distinct slot; the caller sums the rows in numpy float64. No atomics, so the result is
bit-identical for any thread count (bake/runtime.py).
"""

import warp as wp

from .layouts import PI

f64 = wp.float64

vec5d = wp.types.vector(length=5, dtype=wp.float64)
vec7d = wp.types.vector(length=7, dtype=wp.float64)
vec9d = wp.types.vector(length=9, dtype=wp.float64)
vec16d = wp.types.vector(length=16, dtype=wp.float64)
vec25d = wp.types.vector(length=25, dtype=wp.float64)

# Normalisation constants K_lm, written from their closed forms (sqrt((2l+1)/(4 pi) (l-m)!/(l+m)!)
# times sqrt(2) for m != 0, times the integer factor of each polynomial).
K00 = wp.constant(f64(0.28209479177387814))  # 1/2 sqrt(1/pi)
K1 = wp.constant(f64(0.4886025119029199))  # sqrt(3/(4 pi))
K2 = wp.constant(f64(1.0925484305920792))  # 1/2 sqrt(15/pi)
K20 = wp.constant(f64(0.31539156525252005))  # 1/4 sqrt(5/pi)
K22 = wp.constant(f64(0.5462742152960396))  # 1/4 sqrt(15/pi)
K33 = wp.constant(f64(0.5900435899266435))  # 1/4 sqrt(35/(2 pi))
K32 = wp.constant(f64(2.890611442640554))  # 1/2 sqrt(105/pi)
K31 = wp.constant(f64(0.4570457994644658))  # 1/4 sqrt(21/(2 pi))
K30 = wp.constant(f64(0.3731763325901154))  # 1/4 sqrt(7/pi)
K32c = wp.constant(f64(1.445305721320277))  # 1/4 sqrt(105/pi)
K44 = wp.constant(f64(2.5033429417967046))  # 3/4 sqrt(35/pi)
K43 = wp.constant(f64(1.7701307697799304))  # 3/4 sqrt(35/(2 pi))
K42 = wp.constant(f64(0.9461746957575601))  # 3/4 sqrt(5/pi)
K41 = wp.constant(f64(0.6690465435572892))  # 3/4 sqrt(5/(2 pi))
K40 = wp.constant(f64(0.10578554691520431))  # 3/16 sqrt(1/pi)
K42c = wp.constant(f64(0.47308734787878004))  # 3/8 sqrt(5/pi)
K44c = wp.constant(f64(0.6258357354491761))  # 3/16 sqrt(35/pi)


@wp.func
def sh_band1(x: f64, y: f64, z: f64):
    return wp.vec3d(K1 * y, K1 * z, K1 * x)


@wp.func
def sh_band2(x: f64, y: f64, z: f64):
    return vec5d(K2 * x * y, K2 * y * z, K20 * (f64(3.0) * z * z - f64(1.0)), K2 * x * z, K22 * (x * x - y * y))


@wp.func
def sh_band3(x: f64, y: f64, z: f64):
    z2 = z * z
    return vec7d(
        K33 * y * (f64(3.0) * x * x - y * y),
        K32 * x * y * z,
        K31 * y * (f64(5.0) * z2 - f64(1.0)),
        K30 * z * (f64(5.0) * z2 - f64(3.0)),
        K31 * x * (f64(5.0) * z2 - f64(1.0)),
        K32c * z * (x * x - y * y),
        K33 * x * (x * x - f64(3.0) * y * y),
    )


@wp.func
def sh_band4(x: f64, y: f64, z: f64):
    x2 = x * x
    y2 = y * y
    z2 = z * z
    return vec9d(
        K44 * x * y * (x2 - y2),
        K43 * y * z * (f64(3.0) * x2 - y2),
        K42 * x * y * (f64(7.0) * z2 - f64(1.0)),
        K41 * y * z * (f64(7.0) * z2 - f64(3.0)),
        K40 * (f64(35.0) * z2 * z2 - f64(30.0) * z2 + f64(3.0)),
        K41 * x * z * (f64(7.0) * z2 - f64(3.0)),
        K42c * (x2 - y2) * (f64(7.0) * z2 - f64(1.0)),
        K43 * x * z * (x2 - f64(3.0) * y2),
        K44c * (x2 * (x2 - f64(3.0) * y2) - y2 * (f64(3.0) * x2 - y2)),
    )


@wp.func
def sh_order1(d: wp.vec3d, params: wp.array(dtype=wp.vec4)):
    b1 = sh_band1(d[0], d[1], d[2])
    return wp.vec4d(K00, b1[0], b1[1], b1[2])


@wp.func
def sh_order2(d: wp.vec3d, params: wp.array(dtype=wp.vec4)):
    b1 = sh_band1(d[0], d[1], d[2])
    b2 = sh_band2(d[0], d[1], d[2])
    return vec9d(K00, b1[0], b1[1], b1[2], b2[0], b2[1], b2[2], b2[3], b2[4])


@wp.func
def sh_order3(d: wp.vec3d, params: wp.array(dtype=wp.vec4)):
    b1 = sh_band1(d[0], d[1], d[2])
    b2 = sh_band2(d[0], d[1], d[2])
    b3 = sh_band3(d[0], d[1], d[2])
    y = vec16d()
    y[0] = K00
    for i in range(3):
        y[1 + i] = b1[i]
    for i in range(5):
        y[4 + i] = b2[i]
    for i in range(7):
        y[9 + i] = b3[i]
    return y


@wp.func
def sh_order4(d: wp.vec3d, params: wp.array(dtype=wp.vec4)):
    b1 = sh_band1(d[0], d[1], d[2])
    b2 = sh_band2(d[0], d[1], d[2])
    b3 = sh_band3(d[0], d[1], d[2])
    b4 = sh_band4(d[0], d[1], d[2])
    y = vec25d()
    y[0] = K00
    for i in range(3):
        y[1 + i] = b1[i]
    for i in range(5):
        y[4 + i] = b2[i]
    for i in range(7):
        y[9 + i] = b3[i]
    for i in range(9):
        y[16 + i] = b4[i]
    return y


def _sg_func(n):
    """Spherical Gaussians G_k(v) = exp(lambda_k (v . mu_k - 1)) (the notes, section 3), n fixed
    lobes; params[k] = (mu_k, lambda_k). The exponent is <= 0, so nothing overflows."""
    vecn = wp.types.vector(length=n, dtype=wp.float64)

    @wp.func
    def sg(d: wp.vec3d, params: wp.array(dtype=wp.vec4)):
        y = vecn()
        for k in range(n):
            p = params[k]
            c = d[0] * f64(p[0]) + d[1] * f64(p[1]) + d[2] * f64(p[2])
            y[k] = wp.exp(f64(p[3]) * (c - f64(1.0)))
        return y

    return sg


SH_FUNCS = {1: (4, sh_order1), 2: (9, sh_order2), 3: (16, sh_order3), 4: (25, sh_order4)}

_cache = {}


def basis_func(basis: str, n: int):
    """(length, wp.func(d_frame: vec3d, params) -> vector(length, float64)) of a basis family.
    basis: "sh" (n = order 1..4) or "sg" (n = lobe count)."""
    key = ("func", basis, n)
    if key not in _cache:
        if basis == "sh":
            _cache[key] = SH_FUNCS[n]
        elif basis == "sg":
            _cache[key] = (n, _sg_func(n))
        else:
            raise KeyError(basis)
    return _cache[key]


def make_project(basis: str, n: int):
    """Projection kernel: per texel row, sum_t f(M d_t) L_t omega_t into out_{r,g,b}[row]."""
    key = ("project", basis, n)
    if key in _cache:
        return _cache[key]
    length, func = basis_func(basis, n)
    vecn = wp.types.vector(length=length, dtype=wp.float64)

    @wp.kernel(module="unique")
    def project(
        radiance: wp.array2d(dtype=wp.vec3),  # (rows, w) linear RGB
        dirs: wp.array2d(dtype=wp.vec3),  # (rows, w) texel-centre directions, world frame
        omega: wp.array2d(dtype=wp.float32),  # (rows, w) exact texel solid angles (0 = outside)
        frame: wp.mat33d,  # d_frame = frame * d_world
        params: wp.array(dtype=wp.vec4),
        out_r: wp.array(dtype=vecn),
        out_g: wp.array(dtype=vecn),
        out_b: wp.array(dtype=vecn),
        offset: int,
    ):
        row = wp.tid() + offset
        ar = vecn()
        ag = vecn()
        ab = vecn()
        for col in range(radiance.shape[1]):
            dw = dirs[row, col]
            d = frame * wp.vec3d(f64(dw[0]), f64(dw[1]), f64(dw[2]))
            y = func(d, params)
            L = radiance[row, col]
            od = f64(omega[row, col])
            ar += y * (f64(L[0]) * od)
            ag += y * (f64(L[1]) * od)
            ab += y * (f64(L[2]) * od)
        out_r[row] = ar
        out_g[row] = ag
        out_b[row] = ab

    _cache[key] = (project, vecn)
    return _cache[key]



def make_project_latlong(n: int):
    """Lat-long projection as per-row Fourier sums: for every row, the first n azimuthal
    harmonics of each colour channel,

        F[row, 0]     = sum_col L(row, col)
        F[row, k]     = sum_col L(row, col) cos(k phi_col)          k = 1..n
        F[row, n + k] = sum_col L(row, col) sin(k phi_col)

    Why this is the whole projection: on a lat-long row theta is constant and d = (sin theta
    sin phi, cos theta, -sin theta cos phi) (kernels/layouts.py), so any polynomial of degree
    <= n in M d -- every SH basis function of band <= n, in any frame M -- is a trigonometric
    polynomial of degree <= n in phi with theta-dependent coefficients a_ik(row), and the texel
    solid angle depends only on the row. Hence

        L_i = sum_row omega_row sum_k a_ik(row) F[row, k]                        (exact)

    The caller tabulates a_ik (and folds the frame into it) in float64 numpy; the kernel never
    reads a direction, never multiplies by a frame, and does (2n + 1) x 3 multiply-adds per
    texel, fewer with the mirror pairing below.

    Mirror pairing: columns col and w-1-col sit at -phi and +phi (phi_col = 2 pi ((col + 1/2)/w
    - 1/2)), so cosines see their sum and sines their difference; one table row serves both. An
    odd width has a centre column at phi = 0 (cos = 1, sin = 0).

    Sums are float64 (no pre-scaling of the radiance needed: float32 radiance times 2048 columns
    cannot overflow), one thread per row, each writing its own row: bit-identical for any thread
    count. cos_t / sin_t: (w // 2, n) tables of cos(k phi_col), sin(k phi_col), k = 1..n.
    """
    key = ("project_latlong", n)
    if key in _cache:
        return _cache[key]
    vc = wp.types.vector(length=n + 1, dtype=wp.float64)
    vs = wp.types.vector(length=n, dtype=wp.float64)

    @wp.kernel(module="unique")
    def project_latlong(
        radiance: wp.array2d(dtype=wp.vec3),  # (rows, w) linear RGB
        cos_t: wp.array2d(dtype=wp.float64),  # (w // 2, n)
        sin_t: wp.array2d(dtype=wp.float64),  # (w // 2, n)
        out: wp.array3d(dtype=wp.float64),  # (rows, 2 n + 1, 3)
        offset: int,
    ):
        row = wp.tid() + offset
        w = radiance.shape[1]
        half = w // 2
        cr = vc()
        cg = vc()
        cb = vc()
        sr = vs()
        sg = vs()
        sb = vs()
        for col in range(half):
            a = radiance[row, col]
            b = radiance[row, w - 1 - col]
            er = f64(a[0]) + f64(b[0])
            eg = f64(a[1]) + f64(b[1])
            eb = f64(a[2]) + f64(b[2])
            odr = f64(a[0]) - f64(b[0])
            odg = f64(a[1]) - f64(b[1])
            odb = f64(a[2]) - f64(b[2])
            cr[0] += er
            cg[0] += eg
            cb[0] += eb
            for k in range(wp.static(n)):
                c = cos_t[col, k]
                s = sin_t[col, k]
                cr[k + 1] += c * er
                cg[k + 1] += c * eg
                cb[k + 1] += c * eb
                sr[k] += s * odr
                sg[k] += s * odg
                sb[k] += s * odb
        if w % 2 == 1:  # centre column, phi = 0
            m = radiance[row, half]
            for k in range(wp.static(n + 1)):
                cr[k] += f64(m[0])
                cg[k] += f64(m[1])
                cb[k] += f64(m[2])
        for k in range(wp.static(n + 1)):
            out[row, k, 0] = cr[k]
            out[row, k, 1] = cg[k]
            out[row, k, 2] = cb[k]
        for k in range(wp.static(n)):
            out[row, n + 1 + k, 0] = sr[k]
            out[row, n + 1 + k, 1] = sg[k]
            out[row, n + 1 + k, 2] = sb[k]

    _cache[key] = project_latlong
    return project_latlong

@wp.kernel(module="unique")
def project_sh2_rows(
    radiance: wp.array2d(dtype=wp.vec3),
    dirs: wp.array2d(dtype=wp.vec3),
    omega: wp.array2d(dtype=wp.float32),  # exact solid angles, pre-multiplied by `scale`
    frame: wp.mat33,
    out: wp.array2d(dtype=wp.float32),  # (rows, 27): coefficient i of channel c at 3 i + c
    offset: int,
):
    """Bands 0-2 with 27 scalar float32 accumulators (the fast path `sh1`/`sh2` use).

    The generic kernel above keeps its sums in warp vectors, which the CPU compiler does not
    turn into registers (50 vs 87 Mtexel/s per thread measured); this one spells the nine
    basis functions out. A row holds at most a few thousand texels, so float32 partial sums
    lose < 1e-6 relative; the caller pre-scales omega by 1 / max(L) so no sum can overflow
    and sums the rows in float64. Same basis and constants as `sh_band1` / `sh_band2`.
    """
    row = wp.tid() + offset
    k00 = wp.float32(K00)
    k1 = wp.float32(K1)
    k2 = wp.float32(K2)
    k20 = wp.float32(K20)
    k22 = wp.float32(K22)
    r0 = float(0.0)
    r1 = float(0.0)
    r2 = float(0.0)
    r3 = float(0.0)
    r4 = float(0.0)
    r5 = float(0.0)
    r6 = float(0.0)
    r7 = float(0.0)
    r8 = float(0.0)
    g0 = float(0.0)
    g1 = float(0.0)
    g2 = float(0.0)
    g3 = float(0.0)
    g4 = float(0.0)
    g5 = float(0.0)
    g6 = float(0.0)
    g7 = float(0.0)
    g8 = float(0.0)
    b0 = float(0.0)
    b1 = float(0.0)
    b2 = float(0.0)
    b3 = float(0.0)
    b4 = float(0.0)
    b5 = float(0.0)
    b6 = float(0.0)
    b7 = float(0.0)
    b8 = float(0.0)
    for col in range(radiance.shape[1]):
        o = omega[row, col]
        d = frame * dirs[row, col]
        x = d[0]
        y = d[1]
        z = d[2]
        y1 = k1 * y
        y2 = k1 * z
        y3 = k1 * x
        y4 = k2 * x * y
        y5 = k2 * y * z
        y6 = k20 * (3.0 * z * z - 1.0)
        y7 = k2 * x * z
        y8 = k22 * (x * x - y * y)
        L = radiance[row, col] * o
        lr = L[0]
        lg = L[1]
        lb = L[2]
        r0 += lr
        r1 += y1 * lr
        r2 += y2 * lr
        r3 += y3 * lr
        r4 += y4 * lr
        r5 += y5 * lr
        r6 += y6 * lr
        r7 += y7 * lr
        r8 += y8 * lr
        g0 += lg
        g1 += y1 * lg
        g2 += y2 * lg
        g3 += y3 * lg
        g4 += y4 * lg
        g5 += y5 * lg
        g6 += y6 * lg
        g7 += y7 * lg
        g8 += y8 * lg
        b0 += lb
        b1 += y1 * lb
        b2 += y2 * lb
        b3 += y3 * lb
        b4 += y4 * lb
        b5 += y5 * lb
        b6 += y6 * lb
        b7 += y7 * lb
        b8 += y8 * lb
    out[row, 0] = r0 * k00
    out[row, 1] = g0 * k00
    out[row, 2] = b0 * k00
    out[row, 3] = r1
    out[row, 4] = g1
    out[row, 5] = b1
    out[row, 6] = r2
    out[row, 7] = g2
    out[row, 8] = b2
    out[row, 9] = r3
    out[row, 10] = g3
    out[row, 11] = b3
    out[row, 12] = r4
    out[row, 13] = g4
    out[row, 14] = b4
    out[row, 15] = r5
    out[row, 16] = g5
    out[row, 17] = b5
    out[row, 18] = r6
    out[row, 19] = g6
    out[row, 20] = b6
    out[row, 21] = r7
    out[row, 22] = g7
    out[row, 23] = b7
    out[row, 24] = r8
    out[row, 25] = g8
    out[row, 26] = b8


def make_evaluate(basis: str, n: int):
    """Basis values at arbitrary frame directions (tests compare them with the numpy twin)."""
    key = ("evaluate", basis, n)
    if key in _cache:
        return _cache[key]
    length, func = basis_func(basis, n)
    vecn = wp.types.vector(length=length, dtype=wp.float64)

    @wp.kernel(module="unique")
    def evaluate(dirs: wp.array(dtype=wp.vec3d), params: wp.array(dtype=wp.vec4), out: wp.array(dtype=vecn), offset: int):
        i = wp.tid() + offset
        out[i] = func(dirs[i], params)

    _cache[key] = (evaluate, vecn)
    return _cache[key]


__all__ = ["make_project", "make_project_latlong", "project_sh2_rows", "make_evaluate", "basis_func", "PI"]
