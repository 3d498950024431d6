"""Skeleton validation, derived structure and scale."""

import numpy as np
import pytest

from act_phys import EndSite, Skeleton, SkeletonError


def biped():
    names = ["hips", "l_up", "l_low", "l_foot", "r_up", "r_low", "r_foot", "spine", "head"]
    parents = [-1, 0, 1, 2, 0, 4, 5, 0, 7]
    offsets = [
        [0, 0, 0.9],
        [0.1, 0, 0],
        [0, 0, -0.45],
        [0, 0, -0.45],
        [-0.1, 0, 0],
        [0, 0, -0.45],
        [0, 0, -0.45],
        [0, 0, 0.3],
        [0, 0, 0.3],
    ]
    return Skeleton(tuple(names), np.array(parents), np.array(offsets, float))


def test_derived_structure():
    sk = biped()
    assert sk.children[0] == (1, 4, 7)
    assert sk.depth.tolist() == [0, 1, 2, 3, 1, 2, 3, 1, 2]
    assert sk.leaves == (3, 6, 8)
    assert sk.chains == ((0, 1, 2, 3), (0, 4, 5, 6), (0, 7, 8))
    np.testing.assert_allclose(sk.rest_positions[3], [0.1, 0, 0.0])
    assert sk.height == pytest.approx(1.5)
    assert len(sk.legs) == 2
    # Leg length: the drop from the hips (z = 0.9) to the feet (z = 0).
    assert sk.leg_length == pytest.approx(0.9)
    assert sk.scale == pytest.approx(0.9)


def test_snake_scale_uses_extent():
    J = 10
    sk = Skeleton(
        tuple(f"s{i}" for i in range(J)),
        np.arange(-1, J - 1),
        np.array([[0, 0, 0.05]] + [[0.1, 0, 0]] * (J - 1)),
    )
    assert sk.legs == ()
    assert sk.leg_length is None
    assert sk.scale == pytest.approx(0.25 * 0.9)


def test_from_unsorted_sorts_and_keeps_geometry():
    names = ["c", "a", "b"]
    parents = [2, -1, 1]
    offsets = np.array([[0, 0, 1.0], [1, 2, 3.0], [0, 1.0, 0]])
    sk = Skeleton.from_unsorted(names, parents, offsets, end_sites=[("tip", 0, [0, 0, 0.5])])
    assert sk.names == ("a", "b", "c")
    assert sk.parents.tolist() == [-1, 0, 1]
    assert sk.end_sites[0].parent == 2
    np.testing.assert_allclose(sk.rest_end_site_positions[0], [1, 3, 4.5])


@pytest.mark.parametrize(
    "names,parents,match",
    [
        (["a", "b", "c"], [-1, 2, 1], "cycle"),
        (["a", "b"], [-1, -1], "root"),
        (["a", "b"], [-1, 5], "out of range"),
        (["a", "a"], [-1, 0], "duplicate"),
    ],
)
def test_from_unsorted_errors_name_joint(names, parents, match):
    with pytest.raises(SkeletonError, match=match):
        Skeleton.from_unsorted(names, parents, np.zeros((len(names), 3)))


def test_constructor_errors():
    with pytest.raises(SkeletonError, match="no joints"):
        Skeleton((), np.zeros(0, int), np.zeros((0, 3)))
    with pytest.raises(SkeletonError, match=r"'b'.*not finite"):
        Skeleton(("a", "b"), np.array([-1, 0]), np.array([[0, 0, 0], [np.nan, 0, 0]]))
    with pytest.raises(SkeletonError, match="forest"):
        Skeleton(("a", "b"), np.array([-1, -1]), np.zeros((2, 3)))
    with pytest.raises(SkeletonError, match="before their children"):
        Skeleton(("a", "b", "c"), np.array([-1, 2, 0]), np.zeros((3, 3)))
    with pytest.raises(SkeletonError, match="empty"):
        Skeleton(("a", " "), np.array([-1, 0]), np.zeros((2, 3)))
    with pytest.raises(SkeletonError, match="duplicate end site"):
        Skeleton(
            ("a",),
            np.array([-1]),
            np.zeros((1, 3)),
            end_sites=(EndSite("e", 0, np.zeros(3)), EndSite("e", 0, np.ones(3))),
        )
    with pytest.raises(SkeletonError, match="does not exist"):
        biped().index("tail")


def test_arrays_are_read_only():
    sk = biped()
    with pytest.raises(ValueError):
        sk.offsets[0, 0] = 1.0


def test_scaled():
    sk = biped().scaled(2.0)
    assert sk.height == pytest.approx(3.0)
    with pytest.raises(SkeletonError):
        biped().scaled(-1)
