"""Synthetic 3D point tracks from a skinned asset: the ACT benchmark protocol.

:func:`synthesize_tracks` turns a rigged character and one of its clips into what a
point tracker would report, with the ground truth kept beside it:

1. **Sampling.** ``n`` points on the bind-pose surface, area-weighted and seeded: a face
   with probability proportional to its area, then uniform barycentric coordinates.
2. **Animation.** A track is the point with the same barycentric coordinates on the
   *animated* triangle, ``x(t) = sum_i b_i LBS_i(v_i, t)``: it lies exactly on the
   skinned surface. (This is not LBS of the blended bind point with blended weights:
   the two differ by second-order terms wherever the three vertices' weights differ.)
3. **Prior.** The point's skinning weights are the barycentric blend of its three
   vertices' weights, ``w_j = sum_i b_i w_ij``; the top ``Ks`` (default 4) joints,
   renormalised, form the :class:`~act_phys.tracks.SkinPrior`. Its anchors are
   ``a_j = sum_i b_i w_ij u_ij / w_j`` with ``u_ij`` vertex ``i`` in joint ``j``'s bind
   frame, so ``SkinPrior.predict`` reproduces the tracks exactly whenever the blend has
   at most ``Ks`` joints (``prior_truncated`` marks the tracks where it had more).
4. **Noise.** Isotropic Gaussian noise, ``noise_mm`` standard deviation *per
   coordinate*, seeded.
5. **Visibility** from a virtual :class:`Camera`: a point is visible in a frame if it is
   inside the camera's field of view, its animated triangle faces the camera, and the
   segment from the camera to it crosses no other triangle of the animated mesh
   (:func:`point_visibility`; an exact ray–triangle test accelerated by culling
   triangles whose image-plane bounding box misses the point). ``occlusion_stride``
   reuses each frame's visibility for the next ``stride - 1`` frames.
6. **Dropout** (:class:`DropoutSpec`): contiguous frame ranges per track set to
   visibility 0, as when a tracker loses a point.
7. **Distractors**: ``distractors`` points that move independently (a Gaussian random
   walk reflected inside the animated mesh's bounding box, per-frame step 1 % of its
   diagonal). A method must not know them: they are ``valid`` in the tracks, their prior
   routes them to the root with weight 1 (anchor: their first position in the root's
   frame), and they are shuffled among the surface tracks. ``is_distractor`` marks them
   in the ground truth. They are occluded by the mesh like any point but have no
   surface to face the camera with.

Positions of invisible points are kept (a tracker's occluded estimate) unless
``mask_invisible`` sets them to NaN. Randomness comes from independent streams of one
seed (sampling, noise, dropout, distractors, shuffling), so changing the noise level
keeps the same surface points.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from act_phys.asset import SkinnedAsset
from act_phys.errors import InputError
from act_phys.motion import Motion
from act_phys.tracks import SkinPrior, Tracks

__all__ = [
    "VIEWS",
    "Camera",
    "DropoutSpec",
    "SyntheticTracks",
    "load_synthetic",
    "point_visibility",
    "sample_surface",
    "save_synthetic",
    "synthesize_tracks",
]

#: Camera directions (from the target to the camera) for :meth:`Camera.fit`. glTF
#: characters face +Z in Y-up, which act-phys's Y-up → Z-up import turns into -Y, so
#: "front" looks at the character's face from -Y; "left" sees its left side (+X).
VIEWS: dict[str, tuple[float, float, float]] = {
    "front": (0.0, -1.0, 0.0),
    "back": (0.0, 1.0, 0.0),
    "left": (1.0, 0.0, 0.0),
    "side": (1.0, 0.0, 0.0),
    "right": (-1.0, 0.0, 0.0),
}


def _vec3(x: ArrayLike, what: str) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise InputError(f"{what} must be 3 finite numbers, got {x!r}")
    a.setflags(write=False)
    return a


# ---------------------------------------------------------------------------- camera


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera looking from ``position`` at ``target`` (world, m).

    Parameters
    ----------
    position, target : (3,) float, world, m.
    fov : float
        Vertical field of view, rad.
    up : (3,) float
        World direction that appears up in the image.
    aspect : float
        Image width / height; the horizontal field of view follows from it.
    """

    position: NDArray[np.float64]
    target: NDArray[np.float64]
    fov: float = float(np.deg2rad(50.0))
    up: NDArray[np.float64] = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    aspect: float = 1.0

    def __post_init__(self) -> None:
        pos = _vec3(self.position, "camera position")
        tgt = _vec3(self.target, "camera target")
        up = _vec3(self.up, "camera up")
        if np.linalg.norm(tgt - pos) < 1e-12:
            raise InputError("camera position and target coincide")
        f = (tgt - pos) / np.linalg.norm(tgt - pos)
        if np.linalg.norm(np.cross(f, up)) < 1e-9 * np.linalg.norm(up):
            raise InputError("camera up is parallel to the viewing direction")
        if not 0 < float(self.fov) < np.pi:
            raise InputError(f"camera fov must be in (0, pi) rad, got {self.fov}")
        if not float(self.aspect) > 0:
            raise InputError(f"camera aspect must be positive, got {self.aspect}")
        object.__setattr__(self, "position", pos)
        object.__setattr__(self, "target", tgt)
        object.__setattr__(self, "up", up)
        object.__setattr__(self, "fov", float(self.fov))
        object.__setattr__(self, "aspect", float(self.aspect))

    def basis(self) -> NDArray[np.float64]:
        """(3, 3) rows: the camera's right, up and forward axes in world coordinates."""
        f = self.target - self.position
        f = f / np.linalg.norm(f)
        r = np.cross(f, self.up)
        r /= np.linalg.norm(r)
        return np.stack((r, np.cross(r, f), f))

    def to_camera(self, points: ArrayLike) -> NDArray[np.float64]:
        """(..., 3) coordinates in the camera frame: x right, y up, z forward (depth)."""
        return (np.asarray(points, dtype=np.float64) - self.position) @ self.basis().T

    def in_view(self, points: ArrayLike) -> NDArray[np.bool_]:
        """(...) True for points in front of the camera and inside its field of view."""
        c = self.to_camera(points)
        z = c[..., 2]
        th = np.tan(0.5 * self.fov)
        with np.errstate(divide="ignore", invalid="ignore"):
            ok = (np.abs(c[..., 0]) <= th * self.aspect * z) & (np.abs(c[..., 1]) <= th * z)
        return ok & (z > 0)

    @classmethod
    def fit(
        cls,
        lo: ArrayLike,
        hi: ArrayLike,
        view: str | ArrayLike = "front",
        *,
        fov: float = float(np.deg2rad(50.0)),
        margin: float = 1.1,
        elevation: float = 0.0,
    ) -> Camera:
        """A camera looking at the centre of the box ``[lo, hi]`` from ``view``, far
        enough that the box's bounding sphere (times ``margin``) fills the field of view.

        ``view`` is a name of :data:`VIEWS` or a direction (3,) from the box centre
        towards the camera; ``elevation`` (rad) raises the camera above that direction.
        """
        lo_, hi_ = _vec3(lo, "box min"), _vec3(hi, "box max")
        if isinstance(view, str):
            if view not in VIEWS:
                raise InputError(f"unknown camera view {view!r}; views: {sorted(VIEWS)}")
            d = np.array(VIEWS[view])
        else:
            d = np.array(_vec3(view, "camera direction"))
            if np.linalg.norm(d) < 1e-12:
                raise InputError("camera direction is zero")
        d = d / np.linalg.norm(d)
        if elevation:
            h = d - d[2] * np.array([0.0, 0.0, 1.0])
            if np.linalg.norm(h) > 1e-9:
                h /= np.linalg.norm(h)
                d = np.cos(elevation) * h + np.sin(elevation) * np.array([0.0, 0.0, 1.0])
        centre = 0.5 * (lo_ + hi_)
        radius = max(0.5 * float(np.linalg.norm(hi_ - lo_)), 1e-6) * margin
        dist = radius / np.sin(0.5 * fov)
        up = np.array([0.0, 0.0, 1.0])
        if np.linalg.norm(np.cross(d, up)) < 1e-6:
            up = np.array([0.0, 1.0, 0.0])
        return cls(centre + dist * d, centre, fov, up)

    def to_array(self) -> NDArray[np.float64]:
        """(11,) position, target, up, fov, aspect (for storage)."""
        return np.concatenate((self.position, self.target, self.up, [self.fov, self.aspect]))

    @classmethod
    def from_array(cls, a: ArrayLike) -> Camera:
        v = np.asarray(a, dtype=np.float64).reshape(-1)
        if v.shape != (11,):
            raise InputError(f"a stored camera has 11 numbers, got {v.shape}")
        return cls(v[0:3], v[3:6], float(v[9]), v[6:9], float(v[10]))


# ---------------------------------------------------------------------------- visibility


def _segment_hits(
    origin: NDArray[np.float64],
    targets: NDArray[np.float64],
    tri: NDArray[np.float64],
    tol: float,
) -> NDArray[np.bool_]:
    """Möller–Trumbore: does the segment origin→target[i] cross triangle tri[i] before
    ``1 - tol`` of its length? ``targets`` (n, 3), ``tri`` (n, 3, 3)."""
    d = targets - origin
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    pvec = np.cross(d, e2)
    det = np.einsum("ni,ni->n", e1, pvec)
    scale = np.linalg.norm(d, axis=1) * np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    ok = np.abs(det) > 1e-12 * scale  # a ray in the triangle's plane grazes it: no hit
    inv = np.divide(1.0, det, out=np.zeros_like(det), where=ok)
    tvec = origin - tri[:, 0]
    u = np.einsum("ni,ni->n", tvec, pvec) * inv
    qvec = np.cross(tvec, e1)
    v = np.einsum("ni,ni->n", d, qvec) * inv
    t = np.einsum("ni,ni->n", e2, qvec) * inv
    return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0) & (t < 1 - tol)


def point_visibility(
    vertices: ArrayLike,
    faces: ArrayLike,
    points: ArrayLike,
    camera: Camera,
    *,
    point_faces: ArrayLike | None = None,
    backface_culling: bool = True,
    tol: float = 1e-6,
    max_pairs: int = 2_000_000,
) -> NDArray[np.bool_]:
    """Which points the camera sees past the mesh.

    Parameters
    ----------
    vertices : (V, 3) mesh vertices, world, m (the animated mesh of one frame).
    faces : (F, 3) int triangles.
    points : (P, 3) query points, world, m.
    camera : Camera.
    point_faces : (P,) int, optional
        The triangle each point lies on (-1: none, e.g. a distractor). That triangle is
        not an occluder of its own point and, with ``backface_culling``, must face the
        camera (counter-clockwise winding seen from outside, as glTF requires).
    tol : float
        A triangle occludes only if the camera→point segment crosses it before
        ``1 - tol`` of its length (a neighbour sharing the point's edge does not).
    max_pairs : int
        Bound on point×triangle candidate tests held in memory at once.

    Returns
    -------
    (P,) bool: in the field of view, facing the camera, and not occluded.
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    X = np.asarray(points, dtype=np.float64)
    P = X.shape[0]
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise InputError(f"vertices must be (V, 3) and faces (F, 3), got {V.shape}, {F.shape}")
    if X.ndim != 2 or X.shape[1] != 3:
        raise InputError(f"points must be (P, 3), got {X.shape}")
    pf = np.full(P, -1, np.int64) if point_faces is None else np.asarray(point_faces, np.int64)
    if pf.shape != (P,):
        raise InputError(f"point_faces must have shape ({P},), got {pf.shape}")
    c = camera.position
    vis = camera.in_view(X)
    on = pf >= 0
    if backface_culling and np.any(on):
        tri = V[F[pf[on]]]
        n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        vis[on] &= np.einsum("pi,pi->p", n, c - X[on]) > 0
    cand = np.flatnonzero(vis)
    if cand.size == 0 or F.shape[0] == 0:
        return vis
    # Image-plane culling: a triangle can occlude a point only if the point's projection
    # lies in the triangle's projected bounding box and part of it is nearer. Triangles
    # crossing the camera plane project unboundedly; they stay candidates for every point.
    B = camera.basis()
    Vc = (V - c) @ B.T
    tz = Vc[F][..., 2]  # (F, 3) depth of each corner
    zmin = tz.min(axis=1)
    span = float(np.max(np.abs(Vc))) if Vc.size else 1.0
    front = (tz > 1e-9 * span).all(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = Vc[:, :2] / Vc[:, 2:3]
    tri_uv = uv[F]  # (F, 3, 2)
    lo = np.where(front[:, None], tri_uv.min(axis=1), -np.inf)
    hi = np.where(front[:, None], tri_uv.max(axis=1), np.inf)
    Xc = (X[cand] - c) @ B.T
    Xuv = Xc[:, :2] / Xc[:, 2:3]
    occluded = np.zeros(cand.size, dtype=bool)
    chunk = max(1, max_pairs // F.shape[0])
    for s in range(0, cand.size, chunk):
        pu = Xuv[s : s + chunk]
        m = (
            (lo[None, :, 0] <= pu[:, None, 0])
            & (pu[:, None, 0] <= hi[None, :, 0])
            & (lo[None, :, 1] <= pu[:, None, 1])
            & (pu[:, None, 1] <= hi[None, :, 1])
            & (zmin[None, :] < Xc[s : s + chunk, 2, None])
        )
        own = pf[cand[s : s + chunk]]
        rows = np.flatnonzero(own >= 0)
        m[rows, own[rows]] = False
        pi, fi = np.nonzero(m)
        if pi.size == 0:
            continue
        hit = _segment_hits(c, X[cand[s + pi]], V[F[fi]], tol)
        occluded[s + pi[hit]] = True
    vis[cand[occluded]] = False
    return vis


# ---------------------------------------------------------------------------- sampling


def sample_surface(
    vertices: ArrayLike, faces: ArrayLike, n: int, rng: np.random.Generator
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """``n`` area-weighted surface samples: face indices (n,) and barycentrics (n, 3).

    A face is drawn with probability proportional to its area, then a point uniformly
    inside it (the square-root-free fold of a unit square).
    """
    V = np.asarray(vertices, dtype=np.float64)
    F = np.asarray(faces, dtype=np.int64)
    tri = V[F]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    total = float(area.sum())
    if not total > 0:
        raise InputError("the mesh has no surface area to sample")
    face = rng.choice(F.shape[0], size=n, p=area / total)
    uv = rng.random((n, 2))
    fold = uv.sum(axis=1) > 1
    uv[fold] = 1.0 - uv[fold]
    bary = np.column_stack((1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]))
    return face.astype(np.int64), bary


# ---------------------------------------------------------------------------- dropout


@dataclass(frozen=True)
class DropoutSpec:
    """Tracker dropout: per track, ``fraction`` of the frames lost in contiguous segments
    of ``min_frames``..``max_frames`` frames (placed at random; overlapping segments
    merge; the last segment is shortened so exactly ``round(fraction * T)`` frames are
    lost, which may leave it shorter than ``min_frames``)."""

    fraction: float
    min_frames: int = 5
    max_frames: int = 30

    def __post_init__(self) -> None:
        if not 0.0 <= float(self.fraction) <= 1.0:
            raise InputError(f"dropout fraction must be in [0, 1], got {self.fraction}")
        if not 1 <= int(self.min_frames) <= int(self.max_frames):
            raise InputError(
                f"dropout segment lengths must satisfy 1 <= min <= max, got "
                f"{self.min_frames}..{self.max_frames}"
            )

    def mask(self, frames: int, tracks: int, rng: np.random.Generator) -> NDArray[np.bool_]:
        """(frames, tracks) True where a track is dropped."""
        out = np.zeros((frames, tracks), dtype=bool)
        target = round(float(self.fraction) * frames)
        for k in range(tracks):
            col = out[:, k]
            lost = 0
            while lost < target:
                length = int(rng.integers(self.min_frames, self.max_frames + 1))
                start = int(rng.integers(0, frames))
                seg = col[start : start + length]
                new = np.cumsum(~seg)
                # Stop the segment where the target is reached: ranges stay contiguous.
                stop = int(np.searchsorted(new, target - lost)) + 1
                seg[:stop] = True
                lost = int(col.sum())
        return out


# ---------------------------------------------------------------------------- result


@dataclass(frozen=True, eq=False)
class SyntheticTracks:
    """Synthetic tracks with their ground truth.

    Attributes
    ----------
    tracks : Tracks (T, K) as a method receives them (noise, visibility, distractors).
    skin_prior : SkinPrior (K, Ks) with anchors.
    face_index : (K,) int, the bind-mesh triangle of each track (-1 for distractors).
    barycentric : (K, 3) float, its barycentric coordinates (0 for distractors).
    gt_positions : (T, K, 3) float, noise-free positions, m, world.
    is_distractor : (K,) bool.
    dropout : (T, K) bool, where dropout (not occlusion) zeroed the visibility.
    prior_truncated : (K,) bool, tracks whose blended weights had more than Ks joints
        (there ``skin_prior.predict`` is approximate).
    camera : Camera used for visibility, or None without occlusion.
    """

    tracks: Tracks
    skin_prior: SkinPrior
    face_index: NDArray[np.int64]
    barycentric: NDArray[np.float64]
    gt_positions: NDArray[np.float64]
    is_distractor: NDArray[np.bool_]
    dropout: NDArray[np.bool_]
    prior_truncated: NDArray[np.bool_]
    camera: Camera | None = None

    def __post_init__(self) -> None:
        T, K = self.tracks.num_frames, self.tracks.num_tracks
        shapes = {
            "face_index": (K,),
            "barycentric": (K, 3),
            "gt_positions": (T, K, 3),
            "is_distractor": (K,),
            "dropout": (T, K),
            "prior_truncated": (K,),
        }
        for name, shape in shapes.items():
            a = np.array(getattr(self, name))
            if a.shape != shape:
                raise InputError(f"{name} must have shape {shape}, got {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if self.skin_prior.num_tracks != K:
            raise InputError(f"the prior has {self.skin_prior.num_tracks} tracks, expected {K}")


# ---------------------------------------------------------------------------- protocol


def _blended_weights(asset: SkinnedAsset, vids: NDArray[np.int64], bary: NDArray[np.float64]):
    """Dense (K, J) barycentric blend of the three vertices' weights, and per-vertex
    dense weights (K, 3, J)."""
    K = vids.shape[0]
    J = asset.skeleton.num_joints
    sj = asset.skin_joints[vids]  # (K, 3, S)
    sw = np.where(sj >= 0, asset.skin_weights[vids], 0.0)
    per_vertex = np.zeros((K, 3, J))
    kk = np.broadcast_to(np.arange(K)[:, None, None], sj.shape)
    ii = np.broadcast_to(np.arange(3)[None, :, None], sj.shape)
    m = sj >= 0
    np.add.at(per_vertex, (kk[m], ii[m], sj[m]), sw[m])
    return np.einsum("ki,kij->kj", bary, per_vertex), per_vertex


def _reflect(x: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64]):
    w = np.maximum(hi - lo, 1e-12)
    r = np.mod(x - lo, 2 * w)
    return lo + np.where(r > w, 2 * w - r, r)


def synthesize_tracks(
    asset: SkinnedAsset,
    motion: Motion | str | None = None,
    *,
    n: int = 512,
    seed: int = 0,
    noise_mm: float = 0.0,
    camera: Camera | str | None = None,
    occlusion: bool = True,
    occlusion_stride: int = 1,
    backface_culling: bool = True,
    dropout: DropoutSpec | float | None = None,
    distractors: int = 0,
    max_influences: int = 4,
    mask_invisible: bool = False,
    progress: bool = False,
) -> SyntheticTracks:
    """Synthetic point tracks of ``asset`` animated by ``motion`` (the ACT protocol).

    Parameters
    ----------
    asset : SkinnedAsset.
    motion : Motion on the asset's skeleton, a clip name, or None for the first clip.
    n : number of surface tracks K (distractors come on top).
    seed : seed of every random choice.
    noise_mm : Gaussian noise standard deviation per coordinate, mm.
    camera : Camera, a view name of :data:`VIEWS`, or None for ``"front"`` fitted to
        the animated mesh's bounding box over the clip (looking at its centre).
    occlusion : compute visibility from the camera; False makes every point visible
        (dropout still applies) and ignores the camera.
    occlusion_stride : ray-cast every ``stride`` frames and hold the result in between.
    backface_culling : a point on a triangle facing away from the camera is invisible.
    dropout : DropoutSpec, or a fraction for ``DropoutSpec(fraction)``.
    distractors : number of independently moving outlier tracks.
    max_influences : Ks, joints per track in the prior.
    mask_invisible : set positions to NaN where the visibility is 0.
    progress : show a tqdm bar over the ray-cast frames.

    Returns
    -------
    SyntheticTracks.
    """
    if not isinstance(asset, SkinnedAsset):
        raise InputError(f"synthesize_tracks needs a SkinnedAsset, got {type(asset).__name__}")
    if motion is None or isinstance(motion, str):
        motion = asset.clip(motion)
    if motion.skeleton.num_joints != asset.skeleton.num_joints:
        raise InputError(
            f"the motion has {motion.skeleton.num_joints} joints, the asset "
            f"{asset.skeleton.num_joints}"
        )
    if int(n) < 1:
        raise InputError(f"n must be >= 1, got {n}")
    if not np.isfinite(noise_mm) or noise_mm < 0:
        raise InputError(f"noise_mm must be >= 0, got {noise_mm}")
    if int(distractors) < 0:
        raise InputError(f"distractors must be >= 0, got {distractors}")
    if int(occlusion_stride) < 1:
        raise InputError(f"occlusion_stride must be >= 1, got {occlusion_stride}")
    if isinstance(dropout, bool) or not (
        dropout is None or isinstance(dropout, (int, float, DropoutSpec))
    ):
        raise InputError(f"dropout must be a DropoutSpec, a fraction or None, got {dropout!r}")
    if isinstance(dropout, (int, float)):
        dropout = DropoutSpec(float(dropout))
    n, distractors, stride = int(n), int(distractors), int(occlusion_stride)
    T = motion.num_frames
    if T == 0:
        raise InputError("the motion has no frames")
    J = asset.skeleton.num_joints
    rng_sample, rng_noise, rng_drop, rng_distract, rng_shuffle = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(5)
    )
    verts = np.asarray(asset.mesh.vertices, dtype=np.float64)
    faces = np.asarray(asset.mesh.faces, dtype=np.int64)

    # ----------------------------------------------------------- 1. sampling
    face, bary = sample_surface(verts, faces, n, rng_sample)
    vids = faces[face]  # (n, 3)

    # ----------------------------------------------------------- 2. animation on the surface
    uniq, inv = np.unique(vids, return_inverse=True)
    skinned = asset.skin(motion, uniq)  # type: ignore[arg-type]  # (T, U, 3)
    gt = np.einsum("ki,tkic->tkc", bary, skinned[:, inv.reshape(n, 3)])

    # ----------------------------------------------------------- 3. prior with exact anchors
    dense, per_vertex = _blended_weights(asset, vids, bary)
    prior = SkinPrior.top_k(dense, max_influences)
    kept = np.where(prior.joints >= 0, prior.joints, 0)  # (n, Ks)
    ib = asset.inverse_bind[kept]  # (n, Ks, 4, 4)
    # u_ij: vertex i in joint j's bind frame, for each slot's joint.
    u = np.einsum("ksab,kib->ksia", ib[..., :3, :3], verts[vids]) + ib[:, :, None, :3, 3]
    wv = np.take_along_axis(per_vertex, kept[:, None, :], axis=2)  # (n, 3, Ks)
    num = np.einsum("ki,kis,ksia->ksa", bary, wv, u)
    den = np.einsum("ki,kis->ks", bary, wv)
    anchors = np.where(
        (prior.joints >= 0)[..., None], num / np.where(den > 0, den, 1.0)[..., None], 0.0
    )
    truncated = (dense > 0).sum(axis=1) > max_influences

    # ----------------------------------------------------------- bounding box of the clip
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for t0 in range(0, T, 64):
        v = asset.skin(motion.slice(t0, t0 + 64))
        lo = np.minimum(lo, v.reshape(-1, 3).min(axis=0))
        hi = np.maximum(hi, v.reshape(-1, 3).max(axis=0))

    # ----------------------------------------------------------- 7. distractors (clean)
    K = n + distractors
    is_distractor = np.zeros(K, dtype=bool)
    is_distractor[n:] = True
    if distractors:
        step = 0.01 * float(np.linalg.norm(hi - lo))
        start = lo + rng_distract.random((distractors, 3)) * (hi - lo)
        walk = start + np.cumsum(
            np.concatenate(
                (
                    np.zeros((1, distractors, 3)),
                    rng_distract.normal(0, step, (T - 1, distractors, 3)),
                )
            ),
            axis=0,
        )
        walk = _reflect(walk, lo, hi)
        gt = np.concatenate((gt, walk), axis=1)
        R0, p0 = motion.slice(0, 1).fk()
        d_anchor = np.einsum("ba,kb->ka", R0[0, 0], walk[0] - p0[0, 0])
        d_joints = np.full((distractors, max_influences), -1, np.int64)
        d_joints[:, 0] = 0
        d_weights = np.zeros((distractors, max_influences))
        d_weights[:, 0] = 1.0
        d_anchors = np.zeros((distractors, max_influences, 3))
        d_anchors[:, 0] = d_anchor
        joints = np.concatenate((prior.joints, d_joints))
        weights = np.concatenate((prior.weights, d_weights))
        anchors = np.concatenate((anchors, d_anchors))
        face = np.concatenate((face, np.full(distractors, -1, np.int64)))
        bary = np.concatenate((bary, np.zeros((distractors, 3))))
        truncated = np.concatenate((truncated, np.zeros(distractors, dtype=bool)))
    else:
        joints, weights = prior.joints, prior.weights

    # ----------------------------------------------------------- 5. visibility
    cam: Camera | None = None
    visible = np.ones((T, K), dtype=bool)
    if occlusion:
        if camera is None or isinstance(camera, str):
            cam = Camera.fit(lo, hi, camera or "front")
        elif isinstance(camera, Camera):
            cam = camera
        else:
            raise InputError(f"camera must be a Camera or a view name, got {camera!r}")
        cast = np.arange(0, T, stride)
        sub = motion.slice(0, None, stride)
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(cast), desc="ray casting", unit="frame")
        for c0 in range(0, len(cast), 32):
            frames_v = asset.skin(sub.slice(c0, c0 + 32))
            for i, vt in enumerate(frames_v):
                t = int(cast[c0 + i])
                visible[t] = point_visibility(
                    vt,
                    faces,
                    gt[t],
                    cam,
                    point_faces=face,
                    backface_culling=backface_culling,
                )
                visible[t + 1 : t + stride] = visible[t]
                if bar is not None:
                    bar.update(1)
        if bar is not None:
            bar.close()

    # ----------------------------------------------------------- 4. noise, 6. dropout
    positions = gt.copy()
    if noise_mm > 0:
        positions += rng_noise.normal(0.0, noise_mm * 1e-3, positions.shape)
    drop = np.zeros((T, K), dtype=bool)
    if dropout is not None:
        drop = dropout.mask(T, K, rng_drop)
    vis = (visible & ~drop).astype(np.float64)
    if mask_invisible:
        positions[vis == 0] = np.nan

    # ----------------------------------------------------------- shuffle distractors in
    perm = rng_shuffle.permutation(K) if distractors else np.arange(K)
    tracks = Tracks(positions[:, perm], vis[:, perm], np.ones(K, dtype=bool), motion.fps)
    skin = SkinPrior(joints[perm], weights[perm], J, anchors[perm])
    return SyntheticTracks(
        tracks=tracks,
        skin_prior=skin,
        face_index=face[perm],
        barycentric=bary[perm],
        gt_positions=gt[:, perm],
        is_distractor=is_distractor[perm],
        dropout=drop[:, perm],
        prior_truncated=truncated[perm],
        camera=cam,
    )


# ---------------------------------------------------------------------------- storage


def save_synthetic(
    path: str | os.PathLike[str],
    synthetic: SyntheticTracks,
    *,
    meta: Mapping[str, Any] | None = None,
) -> Path:
    """Write tracks + prior as a ``"tracks+skin"`` NPZ with the ground truth as extras
    (``gt_positions``, ``is_distractor``, ``face_index``, ``barycentric``, ``dropout``,
    ``prior_truncated``, ``camera`` (11,) when used, and ``meta_<key>`` for ``meta``)."""
    from act_phys.io.npz import write_tracks_npz

    extras: dict[str, Any] = {
        "gt_positions": synthetic.gt_positions,
        "is_distractor": synthetic.is_distractor,
        "face_index": synthetic.face_index,
        "barycentric": synthetic.barycentric,
        "dropout": synthetic.dropout,
        "prior_truncated": synthetic.prior_truncated,
    }
    if synthetic.camera is not None:
        extras["camera"] = synthetic.camera.to_array()
    for k, v in (meta or {}).items():
        extras[f"meta_{k}"] = np.asarray(v)
    return write_tracks_npz(path, synthetic.tracks, synthetic.skin_prior, extras=extras)


def load_synthetic(path: str | os.PathLike[str]) -> SyntheticTracks:
    """Read a file written by :func:`save_synthetic`."""
    from act_phys.errors import FormatError
    from act_phys.io.npz import read_npz_extras, read_tracks_npz

    tracks, skin = read_tracks_npz(path)
    extras = read_npz_extras(path)
    need = (
        "gt_positions",
        "is_distractor",
        "face_index",
        "barycentric",
        "dropout",
        "prior_truncated",
    )
    missing = [k for k in need if k not in extras]
    if skin is None or missing:
        raise FormatError(
            f"not a synthetic-tracks file: missing {['skin prior'] if skin is None else []}"
            f"{['extra_' + k for k in missing]}",
            path=path,
        )
    cam = Camera.from_array(extras["camera"]) if "camera" in extras else None
    return SyntheticTracks(
        tracks,
        skin,
        extras["face_index"],
        extras["barycentric"],
        extras["gt_positions"],
        extras["is_distractor"],
        extras["dropout"],
        extras["prior_truncated"],
        cam,
    )
