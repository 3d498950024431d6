"""3D point tracks and the skinning prior that ties each track to the skeleton's joints.

This is what a trajectory-conditioned animation model such as ACT consumes: ``K``
surface points tracked over ``T`` frames (:class:`Tracks`), and for each point its
top-``Ks`` skinning joints and weights (:class:`SkinPrior`). ACT routes a track to the
joints that skin it ("hard routing"); :meth:`SkinPrior.routing_matrix` is that routing
as a dense ``(K, J)`` matrix.

Frames: positions are world coordinates, Z-up, metres. A prior's optional *anchors* are
the track point expressed in each of its joints' local frames at the rest pose, so that
linear-blend skinning predicts the point along any motion::

    x_k(t) = sum_s w_ks (R_{j_ks}(t) @ a_ks + p_{j_ks}(t))

with ``R, p`` the joint world rotations and positions of :meth:`Motion.fk`.

Missing data. A tracker cannot see every point in every frame. Visibility is a weight
in ``[0, 1]`` per track and frame (0: not observed), and ``valid`` marks whole tracks a
method may use. Positions must be finite wherever the track is valid and its visibility
is positive; elsewhere they may be NaN (what many trackers write for occluded points),
so consumers weight by :meth:`Tracks.weights` and never use a position whose weight is
zero (:meth:`Tracks.filled` gives a NaN-free copy).
"""

from __future__ import annotations

import builtins
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.errors import InputError

if TYPE_CHECKING:
    from act_phys.motion import Motion
    from act_phys.skeleton import Skeleton

__all__ = ["WEIGHT_SUM_TOL", "SkinPrior", "Tracks", "normalize_weights"]

#: Tolerance on the sum of a prior's weights per track.
WEIGHT_SUM_TOL = 1e-6


def _frozen(a: NDArray) -> NDArray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


def _index_array(index: ArrayLike | builtins.slice, n: int, what: str) -> NDArray[np.int64]:
    """Integer indices from a slice, an index array or a boolean mask of length ``n``."""
    if isinstance(index, builtins.slice):
        return np.arange(n)[index]
    idx = np.asarray(index)
    if idx.dtype == bool:
        if idx.shape != (n,):
            raise InputError(f"{what} mask must have shape ({n},), got {idx.shape}")
        return np.flatnonzero(idx)
    if not np.issubdtype(idx.dtype, np.integer) or idx.ndim != 1:
        raise InputError(f"{what} index must be a 1-D integer array, a mask or a slice")
    if idx.size and (idx.min() < -n or idx.max() >= n):
        raise InputError(f"{what} index out of range 0..{n - 1}")
    return idx.astype(np.int64) % max(n, 1)


# ---------------------------------------------------------------------------- Tracks


@dataclass(frozen=True, eq=False)
class Tracks:
    """``K`` 3D point tracks over ``T`` frames.

    Parameters
    ----------
    positions : (T, K, 3) float
        World positions, m, Z-up. Finite wherever ``valid[k]`` and ``visibility[t, k] >
        0``; NaN allowed elsewhere.
    visibility : (T, K) float, optional
        Observation weight in ``[0, 1]`` (1 when omitted). 0 means not observed.
    valid : (K,) bool, optional
        Tracks a method may use (all when omitted).
    fps : float
        Frames per second, > 0 (default 30, the rate of the bundled clips).
    names : sequence of K str, optional
        Track labels (a tracker's point ids).
    """

    positions: NDArray[np.float64]
    # None (the default) means all visible / all valid; always an array once built.
    visibility: NDArray[np.float64] = None  # type: ignore[assignment]
    valid: NDArray[np.bool_] = None  # type: ignore[assignment]
    fps: float = 30.0
    names: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=np.float64)
        if pos.ndim != 3 or pos.shape[2] != 3:
            raise InputError(f"track positions must have shape (T, K, 3), got {pos.shape}")
        T, K = pos.shape[:2]
        if self.visibility is None:
            vis = np.ones((T, K))
        else:
            vis = np.asarray(self.visibility, dtype=np.float64)
            if vis.shape != (T, K):
                raise InputError(f"visibility must have shape ({T}, {K}), got {vis.shape}")
            if not np.all(np.isfinite(vis)):
                t, k = np.argwhere(~np.isfinite(vis))[0]
                raise InputError(f"visibility of track {k} at frame {t} is not finite")
            bad = (vis < 0) | (vis > 1)
            if np.any(bad):
                t, k = np.argwhere(bad)[0]
                raise InputError(
                    f"visibility of track {k} at frame {t} is {vis[t, k]}; expected [0, 1]"
                )
        if self.valid is None:
            valid = np.ones(K, dtype=bool)
        else:
            valid = np.asarray(self.valid)
            if valid.shape != (K,):
                raise InputError(f"valid must have shape ({K},), got {valid.shape}")
            if valid.dtype != bool:
                if not np.all(np.isin(valid, (0, 1))):
                    raise InputError("valid must be a boolean mask")
                valid = valid.astype(bool)
        try:
            fps = float(self.fps)
        except (TypeError, ValueError):
            raise InputError(f"fps must be a number, got {self.fps!r}") from None
        if not np.isfinite(fps) or fps <= 0:
            raise InputError(f"fps must be positive and finite, got {self.fps}")
        used = (vis > 0) & valid[None, :]
        bad = used & ~np.all(np.isfinite(pos), axis=2)
        if np.any(bad):
            t, k = np.argwhere(bad)[0]
            raise InputError(
                f"track {k} at frame {t} is visible ({vis[t, k]:g}) and valid but its "
                "position is not finite; set its visibility to 0 or mark the track invalid"
            )
        names = self.names
        if names is not None:
            names = tuple(str(n) for n in names)
            if len(names) != K:
                raise InputError(f"names must have {K} entries, got {len(names)}")
        object.__setattr__(self, "positions", _frozen(pos))
        object.__setattr__(self, "visibility", _frozen(vis))
        object.__setattr__(self, "valid", _frozen(valid))
        object.__setattr__(self, "fps", fps)
        object.__setattr__(self, "names", names)

    # ------------------------------------------------------------------ size

    @property
    def num_frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def num_tracks(self) -> int:
        return int(self.positions.shape[1])

    def __len__(self) -> int:
        return self.num_frames

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return max(self.num_frames - 1, 0) / self.fps

    @property
    def times(self) -> NDArray[np.float64]:
        """(T,) time of each frame, s."""
        return np.arange(self.num_frames) / self.fps

    # ------------------------------------------------------------------ views

    def weights(self) -> NDArray[np.float64]:
        """(T, K) observation weight: visibility, zero for invalid tracks."""
        return self.visibility * self.valid[None, :]

    def observed(self) -> NDArray[np.bool_]:
        """(T, K) True where a position is observed (weight > 0)."""
        return self.weights() > 0

    def filled(self, value: float = 0.0) -> NDArray[np.float64]:
        """(T, K, 3) positions with every unobserved or non-finite entry set to ``value``."""
        out = np.array(self.positions)
        out[~self.observed() | ~np.isfinite(out).all(axis=2)] = value
        return out

    def mean_visibility(self) -> float:
        """Mean visibility over valid tracks and all frames (0 when nothing is valid)."""
        if not self.valid.any() or self.num_frames == 0:
            return 0.0
        return float(self.visibility[:, self.valid].mean())

    # ------------------------------------------------------------------ editing

    def replace(self, **changes: object) -> Tracks:
        """A copy with fields replaced (validated again)."""
        return replace(self, **changes)  # type: ignore[arg-type]

    def slice(self, start: int | None = None, stop: int | None = None, step: int = 1) -> Tracks:
        """Frames ``start:stop:step``; a step divides the fps (as :meth:`Motion.slice`)."""
        if step < 1:
            raise InputError(f"slice step must be >= 1, got {step}")
        s = builtins.slice(start, stop, step)
        return Tracks(
            self.positions[s], self.visibility[s], self.valid, self.fps / step, self.names
        )

    def __getitem__(self, item: builtins.slice) -> Tracks:
        if not isinstance(item, slice):
            raise TypeError("Tracks supports frame slicing only, e.g. tracks[10:20]")
        return self.slice(item.start, item.stop, item.step or 1)

    def select(self, index: ArrayLike | builtins.slice) -> Tracks:
        """The tracks ``index`` (integer array, boolean mask of length K, or slice)."""
        idx = _index_array(index, self.num_tracks, "track")
        return Tracks(
            self.positions[:, idx],
            self.visibility[:, idx],
            self.valid[idx],
            self.fps,
            None if self.names is None else tuple(self.names[i] for i in idx),
        )

    def __repr__(self) -> str:
        return (
            f"Tracks({self.num_tracks} tracks, {self.num_frames} frames at {self.fps:g} fps, "
            f"{int(self.valid.sum())} valid, mean visibility {self.mean_visibility():.2f})"
        )


# ---------------------------------------------------------------------------- SkinPrior


def normalize_weights(joints: ArrayLike, weights: ArrayLike) -> NDArray[np.float64]:
    """(K, Ks) weights with padded slots zeroed, negatives clipped and rows summing to 1.

    Raises :class:`InputError` naming the first track whose weights sum to zero.
    """
    j = np.asarray(joints)
    w = np.array(weights, dtype=np.float64)
    if w.shape != j.shape or w.ndim != 2:
        raise InputError(f"joints {j.shape} and weights {w.shape} must both be (K, Ks)")
    w[(j < 0) | ~np.isfinite(w)] = 0.0
    w = np.maximum(w, 0.0)
    s = w.sum(axis=1)
    if np.any(s <= 0):
        k = int(np.argmax(s <= 0))
        raise InputError(f"track {k} has no positive skinning weight to normalise")
    return w / s[:, None]


@dataclass(frozen=True, eq=False)
class SkinPrior:
    """Top-``Ks`` skinning joints and weights per track, and optional rest anchors.

    Parameters
    ----------
    joints : (K, Ks) int
        Joint indices into a skeleton of ``num_joints`` joints, ``-1`` for padding.
        Each track has at least one joint; a joint appears at most once per track.
    weights : (K, Ks) float
        Non-negative; 0 at padded slots; each row sums to 1 (tolerance
        :data:`WEIGHT_SUM_TOL`; :meth:`normalized` renormalises raw weights).
    num_joints : int
        J, the number of joints of the skeleton the indices refer to.
    anchors : (K, Ks, 3) float, optional
        The track point expressed in joint ``joints[k, s]``'s local frame at the rest
        pose, m (entries at padded slots are ignored). With anchors the prior predicts
        track positions along a motion (:meth:`predict`).
    """

    joints: NDArray[np.int64]
    weights: NDArray[np.float64]
    num_joints: int
    anchors: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        j = np.asarray(self.joints)
        if j.ndim != 2:
            raise InputError(f"prior joints must have shape (K, Ks), got {j.shape}")
        if j.size and not np.issubdtype(j.dtype, np.integer):
            if not np.all(np.equal(np.mod(j, 1), 0)):
                raise InputError("prior joint indices must be integers")
        j = j.astype(np.int64)
        K, Ks = j.shape
        try:
            J = int(self.num_joints)
        except (TypeError, ValueError):
            raise InputError(f"num_joints must be an integer, got {self.num_joints!r}") from None
        if J < 1:
            raise InputError(f"num_joints must be >= 1, got {J}")
        bad = (j < -1) | (j >= J)
        if np.any(bad):
            k, s = np.argwhere(bad)[0]
            raise InputError(f"track {k} routes to joint index {j[k, s]}; expected -1..{J - 1}")
        pad = j < 0
        if K and Ks and np.any(pad.all(axis=1)):
            raise InputError(f"track {int(np.argmax(pad.all(axis=1)))} has no joint")
        if Ks == 0 and K:
            raise InputError("a prior needs at least one joint slot per track")
        srt = np.sort(np.where(pad, -1 - np.arange(Ks)[None, :], j), axis=1)
        dup = (srt[:, 1:] == srt[:, :-1]).any(axis=1) if Ks > 1 else np.zeros(K, bool)
        if np.any(dup):
            k = int(np.argmax(dup))
            raise InputError(f"track {k} lists a joint twice: {j[k].tolist()}")
        w = np.asarray(self.weights, dtype=np.float64)
        if w.shape != (K, Ks):
            raise InputError(f"prior weights must have shape ({K}, {Ks}), got {w.shape}")
        if not np.all(np.isfinite(w)):
            raise InputError(
                f"prior weights of track {np.argwhere(~np.isfinite(w))[0, 0]} are not finite"
            )
        if np.any(w < 0):
            raise InputError(f"prior weights of track {np.argwhere(w < 0)[0, 0]} are negative")
        if np.any(w[pad] != 0):
            k = int(np.argwhere(pad & (w != 0))[0, 0])
            raise InputError(f"track {k} has a non-zero weight on a padded (-1) slot")
        sums = w.sum(axis=1)
        off = np.abs(sums - 1.0) > WEIGHT_SUM_TOL
        if np.any(off):
            k = int(np.argmax(off))
            raise InputError(
                f"prior weights of track {k} sum to {sums[k]:.9g}; expected 1 "
                f"(± {WEIGHT_SUM_TOL:g}); use SkinPrior.normalized to renormalise"
            )
        a = self.anchors
        if a is not None:
            a = np.asarray(a, dtype=np.float64)
            if a.shape != (K, Ks, 3):
                raise InputError(f"anchors must have shape ({K}, {Ks}, 3), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise InputError(
                    f"anchors of track {np.argwhere(~np.isfinite(a))[0, 0]} are not finite"
                )
            a = _frozen(a)
        object.__setattr__(self, "joints", _frozen(j))
        object.__setattr__(self, "weights", _frozen(w))
        object.__setattr__(self, "num_joints", J)
        object.__setattr__(self, "anchors", a)

    # ------------------------------------------------------------------ constructors

    @classmethod
    def normalized(
        cls,
        joints: ArrayLike,
        weights: ArrayLike,
        num_joints: int,
        anchors: ArrayLike | None = None,
    ) -> SkinPrior:
        """A prior from raw weights: padded slots zeroed, rows renormalised to sum 1."""
        return cls(
            np.asarray(joints),
            normalize_weights(joints, weights),
            num_joints,
            None if anchors is None else np.asarray(anchors, dtype=np.float64),
        )

    @classmethod
    def top_k(cls, weights: ArrayLike, k: int = 4) -> SkinPrior:
        """The ``k`` largest of dense per-joint weights (K, J), renormalised.

        Slots beyond a track's non-zero weights are padded with -1. Ties keep the lower
        joint index. Raises :class:`InputError` for a track with no positive weight.
        """
        W = np.asarray(weights, dtype=np.float64)
        if W.ndim != 2:
            raise InputError(f"dense weights must have shape (K, J), got {W.shape}")
        if k < 1:
            raise InputError(f"k must be >= 1, got {k}")
        J = W.shape[1]
        if not np.all(np.isfinite(W)) or np.any(W < 0):
            raise InputError("dense weights must be finite and non-negative")
        ks = min(k, J)
        # Stable sort on -W keeps the lower joint index first among equal weights.
        order = np.argsort(-W, axis=1, kind="stable")[:, :ks]
        wk = np.take_along_axis(W, order, axis=1)
        joints = np.where(wk > 0, order, -1)
        if k > ks:
            joints = np.pad(joints, ((0, 0), (0, k - ks)), constant_values=-1)
            wk = np.pad(wk, ((0, 0), (0, k - ks)))
        return cls(joints, normalize_weights(joints, wk), J)

    # ------------------------------------------------------------------ size and views

    @property
    def num_tracks(self) -> int:
        return int(self.joints.shape[0])

    @property
    def max_influences(self) -> int:
        """Ks, the number of joint slots per track."""
        return int(self.joints.shape[1])

    def routing_matrix(self) -> NDArray[np.float64]:
        """(K, J) ACT's hard routing: row k holds track k's weights at its joints."""
        A = np.zeros((self.num_tracks, self.num_joints))
        rows = np.broadcast_to(np.arange(self.num_tracks)[:, None], self.joints.shape)
        m = self.joints >= 0
        np.add.at(A, (rows[m], self.joints[m]), self.weights[m])
        return A

    def dominant_joint(self) -> NDArray[np.int64]:
        """(K,) each track's joint of largest weight."""
        s = np.argmax(self.weights, axis=1)
        return self.joints[np.arange(self.num_tracks), s]

    def select(self, index: ArrayLike | builtins.slice) -> SkinPrior:
        """The rows ``index`` (integer array, boolean mask of length K, or slice)."""
        idx = _index_array(index, self.num_tracks, "track")
        return SkinPrior(
            self.joints[idx],
            self.weights[idx],
            self.num_joints,
            None if self.anchors is None else self.anchors[idx],
        )

    def replace(self, **changes: object) -> SkinPrior:
        """A copy with fields replaced (validated again)."""
        return replace(self, **changes)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ skeleton

    def validate_for(self, skeleton: Skeleton) -> None:
        """Raise :class:`InputError` unless this prior indexes ``skeleton``'s joints."""
        J = skeleton.num_joints
        bad = self.joints >= J
        if np.any(bad):
            k, s = np.argwhere(bad)[0]
            raise InputError(
                f"track {k} routes to joint index {self.joints[k, s]}, which does not exist: "
                f"the skeleton has {J} joints (0..{J - 1})"
            )
        if self.num_joints != J:
            raise InputError(
                f"the skin prior was built for {self.num_joints} joints; the skeleton has {J}"
            )

    def _gather(
        self, R: NDArray[np.float64], p: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(T, K, Ks, 3, 3) rotations and (T, K, Ks, 3) positions of each slot's joint."""
        idx = np.where(self.joints < 0, 0, self.joints)
        return R[:, idx], p[:, idx]

    def predict(self, motion: Motion) -> NDArray[np.float64]:
        """(T, K, 3) track positions by linear-blend skinning of the anchors, m, world.

        ``x_k(t) = sum_s w_ks (R_j(t) a_ks + p_j(t))`` with ``j = joints[k, s]``.
        """
        if self.anchors is None:
            raise InputError(
                "this skin prior has no anchors; fit them with estimate_anchors(motion, tracks)"
            )
        self.validate_for(motion.skeleton)
        R, p = motion.fk()
        Rs, ps = self._gather(R, p)
        moved = np.einsum("tksab,ksb->tksa", Rs, self.anchors) + ps
        return np.einsum("ks,tksa->tka", self.weights, moved)

    def estimate_anchors(
        self, motion: Motion, tracks: Tracks, *, rcond: float = 1e-10, chunk: int = 256
    ) -> SkinPrior:
        """This prior with anchors fitted to ``tracks`` along ``motion`` by least squares.

        Per track k the anchors ``a_k = (a_k1..a_kKs)`` minimise the visibility-weighted
        error ``sum_t v_tk |sum_s w_ks (R_j(t) a_ks + p_j(t)) - x_k(t)|^2`` jointly over
        all of the track's joints. With one joint this is closed form: the weighted mean
        of the track point expressed in that joint's frame. With several joints the
        problem is rank-deficient in directions the motion never excites (joints that
        never move relative to each other; a shift along a fixed hinge axis). There the
        solution is taken closest to each joint's own frame-averaged local point (the
        minimum-norm correction; singular values of the normal matrix below ``rcond``
        times the largest are dropped), so the fit stays exact in every direction the
        motion excites and sensible in the others.

        Tracks that are never observed (or invalid) keep their current anchors, or
        zeros when the prior has none.

        Parameters
        ----------
        motion : Motion with ``T`` frames on the prior's skeleton.
        tracks : Tracks with ``T`` frames and ``K`` tracks.
        rcond : relative cut-off on the normal matrix's singular values.
        chunk : frames processed at once (bounds memory at ``chunk * K * Ks`` matrices).
        """
        self.validate_for(motion.skeleton)
        T, K, Ks = motion.num_frames, self.num_tracks, self.max_influences
        if tracks.num_tracks != K:
            raise InputError(f"the prior has {K} tracks, the tracks {tracks.num_tracks}")
        if tracks.num_frames != T:
            raise InputError(f"the motion has {T} frames, the tracks {tracks.num_frames}")
        v = tracks.weights()
        x = tracks.filled(0.0)
        v = np.where(np.isfinite(tracks.positions).all(axis=2), v, 0.0)
        R, p = motion.fk()
        w = self.weights
        # Pass 1: each joint's frame-weighted local point, and the normal equations.
        vsum = v.sum(axis=0)  # (K,)
        local_sum = np.zeros((K, Ks, 3))
        N = np.zeros((K, Ks, 3, Ks, 3))
        for t0 in range(0, T, chunk):
            sl = slice(t0, t0 + chunk)
            Rs, ps = self._gather(R[sl], p[sl])
            vt = v[sl]
            local = np.einsum("tksba,tksb->tksa", Rs, x[sl][:, :, None, :] - ps)
            local_sum += np.einsum("tk,tksa->ksa", vt, local)
            # N[s, s'] = w_s w_s' sum_t v_t R_s^T R_s'
            N += np.einsum("tk,tksba,tkubc->ksauc", vt, Rs, Rs)
        N *= w[:, :, None, None, None] * w[:, None, None, :, None]
        seen = vsum > 0
        a_avg = np.zeros((K, Ks, 3))
        a_avg[seen] = local_sum[seen] / vsum[seen, None, None]
        a_avg[self.joints < 0] = 0.0
        # Pass 2: the residual of the averaged anchors, projected on the unknowns.
        r = np.zeros((K, Ks, 3))
        for t0 in range(0, T, chunk):
            sl = slice(t0, t0 + chunk)
            Rs, ps = self._gather(R[sl], p[sl])
            pred = np.einsum("ks,tksa->tka", w, np.einsum("tksab,ksb->tksa", Rs, a_avg) + ps)
            e = v[sl][:, :, None] * (x[sl] - pred)
            r += np.einsum("ks,tksba,tkb->ksa", w, Rs, e)
        Nm = N.reshape(K, 3 * Ks, 3 * Ks)
        delta = np.zeros((K, 3 * Ks))
        if np.any(seen):
            pinv = np.linalg.pinv(Nm[seen], rcond=rcond, hermitian=True)
            delta[seen] = np.einsum("kab,kb->ka", pinv, r.reshape(K, 3 * Ks)[seen])
        anchors = a_avg + delta.reshape(K, Ks, 3)
        anchors[self.joints < 0] = 0.0
        if not np.all(seen):
            keep = self.anchors if self.anchors is not None else np.zeros((K, Ks, 3))
            anchors[~seen] = keep[~seen]
        return SkinPrior(self.joints, self.weights, self.num_joints, anchors)

    def __repr__(self) -> str:
        return (
            f"SkinPrior({self.num_tracks} tracks, {self.max_influences} joints each of "
            f"{self.num_joints}, anchors={'yes' if self.anchors is not None else 'no'})"
        )
