"""retarget.refine on small cases: every constraint holds afterwards, windows stitch,
clean input stays put, and the CLI writes what it says (never over its input)."""

from __future__ import annotations

import json
from dataclasses import replace

import mujoco
import numpy as np
import pytest
from _refine_models import (
    WORM_LENGTH,
    biped,
    biped_spec,
    biped_with_toes,
    rolling,
    slithering,
    standing,
    two_capsules,
    worm,
)

from act_phys.checks import check
from act_phys.errors import InputError
from act_phys.rotations import axis_angle_to_quat, quat_mul
from act_phys.tracks import SkinPrior, Tracks
from retarget.constraints import (
    ContactOptions,
    ContactSchedule,
    GeometryPoints,
    JointLimits,
    PivotPoints,
)
from retarget.kinematics import PointSet
from retarget.optimize import Sweep, Tangent, solve
from retarget.refine import Keypoints, RefineOptions, build_problem, group_spans, refine

FPS = 30.0
QUIET = RefineOptions(reports=False, window=None)


def _lowest(m, q):
    return GeometryPoints.from_model(m).lowest(Sweep(m, threads=1)(q, jac=False)).min()


def test_foot_pushed_into_the_floor_comes_out():
    m = biped()
    q = standing(24)
    q[6:18, 2] -= 0.03  # 3 cm into the floor
    assert _lowest(m, q) < -0.029
    res = refine(m, q, FPS, options=QUIET)
    assert _lowest(m, res.qpos) >= -1e-4
    # The feet stay planted where they were (the input's feet never slid).
    assert res.violation_after["contact"] < 1e-4


def test_lifted_raises_a_sunk_body_by_its_depth_and_leaves_the_rest():
    from retarget.refine import lifted

    m = biped()
    q = standing(24)
    sunk = q.copy()
    depth = 0.03 * np.sin(np.linspace(0.0, np.pi, 12))  # 0 → 3 cm → 0 over frames 6–17
    sunk[6:18, 2] -= depth
    g = GeometryPoints.from_model(m)
    s = ContactSchedule.detect(m, sunk, FPS)
    for contacts in (None, s):
        out = lifted(m, sunk, g, 0.0, contacts)
        # The standing biped's feet are exactly on the floor (to rounding): lifting by
        # the depth gives the standing pose back, and only the root height moves.
        np.testing.assert_allclose(out, q, rtol=0, atol=1e-12)
        assert np.array_equal(np.delete(out, 2, axis=1), np.delete(sunk, 2, axis=1))
    above = q.copy()
    above[:, 2] += 0.01
    assert lifted(m, above, g, 0.0) is above  # nothing below the floor: the input itself
    # The body rolled 0.1 rad: one foot 10 mm into the floor, the other about as far
    # above it, both in contact. By the limb ends in contact (the median of their
    # depths, their mean here) next to nothing is lifted, the other foot would float;
    # by the lowest point, all of it.
    tilted = q.copy()
    tilted[:, 3:7] = [np.cos(0.05), 0.0, np.sin(0.05), 0.0]
    tilted[:, 2] -= 0.87 * (1.0 - np.cos(0.1))
    low = g.lowest(Sweep(m, threads=1)(tilted, jac=False))
    s2 = ContactSchedule.detect(m, tilted, FPS)
    assert s2.in_contact.all() and -low.min() > 0.009
    by_contacts = lifted(m, tilted, g, 0.0, s2)[:, 2] - tilted[:, 2]
    d = np.stack([-low[:, np.isin(g.body, [b])].min(axis=1) for b in s2.bodies], axis=1)
    np.testing.assert_allclose(by_contacts, np.maximum(d.mean(axis=1), 0.0), atol=1e-12)
    assert by_contacts.max() < 5e-4
    np.testing.assert_allclose(
        lifted(m, tilted, g, 0.0)[:, 2] - tilted[:, 2], -low.min(axis=1), atol=1e-12
    )
    # No free root (two capsules on world joints): nothing to lift.
    m2 = two_capsules()
    q2 = np.tile(m2.qpos0, (5, 1)) - 1.0
    assert lifted(m2, q2, GeometryPoints.from_model(m2), 10.0) is q2


def test_refine_from_the_lifted_start_ends_where_the_input_start_does():
    # The start is only where the solve begins: both reach the same constrained
    # minimum of the same objective (the closeness is to the input either way).
    m = biped()
    q = standing(24)
    q[6:18, 2] -= 0.03
    a = refine(m, q, FPS, options=QUIET)
    b = refine(m, q, FPS, options=replace(QUIET, lift_start=False))
    assert _lowest(m, a.qpos) >= -1e-4 and _lowest(m, b.qpos) >= -1e-4
    assert np.abs(a.qpos - b.qpos).max() < 1e-3
    total = [sum(r.objective_after.values()) for r in (a, b)]
    assert total[0] == pytest.approx(total[1], rel=1e-3)
    assert a.solver["iterations"] <= b.solver["iterations"]


def test_sliding_contact_is_planted():
    m = biped()
    T = 24
    q = standing(T)
    q[:, 0] += 0.004 * np.arange(T)  # the whole body slides 4 mm/frame
    before = check(m, q, FPS)
    assert before.summary["foot_skating_mm"] > 3.5
    res = refine(m, q, FPS, options=QUIET)
    c = check(m, res.qpos, FPS).families["contact"]
    slide_mm = c.series["slide_speed"] / FPS * 1000.0
    assert c.series["in_contact"][2:-2].all()
    assert slide_mm[c.series["in_contact"]].max() < 1.0


def _turning_about_the_left_toe(T: int = 24, rate: float = 0.02):
    """(qpos, pivot point) of the biped standing with its left sole tipped 0.1 mm
    toe-down (so that the toe end is its lowest point) while the whole body turns
    ``rate`` rad/frame about the vertical through that point's bottom."""
    m = biped()
    q = standing(T)
    g = GeometryPoints.from_model(m)
    foot = m.body("foot_l").id
    ends = np.flatnonzero(g.body == foot)
    toe, heel = ends[np.argmax(g.local[ends, 1])], ends[np.argmin(g.local[ends, 1])]
    ankle = m.joint("ankle_l").qposadr[0]
    for sign in (1.0, -1.0):  # the pitch that puts the toe end down
        rv = np.array([-0.1 + sign * 0.1e-3 / 0.15, 0.0, 0.0])
        q[:, ankle : ankle + 4] = axis_angle_to_quat(rv)
        low = g.lowest(Sweep(m, threads=1)(q[:1], jac=False))[0]
        if low[toe] < low[heel]:
            break
    q[:, 2] -= g.lowest(Sweep(m, threads=1)(q, jac=False)).min(axis=1)
    fr = Sweep(m, threads=1)(q[:1], jac=False)
    p = fr.points(None, g.body[[toe]], g.local[[toe]])[0, 0]
    p[2] -= g.radius[toe]
    th = rate * np.arange(T)
    c, sn = np.cos(th), np.sin(th)
    d = q[:, :3] - p
    q[:, 0] = p[0] + c * d[:, 0] - sn * d[:, 1]
    q[:, 1] = p[1] + sn * d[:, 0] + c * d[:, 1]
    yaw = np.stack((np.cos(th / 2), 0 * th, 0 * th, np.sin(th / 2)), axis=1)
    q[:, 3:7] = quat_mul(yaw, q[:, 3:7])
    return q, p


def test_a_foot_turning_about_its_planted_end_lifts_the_other_end():
    # The biped's left sole lies (nearly) flat, its toe end 0.1 mm lower than its heel
    # end, while the body turns 0.02 rad/frame about the toe end. Refine plants the toe
    # end; the heel end, 0.15 m away, then scrapes 3 mm/frame along the floor (the
    # horse hoof of BENCHMARKS.md). The pivot rows hold it lift_rel × scale above the
    # planted point, so the lowest point, whose slide the checks measure, is the
    # planted one.
    m = biped()
    T = 24
    q, _ = _turning_about_the_left_toe(T)
    g = GeometryPoints.from_model(m)
    lift = 5e-4 * 0.8
    # Exact tracks of the clip (the rows come with tracks only: without, the
    # closeness alone would decide how the lift is made).
    tracks, skin = _tracks_on(m, q, np.random.default_rng(3))
    gaps, slide = {}, {}
    for on in (True, False):
        contact = ContactOptions() if on else ContactOptions(pivot_lift_rel=None)
        res = refine(m, q, FPS, tracks=tracks, skin=skin, options=replace(QUIET, contact=contact))
        s = res.contacts
        assert s is not None and s.names[0] == "foot_l"
        fr = Sweep(m, threads=1)(res.qpos, jac=False)
        low = g.lowest(fr)
        t = np.flatnonzero(s.hold[:, 0] & s.snap[:, 0])
        assert len(t) >= T - 2
        ends = np.flatnonzero(g.body == s.bodies[0])
        d = np.linalg.norm(g.local[ends] - s.local[t[0], 0], axis=1) - g.radius[ends]
        near, far = ends[np.argmin(np.abs(d))], ends[np.argmax(np.abs(d))]
        assert g.local[near, 1] > g.local[far, 1]  # planted at the toe end
        zp = fr.points(t, np.full(len(t), s.bodies[0]), s.local[t, 0])[:, 2]
        np.testing.assert_allclose(zp, 0.0, atol=1e-4)  # planted at the floor
        gaps[on] = low[t, far] - zp
        assert res.violation_after["contact"] < 1e-4
        c = check(m, res.qpos, FPS).families["contact"]
        slide[on] = c.series["slide_speed"][1:-1, 0] / FPS * 1000.0  # mm/frame
    # On: the heel end lifted by the lift (0.1 mm in the input), and the checks'
    # contact point is the planted toe end (no slide). Off: the heel end stays where
    # the input has it, 0.1 mm up, touching by any tolerance a contact test would use.
    assert gaps[True][1:-1].min() >= lift - 1e-5
    assert np.median(gaps[True]) < 1.1 * lift  # no higher than asked, mostly
    assert slide[True].max() < 0.3
    assert gaps[False].min() < 0.25 * lift
    # The same in windows (the points sliced with their window), in one chain and two.
    for workers in (1, None):
        opts = RefineOptions(reports=False, window=12, overlap=4, workers=workers)
        win = refine(m, q, FPS, tracks=tracks, skin=skin, options=opts)
        assert win.solver["windows"] >= 3
        fw = Sweep(m, threads=1)(win.qpos, jac=False)
        zw = fw.points(t, np.full(len(t), s.bodies[0]), s.local[t, 0])[:, 2]
        assert (g.lowest(fw)[t, far] - zw)[1:-1].min() >= lift - 2e-5
        assert win.violation_after["pivot"] < 2e-5
    # The points held, chosen on the input: the heel end in every held frame.
    p = PivotPoints.select(
        s, g, Sweep(m, threads=1)(q, jac=False), lift=lift, lever=0.008, step=0.025 * 0.8 / FPS
    )
    assert set(p.body.tolist()) == {0} and set(p.point.tolist()) == {far}
    assert len(p) >= T - 2
    sl = p.slice(5, 15)
    assert np.array_equal(sl.frame, p.frame[(p.frame >= 5) & (p.frame < 15)] - 5)
    # The lift ramps in from a frame left free: none here inside the phase.
    np.testing.assert_allclose(p.height[(p.frame > 0) & (p.frame < T - 1)], lift)
    # Without tracks refine adds none.
    problem, _ = build_problem(m, q, FPS, options=QUIET)
    assert "pivot" not in [c.name for c in problem.constraints]
    problem, _ = build_problem(m, q, FPS, tracks=tracks, skin=skin, options=QUIET)
    assert "pivot" in [c.name for c in problem.constraints]


def _dragged_rolling(T: int = 24):
    """(model, qpos, detected schedule, chains of the left foot) of :func:`rolling`
    with the whole body dragged 3 mm/frame along y."""
    m = biped_with_toes()
    q = rolling(T)
    q[:, 1] += 0.003 * np.arange(T)
    s = ContactSchedule.detect(m, q, FPS)
    return m, q, s, [c for c in s.chains() if s.names[c[0][0]] == "foot_l"]


def test_dragged_foot_rolling_heel_to_toe_is_planted_through_the_hand_over():
    # The left foot rocks from heel to toe while the whole body slides 3 mm/frame: its
    # contact has two phases, on the foot (heel) and on the toe. Planted at their own
    # phase means, the two points would be 3 mm x 12 frames further apart than the foot
    # allows, and the foot would jump by that at the hand-over (17 mm/frame measured
    # before the chain's anchors were made consistent).
    m, q, s, left = _dragged_rolling()
    assert len(left) == 1 and [s.names[b] for b, _, _ in left[0]] == ["foot_l", "toe_l"]
    res = refine(m, q, FPS, options=QUIET)
    c = check(m, res.qpos, FPS).families["contact"]
    slide_mm = c.series["slide_speed"] / FPS * 1000.0
    ic = c.series["in_contact"]
    assert ic.all()
    assert slide_mm[ic].max() < 1.0


def _point_path(m, q, s, b, a, e):
    fr = Sweep(m, threads=1)(q, jac=False)
    return fr.points(np.arange(a, e), np.full(e - a, s.bodies[b]), s.local[a:e, b])


def test_a_chain_that_slides_as_a_whole_is_planted_about_its_middle():
    # The dragged rolling foot: heel and toe slide alike (3 mm/frame). The chain is
    # planted with the offset between the two points at the hand-over, about its
    # middle: the heel ahead of its own mean path position, the toe behind its own.
    m, q, s, (chain,) = _dragged_rolling()
    (heel_b, ha, he), (toe_b, ta, te) = chain
    heel = _point_path(m, q, s, heel_b, ha, he)
    toe = _point_path(m, q, s, toe_b, ta, te)
    fr = Sweep(m, threads=1)(q, jac=False)
    heel_at_handover = fr.points(
        np.array([ta]), np.array([s.bodies[heel_b]]), s.local[ha : ha + 1, heel_b]
    )
    handover = toe[0, :2] - heel_at_handover[0, :2]
    assert np.allclose(s.anchor[ta, toe_b, :2] - s.anchor[ha, heel_b, :2], handover, atol=1e-9)
    heel_off = heel[:, 1].mean() - s.anchor[ha, heel_b, 1]
    toe_off = toe[:, 1].mean() - s.anchor[ta, toe_b, 1]
    # The slide between the phase middles, split between the two (equal lengths).
    lag = 0.003 * ((te - ta) + (he - ha)) / 2
    assert heel_off < -0.25 * lag and toe_off > 0.25 * lag
    assert abs(toe_off - heel_off - lag) < 2e-3


def test_a_fast_landing_is_not_planted_and_the_stance_after_it_stays_where_it_stands():
    # The heel comes down sliding 20 mm/frame (a landing: 7.5 times the still step)
    # and the toe then stands still. The landing is not planted (only the stance is);
    # refine leaves the stance within 3 mm of where it stands.
    m = biped_with_toes()
    T = 24
    q = rolling(T)
    keep_all = ContactOptions(landing_factor=None)
    s0 = ContactSchedule.detect(m, q, FPS, options=keep_all)
    (_, ha, he), (toe_b, ta, te) = next(c for c in s0.chains() if len(c) == 2)
    q[:, 1] += 0.02 * np.minimum(np.arange(T), ta)
    s = ContactSchedule.detect(m, q, FPS)
    left = [c for c in s.chains() if s.names[c[0][0]] in ("foot_l", "toe_l")]
    assert [[(s.names[b], a, e) for b, a, e in c] for c in left] == [[("toe_l", ta, te)]]
    toe = _point_path(m, q, s, toe_b, ta, te)
    assert np.ptp(toe[:, :2], axis=0).max() < 2e-3  # the toe does stand
    assert np.allclose(s.anchor[ta, toe_b, :2], toe[:, :2].mean(axis=0), atol=1e-12)
    res = refine(m, q, FPS, options=QUIET)
    after = _point_path(m, res.qpos, s, toe_b, ta, te)
    assert np.abs(after[:, :2] - toe[:, :2]).max() < 3e-3
    # Every phase planted: the chain keeps the landing, and is planted where it
    # stands all the same. Chained from the landing (at its mean), the stance would
    # be 0.13 m from where it stands; it is within 3 mm (the landing weighs 2 %).
    s = ContactSchedule.detect(m, q, FPS, options=keep_all)
    left = [c for c in s.chains() if s.names[c[0][0]] == "foot_l"]
    assert [[(s.names[b], a, e) for b, a, e in c] for c in left] == [
        [("foot_l", ha, he), ("toe_l", ta, te)]
    ]
    assert np.linalg.norm(s.anchor[ta, toe_b, :2] - toe[:, :2].mean(axis=0)) < 3e-3
    opt = RefineOptions(reports=False, window=None, contact=keep_all)
    after = _point_path(m, refine(m, q, FPS, options=opt).qpos, s, toe_b, ta, te)
    assert np.abs(after[:, :2] - toe[:, :2]).max() < 3e-3


def test_a_foot_still_arriving_or_already_leaving_is_not_planted_in_those_frames():
    # The standing biped glides in at 60 mm/frame for two frames (its feet within the
    # contact height: a hoof comes down sliding), stands still, and glides out again.
    # Only the still frames are planted; the glide keeps its pace after refine.
    m = biped()
    T = 24
    q = standing(T)
    t = np.arange(T)
    q[:, 0] += np.where(t < 2, -0.06 * (2 - t), np.where(t > 21, 0.06 * (t - 21), 0.0))
    s = ContactSchedule.detect(m, q, FPS)
    assert sorted((s.names[b], a, e) for b, a, e in s.phases()) == [
        ("foot_l", 2, 22),
        ("foot_r", 2, 22),
    ]
    res = refine(m, q, FPS, options=QUIET)
    assert np.abs(np.diff(res.qpos[:3, 0]) - 0.06).max() < 5e-3
    assert np.abs(np.diff(res.qpos[21:, 0]) - 0.06).max() < 5e-3
    c = check(m, res.qpos, FPS).families["contact"]
    # (The checks' speed is a central difference: frames 2 and 21 see half the glide.)
    slide_mm = c.series["slide_speed"][3:21] / FPS * 1000.0
    assert slide_mm.max() < 1.0
    # Every frame planted without the option: the feet are held while the body
    # glides, and refine has to stop the glide.
    keep = ContactOptions(arrival_factor=None)
    s = ContactSchedule.detect(m, q, FPS, options=keep)
    assert sorted((s.names[b], a, e) for b, a, e in s.phases()) == [
        ("foot_l", 0, 24),
        ("foot_r", 0, 24),
    ]
    held = refine(m, q, FPS, options=replace(QUIET, contact=keep))
    assert np.abs(np.diff(held.qpos[:3, 0])).max() < 0.03


def test_a_foot_still_rolling_onto_its_sole_is_not_planted_until_it_is_down():
    # The biped's left foot comes down heel first: pitched 0.14 rad toe-up in frame 0,
    # flat (its toe end lowest) from frame 4. The phase is put at the floor, and its
    # point, the toe end, is 21 mm above the sole's lowest point in frame 0 (within the
    # contact height, 24 mm, and too slow for the arrival test), 8 mm from its anchor.
    # Planted only from the frame it is within rise_rel (4 mm) of the sole, refine
    # keeps the roll; planted from the first frame (rise_rel None), the contact rows
    # hold the toe at its anchor while the foot rolls.
    m = biped()
    T = 24
    q = standing(T)
    ankle = m.joint("ankle_l").qposadr[0]
    pitch = np.full(T, -0.01)
    pitch[:4] = [0.14, 0.11, 0.08, 0.05]
    rv = np.zeros((T, 3))
    rv[:, 0] = -0.1 + pitch
    q[:, ankle : ankle + 4] = axis_angle_to_quat(rv)
    q[:, 2] -= GeometryPoints.from_model(m).lowest(Sweep(m, threads=1)(q, jac=False)).min(axis=1)
    assert ContactOptions().rise_rel * 0.8 < 0.005
    foot = m.body("foot_l").id

    def toe_y(qpos, s):
        loc = s.local[T - 1, list(s.names).index("foot_l")]
        fr = Sweep(m, threads=1)(qpos, jac=False)
        return fr.points(np.arange(4), np.full(4, foot), np.tile(loc, (4, 1)))[:, 1]

    for opt, first in ((ContactOptions(), 4), (ContactOptions(rise_rel=None), 0)):
        s = ContactSchedule.detect(m, q, FPS, options=opt)
        assert sorted((s.names[b], a, e) for b, a, e in s.phases()) == [
            ("foot_l", first, T),
            ("foot_r", 0, T),
        ]
        res = refine(m, q, FPS, options=replace(QUIET, contact=opt))
        moved = np.abs(toe_y(res.qpos, s) - toe_y(q, s))
        if first:
            assert moved.max() < 4e-3
        else:
            held = s.anchor[0, list(s.names).index("foot_l"), 1]
            assert np.abs(toe_y(res.qpos, s) - held).max() < 1e-3
            assert moved[0] > 7e-3


def test_a_held_phase_after_one_let_go_is_planted_at_its_own_position():
    # The heel-to-toe chain of the dragged rolling foot, planted about its middle. With
    # the heel let go (its tracks slide), the heel's place in the chain says nothing,
    # and the toe must sit at its own mean position.
    m, q, s, (chain,) = _dragged_rolling()
    (heel_b, ha, he), (toe_b, ta, te) = chain
    fr = Sweep(m, threads=1)(q, jac=False)
    own = _point_path(m, q, s, toe_b, ta, te)[:, :2].mean(axis=0)
    assert np.linalg.norm(own - s.anchor[ta, toe_b, :2]) > 5e-3
    hold = s.hold.copy()
    hold[ha:he, heel_b] = False
    step = 0.1 * 0.8 / FPS
    r = s.with_hold(hold, fr, step)
    assert np.allclose(r.anchor[ta:te, toe_b, :2], own, atol=1e-9)
    assert not r.hold[ha:he, heel_b].any() and r.hold[ta:te, toe_b].all()
    # The heel is its own chain now; every other anchor is untouched.
    assert [(heel_b, ha, he)] in r.chains() and [(toe_b, ta, te)] in r.chains()
    other = np.ones(s.anchor.shape[:2], bool)
    other[ta:te, toe_b] = False
    assert np.array_equal(r.anchor[other], s.anchor[other])
    # The toe let go instead: the heel, before it, sits at its own mean.
    hold = s.hold.copy()
    hold[ta:te, toe_b] = False
    r = s.with_hold(hold, fr, step)
    heel_own = _point_path(m, q, s, heel_b, ha, he)[:, :2].mean(axis=0)
    assert np.allclose(r.anchor[ha:he, heel_b, :2], heel_own, atol=1e-9)
    # Nothing let go: the same schedule.
    assert np.array_equal(s.with_hold(s.hold, fr, step).anchor, s.anchor)


def test_hinge_past_its_limit_ends_inside_it():
    m = biped()
    q = standing(24)
    knee = m.joint("knee_l").qposadr[0]
    q[6:18, knee] = -0.3  # range [0, 2]: 0.3 rad past the lower bound
    res = refine(m, q, FPS, options=QUIET)
    assert res.qpos[:, knee].min() >= -1e-6
    assert JointLimits(m).max_violation(res.qpos) <= 1e-6
    assert check(m, res.qpos, FPS).summary["joint_limit_max_deg"] <= np.degrees(1e-6)


def test_overlapping_capsules_are_separated():
    m = two_capsules()
    q = np.tile(m.qpos0, (6, 1))
    d = mujoco.MjData(m)

    def dist(qq):
        out = []
        for x in qq:
            d.qpos[:] = x
            mujoco.mj_kinematics(m, d)
            out.append(mujoco.mj_geomDistance(m, d, 0, 1, 1.0, None))
        return np.array(out)

    assert dist(q).max() < -0.029
    res = refine(
        m,
        q,
        FPS,
        contacts=False,
        options=RefineOptions(reports=False, window=None, floor_constraint=False),
    )
    assert dist(res.qpos).min() >= 0.0
    assert res.violation_after["self_collision"] <= 1e-6
    # The input penetrates: a pass without self-collision first, the constrained one
    # from it.
    assert res.solver["passes"] == 2


def _tracks_on(m, q, rng, n=40):
    """Exact one-joint tracks on random bodies (skin joint j = body j + 1)."""
    bodies = rng.integers(1, m.nbody, n)
    anchors = rng.normal(0, 0.05, (n, 1, 3))
    skin = SkinPrior((bodies - 1)[:, None], np.ones((n, 1)), m.nbody - 1, anchors)
    fr = Sweep(m, threads=1)(q, jac=False)
    x = fr.points(None, bodies, anchors[:, 0])
    return Tracks(x, fps=FPS), skin


def test_clean_motion_with_its_tracks_is_left_alone():
    m = biped()
    T = 30
    q = standing(T)
    # A gentle squat: knees and hips flex, the root follows so the feet stay planted.
    tracks, skin = _tracks_on(m, q, np.random.default_rng(1))
    res = refine(m, q, FPS, tracks=tracks, skin=skin, options=QUIET)
    ids = np.arange(1, m.nbody)
    moved = np.linalg.norm(
        Sweep(m)(res.qpos, jac=False).xpos[:, ids] - Sweep(m)(q, jac=False).xpos[:, ids], axis=-1
    )
    assert moved.max() < 1e-3
    assert res.objective_after["tracks"] <= res.objective_before["tracks"] + 1e-6


def test_a_slide_the_tracks_show_is_followed_and_one_they_deny_is_removed():
    m = biped()
    T = 24
    still = standing(T)
    sliding = still.copy()
    sliding[:, 1] += 0.01 * np.arange(T)  # 10 mm/frame = 0.3 m/s, over the 0.16 skate speed

    def slide_mm(q):
        c = check(m, q, FPS).families["contact"]
        return c.series["slide_speed"][c.series["in_contact"]].mean() / FPS * 1000.0

    # Tracks that slide with the input: the feet lose their contact rows, and the
    # refined motion keeps sliding with its tracks.
    tracks, skin = _tracks_on(m, sliding, np.random.default_rng(2))
    res = refine(m, sliding, FPS, tracks=tracks, skin=skin, options=QUIET)
    assert res.contacts.pin.any() and not res.contacts.hold.any()
    assert res.to_dict()["contacts"]["sliding_phases"] == len(res.contacts.phases())
    assert slide_mm(res.qpos) > 9.0
    # Tracks that stand still under the same sliding input (a dragged character): the
    # feet are held, and the refined motion stands with its tracks.
    tracks, skin = _tracks_on(m, still, np.random.default_rng(2))
    res = refine(m, sliding, FPS, tracks=tracks, skin=skin, options=QUIET)
    assert res.contacts.hold[res.contacts.pin].all()
    assert slide_mm(res.qpos) < 1.0
    # The option off: held whatever the tracks say.
    tracks, skin = _tracks_on(m, sliding, np.random.default_rng(2))
    off = RefineOptions(reports=False, window=None, slide_from_tracks=False)
    res = refine(m, sliding, FPS, tracks=tracks, skin=skin, options=off)
    assert res.contacts.hold[res.contacts.pin].all()
    assert slide_mm(res.qpos) < 1.0


def test_a_slow_slide_the_tracks_show_over_a_long_way_is_followed():
    # 3 mm/frame = 0.09 m/s, under the 0.16 m/s skate speed, but 69 mm over the clip:
    # further than the 16 mm (2 % of the 0.8 m scale) a planted point may be carried.
    m = biped()
    T = 24
    slow = standing(T)
    slow[:, 1] += 0.003 * np.arange(T)
    tracks, skin = _tracks_on(m, slow, np.random.default_rng(4))
    res = refine(m, slow, FPS, tracks=tracks, skin=skin, options=QUIET)
    assert res.contacts.pin.any() and not res.contacts.hold.any()
    fr = Sweep(m, threads=1)(res.qpos, jac=False)
    ref = Sweep(m, threads=1)(slow, jac=False)
    assert np.abs(fr.xpos[:, 1:] - ref.xpos[:, 1:]).max() < 1e-3
    # By speed alone it is held, and the feet stand at the middle of their slide.
    speed_only = RefineOptions(reports=False, window=None, slide_travel_rel=None)
    res = refine(m, slow, FPS, tracks=tracks, skin=skin, options=speed_only)
    assert res.contacts.hold[res.contacts.pin].all()
    # A sway with no net velocity (30 mm back and forth, the least-squares slope ~0):
    # its spread says the point moves.
    sway = standing(T)
    sway[:, 1] += 0.03 * np.cos(2 * np.pi * np.arange(T) / (T - 1))
    tracks, skin = _tracks_on(m, sway, np.random.default_rng(4))
    assert not refine(m, sway, FPS, tracks=tracks, skin=skin, options=QUIET).contacts.hold.any()
    res = refine(m, sway, FPS, tracks=tracks, skin=skin, options=speed_only)
    assert res.contacts.hold[res.contacts.pin].all()
    # Tracks that stand still (5 mm noise on 40 tracks) keep the feet held.
    still = standing(T)
    tracks, skin = _tracks_on(m, still, np.random.default_rng(4))
    noisy = Tracks(
        tracks.positions + np.random.default_rng(5).normal(0, 0.005, tracks.positions.shape),
        fps=FPS,
    )
    res = refine(m, slow, FPS, tracks=noisy, skin=skin, options=QUIET)
    assert res.contacts.hold[res.contacts.pin].all()
    with pytest.raises(InputError, match="slide_travel_rel"):
        RefineOptions(slide_travel_rel=0.0)


def test_a_contact_group_spans_the_path_between_its_bodies():
    # The worm's belly: four segments in a chain, three bone lengths from end to end;
    # a toe 0.1 m ahead and 0.04 m below its ankle; a foot alone spans nothing.
    q = slithering(4)
    assert group_spans(worm(), ContactSchedule.detect(worm(), q, FPS)) == {
        0: pytest.approx(3 * WORM_LENGTH, abs=1e-12)
    }
    m = biped_with_toes()
    spans = group_spans(m, ContactSchedule.detect(m, rolling(8), FPS))
    assert spans and all(v == pytest.approx(np.hypot(0.1, 0.04), abs=1e-12) for v in spans.values())
    m = biped()
    assert set(group_spans(m, ContactSchedule.detect(m, standing(8), FPS)).values()) == {0.0}


def test_without_tracks_a_body_lying_on_the_floor_keeps_its_slide():
    # The worm slides 5 mm/frame (0.15 m/s, over the 0.05 m/s skate speed) and sways:
    # its belly (a contact group 0.9 of its scale long) lies on the floor, so without
    # tracks its slide is how it moves and is kept.
    m = worm()
    q = slithering(40)
    res = refine(m, q, FPS, options=QUIET)
    assert res.contacts.pin.any() and not res.contacts.hold.any()
    assert res.to_dict()["contacts"]["sliding_phases"] == len(res.contacts.phases())
    pos = Sweep(m, threads=1)(res.qpos, jac=False).xpos[:, 1:]
    ref = Sweep(m, threads=1)(q, jac=False).xpos[:, 1:]
    assert np.abs(pos - ref).max() < 1e-3
    # Held as a legged character's would be, the belly is pinned and the worm is
    # dragged back from its input by about half its 0.2 m slide.
    held = refine(m, q, FPS, options=replace(QUIET, slide_lying_rel=None))
    assert held.contacts.hold[held.contacts.pin].all()
    pos = Sweep(m, threads=1)(held.qpos, jac=False).xpos[:, 1:]
    assert np.abs(pos - ref).max() > 0.05
    # A group longer than the worm's is not lying: held.
    long = refine(m, q, FPS, options=replace(QUIET, slide_lying_rel=1.0))
    assert long.contacts.hold[long.contacts.pin].all()
    with pytest.raises(InputError, match="slide_lying_rel"):
        RefineOptions(slide_lying_rel=0.0)


def test_contacts_of_an_input_sunk_deep_are_detected_on_a_first_pass():
    m = biped()
    T = 20
    still = standing(T)
    tracks, skin = _tracks_on(m, still, np.random.default_rng(3))
    for depth, redetected in ((0.02, False), (0.2, True)):  # scale 0.8: threshold 0.08 m
        sunk = still.copy()
        sunk[:, 2] -= depth
        res = refine(m, sunk, FPS, tracks=tracks, skin=skin, options=QUIET)
        assert res.solver["contacts_redetected"] is redetected
        assert _lowest(m, res.qpos) >= -1e-4
        # Both feet planted in every frame, where the tracks stand.
        assert res.contacts.pin.any(axis=1).all() and res.contacts.hold.any(axis=1).all()
        fr = Sweep(m, threads=1)(res.qpos, jac=False)
        ref = Sweep(m, threads=1)(still, jac=False)
        assert np.abs(fr.xpos[:, 1:] - ref.xpos[:, 1:]).max() < 2e-3
    off = RefineOptions(reports=False, window=None, redetect_depth_rel=None)
    res = refine(m, sunk, FPS, tracks=tracks, skin=skin, options=off)
    assert res.solver["contacts_redetected"] is False
    # Without tracks the first pass is the floor and the smoothness alone: it lifts
    # the body out, and both feet are planted on the floor from there.
    res = refine(m, sunk, FPS, options=QUIET)
    assert res.solver["contacts_redetected"] is True
    assert _lowest(m, res.qpos) >= -1e-4
    assert res.contacts.pin.any(axis=1).all() and res.contacts.hold.any(axis=1).all()
    fr = Sweep(m, threads=1)(res.qpos, jac=False)
    assert np.abs(fr.xpos[:, 1:] - ref.xpos[:, 1:]).max() < 2e-3  # standing again


def test_windows_agree_with_one_window():
    m = biped()
    T = 40
    q = standing(T)
    q[:, 2] -= 0.02 * np.sin(np.linspace(0, np.pi, T))  # sinks in and out
    knee = m.joint("knee_r").qposadr[0]
    q[:, knee] += 0.2 * np.sin(np.linspace(0, 2 * np.pi, T))
    # The default closeness is nearly an L1 norm, whose minimum is flat along the
    # corrections it leaves (a whole-clip solve from the one-piece result still moves
    # an ankle 0.02 rad for 1 % of objective): stationarity in the joints is checked
    # with RefineOptions.least_squares's least-squares closeness, in the objective with both.
    lsq = RefineOptions.least_squares()
    fields = ("closeness_rel", "closeness_max_rad", "closeness_huber", "smooth_closeness_rel")
    # (2.2e-3 measured since ContactOptions.rise_rel, which ends the pitching right
    # foot's phase 5 frames earlier; 1.5e-3 before.)
    for close, move_tol in (({f: getattr(lsq, f) for f in fields}, 3e-3), ({}, None)):
        _windows_agree(m, q, close, move_tol)


def _windows_agree(m, q, close, move_tol):
    one = refine(m, q, FPS, options=replace(QUIET, **close))
    f_one = sum(one.objective_after.values())
    jerk_one = np.abs(np.diff(np.diff(one.qpos[:, 7:], axis=0), n=2, axis=0)).max()
    problem, _ = build_problem(m, q, FPS, options=replace(QUIET, **close))
    # Windows in one sequence, and in two chains solved at once in threads (the
    # default on two cores).
    for workers, n_chains in ((1, 1), (None, 2)):
        win = refine(
            m,
            q,
            FPS,
            options=RefineOptions(reports=False, window=16, overlap=6, workers=workers, **close),
        )
        assert win.solver["windows"] >= 3
        assert win.solver["chains"] == n_chains
        # The problem is not convex (the contact height follows whichever geometry
        # point is lowest), so windows and one piece may settle in different minima;
        # what must hold is that the stitched clip is as good a solution of the
        # whole-clip problem: no higher objective, and a whole-clip solve started from
        # it stays there.
        f_win = sum(win.objective_after.values())
        assert f_win <= 1.01 * f_one
        again = solve(problem, win.qpos)
        assert sum(again.objective.values()) >= 0.99 * f_win
        if move_tol is not None:
            diff = np.abs(Tangent(m).difference(again.qpos, win.qpos))
            assert diff.max() < move_tol  # rad or m
        assert _lowest(m, win.qpos) >= -1e-4
        # No seam: the jerk at the window joins is no larger than elsewhere.
        v = np.diff(win.qpos[:, 7:], axis=0)
        jerk = np.abs(np.diff(v, n=2, axis=0)).max(axis=1)
        assert jerk.max() <= 1.5 * jerk_one + 1e-4


def test_keypoint_targets_are_followed():
    m = biped()
    T = 20
    q = standing(T)
    pts = PointSet.from_bodies(m, ["pelvis"])
    fr = Sweep(m)(q, jac=False)
    tgt = fr.points(None, pts.bodies, pts.local).copy()
    tgt[:, 0, 0] += 0.03  # pelvis 3 cm forward, feet planted
    res = refine(m, q, FPS, keypoints=Keypoints(pts, tgt, sigma=0.002), options=QUIET)
    got = Sweep(m)(res.qpos, jac=False).xpos[:, pts.bodies[0]]
    assert np.abs(got[:, 0] - tgt[:, 0, 0]).max() < 0.005
    assert res.violation_after["contact"] < 1e-4


def test_refine_reports_and_errors():
    m = biped()
    q = standing(12)
    q[3:9, 2] -= 0.02
    res = refine(m, q, FPS, options=RefineOptions(window=None))
    assert res.report_before.summary["penetration_max_mm"] > 19
    assert res.report_after.summary["penetration_max_mm"] < 0.1
    d = res.to_dict()
    json.dumps(d)
    assert d["objective_after"]["closeness"] >= 0
    with pytest.raises(InputError):
        refine(m, q[:, :-1], FPS)
    with pytest.raises(InputError, match="skin"):
        refine(m, q, FPS, tracks=Tracks(np.zeros((12, 2, 3))))
    with pytest.raises(InputError, match="anchors"):
        RefineOptions(anchors="mid")
    # Contact options are checked where they are made, each by name.
    for bad, match in (
        ({"height_rel": 0.0}, "height_rel must be > 0"),
        ({"snap_rel": -0.01}, "snap_rel must be >= 0"),
        ({"arrival_factor": -1.0}, "arrival_factor must be > 0 or None"),
        ({"landing_factor": float("nan")}, "landing_factor"),
        ({"min_frames": 0}, "min_frames must be an int >= 1"),
        ({"fill_gaps": 1.5}, "fill_gaps must be an int"),
    ):
        with pytest.raises(InputError, match=match):
            ContactOptions(**bad)
    assert ContactOptions(arrival_factor=None, landing_factor=None).arrival_factor is None


def test_cli_refines_a_qpos_file_and_never_overwrites(tmp_path):
    from act_phys.cli import main

    xml = tmp_path / "biped.xml"
    xml.write_text(biped_spec().to_xml())
    q = standing(16)
    q[4:12, 2] -= 0.03
    src = tmp_path / "in.npz"
    np.savez(src, qpos=q, fps=FPS)
    before = src.read_bytes()
    out, rep = tmp_path / "out.npz", tmp_path / "rep.json"
    code = main(
        [
            "refine",
            str(src),
            "--model",
            str(xml),
            "-o",
            str(out),
            "--json",
            str(rep),
            "--window",
            "0",
            "--quiet",
        ]
    )
    assert code == 0
    assert src.read_bytes() == before
    with np.load(out) as z:
        assert z["qpos"].shape == q.shape and float(z["fps"]) == FPS
        assert _lowest(biped(), z["qpos"]) >= -1e-4
    doc = json.loads(rep.read_text())
    assert (
        doc["report_after"]["penetration_max_mm"] < 0.1 < doc["report_before"]["penetration_max_mm"]
    )
    assert main(["refine", str(src), "--model", str(xml), "-o", str(src)]) == 2
    assert src.read_bytes() == before
    # Windows in one chain, on request; a chain count below 1 is refused.
    args = ["refine", str(src), "--model", str(xml), "-o", str(out), "--json", str(rep)]
    args += ["--window", "8", "--overlap", "3", "--quiet"]
    assert main([*args, "--workers", "1"]) == 0
    doc = json.loads(rep.read_text())
    assert doc["solver"]["windows"] >= 2 and doc["solver"]["chains"] == 1
    assert main([*args, "--workers", "0"]) == 2
    # --least-squares: RefineOptions.least_squares, recorded in the report.
    assert doc["options"]["closeness_rel"] == 0.01
    assert doc["options"]["smooth_closeness_rel"] == 0.05
    assert main([*args, "--least-squares"]) == 0
    doc = json.loads(rep.read_text())
    assert doc["options"]["closeness_rel"] == 0.05
    assert doc["options"]["smooth_closeness_rel"] is None
    assert doc["report_after"]["penetration_max_mm"] < 0.1
    # --hold-slides: every phase held, the slide tests off, recorded in the report.
    assert doc["options"]["slide_from_tracks"] is True
    assert main([*args, "--hold-slides"]) == 0
    doc = json.loads(rep.read_text())
    assert doc["options"]["slide_from_tracks"] is False
    assert doc["options"]["slide_lying_rel"] is None
    # --plot: the before/after series as a PNG; a plot path that is the input, or not
    # an image, is refused before anything is written.
    png = tmp_path / "cmp.png"
    assert main([*args, "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main([*args[:-1], "--plot", str(src)]) == 2
    assert src.read_bytes() == before
    assert main([*args, "--plot", str(tmp_path / "cmp.txt")]) == 2
    assert not (tmp_path / "cmp.txt").exists()


def test_rejudged_restores_the_weight_of_tracks_that_agree_once_the_limb_is_back():
    # One track per body (no neighbour to agree with), on the straight biped. The
    # input bends the left knee in 80 % of the frames, so the shin's and the foot's
    # tracks are judged outliers; a distractor drifts away in every frame. Judged
    # again at the straight pose, the shin's and foot's tracks get their weight back
    # and the distractor stays out; the others keep theirs.
    from retarget.optimize import Problem
    from retarget.refine import rejudged
    from retarget.terms import BlendedPoints, PointTargets

    m = biped()
    Tn = 40
    straight = standing(Tn)
    names = ["pelvis", "thigh_l", "shin_l", "foot_l", "thigh_r", "shin_r"]
    pts = PointSet(np.array([m.body(n).id for n in names]), np.tile([[0.02, 0.0, -0.1]], (6, 1)))
    fr = Sweep(m, threads=1)(straight, jac=False)
    tgt = fr.points(None, pts.bodies, pts.local)
    drift = tgt[:, :1] + np.linspace(0.0, 0.5, Tn)[:, None, None] * np.array([1.0, 0, 0])
    tgt = np.concatenate([tgt, drift], axis=1)
    blend = BlendedPoints.from_pointset(
        PointSet(np.append(pts.bodies, m.body("pelvis").id), np.vstack([pts.local, [0, 0, 0]]))
    )
    term = PointTargets(blend, tgt, sigma=0.01, outlier=3.0, rigid_consensus=True, name="tracks")
    bent = straight.copy()
    bent[8:, m.joint("knee_l").qposadr[0]] = 0.8
    problem = Problem(m, bent, FPS, (term,))
    term.prepare(Sweep(m, threads=1)(bent, jac=False))
    before = term.track_weight.copy()
    limb, rest, distractor = [2, 3], [0, 1, 4, 5], 6
    assert before[limb].max() < 0.1 and before[rest].min() > 0.99 and before[distractor] < 0.1
    after = rejudged(problem, straight).terms[0].track_weight
    assert after[limb].min() > 0.99 and after[rest].min() > 0.99 and after[distractor] < 0.1
    assert np.all(after >= before)
    assert term.track_weight is not after  # the original problem is left as it was
    assert np.array_equal(term.track_weight, before)


def test_smoothness_is_relative_to_a_least_squares_closeness():
    """With smooth_closeness_rel the smoothness's data weight counts the closeness as
    least squares at that scale, whatever the (sparse, stiffer) closeness refine
    optimises: without tracks the smoothness scale follows smooth_closeness_rel
    alone. Without it (RefineOptions.least_squares), the closeness itself."""
    m = biped()
    q = standing(30)
    knee = m.joint("knee_r").qposadr[0]
    q[:, knee] += 0.2 * np.sin(np.linspace(0, 2 * np.pi, 30))

    def smooth_sigma(options):
        problem, _ = build_problem(m, q, FPS, options=options)
        (sm,) = [t for t in problem.terms if t.name == "smoothness"]
        return sm.sigma

    lsq = RefineOptions.least_squares(reports=False, window=None)
    assert lsq.closeness_rel == 0.05 and lsq.smooth_closeness_rel is None
    base = smooth_sigma(lsq)
    assert QUIET.closeness_rel == 0.01 and QUIET.smooth_closeness_rel == 0.05
    for opt in (
        QUIET,
        replace(QUIET, closeness_rel=0.005, closeness_max_rad=0.005, closeness_huber=None),
    ):
        # Relative to a least-squares closeness at 0.05: RefineOptions.least_squares's scale.
        assert np.abs(smooth_sigma(opt) - base).max() <= 1e-12 * np.abs(base).max()
    assert np.allclose(
        smooth_sigma(replace(QUIET, smooth_closeness_rel=0.1)), 2.0 * base, rtol=1e-9, atol=0
    )
    # RefineOptions.least_squares follows its own closeness: a stiffer one smooths more.
    stiff = smooth_sigma(replace(lsq, closeness_rel=0.025, closeness_max_rad=0.025))
    assert np.allclose(stiff, 0.5 * base, rtol=1e-9, atol=0)
    with pytest.raises(InputError, match="smooth_closeness_rel"):
        RefineOptions(smooth_closeness_rel=0.0)


def _noisy_knee_case(n: int = 40):
    """(model, the biped swinging its right knee for 40 frames, the same with the knee
    bent 0.4 rad more in frames 10-30, ``n`` tracks on it with 5 mm of noise, their skin,
    error(qpos): mean body-origin distance to the swing, m)."""
    m = biped()
    T = 40
    q = standing(T)
    knee = m.joint("knee_r").qposadr[0]
    q[:, knee] += 0.15 * np.sin(np.linspace(0, 2 * np.pi, T))
    tracks, skin = _tracks_on(m, q, np.random.default_rng(7), n=n)
    noise = np.random.default_rng(5).normal(0, 0.005, tracks.positions.shape)
    noisy = Tracks(tracks.positions + noise, fps=FPS)
    bent = q.copy()
    bent[10:30, knee] += 0.4
    ids = np.arange(1, m.nbody)
    truth = Sweep(m)(q, jac=False).xpos[:, ids]

    def error(qq):
        return float(np.linalg.norm(Sweep(m)(qq, jac=False).xpos[:, ids] - truth, axis=-1).mean())

    return m, q, bent, noisy, skin, error


def test_sparse_closeness_moves_a_clean_input_less_under_noisy_tracks_and_still_repairs():
    """The default nearly-L1 closeness holds the input where its tracks agree with it
    to within their noise (5 mm on 40 tracks), and still lets them pull a knee bent
    0.4 rad back, better than RefineOptions.least_squares's least-squares one. Measured over
    three noise seeds: clean 1.18 mm moved against the least-squares one's 1.45; bent
    1.18–1.21 mm from the truth against 1.50–1.54 (input 11.35).
    """
    m, q, bent, noisy, skin, error = _noisy_knee_case()
    lsq = RefineOptions.least_squares(reports=False, window=None)
    err = {
        (name, which): error(refine(m, inp, FPS, tracks=noisy, skin=skin, options=o).qpos)
        for name, o in (("lsq", lsq), ("sparse", QUIET))
        for which, inp in (("clean", q), ("bent", bent))
    }
    assert err["sparse", "clean"] < 0.9 * err["lsq", "clean"]
    assert err["sparse", "bent"] < 0.9 * err["lsq", "bent"]
    assert err["sparse", "bent"] < 0.15 * error(bent)


def _knee_tracks(q, n_foot=2, noise=0.0):
    """Tracks on 30 random bodies of the biped and ``n_foot`` more on its left foot
    (one-joint skin, as :func:`_tracks_on`), with Gaussian ``noise`` (m)."""
    m = biped()
    rng = np.random.default_rng(0)
    bodies = np.concatenate([rng.integers(1, m.nbody, 30), [m.body("foot_l").id] * n_foot])
    anchors = rng.normal(0, 0.05, (len(bodies), 1, 3))
    skin = SkinPrior((bodies - 1)[:, None], np.ones((len(bodies), 1)), m.nbody - 1, anchors)
    x = Sweep(m, threads=1)(q, jac=False).points(None, bodies, anchors[:, 0])
    x = x + np.random.default_rng(1).normal(0, noise, x.shape)
    return Tracks(x, fps=FPS), skin


def _swinging_knee(T: int = 40):
    m = biped()
    q = standing(T)
    knee = m.joint("knee_l").qposadr[0]
    q[:, knee] = 0.2 + 0.15 * np.sin(np.linspace(0, 2 * np.pi, T))  # inside [0, 2]
    return m, q, knee


def test_a_joint_at_its_bound_leaves_it_when_its_tracks_pull_it_inside():
    # The knee held at its lower bound (0) or past it (-0.3, projected to 0) in frames
    # 10-30, while its exact tracks swing it between 0.05 and 0.35 rad. The bound's
    # row was in the working set at every linearisation (within the activation of
    # its bound), and its curvature damped every step off it: the knee stayed at 0,
    # 0.2 rad from its tracks on average. A joint-limit row that the objective's
    # descent direction moves inside now leaves the working set.
    m, q, knee = _swinging_knee()
    tracks, skin = _knee_tracks(q)
    opt = replace(QUIET, contacts=False, floor_constraint=False)
    for v in (0.0, -0.3):
        bad = q.copy()
        bad[10:30, knee] = v
        res = refine(m, bad, FPS, tracks=tracks, skin=skin, options=opt)
        assert np.abs(res.qpos[10:30, knee] - q[10:30, knee]).mean() < 0.02  # 0.008 measured
        assert res.solver["released_joint_limits"] >= 20  # the 20 frames' lower-bound rows
        assert JointLimits(m).max_violation(res.qpos) <= 1e-9


def test_a_joint_past_its_range_follows_its_tracks_more_than_the_projected_input():
    # The knee bent 0.3 rad past its lower bound in frames 10-30; two noisy tracks
    # (5 mm) on the foot show it swinging inside the range. The closeness reference
    # there is the input projected onto the range (the knee at 0), a guess: with its
    # scale 10x wider on those dofs (the default) the knee follows its tracks, 0.004
    # rad off on average, against 0.012 with the same closeness as elsewhere.
    m, q, knee = _swinging_knee()
    tracks, skin = _knee_tracks(q, noise=0.005)
    bad = q.copy()
    bad[10:30, knee] = -0.3
    err = {}
    for f in (None, 10.0):
        opt = replace(QUIET, contacts=False, floor_constraint=False, closeness_past_range=f)
        res = refine(m, bad, FPS, tracks=tracks, skin=skin, options=opt)
        err[f] = float(np.abs(res.qpos[10:30, knee] - q[10:30, knee]).mean())
    assert RefineOptions().closeness_past_range == 10.0
    assert err[10.0] < 0.5 * err[None]
    # Where no joint is past its range, the closeness is as before (the trusted
    # input's stiffer closeness off, to see this one alone).
    alone = replace(QUIET, closeness_trusted=None)
    problem, _ = build_problem(m, q, FPS, tracks=tracks, skin=skin, options=alone)
    (close,) = [t for t in problem.terms if t.name == "closeness"]
    assert close.sigma.ndim == 1
    problem, _ = build_problem(m, bad, FPS, tracks=tracks, skin=skin, options=alone)
    (close,) = [t for t in problem.terms if t.name == "closeness"]
    dof = m.joint("knee_l").dofadr[0]
    assert np.allclose(close.sigma[10:30, dof], 10.0 * close.sigma[0, dof])
    assert np.allclose(np.delete(close.sigma, dof, axis=1), close.sigma[0, np.arange(m.nv) != dof])
    with pytest.raises(InputError, match="closeness_past_range"):
        RefineOptions(closeness_past_range=0.0)


def _tracks_term(m, q, tracks, skin):
    """(refine's track term on ``q``, prepared there; build_problem's info)."""
    from retarget.terms import PointTargets

    problem, info = build_problem(m, q, FPS, tracks=tracks, skin=skin, options=QUIET)
    term = next(t for t in problem.terms if isinstance(t, PointTargets) and t.name == "tracks")
    term.prepare(Sweep(m, threads=1)(q, jac=False))
    return term, info


def test_a_planted_point_moves_with_its_tracks_only_when_they_stand_out_of_their_noise():
    # The biped standing, its tracks with 5 mm of noise. The median of a foot's
    # residuals is then noise too (its standard error, 1.25 x 5 mm / sqrt(n)); moved by
    # it, the planted foot would be held off where it stands for the whole phase. A
    # foot whose tracks all stand 20 mm away (a dragged foot's) is moved by that.
    from retarget.refine import anchors_from_tracks

    m = biped()
    T = 20
    q = standing(T)
    tracks, skin = _tracks_on(m, q, np.random.default_rng(4), n=60)
    noisy = Tracks(
        tracks.positions + np.random.default_rng(6).normal(0, 0.005, tracks.positions.shape),
        fps=FPS,
    )
    term, info = _tracks_term(m, q, noisy, skin)
    s = info["contacts"]
    assert len(s.chains()) == 2
    kept = anchors_from_tracks(m, q, s, term, min_z=3.0)
    assert np.array_equal(kept.anchor, s.anchor)
    moved = anchors_from_tracks(m, q, s, term, min_z=None)  # every chain moved by noise
    assert np.abs(moved.anchor - s.anchor)[s.pin].max() > 1e-4
    # The left foot's tracks 20 mm along x.
    left = skin.joints[:, 0] + 1 == m.body("foot_l").id  # skin joint j: body j + 1
    assert left.sum() >= 3
    shifted = noisy.positions.copy()
    shifted[:, left] += [0.02, 0.0, 0.0]
    term, _ = _tracks_term(m, q, Tracks(shifted, fps=FPS), skin)
    out = anchors_from_tracks(m, q, s, term, min_z=3.0)
    d = out.anchor - s.anchor
    col = list(s.names).index("foot_l")
    on = s.pin[:, col]
    assert np.allclose(d[on, col, 0], 0.02, atol=0.003) and np.abs(d[on, col, 1]).max() < 0.003
    others = np.ones(len(s.names), bool)
    others[col] = False
    assert np.array_equal(out.anchor[:, others], s.anchor[:, others])
    assert RefineOptions().anchor_min_z == 3.0


def test_contacts_after_a_first_pass_are_detected_on_the_input_where_it_can_be_trusted():
    # The biped sunk 0.2 m in frames 8-11 and its left knee bent away from its tracks
    # in frames 16-20 (agreement is a median over 5 frames: one frame alone is
    # noise): those frames, and one either side, come from the first pass; the others
    # are the input's own.
    from retarget.refine import detection_reference

    m = biped()
    T = 24
    q = standing(T)
    tracks, skin = _tracks_on(m, q, np.random.default_rng(3))
    bad = q.copy()
    bad[8:12, 2] -= 0.2
    bad[16:21, m.joint("knee_l").qposadr[0]] = 1.0
    first = q.copy()
    first[:, 0] += 1.0  # marks the frames taken from it
    term, _ = _tracks_term(m, bad, tracks, skin)
    geometry = GeometryPoints.from_model(m)
    out = detection_reference(m, bad, first, FPS, term, geometry, 0.0, 0.024)
    from_first = np.flatnonzero(out[:, 0] > 0.5)
    assert from_first.tolist() == [7, 8, 9, 10, 11, 12, 15, 16, 17, 18, 19, 20, 21]
    keep = np.setdiff1d(np.arange(T), from_first)
    assert np.array_equal(out[keep], bad[keep])
    assert np.array_equal(out[from_first], first[from_first])


def test_a_trusted_input_is_held_closer_under_noisy_tracks_and_a_bent_knee_still_repaired():
    """Where the input agrees with its tracks to within their noise, does not jitter
    and is inside its ranges (where the smoothness keeps its accelerations), the
    closeness is stiffer (``closeness_trusted``): 14 tracks with 5 mm of noise then move
    the clean biped less (1.43 -> 0.91 mm at 3x, 0.24 at the default 10x, measured
    without contacts and floor, which would move it too). A knee bent 0.4 rad away
    from its tracks (11.35 mm) is not trusted there, and comes back closer than
    without it (1.76 -> 1.24 mm at 3x, 0.63 at 10x)."""
    m, q, bent, noisy, skin, error = _noisy_knee_case(n=14)
    stiff = RefineOptions().closeness_trusted
    assert stiff is not None and stiff > 1.0
    base = replace(QUIET, contacts=False, floor_constraint=False)
    err = {}
    for f in (None, stiff):
        opt = replace(base, closeness_trusted=f)
        for which, inp in (("clean", q), ("bent", bent)):
            err[f, which] = error(refine(m, inp, FPS, tracks=noisy, skin=skin, options=opt).qpos)
    assert err[stiff, "clean"] < 0.5 * err[None, "clean"]
    assert err[stiff, "bent"] < 0.6 * err[None, "bent"]
    assert err[stiff, "bent"] < 0.15 * error(bent)
    # The scale: the plain one over the factor exactly where the smoothness target
    # is kept, and not on the bent knee's frames.
    problem, _ = build_problem(m, bent, FPS, tracks=noisy, skin=skin, options=base)
    (close,) = [t for t in problem.terms if t.name == "closeness"]
    plain, _ = build_problem(
        m, bent, FPS, tracks=noisy, skin=skin, options=replace(base, closeness_trusted=None)
    )
    (ref,) = [t for t in plain.terms if t.name == "closeness"]
    ratio = np.broadcast_to(ref.sigma, close.sigma.shape) / close.sigma
    assert set(np.unique(ratio.round(12))) == {1.0, round(stiff, 12)}
    assert np.all(ratio[10:30, m.joint("knee_r").dofadr[0]] == 1.0)
    assert RefineOptions.least_squares().closeness_trusted is None


def _sliding_biped(T: int = 20):
    """(model, the standing biped, the same sliding 2 mm/frame along x, exact tracks
    of the standing one, their skin)."""
    m = biped()
    q = standing(T)
    tracks, skin = _tracks_on(m, q, np.random.default_rng(4), n=60)
    slid = q.copy()
    slid[:, 0] += 0.002 * np.arange(T)
    return m, q, slid, tracks, skin


def test_a_sliding_planted_point_is_anchored_where_its_tracks_are_seen():
    # The biped slides 2 mm/frame along x (a dragged foot's input) while its exact
    # tracks stand still, and the left foot's tracks are seen only in the phase's
    # first half. Each sample says where the planted point is: the input's point at
    # that frame plus the residual there. The residual alone (as up to this version)
    # measured the slide at the frames the tracks were seen (~9 mm) instead of the
    # anchor's offset (~19 mm, the input's position at the phase's middle frame).
    from retarget.refine import anchors_from_tracks

    T = 20
    m, q, slid, tracks, skin = _sliding_biped(T)
    left = skin.joints[:, 0] + 1 == m.body("foot_l").id  # skin joint j: body j + 1
    assert left.sum() >= 3
    vis = np.ones(tracks.positions.shape[:2], bool)
    vis[T // 2 :, left] = False
    term, info = _tracks_term(m, slid, Tracks(tracks.positions, vis, fps=FPS), skin)
    s = info["contacts"]
    truth = Sweep(m, threads=1)(q, jac=False)
    out = anchors_from_tracks(m, slid, s, term, min_z=3.0)
    for name in ("foot_l", "foot_r"):
        col = list(s.names).index(name)
        on = np.flatnonzero(s.pin[:, col])
        assert len(on) >= T // 2
        b = np.full(len(on), s.bodies[col])
        at = truth.points(on, b, s.local[on, col])[:, :2]
        assert np.abs(s.anchor[on, col, :2] - at).max() > 0.015  # the input's, ~19 mm off
        assert np.abs(out.anchor[on, col, :2] - at).max() < 1e-3


def test_a_chain_its_tracks_leave_is_planted_where_its_limb_agrees_with_them():
    # The biped slides 2 mm/frame along x (its feet dragged) and no track on a foot is
    # seen: the tracks cannot move the planted points, which detection put at the mean
    # of each phase's path. Where the legs agree with their tracks (given here: the
    # first 8 frames) the input can be trusted, and the anchor is the mean of the
    # point over those frames; a chain whose limb agrees everywhere, or nowhere, keeps
    # its anchor.
    from retarget.refine import anchors_from_tracks, limb_dofs

    T = 20
    m, _, slid, tracks, skin = _sliding_biped(T)
    feet = np.isin(skin.joints[:, 0] + 1, [m.body("foot_l").id, m.body("foot_r").id])
    vis = np.ones(tracks.positions.shape[:2], bool)
    vis[:, feet] = False
    term, info = _tracks_term(m, slid, Tracks(tracks.positions, vis, fps=FPS), skin)
    s = info["contacts"]
    assert len(s.chains()) == 2
    fr = Sweep(m, threads=1)(slid, jac=False)
    agree = np.ones((T, m.nv), bool)
    left = limb_dofs(m, m.body("foot_l").id)
    agree[8:, left] = False  # the left leg disagrees from frame 8 on
    out = anchors_from_tracks(m, slid, s, term, min_z=3.0, agree=agree)
    col = list(s.names).index("foot_l")
    on = np.flatnonzero(s.pin[:, col])
    assert on[0] < 8 < on[-1]
    x = fr.points(on, np.full(len(on), s.bodies[col]), s.local[on, col])[:, :2]
    want = x[on < 8].mean(axis=0)
    assert np.allclose(out.anchor[on, col, :2], want, atol=1e-9)
    # Detection's anchor, the whole phase's mean, is more than 10 mm from that.
    assert np.abs(s.anchor[on, col, 0] - want[0]).min() > 0.01
    others = np.ones(len(s.names), bool)
    others[col] = False
    assert np.array_equal(out.anchor[:, others], s.anchor[:, others])  # agrees throughout
    assert np.array_equal(anchors_from_tracks(m, slid, s, term, min_z=3.0).anchor, s.anchor)
    agree[:, left] = False  # nowhere: nothing to trust
    out = anchors_from_tracks(m, slid, s, term, min_z=3.0, agree=agree)
    assert np.array_equal(out.anchor, s.anchor)


def test_a_held_chain_whose_limb_disagrees_throughout_is_let_go():
    # A contact whose limb disagrees with its tracks in every frame comes from a pose
    # the tracks reject (a hoof bent past its range down to the floor): no longer held.
    # One that agrees in some frame (a foot placed, then dragged) stays held.
    from retarget.refine import limb_dofs, released_where_disagreeing

    m = biped()
    T = 20
    q = standing(T)
    s = ContactSchedule.detect(m, q, FPS, scale=0.8)
    assert s.hold.all() and len(s.chains()) == 2
    fr = Sweep(m, threads=1)(q, jac=False)
    step = 0.1 * 0.8 / FPS
    agree = np.ones((T, m.nv), bool)
    assert released_where_disagreeing(m, s, agree, fr, step) is s
    left = limb_dofs(m, m.body("foot_l").id)
    agree[1:, left] = False  # agrees in frame 0 only: kept
    assert released_where_disagreeing(m, s, agree, fr, step) is s
    agree[:, left] = False
    out = released_where_disagreeing(m, s, agree, fr, step)
    col = list(s.names).index("foot_l")
    assert not out.hold[:, col].any()
    others = np.arange(len(s.names)) != col
    assert out.hold[:, others].all()
    assert np.array_equal(out.anchor, s.anchor) and np.array_equal(out.pin, s.pin)


def test_with_tracks_the_solver_stops_at_tracks_ftol_and_without_at_its_own(monkeypatch):
    # RefineOptions.tracks_ftol raises the solver's ftol with tracks only (without
    # tracks the late iterations still pay), and never lowers one set higher.
    import importlib

    from retarget.optimize import SolverOptions

    R = importlib.import_module("retarget.refine")  # the package exports a function refine
    seen = []
    real = R.solve_windows

    def spy(problem, start, **kw):
        seen.append(kw["options"].ftol)
        return real(problem, start, **kw)

    monkeypatch.setattr(R, "solve_windows", spy)
    m, q, _ = _swinging_knee(T=20)
    tracks, skin = _knee_tracks(q)
    opt = replace(QUIET, contacts=False, window=None)
    assert opt.tracks_ftol == 5e-3 and opt.solver.ftol == 1e-3
    cases = (
        (opt, True, 5e-3),
        (opt, False, 1e-3),
        (replace(opt, tracks_ftol=None), True, 1e-3),
        (replace(opt, solver=SolverOptions(ftol=2e-2)), True, 2e-2),
    )
    for o, with_tracks, want in cases:
        seen.clear()
        kw = {"tracks": tracks, "skin": skin} if with_tracks else {}
        refine(m, q, FPS, options=o, **kw)
        assert seen and all(f == want for f in seen)
    with pytest.raises(InputError, match="tracks_ftol"):
        RefineOptions(tracks_ftol=0.0)


def test_limb_dofs_run_from_the_body_up_to_the_branch_without_the_free_root():
    from retarget.refine import limb_dofs

    def dofs(m, *joints):
        out = []
        for j in joints:
            jt = m.joint(j)
            n = 3 if jt.type[0] == mujoco.mjtJoint.mjJNT_BALL else 1
            out.extend(range(int(jt.dofadr[0]), int(jt.dofadr[0]) + n))
        return sorted(out)

    m = biped()
    foot = limb_dofs(m, m.body("foot_l").id).tolist()
    assert foot == dofs(m, "hip_l", "knee_l", "ankle_l") and len(foot) == 7
    assert limb_dofs(m, m.body("shin_r").id).tolist() == dofs(m, "hip_r", "knee_r")
    assert limb_dofs(m, m.body("pelvis").id).tolist() == []  # its free joint only
    mt = biped_with_toes()
    toe = limb_dofs(mt, mt.body("toe_l").id).tolist()
    assert toe == dofs(mt, "hip_l", "knee_l", "ankle_l", "mtp_l") and len(toe) == 8


def test_held_corrections_mark_the_limb_around_frames_planted_off_the_input():
    # The standing biped's own schedule plants every point where the input has it;
    # moved 10 mm along x in frames 8-9 on the left foot, the left leg's dofs are
    # marked in frames 6-11 (2 frames around) and nothing else. 10 mm up instead, for
    # two frames, is a foot rolling onto its point (min_run 3); under the threshold
    # nothing is marked.
    from retarget.refine import held_corrections, limb_dofs

    m = biped()
    T = 20
    q = standing(T)
    s = ContactSchedule.detect(m, q, FPS, scale=0.8)
    col = list(s.names).index("foot_l")
    assert s.hold[:, col].all()
    assert not held_corrections(m, q, s, 1e-4, 2).any()
    for axis, want in ((0, True), (2, False)):
        anchor = s.anchor.copy()
        anchor[8:10, col, axis] += 0.010
        moved = replace(s, anchor=anchor)
        out = held_corrections(m, q, moved, 0.005, 2)
        expect = np.zeros_like(out)
        if want:
            expect[6:12, limb_dofs(m, m.body("foot_l").id)] = True
        assert np.array_equal(out, expect)
        assert not held_corrections(m, q, moved, 0.015, 2).any()
    # 10 mm up (or down) for 3 frames of a phase put at the floor is a stretch the
    # floor and contact rows must lift (or lower) the foot through: marked.
    assert s.snap[:, col].all()
    for dz in (0.010, -0.010):
        anchor = s.anchor.copy()
        anchor[8:11, col, 2] += dz
        moved = replace(s, anchor=anchor)
        expect = np.zeros((T, m.nv), bool)
        expect[6:13, limb_dofs(m, m.body("foot_l").id)] = True
        assert np.array_equal(held_corrections(m, q, moved, 0.005, 2), expect)
        assert not held_corrections(m, q, moved, 0.005, 2, min_run=4).any()
        assert not held_corrections(m, q, moved, 0.005, 2, min_run=None).any()
    with pytest.raises(InputError, match="min_run"):
        held_corrections(m, q, moved, 0.005, 2, min_run=0)
    # Both feet 10 mm off: the body is lifted (or sunk) as a whole, its root's to move.
    assert s.snap.all()
    anchor = s.anchor.copy()
    anchor[8:11, :, 2] += 0.010
    assert not held_corrections(m, q, replace(s, anchor=anchor), 0.005, 2).any()
    anchor[8:11, col, 2] += 0.010  # and the left foot 10 mm more
    out = held_corrections(m, q, replace(s, anchor=anchor), 0.005, 2)
    assert np.array_equal(out, expect)
    # A margin longer than the clip marks all of it, and only the left leg.
    anchor = s.anchor.copy()
    anchor[8:10, col, 0] += 0.010
    short = replace(s, anchor=anchor).slice(6, 11)
    out = held_corrections(m, q[6:11], short, 0.005, 30)
    leg = limb_dofs(m, m.body("foot_l").id)
    assert out.shape == (5, m.nv) and out[:, leg].all()
    assert out.sum() == 5 * len(leg)


def test_a_limb_the_contacts_move_loses_its_trusted_closeness_and_the_rest_stays():
    # Exact tracks agree with the standing biped everywhere, so its closeness is the
    # stiff one; a given schedule plants the left foot 20 mm ahead of it. With the
    # trusted closeness kept there, the stiff root and right leg share the correction
    # (0.097 and 0.057 mm at closeness_trusted 20, 0.39 and 0.27 at 10); loosened on
    # the left leg (closeness_held), the leg makes it (0.006 and 0.005 mm).
    m = biped()
    T = 30
    q = standing(T)
    tracks, skin = _tracks_on(m, q, np.random.default_rng(1), n=40)
    s = ContactSchedule.detect(m, q, FPS, scale=0.8)
    anchor = s.anchor.copy()
    anchor[:, list(s.names).index("foot_l"), 0] += 0.02
    planted = replace(s, anchor=anchor)
    at = Sweep(m, threads=1)(q, jac=False).xpos
    moved, loosened = {}, {}
    for held in (None, RefineOptions().closeness_held):
        opt = replace(QUIET, anchors="input", closeness_held=held)
        res = refine(m, q, FPS, tracks=tracks, skin=skin, contacts=planted, options=opt)
        assert res.violation_after["contact"] < 1e-4
        d = np.linalg.norm(Sweep(m, threads=1)(res.qpos, jac=False).xpos - at, axis=-1)
        moved[held] = d[:, [m.body("pelvis").id, m.body("shin_r").id]].max(axis=0)
        loosened[held] = res.solver["closeness_loosened"]
    held = RefineOptions().closeness_held
    assert loosened[None] == 0 and loosened[held] > 0
    assert np.all(moved[None] > 4e-5)
    assert np.all(moved[held] < 0.2 * moved[None])
