"""Tests of grasptrace.elevation: table plane, elevation maps, difference regions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from grasptrace.elevation import (
    GridMismatchError,
    Region,
    TableNotFoundError,
    difference_regions,
    elevation_map,
    fit_table_plane,
    free_space_violation,
    height_under,
    largest_region,
    vanished_points,
)
from grasptrace.errors import GrasptraceError


def _table(rng: np.random.Generator, step: float = 0.0015, noise: float = 0.0005):
    """A 0.6 m x 0.4 m table at z = 0 sampled on a jittered grid (every 3 mm cell gets points)."""
    gx, gy = np.meshgrid(np.arange(-0.3, 0.3, step), np.arange(-0.2, 0.2, step))
    xy = np.column_stack([gx.ravel(), gy.ravel()]) + rng.uniform(0, step, (gx.size, 2))
    return np.column_stack([xy, noise * rng.standard_normal(gx.size)])


def _box_top(centre_xy, size_xy, height, step=0.002):
    """Points of a box's top face on a regular grid (what a camera above it sees)."""
    xs = np.arange(-size_xy[0] / 2, size_xy[0] / 2, step) + step / 2
    ys = np.arange(-size_xy[1] / 2, size_xy[1] / 2, step) + step / 2
    gx, gy = np.meshgrid(xs + centre_xy[0], ys + centre_xy[1])
    return np.column_stack([gx.ravel(), gy.ravel(), np.full(gx.size, height)])


def _remove_footprint(points, centre_xy, size_xy):
    inside = np.all(np.abs(points[:, :2] - centre_xy) < np.asarray(size_xy) / 2, axis=1)
    return points[~inside]


def test_plane_recovered_under_tilt_and_outliers():
    rng = np.random.default_rng(0)
    pts = _table(rng, noise=0.0005)
    R = Rotation.from_rotvec([0.05, -0.08, 0.3]).as_matrix()  # tilted by ~5.4 deg
    pts = pts @ R.T + np.array([0.0, 0.0, 0.7])
    clutter = rng.uniform([-0.3, -0.2, 0.72], [0.3, 0.2, 0.9], (30000, 3))  # 22 % off-plane
    plane = fit_table_plane(np.vstack([pts, clutter]), rng=1)
    n_true = R[:, 2]
    assert np.degrees(np.arccos(plane.normal @ n_true)) < 0.05
    assert plane.offset == pytest.approx(n_true @ np.array([0.0, 0.0, 0.7]), abs=2e-4)
    assert plane.inliers[: len(pts)].mean() > 0.99
    assert plane.inliers[len(pts) :].mean() < 0.02
    assert plane.rms == pytest.approx(0.0005, rel=0.1)
    # the plane frame: z along the normal, origin on the plane
    np.testing.assert_allclose(plane.T_W_P[:3, 2], plane.normal)
    assert plane.heights(plane.T_W_P[:3, 3]) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(plane.T_W_P[:3, :3].T @ plane.T_W_P[:3, :3], np.eye(3), atol=1e-12)


def test_no_table_raises():
    rng = np.random.default_rng(2)
    with pytest.raises(TableNotFoundError, match="near-horizontal"):
        fit_table_plane(rng.uniform(-0.5, 0.5, (5000, 3)), rng=0)
    wall = np.column_stack([rng.uniform(-1, 1, 3000), np.zeros(3000), rng.uniform(0, 1, 3000)])
    with pytest.raises(TableNotFoundError, match="horizontal"):
        fit_table_plane(wall, rng=0)
    with pytest.raises(TableNotFoundError, match="at least 3"):
        fit_table_plane(np.full((5, 3), np.nan), rng=0)
    with pytest.raises(GrasptraceError, match=r"\(m, 3\)"):
        fit_table_plane(np.zeros((5, 2)))


def test_elevation_map_takes_the_maximum_per_cell():
    rng = np.random.default_rng(3)
    plane = fit_table_plane(_table(rng, noise=0.0), rng=0)
    pts = np.array(
        [
            [0.0010, 0.0010, 0.010],
            [0.0020, 0.0025, 0.030],  # same cell (0, 0) as the first: max wins
            [0.0040, 0.0010, 0.020],  # cell (0, 1)
            [0.0100, 0.0070, 0.005],  # cell (2, 3)
        ]
    )
    emap = elevation_map(pts, plane, cell=0.003, bounds=(0.0, 0.0, 0.012, 0.009))
    assert emap.shape == (3, 4)
    expected = np.zeros((3, 4))
    expected[0, 0], expected[0, 1], expected[2, 3] = 0.030, 0.020, 0.005
    np.testing.assert_allclose(emap.heights, expected, atol=1e-9)
    np.testing.assert_array_equal(emap.valid, expected > 0)
    np.testing.assert_allclose(emap.origin, [0.0, 0.0], atol=1e-12)


def test_default_bounds_snap_to_the_cell_grid():
    rng = np.random.default_rng(4)
    plane = fit_table_plane(_table(rng, noise=0.0), rng=0)
    emap = elevation_map(np.array([[0.0101, -0.0203, 0.0], [0.05, 0.02, 0.0]]), plane, cell=0.004)
    np.testing.assert_allclose(emap.origin, [0.008, -0.024], atol=1e-12)
    assert emap.shape == (11, 11)  # y: ceil(0.044 / 0.004); the far border joins the last cell


def test_difference_finds_taken_and_put_regions():
    rng = np.random.default_rng(5)
    table = _table(rng, noise=0.0005)
    old, new, size, h = np.array([-0.1, 0.05]), np.array([0.12, -0.06]), (0.06, 0.04), 0.05
    before = np.vstack([_remove_footprint(table, old, size), _box_top(old, size, h)])
    after = np.vstack([_remove_footprint(table, new, size), _box_top(new, size, h)])
    plane = fit_table_plane(before, rng=0)
    bounds = (-0.3, -0.2, 0.3, 0.2)
    m_before = elevation_map(before, plane, cell=0.003, bounds=bounds)
    m_after = elevation_map(after, plane, cell=0.003, bounds=bounds)
    regions = difference_regions(m_before, m_after, threshold=0.005)
    assert sorted(r.kind for r in regions) == ["put", "taken"]
    taken, warn = largest_region(regions, "taken")
    put, _ = largest_region(regions, "put")
    assert warn == ()
    np.testing.assert_allclose(taken.centroid_W, [old[0], old[1], 0.0], atol=0.0015)
    np.testing.assert_allclose(put.centroid_W, [new[0], new[1], 0.0], atol=0.0015)
    assert taken.area == pytest.approx(size[0] * size[1], rel=0.15)
    assert taken.mean_height == pytest.approx(h, abs=0.001)
    assert taken.max_height == pytest.approx(h, abs=0.001)
    np.testing.assert_allclose(
        taken.bbox_P, [[old[0] - 0.03, old[1] - 0.02], [old[0] + 0.03, old[1] + 0.02]], atol=0.004
    )
    np.testing.assert_allclose(taken.top_centroid_W(plane.T_W_P)[2], h, atol=0.001)
    assert taken.top_height == pytest.approx(h, abs=0.001)
    assert taken.volume == pytest.approx(size[0] * size[1] * h, rel=0.15)


def test_difference_of_maps_with_different_extents_uses_the_overlap():
    rng = np.random.default_rng(6)
    table = _table(rng, noise=0.0)
    old, size = np.array([0.0, 0.0]), (0.05, 0.05)
    before = np.vstack([_remove_footprint(table, old, size), _box_top(old, size, 0.03)])
    plane = fit_table_plane(before, rng=0)
    m_before = elevation_map(before, plane, cell=0.003)  # bounds from the points
    m_after = elevation_map(table[np.abs(table[:, 0]) < 0.2], plane, cell=0.003)
    assert m_before.shape != m_after.shape
    (region,) = difference_regions(m_before, m_after)
    assert region.kind == "taken"
    np.testing.assert_allclose(region.centroid_W, [0.0, 0.0, 0.0], atol=0.0015)


def test_no_change_gives_no_region_and_a_warning():
    rng = np.random.default_rng(7)
    pts = _table(rng)
    plane = fit_table_plane(pts, rng=0)
    emap = elevation_map(pts, plane)
    regions = difference_regions(emap, emap)
    assert regions == ()
    region, warnings = largest_region(regions, "taken")
    assert region is None
    assert len(warnings) == 1 and "no 'taken' region" in warnings[0]


def test_small_changes_are_dropped():
    rng = np.random.default_rng(8)
    table = _table(rng, noise=0.0)
    speck = _box_top((0.0, 0.0), (0.009, 0.009), 0.02)  # about 9 cells < min_cells
    plane = fit_table_plane(table, rng=0)
    bounds = (-0.3, -0.2, 0.3, 0.2)
    m_b = elevation_map(np.vstack([table, speck]), plane, bounds=bounds)
    m_a = elevation_map(table, plane, bounds=bounds)
    assert difference_regions(m_b, m_a, min_cells=20) == ()
    assert len(difference_regions(m_b, m_a, min_cells=4)) == 1


def test_thin_tall_change_is_kept_by_its_volume():
    # A key standing upright covers a single row of cells: too few for min_cells, but the
    # volume it takes away is far above noise.
    rng = np.random.default_rng(9)
    table = _table(rng, noise=0.0)
    key = _box_top((0.0, 0.0015), (0.03, 0.002), 0.055, step=0.001)  # one row of 3 mm cells
    plane = fit_table_plane(table, rng=0)
    bounds = (-0.3, -0.2, 0.3, 0.2)
    m_b = elevation_map(np.vstack([table, key]), plane, bounds=bounds)
    m_a = elevation_map(table, plane, bounds=bounds)
    assert difference_regions(m_b, m_a, min_cells=20) == ()
    (region,) = difference_regions(m_b, m_a, min_cells=20, min_volume=2e-6)
    assert region.kind == "taken" and 4 <= region.n_cells < 20
    assert region.top_height == pytest.approx(0.055, abs=0.001)
    assert region.volume > 2e-6
    # a speck of the same cells but 6 mm high stays noise
    speck = _box_top((0.0, 0.0015), (0.03, 0.002), 0.006, step=0.001)
    m_s = elevation_map(np.vstack([table, speck]), plane, bounds=bounds)
    assert difference_regions(m_s, m_a, min_cells=20, min_volume=2e-6) == ()


def test_height_under_is_what_the_taken_object_stood_on():
    rng = np.random.default_rng(11)
    table = _table(rng, noise=0.0)
    jar = _box_top((0.05, 0.0), (0.04, 0.04), 0.095)  # stays
    cap = _box_top((0.05, 0.0), (0.04, 0.04), 0.12)  # taken off the jar
    block = _box_top((-0.1, 0.0), (0.03, 0.03), 0.04)  # taken off the table
    plane = fit_table_plane(table, rng=0)
    bounds = (-0.3, -0.2, 0.3, 0.2)
    m_a = elevation_map(np.vstack([table, jar]), plane, bounds=bounds)
    assert height_under(cap, m_a) == pytest.approx(0.095, abs=1e-9)
    assert height_under(block, m_a) == pytest.approx(0.0, abs=1e-9)
    assert height_under(cap + [5.0, 0.0, 0.0], m_a) is None  # off the map


def test_vanished_points_are_those_of_the_moved_object():
    rng = np.random.default_rng(10)
    table = _table(rng, noise=0.0)
    holder = _box_top((0.05, 0.0), (0.04, 0.04), 0.02)  # stays
    key = _box_top((0.05, 0.0), (0.02, 0.02), 0.05)  # taken from the holder
    plane = fit_table_plane(table, rng=0)
    bounds = (-0.3, -0.2, 0.3, 0.2)
    before = np.vstack([table, holder, key])
    m_a = elevation_map(np.vstack([table, holder]), plane, bounds=bounds)
    gone = vanished_points(before, m_a, threshold=0.005)
    n_t, n_h = len(table), len(holder)
    assert not gone[: n_t + n_h].any()
    assert gone[n_t + n_h :].all()
    region = difference_regions(elevation_map(before, plane, bounds=bounds), m_a)[0]
    np.testing.assert_array_equal(vanished_points(before, m_a, 0.005, region), gone)
    far = Region(
        region.kind, 1, 0.0, region.centroid_W, 0.0, 0.0, np.array([[0.2, 0.1], [0.25, 0.15]])
    )
    assert not vanished_points(before, m_a, 0.005, far).any()
    with pytest.raises(GrasptraceError, match="threshold"):
        vanished_points(before, m_a, 0.0)
    with pytest.raises(GrasptraceError, match=r"\(m, 3\)"):
        vanished_points(before[:, :2], m_a)


def test_free_space_violation_counts_the_cells_seen_below_the_surface():
    rng = np.random.default_rng(11)
    table = _table(rng, noise=0.0)
    box = _box_top((0.05, 0.0), (0.03, 0.03), 0.02)
    plane = fit_table_plane(table, rng=0)
    m = elevation_map(np.vstack([_remove_footprint(table, (0.05, 0.0), (0.03, 0.03)), box]),
                      plane, bounds=(-0.3, -0.2, 0.3, 0.2))  # fmt: skip
    # the box's own top: seen, not through
    assert free_space_violation(m, box) == 0.0
    # the same face 3 cm higher: every cell saw 3 cm lower
    assert free_space_violation(m, box + [0.0, 0.0, 0.03]) == 1.0
    assert free_space_violation(m, box + [0.0, 0.0, 0.004]) == 0.0  # within the tolerance
    # half over the box, half over the bare table at the box's height: half seen through
    half = _box_top((0.05, 0.0), (0.06, 0.03), 0.02)
    assert free_space_violation(m, half) == pytest.approx(0.5, abs=0.05)
    # off the map: no evidence
    assert free_space_violation(m, box + [1.0, 0.0, 0.0]) == 0.0
    with pytest.raises(GrasptraceError, match="tolerance"):
        free_space_violation(m, box, 0.0)
    with pytest.raises(GrasptraceError, match=r"\(m, 3\)"):
        free_space_violation(m, box[:, :2])


def test_mismatched_maps_raise():
    rng = np.random.default_rng(9)
    pts = _table(rng)
    plane = fit_table_plane(pts, rng=0)
    other = fit_table_plane(pts + [0.0, 0.0, 0.01], rng=0)
    with pytest.raises(GridMismatchError, match="cell"):
        difference_regions(elevation_map(pts, plane, 0.003), elevation_map(pts, plane, 0.004))
    with pytest.raises(GridMismatchError, match="same table plane"):
        difference_regions(elevation_map(pts, plane), elevation_map(pts, other))
    with pytest.raises(GrasptraceError, match="kind"):
        largest_region((), "moved")


def test_pieces_a_few_cells_apart_join_into_one_region():
    # The top edge of a blade seen edge-on shows as pieces with gaps of a few cells.
    rng = np.random.default_rng(10)
    table = _table(rng, noise=0.0)
    pieces = [
        _box_top((x, 0.0015), (0.005, 0.002), 0.055, step=0.001) for x in (-0.015, 0.0, 0.015)
    ]
    plane = fit_table_plane(table, rng=0)
    bounds = (-0.3, -0.2, 0.3, 0.2)
    m_b = elevation_map(np.vstack([table, *pieces]), plane, bounds=bounds)
    m_a = elevation_map(table, plane, bounds=bounds)
    apart = difference_regions(m_b, m_a, min_cells=1)
    assert len(apart) == 3
    (joined,) = difference_regions(m_b, m_a, min_cells=1, join_gap=0.01)
    assert joined.n_cells == sum(r.n_cells for r in apart)
    assert joined.volume == pytest.approx(sum(r.volume for r in apart))
    assert joined.centroid_W[0] == pytest.approx(0.0, abs=0.002)
    # each piece alone is below the volume bound, together they are kept
    assert difference_regions(m_b, m_a, min_cells=20, min_volume=2e-6) == ()
    assert len(difference_regions(m_b, m_a, min_cells=20, min_volume=2e-6, join_gap=0.01)) == 1
    with pytest.raises(GrasptraceError, match="join_gap"):
        difference_regions(m_b, m_a, join_gap=-1.0)
