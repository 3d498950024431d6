"""Dynamics: the external wrench a motion needs, and how much of it contact can supply.

Method
------
1. Generalised velocities and accelerations come from finite differences of qpos
   (:attr:`CheckContext.qvel`, :attr:`CheckContext.qacc`, by ``mj_differentiatePos``).
2. Inverse dynamics with every constraint (contacts, joint limits, equalities), joint
   springs and dampers, gravity compensation, the root's armature and the fluid medium
   switched off, on a copy of the model:
   ``mj_inverse`` gives the generalised force ``M(q) qacc + c(q, qvel)`` the motion
   needs. Its six components at the free root joint are the net external wrench on the
   character: internal joint torques cancel in the floating-base rows, so only the
   outside world (the ground) can supply them. MuJoCo's free-joint convention: the
   linear part is a world-frame force at the joint anchor, the angular part a torque
   about the anchor in the root body's *local* frame. We rotate it to the world and
   move it to the centre of mass ``c`` of the root's subtree:
   ``F``, ``tau_c = R tau_local + (x_anchor - c) x F``.
3. Ground reaction forces: one contact point per in-contact body, by default the lowest
   point of its collision geometry (the point family 1 labels contact by; it follows a
   rolling foot from heel to toe), or its ``contact:<body>`` site. Each
   point's force lies in a linearised friction cone, a pyramid of ``cone_edges`` unit
   edge vectors ``e_k = (mu cos t_k, mu sin t_k, 1) / sqrt(1 + mu^2)`` with
   ``t_k = 2 pi k / cone_edges``, around the floor normal +z. The force ``e_k`` at ``p``
   contributes the wrench ``(e_k, (p - c) x e_k)``; this is exactly the root rows of the
   contact Jacobian transpose ``J(p)^T e_k`` (tests check it against ``mj_jac``),
   expressed about ``c`` in the world frame.
4. Non-negative least squares (``scipy.optimize.nnls``) over the edge multipliers. The
   force rows are weighted :data:`FORCE_PRIORITY` times the torque rows divided by a
   length (the larger of the character's scale and the frame's longest lever arm, so
   both are in newtons): this approximates a lexicographic
   fit, first explain as much of the net *force* as the friction cones allow, then as
   much of the torque as remains possible. The decomposition is then well defined: the
   residual force is the distance from the needed force to the friction cone (a property
   of linear momentum alone), the residual torque what the contact points cannot supply
   about the centre of mass given that force (balance: a centre of pressure outside the
   support). Frames without contact skip the solve: the whole wrench is residual.
5. The residual ("hand of god") force and torque, per frame, and as ratios to the
   body weight ``m g`` and to ``m g L``.

The residual force is the Euclidean distance to the cone: a box needing horizontal
acceleration ``a > mu g`` on a point contact has residual ``m (a - mu g) / sqrt(1 +
mu^2)`` along an edge direction (the closest admissible force also raises the normal
force), not ``m (a - mu g)``. The pyramid is inscribed in the circular cone: along an
edge it admits friction up to ``mu``, midway between edges only up to
``mu cos(pi / cone_edges)`` (0.924 mu for 8 edges).

Centre of mass and support. In frames with at least one in-contact body, the ground
projection of the centre of mass against the support region: the convex hull of the
floor projection of every part of the in-contact bodies' geometry that lies within the
contact height of the floor (:func:`support_footprint`) — for a foot capsule lying flat,
its whole sole from heel to toe and as wide as the capsule; for a capsule standing on
one end, the disk where that end dips into the contact band. The distance outside it
(0 inside), mm. One point per body (its lowest point) would reduce a flat foot to a
single end and two feet side by side to a thin quadrilateral: on CMU 01_01 at quiet
stance (frames 0-200) that reading puts the centre of mass 18.5 mm (median) outside,
the footprint 0 mm. This is the static-balance criterion; it says nothing about
dynamic balance (that is the residual torque), so walking, turning and landing frames
are legitimately outside.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import nnls

from act_phys.checks.base import CONTACT_SITE_PREFIX, CheckContext, FamilyResult
from act_phys.checks.contact import body_geoms, lowest_geometry
from act_phys.errors import InputError

__all__ = [
    "FORCE_PRIORITY",
    "NAME",
    "body_contact_points",
    "cone_edges_world",
    "distance_outside_hull",
    "run",
    "solve_grf",
    "support_distance",
    "support_footprint",
]

NAME = "dynamics"
#: Weight of the force rows against the (scale-normalised) torque rows in the NNLS fit.
FORCE_PRIORITY = 1e3
#: Standard gravity, used to normalise when the model has gravity switched off.
G0 = 9.80665

_DISABLE = (
    mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    | mujoco.mjtDisableBit.mjDSBL_SPRING
    | mujoco.mjtDisableBit.mjDSBL_DAMPER
)


# ---------------------------------------------------------------------------- geometry


def cone_edges_world(mu: float, n: int) -> NDArray[np.float64]:
    """(n, 3) unit edge vectors of the friction pyramid around +z (see module doc)."""
    t = 2.0 * np.pi * np.arange(n) / n
    e = np.stack([mu * np.cos(t), mu * np.sin(t), np.ones(n)], axis=1)
    return e / np.sqrt(1.0 + mu * mu)


def body_contact_points(
    ctx: CheckContext, bodies: Sequence[int], source: str = "lowest"
) -> NDArray[np.float64]:
    """(T, B, 3) one ground-contact point per body per frame, world, m.

    ``source="lowest"``: the lowest point of the body's collision geometry, exactly the
    point family 1 labels contact by (:func:`act_phys.checks.contact.lowest_geometry`,
    shared through the context). As a foot rolls from heel to toe this point follows it,
    approximating the centre of pressure. ``source="site"``: the body's
    ``contact:<body name>`` site.
    """
    m = ctx.model
    if source == "lowest":
        return np.array(lowest_geometry(ctx, bodies).point)
    if source != "site":
        raise InputError(f"contact point source must be 'lowest' or 'site', got {source!r}")
    out = np.empty((ctx.num_frames, len(bodies), 3))
    for i, b in enumerate(bodies):
        name = CONTACT_SITE_PREFIX + m.body(b).name
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)
        if sid < 0:
            raise InputError(f"body {m.body(b).name!r} has no site {name!r}")
        out[:, i] = ctx.site_xpos[:, sid]
    return out


def distance_outside_hull(points: ArrayLike, c: ArrayLike) -> float:
    """Distance of the 2-D point ``c`` outside the convex hull of ``points`` (n, 2).

    0 inside or on the hull; for one point the distance to it, for collinear points the
    distance to their segment.
    """
    P = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    c = np.asarray(c, dtype=np.float64)
    if P.shape[0] == 0:
        raise InputError("the support polygon needs at least one point")
    hull = _hull(P)
    if hull.shape[0] == 1:
        return float(np.linalg.norm(c - hull[0]))
    a = hull
    b = np.roll(hull, -1, axis=0)
    if hull.shape[0] >= 3:
        ab = b - a
        cross = ab[:, 0] * (c[1] - a[:, 1]) - ab[:, 1] * (c[0] - a[:, 0])
        if np.all(cross >= -1e-12):  # counter-clockwise hull: inside is left of every edge
            return 0.0
    ab = b - a
    t = np.clip(
        np.einsum("ij,ij->i", c - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-300), 0, 1
    )
    closest = a + t[:, None] * ab
    return float(np.min(np.linalg.norm(c - closest, axis=1)))


def _hull(P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Counter-clockwise convex hull (Andrew's monotone chain) of a few 2-D points."""
    P = np.unique(P, axis=0)
    if P.shape[0] <= 2:
        return P

    def half(pts: NDArray[np.float64]) -> list[NDArray[np.float64]]:
        h: list[NDArray[np.float64]] = []
        for p in pts:
            while len(h) >= 2:
                o, a = h[-2], h[-1]
                if (a[0] - o[0]) * (p[1] - o[1]) - (a[1] - o[1]) * (p[0] - o[0]) > 1e-15:
                    break
                h.pop()
            h.append(p)
        return h

    lower = half(P)
    upper = half(P[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _patterns(on: NDArray[np.bool_]) -> list[tuple[NDArray[np.int64], NDArray[np.int64]]]:
    """Frames grouped by which bodies are in contact: [(frames, bodies)], none empty."""
    rows = np.flatnonzero(on.any(axis=1))
    if rows.size == 0:
        return []
    keys, inv = np.unique(on[rows], axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    return [(rows[inv == i], np.flatnonzero(k)) for i, k in enumerate(keys)]


def solve_grf(
    F: NDArray[np.float64],
    tau: NDArray[np.float64],
    r: NDArray[np.float64],
    on: NDArray[np.bool_],
    edges: NDArray[np.float64],
    scale: float,
) -> NDArray[np.float64]:
    """(T, B, 3) ground reaction forces that best explain the needed wrench, N.

    Per frame, non-negative multipliers of the friction-pyramid ``edges`` (E, 3) at the
    in-contact points minimise ``|F - sum f|^2 + |(tau - sum r x f) / (W l)|^2`` with
    ``W =`` :data:`FORCE_PRIORITY` and ``l`` the larger of ``scale`` and the frame's
    longest in-contact lever arm (see the module doc).

    Parameters
    ----------
    F, tau : (T, 3) needed force (N) and torque about the centre of mass (N·m), world.
    r : (T, B, 3) contact points relative to the centre of mass, m.
    on : (T, B) bool, which points touch the ground.
    """
    T, B = on.shape
    E = edges.shape[0]
    grf = np.zeros((T, B, 3))
    arm = np.where(on, np.linalg.norm(r, axis=2), 0.0)
    w = 1.0 / (np.maximum(scale, arm.max(axis=1, initial=0.0)) * FORCE_PRIORITY)  # (T,)
    # Frames that share a contact set share the force rows; build their systems at once
    # and leave only the small NNLS solves in the loop.
    for frames, sel in _patterns(on):
        n = sel.size
        Tg = frames.size
        mom = np.cross(r[frames][:, sel, None, :], edges[None, None])  # (Tg, n, E, 3)
        A = np.empty((Tg, 6, n * E))
        A[:, :3] = np.tile(edges.T, n)[None]
        A[:, 3:] = mom.reshape(Tg, n * E, 3).transpose(0, 2, 1) * w[frames, None, None]
        b = np.concatenate([F[frames], tau[frames] * w[frames, None]], axis=1)
        lam = np.empty((Tg, n * E))
        for i in range(Tg):
            lam[i] = nnls(A[i], b[i])[0]
        grf[frames[:, None], sel[None, :]] = lam.reshape(Tg, n, E) @ edges
    return grf


def support_distance(
    points: NDArray[np.float64],
    on: NDArray[np.bool_],
    c: NDArray[np.float64],
    radius: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """(T,) distance of ``c`` (T, 2) outside the convex hull of the in-contact ``points``
    (T, N, 2) — of disks of ``radius`` (T, N) around them when given — in the units of
    the input; NaN in frames with no point in contact.

    Vectorised over frames by the hull's support function ``h(u) = max_i u·p_i + r_i``
    (a disk's support function is exact, so disks need no rim points): the
    distance of ``c`` outside a convex set is ``max(0, max_u u·c - h(u))`` over unit
    directions ``u``. The maximum is found on 32 directions, then refined three times by
    16 directions across the two steps around the best (for ``c`` outside, ``u·c - h(u)``
    has a single maximum, so the best sample is within one step of it); frames that the
    coarse search already proves inside skip the refinement. The last step is 4.7e-4
    rad, so the result is exact to 2.4e-4 times the distance to the farthest point
    (0.04 mm for a 15 cm foot), and exactly 0 inside.
    """
    P = np.asarray(points, dtype=np.float64)
    on = np.asarray(on, dtype=bool)
    c = np.asarray(c, dtype=np.float64)
    T = on.shape[0]
    out = np.full(T, np.nan)
    rows = np.flatnonzero(on.any(axis=1))
    if rows.size == 0:
        return out
    # Only the active points, packed to the front: (R, n) with n the most in any frame.
    mask = on[rows]
    n = int(mask.sum(axis=1).max())
    order = np.argsort(~mask, axis=1, kind="stable")[:, :n]
    mask = np.take_along_axis(mask, order, axis=1)
    Pr = np.take_along_axis(P[rows], order[..., None], axis=1) - c[rows, None, :]
    if radius is None:
        rr = np.zeros(mask.shape)
    else:
        rr = np.take_along_axis(np.asarray(radius, dtype=np.float64)[rows], order, axis=1)
    # masked entries can never be the maximum
    rr = np.where(mask, rr, -np.inf)
    reach = np.where(mask, np.linalg.norm(Pr, axis=-1) + rr, 0.0).max(axis=1)
    step = 2.0 * np.pi / _DIRECTIONS
    theta = np.broadcast_to(step * np.arange(_DIRECTIONS), (rows.size, _DIRECTIONS))
    best_t, best_f = _support_gap(Pr, rr, theta)
    # f(u) >= d - |u - u*| reach, so a coarse maximum below -step/2 reach is inside
    todo = np.flatnonzero(best_f > -0.5 * step * reach)
    for _ in range(_REFINEMENTS):
        if todo.size == 0:
            break
        grid = best_t[todo, None] + np.linspace(-step, step, _REFINE)[None, :]
        t2, f2 = _support_gap(Pr[todo], rr[todo], grid)
        better = f2 > best_f[todo]
        best_t[todo] = np.where(better, t2, best_t[todo])
        best_f[todo] = np.maximum(f2, best_f[todo])
        step = 2.0 * step / (_REFINE - 1)
    out[rows] = np.maximum(best_f, 0.0)
    return out


#: Directions of the coarse support-function search, refinements and their samples.
_DIRECTIONS = 32
_REFINEMENTS = 3
_REFINE = 16


def _support_gap(
    rel: NDArray[np.float64], rad: NDArray[np.float64], theta: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Best of the directions ``theta`` (T, K) of ``u·c - h(u) = -max_i (u·(p_i - c) +
    r_i)`` over the disks ``rel`` (T, N, 2) = ``p_i - c`` of radii ``rad`` (T, N)
    (``-inf`` for the entries to ignore); returns its angle and value per frame."""
    ux, uy = np.cos(theta), np.sin(theta)  # (T, K)
    proj = rel[..., 0, None] * ux[:, None, :] + rel[..., 1, None] * uy[:, None, :]  # (T,N,K)
    proj += rad[..., None]
    f = -proj.max(axis=1)  # (T, K)
    k = np.argmax(f, axis=1)
    idx = np.arange(theta.shape[0])
    return theta[idx, k], f[idx, k]


def support_footprint(
    ctx: CheckContext,
    bodies: Sequence[int],
    on: NDArray[np.bool_],
    height: float,
    points: NDArray[np.float64] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """The support region of each frame as disks on the floor (points are disks of
    radius 0); the region is their convex hull.

    Per in-contact body, the floor projection of the part of its geometry (its
    collision geoms, :func:`act_phys.checks.contact.body_geoms`) within ``height`` of
    the floor: a sphere or capsule contributes, at its end centres (and, for a capsule
    longer than its radius, the middle of its axis), the disk in which its ball of
    radius ``r`` dips into the band (radius ``sqrt(2 r d - d²)`` for a dip ``d < r``,
    else ``r``); a box or mesh its corners / hull vertices inside the band. The body's
    contact point (``points``, default its lowest point) is always included, so a body
    in contact has support even without geometry.

    Parameters
    ----------
    bodies : (B,) contact body ids
    on : (T, B) bool, which bodies are in contact
    height : thickness of the contact band above the floor, m
    points : (T, B, 3) contact points, world, m (default: the lowest points)

    Returns
    -------
    xy : (T, N, 2) disk centres on the floor, world, m
    radius : (T, N) disk radii, m
    mask : (T, N) bool, which of them support the body in that frame
    """
    m = ctx.model
    T = ctx.num_frames
    top = ctx.floor_height + float(height)
    on = np.asarray(on, dtype=bool)
    if points is None:
        points = lowest_geometry(ctx, bodies).point
    B = on.shape[1]
    xy: list[NDArray] = [np.asarray(points)[..., :2]]
    rad: list[NDArray] = [np.zeros((T, B))]
    masks: list[NDArray] = [on]
    geoms = [(i, int(g)) for i, b in enumerate(bodies) for g in body_geoms(m, int(b))]
    if geoms:
        gid = np.asarray([g for _, g in geoms], dtype=np.int64)
        gx, gm = ctx._compose(m.geom_bodyid[gid], m.geom_pos[gid], m.geom_quat[gid])
        assert gm is not None
        R = gm.reshape(T, len(gid), 3, 3)
        for k, (i, g) in enumerate(geoms):
            typ = int(m.geom_type[g])
            size = m.geom_size[g]
            c, Rg = gx[:, k], R[:, k]
            if typ in (_SPHERE, _CAPSULE):
                r = float(size[0])
                half = float(size[1]) if typ == _CAPSULE else 0.0
                # the dip disk's radius is concave along the axis: the ends and, when the
                # capsule is long enough for it to matter, the middle
                samples = (0.0,) if half <= 0 else (-1.0, 1.0) if half <= r else (-1.0, 0.0, 1.0)
                for s in samples:
                    centre = c + s * half * Rg[:, :, 2]
                    dip = np.clip(top - (centre[:, 2] - r), 0.0, r)
                    xy.append(centre[:, None, :2])
                    rad.append(np.sqrt(np.maximum(2.0 * r * dip - dip * dip, 0.0))[:, None])
                    masks.append((on[:, i] & (dip > 0))[:, None])
            elif typ in (_BOX, _MESH):
                if typ == _BOX:
                    local = _CORNERS * size
                else:
                    from act_phys.checks.contact import _hull_vertices

                    local = _hull_vertices(m, int(m.geom_dataid[g]))
                world = c[:, None, :] + np.einsum("tij,vj->tvi", Rg, local)
                xy.append(world[..., :2])
                rad.append(np.zeros(world.shape[:2]))
                masks.append(on[:, i, None] & (world[..., 2] <= top))
    return np.concatenate(xy, axis=1), np.concatenate(rad, axis=1), np.concatenate(masks, axis=1)


_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
_SPHERE = int(mujoco.mjtGeom.mjGEOM_SPHERE)
_CAPSULE = int(mujoco.mjtGeom.mjGEOM_CAPSULE)
_BOX = int(mujoco.mjtGeom.mjGEOM_BOX)
_MESH = int(mujoco.mjtGeom.mjGEOM_MESH)


# ---------------------------------------------------------------------------- the check


def _free_root(model: mujoco.MjModel) -> int | None:
    """Id of the first free joint on a child of the world, or None."""
    for j in range(model.njnt):
        if (
            model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
            and model.body_parentid[model.jnt_bodyid[j]] == 0
        ):
            return j
    return None


def run(
    ctx: CheckContext,
    *,
    contact_bodies: Sequence[int] = (),
    in_contact: ArrayLike | None = None,
    contact_points: ArrayLike | None = None,
    point_source: str = "lowest",
    mu: float = 0.8,
    cone_edges: int = 8,
    contact_height: float | None = None,
    support: str = "footprint",
) -> FamilyResult:
    """Residual external wrench of a motion after ground reaction forces, per frame.

    Parameters
    ----------
    ctx : CheckContext
    contact_bodies : sequence of B int
        MuJoCo body ids that may touch the ground (e.g. the feet).
    in_contact : (T, B) bool, optional
        Which of them touch the ground in each frame (family 1's contact labels). When
        omitted, a body is in contact when its contact point is within
        ``contact_height`` of the floor.
    contact_points : (T, B, 3) float, optional
        The contact point of each body per frame, world, m; by default
        :func:`body_contact_points` with ``point_source``.
    point_source : ``"lowest"`` (lowest collision-geometry point, as family 1) or
        ``"site"`` (the ``contact:<body>`` sites).
    mu : float
        Friction coefficient (> 0).
    cone_edges : int
        Edges of the friction pyramid (>= 3).
    contact_height : float, optional
        Height of the contact band above the floor, m (default 3 % of ``ctx.scale``):
        labels contact without ``in_contact``, and bounds the support footprint.
    support : ``"footprint"`` (the geometry within the contact band,
        :func:`support_footprint`) or ``"points"`` (only the contact points): the support
        region the centre of mass is measured against.

    Returns
    -------
    FamilyResult
        series: ``needed_force`` (T, 3) N and ``needed_torque`` (T, 3) N·m (world,
        about the centre of mass), ``grf`` (T, B, 3) N, ``residual_force`` (T, 3) N,
        ``residual_torque`` (T, 3) N·m, ``residual_force_ratio`` (T,) of m·g,
        ``residual_torque_ratio`` (T,) of m·g·scale, ``com`` (T, 3) m,
        ``com_outside_support_mm`` (T,) (NaN without support), ``support`` (T,) bool.
        summary: ``residual_force_ratio_mean/_p95/_max``,
        ``residual_torque_ratio_mean/_p95/_max``, ``residual_force_mean_n``,
        ``mass_kg``, ``support_frames``, ``com_outside_support_mm_mean/_max``,
        ``com_outside_support_frames_pct`` (share of support frames outside by > 1 mm).
        All ``None`` when the model has no free root joint (a fixed base needs no
        external wrench explanation).
    """
    m = ctx.model
    T = ctx.num_frames
    bodies = [int(b) for b in contact_bodies]
    for b in bodies:
        if not 0 < b < m.nbody:
            raise InputError(f"contact body id {b} is not a body of this model (1..{m.nbody - 1})")
    B = len(bodies)
    if not mu > 0 or not np.isfinite(mu):
        raise InputError(f"friction coefficient mu must be positive, got {mu}")
    if int(cone_edges) != cone_edges or cone_edges < 3:
        raise InputError(f"cone_edges must be an integer >= 3, got {cone_edges}")
    cone_edges = int(cone_edges)
    L = float(ctx.scale)
    gvec = np.asarray(m.opt.gravity, dtype=np.float64)
    g = float(np.linalg.norm(gvec)) or G0
    thresholds: dict[str, float] = {
        "mu": float(mu),
        "cone_edges": float(cone_edges),
        "torque_scale_m": L,
        "gravity_m_s2": g,
        "force_priority": FORCE_PRIORITY,
        "com_outside_support_tol_mm": 1.0,
    }

    jroot = _free_root(m)
    if jroot is None:
        keys = [
            "residual_force_ratio_mean",
            "residual_force_ratio_p95",
            "residual_force_ratio_max",
            "residual_torque_ratio_mean",
            "residual_torque_ratio_p95",
            "residual_torque_ratio_max",
            "residual_force_mean_n",
            "mass_kg",
            "support_frames",
            "com_outside_support_mm_mean",
            "com_outside_support_mm_max",
            "com_outside_support_frames_pct",
        ]
        return FamilyResult(
            NAME,
            summary=dict.fromkeys(keys),
            thresholds=thresholds,
            details={"skipped": "the model has no free root joint"},
        )

    # Contact points and labels -------------------------------------------------------
    if contact_points is None:
        pts = body_contact_points(ctx, bodies, point_source)
    else:
        pts = np.asarray(contact_points, dtype=np.float64)
        if pts.shape != (T, B, 3):
            raise InputError(f"contact_points must have shape ({T}, {B}, 3), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise InputError("contact_points must be finite")
    if support not in ("footprint", "points"):
        raise InputError(f"support must be 'footprint' or 'points', got {support!r}")
    h = 0.03 * L if contact_height is None else float(contact_height)
    thresholds["contact_height_m"] = h
    if in_contact is None:
        on = pts[:, :, 2] - ctx.floor_height <= h
    else:
        on = np.asarray(in_contact)
        if on.shape != (T, B):
            raise InputError(f"in_contact must have shape ({T}, {B}), got {on.shape}")
        on = on.astype(bool)

    # Inverse dynamics with constraints off ---------------------------------------------
    dof = int(m.jnt_dofadr[jroot])
    broot = int(m.jnt_bodyid[jroot])
    mi = copy.deepcopy(m)
    mi.opt.disableflags |= int(_DISABLE)
    # a medium would push on the body too; the check asks what the ground must supply
    mi.opt.density = 0.0
    mi.opt.viscosity = 0.0
    mi.opt.wind[:] = 0.0
    # armature on the free joint is simulation padding, not mass the ground must push,
    # and gravity compensation is a fictitious external force
    mi.dof_armature[dof : dof + 6] = 0.0
    mi.body_gravcomp[:] = 0.0
    d = mujoco.MjData(mi)
    qpos, qvel, qacc = ctx.qpos, ctx.qvel, ctx.qacc
    mass = float(m.body_subtreemass[broot])
    frc = np.empty((T, 6))
    anchor = np.empty((T, 3))
    rmat = np.empty((T, 9))
    com = np.empty((T, 3))
    for t in range(T):
        d.qpos[:] = qpos[t]
        d.qvel[:] = qvel[t]
        d.qacc[:] = qacc[t]
        mujoco.mj_inverse(mi, d)
        frc[t] = d.qfrc_inverse[dof : dof + 6]
        anchor[t] = d.xanchor[jroot]
        rmat[t] = d.xmat[broot]
        com[t] = d.subtree_com[broot]

    F = frc[:, :3]
    tau = np.einsum("tij,tj->ti", rmat.reshape(T, 3, 3), frc[:, 3:]) + np.cross(anchor - com, F)

    # Ground reaction forces by NNLS on the frames with contact ----------------------
    edges = cone_edges_world(mu, cone_edges)  # (E, 3)
    r = pts - com[:, None, :]  # (T, B, 3) lever arms about the centre of mass
    grf = solve_grf(F, tau, r, on, edges, L)
    res_f = F - grf.sum(axis=1)
    res_t = tau - np.cross(r, grf).sum(axis=1)
    weight = mass * g
    fr = np.linalg.norm(res_f, axis=1) / weight
    tr = np.linalg.norm(res_t, axis=1) / (weight * L)

    # Centre of mass against the support polygon ----------------------------------------
    support_any = on.any(axis=1)
    if support == "footprint":
        fxy, frad, fmask = support_footprint(ctx, bodies, on, h, pts)
    else:
        fxy, frad, fmask = pts[:, :, :2], None, on
    outside = 1000.0 * support_distance(fxy, fmask, com[:, :2], frad)
    ns = int(support_any.sum())
    out_s = outside[support_any]

    summary: dict[str, float | int | None] = {
        "residual_force_ratio_mean": float(fr.mean()),
        "residual_force_ratio_p95": float(np.percentile(fr, 95)),
        "residual_force_ratio_max": float(fr.max()),
        "residual_torque_ratio_mean": float(tr.mean()),
        "residual_torque_ratio_p95": float(np.percentile(tr, 95)),
        "residual_torque_ratio_max": float(tr.max()),
        "residual_force_mean_n": float(np.linalg.norm(res_f, axis=1).mean()),
        "mass_kg": mass,
        "support_frames": ns,
        "com_outside_support_mm_mean": float(out_s.mean()) if ns else None,
        "com_outside_support_mm_max": float(out_s.max()) if ns else None,
        "com_outside_support_frames_pct": float(100.0 * np.mean(out_s > 1.0)) if ns else None,
    }
    series = {
        "needed_force": F,
        "needed_torque": tau,
        "grf": grf,
        "residual_force": res_f,
        "residual_torque": res_t,
        "residual_force_ratio": fr,
        "residual_torque_ratio": tr,
        "com": com,
        "com_outside_support_mm": outside,
        "support": support_any,
    }
    details = {
        "root_joint": m.joint(jroot).name,
        "contact_bodies": [m.body(b).name for b in bodies],
        "contact_frames": {m.body(b).name: int(on[:, i].sum()) for i, b in enumerate(bodies)},
        "torque_about": "centre of mass of the root subtree, world frame",
        "support_region": support,
    }
    return FamilyResult(
        NAME, series=series, summary=summary, thresholds=thresholds, details=details
    )
