"""``act-phys build``: writes a loadable model folder, or nothing at all."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco

from act_phys.cli import main
from mjcf.joint_map import JointMap

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"


def test_build_bvh(tmp_path, capsys) -> None:
    out = tmp_path / "cmu"
    code = main(
        [
            "build",
            str(DATA / "cmu_01_01.bvh"),
            "-o",
            str(out),
            "--joint-type",
            "hinge3",
            "--total-mass",
            "70",
            "--actuators",
        ]
    )
    assert code == 0
    text = capsys.readouterr().out
    for word in ("bodies", "geoms", "mass", "contact bodies", "excluded pairs"):
        assert word in text
    model = mujoco.MjModel.from_xml_path(str(out / "model.xml"))
    assert model.nbody == 32
    # The XML keeps 6 significant digits.
    assert abs(float(model.body_mass.sum()) - 70.0) < 1e-3
    assert model.nu == 3 * 30
    jm = JointMap.load(out / "joint_map.json")
    jm.check_model(model)
    assert jm.joint_type == "hinge3"
    info = json.loads((out / "build_info.json").read_text())
    assert abs(info["total_mass_kg"] - 70.0) < 1e-9


def test_build_glb_hull_with_clip(tmp_path) -> None:
    out = tmp_path / "snake"
    code = main(
        [
            "build",
            str(DATA / "snake-animations.glb"),
            "--clip",
            "Idle",
            "-o",
            str(out),
            "--geometry",
            "hull",
            "--limits",
            "none",
            "--json",
        ]
    )
    assert code == 0
    assert list((out / "assets").glob("*.stl"))
    model = mujoco.MjModel.from_xml_path(str(out / "model.xml"))
    assert model.nmesh > 0 and not model.jnt_limited.any()


def test_failures_write_nothing(tmp_path, capsys) -> None:
    out = tmp_path / "never"
    bvh = str(DATA / "cmu_01_01.bvh")
    assert main(["build", bvh, "-o", str(out), "--contact-bodies", "Nose"]) == 2
    assert "Nose" in capsys.readouterr().err
    assert main(["build", bvh, "-o", str(out), "--limits", str(tmp_path / "missing.toml")]) == 2
    assert main(["build", bvh, "-o", str(out), "--geometry", "hull"]) == 2
    assert main(["build", bvh, "-o", str(out), "--clip", "Walk"]) == 2
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []
