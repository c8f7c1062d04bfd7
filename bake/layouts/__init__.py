"""Environment-map layouts: one module per layout, and the registry derived from them.

Each `bake/layouts/<name>.py` holds everything about its layout: the warp mapping functions
(`kernels()`: to_dir, from_dir, density, inside and cheaper variants, built on first use so that
importing a layout never imports warp), the exact solid angle of every texel (float64), the face
shape and size rule for a given size, its file packings and face names (cube: crosses, strips,
six files; paraboloid: front and back). A module registers itself with `register(Layout(...))`;
the registry imports every module of this package (`disk.py` is the disk layouts' shared
integrals and warp helpers), so a new layout is one new module and every list of layouts,
packings and `--to` / `--from` choices is derived (`names()`, `packings()`, `face_names()`).
`bake.kernels.layouts` is the warp view of the same registry (FUNCS, FAST) for the kernels.
"""

import importlib
import pkgutil
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from bake.errors import BakeError


class Kernels(NamedTuple):
    """A layout's warp functions (contract: bake.kernels.layouts' docstring)."""

    to_dir: object  # (face, u, v) -> unit direction, continued past the edges across seams
    from_dir: object  # d -> vec3(face, u, v)
    density: object  # (face, u, v) -> d(omega) / (du dv)
    inside: object  # (face, u, v) -> 1 inside the mapped domain, 0 outside
    fast: dict  # cheaper variants: "to_dir", "from_dir", "density", "to_ray", "from_ray"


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
    kernels: Callable[[], Kernels] = None  # the warp functions, built on first call
    packings: tuple = ()  # file forms other than one image per face set (cube: crosses, strips)
    face_names: tuple = ()  # names of per-face files ({face} in a path); () for one-face layouts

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


def packings():
    """Every file packing of every layout (cube: hcross, vcross, hstrip, vstrip)."""
    _load()
    return tuple(p for n in sorted(_REGISTRY) for p in _REGISTRY[n].packings)


def forms():
    """What `--to` and `--from` accept: every layout, every packing, and `faces` (one file per
    face, `{face}` in the path)."""
    return (*names(), *packings(), "faces")


def face_names():
    """Every name a {face} in a path can stand for, over all layouts."""
    _load()
    return tuple(f for n in sorted(_REGISTRY) for f in _REGISTRY[n].face_names)


def _load():
    # Importing every module of this package registers its layout (idempotent once imported).
    if _loaded:
        return
    for info in pkgutil.iter_modules(__path__):
        if not info.name.startswith("_"):
            importlib.import_module(f"{__name__}.{info.name}")
    _loaded.append(True)


_loaded = []
