"""Motion: a skeleton animated by root translation and local joint rotations.

Forward kinematics (the convention every format converts to):

``R_world[j] = R_world[parent] @ R_local[j]`` and
``p_world[j] = p_world[parent] + R_world[parent] @ t_local[j]``,

with ``t_local[j]`` the skeleton's rest offset, or the per-frame local translation
when a motion carries them (BVH position channels on non-root joints), and
``p_world[root] = root_pos``, ``R_world[root] = R_local[root]``. World is Z-up, metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from act_phys.errors import MotionError
from act_phys.rotations import quat_slerp, quat_to_matrix
from act_phys.skeleton import Skeleton

__all__ = ["Motion"]


def _frozen(a: NDArray) -> NDArray:
    a = np.ascontiguousarray(a, dtype=np.float64)
    if a.flags.writeable and a.base is not None:
        a = a.copy()
    a.setflags(write=False)
    return a


def _first_bad_frame(a: NDArray) -> int:
    bad = ~np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1)
    return int(np.argmax(bad))


@dataclass(frozen=True, eq=False)
class Motion:
    """A clip on a skeleton.

    Parameters
    ----------
    skeleton : Skeleton
    fps : float
        Frames per second, > 0.
    root_pos : (T, 3) float
        World position of the root joint per frame, m.
    rotations : (T, J, 4) float
        Local rotation of each joint per frame, wxyz; normalised on construction (a
        zero-norm quaternion is an error).
    translations : (T, J, 3) float, optional
        Per-frame local translations replacing the rest offsets (the root's entry is
        ignored: ``root_pos`` is its translation).
    name : str
        Clip name.
    """

    skeleton: Skeleton
    fps: float
    root_pos: NDArray[np.float64]
    rotations: NDArray[np.float64]
    translations: NDArray[np.float64] | None = None
    name: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.skeleton, Skeleton):
            raise MotionError(f"skeleton must be a Skeleton, got {type(self.skeleton).__name__}")
        try:
            fps = float(self.fps)
        except (TypeError, ValueError):
            raise MotionError(f"fps must be a number, got {self.fps!r}") from None
        if not np.isfinite(fps) or fps <= 0:
            raise MotionError(f"fps must be positive and finite, got {self.fps}")
        J = self.skeleton.num_joints
        rot = np.asarray(self.rotations, dtype=np.float64)
        if rot.ndim != 3 or rot.shape[1:] != (J, 4):
            raise MotionError(f"rotations must have shape (T, {J}, 4), got {rot.shape}")
        T = rot.shape[0]
        root = np.asarray(self.root_pos, dtype=np.float64)
        if root.shape != (T, 3):
            raise MotionError(f"root_pos must have shape ({T}, 3), got {root.shape}")
        for label, arr in (("root_pos", root), ("rotations", rot)):
            if T and not np.all(np.isfinite(arr)):
                raise MotionError(f"{label} is not finite at frame {_first_bad_frame(arr)}")
        norms = np.linalg.norm(rot, axis=-1)
        if T and np.any(norms < 1e-8):
            t, j = np.argwhere(norms < 1e-8)[0]
            raise MotionError(
                f"rotation of joint {self.skeleton.names[j]!r} at frame {t} has zero norm"
            )
        rot = rot / norms[..., None]
        trans = self.translations
        if trans is not None:
            trans = np.asarray(trans, dtype=np.float64)
            if trans.shape != (T, J, 3):
                raise MotionError(f"translations must have shape ({T}, {J}, 3), got {trans.shape}")
            if T and not np.all(np.isfinite(trans)):
                raise MotionError(f"translations not finite at frame {_first_bad_frame(trans)}")
            trans = _frozen(trans)
        object.__setattr__(self, "fps", fps)
        object.__setattr__(self, "root_pos", _frozen(root))
        object.__setattr__(self, "rotations", _frozen(rot))
        object.__setattr__(self, "translations", trans)
        object.__setattr__(self, "name", str(self.name))

    # ------------------------------------------------------------------ constructors

    @classmethod
    def rest(cls, skeleton: Skeleton, frames: int = 1, fps: float = 30.0) -> Motion:
        """``frames`` frames of the rest pose, root at its rest offset."""
        q = np.broadcast_to(skeleton.rest_local_rotations, (frames, skeleton.num_joints, 4))
        p = np.broadcast_to(skeleton.offsets[0], (frames, 3))
        return cls(skeleton, fps, p.copy(), q.copy(), name="rest")

    # ------------------------------------------------------------------ size

    @property
    def num_frames(self) -> int:
        return int(self.rotations.shape[0])

    def __len__(self) -> int:
        return self.num_frames

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return max(self.num_frames - 1, 0) / self.fps

    @property
    def times(self) -> NDArray[np.float64]:
        """(T,) time of each frame, s."""
        return np.arange(self.num_frames) / self.fps

    # ------------------------------------------------------------------ kinematics

    def local_translations(self) -> NDArray[np.float64]:
        """(T, J, 3) local translation of every joint (root: ``root_pos``)."""
        if self.translations is not None:
            t = np.array(self.translations)
        else:
            t = np.broadcast_to(
                self.skeleton.offsets, (self.num_frames, self.skeleton.num_joints, 3)
            ).copy()
        t[:, 0] = self.root_pos
        return t

    def _fk_soa(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """FK in a joints × components × frames layout: R (J, 3, 3, T), p (J, 3, T).

        Small 3×3 products are written out element by element over (joints, frames)
        arrays: numpy's matmul loops over tiny matrices one at a time and is several
        times slower at this size.
        """
        sk = self.skeleton
        T, J = self.num_frames, sk.num_joints
        q = np.ascontiguousarray(self.rotations.transpose(1, 2, 0))  # (J, 4, T)
        w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
        L = np.empty((J, 3, 3, T))
        L[:, 0, 0] = 1 - 2 * (y * y + z * z)
        L[:, 0, 1] = 2 * (x * y - w * z)
        L[:, 0, 2] = 2 * (x * z + w * y)
        L[:, 1, 0] = 2 * (x * y + w * z)
        L[:, 1, 1] = 1 - 2 * (x * x + z * z)
        L[:, 1, 2] = 2 * (y * z - w * x)
        L[:, 2, 0] = 2 * (x * z - w * y)
        L[:, 2, 1] = 2 * (y * z + w * x)
        L[:, 2, 2] = 1 - 2 * (x * x + y * y)
        R = np.empty((J, 3, 3, T))
        p = np.empty((J, 3, T))
        R[0] = L[0]
        p[0] = self.root_pos.T
        if self.translations is None:
            t_all = np.broadcast_to(sk.offsets[:, :, None], (J, 3, T))
        else:
            t_all = self.translations.transpose(1, 2, 0)
        # Joints at the same depth are independent given their parents: one batched
        # step per tree level.
        for idx, par in sk.depth_levels:
            Rp = R[par]
            Lc = L[idx]
            tc = t_all[idx]
            Rc = np.empty_like(Lc)
            for i in range(3):
                a0, a1, a2 = Rp[:, i, 0], Rp[:, i, 1], Rp[:, i, 2]
                for k in range(3):
                    Rc[:, i, k] = a0 * Lc[:, 0, k] + a1 * Lc[:, 1, k] + a2 * Lc[:, 2, k]
            R[idx] = Rc
            p[idx] = p[par] + (
                Rp[:, :, 0] * tc[:, None, 0]
                + Rp[:, :, 1] * tc[:, None, 1]
                + Rp[:, :, 2] * tc[:, None, 2]
            )
        return R, p

    def fk(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World rotations (T, J, 3, 3) and world positions (T, J, 3), m, Z-up."""
        R, p = self._fk_soa()
        return np.ascontiguousarray(R.transpose(3, 0, 1, 2)), np.ascontiguousarray(
            p.transpose(2, 0, 1)
        )

    def positions(self) -> NDArray[np.float64]:
        """(T, J, 3) world joint positions, m, Z-up."""
        return np.ascontiguousarray(self._fk_soa()[1].transpose(2, 0, 1))

    def world_rotations(self) -> NDArray[np.float64]:
        """(T, J, 3, 3) world rotation of each joint's frame."""
        return self.fk()[0]

    def end_site_positions(
        self, fk: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    ) -> NDArray[np.float64]:
        """(T, E, 3) world end-site positions, m. Pass ``fk`` to reuse a computed FK."""
        R, p = self.fk() if fk is None else fk
        sites = self.skeleton.end_sites
        if not sites:
            return np.zeros((self.num_frames, 0, 3))
        par = np.array([s.parent for s in sites])
        off = np.stack([s.offset for s in sites])
        return p[:, par] + np.einsum("teab,eb->tea", R[:, par], off)

    def all_positions(self) -> NDArray[np.float64]:
        """(T, J + E, 3): joints, then end sites."""
        fk = self.fk()
        return np.concatenate((fk[1], self.end_site_positions(fk)), axis=1)

    # ------------------------------------------------------------------ editing

    def replace(self, **changes: object) -> Motion:
        """A copy with fields replaced (validated again)."""
        return replace(self, **changes)  # type: ignore[arg-type]

    def slice(self, start: int | None = None, stop: int | None = None, step: int = 1) -> Motion:
        """Frames ``start:stop:step``; a step divides the fps."""
        if step < 1:
            raise MotionError(f"slice step must be >= 1, got {step}")
        s = slice(start, stop, step)
        return Motion(
            self.skeleton,
            self.fps / step,
            self.root_pos[s],
            self.rotations[s],
            None if self.translations is None else self.translations[s],
            self.name,
        )

    def __getitem__(self, item: slice) -> Motion:
        if not isinstance(item, slice):
            raise TypeError("Motion supports slicing only, e.g. motion[10:20]")
        return self.slice(item.start, item.stop, item.step or 1)

    @staticmethod
    def concatenate(motions: Sequence[Motion]) -> Motion:
        """Clips on the same skeleton and fps, end to end."""
        if not motions:
            raise MotionError("nothing to concatenate")
        first = motions[0]
        for i, m in enumerate(motions[1:], 1):
            if m.skeleton is not first.skeleton and (
                m.skeleton.names != first.skeleton.names
                or not np.array_equal(m.skeleton.parents, first.skeleton.parents)
            ):
                raise MotionError(f"motion {i} is on a different skeleton")
            if abs(m.fps - first.fps) > 1e-9:
                raise MotionError(f"motion {i} has fps {m.fps}, expected {first.fps}")
        has_t = [m.translations is not None for m in motions]
        trans = None
        if any(has_t):
            trans = np.concatenate(
                [
                    m.translations
                    if m.translations is not None
                    else np.broadcast_to(
                        m.skeleton.offsets, (m.num_frames, *m.skeleton.offsets.shape)
                    )
                    for m in motions
                ]
            )
        return Motion(
            first.skeleton,
            first.fps,
            np.concatenate([m.root_pos for m in motions]),
            np.concatenate([m.rotations for m in motions]),
            trans,
            first.name,
        )

    def fold_translations(self, tol: float = 0.0) -> Motion:
        """The same motion with per-frame translations simplified, positions unchanged.

        Two steps: (1) when the root has exactly one child, that child's translation
        away from its offset is moved into ``root_pos`` — rigs that keep a static
        ``root`` joint and animate the hips under it (Mesh2Motion, many Blender exports)
        then move their root like any other clip, which is what a floating base needs;
        exact, since root and child rotate together. (2) joints whose translation stays
        within ``tol`` metres of their offset in every frame get the offset; if no
        joint is left moving, ``translations`` becomes ``None``. With ``tol = 0`` both
        steps are exact.
        """
        if self.translations is None:
            return self
        sk = self.skeleton
        tr = np.array(self.translations)
        root = np.array(self.root_pos)
        kids = sk.children[0]
        if len(kids) == 1:
            c = kids[0]
            delta = tr[:, c] - sk.offsets[c]
            R0 = quat_to_matrix(self.rotations[:, 0])
            root = root + np.einsum("tab,tb->ta", R0, delta)
            tr[:, c] = sk.offsets[c]
        dev = np.abs(tr - sk.offsets[None]).max(axis=(0, 2))
        dev[0] = 0.0
        still = dev <= tol
        tr[:, still] = sk.offsets[still]
        tr[:, 0] = sk.offsets[0]
        trans = None if np.all(still) else tr
        return Motion(sk, self.fps, root, self.rotations, trans, self.name)

    def sample(self, times: NDArray[np.float64] | Sequence[float]) -> Motion:
        """The motion at arbitrary times (s, clamped to the clip): linear for positions,
        slerp for rotations. The result's fps is kept."""
        t = np.asarray(times, dtype=np.float64)
        T = self.num_frames
        if T == 0:
            raise MotionError("cannot sample an empty motion")
        f = np.clip(t * self.fps, 0.0, T - 1)
        i0 = np.floor(f).astype(np.int64)
        i1 = np.minimum(i0 + 1, T - 1)
        a = f - i0
        root = self.root_pos[i0] * (1 - a)[:, None] + self.root_pos[i1] * a[:, None]
        rot = quat_slerp(self.rotations[i0], self.rotations[i1], a[:, None])
        trans = None
        if self.translations is not None:
            trans = (
                self.translations[i0] * (1 - a)[:, None, None]
                + self.translations[i1] * a[:, None, None]
            )
        return Motion(self.skeleton, self.fps, root, rot, trans, self.name)

    def resample(self, fps: float) -> Motion:
        """The same clip (same duration) at another frame rate."""
        if not np.isfinite(fps) or fps <= 0:
            raise MotionError(f"fps must be positive, got {fps}")
        n = int(np.floor(self.duration * fps + 1e-9)) + 1
        out = self.sample(np.arange(n) / fps)
        return replace(out, fps=float(fps))

    def retime(self, speed: float) -> Motion:
        """Play ``speed`` times faster (``speed > 1`` shortens), at the same fps."""
        if not np.isfinite(speed) or speed <= 0:
            raise MotionError(f"speed must be positive, got {speed}")
        n = int(np.floor(self.duration / speed * self.fps + 1e-9)) + 1
        return self.sample(np.arange(n) / self.fps * speed)

    def __repr__(self) -> str:
        return (
            f"Motion({self.name!r}, {self.num_frames} frames at {self.fps:g} fps, "
            f"{self.skeleton.num_joints} joints)"
        )
