"""Lightmap sweep: samples per texel through the whole bake (bake.products.lightmap.build.bake), on
three scenes of bake.scene.generate whose irradiance is known exactly, measured error next to the
error the bake itself estimates.

Scenes (one report record each; the lighting is the scene's own, so the report's environments
are not used):

  open_box          the floor of a box open at the top under a uniform sky of radiance L_SKY, black
                    walls, no bounce: E(p) = pi L F(p), F the Lambert form factor from p to the
                    opening polygon (bake.analysis.arealights.geometry.polygon_form_factor: the
                    horizon-clipped edge sum, Lambert 1760). The box is convex, so nothing but the
                    walls blocks the sky and the walls block everything but the opening. Checked
                    against Howell's element-to-parallel-rectangle closed form at the floor's
                    centre (`howell_centre`; bake.scene.generate.open_box states it): the record's
                    reference_check.
  two_rooms         the hard case: two rooms sharing a wall one texel thick, a skylight in room A,
                    a small bright sun (SUN_LUX lux, the Sun's angular radius) and a uniform sky
                    (TWO_ROOMS_SKY nits). Room A is convex, so at its points
                        E = pi L F(p, opening) + E_sun (n . w_sun) V,
                    V = 1 where the whole sun disk is seen through the opening, 0 where none of it
                    is (texels with a sub-sample in between, the penumbra band widened by
                    PENUMBRA_SLACK, are left out). Room B is closed: its exact E is 0, so what it
                    receives is a leak, stated as the leak figure: room B's irradiance over the
                    sun's on the lit side of the shared wall (E_sun cos 45 deg), max and mean
                    over room B's texels. The shared wall's outer faces (top, bottom, ends) face
                    the outside and are left out.
  point_over_plane  a KHR point light of I candela over a plane: E = I (n . d) / r^3 (the
                    inverse-square cosine law), exact for every sample count (a delta light is
                    one deterministic sample), so the measured error is the pipeline's own floor
                    (float32 storage and positions) and the estimate is 0.

The exact value of a texel is taken at the bake's own sub-samples (TexelSamples after unocclude:
sub_position, sub_normal, sub_weight), E_t = sum_i w_i E(p_i), the expectation of what the bake
stores; so the measured error is the Monte Carlo error (and any bias of the integrator), not the
box filter's. Every light here is white and every scene grey, so the three channels are equal
and luminance (Rec. 709 weights) stands for them: the luminance of the stored standard errors is
the standard error of the luminance.

Per setting (samples per texel and estimator, `samples`), over the texels of the set a scene
measures (open_box: the floor; two_rooms: room A's texels whose exact E > 0, and its sunlit
texels; point_over_plane: the plane):

  value            relative RMSE, sqrt(mean_t ((E_t - E_exact,t) / E_exact,t)^2), of the stored
                   irradiance layer (after the bake's post stage)
  estimate         the bake's own error estimate in the same measure, sqrt(mean_t (SE_t /
                   E_exact,t)^2), SE_t its stored standard error (error.irradiance.<atlas>)
  measured_over_estimate   value / estimate: 1 when the estimate can be trusted as it stands,
                   below 1 when it over-states the error (lighting.py: the i.i.d. formula is
                   typically an over-estimate for Owen-scrambled Sobol points); the "random"
                   sampler family is the control, for which the formula is exact in expectation
  recorded_mean    the estimate the lightmap records (its error["values"]["irradiance"]["mean"]:
                   the mean SE relative to the *estimated* E over covered texels)
  sunlit, sunlit_estimate   (two_rooms) value and estimate over room A's wholly sunlit texels:
                   they are on the shared wall, as every sun ray through the skylight meets it
                   before the floor (bake.scene.generate.two_rooms)
  leak_max, leak_mean      (two_rooms) room B's irradiance over E_sun cos 45 deg, max and mean
  hl2, sh_l1, ahd  (the "4 bases" family on open_box) the relative RMSE of each basis's
                   reconstructed E at the texel's own normal (tangent (0, 0, 1); sh_l1 at the
                   world normal, the bake's sh_reconstruction) against the exact E. hl2's flat
                   response is not E by construction (bases.py: 0.789 E under an open sky), so its
                   figure is the basis's bias, not noise; ahd is fitted to read E exactly there.

Time: wall seconds of the whole bake (read, unwrap, raster, unocclude, gather, post), best of N,
what `bake lightmap` costs at that setting; the gather stage's own seconds and its rays per second
(rays over those seconds: the kernels and fits are in them too) are listed beside it (the other
stages do not depend on the samples).

References
  Lambert 1760, Photometria (the polygon form factor); Baum, Rushmeier & Winget 1989, eq. 2.
  Howell, "A Catalog of Radiation Heat Transfer Configuration Factors": a differential planar
      element to a parallel rectangle whose corner is on the element's normal, summed over four
      corners.
  Khronos, KHR_lights_punctual (directional lux, point candela).
"""

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bake.analysis.arealights.geometry import polygon_form_factor
from bake.analysis.report.common import REPEATS, pareto, setting, timed_bake
from bake.envmap import LUMA, REC709

SCENES = ("open_box", "two_rooms", "point_over_plane")
# Per scene and size: texels per metre (two_rooms' shared wall is one texel thick at its density),
# the atlas side (room for every chart with the product's default padding) and the samples per
# texel and estimator swept (the product's `samples`; 64 / 256 / 2048 are its draft / production /
# reference presets). two_rooms stops at 1024 in "full": 2048 there is ~90 s of gather alone.
GRID = {
    "open_box": {"small": (16.0, 32, (8, 16, 64)), "full": (32.0, 64, (16, 64, 256, 1024, 2048))},
    "two_rooms": {"small": (4.0, 128, (8, 16, 64)), "full": (8.0, 256, (16, 64, 256, 1024))},
    "point_over_plane": {"small": (4.0, 32, (8, 16, 64)), "full": (8.0, 64, (16, 64, 256, 1024, 2048))},
}
# open_box only: the same bake with sampler = "random" (the control for the error estimate) and
# with the four bases at once (their reconstructed E; the hemisphere mix changes E's sampling)
RANDOM_SAMPLES = {"small": (64,), "full": (16, 64, 256, 1024)}
BASES_SAMPLES = {"small": (64,), "full": (16, 64, 256, 1024)}
FOUR_BASES = ("irradiance", "hl2", "sh_l1", "ahd")
SUPERSAMPLE = 2  # the product's default
L_SKY = 1.0  # nits: open_box's uniform sky
TWO_ROOMS_SKY = 1.0e4 / math.pi  # nits: a clear sky's 10 klx on an open horizontal surface (pi L)
SUN_LUX = 1.0e5  # lux at normal incidence: a clear-sky sun (bake.scene.generate.two_rooms' default)
SUN_RADIUS = 4.65e-3  # rad: the Sun's mean angular radius (0.2666 deg)
ENV_SHAPE = (8, 16)  # a constant lat-long: its resolution changes nothing
# The penumbra band on the opening's plane: half-width d tan(alpha) / cos(incidence) at distance d
# along the sun ray; 2 d tan(alpha) covers the 45-degree incidence (sqrt 2) with room to spare.
PENUMBRA_SLACK = 2.0
# Shadow edges the tracer sees within this fraction of the scene's extent of the exact ones
# (embree's float32 vertices and build.py's 2^-16 M origin push: ~1e-5 M), so sub-samples this
# close to a shadow boundary count as penumbra even for a delta sun.
EDGE_FLOOR = 1.0e-4


def _luma(x):
    y = LUMA[REC709]
    x = np.asarray(x, np.float64)
    return x[..., 0] * y[0] + x[..., 1] * y[1] + x[..., 2] * y[2]


def _dot(a, b):
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


# --------------------------------------------------------------------------- exact irradiance
def howell_centre(a, b, c):
    """Form factor from a point to a parallel rectangle of half-sides a, b at height c above it,
    centred over it: Howell's catalogue (element to a parallel rectangle with a corner on its normal,
    F = (1 / 2 pi) [A / sqrt(1 + A^2) atan(B / sqrt(1 + A^2)) + B / sqrt(1 + B^2) atan(A / sqrt(1 + B^2))],
    A = a / c, B = b / c) summed over the four corner rectangles."""
    A, B = a / c, b / c
    sa, sb = math.sqrt(1.0 + A * A), math.sqrt(1.0 + B * B)
    return (2.0 / math.pi) * (A / sa * math.atan(B / sa) + B / sb * math.atan(A / sb))


def polygon_irradiance(p, n, polygon, L):
    """E = pi L F of a uniform convex polygon (K, 3) of radiance L at points p with normals n
    (k, 3): F the horizon-clipped Lambert form factor, in each point's frame (n = +z). The edge sum
    of a convex polygon changes sign with its winding, and F >= 0, so |F| is taken (either
    winding of `polygon` works)."""
    from bake.brdf.sampling import orthonormal_basis

    p = np.asarray(p, np.float64)
    n = np.asarray(n, np.float64)
    t, b = orthonormal_basis(n)
    d = np.asarray(polygon, np.float64)[None] - p[:, None]
    local = np.stack([_dot(d, t[:, None]), _dot(d, b[:, None]), _dot(d, n[:, None])], axis=-1)
    return math.pi * L * np.abs(polygon_form_factor(local))


def point_irradiance(p, n, position, I):
    """E = I max(n . d, 0) / r^3, d = position - p, r = |d| (inverse-square cosine law)."""
    d = np.asarray(position, np.float64)[None] - np.asarray(p, np.float64)
    r = np.sqrt(_dot(d, d))
    return I * np.maximum(_dot(np.asarray(n, np.float64), d), 0.0) / r**3


@dataclass
class Opening:
    """A horizontal rectangle x in [x0, x1], z in [z0, z1] at height y, the only way light enters a
    convex room below it."""

    x0: float
    x1: float
    z0: float
    z1: float
    y: float

    @property
    def polygon(self):
        return np.array([[self.x0, self.y, self.z0], [self.x1, self.y, self.z0],
                         [self.x1, self.y, self.z1], [self.x0, self.y, self.z1]])

    def sky(self, p, n, L, tol):
        """pi L F through the opening at points of the room (below it); points on its plane (the
        ceiling, within tol) see none of it."""
        E = polygon_irradiance(p, n, self.polygon, L)
        return np.where(self.y - np.asarray(p)[:, 1] > tol, E, 0.0)

    def sun(self, p, n, w, E_perp, alpha, tol):
        """(E (k,), penumbra (k,) bool, lit (k,) bool) of a sun of E_perp lux at normal incidence,
        direction w, angular radius alpha: E = E_perp (n . w) where the whole disk is seen through
        the opening and above the horizon (`lit`; a uniform cone's vector irradiance lies along
        its axis, L pi sin^2(alpha), which lighting.py's L_sun makes E_perp), 0 where none of it
        is seen or all of it is below the horizon; penumbra where neither is sure. A room point's
        ray p + d w leaves the convex room through the opening's plane (w_y > 0) at
        d = (y - p_y) / w_y; the disk's footprint there lies within PENUMBRA_SLACK d tan(alpha) +
        tol of that point. A disk that may be seen but straddles the horizon (|n . w| <=
        sin alpha) is penumbra too."""
        if not w[1] > 0:  # a sun at or below the horizon never shines through a ceiling opening
            raise ValueError(f"sun direction {w.tolist()} does not come from above (expected w_y > 0)")
        p = np.asarray(p, np.float64)
        c = _dot(np.asarray(n, np.float64), np.asarray(w)[None])
        d = np.maximum(self.y - p[:, 1], 0.0) / w[1]
        hx, hz = p[:, 0] + d * w[0], p[:, 2] + d * w[2]
        m = PENUMBRA_SLACK * d * math.tan(alpha) + tol
        inside = (hx > self.x0 + m) & (hx < self.x1 - m) & (hz > self.z0 + m) & (hz < self.z1 - m)
        outside = (hx < self.x0 - m) | (hx > self.x1 + m) | (hz < self.z0 - m) | (hz > self.z1 + m)
        sa = math.sin(alpha)
        lit = inside & (c > sa)  # the whole disk seen, above the horizon
        dark = outside | (c < -sa)  # none of it seen, or all of it below the horizon
        return np.where(lit, E_perp * c, 0.0), ~lit & ~dark, lit


def _mesh(scene, name):
    for m in scene.meshes:
        if m.name == name:
            return m
    raise ValueError(f"{scene.path}: no mesh {name!r} (bake.scene.generate's scene changed?)")


def _extent(scene):
    V = np.concatenate([np.asarray(m.positions, np.float64) for m in scene.meshes])
    return float(np.abs(V).max())


def box_opening(scene):
    """open_box's opening: the top of its walls (bake.scene.generate.open_box)."""
    P = np.asarray(_mesh(scene, "walls").positions, np.float64)
    lo, hi = P.min(axis=0), P.max(axis=0)
    return Opening(lo[0], hi[0], lo[2], hi[2], hi[1])


def skylight(scene):
    """two_rooms' opening: the cell missing from room A's welded 3 x 3 ceiling grid (its x and z
    grid lines are the room's walls and the opening's edges)."""
    P = np.asarray(_mesh(scene, "a_ceiling").positions, np.float64)
    xs, zs = np.unique(P[:, 0]), np.unique(P[:, 2])
    if len(xs) != 4 or len(zs) != 4:
        raise ValueError(f"{scene.path}: a_ceiling is not a 3 x 3 grid (bake.scene.generate.two_rooms changed?)")
    return Opening(xs[1], xs[2], zs[1], zs[2], float(P[0, 1]))


def _sun(scene):
    lights = [l for l in scene.lights if l.kind == "directional"]
    if len(lights) != 1:
        raise ValueError(f"{scene.path}: {len(lights)} directional lights (expected two_rooms' one sun)")
    s = lights[0]
    w = -np.asarray(s.direction, np.float64)
    E_perp = float(s.intensity) * float(_luma(np.asarray(s.color, np.float64)))
    return w / np.linalg.norm(w), E_perp, float(s.angular_radius)


# --------------------------------------------------------------------------- per scene: exact values
ROOM_A, ROOM_B, OUTSIDE = 0, 1, 2


def two_rooms_side(names, normals):
    """Which side sub-samples of two_rooms are on (ROOM_A, ROOM_B, OUTSIDE): meshes a_* / b_* by
    name; the shared wall ("wall") by its face: -X faces room A, +X room B, its top, bottom and
    ends the outside."""
    names = np.asarray(names, dtype=str)
    nx = np.asarray(normals, np.float64)[:, 0]
    wall = names == "wall"
    side = np.full(len(names), OUTSIDE, np.int64)
    side[np.char.startswith(names, "a_") | (wall & (nx < -0.5))] = ROOM_A
    side[np.char.startswith(names, "b_") | (wall & (nx > 0.5))] = ROOM_B
    return side


def exact_open_box(scene, p, n, names):
    """(E (k,), known (k,) bool, groups dict of (k,) bool) at sub-samples p, n of meshes `names`."""
    tol = EDGE_FLOOR * _extent(scene)
    E = box_opening(scene).sky(p, n, L_SKY, tol)
    return E, np.ones(len(p), bool), {}


def exact_two_rooms(scene, p, n, names):
    tol = EDGE_FLOOR * _extent(scene)
    side = two_rooms_side(names, n)
    op = skylight(scene)
    w, E_perp, alpha = _sun(scene)
    E = np.zeros(len(p))
    a = side == ROOM_A
    sun, pen, lit = op.sun(p[a], n[a], w, E_perp, alpha, tol)
    E[a] = op.sky(p[a], n[a], TWO_ROOMS_SKY, tol) + sun
    known = side != OUTSIDE
    known[np.flatnonzero(a)[pen]] = False
    sunlit = np.zeros(len(p), bool)
    sunlit[np.flatnonzero(a)[lit]] = True
    return E, known, {"room_a": a, "room_b": side == ROOM_B, "sunlit": sunlit}


def exact_point(scene, p, n, names):
    lights = [l for l in scene.lights if l.kind == "point"]
    if len(lights) != 1:
        raise ValueError(f"{scene.path}: {len(lights)} point lights (expected point_over_plane's one)")
    L = lights[0]
    I = float(L.intensity) * float(_luma(np.asarray(L.color, np.float64)))
    return point_irradiance(p, n, L.position, I), np.ones(len(p), bool), {}


EXACT = {"open_box": exact_open_box, "two_rooms": exact_two_rooms, "point_over_plane": exact_point}


# --------------------------------------------------------------------------- texels of a bake
@dataclass
class Texels:
    """The sampled texels of every atlas of a bake, in (atlas, flatnonzero(valid)) order."""

    E: np.ndarray  # stored irradiance, luminance
    SE: np.ndarray  # stored standard error, luminance
    exact: np.ndarray  # sum_i w_i E(p_i) over the texel's sub-samples
    known: np.ndarray  # every sub-sample's exact value is known (not penumbra, not outside)
    groups: dict  # name -> (N,) bool: every sub-sample in the group
    where: list  # (atlas, flat texel index) per texel
    normal: np.ndarray  # (N, 3) texel shading normal (world)
    bases: dict  # basis -> (N,) reconstructed E at the texel normal (luminance)


def texels(baked, exact_fn):
    """Texels of a Baked (bake.products.lightmap.build) with their exact values (module docstring)."""
    from bake.scene import bases as B
    from bake.products.lightmap import write as W

    scene = baked.scene
    names_of = np.array([m.name for m in scene.meshes])
    cols = {k: [] for k in ("E", "SE", "exact", "known", "normal")}
    groups, where, recon = {}, [], {}
    for a, ts in enumerate(baked.samples):
        HW = ts.width * ts.height
        tex = np.flatnonzero(ts.valid.ravel())
        mesh_of_sub = ts.mesh.ravel()[ts.sub_texel]
        E_sub, known_sub, grp_sub = exact_fn(scene, ts.sub_position.astype(np.float64),
                                             ts.sub_normal.astype(np.float64), names_of[mesh_of_sub])
        w = ts.sub_weight
        cols["exact"].append(np.bincount(ts.sub_texel, weights=w * E_sub, minlength=HW)[tex])
        # a texel's value is known when no sub-sample of it is unknown
        cols["known"].append(np.bincount(ts.sub_texel, weights=(~known_sub).astype(np.float64), minlength=HW)[tex] == 0)
        for g, flag in grp_sub.items():
            groups.setdefault(g, []).append(np.bincount(ts.sub_texel, weights=(~flag).astype(np.float64),
                                                        minlength=HW)[tex] == 0)
        cols["E"].append(_luma(baked.arrays[f"irradiance.{a}"].reshape(HW, 3)[tex]))
        cols["SE"].append(_luma(baked.arrays[f"error.irradiance.{a}"].reshape(HW, 3)[tex]))
        nrm = ts.normal.reshape(HW, 3)[tex].astype(np.float64)
        cols["normal"].append(nrm)
        where += [(a, int(t)) for t in tex]
        for name in baked.meta["bases"]:
            if name == "irradiance":
                continue
            basis = B.make([name], None, baked.meta["sh_reconstruction"])[0]
            img = baked.arrays[f"{name}.{a}"]
            coeffs = W.unpack(name, img.reshape(HW, img.shape[-1])[tex].astype(np.float64))
            at = nrm if basis.space == "world" else np.array([0.0, 0.0, 1.0])
            recon.setdefault(name, []).append(_luma(basis.reconstruct(coeffs, at)))
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in cols.items()}
    return Texels(cat["E"], cat["SE"], cat["exact"], cat["known"].astype(bool),
                  {g: np.concatenate(v) for g, v in groups.items()}, where,
                  cat["normal"].reshape(-1, 3), {k: np.concatenate(v) for k, v in recon.items()})


def relative(E, SE, exact):
    """{rel_rmse, estimate, measured_over_estimate, rel_max, texels} over texels with exact > 0
    (the relative error needs a non-zero reference); an empty set has no figures (None)."""
    ok = exact > 0
    if not ok.any():
        return None
    rel = (E[ok] - exact[ok]) / exact[ok]
    est = SE[ok] / exact[ok]
    rmse = float(np.sqrt(np.mean(rel * rel)))
    e = float(np.sqrt(np.mean(est * est)))
    out = {"rel_rmse": rmse, "estimate": e, "rel_max": float(np.abs(rel).max()), "texels": int(ok.sum())}
    if e > 0:  # a delta light's estimate is exactly 0: no ratio to state
        out["measured_over_estimate"] = rmse / e
    return out


def error_of(name, tx, baked):
    """The setting's error dict (module docstring) and the texel mask it was measured on."""
    y = tx.known & (tx.exact > 0)
    if name == "two_rooms":
        y &= tx.groups["room_a"]
    r = relative(tx.E[y], tx.SE[y], tx.exact[y])
    if r is None:
        raise ValueError(f"{name}: no texel with a known, non-zero exact irradiance (the scene's density is too low?)")
    err = {"value": r["rel_rmse"], "estimate": r["estimate"]}
    if "measured_over_estimate" in r:
        err["measured_over_estimate"] = r["measured_over_estimate"]
    err["rel_max"] = r["rel_max"]
    rec = baked.error["values"].get("irradiance", {})
    err["recorded_mean"] = float(rec.get("mean", 0.0))
    for b, Eb in tx.bases.items():
        err[b] = relative(Eb[y], np.zeros(int(y.sum())), tx.exact[y])["rel_rmse"]
    counts = {"measured": int(y.sum()), "unknown": int((~tx.known).sum()),
              "zero_exact": int((tx.known & (tx.exact <= 0)).sum())}
    if name == "two_rooms":
        sl = y & tx.groups["sunlit"]
        s = relative(tx.E[sl], tx.SE[sl], tx.exact[sl])
        if s is not None:
            err["sunlit"] = s["rel_rmse"]
            err["sunlit_estimate"] = s["estimate"]
        w, E_perp, _ = _sun(baked.scene)
        E_lit = E_perp * max(float(-w[0]), 0.0)  # the sun on the shared wall's room-A face (normal -X)
        dark = tx.known & tx.groups["room_b"]
        if dark.any():
            err["leak_max"] = float(np.maximum(tx.E[dark], 0.0).max() / E_lit)
            err["leak_mean"] = float(np.maximum(tx.E[dark], 0.0).mean() / E_lit)
        a, b = tx.groups["room_a"], tx.groups["room_b"]
        counts.update(sunlit=int(sl.sum()), room_b=int(dark.sum()), penumbra=int((a & ~tx.known).sum()),
                      outside=int((~a & ~b).sum()))
    return err, counts, y


# --------------------------------------------------------------------------- the sweep
def write_scene(name, size, folder):
    """The scene file of `name` at `size`, in `folder`."""
    from bake.scene import generate

    kw = {"density": GRID[name][size][0]}
    if name == "two_rooms":
        kw.update(sun_lux=SUN_LUX, sun_angular_radius=SUN_RADIUS)
    return generate.SCENES[name](**kw).write(Path(folder) / f"{name}.gltf")


def environment(name):
    """The scene's sky as an EnvMap (None for the point light's scene)."""
    from bake.envmap import EnvMap

    L = {"open_box": L_SKY, "two_rooms": TWO_ROOMS_SKY}.get(name)
    if L is None:
        return None
    return EnvMap("latlong", np.full((1, *ENV_SHAPE, 3), L, np.float32), meta={"source": f"uniform sky {L:g} nits"})


def settings_for(name, size, path, samples, sampler="sobol", bases=("irradiance",)):
    from bake.products.lightmap.product import PRODUCT

    s = PRODUCT.defaults()
    # direct light only and no occlusion channels: the exact answers are for these, whatever the
    # product's defaults become
    s.update(scene=str(path), samples=int(samples), sampler=sampler, bases=list(bases), supersample=SUPERSAMPLE,
             atlas_size=GRID[name][size][1], bounces=0, occlusion=[])
    return s


def families(name, size):
    """[(family, sampler, bases, samples ladder)] of a scene."""
    out = [("sobol, irradiance", "sobol", ("irradiance",), GRID[name][size][2])]
    if name == "open_box":
        out += [("random, irradiance", "random", ("irradiance",), RANDOM_SAMPLES[size]),
                ("sobol, 4 bases", "sobol", FOUR_BASES, BASES_SAMPLES[size])]
    return out


def panel_images(tx, used, shape):
    """(exact, stored) (h, w, 3) images of atlas 0's measured texels (the rest black), cropped to
    their bounding box: what plots.panels shows."""
    idx = np.array([t for a, t in tx.where if a == 0], np.int64)
    sel = np.array([a == 0 for a, _ in tx.where], bool)
    imgs = []
    for values in (tx.exact, tx.E):
        img = np.zeros(shape[0] * shape[1])
        img[idx] = np.where(used[sel], values[sel], 0.0)
        imgs.append(img.reshape(shape))
    rows, cols = np.nonzero(imgs[0] > 0)
    box = (slice(rows.min(), rows.max() + 1), slice(cols.min(), cols.max() + 1)) if len(rows) else (slice(None),) * 2
    return [np.repeat(img[box][..., None], 3, axis=-1) for img in imgs]


LABELS = {"open_box": "open_box floor, uniform sky", "two_rooms": "two_rooms, sun + sky",
          "point_over_plane": "point_over_plane"}
LIGHTS = {
    "open_box": f"uniform sky L = {L_SKY:g} nits through the box's open top; black walls, no bounce",
    "two_rooms": f"sun {SUN_LUX:g} lux (angular radius {SUN_RADIUS} rad) along (1, -1, 0)/sqrt 2 and a uniform sky "
                 f"{TWO_ROOMS_SKY:.4g} nits through room A's skylight; no bounce",
    "point_over_plane": "KHR point light, 100 cd at 1 m over the plane (bake.scene.generate.point_over_plane)",
}
REFERENCES = {
    "open_box": "pi L F(p), F the horizon-clipped Lambert form factor of the opening (polygon_form_factor), at the "
                "bake's own sub-samples",
    "two_rooms": "room A (convex): pi L F(p, skylight) + E_sun (n.w) where the whole sun disk shows through the "
                 "skylight (penumbra texels left out); room B: 0 (the leak figure); at the bake's own sub-samples",
    "point_over_plane": "I (n.d) / r^3, at the bake's own sub-samples",
}


def sweep_scene(name, size, folder, say=lambda msg: None):
    """-> (record, panel rows) of one scene (module docstring)."""
    from bake.products.lightmap import build
    from bake.products.lightmap.product import SAMPLES_BY_QUALITY

    reps = REPEATS[size]
    path = write_scene(name, size, folder)
    env = environment(name)
    preset_of = {v: k for k, v in SAMPLES_BY_QUALITY.items()}
    rows, panels = [], []
    check = None
    for fam, sampler, bases, ladder in families(name, size):
        for S in ladder:
            say(f"lightmap: {name}, {fam}, S={S}")
            s = settings_for(name, size, path, S, sampler, bases)
            secs, baked = timed_bake(build, s, env, reps)
            tx = texels(baked, EXACT[name])
            err, counts, used = error_of(name, tx, baked)
            rays = int(sum(baked.meta["rays"].values()))
            g = float(baked.meta["seconds"]["gather"])
            sid = f"S={S}" + {"sobol, irradiance": "", "random, irradiance": " random"}.get(fam, " 4 bases")
            preset = preset_of.get(S) if fam == "sobol, irradiance" else None
            rows.append(setting("lightmap", sid, {"samples": S, "sampler": sampler, "bases": ",".join(bases),
                                                  "supersample": SUPERSAMPLE}, err, secs, preset, family=fam,
                                gather_seconds=g, rays=rays, rays_per_second=rays / g if g > 0 else None,
                                stage_seconds=dict(baked.meta["seconds"]), texels=counts))
            if fam == "sobol, irradiance" and S in (ladder[0], ladder[-1]):
                a0 = baked.samples[0]
                panels.append((f"{sid}: stored E", *panel_images(tx, used, (a0.height, a0.width))))
            if check is None and name == "open_box":
                op = box_opening(baked.scene)
                centre = np.array([[0.5 * (op.x0 + op.x1), 0.0, 0.5 * (op.z0 + op.z1)]])
                F = polygon_irradiance(centre, np.array([[0.0, 1.0, 0.0]]), op.polygon, 1.0)[0] / math.pi
                H = howell_centre(0.5 * (op.x1 - op.x0), 0.5 * (op.z1 - op.z0), op.y)
                check = abs(F - H) / H
    pareto(rows)
    rps = [r["rays_per_second"] for r in rows if r["rays_per_second"]]
    rec = {
        "product": "lightmap", "env": LABELS[name],
        "error_metric": "relative RMSE over texels of the stored irradiance vs the exact E at the bake's sub-samples",
        "reference": REFERENCES[name] + (f"; the form factor at the floor's centre differs from Howell's closed "
                                         f"form by {check:.1e} (relative)" if check is not None else ""),
        "lights": LIGHTS[name],
        "time": f"wall seconds of bake.products.lightmap.build.bake (every stage), best of {reps}"
                + (f"; the gather stage ran {min(rps) / 1e6:.3g}-{max(rps) / 1e6:.3g} M rays/s (rays over the stage's "
                   "seconds, kernel and fit work included; gather_seconds, rays_per_second per setting in report.json)"
                   if rps else ""),
        "scene": {"name": name, "density": GRID[name][size][0], "atlas_size": GRID[name][size][1],
                  "supersample": SUPERSAMPLE},
        "settings": rows,
    }
    if check is not None:
        rec["reference_check"] = float(check)
    return rec, panels


def warm_up(folder):
    """One untimed bake of the cheapest scene: a process's first bake imports the stages' modules
    (scipy's sparse solvers for the seams: ~0.4 s) and starts the tracer's code, which no later
    bake pays, so the first timed setting would be slow for reasons that are not its own."""
    from bake.products.lightmap import build

    path = write_scene("point_over_plane", "small", folder)
    build.bake(settings_for("point_over_plane", "small", path, 2), None)


def sweep(size="small", say=lambda msg: None):
    """[(record, panel rows)] of every scene, the scene files in a temporary folder."""
    with tempfile.TemporaryDirectory(prefix="bake-report-lightmap-") as tmp:
        say("lightmap: warm-up bake")
        warm_up(tmp)
        return [sweep_scene(name, size, tmp, say) for name in SCENES]


def _panels(rec, rows):
    from bake.analysis.report import plots

    return plots.panels(rows, f"lightmap, {rec['env']}: exact | stored | error (atlas 0, measured texels; others black)")


def measure(envs, labels, size, draw, say):
    """The report's entry (bake.analysis.report.run): one record per scene; the scenes carry their
    own lighting, so `envs` are not used."""
    out = []
    for rec, rows in sweep(size, say):
        name = rec["scene"]["name"]
        rec["figures"] = [f"lightmap_{name}_error_time.png", f"lightmap_{name}_panels.png"]
        out.append((rec, {rec["figures"][1]: _panels(rec, rows)} if draw else {}))
    return out
