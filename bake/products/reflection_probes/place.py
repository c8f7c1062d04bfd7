"""Where reflection probes go, their parallax proxies and influence volumes, and the checks of a
probe's position (inside a wall, on a surface).

Positions, in this order (the first source that gives any wins):
  1. the product's `points` setting ([scene.reflection_probes] points = [[x, y, z], ...]);
  2. the scene's extras (glTF scene extras or the sidecar's [scene] table):
     reflection_probes = [{"name": ..., "position": [x, y, z]}, ...] (or bare [x, y, z] lists);
  3. nodes whose extras hold `reflection_probe` (true, or a table with an optional "name"): the
     node's world-space origin (its translation after the parent transforms), named after it;
  4. automatic, one per room: the scene bounds padded by one cell are cut into cubic cells (the
     longest side in `region_cells` cells); a cell is indoors when at least INTERIOR_HITS of the
     six axis rays from its centre meet geometry (so a room with a window or a roof opening is
     still a room, a cell beside or above a building is not); two neighbouring indoor cells are
     connected when the segment between their centres crosses no triangle (an embree occlusion
     ray); every connected set of at least MIN_REGION_CELLS indoor cells is an enclosed region --
     a room -- unless most rays from it hit back faces (the inside of a closed solid, such as a
     thick wall). Each room gets one probe at the centre of the region's bounding box when that point
     is free and in sight of the region's nearest cell, else at its free cell nearest that centre
     (ties: the lowest cell index). When no room exists (an open scene: a plane, a
     few objects), one probe goes to the centre of the scene bounds -- and the plan says so.

Checks of every position (BackFaceTest): the capture's own texel-centre rays are cast from it;
  inside geometry   more than INSIDE_SHARE of the rays that hit something hit a back face (the
                    probe sits inside a closed solid): an error for a configured probe, naming it;
                    a skipped cell for an automatic one;
  on a surface      a hit closer than ON_SURFACE_ULPS x the float32 push of bake.scene.rays
                    (offset_margin): the probe is moved off that surface to its front side by
                    bake.scene.rays.offset_origin (Waechter & Binder 2019), and the move is noted.

Proxy (parallax correction, the box or sphere a shader intersects the reflected ray with):
  box     the enclosing room's bounds: the nearest hit along each of +-X, +-Y, +-Z from the probe
          (exact for an axis-aligned room); along an axis with no hit, the scene bounds;
  sphere  centred at the probe, radius the mean of the six box half-extents seen from it.
Influence volume: the proxy box (or sphere), with a blend distance (`blend_distance` metres;
default BLEND_SHARE x the smallest box side) over which the probe's weight falls from 1 to 0
toward its boundary.
"""

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from bake.errors import InputError

MIN_REGION_CELLS = 8  # cells of the smallest enclosed region that counts as a room
INTERIOR_HITS = 5  # of the six axis rays from a cell centre that meet geometry: the cell is indoors
INSIDE_SHARE = 0.5  # back-face share of the hitting rays above which a point is inside geometry
ON_SURFACE_ULPS = 8.0  # x offset_margin: hits closer than this mean the probe lies on a surface
BLEND_SHARE = 0.1  # default blend distance: this fraction of the influence box's smallest side
AXES = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])


@dataclass
class Probe:
    name: str
    position: np.ndarray
    source: str  # "points", "scene extras", "node <name>", "region <k>", "scene bounds centre"
    notes: list = field(default_factory=list)
    proxy: dict = None
    influence: dict = None
    enclosed: bool = True  # every axis ray hit geometry (False: the box borrows the scene bounds)

    def describe(self):
        return {"name": self.name, "position": [float(x) for x in self.position], "source": self.source,
                "notes": list(self.notes), "proxy": self.proxy, "influence": self.influence, "enclosed": self.enclosed}


# --------------------------------------------------------------------------- configured positions
def _point(v, what, where):
    a = np.asarray(v, np.float64) if isinstance(v, (list, tuple)) else None
    if a is None or a.shape != (3,) or not np.isfinite(a).all():
        raise InputError(where, f"{what}: {v!r} (expected a position [x, y, z] of finite numbers)")
    return a


def configured(scene, points, node_probes):
    """[(name, position, source)] from the settings' points, the scene's extras, or probe nodes."""
    if points:
        return [(f"probe{k}", _point(p, f"points[{k}]", "reflection_probes.points"), "points")
                for k, p in enumerate(points)]
    extra = scene.extras.get("reflection_probes") if isinstance(scene.extras, dict) else None
    if extra:
        if not isinstance(extra, list):
            raise InputError(scene.path, f"extras.reflection_probes: {extra!r} (expected a list of "
                                         "{name, position} tables or [x, y, z] positions)")
        out = []
        for k, e in enumerate(extra):
            if isinstance(e, dict):
                name = str(e.get("name", f"probe{k}"))
                out.append((name, _point(e.get("position"), f"extras.reflection_probes[{k}].position", scene.path),
                            "scene extras"))
            else:
                out.append((f"probe{k}", _point(e, f"extras.reflection_probes[{k}]", scene.path), "scene extras"))
        return out
    return [(name, np.asarray(pos, np.float64), f"node {name}") for name, pos in node_probes]


def probe_nodes(path):
    """[(name, world position)] of the nodes whose extras hold `reflection_probe` (true or a table)."""
    from bake.scene import gltf

    doc = gltf.load_document(path)
    out = []
    with gltf.reporting(InputError, path):
        for i, world, _ in gltf.walk(doc):
            extras = doc.gltf.nodes[i].extras
            flag = extras.get("reflection_probe") if isinstance(extras, dict) else None
            if flag is None or flag is False:
                continue
            if not (flag is True or isinstance(flag, dict)):
                raise InputError(path, f"nodes[{i}].extras.reflection_probe: {flag!r} (expected true or a table)")
            name = (flag.get("name") if isinstance(flag, dict) else None) or gltf.node_name(doc, i)
            out.append((str(name), np.asarray(world, np.float64)[:3, 3].copy()))
    return out


# --------------------------------------------------------------------------- checks
@dataclass
class BackFaceTest:
    hits: int
    back: int
    nearest: float  # distance of the nearest hit (inf: none)
    nearest_ng: np.ndarray  # its unit geometric normal

    @property
    def share(self):
        return self.back / self.hits if self.hits else 0.0

    @property
    def inside(self):
        return self.hits > 0 and self.share > INSIDE_SHARE


def back_face_test(tracer, p, dirs):
    hits = tracer.intersect(np.broadcast_to(p, dirs.shape), dirs)
    prim = np.asarray(hits.prim)
    hit = prim >= 0
    t = np.where(hit, np.asarray(hits.t, np.float64), np.inf)
    k = int(np.argmin(t)) if len(t) else 0
    return BackFaceTest(int(hit.sum()), int((hit & ~np.asarray(hits.front, bool)).sum()),
                        float(t[k]) if len(t) else np.inf, np.asarray(hits.ng, np.float64)[k] if len(t) else np.zeros(3))


def settle(tracer, name, p, dirs, where, configured_probe=True):
    """-> (position, notes) after the inside / on-surface checks (module docstring); raises for a
    configured probe inside geometry; returns None for an automatic one."""
    from bake.scene.rays import offset_margin, offset_origin

    notes = []
    test = back_face_test(tracer, p, dirs)
    margin = ON_SURFACE_ULPS * float(offset_margin(p))
    if test.nearest <= margin:
        # one push: rays leaving the pushed point clear the surface (the guarantee of the offset),
        # rays toward it meet it at its own point, which is what a probe on the surface sees
        ng = test.nearest_ng
        q = offset_origin(p, ng)
        notes.append(f"on a surface: moved {float(np.linalg.norm(q - p)):.2g} m off it along its normal "
                     f"{[round(float(c), 4) for c in ng]}")
        p = q
        test = back_face_test(tracer, p, dirs)
    if test.inside:
        if not configured_probe:
            return None
        raise InputError(where, f"reflection probe {name!r} at {[round(float(c), 6) for c in p]} is inside geometry: "
                                f"{test.back} of its {test.hits} hitting rays ({100 * test.share:.0f} %) meet back "
                                f"faces (expected a point in free space, above {100 * INSIDE_SHARE:.0f} % is inside)")
    return p, notes


# --------------------------------------------------------------------------- automatic placement
def regions(tracer, lo, hi, cells):
    """Enclosed regions of the scene (module docstring, rule 4) -> ([cell index arrays], cell
    centres (nx, ny, nz, 3), cell size). Cells are numbered x-major: (i, j, k) -> (i ny + j) nz + k."""
    lo = np.asarray(lo, np.float64)
    hi = np.asarray(hi, np.float64)
    extent = float(np.max(hi - lo))
    if not extent > 0:
        return [], None, 0.0
    h = extent / cells
    n = np.maximum(np.ceil((hi - lo) / h).astype(int), 1) + 2  # one padding cell each side
    origin = 0.5 * (lo + hi) - 0.5 * n * h
    ii, jj, kk = np.meshgrid(np.arange(n[0]), np.arange(n[1]), np.arange(n[2]), indexing="ij")
    centres = origin + (np.stack([ii, jj, kk], -1) + 0.5) * h
    flat = centres.reshape(-1, 3)
    index = np.arange(flat.shape[0]).reshape(tuple(n))
    open_edges = []
    for axis in range(3):
        a = np.take(index, np.arange(n[axis] - 1), axis=axis).reshape(-1)
        b = np.take(index, np.arange(1, n[axis]), axis=axis).reshape(-1)
        d = np.zeros((len(a), 3))
        d[:, axis] = 1.0
        occ = np.asarray(tracer.occluded(flat[a], d, np.zeros(len(a)), np.full(len(a), h)), bool)
        open_edges.append((a[~occ], b[~occ]))
    # interior cells: at least INTERIOR_HITS of the six axis rays from the centre meet geometry
    hit_count = np.zeros(flat.shape[0], np.int64)
    for d in AXES:
        hit_count += np.asarray(tracer.occluded(flat, np.broadcast_to(d, flat.shape), np.zeros(len(flat)),
                                                np.full(len(flat), np.inf)), bool)
    interior = hit_count >= INTERIOR_HITS
    a = np.concatenate([e[0] for e in open_edges])
    b = np.concatenate([e[1] for e in open_edges])
    keep = interior[a] & interior[b]
    a, b = a[keep], b[keep]
    order = np.argsort(np.concatenate([a, b]), kind="stable")
    src = np.concatenate([a, b])[order]
    dst = np.concatenate([b, a])[order]
    start = np.searchsorted(src, np.arange(flat.shape[0] + 1))
    label = np.full(flat.shape[0], -1, np.int64)
    comps = []
    for seed in np.flatnonzero(interior):
        if label[seed] >= 0:
            continue
        queue = deque([seed])
        label[seed] = len(comps)
        members = []
        while queue:
            c = queue.popleft()
            members.append(c)
            for e in dst[start[c]:start[c + 1]]:
                if label[e] < 0:
                    label[e] = len(comps)
                    queue.append(e)
        comps.append(np.array(sorted(members), np.int64))
    rooms = [c for c in comps if len(c) >= MIN_REGION_CELLS]
    return rooms, centres, h


def room_position(cells, centres, tracer, dirs):
    """The free cell of a region nearest its bounding-box centre (not inside geometry), or None."""
    flat = centres.reshape(-1, 3)
    pts = flat[cells]
    mid = 0.5 * (pts.min(0) + pts.max(0))
    order = np.lexsort((cells, ((pts - mid) ** 2).sum(1)))
    # the box centre itself when it is free and in sight of the region's nearest cell
    d = mid - pts[order[0]]
    dist = float(np.sqrt(d @ d))
    seen = dist == 0 or not bool(tracer.occluded(pts[order[0]][None], (d / dist)[None], np.zeros(1), np.full(1, dist))[0])
    if seen and not back_face_test(tracer, mid, dirs).inside:
        return mid
    for j in order[:8]:  # the nearest few; a region whose middle cells are all inside is a solid
        if not back_face_test(tracer, pts[j], dirs).inside:
            return pts[j]
    return None


# --------------------------------------------------------------------------- proxies
def proxy_box(tracer, p, lo, hi):
    """(box min, box max, enclosed): the nearest hit along +-X, +-Y, +-Z, else the scene bounds."""
    hits = tracer.intersect(np.broadcast_to(p, AXES.shape), AXES)
    t = np.asarray(hits.t, np.float64)
    hit = np.asarray(hits.prim) >= 0
    bmin, bmax = np.array(lo, np.float64).copy(), np.array(hi, np.float64).copy()
    for axis in range(3):
        for sign, k in ((1, 2 * axis), (-1, 2 * axis + 1)):
            if hit[k]:
                v = p[axis] + sign * t[k]
            else:
                v = max(hi[axis], p[axis]) if sign > 0 else min(lo[axis], p[axis])
            if sign > 0:
                bmax[axis] = v
            else:
                bmin[axis] = v
    return bmin, bmax, bool(hit.all())


def volumes(p, bmin, bmax, shape, blend):
    """(proxy, influence) dicts of the JSON (module docstring)."""
    side = float(np.min(bmax - bmin))
    d = float(blend) if blend is not None else BLEND_SHARE * side
    d = min(d, 0.5 * side) if side > 0 else 0.0
    if shape == "sphere":
        r = float(np.mean(np.concatenate([bmax - p, p - bmin])))
        proxy = {"shape": "sphere", "center": [float(x) for x in p], "radius": r}
        influence = {"shape": "sphere", "center": [float(x) for x in p], "radius": r, "blend_distance": min(d, r)}
    else:
        proxy = {"shape": "box", "min": [float(x) for x in bmin], "max": [float(x) for x in bmax]}
        influence = {"shape": "box", "min": [float(x) for x in bmin], "max": [float(x) for x in bmax], "blend_distance": d}
    return proxy, influence


def place(scene, tracer, *, points=None, node_probes=(), region_cells=24, proxy="box", blend_distance=None,
          check_dirs=None):
    """[Probe] of the scene (module docstring), checked and with their proxies."""
    lo, hi = scene.bounds()
    where = scene.path
    given = configured(scene, points, node_probes)
    probes = []
    if given:
        for name, pos, source in given:
            p, notes = settle(tracer, name, pos, check_dirs, where)
            probes.append(Probe(name, p, source, notes))
    else:
        rooms, centres, _ = regions(tracer, lo, hi, region_cells) if len(scene.meshes) else ([], None, 0.0)
        for k, cells in enumerate(rooms):
            p = room_position(cells, centres, tracer, check_dirs)
            if p is None:
                continue  # the inside of a closed solid
            settled = settle(tracer, f"room{len(probes)}", p, check_dirs, where, configured_probe=False)
            if settled is not None:
                probes.append(Probe(f"room{len(probes)}", settled[0], f"region {k} ({len(cells)} cells)", settled[1]))
        if not probes:
            p = 0.5 * (np.asarray(lo, np.float64) + np.asarray(hi, np.float64))
            settled = settle(tracer, "centre", p, check_dirs, where)
            probes.append(Probe("centre", settled[0], "scene bounds centre",
                                ["the scene has no enclosed volume: one probe at the centre of its bounds"] + settled[1]))
    for pr in probes:
        bmin, bmax, enclosed = proxy_box(tracer, pr.position, lo, hi)
        pr.enclosed = enclosed
        if not enclosed:
            pr.notes.append("not enclosed: the proxy box takes the scene bounds along the axes with no hit")
        pr.proxy, pr.influence = volumes(pr.position, bmin, bmax, proxy, blend_distance)
    return probes
