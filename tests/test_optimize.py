"""retarget.optimize, terms and constraints: assembly against MuJoCo, solves, gradients.

Independent evidence: ``mj_jac`` Jacobians (the twist-space Hessian must equal the
explicit ``JᵀWJ``), a dense ``numpy.linalg.solve`` (the banded factorisation),
``mj_integratePos`` / ``mj_differentiatePos`` (the tangent maps), central finite
differences of every term's value (its Gauss–Newton gradient), and a problem with a
closed-form solution.
"""

from __future__ import annotations

import itertools
import threading
import time
from dataclasses import replace

import mujoco
import numpy as np
import pytest
from _refine_models import biped, standing
from _retarget_models import hand_built, random_qpos

from act_phys.errors import InputError, SolverError
from act_phys.rotations import axis_angle_to_quat, quat_to_axis_angle
from retarget.constraints import ContactSchedule, GeometryPoints, JointLimits
from retarget.kinematics import PointSet
from retarget.optimize import (
    BandedSystem,
    NormalEquations,
    PointRowSpec,
    Problem,
    SolverOptions,
    Sweep,
    Tangent,
    Term,
    TreeStructure,
    UpdatedSystem,
    blas_threads,
    jl_inv,
    jr_inv,
    solve,
    worst_violation,
)
from retarget.terms import (
    BlendedPoints,
    Closeness,
    OrientationTargets,
    PointTargets,
    Smoothness,
    huber,
    smoothness_sigma,
)
from retarget.windows import blend_weights, chains, evaluate, repair_seams, window_bounds

RNG = np.random.default_rng(0)


def _jac(model, q, body, x):
    d = mujoco.MjData(model)
    d.qpos[:] = q
    mujoco.mj_kinematics(model, d)
    mujoco.mj_comPos(model, d)
    jp = np.zeros((3, model.nv))
    mujoco.mj_jac(model, d, jp, None, x, body)
    return jp


def test_twist_hessian_equals_explicit_jtj_from_mj_jac():
    m = hand_built()
    T = 4
    q = random_qpos(m, T, seed=3, scale=0.7)
    fr = Sweep(m, threads=1)(q)
    tree = TreeStructure(m)
    R = 30
    frame = RNG.integers(0, T, R)
    body = RNG.integers(1, m.nbody, (R, 2))
    body[:6, 1] = -1
    local = RNG.normal(0, 0.1, (R, 2, 3))
    coef = RNG.choice([-1.0, 1.0], (R, 2))
    n = RNG.normal(size=(R, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    spec = PointRowSpec(frame, body, local, coef, n, np.zeros(R))
    w, r = RNG.uniform(0.5, 2, R), RNG.normal(size=R)
    ne = NormalEquations(T, tree)
    ne.add_twist_rows(frame, body, spec.twist_vectors(fr), w, r)
    H, g = ne.assemble(fr.cdof)
    Href, gref = np.zeros_like(H), np.zeros_like(g)
    for k in range(R):
        row = np.zeros(m.nv)
        for e in range(2):
            if body[k, e] < 0:
                continue
            x = fr.xpos[frame[k], body[k, e]] + fr.xmat[frame[k], body[k, e]] @ local[k, e]
            row += coef[k, e] * n[k] @ _jac(m, q[frame[k]], body[k, e], x)
        Href[frame[k]] += w[k] * np.outer(row, row)
        gref[frame[k]] += w[k] * r[k] * row
    assert np.abs(H - Href).max() < 1e-9 * max(1.0, np.abs(Href).max())
    assert np.abs(g - gref).max() < 1e-9 * max(1.0, np.abs(gref).max())
    # The dof-space rows the solver adds late agree with the same Jacobians.
    a = tree.dof_rows(frame, body, spec.twist_vectors(fr), fr.cdof)
    H2 = np.zeros_like(H)
    np.add.at(H2, frame, w[:, None, None] * a[:, :, None] * a[:, None, :])
    assert np.abs(H2 - Href).max() < 1e-9 * max(1.0, np.abs(Href).max())


def test_banded_system_matches_dense_solve():
    T, nv = 9, 7
    A = np.empty((T, nv, nv))
    for t in range(T):
        X = RNG.normal(size=(nv, nv))
        A[t] = X @ X.T + 6.0 * np.eye(nv)
    b1, b2 = RNG.uniform(-1, 1, (T, nv)), RNG.uniform(-0.5, 0.5, (T, nv))
    N = T * nv
    H = np.zeros((N, N))
    i = np.arange(nv)
    for t in range(T):
        H[t * nv : (t + 1) * nv, t * nv : (t + 1) * nv] = A[t]
        for off, b in ((1, b1), (2, b2)):
            if t >= off:
                H[t * nv + i, (t - off) * nv + i] = b[t]
                H[(t - off) * nv + i, t * nv + i] = b[t]
    rhs = RNG.normal(size=(T, nv))
    x = BandedSystem(A.copy(), b1, b2).solve(rhs)
    assert np.abs(x - np.linalg.solve(H, rhs.ravel()).reshape(T, nv)).max() < 1e-10
    assert np.abs(BandedSystem.matvec(A, b1, b2, x) - rhs).max() < 1e-10
    base = BandedSystem(A.copy(), b1, b2)
    R = RNG.normal(size=(T, nv, 3))
    X = base.solve_many(R)
    for j in range(3):
        assert (
            np.abs(X[..., j] - np.linalg.solve(H, R[..., j].ravel()).reshape(T, nv)).max() < 1e-10
        )
    # Rows joining the working set: rank-k updates solved through the old factorisation
    # (twice nested) equal the dense solve of the updated matrix.
    mu = 1e3
    sys_, Hu = base, H.copy()
    for k in (2, 3):
        frames = RNG.integers(0, T, k)
        rows = RNG.normal(size=(k, nv))
        sys_ = UpdatedSystem(sys_, frames, rows, mu)
        for f, a in zip(frames, rows, strict=True):
            u = np.zeros(N)
            u[f * nv : (f + 1) * nv] = a
            Hu += mu * np.outer(u, u)
        ref = np.linalg.solve(Hu, rhs.ravel()).reshape(T, nv)
        assert np.abs(sys_.solve(rhs) - ref).max() < 1e-9 * np.abs(ref).max()
        ref3 = np.linalg.solve(Hu, R.reshape(N, 3)).reshape(T, nv, 3)
        assert np.abs(sys_.solve_many(R) - ref3).max() < 1e-9 * np.abs(ref3).max()


def test_tangent_maps_match_mujoco():
    m = hand_built()
    q = random_qpos(m, 6, seed=1)
    d = RNG.normal(size=(6, m.nv)) * 0.5
    tan = Tangent(m)
    out = tan.integrate(q, d)
    for t in range(6):
        ref = q[t].copy()
        mujoco.mj_integratePos(m, ref, d[t], 1.0)
        # Quaternions may differ by sign only.
        assert np.allclose(out[t], ref, atol=1e-12) or np.allclose(
            np.abs(out[t]), np.abs(ref), atol=1e-12
        )
        v = np.zeros(m.nv)
        mujoco.mj_differentiatePos(m, v, 1.0, q[t], out[t])
        assert np.abs(tan.difference(q[t : t + 1], out[t : t + 1])[0] - v).max() < 1e-10


@pytest.mark.parametrize("fn,sign", [(jr_inv, 1), (jl_inv, -1)])
def test_so3_jacobian_inverses_by_finite_differences(fn, sign):
    for phi in (np.array([0.3, -0.2, 0.5]), np.array([1e-6, 0, 2e-6]), np.array([0, 2.5, 0.4])):
        J = fn(phi)
        eps = 1e-6
        num = np.zeros((3, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = eps
            from act_phys.rotations import quat_mul

            qp, qm = axis_angle_to_quat(phi), axis_angle_to_quat(e)
            if sign > 0:
                num[:, k] = (quat_to_axis_angle(quat_mul(qp, qm)) - phi) / eps
            else:
                num[:, k] = (quat_to_axis_angle(quat_mul(qm, qp)) - phi) / eps
        assert np.abs(J - num).max() < 1e-5


def _fd_check(term: Term, m, q, tol=1e-5):
    """Gauss–Newton gradient of ``Σ r²`` is half the finite-difference gradient."""
    tree, sw, tan = TreeStructure(m), Sweep(m, threads=1), Tangent(m)
    fr = sw(q)
    ne = NormalEquations(len(q), tree)
    f0 = term.linearize(fr, ne)
    _, g = ne.assemble(fr.cdof)
    assert abs(f0 - term.value(fr)) <= 1e-9 * max(1.0, abs(f0))
    num = np.zeros_like(g)
    eps = 1e-6
    for t in range(len(q)):
        for j in range(m.nv):
            dp = np.zeros_like(g)
            dp[t, j] = eps
            fp = term.value(sw(tan.integrate(q, dp), jac=False))
            fm = term.value(sw(tan.integrate(q, -dp), jac=False))
            num[t, j] = (fp - fm) / (2 * eps)
    assert np.abs(num - 2 * g).max() <= tol * max(1.0, np.abs(num).max())


def test_term_gradients_by_finite_differences():
    m = hand_built()
    T = 4
    q = random_qpos(m, T, seed=2, scale=0.5)
    K, S = 6, 3
    bodies = RNG.integers(1, m.nbody, (K, S))
    bodies[0, 1:] = -1
    w = RNG.uniform(0.2, 1, (K, S)) * (bodies >= 0)
    w /= w.sum(1, keepdims=True)
    pts = BlendedPoints(bodies, RNG.normal(0, 0.1, (K, S, 3)), w)
    tgt = RNG.normal(0, 0.5, (T, K, 3))
    vis = RNG.uniform(0, 1, (T, K))
    _fd_check(PointTargets(pts, tgt, vis, sigma=0.05, huber=None), m, q)
    _fd_check(PointTargets(pts, tgt, vis, sigma=0.05, huber=2.0), m, q)
    _fd_check(Closeness(m, random_qpos(m, T, seed=5, scale=0.5), RNG.uniform(0.1, 1, m.nv)), m, q)
    robust = Closeness(
        m, random_qpos(m, T, seed=5, scale=0.5), RNG.uniform(0.1, 1, m.nv), huber=1.0
    )
    z = robust.tan.difference(robust.reference, q) / robust.sigma
    assert np.mean(np.abs(z) > 1.0) > 0.2  # both branches of the loss are exercised
    _fd_check(robust, m, q)
    _fd_check(Smoothness(m, RNG.uniform(0.1, 1, m.nv)), m, q)
    quats = axis_angle_to_quat(RNG.normal(size=(T, 2, 3)))
    _fd_check(OrientationTargets([1, 3], quats, sigma=0.2), m, q)


def test_huber_majorises():
    s = np.linspace(0, 10, 101)
    rho, _ = huber(s, 2.0)
    s0 = 5.0
    rho0, w0 = huber(np.array([s0]), 2.0)
    # w(s0) s² + (ρ(s0) − w(s0) s0²) ≥ ρ(s), with equality at s0.
    assert np.all(w0 * s**2 + rho0 - w0 * s0**2 >= rho - 1e-12)
    assert np.allclose(huber(s, None)[0], s**2)


def test_smoothness_sigma_is_a_half_gain_low_pass():
    fps, fc = 30.0, 6.0
    ss = float(smoothness_sigma(1.0, fps, fc))
    wc = 2 * np.pi * fc / fps
    gain = 1.0 / (1.0 + (1.0 / ss) ** 2 * (2 - 2 * np.cos(wc)) ** 2)
    assert abs(gain - 0.5) < 1e-12


def test_keypoints_with_closed_form_solution():
    """Point targets on a slide joint: the optimum of w_t (x − y)² + c (x − r)² is
    (w y + c r) / (w + c) per frame; the solver reaches it."""
    spec = mujoco.MjSpec()
    b = spec.worldbody.add_body(name="b")
    b.add_joint(name="x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
    b.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0])
    m = spec.compile()
    T = 7
    y = RNG.normal(size=T)
    r = RNG.normal(size=T)
    tgt = np.zeros((T, 1, 3))
    tgt[:, 0, 0] = y
    pts = BlendedPoints.from_pointset(PointSet.from_bodies(m, ["b"]))
    terms = (
        PointTargets(pts, tgt, np.ones((T, 1)), sigma=1.0, huber=None),
        Closeness(m, r[:, None], 0.5),
    )
    sol = solve(Problem(m, r[:, None], 30.0, terms), options=SolverOptions(max_iterations=3))
    expect = (y + 4.0 * r) / 5.0
    assert np.abs(sol.qpos[:, 0] - expect).max() < 1e-9
    assert sol.status == "converged"


def test_robust_closeness_with_closed_form_solution():
    """Far from the reference the Huber closeness pulls with a constant force: the
    optimum of (x − y)²/σt² + ρ(|x − r| / σc), ρ linear beyond c, is y ∓ c σt²/σc
    (while that is more than c σc from r); the solver reaches it."""
    spec = mujoco.MjSpec()
    b = spec.worldbody.add_body(name="b")
    b.add_joint(name="x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
    b.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0])
    m = spec.compile()
    T = 5
    r = np.zeros(T)
    y = np.array([2.0, -3.0, 2.5, -2.2, 3.0])
    tgt = np.zeros((T, 1, 3))
    tgt[:, 0, 0] = y
    pts = BlendedPoints.from_pointset(PointSet.from_bodies(m, ["b"]))
    st, sc, c = 0.5, 1.0, 1.0
    terms = (
        PointTargets(pts, tgt, np.ones((T, 1)), sigma=st, huber=None),
        Closeness(m, r[:, None], sc, huber=c),
    )
    sol = solve(Problem(m, r[:, None], 30.0, terms), options=SolverOptions(ftol=1e-12))
    # d/dx: 2(x − y)/σt² + 2c/σc sign(x − r) = 0
    expect = y - np.sign(y) * c * st**2 / sc
    assert np.all(np.abs(expect - r) > c * sc)
    assert np.abs(sol.qpos[:, 0] - expect).max() < 1e-6  # IRLS converges linearly
    # Least squares would have stopped short of that.
    lsq = (y / st**2 + r / sc**2) / (1 / st**2 + 1 / sc**2)
    assert np.all(np.abs(lsq - expect) > 0.1)


def test_objective_decreases_monotonically_without_constraints():
    m = biped()
    T = 12
    q = standing(T)
    bump = q.copy()
    bump[:, 7] += 0.3 * np.sin(np.linspace(0, 3, T))  # a hip quaternion component
    bump[:, 7:11] /= np.linalg.norm(bump[:, 7:11], axis=1, keepdims=True)
    pts = PointSet.from_bodies(m, ["foot_l", "foot_r", "pelvis"])
    fr = Sweep(m, threads=1)(q, jac=False)
    tgt = fr.points(None, pts.bodies, pts.local)
    terms = (
        PointTargets(BlendedPoints.from_pointset(pts), tgt, sigma=0.01, huber=None),
        Closeness(m, bump, 0.2),
        Smoothness(m, 0.05),
    )
    sol = solve(Problem(m, bump, 30.0, terms), options=SolverOptions(max_iterations=6))
    objs = [h["objective"] for h in sol.history] + [sum(sol.objective.values())]
    assert all(b <= a * (1 + 1e-12) for a, b in itertools.pairwise(objs))
    assert objs[-1] < 0.2 * objs[0]


def test_acceptance_rule_holds_with_constraints():
    """Every accepted step lowers the merit at its multipliers, or lowers the
    infeasibility by 10 % with at most 10 % (+1) more objective."""
    m = biped()
    T = 16
    q = standing(T)
    q[4:12, 2] -= 0.03
    geo = GeometryPoints.from_model(m)
    from retarget.constraints import FloorConstraint

    terms = (Closeness(m, q, 0.05), Smoothness(m, 0.01))
    sol = solve(Problem(m, q, 30.0, terms, (FloorConstraint(geo, 0.0), JointLimits(m))))
    assert sol.history
    for h in sol.history:
        if h["step"] > 0:
            ok = h["merit_after"] <= h["merit_before"] or (
                h["infeasibility_after"] <= 0.9 * h["infeasibility_before"]
                and h["objective_after"] <= 1.1 * h["objective"] + 1.0
            )
            assert ok, h


def test_joint_limit_projection_is_exact():
    m = biped()
    lim = JointLimits(m)
    q = standing(5)
    hip = m.joint("hip_l").qposadr[0]
    q[:, hip : hip + 4] = axis_angle_to_quat(np.array([[2.0, 0.3, 0.0]] * 5))
    knee = m.joint("knee_l").qposadr[0]
    q[:, knee] = -0.4
    assert lim.max_violation(q) > 0.3
    p = lim.project(q)
    assert lim.max_violation(p) <= 1e-12
    # The ball keeps its axis.
    phi = quat_to_axis_angle(p[0, hip : hip + 4])
    assert np.allclose(phi / np.linalg.norm(phi), np.array([2.0, 0.3, 0]) / np.hypot(2.0, 0.3))
    # Values without Jacobians (the line search's) equal the linearisation's, for all
    # rows and for a selection of them.
    fr = Sweep(m, threads=1)(q, jac=True)
    rows = lim.linearize(fr)
    assert np.array_equal(lim.values(fr, rows), rows.value)
    pick = RNG.random(len(rows)) < 0.3
    sub = rows.select(pick)
    assert np.array_equal(lim.values(fr, sub), rows.value[pick])


def test_contact_schedule_detects_a_standing_clip():
    m = biped()
    q = standing(20)
    s = ContactSchedule.detect(m, q, 30.0)
    assert set(s.names) == {"foot_l", "foot_r"}
    assert s.pin.any(axis=1).all()  # both feet planted all the time
    assert np.all(s.snap[s.pin])  # at the floor
    assert np.allclose(s.anchor[s.pin][:, 2], 0.0)


def test_window_bounds_cover_and_overlap():
    for T in (10, 64, 65, 100, 1000):
        b = window_bounds(T, 64, 16)
        assert b[0][0] == 0 and b[-1][1] == T
        assert all(e - a == min(64, T) for a, e in b)
        for (_, e0), (a1, _) in itertools.pairwise(b):
            assert e0 - a1 >= 16
    w = blend_weights(8)
    assert np.all(np.diff(w) > 0) and 0 < w[0] < 0.1 and 0.9 < w[-1] < 1


def test_chains_partition_the_windows():
    for n in (1, 2, 3, 5, 21):
        for k in (1, 2, 3):
            cs = chains(n, k)
            assert len(cs) == min(n, k)
            assert [i for c in cs for i in c] == list(range(n))
            assert max(len(c) for c in cs) - min(len(c) for c in cs) <= 1


def test_a_seam_whose_blend_violates_a_constraint_is_solved_again():
    # Two windows that each meet the floor can meet it otherwise, and their blend then
    # need not (the bird's limit row: 3.0 mm in the floor at the seam of its two
    # chains, 0.2 mm in either). Injected: a solved clip sunk 6 mm over a seam's 8
    # blended frames. The repair window around it lifts them out; the frames held at
    # its ends and every frame outside it stay as they were to the bit.
    from retarget.refine import RefineOptions, build_problem

    m = biped()
    T = 60
    q = standing(T)
    q[:, 2] -= 0.02 * np.sin(np.linspace(0, np.pi, T))  # sinks in and out
    problem, _ = build_problem(m, q, 30.0, options=RefineOptions(reports=False, window=None))
    o = SolverOptions()
    good = solve(problem, None, o).qpos
    assert worst_violation(problem, evaluate(problem, good)[1]) <= o.ctol
    lo, hi, window, boundary = 26, 34, 24, 2
    bad = good.copy()
    bad[lo:hi, 2] -= 0.006
    before = worst_violation(problem, evaluate(problem, bad)[1])
    assert before > 5.0  # tolerance units
    fixed = bad.copy()
    kept = repair_seams(problem, fixed, [(lo, hi)], window, boundary, o)
    assert len(kept) == 1
    assert worst_violation(problem, evaluate(problem, fixed)[1]) <= o.ctol
    a, e = lo - 8, hi + 8  # the repair window: 24 frames centred on the seam
    assert np.array_equal(fixed[: a + boundary], bad[: a + boundary])
    assert np.array_equal(fixed[e - boundary :], bad[e - boundary :])
    assert np.abs(fixed[lo:hi, 2] - good[lo:hi, 2]).max() < 1e-4  # m, back where it was
    # A seam that meets the constraints is not solved again.
    same = good.copy()
    assert repair_seams(problem, same, [(lo, hi)], window, boundary, o) == []
    assert np.array_equal(same, good)


def test_blas_limit_is_restored_after_overlapping_solves():
    from concurrent.futures import ThreadPoolExecutor

    from threadpoolctl import threadpool_info

    before = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    gate = threading.Barrier(2)

    def hold() -> None:
        with blas_threads(1):
            gate.wait()  # both inside at once
            time.sleep(0.01)

    with ThreadPoolExecutor(2) as pool:
        for f in [pool.submit(hold) for _ in range(2)]:
            f.result()
    after = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
    assert after == before


def test_bad_input_and_solver_failure():
    m = biped()
    with pytest.raises(InputError):
        Problem(m, np.zeros((3, m.nq + 1)), 30.0)
    q = standing(3)
    q[1, 0] = np.nan
    with pytest.raises(InputError, match="frame 1"):
        Problem(m, q, 30.0)

    class Broken(Term):
        name = "broken"

        def slice(self, start, stop):
            return self

        def value(self, fr):
            return float("nan")

        def linearize(self, fr, ne):
            return float("nan")

    with pytest.raises(SolverError) as err:
        solve(Problem(m, standing(3), 30.0, (Broken(), Closeness(m, standing(3), 0.1))))
    assert err.value.status == "non_finite"
    assert "broken" in err.value.residuals


def test_tracks_on_a_limb_bent_away_keep_their_weight_and_a_distractor_loses_it():
    # Six tracks on the left shin, a seventh on the shin that drifts off
    # (a distractor). The input's left knee is bent 0.6 rad away from where the tracks
    # were made, in the frames the tracks are seen: judged by their residuals, every
    # shin track would look like an outlier; by the distances between them (a rigid
    # body keeps its distances), only the distractor does.
    rng = np.random.default_rng(14)
    m = biped()
    T = 20
    true = standing(T)
    bent = true.copy()
    knee = m.joint("knee_l").qposadr[0]
    bent[:, knee] += 0.6
    shin = m.body("shin_l").id
    K = 7
    local = np.column_stack(
        (rng.uniform(-0.04, 0.04, K), rng.uniform(-0.04, 0.04, K), rng.uniform(-0.35, -0.05, K))
    )
    # And 14 tracks elsewhere that the input gets right (so the population's typical
    # residual stays small and the outlier scale is the 3 σ asked for).
    rest = np.repeat([m.body(n).id for n in ("pelvis", "thigh_r", "shin_r", "foot_r")], 4)[:14]
    local = np.concatenate((local, rng.uniform(-0.05, 0.05, (14, 3))))
    body = np.concatenate((np.full(K, shin), rest))
    pts = BlendedPoints(body[:, None], local[:, None, :], np.ones((K + 14, 1)))
    tgt = pts.positions(Sweep(m, threads=1)(true, jac=False))
    # The distractor drifts 0.6 m down along the shin, so that its distances to the
    # others change about as fast as it moves (every one of 14 seeds tried passes).
    tgt[:, 6] += np.linspace(0, 0.6, T)[:, None] * np.array([0.0, 0.0, -1.0])
    vis = np.ones((T, K + 14))
    fr = Sweep(m, threads=1)(bent, jac=False)
    sigma = 0.01
    plain = PointTargets(pts, tgt, vis, sigma=sigma, outlier=3.0)
    rigid = PointTargets(pts, tgt, vis, sigma=sigma, outlier=3.0, rigid_consensus=True)
    # Shin points 5–35 cm below the knee move 3–17 cm: all rejected by residual.
    assert plain.track_weights(fr)[:6].max() < 0.3
    w = rigid.track_weights(fr)
    assert w[:6].min() > 0.99 and w[6] < 0.05 and w[7:].min() > 0.99
    # The statistic itself: exact distances give 0 for the six in the first frame
    # (the distractor has not moved yet), and the distractor's is large at the end
    # (the smaller of its residual and the median change of its distances).
    d = rigid.consensus_residuals(fr)
    assert d[0, :6].max() < 1e-9
    assert d[-1, 6] * sigma > 0.1
    assert np.all(d <= plain.residual_norms(fr) + 1e-12)
    # Two shin tracks seen, each the other's one neighbour: they agree (their distance
    # is right), so both keep a consensus residual of 0 (a small body, a hoof or a
    # foot, often carries only two tracks).
    vis2 = np.zeros((T, K + 14))
    vis2[:, :2] = 1.0
    pair = PointTargets(pts, tgt, vis2, sigma=sigma, rigid_consensus=True)
    assert pair.consensus_residuals(fr)[:, :2].max() < 1e-9
    assert plain.residual_norms(fr)[:, :2].min() > 3.0
    # No visible neighbour: the plain residual.
    vis1 = np.zeros((T, K + 14))
    vis1[:, 0] = 1.0
    lone = PointTargets(pts, tgt, vis1, sigma=sigma, rigid_consensus=True)
    assert np.allclose(lone.consensus_residuals(fr)[:, 0], plain.residual_norms(fr)[:, 0])


def test_a_solve_stopped_with_a_violation_is_continued_by_a_restoration_solve():
    # One iteration with a short step cannot lift the feet out of 3 cm of floor: the
    # solve stops with the floor violated by 25 tolerance units, and a restoration
    # solve (only violated rows join the working set) continues from there. It is
    # kept because it lowers the violation; its history follows the first solve's.
    from retarget.optimize import _solve_once, _worst
    from retarget.refine import RefineOptions, build_problem

    m = biped()
    q = standing(24)
    q[6:18, 2] -= 0.03
    # (Smoothness without a target: no plainer terms to fall back to, see below.)
    opts = RefineOptions(reports=False, window=None, smooth_relative=False)
    problem, _ = build_problem(m, q, 30.0, options=opts)
    o = SolverOptions(max_iterations=1, polish_iterations=0, max_step=0.01)
    first = _solve_once(problem, None, o)
    assert first.status == "max_iterations"
    assert _worst(problem, first) == pytest.approx(25.0, abs=0.5)
    sol = solve(problem, None, o)
    assert sol.stats["restorations"] == 1.0 and "relaxations" not in sol.stats
    assert _worst(problem, sol) < 0.6 * _worst(problem, first)
    assert sol.iterations == 2 and len(sol.history) == 2
    assert sol.history[0] == pytest.approx(first.history[0], rel=1e-9)
    # Without the working-set activation there is nothing to restore with.
    plain = solve(problem, None, replace(o, activation=0.0))
    assert "restorations" not in plain.stats
    # A solve that converges is returned as it is.
    done = solve(problem, None, SolverOptions())
    assert done.status == "converged" and "restorations" not in done.stats


def test_a_solve_still_violated_after_restoration_is_redone_with_plainer_terms(monkeypatch):
    # With the smoothness target (the default) the problem has a plainer version (no
    # target). Still violated after the restoration, it is solved from the start with
    # that version and the result kept only if it meets the constraints better. The
    # solves are replaced by recorded ones so that both outcomes are exercised.
    import retarget.optimize as O
    from retarget.refine import RefineOptions, build_problem

    m = biped()
    q = standing(24)
    q[6:18, 2] -= 0.03
    opts = RefineOptions(reports=False, window=None)
    full, _ = build_problem(m, q, 30.0, options=opts)
    plain_terms = tuple(t.relaxed() for t in full.terms)
    assert any(a is not b for a, b in zip(plain_terms, full.terms, strict=True))
    assert all(t.relaxed() is t for t in plain_terms)
    o = SolverOptions(max_iterations=1, polish_iterations=0, max_step=0.01)
    first = O._solve_once(full, None, o)
    restored = O._solve_once(full, first.qpos, replace(o, activation=0.0))
    good = solve(replace(full, terms=plain_terms))
    assert O._worst(full, restored) > o.ctol >= O._worst(full, good)
    calls = []

    def recorded(problem, init, options, outcome):
        calls.append((problem.terms is full.terms, options.activation))
        if problem.terms is not full.terms:
            return outcome
        return first if options.activation > 0 else restored

    for outcome, kept in ((good, True), (first, False)):
        calls.clear()
        monkeypatch.setattr(O, "_solve_once", lambda p, i, op, x=outcome: recorded(p, i, op, x))
        sol = solve(full, None, o)
        assert calls[:2] == [(True, o.activation), (True, 0.0)]
        assert calls[2] == (False, o.activation)  # the plainer problem, from the start
        if kept:
            assert sol.stats["relaxations"] == 1.0 and sol.stats["restorations"] == 1.0
            assert O._worst(full, sol) == pytest.approx(O._worst(full, good))
            n = first.iterations + restored.iterations + good.iterations
            assert sol.iterations == n
            assert len(sol.history) == sum(len(x.history) for x in (first, restored, good))
        else:
            assert "relaxations" not in sol.stats
            assert O._worst(full, sol) == pytest.approx(O._worst(full, restored))


def test_a_failed_step_is_retried_with_the_violated_rows_in_the_working_set():
    # The bundled snake's side-winding clip, refined without tracks: its tail tip dips
    # 47 mm into the floor. Its first step, with those floor rows outside the working
    # set (so their curvature is missing from the majoriser), fails the line search
    # of 4 halvings, and without the retry the solve stops there with 13 mm left in
    # the floor. (With the default 8 halvings a step 1/256 as long is found.)
    from pathlib import Path

    import act_phys
    import mjcf
    from retarget.refine import RefineOptions, refine

    data = Path(__file__).resolve().parents[1] / "examples" / "data"
    asset = act_phys.load_asset(data / "snake-animations.glb")
    built = mjcf.build(asset.skeleton, asset, tuple(asset.clips.values()))
    clip = asset.clip("Side winding")
    q = built.joint_map.to_qpos(clip)
    opts = RefineOptions(reports=False, solver=SolverOptions(max_backtracks=4))
    off = refine(
        built.model,
        q,
        clip.fps,
        options=replace(opts, solver=SolverOptions(max_backtracks=4, retry_violated=False)),
    )
    assert off.solver["status"] == "stalled" and off.solver["iterations"] == 1
    assert off.violation_after["floor"] > 0.01
    res = refine(built.model, q, clip.fps, options=opts)
    assert res.solver["retries"] >= 1
    assert res.violation_after["floor"] < 1e-3
    # The default 8 halvings find a step here with the retry and without it.
    for retry in (True, False):
        o = RefineOptions(reports=False, solver=SolverOptions(retry_violated=retry))
        assert refine(built.model, q, clip.fps, options=o).violation_after["floor"] < 1e-3
