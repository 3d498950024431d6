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
minus its local polynomial fit of degree ``w - 2`` over ``w = jitter_frames`` (7) frames,
a Savitzky–Golay residual with a single degree of freedom, i.e. the sixth finite
difference scaled. The residual of white noise through this filter keeps a known share
``1 - 2 h0 + sum h²`` of its variance (``h`` the filter taps); dividing it out makes
``jitter_mm`` an unbiased estimate of the per-coordinate standard deviation of noise
added to the positions: positions with i.i.d. noise of σ mm per coordinate score σ.

Why seven frames at every frame rate, not a window in seconds: the residual of a sixth
difference is ``(2 sin(π f / fps))^6 / sqrt(924)`` of a sinusoid of frequency ``f``,
below 4 % up to ``fps / 6`` and then rising steeply, so it keeps white noise (flat up to
``fps / 2``) and rejects the motion below ``fps / 6``; a wider window, or a lower degree,
leaks more of a fast gait. Measured on the clean clips as the detection benchmark
prepares them (RMS over bodies, in % of scale; the previous smoother, a quintic over
max(0.2 s, 9 frames), in brackets): fox Walk 0.09 (0.17), fox Run 1.63 (2.77), horse
Trot 0.25 (0.37), bird Walk 0.36 (0.47), CMU 01_01 at 120 fps 0.035 (0.087: its 25-frame
window leaked the capture's own motion). The fox Run
(paws at up to 15 m/s, half a metre per frame at 30 fps) is faster than its frame rate
resolves: no temporal smoother tells its motion from noise, and 1.6 % of scale is its
measured floor. The estimate of a 1 %-of-scale noise on a clip whose clean floor is
``c`` reads ``sqrt(1 + c²)`` %: within 10 % for every clean clip above but the fox Run.

``jitter_mm`` is the RMS over bodies, coordinates and the frames where the filter fits;
the per-frame series ``jitter_mm`` the RMS over bodies and coordinates. Aggregate that
series over a span of frames as an RMS (the square root of the mean square), not as a
mean: a mean of per-frame RMS values is biased low.

Jitter flag. ``jitter_local_mm`` is the square root of the *median* of the per-frame mean
squares over ``jitter_flag_frames`` (7) centred frames, and ``jitter`` marks the frames
where it exceeds ``jitter_tolerance`` (0.5 % of scale,
:class:`~act_phys.checks.CheckOptions`). A single frame's value is a poor estimate when
the noise has few sources (noise on the root alone moves every body the same way: three
numbers per frame, and neighbouring residuals of a sixth difference are correlated by
-0.86), so the flag pools neighbours; a median rather than a mean keeps the edges of a
noisy stretch where they are (a mean over 7 frames of a noise 4x the tolerance reads
above it 3 frames beyond the stretch), at the price of reading low by up to 11 % (the
median of a chi-square with 3 degrees of freedom over its mean) when the noise has few
sources. The filter itself reaches 3 frames: a frame next to a noisy one is not smooth.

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

from act_phys.checks.base import CheckContext, CheckOptions, FamilyResult
from act_phys.errors import InputError

__all__ = [
    "JITTER_FRAMES",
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


#: Frames of the jitter filter by default (a polynomial of degree 5 through 7 frames).
JITTER_FRAMES = 7
#: Frames over which the per-frame jitter flag takes its RMS, by default.
JITTER_FLAG_FRAMES = 7


def jitter_residual(
    positions: NDArray[np.float64], frames: int = JITTER_FRAMES
) -> tuple[NDArray[np.float64], float]:
    """High-frequency residual of positions (T, N, 3) against a local polynomial fit of
    degree ``frames - 2`` over ``frames`` frames (odd, >= 3).

    Returns
    -------
    residual : (T - w + 1, N, 3) at frames ``h .. T - h - 1`` (``h = frames // 2``), m,
        already divided by the square root of the filter's white-noise retention, so its
        RMS estimates the per-coordinate noise standard deviation.
    retention : the share of a white noise's variance the residual keeps.
    """
    w = int(frames)
    if w < 3 or w % 2 == 0:
        raise InputError(f"jitter_frames must be an odd number >= 3, got {frames!r}")
    T = positions.shape[0]
    h = savgol_coeffs(w, w - 2)  # symmetric taps, centre at w // 2
    half = w // 2
    retention = float(1.0 - 2.0 * h[half] + np.sum(h * h))
    if T < w:
        return np.zeros((0, *positions.shape[1:])), retention
    smooth = np.zeros((T - w + 1, *positions.shape[1:]))
    for k in range(w):
        smooth += h[k] * positions[k : T - w + 1 + k]
    res = positions[half : T - half] - smooth
    return res / np.sqrt(retention), retention


def _running_median(x: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """Median of ``x`` (T,) over a centred window of ``n`` (odd) samples, truncated at
    the ends (edge samples repeated, so a window keeps ``n`` values)."""
    k = n // 2
    if x.size == 0 or k == 0:
        return x.copy()
    padded = np.pad(x, k, mode="edge")
    return np.median(np.lib.stride_tricks.sliding_window_view(padded, n), axis=1)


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
    jitter_frames: int = JITTER_FRAMES,
    jitter_flag_frames: int = JITTER_FLAG_FRAMES,
    options: CheckOptions | None = None,
) -> FamilyResult:
    """Jerk, jitter and root acceleration spikes of a qpos trajectory.

    Parameters
    ----------
    ctx : CheckContext
    spike_g : float
        Absolute floor of a root acceleration spike, in units of g.
    spike_z : float
        Robust z-score a spike must also exceed.
    jitter_frames : int
        Frames of the jitter filter (odd, >= 3; polynomial degree ``jitter_frames - 2``).
    jitter_flag_frames : int
        Frames (odd, >= 1) over which the jitter flag takes its median mean square.
    options : CheckOptions
        ``jitter_tolerance`` (default 0.5 % of scale) for the per-frame flag.

    Returns
    -------
    FamilyResult
        series: ``jerk`` (T,) rad/s³, mean over joints of the stencil on frames
        ``t-1 .. t+2`` (NaN at frames 0, T-2, T-1); ``jitter_mm`` (T,) (NaN where the
        filter does not fit); ``jitter_local_mm`` (T,) the root of its median square
        over the flag window; ``jitter`` (T,) bool, ``jitter_local_mm`` above the
        tolerance; ``root_acc`` (T,) m/s² (NaN at the ends); ``root_acc_spike`` (T,) bool.
        summary: ``jerk`` (rad/s³), ``jerk_max`` (worst joint's mean), ``jitter_mm``,
        ``jitter_max_body_mm``, ``jitter_frames_pct``, ``root_acc_spike_frames``,
        ``root_acc_max`` (m/s²).
    """
    if not spike_g > 0 or not spike_z > 0:
        raise InputError(f"spike_g and spike_z must be positive, got {spike_g}, {spike_z}")
    if int(jitter_flag_frames) != jitter_flag_frames or jitter_flag_frames < 1:
        raise InputError(f"jitter_flag_frames must be an int >= 1, got {jitter_flag_frames}")
    opt = options or CheckOptions()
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
    local = np.full(T, np.nan)
    jitter_mm = jitter_body_max = None
    body_rms = np.zeros(0)
    tol = opt.absolute("jitter_tolerance", ctx.scale)
    nflag = int(jitter_flag_frames)
    nflag += 1 - nflag % 2  # odd: centred
    if bodies.size:
        res, _ = jitter_residual(ctx.xpos[:, bodies], jitter_frames)
        if res.shape[0]:
            half = int(jitter_frames) // 2
            sq = res * res
            ms = sq.mean(axis=(1, 2))  # per-frame mean square
            jitter_series[half : T - half] = 1000.0 * np.sqrt(ms)
            jitter_mm = float(1000.0 * np.sqrt(sq.mean()))
            body_rms = 1000.0 * np.sqrt(sq.mean(axis=(0, 2)))
            jitter_body_max = float(body_rms.max())
            local[half : T - half] = 1000.0 * np.sqrt(_running_median(ms, nflag))
    flag = np.nan_to_num(local, nan=0.0) > 1000.0 * tol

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
        "jitter_frames_pct": float(100.0 * flag.mean()),
        "root_acc_spike_frames": int(spikes.sum()),
        "root_acc_max": float(inner.max()) if inner.size else None,
    }
    thresholds = {
        "spike_g": float(spike_g),
        "spike_z": float(spike_z),
        "root_acc_spike_m_s2": float(thr),
        "jitter_filter_frames": float(jitter_frames),
        "jitter_flag_window_frames": float(nflag),
        "jitter_tolerance_m": tol,
        "jitter_tolerance_rel": tol / ctx.scale,
    }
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
        "jitter_local_mm": local,
        "jitter": flag,
        "root_acc": acc,
        "root_acc_spike": spikes,
    }
    return FamilyResult(
        NAME, series=series, summary=summary, thresholds=thresholds, details=details
    )
