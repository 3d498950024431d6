"""Scale and align a source motion to a robot: uniform scale, per-limb factors, facing.

A source and a robot differ in size, in proportions and in which way they face. This
module fits, from the source skeleton's rest pose and the robot's reference pose,

1. **the alignment** ``R`` (3, 3): a rotation taking source world vectors to robot world
   vectors — the source's up axis onto the robot's, then the source's facing onto the
   robot's forward. A facing of ``"auto"`` is the yaw that best superimposes the mapped
   points' horizontal layout on the robot's (a 2-D Procrustes fit: hips, feet and hands
   fix the facing of a human, the four hips that of a quadruped);
2. **the uniform scale** ``s`` (robot m per source m): the ratio of leg lengths, legs
   being the mapped chains from each foot's point up to the root point (leg length
   first: it sets stride length and pelvis height, which matter most for contacts).
   Without feet, the ratio of all mapped chain lengths;
3. **per-limb factors** ``f_L``: for each limb named in the map, the robot's chain
   length over ``s`` times the source's, so a robot with short arms gets arm targets
   it can reach, in the source's directions.

Lengths are straight distances between mapped points in the **source's rest pose** and
the **robot's reference pose** — the two poses taken to correspond (the orientation
calibration of :mod:`retarget.to_robot` assumes the same). A segment between two
mapped articulations (hip to knee) does not depend on the pose; one that skips an
articulation (a quadruped's hip to foot with the knee unmapped) measures the leg's
extension at rest, which is what a standing robot should reproduce.

Targets (:func:`compose_targets`) are built down the *mapped tree*: the root point (the
one on the robot's floating base) goes to ``s · R p_root``; every other point to its
mapped parent's target plus ``s · f_L · R (p − p_parent)``. A point's mapped parent is
the last mapped point on the skeleton path from the root point to it (so a quadruped's
hind hips hang from the mid-spine trunk point even though they are not its
descendants).

The floor: the source's floor height (``"auto"``: the 5th percentile over frames of the
lowest foot point, feet being the map's foot source points) is subtracted before
scaling, so the source stands on z = 0 like the robot.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from act_phys.errors import InputError, MappingError
from retarget.mapping import Mapping, axis_vector

__all__ = [
    "ScaleFit",
    "alignment_rotation",
    "compose_targets",
    "fit_scale",
    "geom_lowest_z",
    "mapped_parents",
    "reference_qpos",
    "source_floor",
    "source_point_index",
]

Array = NDArray[np.float64]

#: Keyframe names taken as a robot's standing reference pose, in order of preference.
REFERENCE_KEYS = ("home", "stand", "standing", "default", "init", "ready", "qpos0")


# --------------------------------------------------------------------------- robot pose


def geom_lowest_z(model: mujoco.MjModel, data: mujoco.MjData, geoms: NDArray) -> Array:
    """Lowest world z (m) of each geom ``geoms (G,)`` at the pose in ``data``.

    Exact for spheres, capsules, cylinders, ellipsoids and boxes (a capsule's lowest end
    minus its radius, a box's lowest corner); other types use their local AABB corners.
    ``mj_kinematics`` must have run on ``data``.
    """
    gt = mujoco.mjtGeom
    out = np.empty(len(geoms))
    for i, g in enumerate(np.asarray(geoms, dtype=np.int64)):
        c = data.geom_xpos[g]
        R = data.geom_xmat[g].reshape(3, 3)
        size = model.geom_size[g]
        t = model.geom_type[g]
        if t == gt.mjGEOM_SPHERE:
            out[i] = c[2] - size[0]
        elif t == gt.mjGEOM_CAPSULE:
            out[i] = c[2] - abs(R[2, 2]) * size[1] - size[0]
        elif t == gt.mjGEOM_CYLINDER:
            out[i] = c[2] - abs(R[2, 2]) * size[1] - size[0] * np.hypot(R[2, 0], R[2, 1])
        elif t == gt.mjGEOM_ELLIPSOID:
            out[i] = c[2] - np.sqrt(np.sum((R[2] * size) ** 2))
        elif t == gt.mjGEOM_BOX:
            out[i] = c[2] - np.sum(np.abs(R[2]) * size)
        else:  # meshes, hulls, sdf: the local AABB's lowest corner
            aabb = model.geom_aabb[g]
            centre = c + R @ aabb[:3]
            out[i] = centre[2] - np.sum(np.abs(R[2]) * aabb[3:])
    return out


def collision_geoms(model: mujoco.MjModel) -> NDArray[np.int64]:
    """The robot's colliding geoms: non-zero contype or conaffinity, not on the world
    body (a floor plane or terrain is not part of the robot)."""
    mask = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    mask &= model.geom_bodyid != 0
    return np.flatnonzero(mask).astype(np.int64)


def _free_root(model: mujoco.MjModel) -> tuple[int, int] | None:
    """(body id, qpos address) of the first free joint, or None."""
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            return int(model.jnt_bodyid[j]), int(model.jnt_qposadr[j])
    return None


def reference_qpos(model: mujoco.MjModel, qpos: NDArray | None = None) -> Array:
    """The robot's standing reference pose (nq,): the rest pose retargeting scales to.

    ``qpos`` when given; else a keyframe named one of :data:`REFERENCE_KEYS`; else
    ``qpos0``. Hinge and slide values are then clipped into their ranges (a Go1's
    ``qpos0`` has straight knees its calf range excludes), the floating base is set
    upright at the origin and lifted so the lowest collision geometry touches z = 0.
    """
    if qpos is not None:
        q = np.array(qpos, dtype=np.float64).reshape(-1)
        if q.shape != (model.nq,):
            raise InputError(f"reference qpos must be ({model.nq},), got {np.shape(qpos)}")
    else:
        q = np.array(model.qpos0, dtype=np.float64)
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_KEY, k) for k in range(model.nkey)]
        for key in REFERENCE_KEYS:
            if key in names:
                q = np.array(model.key_qpos[names.index(key)], dtype=np.float64)
                break
        jt = mujoco.mjtJoint
        for j in range(model.njnt):
            if model.jnt_limited[j] and int(model.jnt_type[j]) in (
                int(jt.mjJNT_HINGE),
                int(jt.mjJNT_SLIDE),
            ):
                a = model.jnt_qposadr[j]
                q[a] = np.clip(q[a], *model.jnt_range[j])
        root = _free_root(model)
        if root is not None:
            a = root[1]
            q[a : a + 3] = 0.0
            q[a + 3 : a + 7] = (1.0, 0.0, 0.0, 0.0)
    root = _free_root(model)
    if root is not None:
        d = mujoco.MjData(model)
        d.qpos[:] = q
        mujoco.mj_kinematics(model, d)
        geoms = collision_geoms(model)
        if len(geoms) == 0:
            geoms = np.arange(model.ngeom)
        if len(geoms):
            low = float(np.min(geom_lowest_z(model, d, geoms)))
            q[root[1] + 2] -= low
    return q


def _kinematics(model: mujoco.MjModel, q: Array) -> mujoco.MjData:
    d = mujoco.MjData(model)
    d.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    return d


# --------------------------------------------------------------------------- source


def source_point_index(skeleton: Any, name: str) -> int:
    """Index of joint or end site ``name`` in ``Motion.all_positions()`` order
    (joints first, then end sites)."""
    names = tuple(skeleton.names)
    if name in names:
        return names.index(name)
    sites = tuple(skeleton.end_site_names)
    if name in sites:
        return len(names) + sites.index(name)
    raise MappingError(
        f"source joint {name!r} does not exist. Source joints: {list(names)}; "
        f"end sites: {list(sites)}"
    )


def _source_tree(skeleton: Any) -> tuple[NDArray[np.int64], Array]:
    """Parents (N,) and rest positions (N, 3) of joints followed by end sites."""
    par = list(np.asarray(skeleton.parents, dtype=np.int64))
    par += [s.parent for s in skeleton.end_sites]
    sites = np.asarray(skeleton.rest_end_site_positions).reshape(-1, 3)
    pos = np.concatenate([skeleton.rest_positions, sites])
    return np.asarray(par, dtype=np.int64), pos


def _tree_path(parents: NDArray[np.int64], a: int, b: int) -> list[int]:
    """Node indices on the tree path from ``a`` to ``b`` (both included)."""

    def up(n: int) -> list[int]:
        out = [n]
        while parents[n] >= 0:
            n = int(parents[n])
            out.append(n)
        return out

    ua, ub = up(a), up(b)
    sb = set(ub)
    common = next(n for n in ua if n in sb)
    return ua[: ua.index(common) + 1] + ub[: ub.index(common)][::-1]


def source_floor(heights: Array) -> float:
    """Floor height (m) from per-frame lowest foot heights ``(T,)``: their 5th percentile
    (robust to a few noisy frames, and right for clips with flight phases, where the
    lowest foot is above the floor in some frames but on it in most)."""
    h = np.asarray(heights, dtype=np.float64)
    h = h[np.isfinite(h)]
    if h.size == 0:
        raise InputError("no finite foot heights to estimate the floor from")
    return float(np.percentile(h, 5.0))


# --------------------------------------------------------------------------- mapped tree


def root_point(mapping: Mapping, model: mujoco.MjModel) -> int:
    """Index of the point on the robot's floating base (the mapped tree's root).

    The map's ``robot.root`` body (default: the free joint's body, else body 1); the
    first point on that body, preferring one without offset; else point 0.
    """
    if mapping.robot.root:
        rb = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, mapping.robot.root)
    else:
        fr = _free_root(model)
        rb = fr[0] if fr is not None else 1
    pts = mapping.robot_points(model)
    on = [k for k in range(len(pts)) if int(pts.bodies[k]) == rb]
    if not on:
        return 0
    plain = [k for k in on if np.allclose(mapping.points[k].offset, 0.0)]
    return (plain or on)[0]


def mapped_parents(skeleton: Any, mapping: Mapping, root: int) -> NDArray[np.int64]:
    """Mapped parent of every point (P,) (−1 for the root point).

    The parent of point ``k`` is the last point met on the skeleton path from the root
    point's source node to ``k``'s (points sharing a source node hang from the first
    point on it).
    """
    parents, _ = _source_tree(skeleton)
    node = np.array([source_point_index(skeleton, p.source) for p in mapping.points])
    first_on: dict[int, int] = {}
    for k, n in enumerate(node):
        first_on.setdefault(int(n), k)
    out = np.full(len(node), -1, dtype=np.int64)
    rn = int(node[root])
    for k, n in enumerate(node):
        if k == root:
            continue
        if first_on[int(n)] != k:
            out[k] = first_on[int(n)]
            continue
        path = _tree_path(parents, rn, int(n))
        par = root
        for m in path[:-1]:
            if m in first_on:
                par = first_on[m]
        out[k] = par
    return out


# --------------------------------------------------------------------------- alignment


def _rotation_between(a: Array, b: Array) -> Array:
    """Smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1 + 1e-12:  # opposite: any perpendicular axis, half a turn
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def _yaw(angle: float, up: Array) -> Array:
    K = np.array([[0, -up[2], up[1]], [up[2], 0, -up[0]], [-up[1], up[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def alignment_rotation(
    mapping: Mapping,
    source_rest: Array | None = None,
    robot_ref: Array | None = None,
    weights: Array | None = None,
) -> tuple[Array, str]:
    """Rotation (3, 3) taking source world vectors into the robot's world, and how.

    The source up axis is turned onto the robot's; then, about the robot's up, the
    source ``forward`` onto the robot's ``forward``, or — for ``forward = "auto"`` —
    the yaw that best superimposes the centred horizontal layout of the mapped source
    points at rest (``source_rest (P, 3)``) on the robot points at the reference pose
    (``robot_ref (P, 3)``), weighted by ``weights (P,)`` (2-D Procrustes).

    Returns
    -------
    R : (3, 3) float
    how : str
        ``"given"`` or ``"fitted (yaw … deg)"``, for reports.
    """
    up_s, up_r = axis_vector(mapping.source.up), axis_vector(mapping.robot.up)
    fwd_r = axis_vector(mapping.robot.forward)
    R_up = _rotation_between(up_s, up_r)
    if mapping.source.forward != "auto":
        f = R_up @ axis_vector(mapping.source.forward)
        f_h = f - np.dot(f, up_r) * up_r
        ang = np.arctan2(np.dot(np.cross(f_h, fwd_r), up_r), np.dot(f_h, fwd_r))
        return _yaw(float(ang), up_r) @ R_up, "given"
    if source_rest is None or robot_ref is None:
        raise InputError("forward = 'auto' needs the source rest and robot reference points")
    a = (R_up @ np.asarray(source_rest, dtype=np.float64).T).T
    b = np.asarray(robot_ref, dtype=np.float64)
    w = np.ones(len(a)) if weights is None else np.asarray(weights, dtype=np.float64)
    # Horizontal components in a basis (e1, e2) of the robot's floor plane.
    e1 = fwd_r - np.dot(fwd_r, up_r) * up_r
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up_r, e1)
    A = np.stack([a @ e1, a @ e2], axis=1)
    B = np.stack([b @ e1, b @ e2], axis=1)
    A -= np.average(A, axis=0, weights=w)
    B -= np.average(B, axis=0, weights=w)
    # Rotation θ maximising Σ w b·R(θ)a: θ = atan2(Σ w (a×b), Σ w (a·b)).
    cross = np.sum(w * (A[:, 0] * B[:, 1] - A[:, 1] * B[:, 0]))
    dot = np.sum(w * (A[:, 0] * B[:, 0] + A[:, 1] * B[:, 1]))
    if abs(cross) + abs(dot) < 1e-12:
        raise MappingError(
            "cannot fit the source's facing: the mapped points have no horizontal spread; "
            "set [source] forward in the map"
        )
    ang = float(np.arctan2(cross, dot))
    return _yaw(ang, up_r) @ R_up, f"fitted (yaw {np.degrees(ang):.1f} deg)"


# --------------------------------------------------------------------------- the fit


@dataclass(frozen=True)
class ScaleFit:
    """What :func:`fit_scale` found; everything :func:`compose_targets` needs.

    Attributes
    ----------
    rotation : (3, 3) float
        Source world → robot world.
    alignment : str
        How the rotation was obtained.
    uniform : float
        Robot metres per source metre.
    limbs : dict str → float
        Per-limb factors (on top of ``uniform``).
    root : int
        Index of the root point.
    parents : (P,) int
        Mapped parent of every point (−1 for the root).
    source_lengths, robot_lengths : (P,) float
        Distance from each point's mapped parent at rest / at the reference pose (m,
        source and robot units; 0 for the root).
    leg_source, leg_robot : float or None
        Mean leg length (m) used for the uniform scale.
    qpos_ref : (nq,) float
        The robot's reference pose.
    robot_ref : (P, 3) float
        Robot points at the reference pose (m, world).
    robot_rel : (P, 3) float
        Each point's offset from its mapped parent at the reference pose, in the parent
        point's body frame (m; for ``segment = "robot"``).
    calibration : (P, 3, 3) float
        ``C_k`` with ``R · R_source_rest_k · C_k = R_body_k`` at the reference pose: turns a
        source joint's world rotation into its robot body's (the rest pose and the
        reference pose are taken to correspond).
    """

    rotation: Array
    alignment: str
    uniform: float
    limbs: dict[str, float]
    root: int
    parents: NDArray[np.int64]
    source_lengths: Array
    robot_lengths: Array
    leg_source: float | None
    leg_robot: float | None
    qpos_ref: Array
    robot_ref: Array
    robot_rel: Array
    calibration: Array
    notes: tuple[str, ...] = field(default=())

    def factor(self, mapping: Mapping) -> Array:
        """Scale of each point's segment (P,): ``uniform · f_limb`` (``uniform`` if no limb)."""
        return np.array([self.uniform * self.limbs.get(p.limb, 1.0) for p in mapping.points])

    def summary(self) -> dict[str, Any]:
        return {
            "uniform": self.uniform,
            "limbs": dict(self.limbs),
            "alignment": self.alignment,
            "leg_source_m": self.leg_source,
            "leg_robot_m": self.leg_robot,
        }


def fit_scale(
    skeleton: Any,
    model: mujoco.MjModel,
    mapping: Mapping,
    *,
    qpos_ref: NDArray | None = None,
) -> ScaleFit:
    """Fit alignment, uniform scale and per-limb factors (rules in the module docstring).

    Parameters
    ----------
    skeleton : act_phys.skeleton.Skeleton
        The source; its rest pose gives the source lengths and layout.
    model : mujoco.MjModel
        The robot.
    mapping : Mapping
        Fixed values in ``mapping.scale`` are kept; ``"auto"`` ones are fitted.
    qpos_ref : (nq,) float, optional
        Robot reference pose (default :func:`reference_qpos`).
    """
    mapping.validate(skeleton=skeleton, model=model)
    q_ref = reference_qpos(model, qpos_ref)
    d = _kinematics(model, q_ref)
    pts = mapping.robot_points(model)
    P = len(pts)
    R_b = d.xmat[pts.bodies].reshape(P, 3, 3)
    robot_ref = d.xpos[pts.bodies] + np.einsum("pij,pj->pi", R_b, pts.local)
    _, spos = _source_tree(skeleton)
    node = np.array([source_point_index(skeleton, p.source) for p in mapping.points])
    source_rest = spos[node]

    root = root_point(mapping, model)
    par = mapped_parents(skeleton, mapping, root)

    # Length of every mapped segment, source (rest) and robot (reference pose).
    src_len = np.zeros(P)
    rob_len = np.zeros(P)
    has = par >= 0
    src_len[has] = np.linalg.norm(source_rest[has] - source_rest[par[has]], axis=1)
    rob_len[has] = np.linalg.norm(robot_ref[has] - robot_ref[par[has]], axis=1)

    notes: list[str] = []
    # -- uniform: legs first. A leg is the mapped chain from a foot's first point up to,
    # but not including, the segment that leaves the root point (the hip offset).
    leg_s = leg_r = None
    foot_pts = _foot_points(mapping, model, pts)
    legs = []
    for k in foot_pts:
        chain = []
        j = k
        while j >= 0 and par[j] >= 0 and par[j] != root:
            chain.append(j)
            j = int(par[j])
        if chain:
            legs.append(chain)
    if legs:
        leg_s = float(np.mean([src_len[c].sum() for c in legs]))
        leg_r = float(np.mean([rob_len[c].sum() for c in legs]))
    if isinstance(mapping.scale.uniform, float):
        s = mapping.scale.uniform
        notes.append(f"uniform scale {s:g} given by the map")
    elif leg_s and leg_s > 1e-9 and leg_r:
        s = leg_r / leg_s
        notes.append(f"uniform scale {s:.4g}: robot leg {leg_r:.3f} m / source leg {leg_s:.3f} m")
    else:
        tot_s, tot_r = float(src_len.sum()), float(rob_len.sum())
        if tot_s <= 1e-9:
            raise MappingError(
                "cannot fit a scale: the mapped source points are all at one place; "
                "set [scale] uniform in the map"
            )
        s = tot_r / tot_s
        notes.append(f"uniform scale {s:.4g} from all mapped chains (no legs in the map)")

    # -- per-limb factors
    limbs: dict[str, float] = {}
    overrides = mapping.scale.limb_overrides
    for limb in mapping.limbs:
        ks = [
            k
            for k, p in enumerate(mapping.points)
            if p.limb == limb and par[k] >= 0 and p.segment == "scaled"
        ]
        if limb in overrides:
            limbs[limb] = overrides[limb]
        elif mapping.scale.limbs == "none" or not ks:
            limbs[limb] = 1.0
        else:
            ls, lr = float(src_len[ks].sum()), float(rob_len[ks].sum())
            limbs[limb] = lr / (s * ls) if ls > 1e-9 and lr > 1e-9 else 1.0

    # -- alignment (the Procrustes fit sees the scaled, limb-corrected layout)
    w = np.array([max(p.position_weight, 1e-3) for p in mapping.points])
    R, how = alignment_rotation(mapping, source_rest, robot_ref, w)
    notes.append(f"alignment {how}")
    # -- robot segments and orientation calibration
    R_body = d.xmat[pts.bodies].reshape(P, 3, 3)
    rel = np.zeros((P, 3))
    for k in range(P):
        if par[k] >= 0:
            rel[k] = R_body[par[k]].T @ (robot_ref[k] - robot_ref[par[k]])
    R_rest = rest_rotations_world(skeleton, [p.source for p in mapping.points])
    calib = np.einsum("pji,pjk->pik", R @ R_rest, R_body)
    return ScaleFit(
        rotation=R,
        alignment=how,
        uniform=float(s),
        limbs=limbs,
        root=root,
        parents=par,
        source_lengths=src_len,
        robot_lengths=rob_len,
        leg_source=leg_s,
        leg_robot=leg_r,
        qpos_ref=q_ref,
        robot_ref=robot_ref,
        robot_rel=rel,
        calibration=calib,
        notes=tuple(notes),
    )


def _foot_points(mapping: Mapping, model: mujoco.MjModel, pts: Any) -> list[int]:
    """For each foot, the first point on the foot body (or below it) that follows one of
    the foot's source points (an ankle, not a quadruped's knee on its calf); failing
    that, the first point on or below the foot body."""
    out = []
    for f in mapping.feet:
        fb = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f.robot)
        below = []
        for k in range(len(pts)):
            b = int(pts.bodies[k])
            while b not in (0, fb):
                b = int(model.body_parentid[b])
            if b == fb:
                below.append(k)
        follows = [k for k in below if mapping.points[k].source in f.source]
        if follows or below:
            out.append((follows or below)[0])
    return out


# --------------------------------------------------------------------------- targets


def compose_targets(
    fit: ScaleFit,
    mapping: Mapping,
    source_positions: Array,
    source_rotations: Array | None = None,
) -> Array:
    """Robot-world targets ``(T, P, 3)`` from source point positions ``(T, P, 3)``.

    ``source_positions`` are in the source world with its floor at height 0 along the
    source up axis (the caller subtracts the floor). The root point goes to
    ``s · R p``; every other point to its parent's target plus
    ``s · f_limb · R (p − p_parent)`` (``segment = "scaled"``) or plus
    ``R · R_src_parent(t) · C_parent · rel`` (``segment = "robot"``: the robot's own
    offset, turned as the parent's source joint turns), which needs
    ``source_rotations (T, P, 3, 3)``, the world rotation of each point's source joint.
    """
    X = np.asarray(source_positions, dtype=np.float64)
    if X.ndim != 3 or X.shape[1:] != (len(mapping.points), 3):
        raise InputError(f"source positions must be (T, {len(mapping.points)}, 3), got {X.shape}")
    robot_seg = [k for k, p in enumerate(mapping.points) if p.segment == "robot"]
    if robot_seg and source_rotations is None:
        raise InputError("points with segment = 'robot' need the source joint rotations")
    Xr = X @ fit.rotation.T
    fac = fit.factor(mapping)
    out = np.empty_like(Xr)
    order = _topological(fit.parents)
    for k in order:
        p = int(fit.parents[k])
        if p < 0:
            out[:, k] = fit.uniform * Xr[:, k]
        elif mapping.points[k].segment == "robot":
            assert source_rotations is not None
            R_par = fit.rotation @ source_rotations[:, p] @ fit.calibration[p]  # (T, 3, 3)
            out[:, k] = out[:, p] + R_par @ fit.robot_rel[k]
        else:
            out[:, k] = out[:, p] + fac[k] * (Xr[:, k] - Xr[:, p])
    return out


def _topological(parents: NDArray[np.int64]) -> list[int]:
    P = len(parents)
    done: list[int] = []
    seen = np.zeros(P, dtype=bool)

    def visit(k: int, stack: tuple[int, ...] = ()) -> None:
        if seen[k]:
            return
        if k in stack:
            raise MappingError("mapped parents form a cycle")
        p = int(parents[k])
        if p >= 0:
            visit(p, (*stack, k))
        seen[k] = True
        done.append(k)

    for k in range(P):
        visit(k)
    return done


def source_rotations_world(fk_R: Array, skeleton: Any, names: list[str]) -> Array:
    """World rotations ``(T, K, 3, 3)`` of source joints or end sites (an end site takes
    its parent joint's rotation)."""
    J = skeleton.num_joints
    idx = []
    for n in names:
        i = source_point_index(skeleton, n)
        idx.append(i if i < J else skeleton.end_sites[i - J].parent)
    return fk_R[:, idx]


def rest_rotations_world(skeleton: Any, names: list[str]) -> Array:
    """Rest-pose world rotations ``(K, 3, 3)`` of source joints or end sites."""
    R, _ = skeleton.rest_transforms()
    J = skeleton.num_joints
    idx = []
    for n in names:
        i = source_point_index(skeleton, n)
        idx.append(i if i < J else skeleton.end_sites[i - J].parent)
    return R[idx]


def body_rotations(model: mujoco.MjModel, q: Array, bodies: NDArray) -> Array:
    """World rotations ``(K, 3, 3)`` of ``bodies`` at configuration ``q``."""
    d = _kinematics(model, q)
    return d.xmat[np.asarray(bodies, dtype=np.int64)].reshape(-1, 3, 3).copy()
