"""Cube map: six faces +X,-X,+Y,-Y,+Z,-Z stored with the OpenGL / KTX2 orientation table
(bake.kernels.layouts draws it), so `texture(cube, d)` with a world direction d returns the
radiance seen along d. This module also packs and unpacks the file forms.

Files (crosses, strips, six face images) hold *views from inside*: each face image looks as a
camera at the centre would see it, unmirrored, in bake's right-handed +Y-up world (the front
face looks at -Z with +X to its right, like the centre of a lat-long). That is how HDR Shop
crosses and most published face sets are drawn. The OpenGL table is mirrored relative to such
a view (it was drawn for a left-handed world), so reading a file flips each face: the side
faces left-right, the top and bottom faces up-down (`view_to_storage`, its own inverse).

  hcross  4:3            vcross  3:4          hstrip 6:1   +X -X +Y -Y +Z -Z, left to right
      +Y                     +Y               vstrip 1:6   the same, top to bottom
   -X -Z +X +Z            -X -Z +X            faces        six files, {face} = px nx py ny pz nz
      -Y                     -Y
                             +Z (rotated 180 degrees)

Exact texel solid angle: with (s, t) in [-1, 1] the area element integrates to
A(s, t) = atan2(s t, sqrt(s^2 + t^2 + 1)), so a texel is A(s1,t1) - A(s0,t1) - A(s1,t0) + A(s0,t0)
(as in Filament's CubemapUtils).
"""

import functools

import numpy as np

from bake.errors import InputError
from bake.layouts import Kernels, Layout, register

FACE_NAMES = ("px", "nx", "py", "ny", "pz", "nz")
FACE_ALIASES = {
    "px": ("px", "posx", "right", "+x", "x+"),
    "nx": ("nx", "negx", "left", "-x", "x-"),
    "py": ("py", "posy", "top", "up", "+y", "y+"),
    "ny": ("ny", "negy", "bottom", "down", "-y", "y-"),
    "pz": ("pz", "posz", "front", "+z", "z+"),
    "nz": ("nz", "negz", "back", "-z", "z-"),
}

# (column, row, rotated 180 degrees) of each face in units of the face size
CROSS_SLOTS = {
    "hcross": ((4, 3), [(2, 1, False), (0, 1, False), (1, 0, False), (1, 2, False), (3, 1, False), (1, 1, False)]),
    "vcross": ((3, 4), [(2, 1, False), (0, 1, False), (1, 0, False), (1, 2, False), (1, 3, True), (1, 1, False)]),
    "hstrip": ((6, 1), [(i, 0, False) for i in range(6)]),
    "vstrip": ((1, 6), [(0, i, False) for i in range(6)]),
}
PACKINGS = tuple(CROSS_SLOTS)


def _area(s, t):
    return np.arctan2(s * t, np.sqrt(s * s + t * t + 1.0))


def texel_solid_angle(h, w):
    s = -1.0 + 2.0 * np.arange(w + 1, dtype=np.float64) / w
    t = -1.0 + 2.0 * np.arange(h + 1, dtype=np.float64) / h
    S, T = s[None, :], t[:, None]
    a = _area(S, T)
    face = a[1:, 1:] - a[:-1, 1:] - a[1:, :-1] + a[:-1, :-1]
    return np.broadcast_to(face[None], (6, h, w)).copy()


def view_to_storage(faces):
    """Inside-view face images (+X..-Z) <-> OpenGL-oriented storage faces (an involution).

    A side face seen from inside runs right-to-left in OpenGL's s, and the top and bottom
    faces run bottom-to-top in t (e.g. front view (a, b) looks at (a, -b, -1); the -Z face
    maps (s, t) to (-s, -t, -1)).
    """
    out = np.empty_like(faces)
    for f in range(6):
        out[f] = faces[f][::-1] if f in (2, 3) else faces[f][:, ::-1]
    return out


def unpack(image, packing, where="input"):
    """(H, W, C) image in a cross or strip packing -> (6, N, N, C) storage faces."""
    (cols, rows), slots = CROSS_SLOTS[packing]
    h, w = image.shape[:2]
    if h * cols != w * rows or w % cols:
        raise InputError(where, f"{w}x{h} is not a {packing} ({cols}:{rows} with square faces)")
    n = w // cols
    faces = []
    for col, row, rot in slots:
        face = image[row * n : (row + 1) * n, col * n : (col + 1) * n]
        faces.append(face[::-1, ::-1] if rot else face)
    return view_to_storage(np.stack(faces))


def pack(faces, packing, fill=0.0):
    """(6, N, N, C) storage faces -> (H, W, C) image in a cross or strip packing; unused cells = fill."""
    (cols, rows), slots = CROSS_SLOTS[packing]
    faces = view_to_storage(faces)
    n, c = faces.shape[1], faces.shape[3]
    image = np.full((rows * n, cols * n, c), fill, dtype=faces.dtype)
    for face, (col, row, rot) in zip(faces, slots):
        image[row * n : (row + 1) * n, col * n : (col + 1) * n] = face[::-1, ::-1] if rot else face
    return image


@functools.cache
def kernels():
    """The warp functions of this layout (the contract: bake.kernels.layouts' docstring): built on
    first use, so importing the layout (ingest, `bake info`, `bake plan`) does not import warp."""
    import warp as wp

    from bake.kernels.layouts import one_inside

    @wp.func
    def cube_to_dir(face: int, u: float, v: float):
        s = 2.0 * u - 1.0
        t = 2.0 * v - 1.0
        d = wp.vec3(0.0)
        if face == 0:
            d = wp.vec3(1.0, -t, -s)
        elif face == 1:
            d = wp.vec3(-1.0, -t, s)
        elif face == 2:
            d = wp.vec3(s, 1.0, t)
        elif face == 3:
            d = wp.vec3(s, -1.0, -t)
        elif face == 4:
            d = wp.vec3(s, -t, 1.0)
        else:
            d = wp.vec3(-s, -t, -1.0)
        return wp.normalize(d)

    @wp.func
    def cube_from_dir(d: wp.vec3):
        ax = wp.abs(d[0])
        ay = wp.abs(d[1])
        az = wp.abs(d[2])
        face = 0
        sc = 0.0
        tc = 0.0
        ma = 1.0
        # Ties go to X, then Y, then Z: a fixed order keeps the lookup deterministic on edges.
        if ax >= ay and ax >= az:
            ma = ax
            if d[0] >= 0.0:
                face = 0
                sc = -d[2]
            else:
                face = 1
                sc = d[2]
            tc = -d[1]
        elif ay >= az:
            ma = ay
            sc = d[0]
            if d[1] >= 0.0:
                face = 2
                tc = d[2]
            else:
                face = 3
                tc = -d[2]
        else:
            ma = az
            tc = -d[1]
            if d[2] >= 0.0:
                face = 4
                sc = d[0]
            else:
                face = 5
                sc = -d[0]
        return wp.vec3(float(face), 0.5 * (sc / ma + 1.0), 0.5 * (tc / ma + 1.0))

    @wp.func
    def cube_density(face: int, u: float, v: float):
        # d(omega) = ds dt / (1 + s^2 + t^2)^(3/2), ds dt = 4 du dv
        s = 2.0 * u - 1.0
        t = 2.0 * v - 1.0
        r2 = 1.0 + s * s + t * t
        return 4.0 / (r2 * wp.sqrt(r2))

    @wp.func
    def cube_to_ray_fast(face: int, u: float, v: float):
        """cube_to_dir as selects, before its normalisation: a positive multiple of the direction
        (face 2a + b has its major axis a with sign (-1)^b), for a `from_ray` mapping that depends
        on the direction only up to scale."""
        s = 2.0 * u - 1.0
        t = 2.0 * v - 1.0
        ma = wp.where(face % 2 == 0, 1.0, -1.0)
        a = face // 2
        x = wp.where(a == 0, ma, wp.where(a == 1, s, wp.where(face == 4, s, -s)))
        y = wp.where(a == 0, -t, wp.where(a == 1, ma, -t))
        z = wp.where(a == 0, -ma * s, wp.where(a == 1, ma * t, ma))
        return wp.vec3(x, y, z)

    @wp.func
    def cube_to_dir_fast(face: int, u: float, v: float):
        """cube_to_dir as selects: cube_to_ray_fast normalised."""
        return wp.normalize(cube_to_ray_fast(face, u, v))

    return Kernels(cube_to_dir, cube_from_dir, cube_density, one_inside, {"to_dir": cube_to_dir_fast, "to_ray": cube_to_ray_fast})


LAYOUT = register(
    Layout(
        "cube",
        kernels=kernels,
        faces=6,
        face_shape=lambda size: (size, size),
        texel_solid_angle=texel_solid_angle,
        description="cube map, six square faces",
        packings=PACKINGS,
        face_names=FACE_NAMES,
    )
)
