"""Cost of synthetic-track visibility: act-phys's culled ray test against trimesh's.

For each bundled asset and its walk (or first) clip: milliseconds per frame to decide
the visibility of K surface points with :func:`act_phys.synthetic_tracks.point_visibility`
and with trimesh's pure-Python ray–triangle intersector (rtree; embree is not installed),
their agreement, and the total time of :func:`synthesize_tracks` for the clip.

Run: ``python benchmarks/bench_synthetic_tracks.py [K]`` (default K = 512). Single
process; about a minute on a laptop core.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine

from act_phys import load_asset
from act_phys.synthetic_tracks import Camera, point_visibility, synthesize_tracks

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"


def trimesh_visibility(V, F, X, faces_of, cam: Camera) -> np.ndarray:
    mesh = trimesh.Trimesh(V, F, process=False)
    d = X - cam.position
    dist = np.linalg.norm(d, axis=1)
    loc, ray, tri = mesh.ray.intersects_location(
        np.broadcast_to(cam.position, X.shape), d / dist[:, None], multiple_hits=True
    )
    hd = np.linalg.norm(loc - cam.position, axis=1)
    blocked = np.zeros(len(X), bool)
    np.logical_or.at(blocked, ray, (tri != faces_of[ray]) & (hd < dist[ray] * (1 - 1e-6)))
    facing = np.einsum("ij,ij->i", mesh.face_normals[faces_of], cam.position - X) > 0
    return facing & ~blocked & cam.in_view(X)


def main() -> None:
    K = int(sys.argv[1]) if len(sys.argv) > 1 else 512
    print(f"machine: {machine()}")
    print(f"K = {K} points per frame")
    print(
        f"{'asset':>8} {'faces':>6} {'clip':>10} {'frames':>6} {'ours ms/f':>10} "
        f"{'trimesh ms/f':>13} {'agree':>7} {'synth total s':>14} {'mean vis':>9}"
    )
    for name in ("fox", "horse", "bird", "spider", "snake"):
        asset = load_asset(DATA / f"{name}-animations.glb")
        clip = next((c for c in asset.clip_names if "walk" in c.lower()), asset.clip_names[0])
        motion = asset.clip(clip)
        t0 = time.perf_counter()
        st = synthesize_tracks(asset, motion, n=K, seed=0)
        total = time.perf_counter() - t0
        F = np.asarray(asset.mesh.faces)
        frames = range(0, motion.num_frames, max(1, motion.num_frames // 5))
        ours = theirs = 0.0
        agree = []
        for t in frames:
            V = asset.skin(motion[t : t + 1])[0]
            X = st.gt_positions[t]
            a = time.perf_counter()
            v1 = point_visibility(V, F, X, st.camera, point_faces=st.face_index)
            b = time.perf_counter()
            v2 = trimesh_visibility(V, F, X, st.face_index, st.camera)
            c = time.perf_counter()
            ours += b - a
            theirs += c - b
            agree.append((v1 == v2).mean())
        n = len(frames)
        print(
            f"{name:>8} {len(F):>6} {clip[:10]:>10} {motion.num_frames:>6} "
            f"{1e3 * ours / n:>10.1f} {1e3 * theirs / n:>13.1f} {np.mean(agree):>7.4f} "
            f"{total:>14.2f} {st.tracks.mean_visibility():>9.3f}"
        )


if __name__ == "__main__":
    main()
