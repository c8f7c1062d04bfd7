"""Diffuse irradiance from an environment: spherical harmonics and the other bases of the notes.

Every basis reconstructs the irradiance E(n) = int L(w) max(n . w, 0) dw (NOT divided by pi;
a Lambertian surface shows albedo / pi * E). The reference is the exact convolution of the
texel quadrature (kernels/irradiance.py); every fit and every error in `--report` is measured
against it.

Bases (name -> what is stored):
  sh1..sh4      radiance SH L_lm (R&H order and signs, kernels/sh.py), irradiance
                E_lm = w_l A_l L_lm (R&H 2001 eq. 8: A_0 = pi, A_1 = 2 pi/3, A_2 = pi/4, A_3 = 0,
                A_4 = -pi/24) with a deringing window w_l, and shader constants c_i = E_i K_i / pi
                so that albedo * sum_i c_i p_i(n) is the outgoing radiance (p_i: bare polynomials).
  ambient_cube  six colours c_{+x,-x,+y,-y,+z,-z}, F_AC(n) = sum_i n_i^2 c_{sel(sign n_i)}
                (Valve; the notes section 3), least-squares fit of E over the sphere.
  hl2           Half-Life 2 / radiosity normal mapping basis: E_k = E(m_k) at the three
                tangent-space directions m_k (point-sampled, as Valve bakes them) of the given
                surface frame; per-normal evaluation by squared-clamped-cosine weights.
  hemisphere    sky/ground: E(n) = pi ((1 + cos t)/2 L_sky + (1 - cos t)/2 L_ground), t the
                angle from up (+Y world); L_sky, L_ground least-squares over the sphere.
  ahd           ambient/highlight/direction: direction = the luminance of the SH band-1 vector,
                then E(n) = A + D max(n . dir, 0) with A, D least-squares over the sphere.
  sg<K>         K fixed spherical Gaussian lobes (spherical Fibonacci directions, one sharpness)
                with least-squares weights fitted to the *radiance* (normal equations with the
                analytic Gram matrix); irradiance = sum_k w_k int G_k cos+ (tabulated exactly).
  hbasis4/6     H-basis (Habel & Wimmer 2010, "Efficient Irradiance Normal Mapping"), orthonormal
                over the hemisphere of the surface frame; least-squares (= projection) of E there.
  cube / octahedral   the exact irradiance map itself (an EnvMap).

References: Ramamoorthi & Hanrahan 2001, "An Efficient Representation for Irradiance Environment
Maps"; Sloan 2008, "Stupid Spherical Harmonics (SH) Tricks" (windows); McTaggart 2004, "Half-Life
2 / Valve Source Shading"; Habel & Wimmer 2010; Akenine-Moller et al., RTR4 section 10.3.
"""

import math
import time
from dataclasses import dataclass, field

import numpy as np

from bake import layouts, runtime
from bake.envmap import EnvMap
from bake.errors import ConfigError, NonFiniteError

# --------------------------------------------------------------------------- frames
# d_frame = M d_world. bake's world: right-handed, +Y up, forward -Z (kernels/layouts.py).
FRAMES = {
    # bake / glTF world frame
    "yup": np.eye(3),
    # Ramamoorthi & Hanrahan prefilter.c probe frame: x right, y up, z = the probe's forward
    # direction (world -Z). A mirror of the world frame (det = -1), exactly as prefilter.c is.
    "rh": np.diag([1.0, 1.0, -1.0]),
    # right-handed Z-up (x right, y forward = world -Z, z up = world +Y)
    "zup": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
}

WINDOWS = ("none", "hanning", "lanczos", "auto")
SH_ORDERS = {"sh1": 1, "sh2": 2, "sh3": 3, "sh4": 4}
HEMI_BASES = ("hl2", "hbasis4", "hbasis6")
MAP_BASES = ("cube", "octahedral")
SG_DEFAULT_LOBES = 12
# Normals for fits and the report: cube texel centres, EVAL_FACE per face side (3456 normals;
# irradiance is smooth, so this resolves every basis's error to well under 1 % of itself).
EVAL_FACE = 24
# Non-negativity probe for the automatic window: spherical Fibonacci points on the sphere.
AUTO_PROBES = 8192


def basis_names():
    return [*SH_ORDERS, "ambient_cube", "hl2", "hemisphere", "ahd", f"sg{SG_DEFAULT_LOBES}", "hbasis4", "hbasis6", *MAP_BASES]


def frame_matrix(frame):
    if isinstance(frame, np.ndarray):
        return frame.astype(np.float64)
    if frame not in FRAMES:
        raise ConfigError("--frame", f"unknown frame {frame!r} (expected one of {', '.join(FRAMES)})")
    return FRAMES[frame]


# --------------------------------------------------------------------------- SH maths (numpy)
def sh_count(order):
    return (order + 1) ** 2


def sh_band_of_index(order):
    return np.repeat(np.arange(order + 1), [2 * l + 1 for l in range(order + 1)])


def cosine_lobe_factor(l):
    """A_l = 2 pi int_0^1 P_l(x) x dx, the SH coefficients of max(cos, 0) times 4pi/(2l+1)
    (R&H 2001 eq. 8-9): pi, 2pi/3, then 0 for odd l > 1 and
    2 pi (-1)^(l/2 - 1) / ((l + 2)(l - 1)) * l! / (2^l (l/2)!^2) for even l."""
    if l == 0:
        return math.pi
    if l == 1:
        return 2.0 * math.pi / 3.0
    if l % 2:
        return 0.0
    h = l // 2
    return 2.0 * math.pi * (-1) ** (h - 1) / ((l + 2) * (l - 1)) * math.factorial(l) / (2**l * math.factorial(h) ** 2)


# Bare polynomials p_i and constants K_i with Y_i = K_i p_i (kernels/sh.py lists the same).
SH_POLYNOMIALS = [
    "1", "y", "z", "x",
    "x*y", "y*z", "3*z*z-1", "x*z", "x*x-y*y",
    "y*(3*x*x-y*y)", "x*y*z", "y*(5*z*z-1)", "z*(5*z*z-3)", "x*(5*z*z-1)", "z*(x*x-y*y)", "x*(x*x-3*y*y)",
    "x*y*(x*x-y*y)", "y*z*(3*x*x-y*y)", "x*y*(7*z*z-1)", "y*z*(7*z*z-3)", "35*z^4-30*z*z+3",
    "x*z*(7*z*z-3)", "(x*x-y*y)*(7*z*z-1)", "x*z*(x*x-3*y*y)", "x*x*(x*x-3*y*y)-y*y*(3*x*x-y*y)",
]
_P = math.pi
SH_K = np.array([
    0.5 * math.sqrt(1 / _P),
    *[math.sqrt(3 / (4 * _P))] * 3,
    0.5 * math.sqrt(15 / _P), 0.5 * math.sqrt(15 / _P), 0.25 * math.sqrt(5 / _P), 0.5 * math.sqrt(15 / _P), 0.25 * math.sqrt(15 / _P),
    0.25 * math.sqrt(35 / (2 * _P)), 0.5 * math.sqrt(105 / _P), 0.25 * math.sqrt(21 / (2 * _P)), 0.25 * math.sqrt(7 / _P),
    0.25 * math.sqrt(21 / (2 * _P)), 0.25 * math.sqrt(105 / _P), 0.25 * math.sqrt(35 / (2 * _P)),
    0.75 * math.sqrt(35 / _P), 0.75 * math.sqrt(35 / (2 * _P)), 0.75 * math.sqrt(5 / _P), 0.75 * math.sqrt(5 / (2 * _P)),
    (3 / 16) * math.sqrt(1 / _P), 0.75 * math.sqrt(5 / (2 * _P)), 0.375 * math.sqrt(5 / _P), 0.75 * math.sqrt(35 / (2 * _P)),
    (3 / 16) * math.sqrt(35 / _P),
])


def sh_polynomials(d, order):
    """p_i(d) for frame directions d (..., 3) -> (..., n) float64."""
    x, y, z = (np.asarray(d, np.float64)[..., i] for i in range(3))
    one = np.ones_like(x)
    cols = [one, y, z, x]
    if order >= 2:
        cols += [x * y, y * z, 3 * z * z - 1, x * z, x * x - y * y]
    if order >= 3:
        z2 = z * z
        cols += [y * (3 * x * x - y * y), x * y * z, y * (5 * z2 - 1), z * (5 * z2 - 3), x * (5 * z2 - 1),
                 z * (x * x - y * y), x * (x * x - 3 * y * y)]
    if order >= 4:
        x2, y2, z2 = x * x, y * y, z * z
        cols += [x * y * (x2 - y2), y * z * (3 * x2 - y2), x * y * (7 * z2 - 1), y * z * (7 * z2 - 3),
                 35 * z2 * z2 - 30 * z2 + 3, x * z * (7 * z2 - 3), (x2 - y2) * (7 * z2 - 1), x * z * (x2 - 3 * y2),
                 x2 * (x2 - 3 * y2) - y2 * (3 * x2 - y2)]
    return np.stack(cols, axis=-1)


def sh_basis(d, order):
    """Y_i(d) (..., n) float64, the same basis as kernels/sh.py."""
    return sh_polynomials(d, order) * SH_K[: sh_count(order)]


def window_weights(kind, order, t=0.0):
    """Per-band deringing factors w_l, l = 0..order (Sloan 2008, "Stupid SH Tricks", sec. 6).

    none     1
    hanning  (1 + cos(pi l / (order + 1))) / 2
    lanczos  sinc(l / (order + 1)) = sin(pi l/(order+1)) / (pi l/(order+1))
    heat     exp(-t l (l + 1)), the family the automatic window searches (t >= 0): t = 0 is no
             window and t -> inf keeps only the mean, which is non-negative for any
             non-negative environment, so a t that makes E >= 0 always exists.
    """
    l = np.arange(order + 1, dtype=np.float64)
    if kind == "none":
        return np.ones(order + 1)
    if kind == "hanning":
        return 0.5 * (1.0 + np.cos(np.pi * l / (order + 1)))
    if kind == "lanczos":
        return np.sinc(l / (order + 1))
    if kind == "heat":
        return np.exp(-t * l * (l + 1))
    raise ConfigError("--window", f"unknown window {kind!r} (expected one of {', '.join(WINDOWS)})")


def sh_irradiance(L, order, window=None):
    """E_lm = w_l A_l L_lm for radiance coefficients L (n, 3)."""
    bands = sh_band_of_index(order)
    A = np.array([cosine_lobe_factor(l) for l in range(order + 1)])
    w = np.ones(order + 1) if window is None else np.asarray(window, np.float64)
    return L[: sh_count(order)] * (A * w)[bands][:, None]


def fibonacci_sphere(n):
    """n nearly uniform unit directions (spherical Fibonacci lattice), float64 (n, 3)."""
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (3.0 - math.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def auto_window(L, order, probes=None):
    """Smallest heat-window strength t with min over the sphere of the reconstructed E >= 0.

    Returns (t, w_l). No window (t = 0) when E is already non-negative at every probe. The
    bisection keeps the upper end, so the returned t always passed the probe test; 1e-3
    relative of the bracket is plenty (the minimum moves smoothly with t).
    """
    d = fibonacci_sphere(AUTO_PROBES) if probes is None else probes
    Y = sh_basis(d, order)

    def min_e(t):
        E = Y @ sh_irradiance(L, order, window_weights("heat", order, t))
        return E.min()

    scale = abs(L[0]).max() * 1e-9  # rounding of a positive E near zero is not ringing
    if min_e(0.0) >= -scale:
        return 0.0, window_weights("none", order)
    hi = 1e-3
    while min_e(hi) < -scale and hi < 1e6:
        hi *= 2.0
    lo = 0.0
    while hi - lo > 1e-3 * hi:
        mid = 0.5 * (lo + hi)
        if min_e(mid) < -scale:
            lo = mid
        else:
            hi = mid
    return hi, window_weights("heat", order, hi)


# --------------------------------------------------------------------------- kernels glue
_dir_cache = {}


def texel_tables(env: EnvMap):
    """(directions (rows, w, 3) float32, solid angles (rows, w) float32) of env's texels, cached
    per layout and size (the directions come from the layout's own to_dir)."""
    key = (env.layout, env.height, env.width)
    if key not in _dir_cache:
        from bake.resample import directions

        dirs = directions(env.layout, env.height, env.width).reshape(-1, env.width, 3)
        omega = env.solid_angles().reshape(-1, env.width).astype(np.float32)
        if len(_dir_cache) > 4:
            _dir_cache.pop(next(iter(_dir_cache)))
        _dir_cache[key] = (np.ascontiguousarray(dirs), np.ascontiguousarray(omega))
    return _dir_cache[key]


def check_finite(env: EnvMap, where="input"):
    """Non-finite radiance inside the domain is an error here: the ingest policy (`--nonfinite`)
    is where pixels get fixed, and it reports how many."""
    omega = env.solid_angles()
    bad = ~np.isfinite(env.data).all(axis=-1) & (omega > 0)
    if bad.any():
        raise NonFiniteError(where, f"{int(bad.sum())} non-finite texels reached the irradiance stage "
                             "(expected the ingest policy to have handled them: --nonfinite black|box3|error)")


def _radiance_scale(data):
    """1 / max |L| over the domain (1 if all zero): sums in the kernels then stay O(4 pi), so
    float32 partial sums neither overflow (L near 3e38) nor sink into denormals (L ~ 1e-38)."""
    peak = float(np.abs(data).max()) if data.size else 0.0
    return 1.0 / peak if peak > 0 and np.isfinite(peak) else 1.0


_latlong_cache = {}


def latlong_fourier_tables(h, w, order, M):
    """Tables of the lat-long SH projection (kernels/sh.py `make_project_latlong`), cached.

    Returns (n, cos_t, sin_t, W):
      n             azimuthal harmonics the kernel sums (>= order: Y_i(M d) on a row is a
                    trigonometric polynomial of degree <= its band in phi)
      cos_t, sin_t  (w // 2, n) float64 cos(k phi_col), sin(k phi_col), k = 1..n, at the texel
                    centres phi_col = 2 pi ((col + 1/2) / w - 1/2) of the left half
      W             (h, (order+1)^2, 2n + 1) float64: omega_row * a_ik(row), so that
                    L_i = sum_row sum_k W[row, i, k] F[row, k]

    a_ik(row) are the Fourier coefficients of phi -> Y_i(M d(theta_row, phi)), taken by the
    discrete Fourier transform on N = 4 (n + 1) equispaced azimuths: exact for a trigonometric
    polynomial of degree n < N / 2 (discrete orthogonality), so the frame (any 3x3 M) and the
    basis enter here, in float64, and the sum over texels is the same quadrature as the generic
    kernel's, sum_t Y_i(M d_t) L_t omega_t, up to rounding. theta_row = pi (row + 1/2) / h and
    omega_row = (2 pi / w) (cos theta_row0 - cos theta_row1) exactly (bake/layouts/latlong.py).
    """
    n = 2 if order <= 2 else 4  # two kernels serve the four orders
    key = (h, w, order, np.asarray(M, np.float64).tobytes())
    if key in _latlong_cache:
        return _latlong_cache[key]
    k = np.arange(1, n + 1, dtype=np.float64)
    phi_col = 2.0 * np.pi * ((np.arange(w // 2, dtype=np.float64) + 0.5) / w - 0.5)
    cos_t = np.ascontiguousarray(np.cos(np.outer(phi_col, k)))
    sin_t = np.ascontiguousarray(np.sin(np.outer(phi_col, k)))
    N = 4 * (n + 1)
    phi = 2.0 * np.pi * np.arange(N, dtype=np.float64) / N
    theta = np.pi * (np.arange(h, dtype=np.float64) + 0.5) / h
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    d = np.stack(np.broadcast_arrays(st * np.sin(phi), ct, -st * np.cos(phi)), axis=-1)  # (h, N, 3)
    Y = sh_basis(d @ np.asarray(M, np.float64).T, order)  # (h, N, nb)
    A = np.empty((h, Y.shape[-1], 2 * n + 1))
    A[:, :, 0] = Y.mean(axis=1)
    A[:, :, 1 : n + 1] = np.einsum("rji,jk->rik", Y, np.cos(np.outer(phi, k))) * (2.0 / N)
    A[:, :, n + 1 :] = np.einsum("rji,jk->rik", Y, np.sin(np.outer(phi, k))) * (2.0 / N)
    omega_row = layouts.get("latlong").texel_solid_angle(h, w)[0, :, 0]
    W = A * omega_row[:, None, None]
    if len(_latlong_cache) > 8:
        _latlong_cache.pop(next(iter(_latlong_cache)))
    _latlong_cache[key] = (n, cos_t, sin_t, W)
    return _latlong_cache[key]


def _project_latlong(env: EnvMap, order, Mnp):
    """sum_t Y_i(M d_t) L_t omega_t of a lat-long map by per-row Fourier sums (see
    `latlong_fourier_tables`): no direction table, no frame multiply in the kernel."""
    h, w = env.height, env.width
    n, cos_t, sin_t, W = latlong_fourier_tables(h, w, order, Mnp)
    # numpy arguments: launched from the kernel's record without importing warp where a process
    # has not (bake.native), else wrapped for warp without a copy
    arrays = runtime.arrays_for()
    kernel = arrays.kernels("bake.kernels.sh", "make_project_latlong", n)
    out = np.empty((h, 2 * n + 1, 3), np.float64)
    rad = np.ascontiguousarray(env.data.reshape(h, w, 3))
    runtime.launch_split(kernel, h, [arrays.view(rad, "vec3"), *(arrays.view(a, "float64") for a in (cos_t, sin_t, out))])
    # float64 sum over rows in a fixed order: the same bits for any thread count
    return np.einsum("rik,rkc->ic", W, out)


def project(env: EnvMap, basis: str, n: int, frame="yup", params=None):
    """sum_t f_i(M d_t) L_t omega_t for a kernels/sh.py basis family -> (length, 3) float64.
    SH of a lat-long map take the separable per-row path; everything else the texel tables."""
    if basis == "sh" and env.layout == "latlong":
        return _project_latlong(env, n, frame_matrix(frame))
    return project_texels(env, basis, n, frame, params)


def project_texels(env: EnvMap, basis: str, n: int, frame="yup", params=None):
    """The generic projection of any layout from its direction and solid-angle tables."""
    wp = runtime.warp()
    from bake.kernels.sh import make_project, project_sh2_rows

    dirs, omega = texel_tables(env)
    rows, w = omega.shape
    data = env.data.reshape(rows, w, 3)
    if env.data.size and (omega == 0).any():  # disk layouts: texels outside the domain hold anything
        data = np.where((omega > 0)[..., None], data, np.float32(0.0))
    scale = _radiance_scale(data)
    rad = wp.array(data, dtype=wp.vec3, device="cpu", copy=False)
    d = wp.array(dirs, dtype=wp.vec3, device="cpu", copy=False)
    Mnp = frame_matrix(frame)
    if basis == "sh" and n <= 2:
        o = wp.array(omega * np.float32(scale), dtype=wp.float32, device="cpu")
        out = wp.zeros((rows, 27), dtype=wp.float32, device="cpu")
        M = wp.mat33(*Mnp.reshape(-1).tolist())
        runtime.launch_split(project_sh2_rows, rows, [rad, d, o, M, out])
        coeffs = out.numpy().astype(np.float64).sum(axis=0).reshape(9, 3) / scale
        return coeffs[: sh_count(n)]
    kernel, vecn = make_project(basis, n)
    o = wp.array(omega, dtype=wp.float32, device="cpu", copy=False)
    p = np.zeros((1, 4), np.float32) if params is None else np.asarray(params, np.float32).reshape(-1, 4)
    pa = wp.array(p, dtype=wp.vec4, device="cpu")
    M = wp.mat33d(*Mnp.reshape(-1).tolist())
    outs = [wp.zeros(rows, dtype=vecn, device="cpu") for _ in range(3)]
    runtime.launch_split(kernel, rows, [rad, d, o, M, pa, *outs])
    return np.stack([out.numpy().sum(axis=0) for out in outs], axis=-1)


def sh_project(env: EnvMap, order: int, frame="yup"):
    """Radiance SH coefficients L_lm ((order+1)^2, 3) float64 in `frame` (R&H order and signs)."""
    if order not in (1, 2, 3, 4):
        raise ConfigError("--basis", f"SH order {order} is not available (expected 1 to 4)")
    return project(env, "sh", order, frame)


def _blocks(env: EnvMap):
    """Texel blocks for the exact convolution (see kernels/irradiance.py), cached per env."""
    dirs, omega = texel_tables(env)
    rows, w = omega.shape
    h = env.height
    n = rows * w
    B = int(min(32, max(1, round(1.2 * n ** (1.0 / 6.0)))))
    bh, bw = -(-h // B), -(-w // B)
    f_idx = np.arange(rows) // h
    y_idx = np.arange(rows) % h
    brow = f_idx * bh + y_idx // B
    bcol = np.arange(w) // B
    block = (brow[:, None] * bw + bcol[None, :]).reshape(-1)
    nblocks = env.faces * bh * bw
    flux = (env.data.reshape(-1, 3).astype(np.float64) * omega.reshape(-1, 1).astype(np.float64))
    keep = omega.reshape(-1) > 0
    order = np.argsort(block, kind="stable")
    order = order[keep[order]]
    blk = block[order]
    d = dirs.reshape(-1, 3)[order].astype(np.float64)
    fx = flux[order]
    counts = np.bincount(blk, minlength=nblocks)
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    # vector irradiance V_b = sum_t L_t omega_t d_t per channel (float64 sums)
    V = np.stack([np.stack([np.bincount(blk, weights=d[:, k] * fx[:, c], minlength=nblocks) for k in range(3)], axis=-1)
                  for c in range(3)])
    ax = np.stack([np.bincount(blk, weights=d[:, k], minlength=nblocks) for k in range(3)], axis=-1)
    norm = np.linalg.norm(ax, axis=-1)
    ax = ax / np.where(norm > 0, norm, 1.0)[:, None]
    cos_t = np.einsum("ij,ij->i", d, ax[blk])
    cmin = np.ones(nblocks)
    np.minimum.at(cmin, blk, cos_t)
    # beta >= pi/2 (cmin <= 0) or a degenerate axis: always split (2 > any sin)
    sinb = np.where((cmin > 0) & (norm > 0), np.sqrt(np.maximum(0.0, 1.0 - cmin * cmin)), 2.0)
    sinb = np.where(counts > 0, sinb, 0.0)  # empty blocks: a zero vector irradiance either way
    return dict(axis=ax.astype(np.float32), sinb=sinb.astype(np.float32), V=V, start=start,
                dirs=d.astype(np.float32), flux=fx.astype(np.float32))


def exact_irradiance(env: EnvMap, normals, blocks=None):
    """E(n) = sum_t L_t omega_t max(n . d_t, 0) for world normals (N, 3) -> (N, 3) float64.
    `blocks`: a previous `_blocks(env)` to reuse."""
    wp = runtime.warp()
    from bake.kernels.irradiance import convolve_exact

    normals = np.asarray(normals, np.float64).reshape(-1, 3)
    bl = _blocks(env) if blocks is None else blocks
    arr = lambda a, t: wp.array(np.ascontiguousarray(a), dtype=t, device="cpu")  # noqa: E731
    out = wp.zeros(len(normals), dtype=wp.vec3d, device="cpu")
    inputs = [arr(normals, wp.vec3d), arr(bl["axis"], wp.vec3), arr(bl["sinb"], wp.float32),
              arr(bl["V"][0], wp.vec3d), arr(bl["V"][1], wp.vec3d), arr(bl["V"][2], wp.vec3d),
              arr(bl["start"], wp.int32), arr(bl["dirs"], wp.vec3), arr(bl["flux"], wp.vec3), out]
    runtime.launch_split(convolve_exact, len(normals), inputs)
    return out.numpy()


def irradiance_map(env: EnvMap, layout="cube", size=32, blocks=None):
    """The exact irradiance map (cosine convolution) in `layout` at `size` (face width)."""
    from bake.resample import directions

    lay = layouts.get(layout)
    h, w = lay.face_shape(size)
    lay.texel_solid_angle(h, w)  # validates the size (octahedral: even)
    d = directions(layout, h, w).reshape(-1, 3).astype(np.float64)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    E = exact_irradiance(env, d, blocks)
    meta = dict(env.meta)
    meta.update(product="irradiance", units="irradiance E (not divided by pi)")
    return EnvMap(layout, E.reshape(lay.faces, h, w, 3).astype(np.float32), meta)


def eval_grid(face=EVAL_FACE):
    """World normals and their exact solid angles (cube texel centres) for fits and errors."""
    from bake.layouts import cube

    s = (np.arange(face) + 0.5) / face * 2 - 1
    S, T = np.meshgrid(s, s)  # rows t (down), cols s
    one = np.ones_like(S)
    faces = [(one, -T, -S), (-one, -T, S), (S, one, T), (S, -one, -T), (S, -T, one), (-S, -T, -one)]
    d = np.stack([np.stack(f, axis=-1) for f in faces]).reshape(-1, 3)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return d, cube.texel_solid_angle(face, face).reshape(-1)


def orthonormal_frame(n):
    """(t, b, n) rows for a unit n: bake.brdf.sampling.orthonormal_basis (Duff et al. 2017,
    n = +Z gives t = +X, b = +Y)."""
    from bake.brdf.sampling import orthonormal_basis

    n = np.asarray(n, np.float64)
    n = n / np.linalg.norm(n)
    t, bt = orthonormal_basis(n)
    return np.stack([t, bt, n])  # rows: tangent-space axes


# --------------------------------------------------------------------------- SG maths
def sg_integral(lam):
    """int_S2 exp(lambda (v.d - 1)) dv = 2 pi (1 - exp(-2 lambda)) / lambda, written as
    -2 pi expm1(-2 lambda) / lambda so it keeps full precision as lambda -> 0 (limit 4 pi).
    (The notes print exp(+2 lambda); corrected.)"""
    lam = np.asarray(lam, np.float64)
    small = np.abs(lam) < 1e-8
    safe = np.where(small, 1.0, lam)
    return np.where(small, 4.0 * np.pi * (1.0 - lam), -2.0 * np.pi * np.expm1(-2.0 * safe) / safe)


def sg_inner(mu1, lam1, mu2, lam2):
    """int G1 G2 dv: the product is exp(-(l1 + l2)) exp(r . v) with r = l1 mu1 + l2 mu2, whose
    integral is 4 pi sinh|r| / |r|; written as 2 pi exp(|r| - l1 - l2) (-expm1(-2|r|)) / |r|
    (no overflow, no cancellation; |r| -> 0 gives 4 pi exp(-l1 - l2))."""
    r = np.linalg.norm(lam1[..., None] * mu1 + lam2[..., None] * mu2, axis=-1)
    small = r < 1e-8
    safe = np.where(small, 1.0, r)
    body = np.where(small, 2.0 * (1.0 - r), -np.expm1(-2.0 * safe) / safe)
    return 2.0 * np.pi * np.exp(r - lam1 - lam2) * body


def sg_cosine_table(lam, n=2049, nodes=96):
    """I(mu) = int exp(lam (w.a - 1)) max(w.n, 0) dw for mu = n.a on a grid of n points in [-1, 1].

    In coordinates about the lobe axis (t = w.a, azimuth psi), with s = sqrt(1 - mu^2):
    int_0^{2pi} max(mu t + s sqrt(1-t^2) cos psi, 0) dpsi = 2 (a acos(-a/b) + sqrt(b^2 - a^2))
    for |a| < b (a = mu t, b = s sqrt(1-t^2)), 2 pi max(a, 0) otherwise. The kinks sit at
    t = +-s, so the t integral is split there; the middle piece uses t = s sin(phi), which
    removes the square-root end behaviour. Gauss-Legendre on each piece.
    """
    mu = np.linspace(-1.0, 1.0, n)
    s = np.sqrt(np.maximum(0.0, 1.0 - mu * mu))
    x, wq = np.polynomial.legendre.leggauss(nodes)

    def gl(a, b):  # nodes and weights mapped to [a, b] per mu
        half = 0.5 * (b - a)
        return (0.5 * (a + b))[:, None] + half[:, None] * x[None], half[:, None] * wq[None]

    def outer(t, w):
        return (np.exp(lam * (t - 1.0)) * 2.0 * np.pi * np.maximum(mu[:, None] * t, 0.0) * w).sum(axis=1)

    total = outer(*gl(-np.ones(n), -s)) + outer(*gl(s, np.ones(n)))
    phi, wp_ = gl(-np.full(n, np.pi / 2), np.full(n, np.pi / 2))
    t = s[:, None] * np.sin(phi)
    a = mu[:, None] * t
    b = s[:, None] * np.sqrt(np.maximum(0.0, 1.0 - t * t))
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = np.clip(np.where(b > 0, -a / np.where(b > 0, b, 1.0), -np.sign(a)), -1.0, 1.0)
        g = np.where(b > np.abs(a), 2.0 * (a * np.arccos(ratio) + np.sqrt(np.maximum(0.0, b * b - a * a))),
                     2.0 * np.pi * np.maximum(a, 0.0))
    total += (np.exp(lam * (t - 1.0)) * g * s[:, None] * np.cos(phi) * wp_).sum(axis=1)
    return mu, total


def sg_default_sharpness(k):
    """lambda for k fixed lobes: neighbours (mean spacing sqrt(4 pi / k)) cross near
    exp(-lambda theta^2 / 2) ~ 0.15, enough overlap for a smooth least-squares fit."""
    return k / math.pi


# --------------------------------------------------------------------------- results
@dataclass
class Fitted:
    """One baked basis: `data` is what gets written; `evaluate(n_world)` reconstructs E."""

    name: str
    data: dict
    evaluate: object = None
    domain: np.ndarray = None  # surface normal (world) of a hemispherical basis, else None
    seconds: float = 0.0
    envmap: EnvMap = None


@dataclass
class Settings:
    window: str = "none"
    frame: str = "yup"
    normal: tuple = (0.0, 0.0, 1.0)  # surface normal of hemispherical bases, in `frame`
    size: int = 32  # face width of cube / octahedral maps
    sg_sharpness: float = None


class Context:
    """Lazily computed shared inputs, so a run computes only what its bases need."""

    def __init__(self, env: EnvMap, settings: Settings):
        self.env = env
        self.s = settings
        self.M = frame_matrix(settings.frame)
        self._sh = {}
        self._grid = None
        self._exact = None
        self._blocks = None
        self.exact_seconds = 0.0
        self.sh_seconds = 0.0

    def blocks(self):
        if self._blocks is None:
            self._blocks = _blocks(self.env)
        return self._blocks

    def exact_at(self, normals):
        return exact_irradiance(self.env, normals, self.blocks())

    def sh(self, order):
        """Radiance SH in the output frame (projected once at the highest order asked for)."""
        have = [o for o in self._sh if o >= order]
        if have:
            return self._sh[have[0]][: sh_count(order)]
        t0 = time.perf_counter()
        self._sh[order] = sh_project(self.env, order, self.M)
        self.sh_seconds = time.perf_counter() - t0
        return self._sh[order]

    def grid(self):
        if self._grid is None:
            self._grid = eval_grid()
        return self._grid

    def exact(self):
        if self._exact is None:
            t0 = time.perf_counter()
            self._exact = self.exact_at(self.grid()[0])
            self.exact_seconds = time.perf_counter() - t0
        return self._exact

    def surface(self):
        n = np.asarray(self.s.normal, np.float64)
        if not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0:
            raise ConfigError("--normal", f"surface normal {tuple(n)} is not a direction")
        tbn_frame = orthonormal_frame(n / np.linalg.norm(n))
        return tbn_frame @ self.M  # rows: tangent, bitangent, normal in world coordinates (M^-1 = M^T)


def _lstsq(B, E, w):
    """Weighted least squares: min sum_j w_j |B_j c - E_j|^2 -> c (k, 3)."""
    sw = np.sqrt(w)[:, None]
    c, *_ = np.linalg.lstsq(B * sw, E * sw, rcond=None)
    return c


def _vec(a):
    return np.asarray(a, np.float64).tolist()


def fit_sh(ctx: Context, order):
    L = ctx.sh(order)
    kind = ctx.s.window
    t = None
    if kind == "auto":
        t, w = auto_window(L, order)
    else:
        w = window_weights(kind, order)
    E = sh_irradiance(L, order, w)
    M = ctx.M
    shader = E * SH_K[: sh_count(order), None] / math.pi
    data = {
        "basis": f"sh{order}",
        "order": order,
        "convention": "real SH, R&H prefilter.c order (l, m = -l..l) and signs (no Condon-Shortley phase)",
        "frame": ctx.s.frame,
        "window": {"kind": kind, "weights": _vec(w), **({"heat_t": t} if t is not None else {})},
        "radiance": _vec(L),
        "irradiance": _vec(E),
        "irradiance_note": "E(n) = sum_i irradiance_i Y_i(n); not divided by pi",
        "shader": {"constants": _vec(shader), "polynomials": SH_POLYNOMIALS[: sh_count(order)],
                   "note": "outgoing Lambert radiance = albedo * sum_i constants_i p_i(n) (= albedo E / pi)"},
    }
    return Fitted(f"sh{order}", data, lambda n: sh_basis(np.asarray(n) @ M.T, order) @ E)


def _ambient_cube_basis(n):
    pos = np.maximum(n, 0.0) ** 2
    neg = np.maximum(-n, 0.0) ** 2
    return np.stack([pos[:, 0], neg[:, 0], pos[:, 1], neg[:, 1], pos[:, 2], neg[:, 2]], axis=-1)


def fit_ambient_cube(ctx: Context):
    d, w = ctx.grid()
    # Fit in the output frame, so the six colours belong to that frame's axes.
    Mf = ctx.M
    c = _lstsq(_ambient_cube_basis(d @ Mf.T), ctx.exact(), w)
    data = {"basis": "ambient_cube", "frame": ctx.s.frame, "fit": "least squares of E over the sphere",
            "order": ["+x", "-x", "+y", "-y", "+z", "-z"], "irradiance": _vec(c),
            "eval": "E(n) = sum_i n_i^2 c[sign(n_i)]; not divided by pi"}
    return Fitted("ambient_cube", data, lambda n: _ambient_cube_basis(np.asarray(n) @ Mf.T) @ c)


# Half-Life 2 basis, tangent space (McTaggart 2004; the notes, section 3)
HL2_DIRS = np.array([
    [-1 / math.sqrt(6), 1 / math.sqrt(2), 1 / math.sqrt(3)],
    [-1 / math.sqrt(6), -1 / math.sqrt(2), 1 / math.sqrt(3)],
    [math.sqrt(2) / math.sqrt(3), 0.0, 1 / math.sqrt(3)],
])


def hl2_weights(n_tangent):
    """d_k = max(m_k . n, 0)^2 / sum_j max(m_j . n, 0)^2. Below the horizon all three can be
    zero; there the weights are equal (1/3 each) rather than 0/0."""
    c = np.maximum(np.asarray(n_tangent, np.float64) @ HL2_DIRS.T, 0.0) ** 2
    s = c.sum(axis=-1, keepdims=True)
    return np.where(s > 1e-30, c / np.where(s > 1e-30, s, 1.0), 1.0 / 3.0)


def fit_hl2(ctx: Context):
    tbn = ctx.surface()  # world rows
    m_world = HL2_DIRS @ tbn
    Ek = ctx.exact_at(m_world)
    data = {"basis": "hl2", "frame": ctx.s.frame, "normal": _vec(ctx.s.normal),
            "tangent_frame": _vec(tbn @ ctx.M.T), "directions_tangent": _vec(HL2_DIRS),
            "fit": "point-sampled: E_k = exact irradiance at m_k", "irradiance": _vec(Ek),
            "eval": "E(n) = sum_k d_k E_k, d_k = max(m_k.n,0)^2 / sum_j max(m_j.n,0)^2, n in tangent space"}
    return Fitted("hl2", data, lambda n: hl2_weights(np.asarray(n) @ tbn.T) @ Ek, domain=tbn[2])


def fit_hemisphere(ctx: Context):
    d, w = ctx.grid()
    up = np.array([0.0, 1.0, 0.0])

    def basis(n):
        c = np.asarray(n) @ up
        return np.pi * np.stack([(1 + c) / 2, (1 - c) / 2], axis=-1)

    c = _lstsq(basis(d), ctx.exact(), w)
    data = {"basis": "hemisphere", "up": _vec(ctx.M @ up), "frame": ctx.s.frame,
            "fit": "least squares of E over the sphere", "radiance": {"sky": _vec(c[0]), "ground": _vec(c[1])},
            "eval": "E(n) = pi ((1 + cos t)/2 L_sky + (1 - cos t)/2 L_ground), t = angle(n, up)"}
    return Fitted("hemisphere", data, lambda n: basis(n) @ c)


def fit_ahd(ctx: Context):
    L1 = ctx.sh(1)
    luma = ctx.env.luma()
    v_frame = np.array([L1[3] @ luma, L1[1] @ luma, L1[2] @ luma])  # (x, y, z) from (L11, L1-1, L10)
    v = v_frame @ ctx.M  # to world
    nv = np.linalg.norm(v)
    direction = v / nv if nv > 0 else np.array([0.0, 1.0, 0.0])  # no gradient: any direction fits
    d, w = ctx.grid()

    def basis(n):
        return np.stack([np.ones(len(n)), np.maximum(np.asarray(n) @ direction, 0.0)], axis=-1)

    c = _lstsq(basis(d), ctx.exact(), w)
    data = {"basis": "ahd", "frame": ctx.s.frame, "direction": _vec(ctx.M @ direction),
            "direction_from": "luminance of the SH band-1 radiance vector",
            "fit": "least squares of E over the sphere", "ambient": _vec(c[0]), "directional": _vec(c[1]),
            "eval": "E(n) = ambient + directional * max(n . direction, 0); not divided by pi"}
    return Fitted("ahd", data, lambda n: basis(n) @ c)


def fit_sg(ctx: Context, k):
    lam = ctx.s.sg_sharpness or sg_default_sharpness(k)
    mu = fibonacci_sphere(k)  # world directions
    lamv = np.full(k, lam)
    params = np.concatenate([mu, lamv[:, None]], axis=1)
    b = project(ctx.env, "sg", k, "yup", params)  # int L G_k
    G = sg_inner(mu[:, None], lamv[:, None], mu[None], lamv[None])
    wts = np.linalg.solve(G, b)
    mu_t, table = sg_cosine_table(lam)

    def evaluate(n):
        c = np.clip(np.asarray(n) @ mu.T, -1.0, 1.0)
        return np.interp(c, mu_t, table) @ wts

    data = {"basis": f"sg{k}", "frame": ctx.s.frame, "sharpness": lam, "directions": _vec(mu @ ctx.M.T),
            "fit": "least squares of the radiance (analytic Gram matrix)", "weights": _vec(wts),
            "lobe": "G_k(v) = exp(sharpness (v . direction_k - 1)), radiance = sum_k weights_k G_k",
            "integral": float(sg_integral(lam)),
            "eval": "E(n) = sum_k weights_k int G_k(w) max(n.w, 0) dw (exact, tabulated)"}
    return Fitted(f"sg{k}", data, evaluate)


def hbasis(n_tangent, count):
    """H-basis functions (Habel & Wimmer 2010, no Condon-Shortley phase), tangent space z = normal;
    orthonormal over the hemisphere z >= 0."""
    x, y, z = (np.asarray(n_tangent, np.float64)[..., i] for i in range(3))
    c1 = math.sqrt(3 / (2 * math.pi))
    cols = [np.full_like(x, 1 / math.sqrt(2 * math.pi)), c1 * y, c1 * (2 * z - 1), c1 * x]
    if count == 6:
        c2 = math.sqrt(15 / (2 * math.pi))
        cols += [c2 * x * y, 0.5 * c2 * (x * x - y * y)]
    return np.stack(cols, axis=-1)


def fit_hbasis(ctx: Context, count):
    tbn = ctx.surface()
    d, w = ctx.grid()
    nt = d @ tbn.T
    upper = nt[:, 2] > 0
    c = _lstsq(hbasis(nt[upper], count), ctx.exact()[upper], w[upper])
    data = {"basis": f"hbasis{count}", "frame": ctx.s.frame, "normal": _vec(ctx.s.normal),
            "tangent_frame": _vec(tbn @ ctx.M.T), "fit": "least squares of E over the surface hemisphere",
            "irradiance": _vec(c), "functions": ["1/sqrt(2pi)", "sqrt(3/2pi) y", "sqrt(3/2pi) (2z-1)", "sqrt(3/2pi) x",
                                                   "sqrt(15/2pi) xy", "sqrt(15/2pi)/2 (x^2-y^2)"][:count],
            "eval": "E(n) = sum_i irradiance_i H_i(n_tangent); not divided by pi"}
    return Fitted(f"hbasis{count}", data, lambda n: hbasis(np.asarray(n) @ tbn.T, count) @ c, domain=tbn[2])


def fit_map(ctx: Context, layout):
    env = irradiance_map(ctx.env, layout, ctx.s.size, ctx.blocks())
    from bake.resample import lookup

    data = {"basis": layout, "size": ctx.s.size, "units": "irradiance E, not divided by pi",
            "fit": "exact cosine convolution of every source texel"}
    return Fitted(layout, data, lambda n: lookup(env, layout, np.asarray(n, np.float32)).astype(np.float64), envmap=env)


def parse_bases(spec):
    names = [s.strip().lower() for s in (spec.split(",") if isinstance(spec, str) else spec) if s.strip()]
    if not names:
        raise ConfigError("--basis", "no basis given (expected a list such as sh2,ambient_cube,cube)")
    out = []
    for nm in names:
        nm = {"sh": "sh2", "l1": "sh1", "l2": "sh2", "l3": "sh3", "l4": "sh4", "hl2basis": "hl2", "sg": f"sg{SG_DEFAULT_LOBES}",
              "octahedron": "octahedral", "skyground": "hemisphere", "hemi": "hemisphere"}.get(nm, nm)
        ok = nm in basis_names() or (nm.startswith("sg") and nm[2:].isdigit() and 1 <= int(nm[2:]) <= 64)
        if not ok:
            raise ConfigError("--basis", f"unknown basis {nm!r} (expected one of {', '.join(basis_names())}, or sgK with K <= 64)")
        if nm not in out:
            out.append(nm)
    return out


def fit(ctx: Context, name):
    t0 = time.perf_counter()
    if name in SH_ORDERS:
        r = fit_sh(ctx, SH_ORDERS[name])
    elif name == "ambient_cube":
        r = fit_ambient_cube(ctx)
    elif name == "hl2":
        r = fit_hl2(ctx)
    elif name == "hemisphere":
        r = fit_hemisphere(ctx)
    elif name == "ahd":
        r = fit_ahd(ctx)
    elif name.startswith("sg"):
        r = fit_sg(ctx, int(name[2:]))
    elif name in ("hbasis4", "hbasis6"):
        r = fit_hbasis(ctx, int(name[-1]))
    elif name in MAP_BASES:
        r = fit_map(ctx, name)
    else:
        raise ConfigError("--basis", f"unknown basis {name!r}")
    r.seconds = time.perf_counter() - t0
    if name in SH_ORDERS:
        r.seconds += ctx.sh_seconds  # the shared projection (done once at the highest order)
    return r


GRID_BASES = ("ambient_cube", "hemisphere", "ahd", "hbasis4", "hbasis6")


def bake(env: EnvMap, bases, settings: Settings = None, exact=False):
    """Fit every basis in `bases` -> (dict name -> Fitted, Context). `exact`: also compute the
    exact irradiance on the evaluation normals now (for a report)."""
    settings = settings or Settings()
    if settings.window not in WINDOWS:
        raise ConfigError("--window", f"unknown window {settings.window!r} (expected one of {', '.join(WINDOWS)})")
    from bake.gates import budget

    for b in bases:  # the exact maps, before any allocation
        if b in MAP_BASES:
            budget.check_layout_size(b, settings.size, "--size", f"a {b} irradiance map of size {settings.size}")
    check_finite(env, env.meta.get("source", "input"))
    ctx = Context(env, settings)
    # Project SH once at the highest order any basis needs.
    orders = [SH_ORDERS[b] for b in bases if b in SH_ORDERS] + ([1] if "ahd" in bases else [])
    if orders:
        ctx.sh(max(orders))
    if exact or any(b in GRID_BASES for b in bases):
        ctx.exact()  # shared by the fits (timed as the report's "exact" row, not theirs)
    return {name: fit(ctx, name) for name in bases}, ctx


def report(ctx: Context, results):
    """Per basis: relative RMSE and max error of E against the exact convolution over the normals
    it covers, the most negative E (ringing) and the time. Rows are dicts."""
    d, w = ctx.grid()
    E = ctx.exact()
    rows = [{"basis": "exact", "domain": "sphere", "rel_rmse": 0.0, "rel_max": 0.0, "min_over_max": float(E.min() / max(E.max(), 1e-300)),
             "seconds": ctx.exact_seconds}]
    for name, r in results.items():
        if r.evaluate is None:
            continue
        mask = np.ones(len(d), bool) if r.domain is None else (d @ r.domain > 0)
        Er = r.evaluate(d[mask])
        Ex = E[mask]
        ww = w[mask][:, None]
        num = np.sqrt((ww * (Er - Ex) ** 2).sum())
        den = np.sqrt((ww * Ex**2).sum())
        peak = np.abs(Ex).max()
        rows.append({
            "basis": name,
            "domain": "sphere" if r.domain is None else "hemisphere",
            "rel_rmse": float(num / den) if den > 0 else float(num),
            "rel_max": float(np.abs(Er - Ex).max() / peak) if peak > 0 else float(np.abs(Er - Ex).max()),
            "min_over_max": float(Er.min() / peak) if peak > 0 else 0.0,
            "seconds": r.seconds,
        })
    return rows


def format_report(rows):
    lines = [f"{'basis':<14}{'domain':<12}{'rel RMSE':>10}{'rel max':>10}{'min/max':>10}{'time ms':>10}"]
    for r in rows:
        lines.append(f"{r['basis']:<14}{r['domain']:<12}{r['rel_rmse']:>10.4f}{r['rel_max']:>10.4f}"
                     f"{r['min_over_max']:>10.4f}{1000 * r['seconds']:>10.1f}")
    return "\n".join(lines)


def gltf_irradiance_coefficients(env_or_L, frame="yup"):
    """The (9, 3) `irradianceCoefficients` of glTF EXT_lights_image_based, as
    bake.writers.gltf.write_gltf_ibl takes them.

    Convention (bake/writers/gltf.py, after the extension's reference loader Babylon.js):
    irradiance coefficients E_lm = A_l L_lm (R&H 2001 eq. 8; not divided by pi, no window),
    order L00, L1-1, L10, L11, L2-2, L2-1, L20, L21, L22, real SH *with* the Condon-Shortley
    phase, so L1-1, L11, L2-1, L21 have the opposite sign of this module's R&H-sign
    coefficients; directions in glTF axes = bake's world frame ("yup").

    `env_or_L`: an EnvMap, or radiance SH (>= 9, 3) in R&H signs already in the glTF frame.
    """
    from bake.writers.gltf import radiance_sh_to_irradiance

    L = sh_project(env_or_L, 2, frame) if isinstance(env_or_L, EnvMap) else np.asarray(env_or_L, np.float64)[:9]
    return radiance_sh_to_irradiance(L, condon_shortley=False)
