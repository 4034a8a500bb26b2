"""Decoding model outputs into lane graphs: every query with its existence, every ordered pair with its edge.

Every model (Ours, STSU, STETR) returns the same outputs: ``existence_logits`` (B, Q, 3),
``control_points`` (B, Q, 3, 2) in STSU's normalised BEV of the target grid and ``edge_logits``
(B, Q, Q). Decisions (thresholds) are left to the reader of the graph (:meth:`LaneGraph.decided`).
"""

from __future__ import annotations

import numpy as np

from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.graph.lane_graph import LaneGraph


def outputs_to_lane_graphs(outputs: dict, grid: BEVGrid = TARGET_GRID, sample_ids: list[str] | None = None) -> list[LaneGraph]:
    """Model outputs (batch) → one LaneGraph per sample: every query with its existence probability
    and every ordered pair of queries with its edge probability (metres, cam-ground BEV)."""
    prob = outputs["existence_logits"].softmax(-1)[..., 0].detach().cpu().double().numpy()  # (B, Q)
    cp = outputs["control_points"].detach().cpu().double().numpy()  # (B, Q, 3, 2) normalised
    edges = outputs["edge_logits"].sigmoid().detach().cpu().double().numpy()  # (B, Q, Q)
    graphs = []
    for k in range(prob.shape[0]):
        q = prob.shape[1]
        ii, jj = np.meshgrid(np.arange(q), np.arange(q), indexing="ij")
        graphs.append(LaneGraph(grid.metric_from_normalized(cp[k]), prob[k], np.stack([ii.ravel(), jj.ravel()], 1),
                                edges[k].ravel(), sample_id=sample_ids[k] if sample_ids else ""))
    return graphs
