"""Family 2 — floor penetration and floating.

Every moving body with geometry takes part (a hand through the floor is penetration as
much as a foot is), using the same analytic lowest geometry as the contact family
(:func:`act_phys.checks.contact.lowest_heights`).

Penetration
    Per frame the depth of the lowest geometry below the floor,
    ``max(0, floor - min_b lowest_b)``. Reported as the maximum and the mean over all
    frames (mm), the share of frames deeper than the penetration tolerance (default 1 %
    of scale), and the worst bodies by their own maximum depth.

Floating
    A frame floats when no body is in contact (every lowest geometry is more than the
    contact height above the floor) and the motion is not airborne by its vertical
    dynamics. Airborne (ballistic) means the whole-body centre of mass accelerates
    vertically at -g within ``ballistic_tolerance``·g (second differences of the CoM
    height over about 1/30 s; the model's gravity). A jump's flight phase is therefore
    not floating, while a body hanging in the air with a non-ballistic CoM is. The
    floating gap is the height of the lowest geometry above the floor. ``floating_mm``
    is the gap averaged over all frames (0 in frames that do not float), as PhysDiff
    averages its Float; the maximum, the mean over floating frames and the share of
    frames are reported beside it.

Floor
    ``z = 0`` of the motion's world unless a height is given; ``floor="auto"`` estimates
    it by :func:`estimate_floor`. The report says which.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from act_phys.checks.base import CheckContext, CheckOptions, FamilyResult
from act_phys.checks.contact import difference_step, lowest_heights, physical_bodies

__all__ = ["ballistic_frames", "estimate_floor", "run"]


def estimate_floor(heights: NDArray[np.float64], contact_height: float) -> float:
    """Robust floor height from per-frame lowest heights of the contact bodies.

    ``m_t`` is the lowest of the bodies in frame ``t``. The frames of the contact
    phases are those with ``m_t`` within ``contact_height`` of the 25th percentile of
    ``m``; the floor is the median of ``m`` over them. A walk has a foot down in almost
    every frame, so the estimate is that foot's resting height; up to a quarter of the
    frames may penetrate deeper and any share may be airborne without moving it.

    Parameters
    ----------
    heights : (T, B) world z of the lowest geometry of each contact body, m
    contact_height : m

    Returns
    -------
    floor : world z, m
    """
    h = np.asarray(heights, dtype=np.float64)
    if h.ndim == 1:
        h = h[:, None]
    m = np.min(h, axis=1)
    m = m[np.isfinite(m)]
    if m.size == 0:
        return 0.0
    q = float(np.percentile(m, 25))
    return float(np.median(m[m <= q + contact_height]))


def ballistic_frames(ctx: CheckContext, tolerance: float) -> NDArray[np.bool_]:
    """(T,) bool: the centre of mass falls freely (vertical acceleration = -g within
    ``tolerance``·g). Second differences over ``k`` frames (about 1/30 s,
    :func:`~act_phys.checks.contact.difference_step`); the ends copy the nearest value.
    Needs 3 frames."""
    T = ctx.num_frames
    g = float(np.linalg.norm(ctx.model.opt.gravity))
    if T < 3 or g <= 0:
        return np.zeros(T, bool)
    z = ctx.com[:, 2]
    k = min(difference_step(ctx.fps), (T - 1) // 2)
    a = np.empty(T)
    a[k:-k] = (z[2 * k :] - 2.0 * z[k:-k] + z[: -2 * k]) * (ctx.fps / k) ** 2
    a[:k], a[-k:] = a[k], a[-k - 1]
    return np.abs(a + g) <= tolerance * g


def run(
    ctx: CheckContext,
    *,
    options: CheckOptions | None = None,
    bodies: Sequence[int] | NDArray[np.int64] | None = None,
) -> FamilyResult:
    """Penetration and floating (see the module docstring).

    Parameters
    ----------
    bodies : bodies that take part (default: every moving body with geometry)

    Series
    ------
    lowest_height : (T,) height of the lowest geometry above the floor, m (negative below)
    penetration : (T,) depth below the floor, m (>= 0)
    body_penetration : (T, B) per-body depth below the floor, m
    supported : (T,) bool, some body within the contact height of the floor
    airborne : (T,) bool, ballistic centre of mass and no support
    floating : (T,) gap above the floor in floating frames, m (0 elsewhere)
    """
    opt = options or CheckOptions()
    m = ctx.model
    T = ctx.num_frames
    b = physical_bodies(m) if bodies is None else np.asarray(bodies, dtype=np.int64)
    names = [m.body(int(i)).name for i in b]
    h_contact = opt.absolute("contact_height", ctx.scale)
    tol_pen = opt.absolute("penetration_tolerance", ctx.scale)
    if b.size:
        h = lowest_heights(ctx, b) - ctx.floor_height  # (T, B)
        lowest = h.min(axis=1)
    else:
        h = np.zeros((T, 0))
        lowest = np.full(T, np.inf)
    body_pen = np.maximum(-h, 0.0)
    pen = np.maximum(-lowest, 0.0) if b.size else np.zeros(T)
    supported = lowest <= h_contact
    ballistic = ballistic_frames(ctx, opt.ballistic_tolerance)
    airborne = ~supported & ballistic
    floats = ~supported & ~ballistic & np.isfinite(lowest)
    floating = np.where(floats, lowest, 0.0)
    pen_frames = pen > tol_pen
    order = np.argsort(-body_pen.max(axis=0)) if b.size else np.zeros(0, int)
    worst = [
        {
            "body": names[i],
            "max_mm": float(body_pen[:, i].max() * 1000.0),
            "frames_pct": float(100.0 * np.mean(body_pen[:, i] > tol_pen)),
        }
        for i in order[: opt.worst]
        if body_pen[:, i].max() > 0
    ]
    summary = {
        "penetration_max_mm": float(pen.max() * 1000.0),
        "penetration_mean_mm": float(pen.mean() * 1000.0),
        "penetration_frames_pct": float(100.0 * pen_frames.mean()),
        "floating_mm": float(floating.mean() * 1000.0),
        "floating_max_mm": float(floating.max() * 1000.0),
        "floating_mean_when_mm": float(floating[floats].mean() * 1000.0) if floats.any() else 0.0,
        "floating_frames_pct": float(100.0 * floats.mean()),
        "airborne_frames_pct": float(100.0 * airborne.mean()),
    }
    return FamilyResult(
        name="ground",
        series={
            "lowest_height": lowest,
            "penetration": pen,
            "body_penetration": body_pen,
            "supported": supported,
            "airborne": airborne,
            "floating": floating,
        },
        summary=summary,
        thresholds={
            "contact_height_m": h_contact,
            "penetration_tolerance_m": tol_pen,
            "penetration_tolerance_rel": tol_pen / ctx.scale,
            "ballistic_tolerance_g": float(opt.ballistic_tolerance),
        },
        details={
            "floor_m": ctx.floor_height,
            "worst_bodies": worst,
            "columns": {"body_penetration": names},
        },
    )
