"""Retarget a skeleton motion onto a robot MJCF: ``to_robot(motion, model, mapping)``.

Pipeline
--------
1. **Source.** A :class:`~act_phys.motion.Motion` (or ``(JointMap, qpos[, fps])`` of a
   model built by ``mjcf.build``), optionally resampled; static-root rigs have their
   hips' translation folded into the root (:meth:`Motion.fold_translations`). The map's
   up axis is turned onto the robot's and its floor (``"auto"``: from the feet) moved
   to z = 0.
2. **In-place clips** (``in_place="auto"``): a walk cycle authored on a treadmill (the
   root stays put while the stance feet slide backwards, as in the Mesh2Motion clips)
   is given the root velocity that makes its stance feet stand still — the median
   horizontal velocity of the feet while they are down, reversed. Reported in
   ``info["in_place"]``.
3. **Contacts from the source**, per mapped foot point: a point is down while it is
   within ``contact_height_rel`` × source scale of its own lowest level (5th
   percentile); phase ends where it still moves faster than ``contact_speed_rel`` ×
   scale per second are trimmed; gaps and blips shorter than ``min_phase`` seconds are
   closed or dropped (:func:`source_contacts`). A foot is in contact when any of its
   points is.
4. **Targets**: :func:`retarget.scale.compose_targets` (alignment, leg-first uniform
   scale, per-limb factors), lifted by one constant so that, in contact frames, foot
   points sit at the height they have when the robot stands (their height above the
   foot's sole at the reference pose). With ``foot_lock``, every contact phase of a
   foot point pins its target: horizontally at the phase's median, vertically at that
   standing height — the source's contacts become the robot's, without skating. A
   phase whose point drifts or whose foot turns too far (a pivot) is split into pieces
   with their own anchors; targets blend out of and into each pinned phase over
   ``lock_blend`` seconds; between two contact phases a foot rises at least along a
   sine arch of ``swing_clearance_rel`` × leg; a foot whose points are all down is
   held flat (its orientation target the reference pose's, turned to the source's
   heading).
   Orientation weights become pairs of virtual points ``±a`` along each body axis
   (``a`` = the robot's leg length): their errors sum to ``4a²·(1 − cos θ)`` ≈ ``2a²θ²``
   per pair set, so the weight ``w/(4a²)`` per virtual point costs ``w θ²``, and the
   pairs cancel each other's pull on the body's position up to ``1.5 w/a²``.
5. **Solve**: per-frame damped least squares IK (:func:`retarget.ik.solve_ik`, the
   robot's joint limits exact) initialises; then, with ``solver="optimize"`` (default
   when :mod:`retarget.refine` is installed), the trajectory optimiser refines the whole
   clip (:func:`refine_robot`): keypoint targets, the source's contact schedule (planted
   points, soles on the floor), floor, joint limits, velocity limits, self-collision on
   the robot's collision geoms, smoothness. ``solver="ik"`` stops after the IK.
6. **Report**: per-frame keypoint errors; frames whose worst error exceeds
   ``unreachable_rel`` × the robot's leg length are listed as unreachable (never an
   exception).
"""

from __future__ import annotations

import itertools
import time
from dataclasses import asdict, dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from act_phys.errors import InputError, MappingError
from act_phys.rotations import matrix_to_quat
from retarget.ik import solve_ik
from retarget.kinematics import MujocoKinematics, PointSet
from retarget.mapping import Mapping, axis_vector
from retarget.robot_motion import RobotMotion
from retarget.scale import (
    ScaleFit,
    collision_geoms,
    compose_targets,
    fit_scale,
    geom_lowest_z,
    source_floor,
    source_point_index,
    source_rotations_world,
)

__all__ = [
    "RetargetOptions",
    "RetargetProblem",
    "SourceContacts",
    "prepare",
    "source_contacts",
    "to_robot",
]

Array = NDArray[np.float64]
SOLVERS = ("auto", "optimize", "ik")
IN_PLACE = ("auto", "keep", "advance")


@dataclass(frozen=True)
class RetargetOptions:
    """How :func:`to_robot` retargets (see the module docstring for each step).

    Parameters
    ----------
    solver : "auto", "optimize" or "ik"
        "auto" uses the trajectory optimiser when installed, else IK only (the
        per-frame baseline).
    fps : float, optional
        Resample the source to this rate first (default: keep its rate).
    in_place : "auto", "keep" or "advance"
        Treadmill clips: detect and advance ("auto"), leave, or always advance.
    contact_height_rel, contact_speed_rel : float
        Source contact thresholds, × the source scale (m) and × scale per second (the
        speed only trims the ends of a phase: a foot arriving at 2 scale/s is not down
        yet; a slower one is, and is held still).
    min_phase : float
        Contact phases and gaps shorter than this (s) are dropped / closed.
    foot_lock : bool
        Pin foot targets in contact phases (no skating, soles on the floor).
    lock_radius_rel, lock_turn_deg : float
        A locked phase is split where the source point drifts farther than
        ``lock_radius_rel`` × the source scale from the piece's median, or where the
        foot's heading (for feet with two or more points) turns by more than
        ``lock_turn_deg``: a pivot or a shuffle gets new anchors, each a forced step.
        On CMU 01_01 stance feet drift by at most 0.15 × scale except in its turn on the
        spot (0.44–0.66, while the feet turn by 180°); the Mesh2Motion walks' stance
        feet slide by up to 0.25 without turning.
    lock_blend : float
        Seconds over which a foot target leaves a pinned phase for the source's
        trajectory (and rejoins it before the next).
    swing_clearance_rel : float
        Least swing height between two contact phases of a foot, × the robot's leg
        length, as a sine arch (0: the source's swing as it is).
    flat_foot_weight : float
        Orientation weight (per rad²) holding a foot flat while all its points are down.
    posture_weight : float
        Weight of staying near the reference pose, m² per rad² (resolves redundancy).
    ik_iters : int
        Levenberg–Marquardt steps per frame of the IK.
    velocity_limit : float
        Joint speed bound (rad/s or m/s) for the optimiser.
    self_collision : bool
        Keep the robot's collision geoms apart (optimiser).
    smoothness_hz : float
        Cut-off of the optimiser's smoothness term (Hz).
    window, overlap : int
        The optimiser's windows (frames; :mod:`retarget.windows`).
    iterations : int
        Gauss–Newton iterations per window.
    unreachable_rel : float
        A frame is unreachable when its worst keypoint error exceeds this × the robot's
        leg length.
    qpos_ref : (nq,) float, optional
        The robot's standing reference pose (default :func:`retarget.scale.reference_qpos`).
    progress : bool
        tqdm progress bars.
    """

    solver: str = "auto"
    fps: float | None = None
    in_place: str = "auto"
    contact_height_rel: float = 0.06
    contact_speed_rel: float = 2.0
    min_phase: float = 0.07
    foot_lock: bool = True
    lock_radius_rel: float = 0.5
    lock_turn_deg: float = 30.0
    lock_blend: float = 0.1
    swing_clearance_rel: float = 0.1
    flat_foot_weight: float = 1.0
    posture_weight: float = 1e-3
    ik_iters: int = 30
    velocity_limit: float = 25.0
    self_collision: bool = True
    smoothness_hz: float = 6.0
    window: int = 128
    overlap: int = 16
    iterations: int = 5
    unreachable_rel: float = 0.15
    qpos_ref: tuple[float, ...] | None = None
    progress: bool = False

    def __post_init__(self) -> None:
        if self.solver not in SOLVERS:
            raise InputError(f"solver must be one of {SOLVERS}, got {self.solver!r}")
        if self.in_place not in IN_PLACE:
            raise InputError(f"in_place must be one of {IN_PLACE}, got {self.in_place!r}")
        for name in (
            "contact_height_rel",
            "contact_speed_rel",
            "min_phase",
            "lock_radius_rel",
            "lock_turn_deg",
            "lock_blend",
            "swing_clearance_rel",
            "flat_foot_weight",
            "posture_weight",
            "velocity_limit",
            "smoothness_hz",
            "unreachable_rel",
        ):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise InputError(f"RetargetOptions.{name} must be a finite number >= 0, got {v!r}")
        if self.fps is not None and (not np.isfinite(self.fps) or self.fps <= 0):
            raise InputError(f"RetargetOptions.fps must be > 0, got {self.fps!r}")
        if not isinstance(self.ik_iters, int) or self.ik_iters < 1:
            raise InputError(f"RetargetOptions.ik_iters must be an int >= 1, got {self.ik_iters!r}")
        if self.qpos_ref is not None:
            object.__setattr__(self, "qpos_ref", tuple(float(x) for x in self.qpos_ref))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# --------------------------------------------------------------------------- source


def _as_motion(source: Any) -> Any:
    from act_phys.motion import Motion

    if isinstance(source, Motion):
        return source
    if isinstance(source, tuple) and len(source) in (2, 3):
        jm, qpos = source[0], source[1]
        fps = float(source[2]) if len(source) == 3 else 30.0
        if not hasattr(jm, "to_motion"):
            raise InputError("a (joint_map, qpos[, fps]) source needs an mjcf.JointMap first")
        return jm.to_motion(np.asarray(qpos, dtype=np.float64), fps)
    raise InputError(
        f"to_robot needs a Motion or a (JointMap, qpos[, fps]) tuple, got {type(source).__name__}"
    )


@dataclass(frozen=True)
class SourceContacts:
    """Contacts detected on the source, per mapped foot point and per foot.

    Attributes
    ----------
    points : (T, K) bool
        Per foot point (the map's points on foot bodies), ``point_index`` gives them.
    point_index : (K,) int
        Index of each foot point in the map's points.
    point_foot : (K,) int
        Which foot each belongs to.
    feet : (T, F) bool
        A foot is in contact when any of its points is.
    """

    points: NDArray[np.bool_]
    point_index: NDArray[np.int64]
    point_foot: NDArray[np.int64]
    feet: NDArray[np.bool_]


def source_contacts(
    positions: Array,
    fps: float,
    scale: float,
    *,
    height_rel: float = 0.06,
    speed_rel: float = 0.5,
    min_phase: float = 0.07,
) -> NDArray[np.bool_]:
    """Contact flags ``(T, K)`` of source points ``positions (T, K, 3)`` (Z up, m).

    A point is down while it stays within ``height_rel · scale`` of its own
    5th-percentile height (gaps of at most ``min_phase`` seconds closed). Each such
    phase is then trimmed at both ends while the point moves horizontally faster than
    ``speed_rel · scale`` per second (arriving and leaving feet), and phases left no
    longer than ``min_phase`` are dropped. The interior of a phase is kept even where
    the point slides: an animated stance foot that shuffles is still a stance foot, and
    the foot lock of :func:`prepare` then holds it still.
    """
    X = np.asarray(positions, dtype=np.float64)
    T, K = X.shape[0], X.shape[1]
    if T == 0:
        return np.zeros((0, K), dtype=bool)
    low = np.percentile(X[..., 2], 5.0, axis=0)
    near = X[..., 2] - low[None] <= height_rel * scale
    if T > 1:
        v = np.gradient(X[..., :2], 1.0 / fps, axis=0)
        fast = np.linalg.norm(v, axis=-1) > speed_rel * scale
    else:
        fast = np.zeros_like(near)
    n = round(min_phase * fps)
    out = np.zeros((T, K), dtype=bool)
    for k in range(K):
        c = _close_gaps(near[:, k], n)
        for a, e in _runs(c):
            while a < e and fast[a, k]:
                a += 1
            while e > a and fast[e - 1, k]:
                e -= 1
            if e - a > n:
                out[a:e, k] = True
    return out


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """(start, stop) of every run of True."""
    m = np.concatenate(([False], np.asarray(mask, bool), [False])).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _close_gaps(mask: NDArray[np.bool_], n: int) -> NDArray[np.bool_]:
    """Fill runs of False of at most ``n`` frames that lie between two runs of True."""
    out = np.asarray(mask, bool).copy()
    runs = _runs(out)
    for (_, e0), (a1, _) in itertools.pairwise(runs):
        if a1 - e0 <= n:
            out[e0:a1] = True
    return out


# --------------------------------------------------------------------------- problem


@dataclass
class RetargetProblem:
    """Everything :func:`to_robot` derives before solving (exposed for tests, benchmarks
    and other solvers).

    Attributes
    ----------
    model, mapping, fit (:class:`~retarget.scale.ScaleFit`), fps
    points : PointSet
        The solved points: the map's points, then the orientation helper points.
    targets : (T, P', 3) float
        Robot-world targets of ``points``.
    weights : (T, P') float
        Per frame (a foot's orientation weight rises while it stands flat).
    n_keypoints : int
        The first ``n_keypoints`` points are the map's.
    raw_targets : (T, P, 3) float
        Keypoint targets before foot locking.
    contacts : SourceContacts
    foot_bodies : (F,) int
    phase_splits : list of set of int
        Per foot, frames where a contact phase gets a new anchor (a lock was split).
    standing_height : (P,) float
        Height of each foot point above its foot's sole at the reference pose (NaN off
        the feet).
    qpos_init : (T, nq) float
        The solver's start (root from the targets, joints at the reference pose).
    info : dict
    """

    model: mujoco.MjModel
    mapping: Mapping
    fit: ScaleFit
    fps: float
    points: PointSet
    targets: Array
    weights: Array
    n_keypoints: int
    raw_targets: Array
    contacts: SourceContacts
    foot_bodies: NDArray[np.int64]
    phase_splits: list[set[int]]
    standing_height: Array
    qpos_init: Array
    info: dict[str, Any]

    @property
    def num_frames(self) -> int:
        return int(self.targets.shape[0])

    @property
    def foot_names(self) -> tuple[str, ...]:
        return tuple(f.robot for f in self.mapping.feet)


def _body_depth_below(model: mujoco.MjModel, body: int, top: int) -> int | None:
    """Generations from ``top`` down to ``body`` (None if ``body`` is not below ``top``)."""
    d = 0
    b = body
    while b != top:
        if b == 0:
            return None
        b = int(model.body_parentid[b])
        d += 1
    return d


def _advance(
    X: Array, root: int, feet_X: Array, fps: float, scale: float, opt: RetargetOptions, info: dict
) -> Array:
    """Give a treadmill clip the root velocity that stops its stance feet (see module)."""
    T = X.shape[0]
    info["in_place"] = "kept"
    if opt.in_place == "keep" or T < 3 or feet_X.shape[1] == 0:
        return X
    v = np.gradient(feet_X[..., :2], 1.0 / fps, axis=0)  # (T, K, 2)
    low = np.percentile(feet_X[..., 2], 5.0, axis=0)
    down = feet_X[..., 2] - low[None] <= opt.contact_height_rel * scale
    if not np.any(down):
        return X
    belt = np.median(v[down], axis=0)  # (2,) stance-foot velocity, m/s
    root_travel = float(np.linalg.norm(X[-1, root, :2] - X[0, root, :2]))
    duration = (T - 1) / fps
    belt_travel = float(np.linalg.norm(belt)) * duration
    treadmill = belt_travel > 0.1 * scale and root_travel < 0.25 * belt_travel
    if opt.in_place == "auto" and not treadmill:
        return X
    if opt.in_place == "advance" or treadmill:
        t = np.arange(T) / fps
        shift = np.zeros((T, 1, 3))
        shift[:, 0, :2] = -belt[None] * t[:, None]
        info["in_place"] = f"advanced at {float(np.linalg.norm(belt)):.3f} source m/s"
        info["in_place_velocity"] = (-belt).tolist()
        return X + shift
    return X


def prepare(
    source: Any,
    model: mujoco.MjModel,
    mapping: Mapping,
    options: RetargetOptions | None = None,
) -> RetargetProblem:
    """Steps 1–4 of the module docstring: the targets, weights, contacts and start."""
    opt = options if options is not None else RetargetOptions()
    motion = _as_motion(source)
    if opt.fps is not None and abs(opt.fps - motion.fps) > 1e-9:
        motion = motion.resample(opt.fps)
    if motion.translations is not None:
        motion = motion.fold_translations()
    sk = motion.skeleton
    if not isinstance(model, mujoco.MjModel):
        raise InputError(f"robot model must be a mujoco.MjModel, got {type(model).__name__}")
    mapping.validate(skeleton=sk, model=model)
    info: dict[str, Any] = {"source": motion.name, "source_frames": motion.num_frames}
    q_ref = None if opt.qpos_ref is None else np.asarray(opt.qpos_ref)
    fit = fit_scale(sk, model, mapping, qpos_ref=q_ref)
    P = len(mapping.points)

    # -- source positions of the map's points and the feet's source points
    fk = motion.fk()
    allpos = np.concatenate((fk[1], motion.end_site_positions(fk)), axis=1)
    node = np.array([source_point_index(sk, p.source) for p in mapping.points])
    X = allpos[:, node]
    foot_nodes = [
        np.array([source_point_index(sk, s) for s in f.source], np.int64) for f in mapping.feet
    ]
    up_s = axis_vector(mapping.source.up)
    # Floor along the source's up axis.
    if mapping.feet:
        all_feet = np.concatenate(foot_nodes)
        lowest = np.min(allpos[:, all_feet] @ up_s, axis=1)
    else:
        lowest = np.min(X @ up_s, axis=1)
    floor = source_floor(lowest) if mapping.source.floor == "auto" else float(mapping.source.floor)
    info["source_floor_m"] = floor
    X = X - floor * up_s
    feet_X = (allpos[:, np.concatenate(foot_nodes)] if mapping.feet else X[:, :0]) - floor * up_s
    # Work in a Z-up copy for the in-place and contact tests (the alignment's up part).
    R = fit.rotation
    Xz = X @ R.T
    feet_z = feet_X @ R.T
    scale_src = float(sk.scale)
    Xz_adv = _advance(Xz, fit.root, feet_z, motion.fps, scale_src, opt, info)
    shift = Xz_adv - Xz  # (T, 1|P, 3) horizontal shift in the robot-aligned frame
    X = X + shift @ R  # back into the source frame (R is orthogonal)
    feet_z = feet_z + shift[:, :1]

    # -- targets
    R_pts = source_rotations_world(fk[0], sk, [p.source for p in mapping.points])
    targets = compose_targets(fit, mapping, X, R_pts)

    # -- foot points: map points on a foot body (or below it), their standing heights
    pts = mapping.robot_points(model)
    foot_bodies = np.array(
        [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f.robot) for f in mapping.feet],
        np.int64,
    )
    d = mujoco.MjData(model)
    d.qpos[:] = fit.qpos_ref
    mujoco.mj_kinematics(model, d)
    geoms = collision_geoms(model)
    # A foot point is on the foot body (or below it) and follows one of the foot's
    # source contact points (a quadruped's knee on its calf is not one).
    point_foot = np.full(P, -1, np.int64)
    for k in range(P):
        for fi, fb in enumerate(foot_bodies):
            below = _body_depth_below(model, int(pts.bodies[k]), int(fb)) is not None
            if below and mapping.points[k].source in mapping.feet[fi].source:
                point_foot[k] = fi
    standing = np.full(P, np.nan)
    for fi, fb in enumerate(foot_bodies):
        sub = [
            g
            for g in geoms
            if _body_depth_below(model, int(model.geom_bodyid[g]), int(fb)) is not None
        ]
        if not sub:
            raise MappingError(
                f"foot body {mapping.feet[fi].robot!r} has no collision geometry to stand on"
            )
        sole = float(np.min(geom_lowest_z(model, d, np.asarray(sub))))
        for kf in np.flatnonzero(point_foot == fi):
            standing[kf] = float(fit.robot_ref[kf, 2] - sole)
    fidx = np.flatnonzero(point_foot >= 0)

    # -- contacts per foot point, from the source point each one follows
    c_pts = source_contacts(
        Xz_adv[:, fidx],
        motion.fps,
        scale_src,
        height_rel=opt.contact_height_rel,
        speed_rel=opt.contact_speed_rel,
        min_phase=opt.min_phase,
    )
    F = len(mapping.feet)
    c_feet = np.zeros((motion.num_frames, F), dtype=bool)
    for i, kf in enumerate(fidx):
        c_feet[:, point_foot[kf]] |= c_pts[:, i]
    # A foot with no mapped point on it decides its contacts from its source points.
    for fi in range(F):
        if not np.any(point_foot == fi):
            c_f = source_contacts(
                feet_z[:, _foot_slice(foot_nodes, fi)],
                motion.fps,
                scale_src,
                height_rel=opt.contact_height_rel,
                speed_rel=opt.contact_speed_rel,
                min_phase=opt.min_phase,
            )
            c_feet[:, fi] = np.any(c_f, axis=1)
    contacts = SourceContacts(c_pts, fidx.astype(np.int64), point_foot[fidx], c_feet)

    # -- vertical: stand the feet on the floor in contact frames
    if len(fidx):
        gap = standing[fidx][None, :] - targets[:, fidx, 2]  # (T, K)
        sel = gap[c_pts] if np.any(c_pts) else gap.min(axis=0, keepdims=True).ravel()
        dz = float(np.median(sel))
    else:
        dz = float(-np.percentile(targets[..., 2].min(axis=1), 5.0))
    targets[..., 2] += dz
    info["target_lift_m"] = dz
    raw = targets.copy()

    # -- foot lock: pin targets through each contact phase of each foot point
    splits: list[set[int]] = [set() for _ in mapping.feet]
    if opt.foot_lock:
        radius = opt.lock_radius_rel * scale_src * fit.uniform
        n_blend = max(1, round(opt.lock_blend * motion.fps))
        # A foot with two or more points has a heading (first point to the farthest
        # other, e.g. ankle to toe): a foot turning on the spot is a pivot.
        headings: dict[int, Array] = {}
        for fi in range(F):
            ks = [int(k) for k in fidx if point_foot[k] == fi]
            if len(ks) >= 2:
                far = max(
                    ks[1:],
                    key=lambda j: float(np.linalg.norm(fit.robot_ref[j] - fit.robot_ref[ks[0]])),
                )
                v = targets[:, far, :2] - targets[:, ks[0], :2]
                headings[fi] = np.arctan2(v[:, 1], v[:, 0])
        turn = np.radians(opt.lock_turn_deg)
        for i, kf in enumerate(fidx):
            k = int(kf)
            free = targets[:, k].copy()  # the unlocked trajectory, for the blends
            runs = _runs(c_pts[:, i])
            for a, e in runs:
                hd = headings.get(int(point_foot[k]))
                pieces = _drift_split(
                    targets[a:e, k, :2], radius, None if hd is None else hd[a:e], turn
                )
                for a2, e2 in pieces:
                    seg = slice(a + a2, a + e2)
                    targets[seg, k, :2] = np.median(targets[seg, k, :2], axis=0)
                    targets[seg, k, 2] = standing[k]
                    if a2 > 0:  # a new anchor: the foot's contact phase is split here
                        splits[int(point_foot[k])].add(a + a2)
            # Leave and rejoin the source's trajectory smoothly around each phase (a
            # jump from the pinned point to where the source foot has slid to would be
            # a jerk spike): smoothstep over ``lock_blend`` seconds of swing.
            for a, e in runs:
                for t0, t1, pinned, sign in ((e, e + n_blend, e - 1, 1), (a - n_blend, a, a, -1)):
                    for t in range(max(t0, 0), min(t1, len(c_pts))):
                        if c_pts[t, i]:
                            continue
                        x = (t - (e - 1)) / (n_blend + 1) if sign > 0 else (a - t) / (n_blend + 1)
                        w = x * x * (3 - 2 * x)  # 0 at the phase, 1 after the blend
                        targets[t, k] = (1 - w) * targets[pinned, k] + w * free[t]
    # Swing clearance: between two contact phases of a foot, its points rise at least
    # along a sine arch of height ``swing_clearance_rel`` × the robot's leg (a foot that
    # swings forward a centimetre above the floor scuffs; the source's higher swings are
    # left as they are).
    clear = opt.swing_clearance_rel * float(fit.leg_robot or 0.5)
    if clear > 0:
        for fi in range(F):
            ks = np.flatnonzero(point_foot == fi)
            runs = _runs(c_feet[:, fi])
            for (_, e0), (a1, _) in itertools.pairwise(runs):
                L = a1 - e0
                if L < 2:
                    continue
                arch = clear * np.sin(np.pi * (np.arange(L) + 1.0) / (L + 1.0))
                lift = np.min(targets[e0:a1, ks, 2] - standing[ks][None], axis=1)
                targets[e0:a1, ks, 2] += np.maximum(0.0, arch - lift)[:, None]
    # Nothing below the floor, in any frame.
    floor_min = np.where(point_foot >= 0, standing, 0.0)
    targets[..., 2] = np.maximum(targets[..., 2], np.where(np.isnan(floor_min), 0.0, floor_min))

    # -- orientation helpers
    # A foot whose points are all down stands flat: its orientation target becomes the
    # reference pose's (flat) turned to the source foot's heading, with at least
    # ``flat_foot_weight``. (Heel strike and toe off, with one point down, keep the
    # source's pitch.)
    T = motion.num_frames
    flat = np.zeros((T, F), dtype=bool)
    for fi in range(F):
        cols = [i for i, k in enumerate(fidx) if point_foot[k] == fi]
        if len(cols) >= 2:
            flat[:, fi] = np.all(c_pts[:, cols], axis=1)
    w_pos = np.broadcast_to(np.array([p.position_weight for p in mapping.points]), (T, P)).copy()
    lever = float(fit.leg_robot) if fit.leg_robot else 0.5
    o_idx = [k for k, p in enumerate(mapping.points) if p.orientation_weight > 0]
    helper_bodies, helper_local, helper_names, helper_w = [], [], [], []
    helper_t = []
    up_r = axis_vector(mapping.robot.up)
    for k in o_idx:
        b = int(pts.bodies[k])
        # At rest the (aligned) source frame maps onto the robot body's frame.
        R_t = R @ R_pts[:, k] @ fit.calibration[k]  # (T, 3, 3) body orientation targets
        w_t = np.full(T, mapping.points[k].orientation_weight)
        if point_foot[k] >= 0 and np.any(flat[:, point_foot[k]]):
            on = flat[:, point_foot[k]]
            R_ref = d.xmat[b].reshape(3, 3)
            R_t = R_t.copy()
            R_t[on] = _heading_only(R_t[on], R_ref, up_r)
            w_t[on] = np.maximum(w_t[on], opt.flat_foot_weight)
        w = w_t / (4.0 * lever * lever)
        for axis in range(3):
            for sgn in (1.0, -1.0):
                arm = np.zeros(3)
                arm[axis] = sgn * lever
                helper_bodies.append(b)
                helper_local.append(pts.local[k] + arm)
                helper_names.append(f"{pts.names[k]}:rot{'xyz'[axis]}{'+' if sgn > 0 else '-'}")
                helper_w.append(w)
                helper_t.append(targets[:, k] + R_t @ arm)
    if helper_bodies:
        helpers = PointSet(
            np.asarray(helper_bodies, np.int64), np.asarray(helper_local), tuple(helper_names)
        )
        all_pts = pts + helpers
        all_t = np.concatenate([targets, np.stack(helper_t, axis=1)], axis=1)
        weights = np.concatenate([w_pos, np.stack(helper_w, axis=1)], axis=1)
    else:
        all_pts, all_t, weights = pts, targets, w_pos

    # -- start: root from its target (and orientation), joints at the reference pose
    q0 = np.broadcast_to(fit.qpos_ref, (motion.num_frames, model.nq)).copy()
    ra = _root_adr(model)
    if ra is not None:
        k = fit.root
        if k in o_idx:
            R_root = R @ R_pts[:, k] @ fit.calibration[k]
        else:
            R_root = np.broadcast_to(np.eye(3), (motion.num_frames, 3, 3))
        q0[:, ra + 3 : ra + 7] = matrix_to_quat(R_root)
        q0[:, ra : ra + 3] = targets[:, k] - np.einsum("tij,j->ti", R_root, pts.local[k])
    info.update(
        {
            "frames": motion.num_frames,
            "fps": motion.fps,
            "scale": fit.summary(),
            "scale_notes": list(fit.notes),
            "contact_frames_pct": {
                f.robot: float(100.0 * c_feet[:, i].mean()) for i, f in enumerate(mapping.feet)
            },
        }
    )
    return RetargetProblem(
        model=model,
        mapping=mapping,
        fit=fit,
        fps=float(motion.fps),
        points=all_pts,
        targets=all_t,
        weights=weights,
        n_keypoints=P,
        raw_targets=raw,
        contacts=contacts,
        foot_bodies=foot_bodies,
        phase_splits=splits,
        standing_height=standing,
        qpos_init=q0,
        info=info,
    )


def _drift_split(
    xy: Array, radius: float, heading: Array | None = None, turn: float = np.inf
) -> list[tuple[int, int]]:
    """Split a contact phase ``xy (n, 2)`` into pieces that each stay within ``radius``
    of their median and, given the foot's ``heading (n,)`` (rad), turn by at most
    ``turn`` from the piece's first frame: a pivoting or shuffling foot gets a new
    anchor per piece."""
    out = []
    n = len(xy)
    a = 0
    while a < n:
        e = a + 1
        while e < n:
            med = np.median(xy[a : e + 1], axis=0)
            if np.max(np.linalg.norm(xy[a : e + 1] - med, axis=1)) > radius:
                break
            if heading is not None:
                d = np.angle(np.exp(1j * (heading[e] - heading[a])))
                if abs(d) > turn:
                    break
            e += 1
        out.append((a, e))
        a = e
    return out


def _heading_only(R_t: Array, R_ref: Array, up: Array) -> Array:
    """``R_ref`` (a flat standing pose) turned about ``up`` to the heading of each
    ``R_t (n, 3, 3)``: the heading is that of ``R_t R_refᵀ`` applied to a horizontal
    axis."""
    e1 = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = e1 - np.dot(e1, up) * up
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(up, e1)
    f = np.einsum("nij,jk,k->ni", R_t, R_ref.T, e1)
    psi = np.arctan2(f @ e2, f @ e1)
    K = np.array([[0, -up[2], up[1]], [up[2], 0, -up[0]], [-up[1], up[0], 0]])
    c, s = np.cos(psi)[:, None, None], np.sin(psi)[:, None, None]
    Rz = np.eye(3)[None] + s * K[None] + (1 - c) * (K @ K)[None]
    return Rz @ R_ref


def _foot_slice(foot_nodes: list[NDArray], fi: int) -> slice:
    start = int(sum(len(n) for n in foot_nodes[:fi]))
    return slice(start, start + len(foot_nodes[fi]))


def _root_adr(model: mujoco.MjModel) -> int | None:
    for j in range(model.njnt):
        if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE):
            return int(model.jnt_qposadr[j])
    return None


# --------------------------------------------------------------------------- solve


def _optimizer_available() -> bool:
    try:
        import retarget.refine  # noqa: F401
    except ModuleNotFoundError:
        return False
    return True


def contact_schedule(problem: RetargetProblem, qpos: Array) -> Any:
    """The source's foot contacts as a :class:`retarget.constraints.ContactSchedule` on
    ``qpos`` (the IK solution): per foot phase (split where a foot lock got a new
    anchor), the contact point is the foot's lowest geometry point at the phase's middle
    frame, anchored at its mean horizontal position over the phase, on the floor."""
    from act_phys.checks.base import CheckContext
    from act_phys.checks.contact import lowest_geometry
    from retarget.constraints import ContactSchedule

    model = problem.model
    ids = problem.foot_bodies
    c = problem.contacts.feet
    T, B = c.shape
    ctx = CheckContext(model, qpos, problem.fps, scale=problem.fit.leg_robot or 1.0)
    low = lowest_geometry(ctx, ids)
    R = ctx.xmat.reshape(T, -1, 3, 3)
    phase = np.full((T, B), -1, np.int64)
    local = np.zeros((T, B, 3))
    anchor = np.zeros((T, B, 3))
    k = 0
    for b in range(B):
        bid = int(ids[b])
        for a0, e0 in _runs(c[:, b]):
            cuts = sorted(x for x in problem.phase_splits[b] if a0 < x < e0)
            for a, e in itertools.pairwise([a0, *cuts, e0]):
                m = (a + e - 1) // 2
                loc = R[m, bid].T @ (low.point[m, b] - ctx.xpos[m, bid])
                x = ctx.xpos[a:e, bid] + np.einsum("tij,j->ti", R[a:e, bid], loc)
                phase[a:e, b] = k
                local[a:e, b] = loc
                anchor[a:e, b, :2] = x[:, :2].mean(axis=0)
                k += 1
    names = tuple(f.robot for f in problem.mapping.feet)
    pin = c.copy()
    return ContactSchedule(
        bodies=ids,
        in_contact=c.copy(),
        pin=pin,
        phase=phase,
        local=local,
        anchor=anchor,
        snap=pin.copy(),
        floor=0.0,
        names=names,
    )


def refine_robot(
    problem: RetargetProblem, qpos_init: Array, options: RetargetOptions | None = None
) -> tuple[Array, dict[str, Any]]:
    """Step 5's trajectory optimisation on the robot (:mod:`retarget.refine`'s problem
    plus joint velocity limits), started from ``qpos_init`` (the IK).

    Keypoints at σ = 1 % of the robot's leg length, closeness to the IK solution
    (weak), smoothness at ``smoothness_hz`` (of every acceleration: no smoothness
    target), the source's contact schedule (:func:`contact_schedule`), the floor at
    z = 0, joint limits, velocity limits and, with ``self_collision``, the robot's
    collision pairs kept apart. Returns the qpos and the solver's statistics.
    """
    from retarget.constraints import (
        ContactConstraint,
        FloorConstraint,
        GeometryPoints,
        PivotConstraint,
        VelocityLimits,
    )
    from retarget.optimize import Problem, SolverOptions
    from retarget.refine import Keypoints, RefineOptions, build_problem
    from retarget.windows import evaluate, solve_windows

    opt = options if options is not None else RetargetOptions()
    model = problem.model
    leg = float(problem.fit.leg_robot or 0.5)
    schedule = contact_schedule(problem, qpos_init)
    kp = Keypoints(problem.points, problem.targets, np.array(problem.weights))
    # The least-squares closeness: the reference is the per-frame IK, whose small
    # per-frame errors are no correction to keep sparse, and bench_retarget's numbers
    # (jerk, how long each robot stands in simulation) were measured with it.
    ropt = RefineOptions.least_squares(
        floor=0.0,
        scale=leg,
        smooth_cutoff_hz=opt.smoothness_hz,
        # The reference is the per-frame IK, whose accelerations are no motion to keep:
        # as the smoothness target they raised the jerk on bench_retarget (CMU -> G1
        # 215 -> 279 rad/s^3, fox 416 -> 452, horse 368 -> 433) and the horse fell in
        # simulation at 0.6 s instead of 1.1.
        smooth_relative=False,
        self_collision=opt.self_collision,
        anchors="input",
        reports=False,
        window=opt.window,
        overlap=opt.overlap,
        solver=SolverOptions(max_iterations=opt.iterations),
    )
    base, _ = build_problem(
        model, qpos_init, problem.fps, contacts=schedule, keypoints=kp, options=ropt
    )
    vmax = np.full(model.nv, np.inf)
    scalar = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
    for j in range(model.njnt):
        if int(model.jnt_type[j]) in scalar:
            vmax[int(model.jnt_dofadr[j])] = opt.velocity_limit
    # A robot's floor and contact geometry are its collision geoms: GeometryPoints'
    # default also takes every visual mesh vertex of bodies without collision geoms
    # (10,845 points on the G1 instead of 61), which only costs time.
    geom = GeometryPoints.from_model(
        model, bodies=np.unique(model.geom_bodyid[collision_geoms(model)])
    )
    cons_l: list[Any] = []
    for c in base.constraints:
        if isinstance(c, FloorConstraint):
            c = FloorConstraint(geom, c.floor, scale=c.scale)
        elif isinstance(c, ContactConstraint):
            c = c.with_geometry(geom)
        elif isinstance(c, PivotConstraint):
            continue  # its points index the model's geometry, not the collision geoms
        cons_l.append(c)
    cons = (*cons_l, VelocityLimits(model, vmax, problem.fps, scale=1e-3))
    prob = Problem(model, base.qpos, base.fps, base.terms, cons)
    bar = None
    if opt.progress:
        from tqdm import tqdm

        bar = tqdm(desc="optimise", unit="window", leave=False)

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.n = done
            bar.refresh()

    sol = solve_windows(
        prob,
        qpos_init,
        window=ropt.window,
        overlap=ropt.overlap,
        options=ropt.solver,
        progress=progress,
    )
    if bar is not None:
        bar.close()
    obj, viol = evaluate(prob, sol.qpos)
    info = {
        "status": sol.status,
        "iterations": int(sol.iterations),
        "objective": obj,
        "violation": viol,
        "contact_phases": len(schedule.phases()),
        "stats": {k: float(v) for k, v in sol.stats.items()},
    }
    return np.asarray(sol.qpos), info


def solve_ik_baseline(
    problem: RetargetProblem, options: RetargetOptions | None = None, *, raw: bool = False
) -> tuple[Array, Array, float]:
    """Per-frame IK on the problem's targets (``raw``: before foot locking).

    Returns qpos (T, nq), keypoint errors (T, P) and seconds.
    """
    opt = options if options is not None else RetargetOptions()
    targets = problem.targets.copy()
    if raw:
        targets[:, : problem.n_keypoints] = problem.raw_targets
    kin = MujocoKinematics(problem.model, problem.points, threads=1)
    res = solve_ik(
        problem.model,
        targets,
        problem.points,
        weights=problem.weights,
        qpos_init=problem.qpos_init,
        iters=opt.ik_iters,
        tol=1e-6,
        posture_weight=opt.posture_weight,
        qpos_ref=np.broadcast_to(problem.fit.qpos_ref, problem.qpos_init.shape),
        # Frames solved together as one batch: the start (root on its target, joints at
        # the reference pose) is close enough that warm-starting from the previous
        # frame gave the same solutions (CMU 01_01 on the G1) at a quarter of the speed.
        warm_start=False,
        kinematics=kin,
        progress=opt.progress,
    )
    kin.close()
    err = res.error[:, : problem.n_keypoints]
    return res.qpos, err, res.seconds


def keypoint_errors(problem: RetargetProblem, qpos: Array, targets: Array | None = None) -> Array:
    """Distance (T, P) of each map point to its target (m) on ``qpos``."""
    pts = problem.points
    P = problem.n_keypoints
    kin = MujocoKinematics(problem.model, pts, threads=1)
    p = kin.positions(qpos)[:, :P]
    kin.close()
    t = problem.targets[:, :P] if targets is None else targets
    return np.linalg.norm(p - t, axis=-1)


def to_robot(
    motion_or_model_qpos: Any,
    robot_model: mujoco.MjModel,
    mapping: Mapping,
    options: RetargetOptions | None = None,
) -> RobotMotion:
    """Retarget a motion onto a robot (the pipeline of the module docstring).

    Parameters
    ----------
    motion_or_model_qpos : Motion or (JointMap, qpos (T, nq), fps)
        The source motion.
    robot_model : mujoco.MjModel
        The robot (any MJCF; a floating base is expected for free-moving robots).
    mapping : Mapping
        From :func:`retarget.mapping.load_mapping` or
        :func:`retarget.automap.propose_mapping`.
    options : RetargetOptions, optional

    Returns
    -------
    RobotMotion
        With ``keypoint_error (T, P)``, ``contacts (T, F)`` and ``info`` holding the
        scale fit, contact shares, in-place handling, unreachable frames, solver and
        timings.

    Raises
    ------
    MappingError
        The map names bodies, sites or joints that do not exist (listing those that do).
    InputError
        Bad options or source type.
    """
    opt = options if options is not None else RetargetOptions()
    t0 = time.perf_counter()
    problem = prepare(motion_or_model_qpos, robot_model, mapping, opt)
    t_prep = time.perf_counter() - t0
    solver = opt.solver
    if solver == "auto":
        solver = "optimize" if _optimizer_available() else "ik"
    if solver == "optimize" and not _optimizer_available():
        raise InputError("solver='optimize' needs retarget.refine (the trajectory optimiser)")
    qpos, err, t_ik = solve_ik_baseline(problem, opt)
    info = dict(problem.info)
    info["solver"] = "ik"
    info["seconds"] = {"prepare": t_prep, "ik": t_ik}
    if solver == "optimize":
        t1 = time.perf_counter()
        qpos, info["optimizer"] = refine_robot(problem, qpos, opt)
        info["seconds"]["optimize"] = time.perf_counter() - t1
        info["solver"] = "optimize"
        err = keypoint_errors(problem, qpos)
    info["seconds"]["total"] = time.perf_counter() - t0
    leg = problem.fit.leg_robot or 1.0
    worst = np.nanmax(err, axis=1) if err.shape[1] else np.zeros(len(err))
    bad = np.flatnonzero(worst > opt.unreachable_rel * leg)
    info["unreachable_frames"] = bad.tolist()
    info["unreachable_threshold_m"] = opt.unreachable_rel * leg
    info["keypoint_error_mean_m"] = float(np.nanmean(err)) if err.size else 0.0
    info["options"] = opt.to_dict()
    info["mapping_notes"] = list(mapping.notes)
    return RobotMotion.from_qpos(
        robot_model,
        qpos,
        problem.fps,
        keypoint_error=err,
        keypoint_names=tuple(p.source + "->" + p.robot for p in mapping.points),
        contacts=problem.contacts.feet,
        foot_names=problem.foot_names,
        info=info,
    )
