"""Propose a retargeting map from names and tree structure (``act-phys retarget --auto-map``).

:func:`propose_mapping` looks at a source skeleton and a robot model and writes the
:class:`~retarget.mapping.Mapping` a person would: pelvis or trunk, hips, knees,
ankles and toes (feet for a quadruped), chest, shoulders, elbows and wrists, head,
with the robot's foot bodies and the source points deciding their contacts.

How parts are found
-------------------
Sides
    By name first (:func:`side_of`: ``Left``/``Right`` words, ``L``/``R`` tokens as
    prefixes or suffixes — ``LeftUpLeg``, ``LHipJoint``, ``Ear_L``, ``front_humerus_l``,
    ``left_knee_link`` — and quadruped-robot codes ``FL``/``RR``/``LH``); by the sign of
    the lateral coordinate at rest (source) or at the reference pose (robot) when names
    say nothing. The robot's left is ``up × forward``.
Legs
    Source: :attr:`act_phys.skeleton.Skeleton.legs` (chains hanging to the floor).
    Robot: chains from the floating base to each *foot body*, a body whose collision
    geometry touches the floor at the reference pose (the deepest such body of its
    branch). Front/back by name (``front``, ``back``, ``hind``, ``F``/``R`` codes), else
    by the forward coordinate of the leg's top.
Joints of a limb
    The middle joint (knee, elbow) by name (``knee``, ``calf``, ``shin``, ``Leg`` without
    ``Up``, ``lower``; ``elbow``, ``forearm``), else the chain point halfway along its
    path. On the source, the hip (shoulder) is the name-matched point above the knee
    (elbow) closest to it, else the top of the straight run ending there; the ankle
    (wrist) the name-matched point below, else the end of the straight run. On the
    robot a hip, shoulder, ankle or wrist is a cluster of hinges: its centre is the
    least-squares intersection of their axes, expressed in the cluster's last body. The
    toe of a robot foot is the front of its collision geometry at sole height.
Quadrupeds
    Hips are the legs' top points (scapula and pelvis tops sit at trunk height, as a
    robot's hips do), feet the lowest points; knees are left to the robot (an animal's
    three-segment leg has no knee point a two-segment robot leg shares, and a robot's
    one-sided knee range already decides which way it bends).

Every decision is written as a comment into the TOML (``Mapping.notes``) so the file
can be checked by eye and edited.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from act_phys.errors import MappingError
from retarget.mapping import Foot, Frame, Mapping, PointMap, ScaleSpec, axis_vector
from retarget.scale import collision_geoms, geom_lowest_z, reference_qpos

__all__ = ["end_of", "propose_mapping", "side_of", "tokens"]

Array = NDArray[np.float64]

_TOKEN = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")


def tokens(name: str) -> list[str]:
    """Lower-case word tokens of a joint or body name, split at separators and camel
    case: ``"LHipJoint"`` → ``["l", "hip", "joint"]``, ``"Front_Leg_Upper_L"`` →
    ``["front", "leg", "upper", "l"]``."""
    return [t.lower() for t in _TOKEN.findall(name)]


_LEFT = {"left", "l", "lft", "lt"}
_RIGHT = {"right", "r", "rgt", "rt"}
# Two-letter leg codes of legged robots: front/rear(hind)/back + side, or side + F/H.
_CODES = {
    "fl": ("front", "left"),
    "fr": ("front", "right"),
    "rl": ("back", "left"),
    "rr": ("back", "right"),
    "hl": ("back", "left"),
    "hr": ("back", "right"),
    "bl": ("back", "left"),
    "br": ("back", "right"),
    "lf": ("front", "left"),
    "rf": ("front", "right"),
    "lh": ("back", "left"),
    "rh": ("back", "right"),
}


def side_of(name: str) -> str:
    """``"left"``, ``"right"`` or ``""`` from a name's words (see the module docstring)."""
    low = name.lower()
    toks = tokens(name)
    for t in toks:
        if t in _LEFT or t.startswith("left"):
            return "left"
        if t in _RIGHT or t.startswith("right"):
            return "right"
    for t in toks:
        if t in _CODES and len(toks) > 1:
            return _CODES[t][1]
    if "left" in low:
        return "left"
    if "right" in low:
        return "right"
    return ""


def end_of(name: str) -> str:
    """``"front"``, ``"back"`` or ``""``: which end of a quadruped a leg name is on."""
    toks = tokens(name)
    for t in toks:
        if t in ("front", "fore", "anterior", "arm", "hand"):
            return "front"
        if t in ("back", "hind", "rear", "posterior"):
            return "back"
    for t in toks:
        if t in _CODES and len(toks) > 1:
            return _CODES[t][0]
    return ""


_KNEE = ("knee", "calf", "shin", "tibia", "crus", "lowerleg", "shank", "stifle")
_HIP = ("hip", "upleg", "thigh", "femur", "upperleg")
_ANKLE = ("ankle", "foot", "hock", "tarsus", "tarsal")
_ELBOW = ("elbow", "forearm", "lowerarm", "ulna")
_SHOULDER = ("arm", "upperarm", "humerus", "shoulder")
_WRIST = ("wrist", "hand", "palm", "carpus")


def _has(name: str, words: tuple[str, ...]) -> bool:
    toks = tokens(name)
    joined = "".join(toks)
    return any(t in words for t in toks) or any(w in joined for w in words if len(w) > 5)


def _is_knee(name: str) -> bool:
    toks = tokens(name)
    if _has(name, _KNEE):
        return True
    # CMU/Mixamo "LeftLeg" (shin) as opposed to "LeftUpLeg"; "Lower_Leg", "lower"
    if "leg" in toks and not any(t in ("up", "upper", "hip") for t in toks):
        return "lower" in toks or len([t for t in toks if t not in _LEFT | _RIGHT]) == 1
    return "lower" in toks and "arm" not in toks


def _is_elbow(name: str) -> bool:
    toks = tokens(name)
    if _has(name, _ELBOW):
        return True
    return "arm" in toks and any(t in ("lower", "fore") for t in toks)


def _is_hip(name: str) -> bool:
    toks = tokens(name)
    return _has(name, _HIP) or ("leg" in toks and any(t in ("up", "upper") for t in toks))


def _is_shoulder(name: str) -> bool:
    toks = tokens(name)
    if any(t in ("fore", "lower") for t in toks) or _is_elbow(name):
        return False
    return _has(name, _SHOULDER)


# --------------------------------------------------------------------------- trees


@dataclass
class _Tree:
    """Names, parents and positions of a source skeleton (joints + end sites) or of a
    robot (bodies + sites), with up/forward/left directions."""

    names: list[str]
    parents: NDArray[np.int64]
    pos: Array
    up: Array
    forward: Array | None = None
    left: Array | None = None

    def path(self, a: int, b: int) -> list[int]:
        def up(n: int) -> list[int]:
            out = [n]
            while self.parents[n] >= 0:
                n = int(self.parents[n])
                out.append(n)
            return out

        ua, ub = up(a), up(b)
        sb = set(ub)
        common = next(n for n in ua if n in sb)
        return ua[: ua.index(common) + 1] + ub[: ub.index(common)][::-1]

    def children(self, n: int) -> list[int]:
        return [int(k) for k in np.flatnonzero(self.parents == n)]

    def path_length(self, nodes: list[int]) -> float:
        p = self.pos[nodes]
        return float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))

    def lateral(self, n: int, origin: Array) -> float:
        assert self.left is not None
        return float(np.dot(self.pos[n] - origin, self.left))

    def along(self, n: int, origin: Array) -> float:
        assert self.forward is not None
        return float(np.dot(self.pos[n] - origin, self.forward))


def _source_tree(sk: Any) -> _Tree:
    par = [int(p) for p in sk.parents] + [s.parent for s in sk.end_sites]
    pos = np.concatenate([sk.rest_positions, np.asarray(sk.rest_end_site_positions).reshape(-1, 3)])
    return _Tree(
        list(sk.names) + list(sk.end_site_names), np.asarray(par), pos, np.array([0, 0, 1.0])
    )


def _horizontal(v: Array, up: Array) -> Array:
    return v - np.dot(v, up) * up


def _unit(v: Array) -> Array:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else v


def _mid_point(tree: _Tree, chain: list[int], start: int, pred: Any) -> int:
    """Index into ``chain`` of the middle joint: by name, else halfway along the path."""
    for i in range(start + 1, len(chain) - 1):
        if pred(tree.names[chain[i]]):
            return i
    cum = np.concatenate(
        [[0.0], np.cumsum(np.linalg.norm(np.diff(tree.pos[chain], axis=0), axis=1))]
    )
    cum -= cum[start]
    half = 0.5 * cum[-1]
    cands = range(start + 1, len(chain) - 1)
    if not cands:
        return min(start + 1, len(chain) - 1)
    return min(cands, key=lambda i: abs(cum[i] - half))


def _straight_run(tree: _Tree, chain: list[int], i_mid: int, step: int, max_deg: float = 20.0):
    """From ``chain[i_mid]`` walk up (step −1) or down (+1) while the chain keeps the
    first segment's direction within ``max_deg``; returns the last index reached."""
    i = i_mid + step
    # Skip zero-length segments at the start.
    while (
        0 <= i < len(chain) and np.linalg.norm(tree.pos[chain[i]] - tree.pos[chain[i_mid]]) < 1e-6
    ):
        i += step
    if not 0 <= i < len(chain):
        return i_mid
    d0 = _unit(tree.pos[chain[i]] - tree.pos[chain[i_mid]])
    best = i
    j = i + step
    while 0 <= j < len(chain):
        seg = tree.pos[chain[j]] - tree.pos[chain[best]]
        if np.linalg.norm(seg) < 1e-6:
            j += step
            continue
        if np.degrees(np.arccos(np.clip(np.dot(_unit(seg), d0), -1, 1))) > max_deg:
            break
        best = j
        j += step
    return best


# --------------------------------------------------------------------------- source parts


@dataclass
class _Leg:
    chain: list[int]  # node indices, top (first non-degenerate below the branch) → lowest
    side: str
    end: str  # front / back / ""
    roles: dict[str, int]  # role → node
    ground: list[int]  # nodes deciding contact


def _leg_chain(tree: _Tree, joints: tuple[int, ...]) -> list[int]:
    """Chain nodes below the branch joint, with the leaf's end sites appended, skipping
    leading nodes that coincide with the branch point."""
    branch = joints[0]
    chain = list(joints[1:])
    leaf = chain[-1]
    sites = [c for c in tree.children(leaf) if c >= 0 and c not in chain]
    # Only end sites (nodes without children of their own that are not joints) follow.
    chain += sorted(sites, key=lambda n: tree.pos[n, 2])[:1]
    while len(chain) > 2 and np.linalg.norm(tree.pos[chain[0]] - tree.pos[branch]) < 1e-6:
        chain = chain[1:]
    return chain


def _name_side(tree: _Tree, nodes: list[int]) -> str:
    votes = [side_of(tree.names[n]) for n in nodes]
    left, right = votes.count("left"), votes.count("right")
    if left > right:
        return "left"
    if right > left:
        return "right"
    return ""


def _name_end(tree: _Tree, nodes: list[int]) -> str:
    votes = [end_of(tree.names[n]) for n in nodes]
    f, b = votes.count("front"), votes.count("back")
    return "front" if f > b else "back" if b > f else ""


def _source_frame(tree: _Tree, legs: list[list[int]], notes: list[str]) -> None:
    """Set the source's forward and left directions (rest pose)."""
    up = tree.up
    sides = [_name_side(tree, c) for c in legs]
    lows = np.array([tree.pos[c[-1]] for c in legs])
    L = [i for i, s in enumerate(sides) if s == "left"]
    R = [i for i, s in enumerate(sides) if s == "right"]
    if L and R:
        left = _unit(_horizontal(lows[L].mean(0) - lows[R].mean(0), up))
        notes.append("source left/right from joint names")
    else:
        # The spread of the feet: across for two legs; for four, the shorter axis.
        c = lows - lows.mean(0)
        c = np.array([_horizontal(v, up) for v in c])
        _, _, vt = np.linalg.svd(c)
        left = _unit(_horizontal(vt[0] if len(legs) == 2 else vt[1], up))
        notes.append("source left/right from foot positions (names carry no side)")
    fwd = _unit(np.cross(left, up))
    if not (L and R):
        # Which way is forward: where the toes point (two legs), else where the head is.
        heads = [i for i, n in enumerate(tree.names) if "head" in tokens(n)]
        cue = None
        if len(legs) == 2:
            toes = [_horizontal(tree.pos[c[-1]] - tree.pos[c[-3]], up) for c in legs if len(c) >= 3]
            if toes and np.linalg.norm(np.mean(toes, axis=0)) > 1e-6:
                cue = np.mean(toes, axis=0)
                notes.append("source facing from the toes' direction")
        if cue is None and heads:
            cue = tree.pos[heads[0]] - tree.pos[0]
            notes.append("source facing from the head's position")
        if cue is None:
            notes.append("source facing unknown: left/right guessed; check the map")
        elif np.dot(cue, fwd) < 0:
            fwd, left = -fwd, -left
    tree.forward, tree.left = fwd, left


def _source_parts(sk: Any, notes: list[str]) -> dict[str, Any]:
    tree = _source_tree(sk)
    legs_j = sk.legs
    if not legs_j:
        raise MappingError(
            f"auto-map found no legs in the source skeleton ({sk.num_joints} joints): "
            "write the [[point]] map by hand"
        )
    chains = [_leg_chain(tree, lj) for lj in legs_j]
    _source_frame(tree, chains, notes)
    root_pos = tree.pos[0]
    legs: list[_Leg] = []
    quad = len(chains) >= 4
    centre = np.mean([tree.pos[c[0]] for c in chains], axis=0)
    for c in chains:
        side = _name_side(tree, c) or ("left" if tree.lateral(c[-1], root_pos) > 0 else "right")
        end = ""
        if quad:
            end = _name_end(tree, c) or ("front" if tree.along(c[0], centre) > 0 else "back")
        leg = _Leg(c, side, end, {}, [])
        low_z = tree.pos[c, 2].min()
        length = tree.path_length(c)
        leg.ground = [n for n in c if tree.pos[n, 2] - low_z <= 0.15 * length]
        if quad:
            leg.roles["hip"] = c[0]
            leg.roles["foot"] = min(c, key=lambda n: tree.pos[n, 2])
            im = _mid_point(tree, c, 0, _is_knee)
            leg.roles["knee"] = c[im]
        else:
            im = _mid_point(tree, c, 0, _is_knee)
            leg.roles["knee"] = c[im]
            above = [i for i in range(0, im) if _is_hip(tree.names[c[i]])]
            ih = max(above) if above else _straight_run(tree, c, im, -1)
            leg.roles["hip"] = c[ih]
            below = [i for i in range(im + 1, len(c)) if _has(tree.names[c[i]], _ANKLE)]
            ia = min(below) if below else _straight_run(tree, c, im, +1)
            leg.roles["ankle"] = c[ia]
            # The toe: the farthest chain joint below the ankle that lies forward of it
            # (the ball of the foot); an end site only if no joint does.
            rest = c[ia + 1 :]
            fwd_pts = [n for n in rest if tree.along(n, tree.pos[c[ia]]) > 0.02 * length]
            joints_fwd = [n for n in fwd_pts if n < sk.num_joints]
            if joints_fwd:
                leg.roles["toe"] = joints_fwd[-1]
            elif fwd_pts:
                leg.roles["toe"] = fwd_pts[0]
        legs.append(leg)
    parts: dict[str, Any] = {"tree": tree, "legs": legs, "quadruped": quad}
    branches = [lj[0] for lj in legs_j]
    if quad:
        front = [b for b, leg in zip(branches, legs, strict=True) if leg.end == "front"]
        back = [b for b, leg in zip(branches, legs, strict=True) if leg.end == "back"]
        fb = front[0] if front else branches[0]
        bb = back[0] if back else branches[-1]
        path = tree.path(fb, bb)
        # The trunk point: the spine joint nearest the middle of the four hips (the
        # robot's trunk origin sits between its hips, whatever the branch joints are).
        mid = np.mean([tree.pos[leg.roles["hip"]] for leg in legs], axis=0)
        path = [n for n in path if n < sk.num_joints]
        parts["root"] = min(path, key=lambda n: float(np.linalg.norm(tree.pos[n] - mid)))
    else:
        parts["root"] = branches[0] if len(set(branches)) == 1 else _common(tree, branches)
    # Arms (bipeds): sided chains from an unsided joint, not legs, long enough.
    arms: dict[str, list[int]] = {}
    if not quad:
        leg_nodes = {n for c in chains for n in c}
        H = max(sk.height, 1e-6)
        for ch in sk.chains:
            ch = list(ch)
            if any(n in leg_nodes for n in ch[1:]) or side_of(sk.names[ch[0]]):
                continue
            s = (
                _name_side(tree, ch[1:])
                or ("left" if tree.lateral(ch[-1], tree.pos[ch[0]]) > 0.1 * H else "")
                or ("right" if tree.lateral(ch[-1], tree.pos[ch[0]]) < -0.1 * H else "")
            )
            if not s or tree.path_length(ch) < 0.2 * H:
                continue
            if s not in arms or tree.path_length(ch) > tree.path_length(arms[s]):
                arms[s] = ch
        for s, ch in arms.items():
            c = ch[1:]
            while len(c) > 2 and np.linalg.norm(tree.pos[c[0]] - tree.pos[ch[0]]) < 1e-6:
                c = c[1:]
            if len(c) < 3:
                continue
            im = _mid_point(tree, c, 0, _is_elbow)
            above = [i for i in range(0, im) if _is_shoulder(tree.names[c[i]])]
            ish = max(above) if above else _straight_run(tree, c, im, -1)
            below = [i for i in range(im + 1, len(c)) if _has(tree.names[c[i]], _WRIST)]
            iw = min(below) if below else _straight_run(tree, c, im, +1)
            parts[f"{s}_arm"] = {"shoulder": c[ish], "elbow": c[im], "wrist": c[iw]}
        if len(arms) == 2:
            parts["chest"] = _common(tree, [arms["left"][0], arms["right"][0]])
    heads = [
        n
        for n in range(sk.num_joints)
        if "head" in tokens(sk.names[n]) and not side_of(sk.names[n])
    ]
    if heads:
        parts["head"] = min(heads, key=lambda n: (int(sk.depth[n]), n))
    return parts


def _common(tree: _Tree, nodes: list[int]) -> int:
    anc = None
    for n in nodes:
        chain = []
        while n >= 0:
            chain.append(n)
            n = int(tree.parents[n])
        anc = chain if anc is None else [a for a in anc if a in set(chain)]
    assert anc
    return anc[0]


# --------------------------------------------------------------------------- robot parts


def _body_name(m: mujoco.MjModel, b: int) -> str:
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"


def _joint_centre(m: mujoco.MjModel, d: mujoco.MjData, bodies: list[int]) -> Array | None:
    """Least-squares intersection of the hinge axes of ``bodies`` (world), or a ball
    joint's anchor; None without rotational joints."""
    jt = mujoco.mjtJoint
    A = np.zeros((3, 3))
    b = np.zeros(3)
    anchors = []
    for body in bodies:
        for j in range(m.body_jntadr[body], m.body_jntadr[body] + m.body_jntnum[body]):
            a = np.array(d.xanchor[j])
            if m.jnt_type[j] == jt.mjJNT_BALL:
                return a
            if m.jnt_type[j] != jt.mjJNT_HINGE:
                continue
            u = np.array(d.xaxis[j])
            Pj = np.eye(3) - np.outer(u, u)
            A += Pj
            b += Pj @ a
            anchors.append(a)
    if not anchors:
        return None
    # A small pull towards the anchors' mean makes one hinge (or parallel hinges)
    # well-posed: the point of the axes nearest the mean anchor.
    lam = 1e-3
    mean = np.mean(anchors, axis=0)
    return np.linalg.solve(A + lam * np.eye(3), b + lam * mean)


def _to_body(d: mujoco.MjData, body: int, p: Array) -> Array:
    R = d.xmat[body].reshape(3, 3)
    return R.T @ (p - d.xpos[body])


@dataclass
class _RobotLeg:
    chain: list[int]  # bodies from the root's child to the foot body
    foot: int
    side: str
    end: str
    points: dict[str, tuple[int, Array]]  # role → (body, local offset)
    world: dict[str, Array]


def _robot_parts(m: mujoco.MjModel, q: Array, forward: Array, up: Array, notes: list[str]):
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_kinematics(m, d)
    left = np.cross(up, forward)
    root = next(
        (
            int(m.jnt_bodyid[j])
            for j in range(m.njnt)
            if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
        ),
        1,
    )
    geoms = collision_geoms(m)
    low = geom_lowest_z(m, d, geoms)
    zmin = float(low.min())
    H = float(np.max(d.xpos[1:, 2]) - zmin) if m.nbody > 1 else 1.0
    touching = {
        int(m.geom_bodyid[g]) for g, z in zip(geoms, low, strict=True) if z - zmin < 0.03 * H
    }

    def ancestors(b: int) -> list[int]:
        out = []
        while b != 0:
            out.append(b)
            b = int(m.body_parentid[b])
        return out

    feet = [b for b in touching if not any(b in ancestors(o)[1:] for o in touching if o != b)]
    feet = [b for b in feet if b != root and root in ancestors(b)]
    if len(feet) < 2:
        raise MappingError(
            f"auto-map found {len(feet)} robot foot bodies (collision geometry on the floor at "
            "the reference pose); write the map by hand"
        )
    centre = np.mean(d.xpos[feet], axis=0)
    legs: list[_RobotLeg] = []
    for f in feet:
        chain = ancestors(f)[::-1]
        chain = chain[chain.index(root) + 1 :]
        names = [_body_name(m, b) for b in chain]
        votes = [side_of(n) for n in names]
        side = max(("left", "right"), key=votes.count) if any(votes) else ""
        if not side:
            side = "left" if np.dot(d.xpos[f] - d.xpos[root], left) > 0 else "right"
        evotes = [end_of(n) for n in names]
        end = max(("front", "back"), key=evotes.count) if any(evotes) else ""
        if not end:
            end = "front" if np.dot(d.xpos[chain[0]] - centre, forward) > 0 else "back"
        legs.append(_RobotLeg(chain, f, side, end, {}, {}))
    quad = len(legs) >= 4
    for leg in legs:
        c = leg.chain
        ik = next((i for i, b in enumerate(c) if _is_knee(_body_name(m, b))), None)
        if ik is None:
            cum = np.concatenate(
                [[0], np.cumsum(np.linalg.norm(np.diff(d.xpos[c], axis=0), axis=1))]
            )
            ik = int(np.argmin(np.abs(cum - 0.5 * cum[-1])))
            ik = min(max(ik, 1), len(c) - 1)
        knee_body = c[ik]
        hip_bodies = c[:ik]
        hip = _joint_centre(m, d, hip_bodies) if hip_bodies else None
        if hip is None:
            hip = np.array(d.xpos[c[0]])
        hb = hip_bodies[-1] if hip_bodies else c[0]
        leg.points["hip"] = (hb, _to_body(d, hb, hip))
        leg.world["hip"] = hip
        kc = _joint_centre(m, d, [knee_body])
        kc = np.array(d.xpos[knee_body]) if kc is None else kc
        # A hinge's anchor is where the joint is; keep the body point on its axis.
        leg.points["knee"] = (knee_body, _to_body(d, knee_body, kc))
        leg.world["knee"] = kc
        ank_bodies = c[ik + 1 :]
        ac = _joint_centre(m, d, ank_bodies) if ank_bodies else None
        foot_geoms = [g for g in geoms if int(m.geom_bodyid[g]) == leg.foot]
        if ac is not None:
            leg.points["ankle"] = (leg.foot, _to_body(d, leg.foot, ac))
            leg.world["ankle"] = ac
        # Foot point: the lowest collision geom's centre (a sphere foot's centre; for a
        # flat sole the toe below covers the front).
        glow = geom_lowest_z(m, d, np.asarray(foot_geoms))
        gl = foot_geoms[int(np.argmin(glow))]
        fc = np.array(d.geom_xpos[gl])
        leg.points["foot"] = (leg.foot, _to_body(d, leg.foot, fc))
        leg.world["foot"] = fc
        if not quad:
            toe = _sole_front(m, d, foot_geoms, forward)
            leg.points["toe"] = (leg.foot, _to_body(d, leg.foot, toe))
            leg.world["toe"] = toe
    parts: dict[str, Any] = {"root": root, "legs": legs, "quadruped": quad, "data": d}
    # Arms: sided chains from a branch body above the legs, ending in a leaf.
    if not quad:
        leg_bodies = {b for leg in legs for b in leg.chain}
        kids: dict[int, list[int]] = {}
        for b in range(1, m.nbody):
            kids.setdefault(int(m.body_parentid[b]), []).append(b)
        leaves = [b for b in range(1, m.nbody) if b not in kids and b not in leg_bodies]
        arms: dict[str, tuple[float, list[int]]] = {}
        for lf in leaves:
            chain = ancestors(lf)[::-1]
            if root not in chain:
                continue
            chain = chain[chain.index(root) :]
            # Start at the last branching body (the chest).
            starts = [i for i, b in enumerate(chain[:-1]) if len(kids.get(b, [])) > 1]
            st = starts[-1] if starts else 0
            arm = chain[st:]
            names = [_body_name(m, b) for b in arm[1:]]
            votes = [side_of(n) for n in names]
            side = max(("left", "right"), key=votes.count) if any(votes) else ""
            lat = float(np.dot(d.xpos[lf] - d.xpos[arm[0]], left))
            if not side and abs(lat) > 0.05 * H:
                side = "left" if lat > 0 else "right"
            length = float(np.sum(np.linalg.norm(np.diff(d.xpos[arm], axis=0), axis=1)))
            if not side or length < 0.15 * H or len(arm) < 3:
                continue
            if side not in arms or length > arms[side][0]:
                arms[side] = (length, arm)
        for side, (_, arm) in arms.items():
            chest, c = arm[0], arm[1:]
            ie = next((i for i, b in enumerate(c) if _is_elbow(_body_name(m, b))), None)
            if ie is None:
                cum = np.concatenate(
                    [[0], np.cumsum(np.linalg.norm(np.diff(d.xpos[c], axis=0), axis=1))]
                )
                ie = int(np.argmin(np.abs(cum - 0.5 * cum[-1])))
                ie = min(max(ie, 1), len(c) - 1)
            sh_b = c[:ie]
            sc = _joint_centre(m, d, sh_b) if sh_b else None
            sc = np.array(d.xpos[c[0]]) if sc is None else sc
            eb = c[ie]
            ec = _joint_centre(m, d, [eb])
            ec = np.array(d.xpos[eb]) if ec is None else ec
            wb = c[ie + 1 :]
            wc = _joint_centre(m, d, wb) if wb else None
            last = wb[-1] if wb else eb
            wc = np.array(d.xpos[last]) if wc is None else wc
            parts[f"{side}_arm"] = {
                "chest": chest,
                "shoulder": (
                    sh_b[-1] if sh_b else c[0],
                    _to_body(d, sh_b[-1] if sh_b else c[0], sc),
                ),
                "elbow": (eb, _to_body(d, eb, ec)),
                "wrist": (last, _to_body(d, last, wc)),
                "shoulder_world": sc,
            }
        chests = {parts[f"{s}_arm"]["chest"] for s in ("left", "right") if f"{s}_arm" in parts}
        if len(chests) == 1:
            chest = chests.pop()
            parts["chest"] = chest
            # The chest point is where the arms attach: midway between the shoulder
            # centres (a torso body's origin often sits at the waist joint instead).
            centres = [parts[f"{s}_arm"]["shoulder_world"] for s in ("left", "right")]
            parts["chest_offset"] = _to_body(d, chest, np.mean(centres, axis=0))
    # Head: a body or site named head that is not the root or chest body.
    for b in range(1, m.nbody):
        if "head" in tokens(_body_name(m, b)):
            parts["head"] = ("body", _body_name(m, b), b)
            break
    else:
        for s in range(m.nsite):
            nm = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, s) or ""
            if "head" in tokens(nm):
                parts["head"] = ("site", nm, int(m.site_bodyid[s]))
                break
    return parts


def _sole_front(m: mujoco.MjModel, d: mujoco.MjData, geoms: list[int], forward: Array) -> Array:
    """World point at the front of a foot's collision geometry, at sole height, centred
    across the foot."""
    pts = []
    for g in geoms:
        c = np.array(d.geom_xpos[g])
        R = d.geom_xmat[g].reshape(3, 3)
        t = m.geom_type[g]
        size = m.geom_size[g]
        if t == mujoco.mjtGeom.mjGEOM_CAPSULE:
            ax = R[:, 2] * size[1]
            for e in (c - ax, c + ax):
                pts.append(e + size[0] * forward)
                pts.append(e - np.array([0, 0, size[0]]))
        elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
            pts.append(c + size[0] * forward)
            pts.append(c - np.array([0, 0, size[0]]))
        else:
            half = m.geom_aabb[g][3:]
            for sx in (-1, 1):
                for sy in (-1, 1):
                    for sz in (-1, 1):
                        pts.append(c + R @ (m.geom_aabb[g][:3] + half * np.array([sx, sy, sz])))
    P = np.asarray(pts)
    front = float(np.max(P @ forward))
    sole = float(P[:, 2].min())
    centre = P.mean(axis=0)
    left = np.cross(np.array([0, 0, 1.0]), forward)
    out = centre - np.dot(centre, forward) * forward + front * forward
    out = out - np.dot(out, left) * left + np.dot(centre, left) * left
    out[2] = sole
    return out


# --------------------------------------------------------------------------- proposal


def propose_mapping(
    source_skeleton: Any,
    robot_model: mujoco.MjModel,
    *,
    qpos_ref: NDArray | None = None,
    robot_forward: str = "+X",
    robot_up: str = "+Z",
) -> Mapping:
    """Propose a map from a source skeleton onto a robot (rules in the module docstring).

    Parameters
    ----------
    source_skeleton : act_phys.skeleton.Skeleton
        Z-up, as act-phys importers load it.
    robot_model : mujoco.MjModel
    qpos_ref : (nq,) float, optional
        The robot's standing pose (default :func:`retarget.scale.reference_qpos`).
    robot_forward, robot_up : str
        The robot's axes (MuJoCo robots face +X with +Z up by convention).

    Returns
    -------
    Mapping
        With ``notes`` describing every decision (written as comments by ``save``).

    Raises
    ------
    MappingError
        When the source has no legs or the robot fewer than two foot bodies.
    """
    sk = source_skeleton
    m = robot_model
    model_name = bytes(m.names).split(b"\0", 1)[0].decode(errors="replace")
    notes: list[str] = [
        f"Proposed by act-phys --auto-map: {len(sk.names)}-joint source -> robot "
        f"'{model_name}'. Check it by eye.",
    ]
    fwd_r, up_r = axis_vector(robot_forward), axis_vector(robot_up)
    q = reference_qpos(m, qpos_ref)
    sp = _source_parts(sk, notes)
    rp = _robot_parts(m, q, fwd_r, up_r, notes)
    tree: _Tree = sp["tree"]
    name = tree.names
    points: list[PointMap] = []
    feet: list[Foot] = []

    def add(
        src: int, body: int, off: Array, pw: float, ow: float, limb: str, seg: str = "scaled"
    ) -> None:
        points.append(
            PointMap(
                name[src],
                _body_name(m, body),
                "body",
                pw,
                ow,
                np.asarray(np.round(off, 5) + 0.0, dtype=np.float64),  # no "-0.0" in files
                limb,
                seg,
            )
        )

    root_b = rp["root"]
    add(sp["root"], root_b, np.zeros(3), 1.0, 1.0, "")
    notes.append(f"root: {name[sp['root']]} -> {_body_name(m, root_b)}")

    # Pair legs: by side, and by front/back for quadrupeds.
    s_legs: list[_Leg] = sp["legs"]
    r_legs: list[_RobotLeg] = rp["legs"]
    quad = sp["quadruped"] and rp["quadruped"]
    if sp["quadruped"] != rp["quadruped"]:
        notes.append(
            f"source has {len(s_legs)} legs and the robot {len(r_legs)}: legs paired by side only"
        )
    used: set[int] = set()
    for rl in sorted(r_legs, key=lambda r: (r.end, r.side)):
        cands = [
            i
            for i, sl in enumerate(s_legs)
            if i not in used and sl.side == rl.side and (not quad or sl.end == rl.end)
        ]
        if not cands:
            notes.append(f"robot leg {_body_name(m, rl.foot)}: no matching source leg (unmapped)")
            continue
        i = cands[0]
        used.add(i)
        sl = s_legs[i]
        tag = f"{rl.end}_{rl.side}" if quad else rl.side
        leg_limb = f"{tag}_leg"
        hb, ho = rl.points["hip"]
        # Hips hang rigidly from the robot's pelvis/trunk: keep the robot's geometry.
        add(sl.roles["hip"], hb, ho, 1.0, 0.0, "", "robot")
        desc = [f"hip {name[sl.roles['hip']]}"]
        if quad:
            # Hips and feet only (as in Peng et al. 2020's animal-to-quadruped maps): a
            # robot's one-sided knee range settles the knee, and an animal's three-segment
            # leg has no knee point a two-segment robot leg could share.
            fb, fo = rl.points["foot"]
            add(sl.roles["foot"], fb, fo, 1.0, 0.0, leg_limb)
            desc.append(f"foot {name[sl.roles['foot']]}")
        else:
            kb, ko = rl.points["knee"]
            add(sl.roles["knee"], kb, ko, 1.0, 0.0, leg_limb)
            desc.append(f"knee {name[sl.roles['knee']]}")
            if "ankle" in rl.points:
                ab, ao = rl.points["ankle"]
            else:
                ab, ao = rl.points["foot"]
            add(sl.roles["ankle"], ab, ao, 1.0, 0.2, leg_limb)
            desc.append(f"ankle {name[sl.roles['ankle']]}")
            if "toe" in sl.roles and "toe" in rl.points:
                tb, to = rl.points["toe"]
                add(sl.roles["toe"], tb, to, 1.0, 0.0, f"{tag}_foot")
                desc.append(f"toe {name[sl.roles['toe']]}")
        feet.append(Foot(_body_name(m, rl.foot), tuple(name[n] for n in sl.ground)))
        notes.append(
            f"{tag} leg -> {_body_name(m, rl.chain[0])}..{_body_name(m, rl.foot)}: "
            + ", ".join(desc)
        )
    # Upper body (bipeds).
    if not quad:
        if "chest" in sp and "chest" in rp and rp["chest"] != root_b:
            add(sp["chest"], rp["chest"], rp.get("chest_offset", np.zeros(3)), 0.5, 0.5, "spine")
            notes.append(f"chest: {name[sp['chest']]} -> {_body_name(m, rp['chest'])}")
        for side in ("left", "right"):
            sa, ra = sp.get(f"{side}_arm"), rp.get(f"{side}_arm")
            if sa is None or ra is None:
                if sa is not None or ra is not None:
                    notes.append(f"{side} arm found on one side only: unmapped")
                continue
            for role, pw, limb, seg in (
                ("shoulder", 0.5, "", "robot"),  # rigid on the chest, like the hips
                ("elbow", 0.7, f"{side}_arm", "scaled"),
                ("wrist", 1.0, f"{side}_arm", "scaled"),
            ):
                b, off = ra[role]
                add(sa[role], b, off, pw, 0.0, limb, seg)
            notes.append(
                f"{side} arm: shoulder {name[sa['shoulder']]}, elbow {name[sa['elbow']]}, "
                f"wrist {name[sa['wrist']]}"
            )
    if "head" in sp and "head" in rp:
        kind, hname, hbody = rp["head"]
        on_trunk = hbody in (root_b, rp.get("chest"))
        if on_trunk:
            notes.append(
                f"head {name[sp['head']]} left out: the robot's head is rigid on its trunk"
            )
        else:
            if kind == "site":
                points.append(
                    PointMap(name[sp["head"]], hname, "site", 0.3, 0.0, np.zeros(3), "neck")
                )
            else:
                add(sp["head"], hbody, np.zeros(3), 0.3, 0.0, "neck")
            notes.append(f"head: {name[sp['head']]} -> {hname}")
    mapped = {p.source for p in points}
    left_out = [
        n
        for n in sk.names
        if n not in mapped and "tail" in tokens(n) and int(sk.depth[sk.names.index(n)]) <= 3
    ]
    if left_out:
        notes.append(f"tail left out (the robot has none): {', '.join(left_out)}")
    return Mapping(
        tuple(points),
        tuple(feet),
        Frame(up="+Z", forward="auto", floor="auto", root=name[sp["root"]]),
        Frame(up=robot_up, forward=robot_forward, root=_body_name(m, root_b)),
        ScaleSpec(),
        tuple(notes),
    )
