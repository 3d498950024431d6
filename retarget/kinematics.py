"""Kinematics of body-fixed points on any MuJoCo model, over whole trajectories.

Everything downstream (IK, trajectory refinement, robot retargeting) needs the same
three things per frame: where a set of body-fixed points is in the world, how those
positions change under a small change of configuration, and how to apply and measure
such changes. This module defines them once.

Tangent-space convention (the one parametrisation used across ``retarget``)
-------------------------------------------------------------------------
A configuration is a MuJoCo ``qpos`` (nq,). A change of configuration is an increment
``delta`` (nv,) in MuJoCo's tangent space, applied exactly as
``mujoco.mj_integratePos(model, qpos, delta, 1.0)`` does:

- free joint: ``delta[0:3]`` is added to the root position (world frame, m);
  ``delta[3:6]`` is a rotation vector ω (rad) in the body's *local* frame, applied on
  top of the current orientation: ``q ← normalize(q) ⊗ exp(ω)``;
- ball joint: ``q ← normalize(q) ⊗ exp(ω)``, ω (rad) in the joint's local frame;
- hinge (rad) and slide (m) joints: ``qpos[i] += delta[j]``.

So a rotation is always parametrised relative to a reference orientation, which keeps
the parametrisation well-conditioned near the input (no gimbal lock, no quaternion
norm constraint). :meth:`Kinematics.difference` is the inverse map,
``mj_differentiatePos`` with ``dt = 1``: ``integrate(a, difference(a, b)) == b`` (up
to the quaternion sign; rotations take the short way, angle ≤ π).

The Jacobian :meth:`Kinematics.jacobians` returns is ``∂ p_world / ∂ delta`` at
``delta = 0``; for this convention it coincides with MuJoCo's ``mj_jac`` (whose qvel
uses the same tangent space).

Points
------
:class:`PointSet` holds body-fixed points: a body id and a position in that body's
frame per point. Sites, body origins and the two end points of capsule geoms are the
common cases and have constructors; sets concatenate with ``+``.
"""

from __future__ import annotations

import abc
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.errors import InputError, MappingError
from act_phys.rotations import axis_angle_to_quat, quat_conj, quat_mul, quat_to_axis_angle

__all__ = ["JointLayout", "Kinematics", "MujocoKinematics", "PointSet"]

Array = NDArray[np.float64]


# --------------------------------------------------------------------------- points


def _name_to_id(model: mujoco.MjModel, obj: mujoco.mjtObj, kind: str, name: str | int) -> int:
    n = {"body": model.nbody, "site": model.nsite, "geom": model.ngeom}[kind]
    if isinstance(name, (int, np.integer)):
        if not 0 <= int(name) < n:
            raise MappingError(f"{kind} id {int(name)} is out of range [0, {n})")
        return int(name)
    i = mujoco.mj_name2id(model, obj, str(name))
    if i < 0:
        names = [mujoco.mj_id2name(model, obj, k) or f"<{kind} {k}>" for k in range(n)]
        raise MappingError(
            f"{kind.capitalize()} {name!r} does not exist in the model. "
            f"Available {kind} names: {names}"
        )
    return i


@dataclass(frozen=True, eq=False)  # arrays: identity equality, hashable
class PointSet:
    """Body-fixed points: point ``k`` sits at ``local[k]`` in the frame of body ``bodies[k]``.

    Parameters
    ----------
    bodies : (P,) int
        MuJoCo body ids (0 is the world body: a fixed point in the world).
    local : (P, 3) float
        Point positions in each body's frame (m).
    names : tuple of str, optional
        One label per point (for messages and reports); defaults to ``"p0", "p1", …``.
    """

    bodies: NDArray[np.int64]
    local: Array
    names: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        bodies = np.asarray(self.bodies)
        if bodies.ndim != 1:
            raise InputError(f"PointSet.bodies must be (P,), got shape {bodies.shape}")
        if bodies.size and not np.issubdtype(bodies.dtype, np.integer):
            if not np.all(np.equal(np.mod(bodies, 1), 0)):
                raise InputError("PointSet.bodies must be integer body ids")
        bodies = bodies.astype(np.int64)
        if np.any(bodies < 0):
            raise InputError(f"PointSet.bodies must be >= 0, got {bodies[bodies < 0].tolist()}")
        local = np.asarray(self.local, dtype=np.float64)
        if local.size == 0 and len(bodies) == 0:
            local = np.zeros((0, 3))
        if local.shape != (len(bodies), 3):
            raise InputError(f"PointSet.local must be ({len(bodies)}, 3), got {local.shape}")
        if not np.all(np.isfinite(local)):
            raise InputError("PointSet.local must be finite")
        names = tuple(self.names) if self.names else tuple(f"p{k}" for k in range(len(bodies)))
        if len(names) != len(bodies):
            raise InputError(f"PointSet.names has {len(names)} entries for {len(bodies)} points")
        bodies.setflags(write=False)
        local = local.copy()
        local.setflags(write=False)
        object.__setattr__(self, "bodies", bodies)
        object.__setattr__(self, "local", local)
        object.__setattr__(self, "names", tuple(str(n) for n in names))

    def __len__(self) -> int:
        return len(self.bodies)

    def __add__(self, other: PointSet) -> PointSet:
        if not isinstance(other, PointSet):
            return NotImplemented
        return PointSet.concatenate([self, other])

    def select(self, indices: Sequence[int] | NDArray[np.integer]) -> PointSet:
        """The points ``indices`` (in that order) as a new set."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if len(idx) and (idx.min() < -len(self) or idx.max() >= len(self)):
            raise InputError(f"point indices must be in [0, {len(self)}), got {idx.tolist()}")
        return PointSet(self.bodies[idx], self.local[idx], tuple(self.names[i] for i in idx))

    @staticmethod
    def concatenate(sets: Iterable[PointSet]) -> PointSet:
        """One set holding the points of ``sets`` in order."""
        sets = list(sets)
        if not sets:
            return PointSet(np.zeros(0, np.int64), np.zeros((0, 3)))
        return PointSet(
            np.concatenate([s.bodies for s in sets]),
            np.concatenate([s.local for s in sets]),
            tuple(n for s in sets for n in s.names),
        )

    def check(self, model: mujoco.MjModel) -> None:
        """Raise :class:`InputError` unless every body id exists in ``model``."""
        if len(self) and int(self.bodies.max()) >= model.nbody:
            bad = [self.names[k] for k in np.flatnonzero(self.bodies >= model.nbody)]
            raise InputError(f"points {bad} name body ids >= model.nbody = {model.nbody}")

    @classmethod
    def from_sites(cls, model: mujoco.MjModel, names: Sequence[str | int]) -> PointSet:
        """The sites ``names`` (names or ids), at their positions in their bodies."""
        ids = [_name_to_id(model, mujoco.mjtObj.mjOBJ_SITE, "site", n) for n in names]
        labels = tuple(
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, i) or f"site{i}" for i in ids
        )
        return cls(
            model.site_bodyid[ids].astype(np.int64),
            np.asarray(model.site_pos[ids], dtype=np.float64).reshape(-1, 3),
            labels,
        )

    @classmethod
    def from_bodies(cls, model: mujoco.MjModel, names: Sequence[str | int]) -> PointSet:
        """The origins of the bodies ``names`` (names or ids)."""
        ids = [_name_to_id(model, mujoco.mjtObj.mjOBJ_BODY, "body", n) for n in names]
        labels = tuple(
            mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) or f"body{i}" for i in ids
        )
        return cls(np.asarray(ids, np.int64), np.zeros((len(ids), 3)), labels)

    @classmethod
    def from_body_points(
        cls,
        model: mujoco.MjModel,
        bodies: Sequence[str | int],
        local: ArrayLike,
        names: Sequence[str] = (),
    ) -> PointSet:
        """Arbitrary points ``local (P, 3)`` (m) in the frames of ``bodies`` (names or ids)."""
        ids = [_name_to_id(model, mujoco.mjtObj.mjOBJ_BODY, "body", n) for n in bodies]
        return cls(np.asarray(ids, np.int64), np.asarray(local, np.float64), tuple(names))

    @classmethod
    def from_body_frames(
        cls, model: mujoco.MjModel, bodies: Sequence[str | int], length: float = 0.1
    ) -> PointSet:
        """Three points per body, origin and ``length`` (m) along its x and y axes.

        Position targets on these points pin the body's orientation as well (the error
        of the axis points is ``length`` × the rotation error, rad), so orientation
        terms need no second kind of residual. Returns ``3 B`` points named
        ``<body>:o``, ``<body>:x``, ``<body>:y``.
        """
        if not np.isfinite(length) or length <= 0:
            raise InputError(f"length must be a positive distance in m, got {length}")
        ids = [_name_to_id(model, mujoco.mjtObj.mjOBJ_BODY, "body", n) for n in bodies]
        local = np.tile([[0.0, 0.0, 0.0], [length, 0.0, 0.0], [0.0, length, 0.0]], (len(ids), 1))
        labels = []
        for i in ids:
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, i) or f"body{i}"
            labels += [f"{name}:o", f"{name}:x", f"{name}:y"]
        return cls(np.repeat(np.asarray(ids, np.int64), 3), local.reshape(-1, 3), tuple(labels))

    @classmethod
    def from_geoms_capsule_ends(cls, model: mujoco.MjModel, geoms: Sequence[str | int]) -> PointSet:
        """The two end points (segment ends, not the caps' tips) of each capsule geom.

        Returns ``2 G`` points: ``(geom0 end -z, geom0 end +z, geom1 …)`` along the
        capsule's local z axis, in its body's frame.
        """
        ids = [_name_to_id(model, mujoco.mjtObj.mjOBJ_GEOM, "geom", g) for g in geoms]
        bodies, local, labels = [], [], []
        for g in ids:
            if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_CAPSULE:
                name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
                raise InputError(
                    f"geom {name!r} is a {mujoco.mjtGeom(model.geom_type[g]).name}, "
                    "expected a capsule"
                )
            axis = np.empty(9)
            mujoco.mju_quat2Mat(axis, model.geom_quat[g])
            half = model.geom_size[g, 1] * axis.reshape(3, 3)[:, 2]
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
            for sign, tag in ((-1.0, "a"), (1.0, "b")):
                bodies.append(int(model.geom_bodyid[g]))
                local.append(model.geom_pos[g] + sign * half)
                labels.append(f"{name}:{tag}")
        return cls(np.asarray(bodies, np.int64), np.asarray(local).reshape(-1, 3), tuple(labels))


# --------------------------------------------------------------------------- joints


@dataclass(frozen=True, eq=False)
class JointLayout:
    """Where each joint type lives in ``qpos`` and in the tangent vector, as index arrays.

    Attributes
    ----------
    scalar_q, scalar_v : (S,) int
        qpos and tangent indices of hinge and slide joints.
    trans_q, trans_v : (F, 3) int
        qpos and tangent indices of the free joints' translations.
    quat_q : (K, 4) int
        qpos indices of every quaternion (free joints first, then ball joints).
    rotvec_v : (K, 3) int
        Tangent indices of the matching rotation vectors.
    """

    scalar_q: NDArray[np.int64]
    scalar_v: NDArray[np.int64]
    trans_q: NDArray[np.int64]
    trans_v: NDArray[np.int64]
    quat_q: NDArray[np.int64]
    rotvec_v: NDArray[np.int64]

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> JointLayout:
        jt = mujoco.mjtJoint
        scalar_q, scalar_v, trans_q, trans_v, fq, fv, bq, bv = ([] for _ in range(8))
        for j in range(model.njnt):
            qa, va, t = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j]), model.jnt_type[j]
            if t == jt.mjJNT_FREE:
                trans_q.append(range(qa, qa + 3))
                trans_v.append(range(va, va + 3))
                fq.append(range(qa + 3, qa + 7))
                fv.append(range(va + 3, va + 6))
            elif t == jt.mjJNT_BALL:
                bq.append(range(qa, qa + 4))
                bv.append(range(va, va + 3))
            else:
                scalar_q.append(qa)
                scalar_v.append(va)

        def idx(rows: list, width: int) -> NDArray[np.int64]:
            return np.asarray([list(r) for r in rows], np.int64).reshape(-1, width)

        return cls(
            np.asarray(scalar_q, np.int64),
            np.asarray(scalar_v, np.int64),
            idx(trans_q, 3),
            idx(trans_v, 3),
            idx(fq + bq, 4),
            idx(fv + bv, 3),
        )


def _frames(x: ArrayLike, width: int, what: str) -> tuple[Array, bool]:
    """Coerce ``x`` to ``(T, width)`` float64; return it and whether it was one frame."""
    a = np.asarray(x, dtype=np.float64)
    single = a.ndim == 1
    if single:
        a = a[None]
    if a.ndim != 2 or a.shape[1] != width:
        raise InputError(f"{what} must be (T, {width}) or ({width},), got {np.shape(x)}")
    if not np.all(np.isfinite(a)):
        bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1))
        raise InputError(f"{what} is not finite in frames {bad[:10].tolist()}")
    return a, single


# --------------------------------------------------------------------------- interface


class Kinematics(abc.ABC):
    """Positions and tangent-space Jacobians of a :class:`PointSet` on a MuJoCo model.

    Every method accepts one frame ``(nq,)`` or a trajectory ``(T, nq)`` and returns
    arrays with or without the leading ``T`` to match. Quaternions in ``qpos`` need not
    be normalised (they are normalised before use, as MuJoCo does).

    Parameters
    ----------
    model : mujoco.MjModel
        The model; it is not modified.
    points : PointSet
        The points to track.

    Attributes
    ----------
    model, points, nq, nv, n_points, layout (:class:`JointLayout`)
    """

    #: ``integrate``/``difference`` call MuJoCo per frame below this many frames (a
    #: Python call costs less than numpy's setup) and run vectorised numpy from it on.
    VECTORISE_FROM = 16

    def __init__(self, model: mujoco.MjModel, points: PointSet) -> None:
        if not isinstance(model, mujoco.MjModel):
            raise InputError(f"model must be a mujoco.MjModel, got {type(model).__name__}")
        if not isinstance(points, PointSet):
            raise InputError(f"points must be a PointSet, got {type(points).__name__}")
        points.check(model)
        self.model = model
        self.points = points
        self.nq = int(model.nq)
        self.nv = int(model.nv)
        self.n_points = len(points)
        self.layout = JointLayout.from_model(model)

    # -- to implement
    @abc.abstractmethod
    def positions(self, qpos: ArrayLike) -> Array:
        """World positions of the points.

        Parameters
        ----------
        qpos : (T, nq) or (nq,) float

        Returns
        -------
        (T, P, 3) or (P, 3) float, world frame (m).
        """

    @abc.abstractmethod
    def jacobians(self, qpos: ArrayLike) -> tuple[Array, Array]:
        """World positions and their Jacobians with respect to the tangent increment.

        Parameters
        ----------
        qpos : (T, nq) or (nq,) float

        Returns
        -------
        positions : (T, P, 3) float, world frame (m).
        J : (T, P, 3, nv) float
            ``∂ positions / ∂ delta`` at ``delta = 0`` in the module's tangent convention
            (m per m for translations and slides, m per rad for rotations and hinges).
        """

    # -- shared, exact numpy versions of mj_integratePos / mj_differentiatePos
    def integrate(self, qpos: ArrayLike, delta: ArrayLike) -> Array:
        """Apply tangent increments: ``mj_integratePos(model, qpos[t], delta[t], 1.0)``.

        Parameters
        ----------
        qpos : (T, nq) or (nq,) float
        delta : (T, nv) or (nv,) float
            A single ``(nv,)`` increment with ``(T, nq)`` configurations is applied to
            every frame.

        Returns
        -------
        (T, nq) or (nq,) float, with unit quaternions.
        """
        q, single = _frames(qpos, self.nq, "qpos")
        d, dsingle = _frames(delta, self.nv, "delta")
        if d.shape[0] != q.shape[0]:
            if d.shape[0] != 1:
                raise InputError(f"qpos has {q.shape[0]} frames but delta has {d.shape[0]}")
            d = np.broadcast_to(d, (q.shape[0], self.nv))
        if q.shape[0] < self.VECTORISE_FROM:
            out = q.copy()
            for t in range(q.shape[0]):
                mujoco.mj_integratePos(self.model, out[t], d[t], 1.0)
            return out[0] if single and dsingle else out
        L = self.layout
        out = q.copy()
        out[:, L.scalar_q] += d[:, L.scalar_v]
        out[:, L.trans_q] += d[:, L.trans_v]
        if len(L.quat_q):
            quat = q[:, L.quat_q]
            quat = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
            out[:, L.quat_q] = quat_mul(quat, axis_angle_to_quat(d[:, L.rotvec_v]))
            # MuJoCo normalises after multiplying too; keep unit length to round-off.
            out[:, L.quat_q] /= np.linalg.norm(out[:, L.quat_q], axis=-1, keepdims=True)
        return out[0] if single and dsingle else out

    def difference(self, qpos_a: ArrayLike, qpos_b: ArrayLike) -> Array:
        """Tangent increment from ``qpos_a`` to ``qpos_b`` (``mj_differentiatePos``, dt = 1).

        ``integrate(qpos_a, difference(qpos_a, qpos_b))`` equals ``qpos_b`` up to the
        quaternions' sign; rotations take the short way (angle ≤ π).

        Parameters
        ----------
        qpos_a, qpos_b : (T, nq) or (nq,) float (broadcast over frames)

        Returns
        -------
        (T, nv) or (nv,) float
        """
        a, sa = _frames(qpos_a, self.nq, "qpos_a")
        b, sb = _frames(qpos_b, self.nq, "qpos_b")
        if a.shape[0] != b.shape[0]:
            if min(a.shape[0], b.shape[0]) != 1:
                raise InputError(f"qpos_a has {a.shape[0]} frames but qpos_b has {b.shape[0]}")
            a, b = np.broadcast_arrays(a, b)
        out = np.zeros((a.shape[0], self.nv))
        if a.shape[0] < self.VECTORISE_FROM:
            for t in range(a.shape[0]):
                mujoco.mj_differentiatePos(self.model, out[t], 1.0, a[t], b[t])
            return out[0] if sa and sb else out
        L = self.layout
        out[:, L.scalar_v] = b[:, L.scalar_q] - a[:, L.scalar_q]
        out[:, L.trans_v] = b[:, L.trans_q] - a[:, L.trans_q]
        if len(L.quat_q):
            qa = a[:, L.quat_q]
            qb = b[:, L.quat_q]
            qa = qa / np.linalg.norm(qa, axis=-1, keepdims=True)
            qb = qb / np.linalg.norm(qb, axis=-1, keepdims=True)
            out[:, L.rotvec_v] = quat_to_axis_angle(quat_mul(quat_conj(qa), qb))
        return out[0] if sa and sb else out

    def __repr__(self) -> str:
        return f"{type(self).__name__}(nq={self.nq}, nv={self.nv}, points={self.n_points})"


# --------------------------------------------------------------------------- MuJoCo


def kinematics_pass(
    model: mujoco.MjModel,
    d: mujoco.MjData,
    q: Array,
    xpos: Array,
    xmat: Array,
    cdof: Array | None = None,
    scom: Array | None = None,
) -> None:
    """MuJoCo's forward kinematics frame by frame on ``d``, into the caller's arrays.

    ``q`` (n, nq); ``xpos`` (n, nb, 3) and ``xmat`` (n, nb, 9) world body frames; with
    ``cdof`` (n, nv, 6) and ``scom`` (n, nb, 3) also ``mj_comPos``'s motion subspaces
    and subtree centres of mass. MjData attribute access builds a new numpy view each
    time (~1 µs): the views are taken once and whole arrays copied.
    """
    qv, xp, xm, cd, sc = d.qpos, d.xpos, d.xmat, d.cdof, d.subtree_com
    kin, compos = mujoco.mj_kinematics, mujoco.mj_comPos
    for i in range(len(q)):
        qv[:] = q[i]
        kin(model, d)
        xpos[i] = xp
        xmat[i] = xm
        if cdof is not None:
            compos(model, d)
            cdof[i] = cd
            scom[i] = sc  # type: ignore[index]


class MujocoKinematics(Kinematics):
    """:class:`Kinematics` evaluated by MuJoCo itself, frame by frame.

    ``mj_kinematics`` (+ ``mj_comPos`` for Jacobians) runs per frame; point positions
    and Jacobians are then assembled for all the frames of a chunk at once in numpy from ``xpos``,
    ``xmat``, ``cdof`` and ``subtree_com`` exactly as ``mj_jac`` does
    (``jacp = v_dof + ω_dof × (p − subtree_com[root])`` over the point body's ancestor
    dofs), which avoids one Python call per point and frame.

    Parameters
    ----------
    model : mujoco.MjModel
    points : PointSet
    threads : int
        Worker threads over frame chunks of at least :attr:`MIN_FRAMES_PER_THREAD`
        frames (each with its own ``MjData``; MuJoCo and numpy release the GIL). Default
        1: on the shared 2-core benchmark machine a second thread gained < 10 % (the
        work is bound by writing the dense Jacobian), see benchmarks/bench_kinematics.py.
    """

    #: Below this many frames the thread pool costs more than it saves (measured).
    MIN_FRAMES_PER_THREAD = 64

    def __init__(self, model: mujoco.MjModel, points: PointSet, *, threads: int = 1) -> None:
        super().__init__(model, points)
        self.threads = max(1, int(threads))
        self._data = [mujoco.MjData(model) for _ in range(self.threads)]
        self._pool = ThreadPoolExecutor(self.threads) if self.threads > 1 else None
        # Which dofs move each point's body: the dof chain of mj_jac.
        mask = np.zeros((model.nbody, self.nv), dtype=bool)
        for b in range(1, model.nbody):
            mask[b] = mask[model.body_parentid[b]]
            n, a = model.body_dofnum[b], model.body_dofadr[b]
            mask[b, a : a + n] = True
        self._mask = mask[points.bodies]  # (P, nv)
        self._root = model.body_rootid[points.bodies].astype(np.int64)  # (P,)
        self._bodies = points.bodies

    def close(self) -> None:
        """Shut the thread pool down (also done when the object is collected)."""
        if self._pool is not None:
            self._pool.shutdown(wait=False)
            self._pool = None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown
            pass

    # One chunk of frames on one MjData: MuJoCo's pass, then the numpy assembly of
    # positions (and Jacobians) for the chunk, written into the caller's arrays. Both
    # release the GIL, so chunks run in parallel.
    def _chunk(self, d: mujoco.MjData, q: Array, lo: int, hi: int, P_out: Array, J_out) -> None:
        n, nb = hi - lo, self.model.nbody
        com = J_out is not None
        xpos, xmat = np.empty((n, nb, 3)), np.empty((n, nb, 9))
        cdof = np.empty((n if com else 0, self.nv, 6))
        scom = np.empty((n if com else 0, nb, 3))
        kinematics_pass(self.model, d, q[lo:hi], xpos, xmat, cdof if com else None, scom)
        b = self._bodies
        R = xmat[:, b].reshape(n, len(b), 3, 3)
        p = xpos[:, b] + (R @ self.points.local[:, :, None])[..., 0]
        P_out[lo:hi] = p
        if J_out is None:
            return
        o = p - scom[:, self._root]  # (n, P, 3) lever arm from the tree's CoM
        # jacp = v − [o]× ω for all points and dofs as one batched matmul, then masked
        # to each point's dof chain. (Gathering only the chain's columns and scattering
        # measured slower: the cost is writing the dense (T, P, 3, nv) array.)
        S = np.zeros((*o.shape, 3))
        S[..., 0, 1], S[..., 0, 2] = -o[..., 2], o[..., 1]
        S[..., 1, 0], S[..., 1, 2] = o[..., 2], -o[..., 0]
        S[..., 2, 0], S[..., 2, 1] = -o[..., 1], o[..., 0]
        cdof_t = cdof.transpose(0, 2, 1)[:, None]  # (n, 1, 6, nv): [ω; v] at the CoM
        J = J_out[lo:hi]
        np.matmul(S, cdof_t[:, :, 0:3], out=J)
        np.subtract(cdof_t[:, :, 3:6], J, out=J)
        J *= self._mask[None, :, None, :]

    def _dispatch(self, q: Array, P_out: Array, J_out: Array | None) -> None:
        T = q.shape[0]
        n = min(self.threads, max(1, T // self.MIN_FRAMES_PER_THREAD))
        if n <= 1 or self._pool is None:
            self._chunk(self._data[0], q, 0, T, P_out, J_out)
            return
        edges = np.linspace(0, T, n + 1).astype(int)
        futures = [
            self._pool.submit(self._chunk, self._data[i], q, edges[i], edges[i + 1], P_out, J_out)
            for i in range(n)
        ]
        for f in futures:
            f.result()

    def positions(self, qpos: ArrayLike) -> Array:
        q, single = _frames(qpos, self.nq, "qpos")
        p = np.empty((q.shape[0], self.n_points, 3))
        self._dispatch(q, p, None)
        return p[0] if single else p

    def jacobians(self, qpos: ArrayLike) -> tuple[Array, Array]:
        q, single = _frames(qpos, self.nq, "qpos")
        T = q.shape[0]
        p = np.empty((T, self.n_points, 3))
        J = np.empty((T, self.n_points, 3, self.nv))
        self._dispatch(q, p, J)
        return (p[0], J[0]) if single else (p, J)
