"""Structured Gauss–Newton / augmented-Lagrangian trajectory optimiser on any MuJoCo model.

A *problem* is a MuJoCo model, a qpos trajectory to start from, objective *terms*
(sums of squared residuals) and *constraints* (equalities ``c(q) = 0`` and
inequalities ``c(q) >= 0``). Nothing here knows about skeletons: a character built by
``mjcf.build`` and a robot MJCF are solved alike (refinement, retargeting).

Variables
    Per frame a tangent increment ``δ_t`` (nv,) around the current iterate, applied as
    ``mj_integratePos(model, qpos_t, δ_t, 1)`` (the convention of
    :mod:`retarget.kinematics`): rotations are rotation vectors on top of the current
    rotation, so the parametrisation is well conditioned wherever the iterate is.
    Every Gauss–Newton iteration re-linearises at the new iterate.

Twist-space assembly (why it is fast)
    Point residuals (tracks, keypoints, contact and floor points, collision distances)
    are linear in the *body twists* ``ξ_b = Σ_{j ∈ anc(b)} cdof_j δ_j`` (MuJoCo's
    ``cdof``: [angular; linear] at the tree's centre of mass, world axes): a point ``x``
    on body ``b`` moves by ``G(x) ξ_b`` with ``G(x) = [-[x - c]×, I]``. Their
    Gauss–Newton Hessian is therefore first accumulated as 6×6 blocks per body pair
    (``Hξ``), then mapped to dofs by subtree sums,
    ``H[j, k] = cdof_jᵀ (Σ_{b ∈ sub(j), b' ∈ sub(k)} Hξ[b, b']) cdof_k``,
    which costs O(nbody² · 36 + nv² · 6) per frame instead of O(rows · nv²) for
    ``JᵀJ``: 512 skin-blended tracks on a 49-joint character cost no more than 5.

Banded normal equations
    Per-frame terms give a dense block ``A_t`` (nv × nv) per frame; temporal smoothness
    couples frame ``t`` with ``t ± 1`` and ``t ± 2`` through *diagonal* blocks (per dof;
    the Gauss–Newton Hessian of second differences uses identity Jacobians for the
    rotation blocks, the gradient the exact ones). :class:`BandedSystem` factorises this
    block-pentadiagonal matrix by block Gaussian elimination in time (one dense
    nv × nv inverse and two products per frame), then solves any right-hand side in
    O(T · nv²). The factorisation is reused by the inner multiplier iterations.

Constraints: augmented Lagrangian with a growing working set
    Rows are in tolerance units ``ĉ = c / scale``. The working set is the equalities
    plus the inequalities violated or within ``activation`` of their bound (or with a
    positive multiplier). Each Gauss–Newton iteration minimises the quadratic model of
    the objective plus the AL terms ``μ (ĉ − λ/μ)²`` (equalities) and
    ``μ max(0, λ/μ − ĉ)²`` (inequalities) of the working-set rows by majorise–minimise
    steps ``δ ← δ − M⁻¹ ∇/2`` with ``M = H₀ + μ Σ_ws â âᵀ`` (one factorisation, which
    bounds the AL Hessian, so every step lowers the model), each followed by the
    multiplier update ``λ ← λ − μ ĉ(δ)`` (clipped at 0 for inequalities), until the
    working set's violation is below ``inner_tol``. Rows the step violates by more than
    ``expand_tol`` join the working set (rank-one updates of M and one more
    factorisation, at most ``max_expansions`` times); others wait for the next
    linearisation. Joint limits are also enforced exactly by projection after every
    step (:meth:`Constraint.project`); they join mid-iteration only for gross
    violations; at a linearisation, those at their bound that the objective's descent
    direction moves inside leave the working set (:meth:`_Solver._release_lifting`).
    Multipliers restart at 0 at every linearisation (``warm_multipliers``).

Step acceptance
    The merit is the objective plus every candidate row's AL term at the iteration's
    multipliers. The step (scaled down to ``max_step``) is accepted when it lowers the
    merit, or — a filter, since far from feasibility the merit is ruled by multipliers
    still being found — when it lowers the infeasibility (Σ of squared violations) by
    10 % while raising the objective by at most 10 % (+1); backtracking halves it up to
    ``max_backtracks`` times. A step that still fails is computed once more with the
    rows violated at the linearisation in the working set
    (``SolverOptions.retry_violated``), after which the solve stops as ``"stalled"``.
    ``Solution.history`` records both quantities before and after every step.

Failure (non-finite values, a Hessian that stays indefinite after damping) raises
:class:`act_phys.errors.SolverError` with the status and the last iterate's residuals.
"""

from __future__ import annotations

import abc
import os
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg.blas import dsymm
from scipy.linalg.lapack import dpotrf, dpotri

from act_phys.errors import InputError, SolverError
from act_phys.rotations import axis_angle_to_quat, quat_conj, quat_mul, quat_to_axis_angle
from retarget.kinematics import JointLayout, kinematics_pass

__all__ = [
    "BandedSystem",
    "Constraint",
    "Frames",
    "NormalEquations",
    "PointRowSpec",
    "Problem",
    "Rows",
    "Solution",
    "SolverOptions",
    "Sweep",
    "Tangent",
    "Term",
    "TreeStructure",
    "blas_threads",
    "jl_inv",
    "jr_inv",
    "skew",
    "solve",
    "worst_violation",
]

Array = NDArray[np.float64]


# =========================================================================== BLAS threads


@contextmanager
def blas_threads(n: int = 1) -> Iterator[None]:
    """Run the block with the BLAS limited to ``n`` threads (restored afterwards).

    The solver's dense blocks are small (nv ≲ 200): a threaded BLAS gains nothing on
    them and, on a loaded machine, its spinning threads made each call 5–30× slower
    (measured on the 2-core machine of benchmarks/bench_refine.py).
    """
    from threadpoolctl import threadpool_limits

    # Windows are solved in threads: the first to enter sets the limit and the last to
    # leave restores it (two overlapping threadpool_limits would restore each other's
    # values in the wrong order and leave the process limited).
    with _BLAS_LOCK:
        if _BLAS_DEPTH[0] == 0:
            _BLAS_LIMIT[0] = threadpool_limits(limits=int(n), user_api="blas")
        _BLAS_DEPTH[0] += 1
    try:
        yield
    finally:
        with _BLAS_LOCK:
            _BLAS_DEPTH[0] -= 1
            if _BLAS_DEPTH[0] == 0 and _BLAS_LIMIT[0] is not None:
                _BLAS_LIMIT[0].restore_original_limits()
                _BLAS_LIMIT[0] = None


_BLAS_LOCK = threading.Lock()
_BLAS_DEPTH = [0]
_BLAS_LIMIT: list[Any] = [None]


# =========================================================================== SO(3) helpers


def skew(v: Array) -> Array:
    """(..., 3, 3) cross-product matrices ``[v]×`` of (..., 3) vectors."""
    v = np.asarray(v, dtype=np.float64)
    S = np.zeros((*v.shape[:-1], 3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def _jinv(phi: Array, sign: float) -> Array:
    phi = np.asarray(phi, dtype=np.float64)
    th = np.linalg.norm(phi, axis=-1)
    K = skew(phi)
    small = th < 1e-4
    ts = np.where(small, 1.0, th)
    # 1/θ² − (1 + cos θ) / (2 θ sin θ); its series is 1/12 + θ²/720.
    coef = np.where(
        small,
        1.0 / 12.0 + th**2 / 720.0,
        1.0 / ts**2 - (1.0 + np.cos(ts)) / (2.0 * ts * np.sin(ts)),
    )
    return np.eye(3) + sign * 0.5 * K + coef[..., None, None] * (K @ K)


def jr_inv(phi: Array) -> Array:
    """Inverse right Jacobian of SO(3): ``log(exp(φ) exp(δ)) ≈ φ + J_r⁻¹(φ) δ``."""
    return _jinv(phi, +1.0)


def jl_inv(phi: Array) -> Array:
    """Inverse left Jacobian of SO(3): ``log(exp(δ) exp(φ)) ≈ φ + J_l⁻¹(φ) δ``."""
    return _jinv(phi, -1.0)


# =========================================================================== tangent space


class Tangent:
    """``mj_integratePos`` / ``mj_differentiatePos`` (dt = 1) of a model, vectorised.

    The same maps as :meth:`retarget.kinematics.Kinematics.integrate` and
    ``difference``, plus the Jacobians of the difference that the closeness and
    smoothness terms need.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.nq, self.nv = int(model.nq), int(model.nv)
        self.layout = JointLayout.from_model(model)

    def integrate(self, qpos: Array, delta: Array) -> Array:
        """(T, nq) ``qpos ⊕ delta`` for (T, nq) qpos and (T, nv) delta."""
        L = self.layout
        out = np.array(qpos, dtype=np.float64)
        out[:, L.scalar_q] += delta[:, L.scalar_v]
        out[:, L.trans_q] += delta[:, L.trans_v]
        if len(L.quat_q):
            q = out[:, L.quat_q]
            q = q / np.linalg.norm(q, axis=-1, keepdims=True)
            q = quat_mul(q, axis_angle_to_quat(delta[:, L.rotvec_v]))
            out[:, L.quat_q] = q / np.linalg.norm(q, axis=-1, keepdims=True)
        return out

    def difference(self, a: Array, b: Array) -> Array:
        """(T, nv) ``b ⊖ a``: the increment at ``a`` that reaches ``b``."""
        L = self.layout
        out = np.zeros((a.shape[0], self.nv))
        out[:, L.scalar_v] = b[:, L.scalar_q] - a[:, L.scalar_q]
        out[:, L.trans_v] = b[:, L.trans_q] - a[:, L.trans_q]
        if len(L.quat_q):
            qa = a[:, L.quat_q]
            qb = b[:, L.quat_q]
            qa = qa / np.linalg.norm(qa, axis=-1, keepdims=True)
            qb = qb / np.linalg.norm(qb, axis=-1, keepdims=True)
            out[:, L.rotvec_v] = quat_to_axis_angle(quat_mul(quat_conj(qa), qb))
        return out

    def rot_blocks(self, d: Array, which: str) -> Array:
        """(T, K, 3, 3) ``J_r⁻¹`` (``which="r"``) or ``J_l⁻¹`` of the rotation parts of d."""
        phi = d[:, self.layout.rotvec_v]
        return jr_inv(phi) if which == "r" else jl_inv(phi)

    def apply_blocks(self, blocks: Array, x: Array, transpose: bool = False) -> Array:
        """``J x`` (or ``Jᵀ x``) for the block-diagonal J that is identity on scalar and
        translation dofs and ``blocks`` (T, K, 3, 3) on the rotation vectors."""
        out = np.array(x, dtype=np.float64)
        rv = self.layout.rotvec_v
        if len(rv):
            B = np.swapaxes(blocks, -1, -2) if transpose else blocks
            out[:, rv] = np.einsum("tkij,tkj->tki", B, x[:, rv])
        return out


# =========================================================================== tree structure


class TreeStructure:
    """Body tree of a model and the twist ↔ dof maps of the module docstring."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.nb = int(model.nbody)
        self.nv = int(model.nv)
        self.parent = np.asarray(model.body_parentid, dtype=np.int64)
        self.root = np.asarray(model.body_rootid, dtype=np.int64)
        self.dof_body = np.asarray(model.dof_bodyid, dtype=np.int64)
        num = np.asarray(model.body_dofnum, dtype=np.int64)
        adr = np.asarray(model.body_dofadr, dtype=np.int64)
        # Bodies that carry dofs and their (contiguous) dof ranges.
        self._spans = [(int(b), int(adr[b]), int(adr[b] + num[b])) for b in np.flatnonzero(num > 0)]
        self._children_first = [b for b in range(self.nb - 1, 0, -1)]
        # (nb, nv) 0/1: which dofs belong to each body.
        own = np.zeros((self.nb, self.nv), bool)
        own[self.dof_body, np.arange(self.nv)] = True
        # (nb, nv) bool: dof j moves body b (j acts on b or an ancestor of b); as
        # floats, for twists by one matrix product.
        anc = np.zeros((self.nb, self.nv), bool)
        for b in range(1, self.nb):
            anc[b] = anc[self.parent[b]] | own[b]
        self.ancestors = anc
        self._anc_f = anc.astype(np.float64)

    # -------------------------------------------------------------------- sums
    def subtree_sum(self, x: Array, axis: int) -> Array:
        """Sum ``x`` over each body's subtree along body ``axis`` (in place)."""
        idx = [slice(None)] * x.ndim
        for b in self._children_first:
            p = self.parent[b]
            src = list(idx)
            dst = list(idx)
            src[axis] = b
            dst[axis] = p
            x[tuple(dst)] += x[tuple(src)]
        return x

    def _row_sums(self, X: Array) -> None:
        """In place: row block b ← Σ of the row blocks of b's subtree (X (T, 6nb, m))."""
        X6 = X.reshape(X.shape[0], self.nb, 6, X.shape[2])
        for b in self._children_first:
            X6[:, self.parent[b]] += X6[:, b]

    def hessian_to_dof(self, Hxi: Array, cdof: Array) -> Array:
        """(T, nv, nv) dof-space Hessian of a symmetric twist-space Hessian (T, 6nb, 6nb).

        ``Hxi`` (body ``b`` at rows/columns ``6b:6b+6``) is consumed. With ``S`` the
        subtree-sum operator and ``D`` the dof expansion, ``W = Dᵀ S H`` (a sum over
        contiguous row blocks, then batched (T, n_b, 6) @ (T, 6, 6nb) products), and
        ``Dᵀ S H Sᵀ D = Dᵀ S Wᵀ`` because ``H`` is symmetric: the second pass runs over
        the row blocks of ``Wᵀ`` (6nb × nv), never transposing the larger ``H``."""
        T = Hxi.shape[0]
        self._row_sums(Hxi)
        W = np.empty((T, self.nv, Hxi.shape[2]))
        for b, lo, hi in self._spans:
            np.matmul(cdof[:, lo:hi], Hxi[:, 6 * b : 6 * b + 6], out=W[:, lo:hi])
        Wt = np.ascontiguousarray(np.swapaxes(W, 1, 2))
        self._row_sums(Wt)
        H = np.empty((T, self.nv, self.nv))
        for b, lo, hi in self._spans:
            np.matmul(cdof[:, lo:hi], Wt[:, 6 * b : 6 * b + 6], out=H[:, lo:hi])
        return H

    def gradient_to_dof(self, gxi: Array, cdof: Array) -> Array:
        """(T, nv) dof-space gradient of a twist-space one (T, nb, 6) (overwritten)."""
        self.subtree_sum(gxi, 1)
        return np.einsum("tjk,tjk->tj", cdof, gxi[:, self.dof_body])

    def dof_rows(self, frame: NDArray, body: NDArray, vec: Array, cdof: Array) -> Array:
        """(R, nv) dof-space row vectors of twist-space rows (entries (R, E), body −1 none)."""
        ok = body >= 0
        b = np.where(ok, body, 0)
        fr = np.broadcast_to(frame[:, None], b.shape)
        # a_δ[j] = Σ_e [j ∈ anc(b_e)] cdof_j · a_e
        proj = np.einsum("rejk,rek->rej", cdof[fr], vec * ok[..., None])
        return np.sum(proj * self.ancestors[b], axis=1)

    def twists(self, delta: Array, cdof: Array) -> Array:
        """(T, nb, 6) body twists ``ξ_b = Σ_{j ∈ anc(b)} cdof_j δ_j`` of (T, nv) delta."""
        # One BLAS product with the (nb, nv) ancestor indicator: the sum over each
        # body's ancestor dofs, without a Python loop down the tree.
        return np.matmul(self._anc_f, cdof * delta[:, :, None])


# =========================================================================== kinematics


@dataclass(frozen=True, eq=False)
class Frames:
    """Kinematics of a trajectory at one iterate.

    Attributes
    ----------
    qpos : (T, nq)
    xpos : (T, nb, 3) body frame origins, world, m
    xmat : (T, nb, 3, 3) body rotations (world ← body)
    cdof : (T, nv, 6) or None, MuJoCo's ``cdof`` ([angular; linear] at the tree's CoM)
    com : (T, nb, 3) or None, the CoM ``cdof`` of each body's tree is taken at
    """

    qpos: Array
    xpos: Array
    xmat: Array
    cdof: Array | None = None
    com: Array | None = None

    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])

    def points(self, frame: NDArray[np.int64] | None, body: NDArray, local: Array) -> Array:
        """World positions of body-fixed points.

        ``frame=None``: ``body`` (P,), ``local`` (P, 3) → (T, P, 3).
        Otherwise ``frame``, ``body`` (R, ...) and ``local`` (R, ..., 3) → (R, ..., 3)."""
        if frame is None:
            return self.xpos[:, body] + np.einsum("tpij,pj->tpi", self.xmat[:, body], local)
        fb = (
            np.broadcast_to(
                frame.reshape(frame.shape + (1,) * (body.ndim - frame.ndim)), body.shape
            ),
            body,
        )
        return self.xpos[fb] + np.einsum("...ij,...j->...i", self.xmat[fb], local)

    def lever(self, frame: NDArray[np.int64], body: NDArray, x: Array) -> Array:
        """``x − c`` with ``c`` the CoM the twists of ``body`` are taken at."""
        fb = np.broadcast_to(
            frame.reshape(frame.shape + (1,) * (body.ndim - frame.ndim)), body.shape
        )
        return x - self.com[fb, body]  # type: ignore[index]

    def slice(self, start: int, stop: int) -> Frames:
        s = slice(start, stop)
        return Frames(
            self.qpos[s],
            self.xpos[s],
            self.xmat[s],
            None if self.cdof is None else self.cdof[s],
            None if self.com is None else self.com[s],
        )


class Sweep:
    """One MuJoCo pass over a trajectory: ``mj_kinematics`` (+ ``mj_comPos``) per frame.

    Parameters
    ----------
    model : mujoco.MjModel (not modified)
    threads : worker threads over frame chunks (MuJoCo releases the GIL); ``None``:
        ``min(2, cpu_count)``. Chunks smaller than :attr:`MIN_CHUNK` run inline.
    """

    MIN_CHUNK = 48

    def __init__(self, model: mujoco.MjModel, threads: int | None = None) -> None:
        self.model = model
        self.threads = max(1, min(2, os.cpu_count() or 1) if threads is None else int(threads))
        self._data = [mujoco.MjData(model) for _ in range(self.threads)]
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        self._root = np.asarray(model.body_rootid, dtype=np.int64)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass

    def _run(self, d: mujoco.MjData, q: Array, lo: int, hi: int, jac: bool, out: dict) -> None:
        cdof, scom = out.get("cdof"), out.get("scom")
        kinematics_pass(
            self.model,
            d,
            q[lo:hi],
            out["xpos"][lo:hi],
            out["xmat"][lo:hi],
            cdof[lo:hi] if jac else None,  # type: ignore[index]
            scom[lo:hi] if jac else None,  # type: ignore[index]
        )

    def __call__(self, qpos: Array, jac: bool = True) -> Frames:
        q = np.ascontiguousarray(qpos, dtype=np.float64)
        T, nb, nv = q.shape[0], self.model.nbody, self.model.nv
        out: dict[str, Array] = {"xpos": np.empty((T, nb, 3)), "xmat": np.empty((T, nb, 9))}
        if jac:
            out["cdof"] = np.empty((T, nv, 6))
            out["scom"] = np.empty((T, nb, 3))
        n = min(self.threads, max(1, T // self.MIN_CHUNK))
        if n <= 1 or self._pool is None:
            self._run(self._data[0], q, 0, T, jac, out)
        else:
            edges = np.linspace(0, T, n + 1).astype(int)
            futs = [
                self._pool.submit(self._run, self._data[i], q, edges[i], edges[i + 1], jac, out)
                for i in range(n)
            ]
            for f in futs:
                f.result()
        return Frames(
            q,
            out["xpos"],
            out["xmat"].reshape(T, nb, 3, 3),
            out.get("cdof"),
            None if not jac else out["scom"][:, self._root],
        )


# =========================================================================== normal equations


def _group_sum(keys: NDArray[np.int64], values: Array) -> tuple[NDArray[np.int64], Array]:
    """Unique ``keys`` and the sums of ``values`` (n, ...) over each (``np.add.at`` on
    fancy indices is slow; a sort and ``np.add.reduceat`` are not)."""
    if len(keys) == 0:
        return keys, values
    order = np.argsort(keys, kind="stable")
    k = keys[order]
    start = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    return k[start], np.add.reduceat(values[order], start, axis=0)


def _scatter_twist_grad(gxi: Array, frame: NDArray, body: NDArray, vec: Array, wr: Array) -> None:
    """``gxi[frame, body_e] += wr · vec_e`` for rows with entries (R, E)."""
    nb = gxi.shape[1]
    ok = body >= 0
    b = np.where(ok, body, 0)
    gv = wr[:, None, None] * vec * ok[..., None]
    idx = (frame[:, None] * nb + b).ravel()
    flat = gxi.reshape(-1, 6)
    for c in range(6):
        flat[:, c] += np.bincount(idx, gv[..., c].ravel(), minlength=flat.shape[0])


def _scatter_dof_grad(g: Array, frame: NDArray, dof: NDArray, coef: Array, wr: Array) -> None:
    """``g[frame_e, dof_e] += wr · coef_e`` for rows with entries (R, E)."""
    frame = np.asarray(frame)
    if frame.ndim == 1:
        frame = np.broadcast_to(frame[:, None], dof.shape)
    ok = dof >= 0
    d = np.where(ok, dof, 0)
    nv = g.shape[1]
    g += np.bincount(
        (frame * nv + d).ravel(), (wr[:, None] * coef * ok).ravel(), minlength=g.size
    ).reshape(g.shape)


def _add_frame_outer(M: Array, frame: NDArray, a: Array, w: float | Array = 1.0) -> None:
    """``M[frame_r] += w_r a_r a_rᵀ`` for (R, n) rows ``a``."""
    keys, sums = _group_sum(
        np.asarray(frame, np.int64),
        np.asarray(w)[..., None, None] * a[:, :, None] * a[:, None, :]
        if np.ndim(w)
        else w * a[:, :, None] * a[:, None, :],
    )
    M[keys] += sums


class NormalEquations:
    """The Gauss–Newton system of one linearisation, being assembled.

    Objective convention: ``f = Σ r²`` (residuals normalised by their scales), so a
    term with residual ``r + J δ`` adds ``JᵀJ`` to the Hessian and ``Jᵀ r`` to the
    gradient and the step solves ``H δ = −g``.

    Attributes
    ----------
    Hxi : (T, 6 nb, 6 nb) twist-space Hessian of point residuals (body b at 6b:6b+6);
        ``hxi6`` is its (T, nb, 6, nb, 6) view
    gxi : (T, nb, 6) twist-space gradient
    A : (T, nv, nv) dof-space per-frame blocks
    b1, b2 : (T, nv) diagonal couplings ``H[t, t-1]`` and ``H[t, t-2]`` (row t)
    g : (T, nv) dof-space gradient
    """

    def __init__(self, T: int, tree: TreeStructure) -> None:
        self.T, self.tree = T, tree
        nb, nv = tree.nb, tree.nv
        self.Hxi = np.zeros((T, 6 * nb, 6 * nb))
        self.hxi6 = self.Hxi.reshape(T, nb, 6, nb, 6)
        self.gxi = np.zeros((T, nb, 6))
        self.A = np.zeros((T, nv, nv))
        self.b1 = np.zeros((T, nv))
        self.b2 = np.zeros((T, nv))
        self.g = np.zeros((T, nv))

    def add_twist_rows(
        self,
        frame: NDArray,
        body: NDArray,
        vec: Array,
        weight: Array,
        resid: Array,
        grad: bool = True,
    ) -> None:
        """Rows ``r = resid + Σ_e vec_eᵀ ξ_{body_e}`` (R rows, E ≤ 2 entries each, body −1
        for none), weighted: Hessian ``weight · a aᵀ``, gradient ``weight · a · resid``."""
        if len(frame) == 0:
            return
        ok = body >= 0
        v = vec * ok[..., None]
        b = np.where(ok, body, 0)
        outer = weight[:, None, None, None, None] * v[:, :, None, :, None] * v[:, None, :, None, :]
        E = body.shape[1]
        nb = self.tree.nb
        f = np.broadcast_to(frame[:, None, None], (len(frame), E, E)).ravel()
        b1 = np.broadcast_to(b[:, :, None], (len(frame), E, E)).ravel()
        b2 = np.broadcast_to(b[:, None, :], (len(frame), E, E)).ravel()
        keys, blocks = _group_sum((f * nb + b1) * nb + b2, outer.reshape(-1, 6, 6))
        f, r = np.divmod(keys, nb * nb)
        b1, b2 = np.divmod(r, nb)
        self.hxi6[f, b1, :, b2, :] += blocks
        if grad:
            _scatter_twist_grad(self.gxi, frame, body, vec, weight * resid)

    def add_dof_rows(
        self,
        frame: NDArray,
        dof: NDArray,
        coef: Array,
        weight: Array,
        resid: Array,
        grad: bool = True,
    ) -> None:
        """Rows ``r = resid + Σ_e coef_e δ_{frame_e}[dof_e]`` with entries (R, E) on the same
        frame, or on frames ``t`` and ``t+1`` with the *same* dof (velocity rows); dof −1
        pads."""
        if len(frame) == 0:
            return
        frame = np.asarray(frame)
        if frame.ndim == 1:
            frame = np.broadcast_to(frame[:, None], dof.shape)
        ok = dof >= 0
        c = coef * ok
        d = np.where(ok, dof, 0)
        E = dof.shape[1]
        nv = self.tree.nv
        for e1 in range(E):
            for e2 in range(E):
                w = weight * c[:, e1] * c[:, e2]
                same = frame[:, e1] == frame[:, e2]
                if np.any(same):
                    keys, vals = _group_sum(
                        (frame[same, e1] * nv + d[same, e1]) * nv + d[same, e2], w[same]
                    )
                    self.A.reshape(-1)[keys] += vals
                later = (frame[:, e1] == frame[:, e2] + 1) & (d[:, e1] == d[:, e2])
                if np.any(later):
                    keys, vals = _group_sum(frame[later, e1] * nv + d[later, e1], w[later])
                    self.b1.reshape(-1)[keys] += vals
        if grad:
            _scatter_dof_grad(self.g, frame, dof, coef, weight * resid)

    def assemble(self, cdof: Array) -> tuple[Array, Array]:
        """(H blocks (T, nv, nv), g (T, nv)): dof-space terms plus the twist-space ones
        mapped to dofs. Consumes ``Hxi``/``gxi``."""
        H = self.A + self.tree.hessian_to_dof(self.Hxi, cdof)
        g = self.g + self.tree.gradient_to_dof(self.gxi, cdof)
        return H, g


# =========================================================================== banded solve


class _NotPositiveDefinite(Exception):
    pass


class BandedSystem:
    """Block-pentadiagonal SPD system with diagonal off-diagonal blocks.

    ``H = blocks A_t`` (nv × nv) on the diagonal, ``diag(b1[t])`` at ``(t, t-1)`` and
    ``diag(b2[t])`` at ``(t, t-2)`` (and their transposes). Factorised by block
    Gaussian elimination in time: eliminating frame ``t`` updates frame ``t+1``'s
    block and its (now dense) coupling to ``t+2``, and frame ``t+2``'s block through
    the diagonal ``b2``. Stored: ``P_t = S_t⁻¹`` (the Schur complements' inverses) and
    the dense couplings, so a solve is two sweeps of matrix-vector products.

    Parameters
    ----------
    A : (T, nv, nv), b1 : (T, nv), b2 : (T, nv). ``A`` is overwritten.
    """

    def __init__(self, A: Array, b1: Array, b2: Array) -> None:
        T, nv = A.shape[:2]
        self.T, self.nv = T, nv
        self.b2 = b2
        # Only lower triangles are kept valid (LAPACK/BLAS symmetric routines read no
        # more): the inverses from dpotri and the blocks dpotrf consumes.
        P = np.empty_like(A)
        Bh = np.zeros_like(A)  # Bh[t] = H'[t, t-1] after eliminating frames < t-1
        for t in range(T):
            L, info = dpotrf(A[t], lower=1, clean=1, overwrite_a=0)
            if info != 0:
                raise _NotPositiveDefinite(t)
            Pt, info = dpotri(L, lower=1, overwrite_c=1)
            if info != 0:
                raise _NotPositiveDefinite(t)
            P[t] = Pt
            if t + 1 < T:
                if t == 0:
                    Bh[1] = np.diag(b1[1])
                Y = dsymm(1.0, Pt, np.ascontiguousarray(Bh[t + 1].T), lower=1)  # S_t⁻¹ H'[t, t+1]
                A[t + 1] -= Bh[t + 1] @ Y
                if t + 2 < T:
                    c = b2[t + 2]
                    Bh[t + 2] = np.diag(b1[t + 2]) - c[:, None] * Y
                    A[t + 2] -= (c[:, None] * Pt) * c[None, :]
        self.P, self.Bh = P, Bh

    def solve(self, rhs: Array) -> Array:
        """(T, nv) solution of ``H x = rhs``."""
        return self.solve_many(np.asarray(rhs, dtype=np.float64)[:, :, None])[:, :, 0]

    def solve_many(self, rhs: Array) -> Array:
        """(T, nv, k) solutions of ``H X = rhs`` for k right-hand sides at once."""
        T = self.T
        P, Bh, b2 = self.P, self.Bh, self.b2
        z = np.array(rhs, dtype=np.float64)
        w = np.empty_like(z)
        for t in range(T):
            w[t] = dsymm(1.0, P[t], z[t], lower=1)
            if t + 1 < T:
                z[t + 1] -= Bh[t + 1] @ w[t]
            if t + 2 < T:
                z[t + 2] -= b2[t + 2][:, None] * w[t]
        x = np.empty_like(z)
        x[T - 1] = w[T - 1]
        for t in range(T - 2, -1, -1):
            r = Bh[t + 1].T @ x[t + 1]
            if t + 2 < T:
                r += b2[t + 2][:, None] * x[t + 2]
            x[t] = w[t] - dsymm(1.0, P[t], r, lower=1)
        return x

    @staticmethod
    def matvec(A: Array, b1: Array, b2: Array, x: Array) -> Array:
        """``H x`` for unfactorised blocks ``A``, ``b1``, ``b2``."""
        y = np.einsum("tij,tj->ti", A, x)
        y[1:] += b1[1:] * x[:-1]
        y[:-1] += b1[1:] * x[1:]
        y[2:] += b2[2:] * x[:-2]
        y[:-2] += b2[2:] * x[2:]
        return y


class UpdatedSystem:
    """``H + μ Σ_i u_i u_iᵀ`` solved through a factorised ``H`` (Woodbury identity).

    Each ``u_i`` lives in one frame: ``u_i = e_{frame_i} ⊗ rows_i``. Solving costs one
    solve with ``H`` and a (k × k) one; setting up costs one k-column solve, much less
    than re-factorising ``H`` while k is well below ``nv``.

    Parameters
    ----------
    base : BandedSystem (or UpdatedSystem) of ``H``
    frame : (k,) int, rows : (k, nv), mu : float
    """

    def __init__(self, base: BandedSystem | UpdatedSystem, frame: NDArray, rows: Array, mu: float):
        T, nv = base.T, base.nv
        k = len(frame)
        self.T, self.nv, self.base = T, nv, base
        self.frame, self.rows = np.asarray(frame, dtype=np.int64), np.asarray(rows)
        R = np.zeros((T, nv, k))
        R[self.frame, :, np.arange(k)] = self.rows
        self.Z = base.solve_many(R)  # H⁻¹ U
        G = np.einsum("in,ink->ik", self.rows, self.Z[self.frame])  # Uᵀ H⁻¹ U
        G[np.diag_indices(k)] += 1.0 / mu
        L, info = dpotrf(G, lower=1, clean=1)
        if info != 0:
            raise _NotPositiveDefinite(-1)
        self.L = L

    def _small(self, w: Array) -> Array:
        from scipy.linalg.lapack import dpotrs

        s, info = dpotrs(self.L, w, lower=1)
        if info != 0:
            raise _NotPositiveDefinite(-1)
        return s

    def solve(self, rhs: Array) -> Array:
        y = self.base.solve(rhs)
        w = np.einsum("in,in->i", self.rows, y[self.frame])
        return y - self.Z @ self._small(w)

    def solve_many(self, rhs: Array) -> Array:
        y = self.base.solve_many(rhs)
        w = np.einsum("in,ink->ik", self.rows, y[self.frame])
        return y - self.Z @ self._small(w)


# =========================================================================== rows


@dataclass(frozen=True, eq=False)
class PointRowSpec:
    """Constraint rows on body-fixed points: ``value = Σ_e coef_e n·x_e + offset``.

    Attributes
    ----------
    frame : (R,) int
    body : (R, E) int (−1: no entry)
    local : (R, E, 3) points in the bodies' frames, m
    coef : (R, E)
    normal : (R, 3) world direction, unit
    offset : (R,) m
    """

    frame: NDArray[np.int64]
    body: NDArray[np.int64]
    local: Array
    coef: Array
    normal: Array
    offset: Array

    def values(self, fr: Frames) -> Array:
        b = np.where(self.body >= 0, self.body, 0)
        x = fr.points(self.frame, b, self.local)  # (R, E, 3)
        proj = np.einsum("rei,ri->re", x, self.normal) * (self.body >= 0)
        return np.sum(self.coef * proj, axis=1) + self.offset

    def twist_vectors(self, fr: Frames) -> Array:
        """(R, E, 6) twist-space row vectors ``coef · [x̃ × n; n]``."""
        b = np.where(self.body >= 0, self.body, 0)
        x = fr.points(self.frame, b, self.local)
        xt = fr.lever(self.frame, b, x)
        n = np.broadcast_to(self.normal[:, None, :], x.shape)
        v = np.concatenate((np.cross(xt, n), n), axis=-1) * self.coef[..., None]
        return v * (self.body >= 0)[..., None]


@dataclass(eq=False)
class Rows:
    """Candidate rows of one constraint at one linearisation.

    ``value`` is the constraint's nonlinear value in its units (m, rad); the solver
    divides by the constraint's ``scale``. The Jacobian is either twist-space
    (``body`` (R, E), ``vec`` (R, E, 6)) or dof-space (``dof`` (R, E), ``dof_frame``
    (R, E) absolute frames, ``coef`` (R, E)). ``ids`` identify a row across
    linearisations (its multiplier is carried over).
    """

    ids: NDArray[np.int64]
    frame: NDArray[np.int64]
    value: Array
    body: NDArray[np.int64] | None = None
    vec: Array | None = None
    dof: NDArray[np.int64] | None = None
    dof_frame: NDArray[np.int64] | None = None
    coef: Array | None = None
    data: Any = None

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def select(self, mask: NDArray[np.bool_]) -> Rows:
        def s(a: Any) -> Any:
            return None if a is None else a[mask]

        data = self.data.select(mask) if hasattr(self.data, "select") else self.data
        return Rows(
            self.ids[mask],
            self.frame[mask],
            self.value[mask],
            s(self.body),
            s(self.vec),
            s(self.dof),
            s(self.dof_frame),
            s(self.coef),
            data,
        )

    def linear_values(self, xi: Array, delta: Array) -> Array:
        """Change of the rows under an increment: twists ``xi`` (T, nb, 6), ``delta`` (T, nv)."""
        if self.body is not None:
            b = np.where(self.body >= 0, self.body, 0)
            fr = np.broadcast_to(self.frame[:, None], b.shape)
            return np.einsum("rek,rek->r", self.vec, xi[fr, b])  # type: ignore[arg-type]
        d = np.where(self.dof >= 0, self.dof, 0)  # type: ignore[operator]
        return np.sum(self.coef * delta[self.dof_frame, d] * (self.dof >= 0), axis=1)  # type: ignore[index,operator]


# =========================================================================== terms / constraints


class Term(abc.ABC):
    """An objective term ``Σ r²`` over the trajectory (normalised residuals)."""

    name: str = "term"

    @abc.abstractmethod
    def slice(self, start: int, stop: int) -> Term:
        """The term restricted to frames ``[start, stop)`` (frame indices re-based)."""

    def prepare(self, fr: Frames) -> None:  # noqa: B027 - optional hook
        """Called once with the initial iterate (e.g. to fix robust track weights)."""

    def relaxed(self) -> Term:
        """A plainer version of the term that :func:`solve` falls back to when a solve
        stops with a constraint still violated (default: the term itself)."""
        return self

    @abc.abstractmethod
    def value(self, fr: Frames) -> float:
        """Objective value at ``fr`` (positions only are guaranteed)."""

    @abc.abstractmethod
    def linearize(self, fr: Frames, ne: NormalEquations) -> float:
        """Add the term's Gauss–Newton Hessian and gradient; return its value."""


class Constraint(abc.ABC):
    """Rows ``c(q) = 0`` (``equality``) or ``c(q) >= 0``, in units of ``scale``."""

    name: str = "constraint"
    equality: bool = False
    #: Tolerance unit of the rows (m or rad): the solver works with ``c / scale``.
    scale: float = 1e-3
    #: :meth:`project` makes every iterate feasible: rows the step would violate do not
    #: join the working set mid-iteration (the projection takes care of them).
    projected: bool = False
    #: Inequality rows within this many tolerance units of their bound join the working
    #: set at the linearisation (None: ``SolverOptions.activation``).
    activation: float | None = None

    @abc.abstractmethod
    def slice(self, start: int, stop: int) -> Constraint:
        """The constraint restricted to frames ``[start, stop)``."""

    @abc.abstractmethod
    def linearize(self, fr: Frames) -> Rows:
        """Candidate rows (values and Jacobians) at ``fr`` (which has cdof)."""

    @abc.abstractmethod
    def values(self, fr: Frames, rows: Rows) -> Array:
        """Nonlinear values of ``rows`` at another iterate ``fr`` (positions only)."""

    def project(self, qpos: Array) -> Array:
        """Exact feasibility by projection, where the constraint allows it (default: none)."""
        return qpos

    def violation(self, fr: Frames, rows: Rows | None = None) -> float:
        """Largest violation at ``fr`` in the constraint's units."""
        if rows is None:
            rows = self.linearize(fr) if fr.cdof is not None else None
            if rows is None:
                return 0.0
        v = self.values(fr, rows)
        if not len(v):
            return 0.0
        return float(np.max(np.abs(v))) if self.equality else float(max(0.0, -np.min(v)))


# =========================================================================== problem / solution


@dataclass(frozen=True, eq=False)
class Problem:
    """What to solve.

    Parameters
    ----------
    model : mujoco.MjModel
    qpos : (T, nq) the starting trajectory (the iterate of the first linearisation)
    fps : frames per second
    terms : objective terms
    constraints : constraints
    fixed : (T,) bool, frames held at ``qpos`` (window boundary conditions)
    frozen : (nv,) bool, dofs held at their starting values in every frame (they are
        left out of the linear algebra, which is cubic in the free dofs)
    """

    model: mujoco.MjModel
    qpos: Array
    fps: float
    terms: tuple[Term, ...] = ()
    constraints: tuple[Constraint, ...] = ()
    fixed: NDArray[np.bool_] | None = None
    frozen: NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.model, mujoco.MjModel):
            raise InputError(f"model must be a mujoco.MjModel, got {type(self.model).__name__}")
        q = np.asarray(self.qpos, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != self.model.nq:
            raise InputError(f"qpos must be (T, nq={self.model.nq}), got {q.shape}")
        if q.shape[0] < 1:
            raise InputError("qpos has no frames")
        if not np.all(np.isfinite(q)):
            t = int(np.argmax(~np.all(np.isfinite(q), axis=1)))
            raise InputError(f"qpos is not finite at frame {t}")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise InputError(f"fps must be positive, got {self.fps}")
        fixed = np.zeros(len(q), bool) if self.fixed is None else np.asarray(self.fixed, bool)
        if fixed.shape != (len(q),):
            raise InputError(f"fixed must be ({len(q)},), got {fixed.shape}")
        object.__setattr__(self, "qpos", q)
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "terms", tuple(self.terms))
        object.__setattr__(self, "constraints", tuple(self.constraints))
        object.__setattr__(self, "fixed", fixed)
        nv = self.model.nv
        frozen = np.zeros(nv, bool) if self.frozen is None else np.asarray(self.frozen, bool)
        if frozen.shape != (nv,):
            raise InputError(f"frozen must be ({nv},), got {frozen.shape}")
        object.__setattr__(self, "frozen", frozen)

    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])

    def slice(self, start: int, stop: int, qpos: Array | None = None, fixed: Any = None) -> Problem:
        """The problem on frames ``[start, stop)``, optionally starting from ``qpos``."""
        return Problem(
            self.model,
            self.qpos[start:stop] if qpos is None else qpos,
            self.fps,
            tuple(t.slice(start, stop) for t in self.terms),
            tuple(c.slice(start, stop) for c in self.constraints),
            self.fixed[start:stop] if fixed is None else fixed,  # type: ignore[index]
            self.frozen,
        )


@dataclass(frozen=True)
class SolverOptions:
    """Settings of :func:`solve` (defaults chosen on benchmarks/bench_refine.py).

    Parameters
    ----------
    max_iterations : Gauss–Newton iterations (re-linearisations). The problems this
        solves start near their solution: 3–5 iterations reach the tolerances, but a
        limb bent far from its tracks comes back over ~10 (the robust terms' weights
        are re-estimated at each linearisation). The cap bounds the cost of a window
        that cannot meet its constraints.
    penalty : μ, the augmented-Lagrangian penalty per row in tolerance units
        (``μ (c/scale)²``). Large against the objective's curvature so that the inner
        multiplier iterations contract fast; 1e3 keeps the dense blocks well within
        double precision.
    inner_iterations, inner_tol : multiplier updates per linearisation, and the
        working-set violation (tolerance units) at which they stop.
    activation : satisfied inequalities within this many tolerance units of their
        bound join the working set at a linearisation (with those active at the last
        one); violated ones join only if the step leaves them violated. A row in the
        working set that should lift off its bound moves away only slowly (its
        curvature damps the step), so with 0.5 a solve to tight tolerances stops 0.3 %
        above the optimum IPOPT finds on tests/test_refine_vs_ipopt.py, and with 0 it
        reaches it; 0.5 is the default because on the benchmark 0 left more
        penetration (0.4 mm against 0.0–0.2) and more skating on the fox float case.
        A solve that stops (stalled, or out of iterations) with a constraint still
        violated by more than ``ctol`` is continued by a restoration solve with 0,
        kept if it lowers the violation (``stats["restorations"]``): the rows held
        near their bounds can block the step that would meet it (benchmark: the snake
        left 1.4–1.8 mm in the floor, 0.3–0.4 after). Still violated after it, the
        problem is solved again from the start with the terms' plainer versions
        (:meth:`Term.relaxed`: the smoothness term without its target), kept if that
        lowers the violation (``stats["relaxations"]``).
    ftol : relative decrease of the merit, or relative change of the objective with no
        dof moving more than ``xtol``, below which (with constraints met) the solve
        stops (refine with tracks stops earlier: ``RefineOptions.tracks_ftol``).
    xtol : largest step (rad, or m for translations) of a converged iteration.
    ctol : constraint violation in tolerance units that counts as met.
    max_backtracks : step halvings before a step is given up. 8: the shortest step
        tried is 1/256 of the full one (at most ``max_step``/256). With 4 (1/16), the
        benchmark's hardest inputs without tracks stalled where a shorter step still
        lowered the merit: snake ``jitter`` left 3.15 mm in the floor (0.46 with 8),
        fox ``jitter`` 34.13 → 30.90 mm MPJPE in 0.2× the time. With tracks one row
        changed (snake ``limit`` 3.11 → 2.64 mm); the speed case takes the same
        iterations. A halving costs one sweep and one merit, no linearisation.
    max_expansions : working-set expansions per iteration (each a low-rank update of the
        factorisation, or a re-factorisation when more than nv/4 rows join).
    expand_tol : violation (tolerance units) of a row outside the working set that makes
        it join at once; smaller violations wait for the next linearisation. At most
        ``ctol``: a row violated by less than this at a linearisation joins only through
        the step, so a larger value would leave it violated for good.
    warm_multipliers : start each linearisation from the previous multipliers. Off by
        default: far from the solution they are large and stale (they were computed for
        another linearisation) and pushed the next step far past the solution; the inner
        iterations re-find them in a few cheap solves.
    polish_iterations : extra iterations allowed after ``max_iterations`` while some
        constraint is still violated by more than ``ctol``.
    max_step : largest tangent step per iteration (rad, or m for translations); a longer
        step is scaled down before the line search (the linearisation does not hold
        that far).
    retry_violated : a step that fails its line search while a row is violated by
        more than ``ctol`` is computed once more, from the same iterate, with the
        inequality rows violated there in the working set, before the solve stops as
        stalled. Left out, their AL curvature is missing
        from the majoriser ``M`` (it bounds the AL Hessian only over the working set),
        and the step need not be a descent direction: the raw snake clip without tracks
        stalled at its first iteration with 13 mm in the floor (0.4 mm with the retry).
        On the benchmark it changes 3 of the 40 rows with tracks (snake ``limit`` 4.30 →
        3.11 mm; bird ``limit`` 2.53 → 5.77 mm, whose two chains then met the floor
        differently and left their blend 3 mm in it, 2.30 mm since
        :func:`retarget.windows.repair_seams`) and 6 without (five lower; snake
        ``jitter`` 41.67 → 36.64 mm, 20.8 → 7.4 mm in the floor). Retrying at every
        failed step, feasible or not, changed 13 rows with tracks, but moved the solve
        off an IPOPT optimum it should stay at.
    damping : Levenberg damping relative to the mean diagonal of the Hessian.
    threads : MuJoCo sweep threads (None: up to 2).
    """

    max_iterations: int = 12
    polish_iterations: int = 4
    penalty: float = 1e3
    inner_iterations: int = 8
    inner_tol: float = 1e-2
    activation: float = 0.5
    ftol: float = 1e-3
    xtol: float = 0.05
    ctol: float = 0.5
    max_backtracks: int = 8
    max_expansions: int = 1
    expand_tol: float = 0.5
    warm_multipliers: bool = False
    max_step: float = 0.5
    retry_violated: bool = True
    damping: float = 1e-9
    threads: int | None = None

    def __post_init__(self) -> None:
        for name in (
            "max_iterations",
            "polish_iterations",
            "inner_iterations",
            "max_backtracks",
            "max_expansions",
        ):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 0:
                raise InputError(f"SolverOptions.{name} must be an int >= 0, got {v!r}")
        for name in ("penalty", "inner_tol", "ftol", "xtol", "ctol"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"SolverOptions.{name} must be > 0, got {v!r}")
        for name in ("activation", "damping"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise InputError(f"SolverOptions.{name} must be >= 0, got {v!r}")


@dataclass(frozen=True, eq=False)
class Solution:
    """What :func:`solve` returns.

    Attributes
    ----------
    qpos : (T, nq) solution
    status : "converged", "max_iterations" or "stalled"
    iterations : Gauss–Newton iterations done
    objective : {term name: value} at the solution
    violation : {constraint name: largest violation in its units (m, rad)} at the solution
    history : per iteration {merit_before, merit_after (at that iteration's multipliers),
        objective, objective_after, infeasibility_before/after (Σ of squared violations
        in tolerance units), step, factorizations, inner, working_set, violation (largest,
        tolerance units)}. Acceptance rule: every accepted step lowers the merit, or
        lowers the infeasibility by at least 10 % while raising the objective by at most
        10 % (+1).
    stats : timings (s) and counts
    """

    qpos: Array
    status: str
    iterations: int
    objective: dict[str, float]
    violation: dict[str, float]
    history: list[dict[str, float]] = field(default_factory=list)
    stats: dict[str, float] = field(default_factory=dict)


# =========================================================================== solver


@dataclass(eq=False)
class _Group:
    """One constraint's rows at a linearisation, with multipliers and working set."""

    con: Constraint
    rows: Rows
    lam: Array  # multipliers of all candidate rows (tolerance units)
    work: NDArray[np.bool_]  # rows in the working set
    #: rows that left the working set at the linearisation (:meth:`_Solver._release_lifting`)
    released: NDArray[np.bool_] | None = None


class _Multipliers:
    """Multipliers of each constraint keyed by row id, carried across linearisations."""

    def __init__(self, n: int) -> None:
        self.ids: list[NDArray[np.int64]] = [np.zeros(0, np.int64) for _ in range(n)]
        self.lam: list[Array] = [np.zeros(0) for _ in range(n)]

    def get(self, i: int, ids: NDArray[np.int64]) -> Array:
        old, lam = self.ids[i], self.lam[i]
        out = np.zeros(len(ids))
        if len(old) and len(ids):
            order = np.argsort(old)
            pos = np.searchsorted(old[order], ids)
            pos = np.clip(pos, 0, len(old) - 1)
            hit = old[order][pos] == ids
            out[hit] = lam[order][pos[hit]]
        return out

    def set(self, i: int, ids: NDArray[np.int64], lam: Array) -> None:
        keep = lam != 0
        self.ids[i], self.lam[i] = ids[keep].copy(), lam[keep].copy()


def _fixed_mask_system(H: Array, b1: Array, b2: Array, g: Array, fixed: NDArray[np.bool_]) -> None:
    """Pin the fixed frames: their increments are exactly 0."""
    if not np.any(fixed):
        return
    f = np.flatnonzero(fixed)
    H[f] = np.eye(H.shape[1])
    g[f] = 0.0
    b1[f] = 0.0
    b2[f] = 0.0
    T = len(fixed)
    b1[f[f + 1 < T] + 1] = 0.0
    b2[f[f + 2 < T] + 2] = 0.0


class _Solver:
    def __init__(self, problem: Problem, options: SolverOptions) -> None:
        self.p = problem
        self.o = options
        self.model = problem.model
        self.tree = TreeStructure(problem.model)
        self.tan = Tangent(problem.model)
        self.sweep = Sweep(problem.model, threads=options.threads)
        self.mult = _Multipliers(len(problem.constraints))
        self.fixed = problem.fixed
        self.T = problem.num_frames
        self.timing = {
            "sweep": 0.0,
            "linearize": 0.0,
            "assemble": 0.0,
            "factor": 0.0,
            "solve": 0.0,
            "line_search": 0.0,
        }
        self.counts = {"factorizations": 0, "solves": 0, "sweeps": 0}

    # ----------------------------------------------------------------- helpers
    def frames(self, q: Array, jac: bool) -> Frames:
        t0 = time.perf_counter()
        fr = self.sweep(q, jac=jac)
        self.timing["sweep"] += time.perf_counter() - t0
        self.counts["sweeps"] += 1
        return fr

    def project(self, q: Array) -> Array:
        out = q
        for c in self.p.constraints:
            out = c.project(out)
        if np.any(self.fixed):
            out = np.array(out)
            out[self.fixed] = self.p.qpos[self.fixed] if self._fixed_q is None else self._fixed_q
        return out

    _fixed_q: Array | None = None

    def objective(self, fr: Frames) -> dict[str, float]:
        return {t.name: float(t.value(fr)) for t in self.p.terms}

    @staticmethod
    def _penalty(g: _Group, values: Array, mu: float) -> float:
        """Shifted-penalty AL term, ``μ[(ĉ − λ/μ)² − (λ/μ)²]`` (equalities) or
        ``μ[max(0, λ/μ − ĉ)² − (λ/μ)²]`` (inequalities), summed over the rows."""
        c = values / g.con.scale
        s = (c - g.lam / mu) if g.con.equality else np.maximum(0.0, g.lam / mu - c)
        return float(mu * np.sum(s * s) - np.sum(g.lam * g.lam) / mu)

    def merit(self, f: float, groups: list[_Group], fr: Frames | None) -> float:
        mu = self.o.penalty
        total = f
        for g in groups:
            vals = g.rows.value if fr is None else g.con.values(fr, g.rows)
            total += self._penalty(g, vals, mu)
        return total

    # ----------------------------------------------------------------- one linearisation
    def linearize(
        self, fr: Frames, terms: bool = True
    ) -> tuple[NormalEquations | None, float, list[_Group]]:
        """The Gauss–Newton system (None when ``terms`` is False: constraint rows only,
        for a violation check) and the constraint groups at ``fr``."""
        t0 = time.perf_counter()
        ne = NormalEquations(self.T, self.tree) if terms else None
        f = 0.0
        if ne is not None:
            for term in self.p.terms:
                f += float(term.linearize(fr, ne))
        groups = []
        for i, con in enumerate(self.p.constraints):
            rows = con.linearize(fr)
            if len(rows) and np.any(self.fixed):
                rows = rows.select(~self.fixed[rows.frame])
            prev = self.mult.get(i, rows.ids)
            lam = prev if self.o.warm_multipliers else np.zeros(len(rows))
            c = rows.value / con.scale
            if con.equality:
                work = np.ones(len(rows), bool)
            else:
                act = self.o.activation if con.activation is None else con.activation
                # Rows at or just inside their bound, and rows active at the last
                # linearisation. Not the rows violated here: the free step usually
                # clears them (a lowered body comes back up with its tracks), and in
                # the working set their curvature would pin each one at its bound, as
                # an equality, and contort the body to hold them all; those the step
                # leaves violated join it at once (``expand_tol``).
                work = ((c >= 0) & (c < act)) | (prev > 0)
            groups.append(_Group(con, rows, lam, work))
        self.timing["linearize"] += time.perf_counter() - t0
        return ne, f, groups

    def _release_lifting(self, ne: NormalEquations, groups: list[_Group]) -> None:
        """Rows of projected constraints (joint limits) that are met, in the working
        set, and that the objective's descent direction ``−g`` moves inside (``â·g <
        0``) leave it: they are not binding. In the working set, a row's curvature
        damps every step off its bound, and a knee projected onto its lower bound
        stayed there with its tracks 0.2 rad away. A released row that the step then
        crosses by more than ``expand_tol`` joins again (not only past the 50× of other
        projected rows): other rows may push the joint there, as self-collision rows
        held a bird's leg out of its body."""
        cand = [
            g
            for g in groups
            if g.con.projected and not g.con.equality and g.rows.body is None and np.any(g.work)
        ]
        if not cand:
            return
        # The twist-space part mapped to dofs on a copy: assembly consumes it later.
        grad = ne.g + self.tree.gradient_to_dof(ne.gxi.copy(), self._cdof)
        for g in cand:
            r = g.rows
            d = r.dof
            ok = d >= 0  # type: ignore[operator]
            fr = np.where(ok, r.dof_frame, 0)  # type: ignore[arg-type]
            ag = np.sum(np.where(ok, r.coef * grad[fr, np.where(ok, d, 0)], 0.0), axis=1)  # type: ignore[operator, index]
            off = g.work & (r.value >= 0.0) & (ag < 0.0)
            if np.any(off):
                g.work = g.work & ~off
                g.released = off
                key = f"released_{g.con.name}"
                self.counts[key] = self.counts.get(key, 0) + int(off.sum())

    def _add_curvature(self, ne: NormalEquations, groups: list[_Group]) -> None:
        """Add ``μ Σ_ws â âᵀ`` of the working sets to the system being assembled."""
        mu = self.o.penalty
        for g in groups:
            m = g.work
            if not np.any(m):
                continue
            r, s = g.rows, g.con.scale
            w = np.full(int(m.sum()), mu)
            z = np.zeros(int(m.sum()))
            if r.body is not None:
                ne.add_twist_rows(r.frame[m], r.body[m], r.vec[m] / s, w, z, grad=False)  # type: ignore[index]
            else:
                ne.add_dof_rows(r.dof_frame[m], r.dof[m], r.coef[m] / s, w, z, grad=False)  # type: ignore[index]

    def _add_rows_outer(
        self, M: Array, g: _Group, mask: NDArray[np.bool_], free: NDArray[np.int64], mu: float
    ) -> tuple[NDArray, Array]:
        """``M[t] += μ â âᵀ`` (free dofs) for a group's rows ``mask``; returns the rows
        (frames, (R, n_free) dof-space rows / scale) for the factorisation's update."""
        r, s = g.rows, g.con.scale
        t, a = self._rows_matrix(g, mask)
        a = a[:, free]
        if r.body is not None:
            _add_frame_outer(M, t, a, mu)
            return t, a
        # Dof rows touch a few dofs: add their small outer products entry by entry.
        pos = np.full(self.tree.nv, -1, np.int64)
        pos[free] = np.arange(len(free))
        d = r.dof[mask]  # type: ignore[index]
        f = r.dof_frame[mask]  # type: ignore[index]
        c = (r.coef[mask] / s) * (d >= 0)  # type: ignore[index]
        p = np.where(d >= 0, pos[np.where(d >= 0, d, 0)], -1)
        nf = len(free)
        E = d.shape[1]
        for e1 in range(E):
            for e2 in range(E):
                ok = (p[:, e1] >= 0) & (p[:, e2] >= 0) & (f[:, e1] == f[:, e2])
                if np.any(ok):
                    keys, vals = _group_sum(
                        (f[ok, e1] * nf + p[ok, e1]) * nf + p[ok, e2], mu * c[ok, e1] * c[ok, e2]
                    )
                    M.reshape(-1)[keys] += vals
        return t, a

    def _rows_matrix(self, g: _Group, mask: NDArray[np.bool_]) -> tuple[NDArray, Array]:
        """(frames, (R, nv) dof-space rows / scale) of a group's rows ``mask``."""
        r, s = g.rows, g.con.scale
        if r.body is not None:
            a = self.tree.dof_rows(r.frame[mask], r.body[mask], r.vec[mask], self._cdof)  # type: ignore[index]
            return r.frame[mask], a / s
        d = r.dof[mask]  # type: ignore[index]
        if np.any(r.dof_frame[mask] != r.frame[mask][:, None]):  # type: ignore[index]
            raise SolverError(
                "rows spanning frames cannot join the working set late", status="internal"
            )
        a = np.zeros((int(mask.sum()), self.tree.nv))
        ok = d >= 0
        rr = np.broadcast_to(np.arange(len(d))[:, None], d.shape)
        keys, vals = _group_sum(rr[ok] * self.tree.nv + d[ok], (r.coef[mask] / s)[ok])  # type: ignore[index]
        a.reshape(-1)[keys] += vals
        return r.frame[mask], a

    def _linear_c(self, groups: list[_Group], delta: Array) -> list[Array]:
        """Each group's linearised ĉ(δ) (tolerance units) for all candidate rows."""
        xi = self.tree.twists(delta, self._cdof)
        return [(g.rows.value + g.rows.linear_values(xi, delta)) / g.con.scale for g in groups]

    def _al_gradient(self, groups: list[_Group], cs: list[Array], delta: Array) -> Array:
        """½ ∇ of the AL terms at ĉ = cs — ``μ â (ĉ − λ/μ)`` (equalities),
        ``−μ â max(0, λ/μ − ĉ)`` (inequalities) — minus ``μ â (â·δ)`` for the working-set
        rows (their curvature is in M, whose product with δ the caller adds)."""
        gxi = np.zeros((self.T, self.tree.nb, 6))
        g = np.zeros((self.T, self.tree.nv))
        mu = self.o.penalty
        for grp, c in zip(groups, cs, strict=True):
            if not len(c):
                continue
            if grp.con.equality:
                wr = mu * (c - grp.lam / mu)
            else:
                wr = -mu * np.maximum(0.0, grp.lam / mu - c)
            # â·δ = ĉ(δ) − ĉ(0). Rows outside the working set are left out of this QP
            # (M holds no curvature for them, so their pull could make the iteration
            # diverge); they join the working set, or wait for the next linearisation.
            wr = np.where(grp.work, wr - mu * (c - grp.rows.value / grp.con.scale), 0.0)
            m = wr != 0
            if not np.any(m):
                continue
            r, s = grp.rows, grp.con.scale
            if r.body is not None:
                _scatter_twist_grad(gxi, r.frame[m], r.body[m], r.vec[m] / s, wr[m])  # type: ignore[index]
            else:
                _scatter_dof_grad(g, r.dof_frame[m], r.dof[m], r.coef[m] / s, wr[m])  # type: ignore[index]
        return g + self.tree.gradient_to_dof(gxi, self._cdof)

    def factor(self, H: Array, b1: Array, b2: Array) -> BandedSystem:
        t0 = time.perf_counter()
        diag = np.einsum("tii->ti", H)
        scale = float(np.mean(diag)) if diag.size else 1.0
        damping = self.o.damping * max(scale, 1e-12)
        idx = np.arange(H.shape[1])
        for _attempt in range(4):
            Hd = H.copy()
            Hd[:, idx, idx] += damping + 1e-12
            try:
                sys_ = BandedSystem(Hd, b1, b2)
                self.counts["factorizations"] += 1
                self.timing["factor"] += time.perf_counter() - t0
                return sys_
            except _NotPositiveDefinite:
                damping = max(damping * 1e3, 1e-6 * scale)
        raise SolverError("the Gauss–Newton Hessian is not positive definite", status="indefinite")

    def _update(
        self,
        system: BandedSystem | UpdatedSystem,
        M: Array,
        B1: Array,
        B2: Array,
        frames: list[NDArray],
        rows: list[Array],
        mu: float,
    ) -> BandedSystem | UpdatedSystem:
        """The system after rows joined the working set (``M`` already holds them): a
        low-rank update of the factorisation while the rows are few, else a new one."""
        t = np.concatenate(frames)
        a = np.concatenate(rows)
        if 0 < len(t) <= max(1, M.shape[1] // 4):
            t0 = time.perf_counter()
            try:
                out = UpdatedSystem(system, t, a, mu)
                self.counts["low_rank_updates"] = self.counts.get("low_rank_updates", 0) + 1
                self.timing["factor"] += time.perf_counter() - t0
                return out
            except _NotPositiveDefinite:
                pass
        return self.factor(M.copy(), B1, B2)

    def step(
        self, fr: Frames, groups: list[_Group], ne: NormalEquations
    ) -> tuple[Array, dict[str, float]]:
        """The step δ of this linearisation; updates the groups' multipliers.

        Minimises the quadratic model ``δᵀH₀δ + 2g₀ᵀδ`` plus the AL terms of the
        linearised rows by majorise–minimise steps ``δ ← δ − M⁻¹ ∇/2`` with
        ``M = H₀ + μ Σ_ws â âᵀ`` (it bounds the AL Hessian as long as every active row is
        in the working set), each followed by a multiplier update, until the rows'
        violation is below ``inner_tol``. Rows outside the working set that the step
        violates join it once (rank-one updates of M, solved through the factorisation
        by the Woodbury identity while they are few: :class:`UpdatedSystem`)."""
        t0 = time.perf_counter()
        self._cdof = fr.cdof  # type: ignore[assignment]
        free = np.flatnonzero(~self.p.frozen)  # type: ignore[operator]
        fixed = self.fixed
        mu = self.o.penalty
        self._release_lifting(ne, groups)
        # One assembly: objective and working-set curvature.
        self._add_curvature(ne, groups)
        Mf, g0f = ne.assemble(self._cdof)
        # Contiguous: rows joining the working set are added through a flat view.
        M = np.ascontiguousarray(Mf[:, free][:, :, free])
        g0 = g0f[:, free]
        B1, B2 = ne.b1[:, free], ne.b2[:, free]
        g0[fixed] = 0.0
        _fixed_mask_system(M, B1, B2, np.zeros_like(g0), fixed)
        self.timing["assemble"] += time.perf_counter() - t0
        info = {"factorizations": 0.0, "inner": 0.0}
        nv = self.tree.nv
        delta = np.zeros((self.T, nv))
        dr = np.zeros((self.T, len(free)))
        expansions = 0
        system = self.factor(M.copy(), B1, B2)
        info["factorizations"] += 1
        cs = self._linear_c(groups, delta)
        for _k in range(max(1, self.o.inner_iterations)):
            t1 = time.perf_counter()
            # ½∇ of the model: M δ + g₀ + AL gradient − (working-set curvature) δ, since
            # M already holds μ â âᵀ of the working set.
            grad = BandedSystem.matvec(M, B1, B2, dr) + g0
            grad += self._al_gradient(groups, cs, delta)[:, free]
            grad[fixed] = 0.0
            dr = dr - system.solve(grad)
            delta[:, free] = dr
            self.counts["solves"] += 1
            info["inner"] += 1
            cs = self._linear_c(groups, delta)
            worst = 0.0
            for grp, c in zip(groups, cs, strict=True):
                if len(c):
                    # Rows outside the working set count once they may join it.
                    v = np.abs(c) if grp.con.equality else np.maximum(0.0, -c)
                    worst = max(worst, float(np.max(np.where(grp.work, v, 0.0))))
            self.timing["solve"] += time.perf_counter() - t1
            # Inequalities the step makes active join the working set: rank-one updates
            # of M and one more factorisation (at most max_expansions times).
            added = False
            new_frames: list[NDArray] = []
            new_rows: list[Array] = []
            if expansions < self.o.max_expansions:
                for grp, c in zip(groups, cs, strict=True):
                    if grp.con.equality or not len(c):
                        continue
                    # Projected constraints (joint limits) only for gross violations: the
                    # projection takes the rest.
                    tol = self.o.expand_tol * (50.0 if grp.con.projected else 1.0)
                    new = ~grp.work & (c < -tol)
                    if grp.released is not None:
                        # Released at their bound, and crossed after all (other rows push
                        # the joint there): back at the usual tolerance.
                        new |= grp.released & ~grp.work & (c < -self.o.expand_tol)
                    if not np.any(new):
                        continue
                    t_new, a_new = self._add_rows_outer(M, grp, new, free, mu)
                    new_frames.append(t_new)
                    new_rows.append(a_new)
                    grp.work |= new
                    added = True
                    key = f"expanded_{grp.con.name}"
                    self.counts[key] = self.counts.get(key, 0) + int(new.sum())
            if added:
                expansions += 1
                _fixed_mask_system(M, B1, B2, np.zeros_like(g0), fixed)
                system = self._update(system, M, B1, B2, new_frames, new_rows, mu)
                if isinstance(system, BandedSystem):
                    info["factorizations"] += 1
                continue
            if worst < self.o.inner_tol:
                break
            # Multipliers of the working set only: M bounds their curvature.
            for grp, c in zip(groups, cs, strict=True):
                lam = grp.lam - mu * c
                if not grp.con.equality:
                    lam = np.maximum(lam, 0.0)
                grp.lam = np.where(grp.work, lam, grp.lam)
        return delta, info

    # ----------------------------------------------------------------- main loop
    def _line_search(
        self, q: Array, delta: Array, f: float, merit0: float, h0: float, groups: list[_Group]
    ) -> tuple[bool, float, Array, float, float, float]:
        """Backtracking along ``delta`` from ``q`` (objective ``f``, merit ``merit0``,
        infeasibility ``h0``): (accepted, step length, iterate, merit, objective and
        infeasibility there) of the last step tried."""
        t0 = time.perf_counter()
        alpha = 1.0
        accepted = False
        for _ in range(self.o.max_backtracks + 1):
            q_try = self.project(self.tan.integrate(q, alpha * delta))
            fr_try = self.frames(q_try, jac=False)
            f_try = float(sum(t.value(fr_try) for t in self.p.terms))
            merit1 = self.merit(f_try, groups, fr_try)
            h_try = self._infeasibility(groups, fr_try)
            # Accept a lower merit, or (a filter) markedly less infeasibility without a
            # markedly higher objective: far from feasibility the merit is ruled by
            # multipliers that are still being found. Not near feasibility (no row
            # violated by more than ctol): there the filter would trade real objective
            # for violations already within tolerance.
            if np.isfinite(merit1) and (
                merit1 <= merit0
                or (h0 > self.o.ctol**2 and h_try <= 0.9 * h0 and f_try <= f + 0.1 * abs(f) + 1.0)
            ):
                accepted = True
                break
            alpha *= 0.5
        self.timing["line_search"] += time.perf_counter() - t0
        return accepted, alpha, q_try, merit1, f_try, h_try

    def run(self, init: Array | None) -> Solution:
        t_start = time.perf_counter()
        q = self.p.qpos if init is None else np.asarray(init, dtype=np.float64)
        if q.shape != self.p.qpos.shape:
            raise InputError(f"init must be {self.p.qpos.shape}, got {q.shape}")
        self._fixed_q = q[self.fixed].copy() if np.any(self.fixed) else None
        q = self.project(q)
        fr = self.frames(q, jac=True)
        for term in self.p.terms:
            term.prepare(fr)
        history: list[dict[str, float]] = []
        status = "max_iterations"
        iterations = 0
        check: list[_Group] | None = None  # constraint rows at fr, from the last test
        for _ in range(self.o.max_iterations + self.o.polish_iterations):
            iterations += 1
            check = None
            ne, f, groups = self.linearize(fr)
            assert ne is not None
            self._check_finite(f, groups)
            if iterations > self.o.max_iterations and self._violation(groups, None) < self.o.ctol:
                break  # polishing is only for constraints still violated
            viol0 = self._violation(groups, None)
            # A failed step is computed once more while a row is violated beyond ctol,
            # with the violated rows in the working set (SolverOptions.retry_violated);
            # at a feasible point a failed step is the end.
            retry = self.o.retry_violated and viol0 > self.o.ctol
            for attempt in range(2 if retry else 1):
                if attempt:
                    # Linearised anew: step() added the working set's curvature into ne.
                    ne, f, groups = self.linearize(fr)
                    assert ne is not None
                    for g in groups:
                        if not g.con.equality and len(g.rows):
                            g.work |= g.rows.value < 0.0
                    self.counts["retries"] = self.counts.get("retries", 0) + 1
                delta, info = self.step(fr, groups, ne)
                # multipliers changed: merit of the current iterate at the new multipliers
                merit0 = self.merit(f, groups, None)
                h0 = self._infeasibility(groups, None)
                big = float(np.max(np.abs(delta), initial=0.0))
                if big > self.o.max_step:
                    delta = delta * (self.o.max_step / big)
                    big = self.o.max_step
                accepted, alpha, q_try, merit1, f_try, h_try = self._line_search(
                    q, delta, f, merit0, h0, groups
                )
                if accepted:
                    break
            for i, g in enumerate(groups):
                self.mult.set(i, g.rows.ids, g.lam)
            rec = {
                "merit_before": merit0,
                "merit_after": merit1 if accepted else merit0,
                "objective": f,
                "step": alpha if accepted else 0.0,
                "step_max": alpha * big if accepted else 0.0,
                "factorizations": info["factorizations"],
                "inner": info["inner"],
                "working_set": float(sum(int(g.work.sum()) for g in groups)),
                "violation": viol0,
                "infeasibility_before": h0,
                "infeasibility_after": h_try if accepted else h0,
                "objective_after": f_try if accepted else f,
            }
            history.append(rec)
            if not accepted:
                status = "stalled"
                break
            q = q_try
            fr = self.frames(q, jac=True)
            rel = (merit0 - merit1) / max(abs(merit0), 1e-12)
            # Or the objective barely moved and so did every dof: the merit's decrease
            # is then the constraints being met, which the violation test below
            # judges. (The objective alone can barely move while one limb still
            # travels: its residuals are a small part of the window's.)
            rel_f = abs(f_try - f) / max(abs(f), 1e-12)
            if rel < self.o.ftol or (rel_f < self.o.ftol and alpha * big < self.o.xtol):
                # Constraint rows only: the terms' linearisation is the costly part,
                # and not needed if this is the end.
                check = self.linearize(fr, terms=False)[2]
                if self._violation(check, None) < self.o.ctol:
                    status = "converged"
                    break
        # Final report at the returned iterate.
        groups = check if check is not None else self.linearize(fr, terms=False)[2]
        violation = {}
        for g in groups:
            v = g.rows.value
            if len(v) == 0:
                violation[g.con.name] = 0.0
            elif g.con.equality:
                violation[g.con.name] = float(np.max(np.abs(v)))
            else:
                violation[g.con.name] = float(max(0.0, -np.min(v)))
        obj = self.objective(fr)
        if not all(np.isfinite(v) for v in obj.values()) or not np.all(np.isfinite(q)):
            raise SolverError(
                "the solve produced non-finite values",
                status="non_finite",
                residuals={**obj, **violation},
            )
        stats = dict(self.timing)
        stats.update({k: float(v) for k, v in self.counts.items()})
        stats["seconds"] = time.perf_counter() - t_start
        stats["frames"] = float(self.T)
        return Solution(q, status, iterations, obj, violation, history, stats)

    def _infeasibility(self, groups: list[_Group], fr: Frames | None) -> float:
        """Σ of squared violations (tolerance units) of the candidate rows."""
        h = 0.0
        for g in groups:
            v = (g.rows.value if fr is None else g.con.values(fr, g.rows)) / g.con.scale
            if len(v):
                v = v if g.con.equality else np.minimum(v, 0.0)
                h += float(np.sum(v * v))
        return h

    def _violation(self, groups: list[_Group], fr: Frames | None) -> float:
        worst = 0.0
        for g in groups:
            v = (g.rows.value if fr is None else g.con.values(fr, g.rows)) / g.con.scale
            if not len(v):
                continue
            worst = max(
                worst, float(np.max(np.abs(v))) if g.con.equality else float(max(0.0, -np.min(v)))
            )
        return worst

    def _check_finite(self, f: float, groups: list[_Group]) -> None:
        if np.isfinite(f) and all(np.all(np.isfinite(g.rows.value)) for g in groups):
            return
        res = {t.name: float(t.value(self.frames(self.p.qpos, jac=False))) for t in self.p.terms}
        raise SolverError(
            "non-finite objective or constraint values", status="non_finite", residuals=res
        )


def solve(
    problem: Problem, init: ArrayLike | None = None, options: SolverOptions | None = None
) -> Solution:
    """Solve ``problem`` from ``init`` (default ``problem.qpos``).

    Parameters
    ----------
    problem : Problem
    init : (T, nq), optional starting iterate (fixed frames are taken from it)
    options : SolverOptions

    Returns
    -------
    Solution
        A solve that stops with a constraint violated is continued once by a
        restoration solve, and if still violated is solved again from ``init`` with
        the terms' plainer versions (see ``SolverOptions.activation``); the returned
        history, iterations and stats cover the solves kept.

    Raises
    ------
    SolverError
        Non-finite values or an indefinite Hessian; ``status`` and ``residuals`` (the
        objective terms and constraint violations of the last iterate) say which.
    """
    o = options if options is not None else SolverOptions()
    if not isinstance(problem, Problem):
        raise InputError(f"problem must be a Problem, got {type(problem).__name__}")
    q0 = None if init is None else np.asarray(init, dtype=np.float64)
    with blas_threads(1):
        sol = _solve_once(problem, q0, o)
        worst = _worst(problem, sol)
        if sol.status == "converged" or o.activation <= 0.0 or worst <= o.ctol:
            return sol
        # Stopped (stalled, or out of iterations) with a constraint still violated: the
        # rows held in the working set because they were near their bounds can block
        # the step that would meet it (a snake segment left 1.4 mm in the floor). From
        # there, a restoration solve in which only violated rows join.
        kept = [sol]
        counts = {"restorations": 0.0, "relaxations": 0.0}
        again = _solve_once(problem, sol.qpos, replace(o, activation=0.0))
        if (w := _worst(problem, again)) < worst:
            kept.append(again)
            worst = w
            counts["restorations"] = 1.0
        # Still violated: the problem with the terms' plainer versions, solved from the
        # start (:meth:`Term.relaxed`; a snake bent past its joint limits stalled 4.5 mm
        # in the floor with the smoothness target, and neither continuation from there
        # lowered it; without the target the solve takes another path, to 0.4 mm).
        plain = tuple(t.relaxed() for t in problem.terms)
        if worst > o.ctol and any(a is not b for a, b in zip(plain, problem.terms, strict=True)):
            third = solve(replace(problem, terms=plain), q0, o)
            if _worst(problem, third) < worst:
                kept.append(third)
                counts["relaxations"] = 1.0
                counts["restorations"] += third.stats.get("restorations", 0.0)
        if len(kept) == 1:
            return sol
        keys = set().union(*(p.stats for p in kept))
        stats = {k: sum(p.stats.get(k, 0.0) for p in kept) for k in keys}
        stats.update({k: v for k, v in counts.items() if v})
        return replace(
            kept[-1],
            iterations=sum(p.iterations for p in kept),
            history=[h for p in kept for h in p.history],
            stats=stats,
        )


def _solve_once(problem: Problem, init: Array | None, o: SolverOptions) -> Solution:
    s = _Solver(problem, o)
    try:
        return s.run(init)
    finally:
        s.sweep.close()


def worst_violation(problem: Problem, violation: dict[str, float]) -> float:
    """Largest of ``violation`` ({constraint name: m or rad}, as in
    :attr:`Solution.violation`) in the tolerance units of ``problem``'s constraints."""
    scale = {c.name: c.scale for c in problem.constraints}
    return max((v / scale[k] for k, v in violation.items()), default=0.0)


def _worst(problem: Problem, sol: Solution) -> float:
    return worst_violation(problem, sol.violation)
