"""What every check family shares: the trajectory context and the result type.

A check family (one module each in this package) is a function
``run(ctx: CheckContext, ...) -> FamilyResult``. The context holds the MuJoCo model,
the qpos trajectory and the character's scale, and computes the kinematic pass
(``mj_kinematics`` per frame) once, lazily, for all families to share.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property

import mujoco
import numpy as np
from numpy.typing import NDArray

from act_phys.errors import InputError

__all__ = ["CONTACT_SITE_PREFIX", "SCALE_NUMERIC", "CheckContext", "FamilyResult", "model_scale"]

#: Sites whose name starts with this mark a body's ground-contact point; mjcf.build
#: adds them, and checks default to the bodies that carry them.
CONTACT_SITE_PREFIX = "contact:"
#: Name of the custom numeric in which mjcf.build stores the character's scale (m).
SCALE_NUMERIC = "act_phys_scale"


def model_scale(model: mujoco.MjModel) -> float:
    """Characteristic size of the body in ``model``, m.

    The ``act_phys_scale`` custom numeric when the model was built by mjcf; otherwise
    (a robot MJCF) the height of the model's bounding box at ``qpos0`` over its bodies'
    positions, half of which approximates leg length for legged robots.
    """
    nid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, SCALE_NUMERIC)
    if nid >= 0:
        return float(model.numeric_data[model.numeric_adr[nid]])
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    z = data.xpos[1:, 2] if model.nbody > 1 else data.xpos[:, 2]
    return max(0.5 * float(z.max() - z.min()), 1e-3)


@dataclass(frozen=True, eq=False)
class FamilyResult:
    """What one check family found.

    ``series`` holds per-frame arrays whose first axis is the frame (T, ...);
    ``summary`` holds scalars (``None`` where a metric does not apply);
    ``thresholds`` the thresholds used, in SI units; ``details`` anything else worth
    reporting (worst bodies, pair names), JSON-serialisable.
    """

    name: str
    series: Mapping[str, NDArray] = field(default_factory=dict)
    summary: Mapping[str, float | int | None] = field(default_factory=dict)
    thresholds: Mapping[str, float] = field(default_factory=dict)
    details: Mapping[str, object] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class CheckContext:
    """A model plus a qpos trajectory, and the kinematics computed from them once.

    Parameters
    ----------
    model : mujoco.MjModel
    qpos : (T, nq) float
    fps : float, frames per second
    scale : float, characteristic size in m (defaults to :func:`model_scale`)
    floor_height : float, z of the floor in the world, m
    """

    model: mujoco.MjModel
    qpos: NDArray[np.float64]
    fps: float
    scale: float = 0.0
    floor_height: float = 0.0

    def __post_init__(self) -> None:
        q = np.asarray(self.qpos, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != self.model.nq:
            raise InputError(
                f"qpos must have shape (T, nq={self.model.nq}) for this model, got {q.shape}"
            )
        if q.shape[0] == 0:
            raise InputError("qpos has no frames")
        bad = ~np.all(np.isfinite(q), axis=1)
        if np.any(bad):
            t = int(np.argmax(bad))
            col = int(np.argmax(~np.isfinite(q[t])))
            raise InputError(f"qpos is not finite at frame {t} (coordinate {col})")
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise InputError(f"fps must be positive, got {self.fps}")
        object.__setattr__(self, "qpos", q)
        object.__setattr__(self, "fps", float(self.fps))
        if self.scale <= 0:
            object.__setattr__(self, "scale", model_scale(self.model))

    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])

    @cached_property
    def data(self) -> mujoco.MjData:
        return mujoco.MjData(self.model)

    @cached_property
    def _kinematics(self) -> dict[str, NDArray[np.float64]]:
        m, d = self.model, self.data
        T = self.num_frames
        out = {
            "xpos": np.empty((T, m.nbody, 3)),
            "xmat": np.empty((T, m.nbody, 9)),
            "geom_xpos": np.empty((T, m.ngeom, 3)),
            "geom_xmat": np.empty((T, m.ngeom, 9)),
            "site_xpos": np.empty((T, m.nsite, 3)),
        }
        for t in range(T):
            d.qpos[:] = self.qpos[t]
            mujoco.mj_kinematics(m, d)
            out["xpos"][t] = d.xpos
            out["xmat"][t] = d.xmat
            out["geom_xpos"][t] = d.geom_xpos
            out["geom_xmat"][t] = d.geom_xmat
            out["site_xpos"][t] = d.site_xpos
        return out

    @property
    def xpos(self) -> NDArray[np.float64]:
        """(T, nbody, 3) body frame positions, world, m."""
        return self._kinematics["xpos"]

    @property
    def xmat(self) -> NDArray[np.float64]:
        """(T, nbody, 9) body frame rotation matrices, row-major."""
        return self._kinematics["xmat"]

    @property
    def geom_xpos(self) -> NDArray[np.float64]:
        """(T, ngeom, 3) geom centres, world, m."""
        return self._kinematics["geom_xpos"]

    @property
    def geom_xmat(self) -> NDArray[np.float64]:
        """(T, ngeom, 9) geom rotation matrices, row-major."""
        return self._kinematics["geom_xmat"]

    @property
    def site_xpos(self) -> NDArray[np.float64]:
        """(T, nsite, 3) site positions, world, m."""
        return self._kinematics["site_xpos"]

    @cached_property
    def qvel(self) -> NDArray[np.float64]:
        """(T, nv) generalised velocities by central differences of qpos
        (``mj_differentiatePos``; one-sided at the ends)."""
        m = self.model
        T = self.num_frames
        v = np.zeros((T, m.nv))
        if T < 2:
            return v
        dt = 1.0 / self.fps
        fwd = np.empty((T - 1, m.nv))
        for t in range(T - 1):
            mujoco.mj_differentiatePos(m, fwd[t], dt, self.qpos[t], self.qpos[t + 1])
        v[0] = fwd[0]
        v[-1] = fwd[-1]
        if T > 2:
            v[1:-1] = 0.5 * (fwd[:-1] + fwd[1:])
        return v

    @cached_property
    def qacc(self) -> NDArray[np.float64]:
        """(T, nv) generalised accelerations: second differences of qpos (ends copied)."""
        m = self.model
        T = self.num_frames
        a = np.zeros((T, m.nv))
        if T < 3:
            return a
        dt = 1.0 / self.fps
        fwd = np.empty((T - 1, m.nv))
        for t in range(T - 1):
            mujoco.mj_differentiatePos(m, fwd[t], dt, self.qpos[t], self.qpos[t + 1])
        a[1:-1] = (fwd[1:] - fwd[:-1]) * self.fps
        a[0] = a[1]
        a[-1] = a[-2]
        return a

    @cached_property
    def contact_site_ids(self) -> NDArray[np.int64]:
        """Ids of the sites named ``contact:<body>`` (empty for most robot models)."""
        ids = [
            i
            for i in range(self.model.nsite)
            if (self.model.site(i).name or "").startswith(CONTACT_SITE_PREFIX)
        ]
        return np.asarray(ids, dtype=np.int64)
