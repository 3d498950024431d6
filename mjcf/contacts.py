"""Contact-body detection: which bodies carry the character's ground contact.

A body's *clearance* in a pose is the height of its lowest point above the ground. The
points are the mesh vertices the body dominates when there is a skinned mesh (the skin
is what touches the ground; capsules fitted to it can bulge below it), otherwise its
geometry (capsule cap centres minus the radius).

The tolerance is ``tol = 0.05 × max(scale, extent / 4)``: the larger of the scale and a
quarter of the rest extent, so a long, low character (a snake, whose head chain can
pass for a short leg) gets a tolerance that fits its length.

- **Rest**: the ground is the rest pose's lowest point, except when that point lies
  less than ``tol`` below z = 0: then the floor is z = 0 and the point pokes through it
  (glTF assets are authored on a floor, and a snake's mouth may dip into it). BVH rest
  poses hang far below the root; characters built floating rest on their lowest point.
- **Motions**: the ground of a clip is z = 0 unless the clip goes clearly below it (the
  5th percentile of its per-frame lowest point is below ``−tol``; then that level). A
  body's *near-ground fraction* is the mean over clips (each clip weighs the same,
  whatever its length) of the share of its frames (up to :data:`MAX_FRAMES` evenly
  sampled) in which the body's clearance is within its tolerance.
- A body that is not an end effector (see below) must come closer: its tolerance is
  ``0.5 × tol`` (a torso touching down is unusual; a spider's abdomen hanging 2 cm
  above the ground is not touching it).
- A body is a contact body when

  - it is an **end effector** (a leaf, or within two joints of one) and it is within
    ``tol`` at rest or near the ground in at least 20 % of frames; or
  - it is any other body and it is within its tolerance at rest and (without
    reference motions, or) near the ground in at least 20 % of frames, or near the
    ground in at least 50 % of frames (a snake's belly).

- **Name hints** (:data:`act_phys.skeleton.FOOT_HINTS`: foot, toe, hoof, paw, claw,
  ...) break ties: a hinted body gets 1.5 × the tolerance and half the frame fractions.
- **End effectors first**: a candidate is dropped when one of its descendants is also a
  candidate, sits lower at rest by more than ``0.25 × tol`` and is at least as often near
  the ground (a shin capsule that reaches down beside the foot is not what touches).
- When nothing qualifies, the bodies lowest at rest (within ``0.25 × tol`` of the
  lowest) are the contact bodies.
- An explicit list overrides all of this.

The result is ordered leaves first, then other end effectors, then by rest clearance.
Each contact body gets a *contact point* in its own frame: the mean of its lowest points
at rest (those within ``0.25 × tol`` of its lowest), i.e. the sole of a foot, the tip
of a hoof, the middle of a snake segment's underside.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from act_phys.asset import SkinnedAsset
from act_phys.errors import InputError
from act_phys.motion import Motion
from act_phys.skeleton import FOOT_HINTS, Skeleton
from mjcf.geometry import Geometry

__all__ = ["CONTACT_TOL", "ContactBody", "contact_tolerance", "detect_contact_bodies"]

#: Height tolerance of ground contact, relative to max(scale, extent / 4).
CONTACT_TOL = 0.05
#: Near-ground frame fraction that makes a body a contact body (see module docstring).
FRACTION_NEAR = 0.2
FRACTION_ALWAYS = 0.5
#: Frames sampled per reference motion (evenly) to keep detection fast on long clips.
MAX_FRAMES = 600
#: Mesh vertices kept per body for detection (the lowest ones at rest are always kept).
MAX_POINTS = 96


@dataclass(frozen=True)
class ContactBody:
    """A detected (or given) contact body: skeleton joint ``index``, MuJoCo body
    ``name``, ``point`` (3,) m in the body frame, and the evidence."""

    index: int
    name: str
    point: NDArray[np.float64]
    reason: str
    rest_clearance: float
    near_ground_fraction: float | None

    def to_dict(self) -> dict[str, object]:
        return {
            "body": self.name,
            "reason": self.reason,
            "rest_clearance_m": self.rest_clearance,
            "near_ground_fraction": self.near_ground_fraction,
            "point": [float(x) for x in self.point],
        }


def contact_tolerance(skeleton: Skeleton) -> float:
    """Contact height tolerance of ``skeleton``, m (module docstring)."""
    return CONTACT_TOL * max(skeleton.scale, 0.25 * skeleton.extent)


def _samples(
    skeleton: Skeleton, geometry: Geometry, asset: SkinnedAsset | None
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Per body: points (N, 3) in the body frame and their radii (N,)."""
    J = skeleton.num_joints
    R, p = skeleton.rest_transforms()
    verts = None if asset is None else np.asarray(asset.mesh.vertices, dtype=np.float64)
    out = []
    for j in range(J):
        parts = geometry.of_body(j)
        if verts is not None:
            ids: NDArray[np.int64] = (
                np.unique(np.concatenate([pt.vertex_ids for pt in parts]))
                if parts
                else np.zeros(0, dtype=np.int64)
            )
            if len(ids):
                local = (verts[ids] - p[j]) @ R[j]
                if len(local) > MAX_POINTS:
                    # Keep the lowest at rest plus an even spread of the others.
                    order = np.argsort(verts[ids, 2])
                    keep = np.unique(
                        np.concatenate(
                            (
                                order[: MAX_POINTS // 2],
                                order[:: max(1, len(order) // (MAX_POINTS // 2))],
                            )
                        )
                    )
                    local = local[keep]
                out.append((local, np.zeros(len(local))))
                continue
        pts, rad = [], []
        for part in parts:
            a, r = part.sample_points()
            pts.append(a)
            rad.append(r)
        if pts:
            out.append((np.concatenate(pts), np.concatenate(rad)))
        else:
            out.append((np.zeros((0, 3)), np.zeros(0)))
    return out


def _lowest(
    R: NDArray[np.float64],
    p: NDArray[np.float64],
    samples: list[tuple[NDArray[np.float64], NDArray[np.float64]]],
) -> NDArray[np.float64]:
    """(T, J) height of each body's lowest point (NaN without points) for world
    rotations ``R (T, J, 3, 3)`` and positions ``p (T, J, 3)``."""
    T, J = p.shape[:2]
    out = np.full((T, J), np.nan)
    for j, (pts, rad) in enumerate(samples):
        if len(pts) == 0:
            continue
        z = np.einsum("tb,nb->tn", R[:, j, 2, :], pts) + p[:, j, 2:3]
        out[:, j] = (z - rad[None]).min(axis=1)
    return out


def _distal(skeleton: Skeleton) -> NDArray[np.bool_]:
    """Leaf bodies and bodies within two joints of a leaf."""
    J = skeleton.num_joints
    height = np.zeros(J, dtype=np.int64)  # longest path down to a leaf
    for j in range(J - 1, 0, -1):
        k = int(skeleton.parents[j])
        height[k] = max(height[k], height[j] + 1)
    return height <= 2


def _hinted(name: str) -> bool:
    n = name.lower()
    return any(h in n for h in FOOT_HINTS)


def _contact_point(
    R: NDArray[np.float64],
    p: NDArray[np.float64],
    pts: NDArray[np.float64],
    rad: NDArray[np.float64],
    flat_tol: float,
) -> NDArray[np.float64]:
    """Body-frame point under the lowest part of a body at rest."""
    if len(pts) == 0:
        return np.zeros(3)
    low = pts @ R.T + p
    low[:, 2] -= rad
    sel = low[:, 2] <= low[:, 2].min() + flat_tol
    c = low[sel].mean(axis=0)
    return R.T @ (c - p)


def detect_contact_bodies(
    skeleton: Skeleton,
    geometry: Geometry,
    motions: Sequence[Motion] = (),
    *,
    asset: SkinnedAsset | None = None,
    override: Sequence[str] | None = None,
    body_names: Sequence[str] | None = None,
) -> list[ContactBody]:
    """The bodies that carry ground contact (rules in the module docstring).

    ``override`` names joints (or their bodies, ``body_names``) to use instead of the
    detection; unknown names raise :class:`InputError` listing the valid ones.
    """
    J = skeleton.num_joints
    tol = contact_tolerance(skeleton)
    hint = np.array([_hinted(n) for n in skeleton.names])
    distal = _distal(skeleton)
    tol_j = tol * np.where(hint, 1.5, 1.0) * np.where(distal, 1.0, 0.5)
    samples = _samples(skeleton, geometry, asset)
    R0, p0 = skeleton.rest_transforms()
    rest_low = _lowest(R0[None], p0[None], samples)[0]
    has_pts = ~np.isnan(rest_low)
    z_low = float(np.nanmin(rest_low)) if has_pts.any() else float(p0[:, 2].min())
    ground0 = 0.0 if -tol <= z_low < 0.0 else z_low
    clearance = rest_low - ground0

    frac: NDArray[np.float64] | None = None
    if motions and has_pts.any():
        per_clip = []
        for m in motions:
            if m.num_frames == 0:
                continue
            step = max(1, int(np.ceil(m.num_frames / MAX_FRAMES)))
            mm = m.slice(0, None, step) if step > 1 else m
            R, p = mm.fk()
            low = _lowest(R, p, samples)
            p5 = float(np.percentile(np.nanmin(low, axis=1), 5))
            ground = 0.0 if p5 >= -tol else p5
            per_clip.append(np.mean((low - ground) <= tol_j[None], axis=0))  # NaN: False
        if per_clip:
            frac = np.mean(per_clip, axis=0)

    names = tuple(body_names) if body_names is not None else skeleton.names
    flat = 0.25 * tol

    def point(j: int) -> NDArray[np.float64]:
        return _contact_point(R0[j], p0[j], samples[j][0], samples[j][1], flat)

    def fraction(j: int) -> float | None:
        return None if frac is None else float(frac[j])

    if override is not None:
        lookup = {n: i for i, n in enumerate(skeleton.names)}
        lookup.update({n: i for i, n in enumerate(names)})
        out = []
        for n in override:
            if n not in lookup:
                raise InputError(
                    f"contact body {n!r} is not a joint of the skeleton; joints are "
                    f"{list(skeleton.names)}"
                )
            j = lookup[n]
            c = float(clearance[j]) if has_pts[j] else float("nan")
            out.append(ContactBody(j, names[j], point(j), "override", c, fraction(j)))
        return out

    chosen: list[ContactBody] = []
    for j in range(J):
        if not has_pts[j]:
            continue
        scale_f = 0.5 if hint[j] else 1.0
        at_rest = bool(clearance[j] <= tol_j[j])
        often = frac is not None and frac[j] >= FRACTION_NEAR * scale_f
        always = frac is not None and frac[j] >= FRACTION_ALWAYS * scale_f
        if distal[j]:
            ok = at_rest or often
        else:
            ok = (at_rest and (frac is None or often)) or always
        if not ok:
            continue
        why = []
        if at_rest:
            why.append(f"lowest at rest (clearance {clearance[j]:.3g} m <= {tol_j[j]:.3g} m)")
        if frac is not None and frac[j] > 0:
            why.append(f"near the ground in {100 * frac[j]:.0f}% of reference frames")
        why.append("end effector" if distal[j] else "not an end effector")
        if hint[j]:
            why.append("name hint")
        chosen.append(
            ContactBody(j, names[j], point(j), "; ".join(why), float(clearance[j]), fraction(j))
        )
    if not chosen and has_pts.any():
        # Nothing qualifies (a clip that never touches the ground): the character
        # still rests on its lowest bodies.
        lowest = float(np.nanmin(clearance))
        for jj in np.flatnonzero(has_pts & (clearance <= lowest + 0.25 * tol)):
            k = int(jj)
            chosen.append(
                ContactBody(
                    k,
                    names[k],
                    point(k),
                    f"fallback: lowest body at rest (clearance {clearance[k]:.3g} m)",
                    float(clearance[k]),
                    fraction(k),
                )
            )
    cand = {c.index for c in chosen}
    drop = set()
    for cb in chosen:
        a = cb.index
        for d in cand:
            if d == a or a not in skeleton.ancestors(d):
                continue
            lower = clearance[d] < clearance[a] - 0.25 * tol
            as_often = frac is None or frac[d] >= frac[a]
            if lower and as_often:
                drop.add(a)
                break
    chosen = [c for c in chosen if c.index not in drop]
    leaf = {j for j in range(J) if not skeleton.children[j]}
    chosen.sort(key=lambda c: (c.index not in leaf, not distal[c.index], c.rest_clearance, c.index))
    return chosen
