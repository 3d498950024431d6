"""How well a built model's geometry matches its skinned mesh.

Measures of the rest pose (the mesh's bind pose, which ``qpos0`` is, lifted by the
builder's ``rest_lift_m``), read from the compiled ``MjModel`` itself so they judge
what MuJoCo collides with:

- **vertex coverage**: the share of mesh vertices inside some body geom (capsule,
  sphere or convex mesh), strictly and within a tolerance (1 % of scale by default:
  a vertex a few millimetres outside a capsule is as good as covered);
- **mesh volume coverage**: the share of the mesh's inside that some geom covers;
- **outside volume**: the share of the geoms' union volume that lies outside the mesh
  (the geometry's excess over the skin), and outside every *hull piece*, the convex
  hull of the vertices each joint dominates (a cruder proxy of the inside: a joint
  that dominates a patch of skin has a thin hull, so this over-counts the excess).

Volumes are Monte Carlo estimates. "Inside the mesh" is the parity of an upward ray's
crossings with the triangles, signed by each face's orientation (the winding number
along the ray): the bundled meshes are closed surfaces split along UV seams and into
separate shells (eyes, teeth, claws), which that test takes as they are.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

from act_phys.asset import SkinnedAsset

__all__ = ["Coverage", "coverage", "hull_pieces", "inside_geoms", "inside_mesh"]

_G = mujoco.mjtGeom


@dataclass(frozen=True)
class Coverage:
    """Rest-pose agreement of a model's geometry and its mesh (module docstring).

    ``vertex_fraction``: share of mesh vertices inside some geom; ``vertex_fraction_near``:
    within ``near_m`` of one. ``mesh_volume_fraction``: share of the mesh's inside covered
    by the geoms. ``outside_mesh_fraction`` / ``outside_hull_fraction``: share of the
    geoms' union volume outside the mesh / outside every hull piece.
    ``union_volume_m3`` and ``mesh_volume_m3``: Monte Carlo volumes; ``samples``: points
    per estimate.
    """

    vertex_fraction: float
    vertex_fraction_near: float
    near_m: float
    mesh_volume_fraction: float
    outside_mesh_fraction: float
    outside_hull_fraction: float
    union_volume_m3: float
    mesh_volume_m3: float
    samples: int

    def to_dict(self) -> dict[str, float]:
        return {k: float(v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class _Shape:
    kind: str  # "capsule" (a, b, r; a sphere has a == b) or "hull" (halfspaces)
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    r: float
    eq: NDArray[np.float64] | None = None  # (F, 4) facets n·x + d <= 0 inside
    pts: NDArray[np.float64] | None = None  # hull vertices

    @property
    def volume(self) -> float:
        if self.kind == "hull":
            assert self.pts is not None
            return float(ConvexHull(self.pts).volume)
        L = float(np.linalg.norm(self.b - self.a))
        return float(np.pi * self.r**2 * L + 4.0 / 3.0 * np.pi * self.r**3)

    def contains(self, x: NDArray[np.float64], tol: float = 0.0) -> NDArray[np.bool_]:
        if self.kind == "hull":
            assert self.eq is not None
            return np.all(x @ self.eq[:, :3].T + self.eq[:, 3] <= tol, axis=1)
        ab = self.b - self.a
        L2 = float(ab @ ab)
        t = np.zeros(len(x)) if L2 <= 0 else np.clip((x - self.a) @ ab / L2, 0.0, 1.0)
        return np.linalg.norm(x - (self.a + t[:, None] * ab), axis=1) <= self.r + tol

    def sample(self, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
        """``n`` points uniform in the shape (rejection from its bounding box)."""
        if self.kind == "hull":
            assert self.pts is not None
            lo, hi = self.pts.min(axis=0), self.pts.max(axis=0)
        else:
            lo = np.minimum(self.a, self.b) - self.r
            hi = np.maximum(self.a, self.b) + self.r
        out: list[NDArray[np.float64]] = []
        have = 0
        while have < n:
            x = rng.uniform(lo, hi, size=(max(64, 2 * n), 3))
            x = x[self.contains(x)]
            out.append(x)
            have += len(x)
        return np.concatenate(out)[:n]


def _hull_shape(points: NDArray[np.float64]) -> _Shape | None:
    if len(points) < 4:
        return None
    try:
        h = ConvexHull(points)
    except (QhullError, ValueError):
        return None
    if h.volume <= 0:
        return None
    z = np.zeros(3)
    return _Shape("hull", z, z, 0.0, eq=h.equations, pts=points[h.vertices])


def _model_shapes(model: mujoco.MjModel, lift: float) -> list[_Shape]:
    """The moving bodies' geoms at ``qpos0`` in the world frame, minus ``lift`` in z."""
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    down = np.array([0.0, 0.0, lift])
    out = []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] == 0:
            continue
        c = d.geom_xpos[g] - down
        R = d.geom_xmat[g].reshape(3, 3)
        t, size = model.geom_type[g], model.geom_size[g]
        if t == _G.mjGEOM_SPHERE:
            out.append(_Shape("capsule", c, c.copy(), float(size[0])))
        elif t == _G.mjGEOM_CAPSULE:
            h = R[:, 2] * size[1]
            out.append(_Shape("capsule", c - h, c + h, float(size[0])))
        elif t == _G.mjGEOM_MESH:
            m = int(model.geom_dataid[g])
            a, n = model.mesh_vertadr[m], model.mesh_vertnum[m]
            v = model.mesh_vert[a : a + n] @ R.T + c
            s = _hull_shape(v)
            if s is not None:
                out.append(s)
    return out


def hull_pieces(asset: SkinnedAsset) -> list[NDArray[np.float64]]:
    """Per joint, the rest-pose vertices it dominates (only joints whose vertices
    span a volume); each piece's convex hull is part of the mesh proxy."""
    verts = np.asarray(asset.mesh.vertices, dtype=np.float64)
    dom = asset.dominant_joint()
    return [verts[dom == j] for j in np.unique(dom) if np.count_nonzero(dom == j) >= 4]


def inside_geoms(
    model: mujoco.MjModel, points: NDArray[np.float64], *, lift: float = 0.0, tol: float = 0.0
) -> NDArray[np.bool_]:
    """(N,) whether each rest-pose world point (N, 3) lies inside some moving geom of
    ``model`` at ``qpos0`` (``lift`` m subtracted from the geoms' heights first)."""
    pts = np.asarray(points, dtype=np.float64)
    inside = np.zeros(len(pts), dtype=bool)
    for s in _model_shapes(model, lift):
        inside |= s.contains(pts, tol)
    return inside


def _crossings_up(
    points: NDArray[np.float64], triangles: NDArray[np.float64], cells: int = 32
) -> NDArray[np.int64]:
    """(N,) signed count of the triangles an upward (+z) ray from each point crosses:
    +1 for a face whose normal points up, -1 down. For a closed, outward-oriented
    surface it is 1 inside and 0 outside (the winding number along the ray).

    Triangles are bucketed on a ``cells × cells`` grid over xy, so each point is
    tested only against the triangles over its cell.
    """
    P = np.asarray(points, dtype=np.float64)
    T = np.asarray(triangles, dtype=np.float64)
    nz = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])[:, 2]
    T, nz = T[nz != 0], nz[nz != 0]  # vertical faces are never crossed by a vertical ray
    out = np.zeros(len(P), dtype=np.int64)
    if not len(P) or not len(T):
        return out
    lo = np.minimum(P[:, :2].min(axis=0), T[..., :2].min(axis=(0, 1)))
    hi = np.maximum(P[:, :2].max(axis=0), T[..., :2].max(axis=(0, 1)))
    size = (hi - lo) / cells + 1e-12
    cell = np.minimum(((P[:, :2] - lo) / size).astype(np.int64), cells - 1)
    key = cell[:, 0] * cells + cell[:, 1]
    order = np.argsort(key, kind="stable")
    bounds = np.searchsorted(key[order], np.arange(cells * cells + 1))
    t_lo = np.minimum(((T[..., :2].min(axis=1) - lo) / size).astype(np.int64), cells - 1)
    t_hi = np.minimum(((T[..., :2].max(axis=1) - lo) / size).astype(np.int64), cells - 1)
    per_cell: list[list[int]] = [[] for _ in range(cells * cells)]
    for i in range(len(T)):
        for cx in range(t_lo[i, 0], t_hi[i, 0] + 1):
            for cy in range(t_lo[i, 1], t_hi[i, 1] + 1):
                per_cell[cx * cells + cy].append(i)
    sign = np.sign(nz)
    for c in range(cells * cells):
        s, e = bounds[c], bounds[c + 1]
        if s == e or not per_cell[c]:
            continue
        pi, ti = order[s:e], np.asarray(per_cell[c])
        p, t = P[pi], T[ti]
        e0 = (t[:, 1] - t[:, 0])[None]
        e1 = (t[:, 2] - t[:, 0])[None]
        d = p[:, None, :] - t[None, :, 0]
        den = e0[..., 0] * e1[..., 1] - e1[..., 0] * e0[..., 1]
        u = (d[..., 0] * e1[..., 1] - e1[..., 0] * d[..., 1]) / den
        v = (e0[..., 0] * d[..., 1] - d[..., 0] * e0[..., 1]) / den
        z = t[None, :, 0, 2] + u * e0[..., 2] + v * e1[..., 2]
        hit = (u >= 0) & (v >= 0) & (u + v <= 1) & (z > p[:, None, 2])
        out[pi] += (hit * sign[ti][None]).sum(axis=1).astype(np.int64)
    return out


def inside_mesh(asset: SkinnedAsset, points: NDArray[np.float64]) -> NDArray[np.bool_]:
    """(N,) whether each world point (N, 3) lies inside the asset's rest mesh (upward
    ray crossings, module docstring)."""
    return _crossings_up(points, np.asarray(asset.mesh.triangles)) > 0


def coverage(
    model: mujoco.MjModel,
    asset: SkinnedAsset,
    *,
    lift: float = 0.0,
    near: float | None = None,
    samples: int = 20000,
    seed: int = 0,
) -> Coverage:
    """Vertex and volume coverage of ``model``'s geometry against ``asset``'s mesh at
    rest (module docstring).

    Parameters
    ----------
    model : a model built from ``asset`` (``mjcf.build(...).model``)
    asset : the skinned asset
    lift : the builder's ``info["rest_lift_m"]``: ``qpos0`` is the bind pose raised by it
    near : distance (m) within which a vertex counts as covered for
        ``vertex_fraction_near``; default 1 % of the skeleton's scale
    samples : Monte Carlo points per volume estimate
    seed : random seed of the Monte Carlo points
    """
    verts = np.asarray(asset.mesh.vertices, dtype=np.float64)
    near = 0.01 * asset.skeleton.scale if near is None else float(near)
    shapes = _model_shapes(model, lift)
    inside = np.zeros(len(verts), dtype=bool)
    inside_near = np.zeros(len(verts), dtype=bool)
    for s in shapes:
        inside |= s.contains(verts)
        inside_near |= s.contains(verts, near)
    rng = np.random.default_rng(seed)
    tris = np.asarray(asset.mesh.triangles)

    # The geoms' union: each sample drawn from one shape, weighted by 1/(shapes
    # containing it) so the weighted set is uniform over the union.
    vols = np.array([s.volume for s in shapes])
    n_per = np.maximum(1, np.round(samples * vols / max(vols.sum(), 1e-30))).astype(int)
    pts = np.concatenate([s.sample(int(n), rng) for s, n in zip(shapes, n_per, strict=True)])
    count = np.zeros(len(pts))
    for s in shapes:
        count += s.contains(pts)
    w = 1.0 / (np.maximum(count, 1) * np.repeat(n_per / vols, n_per))
    union = float(w.sum())
    in_mesh = _crossings_up(pts, tris) > 0
    in_hull = np.zeros(len(pts), dtype=bool)
    for piece in (_hull_shape(v) for v in hull_pieces(asset)):
        if piece is not None:
            in_hull |= piece.contains(pts)

    # The mesh's inside: uniform samples in its bounding box.
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    box = rng.uniform(lo, hi, size=(samples, 3))
    box = box[_crossings_up(box, tris) > 0]
    covered = np.zeros(len(box), dtype=bool)
    for s in shapes:
        covered |= s.contains(box)
    return Coverage(
        vertex_fraction=float(inside.mean()),
        vertex_fraction_near=float(inside_near.mean()),
        near_m=near,
        mesh_volume_fraction=float(covered.mean()) if len(box) else 0.0,
        outside_mesh_fraction=float(w[~in_mesh].sum() / union) if union > 0 else 0.0,
        outside_hull_fraction=float(w[~in_hull].sum() / union) if union > 0 else 0.0,
        union_volume_m3=union,
        mesh_volume_m3=float(np.prod(hi - lo) * len(box) / samples),
        samples=int(samples),
    )
