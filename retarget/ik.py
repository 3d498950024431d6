"""Per-frame inverse kinematics for body-fixed points: damped least squares (or mink).

``solve_ik`` moves a model so that a :class:`~retarget.kinematics.PointSet` reaches
per-frame world targets. It is the initialiser of the trajectory optimiser, the
solver for keypoint-only problems and the per-frame baseline the optimiser is
measured against.

Each frame minimises, over the tangent increment of :mod:`retarget.kinematics`,

``Σ_k w_k |p_k(q) − target_k|² + posture_weight · |q ⊖ qpos_ref|²``

by Levenberg–Marquardt on the point Jacobians: ``(JᵀWJ + posture_weight·I + λI) δ =
JᵀW r + posture_weight·(qpos_ref ⊖ q)``, a step is kept only if the cost drops (λ/3),
otherwise λ grows ×4 and the step is retried. Joint limits are enforced by projection
after every step (hinge and slide values clipped to their range; a ball joint's
rotation vector scaled back into its cone), with the dofs that sit on a bound and are
pushed outward frozen for the next step (a projected Gauss–Newton active set), so the
result respects limits exactly.

``backend="mink"`` solves the same per-frame problem with mink (a QP per step with the
limits as inequalities, solved by daqp; ``pip install act-phys[mink]``). ``"dls"`` is
the default: on the same recovery problems (benchmarks/bench_kinematics.py) it reached
the same accuracy (< 1e-12 m) 5-8x faster (G1, 98 points: 200 vs 31 frames/s; fox, 137
points: 58 vs 7 frames/s), in 8-11 steps per frame where mink's first-order steps took
30-100 and missed 1e-10 on 98 % of the G1 frames with 30 body origins.
"""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.errors import InputError
from act_phys.rotations import axis_angle_to_quat, quat_to_axis_angle
from retarget.kinematics import Array, Kinematics, MujocoKinematics, PointSet

__all__ = ["IKResult", "JointLimitProjector", "solve_ik"]


@dataclass(frozen=True, eq=False)
class IKResult:
    """What :func:`solve_ik` returns.

    Attributes
    ----------
    qpos : (T, nq) float
        Solved configurations (unit quaternions, within limits when enforced).
    error : (T, P) float
        Distance of each point to its target (m); NaN where the target was missing.
    iterations : (T,) int
        Jacobian evaluations (LM steps tried) per frame.
    converged : (T,) bool
        Whether the step fell below ``tol`` before ``iters`` ran out.
    backend : str
    seconds : float
        Wall time of the solve.
    """

    qpos: Array
    error: Array
    iterations: NDArray[np.int64]
    converged: NDArray[np.bool_]
    backend: str
    seconds: float

    @property
    def frames_per_second(self) -> float:
        return len(self.qpos) / self.seconds if self.seconds > 0 else float("inf")


class JointLimitProjector:
    """Projection of configurations onto a model's joint limits.

    Hinge and slide joints with ``jnt_limited`` are clipped to ``jnt_range``; limited
    ball joints (range ``[0, max_angle]``) have their rotation angle scaled down to
    ``max_angle`` about the same axis. Free joints are never limited.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        jt = mujoco.mjtJoint
        lim = model.jnt_limited.astype(bool)
        scalar = lim & np.isin(model.jnt_type, [jt.mjJNT_HINGE, jt.mjJNT_SLIDE])
        ball = lim & (model.jnt_type == jt.mjJNT_BALL)
        self.q = model.jnt_qposadr[scalar].astype(np.int64)
        self.v = model.jnt_dofadr[scalar].astype(np.int64)
        self.lo = model.jnt_range[scalar, 0].astype(np.float64)
        self.hi = model.jnt_range[scalar, 1].astype(np.float64)
        self.ball_q = model.jnt_qposadr[ball].astype(np.int64)[:, None] + np.arange(4)
        self.ball_max = model.jnt_range[ball, 1].astype(np.float64)
        self.nv = int(model.nv)
        self.empty = len(self.q) == 0 and len(self.ball_q) == 0

    def project(self, qpos: Array) -> Array:
        """``qpos (B, nq)`` moved onto the limits (a copy)."""
        q = np.array(qpos, dtype=np.float64)
        if len(self.q):
            q[:, self.q] = np.clip(q[:, self.q], self.lo, self.hi)
        if len(self.ball_q):
            rv = quat_to_axis_angle(q[:, self.ball_q])  # (B, K, 3), angle in [0, π]
            angle = np.linalg.norm(rv, axis=-1)
            over = angle > self.ball_max
            if np.any(over):
                scale = np.where(over, self.ball_max / np.where(over, angle, 1.0), 1.0)
                new = axis_angle_to_quat(rv * scale[..., None])
                q[:, self.ball_q] = np.where(over[..., None], new, q[:, self.ball_q])
        return q

    def violation(self, qpos: Array) -> Array:
        """Largest limit violation per frame (rad or m; 0 when within), shape ``(B,)``."""
        q = np.atleast_2d(qpos)
        out = np.zeros(len(q))
        if len(self.q):
            v = np.maximum(self.lo - q[:, self.q], q[:, self.q] - self.hi)
            out = np.maximum(out, np.max(np.maximum(v, 0.0), axis=1))
        if len(self.ball_q):
            angle = np.linalg.norm(quat_to_axis_angle(q[:, self.ball_q]), axis=-1)
            out = np.maximum(out, np.max(np.maximum(angle - self.ball_max, 0.0), axis=1))
        return out

    def blocked(self, qpos: Array, grad: Array, tol: float = 1e-12) -> NDArray[np.bool_]:
        """Dofs ``(B, nv)`` sitting on a bound with the descent direction pointing out."""
        out = np.zeros((len(qpos), self.nv), dtype=bool)
        if len(self.q):
            qs = qpos[:, self.q]
            g = grad[:, self.v]
            out_lo = (qs <= self.lo + tol) & (g < 0)
            out_hi = (qs >= self.hi - tol) & (g > 0)
            out[:, self.v] = out_lo | out_hi
        return out


def _one_blas_thread() -> contextlib.AbstractContextManager:
    """Pin BLAS to one thread for the many small solves of IK.

    OpenBLAS threads a 165 x 165 solve or J^T J; on a shared 2-core machine the
    threads wait for each other and a 0.4 ms solve becomes 10-30 ms (the fox IK ran
    15x slower). Without threadpoolctl this is a no-op.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return contextlib.nullcontext()
    return threadpool_limits(limits=1, user_api="blas")


# --------------------------------------------------------------------------- inputs


def _per_frame(x: ArrayLike | None, T: int, width: int, what: str, default: Array) -> Array:
    if x is None:
        return np.broadcast_to(default, (T, width)).copy()
    a = np.asarray(x, dtype=np.float64)
    if a.shape == (width,):
        a = np.broadcast_to(a, (T, width)).copy()
    if a.shape != (T, width):
        raise InputError(f"{what} must be ({width},) or ({T}, {width}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{what} must be finite")
    return a


def _weights(weights: ArrayLike | None, T: int, P: int, targets: Array) -> Array:
    if weights is None:
        w = np.ones((T, P))
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape == (P,):
            w = np.broadcast_to(w, (T, P))
        if w.shape != (T, P):
            raise InputError(f"weights must be ({P},) or ({T}, {P}), got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise InputError("weights must be finite and >= 0")
    # A missing target (any NaN coordinate) simply does not pull.
    return np.where(np.all(np.isfinite(targets), axis=-1), w, 0.0)


# --------------------------------------------------------------------------- DLS


class _DLS:
    """Levenberg–Marquardt on a batch of independent frames."""

    def __init__(
        self,
        kin: Kinematics,
        limits: JointLimitProjector | None,
        damping: float,
        posture_weight: float,
        iters: int,
        tol: float,
    ) -> None:
        self.kin, self.limits = kin, limits
        self.damping, self.pw, self.iters, self.tol = damping, posture_weight, iters, tol

    def cost(self, q: Array, p: Array, tgt: Array, w: Array, qref: Array) -> Array:
        c = np.einsum("bp,bp->b", w, np.sum((p - tgt) ** 2, axis=-1))
        if self.pw > 0:
            c = c + self.pw * np.sum(self.kin.difference(q, qref) ** 2, axis=1)
        return c

    def solve(self, q: Array, tgt: Array, w: Array, qref: Array):
        kin, nv = self.kin, self.kin.nv
        tgt = np.where(np.isfinite(tgt), tgt, 0.0)
        if self.limits is not None:
            q = self.limits.project(q)
        p, J = kin.jacobians(q)
        cost = self.cost(q, p, tgt, w, qref)
        lam = np.full(len(q), self.damping)
        its = np.zeros(len(q), np.int64)
        done = np.zeros(len(q), dtype=bool)
        sw = np.sqrt(w)[:, :, None]
        eye = np.eye(nv)
        for _ in range(self.iters):
            a = np.flatnonzero(~done)
            if not len(a):
                break
            its[a] += 1
            Jw = (sw[a, :, :, None] * J[a]).reshape(len(a), -1, nv)
            r = (sw[a] * (tgt[a] - p[a])).reshape(len(a), -1)
            JwT = Jw.transpose(0, 2, 1)
            H = JwT @ Jw
            g = (JwT @ r[..., None])[..., 0]
            if self.pw > 0:
                H += self.pw * eye
                g += self.pw * kin.difference(q[a], qref[a])
            if self.limits is not None and len(self.limits.v):
                blk = self.limits.blocked(q[a], g)
                if blk.any():  # frozen dofs: their rows and columns become δ_i = 0
                    H = np.where(blk[:, :, None] | blk[:, None, :], 0.0, H)
                    H += blk[:, :, None] * eye
                    g = np.where(blk, 0.0, g)
            H += lam[a, None, None] * eye
            delta = np.linalg.solve(H, g[..., None])[..., 0]
            q_new = kin.integrate(q[a], delta)
            if self.limits is not None:
                q_new = self.limits.project(q_new)
            p_new, J_new = kin.jacobians(q_new)
            c_new = self.cost(q_new, p_new, tgt[a], w[a], qref[a])
            ok = c_new <= cost[a]
            acc = a[ok]
            q[acc], p[acc], J[acc], cost[acc] = q_new[ok], p_new[ok], J_new[ok], c_new[ok]
            lam[acc] = np.maximum(lam[acc] / 3.0, 1e-12)
            lam[a[~ok]] *= 4.0
            step = np.max(np.abs(delta), axis=1)
            # Converged: an accepted step below tol, or damping so large that the
            # step it allows is negligible (a local minimum or an unreachable target).
            done[a] = (ok & (step < self.tol)) | (~ok & (step < self.tol)) | (lam[a] > 1e12)
        return q, p, its, done


# --------------------------------------------------------------------------- mink


def _mink_solver(kin: Kinematics, damping: float, pw: float, iters: int, tol: float, lim: bool):
    try:
        import mink
    except ImportError as e:  # optional dependency: fail only when asked for
        raise InputError("backend='mink' needs the mink package (pip install mink)") from e

    class PointsTask(mink.Task):
        """All points of a PointSet to their targets, as one mink task."""

        def __init__(self) -> None:
            super().__init__(cost=np.ones(3 * kin.n_points))
            self.target = np.zeros((kin.n_points, 3))

        def compute_error(self, configuration):
            return (kin.positions(configuration.q) - self.target).ravel()

        def compute_jacobian(self, configuration):
            return kin.jacobians(configuration.q)[1].reshape(-1, kin.nv)

    model = kin.model
    task = PointsTask()
    posture = mink.PostureTask(model, cost=np.sqrt(pw)) if pw > 0 else None
    limits = [mink.ConfigurationLimit(model)] if lim else []
    config = mink.Configuration(model)

    def solve(q0: Array, tgt: Array, w: Array, qref: Array) -> tuple[Array, int, bool]:
        task.cost = np.repeat(np.sqrt(w), 3)
        task.target = np.where(np.isfinite(tgt), tgt, 0.0)
        tasks: list[mink.Task] = [task]
        if posture is not None:
            posture.set_target(qref)
            tasks.append(posture)
        config.update(q0)
        for it in range(1, iters + 1):
            v = mink.solve_ik(config, tasks, 1.0, "daqp", damping=damping, limits=limits)
            config.integrate_inplace(v, 1.0)
            if np.max(np.abs(v)) < tol:
                return config.q.copy(), it, True
        return config.q.copy(), iters, False

    return solve


# --------------------------------------------------------------------------- API


def solve_ik(
    model: mujoco.MjModel,
    targets: ArrayLike,
    points: PointSet,
    *,
    weights: ArrayLike | None = None,
    qpos_init: ArrayLike | None = None,
    damping: float = 1e-3,
    iters: int = 50,
    tol: float = 1e-10,
    joint_limits: bool = True,
    posture_weight: float = 0.0,
    qpos_ref: ArrayLike | None = None,
    warm_start: bool = True,
    backend: str = "dls",
    kinematics: Kinematics | None = None,
    progress: bool = False,
) -> IKResult:
    """Per-frame IK: configurations whose ``points`` reach ``targets``.

    Parameters
    ----------
    model : mujoco.MjModel
    targets : (T, P, 3) float
        World targets (m) for each point; a NaN target is ignored in its frame.
    points : PointSet
        ``P`` body-fixed points.
    weights : (P,) or (T, P) float, optional
        Non-negative weight of each point's squared error (default 1).
    qpos_init : (T, nq) or (nq,) float, optional
        Initial configurations (default ``model.qpos0``).
    damping : float
        Initial Levenberg–Marquardt damping λ (m²; adapted per step). For mink, its
        fixed ``damping``.
    iters : int
        Maximum steps per frame.
    tol : float
        A frame has converged when its step's largest tangent component is below this
        (rad or m).
    joint_limits : bool
        Enforce the model's hinge, slide and ball-cone limits exactly.
    posture_weight : float
        Weight of ``|q ⊖ qpos_ref|²`` (m² per rad²) against the point terms; resolves
        redundancy. 0 disables it.
    qpos_ref : (T, nq) or (nq,) float, optional
        Posture reference; defaults to ``qpos_init``.
    warm_start : bool
        Start frame ``t`` from frame ``t−1``'s solution carried along by the motion of
        ``qpos_init`` between the two frames (from the solution itself when
        ``qpos_init`` is one configuration). Without it frames are independent and are
        solved together in one vectorised batch.
    backend : {"dls", "mink"}
    kinematics : Kinematics, optional
        Reuse a kinematics object built for ``model`` and ``points`` (default: a new
        :class:`MujocoKinematics`).
    progress : bool
        Show a tqdm progress bar over frames.

    Returns
    -------
    IKResult
    """
    t_start = time.perf_counter()
    if not isinstance(points, PointSet):
        raise InputError(f"points must be a PointSet, got {type(points).__name__}")
    tgt = np.asarray(targets, dtype=np.float64)
    P = len(points)
    if tgt.ndim == 2:
        tgt = tgt[None]
    if tgt.ndim != 3 or tgt.shape[1:] != (P, 3):
        raise InputError(f"targets must be (T, {P}, 3), got {np.shape(targets)}")
    T = tgt.shape[0]
    if backend not in ("dls", "mink"):
        raise InputError(f"backend must be 'dls' or 'mink', got {backend!r}")
    if damping < 0 or posture_weight < 0 or iters < 1:
        raise InputError("damping and posture_weight must be >= 0 and iters >= 1")
    kin = kinematics if kinematics is not None else MujocoKinematics(model, points, threads=1)
    if kin.model is not model and kin.nq != model.nq:
        raise InputError("kinematics was built for another model")
    w = _weights(weights, T, P, tgt)
    q_init = _per_frame(qpos_init, T, model.nq, "qpos_init", model.qpos0)
    # Quaternions of the initial guess may come unnormalised from a caller.
    q_init = kin.integrate(q_init, np.zeros(model.nv))
    q_ref = (
        _per_frame(qpos_ref, T, model.nq, "qpos_ref", q_init) if qpos_ref is not None else q_init
    )
    limits = JointLimitProjector(model) if joint_limits else None
    if limits is not None and limits.empty:
        limits = None

    qpos = np.empty((T, model.nq))
    its = np.zeros(T, np.int64)
    conv = np.zeros(T, dtype=bool)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=T, desc=f"IK ({backend})", unit="frame")

    with _one_blas_thread():
        if backend == "dls":
            dls = _DLS(kin, limits, damping, posture_weight, iters, tol)
            if not warm_start:
                chunk = 256  # bounds the (B, 3P, nv) work arrays
                for s in range(0, T, chunk):
                    sl = slice(s, min(T, s + chunk))
                    qpos[sl], _, its[sl], conv[sl] = dls.solve(
                        q_init[sl].copy(), tgt[sl], w[sl], q_ref[sl]
                    )
                    if bar is not None:
                        bar.update(sl.stop - sl.start)
            else:
                for t in range(T):
                    q0 = _warm(kin, qpos, q_init, t)[None]
                    q, _, it, ok = dls.solve(q0, tgt[t : t + 1], w[t : t + 1], q_ref[t : t + 1])
                    qpos[t], its[t], conv[t] = q[0], it[0], ok[0]
                    if bar is not None:
                        bar.update(1)
        else:
            solve = _mink_solver(kin, damping, posture_weight, iters, tol, joint_limits)
            for t in range(T):
                q0 = _warm(kin, qpos, q_init, t) if warm_start else q_init[t]
                if limits is not None:
                    q0 = limits.project(q0[None])[0]
                qpos[t], its[t], conv[t] = solve(q0, tgt[t], w[t], q_ref[t])
                if bar is not None:
                    bar.update(1)
            if limits is not None:  # mink keeps to limits up to its gain; make it exact
                qpos = limits.project(qpos)
    if bar is not None:
        bar.close()

    p = kin.positions(qpos)
    err = np.linalg.norm(p - tgt, axis=-1)
    err = np.where(np.all(np.isfinite(tgt), axis=-1), err, np.nan)
    return IKResult(qpos, err, its, conv, backend, time.perf_counter() - t_start)


def _warm(kin: Kinematics, solved: Array, q_init: Array, t: int) -> Array:
    """Frame ``t``'s start: the previous solution moved as ``q_init`` moves."""
    if t == 0:
        return q_init[0].copy()
    step = kin.difference(q_init[t - 1], q_init[t])
    return kin.integrate(solved[t - 1], step)
