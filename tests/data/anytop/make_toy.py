"""Writes the hand-built AnyTop golden files ``Toy_walk_1.npy`` and ``cond.npy``.

Every number here is derived by hand (see ``tests/test_anytop.py::toy_motion``), not by
act-phys's encoder. AnyTop's frame is Y-up. The toy: a root "hips" at height h with one
child "toe" 0.2 m to its side; rotated 90° about up so it faces world +X (AnyTop) and
walks forward 0.02 units per frame for 5 frames, then stands for 4 (10 frames, 9
feature frames after AnyTop drops the last). Contact thresholds used: height 0.1,
squared displacement 1e-4 per frame.

Run from the repository root: ``python tests/data/anytop/make_toy.py``.
"""

from pathlib import Path

import numpy as np

H = 0.05
N = 9
dx = np.array([0.02] * 5 + [0.0] * 4)  # root displacement from feature frame t to t+1

data = np.zeros((N, 2, 13))
# [0:3] positions in the facing frame: root (0, h, 0); toe 0.2 to the character's left.
data[:, 0, 0:3] = (0.0, H, 0.0)
data[:, 1, 0:3] = (0.2, H, 0.0)
# [3:9] root: facing rotation Ry(-90°) (world +X -> +Z), columns 0 and 1;
# toe: the root's rotation relative to the T-pose, Ry(+90°).
data[:, 0, 3:9] = (0.0, 0.0, 1.0, 0.0, 1.0, 0.0)
data[:, 1, 3:9] = (0.0, 0.0, -1.0, 0.0, 1.0, 0.0)
# [9:12] velocity in the facing frame: straight ahead (+Z).
data[:, :, 11] = dx[:, None]
# [12] toe contact once the clip stands still.
data[:, 1, 12] = (dx == 0).astype(float)

mean = data.mean(axis=0)
s_vel = np.std(dx)
s_contact = np.std(data[:, 1, 12])
std = np.zeros((2, 13))
std[:, 9:12] = s_vel / 3.0  # (0, 0, s) averaged within each velocity group
std[0, 12] = 1.0  # the root never touches: zero std becomes 1
std[1, 12] = s_contact

tpos = np.zeros((2, 13))
tpos[0, 0:3] = (0.0, H, 0.0)
tpos[1, 0:3] = (0.2, H, 0.0)
tpos[:, 3:9] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
tpos[1, 12] = 1.0

cond = {
    "Toy": {
        "tpos_first_frame": tpos,
        "joint_relations": np.array([[0.0, 2.0], [1.0, 5.0]]),
        "joints_graph_dist": np.array([[0.0, 1.0], [1.0, 0.0]]),
        "object_type": "Toy",
        "parents": np.array([-1, 0]),
        "offsets": np.array([[0.0, H, 0.0], [0.2, 0.0, 0.0]]),
        "joints_names": ["hips", "toe"],
        "kinematic_chains": [[0, 1]],
        "mean": mean,
        "std": std,
    }
}

here = Path(__file__).parent
np.save(here / "Toy_walk_1.npy", data)
np.save(here / "cond.npy", cond, allow_pickle=True)
