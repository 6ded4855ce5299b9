"""Independent checks of SPEC step 5: breadth-first components of similar principal directions.

Every expected partition, seed order and signed axis below is worked by hand from the SPEC rules.
"""

from __future__ import annotations

import numpy as np
import pytest

from offline.components import find_components, neighbours, signed_seed_axis


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def in_plane(deg: float, plane: tuple[int, int] = (0, 1)) -> np.ndarray:
    """Unit axis at ``deg`` degrees from the first axis of ``plane`` towards the second."""
    v = np.zeros(3)
    v[plane[0]] = np.cos(np.deg2rad(deg))
    v[plane[1]] = np.sin(np.deg2rad(deg))
    return v


def partition(comps) -> list[list[int]]:
    return [m.tolist() for m in comps.members]


# --- seed axis sign -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "u, expected",
    [
        ([-0.6, 0.8, 0.0], [-0.6, 0.8, 0.0]),  # largest |.| is y, already positive
        ([0.6, -0.8, 0.0], [-0.6, 0.8, 0.0]),  # y negative: flip
        ([0.0, 0.0, -1.0], [0.0, 0.0, 1.0]),
        ([0.48, 0.6, -0.64], [-0.48, -0.6, 0.64]),  # z largest
        ([0.8, 0.0, 0.6], [0.8, 0.0, 0.6]),
    ],
)
def test_signed_seed_axis_largest_coordinate_positive(u, expected):
    np.testing.assert_array_equal(signed_seed_axis(np.array(u)), np.array(expected))


def test_signed_seed_axis_ties_use_lower_coordinate():
    r = 1.0 / np.sqrt(2.0)
    # |x| == |y| exactly: x decides.
    np.testing.assert_array_equal(signed_seed_axis(np.array([-r, r, 0.0])), [r, -r, 0.0])
    np.testing.assert_array_equal(signed_seed_axis(np.array([r, -r, 0.0])), [r, -r, 0.0])
    # |y| == |z| exactly, both larger than |x|: y decides.
    np.testing.assert_array_equal(signed_seed_axis(np.array([0.1, -0.7, 0.7])), [-0.1, 0.7, -0.7])
    # all three equal: x decides.
    c = 1.0 / np.sqrt(3.0)
    np.testing.assert_array_equal(signed_seed_axis(np.array([-c, c, c])), [c, -c, -c])


def test_signed_seed_axis_returns_a_new_array():
    u = np.array([0.0, 1.0, 0.0])
    out = signed_seed_axis(u)
    out[1] = 5.0
    assert u[1] == 1.0


# --- distinct directions ----------------------------------------------------------------------------------


def test_groups_with_distinct_directions_are_recovered():
    r = 1.0 / np.sqrt(2.0)
    axes = np.array(
        [
            [1.0, 0.0, 0.0],  # 0: x                       m 1.0  seed of component 0
            -in_plane(5.0, (1, 2)),  # 1: -(y tilted 5 deg to z)  m 0.9  seed of component 1
            -in_plane(8.0, (0, 1)),  # 2: -(x tilted 8 deg to y)  m 0.5  joins 0, flipped
            [-r, -r, 0.0],  # 3: 45 deg in xy, negative  m 0.8  seed of component 2
            [0.0, 0.0, -1.0],  # 4: -z                      m 0.7  seed of component 3
            in_plane(45.0 + 3.0, (0, 1)),  # 5: 3 deg from 3's axis   m 0.3  joins 2
            [0.0, 1.0, 0.0],  # 6: y                       m 0.2  joins 1 (5 deg), not flipped
            in_plane(100.0, (0, 2)) * -1.0,  # 7: z tilted 10 deg       m 0.6  joins 3
            [1.0, 0.0, 0.0],  # 8: x but static
        ]
    )
    m = np.array([1.0, 0.9, 0.5, 0.8, 0.7, 0.3, 0.2, 0.6, 0.01])
    moving = np.array([True] * 8 + [False])
    comps = find_components(axes, m, moving, theta_deg=20.0)
    assert partition(comps) == [[0, 2], [1, 6], [3, 5], [4, 7]]
    assert comps.seeds.tolist() == [0, 1, 3, 4]
    np.testing.assert_array_equal(comps.strength, [1.0, 0.9, 0.8, 0.7])
    assert comps.label.tolist() == [0, 1, 0, 2, 3, 2, 1, 3, -1]
    assert comps.count == 4
    # Seed axes: largest coordinate positive (3 is a tie |x| == |y|: x positive).
    np.testing.assert_array_equal(comps.axis[0], [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(comps.axis[1], in_plane(5.0, (1, 2)))
    np.testing.assert_array_equal(comps.axis[3], [r, r, 0.0])
    np.testing.assert_array_equal(comps.axis[4], [0.0, 0.0, 1.0])
    # Members point the way of their seed.
    np.testing.assert_array_equal(comps.axis[2], in_plane(8.0, (0, 1)))
    np.testing.assert_array_equal(comps.axis[5], in_plane(48.0, (0, 1)))
    np.testing.assert_array_equal(comps.axis[6], [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(comps.axis[7], in_plane(100.0, (0, 2)))
    assert comps.axis[7] @ comps.axis[4] > 0
    # The static point is untouched.
    np.testing.assert_array_equal(comps.axis[8], axes[8])


def test_flipped_axes_are_joined_and_flipped():
    axes = np.array([[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], in_plane(-80.0, (0, 1)), [0.0, -1.0, 0.0]])
    # 2 is at -80 deg from x, i.e. 10 deg from -y.
    m = np.array([3.0, 2.0, 1.0, 0.5])
    comps = find_components(axes, m, np.ones(4, bool), theta_deg=20.0)
    assert partition(comps) == [[0, 1, 2, 3]]
    np.testing.assert_array_equal(comps.axis[1], [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(comps.axis[3], [0.0, 1.0, 0.0])
    np.testing.assert_array_equal(comps.axis[2], -in_plane(-80.0, (0, 1)))


# --- seed order -----------------------------------------------------------------------------------------


def test_seeds_in_decreasing_magnitude_ties_lower_index():
    axes = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [1.0, 0, 0]])
    comps = find_components(axes, np.array([0.5, 1.0, 1.0, 0.7]), np.ones(4, bool))
    # m: 1 and 2 tie at 1.0 -> 1 first, then 2, then 3 (0.7) which takes 0 along.
    assert comps.seeds.tolist() == [1, 2, 3]
    assert partition(comps) == [[1], [2], [0, 3]]
    np.testing.assert_array_equal(comps.strength, [1.0, 1.0, 0.7])


def test_all_equal_magnitudes_seed_in_index_order():
    axes = np.array([[0, 1.0, 0], [1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0]])
    comps = find_components(axes, np.ones(4), np.ones(4, bool))
    assert comps.seeds.tolist() == [0, 1]
    assert partition(comps) == [[0, 2], [1, 3]]


def test_static_points_never_seed_nor_join():
    axes = np.array([[1.0, 0, 0], [1.0, 0, 0], [1.0, 0, 0]])
    comps = find_components(axes, np.array([5.0, 1.0, 2.0]), np.array([False, True, True]))
    assert comps.seeds.tolist() == [2]
    assert partition(comps) == [[1, 2]]
    assert comps.label.tolist() == [-1, 0, 0]


# --- theta ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("theta", [5.0, 20.0, 33.0])
def test_theta_boundary(theta):
    tiny = 1e-7  # degrees
    axes = np.array([[1.0, 0, 0], in_plane(theta - tiny), in_plane(-(theta + tiny)), -in_plane(theta - tiny)])
    comps = find_components(axes, np.array([1.0, 0.5, 0.4, 0.3]), np.ones(4, bool), theta_deg=theta)
    # 1 and 3 are just inside (3 flipped), 2 just outside.
    assert partition(comps) == [[0, 1, 3], [2]]


def test_theta_extremes():
    axes = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, 0, -1.0]])
    m = np.array([1.0, 0.9, 0.8, 0.7])
    # theta 0: only the exactly parallel (or anti-parallel) axis joins.
    assert partition(find_components(axes, m, np.ones(4, bool), theta_deg=0.0)) == [[0, 1], [2], [3]]
    # theta 90: perpendicular axes are within it.
    assert partition(find_components(axes, m, np.ones(4, bool), theta_deg=90.0)) == [[0, 1, 2, 3]]


# --- linkage --------------------------------------------------------------------------------------------

CHAIN_DEG = [0.0, 15.0, 30.0, 45.0, 60.0]
CHAIN_M = np.array([1.0, 0.9, 0.8, 0.7, 0.6])


def test_seed_linkage_splits_a_rotating_chain():
    # Seed 0 (0 deg) takes 1 (15); 30 is 30 deg away. Seed 2 (30) takes 3 (45 is 15 away); 60 is 30 away.
    axes = np.array([in_plane(d) for d in CHAIN_DEG])
    comps = find_components(axes, CHAIN_M, np.ones(5, bool), theta_deg=20.0, linkage="seed")
    assert partition(comps) == [[0, 1], [2, 3], [4]]
    assert comps.seeds.tolist() == [0, 2, 4]


def test_chain_linkage_reaches_the_whole_rotating_chain():
    # Each step is 15 deg <= 20 from the point it was reached from.
    signs = np.array([1.0, -1.0, 1.0, -1.0, -1.0])
    axes = np.array([s * in_plane(d) for s, d in zip(signs, CHAIN_DEG, strict=True)])
    comps = find_components(axes, CHAIN_M, np.ones(5, bool), theta_deg=20.0, linkage="chain")
    assert partition(comps) == [[0, 1, 2, 3, 4]]
    # Each joined axis flipped the way of the point it was reached from: all back on the chain.
    np.testing.assert_allclose(comps.axis, np.array([in_plane(d) for d in CHAIN_DEG]), atol=0)


def test_chain_linkage_with_steps_above_theta_stays_apart():
    axes = np.array([in_plane(d) for d in CHAIN_DEG])
    comps = find_components(axes, CHAIN_M, np.ones(5, bool), theta_deg=14.0, linkage="chain")
    assert partition(comps) == [[0], [1], [2], [3], [4]]


def test_chain_from_a_middle_seed_goes_both_ways():
    # The strongest point is 30 deg; chain reaches 15 and 45, then 0 and 60.
    axes = np.array([in_plane(d) for d in CHAIN_DEG])
    m = np.array([0.1, 0.2, 1.0, 0.3, 0.4])
    comps = find_components(axes, m, np.ones(5, bool), theta_deg=20.0, linkage="chain")
    assert partition(comps) == [[0, 1, 2, 3, 4]]
    seed = find_components(axes, m, np.ones(5, bool), theta_deg=20.0, linkage="seed")
    # Seed 2 (30 deg) takes 15 and 45; then seed 4 (60), then seed 0 (0).
    assert partition(seed) == [[1, 2, 3], [4], [0]]
    assert seed.seeds.tolist() == [2, 4, 0]


def test_chain_on_a_path_adjacency():
    axes = np.array([in_plane(d) for d in CHAIN_DEG])
    path = [np.array([1]), np.array([0, 2]), np.array([1, 3]), np.array([2, 4]), np.array([3])]
    chain = find_components(axes, CHAIN_M, np.ones(5, bool), 20.0, "chain", path)
    assert partition(chain) == [[0, 1, 2, 3, 4]]
    seed = find_components(axes, CHAIN_M, np.ones(5, bool), 20.0, "seed", path)
    assert partition(seed) == [[0, 1], [2, 3], [4]]


def test_adjacency_blocks_a_similar_point_behind_a_dissimilar_one():
    # Path 0 - 1 - 2: 0 and 2 are parallel, 1 is perpendicular.
    axes = np.array([[1.0, 0, 0], [0, 1.0, 0], [1.0, 0, 0]])
    m = np.array([1.0, 0.5, 0.8])
    path = [np.array([1]), np.array([0, 2]), np.array([1])]
    assert partition(find_components(axes, m, np.ones(3, bool), adjacency=path)) == [[0], [2], [1]]
    assert partition(find_components(axes, m, np.ones(3, bool))) == [[0, 2], [1]]


# --- connectivity ---------------------------------------------------------------------------------------


def test_mesh_neighbours_by_hand():
    x0 = np.zeros((5, 3))
    faces = np.array([[0, 1, 2], [1, 2, 3]])
    nb = neighbours("mesh", x0, faces)
    assert [n.tolist() for n in nb] == [[1, 2], [0, 2, 3], [0, 1, 3], [1, 2], []]


def test_knn_neighbours_by_hand():
    x0 = np.zeros((5, 3))
    x0[:, 0] = [0.0, 1.0, 3.0, 7.0, 15.0]
    assert [n.tolist() for n in neighbours("knn", x0, k=1)] == [[1], [0], [1], [2], [3]]
    # from 3: 1 at 2, 0 at 3, 7 at 4; from 7: 3 at 4, 1 at 6; from 15: 7 at 8, 3 at 12
    assert [n.tolist() for n in neighbours("knn", x0, k=2)] == [[1, 2], [0, 2], [0, 1], [1, 2], [2, 3]]
    assert neighbours("any", x0) is None


def two_distant_groups():
    rng = np.random.default_rng(30)
    x0 = np.concatenate([rng.normal(size=(4, 3)), rng.normal(size=(4, 3)) + [100.0, 0.0, 0.0]])
    axes = np.array([unit([0.01 * rng.normal(), 0.01 * rng.normal(), 1.0]) for _ in range(8)])
    axes[[1, 6]] *= -1.0
    m = np.array([0.9, 0.8, 0.7, 0.6, 1.0, 0.5, 0.4, 0.3])
    return x0, axes, m


def test_knn_separates_distant_groups_with_the_same_direction():
    x0, axes, m = two_distant_groups()
    moving = np.ones(8, bool)
    assert partition(find_components(axes, m, moving)) == [list(range(8))]
    comps = find_components(axes, m, moving, adjacency=neighbours("knn", x0, k=3))
    # Seed 4 (m 1.0) is in the far group.
    assert partition(comps) == [[4, 5, 6, 7], [0, 1, 2, 3]]
    assert comps.seeds.tolist() == [4, 0]
    assert (comps.axis[:, 2] > 0).all()
    chain = find_components(axes, m, moving, linkage="chain", adjacency=neighbours("knn", x0, k=3))
    assert partition(chain) == [[4, 5, 6, 7], [0, 1, 2, 3]]


def test_mesh_separates_distant_groups_with_the_same_direction():
    x0, axes, m = two_distant_groups()
    faces = np.array([[0, 1, 2], [1, 2, 3], [4, 5, 6], [5, 6, 7]])
    comps = find_components(axes, m, np.ones(8, bool), adjacency=neighbours("mesh", x0, faces))
    assert partition(comps) == [[4, 5, 6, 7], [0, 1, 2, 3]]
    # One bridging face joins them.
    bridged = np.concatenate([faces, [[3, 4, 0]]])
    comps = find_components(axes, m, np.ones(8, bool), adjacency=neighbours("mesh", x0, bridged))
    assert partition(comps) == [list(range(8))]


def test_mesh_without_faces_is_an_error():
    with pytest.raises(ValueError):
        neighbours("mesh", np.zeros((3, 3)), None)
