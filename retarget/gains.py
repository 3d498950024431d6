"""PD gains and torque budgets from the mass each joint moves, for any MuJoCo model.

Tracking a reference in simulation needs, for every actuated degree of freedom, a
stiffness, a damping and a torque budget. A skeleton built by :mod:`mjcf` (or a robot
MJCF without actuators) has none, so they come from its masses.

Inertia a joint moves
    For dof ``i``, ``I_sub`` is the diagonal entry of the joint-space inertia matrix
    ``M(q)`` (armature included): the inertia of everything the joint moves (its
    subtree) about the joint's axis with the rest of the body held still; for a slide,
    the subtree's mass. A joint on a *support chain* (the body is an ancestor of, or is,
    a ground-contact body, in a free-floating model) also carries the rest of the body
    when its foot is planted, so it uses ``I = max(I_sub, I_rest)`` with ``I_rest`` the
    inertia of every other body about the same axis (for a slide, their mass); others use
    ``I = I_sub``. Without this an ankle, sized by the foot alone, would be a hundred
    times too soft to hold the body up. Both are medians over (up to 16 evenly spaced)
    reference frames, so the gains are constant over a rollout.

Gains
    ``kp = I ω²`` and ``kd = 2 ζ I ω`` (= ``2 ζ √(kp I)``): every servo has the same
    natural frequency ``ω`` and damping ratio ``ζ`` (default 1, critical) against the
    inertia it moves (a support joint swinging its light subtree is then overdamped,
    which is stable when the damping is integrated implicitly, as
    :func:`retarget.simulate` does). The default ``ω = OMEGA_FROUDE · √(g / s)`` with the
    character's scale ``s`` is the rule :mod:`mjcf.actuators` uses for its position
    actuators: equally stiff in Froude-scaled time for a mouse and a horse (≈ 33 rad/s
    for a 0.9 m leg, ≈ 70 rad/s for a 0.2 m one).

Budgets
    The largest |torque| of dof ``i`` (N·m, or N for a slide), in order of precedence: a
    given per-joint limit; the joint's ``actuatorfrcrange`` in the model; else
    ``g r (C_SUBTREE m_sub + c M)`` with ``r`` the subtree's reach from the joint
    (bodies and geoms at the first reference frame), ``m_sub`` its mass and ``M`` the
    total mass (for a slide, without ``r``): twice the torque that holds the subtree out
    horizontally plus a share ``c`` of the body weight at the reach — ``c = C_BODY``
    (a quarter, the builder's actuator ``forcerange`` rule) off the support chains and
    ``c = SUPPORT_SHARE`` (the whole weight, as when standing on one foot with the
    centre of pressure at the toe) on them.

Only hinge, slide and ball dofs are actuated; free joints (the root) never are.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.errors import InputError
from mjcf.actuators import C_BODY, C_SUBTREE, OMEGA_FROUDE

__all__ = [
    "SUPPORT_SHARE",
    "G",
    "JointGains",
    "actuated_dofs",
    "default_frequency",
    "dof_names",
    "joint_gains",
    "support_dofs",
]

#: Gravitational acceleration used by the rules, m/s².
G = 9.81

#: Share of the body weight a support-chain joint's budget holds at its reach.
SUPPORT_SHARE = 1.0

#: Frames sampled for the median joint-space inertia.
_INERTIA_FRAMES = 16


@dataclass(frozen=True, eq=False)
class JointGains:
    """PD gains and budgets of the actuated dofs of a model.

    Attributes
    ----------
    dofs : (C,) int
        Actuated dof indices into ``qvel`` (hinge, slide, ball; never a free joint).
    names : tuple of C str
        ``<joint>`` for a hinge or slide, ``<joint>:x|y|z`` for a ball joint's dofs.
    inertia : (C,) float
        ``I`` the servo is tuned for, kg·m² (kg for a slide).
    inertia_subtree : (C,) float
        ``I_sub`` (the diagonal of ``M``), kg·m² (kg); equals ``inertia`` off the
        support chains.
    kp : (C,) float
        N·m/rad (N/m for a slide).
    kd : (C,) float
        N·m·s/rad (N·s/m).
    budget : (C,) float
        Largest |torque| (N·m, N), > 0.
    budget_source : tuple of C str
        ``"given"``, ``"model actuatorfrcrange"`` or ``"mass rule"``.
    support : (C,) bool
        Whether the dof is on a support chain (see the module docstring).
    omega : float
        Natural frequency, rad/s.
    zeta : float
        Damping ratio.
    """

    dofs: NDArray[np.int64]
    names: tuple[str, ...]
    inertia: NDArray[np.float64]
    inertia_subtree: NDArray[np.float64]
    kp: NDArray[np.float64]
    kd: NDArray[np.float64]
    budget: NDArray[np.float64]
    budget_source: tuple[str, ...]
    support: NDArray[np.bool_]
    omega: float
    zeta: float

    def __post_init__(self) -> None:
        c = len(self.dofs)
        for name in ("inertia", "inertia_subtree", "kp", "kd", "budget"):
            a = np.asarray(getattr(self, name), dtype=np.float64)
            if a.shape != (c,) or not np.all(np.isfinite(a)) or np.any(a < 0):
                raise InputError(f"JointGains.{name} must be ({c},) finite and >= 0")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        sup = np.asarray(self.support, dtype=bool)
        if sup.shape != (c,):
            raise InputError(f"JointGains.support must be ({c},)")
        sup.setflags(write=False)
        object.__setattr__(self, "support", sup)
        if len(self.names) != c or len(self.budget_source) != c:
            raise InputError("JointGains.names and budget_source need one entry per dof")


def actuated_dofs(model: mujoco.MjModel) -> NDArray[np.int64]:
    """Dof indices of every hinge, slide and ball joint (the free joints excluded)."""
    dofs = [
        i
        for i in range(model.nv)
        if model.jnt_type[model.dof_jntid[i]] != mujoco.mjtJoint.mjJNT_FREE
    ]
    return np.asarray(dofs, dtype=np.int64)


def dof_names(model: mujoco.MjModel, dofs: ArrayLike) -> tuple[str, ...]:
    """Readable names of dofs: the joint's name, with ``:x|y|z`` for ball components."""
    out = []
    for i in np.asarray(dofs, dtype=np.int64):
        j = int(model.dof_jntid[i])
        name = model.joint(j).name or f"joint{j}"
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
            name = f"{name}:{'xyz'[int(i) - int(model.jnt_dofadr[j])]}"
        out.append(name)
    return tuple(out)


def default_frequency(scale: float) -> float:
    """``OMEGA_FROUDE · √(g / scale)``, rad/s, for a character of ``scale`` m."""
    if not (math.isfinite(scale) and scale > 0):
        raise InputError(f"scale must be > 0 and finite, got {scale}")
    return OMEGA_FROUDE * math.sqrt(G / scale)


def _subtree_mask(model: mujoco.MjModel, body: int) -> NDArray[np.bool_]:
    # Bodies are stored parents first, so one forward sweep marks the subtree.
    inside = np.zeros(model.nbody, dtype=bool)
    inside[body] = True
    for b in range(body + 1, model.nbody):
        if inside[model.body_parentid[b]]:
            inside[b] = True
    return inside


def support_dofs(model: mujoco.MjModel, contact_bodies: ArrayLike) -> NDArray[np.bool_]:
    """(nv,) whether each dof's joint body is a contact body or one of its ancestors."""
    chain = np.zeros(model.nbody, dtype=bool)
    for start in np.asarray(contact_bodies, dtype=np.int64).ravel().tolist():
        b = int(start)
        while b > 0:
            chain[b] = True
            b = int(model.body_parentid[b])
    return chain[model.jnt_bodyid[model.dof_jntid]]


def _reach(model: mujoco.MjModel, data: mujoco.MjData, jnt: int) -> float:
    """Largest distance from joint ``jnt``'s anchor to its subtree's bodies and geoms."""
    anchor = data.xanchor[jnt]
    reach = 0.0
    for b in np.flatnonzero(_subtree_mask(model, int(model.jnt_bodyid[jnt]))):
        reach = max(reach, float(np.linalg.norm(data.xipos[b] - anchor)))
        g0, n = int(model.body_geomadr[b]), int(model.body_geomnum[b])
        for g in range(g0, g0 + max(n, 0)):
            d = float(np.linalg.norm(data.geom_xpos[g] - anchor)) + float(model.geom_rbound[g])
            reach = max(reach, d)
    return reach


def _dof_axis(model: mujoco.MjModel, data: mujoco.MjData, dof: int) -> NDArray[np.float64]:
    """World direction of a hinge, slide or ball dof (ball dofs: the body's local axes)."""
    j = int(model.dof_jntid[dof])
    if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_BALL):
        R = data.xmat[model.jnt_bodyid[j]].reshape(3, 3)
        return R[:, dof - int(model.jnt_dofadr[j])].copy()
    return data.xaxis[j].copy()


def _rest_inertia(
    model: mujoco.MjModel, data: mujoco.MjData, dofs: NDArray[np.int64], outside: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """(D,) inertia of the bodies ``outside[d]`` (D, nbody) about each dof's axis (their
    mass for a slide), at the configuration in ``data``."""
    jnt = model.dof_jntid[dofs]
    axes = np.array([_dof_axis(model, data, int(i)) for i in dofs]).reshape(-1, 3)
    c = data.xipos[None] - data.xanchor[jnt][:, None]  # (D, nbody, 3)
    along = np.einsum("dbi,di->db", c, axes)
    # Point masses: m·(distance to the axis)²; rotational inertia: aᵀ R diag(I) Rᵀ a.
    perp2 = np.einsum("dbi,dbi->db", c, c) - along**2
    R = data.ximat.reshape(-1, 3, 3)
    a_local = np.einsum("bij,di->dbj", R, axes)
    own = np.einsum("dbj,bj->db", a_local**2, model.body_inertia)
    w = outside * model.body_mass[None]
    rot = (w * perp2).sum(axis=1) + (outside * own).sum(axis=1)
    slide = model.jnt_type[jnt] == int(mujoco.mjtJoint.mjJNT_SLIDE)
    return np.where(slide, w.sum(axis=1), rot)


def joint_gains(
    model: mujoco.MjModel,
    qpos_ref: ArrayLike | None = None,
    *,
    omega: float | None = None,
    zeta: float = 1.0,
    scale: float | None = None,
    torque_limits: Mapping[str, float] | None = None,
    contact_bodies: ArrayLike | None = None,
) -> JointGains:
    """Gains and budgets of every actuated dof of ``model`` (rules in the module doc).

    Parameters
    ----------
    model : MjModel
    qpos_ref : (T, nq) or (nq,), optional
        Reference configurations for the inertia (default ``qpos0``).
    omega : float, optional
        Natural frequency, rad/s (default :func:`default_frequency` of ``scale``).
    zeta : float
        Damping ratio (> 0).
    scale : float, optional
        Character scale, m (default :func:`act_phys.checks.model_scale`).
    torque_limits : mapping joint name → N·m (N for a slide), optional
        Budgets that override the model's and the mass rule's.
    contact_bodies : body ids, optional
        Ground-contact bodies whose chains are support chains (default:
        :func:`act_phys.checks.contact.resolve_contact_bodies`).
    """
    from act_phys.checks.base import model_scale
    from act_phys.checks.contact import resolve_contact_bodies

    if qpos_ref is None:
        q = np.asarray(model.qpos0, dtype=np.float64)[None]
    else:
        q = np.asarray(qpos_ref, dtype=np.float64)
        q = q[None] if q.ndim == 1 else q
    if q.ndim != 2 or q.shape[1] != model.nq or len(q) == 0:
        raise InputError(f"qpos_ref must be (T, {model.nq}), got {q.shape}")
    if not (math.isfinite(zeta) and zeta > 0):
        raise InputError(f"zeta must be > 0, got {zeta}")
    s = float(scale) if scale is not None else model_scale(model)
    w = float(omega) if omega is not None else default_frequency(s)
    if not (math.isfinite(w) and w > 0):
        raise InputError(f"omega must be > 0 rad/s, got {omega}")
    if contact_bodies is None:
        contact_bodies = resolve_contact_bodies(model)[0]

    dofs = actuated_dofs(model)
    names = dof_names(model, dofs)
    # A fixed-base model never carries itself through ground contact.
    floating = any(
        int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE) for j in range(model.njnt)
    )
    support = support_dofs(model, contact_bodies)[dofs] & floating
    limits = dict(torque_limits or {})
    known = {model.joint(j).name for j in range(model.njnt)}
    unknown = sorted(set(limits) - known)
    if unknown:
        raise InputError(
            f"torque_limits names joints the model lacks: {unknown}; joints: {sorted(known)}"
        )

    # Bodies outside each support dof's subtree (the world excluded).
    sup_idx = np.flatnonzero(support)
    outside = np.zeros((len(sup_idx), model.nbody), dtype=bool)
    for r, c in enumerate(sup_idx.tolist()):
        outside[r] = ~_subtree_mask(model, int(model.jnt_bodyid[model.dof_jntid[dofs[c]]]))
    outside[:, 0] = False

    data = mujoco.MjData(model)
    frames = np.unique(np.linspace(0, len(q) - 1, min(len(q), _INERTIA_FRAMES)).round().astype(int))
    diag = np.empty((len(frames), len(dofs)))
    rest = np.zeros((len(frames), len(dofs)))
    M = np.zeros((model.nv, model.nv))
    for n, t in enumerate(frames):
        data.qpos[:] = q[t]
        mujoco.mj_fwdPosition(model, data)
        mujoco.mj_fullM(model, data, M)
        diag[n] = np.diag(M)[dofs]
        if len(sup_idx):
            rest[n, sup_idx] = _rest_inertia(model, data, dofs[sup_idx], outside)
    inertia_sub = np.maximum(np.median(diag, axis=0), 1e-12)
    inertia = np.maximum(np.median(np.maximum(diag, rest), axis=0), 1e-12)
    kp = inertia * w**2
    kd = 2.0 * zeta * inertia * w

    data.qpos[:] = q[0]
    mujoco.mj_fwdPosition(model, data)
    total = float(model.body_subtreemass[0])
    budget = np.empty(len(dofs))
    source = []
    for k, i in enumerate(dofs.tolist()):
        j = int(model.dof_jntid[i])
        jname = model.joint(j).name
        if jname in limits:
            budget[k], src = float(limits[jname]), "given"
        elif model.jnt_actfrclimited[j] and np.abs(model.jnt_actfrcrange[j]).max() > 0:
            budget[k] = float(np.abs(model.jnt_actfrcrange[j]).max())
            src = "model actuatorfrcrange"
        else:
            m_sub = float(model.body_subtreemass[model.jnt_bodyid[j]])
            share = SUPPORT_SHARE if support[k] else C_BODY
            load = G * (C_SUBTREE * m_sub + share * total)
            if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_SLIDE):
                budget[k] = load
            else:
                budget[k] = load * max(_reach(model, data, j), 1e-6)
            src = "mass rule"
        source.append(src)
    return JointGains(
        dofs=dofs,
        names=names,
        inertia=inertia,
        inertia_subtree=inertia_sub,
        kp=kp,
        kd=kd,
        budget=budget,
        budget_source=tuple(source),
        support=support,
        omega=w,
        zeta=float(zeta),
    )
