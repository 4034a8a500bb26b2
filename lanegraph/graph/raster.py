"""Rasterising a lane graph into a BEV grid (an auxiliary training target, and for statistics)."""

from __future__ import annotations

import cv2
import numpy as np

from lanegraph.geometry.bev_grid import BEVGrid
from lanegraph.graph.lane_graph import LaneGraph


def rasterize_centerlines(graph: LaneGraph, grid: BEVGrid, width_cells: int = 2, n_points: int = 100) -> np.ndarray:
    """(Y, X) uint8 mask, 1 on the centerlines of ``graph`` (its Bezier curves) drawn ``width_cells`` wide."""
    mask = np.zeros(grid.shape, np.uint8)
    if len(graph) == 0:
        return mask
    cells = grid.cell_from_metric(graph.sample_points(n_points))  # (N, P, 2) continuous (col, row)
    pts = np.round(cells * 16).astype(np.int32)
    cv2.polylines(mask, list(pts), False, 1, width_cells, cv2.LINE_8, 4)
    return mask


def rasterize_lane_areas(graph: LaneGraph, grid: BEVGrid, lane_width_m: float = 3.5, n_points: int = 100) -> np.ndarray:
    """(Y, X) uint8 mask of the lanes' area (centerlines drawn one lane wide): the "labelled target area"."""
    return rasterize_centerlines(graph, grid, max(int(round(lane_width_m / grid.resolution_m)), 1), n_points)
