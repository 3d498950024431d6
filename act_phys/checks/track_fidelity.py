"""Track fidelity: does the motion follow the point tracks, and the ground truth?

Tracks against the skin prior (:func:`run`)
    Each track ``k`` is predicted from the motion by linear-blend skinning of its
    anchors in its joints' frames, ``x_k(t) = sum_s w_ks (R_b(t) a_ks + p_b(t))``, with
    ``b = body_ids[joints[k, s]]`` the MuJoCo body of skeleton joint ``j`` and ``R_b``,
    ``p_b`` its world frame from the context's kinematic pass. ``mjcf.build`` places each
    joint's body frame exactly at the joint's world frame (``JointMap`` conventions), so
    this is :meth:`act_phys.tracks.SkinPrior.predict` computed on the model; the body of
    joint ``j`` is ``JointMap.body_ids(model)[j]``. The error is the distance between
    each observed track position and its prediction, weighted by the tracks' observation
    weights (visibility times validity; unobserved entries, often NaN, never count):
    overall, per frame and per track, in mm and as a fraction of the character's scale.

Ground truth (:func:`run_gt`)
    Joint positions of the motion against a ground-truth motion's, frame by frame:
    ``mpjpe_mm``, the mean per-joint position error in the world frame (no alignment);
    ``mpjpe_root_mm``, the same after subtracting each motion's first (root) joint per
    frame (Human3.6M protocol 1); ``pa_mpjpe_mm``, after a per-frame similarity
    Procrustes alignment (rotation, translation and scale, Umeyama's closed form);
    ``accel_error_mm_s2``, the mean over joints and interior frames of
    ``|Δ²p - Δ²p_gt| · fps²`` (mm/s²; many papers quote this per frame², i.e.
    divided by fps²).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.checks.base import CheckContext, FamilyResult
from act_phys.errors import InputError

if TYPE_CHECKING:
    from act_phys.tracks import SkinPrior, Tracks

__all__ = [
    "NAME",
    "NAME_GT",
    "body_positions",
    "predict_tracks",
    "procrustes_align",
    "run",
    "run_gt",
]

NAME = "track_fidelity"
NAME_GT = "ground_truth"


def _body_ids(model: mujoco.MjModel, body_ids: ArrayLike, J: int | None = None) -> NDArray:
    b = np.asarray(body_ids)
    if b.ndim != 1 or (J is not None and b.shape[0] != J):
        want = f"({J},)" if J is not None else "(J,)"
        raise InputError(f"body_ids must have shape {want}, one body per joint, got {b.shape}")
    if b.size and not np.issubdtype(b.dtype, np.integer):
        raise InputError("body_ids must be integers")
    b = b.astype(np.int64)
    bad = (b < 1) | (b >= model.nbody)
    if np.any(bad):
        j = int(np.argmax(bad))
        raise InputError(
            f"joint {j} maps to body id {b[j]}, which is not a body of this model "
            f"(1..{model.nbody - 1})"
        )
    return b


def predict_tracks(
    ctx: CheckContext,
    skin: SkinPrior,
    body_ids: ArrayLike,
    anchors: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """(T, K, 3) track positions the skin prior predicts from the model's body frames, m.

    Parameters
    ----------
    ctx : CheckContext
    skin : SkinPrior with ``num_joints`` J
    body_ids : (J,) MuJoCo body id of each skeleton joint
    anchors : (K, Ks, 3), optional; default ``skin.anchors`` (required then)
    """
    b = _body_ids(ctx.model, body_ids, skin.num_joints)
    a = skin.anchors if anchors is None else np.asarray(anchors, dtype=np.float64)
    if a is None:
        raise InputError(
            "the skin prior has no anchors; fit them with SkinPrior.estimate_anchors(motion, "
            "tracks) or pass anchors="
        )
    K, Ks = skin.joints.shape
    if a.shape != (K, Ks, 3):
        raise InputError(f"anchors must have shape ({K}, {Ks}, 3), got {a.shape}")
    jidx = np.where(skin.joints < 0, 0, skin.joints)
    bodies = b[jidx]  # (K, Ks)
    T = ctx.num_frames
    R = ctx.xmat[:, bodies].reshape(T, K, Ks, 3, 3)
    p = ctx.xpos[:, bodies]  # (T, K, Ks, 3)
    moved = np.einsum("tksij,ksj->tksi", R, a) + p
    # padded slots have weight 0 by SkinPrior's validation
    return np.einsum("ks,tksi->tki", skin.weights, moved)


def run(
    ctx: CheckContext,
    tracks: Tracks,
    skin: SkinPrior,
    *,
    body_ids: ArrayLike,
    anchors: ArrayLike | None = None,
    worst: int = 5,
) -> FamilyResult:
    """Visibility-weighted distance between the tracks and the skin prior's prediction.

    Parameters
    ----------
    ctx : CheckContext
    tracks : Tracks with ``ctx.num_frames`` frames and K tracks
    skin : SkinPrior with K tracks over J joints, with anchors (or pass ``anchors``)
    body_ids : (J,) MuJoCo body of each skeleton joint (``JointMap.body_ids(model)``)
    anchors : (K, Ks, 3), optional override of ``skin.anchors``
    worst : how many worst tracks the details list

    Returns
    -------
    FamilyResult
        series: ``error_mm`` (T, K) (NaN where unobserved), ``track_error_mm`` (T,)
        weighted mean over tracks per frame (NaN where nothing is observed),
        ``predicted`` (T, K, 3) m.
        summary: ``track_error_mm`` (weighted mean over frames and tracks),
        ``track_error_scale`` (the same as a fraction of scale), ``track_error_p95_mm``
        and ``track_error_max_mm`` (over observed entries), ``tracks_observed``,
        ``observed_frac`` (share of valid track-frames with weight > 0).
        details: ``per_track_mm`` (K values, None for never-observed tracks),
        ``worst_tracks``.
    """
    T = ctx.num_frames
    if tracks.num_frames != T:
        raise InputError(f"the motion has {T} frames, the tracks {tracks.num_frames}")
    if abs(tracks.fps - ctx.fps) > 1e-6 * ctx.fps:
        raise InputError(f"the motion runs at {ctx.fps:g} fps, the tracks at {tracks.fps:g}")
    if skin.num_tracks != tracks.num_tracks:
        raise InputError(
            f"the skin prior has {skin.num_tracks} tracks, the tracks {tracks.num_tracks}"
        )
    pred = predict_tracks(ctx, skin, body_ids, anchors)
    w = tracks.weights()  # (T, K)
    x = tracks.filled(0.0)
    err = np.linalg.norm(x - pred, axis=2)  # m
    obs = w > 0
    err_mm = np.where(obs, 1000.0 * err, np.nan)
    wsum_t = w.sum(axis=1)
    per_frame = np.full(T, np.nan)
    seen_t = wsum_t > 0
    per_frame[seen_t] = 1000.0 * (w * err).sum(axis=1)[seen_t] / wsum_t[seen_t]
    wsum_k = w.sum(axis=0)
    per_track = np.full(tracks.num_tracks, np.nan)
    seen_k = wsum_k > 0
    per_track[seen_k] = 1000.0 * (w * err).sum(axis=0)[seen_k] / wsum_k[seen_k]
    total = float(w.sum())
    names = tracks.names or tuple(f"track{k}" for k in range(tracks.num_tracks))
    order = np.argsort(-np.nan_to_num(per_track, nan=-np.inf))[: min(worst, int(seen_k.sum()))]
    n_valid = int(tracks.valid.sum()) * T
    if total > 0:
        mean_mm = float(1000.0 * (w * err).sum() / total)
        summary: dict[str, float | int | None] = {
            "track_error_mm": mean_mm,
            "track_error_scale": mean_mm / 1000.0 / ctx.scale,
            "track_error_p95_mm": float(np.percentile(1000.0 * err[obs], 95)),
            "track_error_max_mm": float(1000.0 * err[obs].max()),
        }
    else:
        summary = dict.fromkeys(
            ("track_error_mm", "track_error_scale", "track_error_p95_mm", "track_error_max_mm")
        )
    summary["tracks_observed"] = int(seen_k.sum())
    summary["observed_frac"] = float(obs.sum() / n_valid) if n_valid else 0.0
    details = {
        "per_track_mm": [None if np.isnan(v) else float(v) for v in per_track],
        "worst_tracks": {names[k]: float(per_track[k]) for k in order},
        "columns": {"error_mm": list(names)},
        "weighting": "visibility x valid; unobserved entries excluded",
    }
    series = {"error_mm": err_mm, "track_error_mm": per_frame, "predicted": pred}
    return FamilyResult(NAME, series=series, summary=summary, details=details)


# ---------------------------------------------------------------------------- ground truth


def body_positions(
    model: mujoco.MjModel, qpos: ArrayLike, body_ids: ArrayLike
) -> NDArray[np.float64]:
    """(T, J, 3) world positions of ``body_ids`` along ``qpos`` (T, nq), by mj_kinematics."""
    q = np.asarray(qpos, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != model.nq:
        raise InputError(f"qpos must have shape (T, nq={model.nq}), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InputError(f"qpos is not finite at frame {int(np.argmax(~np.isfinite(q).all(1)))}")
    b = _body_ids(model, body_ids)
    d = mujoco.MjData(model)
    out = np.empty((q.shape[0], b.size, 3))
    for t in range(q.shape[0]):
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(model, d)
        out[t] = d.xpos[b]
    return out


def procrustes_align(X: ArrayLike, Y: ArrayLike) -> NDArray[np.float64]:
    """(T, J, 3) ``X`` per frame mapped by the similarity ``s R x + t`` closest to ``Y``.

    Umeyama's closed form per frame, vectorised: with centred point sets and
    ``U S V^T = svd(Yc^T Xc)``, ``R = U D V^T`` (``D`` fixes a reflection),
    ``s = tr(S D) / |Xc|^2``, ``t = mean(Y) - s R mean(X)``.
    """
    X = np.asarray(X, dtype=np.float64)
    Y = np.asarray(Y, dtype=np.float64)
    mx = X.mean(axis=1, keepdims=True)
    my = Y.mean(axis=1, keepdims=True)
    Xc, Yc = X - mx, Y - my
    C = np.einsum("tji,tjk->tik", Yc, Xc)  # (T, 3, 3) = Yc^T Xc
    U, S, Vt = np.linalg.svd(C)
    sign = np.sign(np.linalg.det(U @ Vt))
    sign[sign == 0] = 1.0
    D = np.ones((X.shape[0], 3))
    D[:, 2] = sign
    R = np.einsum("tij,tj,tjk->tik", U, D, Vt)
    var = np.einsum("tji,tji->t", Xc, Xc)
    s = np.where(var > 0, (S * D).sum(axis=1) / np.where(var > 0, var, 1.0), 0.0)
    return s[:, None, None] * np.einsum("tik,tjk->tji", R, Xc) + my


def run_gt(
    ctx: CheckContext,
    *,
    gt_positions: ArrayLike | None = None,
    gt_qpos: ArrayLike | None = None,
    body_ids: ArrayLike | None = None,
    positions: ArrayLike | None = None,
    names: Sequence[str] | None = None,
) -> FamilyResult:
    """MPJPE, root-aligned MPJPE, PA-MPJPE and acceleration error against ground truth.

    Parameters
    ----------
    ctx : CheckContext (the motion being scored)
    gt_positions : (T, J, 3) ground-truth joint positions, m, or
    gt_qpos : (T, nq) a ground-truth trajectory on the same model
    body_ids : (J,) bodies whose positions are compared (``JointMap.body_ids(model)``;
        the first is taken as the root for ``mpjpe_root_mm``); default every moving body
    positions : (T, J, 3) optional joint positions of the scored motion (default: the
        positions of ``body_ids`` from the context)
    names : J labels for the details

    Returns
    -------
    FamilyResult
        series: ``mpjpe_mm`` (T,), ``pa_mpjpe_mm`` (T,), ``accel_error_mm_s2`` (T,)
        (NaN at the ends), ``joint_error_mm`` (T, J).
        summary: ``mpjpe_mm``, ``mpjpe_root_mm``, ``pa_mpjpe_mm``,
        ``accel_error_mm_s2`` (None under 3 frames), ``gt_joints``.
    """
    m, T = ctx.model, ctx.num_frames
    if (gt_positions is None) == (gt_qpos is None):
        raise InputError("give exactly one of gt_positions or gt_qpos")
    if body_ids is None:
        b = np.array([i for i in range(1, m.nbody) if m.body_weldid[i] != 0], dtype=np.int64)
    else:
        b = _body_ids(m, body_ids)
    if positions is None:
        P = ctx.xpos[:, b]
    else:
        P = np.asarray(positions, dtype=np.float64)
        if P.ndim != 3 or P.shape[0] != T or P.shape[2] != 3:
            raise InputError(f"positions must have shape ({T}, J, 3), got {P.shape}")
    if gt_qpos is not None:
        gq = np.asarray(gt_qpos, dtype=np.float64)
        if gq.ndim != 2 or gq.shape[0] != T:
            raise InputError(f"gt_qpos must have shape ({T}, nq={m.nq}), got {gq.shape}")
        G = body_positions(m, gq, b)
    else:
        G = np.asarray(gt_positions, dtype=np.float64)
    if G.shape != P.shape:
        raise InputError(
            f"ground truth has shape {G.shape}; expected {P.shape} (frames, joints, 3)"
        )
    if not np.all(np.isfinite(G)):
        t = int(np.argmax(~np.isfinite(G).reshape(T, -1).all(axis=1)))
        raise InputError(f"ground-truth positions are not finite at frame {t}")
    J = P.shape[1]
    if J == 0:
        raise InputError("no joints to compare")
    je = 1000.0 * np.linalg.norm(P - G, axis=2)  # (T, J) mm
    root_e = 1000.0 * np.linalg.norm((P - P[:, :1]) - (G - G[:, :1]), axis=2)
    pa = 1000.0 * np.linalg.norm(procrustes_align(P, G) - G, axis=2).mean(axis=1)
    acc = np.full(T, np.nan)
    if T >= 3:
        dd = np.diff(P, 2, axis=0) - np.diff(G, 2, axis=0)
        acc[1:-1] = 1000.0 * ctx.fps**2 * np.linalg.norm(dd, axis=2).mean(axis=1)
    if names is None:
        names = [m.body(int(i)).name for i in b] if positions is None else None
    summary: dict[str, float | int | None] = {
        "mpjpe_mm": float(je.mean()),
        "mpjpe_root_mm": float(root_e.mean()),
        "pa_mpjpe_mm": float(pa.mean()),
        "accel_error_mm_s2": float(np.nanmean(acc)) if T >= 3 else None,
        "gt_joints": int(J),
    }
    series = {
        "mpjpe_mm": je.mean(axis=1),
        "pa_mpjpe_mm": pa,
        "accel_error_mm_s2": acc,
        "joint_error_mm": je,
    }
    details: dict[str, object] = {
        "alignment": {
            "mpjpe_mm": "none (world frame)",
            "mpjpe_root_mm": "first joint subtracted per frame",
            "pa_mpjpe_mm": "per-frame similarity Procrustes (rotation, translation, scale)",
        }
    }
    if names is not None:
        details["columns"] = {"joint_error_mm": list(names)}
        per_joint = je.mean(axis=0)
        details["worst_joints"] = {
            names[i]: float(per_joint[i]) for i in np.argsort(-per_joint)[:5]
        }
    return FamilyResult(NAME_GT, series=series, summary=summary, details=details)
