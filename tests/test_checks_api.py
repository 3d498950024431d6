"""act_phys.check and act-phys check: bad input, options, the CLI gate."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest
from _checks_models import biped, biped_spec, two_capsules

import act_phys
from act_phys.checks import CheckContext, CheckOptions
from act_phys.cli import main
from act_phys.errors import ActPhysError, InputError


def _walkish(m, T=20):
    q = np.tile(m.qpos0, (T, 1))
    q[:, 0] = 0.3 * np.arange(T) / 30.0
    return q


def test_non_finite_qpos_names_the_frame():
    m = biped()
    q = _walkish(m)
    q[7, 9] = np.nan
    with pytest.raises(InputError, match="frame 7"):
        act_phys.check(m, q, 30.0)


def test_mismatched_model():
    m = biped()
    with pytest.raises(InputError, match=f"nq={m.nq}"):
        act_phys.check(m, np.zeros((5, m.nq + 4)), 30.0)
    with pytest.raises(InputError, match="MjModel"):
        act_phys.check("model.xml", np.zeros((5, 3)), 30.0)


def test_bad_arguments():
    m = biped()
    q = _walkish(m)
    with pytest.raises(InputError, match="fps"):
        act_phys.check(m, q, 0.0)
    with pytest.raises(InputError, match="floor"):
        act_phys.check(m, q, 30.0, floor="lowest")
    with pytest.raises(InputError, match=r"unknown contact body 'LeftFoot'.*l_foot"):
        act_phys.check(m, q, 30.0, contact_bodies=["LeftFoot"])
    with pytest.raises(InputError, match="tracks have 7 frames but qpos has 20"):
        act_phys.check(m, q, 30.0, tracks=np.zeros((7, 4, 3)))
    with pytest.raises(InputError, match="contact_height"):
        CheckOptions(contact_height=-1.0)


def test_contact_bodies_override_and_scale():
    m = biped()
    rep = act_phys.check(m, _walkish(m), 30.0, contact_bodies=["l_foot"], scale=1.8)
    assert rep.model["contact_bodies"] == ["l_foot"]
    assert rep.model["contact_source"] == "given"
    assert rep.model["scale_source"] == "given"
    assert rep.families["contact"].thresholds["contact_height_m"] == pytest.approx(0.054)


def test_dynamics_gets_the_contact_mask():
    m = biped()
    rep = act_phys.check(m, _walkish(m), 30.0)
    dyn = rep.families.get("dynamics")
    if dyn is None:
        pytest.skip("dynamics family not installed")
    assert dyn.details["contact_frames"] == {"l_foot": 20, "r_foot": 20}
    assert rep["residual_force_ratio_mean"] is not None


def test_context_shares_one_pass_across_floors():
    m = two_capsules(-0.01)
    ctx = CheckContext(m, np.tile(m.qpos0, (3, 1)), 30.0)
    k = ctx._kinematics
    ctx2 = ctx.with_floor(0.2)
    assert ctx2._kinematics is k and ctx2.floor_height == 0.2
    assert len(ctx2.contacts) >= 3 and np.all(ctx2.contacts.dist < 0)


# ---------------------------------------------------------------------- CLI


@pytest.fixture()
def robot_files(tmp_path):
    """A model saved as plain MJCF and a qpos .npz on it (the robot path of the CLI)."""
    xml = tmp_path / "robot.xml"
    xml.write_text(biped_spec().to_xml())
    m = mujoco.MjModel.from_xml_path(str(xml))
    q = _walkish(m, 30)
    q[10:, 2] -= 0.03  # 3 cm into the floor from frame 10
    np.savez(tmp_path / "motion.npz", qpos=q, fps=np.array(30.0))
    return tmp_path, xml


def test_cli_qpos_npz_table_json_and_gate(robot_files, capsys):
    d, xml = robot_files
    out = d / "report.json"
    rc = main(["check", str(d / "motion.npz"), "--model", str(xml), "--json", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "penetration_max_mm" in text and "l_foot, r_foot" in text
    rep = json.loads(out.read_text())
    assert rep["summary"]["penetration_max_mm"] == pytest.approx(30.0, abs=1e-6)
    assert rep["source"]["model"] == str(xml)
    rc = main(
        [
            "check",
            str(d / "motion.npz"),
            "--model",
            str(xml),
            "--fail-on",
            "penetration_max_mm>20",
            "--fail-on",
            "foot_skating_ratio>2",
        ]
    )
    assert rc == 1
    err = capsys.readouterr().err
    assert "penetration_max_mm = 30" in err and "foot_skating_ratio" not in err


def test_cli_bad_input_exits_2_and_writes_nothing(robot_files, capsys):
    d, xml = robot_files
    out = d / "never.json"
    rc = main(["check", str(d / "motion.npz"), "--json", str(out)])  # no --model
    assert rc == 2 and not out.exists()
    assert "--model" in capsys.readouterr().err
    q = np.load(d / "motion.npz")["qpos"]
    q[3, 0] = np.inf
    np.savez(d / "bad.npz", qpos=q, fps=np.array(30.0))
    rc = main(["check", str(d / "bad.npz"), "--model", str(xml), "--json", str(out)])
    assert rc == 2 and not out.exists()
    assert "frame 3" in capsys.readouterr().err
    rc = main(["check", str(d / "motion.npz"), "--model", str(xml), "--fail-on", "x=>1"])
    assert rc == 2
    assert issubclass(InputError, ActPhysError)


@pytest.mark.parametrize("T", [1, 2])
@pytest.mark.parametrize("preset", ["default", "gmd", "physdiff"])
def test_very_short_clips(T, preset):
    m = biped()
    rep = act_phys.check(m, np.tile(m.qpos0, (T, 1)), 30.0, preset=preset, floor="auto")
    assert rep.frames == T
    assert rep["penetration_max_mm"] == pytest.approx(0.0, abs=1e-9)
    assert rep["foot_skating_ratio"] == 0.0
    json.loads(rep.to_json())
