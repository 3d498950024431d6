"""ACT / AnyTop per-joint 13-d motion features, their ``cond`` dict, and ``.npy`` files.

AnyTop (Gat et al. 2025, "AnyTop: Character Animation Diffusion with Any Topology")
represents a clip on a skeleton of J joints as an array ``(N, J, 13)``; ACT predicts the
same features. This module encodes a :class:`Motion` into them, decodes them back (from
the rotation slots or from the position slots alone), builds the per-character
``cond`` dict, and (de)normalises. Conventions follow AnyTop's public code; the file
and function each one comes from is named below (paths inside AnyTop's repository,
``data_loaders/truebones/truebones_utils/`` abbreviated ``tb/``).

Frames and units
----------------
AnyTop works **Y-up** (ground = the XZ plane, characters face +Z after processing);
act-phys is Z-up. Encoding maps act-phys world vectors ``v`` to AnyTop's by
``Z_UP_TO_Y_UP @ v`` (rotations by conjugation ``A R Aᵀ``); decoding applies
:data:`act_phys.units.Y_UP_TO_Z_UP`. Lengths are divided by ``scale`` (metres per feature
unit; 1 = features in metres). AnyTop itself rescales every character so its mean bone
length is that of SMPL (:data:`HML_AVG_BONELEN`, ``tb/motion_process.py: scale``,
``tb/param_utils.py``); :func:`anytop_scale` gives that ``scale`` for a skeleton.

The T-pose
----------
AnyTop measures rotations relative to a per-character T-pose (``compute_rots_from_tpos``):
with ``C_j`` the T-pose world rotation of joint j and ``G_j`` the posed one, the
*relative world rotation* is ``G'_j = G_j C_jᵀ`` and the *relative local rotation*
``L'_j = G'_pᵀ G'_j`` (``L'_root = G'_root``). Offsets in ``cond`` are T-pose world
bone vectors ``p_j − p_parent`` (``offsets_from_positions`` of the T-pose), so FK with
the ``L'`` and those offsets reproduces the pose. Here the T-pose is the skeleton's rest
pose. Per-frame local translations (glTF translation channels) have no slot: with
``encode(translations="keep")`` the position, velocity and contact slots describe the
full motion while the rotation slots describe it on the rest offsets.

Per-joint feature slots (``get_motion_features``, ``get_bvh_cont6d_params``)
------------------------------------------------------------------------------
For feature frame ``t`` (``t = 0 … T−2``; the last frame is dropped because velocities
and contacts look one frame ahead, ``get_motion_features``):

``[0:3]``  position in the root-facing frame (``get_rifke``): ``F_t (p_j − (x_root, 0,
           z_root))`` — only the root's *horizontal* position is removed, heights stay
           absolute, so the root's own slot is ``(0, h_root, 0)``.
``[3:9]``  6D rotation, Zhou et al.'s first two *columns* of the matrix
           (``get_6d_rep`` → ``Quaternions.rotation_matrix(cont6d=True)``; decoded by
           ``utils/rotation_conversions.py: rotation_6d_to_matrix_np``, Gram–Schmidt on
           columns). Joint j ≥ 1 carries its **parent's** relative local rotation
           ``L'_parent(j)`` (so a bone's slot at its child end holds the bone's rotation;
           a joint with several children appears in each child's slot; a leaf's own
           rotation is not stored). The root slot carries the **facing rotation**
           ``F_t`` (world → facing frame, about +Y).
``[9:12]`` velocity in the facing frame of the *next* frame: ``F_{t+1} (p_j(t+1) −
           p_j(t))``, a per-frame displacement (not per second).
``[12]``   foot contact at frame ``t+1`` (``get_foot_contact``): 1 when the joint is a
           foot joint, its squared per-frame displacement ≤ ``vel_thresh`` and its
           height ``|y|`` ≤ ``height_thresh``; else 0.

Facing (``get_root_quat``): with face joints (r_hip, l_hip, r_shoulder, l_shoulder),
``across = (p_rhip − p_lhip) + (p_rsdr − p_lsdr)``, ``forward = ŷ × across`` and
``F_t`` the rotation taking ``forward`` to +Z (``Quaternions.between``; built here as
an explicit yaw so a character facing −Z is not a 0/0). AnyTop lists face joints per
character (``FACE_JOINTS`` in ``tb/param_utils.py``); act-phys guesses them from
mirrored left/right joint names, legs first (:func:`guess_face_joints`), or uses the
root's heading (the rest pose assumed to face AnyTop's +Z) when it finds none.

Foot joints (``get_common_features_from_T_pose``): names containing toe, foot,
phalanx, hoof or ashi, plus all their descendants. Thresholds (``tb/param_utils.py``):
``FOOT_CONTACT_HEIGHT_THRESH = 0.3`` and ``FOOT_CONTACT_VEL_THRESH = 0.002`` in AnyTop
units at its 20 fps; act-phys rescales them by the skeleton's mean bone length
relative to :data:`HML_AVG_BONELEN` (and the velocity one by ``(20 / fps)²``), which
reproduces AnyTop's values exactly for an AnyTop-scaled 20 fps clip.

Decoding (``recover_root_quat_and_pos_np``, ``recover_from_bvh_ric_np``)
--------------------------------------------------------------------------
The root's height is slot ``[1]``; its horizontal path is the running sum of
``F_tᵀ`` applied to the previous frame's root velocity with its y zeroed, starting at
``x = z = 0`` (the representation does not keep where the clip starts; a
:class:`Features` from :func:`encode` keeps it in ``placement``). Positions are
``F_tᵀ [0:3]`` plus the root's horizontal position. From positions, act-phys then fits
rotations with :func:`act_phys.io.positions.fit_rotations` (AnyTop's
``sample/generate.py`` likewise decodes generated samples from positions and solves
IK). From rotations, each joint's ``L'`` is the chordal mean of its children's slots
(AnyTop keeps the last child's; identical for consistent data) and the root's world
rotation is its children's slot directly. (AnyTop's ``recover_from_bvh_rot_np``
left-multiplies that by ``F_t⁻¹``, which does not invert its own encoder unless the
character faces +Z; ``sample/generate.py`` leaves that path commented out. act-phys
decodes so that encode → decode is the identity.)

``cond`` (``process_object``; loaded by ``data/dataset.py`` and ``sample/generate.py``
from ``cond.npy`` = ``np.save`` of ``{object_type: cond}``, a pickle)
------------------------------------------------------------------------------------
``parents`` (J,) int; ``offsets`` (J, 3) T-pose bone vectors (root: its T-pose
position); ``joints_names``; ``mean``/``std`` (J, 13) from ``get_mean_std`` (per-frame
statistics over all clips, the std averaged per slot group: root [0:3], root [3:9],
root [9:12], the same three groups over all other joints, non-zero contact stds
averaged and zero ones set to 1); ``tpos_first_frame`` (J, 13) the features of the
T-pose's first frame (the T-pose turned to face +Z, horizontally at the origin);
``joint_relations`` (J, J) edge types self 0, parent 1, child 2, sibling 3,
no relation 4, end effector (on the diagonal of a leaf) 5; ``joints_graph_dist``
(J, J) tree distance clipped at ``MAX_PATH_LEN = 5`` (``create_topology_edge_relations``);
``kinematic_chains`` (``parents2kinchains``, policy "h_first": at a branch the
highest-index child continues the chain); ``object_type``.

Normalisation: ``(x − mean) / (std + 1e-6)`` then NaN → 0 (``MotionDataset.__getitem__``);
AnyTop inverts with ``x · std + mean`` (``inv_transform``, ``sample/generate.py``);
:func:`denormalize` uses ``std + eps`` so that it is the exact inverse — pass
``eps=0`` to reproduce AnyTop's inverse.

ACT's topology-agnostic normalisation
-------------------------------------
Root: ``p̃_root = (p_root − μ_track) / (σ_track + ε)`` with ``μ_track`` the mean of all
tracked points over all frames and ``σ_track = sqrt(mean ‖p − μ_track‖²)``
(:func:`track_root_normalize`). Other joints: ``p̃_j = p̂_j − (o_j + o_parent(j))`` on
root-relative positions ``p̂_j``, where ``o`` are the ``cond`` offsets and the root's
offset (its world position, not a bone) counts as zero, so a child of the root
subtracts its own offset only (:func:`offset_normalize`).

Verified against AnyTop's code, and not: the 6D decoder
(``rotation_6d_to_matrix_np``, columns) and every formula above were read in AnyTop's
files; the source of ``Quaternions.rotation_matrix(cont6d=True)`` (AnyTop's external
motion library) was not available, so the encoder's column layout is the one its
decoder inverts. The root entry of ``cond["offsets"]`` (the T-pose root position) is
inferred from ``offsets_from_positions``' use, not read.

Not reproduced from AnyTop: its dataset preparation steps that change the clip
(retargeting onto the T-pose through IK, rescaling, putting the T-pose's lowest point
on the ground, slicing into 200-frame windows), and its per-character special cases
(the snakes' extra 90° facing turn, every joint counting as a foot for snakes).
``encode(canonicalize=True)`` does AnyTop's turn-to-face-+Z and move-to-origin.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys._atomic import atomic_path
from act_phys.errors import FormatError, InputError, MotionError
from act_phys.io.positions import fit_rotations
from act_phys.motion import Motion
from act_phys.rotations import matrix_to_quat, matrix_to_sixd, sixd_to_matrix
from act_phys.skeleton import Skeleton, SourceInfo
from act_phys.units import Y_UP_TO_Z_UP, Z_UP_TO_Y_UP, unit_name

__all__ = [
    "COND_KEYS",
    "EDGE_TYPES",
    "FEATURE_LEN",
    "FOOT_CONTACT_HEIGHT_THRESH",
    "FOOT_CONTACT_VEL_THRESH",
    "FPS",
    "HML_AVG_BONELEN",
    "MAX_PATH_LEN",
    "Features",
    "TrackStats",
    "anytop_scale",
    "decode",
    "denormalize",
    "encode",
    "feature_stats",
    "guess_face_joints",
    "guess_foot_joints",
    "joint_relations",
    "kinematic_chains",
    "load_cond",
    "make_cond",
    "normalize",
    "offset_denormalize",
    "offset_normalize",
    "read_anytop",
    "skeleton_from_cond",
    "track_root_denormalize",
    "track_root_normalize",
    "write_anytop",
]

Array = NDArray[np.float64]

#: Values per joint per frame.
FEATURE_LEN = 13
#: AnyTop's frame rate (``FPS`` in ``tb/param_utils.py``).
FPS = 20.0
#: Mean SMPL bone length, AnyTop's target mean bone length (``HML_AVG_BONELEN``).
HML_AVG_BONELEN = 0.20921428571428569
#: Contact thresholds in AnyTop units at 20 fps (``tb/param_utils.py``).
FOOT_CONTACT_HEIGHT_THRESH = 0.3
FOOT_CONTACT_VEL_THRESH = 0.002
#: Graph distances are clipped here (``MAX_PATH_LEN``).
MAX_PATH_LEN = 5.0
#: ``joint_relations`` codes (``create_topology_edge_relations``).
EDGE_TYPES = {
    "self": 0,
    "parent": 1,
    "child": 2,
    "sibling": 3,
    "no_relation": 4,
    "end_effector": 5,
}
#: The keys of one character's ``cond`` dict.
COND_KEYS = (
    "parents",
    "offsets",
    "joints_names",
    "mean",
    "std",
    "tpos_first_frame",
    "joint_relations",
    "joints_graph_dist",
    "kinematic_chains",
    "object_type",
)
#: Name fragments AnyTop takes for feet (``get_common_features_from_T_pose``).
FOOT_NAME_HINTS = ("toe", "foot", "phalanx", "hoof", "ashi")

_A = Z_UP_TO_Y_UP  # act-phys (Z-up) → AnyTop (Y-up)
_NORM_EPS = 1e-6


# ====================================================================== data type


@dataclass(frozen=True, eq=False)
class Features:
    """Encoded features of one clip.

    Attributes
    ----------
    data : (N, J, 13) float
        The features (N = T − 1 frames, or T with ``drop_last=False``), unnormalised,
        in feature units (``scale`` metres each), AnyTop's Y-up frame.
    cond : dict
        The character's ``cond`` (keys :data:`COND_KEYS`).
    fps : float
        Frame rate of the clip.
    scale : float
        Metres per feature unit.
    placement : (4, 4) float
        Rigid transform from the decoded frame (root starting at x = z = 0) to the
        source's Y-up world in feature units; identity for features without a source.
    skeleton : Skeleton or None
        The source skeleton (decoding onto it restores its rest rotations).
    face_joints : tuple of 4 int, or None
        Joints used for facing (r_hip, l_hip, r_shoulder, l_shoulder); ``None`` = the
        root's heading.
    foot_joints : tuple of int
        Joints whose contacts were computed.
    """

    data: Array
    cond: dict[str, Any]
    fps: float = FPS
    scale: float = 1.0
    placement: Array = field(default_factory=lambda: np.eye(4))
    skeleton: Skeleton | None = None
    face_joints: tuple[int, int, int, int] | None = None
    foot_joints: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        d = np.asarray(self.data, dtype=np.float64)
        if d.ndim != 3 or d.shape[2] != FEATURE_LEN:
            raise InputError(f"features must have shape (N, J, {FEATURE_LEN}), got {d.shape}")
        if not np.all(np.isfinite(d)):
            raise InputError("features are not finite")
        J = len(self.cond.get("parents", ())) if isinstance(self.cond, Mapping) else -1
        if J != d.shape[1]:
            raise InputError(f"features have {d.shape[1]} joints, cond has {J}")
        pl = np.asarray(self.placement, dtype=np.float64)
        if pl.shape != (4, 4):
            raise InputError(f"placement must be 4x4, got {pl.shape}")
        d = d.copy()
        d.setflags(write=False)
        pl = pl.copy()
        pl.setflags(write=False)
        object.__setattr__(self, "data", d)
        object.__setattr__(self, "placement", pl)
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "scale", float(self.scale))

    @property
    def num_frames(self) -> int:
        return int(self.data.shape[0])

    @property
    def num_joints(self) -> int:
        return int(self.data.shape[1])


# ====================================================================== topology


def joint_relations(
    parents: Sequence[int] | NDArray, max_path_len: float = MAX_PATH_LEN
) -> tuple[Array, Array]:
    """``(joint_relations, joints_graph_dist)``, both (J, J) float.

    Relations use :data:`EDGE_TYPES`, tested in AnyTop's order (self, child, parent,
    sibling, none) with a leaf's diagonal marked as end effector; distances are edge
    counts along the tree clipped at ``max_path_len``.
    """
    par = np.asarray(parents, dtype=np.int64)
    J = len(par)
    rel = np.full((J, J), float(EDGE_TYPES["no_relation"]))
    for i in range(J):
        for j in range(J):
            if i == j:
                rel[i, j] = EDGE_TYPES["self"]
            elif par[j] == i:
                rel[i, j] = EDGE_TYPES["child"]
            elif j == par[i]:
                rel[i, j] = EDGE_TYPES["parent"]
            elif par[j] == par[i]:
                rel[i, j] = EDGE_TYPES["sibling"]
    has_child = np.zeros(J, dtype=bool)
    has_child[par[par >= 0]] = True
    for leaf in np.flatnonzero(~has_child):
        rel[leaf, leaf] = EDGE_TYPES["end_effector"]
    # Tree distance = depth(i) + depth(j) − 2 depth(lowest common ancestor).
    anc = np.zeros((J, J), dtype=bool)  # anc[i, a]: a is i or an ancestor of i
    depth = np.zeros(J, dtype=np.int64)
    for i in range(J):
        anc[i, i] = True
        if par[i] >= 0:
            anc[i] |= anc[par[i]]
            depth[i] = depth[par[i]] + 1
    common = anc[:, None, :] & anc[None, :, :]
    lca_depth = np.max(np.where(common, depth[None, None, :], -1), axis=-1)
    dist = (depth[:, None] + depth[None, :] - 2 * lca_depth).astype(np.float64)
    return rel, np.minimum(dist, float(max_path_len))


def kinematic_chains(parents: Sequence[int] | NDArray, policy: str = "h_first") -> list[list[int]]:
    """Kinematic chains as AnyTop's ``parents2kinchains`` builds them.

    Depth first from the root; at a branch the main child (the highest index for
    ``"h_first"``, the lowest for ``"l_first"``) continues the current chain and each
    other child starts a new chain at the branch joint. Chains are listed in the
    order their leaves are reached, children visited highest first (``"h_first"``) or
    lowest first.
    """
    if policy not in ("h_first", "l_first"):
        raise InputError(f"policy must be 'h_first' or 'l_first', got {policy!r}")
    par = [int(p) for p in parents]
    children: list[list[int]] = [[] for _ in par]
    for j, p in enumerate(par[1:], 1):
        children[p].append(j)
    for c in children:
        c.sort(reverse=policy == "h_first")
    chains: list[list[int]] = []
    stack: list[tuple[int, list[int]]] = [(0, [])]
    while stack:
        j, chain = stack.pop()
        chain.append(j)
        kids = children[j]
        if not kids:
            chains.append(chain)
            continue
        main = max(kids) if policy == "h_first" else min(kids)
        # Push in reverse so the first child in visiting order is processed first.
        for kid in reversed(kids):
            stack.append((kid, chain if kid == main else [j]))
    return chains


# ====================================================================== joints by name

_TOKEN = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")


def _tokens(name: str) -> list[str]:
    out: list[str] = []
    for part in re.split(r"[^A-Za-z0-9]+", name):
        out.extend(t.lower() for t in _TOKEN.findall(part))
    return out


def _side(name: str) -> tuple[str | None, tuple[str, ...]]:
    toks = _tokens(name)
    left = any(t in ("l", "left") for t in toks)
    right = any(t in ("r", "right") for t in toks)
    key = tuple(t for t in toks if t not in ("l", "left", "r", "right"))
    if left == right:
        return None, key
    return ("L" if left else "R"), key


def guess_face_joints(skeleton: Skeleton) -> tuple[int, int, int, int] | None:
    """Face joints (r_hip, l_hip, r_shoulder, l_shoulder) guessed from names.

    Candidates are mirrored left/right pairs: joints at the same depth whose names are
    equal once a ``L``/``Left``/``R``/``Right`` token is removed (``LeftUpLeg`` /
    ``RightUpLeg``, ``thigh.L`` / ``thigh.R``), at least 5 % of the character's scale
    apart in the rest pose (coincident pairs such as CMU's hip joints give no
    direction). Pairs on leg chains rank first, then shallower and lower-index ones.
    The best pair is the "hips"; the best pair on other limbs (neither joint an
    ancestor or descendant of the first pair's) the "shoulders"; with only one pair it
    is used twice, as AnyTop does for snakes. ``None`` when no pair exists.
    """
    rest = skeleton.rest_positions
    depth = skeleton.depth
    groups: dict[tuple[tuple[str, ...], int], dict[str, int]] = {}
    for j, n in enumerate(skeleton.names):
        side, key = _side(n)
        if side is not None:
            groups.setdefault((key, int(depth[j])), {}).setdefault(side, j)
    min_gap = 0.05 * skeleton.scale
    pairs = [
        (g["R"], g["L"])
        for g in groups.values()
        if "L" in g and "R" in g and np.linalg.norm(rest[g["R"]] - rest[g["L"]]) > min_gap
    ]
    if not pairs:
        return None
    on_leg = {j for chain in skeleton.legs for j in chain[1:]}
    pairs.sort(
        key=lambda rl: (not (rl[0] in on_leg and rl[1] in on_leg), int(depth[rl[0]]), min(rl))
    )
    a = pairs[0]
    lineage = set(a)
    for j in a:
        lineage.update(skeleton.ancestors(j))
    below = set()
    for j in range(skeleton.num_joints):
        if any(x in a for x in skeleton.ancestors(j)):
            below.add(j)
    b = next((rl for rl in pairs[1:] if not (set(rl) & (lineage | below))), a)
    return (a[0], a[1], b[0], b[1])


def guess_foot_joints(skeleton: Skeleton) -> tuple[int, ...]:
    """AnyTop's foot joints: names containing toe/foot/phalanx/hoof/ashi, and all of
    their descendants (``get_common_features_from_T_pose``)."""
    hit = np.array([any(h in n.lower() for h in FOOT_NAME_HINTS) for n in skeleton.names])
    for j in range(1, skeleton.num_joints):
        hit[j] |= hit[skeleton.parents[j]]
    return tuple(int(j) for j in np.flatnonzero(hit))


def _resolve(skeleton: Skeleton, joints: Iterable[int | str], what: str) -> tuple[int, ...]:
    out = []
    for j in joints:
        if isinstance(j, str):
            out.append(skeleton.index(j))
        else:
            k = int(j)
            if not 0 <= k < skeleton.num_joints:
                raise InputError(
                    f"{what}: joint index {k} out of range 0..{skeleton.num_joints - 1}"
                )
            out.append(k)
    return tuple(out)


# ====================================================================== facing


def _yaw_to_plus_z(forward: Array) -> Array:
    """(T, 3, 3) rotations about +Y taking horizontal ``forward`` (T, 3) to +Z.

    Frames whose forward has no horizontal part reuse the previous frame's (the first
    valid one before it), or +Z when none is valid.
    """
    fx, fz = forward[:, 0], forward[:, 2]
    ok = np.hypot(fx, fz) > 1e-9
    T = len(forward)
    if not np.all(ok):
        idx = np.maximum.accumulate(np.where(ok, np.arange(T), -1))
        first = np.flatnonzero(ok)
        idx = np.where(idx >= 0, idx, first[0] if len(first) else -1)
        fx = np.where(idx >= 0, fx[np.maximum(idx, 0)], 0.0)
        fz = np.where(idx >= 0, fz[np.maximum(idx, 0)], 1.0)
    theta = -np.arctan2(fx, fz)
    c, s = np.cos(theta), np.sin(theta)
    R = np.zeros((T, 3, 3))
    R[:, 0, 0] = c
    R[:, 0, 2] = s
    R[:, 1, 1] = 1.0
    R[:, 2, 0] = -s
    R[:, 2, 2] = c
    return R


def _facing(p: Array, face: tuple[int, int, int, int] | None, G_rel_root: Array) -> Array:
    """World → facing-frame rotations (T, 3, 3), Y-up (``get_root_quat``)."""
    if face is not None:
        rh, lh, rs, ls = face
        across = (p[:, rh] - p[:, lh]) + (p[:, rs] - p[:, ls])
        forward = np.cross(np.array([0.0, 1.0, 0.0]), across)
    else:
        forward = G_rel_root @ np.array([0.0, 0.0, 1.0])
    return _yaw_to_plus_z(forward)


# ====================================================================== encode


def anytop_scale(skeleton: Skeleton) -> float:
    """Metres per AnyTop unit for ``skeleton``: its mean bone length over
    :data:`HML_AVG_BONELEN` (AnyTop's ``scale``). Pass it as ``encode(scale=…)`` to get
    features at AnyTop's scale."""
    b = skeleton.bone_lengths[1:]
    b = b[b > 0]
    if len(b) == 0:
        return 1.0
    return float(b.mean() / HML_AVG_BONELEN)


def _contact_thresholds(
    skeleton: Skeleton, scale: float, fps: float, height: float | None, vel: float | None
) -> tuple[float, float]:
    # AnyTop's constants hold for characters whose mean bone is HML_AVG_BONELEN units,
    # sampled at 20 fps; k converts them into this skeleton's feature units.
    k = anytop_scale(skeleton) / scale
    h = FOOT_CONTACT_HEIGHT_THRESH * k if height is None else float(height)
    v = FOOT_CONTACT_VEL_THRESH * k**2 * (FPS / fps) ** 2 if vel is None else float(vel)
    return h, v


@dataclass(frozen=True)
class _Options:
    scale: float
    face: tuple[int, int, int, int] | None
    feet: tuple[int, ...]
    height_thresh: float
    vel_thresh: float


def _options(
    skeleton: Skeleton,
    fps: float,
    *,
    scale: float,
    face_joints: Sequence[int | str] | str | None,
    foot_joints: Sequence[int | str] | None,
    height_thresh: float | None,
    vel_thresh: float | None,
) -> _Options:
    if not np.isfinite(scale) or scale <= 0:
        raise InputError(f"scale must be positive (metres per feature unit), got {scale}")
    if isinstance(face_joints, str):
        if face_joints != "root":
            raise InputError(f"face_joints must be 4 joints, None or 'root', got {face_joints!r}")
        face = None
    elif face_joints is None:
        face = guess_face_joints(skeleton)
    else:
        f = _resolve(skeleton, face_joints, "face_joints")
        if len(f) != 4:
            raise InputError(
                f"face_joints must name 4 joints (r_hip, l_hip, r_sdr, l_sdr), got {f}"
            )
        face = (f[0], f[1], f[2], f[3])
    feet = (
        guess_foot_joints(skeleton)
        if foot_joints is None
        else _resolve(skeleton, foot_joints, "foot_joints")
    )
    h, v = _contact_thresholds(skeleton, scale, fps, height_thresh, vel_thresh)
    return _Options(float(scale), face, feet, h, v)


def _features(
    motion: Motion,
    opt: _Options,
    *,
    contacts: ArrayLike | None,
    canonicalize: bool,
    drop_last: bool,
    translations: str = "keep",
) -> tuple[Array, Array]:
    """(data (N, J, 13), placement (4, 4)) for ``motion``."""
    sk = motion.skeleton
    T, J = motion.num_frames, sk.num_joints
    if T < 2:
        raise MotionError(f"AnyTop features need at least 2 frames (velocities), got {T}")
    if translations not in ("keep", "drop"):
        raise InputError(f"translations must be 'keep' or 'drop', got {translations!r}")
    if translations == "drop" and motion.translations is not None:
        motion = motion.replace(translations=None)
    Gz, pz = motion.fk()
    p = (pz @ _A.T) / opt.scale
    G = _A @ Gz @ _A.T
    Cz, _ = sk.rest_transforms()
    C = _A @ Cz @ _A.T
    G_rel = G @ np.swapaxes(C, -1, -2)[None]

    F = _facing(p, opt.face, G_rel[:, 0])
    placement = np.eye(4)
    root_xz0 = p[0, 0] * np.array([1.0, 0.0, 1.0])
    if canonicalize:
        # AnyTop's process_anim: turn the clip so frame 0 faces +Z, then move the root's
        # horizontal position at frame 0 to the origin.
        R0 = F[0]
        p = (p - root_xz0) @ R0.T
        G_rel = R0 @ G_rel
        F = F @ R0.T
        placement[:3, :3] = R0.T
    placement[:3, 3] = root_xz0

    root_xz = p[:, 0:1] * np.array([1.0, 0.0, 1.0])
    ric = np.einsum("tab,tjb->tja", F, p - root_xz)

    parents = sk.parents
    L_rel = np.empty_like(G_rel)
    L_rel[:, 0] = G_rel[:, 0]
    L_rel[:, 1:] = np.swapaxes(G_rel[:, parents[1:]], -1, -2) @ G_rel[:, 1:]
    rot = np.empty((T, J, 6))
    rot[:, 0] = matrix_to_sixd(F)
    rot[:, 1:] = matrix_to_sixd(L_rel[:, parents[1:]])

    vel = np.einsum("tab,tjb->tja", F[1:], p[1:] - p[:-1])

    if contacts is None:
        fc = np.zeros((T - 1, J))
        if opt.feet:
            feet = list(opt.feet)
            disp2 = np.sum((p[1:, feet] - p[:-1, feet]) ** 2, axis=-1)
            low = np.abs(p[1:, feet, 1]) <= opt.height_thresh
            fc[:, feet] = ((disp2 <= opt.vel_thresh) & low).astype(np.float64)
    else:
        c = np.asarray(contacts, dtype=np.float64)
        if c.shape == (T, J):
            c = c[1:]  # feature frame t holds the contact of frame t + 1
        if c.shape != (T - 1, J) or not np.all(np.isfinite(c)):
            raise InputError(f"contacts must be finite with shape ({T}, {J}) or ({T - 1}, {J})")
        fc = c
    data = np.concatenate((ric[:-1], rot[:-1], vel, fc[..., None]), axis=-1)
    if not drop_last:
        # Keep frame T−1 with the last velocity and contact repeated.
        last = np.concatenate((ric[-1], rot[-1], vel[-1], fc[-1][:, None]), axis=-1)
        data = np.concatenate((data, last[None]), axis=0)
    return data, placement


def encode(
    motion: Motion,
    *,
    contacts: ArrayLike | None = None,
    foot_joints: Sequence[int | str] | None = None,
    face_joints: Sequence[int | str] | str | None = None,
    cond: Mapping[str, Any] | None = None,
    scale: float = 1.0,
    canonicalize: bool = False,
    drop_last: bool = True,
    translations: str = "keep",
    height_thresh: float | None = None,
    vel_thresh: float | None = None,
    object_type: str = "",
) -> Features:
    """AnyTop/ACT features of ``motion`` (see the module docstring for every slot).

    Parameters
    ----------
    motion : Motion
        At least 2 frames.
    contacts : (T, J) or (T − 1, J) float, optional
        Contact labels in [0, 1] to store instead of computing them; a (T, J) array is
        shifted by one frame (feature frame t holds frame t + 1's contact).
    foot_joints : joint names or indices, optional
        Where contacts are computed; default :func:`guess_foot_joints`.
    face_joints : 4 joints (r_hip, l_hip, r_shoulder, l_shoulder), ``"root"`` or None
        Facing from these joints, from the root's heading (``"root"``), or guessed
        (:func:`guess_face_joints`, falling back to the root's heading).
    cond : dict, optional
        A character ``cond`` to attach (e.g. from :func:`make_cond` over many clips);
        default: :func:`make_cond` of this clip alone.
    scale : float
        Metres per feature unit (:func:`anytop_scale` for AnyTop's scale).
    canonicalize : bool
        Turn the clip to face +Z at frame 0 and move the root to the origin
        horizontally first, as AnyTop's data preparation does. The transform is kept in
        ``Features.placement`` so decoding restores the original placement.
    drop_last : bool
        Drop the last frame as AnyTop does (N = T − 1); otherwise keep it, repeating the
        last velocity and contact.
    translations : "keep" or "drop"
        Per-frame local translations (glTF translation channels, BVH position channels
        on non-root joints) cannot be stored in the rotation slots. ``"keep"`` computes
        positions, velocities and contacts from the full motion (decode them with
        ``decode(from_="positions", translations=True)``); ``"drop"`` encodes the motion
        without them, as AnyTop's data preparation does (``get_hml_aligned_anim`` puts
        every non-root joint at its T-pose offset).
    height_thresh, vel_thresh : float, optional
        Contact thresholds in feature units (height) and squared feature units per
        frame (displacement); default AnyTop's, rescaled (module docstring).
    object_type : str
        Character name stored in a generated ``cond``.
    """
    if not isinstance(motion, Motion):
        raise InputError(f"encode needs a Motion, got {type(motion).__name__}")
    sk = motion.skeleton
    opt = _options(
        sk,
        motion.fps,
        scale=scale,
        face_joints=face_joints,
        foot_joints=foot_joints,
        height_thresh=height_thresh,
        vel_thresh=vel_thresh,
    )
    data, placement = _features(
        motion,
        opt,
        contacts=contacts,
        canonicalize=canonicalize,
        drop_last=drop_last,
        translations=translations,
    )
    if cond is None:
        cond = _make_cond(sk, [data], opt, object_type=object_type, fps=motion.fps)
    else:
        cond = dict(cond)
        _check_cond(cond, sk.num_joints)
    return Features(
        data=data,
        cond=dict(cond),
        fps=motion.fps,
        scale=opt.scale,
        placement=placement,
        skeleton=sk,
        face_joints=opt.face,
        foot_joints=opt.feet,
    )


# ====================================================================== cond


def feature_stats(data: ArrayLike) -> tuple[Array, Array]:
    """AnyTop's ``get_mean_std``: mean and grouped std (J, 13) over all frames of
    ``data`` (N, J, 13) (concatenate clips along frames first)."""
    d = np.asarray(data, dtype=np.float64)
    if d.ndim != 3 or d.shape[2] != FEATURE_LEN or len(d) == 0:
        raise InputError(
            f"feature_stats needs (N, J, {FEATURE_LEN}) data with N > 0, got {d.shape}"
        )
    mean = d.mean(axis=0)
    std = d.std(axis=0)
    for rows in (slice(0, 1), slice(1, None)):
        for cols in (slice(0, 3), slice(3, 9), slice(9, 12)):
            block = std[rows, cols]
            if block.size:
                std[rows, cols] = block.mean()
    c = std[:, 12]
    nz = c != 0
    if np.any(nz):
        c[nz] = c[nz].mean()
    c[~nz] = 1.0
    return mean, std


def _check_cond(cond: Mapping[str, Any], J: int | None = None) -> None:
    missing = [k for k in COND_KEYS if k != "object_type" and k not in cond]
    if missing:
        raise InputError(f"cond is missing keys {missing}; a cond has {list(COND_KEYS)}")
    n = len(cond["parents"])
    if J is not None and n != J:
        raise InputError(f"cond has {n} joints, the skeleton/features have {J}")
    for k, shape in (("offsets", (n, 3)), ("mean", (n, 13)), ("std", (n, 13))):
        if np.shape(cond[k]) != shape:
            raise InputError(f"cond[{k!r}] must have shape {shape}, got {np.shape(cond[k])}")


def _cond_offsets(sk: Skeleton, scale: float) -> Array:
    rest = sk.rest_positions @ _A.T / scale
    off = rest.copy()
    off[1:] = rest[1:] - rest[sk.parents[1:]]
    return off


def _make_cond(
    sk: Skeleton,
    datas: Sequence[Array],
    opt: _Options,
    *,
    object_type: str,
    fps: float,
    chain_policy: str = "h_first",
    max_path_len: float = MAX_PATH_LEN,
) -> dict[str, Any]:
    rel, dist = joint_relations(sk.parents, max_path_len)
    tpos, _ = _features(
        Motion.rest(sk, frames=2, fps=fps), opt, contacts=None, canonicalize=True, drop_last=True
    )
    if datas:
        mean, std = feature_stats(np.concatenate(list(datas), axis=0))
    else:
        mean, std = np.zeros((sk.num_joints, 13)), np.ones((sk.num_joints, 13))
    return {
        "tpos_first_frame": tpos[0],
        "joint_relations": rel,
        "joints_graph_dist": dist,
        "object_type": object_type,
        "parents": np.array(sk.parents, dtype=np.int64),
        "offsets": _cond_offsets(sk, opt.scale),
        "joints_names": list(sk.names),
        "kinematic_chains": kinematic_chains(sk.parents, chain_policy),
        "mean": mean,
        "std": std,
    }


def make_cond(
    skeleton: Skeleton,
    motions: Sequence[Motion] = (),
    *,
    object_type: str = "",
    face_joints: Sequence[int | str] | str | None = None,
    foot_joints: Sequence[int | str] | None = None,
    scale: float = 1.0,
    fps: float | None = None,
    chain_policy: str = "h_first",
    max_path_len: float = MAX_PATH_LEN,
    canonicalize: bool = False,
    translations: str = "keep",
    height_thresh: float | None = None,
    vel_thresh: float | None = None,
) -> dict[str, Any]:
    """A character's AnyTop ``cond`` dict (keys :data:`COND_KEYS`).

    ``mean``/``std`` are :func:`feature_stats` over the features of ``motions`` (all on
    ``skeleton``, encoded with the same options); without motions they are 0 and 1.
    ``tpos_first_frame`` encodes the rest pose turned to face +Z. ``fps`` (default: the
    first motion's, else 20) sets the contact threshold used for the rest pose.
    """
    if fps is None:
        fps = motions[0].fps if motions else FPS
    opt = _options(
        skeleton,
        fps,
        scale=scale,
        face_joints=face_joints,
        foot_joints=foot_joints,
        height_thresh=height_thresh,
        vel_thresh=vel_thresh,
    )
    datas = []
    for i, m in enumerate(motions):
        if m.skeleton.names != skeleton.names or not np.array_equal(
            m.skeleton.parents, skeleton.parents
        ):
            raise InputError(f"motion {i} ({m.name!r}) is not on this skeleton")
        o = _options(
            skeleton,
            m.fps,
            scale=scale,
            face_joints=face_joints,
            foot_joints=foot_joints,
            height_thresh=height_thresh,
            vel_thresh=vel_thresh,
        )
        feats, _ = _features(
            m,
            o,
            contacts=None,
            canonicalize=canonicalize,
            drop_last=True,
            translations=translations,
        )
        datas.append(feats)
    return _make_cond(
        skeleton,
        datas,
        opt,
        object_type=object_type,
        fps=fps,
        chain_policy=chain_policy,
        max_path_len=max_path_len,
    )


def skeleton_from_cond(cond: Mapping[str, Any], *, scale: float = 1.0, path: str = "") -> Skeleton:
    """The character's skeleton from ``cond``: its T-pose offsets as rest offsets
    (identity rest rotations), Z-up, metres (``scale`` metres per unit)."""
    _check_cond(cond)
    parents = np.asarray(cond["parents"], dtype=np.int64)
    J = len(parents)
    names = list(cond.get("joints_names") or [])
    if len(names) != J or len(set(map(str, names))) != J or not all(names):
        names = [f"joint_{j}" for j in range(J)]
    offs = np.asarray(cond["offsets"], dtype=np.float64) @ Y_UP_TO_Z_UP.T * scale
    src = SourceInfo(format="anytop", path=path, up="Y", scale=scale, unit=unit_name(scale))
    return Skeleton(tuple(str(n) for n in names), parents, offs, source=src)


# ====================================================================== decode


def _chordal_mean(Rs: Array) -> Array:
    """(T, 3, 3) rotation nearest the mean of ``Rs`` (T, K, 3, 3)."""
    if Rs.shape[1] == 1:
        return Rs[:, 0]
    U, _, Vt = np.linalg.svd(Rs.sum(axis=1))
    d = np.sign(np.linalg.det(U @ Vt))
    U[:, :, 2] *= np.where(d == 0, 1.0, d)[:, None]
    return U @ Vt


def _root_path(data: Array, F: Array) -> Array:
    """Root positions (N, 3) in the decoded frame (``recover_root_quat_and_pos_np``)."""
    N = len(data)
    step = np.zeros((N, 3))
    step[1:, 0] = data[:-1, 0, 9]
    step[1:, 2] = data[:-1, 0, 11]
    step = np.einsum("tba,tb->ta", F, step)  # Fᵀ: facing frame → world
    root = np.cumsum(step, axis=0)
    root[:, 1] = data[:, 0, 1]
    return root


def decode(
    features: Features | ArrayLike,
    cond: Mapping[str, Any] | None = None,
    *,
    from_: str = "rotations",
    fps: float | None = None,
    skeleton: Skeleton | None = None,
    scale: float | None = None,
    twist: str = "rest",
    translations: bool = False,
) -> Motion:
    """A :class:`Motion` (Z-up, metres) from AnyTop/ACT features.

    Parameters
    ----------
    features : Features or (N, J, 13) array
        Unnormalised features (see :func:`denormalize`). A :class:`Features` brings its
        cond, fps, scale, placement and source skeleton; a bare array starts the root at
        x = z = 0 (all the representation stores).
    cond : dict, optional
        The character's cond (required for a bare array).
    from_ : "rotations" or "positions"
        Decode the rotation slots (exact for the encoder's output; leaf rotations are
        not stored and come back at rest), or the position slots alone, fitting
        rotations with :func:`act_phys.io.positions.fit_rotations`.
    fps : float, optional
        Frame rate (default the Features' or 20).
    skeleton : Skeleton, optional
        Decode onto this skeleton (its rest rotations are the T-pose's); default the
        Features' source skeleton, else :func:`skeleton_from_cond`.
    scale : float, optional
        Metres per feature unit (default the Features', else 1).
    twist, translations
        Passed to :func:`act_phys.io.positions.fit_rotations` for ``from_="positions"``;
        ``translations=True`` reproduces the position slots exactly even where bone
        lengths vary (clips with translation channels encoded with
        ``translations="keep"``).
    """
    placement = np.eye(4)
    if isinstance(features, Features):
        data = features.data
        cond = features.cond if cond is None else cond
        fps = features.fps if fps is None else fps
        skeleton = features.skeleton if skeleton is None else skeleton
        scale = features.scale if scale is None else scale
        placement = features.placement
    else:
        data = np.asarray(features, dtype=np.float64)
        if cond is None:
            raise InputError("decoding a bare feature array needs its cond")
    fps = FPS if fps is None else float(fps)
    scale = 1.0 if scale is None else float(scale)
    if from_ not in ("rotations", "positions"):
        raise InputError(f"from_ must be 'rotations' or 'positions', got {from_!r}")
    if data.ndim != 3 or data.shape[2] != FEATURE_LEN:
        raise InputError(f"features must have shape (N, J, {FEATURE_LEN}), got {data.shape}")
    if len(data) < 1 or not np.all(np.isfinite(data)):
        raise InputError("features must have at least one frame and be finite")
    _check_cond(cond, data.shape[1])
    if skeleton is None:
        skeleton = skeleton_from_cond(cond, scale=scale)
    elif skeleton.num_joints != data.shape[1]:
        raise InputError(f"skeleton has {skeleton.num_joints} joints, features {data.shape[1]}")
    sk = skeleton
    N, J = data.shape[:2]
    parents = sk.parents
    F = sixd_to_matrix(data[:, 0, 3:9])
    root = _root_path(data, F)
    Pr, Pt = placement[:3, :3], placement[:3, 3]

    if from_ == "positions":
        pos = np.einsum("tba,tjb->tja", F, data[:, :, 0:3])
        pos[:, :, 0] += root[:, None, 0]
        pos[:, :, 2] += root[:, None, 2]
        pos[:, 0] = root
        world = (pos @ Pr.T + Pt) * scale
        root_z, quats, trans = fit_rotations(world @ _A, sk, twist=twist, translations=translations)
        return Motion(sk, fps, root_z, quats, trans, name="anytop")

    mats = sixd_to_matrix(data[:, :, 3:9])
    L_rel = np.broadcast_to(np.eye(3), (N, J, 3, 3)).copy()
    for j, kids in enumerate(sk.children):
        if kids:
            L_rel[:, j] = _chordal_mean(mats[:, list(kids)])
    if not sk.children[0]:
        L_rel[:, 0] = np.swapaxes(F, -1, -2)
    G_rel = np.empty_like(L_rel)
    G_rel[:, 0] = L_rel[:, 0]
    for j in range(1, J):
        G_rel[:, j] = G_rel[:, parents[j]] @ L_rel[:, j]
    Cz, _ = sk.rest_transforms()
    C = _A @ Cz @ _A.T
    G = Pr @ G_rel @ C[None]
    Gz = _A.T @ G @ _A
    L = np.empty_like(Gz)
    L[:, 0] = Gz[:, 0]
    L[:, 1:] = np.swapaxes(Gz[:, parents[1:]], -1, -2) @ Gz[:, 1:]
    root_z = ((root @ Pr.T + Pt) * scale) @ _A
    return Motion(sk, fps, root_z, matrix_to_quat(L), name="anytop")


# ====================================================================== normalisation


def _stats(cond: Mapping[str, Any], J: int) -> tuple[Array, Array]:
    mean = np.asarray(cond["mean"], dtype=np.float64)
    std = np.asarray(cond["std"], dtype=np.float64)
    if mean.shape != (J, FEATURE_LEN) or std.shape != (J, FEATURE_LEN):
        raise InputError(
            f"cond mean/std must have shape ({J}, {FEATURE_LEN}), got {mean.shape}, {std.shape}"
        )
    return mean, std


def normalize(data: ArrayLike, cond: Mapping[str, Any], *, eps: float = _NORM_EPS) -> Array:
    """``(data − mean) / (std + eps)`` with NaN → 0, as AnyTop's dataset does.

    ``data`` is (..., J, 13)."""
    d = np.asarray(data, dtype=np.float64)
    if d.ndim < 2 or d.shape[-1] != FEATURE_LEN:
        raise InputError(f"features must have shape (..., J, {FEATURE_LEN}), got {d.shape}")
    mean, std = _stats(cond, d.shape[-2])
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.nan_to_num((d - mean) / (std + eps))


def denormalize(data: ArrayLike, cond: Mapping[str, Any], *, eps: float = _NORM_EPS) -> Array:
    """Inverse of :func:`normalize`: ``data · (std + eps) + mean``.

    AnyTop's own inverse uses ``std`` alone (``eps=0``); the default is the exact
    inverse of :func:`normalize`."""
    d = np.asarray(data, dtype=np.float64)
    if d.ndim < 2 or d.shape[-1] != FEATURE_LEN:
        raise InputError(f"features must have shape (..., J, {FEATURE_LEN}), got {d.shape}")
    mean, std = _stats(cond, d.shape[-2])
    return d * (std + eps) + mean


_denormalize = denormalize  # read_anytop's keyword of the same name shadows it


@dataclass(frozen=True)
class TrackStats:
    """ACT's track statistics: ``mu`` (3,) mean tracked point, ``sigma`` RMS distance
    from it, ``eps`` the stabiliser (same units as the points)."""

    mu: Array
    sigma: float
    eps: float


def track_root_normalize(
    root_pos: ArrayLike,
    track_positions: ArrayLike,
    eps: float = 1e-6,
    *,
    mask: ArrayLike | None = None,
) -> tuple[Array, TrackStats]:
    """ACT's track-guided root normalisation ``(p_root − μ) / (σ + eps)``.

    Parameters
    ----------
    root_pos : (T, 3) float
    track_positions : (T, K, 3) or (M, 3) float
        Tracked points; ``μ`` is their mean over all points and frames and
        ``σ = sqrt(mean ‖p − μ‖²)``.
    mask : (T, K) or (M,) bool, optional
        Points to include (e.g. visible, valid tracks); default all.

    Returns
    -------
    (T, 3) normalised root positions and the :class:`TrackStats` to invert them.
    """
    r = np.asarray(root_pos, dtype=np.float64)
    pts = np.asarray(track_positions, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 3:
        raise InputError(f"root_pos must have shape (T, 3), got {r.shape}")
    if pts.shape[-1:] != (3,) or pts.ndim not in (2, 3):
        raise InputError(f"track_positions must have shape (T, K, 3) or (M, 3), got {pts.shape}")
    flat = pts.reshape(-1, 3)
    if mask is not None:
        m = np.asarray(mask, dtype=bool)
        if m.shape != pts.shape[:-1]:
            raise InputError(f"mask must have shape {pts.shape[:-1]}, got {m.shape}")
        flat = flat[m.reshape(-1)]
    flat = flat[np.all(np.isfinite(flat), axis=1)]
    if len(flat) == 0:
        raise InputError("no finite tracked points to normalise with")
    if eps < 0:
        raise InputError(f"eps must be >= 0, got {eps}")
    mu = flat.mean(axis=0)
    sigma = float(np.sqrt(np.mean(np.sum((flat - mu) ** 2, axis=1))))
    if sigma + eps <= 0:
        raise InputError("tracked points are all identical and eps = 0: cannot normalise")
    return (r - mu) / (sigma + eps), TrackStats(mu, sigma, float(eps))


def track_root_denormalize(root_norm: ArrayLike, stats: TrackStats) -> Array:
    """Inverse of :func:`track_root_normalize`: ``p̃ · (σ + eps) + μ``."""
    return np.asarray(root_norm, dtype=np.float64) * (stats.sigma + stats.eps) + stats.mu


def _offset_terms(offsets: ArrayLike, parents: Sequence[int] | NDArray) -> Array:
    o = np.asarray(offsets, dtype=np.float64)
    par = np.asarray(parents, dtype=np.int64)
    J = len(par)
    if o.shape != (J, 3):
        raise InputError(f"offsets must have shape ({J}, 3), got {o.shape}")
    if par[0] != -1 or np.any(par[1:] < 0) or np.any(par[1:] >= np.arange(1, J)):
        raise InputError("parents must be root-first with the root at index 0")
    bone = o.copy()
    bone[0] = 0.0  # the root's offset is a position, not a bone: o_parent(root) = 0
    term = bone.copy()
    term[1:] += bone[par[1:]]
    term[0] = 0.0  # the root row is left as is (it has its own normalisation)
    return term


def offset_normalize(
    positions: ArrayLike, offsets: ArrayLike, parents: Sequence[int] | NDArray
) -> Array:
    """ACT's offset-based normalisation ``p̃_j = p̂_j − (o_j + o_parent(j))``, j ≥ 1.

    ``positions`` (..., J, 3) are root-relative positions; ``offsets`` (J, 3) the
    ``cond`` offsets in the same frame and units. The root's offset counts as zero
    (so a child of the root subtracts its own offset only) and the root row passes
    through unchanged."""
    p = np.asarray(positions, dtype=np.float64)
    term = _offset_terms(offsets, parents)
    if p.shape[-2:] != term.shape:
        raise InputError(f"positions must have shape (..., {len(term)}, 3), got {p.shape}")
    return p - term


def offset_denormalize(
    normalized: ArrayLike, offsets: ArrayLike, parents: Sequence[int] | NDArray
) -> Array:
    """Inverse of :func:`offset_normalize`."""
    p = np.asarray(normalized, dtype=np.float64)
    term = _offset_terms(offsets, parents)
    if p.shape[-2:] != term.shape:
        raise InputError(f"positions must have shape (..., {len(term)}, 3), got {p.shape}")
    return p + term


# ====================================================================== files


def load_cond(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load an AnyTop ``cond.npy`` (a pickled dict; only load files you trust)."""
    p = Path(path)
    if not p.is_file():
        raise FormatError("no such cond file", path=p)
    try:
        obj = np.load(p, allow_pickle=True)
        if isinstance(obj, np.ndarray) and obj.dtype == object and obj.shape == ():
            obj = obj.item()
    except Exception as e:  # numpy/pickle raise many types for a broken file
        raise FormatError(f"not a cond .npy file ({type(e).__name__}: {e})", path=p) from None
    if not isinstance(obj, dict):
        raise FormatError(f"a cond file holds a dict, found {type(obj).__name__}", path=p)
    return obj


def _select_cond(
    conds: Mapping[str, Any], object_type: str | None, stem: str, where: Path
) -> dict[str, Any]:
    if "parents" in conds:  # a single character's cond
        return dict(conds)
    if object_type is not None:
        if object_type not in conds:
            raise FormatError(
                f"object type {object_type!r} not in cond; it has {sorted(conds)}", path=where
            )
        return dict(conds[object_type])
    # AnyTop names clips "<object_type>_<action>_<n>.npy" and samples "<type>_rep_…".
    keys = [k for k in conds if stem == k or stem.startswith(f"{k}_")]
    if not keys:
        if len(conds) == 1:
            return dict(next(iter(conds.values())))
        raise FormatError(
            f"cannot tell the object type of {stem!r}; pass object_type= (one of {sorted(conds)})",
            path=where,
        )
    return dict(conds[max(keys, key=len)])


def _find_cond(path: Path) -> Path | None:
    for folder in (path.parent, path.parent.parent):
        c = folder / "cond.npy"
        if c.is_file() and c.resolve() != path.resolve():
            return c
    return None


def _unit_gap(data: Array) -> float:
    c1 = np.linalg.norm(data[..., 3:6], axis=-1)
    c2 = np.linalg.norm(data[..., 6:9], axis=-1)
    return float(np.median(np.abs(c1 - 1.0)) + np.median(np.abs(c2 - 1.0)))


def _looks_raw(data: Array, cond: Mapping[str, Any]) -> bool:
    # Unnormalised features hold (nearly, for a network's output) unit-length 6D
    # columns; normalised ones only do once denormalised. Pick the closer reading.
    return _unit_gap(data) <= _unit_gap(_denormalize(data, cond))


def read_anytop(
    path: str | os.PathLike[str],
    *,
    cond: Mapping[str, Any] | None = None,
    cond_path: str | os.PathLike[str] | None = None,
    fps: float = FPS,
    object_type: str | None = None,
    denormalize: bool | None = None,
    scale: float = 1.0,
    from_: str = "rotations",
    skeleton: Skeleton | None = None,
) -> Motion:
    """Read an AnyTop/ACT feature file ``.npy`` (N, J, 13) into a :class:`Motion`.

    Parameters
    ----------
    path : the features. (J, 13, N) arrays (the model's raw layout) are accepted too.
    cond : a character's cond, or AnyTop's ``{object_type: cond}`` dict.
    cond_path : a ``cond.npy``; default ``cond.npy`` beside the file or one folder up
        (AnyTop keeps ``cond.npy`` above ``motions/``).
    fps : frame rate (AnyTop: 20).
    object_type : which character of a multi-character cond; default from the file
        name's prefix (``Fox_walk_3.npy`` → ``Fox``).
    denormalize : undo ``(x − mean)/(std + 1e-6)`` first; ``None`` decides from the data:
        whichever reading has 6D columns closer to unit length (raw features have them,
        a network's raw output nearly).
    scale : metres per feature unit.
    from_ : "rotations" or "positions" (see :func:`decode`).
    skeleton : decode onto this skeleton instead of the cond's.
    """
    p = Path(path)
    if not p.is_file():
        raise FormatError("no such file", path=p)
    try:
        data = np.load(p, allow_pickle=False)
    except Exception as e:
        raise FormatError(f"not a numeric .npy array ({type(e).__name__}: {e})", path=p) from None
    if not isinstance(data, np.ndarray) or data.dtype.kind not in "fiu":
        raise FormatError("expected a numeric array of AnyTop features", path=p)
    data = np.asarray(data, dtype=np.float64)
    if data.ndim == 4 and data.shape[0] == 1:
        data = data[0]
    if data.ndim == 3 and data.shape[2] != FEATURE_LEN and data.shape[1] == FEATURE_LEN:
        data = np.transpose(data, (2, 0, 1))
    if data.ndim != 3 or data.shape[2] != FEATURE_LEN:
        raise FormatError(f"expected features of shape (N, J, 13), got {data.shape}", path=p)
    if not np.all(np.isfinite(data)):
        raise FormatError("features contain NaN or infinity", path=p)
    if cond is None:
        cp = Path(cond_path) if cond_path is not None else _find_cond(p)
        if cp is None:
            raise FormatError(
                "no cond.npy beside the file or one folder up; pass cond= or cond_path=",
                path=p,
            )
        conds: Mapping[str, Any] = load_cond(cp)
        where = cp
    else:
        conds, where = cond, p
    c = _select_cond(conds, object_type, p.stem, where)
    try:
        _check_cond(c, data.shape[1])
    except InputError as e:
        raise FormatError(str(e), path=p) from None
    if denormalize is None:
        denormalize = not _looks_raw(data, c)
    if denormalize:
        data = _denormalize(data, c)
    sk = skeleton
    if sk is None:
        sk = skeleton_from_cond(c, scale=scale, path=str(p))
    m = decode(data, c, from_=from_, fps=fps, skeleton=sk, scale=scale)
    return m.replace(name=p.stem)


def write_anytop(
    motion: Motion | Features,
    path: str | os.PathLike[str],
    cond_path: str | os.PathLike[str] | None = None,
    *,
    object_type: str | None = None,
    **encode_options: Any,
) -> Path:
    """Write ``motion``'s features to ``path`` (.npy, (N, J, 13) float64) and its cond.

    The cond goes into ``cond_path`` (default ``cond.npy`` beside ``path``) under
    ``object_type`` (default the file name's prefix before the first ``_``), merged
    with the characters already there, as AnyTop stores it. ``encode_options`` go to
    :func:`encode`. Returns the features' path.
    """
    p = Path(path)
    if p.suffix.lower() != ".npy":
        raise InputError(f"AnyTop features are .npy files, got {p.name!r}")
    otype = object_type if object_type is not None else p.stem.split("_")[0]
    if isinstance(motion, Features):
        if encode_options:
            raise InputError("encode options given with already encoded Features")
        feats = motion
    else:
        feats = encode(motion, object_type=otype, **encode_options)
    cond = dict(feats.cond)
    cond["object_type"] = otype
    cp = Path(cond_path) if cond_path is not None else p.with_name("cond.npy")
    conds: dict[str, Any] = {}
    if cp.is_file():
        existing = load_cond(cp)
        conds = {} if "parents" in existing else dict(existing)
    conds[otype] = cond
    with atomic_path(p) as tmp:
        np.save(tmp, np.asarray(feats.data, dtype=np.float64))
    with atomic_path(cp) as tmp:
        np.save(tmp, np.array(conds, dtype=object), allow_pickle=True)
    return p
