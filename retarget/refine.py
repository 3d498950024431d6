"""``refine``: repair a motion on its MuJoCo body and keep it on its tracks.

Given a qpos trajectory on a model (a character from ``mjcf.build`` or any MJCF), the
3D tracks and skin prior that drove it when there are any, and optionally keypoint
targets, :func:`refine` returns the closest motion that

- keeps every contact body planted during its contact phases (no foot skating) with its
  lowest geometry at the floor, and no geometry below the floor in any frame;
- respects the joint ranges exactly (hinge/slide bounds, ball cones);
- has no self-penetration between the body pairs MuJoCo collides;
- follows the tracks (robustly: occluded points, noise and distractor tracks) and is
  smooth,

by whole-trajectory optimisation (:mod:`retarget.optimize`, windows of
:mod:`retarget.windows`), and reports the objective terms, solver statistics and the
checks (:func:`act_phys.check`) before and after.

Defaults (:class:`RefineOptions`), relative to the character's scale ``s`` (the
model's ``act_phys_scale``, about a leg length):

- tracks: σ = 0.01 s (1 cm on a 1 m character: a tracker's noise), Huber at 2σ,
  per-track Geman–McClure rejection at 3σ of the median residual (distractors);
- closeness: 0.05 s position-equivalent per dof (a joint's rotation scale is that over
  its lever, :func:`retarget.terms.dof_levers`), weak next to the tracks (each body
  carries several tracks at 0.01 s) but the only pull where there are none;
- smoothness: the second-order low pass of the closeness term at 6 Hz (human and
  animal gait content is below 5 Hz; capture jitter is above), see
  :func:`retarget.terms.smoothness_sigma`;
- constraint tolerance unit 1e-3 s (1 mm) and 1e-3 rad.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.errors import InputError
from retarget.constraints import (
    ContactConstraint,
    ContactOptions,
    ContactSchedule,
    FloorConstraint,
    GeometryPoints,
    JointLimits,
    SelfCollision,
)
from retarget.kinematics import PointSet
from retarget.optimize import Constraint, Problem, SolverOptions, Term
from retarget.terms import (
    BlendedPoints,
    Closeness,
    PointTargets,
    Smoothness,
    dof_levers,
    smoothness_sigma,
)
from retarget.windows import evaluate, solve_windows

__all__ = ["Keypoints", "RefineOptions", "RefineResult", "build_problem", "refine"]

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Keypoints:
    """Body-fixed points and their per-frame world targets (m).

    ``weights`` (T, P) or None; ``sigma`` m (default ``RefineOptions.keypoint_sigma_rel``
    times scale)."""

    points: PointSet
    targets: Array
    weights: Array | None = None
    sigma: float | None = None


@dataclass(frozen=True)
class RefineOptions:
    """What :func:`refine` optimises and how (the module docstring justifies defaults).

    Objective
        ``track_sigma_rel``, ``track_huber`` (σ), ``track_outlier`` (σ, None: off),
        ``keypoint_sigma_rel``, ``closeness_rel``, ``smooth_cutoff_hz`` (None: no
        smoothness), ``lever_min_rel`` (shortest lever of a rotation, fraction of scale).
    Constraints
        ``contacts`` (use a contact schedule), ``contact`` (:class:`ContactOptions`),
        ``floor`` (height in m or "auto": estimated from the input's contact phases),
        ``floor_constraint``, ``joint_limits``, ``self_collision``,
        ``self_collision_margin_rel`` (detection distance, fraction of scale),
        ``self_collision_clearance`` (m), ``tolerance_rel`` (tolerance unit of point
        constraints, fraction of scale), ``anchors``: where a contact phase's planted
        point goes — "input" (its mean position in the input), "tracks" (its mean
        position after a first pass that follows the tracks without contact
        constraints; the input's own foot position may be the artifact) or "auto"
        ("tracks" when there are tracks).
    Solver
        ``window``/``overlap`` (frames; window None: one piece), ``solver``
        (:class:`SolverOptions`), ``reports`` (run the checks before and after),
        ``scale`` (m; default the model's), ``progress`` (tqdm over windows).
    """

    track_sigma_rel: float = 0.01
    track_huber: float | None = 2.0
    track_outlier: float | None = 3.0
    keypoint_sigma_rel: float = 0.01
    closeness_rel: float = 0.05
    smooth_cutoff_hz: float | None = 6.0
    lever_min_rel: float = 0.05
    contacts: bool = True
    contact: ContactOptions = field(default_factory=ContactOptions)
    floor: float | str = 0.0
    floor_constraint: bool = True
    joint_limits: bool = True
    self_collision: bool = True
    self_collision_margin_rel: float = 0.01
    self_collision_clearance: float = 5e-4
    tolerance_rel: float = 1e-3
    anchors: str = "auto"
    window: int | None = 64
    overlap: int = 16
    solver: SolverOptions = field(default_factory=SolverOptions)
    reports: bool = True
    scale: float | None = None
    progress: bool = False

    def __post_init__(self) -> None:
        for name in (
            "track_sigma_rel",
            "keypoint_sigma_rel",
            "closeness_rel",
            "lever_min_rel",
            "tolerance_rel",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError(f"RefineOptions.{name} must be > 0, got {v!r}")
        if self.smooth_cutoff_hz is not None and not self.smooth_cutoff_hz > 0:
            raise InputError(
                f"RefineOptions.smooth_cutoff_hz must be > 0 or None, got {self.smooth_cutoff_hz!r}"
            )
        if self.anchors not in ("auto", "input", "tracks"):
            raise InputError(
                f"RefineOptions.anchors must be 'auto', 'input' or 'tracks', got {self.anchors!r}"
            )
        if isinstance(self.floor, str) and self.floor != "auto":
            raise InputError(
                f"RefineOptions.floor must be a height in m or 'auto', got {self.floor!r}"
            )
        if self.window is not None and (not isinstance(self.window, int) or self.window < 8):
            raise InputError(
                f"RefineOptions.window must be an int >= 8 or None, got {self.window!r}"
            )
        if self.window is not None and not 2 < self.overlap < self.window // 2 + 1:
            raise InputError(
                f"RefineOptions.overlap must be in (2, window/2], got {self.overlap!r}"
            )

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in self.__dict__.items():
            out[k] = v.__dict__ if hasattr(v, "__dict__") else v
        return out


@dataclass(frozen=True, eq=False)
class RefineResult:
    """What :func:`refine` returns.

    Attributes
    ----------
    qpos : (T, nq) refined trajectory on the same model
    fps : frames per second
    objective_before, objective_after : {term: value} (sums of squared normalised
        residuals; see :mod:`retarget.terms`)
    violation_before, violation_after : {constraint: largest violation (m or rad)}
    solver : status, iterations, timings (s), counts, windows
    contacts : the contact schedule used (None without contacts)
    report_before, report_after : :class:`act_phys.report.Report` or None
    floor : floor height used, m
    scale : character scale used, m
    """

    qpos: Array
    fps: float
    objective_before: dict[str, float]
    objective_after: dict[str, float]
    violation_before: dict[str, float]
    violation_after: dict[str, float]
    solver: dict[str, Any]
    contacts: ContactSchedule | None
    report_before: Any = None
    report_after: Any = None
    floor: float = 0.0
    scale: float = 1.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the reports' summaries, not their series)."""
        out: dict[str, Any] = {
            "frames": int(self.qpos.shape[0]),
            "fps": self.fps,
            "floor_m": self.floor,
            "scale_m": self.scale,
            "objective_before": self.objective_before,
            "objective_after": self.objective_after,
            "violation_before": self.violation_before,
            "violation_after": self.violation_after,
            "solver": self.solver,
        }
        if self.contacts is not None:
            out["contacts"] = {
                "bodies": list(self.contacts.names),
                "contact_frames": [int(x) for x in self.contacts.in_contact.sum(axis=0)],
                "phases": len(self.contacts.phases()),
            }
        for name in ("report_before", "report_after"):
            r = getattr(self, name)
            if r is not None:
                out[name] = {k: v for k, v in r.summary.items()}
        return out


# =========================================================================== assembly


def _scale(model: mujoco.MjModel, scale: float | None) -> float:
    if scale is not None:
        if not (np.isfinite(scale) and scale > 0):
            raise InputError(f"scale must be a positive length in m, got {scale!r}")
        return float(scale)
    from act_phys.checks.base import model_scale

    return model_scale(model)


def _floor(
    model: mujoco.MjModel,
    qpos: Array,
    fps: float,
    floor: float | str,
    scale: float,
    opt: RefineOptions,
) -> float:
    if not isinstance(floor, str):
        return float(floor)
    from act_phys.checks.base import CheckContext
    from act_phys.checks.contact import lowest_geometry, physical_bodies, resolve_contact_bodies
    from act_phys.checks.ground import estimate_floor

    ctx = CheckContext(model, qpos, fps, scale=scale)
    bodies, _ = resolve_contact_bodies(model, None)
    ref = bodies if bodies.size else physical_bodies(model)
    if not ref.size:
        return 0.0
    return float(estimate_floor(lowest_geometry(ctx, ref).height, opt.contact.height_rel * scale))


def _track_term(
    model: mujoco.MjModel,
    qpos: Array,
    fps: float,
    tracks: Any,
    skin: Any,
    joint_map: Any,
    scale: float,
    opt: RefineOptions,
) -> tuple[PointTargets, Any]:
    if skin is None:
        raise InputError("tracks need their skin prior (skin=) to be tied to the body")
    T = qpos.shape[0]
    if tracks.num_frames != T:
        raise InputError(f"the tracks have {tracks.num_frames} frames, the motion {T}")
    if skin.num_tracks != tracks.num_tracks:
        raise InputError(
            f"the skin prior has {skin.num_tracks} tracks, the tracks {tracks.num_tracks}"
        )
    if joint_map is not None:
        body_ids = joint_map.body_ids(model)
    elif skin.num_joints == model.nbody - 1:
        body_ids = np.arange(1, model.nbody)
    else:
        raise InputError(
            f"the skin prior indexes {skin.num_joints} joints; pass joint_map= "
            "(mjcf.build(...).joint_map) to tie them to the model's bodies"
        )
    if skin.anchors is None:
        if joint_map is None:
            raise InputError(
                "the skin prior has no anchors and no joint_map= to estimate them with"
            )
        skin = skin.estimate_anchors(joint_map.to_motion(qpos, fps), tracks)
    pts = BlendedPoints.from_skin(skin, body_ids)
    term = PointTargets(
        pts,
        tracks.positions,
        tracks.weights(),
        sigma=opt.track_sigma_rel * scale,
        huber=opt.track_huber,
        outlier=opt.track_outlier,
        name="tracks",
    )
    return term, skin


def build_problem(
    model: mujoco.MjModel,
    qpos: ArrayLike,
    fps: float,
    *,
    tracks: Any = None,
    skin: Any = None,
    contacts: ContactSchedule | bool | None = None,
    joint_map: Any = None,
    keypoints: Keypoints | None = None,
    options: RefineOptions | None = None,
) -> tuple[Problem, dict[str, Any]]:
    """The :class:`~retarget.optimize.Problem` :func:`refine` solves, and what it was made
    of (``scale``, ``floor``, ``contacts``, ``skin`` with anchors, ``geometry``)."""
    opt = options if options is not None else RefineOptions()
    if not isinstance(model, mujoco.MjModel):
        raise InputError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
    q = np.asarray(qpos, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != model.nq:
        raise InputError(f"qpos must be (T, nq={model.nq}), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InputError(
            f"qpos is not finite at frame {int(np.argmax(~np.all(np.isfinite(q), axis=1)))}"
        )
    fps = float(fps)
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(f"fps must be positive, got {fps}")
    scale = _scale(model, opt.scale)
    floor = _floor(model, q, fps, opt.floor, scale, opt)
    tol = opt.tolerance_rel * scale

    terms: list[Term] = []
    info: dict[str, Any] = {"scale": scale, "floor": floor}
    if tracks is not None:
        term, skin = _track_term(model, q, fps, tracks, skin, joint_map, scale, opt)
        terms.append(term)
        info["skin"] = skin
    if keypoints is not None:
        kp = keypoints
        terms.append(
            PointTargets(
                BlendedPoints.from_pointset(kp.points),
                kp.targets,
                kp.weights,
                sigma=kp.sigma if kp.sigma is not None else opt.keypoint_sigma_rel * scale,
                huber=None,
                name="keypoints",
            )
        )
    lever = dof_levers(model, minimum=opt.lever_min_rel * scale)
    sig_c = opt.closeness_rel * scale / lever
    terms.append(Closeness(model, q, sig_c))
    if opt.smooth_cutoff_hz is not None and q.shape[0] >= 3:
        cut = min(opt.smooth_cutoff_hz, 0.45 * fps)
        terms.append(Smoothness(model, smoothness_sigma(sig_c, fps, cut)))

    cons: list[Constraint] = []
    geometry = GeometryPoints.from_model(model)
    info["geometry"] = geometry
    schedule: ContactSchedule | None = None
    if opt.contacts and contacts is not False:
        if isinstance(contacts, ContactSchedule):
            schedule = contacts
            if schedule.num_frames != q.shape[0]:
                raise InputError(
                    f"the contact schedule has {schedule.num_frames} frames, the motion {q.shape[0]}"
                )
        else:
            schedule = ContactSchedule.detect(
                model, q, fps, floor=floor, scale=scale, options=opt.contact
            )
        if len(schedule.bodies):
            cons.append(ContactConstraint(schedule, geometry, scale=tol))
    info["contacts"] = schedule
    if opt.floor_constraint and len(geometry):
        cons.append(FloorConstraint(geometry, floor, scale=tol))
    if opt.joint_limits and np.any(model.jnt_limited):
        cons.append(JointLimits(model, scale=1e-3))
    if opt.self_collision:
        cons.append(
            SelfCollision(
                model,
                margin=opt.self_collision_margin_rel * scale,
                clearance=opt.self_collision_clearance,
                scale=tol,
            )
        )
    return Problem(model, q, fps, tuple(terms), tuple(cons)), info


# =========================================================================== refine


def _check(
    model: mujoco.MjModel,
    qpos: Array,
    fps: float,
    tracks: Any,
    skin: Any,
    joint_map: Any,
    floor: float,
    scale: float,
    contacts: ContactSchedule | None,
) -> Any:
    from act_phys.checks import check

    bodies = None if contacts is None or not len(contacts.names) else list(contacts.names)
    kw: dict[str, Any] = {"floor": floor, "scale": scale, "contact_bodies": bodies}
    if tracks is not None and skin is not None and joint_map is not None:
        kw.update(tracks=tracks, skin=skin, joint_map=joint_map)
    return check(model, qpos, fps, **kw)


def refine(
    model: mujoco.MjModel,
    qpos: ArrayLike,
    fps: float,
    *,
    tracks: Any = None,
    skin: Any = None,
    contacts: ContactSchedule | bool | None = None,
    joint_map: Any = None,
    keypoints: Keypoints | None = None,
    init: ArrayLike | None = None,
    options: RefineOptions | None = None,
) -> RefineResult:
    """Repair ``qpos`` on ``model`` (see the module docstring).

    Parameters
    ----------
    model : mujoco.MjModel
    qpos : (T, nq) the motion to refine (the closeness reference)
    fps : frames per second
    tracks : :class:`act_phys.tracks.Tracks` (T frames), optional
    skin : :class:`act_phys.tracks.SkinPrior` of the tracks; without anchors they are
        estimated from ``qpos`` (needs ``joint_map``)
    contacts : a :class:`ContactSchedule`, ``False`` for none, or None to detect it on
        ``qpos`` (:meth:`ContactSchedule.detect`)
    joint_map : ``mjcf.JointMap`` of a built character (skeleton joint → body)
    keypoints : :class:`Keypoints` targets, optional
    init : (T, nq) starting trajectory (default ``qpos``)
    options : RefineOptions

    Returns
    -------
    RefineResult

    Raises
    ------
    InputError
        Mis-shaped or inconsistent inputs.
    SolverError
        The optimiser failed (status and last residuals attached).
    """
    opt = options if options is not None else RefineOptions()
    t0 = time.perf_counter()
    problem, info = build_problem(
        model,
        qpos,
        fps,
        tracks=tracks,
        skin=skin,
        contacts=contacts,
        joint_map=joint_map,
        keypoints=keypoints,
        options=opt,
    )
    setup = time.perf_counter() - t0
    q0 = problem.qpos if init is None else np.asarray(init, dtype=np.float64)
    obj_before, viol_before = evaluate(problem, q0)
    bar = None
    if opt.progress:
        from tqdm import tqdm

        bar = tqdm(desc="refine", unit="window", leave=False)

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.n = done
            bar.refresh()

    schedule: ContactSchedule | None = info["contacts"]
    anchors = opt.anchors
    if anchors == "auto":
        anchors = "tracks" if tracks is not None else "input"
    passes = []
    start = q0
    if anchors == "tracks" and schedule is not None and len(schedule.bodies) and tracks is not None:
        # Pass 1: follow the tracks without contact constraints; anchors from there.
        p1 = Problem(
            model,
            problem.qpos,
            problem.fps,
            problem.terms,
            tuple(c for c in problem.constraints if not isinstance(c, ContactConstraint)),
        )
        s1 = solve_windows(
            p1,
            start,
            window=opt.window,
            overlap=opt.overlap,
            options=replace(opt.solver, max_iterations=max(2, opt.solver.max_iterations // 2)),
            progress=progress,
        )
        passes.append(s1)
        schedule = schedule.with_anchors_from(model, s1.qpos)
        cons = tuple(
            ContactConstraint(schedule, c.geometry, scale=c.scale)
            if isinstance(c, ContactConstraint)
            else c
            for c in problem.constraints
        )
        problem = Problem(model, problem.qpos, problem.fps, problem.terms, cons)
        start = s1.qpos
    sol = solve_windows(
        problem,
        start,
        window=opt.window,
        overlap=opt.overlap,
        options=opt.solver,
        progress=progress,
    )
    passes.append(sol)
    if bar is not None:
        bar.close()
    stats: dict[str, Any] = {
        "status": sol.status,
        "iterations": int(sum(p.iterations for p in passes)),
        "passes": len(passes),
        "setup_s": setup,
    }
    for p in passes:
        for k, v in p.stats.items():
            stats[k] = stats.get(k, 0.0) + float(v)
    stats["solve_s"] = float(sum(p.stats.get("seconds", 0.0) for p in passes))
    stats["frames_per_s"] = (
        problem.num_frames / stats["solve_s"] if stats["solve_s"] > 0 else float("inf")
    )
    rb = ra = None
    if opt.reports:
        sk = info.get("skin", skin)
        rb = _check(
            model,
            problem.qpos,
            problem.fps,
            tracks,
            sk,
            joint_map,
            info["floor"],
            info["scale"],
            schedule,
        )
        ra = _check(
            model,
            sol.qpos,
            problem.fps,
            tracks,
            sk,
            joint_map,
            info["floor"],
            info["scale"],
            schedule,
        )
    return RefineResult(
        qpos=sol.qpos,
        fps=problem.fps,
        objective_before=obj_before,
        objective_after=sol.objective,
        violation_before=viol_before,
        violation_after=sol.violation,
        solver=stats,
        contacts=schedule,
        report_before=rb,
        report_after=ra,
        floor=info["floor"],
        scale=info["scale"],
    )
