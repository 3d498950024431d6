"""Collision and mass geometry of a skeleton: capsules along bones, or convex hulls.

A *bone* runs from a joint to one of its children (or to one of its end sites); its
geometry lives in the parent joint's body, in that body's frame (the joint's frame).

Capsules with a skinned mesh (:func:`fit_geometry`):

- each vertex belongs to the joint with its largest skin weight, and within that
  joint's body to the nearest of the body's bones. A bone that dominates no vertex gets
  no geometry (a glTF armature root's bone up to the hips is not flesh).
- A bone with at least :data:`MIN_FIT_VERTICES` vertices gets the capsule of those
  vertices (:func:`fit_capsule`), not one centred on the bone: skin sits off the bone
  (a spider's abdomen hangs above its tail bones, a belly below the spine), and a
  capsule around the bone that reaches the far side of the skin pokes as far out of
  the near side. The axis is the bone's direction or the vertices' principal axis,
  whichever gives the smaller capsule; it passes where the vertices' inward normals
  meet in the cross-section (the centre of curvature of the skin patch the bone
  dominates — a belly patch's centre lies inside the torso, its centroid on the skin),
  falling back to the vertices' centroid where the normals are parallel. The radius is
  the ``percentile``-th (90th by default) percentile of the vertices' distances to that
  line (within ``[0.004 s, 0.5 max(s, extent / 4)]``): robust to the few vertices a
  weight painter left far away. The cap centres sit just far enough out to hold every
  vertex the radius holds, so a cap reaches beyond the vertices' axial extent by at most
  the radius; a vertex cloud shorter than it is thick gets a ball. Geoms live in the
  parent body's frame anyway, so the offset from the bone costs nothing.
- a bone with :data:`MIN_MESH_VERTICES` to :data:`MIN_FIT_VERTICES` − 1 vertices keeps
  a capsule on the bone segment with the percentile radius of its vertices' distances
  to the segment; one with fewer falls back to the length rule.
- a body that dominates vertices but has no usable bone (a leaf joint, a joint
  coincident with its child) gets the capsule (or ball) of those vertices.
- ``Part.axis`` says which axis each capsule has, ``Part.radius_source`` whether its
  radius came from the mesh (``"mesh"``) or the length rule (``"bone-length"``), with
  ``", skin floor"`` appended when the skin-floor rule thinned it.

The skin floor (:func:`fit_to_skin`, with reference motions): a geom must not reach
below the skin it stands for (its body's dominated vertices and any other vertex it
covers at rest, skinned along the motion) by more than a tolerance, in any frame of
the rest pose or the reference motions in which it comes near the floor. Round
capsules bulge out of flat soles and oval bellies; where that bulge meets the floor the
checks would score ground penetration the animation does not have. Offending capsules
are moved and thinned as little as a linear program allows.

Capsules without a mesh: ``r = clip(0.15 L, min(0.025 s, 0.4 L), 0.08 s)`` for a bone of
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

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh
from numpy.typing import NDArray

from act_phys.asset import SkinnedAsset
from act_phys.motion import Motion
from act_phys.skeleton import Skeleton
from mjcf.inertia import capsule_volume, mesh_volume, sphere_volume

__all__ = [
    "MIN_BONE_LENGTH",
    "MIN_FIT_VERTICES",
    "MIN_MESH_VERTICES",
    "RADIUS_COST",
    "SKIN_FLOOR_FRAMES",
    "CapsuleFit",
    "Geometry",
    "Part",
    "SkinFloorFix",
    "cap_hull_faces",
    "fit_capsule",
    "fit_geometry",
    "fit_to_skin",
    "length_radius",
    "segment_distance",
    "vertex_normals",
]

#: Largest radius of the length rule, relative to scale.
LENGTH_RADIUS_MAX = 0.08
#: Bones shorter than this fraction of the character's scale are zero-length.
MIN_BONE_LENGTH = 1e-4
#: A bone needs this many dominated vertices for a mesh-fitted radius.
MIN_MESH_VERTICES = 3
#: ... and this many for a capsule fitted to its vertices (axis, centre line, caps).
MIN_FIT_VERTICES = 6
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
    vertices assigned to the part (empty without a mesh). ``axis`` says where the
    capsule's axis comes from: ``"bone segment"`` (joint to child, the length rule and
    bones with few vertices), ``"bone axis"`` or ``"principal axis"`` (a line through
    the vertices' centroid, :func:`fit_capsule`), ``"centroid"`` (a sphere).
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
    axis: str = "bone segment"

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.end - self.start))

    @property
    def geom_type(self) -> str:
        """``"mesh"``, ``"capsule"`` or ``"sphere"``."""
        if self.hull is not None:
            return "mesh"
        # A capsule fitted to a short vertex cloud may collapse to a ball.
        return "sphere" if np.array_equal(self.start, self.end) else "capsule"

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


@dataclass(frozen=True)
class CapsuleFit:
    """A capsule fitted to points: cap centres ``start``/``end`` (3,), ``radius``, the
    ``axis`` it was fitted along (``"bone axis"`` or ``"principal axis"``) and its
    ``volume`` (m³)."""

    start: NDArray[np.float64]
    end: NDArray[np.float64]
    radius: float
    axis: str
    volume: float


def _capsule_along(
    points: NDArray[np.float64],
    centre: NDArray[np.float64],
    u: NDArray[np.float64],
    percentile: float,
    r_lo: float,
    r_hi: float,
    name: str,
) -> CapsuleFit:
    """The capsule of ``points`` on the line through ``centre`` along unit ``u``."""
    rel = points - centre
    t = rel @ u
    radial = np.linalg.norm(rel - t[:, None] * u, axis=1)
    r = float(np.clip(np.percentile(radial, percentile), r_lo, r_hi))
    lo, hi = float(t.min()), float(t.max())
    inside = radial <= r
    if inside.any():
        # A cap centred at c covers a point (t, ρ) with ρ <= r when |t − c| <= √(r² − ρ²):
        # the caps reach just far enough to hold the points the radius holds, so they
        # overshoot the vertices' axial extent by at most the radius (a ring of
        # vertices at the end needs a full cap beyond it; a tapering tip needs none).
        h = np.sqrt(np.maximum(r * r - radial[inside] ** 2, 0.0))
        lo = float((t[inside] + h).min()) - r
        hi = float((t[inside] - h).max()) + r
    if hi - lo > 2.0 * r * (1.0 + 1e-6):
        a, b = centre + (lo + r) * u, centre + (hi - r) * u
    else:  # shorter than it is thick: a ball in the middle
        a = centre + 0.5 * (lo + hi) * u
        b = a.copy()
    return CapsuleFit(a, b, r, name, capsule_volume(r, float(np.linalg.norm(b - a))))


#: Weight (relative to the normals' total) that pulls the centre of curvature towards
#: the vertices' centroid where the normals are parallel (a flat patch). 0.02, 0.1
#: and 0.3 measured alike on the bundled assets; 0.02 biases a curved patch least.
CENTRE_PULL = 0.02


def _curvature_centre(
    points: NDArray[np.float64],
    normals: NDArray[np.float64],
    centre: NDArray[np.float64],
    u: NDArray[np.float64],
    pull: float = CENTRE_PULL,
) -> NDArray[np.float64]:
    """Where the vertices' inward normals meet, in the cross-section plane through
    ``centre`` perpendicular to unit ``u``: least squares over the normal lines,
    pulled towards ``centre`` (weight ``pull``) where they are parallel. ``centre``
    itself when the point is not behind the surface."""
    e1 = np.cross(u, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.1:
        e1 = np.cross(u, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(u, e1)
    E = np.stack((e1, e2), axis=1)  # (3, 2)
    y = (points - centre) @ E
    m = normals @ E
    w = np.einsum("ij,ij->i", m, m)
    keep = w > 1e-6
    if keep.sum() < 3:
        return centre
    y, m, w = y[keep], m[keep] / np.sqrt(w[keep])[:, None], w[keep]
    P = np.eye(2)[None] - m[:, :, None] * m[:, None, :]  # (N, 2, 2) across each normal
    A = np.einsum("i,ijk->jk", w, P) + pull * w.sum() * np.eye(2)
    rhs = np.einsum("i,ijk,ik->j", w, P, y)
    c = np.linalg.solve(A, rhs)
    # Behind the surface: the vertices' outward normals point away from it.
    if np.mean(np.einsum("ij,ij->i", m, y - c) > 0) < 0.75:
        return centre
    return centre + E @ c


def fit_capsule(
    points: NDArray[np.float64],
    bone: NDArray[np.float64] | None,
    percentile: float,
    r_lo: float,
    r_hi: float,
    normals: NDArray[np.float64] | None = None,
) -> CapsuleFit:
    """The capsule of a bone's vertices (module docstring, *Radii*).

    Parameters
    ----------
    points : (N, 3) vertices in the body frame, m
    bone : (3,) the bone's end in the body frame (it starts at the origin), or None
    percentile : percentile of the vertices' distances to the axis taken as radius
    r_lo, r_hi : radius bounds, m

    The axis is the bone's direction or the vertices' principal axis, whichever gives
    the smaller capsule; it passes through the vertices' centroid.
    """
    pts = np.asarray(points, dtype=np.float64)
    c = pts.mean(axis=0)
    cands = []
    if bone is not None and np.linalg.norm(bone) > 0:
        cands.append(("bone axis", np.asarray(bone) / np.linalg.norm(bone)))
    if len(pts) >= 2:
        w, v = np.linalg.eigh(np.cov((pts - c).T))
        if w[-1] > 0:
            cands.append(("principal axis", v[:, -1]))
    if not cands:
        return CapsuleFit(c, c.copy(), r_lo, "centroid", sphere_volume(r_lo))
    fits = []
    for name, u in cands:
        cu = c if normals is None else _curvature_centre(pts, normals, c, u)
        fits.append(_capsule_along(pts, cu, u, percentile, r_lo, r_hi, name))
    return min(fits, key=lambda f: f.volume)


def vertex_normals(mesh: trimesh.Trimesh) -> NDArray[np.float64]:
    """(V, 3) outward unit normals of the mesh's vertices, area-weighted over the faces
    around each *position*: vertices split along UV seams (same position, several
    indices) share one normal, so seams do not bend it. Zero where undefined."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    scale = max(float(np.ptp(v, axis=0).max()), 1e-12)
    _, group = np.unique(np.round(v / (1e-6 * scale)), axis=0, return_inverse=True)
    group = group.reshape(-1)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # 2 × area × normal
    acc = np.zeros((int(group.max()) + 1, 3))
    for k in range(3):
        np.add.at(acc, group[f[:, k]], fn)
    n = acc[group]
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)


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
    normals = vertex_normals(asset.mesh)
    dom = asset.dominant_joint()
    r_lo = MESH_RADIUS_MIN * s
    r_hi = MESH_RADIUS_MAX * max(s, 0.25 * skeleton.extent)
    # Assign each vertex to one bone of its dominant joint's body (nearest segment).
    for j in range(J):
        ids = np.flatnonzero(dom == j)
        local = (verts[ids] - p[j]) @ R[j]  # world → body frame: R^T (v − p)
        n_local = normals[ids] @ R[j]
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
                pts = local[owner == b]
                if len(mine) >= MIN_FIT_VERTICES:
                    fit = fit_capsule(pts, end, percentile, r_lo, r_hi, n_local[owner == b])
                    a, e, r, src = fit.start, fit.end, fit.radius, "mesh"
                    axis = fit.axis
                elif len(mine) >= MIN_MESH_VERTICES:
                    d = segment_distance(pts, zero3, end)
                    r = float(np.clip(np.percentile(d, percentile), r_lo, r_hi))
                    a, e, src, axis = zero3, end, "mesh", "bone segment"
                else:
                    r = length_radius(float(np.linalg.norm(end)), s)
                    a, e, src, axis = zero3, end, "bone-length", "bone segment"
                hull = None
                if geometry == "hull":
                    hull = _hull(pts, max_faces, s)
                parts.append(Part(j, kind, target, a, e, r, src, mine, hull, axis))
                sources.add(src)
        elif len(ids):
            if len(ids) >= MIN_FIT_VERTICES:
                fit = fit_capsule(local, None, percentile, r_lo, r_hi, n_local)
                a, e, r, axis = fit.start, fit.end, fit.radius, fit.axis
            else:
                a = local.mean(axis=0)
                e, axis = a.copy(), "centroid"
                d = np.linalg.norm(local - a, axis=1)
                r = float(np.clip(np.percentile(d, percentile), r_lo, r_hi))
                if len(ids) < MIN_MESH_VERTICES:
                    r = r_lo
            hull = _hull(local, max_faces, s) if geometry == "hull" else None
            parts.append(Part(j, "tip", "", a, e, r, "mesh", ids, hull, axis))
            sources.add("mesh")
    return Geometry(tuple(parts), tuple(skipped), _summary(sources))


def _summary(sources: set[str]) -> str:
    if not sources:
        return "none"
    return next(iter(sources)) if len(sources) == 1 else "mixed"


# ---------------------------------------------------------------------- skin floor


#: Frames of each reference motion the skin-floor rule looks at (evenly sampled).
SKIN_FLOOR_FRAMES = 240
#: Cost of cutting a capsule's radius by 1 m, against moving a cap centre by 1 m (L1).
#: Moving keeps the rest of the skin covered; cutting keeps the geom inside the skin.
#: Measured on the bundled assets: 2 loses a fifth more vertex coverage, 6 gains little.
RADIUS_COST = 3.0


@dataclass(frozen=True)
class SkinFloorFix:
    """What :func:`fit_to_skin` changed on one part of skeleton joint ``body``'s body
    (bone to ``target``): the radius before and after (m), how far a cap centre moved
    (m, body frame), the deepest violation before (m: how far the geom reached below
    its skin, beyond the tolerance) and where (``motion`` name, ``frame`` index)."""

    body: int
    target: str
    radius_before: float
    radius_after: float
    moved: float
    violation: float
    motion: str
    frame: int

    def to_dict(self, names: tuple[str, ...] | list[str]) -> dict[str, object]:
        return {
            "body": names[self.body],
            "target": self.target,
            "radius_before_m": self.radius_before,
            "radius_after_m": self.radius_after,
            "moved_m": self.moved,
            "violation_m": self.violation,
            "motion": self.motion,
            "frame": self.frame,
        }


def _skin_heights(
    R: NDArray[np.float64], p: NDArray[np.float64], asset: SkinnedAsset
) -> NDArray[np.float64]:
    """(T, V) world z of the skinned vertices for joint rotations ``R`` (T, J, 3, 3)
    and positions ``p`` (T, J, 3): :func:`act_phys.asset.skin_points`' blend, only
    its z row (a third of the work, which is most of this rule's cost)."""
    ib = asset.inverse_bind
    # Row z of M_tj @ inverse_bind_j, with M = [[R, p], [0, 1]].
    S = np.einsum("tja,jab->tjb", R[:, :, 2, :], ib[:, :3, :])
    S += p[:, :, 2, None] * ib[None, :, 3, :]
    v = np.asarray(asset.mesh.vertices, dtype=np.float64)
    vh = np.concatenate((v, np.ones((len(v), 1))), axis=1)
    joints = asset.skin_joints
    idx = np.where(joints < 0, 0, joints)
    w = np.where(joints < 0, 0.0, asset.skin_weights)
    z = np.zeros((len(R), len(v)))
    for k in range(idx.shape[1]):
        z += w[None, :, k] * np.einsum("tvb,vb->tv", S[:, idx[:, k]], vh)
    return z


def _lowest_skin_frames(
    skeleton: Skeleton, asset: SkinnedAsset, motions: Sequence[Motion]
) -> list[tuple[str, NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray]]:
    """Per reference (the rest pose first, then each motion, frames subsampled): name,
    frame indices, body rotations (T, J, 3, 3), positions (T, J, 3) as the model
    carries them (translations folded), and skinned vertex heights (T, V)."""
    out = []
    refs = [Motion.rest(skeleton, 1), *motions]
    for m in refs:
        if m.num_frames == 0:
            continue
        step = max(1, int(np.ceil(m.num_frames / SKIN_FLOOR_FRAMES)))
        idx = np.arange(0, m.num_frames, step)
        mm = m.slice(0, None, step) if step > 1 else m
        R, p = mm.fk()  # the skin follows the motion as animated ...
        z = _skin_heights(R, p, asset)
        if mm.translations is not None:  # ... the bodies as the model carries them
            R, p = mm.fold_translations().fk()
        out.append((m.name or "rest", idx, R, p, z))
    return out


def _lift_lp(
    a0: NDArray[np.float64],
    b0: NDArray[np.float64],
    r0: float,
    w: NDArray[np.float64],
    c: NDArray[np.float64],
    r_min: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float] | None:
    """The nearest capsule (L1 move of both cap centres plus :data:`RADIUS_COST` ×
    the radius cut) whose lowest point stays above the bounds: ``w_t · x − r >= c_t``
    for both cap centres ``x`` in every frame ``t`` (``w_t`` the world z axis in the
    body frame, ``c_t`` the allowed lowest height relative to the body origin's). A ball
    stays a ball; the radius never grows. None when the linear program fails."""
    from scipy.optimize import linprog

    T = len(w)
    # x = [a(3), b(3), r, sa(3), sb(3)]; minimise Σ sa + Σ sb − 2 r
    cost = np.r_[np.zeros(6), -RADIUS_COST, np.ones(6)]
    rows, rhs = [], []
    for k in range(2):
        A = np.zeros((T, 13))
        A[:, 3 * k : 3 * k + 3] = -w
        A[:, 6] = 1.0
        rows.append(A)
        rhs.append(-c)
    for k, x0 in enumerate((a0, b0)):
        for sgn in (1.0, -1.0):
            A = np.zeros((3, 13))
            A[:, 3 * k : 3 * k + 3] = sgn * np.eye(3)
            A[:, 7 + 3 * k : 10 + 3 * k] = -np.eye(3)
            rows.append(A)
            rhs.append(sgn * x0)
    A_eq = b_eq = None
    if np.array_equal(a0, b0):
        A_eq = np.zeros((3, 13))
        A_eq[:, 0:3], A_eq[:, 3:6] = np.eye(3), -np.eye(3)
        b_eq = np.zeros(3)
    bounds = [(None, None)] * 6 + [(min(r_min, r0), r0)] + [(0, None)] * 6
    res = linprog(
        cost,
        A_ub=np.concatenate(rows),
        b_ub=np.concatenate(rhs),
        A_eq=A_eq,
        b_eq=b_eq,
        bounds=bounds,
        method="highs",
    )
    if res.status != 0:
        return None
    x = res.x
    return x[0:3].copy(), x[3:6].copy(), float(x[6])


def fit_to_skin(
    geometry: Geometry,
    skeleton: Skeleton,
    asset: SkinnedAsset,
    motions: Sequence[Motion] = (),
    *,
    tolerance: float,
    near: float,
) -> tuple[Geometry, list[SkinFloorFix]]:
    """Keep every geom above the skin it stands for: the *skin-floor* rule.

    The skin a geom stands for is the vertices its body dominates plus every other
    vertex within ``near`` of it at rest (a belly capsule that fills the torso answers to
    the flanks it covers). In the rest pose and in every reference motion
    (:data:`SKIN_FLOOR_FRAMES` frames of each, evenly sampled), in the frames where the
    geom's lowest point comes within ``near`` of the floor (z = 0, or the whole skin's
    lowest point when all of it is higher), the geom must not reach lower than the
    lowest of those vertices, skinned with the asset's weights, by more than
    ``tolerance``. Capsules fitted to a blob of vertices poke out of it (a round
    cross-section under a flat sole, an oval belly lying on its side), and the checks
    would score that as ground penetration the animation does not have; up in the air
    the same bulge touches nothing, so those frames do not count (a wing's capsule may
    be rounder than its feathers in flight).

    A part that breaks the rule is replaced by the nearest capsule that keeps it in the
    offending frames (:func:`_lift_lp`: move the cap centres, cut the radius; re-checked
    until no frame offends, at most four rounds); a ball stays a ball, a capsule that
    shrinks to no length becomes one. Hull parts are left alone (they lie inside the
    vertices). Every body takes part, contact bodies or not: a foot, a belly or a head
    resting on the floor all score penetration.

    Parameters
    ----------
    geometry : the fitted parts (:func:`fit_geometry` with the same asset)
    skeleton, asset : the character
    motions : reference motions on ``skeleton`` (as animated, translations unfolded)
    tolerance : m
    near : m

    Returns
    -------
    (Geometry, list of SkinFloorFix)
        The new geometry and one fix per changed part.
    """
    refs = _lowest_skin_frames(skeleton, asset, motions)
    r_min = MESH_RADIUS_MIN * skeleton.scale
    parts = list(geometry.parts)
    fixes: list[SkinFloorFix] = []
    by_body: dict[int, list[int]] = {}
    for i, part in enumerate(parts):
        if part.hull is None and len(part.vertex_ids):
            by_body.setdefault(part.body, []).append(i)
    # The level below which a geom can touch the ground in a frame: z = 0 (the floor
    # the asset is authored on), or the skin's lowest point when all of it is higher.
    level = np.concatenate([np.maximum(z.min(axis=1), 0.0) for *_, z in refs])
    R0, p0 = skeleton.rest_transforms()
    verts = np.asarray(asset.mesh.vertices, dtype=np.float64)
    where = [(name, int(f)) for name, frames, *_ in refs for f in frames]
    Rz = np.concatenate([R[:, :, 2, :] for _, _, R, _, _ in refs])  # (F, J, 3)
    pz = np.concatenate([p[:, :, 2] for _, _, _, p, _ in refs])  # (F, J)
    for j, idx in by_body.items():
        own = np.unique(np.concatenate([parts[i].vertex_ids for i in idx]))
        w = Rz[:, j]  # world z axis in the body frame
        near_z = level + near - pz[:, j]  # "near the ground", body-relative
        for i in idx:
            part = parts[i]
            a, b, r = part.start, part.end, part.radius
            # The skin this geom stands for: its body's vertices and any other it
            # covers at rest (a belly capsule filling the torso answers to its flanks).
            ra, rb = R0[j] @ a + p0[j], R0[j] @ b + p0[j]
            ids = np.union1d(own, np.flatnonzero(segment_distance(verts, ra, rb) <= r + near))
            low_skin = np.concatenate([z[:, ids].min(axis=1) for *_, z in refs])
            c = low_skin - tolerance - pz[:, j]
            worst, at = 0.0, (where[0] if where else ("rest", 0))
            use = np.zeros(len(w), dtype=bool)
            for _ in range(4):
                low = np.minimum(w @ a, w @ b) - r
                # Only frames where the geom is near the ground count: a wing's round
                # capsule may bulge below the flat feathers in flight, not on the floor.
                bad = (c - low) * (low < near_z)
                k = int(np.argmax(bad))
                if bad[k] <= 1e-9 * skeleton.scale:
                    break
                if not use.any():
                    worst, at = float(bad[k]), where[k]
                use |= bad > 0
                fit = _lift_lp(part.start, part.end, part.radius, w[use], c[use], r_min)
                if fit is None:
                    break
                a, b, r = fit
                if np.linalg.norm(b - a) < MIN_BONE_LENGTH * skeleton.scale:
                    # MuJoCo refuses a capsule without length: a ball in the middle
                    # (its lowest point is no lower than the capsule's).
                    a = b = 0.5 * (a + b)
            if a is part.start and b is part.end and r == part.radius:
                continue
            moved = float(max(np.linalg.norm(a - part.start), np.linalg.norm(b - part.end)))
            # The radius is still the mesh's (or the length rule's) unless the rule cut it.
            src = part.radius_source
            if r < part.radius - 1e-12:
                src = f"{src}, skin floor"
            parts[i] = Part(
                part.body, part.kind, part.target, a, b, r, src, part.vertex_ids, None, part.axis
            )
            fixes.append(SkinFloorFix(j, part.target, part.radius, r, moved, worst, *at))
    return Geometry(tuple(parts), geometry.skipped, geometry.radii_source), fixes
