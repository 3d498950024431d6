"""Family 1 — ground contact and foot skating.

Per contact body and frame this measures the height of the body's **lowest geometry**
above the floor (MuJoCo geometry, not joint centres) and the horizontal slide speed of
its contact point, and calls the body *in contact* when that height is within a
threshold of the floor. Contact is decided by height only: a speed criterion would
label a sliding foot "not in contact" and hide the very skating this measures.

Lowest geometry
    Computed analytically and vectorised over frames from ``geom_xpos``/``geom_xmat`` and
    ``geom_size``: sphere, capsule, cylinder, box and ellipsoid bottoms in closed form,
    meshes from their convex-hull vertices (the lowest point of a mesh is a hull vertex).
    Planes, height fields and SDFs are not body geometry and are ignored. A body's
    collision geoms (contype or conaffinity non-zero) are used when it has any, else all
    of its geoms; a contact body with no geometry falls back to its ``contact:`` site, then
    to any of its sites, then to its frame origin.

Contact point and slide
    The contact point at frame ``t`` is the body-fixed (material) point that is lowest at
    ``t``. Its slide velocity is the central difference of *that same material point*
    carried by the body's rigid motion to frames ``t-k`` and ``t+k``, projected on the
    floor; ``k = round(fps/30)``, at least 1, clamped at the ends: a fixed ~1/30 s step,
    so the speed does not depend on the frame rate and capture jitter at 120 fps is not
    amplified. Tracking the material point rather than "the lowest point" matters: a
    foot rolling heel to toe moves its lowest point forward by a foot length without
    slipping, and a flat capsule's lowest point flips between its ends from one frame to
    the next; neither is skating. The ``contact:`` sites placed by mjcf choose which
    bodies are contact bodies; they are not used as the slide point.

Metrics
    ``foot_skating_mm`` — mean horizontal slide per in-contact (body, frame), mm/frame
    (slide speed / fps); ``foot_skating_scale`` the same as a fraction of scale;
    ``foot_skating_ratio`` — share of all frames in which some *planted* body slides
    faster than the skate speed, default 0.2·scale/s (18 cm/s for the 0.91 m CMU leg).
    Planted: in contact and its contact point moving vertically no faster than the skate
    speed. A foot that rises out of, or drops into, the contact band faster than that is
    lifting off or touching down, and its horizontal motion on the way is a step, not a
    slide on the floor: on the clean CMU 01_01 frames 0-480 the frames that skate without
    this test are lift-offs and landings (median vertical speed of the contact point
    0.19-0.32 m/s, against 0.01-0.02 m/s in the other contact frames), and it halves the
    frames that skate (10.8 % to 6.0 %). Sliding along the floor keeps the point at one
    height, so this hides no skating; contact itself stays by height alone.
    Why 0.2: a planted or rolling contact's material point does not slide at all, but
    captured stance feet drift and jitter; on the clean CMU 01_01 capture the in-contact
    slide speed has median 0.04·scale/s, 75th percentile 0.08 and 90th percentile
    0.2·scale/s (the top decile being toe push-off and landing of its forward jumps), so
    0.1·scale/s would flag ordinary capture drift. GMD's 0.5 m/s (0.55·scale/s for a human)
    is measured on joint centres, which move fast at heel-off even without any slip.

Default contact bodies (:func:`resolve_contact_bodies`)
    1. the bodies carrying ``contact:<body>`` sites (models built by ``mjcf.build``);
    2. otherwise (robot MJCFs such as Unitree G1 or Go1) bodies whose names contain a
       foot hint (:data:`act_phys.skeleton.FOOT_HINTS`: foot, toe, ankle, ...), keeping in
       each chain only the most distal match (``ankle_roll_link`` rather than its parent
       ``ankle_pitch_link``);
    3. failing that, the leaf bodies whose lowest geometry at ``qpos0`` lies within 10 % of
       the model's height of the lowest leaf.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from act_phys.checks.base import CONTACT_SITE_PREFIX, CheckContext, CheckOptions, FamilyResult
from act_phys.errors import InputError
from act_phys.skeleton import FOOT_HINTS

__all__ = [
    "DIFFERENCE_TIME",
    "LowestGeometry",
    "body_geoms",
    "contact_point_velocity",
    "difference_step",
    "geom_lowest",
    "geom_lowest_z",
    "lowest_geometry",
    "lowest_heights",
    "physical_bodies",
    "resolve_contact_bodies",
    "run",
    "slide_velocity",
]

_G = mujoco.mjtGeom
_SPHERE = int(_G.mjGEOM_SPHERE)
_CAPSULE = int(_G.mjGEOM_CAPSULE)
_CYLINDER = int(_G.mjGEOM_CYLINDER)
_BOX = int(_G.mjGEOM_BOX)
_ELLIPSOID = int(_G.mjGEOM_ELLIPSOID)
_MESH = int(_G.mjGEOM_MESH)
_SUPPORTED = (_SPHERE, _CAPSULE, _CYLINDER, _BOX, _ELLIPSOID, _MESH)
_SUPPORTED_MASK = np.zeros(64, dtype=bool)
_SUPPORTED_MASK[list(_SUPPORTED)] = True


# ---------------------------------------------------------------------- geometry


def _hull_vertices(model: mujoco.MjModel, mesh_id: int) -> NDArray[np.float64]:
    """Convex-hull vertices of a mesh in its geom's frame (MuJoCo stores mesh vertices
    already re-centred into the geom frame)."""
    adr, num = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
    v = np.asarray(model.mesh_vert[adr : adr + num], dtype=np.float64)
    if num <= 8:
        return v
    try:
        from scipy.spatial import ConvexHull, QhullError

        try:
            return v[ConvexHull(v).vertices]
        except QhullError:  # flat or degenerate mesh: every vertex is a candidate
            return v
    except ImportError:  # pragma: no cover - scipy is a dependency
        return v


def geom_lowest(
    model: mujoco.MjModel,
    geom_ids: NDArray[np.int64],
    geom_xpos: NDArray[np.float64],
    geom_xmat: NDArray[np.float64],
    *,
    aligned: bool = False,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Lowest point of each geom in each frame.

    Parameters
    ----------
    model : the model the geoms belong to
    geom_ids : (G,) int, geoms of a supported type (sphere, capsule, cylinder, box,
        ellipsoid, mesh)
    geom_xpos : (T, ngeom, 3) geom centres, world, m (``aligned``: (T, G, 3), one per
        entry of ``geom_ids``)
    geom_xmat : (T, ngeom, 9) geom rotations, row-major (``aligned``: (T, G, 9))

    Returns
    -------
    z : (T, G) world z of the lowest point, m
    point : (T, G, 3) the lowest point, world, m (for a face or edge lying flat, its
        centre)
    """
    geom_ids = np.asarray(geom_ids, dtype=np.int64)
    T = geom_xpos.shape[0]
    G = geom_ids.shape[0]
    z = np.empty((T, G))
    point = np.empty((T, G, 3))
    types = model.geom_type[geom_ids]
    size = model.geom_size[geom_ids]
    ez = np.array([0.0, 0.0, 1.0])
    for gtype in (int(x) for x in np.unique(types)):
        sel = np.flatnonzero(types == gtype)
        ids = geom_ids[sel]
        cols = sel if aligned else ids
        c = geom_xpos[:, cols]  # (T, n, 3)
        R = geom_xmat[:, cols].reshape(T, len(ids), 3, 3)  # world <- local
        s = size[sel]  # (n, 3)
        r2 = R[:, :, 2, :]  # world-z component of each local axis (T, n, 3)
        if gtype == _SPHERE:
            zz = c[..., 2] - s[:, 0]
            pp = c - s[:, 0, None] * ez
        elif gtype in (_CAPSULE, _CYLINDER):
            a = R[..., 2]  # axis (T, n, 3)
            az = a[..., 2]
            end = c - (np.sign(az) * s[:, 1])[..., None] * a
            if gtype == _CAPSULE:
                zz = c[..., 2] - s[:, 1] * np.abs(az) - s[:, 0]
                pp = end - s[:, 0, None] * ez
            else:
                # The lowest rim point: the floor-ward direction perpendicular to the axis.
                down = -(ez - az[..., None] * a)
                n = np.linalg.norm(down, axis=-1)
                safe = np.where(n > 1e-12, n, 1.0)
                pp = end + (s[:, 0] * np.where(n > 1e-12, 1.0 / safe, 0.0))[..., None] * down
                zz = c[..., 2] - s[:, 1] * np.abs(az) - s[:, 0] * n
        elif gtype == _BOX:
            zz = c[..., 2] - np.einsum("tni,ni->tn", np.abs(r2), s)
            pp = c - np.einsum("tnji,tni->tnj", R, np.sign(r2) * s)
        elif gtype == _ELLIPSOID:
            w = r2 * s**2  # M e_z expressed in the local frame, M = R diag(s^2) R^T
            den = np.sqrt(np.einsum("tni,tni->tn", r2 * s, r2 * s))
            den = np.maximum(den, 1e-15)
            zz = c[..., 2] - den
            pp = c - np.einsum("tnji,tni->tnj", R, w) / den[..., None]
        elif gtype == _MESH:
            zz = np.empty((T, len(ids)))
            pp = np.empty((T, len(ids), 3))
            for k, g in enumerate(ids):
                v = _hull_vertices(model, int(model.geom_dataid[g]))  # (V, 3)
                hz = r2[:, k] @ v.T  # (T, V)
                arg = np.argmin(hz, axis=1)
                zz[:, k] = c[:, k, 2] + hz[np.arange(T), arg]
                pp[:, k] = c[:, k] + np.einsum("tij,tj->ti", R[:, k], v[arg])
        else:  # pragma: no cover - filtered by body_geoms
            raise InputError(f"geom type {gtype} has no lowest point")
        z[:, sel] = zz
        point[:, sel] = pp
    return z, point


def _geom_local_rotations(model: mujoco.MjModel, geom_ids: NDArray[np.int64]) -> NDArray:
    """(G, 3, 3) rotation of each geom in its body's frame."""
    L = np.empty((len(geom_ids), 9))
    for i, g in enumerate(geom_ids):
        mujoco.mju_quat2Mat(L[i], model.geom_quat[g])
    return L.reshape(-1, 3, 3)


def geom_lowest_z(
    model: mujoco.MjModel,
    geom_ids: NDArray[np.int64],
    xpos: NDArray[np.float64],
    xmat: NDArray[np.float64],
) -> NDArray[np.float64]:
    """(T, G) world z of each geom's lowest point, from the *body* frames.

    The same closed forms as :func:`geom_lowest`, but only the height: it needs just the
    world-z row of each geom's rotation, ``e_z^T R_body R_geom``, a few dot products per
    geom and frame, so every body of a model is scored without composing geom frames.

    Parameters
    ----------
    xpos : (T, nbody, 3) body positions, world, m
    xmat : (T, nbody, 9) body rotations, row-major
    """
    geom_ids = np.asarray(geom_ids, dtype=np.int64)
    T, G = xpos.shape[0], len(geom_ids)
    out = np.empty((T, G))
    if G == 0:
        return out
    body = model.geom_bodyid[geom_ids]
    zrow = xmat[:, body, 6:9]  # world-z row of the body rotation (T, G, 3)
    p = model.geom_pos[geom_ids]
    L = _geom_local_rotations(model, geom_ids)

    def dot(v: NDArray) -> NDArray:  # zrow . v for v (G, 3)
        return zrow[..., 0] * v[:, 0] + zrow[..., 1] * v[:, 1] + zrow[..., 2] * v[:, 2]

    cz = xpos[:, body, 2] + dot(p)
    r2 = np.stack([dot(L[:, :, k]) for k in range(3)], axis=-1)  # (T, G, 3)
    types = model.geom_type[geom_ids]
    size = model.geom_size[geom_ids]
    for gtype in (int(x) for x in np.unique(types)):
        sel = np.flatnonzero(types == gtype)
        s, c, r = size[sel], cz[:, sel], r2[:, sel]
        if gtype == _SPHERE:
            out[:, sel] = c - s[:, 0]
        elif gtype == _CAPSULE:
            out[:, sel] = c - s[:, 1] * np.abs(r[..., 2]) - s[:, 0]
        elif gtype == _CYLINDER:
            n = np.sqrt(np.maximum(1.0 - r[..., 2] ** 2, 0.0))
            out[:, sel] = c - s[:, 1] * np.abs(r[..., 2]) - s[:, 0] * n
        elif gtype == _BOX:
            out[:, sel] = c - (np.abs(r) * s).sum(axis=-1)
        elif gtype == _ELLIPSOID:
            out[:, sel] = c - np.sqrt(((r * s) ** 2).sum(axis=-1))
        elif gtype == _MESH:
            for k, i in enumerate(sel):
                v = _hull_vertices(model, int(model.geom_dataid[geom_ids[i]]))
                out[:, i] = c[:, k] + (r[:, k] @ v.T).min(axis=1)
        else:  # pragma: no cover - filtered by body_geoms
            raise InputError(f"geom type {gtype} has no lowest point")
    return out


def body_geoms(model: mujoco.MjModel, body: int) -> NDArray[np.int64]:
    """The geoms that stand for ``body``'s physical extent: its collision geoms of a
    supported type, or all its supported geoms when none collide."""
    adr, num = int(model.body_geomadr[body]), int(model.body_geomnum[body])
    if num <= 0 or adr < 0:
        return np.zeros(0, np.int64)
    ids = np.arange(adr, adr + num)
    ids = ids[_SUPPORTED_MASK[model.geom_type[ids]]]
    colliding = ids[(model.geom_contype[ids] != 0) | (model.geom_conaffinity[ids] != 0)]
    return colliding if colliding.size else ids


def physical_bodies(model: mujoco.MjModel) -> NDArray[np.int64]:
    """Bodies that move (not welded to the world) and carry supported geometry."""
    ids = [
        b for b in range(1, model.nbody) if model.body_weldid[b] != 0 and body_geoms(model, b).size
    ]
    return np.asarray(ids, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class LowestGeometry:
    """The lowest point of each of a set of bodies in each frame.

    Attributes
    ----------
    bodies : (B,) int body ids
    height : (T, B) world z of the body's lowest point, m (not relative to the floor)
    point : (T, B, 3) that point, world, m
    geom : (T, B) int, the geom it lies on (-1: a site or the body origin stands in)
    """

    bodies: NDArray[np.int64]
    height: NDArray[np.float64]
    point: NDArray[np.float64]
    geom: NDArray[np.int64]


def _fallback_site(model: mujoco.MjModel, body: int) -> int:
    sites = [s for s in range(model.nsite) if model.site_bodyid[s] == body]
    for s in sites:
        if (model.site(s).name or "").startswith(CONTACT_SITE_PREFIX):
            return s
    return sites[0] if sites else -1


def _all_heights(ctx: CheckContext) -> tuple[NDArray, NDArray, NDArray]:
    """Every moving body with geometry: (bodies (B,), height (T, B), geom (T, B))."""
    m = ctx.model
    bodies = physical_bodies(m)
    T, B = ctx.num_frames, len(bodies)
    per_body = [body_geoms(m, int(b)) for b in bodies]
    all_geoms = np.unique(np.concatenate([*per_body, np.zeros(0, np.int64)]))
    gz = geom_lowest_z(m, all_geoms, ctx.xpos, ctx.xmat)
    col = {int(g): i for i, g in enumerate(all_geoms)}
    maxg = max([len(g) for g in per_body] + [1])
    # (B, maxg) columns into gz, padded with an extra +inf column.
    idx = np.full((B, maxg), all_geoms.size, dtype=np.int64)
    for i, g in enumerate(per_body):
        idx[i, : len(g)] = [col[int(x)] for x in g]
    if maxg == 1:
        height = gz[:, idx[:, 0]]
        flat = np.broadcast_to(idx[:, 0], (T, B))
    else:
        gz_pad = np.concatenate((gz, np.full((T, 1), np.inf)), axis=1)
        zb = gz_pad[:, idx]  # (T, B, maxg)
        arg = np.argmin(zb, axis=2)
        height = np.take_along_axis(zb, arg[..., None], axis=2)[..., 0]
        flat = idx[np.arange(B)[None, :], arg]
    geom = all_geoms[flat]
    for a in (height, geom):
        a.setflags(write=False)
    return bodies, height, geom


def _columns(ctx: CheckContext, bodies: NDArray[np.int64]) -> tuple[NDArray, NDArray, NDArray]:
    allb, height, geom = ctx.memo("lowest_z:all", lambda: _all_heights(ctx))
    column = {int(b): i for i, b in enumerate(allb)}
    cols = np.asarray([column.get(int(b), -1) for b in bodies], dtype=np.int64)
    return cols, height, geom


def _fallback_points(ctx: CheckContext, body: int) -> NDArray[np.float64]:
    s = _fallback_site(ctx.model, body)
    return ctx.site_xpos[:, s] if s >= 0 else ctx.xpos[:, body]


def lowest_heights(
    ctx: CheckContext, bodies: Sequence[int] | NDArray[np.int64]
) -> NDArray[np.float64]:
    """(T, B) world z of each body's lowest geometry (no points: cheaper than
    :func:`lowest_geometry`); a body without geometry by its site or origin."""
    b = np.asarray(bodies, dtype=np.int64).reshape(-1)
    cols, height, _ = _columns(ctx, b)
    out = np.empty((ctx.num_frames, len(b)))
    have = cols >= 0
    out[:, have] = height[:, cols[have]]
    for i in np.flatnonzero(~have):
        out[:, i] = _fallback_points(ctx, int(b[i]))[:, 2]
    return out


def _lowest_geometry(ctx: CheckContext, bodies: NDArray[np.int64]) -> LowestGeometry:
    m = ctx.model
    T, B = ctx.num_frames, len(bodies)
    # Heights of every moving body are computed once per context (shared with the
    # ground and preset checks); the points only for the bodies asked for.
    cols, all_h, all_g = _columns(ctx, bodies)
    have = cols >= 0
    height = np.empty((T, B))
    point = np.empty((T, B, 3))
    geom = np.full((T, B), -1, dtype=np.int64)
    height[:, have] = all_h[:, cols[have]]
    geom[:, have] = all_g[:, cols[have]]
    if have.any():
        used = np.unique(np.concatenate([body_geoms(m, int(b)) for b in bodies[have]]))
        gx, gm = ctx._compose(m.geom_bodyid[used], m.geom_pos[used], m.geom_quat[used])
        assert gm is not None
        _, gp = geom_lowest(m, used, gx, gm, aligned=True)
        where = np.searchsorted(used, geom[:, have])
        point[:, have] = gp[np.arange(T)[:, None], where]
    for i in np.flatnonzero(~have):
        point[:, i] = _fallback_points(ctx, int(bodies[i]))
        height[:, i] = point[:, i, 2]
    for a in (height, point, geom):
        a.setflags(write=False)
    return LowestGeometry(np.asarray(bodies, dtype=np.int64), height, point, geom)


def lowest_geometry(ctx: CheckContext, bodies: Sequence[int] | NDArray[np.int64]) -> LowestGeometry:
    """Lowest point of each body in ``bodies`` per frame (memoised on ``ctx``).

    A body without supported geometry stands in by its ``contact:`` site, any site, or
    its origin (``geom`` is -1 there)."""
    b = tuple(int(x) for x in bodies)
    return ctx.memo(f"lowest_geometry:{b}", lambda: _lowest_geometry(ctx, np.asarray(b, np.int64)))


# ---------------------------------------------------------------------- slide


#: Time step of the finite differences of the contact and ground checks, s.
DIFFERENCE_TIME = 1.0 / 30.0


def difference_step(fps: float) -> int:
    """Frames ``k`` spanned by one finite-difference step: ``round(fps / 30)``, at least 1.

    Differencing over a fixed time (about 1/30 s) rather than one frame keeps speeds and
    accelerations independent of the sampling rate: at 120 fps a 0.5 mm capture jitter
    would otherwise read as 6 cm/s of slide and 7 m/s² of acceleration.
    """
    return max(1, round(fps * DIFFERENCE_TIME))


def slide_velocity(ctx: CheckContext, low: LowestGeometry) -> NDArray[np.float64]:
    """(T, B, 2) horizontal velocity (m/s) of each body's contact point
    (:func:`contact_point_velocity` without its vertical part)."""
    return contact_point_velocity(ctx, low)[..., :2]


def contact_point_velocity(ctx: CheckContext, low: LowestGeometry) -> NDArray[np.float64]:
    """(T, B, 3) velocity (m/s, world) of each body's contact point.

    The contact point at ``t`` is the material point lowest at ``t``; it is carried by
    the body's rigid motion to ``t-k`` and ``t+k`` (:func:`difference_step`, clamped at
    the ends) and differenced centrally.
    """
    T, B = low.height.shape
    if T < 2 or B == 0:
        return np.zeros((T, B, 3))
    b = low.bodies
    x = ctx.xpos[:, b]  # (T, B, 3)
    X = ctx.xmat[:, b].reshape(T, B, 3, 3)
    r = np.einsum("tbji,tbj->tbi", X, low.point - x)  # body-frame coordinates
    k = difference_step(ctx.fps)
    t = np.arange(T)
    lo = np.maximum(t - k, 0)
    hi = np.minimum(t + k, T - 1)
    p_hi = x[hi] + np.einsum("tbij,tbj->tbi", X[hi], r)
    p_lo = x[lo] + np.einsum("tbij,tbj->tbi", X[lo], r)
    dt = ((hi - lo) / ctx.fps)[:, None, None]
    return (p_hi - p_lo) / dt


# ---------------------------------------------------------------------- bodies


def _descendants(model: mujoco.MjModel, body: int) -> set[int]:
    out: set[int] = set()
    for b in range(body + 1, model.nbody):
        p = int(model.body_parentid[b])
        if p == body or p in out:
            out.add(b)
    return out


def resolve_contact_bodies(
    model: mujoco.MjModel, names: Sequence[str] | None = None
) -> tuple[NDArray[np.int64], str]:
    """Contact body ids and how they were chosen (see the module docstring).

    Parameters
    ----------
    names : explicit body names; an unknown name raises :class:`InputError` listing the
        valid ones.

    Returns
    -------
    ids : (B,) int body ids, ascending
    source : "given", "contact sites", "name hints", "lowest leaves" or "none"
    """
    all_names = [model.body(b).name for b in range(model.nbody)]
    if names is not None:
        if isinstance(names, str):
            names = [names]
        ids = []
        for n in names:
            b = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, str(n))
            if b <= 0:
                valid = [x for x in all_names[1:] if x]
                raise InputError(f"unknown contact body {n!r}; bodies in this model: {valid}")
            ids.append(b)
        return np.asarray(sorted(set(ids)), dtype=np.int64), "given"
    site_bodies = sorted(
        {
            int(model.site_bodyid[s])
            for s in range(model.nsite)
            if (model.site(s).name or "").startswith(CONTACT_SITE_PREFIX)
        }
        - {0}
    )
    if site_bodies:
        return np.asarray(site_bodies, dtype=np.int64), "contact sites"
    hinted = {
        b
        for b in range(1, model.nbody)
        if model.body_weldid[b] != 0 and any(h in (all_names[b] or "").lower() for h in FOOT_HINTS)
    }
    distal = sorted(b for b in hinted if not (_descendants(model, b) & hinted))
    if distal:
        return np.asarray(distal, dtype=np.int64), "name hints"
    children = np.bincount(model.body_parentid[1:], minlength=model.nbody)
    leaves = [b for b in range(1, model.nbody) if children[b] == 0 and model.body_weldid[b] != 0]
    if not leaves:
        return np.zeros(0, np.int64), "none"
    ctx = CheckContext(model, model.qpos0[None].copy(), 30.0, scale=1.0)
    low = lowest_geometry(ctx, leaves)
    z = low.height[0]
    allz = ctx.xpos[0, 1:, 2]
    height = max(float(allz.max() - min(float(allz.min()), float(z.min()))), 1e-6)
    pick = [b for b, zb in zip(leaves, z, strict=True) if zb <= float(z.min()) + 0.1 * height]
    return np.asarray(sorted(pick), dtype=np.int64), "lowest leaves"


# ---------------------------------------------------------------------- family


def _pct(mask: NDArray[np.bool_] | np.bool_) -> float:
    return float(100.0 * np.mean(mask)) if mask.size else 0.0


def run(
    ctx: CheckContext,
    *,
    bodies: Sequence[int] | NDArray[np.int64],
    options: CheckOptions | None = None,
    source: str = "given",
) -> FamilyResult:
    """Ground contact and foot skating of ``bodies`` (see the module docstring).

    Series
    ------
    height : (T, B) lowest-geometry height above the floor, m
    in_contact : (T, B) bool, height <= contact height
    slide_speed : (T, B) horizontal speed of the contact point, m/s
    slide_velocity : (T, B, 2) its horizontal velocity (world x, y), m/s
    vertical_speed : (T, B) its vertical velocity, m/s (positive up)
    planted : (T, B) bool, in contact and moving vertically no faster than the skate speed
    skating : (T, B) bool, planted and sliding faster than the skate speed
    skating_any : (T,) bool
    """
    opt = options or CheckOptions()
    bodies = np.asarray(bodies, dtype=np.int64).reshape(-1)
    m = ctx.model
    T, B = ctx.num_frames, len(bodies)
    h_contact = opt.absolute("contact_height", ctx.scale)
    v_skate = opt.absolute("skate_speed", ctx.scale)
    names = [m.body(int(b)).name for b in bodies]
    low = lowest_geometry(ctx, bodies)
    height = low.height - ctx.floor_height
    in_contact = height <= h_contact
    v3 = contact_point_velocity(ctx, low)
    velocity = v3[..., :2]
    speed = np.linalg.norm(velocity, axis=-1)
    planted = in_contact & (np.abs(v3[..., 2]) <= v_skate)
    skating = planted & (speed > v_skate)
    skating_any = skating.any(axis=1) if B else np.zeros(T, bool)
    slide_mm = speed / ctx.fps * 1000.0
    n_contact = int(in_contact.sum())
    skate_mm: float | None
    skate_speed: float | None
    skate_max: float | None
    if n_contact:
        skate_mm = float(slide_mm[in_contact].mean())
        skate_speed = float(speed[in_contact].mean())
        skate_max = float(slide_mm[in_contact].max())
    else:
        skate_mm = skate_speed = skate_max = None
    per_body = {
        n: {
            "contact_frames": int(in_contact[:, i].sum()),
            "contact_frames_pct": _pct(in_contact[:, i]),
            "skating_frames": int(skating[:, i].sum()),
            "slide_mm_per_contact_frame": (
                float(slide_mm[in_contact[:, i], i].mean()) if in_contact[:, i].any() else None
            ),
            "min_height_mm": float(height[:, i].min() * 1000.0),
        }
        for i, n in enumerate(names)
    }
    summary = {
        "contact_frames_pct": _pct(in_contact.any(axis=1)) if B else 0.0,
        "foot_skating_mm": skate_mm,
        "foot_skating_scale": None if skate_mm is None else skate_mm / 1000.0 / ctx.scale,
        "foot_skating_speed_mps": skate_speed,
        "foot_skating_max_mm": skate_max,
        "foot_skating_ratio": float(np.mean(skating_any)) if B else None,
    }
    return FamilyResult(
        name="contact",
        series={
            "height": height,
            "in_contact": in_contact,
            "slide_speed": speed,
            "slide_velocity": velocity,
            "vertical_speed": v3[..., 2],
            "planted": planted,
            "skating": skating,
            "skating_any": skating_any,
        },
        summary=summary,
        thresholds={
            "contact_height_m": h_contact,
            "contact_height_rel": h_contact / ctx.scale,
            "skate_speed_mps": v_skate,
            "skate_speed_rel_per_s": v_skate / ctx.scale,
        },
        details={
            "bodies": names,
            "body_ids": [int(b) for b in bodies],
            "source": source,
            "per_body": per_body,
            "contact_point": "material point lowest at frame t, carried by the body's motion"
            f" to t-{difference_step(ctx.fps)} and t+{difference_step(ctx.fps)}"
            " (central difference)",
            "columns": {
                k: names
                for k in (
                    "height",
                    "in_contact",
                    "slide_speed",
                    "slide_velocity",
                    "vertical_speed",
                    "planted",
                    "skating",
                )
            },
        },
    )
