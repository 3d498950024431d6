"""Physical-plausibility checks of a motion on its MuJoCo body.

:func:`check` scores a qpos trajectory on a MuJoCo model with every check family and
returns a :class:`~act_phys.report.Report`. One module per family:

1. :mod:`~act_phys.checks.contact` — ground contact and foot skating
2. :mod:`~act_phys.checks.ground` — floor penetration and floating
3. :mod:`~act_phys.checks.self_penetration` — body-body overlap (MuJoCo collisions)
4. :mod:`~act_phys.checks.joint_limits` — angles beyond the joint ranges
5. :mod:`~act_phys.checks.dynamics` — residual ("hand of god") wrench after ground forces
6. smoothness, 7. bone length, 8. track fidelity — when their modules are installed

plus :mod:`~act_phys.checks.presets` (``gmd``, ``physdiff``) for published metrics.
All families share one :class:`~act_phys.checks.base.CheckContext` (one
``mj_kinematics`` + ``mj_collision`` pass over the frames).
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from act_phys.checks import contact, ground, joint_limits, presets, self_penetration
from act_phys.checks.base import (
    CONTACT_SITE_PREFIX,
    SCALE_NUMERIC,
    CheckContext,
    CheckOptions,
    FamilyResult,
    model_scale,
)
from act_phys.checks.presets import PRESETS
from act_phys.errors import InputError
from act_phys.report import SUMMARY_KEYS, Report

__all__ = [
    "CONTACT_SITE_PREFIX",
    "PRESETS",
    "SCALE_NUMERIC",
    "CheckContext",
    "CheckOptions",
    "FamilyResult",
    "check",
    "model_scale",
]


def _optional_family(name: str) -> Any | None:
    """A family module written separately, or ``None`` when it is not installed."""
    try:
        return importlib.import_module(f"act_phys.checks.{name}")
    except ModuleNotFoundError as exc:
        if exc.name == f"act_phys.checks.{name}":
            return None
        raise


def _scale_source(model: mujoco.MjModel, scale: float | None) -> str:
    if scale is not None:
        return "given"
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, SCALE_NUMERIC) >= 0:
        return f"model numeric {SCALE_NUMERIC!r}"
    return "root-to-feet drop at qpos0"


def _frames_of(x: Any) -> int | None:
    """Frame count of tracks / motions / arrays, for the frame-count check."""
    for attr in ("num_frames",):
        if hasattr(x, attr):
            return int(getattr(x, attr))
    a = getattr(x, "positions", x)
    try:
        return int(np.shape(a)[0])
    except (TypeError, IndexError):
        return None


def check(
    model: mujoco.MjModel,
    qpos: ArrayLike,
    fps: float,
    *,
    contact_bodies: Sequence[str] | None = None,
    tracks: Any = None,
    skin: Any = None,
    gt: Any = None,
    preset: str = "default",
    floor: float | str | None = None,
    options: CheckOptions | None = None,
    scale: float | None = None,
    joint_map: Any = None,
    positions: ArrayLike | None = None,
    parents: ArrayLike | None = None,
    source: dict[str, Any] | None = None,
) -> Report:
    """Score a motion's physical plausibility on its MuJoCo body.

    Parameters
    ----------
    model : the character (``mjcf.build(...).model``) or a robot MJCF
    qpos : (T, nq) trajectory on ``model``
    fps : frames per second
    contact_bodies : body names that touch the ground; default: the bodies with
        ``contact:`` sites, else foot-named bodies, else the lowest leaves (see
        :func:`act_phys.checks.contact.resolve_contact_bodies`)
    tracks, skin : :class:`~act_phys.tracks.Tracks` and their
        :class:`~act_phys.tracks.SkinPrior` (with anchors) for the track-fidelity family;
        needs ``joint_map`` to tie the prior's joints to bodies
    gt : ground truth for MPJPE / PA-MPJPE / acceleration error: a
        :class:`~act_phys.motion.Motion` on the same skeleton (needs ``joint_map``), a
        (T, nq) qpos on ``model``, or (T, J, 3) joint positions (of the joint map's
        bodies, else of every moving body in order)
    preset : "default", "gmd" or "physdiff": add that paper's metrics to the summary
        (the act-phys metrics are always reported under their own names)
    floor : floor height (m, world z); ``None`` means z = 0; ``"auto"`` estimates it
        from the contact phases (:func:`act_phys.checks.ground.estimate_floor`)
    options : thresholds (:class:`CheckOptions`)
    scale : character scale, m (default: the model's ``act_phys_scale`` numeric, else
        :func:`model_scale`)
    joint_map : ``mjcf.JointMap`` of a model built by ``mjcf.build`` (skeleton joint ->
        body), for tracks, a Motion ground truth and bone lengths
    positions, parents : (T, J, 3) joint positions the motion was fitted from and the
        (J,) parent indices (default: the joint map's skeleton) for the bone-length family;
        the reference lengths are the joint map skeleton's bones when given, else medians
    source : free-form description stored in the report (path, clip)

    Returns
    -------
    Report

    Raises
    ------
    InputError
        Non-finite or mis-shaped qpos, unknown contact body, unknown preset, bad floor,
        tracks or ground truth with another frame count.
    """
    opt = options if options is not None else CheckOptions()
    if not isinstance(opt, CheckOptions):
        raise InputError(f"options must be a CheckOptions, got {type(opt).__name__}")
    if preset not in PRESETS:
        raise InputError(f"unknown preset {preset!r}; presets: {list(PRESETS)}")
    if not isinstance(model, mujoco.MjModel):
        raise InputError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise InputError(f"scale must be a positive length in m, got {scale!r}")
    if isinstance(floor, str):
        if floor != "auto":
            raise InputError(f"floor must be a height in m or 'auto', got {floor!r}")
        floor_mode = "auto"
    elif floor is None:
        floor_mode = "default"
    else:
        try:
            floor = float(floor)
        except (TypeError, ValueError):
            raise InputError(f"floor must be a height in m or 'auto', got {floor!r}") from None
        if not np.isfinite(floor):
            raise InputError(f"floor height must be finite, got {floor}")
        floor_mode = "given"

    ctx = CheckContext(model, np.asarray(qpos, dtype=np.float64), fps, scale=scale or 0.0)
    T = ctx.num_frames
    for what, x in (("tracks", tracks), ("ground truth", gt)):
        if x is None:
            continue
        n = _frames_of(x)
        if n is not None and n != T:
            raise InputError(f"{what} have {n} frames but qpos has {T}")
    bodies, body_source = contact.resolve_contact_bodies(model, contact_bodies)

    if floor_mode == "auto":
        ref = bodies if bodies.size else contact.physical_bodies(model)
        h_c = opt.absolute("contact_height", ctx.scale)
        f = ground.estimate_floor(contact.lowest_heights(ctx, ref), h_c) if ref.size else 0.0
        ctx = ctx.with_floor(f)
    elif floor_mode == "given":
        ctx = ctx.with_floor(float(floor))  # type: ignore[arg-type]

    fo = opt.family_options
    results: list[FamilyResult] = []
    c = contact.run(ctx, bodies=bodies, options=opt, source=body_source)
    results.append(c)
    results.append(ground.run(ctx, options=opt))
    results.append(self_penetration.run(ctx, options=opt))
    results.append(joint_limits.run(ctx, options=opt))

    dyn = _optional_family("dynamics")
    if dyn is not None:
        low = contact.lowest_geometry(ctx, bodies)
        dkw: dict[str, Any] = {
            "contact_height": opt.absolute("contact_height", ctx.scale),
            **dict(fo.get("dynamics", {})),
        }
        results.append(
            dyn.run(
                ctx,
                contact_bodies=[int(b) for b in bodies],
                in_contact=c.series["in_contact"],
                contact_points=np.asarray(low.point),
                **dkw,
            )
        )
    smooth = _optional_family("smoothness")
    if smooth is not None:
        results.append(smooth.run(ctx, **{"options": opt, **dict(fo.get("smoothness", {}))}))
    results.extend(_track_families(ctx, tracks, skin, gt, joint_map, fo))
    if positions is not None:
        results.append(_bone_family(ctx, positions, parents, joint_map, fo))

    pre = presets.run(ctx, preset, bodies=bodies)
    if pre is not None:
        results.append(pre)

    summary: dict[str, Any] = dict.fromkeys(SUMMARY_KEYS)
    summary.update(frames=T, fps=ctx.fps, scale_m=ctx.scale)
    for r in results:
        for k, v in r.summary.items():
            summary[k] = v
    model_info = {
        "nq": int(model.nq),
        "nv": int(model.nv),
        "nbody": int(model.nbody),
        "njnt": int(model.njnt),
        "ngeom": int(model.ngeom),
        "mass_kg": float(np.sum(model.body_mass)),
        "scale_m": ctx.scale,
        "scale_source": _scale_source(model, scale),
        "contact_bodies": [model.body(int(b)).name for b in bodies],
        "contact_source": body_source,
    }
    return Report(
        frames=T,
        fps=ctx.fps,
        preset=preset,
        floor={"height_m": ctx.floor_height, "mode": floor_mode},
        model=model_info,
        summary=summary,
        families={r.name: r for r in results},
        source=dict(source or {}),
    )


def _need(name: str) -> Any:
    mod = _optional_family(name)
    if mod is None:
        raise InputError(f"this installation has no act_phys.checks.{name} family")
    return mod


def _track_families(
    ctx: CheckContext, tracks: Any, skin: Any, gt: Any, joint_map: Any, fo: Any
) -> list[FamilyResult]:
    """Track fidelity (tracks + skin prior) and ground-truth errors, when given."""
    out: list[FamilyResult] = []
    m = ctx.model
    body_ids = None
    if joint_map is not None:
        if hasattr(joint_map, "check_model"):
            joint_map.check_model(m)
        body_ids = joint_map.body_ids(m)
    if tracks is not None or skin is not None:
        if tracks is None or skin is None:
            raise InputError("track fidelity needs both the tracks and their skin prior")
        if body_ids is None:
            raise InputError(
                "track fidelity needs joint_map (mjcf.build(...).joint_map) to tie the skin "
                "prior's joints to the model's bodies"
            )
        skin.validate_for(joint_map.skeleton)
        tf = _need("track_fidelity")
        out.append(
            tf.run(ctx, tracks, skin, body_ids=body_ids, **dict(fo.get("track_fidelity", {})))
        )
    if gt is not None:
        tf = _need("track_fidelity")
        kw: dict[str, Any] = {}
        if hasattr(gt, "positions") and hasattr(gt, "skeleton"):
            if body_ids is None:
                raise InputError("a ground-truth Motion needs joint_map to find its bodies")
            if abs(float(gt.fps) - ctx.fps) > 1e-6 * ctx.fps:
                raise InputError(f"ground truth runs at {gt.fps:g} fps, the motion at {ctx.fps:g}")
            if gt.skeleton.num_joints != len(body_ids):
                raise InputError(
                    f"ground truth has {gt.skeleton.num_joints} joints, the model's skeleton "
                    f"{len(body_ids)}"
                )
            kw = {
                "gt_positions": gt.positions(),
                "body_ids": body_ids,
                "names": list(joint_map.skeleton.names),
            }
        else:
            g = np.asarray(gt, dtype=np.float64)
            if g.ndim == 2:
                kw = {"gt_qpos": g, "body_ids": body_ids}
            elif g.ndim == 3:
                kw = {"gt_positions": g, "body_ids": body_ids}
            else:
                raise InputError(
                    f"ground truth must be a Motion, (T, nq) qpos or (T, J, 3) positions, "
                    f"got shape {g.shape}"
                )
            if body_ids is not None:
                kw["names"] = list(joint_map.skeleton.names)
        out.append(tf.run_gt(ctx, **kw))
    return out


def _bone_family(
    ctx: CheckContext, positions: ArrayLike, parents: ArrayLike | None, joint_map: Any, fo: Any
) -> FamilyResult:
    bl = _need("bone_length")
    kw: dict[str, Any] = dict(fo.get("bone_length", {}))
    if joint_map is not None:
        sk = joint_map.skeleton
        kw.setdefault("rest_lengths", sk.bone_lengths)
        kw.setdefault("names", list(sk.names))
        if parents is None:
            parents = sk.parents
    if parents is None:
        raise InputError("bone lengths from positions need parents (or joint_map)")
    return bl.run(ctx, positions=positions, parents=parents, **kw)
