"""Build time of mjcf.build per asset, joint type and geometry.

Run by hand: ``python benchmarks/bench_build.py [--repeat 3]``. Prints a table of the
median wall time of ``mjcf.build`` (loading excluded; all clips as reference motions)
and of writing the model folder, and the machine it ran on.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

import act_phys
import mjcf
from mjcf import synthetic
from mjcf.options import BuildOptions

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"


def _sources() -> list[tuple[str, object, object, list]]:
    out = []
    for name in ("fox", "horse", "bird", "spider", "snake"):
        a = act_phys.load_asset(DATA / f"{name}-animations.glb")
        out.append((name, a.skeleton, a, list(a.clips.values())))
    m = act_phys.load(DATA / "cmu_01_01.bvh")
    out.append(("cmu_01_01 (BVH)", m.skeleton, None, [m]))
    sk = synthetic.dragon()
    out.append(("dragon (synthetic)", sk, None, [synthetic.random_motion(sk, 120)]))
    return out


def _time(fn, repeat: int) -> float:
    ts = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} logical CPUs, "
        f"{platform.system()} {platform.release()}; Python {platform.python_version()}, "
        f"MuJoCo {mujoco.__version__}, numpy {np.__version__}"
    )
    print(f"median of {args.repeat} runs; build = mjcf.build, write = write_model_folder\n")
    head = f"{'asset':<20} {'joints':>6} {'frames':>6} {'joint type':<10} {'geometry':<8} "
    head += f"{'geoms':>5} {'excl':>5} {'build s':>8} {'write s':>8}"
    print(head)
    print("-" * len(head))
    for name, sk, asset, refs in _sources():
        frames = sum(m.num_frames for m in refs)
        for jt in ("ball", "hinge3"):
            for geo in ("capsule", "hull") if asset is not None else ("capsule",):
                opts = BuildOptions(joint_type=jt, geometry=geo)
                built = mjcf.build(sk, asset, refs, opts)
                tb = _time(lambda: mjcf.build(sk, asset, refs, opts), args.repeat)  # noqa: B023
                with tempfile.TemporaryDirectory() as tmp:
                    tw = _time(lambda: built.save(Path(tmp) / "m"), args.repeat)  # noqa: B023
                excl = built.info["excluded_pairs"]["rest_overlap"]
                print(
                    f"{name:<20} {sk.num_joints:>6} {frames:>6} {jt:<10} {geo:<8} "
                    f"{built.info['num_geoms']:>5} {excl:>5} {tb:>8.3f} {tw:>8.3f}"
                )


if __name__ == "__main__":
    main()
