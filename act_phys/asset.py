"""SkinnedAsset: a skeleton with its rest mesh, skinning weights and animation clips.

This is the "ground-truth 4D asset" of the ACT protocol. The mesh is in the world
frame of act-phys (Z-up, metres) at the bind pose; linear-blend skinning with the
skeleton's FK reproduces it at the bind pose and animates it along any motion.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import trimesh
from numpy.typing import NDArray

from act_phys.errors import InputError, MotionError
from act_phys.motion import Motion
from act_phys.skeleton import Skeleton

__all__ = ["SkinnedAsset", "skin_points"]


def skin_points(
    motion: Motion,
    points: NDArray[np.float64],
    joints: NDArray[np.int64],
    weights: NDArray[np.float64],
    inverse_bind: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Linear-blend skinning of bind-pose points along a motion.

    Parameters
    ----------
    motion : Motion on the skeleton the skin was bound to.
    points : (P, 3) bind-pose positions, world, m.
    joints : (P, K) int joint indices (any value where the weight is 0, -1 allowed).
    weights : (P, K) float, rows summing to 1.
    inverse_bind : (J, 4, 4) world-to-joint transforms at the bind pose.

    Returns
    -------
    (T, P, 3) skinned positions, world, m.
    """
    R, p = motion.fk()
    T = motion.num_frames
    J = motion.skeleton.num_joints
    M = np.zeros((T, J, 4, 4))
    M[:, :, :3, :3] = R
    M[:, :, :3, 3] = p
    M[:, :, 3, 3] = 1.0
    skin = M @ inverse_bind  # (T, J, 4, 4): bind-world → current-world per joint
    idx = np.where(joints < 0, 0, joints)
    w = np.where(joints < 0, 0.0, weights)
    out = np.zeros((T, points.shape[0], 3))
    # Loop over the few influence slots rather than materialising (T, P, K, 4, 4).
    for k in range(idx.shape[1]):
        A = skin[:, idx[:, k]]  # (T, P, 4, 4)
        moved = np.einsum("tpab,pb->tpa", A[..., :3, :3], points) + A[..., :3, 3]
        out += w[None, :, k, None] * moved
    return out


@dataclass(frozen=True, eq=False)
class SkinnedAsset:
    """A rigged character.

    Parameters
    ----------
    skeleton : Skeleton
        The skin's joints (the bind pose is the skeleton's rest pose).
    mesh : trimesh.Trimesh
        Rest (bind-pose) mesh, world frame, Z-up, metres.
    skin_joints : (V, K) int
        Joint indices into the skeleton per vertex (K influences, typically 4).
    skin_weights : (V, K) float
        Non-negative weights, rows summing to 1.
    inverse_bind : (J, 4, 4) float
        World-to-joint transform of each joint at the bind pose.
    clips : mapping of clip name → Motion
        The asset's animations, sampled at a fixed fps.
    source_path : str
    """

    skeleton: Skeleton
    mesh: trimesh.Trimesh
    skin_joints: NDArray[np.int64]
    skin_weights: NDArray[np.float64]
    inverse_bind: NDArray[np.float64]
    clips: Mapping[str, Motion] = field(default_factory=dict)
    source_path: str = ""

    def __post_init__(self) -> None:
        V = len(self.mesh.vertices)
        J = self.skeleton.num_joints
        sj = np.asarray(self.skin_joints, dtype=np.int64)
        sw = np.asarray(self.skin_weights, dtype=np.float64)
        if sj.ndim != 2 or sj.shape[0] != V or sw.shape != sj.shape:
            raise InputError(
                f"{self.source_path or 'asset'}: skin joints {sj.shape} and weights "
                f"{sw.shape} must both be (V={V}, K)"
            )
        if np.any(sj >= J) or np.any(sj < -1):
            raise InputError(f"{self.source_path or 'asset'}: skin joint index outside 0..{J - 1}")
        if np.any(sw < -1e-9) or not np.all(np.isfinite(sw)):
            raise InputError(f"{self.source_path or 'asset'}: skin weights must be finite, >= 0")
        ib = np.asarray(self.inverse_bind, dtype=np.float64)
        if ib.shape != (J, 4, 4):
            raise InputError(f"inverse_bind must have shape ({J}, 4, 4), got {ib.shape}")
        for name, clip in self.clips.items():
            if clip.skeleton is not self.skeleton:
                raise MotionError(f"clip {name!r} is not on the asset's skeleton object")
        for a in (sj, sw, ib):
            a.setflags(write=False)
        object.__setattr__(self, "skin_joints", sj)
        object.__setattr__(self, "skin_weights", sw)
        object.__setattr__(self, "inverse_bind", ib)
        object.__setattr__(self, "clips", dict(self.clips))

    @property
    def clip_names(self) -> tuple[str, ...]:
        return tuple(self.clips)

    def clip(self, name: str | None = None) -> Motion:
        """The named clip; the first clip when ``name`` is None."""
        if not self.clips:
            raise InputError(f"{self.source_path or 'asset'} has no animation clips")
        if name is None:
            return next(iter(self.clips.values()))
        try:
            return self.clips[name]
        except KeyError:
            raise InputError(
                f"{self.source_path or 'asset'} has no clip {name!r}; clips: {list(self.clips)}"
            ) from None

    def dominant_joint(self) -> NDArray[np.int64]:
        """(V,) the joint with the largest skin weight at each vertex."""
        k = np.argmax(self.skin_weights, axis=1)
        return self.skin_joints[np.arange(len(k)), k]

    def skin(
        self, motion: Motion, points: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """(T, V, 3) mesh vertices skinned along ``motion`` (all vertices by default).

        ``points`` may instead be an index array (P,) of vertices to skin.
        """
        if motion.skeleton.num_joints != self.skeleton.num_joints:
            raise MotionError("motion is not on this asset's skeleton")
        verts = np.asarray(self.mesh.vertices, dtype=np.float64)
        if points is None:
            return skin_points(
                motion, verts, self.skin_joints, self.skin_weights, self.inverse_bind
            )
        idx = np.asarray(points, dtype=np.int64)
        return skin_points(
            motion, verts[idx], self.skin_joints[idx], self.skin_weights[idx], self.inverse_bind
        )

    def __repr__(self) -> str:
        return (
            f"SkinnedAsset({self.source_path!r}, {self.skeleton.num_joints} joints, "
            f"{len(self.mesh.vertices)} vertices, clips={list(self.clips)})"
        )
