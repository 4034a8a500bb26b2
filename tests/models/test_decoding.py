"""Model outputs → lane graphs: metres through the target grid, existence from the softmax, every ordered pair once."""

import numpy as np
import pytest
import torch
from tiny_ours import batch, tiny_model

from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.models.decoding import outputs_to_lane_graphs


def test_outputs_become_lane_graphs_in_metres():
    model = tiny_model().eval()
    b = batch(0, 0, n=2)
    with torch.no_grad():
        graphs = outputs_to_lane_graphs(model(b.images, b.K, b.cam_from_ref_ground), sample_ids=b.sample_id)
    assert [g.sample_id for g in graphs] == b.sample_id
    g = graphs[0]
    assert len(g) == 10 and len(g.edges) == 100
    assert (g.control_points[..., 0] >= -25).all() and (g.control_points[..., 0] <= 25).all()
    # Existence is the softmax's lane channel: the graph's scores are exactly that, not a rescaled logit.
    with torch.no_grad():
        out = model(b.images, b.K, b.cam_from_ref_ground)
    np.testing.assert_allclose(g.scores, out["existence_logits"][0].softmax(-1)[:, 0].double().numpy(), atol=1e-6)


def hand_outputs():
    """Two samples of three queries, every value chosen so that a mix-up of axes or samples shows."""
    cp = torch.tensor([
        [[[0.5, 0.0], [0.0, 1.0], [1.0, 0.5]],  # top centre, bottom-left corner, right edge halfway
         [[0.25, 0.75], [0.5, 0.5], [0.75, 0.25]],
         [[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]]],
        [[[1.0, 1.0], [0.0, 0.0], [0.5, 0.5]],
         [[0.2, 0.2], [0.2, 0.2], [0.2, 0.2]],
         [[0.9, 0.1], [0.8, 0.2], [0.7, 0.3]]],
    ])
    existence = torch.tensor([[[2.0, 0.0, -1.0], [0.0, 3.0, 0.0], [1.0, 1.0, 1.0]],
                              [[-2.0, 1.0, 0.5], [4.0, 0.0, 0.0], [0.0, 0.0, 5.0]]])
    edges = torch.arange(18, dtype=torch.float32).reshape(2, 3, 3) / 3.0 - 3.0  # all different, asymmetric
    return {"existence_logits": existence, "control_points": cp, "edge_logits": edges}


def test_hand_built_outputs_decode_to_metres_of_the_target_grid():
    graphs = outputs_to_lane_graphs(hand_outputs())
    # x = −25 + 50·x_n, z = 50 − 49·y_n.
    np.testing.assert_allclose(graphs[0].control_points[0], [[0.0, 50.0], [-25.0, 1.0], [25.0, 25.5]], atol=1e-12)
    np.testing.assert_allclose(graphs[0].control_points[1], [[-12.5, 13.25], [0.0, 25.5], [12.5, 37.75]], atol=1e-12)
    np.testing.assert_allclose(graphs[1].control_points[0], [[25.0, 1.0], [-25.0, 50.0], [0.0, 25.5]], atol=1e-12)
    np.testing.assert_allclose(graphs[1].control_points, TARGET_GRID.metric_from_normalized(
        hand_outputs()["control_points"][1].double().numpy()), atol=1e-12)
    # Another grid is honoured.
    small = BEVGrid((-10.0, 10.0), (0.0, 20.0), 0.5)
    np.testing.assert_allclose(outputs_to_lane_graphs(hand_outputs(), grid=small)[0].control_points[0],
                               [[0.0, 20.0], [-10.0, 0.0], [10.0, 10.0]], atol=1e-12)


def test_existence_is_the_lane_channel_of_the_softmax():
    out = hand_outputs()
    graphs = outputs_to_lane_graphs(out)
    e = out["existence_logits"].double()
    for k, g in enumerate(graphs):
        expected = torch.exp(e[k, :, 0]) / torch.exp(e[k]).sum(-1)
        np.testing.assert_allclose(g.scores, expected.numpy(), atol=1e-7)
    assert graphs[0].scores[0] == pytest.approx(np.exp(2) / (np.exp(2) + 1 + np.exp(-1)), abs=1e-7)
    assert graphs[0].scores[2] == pytest.approx(1 / 3, abs=1e-7)


def test_every_ordered_pair_appears_once_with_the_sigmoid_of_its_logit():
    out = hand_outputs()
    for k, g in enumerate(outputs_to_lane_graphs(out)):
        pairs = [tuple(e) for e in g.edges.tolist()]
        assert len(pairs) == 9 and sorted(pairs) == [(i, j) for i in range(3) for j in range(3)]  # self-pairs too
        logits = out["edge_logits"][k].double()
        for (i, j), p in zip(pairs, g.edge_scores):
            assert p == pytest.approx(float(torch.sigmoid(logits[i, j])), abs=1e-7), (k, i, j)
        # Edge i → j is logit[i, j], not logit[j, i]: the adjacency is the (asymmetric) logits above a level.
        level = float(logits.flatten().sort().values[4:6].mean())
        np.testing.assert_array_equal(g.adjacency(float(torch.sigmoid(torch.tensor(level)))), (logits > level).numpy())


def test_sample_ids_are_carried_and_a_batch_decodes_each_sample_on_its_own():
    out = hand_outputs()
    graphs = outputs_to_lane_graphs(out, sample_ids=["road/000010", "road/000020"])
    assert [g.sample_id for g in graphs] == ["road/000010", "road/000020"]
    assert [g.sample_id for g in outputs_to_lane_graphs(out)] == ["", ""]
    for k in range(2):
        alone = outputs_to_lane_graphs({key: v[k:k + 1] for key, v in out.items()}, sample_ids=[f"alone/{k}"])
        assert len(alone) == 1
        np.testing.assert_array_equal(alone[0].control_points, graphs[k].control_points)
        np.testing.assert_array_equal(alone[0].scores, graphs[k].scores)
        np.testing.assert_array_equal(alone[0].edges, graphs[k].edges)
        np.testing.assert_array_equal(alone[0].edge_scores, graphs[k].edge_scores)
    assert not np.allclose(graphs[0].control_points, graphs[1].control_points)


def test_outputs_that_need_gradients_or_other_dtypes_decode_too():
    out = {k: v.clone().requires_grad_(True) if k != "edge_logits" else v.half() for k, v in hand_outputs().items()}
    g = outputs_to_lane_graphs(out)[0]
    assert g.control_points.dtype == np.float64 and g.scores.dtype == np.float64
    np.testing.assert_allclose(g.control_points[0, 0], [0.0, 50.0], atol=1e-12)
