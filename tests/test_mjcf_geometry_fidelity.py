"""Geometry fidelity: clean ground truth scores near zero on the body built from it.

Models are built the way the rest of act-phys builds them (every clip of an asset as
reference motions). Measured with the defaults (``benchmarks/bench_geometry_fidelity.py``
prints the full table): on every clip of the fox, the spider and the snake the
self-penetration is 0 and the ground penetration at z = 0 exceeds the skinned mesh's
own (its lowest vertex below z = 0) by at most 5.2 mm (fox), 3.7 mm (spider) and 4.7 mm
(snake); the targets asserted are 0 and 10 mm. Rest-pose coverage of the fox: 73 % of
its vertices lie inside a geom and 83 % within 1 % of scale of one, 86 % of its inside
is covered, 31 % of the geoms' volume lies outside the mesh.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

import act_phys
import mjcf
from act_phys.rotations import matrix_to_quat
from mjcf.fidelity import coverage, inside_mesh
from mjcf.geometry import _lift_lp, fit_capsule, segment_distance, vertex_normals
from mjcf.options import BuildOptions

DATA = Path(__file__).resolve().parents[1] / "examples" / "data"
#: Allowed excess of the model's ground penetration over the skinned mesh's own, mm.
EXCESS_MM = 10.0


@pytest.fixture(scope="module")
def assets() -> dict[str, tuple[act_phys.SkinnedAsset, mjcf.Built]]:
    out = {}
    for name in ("fox", "spider", "snake"):
        a = act_phys.load_asset(DATA / f"{name}-animations.glb")
        out[name] = (a, mjcf.build(a.skeleton, a, tuple(a.clips.values())))
    return out


@pytest.fixture(scope="module")
def cmu() -> tuple[act_phys.Motion, mjcf.Built]:
    m = act_phys.load(DATA / "cmu_01_01.bvh")
    return m, mjcf.build(m.skeleton, None, (m,))


def _check(built: mjcf.Built, motion: act_phys.Motion) -> act_phys.Report:
    return act_phys.check(built.model, built.joint_map.to_qpos(motion), motion.fps)


# ---------------------------------------------------------------------- clean clips


@pytest.mark.parametrize("name", ["fox", "spider", "snake"])
def test_clean_clips_score_zero(assets, name: str) -> None:
    """Every reference clip: no self-penetration, and the ground penetration at z = 0
    is the animation's own (the skinned mesh's lowest point) within 10 mm."""
    asset, built = assets[name]
    for clip_name, clip in asset.clips.items():
        rep = _check(built, clip)
        own = max(0.0, -float(asset.skin(clip)[..., 2].min())) * 1000.0
        assert rep["self_penetration_max_mm"] == 0.0, clip_name
        assert rep["penetration_max_mm"] <= own + EXCESS_MM, (clip_name, own)


def test_skin_floor_lowest_geometry_tracks_the_skin(assets) -> None:
    """Independent of the checks: MuJoCo's own geom poses in the fox's Walk put no
    geom's bottom more than the tolerance below the whole skinned mesh's lowest point
    wherever a geom is at the floor."""
    asset, built = assets["fox"]
    clip = asset.clip("Walk")
    q = built.joint_map.to_qpos(clip)
    skin_low = asset.skin(clip)[..., 2].min(axis=1)
    m, d = built.model, mujoco.MjData(built.model)
    tol = built.info["skin_floor"]["tolerance_m"]
    G = mujoco.mjtGeom
    geoms = np.flatnonzero(m.geom_bodyid > 0)
    assert {int(x) for x in m.geom_type[geoms]} <= {int(G.mjGEOM_CAPSULE), int(G.mjGEOM_SPHERE)}
    half = np.where(m.geom_type[geoms] == G.mjGEOM_CAPSULE, m.geom_size[geoms, 1], 0.0)
    for t in range(len(q)):
        d.qpos[:] = q[t]
        mujoco.mj_kinematics(m, d)
        # a capsule's lowest point: its lower cap centre minus the radius
        axis_z = d.geom_xmat[geoms].reshape(-1, 3, 3)[:, 2, 2]
        low = d.geom_xpos[geoms, 2] - np.abs(axis_z) * half - m.geom_size[geoms, 0]
        assert low.min() >= min(0.0, skin_low[t]) - tol - 1e-9


def test_reference_overlaps_are_excluded_and_reported(assets) -> None:
    asset, built = assets["fox"]
    ex = built.info["excluded_pairs"]
    ref = [p for p in ex["pairs"] if p["reason"].startswith("overlaps in reference motion")]
    assert ex["reference_overlap"] == len(ref) > 0
    assert ex["rest_overlap"] + ex["reference_overlap"] == len(ex["pairs"]) == built.model.nexclude
    clips = set(asset.clips)
    for p in ref:
        assert p["distance_m"] < 0  # the deepest overlap that put it there
        assert p["reason"].split("'")[1] in clips
    # Without the option the same clean clip penetrates itself: the capsules are not the skin.
    off = mjcf.build(
        asset.skeleton,
        asset,
        tuple(asset.clips.values()),
        BuildOptions(exclude_reference_overlaps=False),
    )
    assert off.info["excluded_pairs"]["reference_overlap"] == 0
    assert _check(off, asset.clip("Walk"))["self_penetration_max_mm"] > 1.0
    assert _check(built, asset.clip("Walk"))["self_penetration_max_mm"] == 0.0


def test_options_are_checked_and_reported(assets) -> None:
    from act_phys.errors import InputError

    for bad in ({"skin_floor_tolerance": -0.01}, {"skin_floor_tolerance": float("nan")}):
        with pytest.raises(InputError, match="skin_floor_tolerance"):
            BuildOptions(**bad)
    _, built = assets["spider"]
    opts = built.info["options"]
    assert opts["skin_floor"] and opts["exclude_reference_overlaps"]
    sf = built.info["skin_floor"]
    assert sf["applied"] and sf["changed_parts"] == len(sf["fixes"]) > 0
    assert sf["tolerance_m"] == pytest.approx(0.005 * built.info["scale_m"])
    thinned = {
        (f["body"], f["target"]) for f in sf["fixes"] if f["radius_after_m"] < f["radius_before_m"]
    }
    for g in built.info["geoms"]:
        key = (g["body"], g["name"].split("/", 1)[1] if not g["name"].endswith("/tip") else "")
        assert g["radius_source"].endswith(", skin floor") == (key in thinned), g


def test_paws_and_head_stay_collidable(assets) -> None:
    """No reference clip puts the fox's front paws into its head: those pairs collide."""
    _, built = assets["fox"]
    excluded = {frozenset((p.body1, p.body2)) for p in built.excluded_pairs}
    paws = [f"Front_Leg_{p}_{s}" for p in ("Foot", "Tip") for s in "LR"]
    for paw in paws:
        for head in ("Head", "Nose", "Chin"):
            assert frozenset((paw, head)) not in excluded


# ---------------------------------------------------------------------- injected overlap


def _arm_into_chest(motion: act_phys.Motion, frames: slice) -> act_phys.Motion:
    """The CMU motion with the left upper arm swung to point at the chest (through it)
    in ``frames``: its world rotation turned by the rotation that takes the
    shoulder-to-hand direction onto the shoulder-to-chest direction."""
    sk = motion.skeleton
    arm, hand, chest = (sk.names.index(n) for n in ("LeftArm", "LeftHand", "Spine1"))
    parent = int(sk.parents[arm])
    R, p = motion.fk()
    rot = np.array(motion.rotations)
    for t in range(*frames.indices(motion.num_frames)):
        u = p[t, hand] - p[t, arm]
        v = p[t, chest] - p[t, arm]
        u, v = u / np.linalg.norm(u), v / np.linalg.norm(v)
        k = np.cross(u, v)
        s, c = np.linalg.norm(k), float(u @ v)
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        D = np.eye(3) + K + K @ K * ((1 - c) / s**2)  # Rodrigues: D u = v
        rot[t, arm] = matrix_to_quat(R[t, parent].T @ D @ R[t, arm])
    return motion.replace(rotations=rot)


def test_injected_arm_into_chest_is_found(cmu) -> None:
    motion, built = cmu
    clean = motion.slice(600, 700)
    assert _check(built, clean)["self_penetration_max_mm"] == 0.0
    bad = _arm_into_chest(clean, slice(40, 60))
    rep = _check(built, bad)
    depth = rep.families["self_penetration"].series["depth"]
    assert np.all(depth[:40] == 0) and np.all(depth[60:] == 0)
    assert np.all(depth[40:60] > 0.02)  # the arm is inside the chest by centimetres
    # the arm goes through the chest (and may come out at the right arm)
    arm = {"LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "LFingers", "LThumb"}
    trunk = {"Hips", "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "RightShoulder"}
    pairs = rep.families["self_penetration"].details["worst_pairs"]
    into = [p for p in pairs if arm & set(p["bodies"]) and trunk & set(p["bodies"])]
    assert into and max(p["max_mm"] for p in into) > 20.0, pairs
    # the rotation edit moved the hand, nothing upstream of the arm
    np.testing.assert_allclose(bad.positions()[:, :18], clean.positions()[:, :18], atol=1e-9)


def test_cmu_hands_and_torso_stay_collidable(cmu) -> None:
    _, built = cmu
    excluded = {frozenset((p.body1, p.body2)) for p in built.excluded_pairs}
    for hand in ("LeftHand", "RightHand", "LeftForeArm", "RightForeArm"):
        for trunk in ("LowerBack", "Spine", "Spine1"):
            assert frozenset((hand, trunk)) not in excluded


# ---------------------------------------------------------------------- coverage


def test_coverage_of_the_fox(assets) -> None:
    asset, built = assets["fox"]
    cov = coverage(built.model, asset, lift=built.info["rest_lift_m"], samples=6000)
    assert cov.vertex_fraction_near >= 0.8
    assert cov.vertex_fraction >= 0.65
    assert cov.mesh_volume_fraction >= 0.75
    assert cov.outside_mesh_fraction <= 0.4
    # The inside test against trimesh's volume of the seam-welded (closed) mesh.
    welded = asset.mesh.copy()
    welded.merge_vertices()
    assert welded.is_watertight
    assert cov.mesh_volume_m3 == pytest.approx(welded.volume, rel=0.05)


def test_inside_mesh_on_a_box() -> None:
    """A closed box: points inside, outside and above it; the box split into two
    shells of opposite corners still counts each one."""
    import trimesh

    box = trimesh.creation.box(extents=(1.0, 2.0, 0.5))
    asset = type("A", (), {"mesh": box})()
    pts = np.array([[0, 0, 0], [0.49, 0.99, 0.24], [0.6, 0, 0], [0, 0, 0.3], [0, 0, -0.3]])
    assert inside_mesh(asset, pts).tolist() == [True, True, False, False, False]
    rng = np.random.default_rng(1)
    x = rng.uniform(-1, 1, size=(4000, 3))
    expect = np.all(np.abs(x) <= [0.5, 1.0, 0.25], axis=1)
    assert np.array_equal(inside_mesh(asset, x), expect)


# ---------------------------------------------------------------------- fitting, analytic


def _cylinder_patch(radius: float, length: float, arc: float, n: int = 400):
    """Points and outward normals on a cylinder about the line x = 0.3, y = -0.1 along z,
    over ``arc`` radians of its circumference centred on −y."""
    rng = np.random.default_rng(0)
    th = -np.pi / 2 + rng.uniform(-arc / 2, arc / 2, n)
    z = rng.uniform(0, length, n)
    nrm = np.stack((np.cos(th), np.sin(th), np.zeros(n)), axis=1)
    pts = np.array([0.3, -0.1, 0.0]) + radius * nrm + np.c_[np.zeros((n, 2)), z]
    return pts, nrm


def test_fit_capsule_on_a_cylinder() -> None:
    """A full cylinder of radius 0.1 and length 1 off the bone: the capsule's axis is
    the cylinder's, its radius 0.1 and its caps end within a radius of the ends."""
    pts, nrm = _cylinder_patch(0.1, 1.0, 2 * np.pi)
    fit = fit_capsule(pts, np.array([0.0, 0.0, 1.0]), 90.0, 0.001, 1.0, nrm)
    assert fit.radius == pytest.approx(0.1, abs=2e-3)
    for x in (fit.start, fit.end):
        np.testing.assert_allclose(x[:2], [0.3, -0.1], atol=5e-3)
    lo, hi = sorted((fit.start[2], fit.end[2]))
    assert -0.01 <= lo <= 0.1 and -0.01 <= 1.0 - hi <= 0.1
    # the radius holds 90 % of the points, and the caps all of those
    assert np.mean(segment_distance(pts, fit.start, fit.end) <= fit.radius + 1e-9) >= 0.9


def test_fit_capsule_centres_a_skin_patch_where_its_normals_meet() -> None:
    """A half-cylinder patch (a belly): its centroid lies 2R/π off the axis, on the
    skin side; with normals the capsule's axis is the cylinder's."""
    pts, nrm = _cylinder_patch(0.1, 1.0, np.pi)
    bone = np.array([0.0, 0.0, 1.0])
    with_n = fit_capsule(pts, bone, 90.0, 0.001, 1.0, nrm)
    plain = fit_capsule(pts, bone, 90.0, 0.001, 1.0)
    np.testing.assert_allclose(with_n.start[:2], [0.3, -0.1], atol=0.01)
    assert with_n.radius == pytest.approx(0.1, abs=0.005)
    assert np.linalg.norm(plain.start[:2] - [0.3, -0.1]) > 0.04


def test_vertex_normals_of_a_sphere() -> None:
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=2, radius=2.0)
    n = vertex_normals(s)
    np.testing.assert_allclose(np.einsum("ij,ij->i", n, s.vertices / 2.0), 1.0, atol=0.01)


def test_lift_lp_moves_a_capsule_up_by_the_violation() -> None:
    """A horizontal capsule whose bottom is 3 cm below the allowed height in a body
    that never rotates: moving both cap centres up 3 cm costs 0.06 (L1), cutting the
    radius 3 cm costs 3 × 0.03 = 0.09, so the program moves it, exactly."""
    a0, b0, r0 = np.zeros(3), np.array([1.0, 0, 0]), 0.1
    w = np.tile([0.0, 0.0, 1.0], (5, 1))
    c = np.full(5, -0.07)  # allowed lowest height: the capsule's bottom is at -0.1
    a, b, r = _lift_lp(a0, b0, r0, w, c, 0.001)
    assert r == pytest.approx(r0)
    np.testing.assert_allclose(a, [0, 0, 0.03], atol=1e-9)
    np.testing.assert_allclose(b, [1, 0, 0.03], atol=1e-9)
    # Rotated frames: the capsule stays above the bound in each of them.
    R = [np.eye(3)] + [
        np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])
        for t in (0.5, -0.5)
    ]
    w = np.array([Ri[2] for Ri in R])  # world z in the body frame
    a, b, r = _lift_lp(a0, b0, r0, w, np.full(3, -0.05), 0.001)
    low = np.minimum(w @ a, w @ b) - r
    assert np.all(low >= -0.05 - 1e-9)
