"""Environment-map layouts as warp functions: the contract, the shared helpers, and the registry's
warp view. Each layout's functions are written once, in its own module bake/layouts/<name>.py
(`kernels()`), beside its texel solid angles and size rules; FUNCS and FAST here are derived
from that registry, so a new layout module is picked up by every kernel.

World convention (used everywhere in bake; README "Conventions"):
  right-handed, +Y up. Looking "forward" is -Z with +X to the right (glTF / OpenGL camera).

Every layout stores F faces of H x W texels, (u, v) in [0, 1]^2 per face with u to the right
and v downwards (row 0 is the top row). Each layout provides the same four functions:

  <name>_to_dir(face, u, v) -> unit direction. Defined for (u, v) outside [0, 1] too, where it
                                continues the mapping across the seam (used to fill borders).
  <name>_from_dir(d) -> vec3(face, u, v)
  <name>_density(face, u, v) -> d(omega) / (du dv), the solid angle per unit texture area
  <name>_inside(face, u, v) -> 1 inside the mapped domain, 0 outside (disk layouts only)

Layouts and their faces:
  latlong     F=1  u: azimuth, the centre column looks at -Z, u = 0.75 at +X; v: polar angle
                   from +Y (v = 0 is straight up).  Blinn & Newell 1976.
  cube        F=6  faces +X,-X,+Y,-Y,+Z,-Z with the OpenGL / KTX2 orientation table below.
  sphere      F=1  mirror ball seen by a camera at +Z looking along -Z: the centre reflects +Z,
                   the rim is -Z; image right is +X, up is +Y.  OpenGL sphere map.
  angular     F=1  Debevec's light probe: the centre looks at -Z, radius grows linearly with
                   the angle from -Z, the rim is +Z.  Debevec 1998.
  paraboloid  F=2  dual paraboloid, face 0 the hemisphere around -Z (front), face 1 around +Z
                   (back); each face seen from inside (up +Y; right +X for the front, -X for the
                   back).  (x, y) = (l_x, l_y) / (1 + l_z), u = (x + 1)/2, v = (1 - y)/2.
                   Heidrich & Seidel 1998.
  octahedral  F=1  full-sphere octahedral map; the centre is +Y, the corners -Y, u runs along +X
                   and v along +Z.  Engelhardt & Dachsbacher 2008; Cigolle et al. 2014.

Cube faces (OpenGL 4.6 spec, table 8.19; the major axis ma picks the face, then
s = (sc / |ma| + 1) / 2 across, t = (tc / |ma| + 1) / 2 down):

                 +----+
                 | +Y |   sc=+x tc=+z
            +----+----+----+----+
  sc=+z     | -X | +Z | +X | -Z |   +Z: sc=+x  +X: sc=-z  -Z: sc=-x      (tc=-y on these four)
  tc=-y     +----+----+----+----+
                 | -Y |   sc=+x tc=-z
                 +----+
"""

import warp as wp

PI = wp.constant(3.14159265358979323846)
TWO_PI = wp.constant(6.28318530717958647692)


@wp.func
def one_inside(face: int, u: float, v: float):
    return 1.0


# Shared by the cheaper variants of the layouts (bake/layouts/latlong.py): warp's CPU code for an
# if/elif chain measured ~3x slower than for selects, so those are written without branches.
@wp.func
def atan2_fast(y: float, x: float):
    """atan2(y, x) in [-pi, pi] to ~1.3e-7 rad (float32 evaluation; 3.7e-8 in exact arithmetic):
    t = min/max(|x|, |y|) in [0, 1] (the only division) and atan(t) = t P(t^2), P of degree 7
    fitted minimax on [0, 1] (Lawson's weighted least squares; measured by tests/resample/test_resample.py
    against numpy's arctan2), then the octant by selects. One division and no range split: ~2x
    cheaper than reducing to [0, tan(pi/8)] (Cephes' atanf), which costs a second division."""
    ax = wp.abs(x)
    ay = wp.abs(y)
    t = wp.min(ax, ay) / wp.max(wp.max(ax, ay), 1.0e-30)
    z = t * t
    r = t * (0.99999933558 + z * (-0.33329860775 + z * (0.19946565521 + z * (-0.13908628812 + z * (0.096421952587 + z * (-0.055912296393 + z * (0.02186293551 + z * (-0.0040545607001))))))))
    r = wp.where(ay > ax, 0.5 * PI - r, r)
    r = wp.where(x < 0.0, PI - r, r)
    return wp.where(y < 0.0, -r, r)


def _derived():
    from bake import layouts

    funcs, fast, named = {}, {}, {}
    for name in layouts.names():
        k = layouts.get(name).kernels()
        funcs[name] = (k.to_dir, k.from_dir, k.density, k.inside)
        if k.fast:
            fast[name] = dict(k.fast)
        for f in (k.to_dir, k.from_dir, k.density, *k.fast.values()):
            named[f.func.__name__ if hasattr(f, "func") else f.__name__] = f
    return funcs, fast, named


def __getattr__(attr):
    """FUNCS: name -> (to_dir, from_dir, density, inside); FAST: name -> {"to_dir" / "from_dir" /
    "density": cheaper variant; "to_ray": to_dir up to a positive scale; "from_ray": a from_dir that
    accepts any positive multiple of a direction}; and each function by its name
    (e.g. cube_to_dir_fast), all derived from bake.layouts' modules on first use."""
    if attr.startswith("__"):  # the import system's probes (__path__, __spec__ ...)
        raise AttributeError(attr)
    funcs, fast, named = _derived()
    globals().update(FUNCS=funcs, FAST=fast, **named)
    if attr in globals():
        return globals()[attr]
    raise AttributeError(f"module {__name__!r} has no attribute {attr!r}")
