"""The demo runs end to end on the bundled data and writes what it says."""

import json

import numpy as np
import pytest

from act_phys.cli import main


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "d"
    assert main(["demo", "-o", str(out), "--no-render"]) == 0
    return out, json.loads((out / "summary.json").read_text())


def test_demo_writes_every_output(demo):
    out, summary = demo
    assert (out / "fox_walk_tracks.npz").is_file()
    for key in ("fox_walk", "cmu_01_01_clip"):
        assert (out / f"{key}_model" / "model.xml").is_file()
        assert (out / f"{key}_model" / "joint_map.json").is_file()
        report = json.loads((out / f"{key}_report.json").read_text())
        assert report["frames"] > 0
        assert (
            report["summary"]["penetration_max_mm"]
            == summary["clips"][key]["check"]["penetration_max_mm"]
        )


def test_demo_scores_are_measured(demo):
    _, summary = demo
    fox = summary["clips"]["fox_walk"]
    assert fox["inspect"]["joints"] == 49
    # Ground-truth clips: every geometric score is a finite number, and the clean
    # capture does not violate the joint limits inferred from the asset's own clips.
    for key in ("fox_walk", "cmu_01_01_clip"):
        c = summary["clips"][key]["check"]
        for name in ("foot_skating_mm", "penetration_max_mm", "jerk"):
            assert np.isfinite(c[name]), (key, name)
    assert fox["check"]["joint_limit_max_deg"] == pytest.approx(0.0, abs=1e-9)


def test_demo_retargets_onto_both_robots(demo):
    out, summary = demo
    for key in ("cmu_01_01_to_g1", "fox_to_go1"):
        assert (out / f"{key}.npz").is_file() and (out / f"{key}.csv").is_file()
        assert (out / f"{key}_rollout.npz").is_file()
        r = summary["robots"][key]["retarget"]
        # The robot's own joint limits are hard bounds of the solve.
        assert r["joint_limit_max_deg"] == pytest.approx(0.0, abs=1e-6)
        assert r["penetration_max_mm"] < 5.0
        assert isinstance(summary["robots"][key]["simulate"]["fell"], bool)


def test_demo_refine_repairs_the_injected_artifacts(demo):
    out, summary = demo
    r = summary["refine"]
    assert (out / "cmu_01_01_refine_in.bvh").is_file()
    assert (out / "cmu_01_01_refine_out.bvh").is_file()
    assert (out / "cmu_01_01_refine_plot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # 4 cm of injected penetration: down by at least 95 %; injected jitter smoothed.
    assert r["after"]["penetration_max_mm"] <= 0.05 * r["before"]["penetration_max_mm"]
    assert r["after"]["jitter_mm"] < 0.5 * r["before"]["jitter_mm"]
    assert r["after"]["joint_limit_max_deg"] == pytest.approx(0.0, abs=1e-6)
