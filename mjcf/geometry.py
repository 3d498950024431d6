"""Collision and mass geometry of a skeleton: capsules along bones, or convex hulls.

A *bone* runs from a joint to one of its children (or to one of its end sites); its
geometry lives in the parent joint's body, in that body's frame (the joint's frame).

Radii:

- **with a skinned mesh**, each vertex belongs to the joint with its largest skin
  weight, and within that joint's body to the nearest of the body's bones. A bone's
  capsule radius is the ``percentile``-th (75th by default) percentile of its vertices'
  distances to the bone segment (kept within ``[0.004 s, 0.5 max(s, extent / 4)]``):
  robust to the few vertices a weight painter left far away. A bone that dominates no
  vertex gets no geometry (a glTF armature root's bone up to the hips is not flesh); one
  with fewer than :data:`MIN_MESH_VERTICES` falls back to the length rule. A body that
  dominates vertices but has no usable bone (a leaf joint, a joint coincident with its
  child) gets a sphere around those vertices.
- **without a mesh**, ``r = clip(0.15 L, min(0.025 s, 0.4 L), 0.08 s)`` for a bone of
  length ``L`` on a character of scale ``s``, but at least ``sqrt(Σ r²)`` of the bones
  it carries (Leonardo's rule: a trunk is as thick as the limbs it bears together, still
  at most ``0.08 s``; a joint coincident with its child passes the child's on). A bone
  that points down (steeper than 0.3) and whose capsule would reach below the lowest
  rest point of the limb beyond it when that limb stands on the floor (a fat shin above
  a flat foot) has its lower cap pulled up along the bone (at most half its length),
  then its radius reduced, so its bottom stays half the gap above that point. A leaf
  body without an end site gets a sphere with the radius of the bone that leads to it
  (so toe, beak and tail tips exist physically).

Bones shorter than ``1e-4 s`` (zero-length bones, coincident joints) get no geometry,
so nothing degenerate reaches MuJoCo.

Hulls (``geometry="hull"``): the convex hull of a bone's vertices in the body frame,
with at most ``max_faces`` faces (a hull of ``n`` points has at most ``2n − 4``
faces, so the hull is recomputed from ``max_faces / 2 + 2`` farthest-point samples of
its vertices when it has more). Bones with fewer than four vertices, or a flat hull,
keep their capsule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray

from act_phys.asset import SkinnedAsset
from act_phys.skeleton import Skeleton
from mjcf.inertia import capsule_volume, mesh_volume, sphere_volume

__all__ = [
    "MIN_BONE_LENGTH",
    "MIN_MESH_VERTICES",
    "Geometry",
    "Part",
    "cap_hull_faces",
    "fit_geometry",
    "length_radius",
    "segment_distance",
]

#: Largest radius of the length rule, relative to scale.
LENGTH_RADIUS_MAX = 0.08
#: Bones shorter than this fraction of the character's scale are zero-length.
MIN_BONE_LENGTH = 1e-4
#: A bone needs this many dominated vertices for a mesh-fitted radius.
MIN_MESH_VERTICES = 3
#: Radius bounds of a mesh-fitted capsule: at least this fraction of the scale, at
#: most this fraction of max(scale, extent / 4) (a snake is long and thin).
MESH_RADIUS_MIN = 0.004
MESH_RADIUS_MAX = 0.5


@dataclass(frozen=True, eq=False)
class Part:
    """One geom of the model, in the frame of the body of skeleton joint ``body``.

    ``kind`` is ``"bone"`` (to child joint ``target``), ``"site"`` (to end site
    ``target``) or ``"tip"`` (a sphere for a body without bones). ``start``/``end``
    (3,) m are the capsule's cap centres (equal for a sphere). ``hull`` is a convex
    mesh in the body frame when hull geometry was fitted. ``vertex_ids`` are the mesh
    vertices assigned to the part (empty without a mesh).
    """

    body: int
    kind: str
    target: str
    start: NDArray[np.float64]
    end: NDArray[np.float64]
    radius: float
    radius_source: str
    vertex_ids: NDArray[np.int64]
    hull: trimesh.Trimesh | None = None

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.end - self.start))

    @property
    def geom_type(self) -> str:
        """``"mesh"``, ``"capsule"`` or ``"sphere"``."""
        if self.hull is not None:
            return "mesh"
        return "sphere" if self.kind == "tip" else "capsule"

    @property
    def volume(self) -> float:
        """m³ of the geom as MuJoCo will see it."""
        if self.hull is not None:
            return mesh_volume(self.hull)
        if self.geom_type == "sphere":
            return sphere_volume(self.radius)
        return capsule_volume(self.radius, self.length)

    def sample_points(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Points (N, 3) in the body frame and their radii (N,): the geom is the union
        of balls around them (exactly for a capsule's lowest point, whose height is
        min over the segment of ``z − r``; hull vertices with radius 0)."""
        if self.hull is not None:
            v = np.asarray(self.hull.vertices, dtype=np.float64)
            return v, np.zeros(len(v))
        if self.geom_type == "sphere":
            return self.start[None], np.array([self.radius])
        t = np.linspace(0.0, 1.0, 5)[:, None]
        pts = self.start[None] * (1 - t) + self.end[None] * t
        return pts, np.full(len(pts), self.radius)


@dataclass(frozen=True, eq=False)
class Geometry:
    """The fitted parts of a skeleton, plus what was skipped and why.

    ``skipped`` lists ``(body, target, reason)`` for bones that got no geometry.
    ``radii_source`` is ``"mesh"``, ``"bone-length"`` or ``"mixed"``.
    """

    parts: tuple[Part, ...]
    skipped: tuple[tuple[int, str, str], ...]
    radii_source: str

    def of_body(self, j: int) -> tuple[Part, ...]:
        return tuple(p for p in self.parts if p.body == j)


def length_radius(length: float, scale: float) -> float:
    """Capsule radius of a bone of ``length`` m without a mesh (module docstring)."""
    lo = min(0.025 * scale, 0.4 * length)
    return float(np.clip(0.15 * length, lo, LENGTH_RADIUS_MAX * scale))


def segment_distance(
    points: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(N,) distance of points (N, 3) to the segment from ``a`` to ``b`` (3,)."""
    ab = b - a
    L2 = float(ab @ ab)
    if L2 <= 0.0:
        return np.linalg.norm(points - a, axis=1)
    t = np.clip((points - a) @ ab / L2, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def _farthest_points(points: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """``n`` points chosen greedily, each farthest from those chosen (deterministic:
    starts from the point farthest from the centroid)."""
    d = np.linalg.norm(points - points.mean(axis=0), axis=1)
    chosen = [int(np.argmax(d))]
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    for _ in range(n - 1):
        i = int(np.argmax(dist))
        chosen.append(i)
        dist = np.minimum(dist, np.linalg.norm(points - points[i], axis=1))
    return points[chosen]


def cap_hull_faces(hull: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh:
    """The hull itself, or the hull of ``max_faces // 2 + 2`` of its vertices (at most
    ``max_faces`` faces) when it has more faces."""
    if len(hull.faces) <= max_faces:
        return hull
    pts = _farthest_points(np.asarray(hull.vertices), max_faces // 2 + 2)
    return trimesh.convex.convex_hull(pts)


def _hull(points: NDArray[np.float64], max_faces: int, scale: float) -> trimesh.Trimesh | None:
    if len(points) < 4:
        return None
    # trimesh divides by the volume while orienting a flat hull; such hulls are refused.
    with np.errstate(invalid="ignore", divide="ignore"):
        try:
            h = trimesh.convex.convex_hull(points)
        except Exception:  # qhull raises on flat or degenerate point sets
            return None
        h = cap_hull_faces(h, max_faces)
        if len(h.faces) < 4 or mesh_volume(h) < 1e-9 * scale**3 or not h.is_volume:
            return None
    return h


def fit_geometry(
    skeleton: Skeleton,
    asset: SkinnedAsset | None = None,
    *,
    geometry: str = "capsule",
    percentile: float = 75.0,
    max_faces: int = 64,
) -> Geometry:
    """Parts (geoms) for every body of ``skeleton`` by the rules of the module docstring.

    Parameters
    ----------
    skeleton : Skeleton
    asset : SkinnedAsset, optional
        Its mesh is in the world frame at the bind pose, which is the skeleton's rest
        pose; its skin weights pick each vertex's joint.
    geometry : "capsule" or "hull"
    percentile : float
        Percentile of vertex–bone distances taken as radius.
    max_faces : int
        Hull face cap.
    """
    s = skeleton.scale
    min_len = MIN_BONE_LENGTH * s
    R, p = skeleton.rest_transforms()
    J = skeleton.num_joints
    # Candidate bones per body: (kind, target, end in body frame, incoming child index).
    bones: list[list[tuple[str, str, NDArray[np.float64]]]] = [[] for _ in range(J)]
    skipped: list[tuple[int, str, str]] = []
    for j in range(1, J):
        k = int(skeleton.parents[j])
        off = skeleton.offsets[j]
        if np.linalg.norm(off) < min_len:
            skipped.append((k, skeleton.names[j], "zero-length bone"))
        else:
            bones[k].append(("bone", skeleton.names[j], np.array(off)))
    for site in skeleton.end_sites:
        if np.linalg.norm(site.offset) < min_len:
            skipped.append((site.parent, site.name, "zero-length end-site bone"))
        else:
            bones[site.parent].append(("site", site.name, np.array(site.offset)))

    parts: list[Part] = []
    zero3 = np.zeros(3)
    empty = np.zeros(0, dtype=np.int64)
    sources: set[str] = set()

    if asset is None:
        incoming = np.zeros(J)
        for j in range(1, J):
            L = float(np.linalg.norm(skeleton.offsets[j]))
            incoming[j] = length_radius(L, s) if L >= min_len else 0.0
        # Bottom-up: each bone knows the cross-section of the limb it carries and how
        # low that limb reaches at rest.
        subtree_low = np.full(J, np.inf)
        area = np.zeros(J)  # Σ r² of the bones in each body (Leonardo's rule)
        by_body: list[list[Part]] = [[] for _ in range(J)]
        index = {n: i for i, n in enumerate(skeleton.names)}
        coincident: list[list[int]] = [[] for _ in range(J)]
        for j in range(1, J):
            if np.linalg.norm(skeleton.offsets[j]) < min_len:
                coincident[int(skeleton.parents[j])].append(j)
        pts = np.concatenate((p, skeleton.rest_end_site_positions))
        floor = float(pts[:, 2].min())
        for j in range(J - 1, -1, -1):
            # A child at the joint itself passes its limbs' cross-section through.
            area[j] = sum(area[c] for c in coincident[j])
            for kind, target, end in bones[j]:
                L = float(np.linalg.norm(end))
                r = length_radius(L, s)
                e = np.array(end)
                if kind == "bone":
                    c = index[target]
                    r = min(max(r, float(np.sqrt(area[c]))), LENGTH_RADIUS_MAX * s)
                    zs, ze = p[j, 2], float((R[j] @ end)[2] + p[j, 2])
                    gap = min(zs, ze) - subtree_low[c]
                    on_floor = subtree_low[c] <= floor + 0.05 * s
                    drop = (zs - ze) / L
                    if on_floor and drop > 0.3 and gap > 0 and r > 0.5 * gap:
                        # Keep a steep bone's bottom above the limb it carries (a fat
                        # shin must not poke through the floor below the foot): pull its
                        # lower cap up along the bone, then thin what is left.
                        need = r - 0.5 * gap
                        t = min(need / drop, 0.5 * L)
                        e = end * (1.0 - t / L)
                        need -= t * drop
                        if need > 0:
                            r = max(r - need, MESH_RADIUS_MIN * s)
                area[j] += r * r
                by_body[j].append(Part(j, kind, target, zero3, e, r, "bone-length", empty))
            if not bones[j] and not skeleton.children[j]:
                # A leaf without an end site: a sphere as big as the bone into it.
                k = j
                r = 0.0
                while r <= 0.0 and k > 0:
                    r = incoming[k]
                    k = int(skeleton.parents[k])
                r = r if r > 0 else 0.05 * s
                by_body[j].append(Part(j, "tip", "", zero3, zero3, r, "bone-length", empty))
            low = [
                min((R[j] @ q.start)[2], (R[j] @ q.end)[2]) + p[j, 2] - q.radius for q in by_body[j]
            ]
            subtree_low[j] = min(
                [*low, *(subtree_low[c] for c in skeleton.children[j])], default=np.inf
            )
        parts = [q for j in range(J) for q in by_body[j]]
        if parts:
            sources.add("bone-length")
        return Geometry(tuple(parts), tuple(skipped), _summary(sources))

    verts = np.asarray(asset.mesh.vertices, dtype=np.float64)
    dom = asset.dominant_joint()
    r_lo = MESH_RADIUS_MIN * s
    r_hi = MESH_RADIUS_MAX * max(s, 0.25 * skeleton.extent)
    # Assign each vertex to one bone of its dominant joint's body (nearest segment).
    for j in range(J):
        ids = np.flatnonzero(dom == j)
        local = (verts[ids] - p[j]) @ R[j]  # world → body frame: R^T (v − p)
        if bones[j]:
            if len(ids):
                dist = np.stack([segment_distance(local, zero3, e) for _, _, e in bones[j]])
                owner = np.argmin(dist, axis=0)
            else:
                owner = np.zeros(0, dtype=np.int64)
            for b, (kind, target, end) in enumerate(bones[j]):
                mine = ids[owner == b]
                if len(mine) == 0:
                    skipped.append((j, target, "bone dominates no mesh vertex"))
                    continue
                d = segment_distance(local[owner == b], zero3, end)
                if len(mine) >= MIN_MESH_VERTICES:
                    r = float(np.percentile(d, percentile))
                    r = float(np.clip(r, r_lo, r_hi))
                    src = "mesh"
                else:
                    r = length_radius(float(np.linalg.norm(end)), s)
                    src = "bone-length"
                hull = None
                if geometry == "hull":
                    hull = _hull(local[owner == b], max_faces, s)
                parts.append(Part(j, kind, target, zero3, end, r, src, mine, hull))
                sources.add(src)
        elif len(ids):
            c = local.mean(axis=0)
            d = np.linalg.norm(local - c, axis=1)
            if len(ids) >= MIN_MESH_VERTICES:
                r = float(np.clip(np.percentile(d, percentile), r_lo, r_hi))
            else:
                r = r_lo
            hull = _hull(local, max_faces, s) if geometry == "hull" else None
            parts.append(Part(j, "tip", "", c, c.copy(), r, "mesh", ids, hull))
            sources.add("mesh")
    return Geometry(tuple(parts), tuple(skipped), _summary(sources))


def _summary(sources: set[str]) -> str:
    if not sources:
        return "none"
    return next(iter(sources)) if len(sources) == 1 else "mixed"
