"""What every check family shares: the trajectory context, the options and the result type.

A check family (one module each in this package) is a function
``run(ctx: CheckContext, ...) -> FamilyResult``. The context holds the MuJoCo model,
the qpos trajectory and the character's scale, and computes the single per-frame
Python pass (``mj_kinematics`` + ``mj_collision``) once, lazily, for all families to
share; everything downstream of that pass is vectorised numpy over frames.

The collision half of the pass runs on a private copy of the model in which every geom
welded to the world (the floor plane, static scenery) is switched off and margins are
zero, so the contacts it collects are exactly the body-body penetrations (distance < 0)
that MuJoCo's own filtering (contype/conaffinity, parent-child, ``<exclude>``) admits.
Ground contact is not taken from MuJoCo: the floor may sit anywhere (``floor="auto"``),
so the ground checks measure the geometry's height analytically instead.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace
from functools import cached_property
from typing import Any, TypeVar

import mujoco
import numpy as np
from numpy.typing import NDArray

from act_phys.errors import InputError

__all__ = [
    "CONTACT_SITE_PREFIX",
    "SCALE_NUMERIC",
    "CheckContext",
    "CheckOptions",
    "Contacts",
    "FamilyResult",
    "model_scale",
]

#: Sites whose name starts with this mark a body's ground-contact point; mjcf.build
#: adds them, and checks default to the bodies that carry them.
CONTACT_SITE_PREFIX = "contact:"
#: Name of the custom numeric in which mjcf.build stores the character's scale (m).
SCALE_NUMERIC = "act_phys_scale"

_T = TypeVar("_T")


def model_scale(model: mujoco.MjModel) -> float:
    """Characteristic size of the body in ``model``, m.

    The ``act_phys_scale`` custom numeric when the model was built by mjcf (the
    skeleton's leg length, see :attr:`act_phys.Skeleton.scale`). Otherwise (a robot MJCF)
    the same quantity measured at ``qpos0``: the drop from the root body's origin to the
    lowest geometry of the default contact bodies
    (:func:`act_phys.checks.contact.resolve_contact_bodies`) — 0.79 m for Unitree G1,
    0.45 m for Go1 standing straight-legged; failing that, half the height of the body
    positions.
    """
    nid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, SCALE_NUMERIC)
    if nid >= 0:
        return float(model.numeric_data[model.numeric_adr[nid]])
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    z = data.xpos[1:, 2] if model.nbody > 1 else data.xpos[:, 2]
    fallback = max(0.5 * float(z.max() - z.min()), 1e-3)
    if model.nbody < 2:
        return fallback
    from act_phys.checks.contact import lowest_heights, resolve_contact_bodies

    bodies, _ = resolve_contact_bodies(model)
    if bodies.size == 0:
        return fallback
    ctx = CheckContext(model, model.qpos0[None].copy(), 30.0, scale=1.0)
    low = float(lowest_heights(ctx, bodies).min())
    root = 1 + int(np.argmin(model.body_parentid[1:] != 0)) if model.nbody > 1 else 0
    drop = float(data.xpos[root, 2]) - low
    return drop if np.isfinite(drop) and drop > 1e-3 else fallback


@dataclass(frozen=True)
class CheckOptions:
    """Thresholds of the check families. Lengths in m, speeds in m/s, angles in degrees.

    Size-dependent thresholds are given relative to the character's scale (``*_rel``,
    a fraction of scale) with an absolute override (same name without ``_rel``); the
    report states both the relative value and the absolute one used.

    Parameters
    ----------
    contact_height_rel, contact_height : a body is in ground contact when its lowest
        geometry is at most this far above the floor (default 3 % of scale: 2.6 cm for
        an 0.85 m human leg, 6 mm for a 0.2 m fox leg).
    skate_speed_rel, skate_speed : an in-contact body skates when its contact point
        slides horizontally faster than this (default 0.2 scale/s: 18 cm/s for a human;
        see :mod:`act_phys.checks.contact` for the measured justification).
    penetration_tolerance_rel, penetration_tolerance : a frame counts as penetrating
        the floor when the depth exceeds this (default 1 % of scale).
    ballistic_tolerance : an unsupported frame is airborne (ballistic, so not floating)
        when the vertical acceleration of the centre of mass, fitted by a parabola over
        its unsupported run (or a ``ballistic_window`` inside it), is -g within this
        fraction of g (see :mod:`act_phys.checks.ground`).
    ballistic_residual_rel, ballistic_residual : ... and that parabola fits the centre
        of mass height to this RMS (default 1 % of scale).
    ballistic_noise_rel, ballistic_noise : position noise of the centre of mass assumed
        when a run is too short to fix its acceleration; the acceleration tolerance
        widens by twice the standard error this noise gives the fitted acceleration
        (default 0.1 % of scale, 0.9 mm for a human).
    ballistic_window : length (s) of the parabola fits inside an unsupported run that
        is not ballistic as a whole.
    self_penetration_tolerance : depth (m) above which a body-body overlap counts.
    jitter_tolerance_rel, jitter_tolerance : a frame is jittery when the positional
        jitter (over bodies, coordinates and 7 frames) exceeds this (default 0.5 % of
        scale: 4.6 mm for a human; see :mod:`act_phys.checks.smoothness`).
    joint_limit_tolerance_deg : excess (deg) above which a joint counts as beyond its
        range; ``joint_limit_tolerance_m`` the same for slide joints.
    worst : how many worst bodies / pairs / joints the report lists.
    family_options : extra keyword arguments per family name, passed to that family's
        ``run`` (e.g. ``{"dynamics": {"mu": 0.8}}``).
    """

    contact_height_rel: float = 0.03
    contact_height: float | None = None
    skate_speed_rel: float = 0.2
    skate_speed: float | None = None
    penetration_tolerance_rel: float = 0.01
    penetration_tolerance: float | None = None
    ballistic_tolerance: float = 0.3
    ballistic_residual_rel: float = 0.01
    ballistic_residual: float | None = None
    ballistic_noise_rel: float = 0.001
    ballistic_noise: float | None = None
    ballistic_window: float = 0.3
    self_penetration_tolerance: float = 0.001
    jitter_tolerance_rel: float = 0.005
    jitter_tolerance: float | None = None
    joint_limit_tolerance_deg: float = 0.5
    joint_limit_tolerance_m: float = 0.001
    worst: int = 5
    family_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name in ("family_options", "worst"):
                continue
            v = getattr(self, f.name)
            if v is None:
                continue
            if not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise InputError(f"CheckOptions.{f.name} must be a finite number >= 0, got {v!r}")
        if not isinstance(self.worst, int) or self.worst < 0:
            raise InputError(f"CheckOptions.worst must be an int >= 0, got {self.worst!r}")
        if not isinstance(self.family_options, Mapping):
            raise InputError("CheckOptions.family_options must map family names to dicts")

    def absolute(self, name: str, scale: float) -> float:
        """The absolute threshold ``name`` (m or m/s) for a character of ``scale`` m."""
        override = getattr(self, name)
        if override is not None:
            return float(override)
        return float(getattr(self, name + "_rel")) * scale


@dataclass(frozen=True, eq=False)
class FamilyResult:
    """What one check family found.

    ``series`` holds per-frame arrays whose first axis is the frame (T, ...);
    ``summary`` holds scalars (``None`` where a metric does not apply);
    ``thresholds`` the thresholds used, in SI units; ``details`` anything else worth
    reporting (worst bodies, pair names), JSON-serialisable. By convention
    ``details["columns"]`` maps a 2-D series name to the labels of its second axis.
    """

    name: str
    series: Mapping[str, NDArray] = field(default_factory=dict)
    summary: Mapping[str, float | int | None] = field(default_factory=dict)
    thresholds: Mapping[str, float] = field(default_factory=dict)
    details: Mapping[str, object] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Contacts:
    """Body-body penetrations found by ``mj_collision`` over the trajectory.

    One row per MuJoCo contact with distance < 0 (world-welded geoms excluded).

    Attributes
    ----------
    frame : (N,) int, frame index
    geom : (N, 2) int, geom ids
    body : (N, 2) int, body ids of those geoms
    dist : (N,) float, signed distance (negative: penetration depth), m
    """

    frame: NDArray[np.int64]
    geom: NDArray[np.int64]
    body: NDArray[np.int64]
    dist: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.frame.shape[0])


def _collision_model(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of ``model`` whose collision pass yields only body-body penetrations."""
    m = copy.deepcopy(model)
    static = m.body_weldid[m.geom_bodyid] == 0
    m.geom_contype[static] = 0
    m.geom_conaffinity[static] = 0
    # Margins make MuJoCo report near-misses too; we want penetrations only, and fewer
    # contacts keep the pass fast.
    m.geom_margin[:] = 0.0
    m.geom_gap[:] = 0.0
    if m.npair:
        m.pair_margin[:] = 0.0
        m.pair_gap[:] = 0.0
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return m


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
        if not isinstance(self.model, mujoco.MjModel):
            raise InputError(f"model must be a mujoco.MjModel, got {type(self.model).__name__}")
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
        if not np.isfinite(self.floor_height):
            raise InputError(f"floor height must be finite, got {self.floor_height}")
        # A private, read-only copy: the context's passes are memoised on it, so it must
        # not change under them, and the caller's array must stay the caller's (writable).
        q = np.array(q, dtype=np.float64, order="C", copy=True)
        q.setflags(write=False)
        object.__setattr__(self, "qpos", q)
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "floor_height", float(self.floor_height))
        if not np.isfinite(self.scale) or self.scale <= 0:
            object.__setattr__(self, "scale", model_scale(self.model))
        object.__setattr__(self, "_memo", {})

    # ------------------------------------------------------------------ sharing

    def memo(self, key: str, compute: Callable[[], _T]) -> _T:
        """``compute()`` once per context (and its :meth:`with_floor` copies)."""
        store: dict[str, Any] = self._memo  # type: ignore[attr-defined]
        if key not in store:
            store[key] = compute()
        return store[key]

    def with_floor(self, floor_height: float) -> CheckContext:
        """The same trajectory on another floor, sharing every computed pass."""
        new = replace(self, floor_height=float(floor_height))
        for name in (
            "data",
            "_kinematics",
            "xipos",
            "_geom_frames",
            "site_xpos",
            "_forward_differences",
            "qvel",
            "qacc",
            "contact_site_ids",
            "com",
        ):
            if name in self.__dict__:
                new.__dict__[name] = self.__dict__[name]
        object.__setattr__(new, "_memo", self._memo)  # type: ignore[attr-defined]
        return new

    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])

    @cached_property
    def data(self) -> mujoco.MjData:
        return mujoco.MjData(self.model)

    # ------------------------------------------------------------------ the pass

    @cached_property
    def _kinematics(self) -> dict[str, Any]:
        """The one per-frame Python loop: mj_kinematics + mj_collision.

        Only the body frames (``xpos``, ``xmat``) and the penetrating contacts are copied
        out per frame; geom, site and inertial frames are rigid offsets of the body
        frames and are composed afterwards, vectorised (see :meth:`_compose`).
        """
        m = _collision_model(self.model)
        d = mujoco.MjData(m)
        T = self.num_frames
        xpos = np.empty((T, m.nbody, 3))
        xmat = np.empty((T, m.nbody, 9))
        # MjData's arrays are views into one buffer: take the views once, so the loop
        # body is two C calls and two memcpy's.
        qpos_v, xpos_v, xmat_v = d.qpos, d.xpos, d.xmat
        counts: list[int] = []
        frames: list[int] = []
        geoms: list[NDArray] = []
        dists: list[NDArray] = []
        kin, col = mujoco.mj_kinematics, mujoco.mj_collision
        q = self.qpos
        for t in range(T):
            qpos_v[:] = q[t]
            kin(m, d)
            col(m, d)
            xpos[t] = xpos_v
            xmat[t] = xmat_v
            n = d.ncon
            if n:
                c = d.contact
                frames.append(t)
                counts.append(n)
                geoms.append(c.geom.copy())
                dists.append(c.dist.copy())
        if frames:
            fr = np.repeat(np.asarray(frames), np.asarray(counts))
            geom = np.concatenate(geoms).astype(np.int64)
            dist = np.concatenate(dists)
        else:
            fr = np.zeros(0, np.int64)
            geom = np.zeros((0, 2), np.int64)
            dist = np.zeros(0)
        body = self.model.geom_bodyid[geom].astype(np.int64).reshape(-1, 2)
        # Explicit <pair>s bypass contype filtering: drop any that touch the world here.
        keep = (dist < 0) & np.all(self.model.body_weldid[body] != 0, axis=1)
        xpos.setflags(write=False)
        xmat.setflags(write=False)
        return {
            "xpos": xpos,
            "xmat": xmat,
            "contacts": Contacts(fr[keep], geom[keep], body[keep], dist[keep]),
        }

    def _compose(
        self, body: NDArray, pos: NDArray, quat: NDArray | None = None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
        """World frames of objects rigidly attached to bodies: ``x_b + R_b p`` and
        ``R_b R(q)`` (row-major 9-vectors), as mj_kinematics composes them."""
        T, n = self.num_frames, len(body)
        X = self.xmat[:, body].reshape(T, n, 3, 3)

        def apply(v: NDArray) -> NDArray:
            # X @ v per frame; a contiguous (T, n, 3) operand keeps einsum on its fast
            # path (a broadcast one is ~10x slower).
            tiled = np.ascontiguousarray(np.broadcast_to(v, (T, n, 3)))
            return np.einsum("tnij,tnj->tni", X, tiled)

        p = self.xpos[:, body] + apply(np.asarray(pos, dtype=np.float64))
        p.setflags(write=False)
        if quat is None:
            return p, None
        flat = np.empty((n, 9))
        for i, qu in enumerate(quat):
            mujoco.mju_quat2Mat(flat[i], qu)
        L = flat.reshape(n, 3, 3)
        R = np.empty((T, n, 3, 3))
        for k in range(3):
            R[..., k] = apply(L[:, :, k])
        R9 = R.reshape(T, n, 9)
        R9.setflags(write=False)
        return p, R9

    @property
    def xpos(self) -> NDArray[np.float64]:
        """(T, nbody, 3) body frame positions, world, m."""
        return self._kinematics["xpos"]

    @property
    def xmat(self) -> NDArray[np.float64]:
        """(T, nbody, 9) body frame rotation matrices, row-major."""
        return self._kinematics["xmat"]

    @cached_property
    def xipos(self) -> NDArray[np.float64]:
        """(T, nbody, 3) body centres of mass, world, m."""
        m = self.model
        return self._compose(np.arange(m.nbody), m.body_ipos)[0]

    @cached_property
    def _geom_frames(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        m = self.model
        p, R = self._compose(np.asarray(m.geom_bodyid), m.geom_pos, m.geom_quat)
        assert R is not None
        return p, R

    @property
    def geom_xpos(self) -> NDArray[np.float64]:
        """(T, ngeom, 3) geom centres, world, m."""
        return self._geom_frames[0]

    @property
    def geom_xmat(self) -> NDArray[np.float64]:
        """(T, ngeom, 9) geom rotation matrices, row-major."""
        return self._geom_frames[1]

    @cached_property
    def site_xpos(self) -> NDArray[np.float64]:
        """(T, nsite, 3) site positions, world, m."""
        m = self.model
        return self._compose(np.asarray(m.site_bodyid), m.site_pos)[0]

    @property
    def contacts(self) -> Contacts:
        """Body-body penetrations from ``mj_collision`` in the same pass (floor excluded)."""
        return self._kinematics["contacts"]

    @cached_property
    def com(self) -> NDArray[np.float64]:
        """(T, 3) whole-body centre of mass, world, m (mass-weighted ``xipos``; the mean
        body position for a massless model)."""
        m = self.model
        mass = np.asarray(m.body_mass, dtype=np.float64).copy()
        mass[0] = 0.0
        total = float(mass.sum())
        if total <= 0:
            return self.xpos[:, 1:].mean(axis=1) if m.nbody > 1 else self.xpos[:, 0]
        w = mass / total
        # sum_b w_b (x_b + R_b ipos_b), as tensor contractions (no per-body frames)
        X = self.xmat.reshape(self.num_frames, m.nbody, 3, 3)
        lever = np.tensordot(X, w[:, None] * m.body_ipos, axes=([1, 3], [0, 1]))
        return np.tensordot(self.xpos, w, axes=([1], [0])) + lever

    # ------------------------------------------------------------------ derivatives

    @cached_property
    def qvel(self) -> NDArray[np.float64]:
        """(T, nv) generalised velocities by central differences of qpos
        (``mj_differentiatePos``; one-sided at the ends)."""
        m = self.model
        T = self.num_frames
        v = np.zeros((T, m.nv))
        if T < 2:
            return v
        fwd = self._forward_differences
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
        fwd = self._forward_differences
        a[1:-1] = (fwd[1:] - fwd[:-1]) * self.fps
        a[0] = a[1]
        a[-1] = a[-2]
        return a

    @cached_property
    def _forward_differences(self) -> NDArray[np.float64]:
        """(T-1, nv) (qpos[t+1] ⊖ qpos[t]) * fps."""
        m = self.model
        T = self.num_frames
        dt = 1.0 / self.fps
        fwd = np.empty((max(T - 1, 0), m.nv))
        for t in range(T - 1):
            mujoco.mj_differentiatePos(m, fwd[t], dt, self.qpos[t], self.qpos[t + 1])
        return fwd

    @cached_property
    def contact_site_ids(self) -> NDArray[np.int64]:
        """Ids of the sites named ``contact:<body>`` (empty for most robot models)."""
        ids = [
            i
            for i in range(self.model.nsite)
            if (self.model.site(i).name or "").startswith(CONTACT_SITE_PREFIX)
        ]
        return np.asarray(ids, dtype=np.int64)
