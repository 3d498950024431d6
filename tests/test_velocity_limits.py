"""VelocityLimits covers every hinge and slide dof (regression: a numpy joint type is
not `in` a tuple of MuJoCo enums, which once left the constraint empty)."""

from pathlib import Path

import mujoco
import numpy as np

from retarget.constraints import VelocityLimits

G1 = Path(__file__).resolve().parents[1] / "examples" / "robots" / "unitree_g1" / "g1.xml"


def test_velocity_limits_cover_all_hinges():
    m = mujoco.MjModel.from_xml_path(str(G1))
    hinge = [
        int(m.jnt_dofadr[j])
        for j in range(m.njnt)
        if int(m.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_HINGE)
    ]
    assert len(hinge) == 29
    v = VelocityLimits(m, np.full(m.nv, 10.0), 30.0)
    assert v.dofs.tolist() == sorted(hinge)
    # An infinite limit leaves that dof out.
    vmax = np.full(m.nv, 10.0)
    vmax[hinge[0]] = np.inf
    assert hinge[0] not in VelocityLimits(m, vmax, 30.0).dofs.tolist()
