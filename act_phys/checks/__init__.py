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
    return "half the body-position height at qpos0"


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
    tracks, skin, gt : point tracks, their skin prior and a ground-truth motion for
        the track-fidelity family; frame counts must match ``qpos``
    preset : "default", "gmd" or "physdiff": add that paper's metrics to the summary
        (the act-phys metrics are always reported under their own names)
    floor : floor height (m, world z); ``None`` means z = 0; ``"auto"`` estimates it
        from the contact phases (:func:`act_phys.checks.ground.estimate_floor`)
    options : thresholds (:class:`CheckOptions`)
    scale : character scale, m (default: the model's ``act_phys_scale`` numeric, else
        :func:`model_scale`)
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

    ctx = CheckContext(model, qpos, fps, scale=scale or 0.0)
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
        f = (
            ground.estimate_floor(contact.lowest_geometry(ctx, ref).height, h_c)
            if ref.size
            else 0.0
        )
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
        results.append(
            dyn.run(
                ctx,
                contact_bodies=[int(b) for b in bodies],
                in_contact=c.series["in_contact"],
                contact_points=np.asarray(low.point),
                **dict(fo.get("dynamics", {})),
            )
        )
    if tracks is not None or skin is not None or gt is not None:
        raise InputError(
            "track fidelity (tracks / skin / gt) needs act_phys.checks.track_fidelity, "
            "which this installation does not have"
        )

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
