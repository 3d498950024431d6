"""``refine``: repair a motion on its MuJoCo body and keep it on its tracks.

Given a qpos trajectory on a model (a character from ``mjcf.build`` or any MJCF), the
3D tracks and skin prior that drove it when there are any, and optionally keypoint
targets, :func:`refine` returns the closest motion that

- keeps every contact body planted during its contact phases (no foot skating) with its
  lowest geometry at the floor, and no geometry below the floor in any frame; with
  tracks, a body that turns about its planted point keeps its other far points a
  little above it, so that they do not scrape along the floor
  (:class:`retarget.constraints.PivotConstraint`);
- respects the joint ranges exactly (hinge/slide bounds, ball cones);
- has no self-penetration between the body pairs MuJoCo collides;
- follows the tracks (robustly: occluded points, noise and distractor tracks) and is
  smooth,

by whole-trajectory optimisation (:mod:`retarget.optimize`, windows of
:mod:`retarget.windows`), and reports the objective terms, solver statistics and the
checks (:func:`act_phys.check`) before and after.

Defaults (:class:`RefineOptions`), relative to the character's scale ``s`` (the
model's ``act_phys_scale``, about a leg length):

- tracks: σ = 0.01 s (1 cm on a 1 m character: a tracker's noise), Huber at 2σ per
  observation, per-track Geman–McClure weights at 3σ of a track's 25th-percentile
  residual over the clip (distractors follow no joint and lose their influence; an
  artifact over up to three quarters of the frames does not), where a track that keeps
  its distances to the other tracks on its body counts as agreeing
  (:meth:`retarget.terms.PointTargets.consensus_residuals`: a snake's tail bent into
  the floor in the frames its tracks were seen kept none of them, and refine left it
  there, 24 mm off its tracks against 9.7 now);
- closeness: nearly an L1 norm, the prior of a correction that is sparse: 0.01 s
  position-equivalent per dof (a joint's rotation scale is that over its lever,
  :func:`retarget.terms.dof_levers`, at most 0.01 rad so that small distal bodies are
  not spun to satisfy a constraint), to the input projected onto the joint ranges,
  with a Huber loss at 0.25σ. Within 0.25σ of the input (2.5 mm on a 1 m character) a
  dof is as stiff as one track, so noise of a track's size moves it little; beyond,
  the input pulls with a constant force, the one a least-squares closeness at 0.05 s
  pulls with 0.0625 s (62 mm) away, so that tracks that agree on a large correction
  win, and where the input is bent far from what its tracks agree on (a limb through
  the body or past its limit) its pull is bounded. It is the only pull where there
  are no tracks. Against that least-squares closeness (0.05 s, Huber at 2σ:
  :meth:`RefineOptions.least_squares`) on the benchmark it has a lower MPJPE to the
  ground truth on 39 of 40 rows (clean: fox 2.23 → 1.55 mm, horse 2.15 → 1.56, bird
  2.98 → 1.73; bird ``selfpen`` 8.91 → 5.74; higher on snake ``skate``, 1.54 → 2.02),
  meets the same goals and takes 0.74× the time over the rows; on the speed case (the
  1000-frame fox, sunk into the floor) it needs 1.1× the Gauss–Newton iterations (47
  against 42; IRLS converges linearly towards a kink), 99 frames/s against 106. A
  threshold of 0.75σ held the fox's limb in its body (``selfpen``
  22 mm); 0.005 s at 0.125σ broke the CMU ``selfpen`` track goal. With tracks, where
  the input is past a joint's range, that joint's closeness scale is 10× wider
  (``closeness_past_range``): the reference there is the input projected onto the
  range, a guess (a ball joint's projection keeps the artifact's axis; the
  benchmark's bird foot twisted past its cone ended 0.3–0.8 rad from its ground
  truth). On the benchmark: horse ``limit`` 2.27 → 1.96 mm, snake ``limit`` 2.64 →
  1.44, CMU ``selfpen`` 2.05 → 0.96; fox ``selfpen`` 6.92 → 7.30 (3× and 30× were
  no better over the rows). Where the input may be trusted instead (it agrees with
  its tracks to within their noise, does not jitter and is inside its ranges: where
  the smoothness keeps its accelerations, :func:`retarget.terms.smoothness_target`),
  the closeness is stiffer (``closeness_trusted``): there the tracks' noise is all
  they would move it by. On the benchmark the clean rows' MPJPE fell by a quarter to a
  half at 3× (fox 1.19 → 0.75 mm, spider 1.24 → 0.63), and horse ``selfpen`` and bird
  ``float`` met their goals; at 10× fox 0.75 → 0.47, horse 1.15 → 0.87, and CMU
  ``skate`` met its goal; at 20× snake ``skate`` then missed its track goal. With the
  strict test below and the held-contact rule, 20× (the default) lowered 35 of the 40
  rows again (horse ``clean`` 0.60 → 0.49 mm, spider 0.22 → 0.12, snake 0.36 → 0.17)
  and horse and spider ``skate`` met their goals (0.78 → 0.65 mm against an input's
  0.69, 0.30 → 0.21 against 0.24); the floating rows rose (fox 1.04 → 1.08, horse 1.16
  → 1.28), and snake ``skate`` 3.01 → 3.52 (its track goal still met). At 40× fox
  ``float`` 1.49 mm and snake ``skate`` missed its track goal. The cost: where the
  contact rows must move an input its tracks agree with everywhere (the horse's
  walk through the CLI, which skates by construction) the solver stalled, with track
  error 21.59 → 22.51 mm and jerk 701 → 663 rad/s³. Without
  the jitter test in the mask, the jittered rows' jerk doubled (fox 704 → 1292
  rad/s³). A stiff closeness holds whatever the mask lets through, so the mask is
  also judged by the strict agreement test (:func:`input_agrees`): the snake whose
  dragged tail the plain test let agree, 4.55 → 3.01 mm. Where a held contact phase
  plants a point more than the tracks' σ horizontally from where the input has it,
  the limb's joints lose the stiff closeness within 0.2 s of those frames
  (``closeness_held``, :func:`held_corrections`): the contact rows move the limb
  there, and the stiff closeness had squeezed that correction into the frames that
  need it, the smoothness being no stiffer. On the benchmark fox ``skate`` 0.70 →
  0.52 mm (its input 0.68), horse ``clean`` 0.87 → 0.79, horse ``skate`` 1.07 → 0.93;
  fox ``float`` 0.89 → 1.03 (an ankle planted 22–26 mm from the input in two frames);
  the horse's walk through the CLI, which skates by construction, jerk 768 → 701
  rad/s³ (tried instead on that walk, a smoothness 2× and 3.16× stiffer where the
  closeness is: jerk 736 and 729, track error 22.4 and 22.5 mm against 21.9);
- smoothness: a second-order low pass at 6 Hz of each dof relative to its data weight
  (the diagonal of the tracks' and a least-squares closeness' Gauss–Newton Hessian at
  0.05 s, :func:`data_weight`, ``smooth_closeness_rel``; relative to the stiff sparse
  closeness it over-smoothed: fox clean jerk 309 → 217 rad/s³, the ground truth's
  317, fox ``float`` MPJPE 3.8 → 8.6 mm): gait content is below 5 Hz, capture jitter
  and track noise above; 4 Hz fought the contact phases' onsets in the benchmark. It
  penalises the departure from the input's own accelerations
  (:func:`retarget.terms.smoothness_target`), not the accelerations themselves, so
  that what it smooths is the correction: a quadratic low pass takes 7 % off a 3 Hz
  swing, and the benchmark's fox ground truth refined with exact tracks moved 3.2 mm
  for it (0.28 mm now). With tracks, the accelerations as they are, not low-passed:
  a low-passed target took a landing foot's content above the cut-off away (the
  bird's feet 20–35 mm off at every step); without tracks, nothing corroborates that
  content, and they are low-passed at the cut-off. Where the input jitters (over the
  jitter test's one-second window), disagrees with its tracks (:func:`input_agrees`)
  or is past a joint's range, its accelerations are no target (with tracks in those
  frames and the one either side; without, over the second around them);
- contacts detected on the input (:meth:`ContactSchedule.detect`), planted points
  moved by their limb's tracks (:func:`anchors_from_tracks`) where the shift stands
  out of the tracks' noise (``anchor_min_z``: three standard errors; a paw's one or two
  noisy tracks moved its planted point 1–3 mm, and the fox's clean row 1.59 → 1.19 mm
  MPJPE without those shifts), one shift for each chain
  of phases that hand over within one contact (heel, then toe), so that the hand-overs
  stay where detection put them (per-phase shifts made a dragged fox paw jump at each
  one: 0.76 mm/frame of skating left, against 0.08 with one shift per chain); a
  chain is planted where it stands (:func:`retarget.constraints.chain_shift`), and
  the phases at its ends that still land or already lift off are not planted
  (``ContactOptions.landing_factor``: a horse hoof was moved 31–55 mm in them), nor
  the frames at a chain's ends in which the point is still arriving or already
  leaving (``ContactOptions.arrival_factor``: a hoof within the contact height for two
  frames before it lands, at 280–300 mm/frame, made the slide test let its whole
  stance go);
- without tracks, a character lying on the floor (a contact group longer than half
  its scale, ``slide_lying_rel``: a snake's belly) keeps the slides its input shows
  (:func:`slides_from_input`): holding every phase of the benchmark's snake, whose
  belly slides at 52 mm/frame, left it 357 mm from its ground truth (0.18 mm now); a
  character on limb ends has every phase held, a slide being an artifact there;
- constraint tolerance unit 1e-3 s (1 mm) and 1e-3 rad; self-collision pairs detected
  within max(0.01 s, 5 mm) and held 0.5 mm apart;
- the solve starts from the input with its root raised, per frame, by how far the
  body is sunk into the floor (the median depth of its limb ends in contact,
  :func:`lifted`, ``lift_start``): from the input itself the first linearisation met
  the floor rows partly by bending short-levered ankles, which the closeness took
  iterations to undo (the speed case with :meth:`RefineOptions.least_squares`: 54 →
  42 Gauss–Newton iterations);
- windows of 64 frames overlapping by 16 (:mod:`retarget.windows`), two chains of them
  solved at once on two cores;
- an input sunk far into the floor (``redetect_depth_rel``) has its contacts detected
  after a first pass without contacts; with tracks, on the input's own frames where
  it is not sunk below the contact height and agrees with its tracks, and on the first
  pass's elsewhere (:func:`detection_reference`): detected on the noisy first pass
  everywhere, the bird's toe was planted while still landing, 30–39 mm from its
  ground truth, in frames its artifact never touched (bird ``limit`` 2.60 → 2.37 mm
  in a run with the anchor test and without the looser closeness);
- an input whose bodies already interpenetrate is first refined without the
  self-collision constraint (the tracks pull the limb out; held apart from the start
  it could not pass the bodies in its way), then with it from there, the tracks'
  outlier weights judged again on the first pass's result (:func:`rejudged`: the
  bird's leg driven into its hips ended 40 mm from its four tracks, MPJPE 10.90 →
  10.65 mm).

:meth:`RefineOptions.least_squares` gives the least-squares closeness above (the
default before this one; robot retargeting uses it).
"""

from __future__ import annotations

import time
import warnings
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
    PivotConstraint,
    PivotPoints,
    SelfCollision,
)
from retarget.kinematics import PointSet
from retarget.optimize import (
    Constraint,
    Frames,
    Problem,
    Solution,
    SolverOptions,
    Sweep,
    Tangent,
    Term,
    worst_violation,
)
from retarget.terms import (
    BlendedPoints,
    Closeness,
    PointTargets,
    Smoothness,
    dof_levers,
    smoothness_sigma,
    smoothness_target,
)
from retarget.windows import evaluate, solve_windows

__all__ = [
    "Keypoints",
    "RefineOptions",
    "RefineResult",
    "anchors_from_tracks",
    "build_problem",
    "data_weight",
    "detection_reference",
    "group_spans",
    "lifted",
    "refine",
    "rejudged",
    "released_where_disagreeing",
    "slides_from_input",
    "slides_from_tracks",
]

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
        ``keypoint_sigma_rel``, ``closeness_rel``, ``closeness_max_rad`` (largest
        rotation scale of the closeness term), ``closeness_huber`` (σ, None: least
        squares; bounds the input's pull so that many tracks that agree win over an
        input bent far from them), ``closeness_past_range`` (with tracks, where the
        input is past a joint's range the closeness scale of that joint's dofs is this
        many times larger: the reference there is the input projected onto the range,
        a guess; None: as elsewhere), ``closeness_trusted`` (with tracks and
        ``smooth_relative``, where the input may be trusted, the closeness scale is this
        many times smaller: where it agrees with its tracks to within their noise, does
        not jitter and is inside its joint ranges, the mask of
        :func:`retarget.terms.smoothness_target`, and passes the strict agreement test,
        :func:`input_agrees` with ``strict``; None: as elsewhere), ``closeness_held``
        (with tracks, σ of the tracks, ``track_sigma_rel`` times scale: where a held
        contact phase plants a point more than this far, horizontally, from where the
        input has it, or where a phase put at the floor has its point more than this
        far above or below it for 3 frames or more, beyond the body's as a whole, the
        joints of its limb lose the trusted closeness within
        ``closeness_held_s`` seconds of those frames, :func:`held_corrections`; the
        contact rows will move the limb there, and a stiff closeness squeezed that
        correction into the frames it must be made in; None: never),
        ``smooth_cutoff_hz`` (None: no
        smoothness), ``smooth_closeness_rel`` (None: the smoothness is relative to the
        closeness itself, as :meth:`least_squares` sets; a scale: to a least-squares
        closeness at that scale, its rotations capped at ``closeness_max_rad`` times it
        over ``closeness_rel``), ``smooth_relative`` (the smoothness term penalises second
        differences relative to the input's own,
        :func:`retarget.terms.smoothness_target`, so that what is smoothed is the
        correction, not the motion; dropped where the input jitters, disagrees with
        its tracks, :func:`input_agrees`, or is past a joint's range;
        a refinement that ends with a constraint violated is redone without it and
        the better kept; False: relative to zero),
        ``lever_min_rel`` (shortest lever of a rotation, fraction of scale).
    Constraints
        ``contacts`` (use a contact schedule), ``contact`` (:class:`ContactOptions`),
        ``floor`` (height in m or "auto": estimated from the input's contact phases),
        ``floor_constraint``, ``joint_limits``, ``self_collision``,
        ``self_collision_margin_rel`` (detection distance, fraction of scale),
        ``self_collision_clearance`` (m), ``tolerance_rel`` (tolerance unit of point
        constraints, fraction of scale), ``anchors``: where a contact phase's planted
        point goes — "input" (its mean position in the input), "tracks" (that moved by
        its limb's tracks, :func:`anchors_from_tracks`; the input's own foot position
        may be the artifact) or "auto" ("tracks" when there are tracks);
        ``anchor_min_z``: with "tracks", a chain is moved only when its tracks' shift
        is this many standard errors from zero (None: always);
        ``release_disagreeing``: with tracks, a held chain of contact phases whose limb
        disagrees with its tracks in every one of its frames is let go (its contact rows
        dropped, the floor inequality kept; :func:`released_where_disagreeing`: a limb
        bent past its range down to the floor);
        ``slide_from_tracks``: with tracks, a phase whose tracks show its planted point
        sliding faster than the checks' skate speed, or carried further than
        ``slide_travel_rel`` (fraction of scale, None: speed only), drops its contact
        rows (the floor inequality stays)
        (:func:`slides_from_tracks`: a snake slides on its belly; skating the tracks
        themselves show is followed, not removed); ``slide_lying_rel``: without tracks, a
        character with a contact group that spans more than this fraction of scale
        along its body lies on the floor (a snake's belly; a foot spans 0.05–0.24) and
        moves by sliding: its phases whose planted point slides in the input itself
        (the same test) are not held (:func:`slides_from_input`); a character on limb
        ends has every phase held, its slides being artifacts. None: every phase
        held; ``redetect_depth_rel`` (fraction of scale, None: never): an input whose
        geometry sinks deeper than this below the floor has its contacts detected on a
        first pass without contacts (that follows the tracks, when there are any), not
        on the input itself.
    Solver
        ``optimize_slides``: the slide joints ``mjcf.build`` adds (``<body>_tx/_ty/_tz``)
        carry a character's animated bone translations (squash and stretch); by default
        (None) those keep the input's values and are left out of the optimisation (the
        linear algebra is cubic in the free dofs), while any other slide joint (a
        robot's prismatic joint) is optimised. True/False: all slides or none.
        ``lift_start``: without ``init``, the solve starts from the input with its root
        raised, per frame, by how far the body is sunk into the floor (:func:`lifted`);
        the closeness is still to the input.
        ``window``/``overlap`` (frames; window None: one piece), ``solver``
        (:class:`SolverOptions`), ``tracks_ftol`` (with tracks, the solver's ``ftol``
        is raised to this; None: ``solver.ftol`` always. On the benchmark's speed case,
        1000 frames in 21 windows, the solver's 1e-3 took a fifth iteration in most
        windows for the last 0.5 % of the merit: 98 iterations against 73 at 5e-3,
        while the 40 rows with tracks moved by 0.11 mm MPJPE at most, fox ``selfpen``
        6.57 → 6.68. Without tracks the late iterations still matter: at 5e-3 fox
        ``jitter`` ended 34.7 mm from the ground truth against 30.9), ``workers``
        (chains of windows solved at once in
        threads; None: one per core, at most 2), ``reports`` (run the checks before
        and after),
        ``scale`` (m; default the model's), ``progress`` (tqdm over windows).
    """

    track_sigma_rel: float = 0.01
    track_huber: float | None = 2.0
    track_outlier: float | None = 3.0
    keypoint_sigma_rel: float = 0.01
    closeness_rel: float = 0.01
    closeness_max_rad: float = 0.01
    closeness_huber: float | None = 0.25
    closeness_past_range: float | None = 10.0
    closeness_trusted: float | None = 20.0
    closeness_held: float | None = 1.0
    closeness_held_s: float = 0.2
    smooth_cutoff_hz: float | None = 6.0
    smooth_closeness_rel: float | None = 0.05
    smooth_relative: bool = True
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
    anchor_min_z: float | None = 3.0
    release_disagreeing: bool = True
    slide_from_tracks: bool = True
    slide_travel_rel: float | None = 0.02
    slide_lying_rel: float | None = 0.5
    redetect_depth_rel: float | None = 0.1
    optimize_slides: bool | None = None
    lift_start: bool = True
    window: int | None = 64
    overlap: int = 16
    workers: int | None = None
    solver: SolverOptions = field(default_factory=SolverOptions)
    tracks_ftol: float | None = 5e-3
    reports: bool = True
    scale: float | None = None
    progress: bool = False

    def __post_init__(self) -> None:
        for name in (
            "track_sigma_rel",
            "keypoint_sigma_rel",
            "closeness_rel",
            "closeness_max_rad",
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
        for name in (
            "slide_travel_rel",
            "slide_lying_rel",
            "redetect_depth_rel",
            "smooth_closeness_rel",
            "anchor_min_z",
            "closeness_past_range",
            "closeness_trusted",
            "closeness_held",
            "tracks_ftol",
        ):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError(f"RefineOptions.{name} must be > 0 or None, got {v!r}")
        if not (np.isfinite(self.closeness_held_s) and self.closeness_held_s >= 0):
            raise InputError(
                f"RefineOptions.closeness_held_s must be >= 0 s, got {self.closeness_held_s!r}"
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
        if self.workers is not None and (not isinstance(self.workers, int) or self.workers < 1):
            raise InputError(
                f"RefineOptions.workers must be an int >= 1 or None, got {self.workers!r}"
            )
        if self.window is not None and not 2 < self.overlap < self.window // 2 + 1:
            raise InputError(
                f"RefineOptions.overlap must be in (2, window/2], got {self.overlap!r}"
            )

    @classmethod
    def least_squares(cls, **overrides: Any) -> RefineOptions:
        """Options with the least-squares-like closeness (module docstring): 0.05 s,
        Huber at 2σ, the smoothness relative to it. On the benchmark: higher MPJPE to
        the ground truth than the default on 39 of 40 rows, 1.35× the time over them,
        0.93× the solve time on the 1000-frame speed case. ``overrides`` set any
        other field."""
        base: dict[str, Any] = {
            "closeness_rel": 0.05,
            "closeness_max_rad": 0.05,
            "closeness_huber": 2.0,
            "smooth_closeness_rel": None,
            "closeness_trusted": None,
        }
        return cls(**{**base, **overrides})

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
    solver : status, iterations, timings (s), counts, windows (``restorations``:
        windows whose solve stopped with a constraint violated and was continued,
        ``relaxations``: of those, solved again without the smoothness target,
        ``closeness_loosened``: (frame, dof) entries whose stiff closeness a held
        contact took away, :func:`held_corrections`,
        :func:`retarget.optimize.solve`; ``seam_repairs``: window seams whose blend
        violated a constraint and were solved again, :func:`retarget.windows.repair_seams`;
        ``smooth_relative_dropped``: the whole refinement was redone without it,
        ``RefineOptions.smooth_relative``)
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
                "sliding_phases": sum(
                    not self.contacts.hold[a, b]  # type: ignore[index]
                    for b, a, _ in self.contacts.phases()
                ),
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
        rigid_consensus=True,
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
    # A rotation's scale is the position scale over its lever, but at most
    # closeness_max_rad: a small distal body (a toe, an ear tip) would otherwise be
    # nearly free, and the constraints would happily spin it instead of moving the limb.
    rot = lever != 1.0

    def closeness_sigma(rel: float) -> Array:
        s = rel * scale / lever
        # The ratio first: rel / rel is exactly 1, while max_rad · rel / rel is not
        # max_rad in floating point (0.05000000000000001), and the benchmark's rows
        # move with such perturbations.
        s[rot] = np.minimum(s[rot], opt.closeness_max_rad * (rel / opt.closeness_rel))
        return s

    sig_c = closeness_sigma(opt.closeness_rel)
    # The closeness reference is the input projected onto the joint ranges: a joint past
    # its limit is an artifact to remove, not a pose to stay close to.
    ref = JointLimits(model).project(q) if opt.joint_limits and np.any(model.jnt_limited) else q
    # (T, nv) the dofs of joints the projection moved: past their range in the input.
    past = np.abs(Tangent(model).difference(q, ref)) > 1e-9 if ref is not q else None
    factor = opt.closeness_past_range
    if factor is not None and tracks is not None and past is not None and past.any():
        # There the projection is only a guess (a ball joint's keeps the artifact's
        # axis, and may lie a radian from the true pose): the tracks decide.
        sig_c = np.where(past, sig_c[None, :] * factor, sig_c[None, :])
    track_term = _tracks_in(terms)
    cut = None
    if opt.smooth_cutoff_hz is not None and q.shape[0] >= 3:
        cut = min(opt.smooth_cutoff_hz, 0.45 * fps)
    target = None
    trusted = None
    at_q: Frames | None = None  # kinematics of the input, once needed
    if cut is not None and opt.smooth_relative:
        keep = None
        if track_term is not None:
            at_q = _frames_at(model, q)
            keep = input_agrees(model, q, fps, track_term, frames=at_q)
        if past is not None:
            # A joint the projection moved was past its range: an artifact there.
            keep = ~past if keep is None else keep & ~past
        trusted = np.zeros((q.shape[0], model.nv), bool)
        # Without tracks nothing corroborates the input's sharp content (jitter the
        # jitter test misses would be kept): its accelerations low-passed instead.
        target = smoothness_target(
            model,
            ref,
            fps,
            cut,
            keep=keep,
            filtered=track_term is None,
            trusted_out=trusted,
            keep_frames=None if track_term is None else 3,
        )
    stiff = opt.closeness_trusted
    if stiff is not None and track_term is not None and trusted is not None and trusted.any():
        # Where the input agrees with its tracks to within their noise, does not jitter
        # and is inside its ranges, the tracks' noise is all they would move it by.
        # Judged more strictly than the smoothness target's mask: a stiff closeness
        # holds whatever it is given (input_agrees, strict).
        agrees = input_agrees(model, q, fps, track_term, strict=True, frames=at_q)
        info["agrees_strict"] = agrees  # refine's anchors read it too
        trusted = trusted & agrees
        sig_c = np.where(trusted, np.broadcast_to(sig_c, trusted.shape) / stiff, sig_c)
        info["trusted"] = trusted  # (T, nv): where the closeness is stiffer
    data_terms = list(terms)
    terms.append(Closeness(model, ref, sig_c, huber=opt.closeness_huber))
    if cut is not None:
        # Each dof is low-passed at the cut-off relative to everything that pulls it
        # (tracks, keypoints, closeness): the data weight per dof is the diagonal of
        # their Gauss–Newton Hessian at the input, so tracks' noise is filtered as
        # much as the input's own jitter. With smooth_closeness_rel the closeness
        # counts as least squares at that scale: a sparse one is stiff only within its
        # Huber threshold of the input, which a correction leaves.
        if opt.smooth_closeness_rel is None:
            w = data_weight(model, q, terms)
        else:
            smooth_close = Closeness(model, ref, closeness_sigma(opt.smooth_closeness_rel))
            w = data_weight(model, q, [*data_terms, smooth_close])
        terms.append(Smoothness(model, smoothness_sigma(1.0 / np.sqrt(w), fps, cut), target=target))

    cons: list[Constraint] = []
    geometry = GeometryPoints.from_model(model)
    info["geometry"] = geometry
    schedule: ContactSchedule | None = None
    if opt.contacts and contacts is not False:
        if isinstance(contacts, ContactSchedule):
            schedule = contacts
            if schedule.num_frames != q.shape[0]:
                raise InputError(
                    f"the contact schedule has {schedule.num_frames} frames, "
                    f"the motion {q.shape[0]}"
                )
        else:
            schedule = ContactSchedule.detect(
                model, q, fps, floor=floor, scale=scale, options=opt.contact
            )
        if len(schedule.bodies):
            lift = opt.contact.pivot_lift_rel
            pivot = None
            # With tracks only: without them the closeness alone decides how the lift
            # is made, and it moved whole bodies for it (clean fox 0.47 -> 1.16 mm
            # MPJPE, horse 1.80 -> 2.54, with no goal gained).
            if lift is not None and tracks is not None:
                pivot = PivotPoints.select(
                    schedule,
                    geometry,
                    Sweep(model, threads=1)(q, jac=False),
                    lift=lift * scale,
                    lever=opt.contact.pivot_lever_rel * scale,
                    step=opt.contact.pivot_speed_rel * scale / fps,
                    ramp=max(1, round(0.1 * fps)),  # 0.1 s
                )
            contact = ContactConstraint(schedule, geometry, scale=tol, pivot=pivot)
            cons.append(contact)
            if pivot is not None:  # with no points yet: the schedule may change
                cons.append(PivotConstraint(contact))
    info["contacts"] = schedule
    if opt.floor_constraint and len(geometry):
        cons.append(FloorConstraint(geometry, floor, scale=tol))
    if opt.joint_limits and np.any(model.jnt_limited):
        cons.append(JointLimits(model, scale=1e-3))
    if opt.self_collision:
        cons.append(
            SelfCollision(
                model,
                # Pairs must stay detected once pushed to the clearance, or the closeness
                # would pull them back in at the next linearisation.
                margin=max(
                    opt.self_collision_margin_rel * scale, 4.0 * opt.self_collision_clearance, 0.005
                ),
                clearance=opt.self_collision_clearance,
                scale=tol,
            )
        )
    frozen = np.zeros(model.nv, bool)
    if opt.optimize_slides is not True:
        built = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, "act_phys_scale") >= 0
        for j in np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_SLIDE):
            name = model.joint(int(j)).name or ""
            bone = built and name.endswith(("_tx", "_ty", "_tz"))
            if opt.optimize_slides is False or bone:
                frozen[int(model.jnt_dofadr[j])] = True
    problem = Problem(model, q, fps, tuple(terms), tuple(cons), frozen=frozen)
    # Per-track robust weights from the whole clip at the input, shared by all windows
    # (so every window and every report evaluates the same objective).
    fr = at_q if at_q is not None else _frames_at(model, q)
    for t in problem.terms:
        t.prepare(fr)
    return problem, info


def rejudged(problem: Problem, qpos: Array) -> Problem:
    """``problem`` with its track term's per-track outlier weights judged again at
    ``qpos`` (T, nq): each the larger of its weight at the input and at ``qpos``
    (:meth:`retarget.terms.PointTargets.track_weights`)."""
    fr = _frames_at(problem.model, qpos)
    terms = []
    for t in problem.terms:
        if isinstance(t, PointTargets) and t.name == "tracks" and t.track_weight is not None:
            t = t.with_track_weight(np.maximum(t.track_weight, t.track_weights(fr)))
        terms.append(t)
    return replace(problem, terms=tuple(terms))


def lifted(
    model: mujoco.MjModel,
    qpos: Array,
    geometry: GeometryPoints,
    floor: float,
    contacts: ContactSchedule | None = None,
) -> Array:
    """(T, nq) ``qpos`` with its free root raised, per frame, by how far the body is
    sunk below ``floor`` (m); ``qpos`` itself when the model has no single free joint
    at the world, or nothing is sunk by more than a micrometre.

    How far the body is sunk: with ``contacts``, the median over the limb ends in
    contact at that frame (the groups of :attr:`ContactSchedule.in_contact`) of their
    depths below the floor, 0 where none is in contact: one limb poked into the floor
    among others that stand lifts nothing (they would float), a foot landing or lifting
    off does not hold back a body sunk on its other feet. Without, the depth of the
    lowest geometry point.

    :func:`refine` starts the solve here: a body sunk into the floor is most cheaply
    lifted whole, and from the input itself the first linearisation of the floor rows
    met them partly by bending short-levered ankles and toes, which the closeness then
    took iterations to undo."""
    free = [
        int(j)
        for j in np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE)
        if int(model.body_parentid[int(model.jnt_bodyid[j])]) == 0
    ]
    if len(free) != 1 or not len(geometry):
        return qpos
    low = geometry.lowest(_frames_at(model, qpos))  # (T, G)
    if contacts is not None and len(contacts.bodies):
        group = np.asarray(contacts.group)
        depths = []
        for k in np.unique(group):
            members = np.flatnonzero(group == k)
            cols = np.isin(geometry.body, contacts.bodies[members])
            if cols.any():
                d = floor - low[:, cols].min(axis=1)
                depths.append(np.where(contacts.in_contact[:, members].any(axis=1), d, np.nan))
        if not depths:
            return qpos
        D = np.stack(depths, axis=1)  # (T, groups), NaN where not in contact
        depth = np.nan_to_num(_nanmedian_rows(D), nan=0.0)
    else:
        depth = floor - low.min(axis=1)
    # Depths of a micrometre or less are feet on the floor to rounding: lifting by them
    # would only move the solver's path.
    depth = np.where(depth > 1e-6, depth, 0.0)
    if not np.any(depth > 0):
        return qpos
    out = qpos.copy()
    out[:, int(model.jnt_qposadr[free[0]]) + 2] += depth
    return out


def _frames_at(model: mujoco.MjModel, qpos: ArrayLike, jac: bool = False) -> Frames:
    """Kinematics of ``qpos`` (T, nq) by a one-off single-threaded sweep."""
    sw = Sweep(model, threads=1)
    try:
        return sw(np.asarray(qpos, dtype=np.float64), jac=jac)
    finally:
        sw.close()


#: How far (in the tracks' σ) the median track on a dof's subtree may be from the input
#: for the input's accelerations to be kept as the smoothness target there.
AGREE_SIGMAS = 2.0
#: ... or this many times the tracks' median residual over the clip, if that is more:
#: the noise actually in the tracks, when it is not small against σ.
AGREE_NOISE = 2.0
#: Length of the moving median over the frames of each subtree's median residual, s:
#: a limb bent away stays bent over frames, a noisy track does not.
AGREE_WINDOW_S = 1.0 / 6.0


def input_agrees(
    model: mujoco.MjModel,
    qpos: Array,
    fps: float,
    tracks: PointTargets,
    sigmas: float = AGREE_SIGMAS,
    *,
    strict: bool = False,
    frames: Frames | None = None,
) -> NDArray[np.bool_]:
    """(T, nv) where the input agrees with its tracks: dof ``j`` at frame ``t`` is False
    when the median residual norm of the observed tracks whose dominant body lies in the
    subtree of ``j``'s body, itself the median over :data:`AGREE_WINDOW_S` of frames
    around ``t``, exceeds ``sigmas`` σ or :data:`AGREE_NOISE` times the median residual
    norm of all observed tracks over the clip, whichever is more (True where no track
    there is seen).

    ``strict``: the test of the stiffer closeness (``RefineOptions.closeness_trusted``).
    The noise is :meth:`retarget.terms.PointTargets.noise_level` where that is less
    than the median residual, which an artifact over much of the clip inflates (the
    benchmark's snake with its tail dragged: 3.13 σ, against 0.80 on the clean clip,
    so the dragged tail agreed and the stiff closeness held it, 4.55 mm MPJPE against
    3.01 with this). And each frame's residuals are taken less their median vector
    over all seen tracks: a body offset as a whole (floating) is its root
    translation's artifact, not its joints', whose stiff closeness the floating rows
    keep (fox ``float`` 1.46 mm without this part, 0.89 with it); the translation dofs
    of a free joint are True (the plain test judges them).

    ``frames``: the kinematics of ``qpos``, when the caller has them.

    A median over the subtree, so that one limb bent away (its tracks disagree) marks
    its own joints and not its ancestors', whose subtrees hold mostly tracks that agree.
    The smoothness target (:func:`retarget.terms.smoothness_target`) is dropped where
    this is False: on the snake's joint-limit artifact, keeping the bent input's
    accelerations as a target held the refined body 19 mm under the floor. A median
    over frames and a threshold that is at least twice the tracks' own noise, so that
    the noise of the one or two tracks on a small limb does not mark it: on the bird,
    whose σ (4.9 mm) is under its tracks' 5 mm of noise, a fixed 2σ marked a leg
    every few frames, and, widened over the target's one-second window, dropped the
    target on half the clean clip's dofs; its feet then landed 36–54 mm off."""
    fr = frames if frames is not None else _frames_at(model, qpos)
    T = qpos.shape[0]
    r = tracks.residual_norms(fr)  # (T, K), 0 where unseen
    seen = tracks.weights > 0
    if tracks.track_weight is not None:
        seen = seen & (tracks.track_weight[None, :] >= 0.5)
    dom = tracks.dominant_bodies()
    body_ok = np.ones((T, model.nbody), dtype=bool)
    if not np.any(seen):
        return body_ok[:, model.dof_bodyid]
    noise = float(np.median(r[seen]))
    if strict:
        pairs = tracks.noise_level(fr)
        if pairs is not None:
            noise = min(noise, pairs)
        rv = (tracks.targets - tracks.points.positions(fr)) / tracks.sigma
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # frames with no track seen
            offset = np.nan_to_num(np.nanmedian(np.where(seen[..., None], rv, np.nan), axis=1))
        r = np.linalg.norm(rv - offset[:, None], axis=-1) * (tracks.weights > 0)
    threshold = max(float(sigmas), AGREE_NOISE * noise)
    # Tracks in each body's subtree: a body's own, then its children's added bottom-up
    # (MuJoCo numbers a parent before its children).
    sub = [set(np.flatnonzero(dom == b).tolist()) for b in range(model.nbody)]
    for b in range(model.nbody - 1, 0, -1):
        sub[int(model.body_parentid[b])] |= sub[b]
    rm = np.where(seen, r, np.nan)
    half = max(1, round(AGREE_WINDOW_S * fps / 2.0))
    for b in range(1, model.nbody):
        if not sub[b]:
            continue
        cols = rm[:, sorted(sub[b])]
        med = _nanmedian_rows(cols)  # (T,), NaN where none is seen
        body_ok[:, b] = ~(_moving_nanmedian(med, half) > threshold)
    out = body_ok[:, model.dof_bodyid]
    if strict:
        for j in np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE):
            a = int(model.jnt_dofadr[j])
            out[:, a : a + 3] = True
    return out


def _tracks_in(terms: Any) -> PointTargets | None:
    """The track term among ``terms`` (None without tracks)."""
    return next((t for t in terms if isinstance(t, PointTargets) and t.name == "tracks"), None)


def detection_reference(
    model: mujoco.MjModel,
    qpos: Array,
    first: Array,
    fps: float,
    tracks: PointTargets,
    geometry: GeometryPoints,
    floor: float,
    depth: float,
    *,
    lowest: Array | None = None,
) -> Array:
    """(T, nq) the pose to detect contacts on after a first pass without contacts
    (``first``, (T, nq)) of an input ``qpos`` sunk deep into the floor: the input's
    own frames where it can be trusted, the first pass's elsewhere.

    A frame of the input is trusted where none of its geometry is more than ``depth``
    (m; refine passes the contact height) below ``floor`` and every dof agrees with
    its tracks (:func:`input_agrees`); the first pass's frames replace the others and
    one frame either side of them (detection reads velocities by central
    differences). The first pass follows the tracks' noise: on the benchmark's bird
    whose left foot was twisted past its range for 40 frames, contacts detected on it
    everywhere planted a toe still landing at 9 mm/frame in frames the artifact never
    touched, and the foot ended 30–39 mm from the ground truth there.

    ``lowest``: ``geometry.lowest`` at ``qpos`` (T, G), when the caller has it."""
    if lowest is None:
        lowest = geometry.lowest(_frames_at(model, qpos))
    low = lowest.min(axis=1)
    bad = floor - low > depth
    bad |= ~input_agrees(model, qpos, fps, tracks).all(axis=1)
    bad = np.convolve(bad.astype(float), np.ones(3), "same") > 0
    return np.where(bad[:, None], first, qpos)


def _nanmedian_rows(a: Array) -> Array:
    """Median of each row over its finite entries, NaN for a row with none."""
    out = np.full(a.shape[0], np.nan)
    has = np.any(np.isfinite(a), axis=1)
    if np.any(has):
        out[has] = np.nanmedian(a[has], axis=1)
    return out


def _moving_nanmedian(x: Array, half: int) -> Array:
    """Median of the finite values of ``x`` within ``half`` frames either side (NaN
    where there are none)."""
    if half <= 0:
        return x
    pad = np.concatenate((np.full(half, np.nan), x, np.full(half, np.nan)))
    win = np.lib.stride_tricks.sliding_window_view(pad, 2 * half + 1)
    return _nanmedian_rows(win)


def data_weight(model: mujoco.MjModel, qpos: Array, terms: list[Term], frames: int = 32) -> Array:
    """(nv,) mean over (up to ``frames`` evenly spaced) frames of the diagonal of the
    terms' Gauss–Newton Hessian at ``qpos`` (weight per dof, 1 / (m or rad)²)."""
    from retarget.optimize import NormalEquations, TreeStructure

    T = qpos.shape[0]
    idx = np.unique(np.linspace(0, T - 1, min(frames, T)).round().astype(int))
    fr = _frames_at(model, qpos, jac=True)
    sub = fr.slice(0, T)
    sub = type(sub)(sub.qpos[idx], sub.xpos[idx], sub.xmat[idx], sub.cdof[idx], sub.com[idx])  # type: ignore[index]
    ne = NormalEquations(len(idx), TreeStructure(model))
    for t in terms:
        # Terms are defined on the whole clip; evaluate them on the sampled frames.
        t2 = _frames_of(t, idx)
        t2.linearize(sub, ne)
    H, _ = ne.assemble(sub.cdof)  # type: ignore[arg-type]
    d = np.einsum("tii->ti", H).mean(axis=0)
    return np.maximum(d, 1e-12)


def _limb_residuals(
    model: mujoco.MjModel, qpos: Array, schedule: ContactSchedule, tracks: PointTargets
) -> tuple[Frames, Array, NDArray[np.bool_], dict[int, NDArray[np.int64]]]:
    """(kinematics at ``qpos``, (T, K, 3) track residuals target − prediction, (T, K)
    usable entries, {group: the tracks on its limb end}) for the functions below.

    A limb end's tracks are those whose dominant body is in the contact group or below
    it; usable entries are observed, on tracks whose per-track weight is at least 0.5
    (not outliers)."""
    fr = _frames_at(model, qpos)
    pts = tracks.points
    res = tracks.targets - pts.positions(fr)
    seen = tracks.weights > 0
    if tracks.track_weight is not None:
        seen = seen & (tracks.track_weight[None, :] >= 0.5)
    dom = tracks.dominant_bodies()
    limb: dict[int, NDArray[np.int64]] = {}
    for gi in np.unique(schedule.group):  # type: ignore[arg-type]
        members = {int(b) for b in schedule.bodies[schedule.group == gi]}
        below = set()
        for b in range(1, model.nbody):
            a = b
            while a > 0:
                if a in members:
                    below.add(b)
                    break
                a = int(model.body_parentid[a])
        limb[int(gi)] = np.flatnonzero(np.isin(dom, sorted(below)))
    return fr, res, seen, limb


def _robust_spread(r: Array) -> Array:
    """(D,) standard deviation of normal samples ``r`` (N, D) from their median
    absolute deviation (robust to the outliers the weights let through)."""
    return 1.4826 * np.median(np.abs(r - np.median(r, axis=0)), axis=0)


def anchors_from_tracks(
    model: mujoco.MjModel,
    qpos: Array,
    schedule: ContactSchedule,
    tracks: PointTargets,
    limbs: Any = None,
    min_z: float | None = None,
    agree: NDArray[np.bool_] | None = None,
) -> ContactSchedule:
    """``schedule`` with each chain of planted points (:meth:`ContactSchedule.chains`)
    moved to where the tracks on its limb end put it: by the median, over the chain's
    frames and those tracks, of the horizontal residual (target − prediction at
    ``qpos``) plus the planted point's own offset from its anchor at ``qpos`` in that
    frame (tracks as in :func:`_limb_residuals`, whose result ``limbs`` may pass when
    it is at hand); a chain without tracks keeps its anchors. The point's offset
    counts because the input may slide within a phase: the benchmark's horse has a
    hoof dragged 66 mm over its phase and its tracks seen only in the first 9 frames,
    where the drag is 0–25 mm. Their residuals alone moved the anchor (the input's
    point at the middle frame, 30 mm off) by 4 mm, under the noise test below, and
    the hoof was held 31 mm from the ground truth for the whole phase (5 mm now).

    ``min_z``: a chain is moved only when the norm of its shift's two horizontal
    z-scores is at least this (each axis against the median's standard error,
    1.2533 σ/√n over its n residuals, σ their robust spread or the clip's, whichever
    is more); None: every chain is moved. The median of a paw's few noisy residuals
    is itself noise: on the benchmark's fox, one to two tracks on a paw over 8–20
    frames give shifts of 1–3 mm (and 10 mm from a single one), which the hard
    contact rows then held for the whole phase.

    ``agree``: (T, nv) where the input agrees with its tracks (refine passes
    :func:`input_agrees` with ``strict``).
    A chain that its tracks leave where it is (none on its limb end, or a shift under
    ``min_z``) but whose limb (:func:`limb_dofs` of each phase's body) agrees in some
    of its frames and not in others is planted at the mean of its point over the
    frames that agree: there the input may be trusted, and elsewhere its limb is bent
    away from the tracks, its foot with it. The benchmark's spider drags a leg tip
    0–37 mm over a 16-frame phase whose own tracks are too few to move the anchor; its
    leg's tracks agree in the phase's first 8 frames, and the tip, planted at the
    phase's mean, was held 17–20 mm from the ground truth (8 mm now)."""
    fr, res, seen, limb = limbs or _limb_residuals(model, qpos, schedule, tracks)
    anchor = schedule.anchor.copy()
    # The tracks' horizontal noise over the whole clip: the floor of a chain's own
    # spread, which one or two samples cannot estimate (with min_z).
    r_all = res[..., :2][seen]
    spread_all = _robust_spread(r_all) if len(r_all) else np.zeros(2)
    for chain in schedule.chains():
        # One correction per chain of phases (over all its frames): the chain's
        # hand-over offsets, set by detection, stay as they are.
        ks = limb[int(schedule.group[chain[0][0]])]  # type: ignore[index]
        shift = _tracks_shift(fr, res, seen, ks, schedule, chain, anchor, spread_all, min_z)
        if shift is None:  # the tracks leave it where it is
            _anchor_where_agreeing(model, fr, schedule, chain, agree, anchor)
            continue
        for b, pa, pe in chain:
            anchor[pa:pe, b, :2] += shift
    return replace(schedule, anchor=anchor)


def _tracks_shift(
    fr: Frames,
    res: Array,
    seen: NDArray[np.bool_],
    ks: NDArray[np.int64],
    schedule: ContactSchedule,
    chain: list[tuple[int, int, int]],
    anchor: Array,
    spread_all: Array,
    min_z: float | None,
) -> Array | None:
    """(2,) horizontal shift of ``chain`` by the tracks ``ks`` on its limb end, or None
    when they have no sample there or (``min_z``) their shift is under their noise
    (:func:`anchors_from_tracks`)."""
    if not len(ks):
        return None
    # Each sample: where a track says the planted point is (its position at
    # ``qpos`` plus the residual), less the anchor. The input's point may slide
    # within the phase (a dragged foot, whose tracks may be seen only while the
    # drag is small): the residual alone then measures the drag at that frame,
    # not the anchor's offset.
    parts = []
    for b, pa, pe in chain:
        t = np.arange(pa, pe)
        x = fr.points(t, np.full(pe - pa, schedule.bodies[b]), schedule.local[pa:pe, b])
        d = x[:, :2] - anchor[pa:pe, b, :2]
        parts.append((res[pa:pe][:, ks, :2] + d[:, None, :])[seen[pa:pe][:, ks]])
    r = np.concatenate(parts)
    if not len(r):
        return None
    shift = np.median(r, axis=0)
    if min_z is not None:
        # Standard error of a median of normal samples: 1.2533 σ / √n.
        se = 1.2533 * np.maximum(_robust_spread(r), spread_all) / np.sqrt(len(r))
        if np.linalg.norm(shift / np.maximum(se, 1e-12)) < min_z:
            return None
    return shift


def released_where_disagreeing(
    model: mujoco.MjModel,
    schedule: ContactSchedule,
    agree: NDArray[np.bool_],
    frames: Frames,
    step: float,
) -> ContactSchedule:
    """``schedule`` with each held chain (:meth:`ContactSchedule.chains`) whose limb
    (:func:`limb_dofs` of each phase's body) disagrees with its tracks in every one of
    its frames (``agree``, (T, nv), :func:`input_agrees`) no longer held
    (:meth:`ContactSchedule.with_hold`, ``frames`` and ``step`` as there; the floor
    inequality still applies).

    Such a contact comes from a pose the tracks reject: a limb bent past its range that
    brings its end down to the floor. The benchmark's horse ``limit`` row has its hoof
    tip bent so for 7 frames, which detection planted 72–80 mm from its hovering ground
    truth (0.84 -> 0.64 mm MPJPE over the clip when let go). A contact whose limb
    agrees in some of its frames is a foot placed and then dragged, which
    :func:`anchors_from_tracks` plants. Over the benchmark's 40 rows such chains are
    held only in the ``limit`` and ``jitter`` rows (and the snake's dragged tail, whose
    phases slide and are not held); the CMU ``jitter`` row lets 13 go, 1.44 -> 1.42
    mm, its skating on the jittered frames 2.80 -> 3.11 mm/frame."""
    hold = schedule.hold.copy()  # type: ignore[union-attr]
    changed = False
    for chain in schedule.chains():
        b0, a0, _ = chain[0]
        if not hold[a0, b0]:
            continue
        if _chain_agrees(model, schedule, chain, agree).any():
            continue
        for b, a, e in chain:
            hold[a:e, b] = False
        changed = True
    return schedule.with_hold(hold, frames, step) if changed else schedule


def _anchor_where_agreeing(
    model: mujoco.MjModel,
    fr: Frames,
    schedule: ContactSchedule,
    chain: list[tuple[int, int, int]],
    agree: NDArray[np.bool_] | None,
    anchor: Array,
) -> None:
    """In place on ``anchor`` (T, B, 3): ``chain`` ((column, start, stop) per phase)
    shifted horizontally by the mean of its planted point (at the kinematics ``fr``)
    less its anchor over the frames where its limb's dofs all agree with the tracks
    (``agree``, (T, nv)), when some but not all of its frames do; unchanged otherwise
    (:func:`anchors_from_tracks`)."""
    if agree is None:
        return
    ok = _chain_agrees(model, schedule, chain, agree)
    if ok.all() or not ok.any():
        return
    d_parts = []
    for b, pa, pe in chain:
        t = np.arange(pa, pe)
        x = fr.points(t, np.full(pe - pa, schedule.bodies[b]), schedule.local[pa:pe, b])
        d_parts.append(x[:, :2] - anchor[pa:pe, b, :2])
    shift = np.concatenate(d_parts)[ok].mean(axis=0)
    for b, pa, pe in chain:
        anchor[pa:pe, b, :2] += shift


def _chain_agrees(
    model: mujoco.MjModel,
    schedule: ContactSchedule,
    chain: list[tuple[int, int, int]],
    agree: NDArray[np.bool_],
) -> NDArray[np.bool_]:
    """(n,) over the frames of ``chain`` ((column, start, stop) per phase): whether
    every dof of the phase body's limb (:func:`limb_dofs`) agrees there (``agree``,
    (T, nv); a limb without dofs agrees)."""
    return np.concatenate(
        [agree[a:e][:, limb_dofs(model, int(schedule.bodies[b]))].all(axis=1) for b, a, e in chain]
    )


def slides_from_tracks(
    model: mujoco.MjModel,
    qpos: Array,
    schedule: ContactSchedule,
    tracks: PointTargets,
    fps: float,
    speed: float,
    travel: float | None = None,
    limbs: Any = None,
) -> ContactSchedule:
    """``schedule`` with the phases whose tracks slide no longer held
    (:attr:`ContactSchedule.hold`: no contact rows; the floor inequality still applies).

    The planted point's path by the tracks is its position at ``qpos`` plus, per
    frame, the median horizontal residual of its limb end's tracks
    (:func:`_limb_residuals`); a phase slides when that path's least-squares velocity
    exceeds ``speed`` (m/s) by one standard error, or, with ``travel`` (m), when the
    path's spread about its mean, beyond its noise, is that of a uniform slide longer
    than ``travel`` (a snake's belly creeping slower than ``speed``, or a head that
    sways with no net velocity). A dragged foot whose tracks stand still is held; a
    snake's body, which the tracks show sliding, is not. A held phase that took over
    from one now let go is re-planted (:meth:`ContactSchedule.with_hold`). ``limbs``:
    :func:`_limb_residuals` of the same arguments, when it is at hand."""
    fr, res, seen, limb = limbs or _limb_residuals(model, qpos, schedule, tracks)
    hold = schedule.hold.copy()  # type: ignore[union-attr]
    for b, a, e in schedule.phases():
        ks = limb[int(schedule.group[b])]  # type: ignore[index]
        if not len(ks):
            continue
        t = np.arange(a, e)
        x = fr.points(t, np.full(e - a, schedule.bodies[b]), schedule.local[a:e, b])[:, :2]
        ok = seen[a:e][:, ks]
        have = ok.any(axis=1)
        if have.sum() < 3:
            continue
        r = np.array([np.median(res[a + i, ks[ok[i]], :2], axis=0) for i in np.flatnonzero(have)])
        if _phase_slides(x[have] + r, t[have] / fps, speed, travel):
            hold[a:e, b] = False
    return schedule.with_hold(hold, fr, speed / fps)


def group_spans(model: mujoco.MjModel, schedule: ContactSchedule) -> dict[int, float]:
    """Each contact group's span (group of :attr:`ContactSchedule.group` -> m): the
    longest path through the kinematic tree, over the bones' rest lengths
    (``body_pos``), between two of its bodies. A foot's heel and toe are 0.05–0.24
    scale apart on the benchmark's assets, a snake's belly 3.8 scale."""
    depth = np.zeros(model.nbody)
    for b in range(1, model.nbody):
        depth[b] = depth[model.body_parentid[b]] + float(np.linalg.norm(model.body_pos[b]))

    def chain(b: int) -> list[int]:
        out = [b]
        while b > 0:
            b = int(model.body_parentid[b])
            out.append(b)
        return out

    spans: dict[int, float] = {}
    group = np.asarray(schedule.group)
    for g in np.unique(group):
        members = [int(x) for x in np.asarray(schedule.bodies)[group == g]]
        span = 0.0
        for i, u in enumerate(members):
            up = chain(u)
            for v in members[i + 1 :]:
                vs = set(chain(v))
                common = next(x for x in up if x in vs)
                span = max(span, float(depth[u] + depth[v] - 2.0 * depth[common]))
        spans[int(g)] = span
    return spans


def slides_from_input(
    model: mujoco.MjModel,
    qpos: Array,
    schedule: ContactSchedule,
    fps: float,
    speed: float,
    travel: float | None,
    lying: float,
) -> ContactSchedule:
    """Without tracks: when the character lies on the floor (one of its contact groups
    spans more than ``lying`` m along its body, :func:`group_spans`), ``schedule``
    with the phases whose planted point slides in ``qpos`` itself (the test of
    :func:`slides_from_tracks` on the input's own path) no longer held; otherwise
    ``schedule`` as it is.

    A character standing on limb ends moves by static contacts, so a slide of one of
    them is an artifact (a dragged foot; a whole body gliding) and is held. One that
    lies on the floor moves by sliding on it (a snake's belly: every phase of the
    benchmark's snake slides, its head's for the whole clip, and holding them left it
    357 mm from its ground truth), and without tracks nothing says that its input's
    slides are wrong."""
    if max(group_spans(model, schedule).values(), default=0.0) <= lying:
        return schedule
    fr = _frames_at(model, qpos)
    hold = schedule.hold.copy()  # type: ignore[union-attr]
    for b, a, e in schedule.phases():
        x = fr.points(np.arange(a, e), np.full(e - a, schedule.bodies[b]), schedule.local[a:e, b])
        if e - a >= 3 and _phase_slides(x[:, :2], np.arange(a, e) / fps, speed, travel):
            hold[a:e, b] = False
    return schedule.with_hold(hold, fr, speed / fps)


def _phase_slides(path: Array, tt: Array, speed: float, travel: float | None) -> bool:
    """Whether a planted point's horizontal ``path`` (n, 2) m at times ``tt`` (n,) s
    slides: its least-squares velocity exceeds ``speed`` (m/s) by one standard error,
    or, with ``travel`` (m), its spread about its mean beyond its noise is that of a
    uniform slide longer than ``travel`` (see :func:`slides_from_tracks`)."""
    tc = tt - tt.mean()
    dev = path - path.mean(axis=0)
    v = (tc @ dev) / (tc @ tc)
    # The velocity's standard error from the fit's scatter (track noise over a
    # short phase): a slide must stand out of it by one, or a planted foot with a
    # few noisy tracks is let go (the bird's dragged foot: 0.8 mm/frame of skating
    # left when held, 11.8 when let go). Not by two or three: the snake's short
    # belly phases were then held, and refine left its tracks by 130 mm.
    n = len(tt)
    scatter = dev - tc[:, None] * v[None, :]
    se = np.sqrt(float(np.sum(scatter**2)) / (2 * max(n - 2, 1)) / float(tc @ tc))
    if float(np.linalg.norm(v)) > speed + se:
        return True
    if travel is None or n < 4:
        return False
    # A slower slide, or a sway with no net velocity, that still carries the point
    # further than ``travel``: the path's spread about its mean beyond the per-frame
    # noise (from second differences, which smooth motion barely has: iid noise of
    # mean square s2 gives 6 s2) exceeds a uniform slide of ``travel`` (mean square
    # travel² / 12), and the sampling error of the spread by three.
    spread2 = float(np.mean(np.sum(dev**2, axis=1)))
    noise2 = float(np.mean(np.sum(np.diff(path, 2, axis=0) ** 2, axis=1))) / 6.0
    excess = spread2 - noise2
    return bool(excess > travel**2 / 12.0 and excess > 3.0 * np.sqrt(2.0 / n) * noise2)


def _with_schedule(problem: Problem, schedule: ContactSchedule, ref: Array) -> Problem:
    """``problem`` with its contact constraint on ``schedule``; its pivot points
    (:class:`retarget.constraints.PivotPoints`) chosen again on ``ref`` (T, nq), the pose
    the schedule comes from, for the planted points it has now."""
    cons_l: list[Constraint] = []
    contact: ContactConstraint | None = None
    for c in problem.constraints:
        if isinstance(c, ContactConstraint):
            pivot = c.pivot
            if pivot is not None:
                fr = Sweep(problem.model, threads=1)(ref, jac=False)
                pivot = pivot.reselect(schedule, c.geometry, fr)
            contact = ContactConstraint(schedule, c.geometry, scale=c.scale, pivot=pivot)
            c = contact
        elif isinstance(c, PivotConstraint):
            if contact is None:  # the pivot rows follow their contact constraint
                raise InputError("a PivotConstraint before its ContactConstraint")
            c = PivotConstraint(contact)
        cons_l.append(c)
    cons = tuple(cons_l)
    return Problem(
        problem.model, problem.qpos, problem.fps, problem.terms, cons, frozen=problem.frozen
    )


def limb_dofs(model: mujoco.MjModel, body: int) -> NDArray[np.int64]:
    """Dofs of the limb that ends at ``body``: the joints of ``body`` and of its
    ancestors up to the first one whose parent branches (a hip below the pelvis, a
    shoulder below the chest), free joints left out (they move the whole body)."""
    nchild = np.bincount(model.body_parentid[1:], minlength=model.nbody)
    dofs: list[int] = []
    b = int(body)
    while b > 0:
        # A free joint is the only joint of its body.
        j = int(model.body_jntadr[b])
        if model.body_jntnum[b] and model.jnt_type[j] != mujoco.mjtJoint.mjJNT_FREE:
            a = int(model.body_dofadr[b])
            dofs.extend(range(a, a + int(model.body_dofnum[b])))
        parent = int(model.body_parentid[b])
        if nchild[parent] > 1:
            break
        b = parent
    return np.array(sorted(dofs), dtype=np.int64)


def held_corrections(
    model: mujoco.MjModel,
    qpos: Array,
    schedule: ContactSchedule,
    threshold: float,
    frames: int = 0,
    min_run: int | None = 3,
) -> NDArray[np.bool_]:
    """(T, nv) bool: the dofs of each held contact body's limb (:func:`limb_dofs`)
    within ``frames`` frames of a held frame (:attr:`ContactSchedule.hold`) whose
    planted point is more than ``threshold`` (m) from its anchor horizontally at
    ``qpos`` (T, nq), or of a run of at least ``min_run`` frames put at the floor
    (:attr:`ContactSchedule.snap`, held or not) in which it is more than ``threshold``
    above or below the floor: the contact rows will move that limb there.

    Vertically only in runs (None: never): a planted point a few centimetres above the
    floor at a phase's first or last frame (a hoof rolling onto it) is pulled down by
    one frame's rows, a correction the stiff closeness of its neighbours does not
    squeeze. On the benchmark's spider ``clean`` row a tip 24 mm up in the clip's last
    frame, loosened over 7 frames, took it 0.22 -> 0.26 mm from the ground truth. A
    foot that sinks for a stretch is another matter: the test biped swinging its knee
    with its foot planted has that foot up to 19 mm in the floor for ten frames, in a
    phase let go horizontally because its tracks slide, and the stiff closeness of
    its hip and ankle left the whole lift to the knee: at ``closeness_trusted`` 20 it
    ended 2.32 mm from the truth (the solver stalled), 1.13 with these runs counted.
    Each frame's heights are taken less that of the point nearest its floor height, so
    that a body sunk or lifted as a whole keeps its limbs' closeness: without that,
    the benchmark's ``penetrate`` and ``float`` rows lost 0.1–0.5 mm MPJPE (horse
    ``penetrate`` 1.27 -> 1.55 mm) as their legs bent instead of their roots moving.
    With it the benchmark's rows moved by 0.01 mm at most (CMU's, lower)."""
    T = qpos.shape[0]
    if schedule.num_frames != T:
        raise InputError(f"the contact schedule has {schedule.num_frames} frames, the motion {T}")
    bad_run = isinstance(min_run, bool) or not isinstance(min_run, (int, np.integer))
    if min_run is not None and (bad_run or min_run < 1):
        raise InputError(f"held_corrections: min_run must be an int >= 1 or None, got {min_run!r}")
    out = np.zeros((T, model.nv), bool)
    held = schedule.hold
    snap = schedule.snap if min_run is not None else np.zeros_like(held)
    if not held.any() and not snap.any():  # type: ignore[union-attr]
        return out
    from scipy.ndimage import binary_opening, maximum_filter1d

    fr = _frames_at(model, qpos)
    width = 2 * max(int(frames), 0) + 1
    # (T, B) height of each point put at the floor over it, NaN elsewhere; less, in
    # each frame, that of the point nearest its floor height: a body sunk or lifted as
    # a whole (its root's artifact) is moved by its root, and its limbs keep their
    # closeness; a limb sunk further than the rest is corrected by its own joints.
    dz = np.full(held.shape, np.nan)
    for i, b in enumerate(schedule.bodies):
        t = np.flatnonzero(snap[:, i])
        if len(t):
            z = fr.points(t, np.full(len(t), int(b)), schedule.local[t, i])[:, 2]
            dz[t, i] = z - schedule.anchor[t, i, 2]
    some = np.flatnonzero(snap.any(axis=1))
    if len(some):
        near0 = np.nanargmin(np.abs(dz[some]), axis=1)
        dz[some] -= dz[some, near0][:, None]
    for i, b in enumerate(schedule.bodies):
        far = np.zeros(T, bool)
        t = np.flatnonzero(held[:, i])  # type: ignore[index]
        if len(t):
            x = fr.points(t, np.full(len(t), int(b)), schedule.local[t, i])
            far[t[np.linalg.norm((x - schedule.anchor[t, i])[:, :2], axis=-1) > threshold]] = True
        if min_run is not None:
            off = np.abs(np.nan_to_num(dz[:, i])) > threshold
            # Opening by min_run frames keeps exactly the runs at least that long.
            far |= binary_opening(off, structure=np.ones(int(min_run), bool))  # type: ignore[arg-type]
        if not far.any():
            continue
        near = maximum_filter1d(far.astype(np.uint8), width, mode="constant") > 0
        out[np.ix_(near, limb_dofs(model, int(b)))] = True
    return out


def _closeness_scaled(problem: Problem, where: NDArray[np.bool_], factor: float) -> Problem:
    """``problem`` with its closeness scale ``factor`` times larger at ``where`` (T, nv)."""
    terms = []
    for t in problem.terms:
        if isinstance(t, Closeness):
            sig = np.broadcast_to(t.sigma, where.shape)
            t = Closeness(
                t.model,
                t.reference,
                np.where(where, sig * factor, sig),
                huber=t.huber_c,
                name=t.name,
            )
        terms.append(t)
    return replace(problem, terms=tuple(terms))


def _frames_of(term: Term, idx: NDArray[np.int64]) -> Term:
    """``term`` on the frames ``idx`` (a sorted subset)."""
    if isinstance(term, PointTargets):
        return PointTargets(
            term.points,
            term.targets[idx],
            term.weights[idx],
            sigma=term.sigma,
            huber=term.huber_c,
            outlier=None,
            name=term.name,
        )
    if isinstance(term, Closeness):
        s = term.sigma if term.sigma.ndim == 1 else term.sigma[idx]
        return Closeness(term.model, term.reference[idx], s, huber=term.huber_c, name=term.name)
    raise InputError(f"cannot sample frames of a {type(term).__name__}")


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


def _solve(problem: Problem, start: Array, opt: RefineOptions, progress: Any) -> Solution:
    solver = opt.solver
    if (
        opt.tracks_ftol is not None
        and solver.ftol < opt.tracks_ftol
        and _tracks_in(problem.terms) is not None
    ):
        solver = replace(solver, ftol=opt.tracks_ftol)
    return solve_windows(
        problem,
        start,
        window=opt.window,
        overlap=opt.overlap,
        options=solver,
        progress=progress,
        workers=opt.workers,
    )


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
    # What refine passes on unchanged to build_problem and to its own second passes.
    inputs: dict[str, Any] = {
        "tracks": tracks,
        "skin": skin,
        "contacts": contacts,
        "joint_map": joint_map,
        "keypoints": keypoints,
    }
    problem, info = build_problem(model, qpos, fps, **inputs, options=opt)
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
    contact_ref = problem.qpos  # the pose the schedule's anchors come from
    input_q = contact_ref
    redetect_s: float | None = None
    geometry = info["geometry"]
    if (
        contacts is None
        and schedule is not None
        and len(schedule.bodies)
        and opt.redetect_depth_rel is not None
        and len(geometry)
    ):
        # An input sunk far into the floor (a limb driven through it) makes detection
        # plant whatever lies lowest where it lies: those phases fight the tracks and
        # the solve fails (spider selfpen: 90 mm off its tracks). Detect on a first
        # pass that follows the tracks without contacts instead. Without tracks too:
        # the first pass is then the floor, the joint ranges and the smoothness (the
        # benchmark's fox jitter without tracks: 12.2 mm left in the floor and 45.6 mm
        # from the ground truth, against 0.3 and 34.1 mm).
        low = geometry.lowest(_frames_at(model, problem.qpos))
        if float(info["floor"]) - float(low.min()) > opt.redetect_depth_rel * info["scale"]:
            first = refine(
                model,
                qpos,
                fps,
                **{**inputs, "skin": info.get("skin", skin), "contacts": False},
                init=init,
                options=replace(opt, reports=False, self_collision=False, progress=False),
            )
            contact_ref = first.qpos
            term = _tracks_in(problem.terms)
            if term is not None:
                contact_ref = detection_reference(
                    model,
                    problem.qpos,
                    first.qpos,
                    fps,
                    term,
                    geometry,
                    float(info["floor"]),
                    opt.contact.height_rel * float(info["scale"]),
                    lowest=low,
                )
            redetect_s = float(first.solver["solve_s"])
            schedule = ContactSchedule.detect(
                model,
                contact_ref,
                fps,
                floor=float(info["floor"]),
                scale=float(info["scale"]),
                options=opt.contact,
            )
            problem = _with_schedule(problem, schedule, contact_ref)
    if (
        contacts is None
        and tracks is None
        and opt.slide_lying_rel is not None
        and schedule is not None
        and len(schedule.bodies)
    ):
        from act_phys.checks.base import CheckOptions

        rel = opt.slide_travel_rel
        schedule = slides_from_input(
            model,
            contact_ref,
            schedule,
            fps,
            CheckOptions().skate_speed_rel * float(info["scale"]),
            None if rel is None else rel * float(info["scale"]),
            opt.slide_lying_rel * float(info["scale"]),
        )
        problem = _with_schedule(problem, schedule, contact_ref)
    anchors = opt.anchors
    if anchors == "auto":
        anchors = "tracks" if tracks is not None else "input"
    passes = []
    start = q0
    if init is None and opt.lift_start and opt.floor_constraint and len(geometry):
        start = lifted(model, q0, geometry, float(info["floor"]), schedule)
    if anchors == "tracks" and schedule is not None and len(schedule.bodies) and tracks is not None:
        # The input's own foot position may be the artifact (a dragged foot): move each
        # planted point by what its limb's tracks say.
        term = _tracks_in(problem.terms)
        assert term is not None  # tracks were given
        # Slides first: a phase let go ends its chain, and each chain gets its own shift.
        # Both steps read the same residuals (the schedule's groups and the pose do not
        # change in between).
        limbs = _limb_residuals(model, contact_ref, schedule, term)
        from act_phys.checks.base import CheckOptions

        v = CheckOptions().skate_speed_rel * float(info["scale"])  # m/s
        if opt.slide_from_tracks:
            rel = opt.slide_travel_rel
            travel = None if rel is None else rel * float(info["scale"])
            schedule = slides_from_tracks(
                model, contact_ref, schedule, term, fps, v, travel, limbs=limbs
            )
        # The strict test, the stiff closeness's: with the plain one a few more chains
        # moved, for the same gain (horse penetrate 1.27 -> 1.28 mm).
        agree = info.get("agrees_strict") if contact_ref is input_q else None
        if agree is None:
            agree = input_agrees(model, contact_ref, fps, term, frames=limbs[0], strict=True)
        schedule = anchors_from_tracks(
            model, contact_ref, schedule, term, limbs=limbs, min_z=opt.anchor_min_z, agree=agree
        )
        if opt.release_disagreeing:
            schedule = released_where_disagreeing(model, schedule, agree, limbs[0], v / fps)
        problem = _with_schedule(problem, schedule, contact_ref)
    loosened = 0
    trusted = info.get("trusted")
    if (
        opt.closeness_held is not None
        and trusted is not None
        and schedule is not None
        and len(schedule.bodies)
    ):
        # The contact rows are final now: where they move a limb by more than the
        # tracks' noise, the input cannot be held stiffly there (the horse's walk
        # through the CLI, feet skating by construction: jerk 768 -> 701 rad/s³).
        moved = held_corrections(
            model,
            problem.qpos,
            schedule,
            opt.closeness_held * opt.track_sigma_rel * float(info["scale"]),
            round(opt.closeness_held_s * fps),
        )
        loosen = trusted & moved
        loosened = int(loosen.sum())
        if loosened:
            problem = _closeness_scaled(problem, loosen, float(opt.closeness_trusted))  # type: ignore[arg-type]
    sc = next((c for c in problem.constraints if isinstance(c, SelfCollision)), None)
    if sc is not None and sc.penetration(start) > sc.clearance + sc.scale:
        # The input already has bodies inside each other (a limb driven through the
        # trunk). Held apart from there, the limb cannot pass the bodies between it and
        # where its tracks are, and MuJoCo's normal of a deep penetration may point the
        # wrong way: so a first pass follows the tracks without self-collision, and the
        # constrained pass starts from it.
        free = Problem(
            model,
            problem.qpos,
            problem.fps,
            problem.terms,
            tuple(c for c in problem.constraints if c is not sc),
            frozen=problem.frozen,
        )
        first = _solve(free, start, opt, None)
        passes.append(first)
        start = first.qpos
        # The tracks' outlier weights were judged at the input, where the limb sits in
        # the body and its few tracks disagree with it (a bird's leg kept 0.55–0.72 on
        # its four, and ended 40 mm from them). Judged again where the free pass took
        # it, they regain what they lost; a distractor agrees with neither.
        problem = rejudged(problem, first.qpos)
    sol = _solve(problem, start, opt, progress)
    passes.append(sol)
    if bar is not None:
        bar.close()
    worst = worst_violation(problem, sol.violation)
    if opt.smooth_relative and worst > opt.solver.ctol:
        # A constraint still violated: the whole refinement again with the plain
        # smoothness (no target), kept if it meets the constraints better. On the
        # snake bent past its joint limits the target's first pass led the second to
        # stall 2.4 mm in the floor, a path the plain smoothness does not take.
        plain = refine(
            model, qpos, fps, **inputs, init=init, options=replace(opt, smooth_relative=False)
        )
        if worst_violation(problem, plain.violation_after) < worst:
            plain.solver["smooth_relative_dropped"] = True
            spent = sum(p.stats.get("seconds", 0.0) for p in passes) + (redetect_s or 0.0)
            plain.solver["solve_s"] += float(spent)
            plain.solver["frames_per_s"] = problem.num_frames / max(plain.solver["solve_s"], 1e-12)
            return plain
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
    stats["closeness_loosened"] = loosened
    # The tracks-only pass whose pose the contacts were detected on, if there was one.
    stats["contacts_redetected"] = redetect_s is not None
    if redetect_s is not None:
        stats["redetect_s"] = redetect_s
        stats["solve_s"] += redetect_s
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
