"""JointMap: the exact correspondence between a skeleton's motion and a MuJoCo qpos.

Conventions (shared with :mod:`mjcf.build`, :mod:`mjcf.limits`, the checks and the
optimisers):

- Every skeleton joint ``j`` has a body named ``body_names[j]`` (the joint's name,
  sanitised only when MuJoCo cannot use it: ``"world"``, control characters).
- The root body carries a free joint: ``qpos[0:3] = root_pos``,
  ``qpos[3:7] = R_local[root]`` (wxyz). MuJoCo's free joint sets the body's world pose
  from qpos directly, so the body's spec pos/quat only choose ``qpos0``.
- A non-root body sits at ``pos = offsets[j]``, ``quat = rest_local_rotations[j]`` in its
  parent's frame, so ``qpos0`` is the rest pose.
- Optional slide joints come first on a body (``<body>_tx``, ``_ty``, ``_tz``): their
  axes are the *parent's* x, y, z expressed in the body frame, so
  ``slide qpos = t_local[j] − offsets[j]`` (the per-frame local translation of
  :attr:`act_phys.Motion.translations` minus the rest offset).
- ``ball``: ``qpos = conj(rest[j]) ⊗ R_local[j]`` (wxyz).
- ``hinge3``: three hinges ``<body>_<axis>`` about the body's local axes in the joint's
  Euler order; MuJoCo composes a body's joints in definition order (intrinsic), so the
  angles are ``quat_to_euler(conj(rest[j]) ⊗ R_local[j], order)``, unwrapped along time
  (a continuous hinge goes past ±π instead of jumping), as :mod:`mjcf.limits` does.

``to_qpos`` and ``to_motion`` are inverse to 1e-9 (up to quaternion sign), and
MuJoCo's ``xpos`` from ``to_qpos(motion)`` equals ``motion.positions()``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys._atomic import atomic_path
from act_phys.errors import FormatError, InputError, MappingError
from act_phys.motion import Motion
from act_phys.rotations import (
    EULER_ORDERS,
    euler_to_quat,
    quat_conj,
    quat_mul,
    quat_to_euler,
    quat_to_matrix,
)
from act_phys.skeleton import EndSite, Skeleton, SourceInfo

__all__ = [
    "DEFAULT_ORDER",
    "JOINT_MAP_FORMAT",
    "JointMap",
    "hinge_names",
    "sanitize_names",
    "skeleton_from_dict",
    "skeleton_to_dict",
    "slide_axes",
]

#: Euler order of a hinge triple when the skeleton carries none (as in mjcf.limits).
DEFAULT_ORDER = "ZXY"
JOINT_MAP_FORMAT = "act-phys-jointmap"
_VERSION = 1
_JOINT_TYPES = ("ball", "hinge3")

#: Names MuJoCo reserves for its own elements.
_RESERVED = frozenset({"world"})


# ---------------------------------------------------------------------- names


def _clean(name: str) -> str:
    # XML 1.0 cannot carry most control characters; MuJoCo accepts every other string.
    return "".join("_" if (ord(c) < 32 and c not in "\t") or ord(c) == 127 else c for c in name)


def _unique(name: str, used: set[str]) -> str:
    out = name
    k = 2
    while out in used or out in _RESERVED:
        out = f"{name}_{k}"
        k += 1
    used.add(out)
    return out


def sanitize_names(names: Sequence[str]) -> tuple[str, ...]:
    """Body names for skeleton joints: the joint's name unless MuJoCo cannot use it
    (a reserved name such as ``"world"``, control characters), then a close variant
    (``"world_2"``), unique."""
    used: set[str] = set()
    out = []
    # Names that need no change claim theirs first, so a rename never steals one.
    for n in names:
        c = _clean(n)
        if c == n and c not in _RESERVED:
            used.add(c)
    for n in names:
        c = _clean(n)
        if c == n and c not in _RESERVED:
            out.append(c)
        else:
            out.append(_unique(c, used))
    return tuple(out)


def hinge_names(body: str, order: str) -> tuple[str, str, str]:
    """MuJoCo names of a hinge triple, in definition (Euler) order: ``Hips_z`` ..."""
    return tuple(f"{body}_{a.lower()}" for a in order)  # type: ignore[return-value]


def slide_axes(rest_quat: ArrayLike) -> NDArray[np.float64]:
    """(3, 3) slide axes in the body frame, rows = the parent's x, y, z axes.

    A body's frame is its parent's rotated by ``rest_quat``; a parent-frame unit
    vector ``e_i`` is ``R_rest^T e_i`` in the body frame, i.e. row ``i`` of ``R_rest``.
    """
    return quat_to_matrix(np.asarray(rest_quat, dtype=np.float64)).copy()


# ---------------------------------------------------------------------- skeleton JSON


def skeleton_to_dict(sk: Skeleton) -> dict[str, Any]:
    """Plain-JSON description of a skeleton; floats keep every bit (``repr``)."""
    return {
        "names": list(sk.names),
        "parents": [int(p) for p in sk.parents],
        "offsets": sk.offsets.tolist(),
        "rest_rotations": None if sk.rest_rotations is None else sk.rest_rotations.tolist(),
        "end_sites": [
            {"name": s.name, "parent": int(s.parent), "offset": s.offset.tolist()}
            for s in sk.end_sites
        ],
        "rotation_orders": None if sk.rotation_orders is None else list(sk.rotation_orders),
        "source": sk.source.to_dict(),
    }


def skeleton_from_dict(d: dict[str, Any]) -> Skeleton:
    """Inverse of :func:`skeleton_to_dict`."""
    src = d.get("source") or {}
    return Skeleton(
        names=tuple(d["names"]),
        parents=np.asarray(d["parents"], dtype=np.int64),
        offsets=np.asarray(d["offsets"], dtype=np.float64),
        rest_rotations=None
        if d.get("rest_rotations") is None
        else np.asarray(d["rest_rotations"], dtype=np.float64),
        end_sites=tuple(
            EndSite(s["name"], int(s["parent"]), np.asarray(s["offset"], dtype=np.float64))
            for s in d.get("end_sites", ())
        ),
        rotation_orders=None if d.get("rotation_orders") is None else tuple(d["rotation_orders"]),
        source=SourceInfo(**src),
    )


# ---------------------------------------------------------------------- the map


@dataclass(frozen=True, eq=False)
class JointMap:
    """Skeleton joint ↔ MuJoCo body/joint/qpos correspondence of a built model.

    Parameters
    ----------
    skeleton : Skeleton
        The skeleton the model was built from (kept so ``to_motion`` can rebuild a
        :class:`Motion`).
    joint_type : "ball" or "hinge3"
    body_names : tuple of str, length J
        MuJoCo body of each skeleton joint.
    joint_names : tuple of tuple of str, length J
        MuJoCo joints on each body in definition order: the root's free joint;
        optional three slides; then one ball or three hinges.
    slides : tuple of bool, length J
        Whether the body has slide joints (never the root).
    orders : tuple of str, length J
        Euler order of each body's hinge triple (used by ``hinge3``).
    qpos_adr, dof_adr : tuple of int, length J
        First qpos / dof address of each body's joints in the model.
    nq, nv : int
        Sizes of the model's qpos and qvel.
    translation_tol : float or None
        m; ``to_qpos`` refuses a motion whose local translations on joints *without*
        slides differ from the rest offsets by more than this (``None``: never refuse,
        they are dropped).
    """

    skeleton: Skeleton
    joint_type: str
    body_names: tuple[str, ...]
    joint_names: tuple[tuple[str, ...], ...]
    slides: tuple[bool, ...]
    orders: tuple[str, ...]
    qpos_adr: tuple[int, ...]
    dof_adr: tuple[int, ...]
    nq: int
    nv: int
    translation_tol: float | None = None

    def __post_init__(self) -> None:
        sk = self.skeleton
        if not isinstance(sk, Skeleton):
            raise InputError(f"skeleton must be a Skeleton, got {type(sk).__name__}")
        J = sk.num_joints
        if self.joint_type not in _JOINT_TYPES:
            raise InputError(f"joint_type must be one of {_JOINT_TYPES}, got {self.joint_type!r}")
        fields = {
            "body_names": tuple(str(n) for n in self.body_names),
            "joint_names": tuple(tuple(str(x) for x in js) for js in self.joint_names),
            "slides": tuple(bool(s) for s in self.slides),
            "orders": tuple(str(o).upper() for o in self.orders),
            "qpos_adr": tuple(int(a) for a in self.qpos_adr),
            "dof_adr": tuple(int(a) for a in self.dof_adr),
        }
        for name, value in fields.items():
            if len(value) != J:
                raise InputError(f"JointMap.{name} must have {J} entries, got {len(value)}")
            object.__setattr__(self, name, value)
        if len(set(self.body_names)) != J:
            raise InputError("JointMap.body_names must be unique")
        if self.slides[0]:
            raise InputError("the root carries a free joint; it cannot also have slides")
        rot = 1 if self.joint_type == "ball" else 3
        for j in range(J):
            o = self.orders[j]
            if o not in EULER_ORDERS:
                raise InputError(f"joint {sk.names[j]!r}: unknown Euler order {o!r}")
            want = 1 if j == 0 else rot + 3 * self.slides[j]
            if len(self.joint_names[j]) != want:
                raise InputError(
                    f"joint {sk.names[j]!r}: expected {want} MuJoCo joints, "
                    f"got {self.joint_names[j]}"
                )
        nq = sum(self.nq_of(j) for j in range(J))
        nv = sum(self.nv_of(j) for j in range(J))
        if (int(self.nq), int(self.nv)) != (nq, nv):
            raise InputError(f"nq/nv {self.nq}/{self.nv} do not match the joints ({nq}/{nv})")
        object.__setattr__(self, "nq", nq)
        object.__setattr__(self, "nv", nv)
        if self.translation_tol is not None:
            object.__setattr__(self, "translation_tol", float(self.translation_tol))

    # ------------------------------------------------------------------ layout

    @property
    def num_joints(self) -> int:
        return self.skeleton.num_joints

    def nq_of(self, j: int) -> int:
        """Number of qpos coordinates of skeleton joint ``j``'s body."""
        if j == 0:
            return 7
        return 3 * self.slides[j] + (4 if self.joint_type == "ball" else 3)

    def nv_of(self, j: int) -> int:
        """Number of dofs of skeleton joint ``j``'s body."""
        if j == 0:
            return 6
        return 3 * self.slides[j] + 3

    def index(self, name: str) -> int:
        """Skeleton index of a joint given its skeleton name or its body name."""
        i = self._by_name.get(name)
        if i is None:
            raise MappingError(
                f"no joint or body named {name!r}; bodies are: {list(self.body_names)}"
            )
        return i

    @cached_property
    def _by_name(self) -> dict[str, int]:
        d = {n: i for i, n in enumerate(self.skeleton.names)}
        d.update({n: i for i, n in enumerate(self.body_names)})
        return d

    def body_name(self, joint: int | str) -> str:
        """MuJoCo body carrying a skeleton joint (index or name)."""
        j = joint if isinstance(joint, int | np.integer) else self.index(joint)
        return self.body_names[int(j)]

    def joint_name(self, body: str) -> str:
        """Skeleton joint name carried by a MuJoCo body."""
        return self.skeleton.names[self.index(body)]

    def qpos_slice(self, joint: int | str) -> slice:
        """qpos coordinates of a joint's body (slides, then rotation)."""
        j = joint if isinstance(joint, int | np.integer) else self.index(joint)
        a = self.qpos_adr[int(j)]
        return slice(a, a + self.nq_of(int(j)))

    def dof_slice(self, joint: int | str) -> slice:
        """qvel coordinates of a joint's body."""
        j = joint if isinstance(joint, int | np.integer) else self.index(joint)
        a = self.dof_adr[int(j)]
        return slice(a, a + self.nv_of(int(j)))

    def rotation_adr(self, j: int) -> int:
        """qpos address of joint ``j``'s rotation (after its slides)."""
        return self.qpos_adr[j] + (3 if j == 0 else 3 * self.slides[j])

    def body_ids(self, model: mujoco.MjModel) -> NDArray[np.int64]:
        """(J,) MuJoCo body id of each skeleton joint in ``model``."""
        ids = np.array(
            [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in self.body_names],
            dtype=np.int64,
        )
        if np.any(ids < 0):
            missing = [self.body_names[i] for i in np.flatnonzero(ids < 0)]
            raise MappingError(f"model has no bodies {missing}")
        return ids

    def check_model(self, model: mujoco.MjModel) -> None:
        """Raise :class:`MappingError` unless ``model`` has this map's layout."""
        if (model.nq, model.nv) != (self.nq, self.nv):
            raise MappingError(
                f"model has nq={model.nq}, nv={model.nv}; the joint map expects "
                f"nq={self.nq}, nv={self.nv}"
            )
        for j, names in enumerate(self.joint_names):
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, names[0])
            if jid < 0 or int(model.jnt_qposadr[jid]) != self.qpos_adr[j]:
                raise MappingError(
                    f"joint {names[0]!r} of body {self.body_names[j]!r} is not at qpos "
                    f"address {self.qpos_adr[j]} in the model"
                )

    # ------------------------------------------------------------------ conversion

    def _check_motion(self, motion: Motion) -> None:
        if not isinstance(motion, Motion):
            raise InputError(f"expected a Motion, got {type(motion).__name__}")
        sk = motion.skeleton
        if sk is not self.skeleton and (
            sk.names != self.skeleton.names
            or not np.array_equal(sk.parents, self.skeleton.parents)
            or not np.allclose(sk.offsets, self.skeleton.offsets, rtol=0, atol=1e-12)
            or not np.allclose(
                sk.rest_local_rotations, self.skeleton.rest_local_rotations, rtol=0, atol=1e-12
            )
        ):
            raise MappingError(
                "motion is on a different skeleton than the model "
                f"({sk.num_joints} joints {list(sk.names)[:4]}...)"
            )

    def translation_residual(self, motion: Motion) -> float:
        """Largest |local translation − rest offset| over frames on joints *without*
        slide joints, m: what the model cannot represent and ``to_qpos`` drops."""
        motion = motion.fold_translations()
        if motion.translations is None or motion.num_frames == 0:
            return 0.0
        keep = np.array([not s for s in self.slides], dtype=bool)
        keep[0] = False
        if not keep.any():
            return 0.0
        d = motion.translations[:, keep] - self.skeleton.offsets[keep][None]
        return float(np.linalg.norm(d, axis=-1).max())

    def to_qpos(self, motion: Motion) -> NDArray[np.float64]:
        """(T, nq) qpos trajectory of ``motion``.

        The motion is first put through :meth:`Motion.fold_translations`: when the
        skeleton's root has a single child, that child's translation moves the root
        (the free joint) instead of sliding the child, so a rig with a static armature
        root gets a floating base. Every joint's world position is kept except the
        root's own, which then follows its child rigidly.

        Raises :class:`MappingError` if the motion's translations on joints without
        slides differ from the rest offsets by more than ``translation_tol``
        (rebuild the model with ``translations="auto"`` from this motion).
        """
        self._check_motion(motion)
        # A static root whose single child translates (Mesh2Motion, most Blender rigs)
        # becomes a moving root: the free joint must carry the body, not slide joints
        # under a point fixed in the world. Exact for every joint but the root itself.
        motion = motion.fold_translations()
        sk = self.skeleton
        T, J = motion.num_frames, sk.num_joints
        if self.translation_tol is not None:
            res = self.translation_residual(motion)
            if res > self.translation_tol:
                raise MappingError(
                    f"motion {motion.name!r} moves joints that have no slide joints in the "
                    f"model by up to {res:.3g} m (tolerance {self.translation_tol:.3g} m); "
                    "build the model with this motion as a reference and translations='auto'"
                )
        q = np.zeros((T, self.nq))
        a0 = self.qpos_adr[0]
        q[:, a0 : a0 + 3] = motion.root_pos
        q[:, a0 + 3 : a0 + 7] = motion.rotations[:, 0]
        rel = quat_mul(quat_conj(sk.rest_local_rotations)[None, 1:], motion.rotations[:, 1:])
        radr = np.array([self.rotation_adr(j) for j in range(1, J)], dtype=np.int64)
        if self.joint_type == "ball":
            cols = radr[:, None] + np.arange(4)[None]
            q[:, cols] = rel
        else:
            ang = np.empty((T, J - 1, 3))
            orders = np.array(self.orders[1:])
            for order in sorted(set(orders.tolist())):
                sel = np.flatnonzero(orders == order)
                ang[:, sel] = quat_to_euler(rel[:, sel], order)
            if T > 1:
                ang = np.unwrap(ang, axis=0)
            cols = radr[:, None] + np.arange(3)[None]
            q[:, cols] = ang
        sl = [j for j in range(1, J) if self.slides[j]]
        if sl:
            sadr = np.array([self.qpos_adr[j] for j in sl], dtype=np.int64)
            cols = sadr[:, None] + np.arange(3)[None]
            if motion.translations is not None:
                q[:, cols] = motion.translations[:, sl] - sk.offsets[sl][None]
        return q

    def _check_qpos(self, qpos: ArrayLike) -> NDArray[np.float64]:
        q = np.asarray(qpos, dtype=np.float64)
        if q.ndim == 1:
            q = q[None]
        if q.ndim != 2 or q.shape[1] != self.nq:
            raise InputError(f"qpos must have shape (T, nq={self.nq}), got {q.shape}")
        if not np.all(np.isfinite(q)):
            t = int(np.argmax(~np.all(np.isfinite(q), axis=1)))
            raise InputError(f"qpos is not finite at frame {t}")
        return q

    def to_motion(self, qpos: ArrayLike, fps: float = 30.0, *, name: str = "") -> Motion:
        """The :class:`Motion` a qpos trajectory ``(T, nq)`` (or one ``(nq,)`` frame)
        represents, on :attr:`skeleton`, at ``fps`` frames per second."""
        q = self._check_qpos(qpos)
        sk = self.skeleton
        T, J = q.shape[0], sk.num_joints
        rot = np.empty((T, J, 4))
        a0 = self.qpos_adr[0]
        root = q[:, a0 : a0 + 3].copy()
        rot[:, 0] = q[:, a0 + 3 : a0 + 7]
        radr = np.array([self.rotation_adr(j) for j in range(1, J)], dtype=np.int64)
        if self.joint_type == "ball":
            rel = q[:, radr[:, None] + np.arange(4)[None]]
        else:
            ang = q[:, radr[:, None] + np.arange(3)[None]]
            rel = np.empty((T, J - 1, 4))
            orders = np.array(self.orders[1:])
            for order in sorted(set(orders.tolist())):
                sel = np.flatnonzero(orders == order)
                rel[:, sel] = euler_to_quat(ang[:, sel], order)
        rot[:, 1:] = quat_mul(sk.rest_local_rotations[None, 1:], rel)
        trans = None
        sl = [j for j in range(1, J) if self.slides[j]]
        if sl:
            trans = np.broadcast_to(sk.offsets, (T, J, 3)).copy()
            sadr = np.array([self.qpos_adr[j] for j in sl], dtype=np.int64)
            trans[:, sl] += q[:, sadr[:, None] + np.arange(3)[None]]
        return Motion(sk, fps, root, rot, trans, name)

    def qvel(
        self, qpos: ArrayLike, fps: float, model: mujoco.MjModel | None = None
    ) -> NDArray[np.float64]:
        """(T, nv) generalised velocities of a qpos trajectory by central differences
        (``mj_differentiatePos``; one-sided at the first and last frame; zeros for a
        single frame).

        ``model`` defaults to :attr:`kinematic_model`, which has this map's joints.
        """
        q = self._check_qpos(qpos)
        if not np.isfinite(fps) or fps <= 0:
            raise InputError(f"fps must be positive, got {fps}")
        m = self.kinematic_model if model is None else model
        if model is not None:
            self.check_model(model)
        T = q.shape[0]
        v = np.zeros((T, self.nv))
        if T < 2:
            return v
        dt = 1.0 / fps
        fwd = np.empty((T - 1, self.nv))
        for t in range(T - 1):
            mujoco.mj_differentiatePos(m, fwd[t], dt, q[t], q[t + 1])
        v[0] = fwd[0]
        v[-1] = fwd[-1]
        if T > 2:
            v[1:-1] = 0.5 * (fwd[:-1] + fwd[1:])
        return v

    @cached_property
    def kinematic_model(self) -> mujoco.MjModel:
        """A geometry-free MjModel with exactly this map's bodies and joints (unit
        masses), for kinematics and qpos arithmetic without the full model."""
        spec = kinematic_spec(self)
        model = spec.compile()
        self.check_model(model)
        return model

    # ------------------------------------------------------------------ JSON

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": JOINT_MAP_FORMAT,
            "version": _VERSION,
            "joint_type": self.joint_type,
            "body_names": list(self.body_names),
            "joint_names": [list(js) for js in self.joint_names],
            "slides": list(self.slides),
            "orders": list(self.orders),
            "qpos_adr": list(self.qpos_adr),
            "dof_adr": list(self.dof_adr),
            "nq": self.nq,
            "nv": self.nv,
            "translation_tol": self.translation_tol,
            "skeleton": skeleton_to_dict(self.skeleton),
        }

    def to_json(self, *, indent: int | None = 1) -> str:
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, path: str | None = None) -> JointMap:
        if not isinstance(d, dict) or d.get("format") != JOINT_MAP_FORMAT:
            raise FormatError(f"not an act-phys joint map (format {JOINT_MAP_FORMAT!r})", path=path)
        if int(d.get("version", 0)) > _VERSION:
            raise FormatError(
                f"joint map version {d.get('version')} is newer than this act-phys ({_VERSION})",
                path=path,
            )
        try:
            return cls(
                skeleton=skeleton_from_dict(d["skeleton"]),
                joint_type=d["joint_type"],
                body_names=tuple(d["body_names"]),
                joint_names=tuple(tuple(js) for js in d["joint_names"]),
                slides=tuple(d["slides"]),
                orders=tuple(d["orders"]),
                qpos_adr=tuple(d["qpos_adr"]),
                dof_adr=tuple(d["dof_adr"]),
                nq=int(d["nq"]),
                nv=int(d["nv"]),
                translation_tol=d.get("translation_tol"),
            )
        except KeyError as exc:
            raise FormatError(f"joint map lacks the field {exc.args[0]!r}", path=path) from None

    @classmethod
    def from_json(cls, text: str, *, path: str | None = None) -> JointMap:
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise FormatError(f"not valid JSON: {exc.msg}", path=path, line=exc.lineno) from None
        return cls.from_dict(d, path=path)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the map as JSON (atomically); returns the path."""
        target = Path(path)
        with atomic_path(target) as tmp:
            tmp.write_text(self.to_json(), encoding="utf-8")
        return target

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> JointMap:
        p = Path(path)
        if not p.is_file():
            raise FormatError("no such joint map file", path=p)
        return cls.from_json(p.read_text(encoding="utf-8"), path=str(p))

    def __repr__(self) -> str:
        return (
            f"JointMap({self.joint_type}, {self.num_joints} bodies, nq={self.nq}, "
            f"nv={self.nv}, slides on {sum(self.slides)})"
        )


def kinematic_spec(jm: JointMap) -> mujoco.MjSpec:
    """MjSpec of the bodies and joints of ``jm`` (no geoms; unit point masses), built by
    the same rules as :func:`mjcf.build` so qpos layouts agree."""
    sk = jm.skeleton
    spec = mujoco.MjSpec()
    bodies: list[mujoco.MjsBody] = []
    rest = sk.rest_local_rotations
    for j in range(sk.num_joints):
        parent = spec.worldbody if j == 0 else bodies[int(sk.parents[j])]
        if j == 0:
            b = parent.add_body(name=jm.body_names[0])
        else:
            b = parent.add_body(name=jm.body_names[j], pos=sk.offsets[j], quat=rest[j])
        b.explicitinertial = True
        b.mass = 1.0
        b.inertia = [1.0, 1.0, 1.0]
        add_joints(b, jm, j)
        bodies.append(b)
    return spec


def add_joints(body: mujoco.MjsBody, jm: JointMap, j: int) -> list[mujoco.MjsJoint]:
    """Add skeleton joint ``j``'s MuJoCo joints to ``body`` by the map's conventions."""
    sk = jm.skeleton
    names = jm.joint_names[j]
    src = sk.names[j]
    out: list[mujoco.MjsJoint] = []
    if j == 0:
        jt = body.add_joint(name=names[0], type=mujoco.mjtJoint.mjJNT_FREE)
        jt.info = src
        return [jt]
    k = 0
    if jm.slides[j]:
        axes = slide_axes(sk.rest_local_rotations[j])
        for i in range(3):
            jt = body.add_joint(name=names[k], type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axes[i])
            jt.info = src
            out.append(jt)
            k += 1
    if jm.joint_type == "ball":
        jt = body.add_joint(name=names[k], type=mujoco.mjtJoint.mjJNT_BALL)
        jt.info = src
        out.append(jt)
    else:
        unit = {"X": [1.0, 0, 0], "Y": [0, 1.0, 0], "Z": [0, 0, 1.0]}
        for a in jm.orders[j]:
            jt = body.add_joint(name=names[k], type=mujoco.mjtJoint.mjJNT_HINGE, axis=unit[a])
            jt.info = src
            out.append(jt)
            k += 1
    return out


def layout(
    skeleton: Skeleton,
    joint_type: str,
    slides: Sequence[bool],
    body_names: Sequence[str] | None = None,
) -> tuple[tuple[tuple[str, ...], ...], tuple[str, ...], tuple[int, ...], tuple[int, ...]]:
    """Joint names, Euler orders and qpos/dof addresses of a model built from
    ``skeleton`` (bodies in skeleton order; MuJoCo numbers them depth-first)."""
    J = skeleton.num_joints
    bn = tuple(body_names) if body_names is not None else sanitize_names(skeleton.names)
    orders = tuple(
        (skeleton.rotation_orders[j] if skeleton.rotation_orders is not None else DEFAULT_ORDER)
        for j in range(J)
    )
    used: set[str] = set()
    names: list[tuple[str, ...]] = []
    # Rotation joints carry the body's own name first so a skeleton joint "A_z" keeps
    # its name and a generated hinge name yields instead.
    for j in range(J):
        if j == 0 or joint_type == "ball":
            used.add(bn[j])
    for j in range(J):
        js: list[str] = []
        if j == 0:
            js.append(bn[0])
        else:
            if slides[j]:
                js += [_unique(f"{bn[j]}_t{a}", used) for a in "xyz"]
            if joint_type == "ball":
                js.append(bn[j])
            else:
                js += [_unique(n, used) for n in hinge_names(bn[j], orders[j])]
        names.append(tuple(js))
    # Depth-first order (children in index order) is how MuJoCo numbers bodies.
    children = skeleton.children
    order: list[int] = []
    stack = [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(children[j]))
    qadr = [0] * J
    dadr = [0] * J
    qa = da = 0
    rot_q = 4 if joint_type == "ball" else 3
    for j in order:
        qadr[j], dadr[j] = qa, da
        if j == 0:
            qa, da = qa + 7, da + 6
        else:
            qa += 3 * bool(slides[j]) + rot_q
            da += 3 * bool(slides[j]) + 3
    return tuple(names), orders, tuple(qadr), tuple(dadr)


def make_joint_map(
    skeleton: Skeleton,
    joint_type: str,
    slides: Sequence[bool],
    *,
    translation_tol: float | None = None,
    body_names: Sequence[str] | None = None,
) -> JointMap:
    """The JointMap of a model built from ``skeleton`` by :func:`mjcf.build`'s rules."""
    bn = tuple(body_names) if body_names is not None else sanitize_names(skeleton.names)
    sl = tuple(bool(s) for s in slides)
    names, orders, qadr, dadr = layout(skeleton, joint_type, sl, bn)
    nq = sum(
        (7 if j == 0 else 3 * sl[j] + (4 if joint_type == "ball" else 3)) for j in range(len(sl))
    )
    nv = sum((6 if j == 0 else 3 * sl[j] + 3) for j in range(len(sl)))
    return JointMap(
        skeleton=skeleton,
        joint_type=joint_type,
        body_names=bn,
        joint_names=names,
        slides=sl,
        orders=orders,
        qpos_adr=qadr,
        dof_adr=dadr,
        nq=nq,
        nv=nv,
        translation_tol=translation_tol,
    )
