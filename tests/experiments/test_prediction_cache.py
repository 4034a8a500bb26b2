import numpy as np
import pytest

from lanegraph.errors import InputError
from lanegraph.experiments.prediction_cache import CachedSplit, cached_split, read_cache, write_cache
from lanegraph.graph.lane_graph import LaneGraph


def _graphs():
    rng = np.random.default_rng(0)
    pred = LaneGraph(rng.normal(0, 10, (3, 3, 2)), np.array([0.2, 0.5, 0.9]), np.array([[0, 1], [1, 2], [2, 2]]),
                     np.array([0.25, 0.75, 0.5]), "a/0")
    empty = LaneGraph.empty("a/1")
    truth = LaneGraph(rng.normal(0, 10, (2, 3, 2)), edges=np.array([[0, 1]]), sample_id="a/0")
    return [pred, empty], [truth, LaneGraph.empty("a/1")]


def test_round_trip(tmp_path):
    preds, truths = _graphs()
    write_cache(tmp_path / "c.npz", CachedSplit(preds, truths, 12.5))
    back = read_cache(tmp_path / "c.npz")
    assert back.eval_s == 12.5 and [g.sample_id for g in back.truths] == ["a/0", "a/1"]
    p = back.predictions[0]
    np.testing.assert_allclose(p.control_points, preds[0].control_points, rtol=1e-6)
    table = dict(zip(map(tuple, p.edges.tolist()), p.edge_scores))
    assert len(table) == 9 and table[(0, 1)] == pytest.approx(0.25) and table[(1, 0)] == 0.0  # every pair listed
    t = back.truths[0]
    assert t.edges.tolist() == [[0, 1]] and np.all(t.scores == 1)
    assert len(back.predictions[1]) == 0 and len(back.truths[1]) == 0


def test_cached_split_makes_once(tmp_path):
    preds, truths = _graphs()
    calls = []

    def make():
        calls.append(1)
        return CachedSplit(preds, truths)

    cached_split(tmp_path / "x.npz", make)
    cached_split(tmp_path / "x.npz", make)
    assert len(calls) == 1


def test_not_a_cache(tmp_path):
    (tmp_path / "bad.npz").write_bytes(b"nope")
    with pytest.raises(InputError, match="bad.npz"):
        read_cache(tmp_path / "bad.npz")
