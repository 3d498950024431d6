"""Bone-length consistency of a motion given as joint positions.

A motion on a rigid skeleton (a :class:`~act_phys.motion.Motion`, or qpos on a MuJoCo
model with hinge and ball joints) keeps its bone lengths by construction, so this check
is for what came *before* fitting: joint-position arrays from a pose estimator, a
generative model that outputs positions (HumanML3D-style features, AnyTop), or
retargeting by positions. A bone is a (parent, child) joint pair; its length per frame
is the distance between the two positions, and its reference is the given rest length
or, by default, its median over the clip (robust to a few bad frames). Deviations are
absolute, in mm, and relative, in % of the reference; bones shorter than
:data:`MIN_BONE` (coincident joints, as in many BVH hips) get no relative figure.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.checks.base import CheckContext, FamilyResult
from act_phys.errors import InputError

__all__ = ["MIN_BONE", "NAME", "bone_lengths", "run", "run_positions"]

NAME = "bone_length"
#: Bones shorter than this (m) have no relative deviation.
MIN_BONE = 1e-4


def _parents(parents: ArrayLike, J: int) -> NDArray[np.int64]:
    p = np.asarray(parents)
    if p.shape != (J,):
        raise InputError(f"parents must have shape ({J},) for {J} joints, got {p.shape}")
    p = p.astype(np.int64)
    bad = (p < -1) | (p >= J) | (p == np.arange(J))
    if np.any(bad):
        j = int(np.argmax(bad))
        raise InputError(f"joint {j} has parent {p[j]}; expected -1 or another joint 0..{J - 1}")
    return p


def bone_lengths(positions: ArrayLike, parents: ArrayLike) -> tuple[NDArray, NDArray]:
    """Per-frame bone lengths.

    Parameters
    ----------
    positions : (T, J, 3) joint positions, m
    parents : (J,) parent index per joint, -1 for roots

    Returns
    -------
    lengths : (T, N) bone lengths, m, for the N joints that have a parent
    child : (N,) those joints' indices (bone ``i`` runs from ``parents[child[i]]`` to
        ``child[i]``)
    """
    P = np.asarray(positions, dtype=np.float64)
    if P.ndim != 3 or P.shape[2] != 3:
        raise InputError(f"positions must have shape (T, J, 3), got {P.shape}")
    p = _parents(parents, P.shape[1])
    child = np.flatnonzero(p >= 0)
    return np.linalg.norm(P[:, child] - P[:, p[child]], axis=2), child


def run_positions(
    positions: ArrayLike,
    parents: ArrayLike,
    *,
    rest_lengths: ArrayLike | None = None,
    names: Sequence[str] | None = None,
    worst: int = 5,
) -> FamilyResult:
    """Bone-length deviation of joint positions from their rest (or median) lengths.

    Parameters
    ----------
    positions : (T, J, 3) joint positions, m
    parents : (J,) parent index per joint, -1 for roots
    rest_lengths : (J,) optional reference length of the bone ending at each joint, m
        (entries of root joints are ignored); default: the bone's median over frames.
    names : J joint names for the report (default ``joint<i>``).
    worst : how many worst bones the details list.

    Returns
    -------
    FamilyResult
        series: ``length`` (T, N) m, ``deviation_mm`` (T, N) signed (longer > 0),
        ``deviation_pct`` (T, N) (NaN for bones under :data:`MIN_BONE`),
        ``max_deviation_mm`` (T,) worst bone per frame.
        summary: ``bone_length_max_mm``, ``bone_length_mean_mm`` (mean absolute over
        bones and frames), ``bone_length_max_pct``, ``bone_length_mean_pct``,
        ``bone_count``.
        details: ``columns`` (bone names ``parent->child``), ``worst_bones``
        {bone: max |deviation| mm}, ``reference`` ("rest" or "median").
    """
    P = np.asarray(positions, dtype=np.float64)
    if P.ndim != 3 or P.shape[2] != 3:
        raise InputError(f"positions must have shape (T, J, 3), got {P.shape}")
    T, J = P.shape[:2]
    if T == 0:
        raise InputError("positions have no frames")
    if not np.all(np.isfinite(P)):
        t, j = np.argwhere(~np.isfinite(P).all(axis=2))[0]
        raise InputError(f"position of joint {j} at frame {t} is not finite")
    p = _parents(parents, J)
    if names is None:
        names = [f"joint{j}" for j in range(J)]
    elif len(names) != J:
        raise InputError(f"names must have {J} entries, got {len(names)}")
    length, child = bone_lengths(P, p)
    if rest_lengths is None:
        ref = np.median(length, axis=0)
        reference = "median"
    else:
        r = np.asarray(rest_lengths, dtype=np.float64)
        if r.shape != (J,):
            raise InputError(f"rest_lengths must have shape ({J},), got {r.shape}")
        ref = r[child]
        if not np.all(np.isfinite(ref)) or np.any(ref < 0):
            raise InputError("rest_lengths must be finite and non-negative")
        reference = "rest"
    dev = length - ref[None, :]
    dev_mm = 1000.0 * dev
    long = ref >= MIN_BONE
    dev_pct = np.full_like(dev, np.nan)
    dev_pct[:, long] = 100.0 * dev[:, long] / ref[long]
    bone_names = [f"{names[p[c]]}->{names[c]}" for c in child]
    N = child.size
    absmm = np.abs(dev_mm)
    summary: dict[str, float | int | None] = {
        "bone_count": int(N),
        "bone_length_max_mm": float(absmm.max()) if N else None,
        "bone_length_mean_mm": float(absmm.mean()) if N else None,
        "bone_length_max_pct": float(np.abs(dev_pct[:, long]).max()) if long.any() else None,
        "bone_length_mean_pct": float(np.abs(dev_pct[:, long]).mean()) if long.any() else None,
    }
    per_bone = absmm.max(axis=0) if N else np.zeros(0)
    order = np.argsort(-per_bone)[:worst]
    series = {
        "length": length,
        "deviation_mm": dev_mm,
        "deviation_pct": dev_pct,
        "max_deviation_mm": absmm.max(axis=1) if N else np.zeros(T),
    }
    details = {
        "columns": {k: bone_names for k in ("length", "deviation_mm", "deviation_pct")},
        "worst_bones": {bone_names[i]: float(per_bone[i]) for i in order},
        "reference": reference,
        "reference_length_m": {bone_names[i]: float(ref[i]) for i in range(N)},
    }
    return FamilyResult(
        NAME,
        series=series,
        summary=summary,
        thresholds={"min_bone_m": MIN_BONE},
        details=details,
    )


def run(
    ctx: CheckContext,
    *,
    positions: ArrayLike,
    parents: ArrayLike,
    rest_lengths: ArrayLike | None = None,
    names: Sequence[str] | None = None,
    worst: int = 5,
) -> FamilyResult:
    """:func:`run_positions` on the joint positions the motion in ``ctx`` came from.

    ``positions`` (T, J, 3) must have the context's frame count. With ``rest_lengths``
    omitted, the reference is each bone's median length; pass the fitted skeleton's
    bone lengths to measure against the rigid body the checks score.
    """
    P = np.asarray(positions, dtype=np.float64)
    if P.ndim != 3 or P.shape[0] != ctx.num_frames:
        raise InputError(
            f"positions must have shape ({ctx.num_frames}, J, 3) to match the motion, got {P.shape}"
        )
    return run_positions(P, parents, rest_lengths=rest_lengths, names=names, worst=worst)
