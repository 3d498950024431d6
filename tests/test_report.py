"""Report: JSON schema and round trip, atomic writes, gates, table, plot."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _checks_models import biped

import act_phys
from act_phys.errors import FormatError, InputError
from act_phys.report import (
    REPORT_JSON_SCHEMA,
    SUMMARY_KEYS,
    Report,
    comparison_series,
    parse_gate,
    plot_comparison,
)


@pytest.fixture(scope="module")
def report() -> Report:
    m = biped()
    T = 30
    q = np.tile(m.qpos0, (T, 1))
    q[:, 0] = 0.3 * np.arange(T) / 30.0  # sliding feet: 10 mm per frame
    q[15:, 2] -= 0.02  # then 2 cm into the floor
    return act_phys.check(m, q, 30.0, source={"path": "synthetic"})


def test_summary_has_every_required_key(report):
    for k in SUMMARY_KEYS:
        assert k in report.summary
    assert report["frames"] == 30 and report["fps"] == 30.0 and report["scale_m"] == 0.9
    assert report["foot_skating_mm"] == pytest.approx(10.0, rel=1e-9)
    assert report["penetration_max_mm"] == pytest.approx(20.0, abs=1e-9)
    assert report["jerk"] is None or isinstance(report["jerk"], float)


def test_json_validates_against_schema_and_round_trips(report, tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    d = json.loads(report.to_json())
    jsonschema.validate(d, REPORT_JSON_SCHEMA)
    assert d["schema_version"] == "1.1"
    assert d["floor"] == {"height_m": 0.0, "mode": "default"}
    assert d["model"]["contact_bodies"] == ["l_foot", "r_foot"]
    h = np.asarray(d["families"]["contact"]["series"]["height"])
    assert h.shape == (30, 2)
    out = tmp_path / "r.json"
    report.to_json(out)
    back = Report.from_json(out)
    assert back.summary == report.summary
    for k, v in report.series.items():
        w = back.series[k]
        assert w.shape == np.shape(v), k
        np.testing.assert_allclose(np.asarray(w, float), np.asarray(v, float), equal_nan=True)
    assert back.series["contact.in_contact"].dtype == bool


def test_non_finite_values_become_null(report):
    d = report.to_dict()
    text = json.dumps(d, allow_nan=False)  # would raise on NaN
    assert "NaN" not in text


def test_atomic_write_leaves_no_partial_file(report, tmp_path, monkeypatch):
    out = tmp_path / "r.json"
    out.write_text("old")

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(json, "dumps", boom)
    with pytest.raises(RuntimeError):
        report.to_json(out)
    assert out.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_gates(report):
    assert parse_gate("penetration_max_mm>20").value == 20.0
    assert report.gate(["penetration_max_mm>25", "foot_skating_mm<=1"]) == []
    fails = report.gate(["penetration_max_mm>=20", "foot_skating_ratio>0.5"])
    assert fails[0].startswith("penetration_max_mm = 20 >= 20")
    # 28 of 30 frames: around the 2 cm drop at frame 15 the feet move down at 0.3 m/s,
    # faster than the skate speed, so those two frames are not planted
    assert fails[1].startswith("foot_skating_ratio = 0.933333 > 0.5")
    assert report.gate(["mpjpe_mm>1"]) == []  # not measured: never fails
    with pytest.raises(InputError, match=r"unknown metric 'skating'.*foot_skating_mm"):
        report.gate(["skating>1"])
    with pytest.raises(InputError, match="cannot parse gate"):
        parse_gate("penetration_max_mm ~ 3")


def test_table_reads(report):
    text = report.table()
    assert "30 frames at 30 fps" in text
    assert "contact bodies (contact sites): l_foot, r_foot" in text
    assert "penetration_max_mm" in text and "20" in text
    assert "worst" in text


def test_plot_writes_png(report, tmp_path):
    out = report.plot(tmp_path / "r.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_comparison_series_agree_with_the_summary(report):
    s = comparison_series(report)
    # 2 cm into the floor from frame 15: the lowest point is minus the penetration.
    assert -np.min(s["lowest_mm"]) == pytest.approx(report["penetration_max_mm"], abs=1e-9)
    assert np.all(s["lowest_mm"][15:] < -19.0) and np.all(s["lowest_mm"][:15] > -1.0)
    # Feet sliding 10 mm per frame: the worst in-contact slide's largest value is the
    # family's own maximum, and it is NaN only where no foot touches.
    assert np.nanmax(s["slide_mm"]) == pytest.approx(report["foot_skating_max_mm"], rel=1e-12)
    contact = np.asarray(report.families["contact"].series["in_contact"]).any(axis=1)
    assert np.array_equal(np.isnan(s["slide_mm"]), ~contact)
    assert np.max(s["self_penetration_mm"]) == pytest.approx(
        report["self_penetration_max_mm"], abs=1e-9
    )
    for v in s.values():
        assert v.shape == (report.frames,)


def test_comparison_series_survive_the_json_round_trip(report):
    a = comparison_series(report)
    b = comparison_series(Report.from_json(report.to_json()))
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=1e-12, equal_nan=True)


def test_plot_comparison_writes_png_atomically_and_refuses_mismatches(report, tmp_path):
    m = biped()
    q = np.tile(m.qpos0, (30, 1))
    fixed = act_phys.check(m, q, 30.0)
    out = plot_comparison({"input": report, "fixed": fixed}, tmp_path / "c.png", title="t")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.png"]  # no temporary left
    short = act_phys.check(m, q[:20], 30.0)
    with pytest.raises(InputError, match="'short' has 20 frames"):
        plot_comparison({"input": report, "short": short}, tmp_path / "d.png")
    with pytest.raises(InputError, match="at least one report"):
        plot_comparison({}, tmp_path / "e.png")
    assert not (tmp_path / "d.png").exists() and not (tmp_path / "e.png").exists()


def test_from_json_rejects_garbage(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text("{not json")
    with pytest.raises(FormatError, match="invalid JSON"):
        Report.from_json(p)
    with pytest.raises(InputError, match="schema_version"):
        Report.from_dict({"schema_version": "0.1"})


def test_reads_a_1_0_report(report):
    # 1.1 only adds fields: a report written as 1.0 still loads
    d = json.loads(report.to_json())
    d["schema_version"] = "1.0"
    back = Report.from_dict(d)
    assert back.summary == report.summary
