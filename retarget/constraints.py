"""Constraints of the trajectory optimiser (:mod:`retarget.optimize`).

:class:`ContactConstraint`
    The contact schedule (:class:`ContactSchedule`, detected on the input by
    :meth:`ContactSchedule.detect` or given): during a contact phase a body's contact
    point does not slide and its lowest geometry is at the floor. Equalities: the
    horizontal position of the phase's contact point (a body-fixed point: the lowest
    point of the body at the middle of the phase) equals the phase's anchor, and the
    lowest geometry point of the body is at floor height.
:class:`PivotConstraint`
    While a phase holds its planted point at the floor, the planted body's other
    geometry points stay a little above it: the planted point is the body's lowest.
:class:`FloorConstraint`
    No geometry below the floor in any frame: every capsule end and sphere centre
    minus its radius, box corner and mesh hull vertex is at ``z >= floor``.
:class:`JointLimits`
    Hinge and slide ranges (box bounds in the tangent coordinates, exact) and ball
    cones (the rotation angle, linearised), plus exact projection after every step.
:class:`SelfCollision`
    For the body pairs MuJoCo's collision detection finds within ``margin`` of each
    other in the current iterate (contype/conaffinity, parent-child filtering and
    ``<exclude>`` are MuJoCo's), the signed distance along the contact normal stays at
    least ``clearance``. Detection runs again at every linearisation, so pairs are added
    as the iterate moves (the outer active-set loop); a pair's multiplier is carried
    as long as it is detected.
:class:`VelocityLimits`
    Hinge and slide speeds bounded (robots).

Values are in m (points, distances) or rad (angles); each constraint's ``scale`` is
its tolerance unit (:class:`retarget.optimize.Constraint`).
"""

from __future__ import annotations

import copy
import itertools
import threading
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.errors import InputError
from act_phys.rotations import axis_angle_to_quat, quat_to_axis_angle
from retarget.optimize import Constraint, Frames, PointRowSpec, Rows, jr_inv

__all__ = [
    "ContactConstraint",
    "ContactOptions",
    "ContactSchedule",
    "FloorConstraint",
    "GeometryPoints",
    "JointLimits",
    "PivotConstraint",
    "PivotPoints",
    "SelfCollision",
    "VelocityLimits",
]

Array = NDArray[np.float64]
_G = mujoco.mjtGeom
_J = mujoco.mjtJoint


# =========================================================================== geometry


@dataclass(frozen=True, eq=False)
class GeometryPoints:
    """Body-fixed points whose ``z − radius`` bounds each geom from below.

    Capsules: the two segment ends with the radius (exact: a capsule's lowest point is
    an end's minus its radius); spheres: the centre; cylinders: the two end centres
    with the radius (conservative); boxes: the 8 corners; ellipsoids: the 6 axis tips;
    meshes: the convex-hull vertices. Only the collision geoms of moving bodies (all
    geoms of a body without collision geoms).

    Attributes
    ----------
    body : (G,) int, local : (G, 3) m, radius : (G,) m, geom : (G,) int
    """

    body: NDArray[np.int64]
    local: Array
    radius: Array
    geom: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.body.shape[0])

    @classmethod
    def from_model(cls, model: mujoco.MjModel, bodies: ArrayLike | None = None) -> GeometryPoints:
        from act_phys.checks.contact import body_geoms, physical_bodies

        ids = physical_bodies(model) if bodies is None else np.asarray(bodies, np.int64)
        B, L, R, Gs = [], [], [], []
        for b in ids:
            for g in body_geoms(model, int(b)):
                t = int(model.geom_type[g])
                Rg = np.empty(9)
                mujoco.mju_quat2Mat(Rg, model.geom_quat[g])
                Rg = Rg.reshape(3, 3)
                c, s = model.geom_pos[g], model.geom_size[g]
                if t in (_G.mjGEOM_CAPSULE, _G.mjGEOM_CYLINDER):
                    pts = [c - s[1] * Rg[:, 2], c + s[1] * Rg[:, 2]]
                    r = float(s[0])
                elif t == _G.mjGEOM_SPHERE:
                    pts, r = [c.copy()], float(s[0])
                elif t == _G.mjGEOM_BOX:
                    sg = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)])
                    pts, r = list(c + (sg * s) @ Rg.T), 0.0
                elif t == _G.mjGEOM_ELLIPSOID:
                    pts = [c + sgn * s[a] * Rg[:, a] for a in range(3) for sgn in (-1, 1)]
                    r = 0.0
                elif t == _G.mjGEOM_MESH:
                    from act_phys.checks.contact import _hull_vertices

                    v = _hull_vertices(model, int(model.geom_dataid[g]))
                    pts, r = list(c + v @ Rg.T), 0.0
                else:
                    continue
                for p in pts:
                    B.append(int(b))
                    L.append(np.asarray(p, dtype=np.float64))
                    R.append(r)
                    Gs.append(int(g))
        return cls(
            np.asarray(B, np.int64),
            np.asarray(L).reshape(-1, 3),
            np.asarray(R, np.float64),
            np.asarray(Gs, np.int64),
        )

    def lowest(self, fr: Frames) -> Array:
        """(T, G) ``z − radius`` of every point, m."""
        return fr.points(None, self.body, self.local)[..., 2] - self.radius


# =========================================================================== contacts


@dataclass(frozen=True)
class ContactOptions:
    """How :meth:`ContactSchedule.detect` finds contact phases.

    Parameters
    ----------
    height_rel : a body is in contact when its lowest geometry is within this fraction
        of the character's scale of the floor (default 0.03, the checks' contact height)
    float_rel : when every contact body is above the floor but the lowest is within this
        fraction of scale (0.1), heights are measured from that lowest body instead: a
        character hovering over the floor (floating) keeps its contact schedule and is
        pulled down; a real jump (feet higher than that) is left in the air
    still_rel : ... provided that lowest body is at rest: its lowest point moves slower
        than this fraction of scale per second (0.1, the checks' skate speed); feet in a
        jump's flight travel with the body
    snap_rel : a phase whose mean height (over the floor, or over the lowest body when
        floating) is within this fraction of scale (0.01) is put *at* the floor (its lowest
        geometry held at floor height); a body hovering higher in its phase, as the ankle
        above a planted paw often does, is kept from sliding but keeps its height
    rise_rel : a phase put at the floor (``snap_rel``) plants its point only in the
        frames around its middle in which that material point is within this fraction
        of scale (0.005: 6.6 mm on the 1.33 m horse) of its limb end's lowest geometry,
        as it is at the middle; higher, the limb end is rolling onto or off it, and
        holding the point there drags the sole (the horse's hoof comes down heel first
        with the planted point 39 mm up in the phase's first frame and 16 mm from its
        anchor, low enough by ``height_rel``). Measured from the limb end, not the
        floor, so that a body sinking into the floor or rising as a whole keeps its
        phases. On the benchmark (with tracks): horse ``clean`` 0.79 → 0.60 mm from the
        ground truth, horse ``skate`` 0.93 → 0.78, bird ``clean`` 0.65 → 0.38, bird
        ``limit`` 0.95 → 0.64; 23 rows lower, 2 higher by 0.01. Measured from the
        middle frame's height instead, fox ``selfpen`` 6.68 → 6.81 and a biped sinking
        in lost half of a foot's phase; with that, 0.003 took bird ``clean`` to 0.50 and
        0.01 horse ``float`` to 1.39, and holding hovering phases to it too horse
        ``clean`` to 0.84. None: ``height_rel`` alone
    min_frames : shortest phase kept, frames
    fill_gaps : gaps of at most this many frames inside a phase are closed
    landing_factor : a phase at either end of a chain of phases that hand over
        (:meth:`ContactSchedule.chains`) whose point steps on average more than this
        many times both a still step (``still_rel`` over fps) and the chain's
        stillest phase's step is not planted: the limb end is still landing, or
        already lifting off (a fox ankle 12 mm up at 24 mm/frame before its paw's
        stance; horse hooves at 25–68 mm/frame). A phase alone in its chain is always
        planted (it may be the dragged foot). None plants every phase
    arrival_factor : the leading frames of a chain's first phase, and the trailing
        frames of its last, whose point steps more than this many times both a still
        step and the phase's median step are not planted: the point is still arriving
        or already leaving (a horse hoof low enough to count as in contact for two frames
        before it lands, at 280–300 mm/frame). A phase left shorter than ``min_frames`` is
        not planted. None plants every frame of a phase. 5 rather than 3: at 3 the
        fox's jittered paws lost their ends too, and that refinement took 2.5× as long
        (60 s, its windows at the iteration limit) for the same quality
    pivot_lift_rel : while a phase holds its planted point at the floor and its body
        turns about that point, every other geometry point of the body at least
        ``pivot_lever_rel`` of scale from it stays this fraction of scale above it
        (:class:`PivotConstraint`, :meth:`PivotPoints.select`). The body then does not
        scrape its other end along the floor: the benchmark's dragged horse hoof turned
        about one end of its sole while the other end, up to 1.5 mm lower, touched and
        slid 2–7.5 mm/frame (skating by the checks' measure, which follows the lowest
        point; the ground truth holds that end 0.7 mm up). 5e-4 (0.66 mm on the 1.33 m
        horse) tilts its 31 mm sole by 1.2°. None: no such rows. Refine adds them
        with tracks only: without, the closeness alone decides how the lift is made,
        and it moved whole bodies for it (clean fox 0.47 → 1.16 mm MPJPE, horse 1.80
        → 2.54)
    pivot_lever_rel : the shortest distance (fraction of scale, 0.01) from the planted
        point's own geometry point to a point held above it: nearer points would need a
        steep tilt to clear a small lift, and turning about the planted point barely
        moves them
    pivot_speed_rel : how fast (fraction of scale per second, 0.025: 1.1 mm/frame on the
        horse at 30 fps, a quarter of ``still_rel``) a point must move relative to the
        planted one in a frame of the input for that frame's row (gaps of up to 0.1 s
        closed, the lift ramped in over 0.1 s). A body that does not turn may keep both
        ends on the floor (a flat foot standing still)
    """

    height_rel: float = 0.03
    float_rel: float = 0.1
    still_rel: float = 0.1
    snap_rel: float = 0.01
    rise_rel: float | None = 0.005
    min_frames: int = 3
    fill_gaps: int = 1
    landing_factor: float | None = 3.0
    arrival_factor: float | None = 5.0
    pivot_lift_rel: float | None = 5e-4
    pivot_lever_rel: float = 0.01
    pivot_speed_rel: float = 0.025

    def __post_init__(self) -> None:
        def number(name: str, low: float, strict: bool, optional: bool = False) -> None:
            v = getattr(self, name)
            if v is None and optional:
                return
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
            if not ok or (v <= low if strict else v < low):
                rel = ">" if strict else ">="
                none = " or None" if optional else ""
                raise InputError(f"ContactOptions.{name} must be {rel} {low:g}{none}, got {v!r}")

        number("height_rel", 0.0, True)
        number("float_rel", 0.0, False)
        number("still_rel", 0.0, True)
        number("snap_rel", 0.0, False)
        number("rise_rel", 0.0, False, optional=True)
        number("landing_factor", 0.0, True, optional=True)
        number("arrival_factor", 0.0, True, optional=True)
        number("pivot_lift_rel", 0.0, True, optional=True)
        number("pivot_lever_rel", 0.0, True)
        number("pivot_speed_rel", 0.0, False)
        for name, low in (("min_frames", 1), ("fill_gaps", 0)):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < low:
                raise InputError(f"ContactOptions.{name} must be an int >= {low}, got {v!r}")


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    m = np.concatenate(([False], mask, [False])).astype(np.int8)
    d = np.diff(m)
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1), strict=True))


@dataclass(frozen=True, eq=False)
class ContactSchedule:
    """Which contact bodies touch the floor when, and where they are planted.

    Contact bodies of one limb end (a body and its contact-body ancestors or
    descendants, like an ankle above a paw, or a foot and its toes) form a *group*. A
    group is in contact while any member is; during each such phase one body-fixed point
    is planted: the group's lowest point at the middle of the phase, on whichever member
    carries it. Planting one point per limb end (not one per member) leaves the limb
    free to roll about it, and cannot ask two rigidly linked points for incompatible
    positions. When a phase hands over to the next within one contact (heel, then toe),
    each later point is planted where the earlier one's anchor puts it at the hand-over
    (:meth:`chains`), so the limb end does not jump there, and the chain as a whole
    where it stands (:func:`chain_shift`).

    Attributes
    ----------
    bodies : (B,) body ids; names : their names
    group : (B,) int, group of each body
    in_contact : (T, B) bool, per-body contact as detected (heights)
    pin : (T, B) bool, frames in which body b carries its group's planted point
    phase : (T, B) int, index of that phase (−1 where not pinned)
    local : (T, B, 3) the planted point in the body's frame, m (where pinned)
    anchor : (T, B, 3) its world target: x, y of the phase, z = floor (where pinned)
    snap : (T, B) bool, pinned frames in which the group's lowest geometry is held at
        floor height (a phase hovering higher is planted but keeps its height)
    floor : floor height, m
    hold : (T, B) bool, pinned frames whose contact rows apply (default: all of them;
        a phase the tracks show sliding, as a snake's body does, is left to the floor
        inequality and its tracks)
    """

    bodies: NDArray[np.int64]
    in_contact: NDArray[np.bool_]
    pin: NDArray[np.bool_]
    phase: NDArray[np.int64]
    local: Array
    anchor: Array
    snap: NDArray[np.bool_]
    floor: float = 0.0
    names: tuple[str, ...] = field(default=())
    group: NDArray[np.int64] | None = None
    hold: NDArray[np.bool_] | None = None

    def __post_init__(self) -> None:
        T, B = np.shape(self.in_contact)
        grp = np.arange(B) if self.group is None else np.asarray(self.group, np.int64)
        if grp.shape != (B,):
            raise InputError(f"ContactSchedule.group must be ({B},), got {grp.shape}")
        object.__setattr__(self, "group", grp)
        shapes = {
            "pin": (T, B),
            "phase": (T, B),
            "local": (T, B, 3),
            "anchor": (T, B, 3),
            "snap": (T, B),
        }
        for name, shape in shapes.items():
            if np.shape(getattr(self, name)) != shape:
                raise InputError(
                    f"ContactSchedule.{name} must be {shape}, got {np.shape(getattr(self, name))}"
                )
        if np.shape(self.bodies) != (B,):
            raise InputError(f"ContactSchedule.bodies must be ({B},)")
        pin = np.asarray(self.pin, bool)
        object.__setattr__(self, "pin", pin)
        object.__setattr__(self, "snap", np.asarray(self.snap, bool) & pin)
        hold = pin if self.hold is None else np.asarray(self.hold, bool)
        if hold.shape != (T, B):
            raise InputError(f"ContactSchedule.hold must be {(T, B)}, got {hold.shape}")
        object.__setattr__(self, "hold", hold & pin)

    @property
    def num_frames(self) -> int:
        return int(self.in_contact.shape[0])

    def slice(self, start: int, stop: int) -> ContactSchedule:
        s = slice(start, stop)
        return replace(
            self,
            in_contact=self.in_contact[s],
            pin=self.pin[s],
            phase=self.phase[s],
            local=self.local[s],
            anchor=self.anchor[s],
            snap=self.snap[s],
            hold=self.hold[s],  # type: ignore[index]
        )

    def chains(self) -> list[list[tuple[int, int, int]]]:
        """Phases (as :meth:`phases`) grouped into chains: the phases of one group each
        of which starts at the frame the previous one stops (a foot rolling from heel to
        toe), both held (:attr:`hold`); :meth:`detect` plants each at the previous one's
        hand-over position. A phase that is not held is a chain of its own."""
        by_group: dict[int, list[tuple[int, int, int]]] = {}
        for ph in self.phases():
            by_group.setdefault(int(self.group[ph[0]]), []).append(ph)  # type: ignore[index]
        held = self.hold
        out: list[list[tuple[int, int, int]]] = []
        for phs in by_group.values():
            phs.sort(key=lambda p: (p[1], p[2]))
            cur = [phs[0]]
            for ph in phs[1:]:
                prev = cur[-1]
                if ph[1] == prev[2] and held[ph[1], ph[0]] and held[prev[1], prev[0]]:  # type: ignore[index]
                    cur.append(ph)
                else:
                    out.append(cur)
                    cur = [ph]
            out.append(cur)
        return out

    def phases(self) -> list[tuple[int, int, int]]:
        """(body column, start, stop) of every planted phase."""
        out = []
        for b in range(self.in_contact.shape[1]):
            ph = np.where(self.pin[:, b], self.phase[:, b], -1)
            for k in np.unique(ph[ph >= 0]):
                f = np.flatnonzero(ph == k)
                out.append((b, int(f[0]), int(f[-1]) + 1))
        return out

    def with_hold(self, hold: NDArray[np.bool_], frames: Frames, step: float) -> ContactSchedule:
        """The same phases with :attr:`hold` replaced by ``hold`` (T, B).

        A chain of held phases that :meth:`detect` chained to a phase now let go (before
        or after it) is re-anchored as :meth:`detect` anchors a chain: moved together by
        :func:`chain_shift` (``step``: a still point's step per frame, m) of its planted
        points along ``frames`` (the kinematics of the pose the anchors come from).
        The anchor of a point that slides does not say where the hand-over is (a
        snake's belly: chained through five sliding phases, a planted segment ended
        0.3 m from its tracks)."""
        new = replace(self, hold=np.asarray(hold, bool))
        starts: dict[tuple[int, int], list[int]] = {}
        ends: dict[tuple[int, int], list[int]] = {}
        for b, a, e in self.phases():
            g = int(self.group[b])  # type: ignore[index]
            starts.setdefault((g, a), []).append(b)
            ends.setdefault((g, e), []).append(b)
        held = new.hold
        rebase = []
        for c in new.chains():
            (b0, a0, _), (_, _, e1) = c[0], c[-1]
            if not held[a0, b0]:  # type: ignore[index]
                continue
            g = int(self.group[b0])  # type: ignore[index]
            before = any(not held[a0 - 1, pb] for pb in ends.get((g, a0), []))  # type: ignore[index]
            after = any(not held[e1, nb] for nb in starts.get((g, e1), []))  # type: ignore[index]
            if before or after:
                rebase.append(c)
        if not rebase:
            return new
        anchor = new.anchor.copy()
        for chain in rebase:
            paths = [
                frames.points(np.arange(a, e), np.full(e - a, self.bodies[b]), self.local[a:e, b])
                for b, a, e in chain
            ]
            shift = chain_shift(paths, [anchor[a, b, :2] for b, a, _ in chain], step)
            for pb, pa, pe in chain:
                anchor[pa:pe, pb, :2] += shift
        return replace(new, anchor=anchor)

    def with_anchors_from(self, model: mujoco.MjModel, qpos: ArrayLike) -> ContactSchedule:
        """The same phases and points with each anchor re-estimated as the phase mean of
        the planted point's horizontal position along ``qpos``."""
        from retarget.optimize import Sweep

        fr = Sweep(model, threads=1)(np.asarray(qpos, dtype=np.float64), jac=False)
        anchor = self.anchor.copy()
        for b, a, e in self.phases():
            x = fr.points(np.arange(a, e), np.full(e - a, self.bodies[b]), self.local[a:e, b])
            anchor[a:e, b, :2] = x[:, :2].mean(axis=0)
        return replace(self, anchor=anchor)

    @classmethod
    def detect(
        cls,
        model: mujoco.MjModel,
        qpos: ArrayLike,
        fps: float,
        *,
        bodies: list[str] | None = None,
        floor: float = 0.0,
        scale: float | None = None,
        options: ContactOptions | None = None,
    ) -> ContactSchedule:
        """Contact phases of ``qpos`` by the checks' lowest-geometry height test.

        Parameters
        ----------
        bodies : contact body names (default:
            :func:`act_phys.checks.contact.resolve_contact_bodies`)
        floor : floor height, m
        scale : character scale, m (default: the model's)
        """
        from act_phys.checks.base import CheckContext
        from act_phys.checks.contact import lowest_geometry, resolve_contact_bodies

        opt = options or ContactOptions()
        ctx = CheckContext(model, qpos, fps, scale=scale or 0.0, floor_height=float(floor))
        ids, _ = resolve_contact_bodies(model, bodies)
        T, B = ctx.num_frames, len(ids)
        names = tuple(model.body(int(b)).name for b in ids)
        zb = np.zeros((T, B), bool)
        if B == 0:
            return cls(
                ids,
                zb,
                zb,
                zb.astype(np.int64),
                np.zeros((T, 0, 3)),
                np.zeros((T, 0, 3)),
                zb,
                float(floor),
                names,
            )
        low = lowest_geometry(ctx, ids)
        h = low.height - floor
        h_c = opt.height_rel * ctx.scale
        lowest = h.min(axis=1)
        # Floating: every contact body above the floor, the lowest within float_rel and
        # at rest (its lowest point moves slower than the skate speed). A jump's flight,
        # in which the feet travel with the body, is not floating.
        arg = np.argmin(h, axis=1)
        speed = np.linalg.norm(_point_velocity(ctx, low), axis=-1)[np.arange(T), arg]
        still = speed <= opt.still_rel * ctx.scale
        base = np.where((lowest > 0) & (lowest <= opt.float_rel * ctx.scale) & still, lowest, 0.0)
        # Penetrating: heights from the lowest body too, so that a body sunk into the
        # floor does not make its swinging limbs look grounded.
        base = np.where(lowest < 0, lowest, base)
        rel = h - base[:, None]
        mask = rel <= h_c
        for b in range(B):
            _clean_runs(mask[:, b], opt)
        # Groups: contact bodies linked by the parent relation (through any bodies).
        group = np.arange(B)
        pos = {int(b): i for i, b in enumerate(ids)}
        for i, b in enumerate(ids):
            a = int(model.body_parentid[int(b)])
            while a > 0:
                if a in pos:
                    group[group == group[i]] = group[pos[a]]
                    break
                a = int(model.body_parentid[a])
        pin = np.zeros((T, B), bool)
        snap = np.zeros((T, B), bool)
        phase = np.full((T, B), -1, np.int64)
        local = np.zeros((T, B, 3))
        anchor = np.zeros((T, B, 3))
        R = ctx.xmat.reshape(T, -1, 3, 3)
        still_step = opt.still_rel * ctx.scale / fps
        snap_h = opt.snap_rel * ctx.scale
        k = 0
        for gi in np.unique(group):
            members = np.flatnonzero(group == gi)
            gmask = mask[:, members].any(axis=1)
            for a0, e0 in _runs(gmask):
                # One planted point per segment of the run in which the same member is
                # the lowest (heel, then toe): a foot rolls over onto its toes.
                segs: list[_Phase] = []
                for a, e in _segments(np.argmin(rel[a0:e0, members], axis=1), opt.min_frames):
                    a, e = a0 + a, a0 + e
                    m = (a + e - 1) // 2
                    b = int(members[np.argmin(rel[m, members])])
                    bid = int(ids[b])
                    loc = R[m, bid].T @ (low.point[m, b] - ctx.xpos[m, bid])
                    # Only the frames around m in which this material point itself is
                    # low: a toe that rolls up lifts the point (another one touches).
                    x = ctx.xpos[a:e, bid] + np.einsum("tij,j->ti", R[a:e, bid], loc)
                    lowp = (x[:, 2] - floor - base[a:e]) <= h_c
                    snapped = float(np.mean(rel[a:e, members].min(axis=1))) <= snap_h
                    if opt.rise_rel is not None and snapped:
                        # Above the limb end's lowest geometry (which it is at the
                        # middle frame), not the floor: a body sinking in or rising as
                        # a whole does not lift the point off its limb end's sole.
                        rise = x[:, 2] - floor - h[a:e, members].min(axis=1)
                        lowp &= rise <= opt.rise_rel * ctx.scale
                    i0 = i1 = m - a
                    while i0 > 0 and lowp[i0 - 1]:
                        i0 -= 1
                    while i1 < e - a - 1 and lowp[i1 + 1]:
                        i1 += 1
                    if i1 - i0 + 1 < opt.min_frames:
                        continue
                    segs.append(_Phase(b, bid, loc, a + i0, a + i1 + 1, x[i0 : i1 + 1]))
                for chain in _handover_chains(segs):
                    if opt.landing_factor is not None:
                        chain = _without_landing(chain, opt.landing_factor, still_step)
                    if opt.arrival_factor is not None:
                        chain = _without_arrival(
                            chain, opt.arrival_factor, still_step, opt.min_frames
                        )
                    if not chain:  # every phase of it too short once trimmed
                        continue
                    for (b, _, loc, a, e, _), anc in zip(
                        chain, _chain_anchors(chain, ctx.xpos, R, still_step), strict=True
                    ):
                        pin[a:e, b] = True
                        phase[a:e, b] = k
                        local[a:e, b] = loc
                        anchor[a:e, b, :2] = anc
                        anchor[a:e, b, 2] = floor
                        snap[a:e, b] = float(np.mean(rel[a:e, members].min(axis=1))) <= snap_h
                        k += 1
        return cls(ids, mask, pin, phase, local, anchor, snap, float(floor), names, group)


def _segments(label: NDArray[np.int64], min_len: int) -> list[tuple[int, int]]:
    """Runs of equal ``label``, runs shorter than ``min_len`` merged into the previous
    (or next) one; returns half-open (start, stop) covering ``range(len(label))``.

    Neighbours may carry the same label after a merge; they stay apart (joining them
    made a snake's planted segments lie longer and its penetration repair stall) and
    :meth:`ContactSchedule.detect` chains them instead."""
    n = len(label)
    if n == 0:
        return []
    cuts = [0, *list(np.flatnonzero(np.diff(label) != 0) + 1), n]
    segs = [[cuts[i], cuts[i + 1]] for i in range(len(cuts) - 1)]
    i = 0
    while len(segs) > 1 and i < len(segs):
        if segs[i][1] - segs[i][0] < min_len:
            if i > 0:
                segs[i - 1][1] = segs[i][1]
            else:
                segs[i + 1][0] = segs[i][0]
            del segs[i]
            i = max(i - 1, 0)
        else:
            i += 1
    return [(a, e) for a, e in segs]


class _Phase(NamedTuple):
    """A planted phase while :meth:`ContactSchedule.detect` builds it."""

    col: int  # contact-body column
    body: int  # body id
    local: Array  # (3,) planted point in the body frame, m
    start: int
    stop: int  # frames [start, stop)
    path: Array  # (stop − start, 3) the point's world positions, m


def _handover_chains(phases: list[_Phase]) -> list[list[_Phase]]:
    """Consecutive runs of ``phases`` (time-ordered) in which each starts at the frame
    the previous one stops."""
    out: list[list[_Phase]] = []
    for ph in phases:
        if out and out[-1][-1].stop == ph.start:
            out[-1].append(ph)
        else:
            out.append([ph])
    return out


def _steps(x: Array) -> Array:
    """(n − 1,) horizontal steps (m/frame) of a path (n, ≥2)."""
    return np.linalg.norm(np.diff(x[:, :2], axis=0), axis=1)


def _mean_step(x: Array) -> float:
    """Mean horizontal step (m/frame) of a path (n, ≥2); 0 for a single frame."""
    d = _steps(x)
    return float(d.mean()) if len(d) else 0.0


def _without_landing(chain: list[_Phase], factor: float, still_step: float) -> list[_Phase]:
    """``chain`` (as :func:`_handover_chains`) without the phases at its ends whose
    mean step exceeds ``factor`` times both ``still_step`` (m/frame) and the stillest
    remaining phase's (``ContactOptions.landing_factor``); one phase always stays."""
    steps = [_mean_step(ph.path) for ph in chain]
    lo, hi = 0, len(chain)
    while hi - lo > 1:
        limit = factor * max(still_step, min(steps[lo:hi]))
        if steps[lo] > limit:
            lo += 1
        elif steps[hi - 1] > limit:
            hi -= 1
        else:
            break
    return chain[lo:hi]


def _without_arrival(
    chain: list[_Phase], factor: float, still_step: float, min_frames: int
) -> list[_Phase]:
    """``chain`` (as :func:`_handover_chains`) with its first phase's leading frames,
    and its last phase's trailing frames, dropped while their horizontal step (into the
    next frame, from the previous one) exceeds ``factor`` times both ``still_step``
    (m/frame) and the phase's median step (``ContactOptions.arrival_factor``). Frames
    inside the chain are kept (a hand-over from heel to toe); a trimmed phase shorter
    than ``min_frames`` is dropped."""
    if not chain:
        return chain
    out = list(chain)

    def fast(ph: _Phase, reverse: bool) -> int:
        """How many steps at the phase's start (or end) exceed the limit."""
        d = _steps(ph.path)
        lim = factor * max(still_step, float(np.median(d)) if len(d) else 0.0)
        n = 0
        for x in d[::-1] if reverse else d:
            if x <= lim:
                break
            n += 1
        return n

    i = fast(out[0], False)
    if i:
        ph = out[0]
        out[0] = ph._replace(start=ph.start + i, path=ph.path[i:])
    cut = fast(out[-1], True)
    if cut:
        ph = out[-1]
        out[-1] = ph._replace(stop=ph.stop - cut, path=ph.path[: len(ph.path) - cut])
    return [ph for ph in out if ph.stop - ph.start >= min_frames]


def chain_shift(paths: list[Array], anchors: list[Array], step: float) -> Array:
    """(2,) horizontal shift that plants a chain of phases where it stands.

    ``paths``: per phase, (n, ≥2) positions of its planted point (m); ``anchors``: (2,)
    its anchor before the shift (the chain's hand-over offsets between them); ``step``:
    a still point's step per frame (m, the skate speed over fps). The shift is the
    mean of path − anchor over the chain's frames, each phase weighted by
    1 / (its mean step² + step²): a chain that slides as a whole (a dragged foot) is
    planted at its mean, one that stands after a landing at its standing phase (a fox
    paw's contact began with three frames of its ankle still landing at 24 mm/frame;
    chained from that phase, its whole stance was planted 22 mm from where it stood)."""
    num = np.zeros(2)
    den = 0.0
    for x, anc in zip(paths, anchors, strict=True):
        w = len(x) / (_mean_step(x) ** 2 + step**2)
        num += w * (x[:, :2].mean(axis=0) - anc)
        den += w
    return num / den


def _chain_anchors(chain: list[_Phase], xpos: Array, R: Array, step: float) -> list[Array]:
    """(2,) anchor of each phase of a hand-over chain (as :func:`_handover_chains`;
    ``xpos`` (T, nbody, 3), ``R`` (T, nbody, 3, 3) its kinematics): each phase where its
    predecessor's anchor puts it at their hand-over, so that the limb end does not jump
    there, and the whole chain shifted by :func:`chain_shift` (``step``, m/frame)."""
    anc = [np.zeros(2)]
    for prev, ph in itertools.pairwise(chain):
        # This phase's point minus the previous phase's point, at this one's first frame.
        a, pb = ph.start, prev.body
        anc.append(anc[-1] + ph.path[0, :2] - (xpos[a, pb] + R[a, pb] @ prev.local)[:2])
    shift = chain_shift([ph.path for ph in chain], anc, step)
    return [x + shift for x in anc]


def _point_velocity(ctx: object, low: object) -> Array:
    """(T, B, 3) velocity (m/s) of each body's lowest material point, carried by the
    body to t±1 (the contact check's convention, in 3-D)."""
    xpos, xmat, fps = ctx.xpos, ctx.xmat, ctx.fps  # type: ignore[attr-defined]
    b = low.bodies  # type: ignore[attr-defined]
    T = xpos.shape[0]
    if T < 2:
        return np.zeros((T, len(b), 3))
    x = xpos[:, b]
    X = xmat[:, b].reshape(T, len(b), 3, 3)
    r = np.einsum("tbji,tbj->tbi", X, low.point - x)  # type: ignore[attr-defined]
    t = np.arange(T)
    lo, hi = np.maximum(t - 1, 0), np.minimum(t + 1, T - 1)
    p_hi = x[hi] + np.einsum("tbij,tbj->tbi", X[hi], r)
    p_lo = x[lo] + np.einsum("tbij,tbj->tbi", X[lo], r)
    return (p_hi - p_lo) / ((hi - lo) / fps)[:, None, None]


def _clean_runs(col: NDArray[np.bool_], opt: ContactOptions) -> None:
    """In place: close gaps of at most ``fill_gaps`` frames, drop runs shorter than
    ``min_frames``."""
    runs = _runs(col)
    for (_, e0), (a1, _) in itertools.pairwise(runs):
        if a1 - e0 <= opt.fill_gaps:
            col[e0:a1] = True
    for a, e in _runs(col):
        if e - a < opt.min_frames:
            col[a:e] = False


@dataclass(frozen=True, eq=False)
class PivotPoints:
    """Which geometry points :class:`PivotConstraint` holds above a planted point.

    Attributes
    ----------
    frame : (P,) int
    body : (P,) int, index into the contact schedule's bodies (the planted body)
    point : (P,) int, index into the :class:`GeometryPoints` (a point of that body)
    height : (P,) m, how far above the planted point (``lift``, ramped)
    lift, lever, step, ramp : the selection's parameters (:meth:`select`)
    """

    frame: NDArray[np.int64]
    body: NDArray[np.int64]
    point: NDArray[np.int64]
    height: Array
    lift: float
    lever: float
    step: float
    ramp: int

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    def slice(self, start: int, stop: int) -> PivotPoints:
        k = (self.frame >= start) & (self.frame < stop)
        return replace(
            self,
            frame=self.frame[k] - start,
            body=self.body[k],
            point=self.point[k],
            height=self.height[k],
        )

    def reselect(
        self, schedule: ContactSchedule, geometry: GeometryPoints, fr: Frames
    ) -> PivotPoints:
        """The same selection (:meth:`select`) for another schedule (its planted points
        may have moved) on the frames ``fr``."""
        return PivotPoints.select(
            schedule,
            geometry,
            fr,
            lift=self.lift,
            lever=self.lever,
            step=self.step,
            ramp=self.ramp,
        )

    @classmethod
    def select(
        cls,
        schedule: ContactSchedule,
        geometry: GeometryPoints,
        fr: Frames,
        *,
        lift: float,
        lever: float,
        step: float,
        ramp: int = 3,
    ) -> PivotPoints:
        """The points of the phases in which a body turns about its planted point.

        In each held and snapped frame the planted point lies on the surface of one
        (or more) of its body's geometry points (a capsule end's or a sphere's sphere, a
        hull vertex); the body's other points whose centre is at least ``lever`` (m)
        from every such point are candidates (a planted point on none, like a box's
        flat face, has none). A candidate is held in the frames in which, at ``fr``
        (the input), it moves relative to the planted point by at least ``step`` (m)
        per frame (the body turns, and that point would slide along the floor) and its
        bottom is no more than ``4 lift`` below the planted point (further down, it is
        what the body stands on). Decided once, on the input: rows that came and went
        with the iterate's speed made the problem's minima depend on the windows.
        Gaps of up to ``ramp`` frames between held frames of a phase are held too, and
        the height rises from 0 to ``lift`` over ``ramp`` frames from a free frame.
        """
        s, g = schedule, geometry
        t, b = np.nonzero(s.hold & s.snap)  # type: ignore[operator]
        out_t, out_b, out_c = [], [], []
        for bi in np.unique(b):
            tt = t[b == bi]
            cand = np.flatnonzero(g.body == s.bodies[bi])
            if len(cand) < 2:
                continue
            cen, rad = g.local[cand], g.radius[cand]
            apart = np.linalg.norm(cen[:, None] - cen[None], axis=-1)  # (C, C)
            # The planted point is constant over a phase: one test per distinct point.
            pts, inv = np.unique(s.local[tt, bi], axis=0, return_inverse=True)
            d = np.linalg.norm(pts[:, None] - cen[None], axis=-1)  # (U, C)
            on = np.abs(d - rad[None]) <= 1e-6 * (1.0 + rad[None])
            reach = np.where(on[:, :, None], apart[None], np.inf).min(axis=1)  # (U, C)
            far = (reach >= lever) & on.any(axis=1)[:, None]
            n, c = np.nonzero(far[inv.reshape(-1)])
            out_t.append(tt[n])
            out_b.append(np.full(len(n), bi))
            out_c.append(cand[c])
        if not out_t:
            z = np.zeros(0, np.int64)
            return cls(z, z, z, np.zeros(0), float(lift), float(lever), float(step), ramp)
        t, b, c = (np.concatenate(x).astype(np.int64) for x in (out_t, out_b, out_c))
        k = s.phase[t, b]
        xc = fr.points(t, g.body[c], g.local[c])
        xp = fr.points(t, s.bodies[b], s.local[t, b])
        rel = xc[:, :2] - xp[:, :2]
        up = xc[:, 2] - g.radius[c] - xp[:, 2]  # the point's bottom over the planted point
        o = np.lexsort((t, c, k))  # by phase, then point, then frame
        t, b, c, k, rel, up = t[o], b[o], c[o], k[o], rel[o], up[o]
        n = len(t)
        same = (k[1:] == k[:-1]) & (c[1:] == c[:-1])
        # Each frame's motion relative to the planted point: central differences within
        # a (phase, point) run, one-sided at its ends.
        i = np.arange(n)
        prev = np.where(np.concatenate(([False], same)), i - 1, i)
        nxt = np.where(np.concatenate((same, [False])), i + 1, i)
        moved = np.linalg.norm(rel[nxt] - rel[prev], axis=1) / np.maximum(t[nxt] - t[prev], 1)
        # A point far lower than the planted one is what the body stands on (a hoof
        # rolled onto its toe): lifting it would change the pose, not stop a scrape.
        keep = (moved >= step) & (up >= -4.0 * lift)
        # Within each (phase, point) run: gaps of up to ``ramp`` frames closed, and the
        # lift ramped up over ``ramp`` frames from a frame left free, so that a
        # point's height does not step by the lift where the turning test flickers
        # (it added 20 rad/s³ of jerk on the fox's clean walk).
        height = np.zeros(n)
        starts = np.flatnonzero(np.concatenate(([True], ~same, [True])))
        for a, e in itertools.pairwise(starts):
            sel = keep[a:e].copy()
            on = np.flatnonzero(sel)
            if not len(on):
                continue
            gaps = np.flatnonzero(np.diff(on) - 1 <= ramp)
            for g0 in gaps:
                sel[on[g0] : on[g0 + 1]] = True
            free = np.flatnonzero(~sel)
            if not len(free):
                height[a:e] = lift
                continue
            i = np.arange(e - a)
            j = np.clip(np.searchsorted(free, i), 1, len(free)) - 1
            d = np.minimum(np.abs(i - free[j]), np.abs(i - free[np.minimum(j + 1, len(free) - 1)]))
            height[a:e] = np.where(sel, lift * np.minimum(1.0, d / (ramp + 1.0)), 0.0)
        keep = height > 0
        return cls(
            t[keep], b[keep], c[keep], height[keep], float(lift), float(lever), float(step), ramp
        )


class _PointRowConstraint(Constraint):
    """A constraint whose rows are :class:`PointRowSpec` rows (:func:`_point_rows`):
    their values at another iterate come from the spec the rows carry."""

    def values(self, fr: Frames, rows: Rows) -> Array:
        return rows.data.values(fr)


class ContactConstraint(_PointRowConstraint):
    """Equalities of a contact schedule (see the module docstring).

    Parameters
    ----------
    schedule : ContactSchedule
    geometry : GeometryPoints of (at least) the contact bodies; a contact body without
        geometry puts its contact point itself at floor height
    scale : tolerance unit, m
    pivot : the points a :class:`PivotConstraint` (which goes with this one:
        ``PivotConstraint(contact)``) holds above the planted point; they are not the
        ones held at floor height
    """

    name = "contact"
    equality = True

    def __init__(
        self,
        schedule: ContactSchedule,
        geometry: GeometryPoints,
        *,
        scale: float = 1e-3,
        pivot: PivotPoints | None = None,
    ) -> None:
        self.schedule = schedule
        self.geometry = geometry
        self.scale = float(scale)
        self.pivot = pivot
        self._cand = [np.flatnonzero(geometry.body == b) for b in schedule.bodies]

    def slice(self, start: int, stop: int) -> ContactConstraint:
        return ContactConstraint(
            self.schedule.slice(start, stop),
            self.geometry,
            scale=self.scale,
            pivot=None if self.pivot is None else self.pivot.slice(start, stop),
        )

    def with_geometry(self, geometry: GeometryPoints) -> ContactConstraint:
        """The same schedule on other geometry points (a robot's collision geoms),
        without pivot points (they index the old ones)."""
        return ContactConstraint(self.schedule, geometry, scale=self.scale)

    def pivot_rows(
        self,
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], Array]:
        """(frame, schedule body, geometry point, height) of the pivot points (chosen
        for this schedule: :meth:`PivotPoints.select`, :meth:`PivotPoints.reselect`)."""
        p = self.pivot
        if p is None:
            z = np.zeros(0, np.int64)
            return z, z, z, np.zeros(0)
        return p.frame, p.body, p.point, p.height

    def _spec(self, fr: Frames) -> PointRowSpec:
        s = self.schedule
        t, b = np.nonzero(s.hold)
        n = len(t)
        body = s.bodies[b]
        frames, bodies, locals_, normals, offsets = [], [], [], [], []
        for c in (0, 1):
            nrm = np.zeros((n, 3))
            nrm[:, c] = 1.0
            frames.append(t)
            bodies.append(body)
            locals_.append(s.local[t, b])
            normals.append(nrm)
            offsets.append(-s.anchor[t, b, c])
        # z: the lowest geometry point of the body's group at this iterate (the contact
        # point when the group has no geometry), in frames where a member is snapped.
        zt, _, zb, zl, zoff = self._z_rows(fr)
        nz = np.zeros((len(zt), 3))
        nz[:, 2] = 1.0
        frames.append(zt)
        bodies.append(zb)
        locals_.append(zl)
        normals.append(nz)
        offsets.append(zoff)
        F = np.concatenate(frames)
        return PointRowSpec(
            F,
            np.concatenate(bodies)[:, None],
            np.concatenate(locals_)[:, None],
            np.ones((len(F), 1)),
            np.concatenate(normals),
            np.concatenate(offsets),
        )

    def _z_rows(self, fr: Frames) -> tuple[NDArray, NDArray, NDArray, Array, Array]:
        """(frame, group, body, local point, offset) of every snapped group-frame."""
        s = self.schedule
        g = self.geometry
        grp = s.group
        T = s.num_frames
        out_t, out_g, out_b, out_l, out_o = [], [], [], [], []
        low = g.lowest(fr) if len(g) else np.zeros((T, 0))
        pt, _, pc, _ = self.pivot_rows()
        if len(pt):
            # Points a pivot row holds above the planted point are not the ones at the
            # floor: held there by this row they would push the planted point under it.
            low = low.copy()
            low[pt, pc] = np.inf
        # Held frames only: an equality on whichever point is lowest, without the
        # horizontal rows, lets that point flip between iterations (a sliding phase
        # keeps the floor inequality, and its tracks say its height).
        held = s.snap & s.hold  # type: ignore[operator]
        for gi in np.unique(grp):
            members = np.flatnonzero(grp == gi)
            frames = np.flatnonzero(held[:, members].any(axis=1))
            if not len(frames):
                continue
            cand = np.concatenate([self._cand[i] for i in members])
            if len(cand):
                pick = cand[np.argmin(low[frames][:, cand], axis=1)]
                out_b.append(g.body[pick])
                out_l.append(g.local[pick])
                out_o.append(-s.floor - g.radius[pick])
            else:
                first = members[np.argmax(held[frames][:, members], axis=1)]
                out_b.append(s.bodies[first])
                out_l.append(s.local[frames, first])
                out_o.append(np.full(len(frames), -s.floor))
            out_t.append(frames)
            out_g.append(np.full(len(frames), gi))
        if not out_t:
            z = np.zeros(0, np.int64)
            return z, z, z, np.zeros((0, 3)), np.zeros(0)
        return (
            np.concatenate(out_t),
            np.concatenate(out_g),
            np.concatenate(out_b).astype(np.int64),
            np.concatenate(out_l),
            np.concatenate(out_o),
        )

    def linearize(self, fr: Frames) -> Rows:
        spec = self._spec(fr)
        s = self.schedule
        t, b = np.nonzero(s.hold)
        B = len(s.bodies)
        base = (t * B + b) * 3
        zt, zg, *_ = self._z_rows(fr)
        ids = np.concatenate((base, base + 1, (zt * B + zg) * 3 + 2)).astype(np.int64)
        return _point_rows(ids, spec, fr)


class PivotConstraint(_PointRowConstraint):
    """A planted point is its body's lowest (:class:`PivotPoints`, ``ContactOptions.pivot_*``).

    Rows (``>= 0``), in each frame a contact phase holds its planted point ``p`` at
    the floor: ``z_c − r_c − z_p − h`` (``h`` the lift, ramped in from frames left free:
    :attr:`PivotPoints.height`) for every other geometry point ``c`` of the
    planted body at least ``lever`` from ``p``'s own, in the frames in which the body
    turns about ``p`` (:meth:`PivotPoints.select`). A body turning about its planted
    point then does not scrape another point along the floor, and the lowest point,
    which the checks measure the slide of, is the planted one.

    Parameters
    ----------
    contact : the ContactConstraint (with a pivot) whose schedule this goes with
    """

    name = "pivot"
    equality = False

    def __init__(self, contact: ContactConstraint) -> None:
        if contact.pivot is None:
            raise InputError("PivotConstraint needs a ContactConstraint with pivot points")
        self.contact = contact
        # A tolerance unit of a fifth of the lift: in the contact's unit (0.1 % of
        # scale, twice the lift) a row short of the whole lift would count as met.
        self.scale = min(contact.scale, 0.2 * contact.pivot.lift)

    def slice(self, start: int, stop: int) -> PivotConstraint:
        return PivotConstraint(self.contact.slice(start, stop))

    def linearize(self, fr: Frames) -> Rows:
        c = self.contact
        s, g = c.schedule, c.geometry
        t, b, k, h = c.pivot_rows()
        n = len(t)
        nrm = np.zeros((n, 3))
        nrm[:, 2] = 1.0
        spec = PointRowSpec(
            t,
            np.stack((g.body[k], s.bodies[b]), axis=1),
            np.stack((g.local[k], s.local[t, b]), axis=1).reshape(n, 2, 3),
            np.tile([1.0, -1.0], (n, 1)),
            nrm,
            -g.radius[k] - h,
        )
        return _point_rows((t * len(s.bodies) + b) * max(len(g), 1) + k, spec, fr)


class FloorConstraint(_PointRowConstraint):
    """``z − radius >= floor`` for every geometry point (see the module docstring)."""

    name = "floor"
    equality = False

    def __init__(
        self,
        geometry: GeometryPoints,
        floor: float = 0.0,
        *,
        T: int | None = None,
        scale: float = 1e-3,
    ) -> None:
        self.geometry = geometry
        self.floor = float(floor)
        self.scale = float(scale)

    def slice(self, start: int, stop: int) -> FloorConstraint:
        return self

    def linearize(self, fr: Frames) -> Rows:
        g = self.geometry
        T, G = fr.num_frames, len(g)
        t = np.repeat(np.arange(T), G)
        k = np.tile(np.arange(G), T)
        spec = PointRowSpec(
            t,
            g.body[k][:, None],
            g.local[k][:, None],
            np.ones((T * G, 1)),
            np.tile([0.0, 0.0, 1.0], (T * G, 1)),
            -self.floor - g.radius[k],
        )
        return _point_rows(t * G + k, spec, fr)


@dataclass(frozen=True, eq=False)
class _Sel:
    """A PointRowSpec that follows Rows.select."""

    spec: PointRowSpec

    def select(self, mask: NDArray[np.bool_]) -> _Sel:
        s = self.spec
        return _Sel(
            PointRowSpec(
                s.frame[mask],
                s.body[mask],
                s.local[mask],
                s.coef[mask],
                s.normal[mask],
                s.offset[mask],
            )
        )

    def values(self, fr: Frames) -> Array:
        return self.spec.values(fr)


def _point_rows(ids: NDArray[np.int64], spec: PointRowSpec, fr: Frames) -> Rows:
    """Rows of a :class:`PointRowSpec` at ``fr`` (twist-space Jacobians), whose values
    at another iterate follow :meth:`Rows.select` (:class:`_Sel`)."""
    return Rows(
        np.asarray(ids, np.int64),
        spec.frame,
        spec.values(fr),
        spec.body,
        spec.twist_vectors(fr),
        data=_Sel(spec),
    )


# =========================================================================== joint limits


_AXES = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])


class JointLimits(Constraint):
    """Joint ranges of ``model`` (``jnt_limited``): hinge/slide boxes, ball cones.

    Rows (``>= 0``): ``q − lo`` and ``hi − q`` for limited hinges and slides (exact in the
    tangent coordinates); for limited balls (φ the joint quaternion's rotation vector,
    linearised through ``J_r⁻¹(φ)``) ``max_angle − |φ|`` and ``max_angle − e·φ`` for the
    six axis directions ``e``. :meth:`project`
    clips hinges and slides and scales a ball's rotation vector back into its cone, so
    after every step the limits hold exactly.
    """

    name = "joint_limits"
    equality = False
    projected = True

    def __init__(self, model: mujoco.MjModel, *, scale: float = 1e-3) -> None:
        self.model = model
        self.scale = float(scale)
        lim = np.flatnonzero(np.asarray(model.jnt_limited, bool))
        t = model.jnt_type[lim]
        scal = lim[(t == _J.mjJNT_HINGE) | (t == _J.mjJNT_SLIDE)]
        ball = lim[t == _J.mjJNT_BALL]
        self.s_joint = scal
        self.s_q = model.jnt_qposadr[scal].astype(np.int64)
        self.s_v = model.jnt_dofadr[scal].astype(np.int64)
        self.s_lo = model.jnt_range[scal, 0].astype(np.float64)
        self.s_hi = model.jnt_range[scal, 1].astype(np.float64)
        self.b_joint = ball
        self.b_q = model.jnt_qposadr[ball].astype(np.int64)
        self.b_v = model.jnt_dofadr[ball].astype(np.int64)
        self.b_max = model.jnt_range[ball, 1].astype(np.float64)

    def slice(self, start: int, stop: int) -> JointLimits:
        return self

    def _ball_phi(self, q: Array) -> Array:
        idx = self.b_q[:, None] + np.arange(4)
        quat = q[:, idx]
        return quat_to_axis_angle(quat / np.linalg.norm(quat, axis=-1, keepdims=True))

    def linearize(self, fr: Frames) -> Rows:
        q = fr.qpos
        T = len(q)
        S, Bn = len(self.s_q), len(self.b_q)
        ids, value = self._ids_values(q)
        frame, dof, coef = [], [], []
        if S:
            tt = np.repeat(np.arange(T), S)
            jj = np.tile(np.arange(S), T)
            for c in (1.0, -1.0):  # lower side, upper side
                frame.append(tt)
                d = np.full((T * S, 3), -1, np.int64)
                d[:, 0] = self.s_v[jj]
                cf = np.zeros((T * S, 3))
                cf[:, 0] = c
                dof.append(d)
                coef.append(cf)
        if Bn:
            # The cone |φ| <= max, linearised as e·(φ + J_r⁻¹(φ) δ) <= max for the current
            # direction e = φ/|φ| and the six axis directions: near the cone's apex the
            # direction alone says nothing about a step across it, so the axes bound
            # every step (the projection then takes the rest).
            phi = self._ball_phi(q)  # (T, Bn, 3)
            ang = np.linalg.norm(phi, axis=-1)
            n = phi / np.where(ang > 1e-12, ang, 1.0)[..., None]
            J = jr_inv(phi)
            dirs = np.concatenate((n[:, :, None], np.broadcast_to(_AXES, (T, Bn, 6, 3))), axis=2)
            g = -np.einsum("tbki,tbij->tbkj", dirs, J)
            g[:, :, 0] *= (ang > 1e-9)[..., None]
            jj = np.tile(np.repeat(np.arange(Bn), 7), T)
            frame.append(np.repeat(np.arange(T), Bn * 7))
            dof.append(self.b_v[jj][:, None] + np.arange(3))
            coef.append(g.reshape(-1, 3))
        if not frame:
            z = np.zeros(0, np.int64)
            return Rows(
                z,
                z,
                np.zeros(0),
                dof=np.zeros((0, 3), np.int64),
                dof_frame=np.zeros((0, 3), np.int64),
                coef=np.zeros((0, 3)),
            )
        F = np.concatenate(frame)
        return Rows(
            ids,
            F,
            value,
            dof=np.concatenate(dof),
            dof_frame=np.broadcast_to(F[:, None], (len(F), 3)).copy(),
            coef=np.concatenate(coef),
        )

    def values(self, fr: Frames, rows: Rows) -> Array:
        ids, value = self._ids_values(fr.qpos)
        if len(rows) == len(ids) and np.array_equal(rows.ids, ids):
            return value
        order = np.argsort(ids)
        pos = np.searchsorted(ids[order], rows.ids)
        return value[order][pos]

    def _ids_values(self, q: Array) -> tuple[NDArray[np.int64], Array]:
        """The ids and values of the rows, in :meth:`linearize`'s order: lower then upper
        side of each scalar joint, then each ball's cone along its direction and the six
        axes. Without the Jacobians, which the line search does not need."""
        T = len(q)
        S, Bn = len(self.s_q), len(self.b_q)
        ids, value = [], []
        if S:
            x = q[:, self.s_q]
            tt = np.repeat(np.arange(T), S)
            jj = np.tile(np.arange(S), T)
            for side, v in ((0, (x - self.s_lo).ravel()), (1, (self.s_hi - x).ravel())):
                ids.append((tt * S + jj) * 2 + side)
                value.append(v)
        if Bn:
            phi = self._ball_phi(q)
            ang = np.linalg.norm(phi, axis=-1)
            val = np.empty((T, Bn, 7))
            val[:, :, 0] = self.b_max - ang
            val[:, :, 1:] = self.b_max[None, :, None] - np.einsum("kj,tbj->tbk", _AXES, phi)
            tt = np.repeat(np.arange(T), Bn * 7)
            jj = np.tile(np.repeat(np.arange(Bn), 7), T)
            kk = np.tile(np.arange(7), T * Bn)
            ids.append(2 * T * S + (tt * Bn + jj) * 7 + kk)
            value.append(val.ravel())
        if not ids:
            return np.zeros(0, np.int64), np.zeros(0)
        return np.concatenate(ids).astype(np.int64), np.concatenate(value)

    def project(self, qpos: Array) -> Array:
        q = np.array(qpos, dtype=np.float64)
        if len(self.s_q):
            q[:, self.s_q] = np.clip(q[:, self.s_q], self.s_lo, self.s_hi)
        if len(self.b_q):
            phi = self._ball_phi(q)
            ang = np.linalg.norm(phi, axis=-1)
            over = ang > self.b_max
            if np.any(over):
                f = np.where(over, self.b_max / np.where(over, ang, 1.0), 1.0)
                quat = axis_angle_to_quat(phi * f[..., None])
                idx = self.b_q[:, None] + np.arange(4)
                t, j = np.nonzero(over)
                q[t[:, None], idx[j]] = quat[t, j]
        return q

    def max_violation(self, qpos: Array) -> float:
        """Largest excess over the ranges, rad (or m for slides)."""
        q = np.asarray(qpos, dtype=np.float64)
        worst = 0.0
        if len(self.s_q):
            x = q[:, self.s_q]
            worst = max(worst, float(np.max(np.maximum(self.s_lo - x, x - self.s_hi), initial=0.0)))
        if len(self.b_q):
            ang = np.linalg.norm(self._ball_phi(q), axis=-1)
            worst = max(worst, float(np.max(ang - self.b_max, initial=0.0)))
        return worst


class VelocityLimits(Constraint):
    """``|q_{t+1} − q_t| · fps <= vmax`` per hinge/slide dof (rad/s, m/s; inf: none)."""

    name = "velocity_limits"
    equality = False

    def __init__(
        self, model: mujoco.MjModel, vmax: ArrayLike, fps: float, *, scale: float = 1e-3
    ) -> None:
        v = np.asarray(vmax, dtype=np.float64)
        if v.shape != (model.nv,):
            raise InputError(f"vmax must be ({model.nv},), got {v.shape}")
        self.model = model
        self.vmax, self.fps, self.scale = v, float(fps), float(scale)
        self.q_of_v = {}
        for j in range(model.njnt):
            # int(): a numpy integer is not `in` a tuple of pybind enums.
            if int(model.jnt_type[j]) in (int(_J.mjJNT_HINGE), int(_J.mjJNT_SLIDE)):
                self.q_of_v[int(model.jnt_dofadr[j])] = int(model.jnt_qposadr[j])
        self.dofs = np.array([d for d in sorted(self.q_of_v) if np.isfinite(v[d])], np.int64)

    def slice(self, start: int, stop: int) -> VelocityLimits:
        return self

    def linearize(self, fr: Frames) -> Rows:
        q = fr.qpos
        T, D = len(q), len(self.dofs)
        if T < 2 or D == 0:
            z = np.zeros(0, np.int64)
            return Rows(
                z,
                z,
                np.zeros(0),
                dof=np.zeros((0, 2), np.int64),
                dof_frame=np.zeros((0, 2), np.int64),
                coef=np.zeros((0, 2)),
            )
        qi = np.array([self.q_of_v[int(d)] for d in self.dofs])
        dq = q[1:, qi] - q[:-1, qi]  # (T-1, D)
        lim = self.vmax[self.dofs] / self.fps
        tt = np.repeat(np.arange(T - 1), D)
        jj = np.tile(np.arange(D), T - 1)
        out_ids, vals, coefs = [], [], []
        for side, sgn in ((0, -1.0), (1, 1.0)):
            out_ids.append((tt * D + jj) * 2 + side)
            vals.append((lim + sgn * dq).ravel())
            c = np.zeros((len(tt), 2))
            c[:, 0], c[:, 1] = -sgn, sgn
            coefs.append(c)
        F = np.concatenate((tt, tt))
        dof = np.stack((self.dofs[jj], self.dofs[jj]), axis=1)
        return Rows(
            np.concatenate(out_ids).astype(np.int64),
            F,
            np.concatenate(vals),
            dof=np.concatenate((dof, dof)),
            dof_frame=np.stack((F, F + 1), axis=1),
            coef=np.concatenate(coefs),
        )

    def values(self, fr: Frames, rows: Rows) -> Array:
        full = self.linearize(fr)
        order = np.argsort(full.ids)
        pos = np.searchsorted(full.ids[order], rows.ids)
        return full.value[order][pos]


# =========================================================================== self-collision


def collision_model(model: mujoco.MjModel, margin: float) -> mujoco.MjModel:
    """A copy of ``model`` whose ``mj_collision`` reports body-body pairs closer than
    ``margin`` (geoms welded to the world switched off; MuJoCo's filters kept)."""
    m = copy.deepcopy(model)
    static = m.body_weldid[m.geom_bodyid] == 0
    m.geom_contype[static] = 0
    m.geom_conaffinity[static] = 0
    m.geom_margin[:] = margin
    m.geom_gap[:] = 0.0
    if m.npair:
        m.pair_margin[:] = margin
        m.pair_gap[:] = 0.0
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return m


class SelfCollision(_PointRowConstraint):
    """Signed distance ``>= clearance`` for body pairs detected within ``margin``.

    Parameters
    ----------
    model : mujoco.MjModel
    margin : detection distance, m (pairs closer than this get rows)
    clearance : required distance, m
    scale : tolerance unit, m
    """

    name = "self_collision"
    equality = False

    def __init__(
        self,
        model: mujoco.MjModel,
        *,
        margin: float = 0.01,
        clearance: float = 0.0005,
        scale: float = 1e-3,
    ) -> None:
        self.model = model
        self.margin, self.clearance, self.scale = float(margin), float(clearance), float(scale)
        self.cmodel = collision_model(model, self.margin)
        # One MjData per thread: windows of a clip are solved in threads
        # (retarget.windows) and share this constraint.
        self._local = threading.local()

    @property
    def cdata(self) -> mujoco.MjData:
        """This thread's MjData of :attr:`cmodel`."""
        d = getattr(self._local, "data", None)
        if d is None:
            d = self._local.data = mujoco.MjData(self.cmodel)
        return d

    def slice(self, start: int, stop: int) -> SelfCollision:
        return self

    def detect(self, qpos: Array) -> dict[str, Array]:
        """All contacts closer than ``margin``: frame, geoms, dist, pos, normal."""
        m, d = self.cmodel, self.cdata
        fr, gs, ds, ps, ns = [], [], [], [], []
        kin, col = mujoco.mj_kinematics, mujoco.mj_collision
        qv = d.qpos
        for t in range(len(qpos)):
            qv[:] = qpos[t]
            kin(m, d)
            col(m, d)
            n = d.ncon
            if n:
                c = d.contact
                fr.append(np.full(n, t))
                gs.append(c.geom.copy())
                ds.append(c.dist.copy())
                ps.append(c.pos.copy())
                ns.append(c.frame[:, :3].copy())
        if not fr:
            return {
                "frame": np.zeros(0, np.int64),
                "geom": np.zeros((0, 2), np.int64),
                "dist": np.zeros(0),
                "pos": np.zeros((0, 3)),
                "normal": np.zeros((0, 3)),
            }
        out = {
            "frame": np.concatenate(fr).astype(np.int64),
            "geom": np.concatenate(gs).astype(np.int64),
            "dist": np.concatenate(ds),
            "pos": np.concatenate(ps),
            "normal": np.concatenate(ns),
        }
        body = self.model.geom_bodyid[out["geom"]]
        keep = (np.all(self.model.body_weldid[body] != 0, axis=1)) & (out["dist"] < self.margin)
        return {k: v[keep] for k, v in out.items()}

    def linearize(self, fr: Frames) -> Rows:
        c = self.detect(fr.qpos)
        n = len(c["frame"])
        t, g, dist, pos, nrm = c["frame"], c["geom"], c["dist"], c["pos"], c["normal"]
        b1 = self.model.geom_bodyid[g[:, 0]].astype(np.int64)
        b2 = self.model.geom_bodyid[g[:, 1]].astype(np.int64)
        x1 = pos - 0.5 * dist[:, None] * nrm
        x2 = pos + 0.5 * dist[:, None] * nrm
        R1, R2 = fr.xmat[t, b1], fr.xmat[t, b2]
        l1 = np.einsum("rji,rj->ri", R1, x1 - fr.xpos[t, b1])
        l2 = np.einsum("rji,rj->ri", R2, x2 - fr.xpos[t, b2])
        spec = PointRowSpec(
            t,
            np.stack((b2, b1), axis=1),
            np.stack((l2, l1), axis=1),
            np.tile([1.0, -1.0], (n, 1)),
            nrm,
            dist - self.clearance - np.einsum("ri,ri->r", nrm, x2 - x1),
        )
        ng = self.model.ngeom
        key = (t * ng + g[:, 0]) * ng + g[:, 1]
        # Two contacts of one geom pair in a frame get distinct ids.
        order = np.argsort(key, kind="stable")
        dup = np.zeros(n, np.int64)
        if n:
            ks = key[order]
            first = np.r_[True, ks[1:] != ks[:-1]]
            grp = np.cumsum(first) - 1
            start = np.flatnonzero(first)
            dup[order] = np.arange(n) - start[grp]
        return _point_rows(key * 8 + np.minimum(dup, 7), spec, fr)

    def penetration(self, qpos: Array) -> float:
        """Deepest body-body penetration over the trajectory, m (0 without any)."""
        c = self.detect(np.asarray(qpos, dtype=np.float64))
        return float(max(0.0, -np.min(c["dist"], initial=0.0)))
