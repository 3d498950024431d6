"""The refine solver against an independent one: the same small constrained problem
solved by IPOPT (through CasADi, on the symbolic kinematics of
:mod:`retarget.casadi_kinematics`) and by :func:`retarget.optimize.solve` (Gauss–Newton,
augmented Lagrangian, working set, on MuJoCo's kinematics) must reach the same optimum."""

from __future__ import annotations

import casadi as ca
import numpy as np
from _refine_models import biped, standing

from retarget.casadi_kinematics import CasadiKinematics
from retarget.constraints import FloorConstraint, GeometryPoints
from retarget.kinematics import PointSet
from retarget.optimize import Problem, SolverOptions, Sweep, Tangent, solve
from retarget.terms import BlendedPoints, Closeness, PointTargets

FPS = 30.0
SIGMA_TRACK = 0.01  # m
SIGMA_CLOSE = 0.05  # m or rad per dof


def _case():
    """Biped, 4 frames: the input lowered 2 cm into the floor with a knee bent; the
    tracks (on every body) put the whole body 1 cm lower than the standing pose, so
    the floor constraints are active at the optimum and hold the feet up against
    the tracks' pull."""
    m = biped()
    T = 4
    ref = standing(T)
    knee = m.joint("knee_l").qposadr[0]
    ref[:, knee] += np.linspace(0.0, 0.3, T)
    ref[:, 2] -= 0.02
    goal = standing(T)
    goal[:, 2] -= 0.01
    names = ["pelvis", "thigh_l", "shin_l", "foot_l", "thigh_r", "shin_r", "foot_r"]
    body = np.array([m.body(n).id for n in names])
    local = np.array([[0.02, 0.01, -0.03 * (i % 3)] for i in range(len(names))])
    targets = Sweep(m, threads=1)(goal, jac=False).xpos[:, body] + np.einsum(
        "tkij,kj->tki",
        Sweep(m, threads=1)(goal, jac=False).xmat[:, body].reshape(T, -1, 3, 3),
        local,
    )
    return m, ref, body, local, targets


def _ours(m, ref, body, local, targets):
    pts = BlendedPoints(body[:, None], local[:, None, :], np.ones((len(body), 1)))
    terms = (
        PointTargets(pts, targets, sigma=SIGMA_TRACK, huber=None, outlier=None, name="tracks"),
        Closeness(m, ref, SIGMA_CLOSE),
    )
    geom = GeometryPoints.from_model(m)
    problem = Problem(m, ref, FPS, terms, (FloorConstraint(geom, 0.0, scale=1e-3),))
    return problem, geom


def _tight(activation: float) -> SolverOptions:
    return SolverOptions(
        ftol=1e-10, xtol=1e-8, ctol=1e-3, max_iterations=40, inner_tol=1e-4, activation=activation
    )


def _ipopt(m, ref, body, local, targets, geom):
    T, nv = ref.shape[0], m.nv
    ck_t = CasadiKinematics(m, PointSet(body, local), compile=False)
    ck_g = CasadiKinematics(m, PointSet(geom.body, geom.local), compile=False)
    opti = ca.Opti()
    D = opti.variable(nv, T)
    cost = 0
    for t in range(T):
        p = ca.reshape(ck_t.fk(ref[t], D[:, t]), 3, len(body))
        cost += ca.sumsqr((p - targets[t].T) / SIGMA_TRACK)
        cost += ca.sumsqr(D[:, t] / SIGMA_CLOSE)
        z = ca.reshape(ck_g.fk(ref[t], D[:, t]), 3, len(geom))[2, :]
        opti.subject_to(z.T - geom.radius >= 0.0)
    opti.minimize(cost)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "tol": 1e-12})
    sol = opti.solve()
    d = np.asarray(sol.value(D)).reshape(nv, T).T
    return Tangent(m).integrate(ref, d), float(sol.value(cost))


def test_gauss_newton_reaches_ipopts_constrained_optimum():
    m, ref, body, local, targets = _case()
    problem, geom = _ours(m, ref, body, local, targets)
    q_ip, f_ip = _ipopt(m, ref, body, local, targets, geom)
    # Tight tolerances, and only rows active at the last linearisation start in the
    # working set (activation 0): the solver's answer is then the optimum's.
    ours = solve(problem, options=_tight(0.0))
    assert ours.status == "converged"
    # Same objective: IPOPT's own value equals ours evaluated at IPOPT's solution.
    fr_ip = Sweep(m, threads=1)(q_ip, jac=False)
    f_ours_at_ip = sum(t.value(fr_ip) for t in problem.terms)
    assert abs(f_ours_at_ip - f_ip) <= 1e-9 * f_ip
    # The constraints bind: without them the optimum would be lower.
    low = GeometryPoints.from_model(m).lowest(fr_ip)
    assert low.min() > -1e-7
    assert np.sum(np.abs(low) < 1e-6) >= 4  # feet held at the floor
    f_ours = sum(ours.objective.values())
    assert ours.violation["floor"] < 1e-6  # m
    assert abs(f_ours - f_ip) <= 1e-5 * f_ip
    diff = np.abs(Tangent(m).difference(q_ip, ours.qpos))
    assert diff.max() < 1e-5  # rad or m

    # From IPOPT's optimum, no step lowers the merit: the solver stays put.
    again = solve(problem, q_ip, options=_tight(0.0))
    assert np.abs(Tangent(m).difference(q_ip, again.qpos)).max() < 1e-7
    assert sum(again.objective.values()) <= f_ip * (1 + 1e-9)


def test_default_working_set_rule_stops_near_the_optimum():
    # The default rule also starts satisfied rows within 0.5 tolerance units of their
    # bound in the working set (fewer working-set changes on the benchmark): a row that
    # should lift off then moves only slowly, and the solve stops short. Measured here:
    # 0.26 % above the optimum after 41 iterations; the bound documents it.
    m, ref, body, local, targets = _case()
    problem, geom = _ours(m, ref, body, local, targets)
    _, f_ip = _ipopt(m, ref, body, local, targets, geom)
    f = sum(solve(problem, options=_tight(0.5)).objective.values())
    assert f_ip <= f <= 1.005 * f_ip
