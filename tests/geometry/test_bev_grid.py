import numpy as np
import pytest

from lanegraph.errors import InputError
from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid, default_fov_grid


def test_target_grid_is_the_papers():
    assert TARGET_GRID.shape == (196, 200)


def test_metric_cell_round_trip_and_orientation():
    g = TARGET_GRID
    rng = np.random.default_rng(0)
    pts = np.stack([rng.uniform(-25, 25, 50), rng.uniform(1, 50, 50)], axis=1)
    np.testing.assert_allclose(g.metric_from_cell(g.cell_from_metric(pts)), pts, atol=1e-12)
    # Row 0 is far, column 0 is left; cell centres are at integer coordinates.
    np.testing.assert_allclose(g.cell_from_metric([[-25 + 0.125, 50 - 0.125]]), [[0, 0]])
    np.testing.assert_allclose(g.cell_from_metric([[25 - 0.125, 1 + 0.125]]), [[199, 195]])
    centers = g.cell_centers()
    assert centers.shape == (196, 200, 2)
    np.testing.assert_allclose(centers[0, 0], [-24.875, 49.875])


def test_normalized_frame_is_stsus():
    g = TARGET_GRID
    np.testing.assert_allclose(g.normalized_from_metric([[-25, 50], [25, 1], [0, 25.5]]), [[0, 0], [1, 1], [0.5, 0.5]])
    pts = np.array([[3.0, 12.0]])
    np.testing.assert_allclose(g.metric_from_normalized(g.normalized_from_metric(pts)), pts)


def test_fov_grid_contains_target():
    fov = default_fov_grid()
    assert fov.resolution_m == TARGET_GRID.resolution_m
    assert fov.x_range_m[0] < -25 and fov.x_range_m[1] > 25 and fov.z_range_m[0] <= 1 and fov.z_range_m[1] > 50
    assert fov.contains(TARGET_GRID.cell_centers()).all()


def test_dict_round_trip_and_bad_grids():
    assert BEVGrid.from_dict(TARGET_GRID.to_dict()) == TARGET_GRID
    with pytest.raises(InputError, match="whole number"):
        BEVGrid((-1, 1), (0, 1), 0.3)
    with pytest.raises(InputError):
        BEVGrid((1, -1), (0, 1), 0.25)
    with pytest.raises(InputError, match="keys"):
        BEVGrid.from_dict({"x_range_m": [-1, 1]})
