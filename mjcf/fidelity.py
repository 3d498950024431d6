"""How well a built model's geometry matches its skinned mesh.

Two measures of the rest pose (the mesh's bind pose, which ``qpos0`` is, lifted by the
builder's ``rest_lift_m``), read from the compiled ``MjModel`` itself so they judge
what MuJoCo collides with:

- **vertex coverage**: the share of mesh vertices inside some body geom (capsule,
  sphere or convex mesh) — how much of the skin the collision body represents;
- **outside volume**: the share of the geoms' union volume (Monte Carlo) that lies
  outside every *hull piece*, the convex hull of the vertices each joint dominates —
  a proxy of the mesh's inside, as the bundled meshes are not watertight (eyes, teeth
  and claws are separate shells), so ``trimesh.contains`` is not reliable on them.

The union of hull pieces over-approximates the mesh (a convex piece bridges a
concave joint region), so the outside share is a lower bound of the geometry's
excess over the skin.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull, QhullError

from act_phys.asset import SkinnedAsset

__all__ = ["Coverage", "coverage", "hull_pieces", "inside_geoms"]

_G = mujoco.mjtGeom


@dataclass(frozen=True)
class Coverage:
    """Rest-pose agreement of a model's geometry and its mesh.

    ``vertex_fraction``: share of mesh vertices inside some geom. ``outside_fraction``:
    share of the geoms' union volume outside every hull piece. ``union_volume_m3``:
    Monte Carlo volume of the geoms' union. ``samples``: Monte Carlo points used.
    """

    vertex_fraction: float
    outside_fraction: float
    union_volume_m3: float
    samples: int

    def to_dict(self) -> dict[str, float]:
        return {
            "vertex_fraction": self.vertex_fraction,
            "outside_fraction": self.outside_fraction,
            "union_volume_m3": self.union_volume_m3,
            "samples": self.samples,
        }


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


def coverage(
    model: mujoco.MjModel,
    asset: SkinnedAsset,
    *,
    lift: float = 0.0,
    samples: int = 20000,
    seed: int = 0,
) -> Coverage:
    """Vertex coverage and outside volume of ``model``'s geometry against ``asset``'s
    mesh at rest (module docstring).

    Parameters
    ----------
    model : a model built from ``asset`` (``mjcf.build(...).model``)
    asset : the skinned asset
    lift : the builder's ``info["rest_lift_m"]``: ``qpos0`` is the bind pose raised by it
    samples : Monte Carlo points over the geoms' union
    seed : random seed of the Monte Carlo points
    """
    verts = np.asarray(asset.mesh.vertices, dtype=np.float64)
    shapes = _model_shapes(model, lift)
    inside = np.zeros(len(verts), dtype=bool)
    for s in shapes:
        inside |= s.contains(verts)
    vols = np.array([s.volume for s in shapes])
    rng = np.random.default_rng(seed)
    n_per = np.maximum(1, np.round(samples * vols / max(vols.sum(), 1e-30))).astype(int)
    pts = np.concatenate([s.sample(int(n), rng) for s, n in zip(shapes, n_per, strict=True)])
    # Each sample was drawn from one shape; weighting it by 1/(shapes containing it)
    # makes the weighted set uniform over the union.
    count = np.zeros(len(pts))
    for s in shapes:
        count += s.contains(pts)
    density = np.repeat(n_per / vols, n_per)  # samples per m³ of the shape drawn from
    w = 1.0 / (np.maximum(count, 1) * density)
    pieces = [p for p in (_hull_shape(v) for v in hull_pieces(asset)) if p is not None]
    in_mesh = np.zeros(len(pts), dtype=bool)
    for p in pieces:
        in_mesh |= p.contains(pts)
    union = float(w.sum())
    return Coverage(
        vertex_fraction=float(inside.mean()),
        outside_fraction=float(w[~in_mesh].sum() / union) if union > 0 else 0.0,
        union_volume_m3=union,
        samples=len(pts),
    )
