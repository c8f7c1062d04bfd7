"""Environment-map layouts: shapes, exact texel solid angles, and the registry.

The direction mappings themselves are warp functions in `bake.kernels.layouts` (written once,
used by every kernel); this package holds what the Python side needs: how many faces, the face
shape for a given size, and the exact solid angle of every texel (float64), each in the module
of its layout. File packings of the cube (crosses, strips, six files) are in `cube.py`.
"""

from dataclasses import dataclass
from typing import Callable

import numpy as np

from bake.errors import BakeError


@dataclass(frozen=True)
class Layout:
    name: str
    faces: int
    # size -> (face height, face width); `size` is the face width (lat-long: the full width)
    face_shape: Callable[[int], tuple]
    # (h, w) -> (faces, h, w) float64 exact texel solid angles
    texel_solid_angle: Callable[[int, int], np.ndarray]
    # whether the domain is a disk inside the square (texels outside it hold no radiance)
    disk: bool = False
    description: str = ""
    even_size: bool = False  # the face width must be even (octahedral: folds on texel edges)

    def check_size(self, h, w, where="size"):
        if h < 1 or w < 1:
            raise BakeError(where, f"{self.name} size {w}x{h} is empty (expected at least 1x1)")
        if self.even_size and w % 2:
            raise BakeError(where, f"{self.name} maps need an even size, got {w}x{h} (expected an even size)")


_REGISTRY = {}


def register(layout: Layout):
    _REGISTRY[layout.name] = layout
    return layout


def get(name: str) -> Layout:
    _load()
    if name not in _REGISTRY:
        raise BakeError("layout", f"unknown layout {name!r} (expected one of {', '.join(names())})")
    return _REGISTRY[name]


def names():
    _load()
    return sorted(_REGISTRY)


def _load():
    # Importing the modules registers them (idempotent once they are in sys.modules).
    from bake.layouts import angular, cube, latlong, octahedral, paraboloid, sphere  # noqa: F401
