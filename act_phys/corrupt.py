"""Inject known physical artifacts into a clean motion, with exact frame-level labels.

This is how act-phys proves its checks right (``benchmarks/bench_detection.py``) and how
a user tests their own pipeline: take a clip that is physically fine, corrupt it by a
known amount over known frames, and see whether the checks find exactly that.

Everything works on a MuJoCo model plus a qpos trajectory, so robots are corrupted as
readily as characters built by ``mjcf.build``; :func:`inject_motion` is the
:class:`~act_phys.motion.Motion`-level convenience. Distances are in m, angles in rad,
the world is Z-up and the floor is the plane ``z = floor`` (0 unless told).

Artifacts and their ground truth (``Labels.series`` is the per-frame injected magnitude,
``Labels.mask`` the frames it affects):

``skate``
    A stance foot is dragged horizontally by ``magnitude`` m over one stance phase. A
    stance phase is a run of at least three frames in which, in the clean clip, the
    body is planted (its lowest geometry within the contact height of the floor, its
    contact point moving vertically no faster than the skate speed) and its contact
    point slides slower than the skate speed (the thresholds of
    :class:`~act_phys.checks.CheckOptions`). Only that foot slides: the joints of its
    leg chain (the body and its ancestors up to, not including, the first branching
    body or the root) are solved by damped least squares on ``mj_jac`` so the foot's
    pose is its clean pose translated by the drag offset ``o(t)`` (position of a body-
    fixed contact point and orientation, 6-D; 3-D when the chain has fewer than six
    dofs). The drag grows from 0 to ``magnitude`` over the phase with the speed profile
    of :func:`envelope` (ramps in and out), is held while the foot is still on the
    ground, and goes back to 0 over the next swing (frames with the clean foot above the
    contact height), where moving a foot is not skating; with no swing after the phase
    it is held to the end. Labels: ``series`` is the horizontal slide of the contact
    point per frame (m/frame) caused by the injection, measured on the solved poses by
    the same central difference the contact check uses; ``mask`` is the frames in which
    the foot is planted and that slide is non-zero. The foot's height is unchanged
    (to the solver's tolerance, reported as ``details["ik_max_error_m"]``), so its
    contact frames are the clean clip's.

``penetrate``
    The root is lowered by ``magnitude`` m (times the envelope) over the frame range.
    Labels: ``series`` is the depth of the lowest geometry below the floor,
    ``max(0, h(t) - c(t))`` with ``h`` the lowering and ``c`` the clean clearance (the
    lowest geometry of every moving body above the floor, as the ground check measures
    it); ``mask`` the frames of the range where that depth is positive.

``float``
    The root is raised by ``magnitude`` m over a frame range (by default the longest
    grounded run: frames in which some body's lowest geometry is within the contact
    height of the floor in the clean clip). Labels: ``mask`` the frames of the range
    that are grounded in the clean clip and end up above the floor; ``series`` the gap
    ``h(t) + c(t)`` there.

``limit``
    A hinge or ball joint is pushed ``magnitude`` rad past its range: the joint blends
    from its clean value towards ``bound + magnitude`` with the envelope (a hinge
    towards the bound nearer to its clean values over the range; a ball joint keeps its
    clean rotation axis and its angle goes to ``cone + magnitude``). Labels: ``series``
    the excess beyond the range, exactly ``magnitude`` where the envelope is 1;
    ``mask`` where it is positive.

``selfpen``
    A distal body (a limb end: the end of a chain of single-child bodies, preferably
    not a contact body) is driven into a non-adjacent trunk body (one whose subtree
    holds at least two limb ends) that MuJoCo's collision filter lets it touch: the
    limb's chain joints are solved (damped Newton on the signed geom distance of
    ``mj_geomDistance``) so that the pair's distance blends from its clean value to
    ``-magnitude`` with the envelope. Labels: ``series`` the pair's penetration depth
    measured by ``mj_geomDistance`` on the result, ``mask`` where it is positive. Other
    body pairs the moved limb may touch are not labelled.

``jitter``
    Zero-mean Gaussian noise of standard deviation ``magnitude`` (times the envelope)
    is added independently per frame and dof: on hinge/ball joints in rad (in the
    tangent space, ``mj_integratePos``), or on the root position in m (the free joint's
    translation). The target is ``joint`` (a MuJoCo or skeleton joint), else the joints
    of ``body``, else every hinge and ball joint. Labels: ``series`` the noise standard
    deviation per frame, ``mask`` where it is positive; ``details["realized_rms"]`` the
    per-frame RMS of the noise actually drawn.

Ramps: every artifact switches on and off over ``ramp`` frames (default 3, 0.1 s at
30 fps) by a sin² profile (:func:`envelope`), so it looks like a real glitch rather than
a step. The ramp frames are labelled with their own (smaller) magnitude, so a
benchmark can tell a miss from a frame below a check's tolerance.
"""

from __future__ import annotations

import copy
import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys._atomic import atomic_path
from act_phys.checks.base import CheckContext, CheckOptions, model_scale
from act_phys.checks.contact import (
    contact_point_velocity,
    lowest_geometry,
    physical_bodies,
    resolve_contact_bodies,
)
from act_phys.errors import FormatError, InputError, SolverError

__all__ = [
    "ARTIFACTS",
    "LABELS_FORMAT",
    "Injected",
    "Labels",
    "envelope",
    "inject",
    "inject_motion",
]

#: Artifact names, in the order the docs and the benchmark list them.
ARTIFACTS = ("skate", "penetrate", "float", "limit", "selfpen", "jitter")
LABELS_FORMAT = "act-phys-labels"
_VERSION = 1
#: Name of the per-frame series of each artifact.
SERIES_NAMES = {
    "skate": "slide_m_per_frame",
    "penetrate": "depth_m",
    "float": "gap_m",
    "limit": "excess_rad",
    "selfpen": "depth_m",
    "jitter": "noise_std",
}
#: Shortest stance phase a foot can be dragged over, frames.
MIN_PHASE = 3

_FREE = int(mujoco.mjtJoint.mjJNT_FREE)
_BALL = int(mujoco.mjtJoint.mjJNT_BALL)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)


# ====================================================================== labels


def _jsonable(x: Any) -> Any:
    """Plain JSON types (numpy scalars and arrays to Python numbers and lists)."""
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else None
    return x


@dataclass(frozen=True, eq=False)
class Labels:
    """Ground truth of one injected artifact.

    Attributes
    ----------
    artifact : one of :data:`ARTIFACTS`
    magnitude : the requested size, SI (``unit``)
    unit : "m" or "rad"
    fps : frames per second of the clip
    mask : (T,) bool, frames the artifact affects (see the module docstring per artifact)
    series : (T,) float, the injected magnitude per frame (0 outside ``mask``), in
        ``unit`` (``slide_m_per_frame`` is m per frame)
    series_name : what ``series`` is (:data:`SERIES_NAMES`)
    frames : (start, stop) half-open range of frames that were modified
    bodies : MuJoCo bodies the artifact is about (the dragged foot, the penetrating
        bodies, the limb and trunk body of a self-penetration, ...)
    joints : MuJoCo joints that were changed
    seed : random seed used
    ramp : ramp length, frames
    details : JSON-ready extras (direction, phases, solver residuals, clean clearance)
    """

    artifact: str
    magnitude: float
    unit: str
    fps: float
    mask: NDArray[np.bool_]
    series: NDArray[np.float64]
    series_name: str
    frames: tuple[int, int]
    bodies: tuple[str, ...] = ()
    joints: tuple[str, ...] = ()
    seed: int = 0
    ramp: int = 0
    details: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.artifact not in ARTIFACTS:
            raise InputError(f"unknown artifact {self.artifact!r}; artifacts: {list(ARTIFACTS)}")
        mask = np.asarray(self.mask, dtype=bool).reshape(-1)
        series = np.asarray(self.series, dtype=np.float64).reshape(-1)
        if mask.shape != series.shape:
            raise InputError(
                f"labels mask has {mask.shape[0]} frames but series has {series.shape[0]}"
            )
        if not np.all(np.isfinite(series)):
            raise InputError("labels series must be finite")
        T = mask.shape[0]
        start, stop = (int(v) for v in self.frames)
        if not 0 <= start <= stop <= T:
            raise InputError(f"labels frames ({start}, {stop}) outside 0..{T}")
        mask.setflags(write=False)
        series.setflags(write=False)
        object.__setattr__(self, "mask", mask)
        object.__setattr__(self, "series", series)
        object.__setattr__(self, "frames", (start, stop))
        object.__setattr__(self, "magnitude", float(self.magnitude))
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "ramp", int(self.ramp))
        object.__setattr__(self, "bodies", tuple(str(b) for b in self.bodies))
        object.__setattr__(self, "joints", tuple(str(j) for j in self.joints))
        object.__setattr__(self, "details", _jsonable(dict(self.details)))

    @property
    def num_frames(self) -> int:
        return int(self.mask.shape[0])

    @property
    def labelled_frames(self) -> NDArray[np.int64]:
        """Indices of the frames in ``mask``."""
        return np.flatnonzero(self.mask)

    def to_dict(self) -> dict[str, Any]:
        """The JSON-ready dict (see :meth:`to_json`)."""
        return {
            "format": LABELS_FORMAT,
            "version": _VERSION,
            "artifact": self.artifact,
            "magnitude": self.magnitude,
            "unit": self.unit,
            "fps": self.fps,
            "frames": list(self.frames),
            "ramp": self.ramp,
            "seed": self.seed,
            "bodies": list(self.bodies),
            "joints": list(self.joints),
            "series_name": self.series_name,
            "mask": [bool(x) for x in self.mask],
            "series": [float(x) for x in self.series],
            "details": self.details,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, path: str | None = None) -> Labels:
        """Rebuild labels from :meth:`to_dict` output; bad input raises FormatError."""
        if not isinstance(d, Mapping) or d.get("format") != LABELS_FORMAT:
            raise FormatError(f"not an {LABELS_FORMAT} document", path=path)
        if d.get("version") != _VERSION:
            raise FormatError(f"unsupported labels version {d.get('version')!r}", path=path)
        try:
            return cls(
                artifact=d["artifact"],
                magnitude=d["magnitude"],
                unit=d["unit"],
                fps=d["fps"],
                mask=np.asarray(d["mask"], dtype=bool),
                series=np.asarray(d["series"], dtype=np.float64),
                series_name=d["series_name"],
                frames=tuple(d["frames"]),  # type: ignore[arg-type]
                bodies=tuple(d.get("bodies", ())),
                joints=tuple(d.get("joints", ())),
                seed=d.get("seed", 0),
                ramp=d.get("ramp", 0),
                details=d.get("details", {}),
            )
        except KeyError as exc:
            raise FormatError(f"labels lack the key {exc.args[0]!r}", path=path) from None
        except (InputError, TypeError, ValueError) as exc:
            raise FormatError(f"bad labels: {exc}", path=path) from None

    def to_json(self, path: str | os.PathLike[str] | None = None, *, indent: int = 1) -> str:
        """JSON text; written atomically to ``path`` when given. Floats are written with
        Python's shortest round-trip repr, so :meth:`from_json` restores them exactly."""
        text = json.dumps(self.to_dict(), indent=indent, allow_nan=False)
        if path is not None:
            with atomic_path(path) as tmp:
                tmp.write_text(text + "\n", encoding="utf-8")
        return text

    @classmethod
    def from_json(cls, path_or_text: str | os.PathLike[str]) -> Labels:
        """Labels from a JSON file path or JSON text."""
        text = str(path_or_text)
        where = None
        if not text.lstrip().startswith("{"):
            p = Path(path_or_text)
            if not p.is_file():
                raise FormatError("no such file", path=p)
            where = str(p)
            text = p.read_text(encoding="utf-8")
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FormatError(f"invalid JSON: {exc.msg}", path=where, line=exc.lineno) from None
        return cls.from_dict(d, path=where)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Labels):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True, eq=False)
class Injected:
    """A corrupted trajectory: ``qpos`` (T, nq) on the same model, and its ``labels``."""

    qpos: NDArray[np.float64]
    labels: Labels


# ====================================================================== helpers


def envelope(num_frames: int, start: int, stop: int, ramp: int) -> NDArray[np.float64]:
    """(T,) weight of an artifact over frames ``start:stop`` with sin² ramps.

    1 on the plateau, 0 outside the range; the ramp frames inside the range rise as
    ``sin²(π/2 · k/(r+1))``, ``k = 1..r``, and fall symmetrically, so the weight is
    never a step. ``r`` is ``ramp`` clipped to fit twice into the range.
    """
    w = np.zeros(int(num_frames))
    n = int(stop) - int(start)
    if n <= 0:
        return w
    r = max(0, min(int(ramp), (n - 1) // 2))
    k = np.arange(n)
    if r:
        up = np.minimum((k + 1) / (r + 1), 1.0)
        down = np.minimum((n - k) / (r + 1), 1.0)
        e = np.sin(0.5 * np.pi * np.minimum(up, down)) ** 2
    else:
        e = np.ones(n)
    w[start:stop] = e
    return w


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Maximal runs of True as half-open (start, stop) pairs."""
    m = np.concatenate(([False], np.asarray(mask, bool), [False]))
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _names(model: mujoco.MjModel, obj: mujoco.mjtObj, n: int) -> list[str]:
    return [mujoco.mj_id2name(model, obj, i) or "" for i in range(n)]


def _body_id(model: mujoco.MjModel, name: str, joint_map: Any, valid: Sequence[str]) -> int:
    """Body id of a MuJoCo body name (or a skeleton joint name through ``joint_map``)."""
    b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, str(name))
    if b < 0 and joint_map is not None:
        try:
            b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, joint_map.body_name(str(name)))
        except Exception:
            b = -1
    if b <= 0 or (valid and model.body(b).name not in valid):
        raise InputError(f"unknown body {name!r}; valid bodies: {list(valid)}")
    return int(b)


def _free_joint(model: mujoco.MjModel, artifact: str) -> int:
    """Id of the root's free joint (the first one); InputError without."""
    for j in range(model.njnt):
        if int(model.jnt_type[j]) == _FREE:
            return j
    raise InputError(f"{artifact} moves the root, but this model has no free joint")


def _ancestors(model: mujoco.MjModel, b: int) -> list[int]:
    out = []
    p = int(model.body_parentid[b])
    while p > 0:
        out.append(p)
        p = int(model.body_parentid[p])
    return out


def _children_count(model: mujoco.MjModel) -> NDArray[np.int64]:
    return np.bincount(model.body_parentid[1:], minlength=model.nbody).astype(np.int64)


def chain(model: mujoco.MjModel, body: int) -> list[int]:
    """The limb chain of ``body``: it and its ancestors up to, not including, the first
    branching body (more than one child) or the body that carries a free joint."""
    children = _children_count(model)
    out = [int(body)]
    b = int(body)
    while True:
        if _has_free(model, b):
            out.pop()
            break
        p = int(model.body_parentid[b])
        if p <= 0 or children[p] != 1 or _has_free(model, p):
            break
        out.append(p)
        b = p
    return out


def _has_free(model: mujoco.MjModel, b: int) -> bool:
    adr, num = int(model.body_jntadr[b]), int(model.body_jntnum[b])
    return any(int(model.jnt_type[j]) == _FREE for j in range(adr, adr + max(num, 0)))


def _chain_dofs(
    model: mujoco.MjModel, bodies: Sequence[int]
) -> tuple[NDArray[np.int64], list[str]]:
    """Dofs (and joint names) of the non-free joints on ``bodies``."""
    dofs: list[int] = []
    names: list[str] = []
    for b in bodies:
        adr, num = int(model.body_jntadr[b]), int(model.body_jntnum[b])
        for j in range(adr, adr + max(num, 0)):
            t = int(model.jnt_type[j])
            if t == _FREE:
                continue
            n = {_BALL: 3, _HINGE: 1, _SLIDE: 1}[t]
            d = int(model.jnt_dofadr[j])
            dofs.extend(range(d, d + n))
            names.append(model.joint(j).name or f"joint{j}")
    return np.asarray(sorted(dofs), dtype=np.int64), names


def _check_frames(frames: Any, T: int) -> tuple[int, int] | None:
    if frames is None:
        return None
    try:
        a, b = (int(v) for v in frames)
    except (TypeError, ValueError):
        raise InputError(f"frames must be (start, stop), got {frames!r}") from None
    if a < 0:
        a += T
    if b < 0:
        b += T
    if not 0 <= a < b <= T:
        raise InputError(f"frames ({a}, {b}) must satisfy 0 <= start < stop <= {T}")
    return a, b


def _middle_half(T: int) -> tuple[int, int]:
    a = T // 4
    b = max(T - T // 4, a + 1)
    return a, b


# ---------------------------------------------------------------------- IK


def _ik_pose(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    q0: NDArray[np.float64],
    body: int,
    point: NDArray[np.float64],
    p_target: NDArray[np.float64],
    quat_target: NDArray[np.float64] | None,
    dofs: NDArray[np.int64],
    scale: float,
    *,
    iters: int = 100,
    tol: float = 1e-11,
) -> tuple[NDArray[np.float64], float, float]:
    """Move ``dofs`` so that the body-fixed ``point`` of ``body`` reaches ``p_target``
    (and the body's orientation ``quat_target``, when given): Levenberg–Marquardt on
    ``mj_jac``, the rotation error weighted by ``scale`` so both rows are in metres.

    Returns the solved qpos, the position error (m) and the rotation error (rad).
    """
    q = q0.copy()
    nv = model.nv
    jacp = np.zeros((3, nv))
    jacr = np.zeros((3, nv))
    v = np.zeros(nv)
    er = np.zeros(3)

    def error(qq: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        data.qpos[:] = qq
        mujoco.mj_kinematics(model, data)
        R = data.xmat[body].reshape(3, 3)
        p = data.xpos[body] + R @ point
        ep = p_target - p
        if quat_target is None:
            return ep, p
        mujoco.mju_subQuat(er, quat_target, data.xquat[body])
        return np.concatenate((ep, scale * (R @ er))), p

    e, p = error(q)
    lam = (1e-3 * scale) ** 2
    for _ in range(iters):
        if float(np.linalg.norm(e)) < tol * max(scale, 1.0):
            break
        mujoco.mj_comPos(model, data)
        mujoco.mj_jac(model, data, jacp, jacr, p, body)
        J = (
            jacp[:, dofs]
            if quat_target is None
            else np.vstack((jacp[:, dofs], scale * jacr[:, dofs]))
        )
        JJ = J @ J.T
        improved = False
        for _ in range(12):
            dq = J.T @ np.linalg.solve(JJ + lam * np.eye(JJ.shape[0]), e)
            v[:] = 0.0
            v[dofs] = dq
            qn = q.copy()
            mujoco.mj_integratePos(model, qn, v, 1.0)
            en, pn = error(qn)
            if np.linalg.norm(en) < np.linalg.norm(e):
                q, e, p = qn, en, pn
                lam = max(lam * 0.1, 1e-14 * scale**2)
                improved = True
                break
            lam *= 10.0
            error(q)  # restore data to q for the next Jacobian
        if not improved:
            break
    e, _ = error(q)
    pos_err = float(np.linalg.norm(e[:3]))
    rot_err = float(np.linalg.norm(e[3:]) / scale) if quat_target is not None else 0.0
    return q, pos_err, rot_err


# ====================================================================== artifacts


@dataclass(frozen=True, eq=False)
class _Setup:
    model: mujoco.MjModel
    qpos: NDArray[np.float64]
    fps: float
    magnitude: float
    frames: tuple[int, int] | None
    body: str | None
    joint: str | None
    seed: int
    ramp: int
    floor: float
    scale: float
    options: CheckOptions
    joint_map: Any

    @property
    def T(self) -> int:
        return int(self.qpos.shape[0])

    def context(self, qpos: NDArray[np.float64] | None = None) -> CheckContext:
        return CheckContext(
            self.model,
            self.qpos if qpos is None else qpos,
            self.fps,
            scale=self.scale,
            floor_height=self.floor,
        )

    def labels(self, artifact: str, unit: str, mask: Any, series: Any, frames: Any, **kw: Any):
        return Labels(
            artifact=artifact,
            magnitude=self.magnitude,
            unit=unit,
            fps=self.fps,
            mask=mask,
            series=series,
            series_name=SERIES_NAMES[artifact],
            frames=frames,
            seed=self.seed,
            ramp=self.ramp,
            **kw,
        )


def _clearance(s: _Setup) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Clean per-body lowest-geometry heights above the floor (T, B), their minimum (T,)
    and the body ids (B,), as the ground check measures them."""
    pb = physical_bodies(s.model)
    if pb.size == 0:
        raise InputError("the model has no moving body with geometry to touch the floor")
    h = lowest_geometry(s.context(), pb).height - s.floor
    return h, h.min(axis=1), pb


def _penetrate(s: _Setup) -> Injected:
    fj = _free_joint(s.model, "penetrate")
    a, b = s.frames or _middle_half(s.T)
    w = envelope(s.T, a, b, s.ramp)
    h_per_body, c, pb = _clearance(s)
    drop = s.magnitude * w
    q = s.qpos.copy()
    q[:, int(s.model.jnt_qposadr[fj]) + 2] -= drop
    depth = np.maximum(drop - c, 0.0)
    mask = (w > 0) & (depth > 0)
    depth = np.where(mask, depth, 0.0)
    body_depth = np.maximum(drop[:, None] - h_per_body, 0.0) * mask[:, None]
    bodies = [s.model.body(int(pb[i])).name for i in np.flatnonzero(body_depth.max(axis=0) > 0)]
    lab = s.labels(
        "penetrate",
        "m",
        mask,
        depth,
        (a, b),
        bodies=bodies,
        joints=(s.model.joint(fj).name,),
        details={
            "lowering_m": drop,
            "clean_clearance_m": c,
            "floor_m": s.floor,
        },
    )
    return Injected(q, lab)


def _float(s: _Setup) -> Injected:
    fj = _free_joint(s.model, "float")
    _, c, _ = _clearance(s)
    h_c = s.options.absolute("contact_height", s.scale)
    grounded = c <= h_c
    if s.frames is None:
        runs = _runs(grounded)
        if not runs:
            raise InputError(
                f"float needs a grounded phase: no frame has a body within {h_c:.4g} m "
                f"of the floor at z = {s.floor:g}"
            )
        a, b = max(runs, key=lambda r: r[1] - r[0])
    else:
        a, b = s.frames
    w = envelope(s.T, a, b, s.ramp)
    lift = s.magnitude * w
    q = s.qpos.copy()
    q[:, int(s.model.jnt_qposadr[fj]) + 2] += lift
    # A clip that already penetrates deeper than the lift is still not floating.
    mask = grounded & (w > 0) & (lift + c > 0)
    gap = np.where(mask, lift + c, 0.0)
    lab = s.labels(
        "float",
        "m",
        mask,
        gap,
        (a, b),
        bodies=(s.model.body(int(s.model.jnt_bodyid[fj])).name,),
        joints=(s.model.joint(fj).name,),
        details={
            "lift_m": lift,
            "clean_clearance_m": c,
            "contact_height_m": h_c,
            "floor_m": s.floor,
        },
    )
    return Injected(q, lab)


def _limited_joints(model: mujoco.MjModel) -> list[int]:
    return [
        j
        for j in range(model.njnt)
        if model.jnt_limited[j] and int(model.jnt_type[j]) in (_HINGE, _BALL)
    ]


def _resolve_joint(
    model: mujoco.MjModel, name: str, joint_map: Any, allowed: Sequence[int], what: str
) -> list[int]:
    """MuJoCo joint ids for a MuJoCo joint name, or (with ``joint_map``) the joints of a
    skeleton joint's body, restricted to ``allowed``."""
    valid = [model.joint(j).name for j in allowed]
    jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, str(name))
    if jid >= 0:
        ids = [jid]
    else:
        b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, str(name))
        if b < 0 and joint_map is not None:
            try:
                b = mujoco.mj_name2id(
                    model, mujoco.mjtObj.mjOBJ_BODY, joint_map.body_name(str(name))
                )
            except Exception:
                b = -1
        ids = []
        if b >= 0:
            adr, num = int(model.body_jntadr[b]), int(model.body_jntnum[b])
            ids = list(range(adr, adr + max(num, 0)))
    ids = [j for j in ids if j in set(allowed)]
    if not ids:
        raise InputError(f"unknown joint {name!r} for {what}; valid joints: {valid}")
    return ids


def _limit(s: _Setup) -> Injected:
    m = s.model
    allowed = _limited_joints(m)
    if not allowed:
        raise InputError("limit needs a joint with a range; this model has no limited joint")
    rng = np.random.default_rng(s.seed)
    if s.joint is not None:
        cands = _resolve_joint(m, s.joint, s.joint_map, allowed, "limit")
        jid = cands[int(rng.integers(len(cands)))] if len(cands) > 1 else cands[0]
    else:
        jid = allowed[int(rng.integers(len(allowed)))]
    a, b = s.frames or _middle_half(s.T)
    w = envelope(s.T, a, b, s.ramp)
    q = s.qpos.copy()
    adr = int(m.jnt_qposadr[jid])
    lo, hi = (float(x) for x in m.jnt_range[jid])
    theta = s.magnitude
    details: dict[str, Any] = {"range_rad": [lo, hi]}
    if int(m.jnt_type[jid]) == _HINGE:
        x = s.qpos[:, adr]
        xr = x[a:b]
        upper = float(np.mean(hi - xr)) <= float(np.mean(xr - lo))
        target = hi + theta if upper else lo - theta
        xi = x + w * (target - x)
        excess = np.maximum(xi - hi, 0.0) if upper else np.maximum(lo - xi, 0.0)
        q[:, adr] = xi
        details.update(type="hinge", side="upper" if upper else "lower")
    else:
        cone = hi
        if cone + theta >= np.pi:
            raise InputError(
                f"ball joint {m.joint(jid).name!r}: cone {cone:.4g} rad + {theta:.4g} rad "
                "must stay below pi"
            )
        quat = s.qpos[:, adr : adr + 4].copy()
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        quat *= np.where(quat[:, :1] < 0, -1.0, 1.0)  # w >= 0: angle in [0, pi]
        vn = np.linalg.norm(quat[:, 1:], axis=1)
        alpha = 2.0 * np.arctan2(vn, quat[:, 0])
        axis = np.zeros((s.T, 3))
        ok = vn > 1e-9
        axis[ok] = quat[ok, 1:] / vn[ok, None]
        if not np.all(ok):
            # No clean axis where the joint is at rest: use the range's mean axis, or a
            # seeded one when the joint never moves.
            mean = axis[a:b][ok[a:b]].sum(axis=0) if np.any(ok[a:b]) else np.zeros(3)
            if np.linalg.norm(mean) < 1e-9:
                mean = rng.normal(size=3)
            axis[~ok] = mean / np.linalg.norm(mean)
        ai = alpha + w * (cone + theta - alpha)
        qi = np.concatenate((np.cos(ai / 2)[:, None], np.sin(ai / 2)[:, None] * axis), axis=1)
        sel = w > 0
        q[sel, adr : adr + 4] = qi[sel]
        excess = np.where(sel, np.maximum(ai - cone, 0.0), 0.0)
        details.update(type="ball", cone_rad=cone)
    mask = (w > 0) & (excess > 0)
    excess = np.where(mask, excess, 0.0)
    lab = s.labels(
        "limit",
        "rad",
        mask,
        excess,
        (a, b),
        bodies=(m.body(int(m.jnt_bodyid[jid])).name,),
        joints=(m.joint(jid).name,),
        details=details,
    )
    return Injected(q, lab)


def _jitter(s: _Setup) -> Injected:
    m = s.model
    rot = [j for j in range(m.njnt) if int(m.jnt_type[j]) in (_HINGE, _BALL)]
    free = [j for j in range(m.njnt) if int(m.jnt_type[j]) == _FREE]
    if s.joint is not None:
        ids = _resolve_joint(m, s.joint, s.joint_map, rot + free, "jitter")
    elif s.body is not None:
        bodies = [m.body(b).name for b in range(1, m.nbody) if m.body_jntnum[b] > 0]
        b = _body_id(m, s.body, s.joint_map, bodies)
        adr, num = int(m.body_jntadr[b]), int(m.body_jntnum[b])
        ids = [j for j in range(adr, adr + num) if j in set(rot + free)]
        if not ids:
            raise InputError(f"body {s.body!r} has no hinge, ball or free joint to jitter")
    else:
        ids = rot
        if not ids:
            raise InputError("jitter: the model has no hinge or ball joint; name the root joint")
    if any(j in free for j in ids):
        if len(ids) > 1:
            ids = [j for j in ids if j in free][:1]
        unit = "m"
        dofs = np.arange(3) + int(m.jnt_dofadr[ids[0]])
    else:
        unit = "rad"
        d: list[int] = []
        for j in ids:
            n = 3 if int(m.jnt_type[j]) == _BALL else 1
            d.extend(range(int(m.jnt_dofadr[j]), int(m.jnt_dofadr[j]) + n))
        dofs = np.asarray(d, dtype=np.int64)
    a, b = s.frames or _middle_half(s.T)
    w = envelope(s.T, a, b, s.ramp)
    rng = np.random.default_rng(s.seed)
    raw = rng.standard_normal((b - a, dofs.size))
    if b - a > 1:
        raw -= raw.mean(axis=0)  # zero-mean over the range, per dof
    noise = np.zeros((s.T, dofs.size))
    noise[a:b] = raw * (s.magnitude * w[a:b])[:, None]
    q = s.qpos.copy()
    v = np.zeros(m.nv)
    for t in range(a, b):
        if w[t] <= 0:
            continue
        v[:] = 0.0
        v[dofs] = noise[t]
        mujoco.mj_integratePos(m, q[t], v, 1.0)
    mask = w > 0
    lab = s.labels(
        "jitter",
        unit,
        mask,
        s.magnitude * w,
        (a, b),
        bodies=sorted({m.body(int(m.jnt_bodyid[j])).name for j in ids}),
        joints=[m.joint(j).name for j in ids],
        details={
            "dofs": int(dofs.size),
            "target": "root translation" if unit == "m" else "joint angles",
            "realized_rms": np.sqrt(np.mean(noise**2, axis=1)) if dofs.size else np.zeros(s.T),
        },
    )
    return Injected(q, lab)


def _skate(s: _Setup) -> Injected:
    m = s.model
    opt = s.options
    h_c = opt.absolute("contact_height", s.scale)
    v_still = opt.absolute("skate_speed", s.scale)
    if s.body is not None:
        valid = [m.body(b).name for b in range(1, m.nbody) if m.body_weldid[b] != 0]
        bodies = np.asarray([_body_id(m, s.body, s.joint_map, valid)], dtype=np.int64)
    else:
        bodies, _ = resolve_contact_bodies(m, None)
        if bodies.size == 0:
            raise InputError("skate needs a contact body; the model has none (give body=)")
    ctx = s.context()
    low = lowest_geometry(ctx, bodies)
    height = low.height - s.floor
    v3 = contact_point_velocity(ctx, low)
    speed = np.linalg.norm(v3[..., :2], axis=-1)
    # planted as the contact check has it: in the band, not lifting off or touching down
    planted = (height <= h_c) & (np.abs(v3[..., 2]) <= v_still)
    stance = planted & (speed <= v_still)
    if s.frames is not None:
        inside = np.zeros(s.T, bool)
        inside[s.frames[0] : s.frames[1]] = True
        stance &= inside[:, None]
    best: tuple[int, int, int] | None = None
    for i in range(bodies.size):
        for a, b in _runs(stance[:, i]):
            if b - a >= MIN_PHASE and (best is None or b - a > best[2] - best[1]):
                best = (i, a, b)
    if best is None:
        names = [m.body(int(b)).name for b in bodies]
        raise InputError(
            f"skate found no stance phase of >= {MIN_PHASE} frames (lowest geometry within "
            f"{h_c:.4g} m of the floor, moving vertically and sliding slower than "
            f"{v_still:.4g} m/s) for {names}"
            + ("" if s.frames is None else f" in frames {s.frames}")
        )
    i, a, b = best
    foot = int(bodies[i])
    # Contact point: the body-fixed point lowest in the phase's middle frame.
    tm = (a + b) // 2
    R = ctx.xmat[tm, foot].reshape(3, 3)
    point = R.T @ (low.point[tm, i] - ctx.xpos[tm, foot])

    rng = np.random.default_rng(s.seed)
    ang = float(rng.uniform(0.0, 2.0 * np.pi))
    direction = np.array([np.cos(ang), np.sin(ang), 0.0])
    # Drag offset o(t) along `direction`: grows over the phase, held on the ground,
    # returns during the next swing.
    amount = np.zeros(s.T)
    w = envelope(s.T, a, b, s.ramp)[a:b]
    amount[a:b] = np.cumsum(w) / w.sum()
    airborne = height[:, i] > h_c
    swing = next(((c, d) for c, d in _runs(airborne) if c >= b), None)
    hold_end = swing[0] if swing else s.T
    amount[b:hold_end] = 1.0
    if swing:
        c, d = swing
        ws = envelope(s.T, c, d, s.ramp)[c:d]
        amount[c:d] = 1.0 - np.cumsum(ws) / ws.sum()
    offset = s.magnitude * amount[:, None] * direction

    ch = chain(m, foot)
    dofs, jnames = _chain_dofs(m, ch)
    if dofs.size == 0:
        raise InputError(f"body {m.body(foot).name!r} has no joints between it and the root")
    six = dofs.size >= 6
    data = mujoco.MjData(m)
    q = s.qpos.copy()
    p_clean = ctx.xpos[:, foot] + np.einsum("tij,j->ti", ctx.xmat[:, foot].reshape(-1, 3, 3), point)
    quat_clean = np.empty((s.T, 4))
    for t in range(s.T):
        mujoco.mju_mat2Quat(quat_clean[t], ctx.xmat[t, foot])
    max_pos = max_rot = 0.0
    moved = np.flatnonzero(np.abs(amount) > 0)
    for t in moved.tolist():
        qt, ep, er = _ik_pose(
            m,
            data,
            s.qpos[t],
            foot,
            point,
            p_clean[t] + offset[t],
            quat_clean[t] if six else None,
            dofs,
            s.scale,
        )
        q[t] = qt
        max_pos, max_rot = max(max_pos, ep), max(max_rot, er)
    if max_pos > 1e-3 * max(s.magnitude, 1e-9) + 1e-9:
        raise SolverError(
            f"skate: the leg of {m.body(foot).name!r} cannot drag the foot by "
            f"{s.magnitude:g} m (IK position error {max_pos:.3g} m); try a smaller magnitude",
            status="unreachable",
            residuals={"position_m": max_pos, "rotation_rad": max_rot},
        )
    # Measure what was achieved: the contact point's displacement on the solved poses.
    after = s.context(q)
    p_after = after.xpos[:, foot] + np.einsum(
        "tij,j->ti", after.xmat[:, foot].reshape(-1, 3, 3), point
    )
    disp = (p_after - p_clean)[:, :2]
    tt = np.arange(s.T)
    lo, hi = np.maximum(tt - 1, 0), np.minimum(tt + 1, s.T - 1)
    span = np.maximum(hi - lo, 1)
    slide = np.linalg.norm(disp[hi] - disp[lo], axis=1) / span
    mask = planted[:, i] & (slide > 1e-9 * s.scale)
    slide = np.where(mask, slide, 0.0)
    # Contact bodies carried rigidly with the foot slide with it.
    all_contact, _ = resolve_contact_bodies(m, None)
    desc = [int(x) for x in all_contact if foot in _ancestors(m, int(x))]
    lab = s.labels(
        "skate",
        "m",
        mask,
        slide,
        (int(moved.min()), int(moved.max()) + 1) if moved.size else (a, a),
        bodies=[m.body(foot).name] + [m.body(x).name for x in desc],
        joints=jnames,
        details={
            "body": m.body(foot).name,
            "direction": direction,
            "phase": [a, b],
            "return": list(swing) if swing else None,
            "contact_point_body_m": point,
            "offset_m": amount * s.magnitude,
            "ik": "6-D pose" if six else "3-D position",
            "ik_max_error_m": max_pos,
            "ik_max_error_rad": max_rot,
            "height_change_max_m": float(np.max(np.abs(p_after[:, 2] - p_clean[:, 2]))),
            "contact_height_m": h_c,
            "still_speed_mps": v_still,
        },
    )
    return Injected(q, lab)


# ---------------------------------------------------------------------- selfpen


def _collidable(model: mujoco.MjModel, g1: int, g2: int) -> bool:
    """Whether MuJoCo's collision filter lets geoms ``g1`` and ``g2`` collide
    (contype/conaffinity, same weld body, parent-child filter, ``<exclude>``)."""
    if not (
        (model.geom_contype[g1] & model.geom_conaffinity[g2])
        or (model.geom_contype[g2] & model.geom_conaffinity[g1])
    ):
        return False
    b1, b2 = int(model.geom_bodyid[g1]), int(model.geom_bodyid[g2])
    w1, w2 = int(model.body_weldid[b1]), int(model.body_weldid[b2])
    if w1 == w2:
        return False
    filterparent = not (model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_FILTERPARENT))
    if filterparent and w1 and w2:
        pw1 = int(model.body_weldid[model.body_parentid[w1]])
        pw2 = int(model.body_weldid[model.body_parentid[w2]])
        if w1 == pw2 or w2 == pw1:
            return False
    sig = (min(b1, b2) << 16) + max(b1, b2)
    return not (model.nexclude and np.any(model.exclude_signature == sig))


def _geom_ids(model: mujoco.MjModel, b: int) -> list[int]:
    adr, num = int(model.body_geomadr[b]), int(model.body_geomnum[b])
    return [
        g
        for g in range(adr, adr + max(num, 0))
        if model.geom_contype[g] or model.geom_conaffinity[g]
    ]


def _pair_rows(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    q: NDArray[np.float64],
    pairs: Sequence[tuple[int, int]],
    dofs: NDArray[np.int64],
    distmax: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Signed distances (P,) of geom pairs at ``q`` and their Jacobian (P, len(dofs)).

    The Jacobian of a distance is ``n·(J(p2) - J(p1))`` at its witness points,
    ``n = (p2 - p1)/dist`` (valid on both sides of contact); where the witness segment is
    degenerate, central differences through ``mj_integratePos``.
    """
    nv = model.nv
    ft = np.zeros(6)
    J1 = np.zeros((3, nv))
    J2 = np.zeros((3, nv))
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    d = np.empty(len(pairs))
    J = np.empty((len(pairs), dofs.size))
    numeric = []
    for i, (g1, g2) in enumerate(pairs):
        d[i] = mujoco.mj_geomDistance(model, data, g1, g2, distmax, ft)
        seg = ft[3:] - ft[:3]
        if abs(d[i]) < 1e-9 or abs(float(np.linalg.norm(seg)) - abs(d[i])) > 1e-9:
            numeric.append(i)
            continue
        mujoco.mj_jac(model, data, J1, None, ft[:3], int(model.geom_bodyid[g1]))
        mujoco.mj_jac(model, data, J2, None, ft[3:], int(model.geom_bodyid[g2]))
        J[i] = (seg / d[i]) @ (J2[:, dofs] - J1[:, dofs])
    if numeric:
        v = np.zeros(nv)
        eps = 1e-7
        sub = [pairs[i] for i in numeric]
        for k, dof in enumerate(dofs):
            qp, qm = q.copy(), q.copy()
            v[:] = 0.0
            v[dof] = eps
            mujoco.mj_integratePos(model, qp, v, 1.0)
            v[dof] = -eps
            mujoco.mj_integratePos(model, qm, v, 1.0)
            J[numeric, k] = (
                _distances(model, data, qp, sub, distmax)
                - _distances(model, data, qm, sub, distmax)
            ) / (2 * eps)
    return d, J


def _distances(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    q: NDArray[np.float64],
    pairs: Sequence[tuple[int, int]],
    distmax: float,
) -> NDArray[np.float64]:
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    return np.array([mujoco.mj_geomDistance(model, data, a, b, distmax, None) for a, b in pairs])


def _collision_copy(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy whose ``mj_collision`` yields body-body penetrations only (world-welded
    geoms off, zero margins), as the self-penetration check scores them."""
    m = copy.deepcopy(model)
    static = m.body_weldid[m.geom_bodyid] == 0
    m.geom_contype[static] = 0
    m.geom_conaffinity[static] = 0
    m.geom_margin[:] = 0.0
    m.geom_gap[:] = 0.0
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return m


def _overlaps(
    cm: mujoco.MjModel, cd: mujoco.MjData, q: NDArray[np.float64], moved: set[int]
) -> dict[tuple[int, int], float]:
    """Penetrating geom pairs (distance < 0) that touch a moved body, at ``q``."""
    cd.qpos[:] = q
    mujoco.mj_kinematics(cm, cd)
    mujoco.mj_collision(cm, cd)
    out: dict[tuple[int, int], float] = {}
    for i in range(cd.ncon):
        c = cd.contact[i]
        g = (int(min(c.geom[0], c.geom[1])), int(max(c.geom[0], c.geom[1])))
        if c.dist >= 0:
            continue
        if int(cm.geom_bodyid[g[0]]) in moved or int(cm.geom_bodyid[g[1]]) in moved:
            out[g] = min(out.get(g, 0.0), float(c.dist))
    return out


#: Other pairs the driven limb touches may overlap at most this share of the main
#: pair's depth (when they cannot be kept apart), so the labelled pair stays the deepest.
OTHER_OVERLAP_SHARE = 1.0


def _drive_into(
    s: _Setup,
    data: mujoco.MjData,
    cm: mujoco.MjModel,
    cd: mujoco.MjData,
    t: int,
    main: tuple[int, int],
    goal: float,
    dofs: NDArray[np.int64],
    moved: set[int],
    distmax: float,
    levels: Sequence[str] = ("apart", "share"),
    start: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], float, float, list[tuple[int, int]], str]:
    """Frame ``t``'s pose with the main pair at signed distance ``goal`` (m), solved
    from ``start`` (default the clean pose).

    Other pairs touching the moved limb must stay apart (no deeper than in the clean
    pose) where possible ("apart"), else no deeper than :data:`OTHER_OVERLAP_SHARE` of
    the main depth ("share": a limb's capsule ends inside its neighbour's, so a forearm
    driven into the chest may drag the upper arm's end in with it). Solved by
    Levenberg-Marquardt on the residuals ``goal - d_main`` and, for every other pair
    that breaks its bound, ``bound - d`` (a one-sided penalty, zero once satisfied), the
    pairs found by ``mj_collision`` on the way. Returns qpos, the main distance
    reached, the deepest new overlap of another pair (m, >= 0), those pairs and the
    level used.
    """
    m = s.model
    q0 = s.qpos[t]
    clean = _overlaps(cm, cd, q0, moved)  # overlaps the clean pose already has
    best = None
    for level in levels:
        # "share": 1 µm shallower than the main pair, so that pair stays the deepest.
        allowed = 1e-4 if level == "apart" or goal >= 0 else OTHER_OVERLAP_SHARE * goal + 1e-6
        seen: list[tuple[int, int]] = []

        def residuals(
            q: NDArray[np.float64],
            with_jac: bool,
            seen: list[tuple[int, int]] = seen,
            allowed: float = allowed,
        ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
            for g in _overlaps(cm, cd, q, moved):
                if g != main and g not in seen:
                    seen.append(g)
            pairs = [main, *seen]
            bounds = np.array([np.inf] + [min(clean.get(g, np.inf), allowed) for g in seen])
            if with_jac:
                d, J = _pair_rows(m, data, q, pairs, dofs, distmax)
            else:
                d, J = _distances(m, data, q, pairs, distmax), None
            r = np.empty(len(pairs))
            r[0] = goal - d[0]
            viol = bounds[1:] - d[1:]
            active = viol > 0
            r[1:] = np.where(active, viol, 0.0)
            if J is not None:
                J[1:][~active] = 0.0
            return r, J

        q = (q0 if start is None else start).copy()
        r, J = residuals(q, True)
        lam = 1e-10
        v = np.zeros(m.nv)
        for _ in range(60):
            if float(np.max(np.abs(r))) < 1e-10:
                break
            assert J is not None
            JJ = J @ J.T
            improved = False
            for _ in range(12):
                v[:] = 0.0
                v[dofs] = J.T @ np.linalg.solve(JJ + lam * np.eye(len(r)), r)
                qn = q.copy()
                mujoco.mj_integratePos(m, qn, v, 1.0)
                rn, _ = residuals(qn, False)
                if float(rn @ rn) < float(r[: len(rn)] @ r[: len(rn)]) or (
                    len(rn) > len(r) and float(rn @ rn) < float(r @ r)
                ):
                    q = qn
                    lam = max(lam * 0.1, 1e-14)
                    improved = True
                    break
                lam *= 10.0
            r, J = residuals(q, True)
            if not improved:
                break
        d_main = float(_distances(m, data, q, [main], distmax)[0])
        new = {
            g: x
            for g, x in _overlaps(cm, cd, q, moved).items()
            if g != main and x < clean.get(g, 0.0) - 1e-6
        }
        deepest = max((-x for x in new.values()), default=0.0)
        ok = abs(d_main - goal) < 1e-7 and float(np.max(np.abs(r[1:]), initial=0.0)) < 1e-7
        best = (q, d_main, float(deepest), list(new), level)
        if ok:
            break
    assert best is not None
    return best


def limbs_and_trunk(model: mujoco.MjModel) -> tuple[list[int], list[int]]:
    """Limb ends and trunk bodies of a model, for ``selfpen``.

    A limb end is a body with geometry that is not inside another such body's
    :func:`chain` (a leaf, a branching body, or the last body with geometry before
    geometry-less leaves) and whose chain has at least 3 bodies (at least 2 when no limb
    is that long). A trunk body is a body with geometry whose subtree holds at least two
    limb ends, or the body carrying the free joint.
    """
    phys = [int(x) for x in physical_bodies(model)]
    chains = {x: chain(model, x) for x in phys}
    interior = {y for x in phys for y in chains[x][1:]}
    free_ends = [x for x in phys if x not in interior and chains[x]]
    ends = [x for x in free_ends if len(chains[x]) >= 3] or [
        x for x in free_ends if len(chains[x]) >= 2
    ]
    count = dict.fromkeys(range(model.nbody), 0)
    for e in ends:
        for anc in [e, *_ancestors(model, e)]:
            count[anc] += 1
    trunk = [x for x in phys if count[x] >= 2 or _has_free(model, x)]
    return ends, trunk


def _selfpen(s: _Setup) -> Injected:
    m = s.model
    a, b = s.frames or _middle_half(s.T)
    w = envelope(s.T, a, b, s.ramp)
    ends, trunk = limbs_and_trunk(m)
    if s.body is not None:
        valid = [m.body(x).name for x in physical_bodies(m) if chain(m, int(x))]
        ends = [_body_id(m, s.body, s.joint_map, valid)]
    contact, _ = resolve_contact_bodies(m, None)
    contact_set = {int(x) for x in contact}
    tm = (a + b) // 2
    data = mujoco.MjData(m)
    data.qpos[:] = s.qpos[tm]
    mujoco.mj_kinematics(m, data)
    distmax = 10.0 * s.scale
    active = np.flatnonzero(w > 0).tolist()
    # (is a contact body, clean distance at the middle frame, limb, trunk, geom, geom)
    found: list[tuple[bool, float, int, int, int, int]] = []
    for e in ends:
        ch = chain(m, e)
        ch_set = set(ch)
        for tb in trunk:
            # MuJoCo's filter drops parent-child pairs; a trunk body inside the limb's
            # own chain or below it is not "the body" the limb is driven into.
            if tb in ch_set or e in _ancestors(m, tb):
                continue
            for g1 in _geom_ids(m, e):
                for g2 in _geom_ids(m, tb):
                    if not _collidable(m, g1, g2):
                        continue
                    d0 = float(mujoco.mj_geomDistance(m, data, g1, g2, distmax, None))
                    found.append((e in contact_set, d0, e, tb, g1, g2))
    if not found:
        what = "" if s.body is None else f" for {s.body!r}"
        raise InputError(f"selfpen found no collidable limb-end / trunk geom pair{what}")
    # Non-contact limbs first (moving a stance foot would also lift it), nearest first;
    # one geom pair per (limb, trunk body) so the attempts cover different bodies.
    found.sort(key=lambda c: (c[0], c[1]))
    seen: set[tuple[int, int]] = set()
    cands: list[tuple[bool, float, int, int, int, int]] = []
    for c in found:
        if (c[2], c[3]) not in seen:
            seen.add((c[2], c[3]))
            cands.append(c)
    cands = cands[:24]

    def overlaps_clean(g1: int, g2: int) -> bool:
        for t in active:
            data.qpos[:] = s.qpos[t]
            mujoco.mj_kinematics(m, data)
            if mujoco.mj_geomDistance(m, data, g1, g2, distmax, None) < 0:
                return True
        return False

    # A pair that already overlaps would make the labelled depth the clean one's.
    cands = [c for c in cands if not overlaps_clean(c[4], c[5])]
    if not cands:
        raise InputError(
            "selfpen: every collidable limb-end / trunk pair already overlaps in the clean "
            f"frames {a}:{b}"
        )
    target = -s.magnitude
    cm = _collision_copy(m)
    cd = mujoco.MjData(cm)
    share = OTHER_OVERLAP_SHARE * s.magnitude + 1e-6
    result = None
    tried: list[tuple[Any, ...]] = []
    for _, _, e, tb, g1, g2 in cands[:12]:
        ch = chain(m, e)
        dofs, jn = _chain_dofs(m, ch)
        moved = set(ch) | {x for x in range(m.nbody) if e in _ancestors(m, x)}
        main = (min(g1, g2), max(g1, g2))
        # Cheap test on the middle frame, then the whole range.
        _, dr, other, _, level = _drive_into(
            s, data, cm, cd, tm, main, target, dofs, moved, distmax
        )
        if not (abs(dr - target) < 1e-7 and other <= share):
            tried.append((m.body(e).name, m.body(tb).name, tm, round(dr, 6), round(other, 6)))
            continue
        levels = ("apart", "share") if level == "apart" else ("share",)
        q = s.qpos.copy()
        clean_d = np.zeros(s.T)
        for t in range(s.T):
            data.qpos[:] = s.qpos[t]
            mujoco.mj_kinematics(m, data)
            clean_d[t] = float(mujoco.mj_geomDistance(m, data, g1, g2, distmax, None))
        reached = clean_d.copy()
        other_max = 0.0
        other_bodies: set[str] = set()
        failed = None
        vel = np.zeros(m.nv)
        prev: int | None = None
        for t in active:
            goal = (1.0 - w[t]) * clean_d[t] + w[t] * target
            if goal >= clean_d[t]:
                prev = None
                continue  # already at least this deep: leave the frame alone
            # Warm start: the previous frame's correction of the limb, on this frame.
            start = None
            if prev is not None:
                mujoco.mj_differentiatePos(m, vel, 1.0, s.qpos[prev], q[prev])
                start = s.qpos[t].copy()
                mujoco.mj_integratePos(m, start, vel, 1.0)
            q[t], reached[t], other, opairs, _ = _drive_into(
                s, data, cm, cd, int(t), main, goal, dofs, moved, distmax, levels, start
            )
            prev = int(t)
            if abs(reached[t] - goal) > 1e-7 or other > share:
                failed = (m.body(e).name, m.body(tb).name, int(t), round(float(reached[t]), 6))
                break
            other_max = max(other_max, other)
            for g in opairs:
                other_bodies.update(m.body(int(m.geom_bodyid[x])).name for x in g)
        if failed:
            tried.append(failed)
            continue
        result = (e, tb, g1, g2, jn, q, clean_d, reached, other_max, other_bodies)
        break
    if result is None:
        raise SolverError(
            f"selfpen could not drive any limb {s.magnitude:g} m into the trunk over frames "
            f"{a}:{b}; tried (limb, trunk, frame, distance reached[, other overlap]): {tried}",
            status="unreachable",
        )
    e, tb, g1, g2, jn, q, clean_d, reached, other_max, other_bodies = result
    depth = np.maximum(-reached, 0.0)
    mask = (w > 0) & (depth > 0)
    depth = np.where(mask, depth, 0.0)
    lab = s.labels(
        "selfpen",
        "m",
        mask,
        depth,
        (a, b),
        bodies=(m.body(e).name, m.body(tb).name),
        joints=jn,
        details={
            "limb_body": m.body(e).name,
            "trunk_body": m.body(tb).name,
            "geoms": [m.geom(g1).name or f"geom{g1}", m.geom(g2).name or f"geom{g2}"],
            "clean_distance_m": clean_d,
            "other_overlap_max_m": other_max,
            "other_overlap_bodies": sorted(other_bodies),
            "max_target_error_m": float(
                np.max(np.abs(np.where(mask & (w >= 1.0), reached - target, 0.0)))
            ),
        },
    )
    return Injected(q, lab)


_ARTIFACT_FUNCS = {
    "skate": _skate,
    "penetrate": _penetrate,
    "float": _float,
    "limit": _limit,
    "selfpen": _selfpen,
    "jitter": _jitter,
}


# ====================================================================== API


def inject(
    model: mujoco.MjModel,
    qpos: ArrayLike,
    fps: float,
    artifact: str,
    *,
    magnitude: float,
    frames: tuple[int, int] | None = None,
    body: str | None = None,
    joint: str | None = None,
    seed: int = 0,
    joint_map: Any = None,
    ramp: int = 3,
    floor: float = 0.0,
    scale: float | None = None,
    options: CheckOptions | None = None,
) -> Injected:
    """Corrupt a qpos trajectory with one known artifact (see the module docstring).

    Parameters
    ----------
    model : mujoco.MjModel
        The character (``mjcf.build(...).model``) or a robot.
    qpos : (T, nq) float
        The clean trajectory.
    fps : float
        Frames per second.
    artifact : one of :data:`ARTIFACTS`
    magnitude : float
        Size in SI units: m (skate drag, penetrate/float height, selfpen depth, root
        jitter std) or rad (limit excess, joint jitter std).
    frames : (start, stop), optional
        Half-open frame range (negative indices count from the end). Defaults: the
        middle half of the clip; ``float`` the longest grounded run; ``skate`` the
        longest stance phase anywhere (with ``frames``, a stance phase inside them).
    body : str, optional
        MuJoCo body (or, with ``joint_map``, skeleton joint) name: the foot to drag
        (``skate``), the limb end (``selfpen``), the body whose joints jitter.
    joint : str, optional
        MuJoCo joint (or skeleton joint) name for ``limit`` and ``jitter``.
    seed : int
        Seeds every random choice (joint, drag direction, noise).
    joint_map : mjcf.JointMap, optional
        Lets ``body``/``joint`` be skeleton joint names.
    ramp : int
        Frames of the sin² ramp in and out (:func:`envelope`).
    floor : float
        Floor height, m (world z).
    scale : float, optional
        Character scale, m (default: the model's ``act_phys_scale`` numeric, else
        :func:`act_phys.checks.model_scale`); sets the contact thresholds.
    options : CheckOptions, optional
        Contact height and skate speed used to find stance phases and grounded frames.

    Returns
    -------
    Injected
        The corrupted ``qpos`` (T, nq) on the same model and its :class:`Labels`.

    Raises
    ------
    InputError
        Unknown artifact, body or joint (the message lists the valid ones), bad
        magnitude or frames, or a clip without what the artifact needs (a stance phase,
        a grounded phase, a limited joint, a free root joint).
    SolverError
        The IK of ``skate``/``selfpen`` cannot reach the requested magnitude.
    """
    if artifact not in ARTIFACTS:
        raise InputError(f"unknown artifact {artifact!r}; artifacts: {list(ARTIFACTS)}")
    if not isinstance(model, mujoco.MjModel):
        raise InputError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
    try:
        magnitude = float(magnitude)
    except (TypeError, ValueError):
        raise InputError(f"magnitude must be a number, got {magnitude!r}") from None
    if not (math.isfinite(magnitude) and magnitude > 0):
        raise InputError(f"magnitude must be positive and finite, got {magnitude}")
    if not isinstance(ramp, (int, np.integer)) or ramp < 0:
        raise InputError(f"ramp must be an int >= 0 (frames), got {ramp!r}")
    if not math.isfinite(float(floor)):
        raise InputError(f"floor must be finite, got {floor}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise InputError(f"seed must be an int, got {seed!r}")
    opt = options if options is not None else CheckOptions()
    try:
        q_in = np.asarray(qpos, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError("qpos must be a (T, nq) array of numbers") from None
    ctx = CheckContext(model, q_in, fps, scale=scale or 0.0, floor_height=float(floor))
    if scale is None:
        scale = model_scale(model)
    elif not (math.isfinite(scale) and scale > 0):
        raise InputError(f"scale must be a positive length in m, got {scale!r}")
    setup = _Setup(
        model=model,
        qpos=ctx.qpos,  # the context's read-only copy; every artifact copies before editing
        fps=ctx.fps,
        magnitude=magnitude,
        frames=_check_frames(frames, ctx.num_frames),
        body=None if body is None else str(body),
        joint=None if joint is None else str(joint),
        seed=int(seed),
        ramp=int(ramp),
        floor=float(floor),
        scale=float(scale),
        options=opt,
        joint_map=joint_map,
    )
    return _ARTIFACT_FUNCS[artifact](setup)


def inject_motion(
    motion: Any,
    built: Any,
    artifact: str,
    **kwargs: Any,
) -> tuple[Any, Labels]:
    """:func:`inject` on a :class:`~act_phys.motion.Motion` through a built model.

    Parameters
    ----------
    motion : Motion on ``built``'s skeleton
    built : ``mjcf.build(...)`` result (``.model`` and ``.joint_map``)
    artifact, kwargs : as :func:`inject` (``body``/``joint`` may be skeleton names)

    Returns
    -------
    (Motion, Labels)
        The corrupted motion (same skeleton, fps and name) and its labels.
    """
    jm = built.joint_map
    qpos = jm.to_qpos(motion)
    kwargs.setdefault("joint_map", jm)
    out = inject(built.model, qpos, motion.fps, artifact, **kwargs)
    return jm.to_motion(out.qpos, motion.fps, name=motion.name), out.labels
