"""The scene model: what bake reads from a glTF scene, in bake's world frame.

Frame and units. glTF 2.0 is right-handed, +Y up, metres, and a camera looks down -Z. bake's
environment frame is the same one (bake.layouts.latlong: +Y is the pole, the lat-long centre looks
at -Z, u = 3/4 at +X), so a direction in the scene *is* a direction in the environment: no
rotation between them. All geometry here is in world space (node transforms applied, float64).

Stages that use it (the data flow, bake/scene/):
    gltf.py      glTF file (+ TOML sidecar) -> Scene
    unwrap.py    MeshInstance -> Chart UVs (xatlas in a child process, or the mesh's TEXCOORD_1)
    raster.py    UVs + geometry -> TexelSamples (position, frame, coverage) per lightmap texel
    rays.py      Scene triangles -> Tracer (embree closest-hit / occlusion in numpy batches)
and the products that consume them (bake/products/<name>/).
"""

from dataclasses import dataclass, field

import numpy as np

LIGHT_KINDS = ("directional", "point", "spot", "rect", "disk", "sphere", "tube")


@dataclass
class Material:
    """glTF metallic-roughness, plus the extensions bake plans from (defaults: the glTF spec's)."""

    name: str
    base_color: np.ndarray = field(default_factory=lambda: np.ones(3))  # linear RGB factor
    metallic: float = 1.0
    roughness: float = 1.0
    emissive: np.ndarray = field(default_factory=lambda: np.zeros(3))  # factor x KHR_materials_emissive_strength
    sheen_color: np.ndarray = field(default_factory=lambda: np.zeros(3))  # KHR_materials_sheen
    sheen_roughness: float = 0.0
    clearcoat: float = 0.0  # KHR_materials_clearcoat
    clearcoat_roughness: float = 0.0
    specular: float = 1.0  # KHR_materials_specular (specularFactor)
    double_sided: bool = False

    @property
    def has_sheen(self):
        return bool(np.any(self.sheen_color > 0))

    @property
    def is_emissive(self):
        return bool(np.any(self.emissive > 0))


@dataclass
class MeshInstance:
    """One primitive of one mesh under one node, in world space."""

    name: str  # "<node name>" or "<node name>/<primitive index>" when a mesh has several primitives
    node: int  # glTF node index
    mesh: int  # glTF mesh index
    primitive: int
    positions: np.ndarray  # (n, 3) float64, world space
    normals: np.ndarray  # (n, 3) float64, world space, unit (computed from faces when absent)
    indices: np.ndarray  # (m, 3) int64, counter-clockwise front faces
    material: int = -1  # index into Scene.materials (-1: the glTF default material)
    uv0: np.ndarray = None  # (n, 2) TEXCOORD_0 or None
    uv1: np.ndarray = None  # (n, 2) TEXCOORD_1 (a given lightmap UV) or None
    lightmapped: bool = False  # node flag (extras or sidecar): gets a lightmap
    static: bool = True  # node flag: part of the static geometry (casts into lightmaps, probes)
    casts_shadows: bool = True
    texel_density: float = None  # texels per metre (None: the config's default)
    degenerate: int = 0  # triangles of zero area (kept; later stages give them no texel, no hit)


@dataclass
class Light:
    """A punctual (KHR_lights_punctual) or area light (node extras / sidecar), world space.

    Photometric units as glTF states them: directional in lux (illuminance at normal incidence),
    point/spot in candela (intensity), area lights in nits (radiance, cd/m^2).

    Area-light geometry (the reader, bake.scene.gltf, places them so from the node; the
    integrator, bake.scene.lighting, samples them so):
      rect    centred at `position`, `width` along `tangent`, `height` along direction x tangent;
              one-sided, emitting along `direction` (the node's -Z)
      disk    centred at `position`, in the plane normal to `direction`; one-sided, along `direction`
      sphere  centred at `position`, emitting from its whole surface
      tube    a capsule: a cylinder of `radius` whose cap centres are `length` apart along
              `tangent` (the node's X), centred at `position`"""

    kind: str  # one of LIGHT_KINDS
    name: str
    color: np.ndarray  # linear RGB
    intensity: float
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    direction: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))  # the way the light travels
    range: float = None  # glTF range (None: infinite)
    inner_cone: float = 0.0  # spot, radians
    outer_cone: float = np.pi / 4.0
    width: float = 0.0  # rect: extent along `tangent`
    height: float = 0.0  # rect: extent along bitangent = direction x tangent
    tangent: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    radius: float = 0.0  # disk, sphere, tube
    length: float = 0.0  # tube, along `tangent`
    angular_radius: float = 0.0  # directional: the sun's disk (0: a delta light)
    casts_shadows: bool = True


@dataclass
class Scene:
    path: str
    meshes: list  # [MeshInstance]
    materials: list  # [Material]
    lights: list  # [Light]
    extras: dict = field(default_factory=dict)  # the scene's own extras / sidecar [scene] table

    def triangles(self, static_only=True, shadow_casters_only=True):
        """World-space (vertices (n, 3) float64, faces (m, 3) int64, owner (m,) int32 mesh index) of
        the meshes that block rays: the geometry a Tracer is built from."""
        verts, faces, owner, base = [], [], [], 0
        for i, m in enumerate(self.meshes):
            if (static_only and not m.static) or (shadow_casters_only and not m.casts_shadows):
                continue
            verts.append(m.positions)
            faces.append(m.indices + base)
            owner.append(np.full(len(m.indices), i, np.int32))
            base += len(m.positions)
        if not verts:
            return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int32)
        return np.concatenate(verts), np.concatenate(faces), np.concatenate(owner)

    def material(self, i):
        """Material `i` of a MeshInstance; -1 is glTF's default material (sec. 3.9.2: metallic 1,
        roughness 1, white), never the list's last entry."""
        return self.materials[i] if i >= 0 else Material("default")

    def bounds(self):
        """(lo, hi) world-space corners over every mesh; zeros for an empty scene."""
        if not self.meshes:
            return np.zeros(3), np.zeros(3)
        pts = np.concatenate([m.positions for m in self.meshes])
        return pts.min(axis=0), pts.max(axis=0)

    @property
    def lightmapped(self):
        return [m for m in self.meshes if m.lightmapped]


def lit_by(sc, env_light):
    """What lights a scene, as `bake plan` says it: the environment (when it lights the scene), each
    kind of punctual and area light by name (all shadowed), the emissive meshes."""
    lights = []
    if env_light:
        lights.append("the environment with visibility")
    by_kind = {}
    for light in sc.lights:
        by_kind.setdefault(light.kind, []).append(light.name)
    for kind, names in sorted(by_kind.items()):
        what = "sun" if kind == "directional" else f"{kind} light"
        lights.append(f"{what}{'s' if len(names) > 1 else ''} {', '.join(repr(n) for n in names)} (shadowed)")
    emissive = sorted({m.name for m in sc.meshes if sc.material(m.material).is_emissive})
    if emissive:
        lights.append(f"emissive meshes {', '.join(emissive[:4])}")
    return "; ".join(lights) if lights else "nothing (no environment and no light)"
