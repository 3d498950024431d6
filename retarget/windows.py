"""Long clips: overlapping windows solved in sequence, warm-started and stitched.

A clip of ``T`` frames is cut into windows of ``window`` frames that overlap by
``overlap`` frames (the last window is moved back so it is full length). Window ``i``
starts from the previous window's solution on the overlap (warm start) and the input
elsewhere. Its first ``boundary`` frames are held at the previous solution: they are
the window's boundary conditions, so the smoothness term sees the motion continue
through the seam (second differences across the first free frames include them).
On the remaining overlap frames the two solutions are blended in the tangent space
with a smoothstep weight that rises from 0 (previous window) to 1 (new window) at
the end of the previous window, so neither position nor velocity jumps.

The cost per frame stays flat as the clip grows: each window costs the same and the
number of windows grows linearly (``≈ T / (window − overlap)``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.errors import InputError
from retarget.optimize import Problem, Solution, SolverOptions, Sweep, Tangent, solve

__all__ = ["blend_weights", "solve_windows", "window_bounds"]


def window_bounds(T: int, window: int, overlap: int) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` covering ``range(T)``; consecutive windows overlap by at
    least ``overlap`` frames; every window but a clip shorter than ``window`` is full."""
    if window < 4:
        raise InputError(f"window must be >= 4 frames, got {window}")
    if not 0 <= overlap < window - 1:
        raise InputError(f"overlap must be in [0, window - 1), got {overlap} (window {window})")
    if T <= window:
        return [(0, T)]
    out = []
    s = 0
    while True:
        e = min(s + window, T)
        if e == T:
            out.append((max(0, T - window), T))
            break
        out.append((s, e))
        s = e - overlap
    return out


def blend_weights(n: int) -> NDArray[np.float64]:
    """(n,) smoothstep weights of the new window over ``n`` overlap frames, in (0, 1)."""
    x = (np.arange(n) + 1.0) / (n + 1.0)
    return x * x * (3.0 - 2.0 * x)


def solve_windows(
    problem: Problem,
    init: ArrayLike | None = None,
    *,
    window: int | None = 64,
    overlap: int = 16,
    boundary: int = 2,
    options: SolverOptions | None = None,
    progress: Callable[[int, int], Any] | None = None,
) -> Solution:
    """Solve ``problem`` window by window (see the module docstring).

    Parameters
    ----------
    problem : Problem on the whole clip
    init : (T, nq) starting trajectory (default ``problem.qpos``)
    window, overlap : frames; ``window=None`` solves the clip in one piece
    boundary : frames at the start of every window after the first held at the previous
        solution (2 carry position and velocity into the window)
    options : SolverOptions
    progress : called as ``progress(done, total)`` after each window

    Returns
    -------
    Solution
        ``stats`` sums the windows' timings; ``stats["windows"]`` is their count;
        ``history`` concatenates the windows' histories (each record has its ``window``);
        ``objective``/``violation`` are evaluated on the stitched clip.
    """
    T = problem.num_frames
    q = problem.qpos.copy() if init is None else np.array(init, dtype=np.float64)
    if q.shape != problem.qpos.shape:
        raise InputError(f"init must be {problem.qpos.shape}, got {q.shape}")
    t_start = time.perf_counter()
    if window is None or T <= window:
        sol = solve(problem, q, options)
        if progress is not None:
            progress(1, 1)
        stats = dict(sol.stats)
        stats["windows"] = 1.0
        return Solution(
            sol.qpos, sol.status, sol.iterations, sol.objective, sol.violation, sol.history, stats
        )
    if not 0 <= boundary < overlap:
        raise InputError(f"boundary must be in [0, overlap), got {boundary}")
    bounds = window_bounds(T, window, overlap)
    tan = Tangent(problem.model)
    stats: dict[str, float] = {}
    history: list[dict[str, float]] = []
    statuses: list[str] = []
    iterations = 0
    prev_end = 0
    for i, (a, e) in enumerate(bounds):
        fixed = problem.fixed[a:e].copy()  # type: ignore[index]
        if i > 0:
            fixed[:boundary] = True
        sub = problem.slice(a, e, qpos=problem.qpos[a:e], fixed=fixed)
        sol = solve(sub, q[a:e], options)
        new = sol.qpos
        if i == 0:
            q[a:e] = new
        else:
            n_blend = prev_end - (a + boundary)
            lo = a + boundary
            if n_blend > 0:
                w = blend_weights(n_blend)[:, None]
                old = q[lo:prev_end]
                q[lo:prev_end] = tan.integrate(
                    old, w * tan.difference(old, new[boundary : boundary + n_blend])
                )
            q[prev_end:e] = new[prev_end - a :]
        prev_end = e
        iterations += sol.iterations
        statuses.append(sol.status)
        for k, v in sol.stats.items():
            stats[k] = stats.get(k, 0.0) + float(v)
        history.extend({**h, "window": float(i)} for h in sol.history)
        if progress is not None:
            progress(i + 1, len(bounds))
    # Limits hold exactly after the blend too.
    for c in problem.constraints:
        q = c.project(q)
    objective, violation = evaluate(problem, q)
    stats["windows"] = float(len(bounds))
    stats["frames"] = float(T)
    stats["seconds"] = time.perf_counter() - t_start
    status = (
        "converged"
        if all(s == "converged" for s in statuses)
        else next(s for s in statuses if s != "converged")
    )
    return Solution(q, status, iterations, objective, violation, history, stats)


def evaluate(problem: Problem, qpos: ArrayLike) -> tuple[dict[str, float], dict[str, float]]:
    """Objective terms and constraint violations (m, rad) of ``problem`` at ``qpos``."""
    q = np.asarray(qpos, dtype=np.float64)
    sw = Sweep(problem.model, threads=1)
    try:
        fr = sw(q, jac=True)
    finally:
        sw.close()
    objective = {t.name: float(t.value(fr)) for t in problem.terms}
    violation = {c.name: c.violation(fr) for c in problem.constraints}
    return objective, violation
