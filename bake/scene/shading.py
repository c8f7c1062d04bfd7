"""What the scene products feed the integrator (bake.scene.lighting) from a Scene and an EnvMap:
the environment's radiance, the surfaces' diffuse albedo, the emissive triangles, the ray-origin
push and the per-sub-sample budget. Shared by lightmaps, probe volumes and reflection probes, so
that a change here is a change of all three.

Ray origins. lighting.gather pushes each origin off its surface along the geometric normal by
OFFSET_SCALE max(|p|_inf, M), M = the largest |coordinate| of the ray scene (the lightmap build's
docstring, bake/products/lightmap/build.py, says why 2^-16 M).
"""

import math

import numpy as np

from bake.scene import lighting as Lt


def latlong_radiance(env):
    """(H, W, 3) float64 lat-long radiance of an EnvMap in bake's frame (the glTF world frame:
    bake.scene.model). Another layout is resampled to a lat-long of about as many texels."""
    if env.layout == "latlong":
        return env.data[0].astype(np.float64)
    from bake.resample import resample

    total = env.faces * env.height * env.width
    width = max(4, 2 * int(round(math.sqrt(2.0 * total) / 2.0)))  # W x W/2 texels = total, W even
    return resample(env, "latlong", width).data[0].astype(np.float64)


def environment(env):
    if env is None:
        return None
    return Lt.Environment(latlong_radiance(env), luma=env.luma(), where=env.meta.get("source", "environment"))


def diffuse_albedo(scene):
    """Per material index (-1: glTF's default material, last row) the Lambertian albedo of the
    metallic-roughness model, base_color (1 - metallic) (glTF 2.0 spec, appendix B)."""
    from bake.scene.model import Material

    mats = list(scene.materials) + [Material("default")]
    rho = np.array([np.clip(np.asarray(m.base_color, np.float64) * (1.0 - float(m.metallic)), 0.0, 1.0) for m in mats])
    return rho


def emissive_triangles(scene):
    """lighting.Emissive of the static meshes whose material emits (radiance = emissiveFactor x
    KHR_materials_emissive_strength, nits), or None."""
    V, L, two = [], [], []
    for m in scene.meshes:
        if not m.static or m.material < 0:
            continue
        mat = scene.materials[m.material]
        if not mat.is_emissive:
            continue
        V.append(np.asarray(m.positions, np.float64)[np.asarray(m.indices, np.int64)])
        L.append(np.broadcast_to(np.asarray(mat.emissive, np.float64), (len(m.indices), 3)))
        two.append(np.full(len(m.indices), bool(mat.double_sided)))
    if not V:
        return None
    return Lt.Emissive(np.concatenate(V), np.concatenate(L), np.concatenate(two), where=f"{scene.path}: emissive meshes")


def scene_offset(M):
    """The ray-origin push of the module docstring for a scene of largest |coordinate| M."""
    floor = max(float(M), np.finfo(np.float64).tiny)

    def offset(p, ng):
        p = np.asarray(p, np.float64)
        scale = Lt.OFFSET_SCALE * np.maximum(np.abs(p).max(axis=-1), floor)
        return p + np.asarray(ng, np.float64) * scale[..., None]

    return offset


def samples_for(S, n):
    """lighting.Samples of one sub-sample of a texel with n sub-samples: ceil(S / n) per strategy
    (>= 2, the least a standard error needs)."""
    k = max(2, -(-int(S) // int(n)))
    return Lt.Samples(surface=k, environment=k, area=k, sun=k, emissive=k, occlusion=k)
