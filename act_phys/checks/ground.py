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
    dynamics. The floating gap is the height of the lowest geometry above the floor.
    ``floating_mm`` is the gap averaged over all frames (0 in frames that do not float),
    as PhysDiff averages its Float; the maximum, the mean over floating frames and the
    share of frames are reported beside it.

Airborne (ballistic)
    Decided per unsupported run (a maximal run of frames without support), from the
    whole-body centre of mass height ``z(t)`` fitted by least squares with a parabola
    ``z0 + v t + a t²/2`` (free ``a``). The run is airborne when ``|a + g| <=
    ballistic_tolerance · g + 2 σ_a`` and the fit's RMS residual is at most
    ``ballistic_residual`` (1 % of scale). ``σ_a`` is the standard error a position
    noise of ``ballistic_noise`` (0.1 % of scale) gives the fitted ``a``: it is
    negligible for a flight of a few tenths of a second and wide for a run of three
    frames, whose acceleration the data cannot fix (a run of one or two frames is
    fitted together with its two neighbouring frames; fewer than three frames in all is
    airborne: nothing can be told). A run that fails as a whole is decided frame by
    frame by the same test on parabolas over ``ballistic_window`` (0.3 s) inside the run
    (the window nearest centred on the frame that fits), so a flight that runs straight
    into a hovering phase keeps its ballistic frames. Why 0.3 s: a window must be long
    enough that a rise which stops (a lift ramped in over 0.1 s, then held) does not
    pass for a jump's ascent. Fitted over such a ramp and what follows, 0.2 s windows
    find ``a`` down to -10.2 (30 fps), -10.7 (60 fps) and -11.0 m/s² (120 fps), inside
    the ±0.3 g band; 0.3 s windows at most -5.7 m/s².

    Why a fit and not a per-frame second difference: the centre of mass of a captured
    jump is ballistic only on average. On CMU 01_01 at 120 fps the second difference
    over 1/30 s swings from -14.2 to -5.4 m/s² at frames 441-449 of a 0.3 s flight
    (seven of the nine outside ±0.3 g), while the parabola over the flight (frames
    432-467) has ``a = -9.30`` m/s² with a 1.9 mm RMS residual; the eleven flights of
    that clip fit with ``a`` from -9.3 to -11.2 m/s² and residuals of 1.2-5.0 mm. A body
    hanging still in the air has ``a ≈ 0`` and floats; a root lifted by a float artifact
    (ramps of 0.1 s) fails both tests over its run.

Floor
    ``z = 0`` of the motion's world unless a height is given; ``floor="auto"`` estimates
    it by :func:`estimate_floor`. The report says which.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from act_phys.checks.base import CheckContext, CheckOptions, FamilyResult
from act_phys.checks.contact import lowest_heights, physical_bodies

__all__ = ["airborne_frames", "estimate_floor", "parabola_fit", "run"]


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


def parabola_fit(z: NDArray[np.float64], fps: float) -> tuple[float, float, float]:
    """Least-squares parabola ``z0 + v t + a t²/2`` through equally spaced samples.

    Parameters
    ----------
    z : (n,) heights, m, n >= 3
    fps : samples per second

    Returns
    -------
    a : fitted acceleration, m/s²
    rms : RMS residual of the fit, m
    gain : standard error of ``a`` per unit (1 m) of i.i.d. noise on ``z``, 1/s²
    """
    z = np.asarray(z, dtype=np.float64)
    A = _basis(z.shape[0], fps)
    P = np.linalg.pinv(A)
    c = P @ z
    r = z - A @ c
    return float(c[2]), float(np.sqrt(np.mean(r * r))), float(np.linalg.norm(P[2]))


def _basis(n: int, fps: float) -> NDArray[np.float64]:
    t = (np.arange(n) - 0.5 * (n - 1)) / fps
    return np.stack([np.ones(n), t, 0.5 * t * t], axis=1)


def _window_fits(
    z: NDArray[np.float64], w: int, fps: float
) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Parabola fits over every window of ``w`` consecutive samples of ``z`` (n,):
    (n - w + 1,) accelerations, (n - w + 1,) RMS residuals and the noise gain."""
    A = _basis(w, fps)
    P = np.linalg.pinv(A)  # (3, w)
    win = np.lib.stride_tricks.sliding_window_view(z, w)  # (n - w + 1, w)
    c = win @ P.T
    r = win - c @ A.T
    return c[:, 2], np.sqrt(np.mean(r * r, axis=1)), float(np.linalg.norm(P[2]))


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, stop) of the maximal runs of True in ``mask``."""
    m = np.concatenate(([False], np.asarray(mask, bool), [False]))
    edges = np.flatnonzero(m[1:] != m[:-1])
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))


def airborne_frames(
    z: NDArray[np.float64],
    unsupported: NDArray[np.bool_],
    fps: float,
    g: float,
    *,
    tolerance: float,
    residual: float,
    noise: float,
    window: float = 0.3,
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Which unsupported frames are ballistic (see "Airborne" in the module docstring).

    Parameters
    ----------
    z : (T,) centre of mass height, m
    unsupported : (T,) bool, frames with no body in contact
    fps : frames per second
    g : gravitational acceleration, m/s² (> 0; with no gravity nothing is airborne)
    tolerance : allowed ``|a + g|`` as a fraction of ``g``
    residual : allowed RMS residual of the parabola, m
    noise : assumed position noise, m (widens the tolerance by twice ``a``'s standard
        error)
    window : length of the fits inside a run that is not ballistic as a whole, s

    Returns
    -------
    airborne : (T,) bool, a subset of ``unsupported``
    acc : (T,) the fitted vertical acceleration that decided each unsupported frame,
        m/s² (NaN in supported frames and where nothing could be fitted)
    """
    z = np.asarray(z, dtype=np.float64)
    T = z.shape[0]
    airborne = np.zeros(T, bool)
    acc = np.full(T, np.nan)
    if g <= 0:
        return airborne, acc

    def ok(a: NDArray | float, rms: NDArray | float, gain: float) -> NDArray:
        return (np.abs(np.asarray(a) + g) <= tolerance * g + 2.0 * noise * gain) & (
            np.asarray(rms) <= residual
        )

    w = max(3, round(window * fps))
    for a0, b0 in _runs(unsupported):
        lo, hi = a0, b0
        if hi - lo < 3:  # too short to fit: take the neighbouring (supported) frames
            lo, hi = max(lo - 1, 0), min(hi + 1, T)
        if hi - lo < 3:
            airborne[a0:b0] = True
            continue
        a, rms, gain = parabola_fit(z[lo:hi], fps)
        if bool(ok(a, rms, gain)):
            airborne[a0:b0] = True
            acc[a0:b0] = a
            continue
        n = b0 - a0
        if n <= w:
            acc[a0:b0] = a
            continue
        aw, rw, gw = _window_fits(z[a0:b0], w, fps)
        start = np.clip(np.arange(n) - w // 2, 0, n - w)  # window per frame, inside the run
        airborne[a0:b0] = ok(aw, rw, gw)[start]
        acc[a0:b0] = aw[start]
    return airborne, acc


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
    airborne : (T,) bool, no support and a ballistic centre of mass
    com_acc_z : (T,) fitted vertical acceleration of the centre of mass that decided
        each unsupported frame, m/s² (NaN in supported frames)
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
    unsupported = ~supported & np.isfinite(lowest)
    g = float(np.linalg.norm(m.opt.gravity))
    res_tol = opt.absolute("ballistic_residual", ctx.scale)
    noise = opt.absolute("ballistic_noise", ctx.scale)
    airborne, com_acc = airborne_frames(
        ctx.com[:, 2],
        unsupported,
        ctx.fps,
        g,
        tolerance=opt.ballistic_tolerance,
        residual=res_tol,
        noise=noise,
        window=opt.ballistic_window,
    )
    floats = unsupported & ~airborne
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
            "com_acc_z": com_acc,
            "floating": floating,
        },
        summary=summary,
        thresholds={
            "contact_height_m": h_contact,
            "penetration_tolerance_m": tol_pen,
            "penetration_tolerance_rel": tol_pen / ctx.scale,
            "ballistic_tolerance_g": float(opt.ballistic_tolerance),
            "ballistic_residual_m": res_tol,
            "ballistic_noise_m": noise,
            "ballistic_window_s": float(opt.ballistic_window),
        },
        details={
            "floor_m": ctx.floor_height,
            "worst_bodies": worst,
            "columns": {"body_penetration": names},
        },
    )
