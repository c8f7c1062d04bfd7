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

import numpy as np

from bake.errors import InputError
from bake.layouts import Layout, register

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


LAYOUT = register(
    Layout(
        "cube",
        faces=6,
        face_shape=lambda size: (size, size),
        texel_solid_angle=texel_solid_angle,
        description="cube map, six square faces",
    )
)
