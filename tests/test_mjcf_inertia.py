"""Mass properties: closed forms against a meshed capsule and against MuJoCo."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import trimesh

from mjcf.inertia import (
    Solid,
    capsule_inertia,
    capsule_volume,
    placeholder_inertia,
    sphere_inertia,
    union_shares,
)


@pytest.mark.parametrize(("radius", "length"), [(0.05, 0.4), (0.2, 0.1), (0.03, 0.0)])
def test_capsule_inertia_matches_meshed_capsule(radius: float, length: float) -> None:
    rho = 1000.0
    mesh = trimesh.creation.capsule(height=length, radius=radius, count=[96, 96])
    mesh.density = rho
    m, inertia = capsule_inertia(radius, length, rho)
    # The tessellation is inscribed, so it is a little smaller: 1 % is the budget.
    assert m == pytest.approx(mesh.mass, rel=0.01)
    np.testing.assert_allclose(inertia, np.diag(mesh.moment_inertia), rtol=0.01)
    assert mesh.volume == pytest.approx(capsule_volume(radius, length), rel=0.01)


def test_capsule_inertia_matches_mujoco() -> None:
    r, rho = 0.07, 870.0
    spec = mujoco.MjSpec()
    b = spec.worldbody.add_body(name="b")
    b.add_freejoint()
    b.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0.1, 0.2, 0.25], size=[r, 0, 0])
    b.geoms[0].density = rho
    model = spec.compile()
    m, inertia = capsule_inertia(r, float(np.linalg.norm([0.1, 0.2, 0.25])), rho)
    assert model.body_mass[1] == pytest.approx(m, rel=1e-9)
    np.testing.assert_allclose(np.sort(model.body_inertia[1]), np.sort(inertia), rtol=1e-9)
    ms, isph = sphere_inertia(r, rho)
    assert ms == pytest.approx(rho * 4 / 3 * math.pi * r**3)
    assert isph[0] == pytest.approx(0.4 * ms * r * r)
    mp, ip = placeholder_inertia(2.0, rho)
    assert mp == pytest.approx(sphere_inertia(0.02, rho)[0])
    np.testing.assert_allclose(ip, sphere_inertia(0.02, rho)[1])


def test_union_shares_count_overlap_once() -> None:
    a = Solid(np.zeros(3), np.array([0.0, 0.0, 1.0]), 0.1)
    v = a.volume
    # Two identical capsules share their volume equally.
    shares = union_shares([a, Solid(a.a, a.b, a.radius)], samples=4000)
    np.testing.assert_allclose(shares, [v / 2, v / 2], rtol=1e-12)
    # Disjoint solids keep their full volumes.
    far = Solid(np.array([5.0, 0, 0]), np.array([5.0, 0, 1]), 0.2)
    np.testing.assert_allclose(union_shares([a, far]), [v, far.volume], rtol=1e-12)
    # Two unit spheres whose centres are one radius apart: the lens is 5/12 π r³.
    s1 = Solid(np.zeros(3), np.zeros(3), 1.0)
    s2 = Solid(np.array([1.0, 0, 0]), np.array([1.0, 0, 0]), 1.0)
    union = 2 * 4 / 3 * math.pi - 5 / 12 * math.pi
    total = union_shares([s1, s2], samples=20000).sum()
    assert total == pytest.approx(union, rel=0.01)


def test_hull_solid_contains_and_volume() -> None:
    box = trimesh.creation.box(extents=(0.2, 0.4, 0.6))
    h = Solid(np.zeros(3), np.zeros(3), hull=np.asarray(box.vertices))
    assert h.volume == pytest.approx(0.048, rel=1e-12)
    pts = np.array([[0, 0, 0], [0.09, 0.19, 0.29], [0.11, 0, 0]])
    np.testing.assert_array_equal(h.contains(pts), [True, True, False])
    inside = h.sample(500, np.random.default_rng(0))
    assert len(inside) == 500 and np.all(h.contains(inside))
