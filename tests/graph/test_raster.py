"""Rasterising lane graphs into the BEV grid: the cells along a lane, nothing else, clipped at the grid's edges."""

import numpy as np

from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.graph.raster import rasterize_centerlines, rasterize_lane_areas

GRID = BEVGrid((-5.0, 5.0), (0.0, 10.0), 1.0)  # 10 × 10 cells; cell (row, col) centre: x = col − 4.5, z = 9.5 − row


def straight(p0, p1):
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    return [p0, (p0 + p1) / 2, p1]


def test_a_straight_lane_marks_the_cells_along_it():
    # Forward along the centre of column 5 (x = 0.5), from the centre of row 8 (z = 1.5) to row 1 (z = 8.5).
    mask = rasterize_centerlines(LaneGraph(np.array([straight((0.5, 1.5), (0.5, 8.5))])), GRID, width_cells=1)
    assert mask.shape == GRID.shape and mask.dtype == np.uint8
    expected = np.zeros(GRID.shape, np.uint8)
    expected[1:9, 5] = 1
    np.testing.assert_array_equal(mask, expected)
    # Across, along row 4 (z = 5.5), from column 1 to column 7: the row, not a column (x/z or row order swapped).
    mask = rasterize_centerlines(LaneGraph(np.array([straight((-3.5, 5.5), (2.5, 5.5))])), GRID, width_cells=1)
    expected = np.zeros(GRID.shape, np.uint8)
    expected[4, 1:8] = 1
    np.testing.assert_array_equal(mask, expected)


def test_a_diagonal_lane_and_a_curve_follow_their_bezier():
    # Corner to corner, near (bottom-left) to far (top-right): row 9 col 0 … row 0 col 9.
    mask = rasterize_centerlines(LaneGraph(np.array([straight((-4.5, 0.5), (4.5, 9.5))])), GRID, width_cells=1)
    np.testing.assert_array_equal(mask, np.flipud(np.eye(10, dtype=np.uint8)))
    # A bent lane: every sampled point of its Bezier falls in a marked cell, and the middle control point
    # (off the curve) does not.
    bend = LaneGraph(np.array([[[-3.5, 1.5], [4.5, 5.5], [-3.5, 8.5]]]))
    mask = rasterize_centerlines(bend, GRID, width_cells=1)
    cells = np.round(GRID.cell_from_metric(bend.sample_points(200)[0])).astype(int)  # (col, row)
    assert mask[cells[:, 1], cells[:, 0]].all()
    col, row = np.round(GRID.cell_from_metric(np.array([4.5, 5.5]))).astype(int)
    assert mask[row, col] == 0


def test_the_default_width_covers_the_lane_and_its_neighbours_only():
    mask = rasterize_centerlines(LaneGraph(np.array([straight((0.5, 1.5), (0.5, 8.5))])), GRID)
    assert mask[1:9, 5].all()
    assert mask[:, :3].sum() == 0 and mask[:, 8:].sum() == 0  # nothing far from the lane


def test_an_empty_graph_gives_zeros():
    mask = rasterize_centerlines(LaneGraph.empty(), GRID)
    assert mask.shape == GRID.shape and mask.dtype == np.uint8 and not mask.any()
    assert not rasterize_lane_areas(LaneGraph.empty(), TARGET_GRID).any()
    assert rasterize_lane_areas(LaneGraph.empty(), TARGET_GRID).shape == (196, 200)


def test_lanes_leaving_the_grid_are_clipped_and_lanes_outside_draw_nothing():
    # From 15 m left of the grid to 15 m right of it along row 4: the whole row, no error, nothing wraps around.
    mask = rasterize_centerlines(LaneGraph(np.array([straight((-20.0, 5.5), (20.0, 5.5))])), GRID, width_cells=1)
    expected = np.zeros(GRID.shape, np.uint8)
    expected[4] = 1
    np.testing.assert_array_equal(mask, expected)
    # Behind the camera up to the middle of the grid: only the part inside is drawn.
    mask = rasterize_centerlines(LaneGraph(np.array([straight((0.5, -30.0), (0.5, 5.5))])), GRID, width_cells=1)
    expected = np.zeros(GRID.shape, np.uint8)
    expected[4:, 5] = 1
    np.testing.assert_array_equal(mask, expected)
    outside = LaneGraph(np.array([straight((8.0, 1.0), (12.0, 9.0)), straight((-3.0, 12.0), (3.0, 30.0))]))
    assert not rasterize_centerlines(outside, GRID).any()


def test_several_lanes_are_all_drawn():
    two = LaneGraph(np.array([straight((-3.5, 1.5), (-3.5, 8.5)), straight((2.5, 8.5), (2.5, 1.5))]))
    mask = rasterize_centerlines(two, GRID, width_cells=1)
    assert mask[1:9, 1].all() and mask[1:9, 7].all() and mask.sum() == 16


def test_lane_areas_are_about_one_lane_wide_on_the_target_grid():
    lane = LaneGraph(np.array([straight((0.125, 5.0), (0.125, 45.0))]))  # along a column centre of the target grid
    area = rasterize_lane_areas(lane, TARGET_GRID)
    cells = 3.5 / TARGET_GRID.resolution_m  # 14
    widths = area[20:170].sum(axis=1)  # rows well inside the lane's length
    assert (np.abs(widths - cells) <= 1).all(), set(widths.tolist())
    wider = rasterize_lane_areas(lane, TARGET_GRID, lane_width_m=7.0)[20:170].sum(axis=1)
    assert (np.abs(wider - 28) <= 1).all()
