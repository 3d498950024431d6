"""The smoothness target: a motion's own accelerations are kept where it is trusted.

Independent evidence: the exact second difference of a sampled sine
(``−A (2 − 2cos ω) sin ωt``), the closed-form gain of the closeness + smoothness pair
(:func:`retarget.terms.smoothness_sigma`), injected jitter found and dropped, and
finite differences of the term's value (its gradient).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from _refine_models import biped, standing

from act_phys.errors import InputError
from retarget.kinematics import PointSet
from retarget.optimize import Problem, SolverOptions, Sweep, solve
from retarget.refine import input_agrees
from retarget.terms import (
    BlendedPoints,
    Closeness,
    PointTargets,
    Smoothness,
    smoothness_sigma,
    smoothness_target,
)

FPS = 30.0
T = 120


def _knees(freq_l: float, freq_r: float, amp: float = 0.2) -> tuple[mujoco.MjModel, np.ndarray]:
    """The standing biped with each knee swinging about 0.8 rad at its own frequency."""
    m = biped()
    q = standing(T)
    t = np.arange(T)
    for side, f in (("l", freq_l), ("r", freq_r)):
        a = m.joint(f"knee_{side}").qposadr[0]
        q[:, a] = 0.8 + amp * np.sin(2 * np.pi * f * t / FPS)
    return m, q


def _dof(m: mujoco.MjModel, joint: str) -> int:
    return int(m.joint(joint).dofadr[0])


def test_target_is_the_exact_second_difference_of_a_smooth_motion():
    m, q = _knees(1.5, 2.5)
    # A harmonic above the 6 Hz cut-off (a landing's sharp content) that is no jitter:
    # its share of the knee's accelerations stays under the jitter test's.
    a_r = m.joint("knee_r").qposadr[0]
    q[:, a_r] += 0.004 * np.sin(2 * np.pi * 6.5 * np.arange(T) / FPS)
    a = smoothness_target(m, q, FPS, 6.0)
    assert a.shape == (T, m.nv)
    assert np.all(a[0] == 0) and np.all(a[-1] == 0)
    t = np.arange(T)
    for side, parts in (("l", ((0.2, 1.5),)), ("r", ((0.2, 2.5), (0.004, 6.5)))):
        exact = np.zeros(T)
        for amp, f in parts:
            w = 2 * np.pi * f / FPS
            exact += -amp * (2 - 2 * np.cos(w)) * np.sin(w * t)
        j = _dof(m, f"knee_{side}")
        # The second difference itself, to rounding, edges included.
        assert np.abs(a[1:-1, j] - exact[1:-1]).max() < 1e-12
    # Dofs that do not move have no target.
    others = np.setdiff1d(np.arange(m.nv), [_dof(m, "knee_l"), _dof(m, "knee_r")])
    assert np.abs(a[:, others]).max() < 1e-12
    # filtered: low-passed at the cut-off (what refine uses without tracks). The
    # 1.5 Hz swing passes (Butterworth gain 1/(1 + (1.5/6)^8) forwards and backwards,
    # edges left out); the 6.5 Hz ripple loses most of itself.
    f = smoothness_target(m, q, FPS, 6.0, filtered=True)
    jl, jr = _dof(m, "knee_l"), _dof(m, "knee_r")
    assert np.abs(f[20:-20, jl] - a[20:-20, jl]).max() < 2e-3 * np.abs(a[:, jl]).max()
    w = 2 * np.pi * 6.5 / FPS
    ripple = -0.004 * (2 - 2 * np.cos(w)) * np.sin(w * t)
    swing = a[:, jr] - ripple
    left = np.abs(f[20:-20, jr] - swing[20:-20]).max() / np.abs(ripple).max()
    assert left < 0.5


def test_refine_without_tracks_low_passes_the_target():
    from retarget.refine import RefineOptions, build_problem

    m, q = _knees(1.5, 2.5)
    opt = RefineOptions(reports=False, window=None)
    problem, _ = build_problem(m, q, FPS, options=opt)
    (sm,) = [t for t in problem.terms if t.name == "smoothness"]
    assert np.array_equal(sm.target, smoothness_target(m, q, FPS, 6.0, filtered=True))


def test_jitter_and_distrusted_frames_get_no_target():
    m, q = _knees(1.5, 1.0)
    jl, jr = _dof(m, "knee_l"), _dof(m, "knee_r")
    clean = smoothness_target(m, q, FPS, 6.0)
    noisy = q.copy()
    a = m.joint("knee_l").qposadr[0]
    noisy[50:70, a] += np.random.default_rng(0).normal(0, 0.05, 20)
    b = smoothness_target(m, noisy, FPS, 6.0)
    # The jittered knee has no target over the jitter (and a window around it)...
    assert np.all(b[40:80, jl] == 0)
    # ...and keeps it away from it; the other knee is untouched.
    # (the filter runs over the whole clip: the jitter reaches 1e-8 rad this far)
    assert b[5:15, jl] == pytest.approx(clean[5:15, jl], abs=1e-6)
    assert np.array_equal(b[:, jr], clean[:, jr])
    # Frames where the input is not trusted lose the target within a window (by
    # default the jitter test's, 30 frames)...
    keep = np.ones((T, m.nv), dtype=bool)
    keep[60, jr] = False
    c = smoothness_target(m, q, FPS, 6.0, keep=keep)
    assert np.all(c[47:74, jr] == 0)
    assert np.array_equal(c[:40, jr], clean[:40, jr])
    assert np.array_equal(c[:, jl], clean[:, jl])
    # ...or, with keep_frames=3 (refine's with tracks), the three second differences
    # that read the frame and no more (a galloping horse's hoof next to a dragged
    # foot's frames keeps its accelerations).
    trusted = np.zeros((T, m.nv), dtype=bool)
    c = smoothness_target(m, q, FPS, 6.0, keep=keep, trusted_out=trusted, keep_frames=3)
    assert np.all(c[59:62, jr] == 0) and np.all(clean[59:62, jr] != 0)
    others = np.ones(T, bool)
    others[59:62] = False
    assert np.array_equal(c[others, jr], clean[others, jr])
    assert np.array_equal(c[:, jl], clean[:, jl])
    assert np.array_equal(np.flatnonzero(~trusted[:, jr]), [59, 60, 61])
    with pytest.raises(InputError, match="keep must be"):
        smoothness_target(m, q, FPS, 6.0, keep=keep[:-1])
    with pytest.raises(InputError, match="cutoff"):
        smoothness_target(m, q, FPS, 20.0)


def test_closeness_and_smoothness_keep_a_clean_motion_with_the_target_and_filter_it_without():
    # A 3 Hz knee swing under closeness σc and smoothness at a 6 Hz cut-off. Without a
    # target the pair is the low pass 1 / (1 + (σc/σs)² (2 − 2cos ω)²): 0.929 at 3 Hz.
    # With the motion's own accelerations as the target it stays as it is.
    m, q = _knees(3.0, 3.0, amp=0.1)
    sc = 0.05
    ss = smoothness_sigma(sc, FPS, 6.0)
    a = m.joint("knee_l").qposadr[0]
    mid = slice(30, 90)

    def amplitude(x):
        return np.abs(x[mid, a] - 0.8).max()

    plain = solve(Problem(m, q, FPS, (Closeness(m, q, sc), Smoothness(m, ss))))
    w = 2 * np.pi * 3.0 / FPS
    gain = 1 / (1 + ((2 - 2 * np.cos(w)) / (2 - 2 * np.cos(2 * np.pi * 6.0 / FPS))) ** 2)
    assert gain == pytest.approx(0.929, abs=1e-3)
    assert amplitude(plain.qpos) / amplitude(q) == pytest.approx(gain, abs=5e-3)
    target = smoothness_target(m, q, FPS, 6.0)
    kept = solve(
        Problem(m, q, FPS, (Closeness(m, q, sc), Smoothness(m, ss, target=target))),
        options=SolverOptions(),
    )
    assert np.abs(kept.qpos[mid, a] - q[mid, a]).max() < 1e-3 * 0.1
    assert kept.objective["smoothness"] < 1e-3 * plain.objective["smoothness"]
    # Content above the cut-off is kept too: a 6.5 Hz ripple on the swing. A target
    # low-passed at the cut-off (what this target was: a Butterworth of order 4, run
    # forwards and backwards) lets the pair take 40 % of it away.
    from scipy.signal import butter, sosfiltfilt

    ripple = 0.004 * np.sin(2 * np.pi * 6.5 * np.arange(T) / FPS)
    qr = q.copy()
    qr[:, a] += ripple
    target_r = smoothness_target(m, qr, FPS, 6.0)
    assert np.abs(target_r).max() > 0  # the ripple is not taken for jitter
    low = target_r.copy()
    low[1:-1] = sosfiltfilt(butter(4, 6.0 / (FPS / 2), output="sos"), target_r[1:-1], axis=0)

    def ripple_left(target):
        sol = solve(Problem(m, qr, FPS, (Closeness(m, qr, sc), Smoothness(m, ss, target=target))))
        kept = sol.qpos[mid, a] - q[mid, a]  # the solution less the plain swing
        return np.abs(kept).max() / np.abs(ripple[mid]).max()

    assert ripple_left(target_r) == pytest.approx(1.0, abs=1e-2)
    assert ripple_left(low) < 0.75
    # Sliced with a window, the target follows the frames.
    part = Smoothness(m, ss, target=target).slice(10, 50)
    assert np.array_equal(part.target, target[10:50])
    assert part.relaxed().target is None


def test_smoothness_with_a_target_gradient_matches_finite_differences():
    from _retarget_models import hand_built, random_qpos
    from test_optimize import _fd_check

    m = hand_built()
    q = random_qpos(m, 6, seed=4, scale=0.5)
    a = np.random.default_rng(1).normal(0, 0.05, (6, m.nv))
    _fd_check(Smoothness(m, np.random.default_rng(2).uniform(0.1, 1, m.nv), target=a), m, q)
    with pytest.raises(InputError, match="target"):
        Smoothness(m, 0.1, target=np.zeros((6, m.nv + 1)))


def _three_tracks_per_body(Tn: int):
    """(model, standing qpos, PointSet of three points on every body, their exact
    world positions (Tn, K, 3), kinematics, body of each track)."""
    m = biped()
    q = standing(Tn)
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, m.nbody)]
    local = np.array([[0.02, 0, -0.05], [-0.02, 0.03, -0.1], [0, -0.02, -0.15]])
    bodies = np.repeat([m.body(n).id for n in names], 3)
    pts = PointSet(bodies, np.tile(local, (len(names), 1)))
    fr = Sweep(m, threads=1)(q, jac=False)
    return m, q, pts, fr.points(None, pts.bodies, pts.local).copy(), fr, bodies


def test_input_agrees_marks_the_limb_its_tracks_disagree_with():
    # Three tracks on each body at its exact points; the left foot's move 5σ off in
    # frames 10–19. Its ankle is marked there; the hip and the root, whose subtrees
    # hold mostly tracks that agree, are not, nor is any dof in other frames.
    m, q, pts, tgt, _, bodies = _three_tracks_per_body(30)
    sigma = 0.01
    foot = np.flatnonzero(bodies == m.body("foot_l").id)
    tgt[10:20, foot, 0] += 5 * sigma
    tracks = PointTargets(BlendedPoints.from_pointset(pts), tgt, sigma=sigma, huber=None)
    ok = input_agrees(m, q, FPS, tracks, 2.0)
    ankle = slice(_dof(m, "ankle_l"), _dof(m, "ankle_l") + 3)
    assert not ok[10:20, ankle].any()
    assert ok[:10].all() and ok[20:].all()
    hip = slice(_dof(m, "hip_l"), _dof(m, "hip_l") + 3)
    assert ok[:, hip].all() and ok[:, :6].all()
    assert ok[:, _dof(m, "knee_r")].all()


def test_input_agrees_is_not_fooled_by_track_noise_of_the_size_of_sigma():
    # The bird's case: the tracks' noise (here σ per axis) is as large as the tracks'
    # σ, so a track's residual norm is above 2σ in a quarter of the frames. A fixed 2σ
    # on each frame's median marked the clean input's foot in about one frame in six
    # (asserted below, as the reason for the rule); the threshold of twice the clip's
    # median residual and the median over 5 frames mark nothing on the clean input
    # and still find the foot's tracks moved 6σ off in frames 10–29.
    from retarget.refine import AGREE_NOISE

    Tn = 40
    m, q, pts, exact, fr, bodies = _three_tracks_per_body(Tn)
    sigma = 0.01
    tgt = exact + np.random.default_rng(3).normal(0, sigma, (Tn, len(bodies), 3))
    foot = np.flatnonzero(bodies == m.body("foot_l").id)
    ankle = slice(_dof(m, "ankle_l"), _dof(m, "ankle_l") + 3)
    clean = PointTargets(BlendedPoints.from_pointset(pts), tgt, sigma=sigma, huber=None)
    r = clean.residual_norms(fr)
    assert 1.4 < np.median(r) < 1.7  # a 3D norm of noise σ per axis: 1.54σ
    per_frame = np.median(r[:, foot], axis=1)
    assert np.mean(per_frame > 2.0) > 0.1  # the old rule's false marks
    assert input_agrees(m, q, FPS, clean).all()
    moved = tgt.copy()
    moved[10:30, foot, 0] += 6 * sigma
    ok = input_agrees(m, q, FPS, PointTargets(BlendedPoints.from_pointset(pts), moved, sigma=sigma))
    assert not ok[11:29, ankle].any()
    assert ok[:8].all() and ok[32:].all()
    hip = slice(_dof(m, "hip_l"), _dof(m, "hip_l") + 3)
    assert ok[:, hip].all() and ok[:, :6].all()
    assert AGREE_NOISE * np.median(r) > 2.0  # the noise, not 2σ, set the threshold


def test_a_refinement_left_violated_is_redone_without_the_target(monkeypatch):
    # The windows' solve is made to report a violated floor whenever the smoothness
    # term has a target: refine redoes the whole refinement with the plain smoothness
    # and keeps it (it meets the constraints), which is exactly refine with
    # smooth_relative=False.
    import sys
    from dataclasses import replace

    import retarget.refine  # noqa: F401 - the module, not the function of that name
    from retarget.refine import RefineOptions, refine

    R = sys.modules["retarget.refine"]
    m, q = _knees(1.5, 2.5)
    q[40:80, 2] -= 0.02
    real = R._solve

    def failing(problem, start, opt, progress):
        sol = real(problem, start, opt, progress)
        smooth = next(t for t in problem.terms if isinstance(t, Smoothness))
        return (
            replace(sol, violation={**sol.violation, "floor": 0.05})
            if smooth.target is not None
            else sol
        )

    opts = RefineOptions(reports=False)
    monkeypatch.setattr(R, "_solve", failing)
    res = refine(m, q, FPS, options=opts)
    assert res.solver.get("smooth_relative_dropped") is True
    # Both attempts' time is counted, and the CLI's summary says what happened.
    assert res.solver["frames_per_s"] == pytest.approx(T / res.solver["solve_s"])
    from act_phys.cli.refine import _table

    assert "redone without the smoothness target" in _table(res)
    monkeypatch.setattr(R, "_solve", real)
    plain = refine(m, q, FPS, options=replace(opts, smooth_relative=False))
    assert np.array_equal(res.qpos, plain.qpos)
    assert res.violation_after["floor"] < 1e-3
    # Not violated: kept as it is.
    kept = refine(m, q, FPS, options=opts)
    assert "smooth_relative_dropped" not in kept.solver
    assert "smoothness target" not in _table(kept)
    assert "left violated" not in _table(kept)
    assert not np.array_equal(kept.qpos, plain.qpos)

    # Violated either way: the result is returned, and the summary names the constraint.
    def always(problem, start, opt, progress):
        sol = real(problem, start, opt, progress)
        return replace(sol, violation={**sol.violation, "floor": 0.05})

    monkeypatch.setattr(R, "_solve", always)
    left = refine(m, q, FPS, options=replace(opts, reports=True))
    assert left.violation_after["floor"] == 0.05
    assert "constraints left violated (largest, m or rad): floor 0.05" in _table(left)


def test_noise_level_measures_the_tracks_noise_whatever_the_pose():
    # Three tracks on every body with noise σ per axis: the median residual norm of a
    # motion that agrees with them is 1.5382σ. The distances between points on one
    # body do not change with the pose, so the estimate at the legs bent 0.3 rad
    # (every frame's residuals inflated) is the same to rounding.
    Tn = 40
    m, q, pts, exact, fr, bodies = _three_tracks_per_body(Tn)
    sigma = 0.01
    tgt = exact + np.random.default_rng(3).normal(0, sigma, (Tn, len(bodies), 3))
    term = PointTargets(BlendedPoints.from_pointset(pts), tgt, sigma=sigma, huber=None)
    est = term.noise_level(fr)
    assert est == pytest.approx(1.5382, rel=0.1)
    assert np.median(term.residual_norms(fr)) == pytest.approx(est, rel=0.1)
    bent = _legs_bent(m, q)
    fb = Sweep(m, threads=1)(bent, jac=False)
    assert np.median(term.residual_norms(fb)) > 2.0 * est
    assert term.noise_level(fb) == pytest.approx(est, rel=1e-9)
    one = PointSet(pts.bodies[::3], pts.local[::3])
    single = PointTargets(BlendedPoints.from_pointset(one), tgt[:, ::3], sigma=sigma)
    assert single.noise_level(fr) is None  # one point per body: no distance to measure


def _legs_bent(m: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    """``q`` with the left hip bent 0.3 rad forwards and the right one backwards."""
    from act_phys.rotations import axis_angle_to_quat

    out = q.copy()
    for side, ang in (("l", 0.3), ("r", -0.3)):
        a = m.joint(f"hip_{side}").qposadr[0]
        out[:, a : a + 4] = axis_angle_to_quat(np.array([ang, 0.0, 0.0]))
    return out


def test_the_strict_agreement_finds_an_artifact_over_the_whole_clip_and_spares_a_float():
    # Both legs bent 0.3 rad in every frame, tracks with 0.2σ of noise: most tracks
    # disagree (the right leg's by 2–18σ), the clip's median residual (9.9σ) is the
    # artifact, and the plain test's threshold (twice it) lets the right hip and knee
    # agree. The strict test takes the noise from the distances on each body and
    # marks them. The same input floating 5σ: the strict test too leaves every dof
    # agreeing (the offset is the root translation's, which the plain test judges).
    Tn = 30
    m, q, pts, exact, _, _ = _three_tracks_per_body(Tn)
    sigma = 0.01
    tgt = exact + np.random.default_rng(4).normal(0, 0.2 * sigma, exact.shape)
    term = PointTargets(BlendedPoints.from_pointset(pts), tgt, sigma=sigma, huber=None)
    bent = _legs_bent(m, q)
    right = [_dof(m, "hip_r") + i for i in range(3)] + [_dof(m, "knee_r")]
    plain = input_agrees(m, bent, FPS, term)
    strict = input_agrees(m, bent, FPS, term, strict=True)
    assert plain[:, right].all()
    assert not strict[:, right].any()
    hips = [_dof(m, f"hip_{s}") + i for s in "lr" for i in range(3)]
    assert not strict[:, hips].any()
    assert input_agrees(m, q, FPS, term, strict=True).all()
    floating = q.copy()
    floating[:, 2] += 5 * sigma
    assert input_agrees(m, floating, FPS, term).all()  # the plain threshold: 10σ
    # Every residual is 5σ, over twice the noise the strict test measures: its joints
    # agree because the offset common to all tracks is taken out.
    fl = Sweep(m, threads=1)(floating, jac=False)
    assert max(2.0, 2.0 * term.noise_level(fl)) < 5.0
    assert input_agrees(m, floating, FPS, term, strict=True).all()
