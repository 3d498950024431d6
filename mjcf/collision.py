"""Collision filtering: make the rest pose collision-free by construction.

MuJoCo already ignores contacts between a body and its parent (``filterparent``) and
within a body. Bones that meet at a joint also overlap between siblings (two thighs and
the spine at the hips) and between grandparent and grandchild in short chains; such
pairs would push against each other in the rest pose. The builder finds every body
pair whose geoms touch at rest — with a small margin, :data:`REST_MARGIN` × scale, so
pairs that merely graze do not chatter — and excludes it (``<contact><exclude>``).
Contacts with the world (the floor) are not self-contacts and are never excluded.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

__all__ = ["REST_MARGIN", "ExcludedPair", "rest_overlaps", "self_contacts"]

#: Margin within which a rest-pose pair counts as overlapping, relative to scale.
REST_MARGIN = 0.01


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
