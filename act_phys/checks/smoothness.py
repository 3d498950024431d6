"""Smoothness: joint jerk, positional jitter and root acceleration spikes.

Definitions
-----------
Joint jerk (rad/s³). The third difference of the joint angles times ``fps³``, taken in
velocity space: the per-interval joint velocities ``v[t] = mj_differentiatePos(q[t],
q[t+1]) * fps`` (for a hinge exactly the angle difference; for a ball joint the local
angular velocity vector), then their second difference times ``fps²``. Per joint the
magnitude of that vector (for a hinge its absolute value, for a ball joint the norm of
its three components, so the number does not depend on the joint's axes). ``jerk`` is
the mean over hinge and ball joints and over the ``T - 3`` stencils: for a robot with
hinge joints only this is exactly "mean abs third difference of joint angles × fps³",
the definition of the GMR baseline. Free, slide and fixed joints are left out.

Jitter (mm). The high-frequency part of the body positions: each body's world position
minus its local quintic fit over a window of about ``jitter_window`` seconds, at least 9
frames (a Savitzky–Golay smoother, which passes the underlying motion's polynomial
content up to degree 5 through unchanged, so a fast but smooth motion leaves almost no
residual, unlike a Gaussian smoother that flattens every curve: on a test arm whose
hand moves at 2 m/s the clean residual is 0.12 mm at 20 fps and 0.02 mm at 30-120 fps,
where a cubic fit leaks 0.2-0.8 mm). The residual of white
noise through this filter keeps a known share ``1 - 2 h0 + sum h²`` of its variance
(``h`` the filter taps); dividing it out makes ``jitter_mm`` an unbiased estimate of the
per-coordinate standard deviation of noise added to the positions: positions with
i.i.d. noise of σ mm per coordinate score σ. ``jitter_mm`` is the RMS over bodies,
coordinates and the frames where the window fits; the per-frame series is the RMS over
bodies and coordinates. Aggregate
the series over a span of frames as an RMS (the square root of the mean square), not
as a mean: a mean of per-frame RMS values is biased low.

Root acceleration spikes. The root body's linear acceleration by second differences of
its position, ``|a|`` (m/s²). A frame is a spike when ``|a|`` exceeds both an absolute
floor ``spike_g · g`` (so the ordinary bumps of a calm clip never count) and a robust
z-score ``median + spike_z · 1.4826 · MAD`` over the clip (so the ordinary peaks of a
vigorous clip never count). A one-frame teleport of the root by δ shows as three spike
frames of ``δ fps²``, ``2 δ fps²``, ``δ fps²``.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray
from scipy.signal import savgol_coeffs

from act_phys.checks.base import CheckContext, FamilyResult
from act_phys.errors import InputError

__all__ = [
    "NAME",
    "interval_velocities",
    "jitter_residual",
    "joint_jerk",
    "root_acceleration",
    "run",
]

NAME = "smoothness"
G0 = 9.80665
_MAD_TO_SIGMA = 1.4826  # MAD of a normal distribution times this is its sigma


def interval_velocities(model: mujoco.MjModel, qpos: NDArray[np.float64], fps: float):
    """(T - 1, nv) generalised velocity over each frame interval, ``mj_differentiatePos``."""
    T = qpos.shape[0]
    v = np.empty((max(T - 1, 0), model.nv))
    dt = 1.0 / fps
    for t in range(T - 1):
        mujoco.mj_differentiatePos(model, v[t], dt, qpos[t], qpos[t + 1])
    return v


def _rotational_joints(model: mujoco.MjModel) -> list[tuple[int, int, int]]:
    """(joint id, first dof, dof count) of the hinge and ball joints."""
    out = []
    for j in range(model.njnt):
        typ = model.jnt_type[j]
        if typ == mujoco.mjtJoint.mjJNT_HINGE:
            out.append((j, int(model.jnt_dofadr[j]), 1))
        elif typ == mujoco.mjtJoint.mjJNT_BALL:
            out.append((j, int(model.jnt_dofadr[j]), 3))
    return out


def joint_jerk(
    model: mujoco.MjModel, velocities: NDArray[np.float64], fps: float
) -> tuple[NDArray[np.float64], list[int]]:
    """Jerk magnitude per hinge/ball joint per stencil, rad/s³.

    Parameters
    ----------
    velocities : (T - 1, nv) per-interval velocities (:func:`interval_velocities`).

    Returns
    -------
    jerk : (T - 3, Jr); stencil ``t`` uses frames ``t .. t + 3``.
    joints : the Jr joint ids (hinge and ball joints, in model order).
    """
    joints = _rotational_joints(model)
    n_st = max(velocities.shape[0] - 2, 0)
    if n_st == 0 or not joints:
        return np.zeros((n_st, len(joints))), [j for j, _, _ in joints]
    j3 = np.diff(velocities, n=2, axis=0) * fps * fps  # (T - 3, nv)
    out = np.empty((n_st, len(joints)))
    for i, (_, adr, n) in enumerate(joints):
        out[:, i] = np.linalg.norm(j3[:, adr : adr + n], axis=1)
    return out, [j for j, _, _ in joints]


#: Degree of the local polynomial fit of the jitter smoother.
JITTER_ORDER = 5


def _window(fps: float, seconds: float) -> int:
    w = max(round(seconds * fps), JITTER_ORDER + 4)
    return w if w % 2 else w + 1


def jitter_residual(
    positions: NDArray[np.float64], fps: float, window_s: float = 0.2
) -> tuple[NDArray[np.float64], int, float]:
    """High-frequency residual of positions (T, N, 3) against a local quintic fit.

    Returns
    -------
    residual : (T - w + 1, N, 3) at frames ``h .. T - h - 1`` (``h = w // 2``), m,
        already divided by the square root of the filter's white-noise retention, so its
        RMS estimates the per-coordinate noise standard deviation.
    w : the window in frames (odd, >= 9).
    retention : the share of a white noise's variance the residual keeps.
    """
    w = _window(fps, window_s)
    T = positions.shape[0]
    if T < w:
        return np.zeros((0, *positions.shape[1:])), w, 1.0
    h = savgol_coeffs(w, JITTER_ORDER)  # symmetric taps, centre at w // 2
    smooth = np.zeros((T - w + 1, *positions.shape[1:]))
    for k in range(w):
        smooth += h[k] * positions[k : T - w + 1 + k]
    half = w // 2
    res = positions[half : T - half] - smooth
    retention = float(1.0 - 2.0 * h[half] + np.sum(h * h))
    return res / np.sqrt(retention), w, retention


def root_acceleration(positions: NDArray[np.float64], fps: float) -> NDArray[np.float64]:
    """(T,) magnitude of the second difference of a (T, 3) path times fps², m/s²;
    NaN at the first and last frame."""
    a = np.full(positions.shape[0], np.nan)
    if positions.shape[0] >= 3:
        a[1:-1] = np.linalg.norm(np.diff(positions, n=2, axis=0), axis=1) * fps * fps
    return a


def _root_body(model: mujoco.MjModel) -> int:
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
            return int(model.jnt_bodyid[j])
    return 1 if model.nbody > 1 else 0


def run(
    ctx: CheckContext,
    *,
    spike_g: float = 2.0,
    spike_z: float = 6.0,
    jitter_window: float = 0.2,
) -> FamilyResult:
    """Jerk, jitter and root acceleration spikes of a qpos trajectory.

    Parameters
    ----------
    ctx : CheckContext
    spike_g : float
        Absolute floor of a root acceleration spike, in units of g.
    spike_z : float
        Robust z-score a spike must also exceed.
    jitter_window : float
        Length of the local quintic fit, s (at least 9 frames, odd).

    Returns
    -------
    FamilyResult
        series: ``jerk`` (T,) rad/s³, mean over joints of the stencil on frames
        ``t-1 .. t+2`` (NaN at frames 0, T-2, T-1); ``jitter_mm`` (T,) (NaN where the
        window does not fit); ``root_acc`` (T,) m/s² (NaN at the ends);
        ``root_acc_spike`` (T,) bool.
        summary: ``jerk`` (rad/s³), ``jerk_max`` (worst joint's mean), ``jitter_mm``,
        ``jitter_max_body_mm``, ``root_acc_spike_frames``, ``root_acc_max`` (m/s²).
    """
    if not spike_g > 0 or not spike_z > 0:
        raise InputError(f"spike_g and spike_z must be positive, got {spike_g}, {spike_z}")
    if not jitter_window > 0:
        raise InputError(f"jitter_window must be positive, got {jitter_window}")
    m, fps, T = ctx.model, ctx.fps, ctx.num_frames
    g = float(np.linalg.norm(m.opt.gravity)) or G0

    # Jerk -------------------------------------------------------------------------
    # the context's per-interval differences (mj_differentiatePos), shared with qvel/qacc
    jj, jids = joint_jerk(m, ctx._forward_differences, fps)
    jerk_series = np.full(T, np.nan)
    if jj.size:
        jerk_series[1 : T - 2] = jj.mean(axis=1)
    per_joint = jj.mean(axis=0) if jj.size else np.zeros(len(jids))
    worst = np.argsort(-per_joint)[:5]

    # Jitter ---------------------------------------------------------------------------
    bodies = np.array([b for b in range(1, m.nbody) if m.body_weldid[b] != 0], dtype=np.int64)
    jitter_series = np.full(T, np.nan)
    jitter_mm = jitter_body_max = None
    wframes = None
    body_rms = np.zeros(0)
    if bodies.size:
        res, wframes, _ = jitter_residual(ctx.xpos[:, bodies], fps, jitter_window)
        if res.shape[0]:
            half = wframes // 2
            sq = res * res
            jitter_series[half : T - half] = 1000.0 * np.sqrt(sq.mean(axis=(1, 2)))
            jitter_mm = float(1000.0 * np.sqrt(sq.mean()))
            body_rms = 1000.0 * np.sqrt(sq.mean(axis=(0, 2)))
            jitter_body_max = float(body_rms.max())

    # Root acceleration spikes -------------------------------------------------------
    root = _root_body(m)
    acc = root_acceleration(ctx.xpos[:, root], fps)
    inner = acc[np.isfinite(acc)]
    spikes = np.zeros(T, dtype=bool)
    thr = spike_g * g
    if inner.size:
        med = float(np.median(inner))
        mad = float(np.median(np.abs(inner - med)))
        thr = max(thr, med + spike_z * _MAD_TO_SIGMA * mad)
        spikes = np.nan_to_num(acc, nan=0.0) > thr

    summary: dict[str, float | int | None] = {
        "jerk": float(jj.mean()) if jj.size else None,
        "jerk_max": float(per_joint.max()) if jj.size else None,
        "jitter_mm": jitter_mm,
        "jitter_max_body_mm": jitter_body_max,
        "root_acc_spike_frames": int(spikes.sum()),
        "root_acc_max": float(inner.max()) if inner.size else None,
    }
    thresholds = {
        "spike_g": float(spike_g),
        "spike_z": float(spike_z),
        "root_acc_spike_m_s2": float(thr),
        "jitter_window_s": float(jitter_window),
    }
    if wframes is not None:
        thresholds["jitter_window_frames"] = float(wframes)
    details = {
        "worst_jerk_joints": {
            m.joint(jids[i]).name or f"joint{jids[i]}": float(per_joint[i]) for i in worst
        }
        if jj.size
        else {},
        "worst_jitter_bodies": {
            m.body(int(bodies[i])).name or f"body{int(bodies[i])}": float(body_rms[i])
            for i in np.argsort(-body_rms)[:5]
        },
        "root_body": m.body(root).name,
        "spike_frames": np.flatnonzero(spikes).tolist(),
    }
    series = {
        "jerk": jerk_series,
        "jitter_mm": jitter_series,
        "root_acc": acc,
        "root_acc_spike": spikes,
    }
    return FamilyResult(
        NAME, series=series, summary=summary, thresholds=thresholds, details=details
    )
