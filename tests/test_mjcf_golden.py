"""The MJCF emitted for one small skeleton equals a golden file.

Regenerate deliberately (after a change meant to alter the model) with
``ACT_PHYS_REGEN_GOLDEN=1 pytest tests/test_mjcf_golden.py`` and review the diff.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco

import mjcf
from mjcf import synthetic
from mjcf.options import BuildOptions

GOLDEN = Path(__file__).parent / "data" / "mjcf" / "chain3_hinge3.xml"


def _xml() -> str:
    sk = synthetic.chain(3)
    m = synthetic.random_motion(sk, 20, amplitude=0.6, seed=7, translations=(2,))
    built = mjcf.build(sk, motions=[m], options=BuildOptions(joint_type="hinge3", actuators=True))
    return built.spec.to_xml()


def test_emitted_xml_matches_golden() -> None:
    xml = _xml()
    if os.environ.get("ACT_PHYS_REGEN_GOLDEN"):
        GOLDEN.write_text(xml, encoding="utf-8")
    assert xml == GOLDEN.read_text(encoding="utf-8")
    # And the golden file is a model MuJoCo loads as it is.
    model = mujoco.MjModel.from_xml_string(xml)
    assert model.nbody == 4 and model.nu == 9  # 2 hinge triples + 1 slide triple
