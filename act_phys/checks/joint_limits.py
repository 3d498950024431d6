"""Family 4 — joint limits.

Per limited joint (``model.jnt_limited``) and frame, how far the joint is beyond its
``model.jnt_range``:

- hinge: ``max(lo - q, q - hi, 0)`` in degrees;
- ball: a cone limit, as MuJoCo applies it — the rotation angle of the joint's
  quaternion, ``2·atan2(|v|, |w|)`` (sign-invariant), beyond ``range[1]``, in degrees;
- slide: the same per-axis excess as a hinge, in metres (reported apart from angles).

A model built by ``mjcf.build`` with ``hinge3`` joints has per-axis limits as three
hinges, so "per axis" falls out of the hinge case. Free joints carry no limits.
Reported: the largest excess (deg), the share of frames with some joint beyond its
range by more than the tolerance (0.5° by default), and the worst joints.
"""

from __future__ import annotations

import mujoco
import numpy as np

from act_phys.checks.base import CheckContext, CheckOptions, FamilyResult

__all__ = ["run"]

_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_BALL = int(mujoco.mjtJoint.mjJNT_BALL)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)


def run(ctx: CheckContext, *, options: CheckOptions | None = None) -> FamilyResult:
    """Joint-limit excess (see the module docstring).

    Series
    ------
    excess_deg : (T, J) excess of each limited hinge or ball joint, degrees
    excess_m : (T, S) excess of each limited slide joint, m
    max_excess_deg : (T,) the largest angular excess in the frame, degrees
    """
    opt = options or CheckOptions()
    m = ctx.model
    q = ctx.qpos
    T = ctx.num_frames
    limited = np.flatnonzero(np.asarray(m.jnt_limited, dtype=bool))
    ang_ids = np.asarray(
        [j for j in limited if int(m.jnt_type[j]) in (_HINGE, _BALL)], dtype=np.int64
    )
    lin_ids = np.asarray([j for j in limited if int(m.jnt_type[j]) == _SLIDE], dtype=np.int64)
    ex_ang = np.zeros((T, len(ang_ids)))
    is_hinge = np.asarray([int(m.jnt_type[j]) == _HINGE for j in ang_ids], dtype=bool)
    if is_hinge.any():
        ids = ang_ids[is_hinge]
        x = q[:, m.jnt_qposadr[ids]]
        lo, hi = m.jnt_range[ids, 0], m.jnt_range[ids, 1]
        ex_ang[:, is_hinge] = np.maximum(np.maximum(lo - x, x - hi), 0.0)
    if (~is_hinge).any():
        ids = ang_ids[~is_hinge]
        quat = q[:, m.jnt_qposadr[ids][:, None] + np.arange(4)]  # (T, N, 4)
        angle = 2.0 * np.arctan2(np.linalg.norm(quat[..., 1:], axis=-1), np.abs(quat[..., 0]))
        ex_ang[:, ~is_hinge] = np.maximum(angle - m.jnt_range[ids, 1], 0.0)
    ex_ang = np.degrees(ex_ang)
    ex_lin = np.zeros((T, len(lin_ids)))
    if lin_ids.size:
        x = q[:, m.jnt_qposadr[lin_ids]]
        lo, hi = m.jnt_range[lin_ids, 0], m.jnt_range[lin_ids, 1]
        ex_lin = np.maximum(np.maximum(lo - x, x - hi), 0.0)
    tol_deg = float(opt.joint_limit_tolerance_deg)
    tol_m = float(opt.joint_limit_tolerance_m)
    names_ang = [m.joint(int(j)).name or f"joint{j}" for j in ang_ids]
    names_lin = [m.joint(int(j)).name or f"joint{j}" for j in lin_ids]
    max_ang = ex_ang.max(axis=1) if ang_ids.size else np.zeros(T)
    over = (max_ang > tol_deg) | (ex_lin > tol_m).any(axis=1)
    worst = []
    if ang_ids.size:
        jm = ex_ang.max(axis=0)
        for k in np.argsort(-jm)[: opt.worst]:
            if jm[k] <= 0:
                break
            worst.append(
                {
                    "joint": names_ang[k],
                    "max_deg": float(jm[k]),
                    "frames_pct": float(100.0 * np.mean(ex_ang[:, k] > tol_deg)),
                }
            )
    summary = {
        "joint_limit_max_deg": float(max_ang.max()) if ang_ids.size else 0.0,
        "joint_limit_mean_deg": float(max_ang.mean()) if ang_ids.size else 0.0,
        "joint_limit_frames_pct": float(100.0 * np.mean(over)),
        "joint_limit_slide_max_mm": float(ex_lin.max() * 1000.0) if lin_ids.size else 0.0,
        "limited_joints": len(ang_ids) + len(lin_ids),
    }
    return FamilyResult(
        name="joint_limits",
        series={"excess_deg": ex_ang, "excess_m": ex_lin, "max_excess_deg": max_ang},
        summary=summary,
        thresholds={
            "joint_limit_tolerance_deg": tol_deg,
            "joint_limit_tolerance_m": tol_m,
        },
        details={
            "worst_joints": worst,
            "columns": {"excess_deg": names_ang, "excess_m": names_lin},
        },
    )
