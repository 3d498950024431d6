"""Objective terms of the trajectory optimiser (:mod:`retarget.optimize`).

Every term is a sum of squared residuals normalised by a scale (``σ``), so the
numbers compare across terms: a residual of one ``σ`` costs 1.

:class:`PointTargets`
    Body-fixed points, or weighted blends of them, follow per-frame world targets:
    ``x_k(t) = Σ_s w_ks (R_b(t) a_ks + p_b(t))``. With one slot per point this is
    keypoint following (a robot's mapped keypoints); with a skin prior it is track
    fidelity, ACT's hard routing made geometric: each track is the skin-weighted blend
    of its joints' anchor points (:meth:`BlendedPoints.from_skin`). Residuals are
    weighted by visibility and made robust twice: per observation by a Huber loss
    (beyond ``huber`` σ a residual pulls with constant force, so a noisy frame cannot
    dominate), per track by a Geman–McClure weight of a low quantile of its residuals over
    the frames (a distractor, which follows no joint, has a large median in every frame
    and loses its influence; a corrupted stretch of frames, up to three quarters of
    them, does not move the 25th percentile this is based on).
:class:`OrientationTargets`
    Body orientations follow targets (world-frame rotation error).
:class:`Closeness`
    The tangent difference to a reference motion, per-dof scales.
:class:`Smoothness`
    Second differences of the tangent coordinates, per-dof scales, relative to a
    target (:func:`smoothness_target`: the reference's own where it is trusted) or to
    zero.

:func:`dof_levers` gives each dof the distance over which it moves the body (its
subtree's extent), so that a rotation scale can be derived from a position scale:
``σ_rot = σ_pos / lever``. :func:`smoothness_sigma` turns a closeness scale and a
cut-off frequency into the smoothness scale that makes the pair a second-order
low-pass filter of the reference with that cut-off.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cached_property

import mujoco
import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike, NDArray

from act_phys.errors import InputError
from act_phys.rotations import matrix_to_quat, quat_to_axis_angle
from retarget.kinematics import PointSet
from retarget.optimize import Frames, NormalEquations, Tangent, Term, jl_inv, skew

__all__ = [
    "BlendedPoints",
    "Closeness",
    "OrientationTargets",
    "PointTargets",
    "Smoothness",
    "dof_levers",
    "huber",
    "smoothness_sigma",
    "smoothness_target",
]

Array = NDArray[np.float64]


# =========================================================================== robust loss


def huber(s: Array, c: float | None) -> tuple[Array, Array]:
    """Huber loss ``ρ(s)`` of normalised residual norms ``s`` and its IRLS weight.

    ``ρ(s) = s²`` for ``s ≤ c``, ``2cs − c²`` beyond (the same slope at ``c``); the
    weight ``ρ'(s) / 2s`` is ``min(1, c/s)``. ``c=None`` is plain least squares.
    Because ``ρ(s) ≤ w s² + const`` with equality at the current ``s``, a step that
    lowers the weighted least squares lowers ``ρ`` (majorise–minimise).
    """
    if c is None:
        return s * s, np.ones_like(s)
    big = s > c
    rho = np.where(big, 2.0 * c * s - c * c, s * s)
    w = np.where(big, c / np.where(big, s, 1.0), 1.0)
    return rho, w


# =========================================================================== points


@dataclass(frozen=True, eq=False)
class BlendedPoints:
    """Points that are weighted blends of body-fixed points.

    Parameters
    ----------
    bodies : (K, S) int, MuJoCo body ids, −1 at unused slots
    local : (K, S, 3) float, slot points in their bodies' frames, m
    weights : (K, S) float, blend weights (rows sum to 1 over used slots)
    names : optional labels
    """

    bodies: NDArray[np.int64]
    local: Array
    weights: Array
    names: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        b = np.asarray(self.bodies)
        if b.ndim == 1:
            b = b[:, None]
        b = b.astype(np.int64)
        K, S = b.shape
        loc = np.asarray(self.local, dtype=np.float64).reshape(K, S, 3)
        w = np.asarray(self.weights, dtype=np.float64).reshape(K, S)
        if np.any(b < -1):
            raise InputError("BlendedPoints.bodies must be body ids or -1")
        if K and np.any((b < 0).all(axis=1)):
            raise InputError(f"point {int(np.argmax((b < 0).all(axis=1)))} has no body")
        if not (np.all(np.isfinite(loc)) and np.all(np.isfinite(w))):
            raise InputError("BlendedPoints.local and weights must be finite")
        w = np.where(b >= 0, w, 0.0)
        sums = w.sum(axis=1)
        if K and np.any(np.abs(sums - 1.0) > 1e-6):
            raise InputError(
                f"blend weights of point {int(np.argmax(np.abs(sums - 1.0) > 1e-6))} "
                "do not sum to 1"
            )
        object.__setattr__(self, "bodies", b)
        object.__setattr__(self, "local", np.where((b >= 0)[..., None], loc, 0.0))
        object.__setattr__(self, "weights", w)
        object.__setattr__(self, "names", tuple(self.names) or tuple(f"p{k}" for k in range(K)))

    def __len__(self) -> int:
        return int(self.bodies.shape[0])

    @classmethod
    def from_pointset(cls, points: PointSet) -> BlendedPoints:
        """One slot per point (keypoints)."""
        return cls(
            points.bodies[:, None], points.local[:, None], np.ones((len(points), 1)), points.names
        )

    @classmethod
    def from_skin(cls, skin: object, body_ids: ArrayLike) -> BlendedPoints:
        """Tracks of a :class:`act_phys.tracks.SkinPrior` with anchors.

        ``body_ids[j]`` is the MuJoCo body of skeleton joint ``j``
        (``mjcf.JointMap.body_ids(model)``); ``mjcf.build`` puts each joint's body frame
        at the joint's frame, so an anchor in joint coordinates is a point in the body.
        """
        anchors = getattr(skin, "anchors", None)
        if anchors is None:
            raise InputError(
                "the skin prior has no anchors; estimate them (SkinPrior.estimate_anchors)"
            )
        ids = np.asarray(body_ids, dtype=np.int64)
        j = np.asarray(skin.joints)  # type: ignore[attr-defined]
        if j.size and int(j.max()) >= len(ids):
            raise InputError(
                f"the skin prior routes to joint {int(j.max())}, "
                f"but only {len(ids)} bodies are given"
            )
        bodies = np.where(j >= 0, ids[np.where(j >= 0, j, 0)], -1)
        return cls(bodies, anchors, skin.weights)  # type: ignore[attr-defined]

    def slot_positions(self, fr: Frames) -> Array:
        """(T, K, S, 3) world positions of every slot point (0 at unused slots)."""
        b = np.where(self.bodies >= 0, self.bodies, 0)
        x = fr.xpos[:, b] + np.einsum("tksij,ksj->tksi", fr.xmat[:, b], self.local)
        return x * (self.bodies >= 0)[None, ..., None]

    def positions(self, fr: Frames) -> Array:
        """(T, K, 3) world positions of the blended points."""
        return np.einsum("ks,tksi->tki", self.weights, self.slot_positions(fr))

    # ------------------------------------------------------------------ structure
    @cached_property
    def _pairs(self) -> dict[str, object]:
        """Body pairs of every (point, slot, slot) and the moments' sparse coefficients.

        For pair ``p = (b, b')`` and per-point weight ``u_k`` the twist-space Hessian
        block is built from ``Σ u_k w_s w_s' [1, a_s, a_s', a_s a_s'ᵀ]`` (16 numbers,
        body frames): ``coef`` maps ``u`` (K,) to those moments of every pair."""
        K, S = self.bodies.shape
        k, s1, s2 = np.meshgrid(np.arange(K), np.arange(S), np.arange(S), indexing="ij")
        k, s1, s2 = k.ravel(), s1.ravel(), s2.ravel()
        ok = (self.bodies[k, s1] >= 0) & (self.bodies[k, s2] >= 0)
        k, s1, s2 = k[ok], s1[ok], s2[ok]
        b1, b2 = self.bodies[k, s1], self.bodies[k, s2]
        key = b1 * (int(self.bodies.max()) + 1) + b2
        keys, inv = np.unique(key, return_inverse=True)
        nb1 = int(self.bodies.max()) + 1
        pb1, pb2 = keys // nb1, keys % nb1
        c = self.weights[k, s1] * self.weights[k, s2]
        a1, a2 = self.local[k, s1], self.local[k, s2]
        mom = np.concatenate(
            (
                c[:, None],
                c[:, None] * a1,
                c[:, None] * a2,
                c[:, None] * np.einsum("ri,rj->rij", a1, a2).reshape(-1, 9),
            ),
            axis=1,
        )  # (n, 16)
        P = len(keys)
        rows = np.repeat(inv.reshape(-1) * 16, 16) + np.tile(np.arange(16), len(k))
        cols = np.repeat(k, 16)
        coef = sp.csr_matrix((mom.ravel(), (rows, cols)), shape=(P * 16, K))
        # Slot → body aggregation for gradients.
        kk, ss = np.nonzero(self.bodies >= 0)
        sel = sp.csr_matrix(
            (np.ones(len(kk)), (self.bodies[kk, ss], kk * S + ss)),
            shape=(int(self.bodies.max()) + 1, K * S),
        )
        return {"pb1": pb1, "pb2": pb2, "coef": coef, "sel": sel}

    def add_hessian(self, fr: Frames, u: Array, ne: NormalEquations) -> None:
        """Add ``Σ_k u_tk J_kᵀ J_k`` (isotropic in x, y, z) to ``ne.Hxi`` for ``u`` (T, K)."""
        pr = self._pairs
        pb1, pb2 = pr["pb1"], pr["pb2"]
        T = u.shape[0]
        mom = np.asarray((pr["coef"] @ u.T).T).reshape(T, len(pb1), 16)  # type: ignore[operator]
        Q0 = mom[..., 0]
        q1, q2 = mom[..., 1:4], mom[..., 4:7]
        Q2 = mom[..., 7:].reshape(T, -1, 3, 3)
        p1 = fr.xpos[:, pb1] - fr.com[:, pb1]  # type: ignore[index]
        p2 = fr.xpos[:, pb2] - fr.com[:, pb2]  # type: ignore[index]
        R1, R2 = fr.xmat[:, pb1], fr.xmat[:, pb2]
        Rq1 = np.einsum("tpij,tpj->tpi", R1, q1)
        Rq2 = np.einsum("tpij,tpj->tpi", R2, q2)
        m1 = Q0[..., None] * p1 + Rq1
        m2 = Q0[..., None] * p2 + Rq2
        N = (
            Q0[..., None, None] * p1[..., :, None] * p2[..., None, :]
            + p1[..., :, None] * Rq2[..., None, :]
            + Rq1[..., :, None] * p2[..., None, :]
            + R1 @ Q2 @ np.swapaxes(R2, -1, -2)
        )
        blk = np.empty((T, len(pb1), 6, 6))
        tr = np.trace(N, axis1=-2, axis2=-1)
        blk[..., :3, :3] = tr[..., None, None] * np.eye(3) - np.swapaxes(N, -1, -2)
        blk[..., :3, 3:] = skew(m1)
        blk[..., 3:, :3] = -skew(m2)
        blk[..., 3:, 3:] = Q0[..., None, None] * np.eye(3)
        # Pairs are unique, so a fancy-indexed += adds each block once.
        ne.hxi6[:, pb1, :, pb2, :] += np.swapaxes(blk, 0, 1)

    def add_gradient(self, fr: Frames, u: Array, e: Array, xs: Array, ne: NormalEquations) -> None:
        """Add ``Σ_k u_tk J_kᵀ e_tk`` to ``ne.gxi`` (``xs`` the slot positions)."""
        b = np.where(self.bodies >= 0, self.bodies, 0)
        xt = xs - fr.com[:, b]  # type: ignore[index]
        ue = (u[..., None] * e)[:, :, None, :] * self.weights[None, :, :, None]  # (T, K, S, 3)
        v = np.concatenate((np.cross(xt, ue), ue), axis=-1)  # (T, K, S, 6)
        T, K, S = v.shape[:3]
        sel = self._pairs["sel"]
        agg = sel @ v.reshape(T, K * S, 6).transpose(1, 0, 2).reshape(K * S, T * 6)  # type: ignore[operator]
        agg = np.asarray(agg).reshape(-1, T, 6).transpose(1, 0, 2)
        ne.gxi[:, : agg.shape[1]] += agg


#: Quantile of a track's residuals over the frames that its outlier weight is based on.
QUANTILE = 0.25


class PointTargets(Term):
    """Blended points follow per-frame targets (tracks, keypoints).

    Parameters
    ----------
    points : BlendedPoints (K points)
    targets : (T, K, 3) world targets, m (NaN where not observed)
    weights : (T, K) observation weights ≥ 0 (visibility × validity); None: all 1
    sigma : m, the residual scale (one σ costs 1)
    huber : Huber threshold in σ (None: least squares)
    outlier : Geman–McClure scale of the per-track residual (its 25th percentile over the
        frames), in σ (None: no per-track weights). The scale actually used is
        ``max(outlier, 2.5 · median over tracks)``, so that a motion far from all its
        tracks (a large corruption, poor anchors) does not reject them all.
    rigid_consensus : judge each point for ``outlier`` by whether it keeps its distances
        to the other points on its body (:meth:`consensus_residuals`), not by its
        residual: a limb corrupted in the very frames its tracks are seen would
        otherwise lose them all.
    name : term name in reports
    """

    def __init__(
        self,
        points: BlendedPoints,
        targets: ArrayLike,
        weights: ArrayLike | None = None,
        *,
        sigma: float,
        huber: float | None = 2.0,
        outlier: float | None = None,
        name: str = "points",
        track_weight: Array | None = None,
        rigid_consensus: bool = False,
    ) -> None:
        y = np.asarray(targets, dtype=np.float64)
        K = len(points)
        if y.ndim != 3 or y.shape[1:] != (K, 3):
            raise InputError(f"targets must be (T, {K}, 3), got {y.shape}")
        w = np.ones(y.shape[:2]) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != y.shape[:2]:
            raise InputError(f"weights must be {y.shape[:2]}, got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise InputError("point target weights must be finite and >= 0")
        seen = np.all(np.isfinite(y), axis=2)
        w = np.where(seen, w, 0.0)
        if not (np.isfinite(sigma) and sigma > 0):
            raise InputError(f"sigma must be > 0, got {sigma}")
        self.points = points
        self.targets = np.where(seen[..., None], y, 0.0)
        self.weights = w
        self.sigma = float(sigma)
        self.huber_c = None if huber is None else float(huber)
        self.outlier = None if outlier is None else float(outlier)
        self.name = name
        self.track_weight = (
            None if track_weight is None else np.asarray(track_weight, dtype=np.float64)
        )
        self.rigid_consensus = bool(rigid_consensus)

    def slice(self, start: int, stop: int) -> PointTargets:
        return self._copy(start, stop, self.track_weight)

    def with_track_weight(self, track_weight: Array) -> PointTargets:
        """The same term with the per-track weights ``track_weight`` (K,)."""
        return self._copy(0, self.targets.shape[0], track_weight)

    def _copy(self, start: int, stop: int, track_weight: Array | None) -> PointTargets:
        return PointTargets(
            self.points,
            self.targets[start:stop],
            self.weights[start:stop],
            sigma=self.sigma,
            huber=self.huber_c,
            outlier=self.outlier,
            name=self.name,
            track_weight=track_weight,
            rigid_consensus=self.rigid_consensus,
        )

    def dominant_bodies(self) -> NDArray[np.int64]:
        """(K,) the body of each point's largest blend weight."""
        pts = self.points
        return pts.bodies[np.arange(len(pts)), np.argmax(pts.weights, axis=1)]

    def consensus_residuals(self, fr: Frames) -> Array:
        """(T, K) how far (in σ) each observed point is from agreeing with the motion or
        with the others on its body: the smaller of its residual norm and the median,
        over the other observed points with the same dominant body, of the change of
        their distance (target distance − predicted distance). A rigid body keeps its
        distances however wrong its pose is, so the points on a limb the input has
        bent away all agree, and a distractor does not (a drift across a line of
        collinear points changes their distances only to second order). A point with
        no such neighbour in a frame gets its residual norm; 0 where not observed. One
        neighbour is enough: a hoof or a fox's foot often carries only two tracks (a
        distractor's one neighbour still sees their distance change). Benchmark: the
        fox foot the selfpen artifact drives into the hips ended 58 mm from its two
        tracks with two neighbours needed, 53 mm with one."""
        x = self.points.positions(fr)
        out = self._residual_norms(x)
        if not self.rigid_consensus:
            return out
        for ks, dev, pair in self._body_pairs(x):
            ok = pair.sum(axis=2) >= 1
            if not ok.any():
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                med = np.nanmedian(np.where(pair, dev, np.nan), axis=2) / self.sigma
            sub = out[:, ks]
            sub[ok] = np.minimum(sub[ok], med[ok])
            out[:, ks] = sub
        return out * (self.weights > 0)

    def _body_pairs(self, x: Array) -> Iterator[tuple[NDArray[np.int64], Array, NDArray[np.bool_]]]:
        """For each body that dominates two or more points: (its points ks (n,), (T, n, n)
        |target distance − predicted distance| (m) between each two at ``x`` (T, K, 3),
        (T, n, n) whether both are observed (False on the diagonal))."""
        y = self.targets
        seen = self.weights > 0
        dom = self.dominant_bodies()
        for b in np.unique(dom):
            ks = np.flatnonzero(dom == b)
            if len(ks) < 2:
                continue
            v = seen[:, ks]
            dy = np.linalg.norm(y[:, ks, None] - y[:, None, ks], axis=-1)
            dx = np.linalg.norm(x[:, ks, None] - x[:, None, ks], axis=-1)
            pair = v[:, :, None] & v[:, None, :]
            pair[:, np.arange(len(ks)), np.arange(len(ks))] = False
            yield ks, np.abs(dy - dx), pair

    def noise_level(self, fr: Frames) -> float | None:
        """The median residual norm (in σ) that a motion agreeing with the targets would
        have, from the targets' own noise: estimated from how the distance between two
        observed points on one body changes (target − predicted at ``fr``), which no
        error of the pose changes. For isotropic Gaussian noise of s per coordinate a
        distance changes by (n₁ − n₂)·u, median |·| = 0.6745·√2 s, and a residual's
        norm has median 1.5382 s: the estimate is 1.6125 × the median change. None
        without two observed points on one body in a frame.

        The median residual norm itself estimates this only when the motion is right
        in most frames: on the benchmark's snake whose tail is dragged (22 mm MPJPE)
        it is 3.13 σ, against 0.80 on the clean clip; this gives 0.80 on both."""
        d = [dev[pair] for _, dev, pair in self._body_pairs(self.points.positions(fr))]
        if not d or not sum(len(x) for x in d):
            return None
        return 1.6125 * float(np.median(np.concatenate(d))) / self.sigma

    def residual_norms(self, fr: Frames) -> Array:
        """(T, K) |x − target| / σ (0 where not observed)."""
        return self._residual_norms(self.points.positions(fr))

    def _residual_norms(self, x: Array) -> Array:
        return np.linalg.norm(x - self.targets, axis=-1) / self.sigma * (self.weights > 0)

    def prepare(self, fr: Frames) -> None:
        if self.outlier is None or self.track_weight is not None:
            return
        self.track_weight = self.track_weights(fr)

    def track_weights(self, fr: Frames) -> Array:
        """(K,) per-track Geman–McClure weights of the low-quantile residual at ``fr``
        (against the neighbourhood's consensus, :meth:`consensus_residuals`)."""
        s = self.consensus_residuals(fr)
        seen = self.weights > 0
        # A low quantile, not the median: an artifact may corrupt half the clip (the
        # tracks on it are right there, the motion is not), a distractor drifts off in
        # all but its first frames.
        med = np.array(
            [
                np.quantile(s[seen[:, k], k], QUANTILE) if np.any(seen[:, k]) else 0.0
                for k in range(s.shape[1])
            ]
        )
        any_seen = seen.any(axis=0)
        pop = float(np.median(med[any_seen])) if np.any(any_seen) else 0.0
        c = max(float(self.outlier or 0.0), 2.5 * pop)
        return 1.0 / (1.0 + (med / c) ** 2) ** 2

    def _weights(self) -> Array:
        tw = self.track_weight if self.track_weight is not None else 1.0
        return self.weights * tw

    def value(self, fr: Frames) -> float:
        rho, _ = huber(self.residual_norms(fr), self.huber_c)
        return float(np.sum(self._weights() * rho))

    def linearize(self, fr: Frames, ne: NormalEquations) -> float:
        xs = self.points.slot_positions(fr)
        x = np.einsum("ks,tksi->tki", self.points.weights, xs)
        e = x - self.targets
        s = np.linalg.norm(e, axis=-1) / self.sigma
        rho, irls = huber(s, self.huber_c)
        w0 = self._weights()
        u = w0 * irls / self.sigma**2
        self.points.add_hessian(fr, u, ne)
        self.points.add_gradient(fr, u, e, xs, ne)
        return float(np.sum(w0 * rho))


class OrientationTargets(Term):
    """Body orientations follow per-frame targets.

    Parameters
    ----------
    bodies : (P,) body ids
    targets : (T, P, 4) wxyz quaternions (world ← body)
    weights : (T, P) ≥ 0 or None
    sigma : rad
    """

    def __init__(
        self,
        bodies: ArrayLike,
        targets: ArrayLike,
        weights: ArrayLike | None = None,
        *,
        sigma: float,
        name: str = "orientations",
    ) -> None:
        b = np.asarray(bodies, dtype=np.int64).reshape(-1)
        q = np.asarray(targets, dtype=np.float64)
        if q.ndim != 3 or q.shape[1:] != (len(b), 4):
            raise InputError(f"orientation targets must be (T, {len(b)}, 4), got {q.shape}")
        w = np.ones(q.shape[:2]) if weights is None else np.asarray(weights, dtype=np.float64)
        if w.shape != q.shape[:2]:
            raise InputError(f"weights must be {q.shape[:2]}, got {w.shape}")
        seen = np.all(np.isfinite(q), axis=2)
        q = np.where(seen[..., None], q, np.array([1.0, 0, 0, 0]))
        from act_phys.rotations import quat_to_matrix

        self.bodies = b
        self.targets = q
        self.Rt = quat_to_matrix(q / np.linalg.norm(q, axis=-1, keepdims=True))
        self.weights = np.where(seen, w, 0.0)
        self.sigma = float(sigma)
        self.name = name

    def slice(self, start: int, stop: int) -> OrientationTargets:
        return OrientationTargets(
            self.bodies,
            self.targets[start:stop],
            self.weights[start:stop],
            sigma=self.sigma,
            name=self.name,
        )

    def _error(self, fr: Frames) -> Array:
        E = fr.xmat[:, self.bodies] @ np.swapaxes(self.Rt, -1, -2)
        return quat_to_axis_angle(matrix_to_quat(E))  # (T, P, 3) world-frame

    def value(self, fr: Frames) -> float:
        r = self._error(fr)
        return float(np.sum(self.weights * np.sum(r * r, axis=-1)) / self.sigma**2)

    def linearize(self, fr: Frames, ne: NormalEquations) -> float:
        r = self._error(fr)
        J = jl_inv(r)  # d r / d ω (world-frame angular increment)
        w = self.weights / self.sigma**2
        H = w[..., None, None] * np.swapaxes(J, -1, -2) @ J
        g = w[..., None] * np.einsum("tpji,tpj->tpi", J, r)
        for i, b in enumerate(self.bodies):
            ne.hxi6[:, b, :3, b, :3] += H[:, i]
            ne.gxi[:, b, :3] += g[:, i]
        return float(np.sum(w * np.sum(r * r, axis=-1)))


# =========================================================================== dof terms


def _dof_sigma(sigma: ArrayLike, T: int, nv: int, what: str) -> Array:
    s = np.asarray(sigma, dtype=np.float64)
    if s.ndim == 0:
        s = np.full(nv, float(s))
    if s.shape not in ((nv,), (T, nv)):
        raise InputError(f"{what} sigma must be a scalar, ({nv},) or ({T}, {nv}), got {s.shape}")
    if not np.all(np.isfinite(s)) or np.any(s <= 0):
        raise InputError(f"{what} sigma must be finite and > 0")
    return s


class Closeness(Term):
    """Stay close to a reference: ``Σ_t Σ_g ρ(|(q_t ⊖ ref_t)_g / σ_g|)`` (tangent at the
    reference), ``g`` a scalar dof or a joint's rotation vector, ``ρ`` least squares or
    Huber.

    With a Huber ``ρ`` the reference's pull on a dof is bounded: where many tracks
    agree that the reference is wrong by far more than ``huber`` σ (a limb bent through
    the body, a dragged foot) they win, while deviations of noise size stay expensive.

    Parameters
    ----------
    model : mujoco.MjModel
    reference : (T, nq)
    sigma : scalar, (nv,) or (T, nv) per-dof scale (m or rad)
    huber : Huber threshold in σ (None: least squares)
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        reference: ArrayLike,
        sigma: ArrayLike,
        *,
        huber: float | None = None,
        name: str = "closeness",
    ) -> None:
        self.model = model
        self.tan = Tangent(model)
        self.reference = np.asarray(reference, dtype=np.float64)
        if self.reference.ndim != 2 or self.reference.shape[1] != model.nq:
            raise InputError(f"reference must be (T, {model.nq}), got {self.reference.shape}")
        self.sigma = _dof_sigma(sigma, len(self.reference), model.nv, "closeness")
        if huber is not None and not (np.isfinite(huber) and huber > 0):
            raise InputError(f"closeness huber must be > 0 or None, got {huber!r}")
        self.huber_c = None if huber is None else float(huber)
        self.name = name
        # Each rotation vector is one group (its norm is the residual); other dofs alone.
        rv = self.tan.layout.rotvec_v
        scal = np.ones(model.nv, bool)
        scal[np.asarray(rv, dtype=np.int64).ravel()] = False
        self._rv = np.asarray(rv, dtype=np.int64).reshape(-1, 3)
        self._scalar = np.flatnonzero(scal)

    def slice(self, start: int, stop: int) -> Closeness:
        s = self.sigma if self.sigma.ndim == 1 else self.sigma[start:stop]
        return Closeness(
            self.model, self.reference[start:stop], s, huber=self.huber_c, name=self.name
        )

    def _groups(self, d: Array) -> tuple[Array, Array]:
        """(ρ summed per frame-group (T, G), per-dof IRLS weight (T, nv)) of ``d``."""
        z = d / self.sigma
        s_scalar = np.abs(z[:, self._scalar])
        s_rot = np.linalg.norm(z[:, self._rv], axis=-1) if len(self._rv) else z[:, :0]
        rho_s, w_s = huber(s_scalar, self.huber_c)
        rho_r, w_r = huber(s_rot, self.huber_c)
        w = np.empty_like(d)
        w[:, self._scalar] = w_s
        if len(self._rv):
            w[:, self._rv] = w_r[..., None]
        return np.concatenate((rho_s, rho_r), axis=1), w

    def value(self, fr: Frames) -> float:
        d = self.tan.difference(self.reference, fr.qpos)
        return float(np.sum(self._groups(d)[0]))

    def linearize(self, fr: Frames, ne: NormalEquations) -> float:
        d = self.tan.difference(self.reference, fr.qpos)
        rho, irls = self._groups(d)
        w = irls / self.sigma**2
        nv = d.shape[1]
        L = self.tan.layout
        # Scalar and translation dofs: d + δ.
        idx = np.arange(nv)
        ne.A[:, idx, idx] += w
        rv = L.rotvec_v
        if len(rv):
            J = self.tan.rot_blocks(d, "r")  # (T, K, 3, 3)
            wr = w[:, rv]  # (T, K, 3)
            blk = np.swapaxes(J, -1, -2) @ (wr[..., None] * J)
            # Replace the identity-diagonal just added by the exact block.
            ne.A[:, rv, rv] -= wr
            ne.A[:, rv[:, :, None], rv[:, None, :]] += blk
        ne.g += (
            self.tan.apply_blocks(self.tan.rot_blocks(d, "r"), w * d, transpose=True)
            if len(rv)
            else w * d
        )
        return float(np.sum(rho))


def smoothness_sigma(closeness_sigma: ArrayLike, fps: float, cutoff_hz: float) -> Array:
    """Smoothness scale per dof that, paired with a closeness scale, low-passes the
    reference at ``cutoff_hz``.

    Minimising ``|x − y|²/σc² + |D²x|²/σs²`` filters ``y`` with the transfer function
    ``1 / (1 + (σc/σs)² (2 − 2 cos ω)²)`` (``ω = 2π f / fps``), a second-order low
    pass whose gain is ½ where ``(σc/σs)(2 − 2cos ω_c) = 1``; so
    ``σs = σc (2 − 2 cos ω_c)``.
    """
    if not (0 < cutoff_hz < fps / 2):
        raise InputError(f"cutoff must be in (0, fps/2 = {fps / 2:g}) Hz, got {cutoff_hz}")
    wc = 2.0 * np.pi * cutoff_hz / fps
    return np.asarray(closeness_sigma, dtype=np.float64) * (2.0 - 2.0 * np.cos(wc))


#: Where white noise of the power a dof shows above the cut-off would make up more than
#: this share of what it shows below, :func:`smoothness_target` keeps no target there.
#: On the fox's jitter artifact a Wiener gain (keeping the low band less the white
#: share) left partial targets that made the solver stall (jitter through a rotation's
#: tangent difference, or clipped at a joint's range, is not white); a clean gait's
#: dofs sit at a median of 0.02.
JITTER_SHARE = 0.1


def smoothness_target(
    model: mujoco.MjModel,
    qpos: ArrayLike,
    fps: float,
    cutoff_hz: float,
    *,
    order: int = 4,
    keep: ArrayLike | None = None,
    filtered: bool = False,
    trusted_out: NDArray[np.bool_] | None = None,
    keep_frames: int | None = None,
) -> Array:
    """(T, nv) the second differences of ``qpos`` (tangent, per frame²) where the motion
    may be trusted, 0 elsewhere: the target of :class:`Smoothness` that keeps a
    motion's own content, so that only what refine adds (its corrections and the
    tracks' noise) is smoothed.

    The input's own second differences, not a low pass of them: a low-passed target
    (a Butterworth at the cut-off, as up to this version) takes the content above the
    cut-off out of a landing foot, and with few tracks to hold it the foot followed:
    the bird's feet landed 20–35 mm off at every step at 6 Hz, and on the benchmark
    the unfiltered target lowers the MPJPE to the ground truth on 34 of its 40 rows
    (fox clean 1.79 → 1.55 mm, bird 1.95 → 1.73) and the speed case's iterations
    61 → 47.

    Jitter kept as a target would be reproduced. So the target is kept only where the
    input is smooth: over a one-second moving window per dof, white noise with the
    power seen above the cut-off (split by a Butterworth of ``order`` run forwards and
    backwards) would put ``κ`` times as much below it (``κ`` from the filter's
    response and the second difference's, 0.022 at 6 Hz and 30 frames/s); where that
    exceeds :data:`JITTER_SHARE` of the power seen below, the target is 0 over that
    window and the term smooths the dof as if it had no target.

    ``keep`` (T, nv) bool or None: where the motion may be trusted at all (the input
    agreeing with its tracks, :func:`retarget.refine.input_agrees`); the target is 0
    within ``keep_frames`` (a centred window; None: the jitter test's, one second) of
    where it is False. With tracks refine passes 3: a second difference reads its
    frame and the two beside it, and the tracks say where the input may be trusted
    again. (Widened over the second, the target was dropped around a dragged foot
    too: the benchmark's galloping horse then had its swing hoof smoothed, 13-40 mm
    off the ground truth in frames the artifact never touched.) Without tracks the
    mask is only where a joint is past its range, which a jittered input crosses in
    scattered frames: the second is kept there (at 3 frames the benchmark's horse
    ``jitter`` without tracks ended 55.0 mm from the ground truth, against 39.8).

    ``filtered``: the second differences low-passed at the cut-off (the same
    Butterworth) instead, for a motion that nothing else corroborates. Jitter too
    small for the jitter test is then not reproduced: without tracks, on the demo's
    CMU clip with 2 cm of jitter injected, the unfiltered target left 2.96 mm of
    jitter after refine (and 0.20 mm in the floor) and the low-passed one 2.43
    (none).

    Rows 0 and T−1 (no second difference there) are 0; a motion of fewer than 3
    frames gives all zeros.

    ``trusted_out`` (T, nv) bool, filled in place when given: where the target is kept
    (rows 0 and T−1 as their neighbours; all False for fewer than 3 frames).
    """
    from scipy.ndimage import maximum_filter1d, uniform_filter1d
    from scipy.signal import butter, sosfiltfilt, sosfreqz

    q = np.asarray(qpos, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != model.nq:
        raise InputError(f"qpos must be (T, {model.nq}), got shape {q.shape}")
    if not (0 < cutoff_hz < fps / 2):
        raise InputError(f"cutoff must be in (0, fps/2 = {fps / 2:g}) Hz, got {cutoff_hz}")
    out = np.zeros((q.shape[0], model.nv))
    if trusted_out is not None:
        trusted_out[:] = False
    if q.shape[0] < 3:
        return out
    tan = Tangent(model)
    d = tan.difference(q[:-1], q[1:])
    dd = d[1:] - d[:-1]
    sos = butter(order, cutoff_hz / (fps / 2), output="sos")
    # sosfiltfilt's default padding is longer than a short clip; pad with what there is.
    pad = min(3 * (2 * len(sos) + 1), dd.shape[0] - 1)
    low = sosfiltfilt(sos, dd, axis=0, padlen=pad) if pad > 0 else dd.copy()
    # White noise through the second difference (gain (2 − 2cos ω)²) and filtfilt
    # (gain |H|² forwards and backwards): its power below over above the cut-off.
    w, h = sosfreqz(sos, worN=4096)
    g = np.abs(h) ** 2
    d2 = (2.0 - 2.0 * np.cos(w)) ** 2
    kappa = float(np.sum(g**2 * d2) / np.sum((1.0 - g) ** 2 * d2))
    win = max(3, round(fps))
    p_low = uniform_filter1d(low**2, win, axis=0, mode="nearest")
    p_high = uniform_filter1d((dd - low) ** 2, win, axis=0, mode="nearest")
    jitter = kappa * p_high > JITTER_SHARE * p_low
    jitter = maximum_filter1d(jitter.astype(np.uint8), win, axis=0, mode="nearest") > 0
    if keep is not None:
        k = np.asarray(keep, dtype=bool)
        if k.shape != (q.shape[0], model.nv):
            raise InputError(f"keep must be ({q.shape[0]}, {model.nv}), got {k.shape}")
        kw = win if keep_frames is None else max(1, int(keep_frames))
        jitter |= maximum_filter1d((~k).astype(np.uint8), kw, axis=0, mode="nearest")[1:-1] > 0
    out[1:-1] = np.where(jitter, 0.0, low if filtered else dd)
    if trusted_out is not None:
        # Rows 0 and T−1 have no second difference: their neighbours' verdict.
        trusted_out[1:-1] = ~jitter
        trusted_out[0], trusted_out[-1] = ~jitter[0], ~jitter[-1]
    return out


class Smoothness(Term):
    """Second differences of the tangent coordinates, relative to a target:
    ``Σ_t |((q_{t+1} ⊖ q_t) − (q_t ⊖ q_{t-1}) − a_t) / σ|²``.

    With ``target`` None, ``a_t = 0``: every acceleration costs, and paired with a
    closeness term this low-passes the reference, its own motion included. A target
    (:func:`smoothness_target`: the reference's own second differences where it may be
    trusted) makes the term penalise only what departs from the reference's
    accelerations: corrections and track noise are smoothed, the motion is kept as it
    is; where the reference jitters or is not trusted the target is 0.

    The Gauss–Newton Hessian uses identity Jacobians for the rotation blocks (their
    inter-frame rotations are small), which keeps the temporal coupling diagonal per
    dof; the gradient uses the exact ``J_r⁻¹`` / ``J_l⁻¹``, so a step is a descent
    direction of the exact term.

    Parameters
    ----------
    model : mujoco.MjModel
    sigma : scalar or (nv,) per-dof scale of a second difference (m or rad per frame²)
    target : (T, nv) or None, the target second difference ``a_t`` at each frame (rows
        0 and T−1, which have none, are ignored); frames are those of the problem
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        sigma: ArrayLike,
        *,
        target: ArrayLike | None = None,
        name: str = "smoothness",
    ) -> None:
        self.model = model
        self.tan = Tangent(model)
        s = np.asarray(sigma, dtype=np.float64)
        self.sigma = np.full(model.nv, float(s)) if s.ndim == 0 else s
        if (
            self.sigma.shape != (model.nv,)
            or np.any(self.sigma <= 0)
            or not np.all(np.isfinite(self.sigma))
        ):
            raise InputError(f"smoothness sigma must be a positive scalar or ({model.nv},)")
        self.target: Array | None = None
        if target is not None:
            a = np.asarray(target, dtype=np.float64)
            if a.ndim != 2 or a.shape[1] != model.nv or not np.all(np.isfinite(a)):
                raise InputError(
                    f"smoothness target must be a finite (T, {model.nv}) array, got shape {a.shape}"
                )
            self.target = a
        self.name = name

    def slice(self, start: int, stop: int) -> Smoothness:
        a = None if self.target is None else self.target[start:stop]
        return Smoothness(self.model, self.sigma, target=a, name=self.name)

    def relaxed(self) -> Smoothness:
        """Without its target (every acceleration costs)."""
        if self.target is None:
            return self
        return Smoothness(self.model, self.sigma, name=self.name)

    def _diffs(self, q: Array) -> tuple[Array, Array]:
        d = self.tan.difference(q[:-1], q[1:])  # (T-1, nv), d_t at frame t
        dd = d[1:] - d[:-1]  # second difference at t = 1..T-2
        if self.target is not None:
            if self.target.shape[0] != q.shape[0]:
                raise InputError(
                    f"smoothness target has {self.target.shape[0]} frames, the motion {q.shape[0]}"
                )
            dd = dd - self.target[1:-1]
        return d, dd / self.sigma  # s_t for t = 1..T-2

    def value(self, fr: Frames) -> float:
        if fr.num_frames < 3:
            return 0.0
        _, s = self._diffs(fr.qpos)
        return float(np.sum(s * s))

    def linearize(self, fr: Frames, ne: NormalEquations) -> float:
        T = fr.num_frames
        if T < 3:
            return 0.0
        d, s = self._diffs(fr.qpos)
        w = 1.0 / self.sigma**2
        idx = np.arange(self.model.nv)
        # Hessian of D² (coefficients 1, −2, 1 at t−1, t, t+1 for residual t).
        for off, c in ((-1, 1.0), (0, -2.0), (1, 1.0)):
            ne.A[1 + off : T - 1 + off, idx, idx] += c * c * w
        ne.b1[1 : T - 1] += -2.0 * w  # H[t, t−1] from residual t (t, t−1 entries)
        ne.b1[2:T] += -2.0 * w  # H[t+1, t] from residual t
        ne.b2[2:T] += w  # H[t+1, t−1]
        # Exact gradient: s_t = d_t − d_{t−1}, d_t ≈ d_t + Jr(d_t) δ_{t+1} − Jl(d_t) δ_t.
        ws = s / self.sigma  # = w * (d_t − d_{t−1}) (T-2, nv)
        L = self.tan.layout
        if len(L.rotvec_v):
            Jr = self.tan.rot_blocks(d, "r")
            Jl = self.tan.rot_blocks(d, "l")
        else:
            Jr = Jl = np.zeros((len(d), 0, 3, 3))
        # residual t (1..T-2) involves d_t (frames t, t+1) with +1, d_{t-1} (t-1, t) with −1
        dt_r = (Jr[1:], Jl[1:])  # blocks of d_t
        dm_r = (Jr[:-1], Jl[:-1])  # blocks of d_{t−1}
        ne.g[2:T] += self.tan.apply_blocks(dt_r[0], ws, transpose=True)
        ne.g[1 : T - 1] -= self.tan.apply_blocks(dt_r[1], ws, transpose=True)
        ne.g[1 : T - 1] -= self.tan.apply_blocks(dm_r[0], ws, transpose=True)
        ne.g[0 : T - 2] += self.tan.apply_blocks(dm_r[1], ws, transpose=True)
        return float(np.sum(s * s))


# =========================================================================== levers


def dof_levers(
    model: mujoco.MjModel, qpos: ArrayLike | None = None, *, minimum: float = 0.0
) -> Array:
    """(nv,) how far each dof moves the body per unit: 1 for translations (m/m); for a
    rotation, the largest distance from the joint's body origin to any point of its
    subtree (body origins and geom extents) at ``qpos`` (default ``qpos0``), at least
    ``minimum`` (m/rad)."""
    d = mujoco.MjData(model)
    d.qpos[:] = model.qpos0 if qpos is None else np.asarray(qpos, dtype=np.float64)
    mujoco.mj_kinematics(model, d)
    nb = model.nbody
    reach = np.zeros(nb)
    pts: list[list[tuple[Array, float]]] = [[] for _ in range(nb)]
    for b in range(1, nb):
        pts[b].append((d.xpos[b].copy(), 0.0))
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        if b == 0 or model.geom_type[g] in (
            mujoco.mjtGeom.mjGEOM_PLANE,
            mujoco.mjtGeom.mjGEOM_HFIELD,
        ):
            continue
        pts[b].append((d.geom_xpos[g].copy(), float(model.geom_rbound[g])))
    # Every point also belongs to all ancestors' subtrees.
    sub = [list(p) for p in pts]
    for b in range(nb - 1, 0, -1):
        sub[int(model.body_parentid[b])].extend(sub[b])
    for b in range(1, nb):
        o = d.xpos[b]
        reach[b] = max((float(np.linalg.norm(x - o)) + r for x, r in sub[b]), default=0.0)
    lev = np.ones(model.nv)
    for j in range(model.njnt):
        t = model.jnt_type[j]
        a = int(model.jnt_dofadr[j])
        b = int(model.jnt_bodyid[j])
        if t == mujoco.mjtJoint.mjJNT_FREE:
            lev[a + 3 : a + 6] = max(reach[b], minimum)
        elif t == mujoco.mjtJoint.mjJNT_BALL:
            lev[a : a + 3] = max(reach[b], minimum)
        elif t == mujoco.mjtJoint.mjJNT_HINGE:
            lev[a] = max(reach[b], minimum)
    return lev
