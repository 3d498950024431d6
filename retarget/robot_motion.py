"""A retargeted robot trajectory and its files (NPZ, CSV) for robot-learning pipelines.

:class:`RobotMotion` holds a robot's ``qpos`` trajectory with its frame rate and the
robot's joint names, and splits it into what tracking pipelines consume: the floating
base position ``root_pos`` (T, 3), its orientation ``root_quat`` (T, 4, **wxyz**) and the
joint values ``dof_pos`` (T, n) in the robot's joint order (MJCF order, free joint
excluded). It also carries the retargeting's per-frame keypoint error and the foot
contacts it used.

Files
-----
``save_npz(path)``
    Keys ``fps`` (scalar), ``root_pos``, ``root_quat`` (wxyz), ``quat_order`` (the string
    ``"wxyz"``), ``dof_pos``, ``joint_names``, and also ``qpos``, ``keypoint_error``,
    ``keypoint_names``, ``contacts``, ``foot_names`` and ``info`` (a JSON string), so
    :meth:`RobotMotion.load_npz` restores everything.
``save_csv(path)``
    One row per frame, comma-separated, no header: root x, y, z (m), root quaternion in
    **x, y, z, w** order, then the joint values (rad or m) in ``joint_names`` order —
    the layout of the Unitree/LAFAN1 retargeted CSVs that BeyondMimic-style trackers
    read with ``np.loadtxt(path, delimiter=",")``. ``header=True`` adds a ``#``-comment
    line naming the columns (which ``loadtxt`` skips).

Both writes are atomic.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from act_phys._atomic import atomic_path
from act_phys.errors import FormatError, InputError
from act_phys.rotations import quat_normalize, quat_to_xyzw

__all__ = ["RobotMotion", "robot_joint_columns"]

Array = NDArray[np.float64]


def robot_joint_columns(model: mujoco.MjModel) -> tuple[int | None, list[int], list[str]]:
    """Where the root and the joints live in ``qpos``.

    Returns
    -------
    root_adr : int or None
        qpos address of the first free joint (its 7 values: xyz, wxyz), or None.
    columns : list of int
        qpos indices of every other joint, in model order (4 per ball joint).
    names : list of str
        One name per column: the joint's name (``name[w]``, ``name[x]`` … for a ball).
    """
    jt = mujoco.mjtJoint
    root = None
    cols: list[int] = []
    names: list[str] = []
    for j in range(model.njnt):
        a = int(model.jnt_qposadr[j])
        t = int(model.jnt_type[j])
        nm = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
        if t == int(jt.mjJNT_FREE):
            if root is None:
                root = a
                continue
            cols += list(range(a, a + 7))
            names += [f"{nm}[{c}]" for c in ("x", "y", "z", "qw", "qx", "qy", "qz")]
        elif t == int(jt.mjJNT_BALL):
            cols += list(range(a, a + 4))
            names += [f"{nm}[{c}]" for c in ("qw", "qx", "qy", "qz")]
        else:
            cols.append(a)
            names.append(nm)
    return root, cols, names


def _frozen(a: Any, dtype: Any = np.float64) -> NDArray:
    out = np.array(a, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class RobotMotion:
    """A robot trajectory: qpos over time plus what the retargeting measured.

    Parameters
    ----------
    fps : float
        Frames per second (> 0).
    qpos : (T, nq) float
        Robot configurations (MuJoCo qpos, wxyz quaternions).
    joint_names : tuple of str
        One name per ``dof_pos`` column (see :func:`robot_joint_columns`).
    root_adr : int or None
        qpos address of the floating base (None for a fixed-base robot).
    dof_columns : (n,) int
        qpos index of each ``dof_pos`` column.
    keypoint_error : (T, P) float, optional
        Distance of each mapped robot point to its target (m); NaN where untracked.
    keypoint_names : tuple of str
    contacts : (T, F) bool, optional
        Foot contacts the retargeting enforced.
    foot_names : tuple of str
    info : dict
        JSON-serialisable description (source, mapping, scale, solver, timings).
    """

    fps: float
    qpos: Array
    joint_names: tuple[str, ...]
    root_adr: int | None
    dof_columns: NDArray[np.int64]
    keypoint_error: Array | None = None
    keypoint_names: tuple[str, ...] = ()
    contacts: NDArray[np.bool_] | None = None
    foot_names: tuple[str, ...] = ()
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        fps = float(self.fps)
        if not np.isfinite(fps) or fps <= 0:
            raise InputError(f"RobotMotion.fps must be > 0, got {self.fps!r}")
        q = np.asarray(self.qpos, dtype=np.float64)
        if q.ndim != 2 or q.shape[0] < 1:
            raise InputError(f"RobotMotion.qpos must be (T, nq) with T >= 1, got {q.shape}")
        if not np.all(np.isfinite(q)):
            bad = np.flatnonzero(~np.all(np.isfinite(q), axis=1))
            raise InputError(f"RobotMotion.qpos is not finite in frames {bad[:10].tolist()}")
        cols = np.asarray(self.dof_columns, dtype=np.int64).reshape(-1)
        names = tuple(str(n) for n in self.joint_names)
        if len(names) != len(cols):
            raise InputError(f"{len(names)} joint names for {len(cols)} dof columns")
        if len(cols) and (cols.min() < 0 or cols.max() >= q.shape[1]):
            raise InputError(f"dof columns must index qpos (nq = {q.shape[1]})")
        root = self.root_adr
        if root is not None:
            root = int(root)
            if not 0 <= root <= q.shape[1] - 7:
                raise InputError(f"root_adr {root} does not fit nq = {q.shape[1]}")
            if len(cols) and np.any((cols >= root) & (cols < root + 7)):
                raise InputError("dof columns overlap the root's qpos")
        T = q.shape[0]
        err = None
        if self.keypoint_error is not None:
            err = np.asarray(self.keypoint_error, dtype=np.float64)
            if err.ndim != 2 or err.shape[0] != T:
                raise InputError(f"keypoint_error must be ({T}, P), got {err.shape}")
            if self.keypoint_names and len(self.keypoint_names) != err.shape[1]:
                raise InputError(
                    f"{len(self.keypoint_names)} keypoint names for {err.shape[1]} columns"
                )
            err = _frozen(err)
        con = None
        if self.contacts is not None:
            con = np.asarray(self.contacts).astype(bool)
            if con.ndim != 2 or con.shape[0] != T:
                raise InputError(f"contacts must be ({T}, F), got {con.shape}")
            if self.foot_names and len(self.foot_names) != con.shape[1]:
                raise InputError(f"{len(self.foot_names)} foot names for {con.shape[1]} columns")
            con = _frozen(con, bool)
        object.__setattr__(self, "fps", fps)
        object.__setattr__(self, "qpos", _frozen(q))
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "root_adr", root)
        object.__setattr__(self, "dof_columns", _frozen(cols, np.int64))
        object.__setattr__(self, "keypoint_error", err)
        object.__setattr__(self, "keypoint_names", tuple(str(n) for n in self.keypoint_names))
        object.__setattr__(self, "contacts", con)
        object.__setattr__(self, "foot_names", tuple(str(n) for n in self.foot_names))
        object.__setattr__(self, "info", dict(self.info))

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_qpos(cls, model: mujoco.MjModel, qpos: Any, fps: float, **kw: Any) -> RobotMotion:
        """Wrap a ``(T, nq)`` trajectory of ``model`` (root and joint columns from the model)."""
        q = np.asarray(qpos, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != model.nq:
            raise InputError(f"qpos must be (T, {model.nq}), got {q.shape}")
        root, cols, names = robot_joint_columns(model)
        return cls(fps, q, tuple(names), root, np.asarray(cols, np.int64), **kw)

    # ------------------------------------------------------------------ views

    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])

    def __len__(self) -> int:
        return self.num_frames

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the last."""
        return (self.num_frames - 1) / self.fps

    @property
    def root_pos(self) -> Array:
        """(T, 3) floating-base position (m, world); zeros for a fixed base."""
        if self.root_adr is None:
            return np.zeros((self.num_frames, 3))
        return np.array(self.qpos[:, self.root_adr : self.root_adr + 3])

    @property
    def root_quat(self) -> Array:
        """(T, 4) floating-base orientation, **wxyz**, unit; identity for a fixed base."""
        if self.root_adr is None:
            q = np.zeros((self.num_frames, 4))
            q[:, 0] = 1.0
            return q
        return quat_normalize(self.qpos[:, self.root_adr + 3 : self.root_adr + 7])

    @property
    def dof_pos(self) -> Array:
        """(T, n) joint values in ``joint_names`` order (rad for hinges, m for slides)."""
        return np.array(self.qpos[:, self.dof_columns])

    @property
    def dof_vel(self) -> Array:
        """(T, n) joint velocities by central differences (one-sided at the ends)."""
        d = self.dof_pos
        if len(d) < 2:
            return np.zeros_like(d)
        return np.gradient(d, 1.0 / self.fps, axis=0)

    def summary(self) -> dict[str, Any]:
        err = self.keypoint_error
        return {
            "frames": self.num_frames,
            "fps": self.fps,
            "joints": len(self.joint_names),
            "keypoint_error_mean_mm": None if err is None else float(np.nanmean(err) * 1e3),
            "keypoint_error_max_mm": None if err is None else float(np.nanmax(err) * 1e3),
        }

    def __repr__(self) -> str:
        return (
            f"RobotMotion({self.num_frames} frames at {self.fps:g} fps, "
            f"{len(self.joint_names)} joints)"
        )

    # ------------------------------------------------------------------ files

    def save_npz(self, path: str | os.PathLike[str]) -> Path:
        """Write the NPZ described in the module docstring, atomically."""
        target = Path(path)
        arrays: dict[str, Any] = {
            "fps": np.float64(self.fps),
            "root_pos": self.root_pos,
            "root_quat": self.root_quat,
            "quat_order": np.array("wxyz"),
            "dof_pos": self.dof_pos,
            "joint_names": np.array(self.joint_names, dtype=np.str_),
            "qpos": np.asarray(self.qpos),
            "dof_columns": np.asarray(self.dof_columns),
            "root_adr": np.int64(-1 if self.root_adr is None else self.root_adr),
            "keypoint_names": np.array(self.keypoint_names, dtype=np.str_),
            "foot_names": np.array(self.foot_names, dtype=np.str_),
            "info": np.array(json.dumps(self.info, default=_json_default)),
        }
        if self.keypoint_error is not None:
            arrays["keypoint_error"] = np.asarray(self.keypoint_error)
        if self.contacts is not None:
            arrays["contacts"] = np.asarray(self.contacts)
        with atomic_path(target, suffix=".npz") as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        return target

    @classmethod
    def load_npz(cls, path: str | os.PathLike[str]) -> RobotMotion:
        """Read a file written by :meth:`save_npz`.

        Files holding only the tracking keys (``fps``, ``root_pos``, ``root_quat``,
        ``dof_pos``, ``joint_names``) are read too: ``qpos`` is then assembled as
        ``[root_pos, root_quat, dof_pos]``.
        """
        p = Path(path)
        if not p.is_file():
            raise FormatError("no such file", path=p)
        try:
            z = np.load(p, allow_pickle=False)
        except (OSError, ValueError) as e:
            raise FormatError(f"not an NPZ file: {e}", path=p) from None
        with z:
            keys = set(z.files)
            for k in ("fps", "dof_pos", "joint_names"):
                if k not in keys:
                    raise FormatError(f"missing key {k!r} (keys: {sorted(keys)})", path=p)
            order = str(z["quat_order"]) if "quat_order" in keys else "wxyz"
            if order not in ("wxyz", "xyzw"):
                raise FormatError(
                    f"key 'quat_order' must be 'wxyz' or 'xyzw', got {order!r}", path=p
                )
            names = tuple(str(n) for n in z["joint_names"])
            if "qpos" in keys:
                qpos = np.asarray(z["qpos"], dtype=np.float64)
                cols = np.asarray(z["dof_columns"], dtype=np.int64)
                ra = int(z["root_adr"]) if "root_adr" in keys else 0
                root = None if ra < 0 else ra
            else:
                dof = np.asarray(z["dof_pos"], dtype=np.float64)
                if "root_pos" in keys:
                    quat = np.asarray(z["root_quat"], dtype=np.float64)
                    if order == "xyzw":
                        quat = quat[:, [3, 0, 1, 2]]
                    qpos = np.concatenate([z["root_pos"], quat, dof], axis=1)
                    root, cols = 0, np.arange(7, 7 + dof.shape[1])
                else:
                    qpos, root, cols = dof, None, np.arange(dof.shape[1])
            err = np.asarray(z["keypoint_error"]) if "keypoint_error" in keys else None
            con = np.asarray(z["contacts"]) if "contacts" in keys else None
            kn = tuple(str(n) for n in z["keypoint_names"]) if "keypoint_names" in keys else ()
            fnames = tuple(str(n) for n in z["foot_names"]) if "foot_names" in keys else ()
            info = json.loads(str(z["info"])) if "info" in keys else {}
            fps = float(z["fps"])
        try:
            return cls(fps, qpos, names, root, cols, err, kn, con, fnames, info)
        except InputError as e:
            raise FormatError(str(e), path=p) from None

    def csv_rows(self) -> Array:
        """(T, 7 + n) rows of :meth:`save_csv`: root xyz, root quat xyzw, joint values."""
        return np.concatenate([self.root_pos, quat_to_xyzw(self.root_quat), self.dof_pos], axis=1)

    def save_csv(self, path: str | os.PathLike[str], *, header: bool = False) -> Path:
        """Write the CSV described in the module docstring, atomically."""
        target = Path(path)
        rows = self.csv_rows()
        with atomic_path(target, suffix=".csv") as tmp:
            cols = ["root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw"]
            np.savetxt(
                tmp,
                rows,
                delimiter=",",
                fmt="%.9g",
                header=",".join(cols + list(self.joint_names)) if header else "",
                comments="# ",
            )
        return target

    def save(self, path: str | os.PathLike[str]) -> Path:
        """``save_npz`` or ``save_csv`` by extension."""
        suffix = Path(path).suffix.lower()
        if suffix == ".npz":
            return self.save_npz(path)
        if suffix == ".csv":
            return self.save_csv(path)
        raise FormatError(f"unknown output type {suffix!r}; use .npz or .csv", path=path)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"cannot write {type(o).__name__} to JSON")
