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

On a machine with two cores the windows are split into two contiguous chains solved
at the same time in threads (NumPy, LAPACK and MuJoCo release the GIL in the dense
work). The second chain's first window starts from the input, as the clip's first
does, and is blended with the first chain's last window over their overlap like any
other seam.

Each window's solution satisfies the constraints on its frames, but a blend of two
need not: where they settled the floor or a contact differently, the poses between
them can put a foot into the floor. A seam whose stitched frames violate a constraint
beyond the solver's ``ctol`` is solved once more (:func:`repair_seams`), in a window
centred on it whose first and last ``boundary`` frames are held.
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.errors import InputError
from retarget.optimize import (
    Frames,
    Problem,
    Solution,
    SolverOptions,
    Sweep,
    Tangent,
    blas_threads,
    solve,
    worst_violation,
)

__all__ = ["blend_weights", "chains", "repair_seams", "solve_windows", "window_bounds"]

Array = NDArray[np.float64]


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


def chains(n_windows: int, workers: int) -> list[range]:
    """Window indices of each of ``workers`` contiguous chains (at most one per window)."""
    k = max(1, min(int(workers), n_windows))
    edges = np.linspace(0, n_windows, k + 1).round().astype(int)
    return [range(int(edges[i]), int(edges[i + 1])) for i in range(k)]


def _blend_into(tan: Tangent, q: Array, lo: int, hi: int, new: Array) -> None:
    """``q[lo:hi]`` ← the smoothstep blend from ``q`` (old) to ``new`` (hi − lo frames)."""
    n = hi - lo
    if n > 0:
        w = blend_weights(n)[:, None]
        old = q[lo:hi]
        q[lo:hi] = tan.integrate(old, w * tan.difference(old, new))


def _run_chain(
    problem: Problem,
    q: Array,
    bounds: list[tuple[int, int]],
    boundary: int,
    options: SolverOptions | None,
    done: Callable[[], None],
) -> tuple[list[Solution], Array]:
    """Solve ``bounds`` in sequence on ``q`` (modified: the chain's stitched frames)."""
    tan = Tangent(problem.model)
    sols = []
    prev_end = bounds[0][0]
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
            lo = a + boundary
            _blend_into(tan, q, lo, prev_end, new[boundary : prev_end - a])
            q[prev_end:e] = new[prev_end - a :]
        prev_end = e
        sols.append(sol)
        done()
    return sols, q


def solve_windows(
    problem: Problem,
    init: ArrayLike | None = None,
    *,
    window: int | None = 64,
    overlap: int = 16,
    boundary: int = 2,
    options: SolverOptions | None = None,
    progress: Callable[[int, int], Any] | None = None,
    workers: int | None = None,
) -> Solution:
    """Solve ``problem`` window by window (see the module docstring).

    Parameters
    ----------
    problem : Problem on the whole clip
    init : (T, nq) starting trajectory (default ``problem.qpos``)
    window, overlap : frames; ``window=None`` solves the clip in one piece
    boundary : frames at the start of every window after the first of its chain held at
        the previous solution (2 carry position and velocity into the window)
    options : SolverOptions
    progress : called as ``progress(done, total)`` after each window
    workers : chains of windows solved at the same time, in threads (None: one per
        core, at most 2). Chain ``c`` takes the ``c``-th contiguous share of the
        windows; its first window starts from the input, like the clip's first, and
        is blended with the previous chain's last over their overlap.

    Returns
    -------
    Solution
        ``stats`` sums the windows' timings (and the seam repairs');
        ``stats["windows"]`` is their count, ``stats["chains"]`` the chains' and
        ``stats["seam_repairs"]`` the seams solved again and kept
        (:func:`repair_seams`); ``stats["seconds"]`` is wall time; ``history``
        concatenates the windows' histories, then the repairs' (each record has its
        ``window``: a repair's counts on from the last window's);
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
        stats["chains"] = 1.0
        return Solution(
            sol.qpos, sol.status, sol.iterations, sol.objective, sol.violation, sol.history, stats
        )
    if not 0 <= boundary < overlap:
        raise InputError(f"boundary must be in [0, overlap), got {boundary}")
    if workers is None:
        workers = min(2, os.cpu_count() or 1)
    if int(workers) < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    bounds = window_bounds(T, window, overlap)
    groups = chains(len(bounds), int(workers))
    lock = threading.Lock()
    count = [0]

    def done() -> None:
        with lock:
            count[0] += 1
            if progress is not None:
                progress(count[0], len(bounds))

    opts = options if options is not None else SolverOptions()
    if len(groups) > 1:
        # One MuJoCo thread per chain: the chains are the parallelism.
        opts = replace(opts, threads=1)
    jobs = [(q.copy(), [bounds[i] for i in g]) for g in groups]
    with blas_threads(1):
        if len(groups) == 1:
            results = [_run_chain(problem, jobs[0][0], jobs[0][1], boundary, opts, done)]
        else:
            with ThreadPoolExecutor(len(groups)) as pool:
                futs = [
                    pool.submit(_run_chain, problem, qc, bs, boundary, opts, done)
                    for qc, bs in jobs
                ]
                results = [f.result() for f in futs]
    tan = Tangent(problem.model)
    sols: list[Solution] = []
    seams: list[tuple[int, int]] = []  # blended frames [lo, hi) of every seam
    prev_end = 0
    for (qc, bs), (chain_sols, _) in zip(jobs, results, strict=True):
        a, e = bs[0][0], bs[-1][1]
        if prev_end == 0:
            q[a:e] = qc[a:e]
        else:
            _blend_into(tan, q, a, prev_end, qc[a:prev_end])
            q[prev_end:e] = qc[prev_end:e]
            seams.append((a, prev_end))
        seams.extend((s + boundary, p) for (_, p), (s, _) in itertools.pairwise(bs))
        prev_end = e
        sols.extend(chain_sols)
    repairs = repair_seams(problem, q, sorted(seams), window, boundary, opts)
    sols.extend(repairs)
    stats: dict[str, float] = {}
    history: list[dict[str, float]] = []
    for i, sol in enumerate(sols):
        for k, v in sol.stats.items():
            stats[k] = stats.get(k, 0.0) + float(v)
        history.extend({**h, "window": float(i)} for h in sol.history)
    # Limits hold exactly after the blend too.
    for c in problem.constraints:
        q = c.project(q)
    objective, violation = evaluate(problem, q)
    stats["windows"] = float(len(bounds))
    stats["chains"] = float(len(groups))
    stats["seam_repairs"] = float(len(repairs))
    stats["frames"] = float(T)
    stats["seconds"] = time.perf_counter() - t_start
    statuses = [s.status for s in sols]
    status = (
        "converged"
        if all(s == "converged" for s in statuses)
        else next(s for s in statuses if s != "converged")
    )
    iterations = int(sum(s.iterations for s in sols))
    return Solution(q, status, iterations, objective, violation, history, stats)


def repair_seams(
    problem: Problem,
    q: Array,
    seams: list[tuple[int, int]],
    window: int,
    boundary: int,
    options: SolverOptions,
) -> list[Solution]:
    """Solve again, in place on ``q``, a window around each seam whose blend violates a
    constraint by more than ``options.ctol``; returns the repair solves kept.

    Two solutions that each meet the constraints need not meet them where they are
    blended: the second chain's first window starts from the input, and where it
    settled a contact or the floor otherwise than the first chain did, the blend of
    the two poses can put a foot into the floor (the bird's ``limit`` row: 3.0 mm at
    the seam, 0.2 mm in either window). The repair window is ``window`` frames centred
    on the seam, starting from the stitched clip, with its first and last
    ``boundary`` frames held (they lie in one chain's solution), so it joins both
    sides as any window joins its neighbour; it is kept if it lowers the violation.
    """
    kept: list[Solution] = []
    T = problem.num_frames
    for lo, hi in seams:
        # Tested on the blended frames alone: the others are one window's solution.
        blend = problem.slice(lo, hi)
        if worst_violation(blend, _violation(blend, q[lo:hi])) <= options.ctol:
            continue
        pad = max(boundary, (window - (hi - lo)) // 2)
        a, e = max(0, lo - pad), min(T, hi + pad)
        around = problem.slice(a, e)
        before = worst_violation(around, _violation(around, q[a:e]))
        fixed = problem.fixed[a:e].copy()  # type: ignore[index]
        if a > 0:
            fixed[:boundary] = True
        if e < T:
            fixed[len(fixed) - boundary :] = True
        sub = problem.slice(a, e, qpos=problem.qpos[a:e], fixed=fixed)
        sol = solve(sub, q[a:e], options)
        if worst_violation(sub, sol.violation) < before:
            q[a:e] = sol.qpos
            kept.append(sol)
    return kept


def _violation(problem: Problem, qpos: Array) -> dict[str, float]:
    """Constraint violations (m, rad) of ``problem`` at ``qpos`` (no objective terms)."""
    fr = _frames(problem, qpos)
    return {c.name: c.violation(fr) for c in problem.constraints}


def _frames(problem: Problem, qpos: ArrayLike) -> Frames:
    """Kinematics (with the Jacobians' cdof) of ``qpos`` on ``problem``'s model."""
    sw = Sweep(problem.model, threads=1)
    try:
        return sw(np.asarray(qpos, dtype=np.float64), jac=True)
    finally:
        sw.close()


def evaluate(problem: Problem, qpos: ArrayLike) -> tuple[dict[str, float], dict[str, float]]:
    """Objective terms and constraint violations (m, rad) of ``problem`` at ``qpos``."""
    fr = _frames(problem, qpos)
    objective = {t.name: float(t.value(fr)) for t in problem.terms}
    violation = {c.name: c.violation(fr) for c in problem.constraints}
    return objective, violation
