"""Presets: published metric definitions, for comparison with published numbers.

act-phys's own families measure on the character's MuJoCo geometry with scale-relative
thresholds. Papers report fixed-threshold metrics on human joints instead; these
presets reproduce them. Each definition is written out next to its code below, from
the public evaluation code of the papers (read, not copied). Both presets evaluate at
**20 fps** (HumanML3D's rate, on which the published numbers were computed): a motion
at another rate is first resampled along the model's configuration space
(:func:`resample_qpos`: linear in positions, geodesic in rotations).

``gmd`` — foot-skating ratio of GMD (Karunratanakul et al., ICCV 2023), reused by
OmniControl (Xie et al., ICLR 2024) as "Foot Skating Ratio":

- feet: HumanML3D joints 10 and 11 (the foot joints); height = the joint's up
  coordinate (HumanML3D motions stand on y = 0; here z above the floor);
- ``v_t = |xz_{t+1} - xz_t| · 20`` for the T-1 frame pairs (horizontal speed, m/s);
- ``v̄`` = ``v`` averaged over a centred 5-frame window with zero padding at the ends
  (``scipy.ndimage.uniform_filter1d(mode="constant")``);
- contact at pair ``t``: height < 0.05 m at both frames ``t`` and ``t+1``;
- skating at pair ``t``: contact, ``v_t > 0.5 m/s`` and ``v̄_t > 0.5 m/s``;
- ratio: share of the T-1 pairs in which either foot skates.

On a model the "foot joints" are the contact bodies' frame origins (joint positions).
To compare with HumanML3D numbers, pass the bodies at the ball of the foot (SMPL joints
10/11 sit at the toe base), e.g. ``contact_bodies=["LeftToeBase", "RightToeBase"]``.

``physdiff`` — Penetrate, Float and Skate of PhysDiff (Yuan et al., ICCV 2023), as its
public re-implementations compute them, all in mm with a 5 mm tolerance:

- ``h_t`` = ground distance of the lowest point of the body in frame ``t``;
- Penetrate = mean over frames of ``max(0, -(h_t + 5 mm))`` (depth beyond the tolerance);
- Float = mean over frames of ``max(0, h_t - 5 mm)`` (gap beyond the tolerance);
- Skate = mean over the T-1 frame pairs of: with ``c`` the lowest foot at ``t``, if
  it is within 5 mm of the ground at both ``t`` and ``t+1``, its horizontal displacement
  from ``t`` to ``t+1``, else 0;
- Phys-Err = Penetrate + Float + Skate.

On a model, "the lowest point" is the lowest geometry over all bodies, "the feet" are
the contact bodies, and a foot's displacement is that of the material point lowest at
``t`` (a flat capsule's lowest point jumps between its ends; the material point does not).
:func:`physdiff_metrics` is the literal definition on a point set (joints or vertices).
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.checks.base import CheckContext, FamilyResult
from act_phys.checks.contact import lowest_geometry, lowest_heights, physical_bodies
from act_phys.errors import InputError

__all__ = [
    "GMD_FPS",
    "PRESETS",
    "gmd",
    "gmd_skating_ratio",
    "physdiff",
    "physdiff_metrics",
    "resample_qpos",
    "run",
]

#: Preset names accepted by ``act_phys.check(preset=...)``.
PRESETS = ("default", "gmd", "physdiff")
#: The frame rate both presets evaluate at (HumanML3D's).
GMD_FPS = 20.0


def _positions(points: ArrayLike, what: str) -> NDArray[np.float64]:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[2] != 3:
        raise InputError(f"{what} must have shape (T, N, 3), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(f"{what} must be finite")
    return p


def resample_qpos(
    model: mujoco.MjModel, qpos: ArrayLike, fps: float, new_fps: float
) -> NDArray[np.float64]:
    """Resample a qpos trajectory to ``new_fps`` over the same duration.

    Interpolates between neighbouring frames along the configuration manifold:
    ``q(a) = q0 ⊕ a·(q1 ⊖ q0)`` by ``mj_differentiatePos``/``mj_integratePos`` (linear for
    positions and hinges, slerp for free and ball quaternions). Frame ``k`` of the result
    is at time ``k / new_fps``; the last one at or before the source's last frame.

    Returns
    -------
    qpos : (T', nq) float
    """
    q = np.asarray(qpos, dtype=np.float64)
    T = q.shape[0]
    if T < 2 or abs(fps - new_fps) < 1e-12:
        return q.copy()
    duration = (T - 1) / fps
    n = int(np.floor(duration * new_fps + 1e-9)) + 1
    s = np.arange(n) * (fps / new_fps)
    i0 = np.minimum(np.floor(s + 1e-9).astype(int), T - 2)
    a = s - i0
    out = np.empty((n, model.nq))
    v = np.empty(model.nv)
    for k in range(n):
        out[k] = q[i0[k]]
        if a[k] > 1e-12:
            mujoco.mj_differentiatePos(model, v, 1.0, q[i0[k]], q[i0[k] + 1])
            mujoco.mj_integratePos(model, out[k], v, float(a[k]))
    return out


# ---------------------------------------------------------------------- gmd


def gmd_skating_ratio(
    feet: ArrayLike,
    *,
    fps: float = GMD_FPS,
    height: float = 0.05,
    speed: float = 0.5,
    window: int = 5,
) -> tuple[float, NDArray[np.float64]]:
    """GMD's foot-skating ratio on foot-joint trajectories (definition in the module doc).

    Parameters
    ----------
    feet : (T, F, 3) foot joint positions, Z-up, heights above the floor, m
    fps : the frame rate the velocities are scaled by (GMD: 20)
    height, speed, window : GMD's 5 cm, 0.5 m/s and 5 frames

    Returns
    -------
    ratio : share of the T-1 frame pairs in which some foot skates
    skate_vel : (T-1, F) window-averaged speed in contact pairs (0 elsewhere), m/s
    """
    p = _positions(feet, "feet")
    if window < 1 or window % 2 == 0:
        raise InputError(f"window must be a positive odd number of frames, got {window}")
    T = p.shape[0]
    if T < 2:
        return 0.0, np.zeros((0, p.shape[1]))
    vel = np.linalg.norm(p[1:, :, :2] - p[:-1, :, :2], axis=2) * fps  # (T-1, F)
    # Centred moving average with zeros beyond the ends (uniform_filter1d, constant mode).
    half = window // 2
    padded = np.pad(vel, ((half, half), (0, 0)))
    cs = np.concatenate((np.zeros((1, vel.shape[1])), np.cumsum(padded, axis=0)))
    vel_avg = (cs[window:] - cs[:-window]) / window
    h = p[:, :, 2]
    contact = (h[:-1] < height) & (h[1:] < height)
    skating = contact & (vel > speed) & (vel_avg > speed)
    ratio = float(np.mean(skating.any(axis=1)))
    return ratio, np.where(contact, vel_avg, 0.0)


def gmd(ctx20: CheckContext, bodies: Sequence[int] | NDArray[np.int64]) -> FamilyResult:
    """The ``gmd`` preset on a 20-fps context: the contact bodies' joint positions."""
    b = np.asarray(bodies, dtype=np.int64)
    feet = ctx20.xpos[:, b].copy()
    feet[..., 2] -= ctx20.floor_height
    ratio, vel = gmd_skating_ratio(feet, fps=ctx20.fps)
    names = [ctx20.model.body(int(i)).name for i in b]
    return FamilyResult(
        name="gmd",
        series={"skate_vel": vel},
        summary={"gmd_skate_ratio": ratio if b.size else None},
        thresholds={"gmd_height_m": 0.05, "gmd_speed_mps": 0.5, "gmd_window_frames": 5.0},
        details={"fps": ctx20.fps, "feet": names, "columns": {"skate_vel": names}},
    )


# ---------------------------------------------------------------------- physdiff


def physdiff_metrics(points: ArrayLike, *, tolerance: float = 0.005) -> dict[str, float]:
    """PhysDiff's Penetrate, Float, Skate and Phys-Err (mm) on a point set.

    Parameters
    ----------
    points : (T, N, 3) joints or vertices, Z-up, heights above the ground, m; the
        contact point for Skate is the lowest point of the set in each frame
    tolerance : m (PhysDiff: 5 mm)
    """
    p = _positions(points, "points")
    h = p[:, :, 2]
    low = h.min(axis=1)
    pen = np.maximum(-(low + tolerance), 0.0) * 1000.0
    flo = np.maximum(low - tolerance, 0.0) * 1000.0
    T = p.shape[0]
    if T >= 2:
        c = np.argmin(h[:-1], axis=1)
        t = np.arange(T - 1)
        on = (h[t, c] <= tolerance) & (h[t + 1, c] <= tolerance)
        disp = np.linalg.norm(p[t + 1, c, :2] - p[t, c, :2], axis=1) * 1000.0
        skate = float(np.mean(np.where(on, disp, 0.0)))
    else:
        skate = 0.0
    out = {
        "physdiff_penetrate_mm": float(pen.mean()),
        "physdiff_float_mm": float(flo.mean()),
        "physdiff_skate_mm": skate,
    }
    out["physdiff_phys_err_mm"] = sum(out.values())
    return out


def physdiff(
    ctx20: CheckContext,
    bodies: Sequence[int] | NDArray[np.int64],
    *,
    tolerance: float = 0.005,
) -> FamilyResult:
    """The ``physdiff`` preset on a 20-fps context (definitions in the module doc)."""
    m = ctx20.model
    T = ctx20.num_frames
    allb = physical_bodies(m)
    h_all = lowest_heights(ctx20, allb) - ctx20.floor_height if allb.size else None
    low = h_all.min(axis=1) if h_all is not None else np.full(T, np.inf)
    pen = np.maximum(-(low + tolerance), 0.0) * 1000.0
    flo = np.where(np.isfinite(low), np.maximum(low - tolerance, 0.0), 0.0) * 1000.0
    b = np.asarray(bodies, dtype=np.int64)
    skate = np.zeros(max(T - 1, 0))
    if b.size and T >= 2:
        feet = lowest_geometry(ctx20, b)
        h = feet.height - ctx20.floor_height
        t = np.arange(T - 1)
        c = np.argmin(h[:-1], axis=1)
        on = (h[t, c] <= tolerance) & (h[t + 1, c] <= tolerance)
        body = b[c]
        x0, x1 = ctx20.xpos[t, body], ctx20.xpos[t + 1, body]
        R0 = ctx20.xmat[t, body].reshape(-1, 3, 3)
        R1 = ctx20.xmat[t + 1, body].reshape(-1, 3, 3)
        r = np.einsum("tji,tj->ti", R0, feet.point[t, c] - x0)
        p1 = x1 + np.einsum("tij,tj->ti", R1, r)
        disp = np.linalg.norm(p1[:, :2] - feet.point[t, c, :2], axis=1) * 1000.0
        skate = np.where(on, disp, 0.0)
    summary = {
        "physdiff_penetrate_mm": float(pen.mean()),
        "physdiff_float_mm": float(flo.mean()),
        "physdiff_skate_mm": float(skate.mean()) if skate.size else 0.0,
    }
    summary["physdiff_phys_err_mm"] = sum(summary.values())
    return FamilyResult(
        name="physdiff",
        series={"penetrate_mm": pen, "float_mm": flo, "skate_mm": skate},
        summary=summary,
        thresholds={"physdiff_tolerance_m": tolerance},
        details={"fps": ctx20.fps, "feet": [m.body(int(i)).name for i in b]},
    )


def run(
    ctx: CheckContext, preset: str, *, bodies: Sequence[int] | NDArray[np.int64]
) -> FamilyResult | None:
    """The preset's family result (``None`` for ``"default"``), at 20 fps."""
    if preset not in PRESETS:
        raise InputError(f"unknown preset {preset!r}; presets: {list(PRESETS)}")
    if preset == "default":
        return None
    if abs(ctx.fps - GMD_FPS) < 1e-9:
        ctx20 = ctx
    else:
        q20 = resample_qpos(ctx.model, ctx.qpos, ctx.fps, GMD_FPS)
        ctx20 = CheckContext(ctx.model, q20, GMD_FPS, ctx.scale, ctx.floor_height)
    return gmd(ctx20, bodies) if preset == "gmd" else physdiff(ctx20, bodies)
