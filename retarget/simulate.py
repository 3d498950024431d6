"""Does the motion survive physics? Track a reference qpos in MuJoCo and measure.

:func:`simulate` plays a reference trajectory (T, nq) on a MuJoCo model as a tracking
controller would, with the root left unactuated, and returns a :class:`Rollout`.

Reference
    Between frames the reference is interpolated on the configuration manifold, in the
    tangent space at frame ``k``: ``q(t_k + a/fps) = mj_integratePos(q_k, δ(a), 1/fps)``.
    ``"linear"``: ``δ = a·v_{k+½}`` with the mid-frame velocity ``v_{k+½} =
    mj_differentiatePos(q_k, q_{k+1}) · fps`` — linear for hinges, slides and the root
    position, slerp for ball joints and the root orientation. ``"cubic"`` (default): the
    cubic Hermite through ``q_k`` and ``q_{k+1}`` with the frame velocities as tangents
    (C¹ across frames, whose acceleration is linear over the interval as the
    interpolated feed-forward is; it halves the pendulum test's error). Frame velocities
    are the mean of the neighbouring mid-frame velocities and accelerations their
    difference × fps (one-sided at the ends).

Control (``SimulateOptions.control``)
    ``"pd"``: a generalised force on every hinge, slide and ball dof through
    ``qfrc_applied``, ``τ = kp·e + kd·(q̇_ref − q̇) + τ_ff`` with ``e`` the tangent-space
    error ``mj_differentiatePos(q, q_ref)`` and the gains and torque budgets of
    :mod:`retarget.gains` (the mass each joint moves), clipped to the budget. With the
    (default) ``implicitfast`` integrator it is a *stable PD* (Tan, Liu & Turk 2011): the
    spring acts on the position one step ahead and the damping ``kd + h·kp`` is moved
    into the model's joint damping, which MuJoCo integrates implicitly; with Euler it is
    explicit (measured: the support-chain gains then make G1 and Go1 fall at 2 ms).
    ``"actuators"``: the model's own actuators (joint transmissions). A servo (affine
    bias with stiffness, e.g. ``<position>``) gets the control that makes its force
    ``f_ff + kp (L_ref − L) + kv (L̇_ref − L̇)`` with its own kp, kv: ``ctrl = L_ref +
    (kv L̇_ref + f_ff − b0) / kp`` (the reference joint position when there is no
    feed-forward or velocity), clipped to ``ctrlrange``; MuJoCo applies ``forcerange``.
    A motor (no bias) gets the stable PD of the mass rule on the dofs it drives, its
    budget (``forcerange``, else ``ctrlrange`` × gain) enforced on its total force.
    ``"auto"``: ``"actuators"`` when the model has any, else ``"pd"`` (which disables a
    model's actuators, if forced on one that has them).

Stabilising armature
    A support-chain servo is tuned for the body it carries, but with its foot in the
    air it moves only its light subtree; beyond a ratio of 100 the rollout's model gets
    joint armature (rotor inertia, no mass) on that dof, see
    :attr:`SimulateOptions.armature_ratio`.

Inverse-dynamics feed-forward
    ``τ_ff = mj_inverse(q_ref, q̇_ref, q̈_ref)`` on the rollout's model (with its
    stabilising armature) with contacts disabled; only its joint part is applied (the
    root's six entries are the external wrench a contact-free reference would need,
    which nothing may supply).

Residual force (``residual_force``, "residual force control")
    An optional virtual wrench on the root body (at its centre of mass, world frame): a
    spring-damper toward the reference root pose at the same natural frequency,
    ``F = M (ω² e_p + 2ζω ė_p)``, ``τ = I (ω² e_R + 2ζω ė_R)`` (M total mass, I the body's
    rotational inertia about the root), clipped to ``|F| ≤ b·M·g`` and ``|τ| ≤ b·M·g·s``
    (``b`` the budget, ``s`` the scale). Its use is reported per frame as ``|F|/(M g)``.

Time
    The model's timestep (or ``SimulateOptions.timestep``) sets ``n = round(1/(fps·dt))``
    sub-steps per frame (at least 1); the timestep is then set to ``1/(fps·n)`` so every
    frame falls on a sub-step. The state starts at the first frame's qpos and qvel.

Measures, at the frame times
    joint error (rad, RMS over the hinge and ball dofs of
    ``mj_differentiatePos(q_ref, q)``); body-position error (m, mean over the moving
    bodies); root-height and centre-of-mass errors (m); the contact bodies' normal force
    (N, from :func:`act_phys.checks.contact.resolve_contact_bodies`); efforts against
    their budgets; residual use; and ``act_phys.check`` on the simulated qpos.

Falling
    The rollout fell at the first frame where the root body's height or the whole-body
    centre of mass deviates from the reference's by more than ``fall_distance`` (m;
    default ``fall_distance_rel × scale`` = 0.5 × scale, ≈ 0.45 m for a human whose
    scale is a 0.9 m leg: the 0.5 m body-deviation termination of DeepMimic- and
    PHC-style imitation benchmarks, made scale-relative so it holds for a fox).
    ``Rollout.fall_reason`` says which: an in-place ("treadmill") clip walks away from
    its reference in physics and ends with reason "centre of mass".
"""

from __future__ import annotations

import copy
import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys._atomic import atomic_path
from act_phys.errors import FormatError, InputError
from retarget.gains import G, JointGains, joint_gains

__all__ = [
    "CONTROLS",
    "ROLLOUT_SCHEMA",
    "Rollout",
    "SimulateOptions",
    "reference_derivatives",
    "simulate",
]

CONTROLS = ("auto", "pd", "actuators")
INTERPOLATIONS = ("cubic", "linear")
INTEGRATORS = ("model", "euler", "implicitfast", "implicit")
ROLLOUT_SCHEMA = "act-phys rollout 1.0"

Array = NDArray[np.float64]

_INTEGRATOR = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
}
#: A channel counts as saturated when its effort is within this fraction of its budget.
_SATURATION = 1e-6


def _num(name: str, value: Any, *, lo: float = 0.0, strict: bool = True) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or (v <= lo if strict else v < lo):
        raise InputError(f"{name} must be {'>' if strict else '>='} {lo} and finite, got {value}")
    return v


@dataclass(frozen=True)
class SimulateOptions:
    """How :func:`simulate` tracks a reference (rules in the module docstring).

    Parameters
    ----------
    control : "auto", "pd" or "actuators"
    feedforward : bool
        Add the inverse-dynamics torques of the reference.
    interpolation : "cubic" or "linear"
        Reference between frames: cubic Hermite or geodesic (slerp) interpolation.
    timestep : float, optional
        Simulation timestep, s (default the model's); rounded so frames fall on steps.
    integrator : "model", "euler", "implicitfast" or "implicit"
        MuJoCo integrator of the rollout ("model" keeps the model's).
    natural_frequency : float, optional
        ω of the PD servos and the residual spring, rad/s (default
        :func:`retarget.gains.default_frequency` of the scale).
    damping_ratio : float
        ζ of the servos (1 = critical).
    torque_limits : mapping joint name → N·m, optional
        Budgets overriding the model's and the mass rule's.
    clip_torque : bool
        Clip PD torques to their budget ("pd" control and motors).
    residual_force : float
        Residual root-wrench budget as a fraction of body weight (0 = none).
    fall_distance_rel, fall_distance : float
        Root-height / CoM deviation that counts as a fall, relative to scale, or in m
        (the absolute one wins when given).
    scale : float, optional
        Character scale, m (default :func:`act_phys.checks.model_scale`: the model's
        ``act_phys_scale``, or a robot's root-to-feet drop).
    contact_bodies : sequence of body names, optional
        Ground-contact bodies (default
        :func:`act_phys.checks.contact.resolve_contact_bodies`): their contact forces are
        reported and their chains are the support chains of :mod:`retarget.gains`.
    armature_ratio : float or None
        Stabilising armature: a servo tuned here for inertia ``I`` (a support-chain
        joint tuned for the body it carries) drives, with its foot in the air, only
        ``I_sub``; when ``I / I_sub`` exceeds this ratio the rollout's model gets joint
        armature ``I / ratio − I_sub`` on that dof (``info["armature"]``). Without it the
        stiff, heavily damped servo of a near-massless link and the contact solver
        exchange energy at the 2 ms default step (a standing Go1 hops at 8 Hz). The
        armature is rotor inertia: it adds no mass and leaves gravity and the
        whole-body momentum untouched. ``None`` disables it.
    check : bool
        Run ``act_phys.check`` on the simulated qpos (``Rollout.check_report``).
    progress : bool
        Show a tqdm bar over frames.
    """

    control: str = "auto"
    feedforward: bool = True
    interpolation: str = "cubic"
    timestep: float | None = None
    integrator: str = "implicitfast"
    natural_frequency: float | None = None
    damping_ratio: float = 1.0
    torque_limits: Mapping[str, float] | None = None
    clip_torque: bool = True
    residual_force: float = 0.0
    fall_distance_rel: float = 0.5
    fall_distance: float | None = None
    scale: float | None = None
    contact_bodies: Sequence[str] | None = None
    armature_ratio: float | None = 100.0
    check: bool = True
    progress: bool = False

    def __post_init__(self) -> None:
        if self.control not in CONTROLS:
            raise InputError(f"control must be one of {CONTROLS}, got {self.control!r}")
        if self.interpolation not in INTERPOLATIONS:
            raise InputError(
                f"interpolation must be one of {INTERPOLATIONS}, got {self.interpolation!r}"
            )
        if self.integrator not in INTEGRATORS:
            raise InputError(f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        if self.timestep is not None:
            object.__setattr__(self, "timestep", _num("timestep", self.timestep))
        if self.natural_frequency is not None:
            object.__setattr__(
                self, "natural_frequency", _num("natural_frequency", self.natural_frequency)
            )
        object.__setattr__(self, "damping_ratio", _num("damping_ratio", self.damping_ratio))
        object.__setattr__(
            self, "residual_force", _num("residual_force", self.residual_force, strict=False)
        )
        object.__setattr__(
            self, "fall_distance_rel", _num("fall_distance_rel", self.fall_distance_rel)
        )
        if self.fall_distance is not None:
            object.__setattr__(self, "fall_distance", _num("fall_distance", self.fall_distance))
        if self.scale is not None:
            object.__setattr__(self, "scale", _num("scale", self.scale))
        if self.armature_ratio is not None:
            object.__setattr__(self, "armature_ratio", _num("armature_ratio", self.armature_ratio))
        if self.contact_bodies is not None:
            cb = self.contact_bodies
            cb = [cb] if isinstance(cb, str) else cb
            object.__setattr__(self, "contact_bodies", tuple(str(c) for c in cb))
        if self.torque_limits is not None:
            lim = {str(k): _num(f"torque limit of {k!r}", v) for k, v in self.torque_limits.items()}
            object.__setattr__(self, "torque_limits", lim)
        for name in ("feedforward", "clip_torque", "check", "progress"):
            object.__setattr__(self, name, bool(getattr(self, name)))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["torque_limits"] = None if self.torque_limits is None else dict(self.torque_limits)
        d["contact_bodies"] = None if self.contact_bodies is None else list(self.contact_bodies)
        return d


# ----------------------------------------------------------------------- reference


def _check_qpos(model: mujoco.MjModel, qpos: ArrayLike) -> Array:
    q = np.array(qpos, dtype=np.float64)
    if q.ndim == 1:
        q = q[None]
    if q.ndim != 2 or q.shape[1] != model.nq or len(q) == 0:
        raise InputError(f"qpos must be (T, nq={model.nq}) with T >= 1, got {np.shape(qpos)}")
    bad = np.flatnonzero(~np.isfinite(q).all(axis=1))
    if len(bad):
        raise InputError(f"qpos has non-finite values at frame {int(bad[0])}")
    for t in range(len(q)):
        mujoco.mj_normalizeQuat(model, q[t])
    return q


def reference_derivatives(
    model: mujoco.MjModel, qpos: ArrayLike, fps: float
) -> tuple[Array, Array, Array]:
    """Tangent-space velocities and accelerations of a trajectory by finite differences.

    Parameters
    ----------
    model : MjModel
    qpos : (T, nq)
    fps : frames per second

    Returns
    -------
    vmid : (T-1, nv)
        ``mj_differentiatePos(q_k, q_{k+1}) · fps``, the velocity over each frame interval.
    qvel : (T, nv)
        Mean of the neighbouring ``vmid`` (one-sided at the ends; zero for T = 1).
    qacc : (T, nv)
        ``(vmid_k − vmid_{k−1}) · fps`` (the neighbour's value at the ends).
    """
    q = np.asarray(qpos, dtype=np.float64)
    fps = _num("fps", fps)
    T, nv = len(q), model.nv
    vmid = np.zeros((max(T - 1, 0), nv))
    for k in range(T - 1):
        mujoco.mj_differentiatePos(model, vmid[k], 1.0 / fps, q[k], q[k + 1])
    qvel = np.zeros((T, nv))
    qacc = np.zeros((T, nv))
    if T >= 2:
        qvel[0], qvel[-1] = vmid[0], vmid[-1]
        qvel[1:-1] = 0.5 * (vmid[:-1] + vmid[1:])
    if T >= 3:
        qacc[1:-1] = (vmid[1:] - vmid[:-1]) * fps
        qacc[0], qacc[-1] = qacc[1], qacc[-2]
    return vmid, qvel, qacc


def _inverse_dynamics(m: mujoco.MjModel, q: Array, qvel: Array, qacc: Array) -> Array:
    """(T, nv) generalised forces of the reference with contacts off (``m``'s flags are
    restored afterwards)."""
    flags = int(m.opt.disableflags)
    m.opt.disableflags = flags | int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    try:
        d = mujoco.MjData(m)
        out = np.empty_like(qvel)
        for t in range(len(q)):
            d.qpos[:], d.qvel[:], d.qacc[:] = q[t], qvel[t], qacc[t]
            mujoco.mj_inverse(m, d)
            out[t] = d.qfrc_inverse
    finally:
        m.opt.disableflags = flags
    return out


def _free_root(model: mujoco.MjModel) -> tuple[int, int, int] | None:
    """(joint, body, dof address) of the first free joint on a child of the world."""
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            b = int(model.jnt_bodyid[j])
            return j, b, int(model.jnt_dofadr[j])
    return None


# ------------------------------------------------------------------------ rollout


_ARRAYS = (
    "qpos",
    "qvel",
    "qpos_ref",
    "ctrl",
    "torque",
    "effort",
    "effort_budget",
    "contact_force",
    "ground_force",
    "joint_error",
    "body_error",
    "root_height_error",
    "com_error",
    "residual_force_ratio",
    "residual_torque_ratio",
)


@dataclass(frozen=True, eq=False)
class Rollout:
    """A simulated tracking rollout, sampled at the reference frame times.

    Attributes
    ----------
    fps : float
    timestep : float
        Simulation timestep used, s.
    substeps : int
        Simulation steps per frame.
    control : "pd" or "actuators"
    qpos : (T, nq) simulated configurations
    qvel : (T, nv) simulated velocities
    qpos_ref : (T, nq) the reference (quaternions normalised)
    ctrl : (T, nu) actuator controls (``nu = 0`` for "pd" control)
    torque : (T, nv) generalised actuation forces (N·m, N), residual excluded
    effort : (T, C) effort of each control channel: the dof torque ("pd") or the
        actuator force ("actuators"), N·m or N
    effort_names : C channel names (dof names ``joint[:x|y|z]`` or actuator names)
    effort_budget : (C,) budget of each channel (> 0)
    effort_budget_source : C strings saying where each budget comes from
    contact_bodies : B body names
    contact_force : (T, B) normal contact force on each contact body, N
    ground_force : (T,) total normal force of all contacts with the world body, N
    joint_error : (T,) rad, RMS over hinge and ball dofs
    body_error : (T,) m, mean body-position error over the moving bodies
    root_height_error : (T,) m, |z_root − z_root_ref|
    com_error : (T,) m, |CoM − CoM_ref|
    fell : bool
    fall_frame : int or None, first frame beyond ``fall_distance``
    fall_distance : float, m
    scale : float, m
    mass : float, kg
    residual_budget : float, fraction of body weight (0 = off)
    residual_force_ratio : (T,) |F| / (M g) of the residual wrench
    residual_torque_ratio : (T,) |τ| / (M g scale)
    wall_time : float, s of simulation (without the checks)
    fall_reason : "root height", "centre of mass" (both: "root height") or None
    options : dict, the :class:`SimulateOptions` used
    info : dict, the servos' natural frequency (``omega_rad_s``) and damping ratio
        (``zeta``), where the scale and the contact bodies come from, the support-chain
        dofs, the integrator
    check_report : act_phys.report.Report or None
    """

    fps: float
    timestep: float
    substeps: int
    control: str
    qpos: Array
    qvel: Array
    qpos_ref: Array
    ctrl: Array
    torque: Array
    effort: Array
    effort_names: tuple[str, ...]
    effort_budget: Array
    effort_budget_source: tuple[str, ...]
    contact_bodies: tuple[str, ...]
    contact_force: Array
    ground_force: Array
    joint_error: Array
    body_error: Array
    root_height_error: Array
    com_error: Array
    fell: bool
    fall_frame: int | None
    fall_distance: float
    scale: float
    mass: float
    residual_budget: float
    residual_force_ratio: Array
    residual_torque_ratio: Array
    wall_time: float = 0.0
    fall_reason: str | None = None
    options: dict[str, Any] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    check_report: Any = None

    def __post_init__(self) -> None:
        for name in _ARRAYS:
            a = np.asarray(getattr(self, name), dtype=np.float64)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        T = len(self.qpos)
        if self.qpos.ndim != 2 or T == 0:
            raise InputError(f"Rollout.qpos must be (T, nq) with T >= 1, got {self.qpos.shape}")
        C, B = len(self.effort_names), len(self.contact_bodies)
        expect: dict[str, int | tuple[int, ...]] = {
            "qvel": 2,
            "qpos_ref": self.qpos.shape[1:],
            "ctrl": 2,
            "torque": self.qvel.shape[1:],
            "effort": (C,),
            "contact_force": (B,),
            "ground_force": (),
            "joint_error": (),
            "body_error": (),
            "root_height_error": (),
            "com_error": (),
            "residual_force_ratio": (),
            "residual_torque_ratio": (),
        }
        for name, tail in expect.items():
            a = getattr(self, name)
            ok = a.ndim == tail if isinstance(tail, int) else a.shape[1:] == tuple(tail)
            if a.shape[:1] != (T,) or not ok:
                raise InputError(f"Rollout.{name} has shape {a.shape}; expected {T} frames")
        if self.effort_budget.shape != (C,) or len(self.effort_budget_source) != C:
            raise InputError("Rollout.effort_budget and its sources need one entry per channel")
        if self.fall_frame is not None:
            object.__setattr__(self, "fall_frame", int(self.fall_frame))
        object.__setattr__(self, "fell", bool(self.fell))
        object.__setattr__(self, "effort_names", tuple(self.effort_names))
        object.__setattr__(self, "effort_budget_source", tuple(self.effort_budget_source))
        object.__setattr__(self, "contact_bodies", tuple(self.contact_bodies))

    # ------------------------------------------------------------- derived
    @property
    def num_frames(self) -> int:
        return len(self.qpos)

    @property
    def effort_ratio(self) -> Array:
        """(T, C) |effort| / budget."""
        return np.abs(self.effort) / self.effort_budget

    @property
    def effort_peak_ratio(self) -> Array:
        """(C,) largest |effort| / budget over the frames."""
        return self.effort_ratio.max(axis=0) if self.effort.size else np.zeros(0)

    @property
    def saturated_share(self) -> Array:
        """(C,) share of frames at which each channel is at (or beyond) its budget."""
        if not self.effort.size:
            return np.zeros(len(self.effort_names))
        return (self.effort_ratio >= 1.0 - _SATURATION).mean(axis=0)

    @property
    def summary(self) -> dict[str, Any]:
        """Scalars: errors, fall, effort against budget, residual use, sim speed."""
        T = self.num_frames
        peak = self.effort_peak_ratio
        sat = self.saturated_share
        ratio = self.effort_ratio
        worst = int(np.argmax(peak)) if len(peak) else None
        frames_saturated = (
            float((ratio >= 1.0 - _SATURATION).any(axis=1).mean()) if len(peak) else 0.0
        )
        s: dict[str, Any] = {
            "frames": T,
            "fps": self.fps,
            "duration_s": (T - 1) / self.fps,
            "timestep_s": self.timestep,
            "substeps": self.substeps,
            "control": self.control,
            "scale_m": self.scale,
            "mass_kg": self.mass,
            "fell": self.fell,
            "fall_frame": self.fall_frame,
            "fall_reason": self.fall_reason,
            "fall_time_s": None if self.fall_frame is None else self.fall_frame / self.fps,
            "fall_distance_m": self.fall_distance,
            "joint_error_rad_mean": float(self.joint_error.mean()),
            "joint_error_rad_max": float(self.joint_error.max()),
            "body_error_m_mean": float(self.body_error.mean()),
            "body_error_m_max": float(self.body_error.max()),
            "root_height_error_m_max": float(self.root_height_error.max()),
            "com_error_m_max": float(self.com_error.max()),
            "effort_channels": len(peak),
            "effort_peak_ratio_max": float(peak.max()) if len(peak) else 0.0,
            "effort_peak_channel": None if worst is None else self.effort_names[worst],
            "effort_mean_ratio": float(ratio.mean()) if len(peak) else 0.0,
            "saturated_share_mean": float(sat.mean()) if len(sat) else 0.0,
            "saturated_share_max": float(sat.max()) if len(sat) else 0.0,
            "frames_saturated_share": frames_saturated,
            "residual_budget": self.residual_budget,
            "residual_force_ratio_mean": float(self.residual_force_ratio.mean()),
            "residual_force_ratio_max": float(self.residual_force_ratio.max()),
            "residual_torque_ratio_max": float(self.residual_torque_ratio.max()),
            "ground_force_body_weight_mean": float(self.ground_force.mean()) / (self.mass * G)
            if self.mass > 0
            else None,
            "wall_time_s": self.wall_time,
            "frames_per_s": T / self.wall_time if self.wall_time > 0 else None,
        }
        if self.check_report is not None:
            s["check"] = dict(self.check_report.summary)
        return s

    def table(self) -> str:
        """A human-readable summary."""
        s = self.summary
        fall = (
            f"FELL at frame {s['fall_frame']} ({s['fall_time_s']:.2f} s, {s['fall_reason']})"
            if s["fell"]
            else "stayed up"
        )
        rows = [
            (
                "frames",
                f"{s['frames']} at {s['fps']:g} fps, {s['substeps']} sub-steps of "
                f"{1000 * s['timestep_s']:.3g} ms",
            ),
            ("control", s["control"]),
            ("fall", f"{fall} (threshold {s['fall_distance_m']:.3g} m)"),
            (
                "joint error",
                f"mean {s['joint_error_rad_mean']:.4f} rad, max {s['joint_error_rad_max']:.4f} rad",
            ),
            (
                "body position error",
                f"mean {1000 * s['body_error_m_mean']:.1f} mm, max "
                f"{1000 * s['body_error_m_max']:.1f} mm",
            ),
            (
                "effort / budget",
                f"peak {s['effort_peak_ratio_max']:.2f} "
                f"({s['effort_peak_channel']}), saturated frames "
                f"{100 * s['frames_saturated_share']:.1f} %",
            ),
            (
                "residual force",
                f"budget {s['residual_budget']:g} m·g, mean "
                f"{s['residual_force_ratio_mean']:.3f}, "
                f"max {s['residual_force_ratio_max']:.3f} m·g",
            ),
            (
                "sim speed",
                "n/a" if s["frames_per_s"] is None else f"{s['frames_per_s']:.0f} frames/s",
            ),
        ]
        if self.check_report is not None:
            c = self.check_report.summary
            for key in (
                "foot_skating_mm",
                "penetration_max_mm",
                "joint_limit_max_deg",
                "residual_force_ratio_mean",
            ):
                v = c.get(key)
                rows.append((f"check {key}", "n/a" if v is None else f"{v:.3g}"))
        w = max(len(r[0]) for r in rows)
        return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)

    def __str__(self) -> str:
        return self.table()

    # ------------------------------------------------------------- JSON / npz
    def _meta(self) -> dict[str, Any]:
        return {
            "schema": ROLLOUT_SCHEMA,
            "fps": self.fps,
            "timestep": self.timestep,
            "substeps": self.substeps,
            "control": self.control,
            "effort_names": list(self.effort_names),
            "effort_budget_source": list(self.effort_budget_source),
            "contact_bodies": list(self.contact_bodies),
            "fell": self.fell,
            "fall_frame": self.fall_frame,
            "fall_reason": self.fall_reason,
            "fall_distance": self.fall_distance,
            "scale": self.scale,
            "mass": self.mass,
            "residual_budget": self.residual_budget,
            "wall_time": self.wall_time,
            "options": self.options,
            "info": self.info,
        }

    def to_dict(
        self, *, series: bool = True, source: Mapping[str, Any] | None = None
    ) -> dict[str, Any]:
        """JSON-ready: summary, channels (budget, source, peak ratio, saturated share),
        options, the check report's dict, and (``series``) the per-frame errors;
        ``source`` says what was simulated (path, clip, model)."""
        from act_phys.report import _clean

        d: dict[str, Any] = {
            "schema": ROLLOUT_SCHEMA,
            "source": dict(source or {}),
            "summary": self.summary,
            "options": self.options,
            "info": self.info,
            "channels": [
                {
                    "name": n,
                    "budget": float(b),
                    "budget_source": src,
                    "peak_ratio": float(p),
                    "saturated_share": float(sh),
                }
                for n, b, src, p, sh in zip(
                    self.effort_names,
                    self.effort_budget,
                    self.effort_budget_source,
                    self.effort_peak_ratio,
                    self.saturated_share,
                    strict=True,
                )
            ],
            "contact_bodies": list(self.contact_bodies),
            "check": None if self.check_report is None else self.check_report.to_dict(series=False),
        }
        d["summary"].pop("check", None)
        if series:
            d["series"] = {
                "joint_error_rad": self.joint_error,
                "body_error_m": self.body_error,
                "root_height_error_m": self.root_height_error,
                "com_error_m": self.com_error,
                "residual_force_ratio": self.residual_force_ratio,
                "ground_force_N": self.ground_force,
                "contact_force_N": self.contact_force,
            }
        return _clean(d)

    def to_json(
        self,
        path: str | os.PathLike[str] | None = None,
        *,
        series: bool = True,
        source: Mapping[str, Any] | None = None,
    ) -> str:
        """The :meth:`to_dict` as JSON text; written atomically to ``path`` when given."""
        text = json.dumps(self.to_dict(series=series, source=source), indent=1, allow_nan=False)
        if path is not None:
            with atomic_path(path) as tmp:
                tmp.write_text(text + "\n")
        return text

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write every array and the metadata (and the check report) to an ``.npz``,
        atomically; it also holds ``qpos`` and ``fps`` as ``act-phys check --model``
        expects. :meth:`load` reads it back."""
        target = Path(path)
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        meta = self._meta()
        arrays["meta_json"] = np.array(json.dumps(meta))
        # A plain ``qpos`` + ``fps`` pair, so ``act-phys check``/``render`` read it as is.
        arrays["fps"] = np.array(self.fps)
        if self.check_report is not None:
            arrays["check_json"] = np.array(self.check_report.to_json())
        with atomic_path(target, suffix=".npz") as tmp:
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **arrays)
        return target

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Rollout:
        """Read a rollout written by :meth:`save`."""
        try:
            with np.load(path, allow_pickle=False) as z:
                files = set(z.files)
                missing = sorted({*_ARRAYS, "meta_json"} - files)
                if missing:
                    raise FormatError(f"not a rollout npz: missing {missing}", path=path)
                arrays = {name: np.array(z[name]) for name in _ARRAYS}
                meta = json.loads(str(z["meta_json"]))
                check_text = str(z["check_json"]) if "check_json" in files else None
        except (OSError, ValueError) as exc:
            raise FormatError(f"cannot read rollout npz: {exc}", path=path) from None
        if meta.get("schema") != ROLLOUT_SCHEMA:
            raise FormatError(
                f"rollout schema {meta.get('schema')!r}, expected {ROLLOUT_SCHEMA!r}", path=path
            )
        report = None
        if check_text is not None:
            from act_phys.report import Report

            report = Report.from_json(check_text)
        meta.pop("schema")
        kwargs: dict[str, Any] = {**arrays, **meta}
        return cls(**kwargs, check_report=report)


# ---------------------------------------------------------------------- actuators


@dataclass(frozen=True)
class _Actuation:
    """How the model's own actuators are driven (``"actuators"`` control)."""

    moment: Array  # (nu, nv) joint-transmission moment arms
    gain: Array  # (nu,)
    bias: Array  # (nu, 3): b0, b1, b2
    kp: Array  # (nu,) a servo's own stiffness in actuator space (0 for motors)
    kv: Array  # (nu,) its damping
    servo: NDArray[np.bool_]  # own stiffness (position-like) vs motor
    budget: Array
    source: tuple[str, ...]
    names: tuple[str, ...]


def _actuation(model: mujoco.MjModel, q0: Array, gains: JointGains) -> _Actuation:
    nu = model.nu
    d = mujoco.MjData(model)
    d.qpos[:] = q0
    mujoco.mj_fwdPosition(model, d)
    moment = np.zeros((nu, model.nv))
    mujoco.mju_sparse2dense(
        moment, d.actuator_moment, d.moment_rownnz, d.moment_rowadr, d.moment_colind
    )
    budget_dof = np.full(model.nv, np.inf)
    budget_dof[gains.dofs] = gains.budget
    src_dof = dict(zip(gains.dofs.tolist(), gains.budget_source, strict=True))
    names, budget, source = [], np.empty(nu), []
    kp, kv = np.empty(nu), np.empty(nu)
    servo = np.zeros(nu, dtype=bool)
    joint_trn = (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT))
    for a in range(nu):
        name = model.actuator(a).name or f"actuator{a}"
        names.append(name)
        if int(model.actuator_trntype[a]) not in joint_trn:
            raise InputError(
                f"actuator {name!r}: only joint transmissions can track a reference "
                f"(transmission type {int(model.actuator_trntype[a])})"
            )
        jnt = int(model.actuator_trnid[a, 0])
        if model.jnt_type[jnt] == mujoco.mjtJoint.mjJNT_FREE:
            raise InputError(f"actuator {name!r} drives a free joint; the root stays unactuated")
        if model.actuator_dyntype[a] != mujoco.mjtDyn.mjDYN_NONE:
            raise InputError(f"actuator {name!r} has activation dynamics, which are not supported")
        if (
            model.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_FIXED
            or model.actuator_gainprm[a, 0] <= 0
        ):
            raise InputError(f"actuator {name!r} needs a fixed positive gain")
        b = model.actuator_biasprm[a, :3]
        btype = model.actuator_biastype[a]
        r = moment[a]
        rr = float(r @ r)
        if rr == 0:
            raise InputError(f"actuator {name!r} has a zero moment arm")
        dofs = np.flatnonzero(r)
        if btype == mujoco.mjtBias.mjBIAS_AFFINE and b[1] < 0:
            servo[a] = True
            kp[a], kv[a] = -b[1], -b[2]
        elif btype == mujoco.mjtBias.mjBIAS_NONE or not np.any(b):
            kp[a] = kv[a] = 0.0  # a motor: the controller's PD on its dofs drives it
        else:
            raise InputError(
                f"actuator {name!r}: unsupported bias (type {int(btype)}, {b.tolist()})"
            )
        g = float(model.actuator_gainprm[a, 0])
        gear = math.sqrt(rr)
        if model.actuator_forcelimited[a]:
            budget[a], s = float(np.abs(model.actuator_forcerange[a]).max()), "actuator forcerange"
        elif not servo[a] and model.actuator_ctrllimited[a]:
            budget[a], s = (
                g * float(np.abs(model.actuator_ctrlrange[a]).max()),
                "actuator ctrlrange",
            )
        elif model.jnt_actfrclimited[jnt]:
            budget[a] = float(np.abs(model.jnt_actfrcrange[jnt]).max()) / gear
            s = "joint actuatorfrcrange"
        else:
            budget[a] = float(budget_dof[dofs].min()) / gear
            s = src_dof.get(int(dofs[0]), "mass rule") + (" (not enforced)" if servo[a] else "")
        budget[a] = max(budget[a], 1e-12)
        source.append(s)
    bias = np.array(model.actuator_biasprm[:, :3], dtype=np.float64)
    bias[~servo & (model.actuator_biastype == int(mujoco.mjtBias.mjBIAS_NONE))] = 0.0
    return _Actuation(
        moment=moment,
        gain=np.array(model.actuator_gainprm[:, 0], dtype=np.float64),
        bias=bias,
        kp=kp,
        kv=kv,
        servo=servo,
        budget=budget,
        source=tuple(source),
        names=tuple(names),
    )


# ------------------------------------------------------------------------ simulate


def _set_integrator(m: mujoco.MjModel, options: SimulateOptions, fps: float) -> int:
    """Set ``m``'s timestep (frames on steps) and integrator; returns steps per frame."""
    dt = options.timestep if options.timestep is not None else float(m.opt.timestep)
    n = max(1, round(1.0 / (fps * dt)))
    m.opt.timestep = 1.0 / (fps * n)
    if options.integrator != "model":
        m.opt.integrator = _INTEGRATOR[options.integrator]
    return n


def simulate(
    model: mujoco.MjModel,
    qpos: ArrayLike,
    fps: float,
    options: SimulateOptions | None = None,
) -> Rollout:
    """Track reference ``qpos`` (T, nq) at ``fps`` on ``model`` in MuJoCo.

    Parameters
    ----------
    model : MjModel
        A character from :func:`mjcf.build` or a robot MJCF; not modified.
    qpos : (T, nq)
        The reference trajectory.
    fps : float
        Its frame rate.
    options : SimulateOptions

    Returns
    -------
    Rollout
        States at the reference frame times and the tracking, fall, effort, contact and
        residual measures (see the module docstring for every definition).

    Raises
    ------
    InputError
        Wrong shapes, non-finite frames, unsupported actuators, a residual force on a
        model without a free root.
    """
    from act_phys.checks.contact import resolve_contact_bodies

    options = options or SimulateOptions()
    fps = _num("fps", fps)
    q_ref = _check_qpos(model, qpos)
    T = len(q_ref)
    control = options.control
    if control == "auto":
        control = "actuators" if model.nu > 0 else "pd"
    if control == "actuators" and model.nu == 0:
        raise InputError("control='actuators' but the model has no actuators; use 'pd'")
    from act_phys.checks.base import model_scale

    scale = options.scale if options.scale is not None else model_scale(model)
    fall_distance = (
        options.fall_distance
        if options.fall_distance is not None
        else options.fall_distance_rel * scale
    )
    root = _free_root(model)
    budget_res = options.residual_force
    if budget_res > 0 and root is None:
        raise InputError("a residual force needs a free-floating root; the model has none")

    # ----------------------------------------------------------- reference terms
    vmid, qvel_ref, qacc_ref = reference_derivatives(model, q_ref, fps)
    if T == 1:
        vmid = np.zeros((1, model.nv))
    contact_ids, contact_source = resolve_contact_bodies(model, options.contact_bodies)
    gains = joint_gains(
        model,
        q_ref,
        contact_bodies=contact_ids,
        omega=options.natural_frequency,
        zeta=options.damping_ratio,
        scale=scale,
        torque_limits=options.torque_limits,
    )
    act = _actuation(model, q_ref[0], gains) if control == "actuators" else None

    # The model the rollout (and its feed-forward) runs on: the input plus the
    # stabilising armature of the servos tuned here (see SimulateOptions.armature_ratio).
    dyn = copy.deepcopy(model)
    armature = np.zeros(model.nv)
    if options.armature_ratio is not None:
        tuned = np.ones(len(gains.dofs), dtype=bool)
        if act is not None:  # only the dofs that motors (PD of the mass rule) drive
            motor_dofs = np.flatnonzero(np.abs(act.moment[~act.servo]).sum(axis=0) > 0)
            tuned = np.isin(gains.dofs, motor_dofs)
        need = gains.inertia / options.armature_ratio - gains.inertia_subtree
        armature[gains.dofs] = np.where(tuned, np.maximum(need, 0.0), 0.0)
        dyn.dof_armature[:] += armature
    tau_ff = (
        _inverse_dynamics(dyn, q_ref, qvel_ref, qacc_ref)
        if options.feedforward
        else np.zeros_like(qvel_ref)
    )

    # Reference kinematics at the frames: body positions, CoM, actuator lengths.
    moving = np.flatnonzero(model.body_weldid[1:] != 0) + 1
    dref = mujoco.MjData(model)
    xpos_ref = np.empty((T, len(moving), 3))
    com_ref = np.empty((T, 3))
    root_body = root[1] if root is not None else (int(moving[0]) if len(moving) else 0)
    rootz_ref = np.empty(T)
    L_ref = np.zeros((T, model.nu))
    for t in range(T):
        dref.qpos[:] = q_ref[t]
        mujoco.mj_fwdPosition(model, dref)
        xpos_ref[t] = dref.xpos[moving]
        com_ref[t] = dref.subtree_com[0]
        rootz_ref[t] = dref.xpos[root_body, 2]
        L_ref[t] = dref.actuator_length
    Ld_ref = qvel_ref @ act.moment.T if act is not None else np.zeros((T, 0))
    f_ff = np.zeros((T, model.nu))
    if act is not None and options.feedforward:
        f_ff = tau_ff @ np.linalg.pinv(act.moment.T).T

    # ----------------------------------------------------------- simulation model
    m = dyn  # a copy already: the timestep, integrator and servo damping go on it
    n = _set_integrator(m, options, fps)
    h = float(m.opt.timestep)
    implicit = int(m.opt.integrator) in (
        int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST),
        int(mujoco.mjtIntegrator.mjINT_IMPLICIT),
    )

    # Servo channels tuned here: "pd" has one per actuated dof (torque through
    # qfrc_applied); "actuators" has one per motor (force through ctrl) driving the dofs
    # it moves, while servo actuators keep their own kp, kv.
    P: Array | None = None
    if act is None:
        sdofs, ch_budget = gains.dofs, gains.budget
        motors = np.zeros(0, dtype=np.int64)
    else:
        motors = np.flatnonzero(~act.servo)
        sdofs = np.flatnonzero(np.abs(act.moment[motors]).sum(axis=0) > 0)
        R = act.moment[np.ix_(motors, sdofs)]
        if len(motors) and np.linalg.matrix_rank(R) < len(sdofs):
            raise InputError(
                "the motors do not drive their dofs independently (moment-arm rank "
                f"{np.linalg.matrix_rank(R)} < {len(sdofs)} dofs)"
            )
        P = np.linalg.pinv(R.T) if len(motors) else np.zeros((0, 0))
        ch_budget = act.budget[motors]
        servo_ids = np.flatnonzero(act.servo)
    where = {int(i): k for k, i in enumerate(gains.dofs)}
    gidx = np.array([where[int(i)] for i in sdofs], dtype=np.int64)
    kp_s, kd_s = gains.kp[gidx], gains.kd[gidx]
    # Stable PD needs the damping integrated implicitly (MuJoCo's implicit integrators
    # do that for joint damping); with Euler the PD is explicit.
    spd = implicit and len(sdofs) > 0
    damp_s = kd_s + h * kp_s
    damp_full = np.zeros(model.nv)
    if act is None:
        # PD through qfrc_applied: any actuators of the model stay out of it.
        m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ACTUATION)
    if spd:
        damp_full[sdofs] = damp_s
        m.dof_damping[sdofs] += damp_s
        # The controller enforces the motors' budget on their total force (explicit part
        # plus implicit damping), so MuJoCo's clamps on the explicit part are lifted.
        m.actuator_ctrllimited[motors] = 0
        m.actuator_forcelimited[motors] = 0
    d = mujoco.MjData(m)
    d.qpos[:] = q_ref[0]
    d.qvel[:] = qvel_ref[0]
    mujoco.mj_forward(m, d)

    contact_col = {int(b): i for i, b in enumerate(contact_ids)}
    total_mass = float(model.body_subtreemass[0])
    weight = total_mass * G
    rot_inertia = 0.0
    if root is not None:
        rot_inertia = float(np.mean(_root_inertia(model, q_ref[0], root[2])))
    w_res, z_res = gains.omega, gains.zeta

    # ----------------------------------------------------------- outputs
    C = len(sdofs) if act is None else model.nu
    out_q = np.empty((T, model.nq))
    out_v = np.empty((T, model.nv))
    out_ctrl = np.zeros((T, model.nu))
    out_tau = np.zeros((T, model.nv))
    out_eff = np.zeros((T, C))
    out_cf = np.zeros((T, len(contact_ids)))
    out_gf = np.zeros(T)
    out_xpos = np.empty((T, len(moving), 3))
    out_com = np.empty((T, 3))
    out_rootz = np.empty(T)
    res_f = np.zeros(T)
    res_t = np.zeros(T)

    err = np.empty(model.nv)
    rot_err = np.empty(3)
    R_ref = np.empty(9)
    cforce = np.empty(6)
    cubic = options.interpolation == "cubic"

    # The reference over one frame interval, planned once per frame at the sub-step
    # fractions a = j/n: positions for j = 0..n+1 (the stable PD looks one step ahead),
    # velocities where the damped velocity is centred — half a step ahead for the
    # implicit end-of-step velocity, half a step back for Euler's mean velocity of the
    # step before (else the damping alone leaves an O(dt) lag) — velocities at a for the
    # residual, and the feed-forward.
    a_pos = np.arange(n + 2) / n
    a_vel = a_pos[: n + 1] + (0.5 if spd else -0.5) / n
    a_now = a_pos[: n + 1]

    def pos_basis(a: NDArray) -> NDArray:
        """(len(a), 3) weights of v_{k+½}, q̇_k, q̇_{k+1} in the tangent offset × fps."""
        if cubic:
            # Cubic Hermite in the tangent space at q_k through q_k and q_{k+1} with the
            # frame velocities as tangents.
            return np.stack((3 * a**2 - 2 * a**3, a**3 - 2 * a**2 + a, a**3 - a**2), axis=1)
        return np.stack((a, 0 * a, 0 * a), axis=1)

    def vel_basis(a: NDArray) -> NDArray:
        """(len(a), 3) weights of v_{k+½}, q̇_k, q̇_{k+1} in the reference velocity."""
        if cubic:
            return np.stack((6 * a - 6 * a**2, 3 * a**2 - 4 * a + 1, 3 * a**2 - 2 * a), axis=1)
        return np.stack((0 * a, 1 - a, a), axis=1)

    Wp, Wv, Wn = pos_basis(a_pos), vel_basis(a_vel), vel_basis(a_now)
    grid_q = np.empty((n + 2, model.nq))

    def plan(k: int) -> tuple[NDArray, NDArray, NDArray]:
        """Reference velocities (damping), velocities (now) and feed-forward of interval
        k; fills ``grid_q``."""
        k1 = min(k + 1, T - 1)
        basis = np.stack((vmid[k], qvel_ref[k], qvel_ref[k1]))
        delta = Wp @ basis
        for j in range(n + 2):
            grid_q[j] = q_ref[k]
            mujoco.mj_integratePos(m, grid_q[j], delta[j], 1.0 / fps)
        ff = (1.0 - a_now)[:, None] * tau_ff[k] + a_now[:, None] * tau_ff[k1]
        return Wv @ basis, Wn @ basis, ff

    def servo(j: int, vr: NDArray, ff: NDArray) -> tuple[NDArray, NDArray]:
        """The tuned channels' (applied, total) forces at sub-step j of the interval."""
        v = d.qvel[sdofs]
        if spd:
            # Stable PD (Tan, Liu & Turk 2011): the spring acts on the position predicted
            # one step ahead, τ = kp (q_ref(t+h) − q − h q̇⁺) + kd (q̇_ref − q̇⁺) + τ_ff,
            # with q̇⁺ the end-of-step velocity. MuJoCo's implicit joint damping
            # (kd + h kp) supplies −(kd + h kp) q̇⁺; the rest is applied explicitly.
            mujoco.mj_differentiatePos(m, err, 1.0, d.qpos, grid_q[j + 1])
            applied = kp_s * err[sdofs] + kd_s * vr[sdofs] + ff[sdofs]
            implicit_now = damp_s * v
        else:
            mujoco.mj_differentiatePos(m, err, 1.0, d.qpos, grid_q[j])
            applied = kp_s * err[sdofs] + kd_s * (vr[sdofs] - v) + ff[sdofs]
            implicit_now = np.zeros_like(v)
        if P is not None:
            applied, implicit_now = P @ applied, P @ implicit_now
        total = applied - implicit_now  # at the step's start velocity
        if options.clip_torque:
            over = np.abs(total) > ch_budget
            if over.any():
                total = np.clip(total, -ch_budget, ch_budget)
                # Saturated: apply the clipped force outright (cancel the implicit part).
                applied = np.where(over, total + implicit_now, applied)
        return applied, total

    def control_step(k: int, j: int, refs: tuple) -> tuple[NDArray, float, float]:
        """Set the controls at sub-step j of interval k (time t_k + j/(n fps)); returns
        the tuned channels' total force and the residual's use."""
        v_damp, v_now, ff = refs
        applied, total = servo(j, v_damp[j], ff[j])
        if act is None:
            d.qfrc_applied[sdofs] = applied
        else:
            d.ctrl[motors] = applied / act.gain[motors]
            if len(servo_ids):
                # ctrl that makes a servo's force f_ff + kp (L_ref − L) + kv (L̇_ref − L̇).
                a, k1, sv = j / n, min(k + 1, T - 1), servo_ids
                Lr = (1.0 - a) * L_ref[k, sv] + a * L_ref[k1, sv]
                Ldr = (1.0 - a) * Ld_ref[k, sv] + a * Ld_ref[k1, sv]
                fr = (1.0 - a) * f_ff[k, sv] + a * f_ff[k1, sv]
                ctrl = (fr + act.kp[sv] * Lr + act.kv[sv] * Ldr - act.bias[sv, 0]) / act.gain[sv]
                lim = model.actuator_ctrllimited[sv].astype(bool)
                lo, hi = model.actuator_ctrlrange[sv, 0], model.actuator_ctrlrange[sv, 1]
                d.ctrl[sv] = np.where(lim, np.clip(ctrl, lo, hi), ctrl)
        fr_use = tr_use = 0.0
        if budget_res > 0 and root is not None:
            fr_use, tr_use = residual(grid_q[j], v_now[j])
        return total, fr_use, tr_use

    def residual(qr: NDArray, vr: NDArray) -> tuple[float, float]:
        """Set the root's residual wrench; returns its use (force / weight, torque /
        (weight × scale))."""
        assert root is not None
        jq, rd, body = int(model.jnt_qposadr[root[0]]), root[2], root[1]
        R = d.xmat[body].reshape(3, 3)
        quat, ref_quat = d.qpos[jq + 3 : jq + 7], qr[jq + 3 : jq + 7]
        mujoco.mju_quat2Mat(R_ref, ref_quat)
        e_p = qr[jq : jq + 3] - d.qpos[jq : jq + 3]
        de_p = vr[rd : rd + 3] - d.qvel[rd : rd + 3]
        mujoco.mju_subQuat(rot_err, ref_quat, quat)  # body frame: quat ⊗ exp(err) = ref
        e_r = R @ rot_err
        de_r = R_ref.reshape(3, 3) @ vr[rd + 3 : rd + 6] - R @ d.qvel[rd + 3 : rd + 6]
        F = total_mass * (w_res**2 * e_p + 2 * z_res * w_res * de_p)
        tq = rot_inertia * (w_res**2 * e_r + 2 * z_res * w_res * de_r)
        f_max, t_max = budget_res * weight, budget_res * weight * scale
        nf, nt = float(np.linalg.norm(F)), float(np.linalg.norm(tq))
        if nf > f_max:
            F *= f_max / nf
            nf = f_max
        if nt > t_max:
            tq *= t_max / nt
            nt = t_max
        d.xfrc_applied[body, :3] = F
        d.xfrc_applied[body, 3:] = tq
        return nf / weight, nt / (weight * scale)

    def record(k: int, q: NDArray, v: NDArray, total: NDArray, use: tuple) -> None:
        """Store frame k (state before the step; forces of the step's forward pass)."""
        out_q[k], out_v[k] = q, v
        out_ctrl[k] = d.ctrl
        out_tau[k] = d.qfrc_actuator + d.qfrc_applied - damp_full * v
        if act is None:
            out_eff[k] = total
        else:
            out_eff[k] = d.actuator_force
            out_eff[k, motors] = total
        out_xpos[k] = d.xpos[moving]
        out_com[k] = d.subtree_com[0]
        out_rootz[k] = d.xpos[root_body, 2]
        res_f[k], res_t[k] = use[0], use[1]
        for i in range(d.ncon):
            c = d.contact[i]
            if c.efc_address < 0:
                continue
            b1, b2 = int(model.geom_bodyid[c.geom[0]]), int(model.geom_bodyid[c.geom[1]])
            mujoco.mj_contactForce(m, d, i, cforce)
            fn = float(cforce[0])
            for b in (b1, b2):
                col = contact_col.get(b)
                if col is not None:
                    out_cf[k, col] += fn
            if model.body_weldid[b1] == 0 or model.body_weldid[b2] == 0:
                out_gf[k] += fn

    bar = None
    if options.progress:
        from tqdm import tqdm

        bar = tqdm(total=T, unit="frame", desc="simulate")
    t0 = time.perf_counter()
    for k in range(T):
        last = k == T - 1
        # The last frame is the end (j = n) of the last interval.
        kk, j0 = (T - 2, n) if last and T >= 2 else (k, 0)
        refs = plan(kk)
        for s in range(1 if last else n):
            # step1: positions and velocities (kinematics, contacts, actuator lengths);
            # then the controls; step2: forces, constraint solve, integration.
            mujoco.mj_step1(m, d)
            if s == 0:
                q0, v0 = d.qpos.copy(), d.qvel.copy()
            total, fu, tu = control_step(kk, j0 + s, refs)
            if last:
                mujoco.mj_forward(m, d)
            else:
                mujoco.mj_step2(m, d)
            if s == 0:
                record(k, q0, v0, total, (fu, tu))
        if bar is not None:
            bar.update(1)
    wall = time.perf_counter() - t0
    if bar is not None:
        bar.close()

    # ----------------------------------------------------------- measures
    jerr = np.zeros(T)
    rot_dofs = np.array(
        [
            i
            for i in range(model.nv)
            if int(model.jnt_type[model.dof_jntid[i]])
            in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_BALL))
        ],
        dtype=np.int64,
    )
    if len(rot_dofs):
        for t in range(T):
            mujoco.mj_differentiatePos(model, err, 1.0, q_ref[t], out_q[t])
            jerr[t] = math.sqrt(float(np.mean(err[rot_dofs] ** 2)))
    berr = np.linalg.norm(out_xpos - xpos_ref, axis=-1).mean(axis=1) if len(moving) else np.zeros(T)
    herr = np.abs(out_rootz - rootz_ref) if root is not None else np.zeros(T)
    cerr = np.linalg.norm(out_com - com_ref, axis=-1) if root is not None else np.zeros(T)
    beyond = np.flatnonzero((herr > fall_distance) | (cerr > fall_distance))
    fall_frame = int(beyond[0]) if len(beyond) else None
    fall_reason = None
    if fall_frame is not None:
        fall_reason = "root height" if herr[fall_frame] > fall_distance else "centre of mass"

    if act is None:
        names, eff_budget, eff_src = gains.names, gains.budget, gains.budget_source
    else:
        assert act is not None
        names, eff_budget, eff_src = act.names, act.budget, act.source

    report = None
    if options.check:
        from act_phys.checks import check

        report = check(model, out_q, fps, scale=scale)

    return Rollout(
        fps=fps,
        timestep=float(m.opt.timestep),
        substeps=n,
        control=control,
        qpos=out_q,
        qvel=out_v,
        qpos_ref=q_ref,
        ctrl=out_ctrl,
        torque=out_tau,
        effort=out_eff,
        effort_names=names,
        effort_budget=eff_budget,
        effort_budget_source=eff_src,
        contact_bodies=tuple(model.body(int(b)).name for b in contact_ids),
        contact_force=out_cf,
        ground_force=out_gf,
        joint_error=jerr,
        body_error=berr,
        root_height_error=herr,
        com_error=cerr,
        fell=fall_frame is not None,
        fall_frame=fall_frame,
        fall_distance=float(fall_distance),
        scale=float(scale),
        mass=total_mass,
        residual_budget=float(budget_res),
        residual_force_ratio=res_f,
        residual_torque_ratio=res_t,
        wall_time=wall,
        fall_reason=fall_reason,
        options=options.to_dict(),
        info={
            "omega_rad_s": gains.omega,
            "zeta": gains.zeta,
            "scale_source": "given" if options.scale is not None else "act_phys.checks.model_scale",
            "contact_source": contact_source,
            "support_dofs": [n for n, sup in zip(gains.names, gains.support, strict=True) if sup],
            "integrator": mujoco.mjtIntegrator(int(m.opt.integrator)).name,
            "armature": {
                name: float(armature[i])
                for name, i in zip(gains.names, gains.dofs, strict=True)
                if armature[i] > 0
            },
        },
        check_report=report,
    )


def _root_inertia(model: mujoco.MjModel, q0: Array, rdof: int) -> Array:
    """Diagonal of the joint-space inertia at the root's three rotational dofs, kg·m²."""
    d = mujoco.MjData(model)
    d.qpos[:] = q0
    mujoco.mj_fwdPosition(model, d)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, d, M)
    return np.diag(M)[rdof + 3 : rdof + 6].copy()


# --------------------------------------------------------------------------- scene


def has_floor(model: mujoco.MjModel) -> bool:
    """Whether the world body carries a collidable plane."""
    return any(
        int(model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_PLANE)
        and int(model.geom_bodyid[g]) == 0
        and (model.geom_contype[g] or model.geom_conaffinity[g])
        for g in range(model.ngeom)
    )


def add_floor(spec: mujoco.MjSpec, *, height: float = 0.0) -> mujoco.MjsGeom:
    """Add a collidable floor plane at world ``z = height`` (m) to ``spec``.

    Robot MJCFs often come without one; tracking a motion on the ground needs it.
    """
    geom = spec.worldbody.add_geom(
        name="act_phys_floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0.0, 0.0, 0.05],
        pos=[0.0, 0.0, float(height)],
        rgba=[0.3, 0.34, 0.38, 1.0],
    )
    geom.contype = 1
    geom.conaffinity = 1
    return geom


def lowest_point(model: mujoco.MjModel, qpos: ArrayLike) -> Array:
    """(T,) world z of the lowest point of any collidable non-world geom per frame, m."""
    from act_phys.checks.contact import geom_lowest

    q = _check_qpos(model, qpos)
    geoms = np.array(
        [
            g
            for g in range(model.ngeom)
            if model.geom_bodyid[g] != 0
            and (model.geom_contype[g] or model.geom_conaffinity[g])
            and int(model.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_PLANE)
        ],
        dtype=np.int64,
    )
    if not len(geoms):
        raise InputError("the model has no collidable geoms off the world body")
    d = mujoco.MjData(model)
    xpos = np.empty((len(q), model.ngeom, 3))
    xmat = np.empty((len(q), model.ngeom, 9))
    for t in range(len(q)):
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(model, d)
        xpos[t], xmat[t] = d.geom_xpos, d.geom_xmat
    z, _ = geom_lowest(model, geoms, xpos, xmat)
    return z.min(axis=1)


def lower_to_floor(model: mujoco.MjModel, qpos: ArrayLike, *, height: float = 0.0) -> Array:
    """``qpos`` (T, nq) with the free root shifted vertically so that the lowest
    collidable point of the first frame touches ``z = height`` (one shift for all frames)."""
    root = _free_root(model)
    if root is None:
        raise InputError("lower_to_floor needs a free-floating root")
    q = _check_qpos(model, qpos)
    dz = float(height) - float(lowest_point(model, q[:1])[0])
    q[:, int(model.jnt_qposadr[root[0]]) + 2] += dz
    return q
