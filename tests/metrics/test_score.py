"""Scoring over samples matched by id: missing predictions, refused ids, the strict variant, per-sequence counters."""

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from lanegraph.errors import InputError
from lanegraph.experiments.speed import random_lane_graphs
from lanegraph.graph.files import write_lane_graphs
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.metrics.score import score_graphs, sequence_of
from lanegraph.metrics.strict import StrictMetrics
from lanegraph.metrics.stsu import STSUMetrics

KEYS = ("M-F", "Detect", "C-F", "mean_precision", "mean_recall", "C-P", "C-R", "samples", "gt_lanes")


def test_score_command(tmp_path):
    gts, preds = random_lane_graphs(6, lanes=5, seed=1)
    write_lane_graphs(tmp_path / "gt.jsonl", gts)
    write_lane_graphs(tmp_path / "pred.jsonl", preds[:5])  # the last sample has no prediction
    res = subprocess.run([sys.executable, "-m", "lanegraph", "score", "--gt", str(tmp_path / "gt.jsonl"), "--pred",
                          str(tmp_path / "pred.jsonl"), "--json"], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    expected = score_graphs(gts, preds[:5])
    for key in ("M-F", "Detect", "C-F", "mean_precision", "mean_recall", "C-P", "C-R"):
        assert out[key] == pytest.approx(expected[key], abs=1e-12)
    assert out["missing_predictions"] == 1 and "no prediction" in res.stderr
    # A predicted sample that the ground truth does not have is an error, in one line.
    write_lane_graphs(tmp_path / "extra.jsonl", preds[:1] + [LaneGraph.empty("nowhere/000001")])
    res = subprocess.run([sys.executable, "-m", "lanegraph", "score", "--gt", str(tmp_path / "gt.jsonl"), "--pred",
                          str(tmp_path / "extra.jsonl")], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and res.stderr.strip().count("\n") == 0 and "nowhere/000001" in res.stderr


def test_per_sequence_counters_add_up_to_the_whole():
    import dataclasses

    from lanegraph.metrics.stsu import summarize_counters

    gts, preds = random_lane_graphs(9, lanes=5, seed=4)
    name = lambda graphs: [dataclasses.replace(g, sample_id=f"s{k % 3}/{k}") for k, g in enumerate(graphs)]
    out = score_graphs(name(gts), name(preds)[:8], per_sequence=True)  # the last sample predicts nothing
    assert sorted(out["per_sequence"]) == ["s0", "s1", "s2"]
    total = summarize_counters(np.sum([c for c in out["per_sequence"].values()], axis=0))
    for key in ("M-F", "Detect", "C-F", "mean_precision", "mean_recall", "C-P", "C-R", "samples", "gt_lanes"):
        assert total[key] == pytest.approx(out[key], abs=1e-12), key
    assert "per_sequence" not in score_graphs(gts, preds)
    with pytest.raises(ValueError, match="counters"):
        summarize_counters([1.0, 2.0])


def test_sequence_of_is_the_id_up_to_the_last_slash():
    assert sequence_of("corridor_03/000120") == "corridor_03"
    assert sequence_of("av2/log-7/15.5") == "av2/log-7"  # folders in the sequence name stay
    assert sequence_of("lonely") == "lonely"


def test_a_missing_prediction_scores_as_an_empty_one():
    gts, preds = random_lane_graphs(5, lanes=4, seed=2)
    without = score_graphs(gts, preds[:2] + preds[3:])
    with_empty = score_graphs(gts, preds[:2] + [LaneGraph.empty(gts[2].sample_id)] + preds[3:])
    assert without["missing_predictions"] == 1 and with_empty["missing_predictions"] == 0
    for key in KEYS:
        assert without[key] == pytest.approx(with_empty[key], abs=1e-12), key
        assert without["strict"][key] == pytest.approx(with_empty["strict"][key], abs=1e-12), key
    # The missing sample's lanes are still counted (as misses), it is not skipped.
    assert without["gt_lanes"] == sum(len(g) for g in gts) and without["samples"] == 5
    assert without["mean_recall"] < score_graphs(gts, preds)["mean_recall"]


def test_samples_are_matched_by_id_not_by_position():
    gts, preds = random_lane_graphs(6, lanes=5, seed=3)
    in_order = score_graphs(gts, preds)
    shuffled = score_graphs(gts, [preds[k] for k in (4, 1, 5, 0, 3, 2)])
    for key in KEYS:
        assert shuffled[key] == pytest.approx(in_order[key], abs=1e-12), key
    # And the pooled numbers are those of STSUMetrics and StrictMetrics fed the matched pairs.
    stsu, strict = STSUMetrics(), StrictMetrics()
    for g, p in zip(gts, preds):
        stsu.update(p, g)
        strict.update(p, g)
    for key in KEYS:
        assert in_order[key] == pytest.approx(stsu.compute()[key], abs=1e-12), key
        assert in_order["strict"][key] == pytest.approx(strict.compute()[key], abs=1e-12), key


def test_the_thresholds_reach_both_variants():
    gts, preds = random_lane_graphs(4, lanes=5, seed=5)
    lax, tight = score_graphs(gts, preds, exist_thresh=0.0), score_graphs(gts, preds, exist_thresh=0.99)
    assert tight["Detect"] < lax["Detect"] and tight["strict"]["Detect"] < lax["strict"]["Detect"]
    no_edges = score_graphs(gts, preds, assoc_thresh=1.0)  # no edge probability is above 1
    assert no_edges["C-P"] == 0 and no_edges["strict"]["C-P"] == 0
    assert score_graphs(gts, preds, assoc_thresh=0.0)["C-P"] > 0


def test_duplicate_ids_are_refused_naming_the_source():
    gts, preds = random_lane_graphs(3, lanes=3, seed=6)
    with pytest.raises(InputError, match=r"^runs/pred\.jsonl: sample_id 'bench/000001' appears twice"):
        score_graphs(gts, preds + [preds[1]], pred_source="runs/pred.jsonl")
    with pytest.raises(InputError, match=r"^data/gt\.jsonl: sample_id 'bench/000000' appears twice"):
        score_graphs([gts[0]] + gts, preds, gt_source="data/gt.jsonl")


def test_unknown_ids_are_refused_naming_both_sources_and_counting_the_rest():
    gts, preds = random_lane_graphs(3, lanes=3, seed=7)
    one = [dataclasses.replace(preds[0], sample_id="elsewhere/1")]
    with pytest.raises(InputError, match=r"^P: sample_id 'elsewhere/1' is not in G$"):
        score_graphs(gts, preds + one, gt_source="G", pred_source="P")
    three = [dataclasses.replace(preds[0], sample_id=f"elsewhere/{k}") for k in range(3)]
    with pytest.raises(InputError, match=r"'elsewhere/0' is not in GT \(and 2 more\)"):
        score_graphs(gts, preds + three)


def test_edges_and_sequence_means_are_carried():
    from lanegraph.metrics.edges import EdgeMetrics, summarize_edge_counters
    from lanegraph.metrics.stsu import summarize_counters

    gts, preds = random_lane_graphs(9, lanes=5, seed=8)
    name = lambda graphs: [dataclasses.replace(g, sample_id=f"s{k % 3}/{k}") for k, g in enumerate(graphs)]
    gts, preds = name(gts), name(preds)
    out = score_graphs(gts, preds[:8], assoc_thresh=0.3, per_sequence=True)
    edges = EdgeMetrics(assoc_thresh=0.3)
    for g, p in zip(gts, preds[:8] + [LaneGraph.empty(gts[8].sample_id)]):
        edges.update(p, g)
    assert {k: out["edges"][k] for k in edges.compute()} == edges.compute() and out["edges"]["tp"] > 0
    assert sorted(out["per_sequence_edges"]) == ["s0", "s1", "s2"]
    assert np.sum(list(out["per_sequence_edges"].values()), axis=0).tolist() == edges.counters()
    # Each sequence's own metrics, averaged (not the pooled numbers).
    own = [summarize_counters(c) for c in out["per_sequence"].values()]
    own_edges = [summarize_edge_counters(c) for c in out["per_sequence_edges"].values()]
    mean = out["sequence_mean"]
    assert set(mean) == {"M-F", "Detect", "C-F", "C-F (edges)", "edge AP"}
    for key in ("M-F", "Detect", "C-F"):
        assert mean[key] == pytest.approx(np.mean([m[key] for m in own]), abs=1e-12), key
    assert mean["C-F (edges)"] == pytest.approx(np.mean([m["C-F"] for m in own_edges]), abs=1e-12)
    assert mean["M-F"] != pytest.approx(out["M-F"], abs=1e-9)  # the per-sequence mean is another number
    # Computed without per_sequence as well, and the same.
    plain = score_graphs(gts, preds[:8], assoc_thresh=0.3)
    assert plain["sequence_mean"] == mean and plain["edges"] == out["edges"]
    assert "per_sequence_edges" not in plain


def _lanes(n: int, sample_id: str) -> LaneGraph:
    """n parallel lanes 10 cm apart, no edges."""
    x = np.arange(n) * 0.1 - 20.0
    cp = np.stack([np.stack([x, np.full(n, z)], axis=1) for z in (5.0, 15.0, 25.0)], axis=1)
    return LaneGraph(cp, sample_id=sample_id)


def test_a_sample_above_the_lane_limit_is_refused_before_anything_is_scored(monkeypatch):
    """100,000 lanes (a P × G or P × P matrix of them would be tens of GB): one line naming the file, the
    sample and the limit, and no metric has started on any sample."""
    from lanegraph.metrics.definitions import MAX_LANES_PER_SAMPLE

    gts, preds = random_lane_graphs(3, lanes=4, seed=9)
    huge = _lanes(100_000, gts[2].sample_id)
    for metric in (STSUMetrics, StrictMetrics):
        monkeypatch.setattr(metric, "update", lambda *a: pytest.fail("scored before the limit was checked"))
    with pytest.raises(InputError) as e:
        score_graphs(gts[:2] + [huge], preds, gt_source="data/gt.jsonl")
    assert str(e.value) == ("data/gt.jsonl: sample 'bench/000002' has 100000 lanes, above the limit of "
                            f"{MAX_LANES_PER_SAMPLE} lanes per sample that the metrics score (docs/metrics.md)")
    with pytest.raises(InputError, match=r"^runs/p\.jsonl: sample 'bench/000001' has 501 lanes, above the limit"):
        score_graphs(gts, [preds[0], _lanes(MAX_LANES_PER_SAMPLE + 1, preds[1].sample_id)], pred_source="runs/p.jsonl")
    monkeypatch.undo()
    # The metrics themselves refuse too (the trainer's validation uses them directly), adding nothing.
    for metric in (STSUMetrics(), StrictMetrics()):
        before = metric.compute()
        with pytest.raises(InputError, match=r"^predictions: sample 'bench/000002' has 501 lanes"):
            metric.update(_lanes(MAX_LANES_PER_SAMPLE + 1, "bench/000002"), gts[0])
        with pytest.raises(InputError, match=r"^ground truth: sample 'x' has 501 lanes"):
            metric.update(preds[0], _lanes(MAX_LANES_PER_SAMPLE + 1, "x"))
        assert metric.compute() == before


def test_score_command_refuses_a_sample_above_the_limit_in_one_line(tmp_path):
    gts, preds = random_lane_graphs(2, lanes=4, seed=10)
    write_lane_graphs(tmp_path / "gt.jsonl", gts)
    write_lane_graphs(tmp_path / "pred.jsonl", [preds[0], _lanes(2500, preds[1].sample_id)])
    res = subprocess.run([sys.executable, "-m", "lanegraph", "score", "--gt", str(tmp_path / "gt.jsonl"), "--pred",
                          str(tmp_path / "pred.jsonl")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 2 and res.stderr.strip().count("\n") == 0, res.stderr
    assert f"{tmp_path / 'pred.jsonl'}: sample 'bench/000001' has 2500 lanes, above the limit of 500" in res.stderr


def test_scores_computed_in_small_blocks_are_those_of_one_block(monkeypatch):
    """Bounded memory changes no number: every metric, block by block down to one pair at a time, gives
    exactly (==) what one block of all pairs gives."""
    import lanegraph.metrics.definitions as definitions

    gts, preds = random_lane_graphs(6, lanes=12, seed=11, noise_m=0.3)
    # Ground truth with continuation chains too (a straight lane cut into pieces), so that C-F (edges) has runs.
    chain = np.array([lane for z in range(5, 45, 5) for lane in [[[0.0, z], [0.0, z + 2.5], [0.0, z + 5.0]]]])
    gts.append(LaneGraph(chain, edges=np.stack([np.arange(7), np.arange(1, 8)], 1), sample_id="chain/0"))
    whole = np.array([[[0.0, 5.0], [0.0, 25.0], [0.0, 45.0]], [[0.0, 20.0], [0.1, 25.0], [0.0, 30.0]]])
    preds.append(LaneGraph(np.concatenate([whole, chain[[1, 4]]]), np.full(4, 0.9), [[0, 1], [1, 2], [3, 0]],
                           [0.9, 0.9, 0.9], sample_id="chain/0"))
    monkeypatch.setattr(definitions, "PAIRS_PER_BLOCK", 10**6)
    one_block = score_graphs(gts, preds, per_sequence=True)
    assert one_block["edges"]["tp"] + one_block["edges"]["fp"] > 0
    for pairs in (1, 3, 40):
        monkeypatch.setattr(definitions, "PAIRS_PER_BLOCK", pairs)
        assert score_graphs(gts, preds, per_sequence=True) == one_block, pairs


def test_distances_shared_by_the_strict_and_edge_metrics_change_no_number(monkeypatch):
    """Each sample's matching distances are formed once for both variants: the numbers are exactly those of
    each metric forming its own, and distances of the wrong pairs are refused."""
    import lanegraph.metrics.definitions as definitions
    from lanegraph.metrics.definitions import kept_pair_distances
    from lanegraph.metrics.edges import EdgeMetrics

    gts, preds = random_lane_graphs(5, lanes=10, seed=3, noise_m=0.4)
    shared = score_graphs(gts, preds, per_sequence=True)
    monkeypatch.setattr(definitions, "SHARED_BLOCKS", 0)  # nothing held at once: every metric block by block
    assert score_graphs(gts, preds, per_sequence=True) == shared
    monkeypatch.undo()
    for metric in (StrictMetrics, EdgeMetrics):
        alone, given = metric(), metric()
        for g, p in zip(gts, preds):
            d = kept_pair_distances(p, g, 0.3, given.grid)
            assert d is not None and d[0].shape == (int((p.scores > 0.3).sum()), len(g), 100)
            alone.update(p, g)
            given.update(p, g, d)
        assert given.compute() == alone.compute()
        with pytest.raises(ValueError, match="kept predictions × ground-truth lanes"):
            metric().update(preds[0], gts[0], (d[0][:, :1], d[1][:, :1]))  # one lane's columns only
    assert kept_pair_distances(LaneGraph.empty("x/0"), gts[0], 0.3, StrictMetrics().grid) is None


def test_edge_ap_ceiling_and_bands_are_carried():
    """``edges`` gains AP (its ranking's counts) and the ceiling, the result ``by_distance``, the sequence
    means each sequence's own AP: the numbers of EdgeAP, EdgeCeiling and DistanceBandMetrics fed the
    matched pairs, JSON-ready; the existing keys stay."""
    from lanegraph.metrics.distance_bands import DistanceBandMetrics
    from lanegraph.metrics.edges import EdgeAP, EdgeCeiling, EdgeMetrics

    gts, preds = random_lane_graphs(9, lanes=5, seed=8)
    name = lambda graphs: [dataclasses.replace(g, sample_id=f"s{k % 3}/{k}") for k, g in enumerate(graphs)]
    gts, preds = name(gts), name(preds)
    out = score_graphs(gts, preds[:8], assoc_thresh=0.3, per_sequence=True)
    ap, ceiling, bands, edges = EdgeAP(), EdgeCeiling(), DistanceBandMetrics(assoc_thresh=0.3), EdgeMetrics(assoc_thresh=0.3)
    own = {}
    for g, p in zip(gts, preds[:8] + [LaneGraph.empty(gts[8].sample_id)]):
        for m in (ap, ceiling, bands, edges, own.setdefault(sequence_of(g.sample_id), EdgeAP())):
            m.update(p, g)
    r = ap.compute()
    assert set(out["edges"]) == {"C-F", "C-P", "C-R", "tp", "fp", "fn", "gt_edges", "samples", "AP", "ranking",
                                 "ceiling"}
    assert out["edges"]["AP"] == r["AP"] and 0 < r["AP"] < 1
    assert out["edges"]["ranking"] == {k: r[k] for k in ("pairs", "tp", "fp", "ignored")} and r["gt_edges"] == \
        out["edges"]["gt_edges"]
    assert out["edges"]["ceiling"] == ceiling.compute() and out["edges"]["ceiling"]["tp"] >= out["edges"]["tp"]
    assert out["by_distance"] == bands.compute() and list(out["by_distance"]) == ["0-15 m", "15-30 m", "30-50 m"]
    assert out["sequence_mean"]["edge AP"] == pytest.approx(np.mean([a.compute()["AP"] for a in own.values()]),
                                                           abs=1e-12)
    assert out["sequence_mean"]["edge AP"] != pytest.approx(out["edges"]["AP"], abs=1e-9)
    assert json.loads(json.dumps(out)) == out  # plain numbers only
    assert score_graphs([], [])["edges"]["AP"] == 0.0 and score_graphs([], [])["sequence_mean"]["edge AP"] == 0.0
