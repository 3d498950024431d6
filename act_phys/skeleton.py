"""The skeleton: a rooted tree of joints with rest offsets, for any topology.

Frames: each joint has a local frame; its rest ``offsets[j]`` is the position of joint
``j``'s origin in its parent's frame, in metres. The rest local rotation
``rest_rotations[j]`` (wxyz) is the rotation of joint ``j``'s frame relative to its
parent's in the rest pose (identity for BVH; glTF rigs usually carry one). World is
Z-up.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.errors import SkeletonError
from act_phys.rotations import EULER_ORDERS, quat_normalize, quat_to_matrix

__all__ = ["EndSite", "Skeleton", "SourceInfo"]

#: Name fragments that mark a joint as a foot, used as a tie-breaker wherever feet
#: must be guessed (leg detection here, contact bodies in mjcf).
FOOT_HINTS = (
    "foot",
    "toe",
    "hoof",
    "paw",
    "claw",
    "phalanx",
    "ashi",
    "ankle",
    "heel",
    "tarsus",
    "talon",
)


@dataclass(frozen=True)
class SourceInfo:
    """Where a skeleton came from and what conversion was applied on import.

    ``scale`` multiplies source units into metres; ``up`` is the source's up axis
    (``"Y"`` or ``"Z"``); ``unit`` is the guessed or given source unit name.
    """

    format: str = ""
    path: str = ""
    up: str = "Z"
    scale: float = 1.0
    unit: str = "m"
    scale_guessed: bool = False

    def to_dict(self) -> dict[str, object]:
        return {
            "format": self.format,
            "path": self.path,
            "up": self.up,
            "scale": self.scale,
            "unit": self.unit,
            "scale_guessed": self.scale_guessed,
        }


@dataclass(frozen=True)
class EndSite:
    """A named leaf point rigidly attached to joint ``parent`` at ``offset`` (m, parent frame)."""

    name: str
    parent: int
    offset: NDArray[np.float64]

    def __post_init__(self) -> None:
        off = np.asarray(self.offset, dtype=np.float64).reshape(-1)
        if off.shape != (3,) or not np.all(np.isfinite(off)):
            raise SkeletonError(f"end site {self.name!r}: offset must be 3 finite numbers")
        off.setflags(write=False)
        object.__setattr__(self, "offset", off)


def _frozen(a: NDArray) -> NDArray:
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A rooted joint tree, topologically sorted (root first, ``parents[0] == -1``).

    Parameters
    ----------
    names : sequence of str, length J
        Unique, non-empty joint names.
    parents : (J,) int
        Parent index of each joint; ``-1`` for the root only; ``parents[j] < j``.
    offsets : (J, 3) float
        Rest translation of each joint in its parent's frame, metres. The root's offset
        is its rest position in the world.
    rest_rotations : (J, 4) float, optional
        Rest local rotations, wxyz. Identity when omitted.
    end_sites : sequence of EndSite
        Leaf points (toe tips, beak, tail tip) attached to joints.
    rotation_orders : sequence of str, optional
        Per-joint Euler order of the source (e.g. ``"ZYX"`` from BVH channels); used for
        BVH writing and hinge-triple axes.
    source : SourceInfo
        The import's format, path, up axis and unit conversion.
    """

    names: tuple[str, ...]
    parents: NDArray[np.int64]
    offsets: NDArray[np.float64]
    rest_rotations: NDArray[np.float64] | None = None
    end_sites: tuple[EndSite, ...] = ()
    rotation_orders: tuple[str, ...] | None = None
    source: SourceInfo = field(default_factory=SourceInfo)

    def __post_init__(self) -> None:
        names = tuple(self.names)
        if len(names) == 0:
            raise SkeletonError("skeleton has no joints")
        for i, n in enumerate(names):
            if not isinstance(n, str) or not n.strip():
                raise SkeletonError(f"joint {i}: name must be a non-empty string, got {n!r}")
        seen: dict[str, int] = {}
        for i, n in enumerate(names):
            if n in seen:
                raise SkeletonError(f"duplicate joint name {n!r} (joints {seen[n]} and {i})")
            seen[n] = i
        J = len(names)
        parents = np.asarray(self.parents)
        if parents.shape != (J,) or not np.issubdtype(parents.dtype, np.integer):
            raise SkeletonError(f"parents must be {J} integers, got shape {parents.shape}")
        parents = parents.astype(np.int64)
        if parents[0] != -1:
            raise SkeletonError(f"joint {names[0]!r} (index 0) must be the root (parent -1)")
        for j in range(1, J):
            p = int(parents[j])
            if p == -1:
                raise SkeletonError(
                    f"joint {names[j]!r} has no parent: a skeleton has one root "
                    f"({names[0]!r}); this would make a forest"
                )
            if not 0 <= p < j:
                raise SkeletonError(
                    f"joint {names[j]!r} (index {j}) has parent index {p}: parents must "
                    "come before their children (use Skeleton.from_unsorted to sort)"
                )
        offsets = np.asarray(self.offsets, dtype=np.float64)
        if offsets.shape != (J, 3):
            raise SkeletonError(f"offsets must have shape ({J}, 3), got {offsets.shape}")
        bad = ~np.all(np.isfinite(offsets), axis=1)
        if np.any(bad):
            j = int(np.argmax(bad))
            raise SkeletonError(f"joint {names[j]!r}: offset is not finite ({offsets[j]})")
        rest = self.rest_rotations
        if rest is not None:
            rest = np.asarray(rest, dtype=np.float64)
            if rest.shape != (J, 4):
                raise SkeletonError(f"rest_rotations must have shape ({J}, 4), got {rest.shape}")
            norms = np.linalg.norm(rest, axis=1)
            badq = ~np.isfinite(norms) | (norms < 1e-8)
            if np.any(badq):
                j = int(np.argmax(badq))
                raise SkeletonError(f"joint {names[j]!r}: rest rotation is not a rotation")
            rest = _frozen(quat_normalize(rest))
        sites = tuple(self.end_sites)
        for s in sites:
            if not isinstance(s, EndSite):
                raise SkeletonError(f"end_sites must be EndSite objects, got {type(s).__name__}")
            if not 0 <= s.parent < J:
                raise SkeletonError(f"end site {s.name!r}: parent index {s.parent} out of range")
        site_names = [s.name for s in sites]
        if len(set(site_names)) != len(site_names):
            dup = next(n for n in site_names if site_names.count(n) > 1)
            raise SkeletonError(f"duplicate end site name {dup!r}")
        orders = self.rotation_orders
        if orders is not None:
            orders = tuple(o.upper() for o in orders)
            if len(orders) != J:
                raise SkeletonError(f"rotation_orders must have {J} entries, got {len(orders)}")
            for j, o in enumerate(orders):
                if o not in EULER_ORDERS:
                    raise SkeletonError(f"joint {names[j]!r}: unknown rotation order {o!r}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", _frozen(parents))
        object.__setattr__(self, "offsets", _frozen(offsets))
        object.__setattr__(self, "rest_rotations", rest)
        object.__setattr__(self, "end_sites", sites)
        object.__setattr__(self, "rotation_orders", orders)

    # ------------------------------------------------------------------ construction

    @classmethod
    def from_unsorted(
        cls,
        names: Sequence[str],
        parents: Sequence[int] | NDArray,
        offsets: ArrayLike,
        *,
        rest_rotations: ArrayLike | None = None,
        end_sites: Sequence[tuple[str, int, ArrayLike]] = (),
        rotation_orders: Sequence[str] | None = None,
        source: SourceInfo | None = None,
    ) -> Skeleton:
        """Build from joints in any order: sorts them root-first (depth-first, input
        order among siblings). ``end_sites`` parents index the *input* order.

        Raises :class:`SkeletonError` naming a joint on a cycle, a second root, or a
        parent index out of range.
        """
        names = list(names)
        J = len(names)
        par = [int(p) for p in parents]
        if len(par) != J:
            raise SkeletonError(f"{J} names but {len(par)} parents")
        if J == 0:
            raise SkeletonError("skeleton has no joints")
        for j, p in enumerate(par):
            if p < -1 or p >= J:
                raise SkeletonError(f"joint {names[j]!r}: parent index {p} out of range")
            if p == j:
                raise SkeletonError(f"joint {names[j]!r} is its own parent (a cycle)")
        roots = [j for j, p in enumerate(par) if p == -1]
        # Walk up from each joint: a walk that revisits a joint is a cycle.
        for j in range(J):
            seen = set()
            k = j
            while k != -1:
                if k in seen:
                    raise SkeletonError(f"joint {names[k]!r} lies on a parent cycle")
                seen.add(k)
                k = par[k]
        if len(roots) != 1:
            raise SkeletonError(
                f"a skeleton has exactly one root; found {len(roots)}: {[names[r] for r in roots]}"
            )
        children: list[list[int]] = [[] for _ in range(J)]
        for j, p in enumerate(par):
            if p >= 0:
                children[p].append(j)
        order: list[int] = []
        stack = [roots[0]]
        while stack:
            j = stack.pop()
            order.append(j)
            stack.extend(reversed(children[j]))
        new_index = {old: new for new, old in enumerate(order)}
        offs = np.asarray(offsets, dtype=np.float64)
        if offs.shape != (J, 3):
            raise SkeletonError(f"offsets must have shape ({J}, 3), got {offs.shape}")
        rest = None
        if rest_rotations is not None:
            rest = np.asarray(rest_rotations, dtype=np.float64)[order]
        return cls(
            names=tuple(names[o] for o in order),
            parents=np.array([-1 if par[o] < 0 else new_index[par[o]] for o in order]),
            offsets=offs[order],
            rest_rotations=rest,
            end_sites=tuple(EndSite(n, new_index[int(p)], np.asarray(o)) for n, p, o in end_sites),
            rotation_orders=None
            if rotation_orders is None
            else [rotation_orders[o] for o in order],
            source=source or SourceInfo(),
        )

    # ------------------------------------------------------------------ basic queries

    @property
    def num_joints(self) -> int:
        return len(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of joint ``name``; raises SkeletonError listing the joints otherwise."""
        try:
            return self._index[name]
        except KeyError:
            raise SkeletonError(
                f"joint {name!r} does not exist; joints are: {list(self.names)}"
            ) from None

    @cached_property
    def _index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.names)}

    @cached_property
    def children(self) -> tuple[tuple[int, ...], ...]:
        """Children of each joint, in index order."""
        ch: list[list[int]] = [[] for _ in self.names]
        for j in range(1, self.num_joints):
            ch[int(self.parents[j])].append(j)
        return tuple(tuple(c) for c in ch)

    @cached_property
    def depth(self) -> NDArray[np.int64]:
        """(J,) number of edges from the root."""
        d = np.zeros(self.num_joints, dtype=np.int64)
        for j in range(1, self.num_joints):
            d[j] = d[self.parents[j]] + 1
        d.setflags(write=False)
        return d

    @cached_property
    def depth_levels(self) -> tuple[tuple[NDArray[np.int64], NDArray[np.int64]], ...]:
        """Non-root joints grouped by depth: ``(joints, their parents)`` per level,
        shallowest first, for kinematics batched over independent joints."""
        out = []
        for d in range(1, int(self.depth.max()) + 1 if self.num_joints > 1 else 1):
            idx = np.flatnonzero(self.depth == d)
            out.append((idx, self.parents[idx]))
        return tuple(out)

    @cached_property
    def leaves(self) -> tuple[int, ...]:
        """Joints without child joints."""
        return tuple(j for j, c in enumerate(self.children) if not c)

    @cached_property
    def chains(self) -> tuple[tuple[int, ...], ...]:
        """Kinematic chains: maximal paths that start at the root or a branch joint
        (more than one child) and run down to a leaf or the next branch joint. Each
        chain lists its start joint first."""
        out: list[tuple[int, ...]] = []
        starts = [0] + [j for j, c in enumerate(self.children) if len(c) > 1 and j != 0]
        for s in starts:
            for c in self.children[s]:
                chain = [s, c]
                while len(self.children[chain[-1]]) == 1:
                    chain.append(self.children[chain[-1]][0])
                out.append(tuple(chain))
        return tuple(out)

    def ancestors(self, j: int) -> tuple[int, ...]:
        """Ancestors of joint ``j`` from its parent up to the root."""
        out = []
        p = int(self.parents[j])
        while p >= 0:
            out.append(p)
            p = int(self.parents[p])
        return tuple(out)

    @cached_property
    def bone_lengths(self) -> NDArray[np.float64]:
        """(J,) length of each joint's offset from its parent, m (root: 0)."""
        b = np.linalg.norm(self.offsets, axis=1)
        b[0] = 0.0
        b.setflags(write=False)
        return b

    @property
    def end_site_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.end_sites)

    @cached_property
    def rest_local_rotations(self) -> NDArray[np.float64]:
        """(J, 4) rest local rotations, identity where none were given."""
        if self.rest_rotations is not None:
            return self.rest_rotations
        q = np.zeros((self.num_joints, 4))
        q[:, 0] = 1.0
        q.setflags(write=False)
        return q

    # ------------------------------------------------------------------ rest pose

    def rest_transforms(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World rotations (J, 3, 3) and positions (J, 3) of the rest pose (root at its offset)."""
        R_local = quat_to_matrix(self.rest_local_rotations)
        R = np.empty((self.num_joints, 3, 3))
        p = np.empty((self.num_joints, 3))
        R[0] = R_local[0]
        p[0] = self.offsets[0]
        for j in range(1, self.num_joints):
            k = int(self.parents[j])
            R[j] = R[k] @ R_local[j]
            p[j] = p[k] + R[k] @ self.offsets[j]
        return R, p

    @cached_property
    def rest_positions(self) -> NDArray[np.float64]:
        """(J, 3) world joint positions of the rest pose, m."""
        p = self.rest_transforms()[1]
        p.setflags(write=False)
        return p

    @cached_property
    def rest_end_site_positions(self) -> NDArray[np.float64]:
        """(E, 3) world end-site positions of the rest pose, m."""
        R, p = self.rest_transforms()
        out = np.array([p[s.parent] + R[s.parent] @ s.offset for s in self.end_sites])
        out = out.reshape(-1, 3)
        out.setflags(write=False)
        return out

    def _all_rest_points(self) -> NDArray[np.float64]:
        return np.concatenate((self.rest_positions, self.rest_end_site_positions), axis=0)

    # ------------------------------------------------------------------ scale

    @cached_property
    def height(self) -> float:
        """Rest-pose extent along world Z (up), m, end sites included."""
        z = self._all_rest_points()[:, 2]
        return float(z.max() - z.min())

    @cached_property
    def extent(self) -> float:
        """Largest side of the rest pose's axis-aligned bounding box, m."""
        pts = self._all_rest_points()
        return float(np.max(pts.max(axis=0) - pts.min(axis=0)))

    @cached_property
    def legs(self) -> tuple[tuple[int, ...], ...]:
        """Leg chains: paths from a branch joint (or the root) down to a leaf whose
        rest position lies in the lowest 15 % of the rest height, and whose drop along Z
        is at least a quarter of the rest height and 40 % of the chain's bone length;
        fewer than two such chains count as none. Empty for a snake or a fish."""
        if self.height <= 1e-9:
            return ()
        pts = self.rest_positions
        zmin = float(self._all_rest_points()[:, 2].min())
        out: list[tuple[int, ...]] = []
        for leaf in self.leaves:
            if pts[leaf, 2] - zmin > 0.15 * self.height:
                continue
            chain = [leaf]
            j = leaf
            while j != 0 and len(self.children[int(self.parents[j])]) == 1:
                j = int(self.parents[j])
                chain.append(j)
            if j != 0:
                chain.append(int(self.parents[j]))
            top = chain[-1]
            drop = pts[top, 2] - pts[leaf, 2]
            length = float(sum(self.bone_lengths[j] for j in chain[:-1]))
            # A leg hangs down: its drop is a good part of its length. A snake's tail
            # running from a raised head to the ground is long and flat, not a leg.
            if drop >= 0.25 * self.height and drop >= 0.4 * length:
                out.append(tuple(reversed(chain)))
        # Legs come in sets: a single hanging chain is a jaw, a tail or a trunk.
        return tuple(out) if len(out) >= 2 else ()

    @cached_property
    def leg_length(self) -> float | None:
        """Median rest-pose drop along Z from each leg chain's top joint to its lowest
        point (the leaf joint or its end sites), m; ``None`` without legs.

        The vertical drop, not the sum of bones, because the height of the body above
        its feet is what ground thresholds scale with (a bird's folded leg or a human's
        horizontal toe bone would inflate a bone sum)."""
        legs = self.legs
        if not legs:
            return None
        pts = self.rest_positions
        site_z: dict[int, float] = {}
        for s, pos in zip(self.end_sites, self.rest_end_site_positions, strict=True):
            site_z[s.parent] = min(site_z.get(s.parent, np.inf), float(pos[2]))
        drops = [
            float(pts[chain[0], 2] - min(pts[chain[-1], 2], site_z.get(chain[-1], np.inf)))
            for chain in legs
        ]
        return float(np.median(drops))

    @cached_property
    def scale(self) -> float:
        """Characteristic body size, m: the leg length where legs exist, otherwise the
        larger of the rest height and a quarter of the rest extent (a snake lies flat, so
        its height alone would be its thickness). Thresholds elsewhere are relative to it.
        Never below 1 mm."""
        leg = self.leg_length
        if leg is not None and leg > 0:
            return max(leg, 1e-3)
        return max(self.height, 0.25 * self.extent, 1e-3)

    # ------------------------------------------------------------------ transforms

    def scaled(self, factor: float) -> Skeleton:
        """The same skeleton with every length multiplied by ``factor``."""
        from dataclasses import replace

        if not np.isfinite(factor) or factor <= 0:
            raise SkeletonError(f"scale factor must be positive and finite, got {factor}")
        return replace(
            self,
            offsets=self.offsets * factor,
            end_sites=tuple(EndSite(s.name, s.parent, s.offset * factor) for s in self.end_sites),
        )

    def summary(self) -> dict[str, object]:
        """Plain-dict description for ``inspect`` and reports."""
        return {
            "joints": self.num_joints,
            "end_sites": len(self.end_sites),
            "height_m": self.height,
            "extent_m": self.extent,
            "leg_length_m": self.leg_length,
            "scale_m": self.scale,
            "legs": len(self.legs),
            "max_depth": int(self.depth.max()),
        }

    def __repr__(self) -> str:
        return (
            f"Skeleton({self.num_joints} joints, {len(self.end_sites)} end sites, "
            f"root={self.names[0]!r}, height={self.height:.3f} m)"
        )
