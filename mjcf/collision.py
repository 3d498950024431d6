"""Collision filtering: the rest pose and the reference motions are collision-free.

MuJoCo already ignores contacts between a body and its parent (``filterparent``) and
within a body. Bones that meet at a joint also overlap between siblings (two thighs and
the spine at the hips) and between grandparent and grandchild in short chains; such
pairs would push against each other in the rest pose. The builder finds every body
pair whose geoms touch at rest — with a small margin, :data:`REST_MARGIN` × scale, so
pairs that merely graze do not chatter — and excludes it (``<contact><exclude>``).

Reference motions (clean ground truth, e.g. every clip of an asset) say what else may
touch: capsules are a coarse stand-in for the skin, and where the animation folds a
leg against the belly or a jaw against the neck, the capsules overlap although the
skin does not. :func:`reference_overlaps` finds every pair that is in contact in any
frame of the references (every frame up to :data:`MAX_REFERENCE_FRAMES` per motion,
evenly subsampled beyond) and the builder excludes it too, so the references score
zero self-penetration by construction. Pairs that never touch in the references stay
collidable: a limb driven into the body where the references never put it is found.
A pair counts from any contact at all (depth > 0): the self-penetration check reports
the deepest contact of any depth, so a pair left to graze by 0.5 mm would make a clean
clip score 0.5 mm.

Contacts with the world (the floor) are not self-contacts and are never excluded.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "MAX_REFERENCE_FRAMES",
    "REST_MARGIN",
    "ExcludedPair",
    "reference_overlaps",
    "rest_overlaps",
    "self_contacts",
]

#: Margin within which a rest-pose pair counts as overlapping, relative to scale.
REST_MARGIN = 0.01
#: Frames of each reference motion searched for overlaps (evenly subsampled beyond).
MAX_REFERENCE_FRAMES = 5000


@dataclass(frozen=True)
class ExcludedPair:
    """Two bodies whose collisions are disabled, and why."""

    body1: str
    body2: str
    reason: str
    distance: float

    def to_dict(self) -> dict[str, object]:
        return {
            "body1": self.body1,
            "body2": self.body2,
            "reason": self.reason,
            "distance_m": self.distance,
        }


def self_contacts(
    model: mujoco.MjModel, qpos: NDArray[np.float64] | None = None, *, margin: float = 0.0
) -> list[tuple[int, int, float]]:
    """Contacts between two non-world bodies at ``qpos`` (default ``qpos0``):
    ``(body1, body2, distance)`` with ``body1 < body2``, distance < 0 for penetration.

    ``margin`` (m) temporarily widens every geom's margin, so near pairs count too.
    """
    m = model
    saved = None
    if margin > 0:
        saved = m.geom_margin.copy()
        m.geom_margin[:] = np.maximum(m.geom_margin, margin)
    try:
        d = mujoco.MjData(m)
        d.qpos[:] = m.qpos0 if qpos is None else qpos
        mujoco.mj_fwdPosition(m, d)
        out = []
        for i in range(d.ncon):
            c = d.contact[i]
            b1 = int(m.geom_bodyid[c.geom[0]])
            b2 = int(m.geom_bodyid[c.geom[1]])
            if b1 == 0 or b2 == 0:
                continue
            out.append((min(b1, b2), max(b1, b2), float(c.dist)))
        return out
    finally:
        if saved is not None:
            m.geom_margin[:] = saved


def rest_overlaps(model: mujoco.MjModel, scale: float) -> list[ExcludedPair]:
    """Body pairs that touch (within ``REST_MARGIN × scale``) at ``qpos0``, the rest
    pose, sorted by body id; one entry per pair with its smallest distance."""
    margin = REST_MARGIN * scale
    best: dict[tuple[int, int], float] = {}
    for b1, b2, dist in self_contacts(model, margin=margin):
        key = (b1, b2)
        best[key] = min(best.get(key, np.inf), dist)
    out = []
    for (b1, b2), dist in sorted(best.items()):
        why = "overlap at rest" if dist < 0 else f"within {margin:.3g} m at rest"
        out.append(ExcludedPair(model.body(b1).name, model.body(b2).name, why, dist))
    return out


def reference_overlaps(
    model: mujoco.MjModel,
    qpos: Sequence[tuple[str, NDArray[np.float64]]],
    *,
    max_frames: int = MAX_REFERENCE_FRAMES,
) -> list[ExcludedPair]:
    """Body pairs in contact in any frame of the reference trajectories, sorted by
    body id; one entry per pair, with the motion of its deepest overlap as the reason
    and that depth as ``distance`` (m, negative).

    Parameters
    ----------
    model : the model with the filters found so far (rest-pose excludes)
    qpos : (name, (T, nq) qpos) per reference motion
    max_frames : frames searched per motion (evenly subsampled beyond)
    """
    m = model
    d = mujoco.MjData(m)
    best: dict[tuple[int, int], tuple[float, str]] = {}
    for name, q in qpos:
        q = np.asarray(q, dtype=np.float64)
        step = max(1, int(np.ceil(len(q) / max_frames)))
        for t in range(0, len(q), step):
            d.qpos[:] = q[t]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_collision(m, d)
            for i in range(d.ncon):
                c = d.contact[i]
                b1 = int(m.geom_bodyid[c.geom[0]])
                b2 = int(m.geom_bodyid[c.geom[1]])
                if b1 == 0 or b2 == 0:
                    continue
                key = (min(b1, b2), max(b1, b2))
                dist = float(c.dist)
                if key not in best or dist < best[key][0]:
                    best[key] = (dist, name)
    return [
        ExcludedPair(
            m.body(b1).name, m.body(b2).name, f"overlaps in reference motion {name!r}", dist
        )
        for (b1, b2), (dist, name) in sorted(best.items())
    ]
