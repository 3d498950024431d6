"""Atomic outputs: nothing half-written, ordinary permissions."""

import os
import stat

import pytest

from act_phys._atomic import atomic_dir, atomic_path


def test_atomic_path_success_and_permissions(tmp_path):
    target = tmp_path / "out" / "a.json"
    with atomic_path(target) as tmp:
        assert tmp.suffix == ".json"
        tmp.write_text("{}")
        assert not target.exists()
    assert target.read_text() == "{}"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask
    assert list(target.parent.iterdir()) == [target]


def test_atomic_path_failure_leaves_target(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert list(tmp_path.iterdir()) == [target]


def test_atomic_dir_replaces_only_on_success(tmp_path):
    target = tmp_path / "model"
    with atomic_dir(target) as d:
        (d / "model.xml").write_text("1")
    assert (target / "model.xml").read_text() == "1"
    with pytest.raises(ValueError), atomic_dir(target) as d:
        (d / "model.xml").write_text("2")
        raise ValueError
    assert (target / "model.xml").read_text() == "1"
    with atomic_dir(target) as d:
        (d / "other.xml").write_text("3")
    assert sorted(p.name for p in target.iterdir()) == ["other.xml"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model"]
