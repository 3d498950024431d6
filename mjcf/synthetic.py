"""Skeletons and motions made in code, for tests and benchmarks of the builder.

They cover the topologies the builder must handle without a file: a chain, a biped
with end sites, a 28-joint snake lying on the ground with non-identity rest
rotations, and a 100-joint random "dragon" with zero-length bones, coincident joints,
random rest rotations and Euler orders. World is Z-up, metres.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from act_phys.motion import Motion
from act_phys.rotations import (
    EULER_ORDERS,
    axis_angle_to_quat,
    matrix_to_quat,
    quat_mul,
    quat_to_matrix,
)
from act_phys.skeleton import EndSite, Skeleton, SourceInfo

__all__ = ["biped", "chain", "dragon", "random_motion", "snake"]


def chain(n: int = 4, length: float = 0.25, height: float = 0.1) -> Skeleton:
    """A straight vertical chain of ``n`` joints (root at ``height``) with an end site."""
    offs = np.zeros((n, 3))
    offs[0] = (0.0, 0.0, height)
    offs[1:, 2] = length
    return Skeleton(
        names=tuple(f"link{i}" for i in range(n)),
        parents=np.arange(-1, n - 1),
        offsets=offs,
        end_sites=(EndSite("tip", n - 1, np.array([0.0, 0.0, length])),),
        source=SourceInfo(format="synthetic"),
    )


def biped() -> Skeleton:
    """A 19-joint humanoid standing on z = 0 (T-pose, facing −Y), BVH-style (identity
    rest rotations, per-joint Euler orders), with five end sites."""
    j: list[tuple[str, str | None, tuple[float, float, float]]] = [
        ("Hips", None, (0.0, 0.0, 0.95)),
        ("Spine", "Hips", (0.0, 0.0, 0.12)),
        ("Chest", "Spine", (0.0, 0.0, 0.18)),
        ("Neck", "Chest", (0.0, 0.0, 0.2)),
        ("Head", "Neck", (0.0, 0.0, 0.1)),
        ("LeftShoulder", "Chest", (0.04, 0.0, 0.15)),
        ("LeftArm", "LeftShoulder", (0.14, 0.0, 0.0)),
        ("LeftForeArm", "LeftArm", (0.28, 0.0, 0.0)),
        ("LeftHand", "LeftForeArm", (0.25, 0.0, 0.0)),
        ("RightShoulder", "Chest", (-0.04, 0.0, 0.15)),
        ("RightArm", "RightShoulder", (-0.14, 0.0, 0.0)),
        ("RightForeArm", "RightArm", (-0.28, 0.0, 0.0)),
        ("RightHand", "RightForeArm", (-0.25, 0.0, 0.0)),
        ("LeftUpLeg", "Hips", (0.1, 0.0, -0.05)),
        ("LeftLeg", "LeftUpLeg", (0.0, 0.0, -0.42)),
        ("LeftFoot", "LeftLeg", (0.0, 0.0, -0.4)),
        ("RightUpLeg", "Hips", (-0.1, 0.0, -0.05)),
        ("RightLeg", "RightUpLeg", (0.0, 0.0, -0.42)),
        ("RightFoot", "RightLeg", (0.0, 0.0, -0.4)),
    ]
    names = [n for n, _, _ in j]
    idx = {n: i for i, n in enumerate(names)}
    parents = [-1 if p is None else idx[p] for _, p, _ in j]
    sites = (
        EndSite("Head_end", idx["Head"], np.array([0.0, 0.0, 0.18])),
        EndSite("LeftHand_end", idx["LeftHand"], np.array([0.15, 0.0, 0.0])),
        EndSite("RightHand_end", idx["RightHand"], np.array([-0.15, 0.0, 0.0])),
        EndSite("LeftToe_end", idx["LeftFoot"], np.array([0.0, -0.16, -0.08])),
        EndSite("RightToe_end", idx["RightFoot"], np.array([0.0, -0.16, -0.08])),
    )
    orders = tuple("ZXY" if i % 3 else "ZYX" for i in range(len(names)))
    return Skeleton(
        names=tuple(names),
        parents=np.array(parents),
        offsets=np.array([o for _, _, o in j], dtype=np.float64),
        end_sites=sites,
        rotation_orders=orders,
        source=SourceInfo(format="synthetic"),
    )


def _from_world(
    parents: NDArray[np.int64], p_world: NDArray[np.float64], R_world: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Local offsets and rest rotations (wxyz) of a pose given in world coordinates."""
    J = len(parents)
    offs = np.empty((J, 3))
    rest = np.empty((J, 4))
    offs[0] = p_world[0]
    rest[0] = matrix_to_quat(R_world[0])
    for j in range(1, J):
        k = parents[j]
        offs[j] = R_world[k].T @ (p_world[j] - p_world[k])
        rest[j] = matrix_to_quat(R_world[k].T @ R_world[j])
    return offs, rest


def snake(n: int = 28, length: float = 2.0, radius: float = 0.04, seed: int = 0) -> Skeleton:
    """A snake of ``n`` joints lying along an S-curve on the ground (z = ``radius``),
    head first, with glTF-style non-identity rest rotations (each joint's frame turned
    along the body and rolled a little)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, length, n)
    p = np.stack((0.15 * length * np.sin(2 * np.pi * s / length), -s, np.full(n, radius)), -1)
    yaw = np.arctan2(np.gradient(p[:, 1]), np.gradient(p[:, 0]))
    roll = rng.uniform(-0.3, 0.3, n)
    R = quat_to_matrix(
        quat_mul(
            axis_angle_to_quat(np.stack((np.zeros(n), np.zeros(n), yaw), -1)),
            axis_angle_to_quat(np.stack((roll, np.zeros(n), np.zeros(n)), -1)),
        )
    )
    parents = np.arange(-1, n - 1)
    offs, rest = _from_world(parents, p, R)
    names = ["head"] + [f"body{i:02d}" for i in range(1, n - 1)] + ["tail_tip"]
    return Skeleton(
        names=tuple(names),
        parents=parents,
        offsets=offs,
        rest_rotations=rest,
        source=SourceInfo(format="synthetic"),
    )


def dragon(n: int = 100, seed: int = 0) -> Skeleton:
    """A random ``n``-joint tree: a spine with legs, wings, a tail and extra branches,
    including zero-length bones, coincident sibling joints, random rest rotations,
    random Euler orders and end sites on some leaves. Root about 1.5 m up."""
    rng = np.random.default_rng(seed)
    parents = [-1]
    p_world = [np.array([0.0, 0.0, 1.5])]
    # Grow: each new joint picks a parent near the frontier, mostly extending chains.
    for j in range(1, n):
        if j < 4 or rng.random() < 0.7:
            k = j - 1
        else:
            k = int(rng.integers(0, j))
        r = rng.random()
        if r < 0.08:
            step = np.zeros(3)  # zero-length bone
        elif r < 0.14 and j >= 2:
            # a coincident sibling: same position as an existing child of k
            sibs = [i for i in range(1, j) if parents[i] == k]
            step = p_world[sibs[0]] - p_world[k] if sibs else rng.normal(0, 0.12, 3)
        else:
            step = rng.normal(0.0, 0.12, 3)
            if p_world[k][2] + step[2] < 0.05:
                step[2] = abs(step[2])
        parents.append(k)
        p_world.append(p_world[k] + step)
    P = np.array(p_world)
    R = quat_to_matrix(axis_angle_to_quat(rng.normal(0.0, 0.8, (n, 3))))
    par = np.array(parents)
    offs, rest = _from_world(par, P, R)
    children = [[i for i in range(n) if parents[i] == j] for j in range(n)]
    leaves = [j for j in range(n) if not children[j]]
    sites = tuple(
        EndSite(f"tip{j:03d}", j, rng.normal(0.0, 0.08, 3))
        for j in leaves[: max(1, len(leaves) // 2)]
    )
    orders = tuple(EULER_ORDERS[int(i)] for i in rng.integers(0, 6, n))
    return Skeleton(
        names=tuple(f"dragon_{j:03d}" for j in range(n)),
        parents=par,
        offsets=offs,
        rest_rotations=rest,
        end_sites=sites,
        rotation_orders=orders,
        source=SourceInfo(format="synthetic"),
    )


def random_motion(
    skeleton: Skeleton,
    frames: int = 60,
    *,
    fps: float = 30.0,
    amplitude: float = 0.8,
    seed: int = 0,
    translations: tuple[int, ...] = (),
    name: str = "random",
) -> Motion:
    """A smooth random clip: each joint turns about a random axis by a sinusoid of up
    to ``amplitude`` rad around its rest rotation; the root walks forward; joints in
    ``translations`` also stretch along a random direction (BVH position channels)."""
    rng = np.random.default_rng(seed)
    J = skeleton.num_joints
    t = np.arange(frames) / fps
    axis = rng.normal(size=(J, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    amp = rng.uniform(0.2, 1.0, J) * amplitude
    freq = rng.uniform(0.3, 1.5, J)
    phase = rng.uniform(0, 2 * np.pi, J)
    ang = amp[None] * np.sin(2 * np.pi * freq[None] * t[:, None] + phase[None])
    dq = axis_angle_to_quat(ang[..., None] * axis[None])
    rot = quat_mul(skeleton.rest_local_rotations[None], dq)
    root = skeleton.offsets[0][None] + np.stack(
        (0.3 * t, 0.05 * np.sin(3 * t), 0.02 * np.sin(5 * t)), -1
    )
    trans = None
    if translations:
        trans = np.broadcast_to(skeleton.offsets, (frames, J, 3)).copy()
        for j in translations:
            d = rng.normal(size=3)
            trans[:, j] += 0.05 * skeleton.scale * np.sin(2 * np.pi * t)[:, None] * d
    return Motion(skeleton, fps, root, rot, trans, name)
