"""act-phys check on the bundled files: the build path, --model DIR, presets, gates."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from act_phys.cli import main

mjcf = pytest.importorskip("mjcf")

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"
FOX = DATA / "fox-animations.glb"


def test_glb_builds_a_model_and_writes_json(tmp_path, capsys):
    out = tmp_path / "fox.json"
    argv = ["check", str(FOX), "--clip", "Idle", "--floor", "auto", "--json", str(out)]
    rc = main(argv)
    assert rc == 0
    text = capsys.readouterr().out
    assert "40 frames at 30 fps" in text and "(auto)" in text
    rep = json.loads(out.read_text())
    assert rep["source"]["clip"] == "Idle"
    assert rep["source"]["model"] == "built with mjcf defaults"
    assert rep["floor"]["mode"] == "auto"
    assert rep["summary"]["penetration_max_mm"] < 1.0
    assert rep["model"]["contact_source"] == "contact sites"
    assert len(rep["families"]["contact"]["series"]["height"]) == 40
    assert main([*argv, "--no-series"]) == 0
    rep = json.loads(out.read_text())
    assert rep["families"]["contact"]["series"] == {}
    assert rep["summary"]["frames"] == 40


def test_gate_exit_code_names_the_metric(capsys):
    rc = main(["check", str(FOX), "--clip", "Idle", "--fail-on", "frames==40"])
    assert rc == 1
    assert "FAIL: frames = 40 == 40" in capsys.readouterr().err
    rc = main(["check", str(FOX), "--clip", "Idle", "--fail-on", "frames>40"])
    assert rc == 0


def test_model_folder_gives_the_same_scores(tmp_path):
    import act_phys

    asset = act_phys.load_asset(FOX)
    built = mjcf.build(asset.skeleton, asset, tuple(asset.clips.values()))
    try:
        built.save(tmp_path / "fox_model")
    except ImportError:
        pytest.skip("mjcf cannot write model folders in this build")
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(["check", str(FOX), "--clip", "Walk", "--json", str(a)]) == 0
    argv = ["check", str(FOX), "--clip", "Walk", "--model", str(tmp_path / "fox_model")]
    assert main([*argv, "--json", str(b)]) == 0
    sa, sb = json.loads(a.read_text())["summary"], json.loads(b.read_text())["summary"]
    # the XML stores sizes and positions to finite precision: agreement to 10 um
    for k in ("penetration_max_mm", "foot_skating_mm", "self_penetration_max_mm"):
        assert sb[k] == pytest.approx(sa[k], abs=0.01), k


def test_bvh_with_physdiff_preset(tmp_path):
    out = tmp_path / "cmu.json"
    rc = main(["check", str(DATA / "cmu_01_01.bvh"), "--preset", "physdiff", "--json", str(out)])
    assert rc == 0
    rep = json.loads(out.read_text())
    s = rep["summary"]
    assert rep["preset"] == "physdiff"
    assert s["physdiff_phys_err_mm"] == pytest.approx(
        s["physdiff_penetrate_mm"] + s["physdiff_float_mm"] + s["physdiff_skate_mm"]
    )
    assert rep["families"]["physdiff"]["details"]["fps"] == 20.0
