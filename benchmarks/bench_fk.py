"""Forward-kinematics throughput of act_phys.Motion, in joint-frames per second.

Run: ``python benchmarks/bench_fk.py``. Single process; numpy's BLAS threads are not
used by these small matmuls, so this is effectively one core.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine

from act_phys import Motion, Skeleton
from act_phys.rotations import axis_angle_to_quat


def random_skeleton(J: int, rng: np.random.Generator, chain: bool = False) -> Skeleton:
    if chain:  # a snake: every joint one level deeper, the worst case for level batching
        parents = np.arange(-1, J - 1)
    else:
        parents = np.array([-1] + [int(rng.integers(max(0, j - 4), j)) for j in range(1, J)])
    return Skeleton(tuple(f"j{i}" for i in range(J)), parents, rng.normal(size=(J, 3)) * 0.1)


def bench(J: int, T: int, chain: bool = False, repeats: int = 5) -> float:
    rng = np.random.default_rng(0)
    sk = random_skeleton(J, rng, chain)
    m = Motion(sk, 30.0, rng.normal(size=(T, 3)), axis_angle_to_quat(rng.normal(size=(T, J, 3))))
    m.positions()
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        m.positions()
        best = min(best, time.perf_counter() - t0)
    return J * T / best


def main() -> None:
    print(f"machine: {machine()}")
    print(f"{'tree':>6} {'joints':>7} {'frames':>7} {'depth':>6} {'joint-frames/s':>16}")
    for chain, J, T in [
        (True, 28, 1000),
        (False, 50, 200),
        (False, 50, 1000),
        (False, 50, 5000),
        (False, 100, 1000),
    ]:
        rng = np.random.default_rng(0)
        depth = int(random_skeleton(J, rng, chain).depth.max())
        kind = "chain" if chain else "tree"
        print(f"{kind:>6} {J:>7} {T:>7} {depth:>6} {bench(J, T, chain):>16,.0f}")


if __name__ == "__main__":
    main()
