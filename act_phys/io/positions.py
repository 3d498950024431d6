"""Joint positions → :class:`Motion`: fit local rotations to a (T, J, 3) position array.

This is how positions-only generators (and AnyTop/ACT's position channels) get into
act-phys. The fit walks the tree root first; for every joint it chooses the world
rotation that points the joint's rest bones at the observed children:

* **Two or more children** (pelvis, chest, a spider's body): the rotation is fully
  determined by the child directions — the best rotation aligning the rest child
  directions to the observed ones (Wahba's problem, solved by Kabsch's SVD, each child
  weighted by its bone length). Children whose rest directions are collinear (within
  :data:`COLLINEAR_SIN`) leave the twist about that line undetermined and are treated
  like a single child (the longest one).
* **One child**: only the bone direction is observed. The rotation is the *minimal
  swing* that takes the bone from a reference orientation to the observed direction.
  With ``twist="rest"`` (default) the reference is the parent's fitted frame times the
  joint's rest local rotation, so the local rotation is a pure swing from rest (zero
  twist about the bone) — vectorised over frames. With ``twist="carry"`` the reference
  is the parent's frame times the joint's local rotation *of the previous frame*, so
  the twist is carried smoothly from frame to frame (sequential over frames; use it
  when bones swing close to 180° from rest, where the rest-referenced swing flips).
* **No child** (leaves): the rotation is not observable; the joint keeps its rest
  local rotation.

Bone directions are taken from the joint's *fitted* position (its parent's forward
kinematics) to the observed child, so errors do not accumulate down a chain: each
joint's fit error stays at the level of the data's noise.

Bone lengths: from ``offsets`` / ``skeleton`` when given; otherwise each bone's median
length over all frames. The rest pose is then **frame 0's pose** with those lengths
(offsets = median length × frame 0's bone direction, identity rest rotations, root
offset = frame 0's root position), not a T-pose: frame 0 therefore fits with nearly
identity local rotations. A bone of zero length in frame 0 takes its direction from
the first frame where it has one.

Units and axes: input positions are multiplied by ``scale`` (metres per unit) and, for
``up="Y"``, rotated into act-phys's Z-up world by :data:`act_phys.units.Y_UP_TO_Z_UP`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.errors import InputError, SkeletonError
from act_phys.motion import Motion
from act_phys.rotations import matrix_to_quat, quat_to_matrix
from act_phys.skeleton import Skeleton, SourceInfo
from act_phys.units import Y_UP_TO_Z_UP, unit_name

__all__ = ["COLLINEAR_SIN", "PositionFit", "fit_positions", "fit_rotations"]

Array = NDArray[np.float64]

#: Rest child directions whose pairwise sine stays below this are "collinear": they do
#: not determine the twist about their common line.
COLLINEAR_SIN = 0.05

# Offsets (and observed bone vectors) shorter than this carry no direction.
_TINY = 1e-12


@dataclass(frozen=True, eq=False)
class PositionFit:
    """Result of :func:`fit_positions`.

    Attributes
    ----------
    motion : Motion
        The fitted motion (Z-up, metres).
    errors : (T, J) float
        Distance between the fitted FK position and the target of each joint, m.
    mean_error, max_error : float
        Mean and maximum of ``errors``, m.
    bone_lengths : (J,) float
        Length of each joint's rest offset used by the fit, m (root: 0).
    """

    motion: Motion
    errors: Array
    mean_error: float
    max_error: float
    bone_lengths: Array


# ---------------------------------------------------------------------- geometry helpers


def _unit(v: Array) -> tuple[Array, Array]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > _TINY, n, 1.0), n[..., 0]


def _swing(u: Array, v: Array) -> Array:
    """(..., 3, 3) minimal rotations taking directions ``u`` to ``v`` (any lengths).

    Opposite directions rotate by π about an axis perpendicular to ``u`` (the world axis
    least aligned with ``u`` crossed with it); a zero vector gives the identity.
    """
    u, nu = _unit(u)
    v, nv = _unit(v)
    c = np.sum(u * v, axis=-1)
    axis = np.cross(u, v)
    # Quaternion (1 + c, u × v) normalised is the half-way rotation; near c = -1 it
    # vanishes, so use an explicit perpendicular axis there.
    w = 1.0 + c
    anti = w < 1e-10
    if np.any(anti):
        ua = u[anti]
        pick = np.argmin(np.abs(ua), axis=-1)
        e = np.zeros_like(ua)
        e[np.arange(len(ua)), pick] = 1.0
        perp, _ = _unit(np.cross(ua, e))
        axis = axis.copy()
        w = w.copy()
        axis[anti] = perp
        w[anti] = 0.0
    q = np.concatenate((w[..., None], axis), axis=-1)
    degenerate = (nu <= _TINY) | (nv <= _TINY)
    if np.any(degenerate):
        q = q.copy()
        q[degenerate] = (1.0, 0.0, 0.0, 0.0)
    return quat_to_matrix(q)


def _kabsch(a: Array, b: Array, w: Array) -> Array:
    """(T, 3, 3) rotations R minimising Σ_c w_c |R a_c − b_c|².

    a : (C, 3) reference directions, b : (T, C, 3) targets, w : (T, C) weights.
    """
    M = np.einsum("tc,tci,cj->tij", w, b, a)
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    d = np.where(d == 0, 1.0, d)
    D = np.zeros((len(M), 3, 3))
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = d
    return U @ D @ Vt


def _collinear(dirs: Array) -> bool:
    for i in range(len(dirs)):
        for k in range(i + 1, len(dirs)):
            if np.linalg.norm(np.cross(dirs[i], dirs[k])) >= COLLINEAR_SIN:
                return False
    return True


# ---------------------------------------------------------------------- the fit


def fit_rotations(
    positions: ArrayLike,
    skeleton: Skeleton,
    *,
    twist: str = "rest",
    translations: bool = False,
) -> tuple[Array, Array, Array | None]:
    """Root positions (T, 3), local rotations (T, J, 4, wxyz) and, with
    ``translations``, per-frame local translations (T, J, 3) fitting ``positions``.

    ``positions`` (T, J, 3) are world positions in metres, Z-up, in ``skeleton``'s
    joint order. See the module docstring for the method. With ``translations`` every
    joint also gets the local translation that puts it exactly on its target (bones
    may then stretch, as glTF translation channels do); the rotations are the same fit.
    This is the core of :func:`fit_positions`, for callers that hold a :class:`Skeleton`.
    """
    if twist not in ("rest", "carry"):
        raise InputError(f"twist must be 'rest' or 'carry', got {twist!r}")
    pos = np.asarray(positions, dtype=np.float64)
    J = skeleton.num_joints
    if pos.ndim != 3 or pos.shape[1:] != (J, 3):
        raise InputError(f"positions must have shape (T, {J}, 3), got {pos.shape}")
    T = pos.shape[0]
    parents = skeleton.parents
    offs = skeleton.offsets
    lens = np.linalg.norm(offs, axis=1)
    R_rest = quat_to_matrix(skeleton.rest_local_rotations)
    G = np.empty((T, J, 3, 3))
    P = np.empty((T, J, 3))
    P[:, 0] = pos[:, 0]
    for j in range(J):
        p = int(parents[j])
        ref = np.broadcast_to(R_rest[0], (T, 3, 3)) if p < 0 else G[:, p] @ R_rest[j]
        kids = [c for c in skeleton.children[j] if lens[c] > _TINY]
        if kids:
            d = pos[:, kids] - P[:, j, None]
            a, _ = _unit(offs[kids])
            if len(kids) >= 2 and not _collinear(a):
                b, nb = _unit(d)
                w = np.where(nb > _TINY, lens[kids][None, :], 0.0)
                G[:, j] = _kabsch(a, b, w)
                # A frame where fewer than two children carry a direction cannot fix
                # the rotation: keep the reference there.
                bad = np.count_nonzero(w, axis=1) < 2
                if np.any(bad):
                    G[bad, j] = ref[bad]
            else:
                k = int(np.argmax(lens[kids]))
                o, dk = offs[kids[k]], d[:, k]
                if twist == "rest":
                    G[:, j] = _swing(ref @ o, dk) @ ref
                else:
                    G[:, j] = _carry(G[:, p] if p >= 0 else None, R_rest[j], o, dk)
        else:
            G[:, j] = ref
        for c in skeleton.children[j]:
            if translations:
                P[:, c] = pos[:, c]
            else:
                P[:, c] = P[:, j] + G[:, j] @ offs[c]
    L = np.empty_like(G)
    L[:, 0] = G[:, 0]
    L[:, 1:] = np.swapaxes(G[:, parents[1:]], -1, -2) @ G[:, 1:]
    trans = None
    if translations:
        trans = np.zeros((T, J, 3))
        trans[:, 0] = pos[:, 0]
        d = pos[:, 1:] - pos[:, parents[1:]]
        trans[:, 1:] = np.einsum("tjba,tjb->tja", G[:, parents[1:]], d)
    return P[:, 0].copy(), matrix_to_quat(L), trans


def _carry(G_parent: Array | None, R_rest: Array, o: Array, d: Array) -> Array:
    """Single-bone fit whose twist is carried from frame to frame.

    In the parent's frame the bone's direction moves from e(t−1) to e(t); the local
    rotation is the previous one followed by the minimal swing between the two, so
    ``L(t) = S(e(t−1) → e(t)) L(t−1)`` with ``L(−1)`` the rest local rotation. The swings
    are computed for all frames at once; only their running product is sequential.
    Returns world rotations (T, 3, 3).
    """
    T = len(d)
    Gp = np.broadcast_to(np.eye(3), (T, 3, 3)) if G_parent is None else G_parent
    e, n = _unit(np.einsum("tba,tb->ta", Gp, d))  # Gp^T d: direction in the parent's frame
    e0, _ = _unit(R_rest @ o)
    ok = n > _TINY
    if not np.any(ok):
        e[:] = e0
    else:
        # A frame without a direction holds the last known one.
        idx = np.where(ok, np.arange(T), -1)
        idx = np.maximum.accumulate(idx)
        e = np.where((idx >= 0)[:, None], e[np.maximum(idx, 0)], e0)
    prev = np.concatenate((e0[None], e[:-1]), axis=0)
    S = _swing(prev, e)
    L = np.empty((T, 3, 3))
    cur = R_rest
    for t in range(T):
        cur = S[t] @ cur
        L[t] = cur
    # Round-off in the running product: re-aim each frame exactly (a tiny swing).
    L = _swing(L @ o, e) @ L
    return Gp @ L


def _rest_from_positions(pos: Array, parents: NDArray[np.int64]) -> tuple[Array, Array]:
    """Offsets (J, 3): median bone length along frame 0's bone direction; and lengths."""
    J = pos.shape[1]
    offsets = np.zeros((J, 3))
    lengths = np.zeros(J)
    offsets[0] = pos[0, 0]
    for j in range(1, J):
        v = pos[:, j] - pos[:, parents[j]]
        n = np.linalg.norm(v, axis=-1)
        lengths[j] = float(np.median(n))
        ok = np.flatnonzero(n > _TINY)
        if lengths[j] > 0 and len(ok):
            offsets[j] = lengths[j] * v[ok[0]] / n[ok[0]]
        else:
            lengths[j] = 0.0
    return offsets, lengths


def fit_positions(
    positions: ArrayLike,
    parents: Sequence[int] | NDArray | None = None,
    *,
    names: Sequence[str] | None = None,
    offsets: ArrayLike | None = None,
    skeleton: Skeleton | None = None,
    fps: float = 30.0,
    up: str = "Z",
    scale: float = 1.0,
    twist: str = "rest",
    translations: bool = False,
    name: str = "",
) -> PositionFit:
    """Fit a :class:`Motion` to joint positions.

    Parameters
    ----------
    positions : (T, J, 3) float
        Joint positions in source units and axes (see ``up``, ``scale``).
    parents : (J,) int, optional
        Parent of each joint (−1 for the one root), in the order of ``positions``'
        joint axis. Already root-first (``parents[j] < j``) keeps that order; any other
        order is sorted depth-first (:meth:`Skeleton.from_unsorted`) and the result's
        skeleton is in the sorted order. Required unless ``skeleton``.
    names : sequence of str, optional
        Joint names (default ``joint_0``, ``joint_1`` …).
    offsets : (J, 3) float, optional
        Rest offsets in the source units/axes (each joint in its parent's frame,
        identity rest rotations). Default: median bone lengths along frame 0's
        directions (see the module docstring).
    skeleton : Skeleton, optional
        Fit onto this skeleton (Z-up metres, its offsets and rest rotations); then
        ``positions`` are in its joint order and ``parents``/``names``/``offsets``
        must be omitted.
    fps : float
        Frame rate of the result.
    up : "Z" or "Y"
        The source's up axis; Y-up data are rotated by ``Y_UP_TO_Z_UP``.
    scale : float
        Metres per source unit.
    twist : "rest" or "carry"
        How single-child joints resolve the unobservable twist (module docstring).
    translations : bool
        Also store per-frame local translations so every joint lands exactly on its
        target (for sources whose bones change length, e.g. glTF translation channels).
    name : str
        Clip name of the result.

    Returns
    -------
    PositionFit
        The motion, per-frame per-joint error (m), its mean and max, the bone lengths.
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[-1] != 3 or pos.shape[0] < 1:
        raise InputError(f"positions must have shape (T, J, 3) with T >= 1, got {pos.shape}")
    if not np.all(np.isfinite(pos)):
        t = int(np.argmax(~np.isfinite(pos).reshape(len(pos), -1).all(axis=1)))
        raise InputError(f"positions are not finite at frame {t}")
    upper = str(up).upper()
    if upper not in ("Y", "Z"):
        raise InputError(f"up must be 'Y' or 'Z', got {up!r}")
    if not np.isfinite(scale) or scale <= 0:
        raise InputError(f"scale must be positive, got {scale}")
    J = pos.shape[1]
    R_axes = Y_UP_TO_Z_UP if upper == "Y" else np.eye(3)
    pos = (pos @ R_axes.T) * scale

    if skeleton is not None:
        if parents is not None or names is not None or offsets is not None:
            raise InputError("give either skeleton or parents/names/offsets, not both")
        if skeleton.num_joints != J:
            raise InputError(f"positions have {J} joints, the skeleton has {skeleton.num_joints}")
        sk = skeleton
    else:
        if parents is None:
            raise InputError("fit_positions needs parents (or a skeleton)")
        par = np.asarray(parents)
        if par.shape != (J,) or not np.issubdtype(par.dtype, np.integer):
            raise InputError(f"parents must be {J} integers, got shape {par.shape}")
        nm = [f"joint_{i}" for i in range(J)] if names is None else [str(n) for n in names]
        if len(nm) != J:
            raise InputError(f"{len(nm)} names for {J} joints")
        source = SourceInfo(format="positions", up=upper, scale=float(scale), unit=unit_name(scale))
        try:
            if par[0] == -1 and np.all((par[1:] >= 0) & (par[1:] < np.arange(1, J))):
                tmp = Skeleton(tuple(nm), par, np.zeros((J, 3)), source=source)
            else:
                # Sort root first; the permutation is recovered from the unique names.
                tmp = Skeleton.from_unsorted(nm, par, np.zeros((J, 3)), source=source)
        except SkeletonError as e:
            raise InputError(f"parents do not form one tree: {e}") from None
        order = np.array([nm.index(n) for n in tmp.names])
        pos = pos[:, order]
        if offsets is None:
            offs, _ = _rest_from_positions(pos, tmp.parents)
        else:
            o = np.asarray(offsets, dtype=np.float64)
            if o.shape != (J, 3) or not np.all(np.isfinite(o)):
                raise InputError(f"offsets must be finite with shape ({J}, 3), got {o.shape}")
            offs = ((o @ R_axes.T) * scale)[order]
        sk = Skeleton(tmp.names, tmp.parents, offs, source=source)

    root, quats, trans = fit_rotations(pos, sk, twist=twist, translations=translations)
    motion = Motion(sk, fps, root, quats, trans, name=name)
    err = np.linalg.norm(motion.positions() - pos, axis=-1)
    return PositionFit(
        motion=motion,
        errors=err,
        mean_error=float(err.mean()),
        max_error=float(err.max()),
        bone_lengths=np.array(sk.bone_lengths),
    )
