"""C-F (edges): the worked cases of docs/metrics.md, each against STSU's C-F where the two differ."""

import numpy as np
import pytest

from lanegraph.errors import InputError
from lanegraph.experiments.speed import random_lane_graphs
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.metrics.edges import EdgeMetrics, EdgeOutcomes, summarize_edge_counters, super_lanes
from lanegraph.metrics.stsu import STSUMetrics


def lane(x0, z0, x1, z1):
    return [[x0, z0], [(x0 + x1) / 2, (z0 + z1) / 2], [x1, z1]]


# A 3-lane junction: A straight on into B, or left into C (A has two successors: no continuation).
JUNCTION = LaneGraph(np.array([lane(0, 5, 0, 25), lane(0, 25, 0, 45), [[0, 25], [0, 35], [-10, 40]]]),
                     edges=np.array([[0, 1], [0, 2]]))
EPS_F = 2 * (2 / 2.0001) ** 2 / (2 * 2 / 2.0001 + 0.001)  # C-F of a perfect score: tp / (tp + 1e-4) both ways


def pred(cp, edges=(), scores=None, edge_scores=None):
    cp = np.asarray(cp, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    return LaneGraph(cp, np.full(len(cp), 0.9) if scores is None else scores, edges,
                     np.full(len(edges), 0.9) if edge_scores is None else edge_scores)


def edges_of(*pairs, **kw):
    m = EdgeMetrics(**kw)
    for p, g in pairs:
        m.update(p, g)
    return m.compute()


def stsu_of(*pairs):
    m = STSUMetrics()
    for p, g in pairs:
        m.update(p, g)
    return m.compute()


def test_a_perfect_junction_scores_one():
    r = edges_of((pred(JUNCTION.control_points, [[0, 1], [0, 2]]), JUNCTION))
    assert (r["tp"], r["fp"], r["fn"], r["gt_edges"], r["samples"]) == (2, 0, 0, 2, 1)
    assert r["C-F"] == pytest.approx(EPS_F, abs=1e-12) and r["C-F"] > 0.999
    assert r["C-R"] == pytest.approx(2 / 2.0001)
    # A missed edge is an FN; the same super-edge found twice (a duplicate of A) counts once.
    r = edges_of((pred(JUNCTION.control_points[[0, 1, 2, 0]], [[0, 1], [3, 1]]), JUNCTION))
    assert (r["tp"], r["fp"], r["fn"]) == (1, 0, 1)


def test_linked_duplicates_of_one_lane_earn_nothing():
    one = LaneGraph(np.array([lane(0, 5, 0, 40)]))
    dup = pred([lane(0, 5, 0, 40), lane(0.3, 5, 0.3, 40)], [[0, 1], [1, 0]])
    r = edges_of((dup, one))
    assert (r["tp"], r["fp"], r["fn"]) == (0, 0, 0) and r["C-F"] == 0
    assert stsu_of((dup, one))["C-F"] > 0.999  # STSU: both same-lane pairs are TPs


def test_no_ground_truth_edges_stsu_near_one_edges_zero():
    # Three frames of two parallel lanes, no edges; each lane predicted twice, the copies linked.
    gt = LaneGraph(np.array([lane(0, 5, 0, 45), lane(3.5, 5, 3.5, 45)]))
    p = pred([lane(0, 5, 0, 45), lane(0.2, 5, 0.2, 45), lane(3.5, 5, 3.5, 45), lane(3.3, 6, 3.3, 45)],
             [[0, 1], [1, 0], [2, 3], [3, 2]])
    stsu = stsu_of(*[(p, gt)] * 3)
    assert stsu["C-F"] > 0.999 and stsu["C-P"] > 0.999  # 12 "correct" connections
    r = edges_of(*[(p, gt)] * 3)
    assert (r["tp"], r["fp"], r["fn"], r["gt_edges"]) == (0, 0, 0, 0) and r["C-F"] == 0


def test_a_lane_split_in_two_is_one_super_lane():
    # g → h: one straight lane split at z = 24 (smooth, single successor / predecessor); h forks sharply
    # right into k and left into m.
    gt = LaneGraph(np.array([lane(0, 2, 0, 24), lane(0, 24, 0, 46), [[0, 46], [8, 48], [16, 48]],
                             [[0, 46], [-8, 48], [-16, 48]]]), edges=np.array([[0, 1], [1, 2], [1, 3]]))
    groups, rings, _, s_edges = super_lanes(gt)
    assert groups == [[0, 1], [2], [3]] and rings == [False] * 3 and s_edges == {(0, 1), (0, 2)}
    whole = pred([lane(0, 2, 0, 46), gt.control_points[2], gt.control_points[3]], [[0, 1], [0, 2]])
    r = edges_of((whole, gt))
    assert (r["tp"], r["fp"], r["fn"], r["gt_edges"]) == (2, 0, 0, 2)  # g → h is no super-edge: no FN
    # The whole-chain prediction is beyond the gate from each piece alone (0.058): only the run g + h
    # catches it. Without it, both of its edges would be FPs.
    alone = LaneGraph(gt.control_points[:1])
    assert EdgeMetrics().assign(whole, alone)[1].tolist() == [-1, -1, -1]
    # Predicting the pieces and linking them is ignored, like duplicates.
    pieces = pred(gt.control_points, [[0, 1], [1, 2], [1, 3]])
    assert (edges_of((pieces, gt))["tp"], edges_of((pieces, gt))["fp"]) == (2, 0)
    assert stsu_of((whole, gt))["C-R"] < 0.7  # STSU: g → h not found, an FN


def test_a_sharp_single_successor_stays_a_real_edge():
    sharp = LaneGraph(np.array([lane(0, 2, 0, 20), [[0, 20], [8, 28], [20, 30]]]), edges=np.array([[0, 1]]))  # 45°
    assert super_lanes(sharp)[3] == {(0, 1)}
    assert edges_of((pred(sharp.control_points, [[0, 1]]), sharp))["tp"] == 1
    assert edges_of((pred(sharp.control_points), sharp))["fn"] == 1
    # The same turn joined smoothly (start tangent along g's end): one lane, the edge ignored.
    smooth = LaneGraph(np.array([lane(0, 2, 0, 20), [[0, 20], [0, 28], [8, 34]]]), edges=np.array([[0, 1]]))
    assert super_lanes(smooth)[3] == set()
    r = edges_of((pred(smooth.control_points, [[0, 1]]), smooth))
    assert (r["tp"], r["fp"], r["fn"]) == (0, 0, 0)
    # The angle limit is a parameter: at 50° the sharp joint counts as smooth.
    assert super_lanes(sharp, joint_angle_deg=50.0)[3] == set()


def test_a_roundabout_ring_with_an_entry():
    # Four 90° quadratic arcs of a circle (radius 10 m, centre (0, 30)), counter-clockwise, and an entry
    # lane into the first; the entry gives piece 0 two predecessors, so 3 → 0 is not a continuation.
    c, r, k = np.array([0.0, 30.0]), 10.0, 1 / np.cos(np.pi / 4)
    ang = lambda a: np.array([np.cos(a), np.sin(a)])
    arcs = [[c + r * ang(a), c + r * k * ang(a + np.pi / 4), c + r * ang(a + np.pi / 2)]
            for a in np.arange(4) * np.pi / 2 - np.pi / 2]
    entry = lane(0, 2, 0, 20)
    gt = LaneGraph(np.array(arcs + [entry]), edges=np.array([[0, 1], [1, 2], [2, 3], [3, 0], [4, 0]]))
    groups, rings, _, s_edges = super_lanes(gt)
    assert groups == [[0, 1, 2, 3], [4]] and rings == [False, False] and s_edges == {(1, 0)}
    p = pred(gt.control_points, [[0, 1], [1, 2], [2, 3], [3, 0], [4, 0]])
    r = edges_of((p, gt))
    assert (r["tp"], r["fp"], r["fn"]) == (1, 0, 0)
    # Without the entry the ring closes on itself: one super-lane, no super-edge at all.
    ring = LaneGraph(np.array(arcs), edges=np.array([[0, 1], [1, 2], [2, 3], [3, 0]]))
    groups, rings, _, s_edges = super_lanes(ring)
    assert groups == [[0, 1, 2, 3]] and rings == [True] and s_edges == set()


def test_an_edge_to_an_unassigned_prediction_is_a_false_positive():
    # The perfect junction plus a lane 15 m to the side (nowhere near any ground truth) linked from A,
    # and the reversed edge B → A (assigned ends, no such super-edge).
    cp = np.concatenate([JUNCTION.control_points, [lane(15, 5, 15, 40)]])
    r = edges_of((pred(cp, [[0, 1], [0, 2], [0, 3], [1, 0]]), JUNCTION))
    assert (r["tp"], r["fp"], r["fn"]) == (2, 2, 0)
    assert r["C-P"] == pytest.approx(2 / 4.0001) and r["C-F"] == pytest.approx(0.6662, abs=1e-4)
    # A lane 3 m beside its ground truth is beyond the gate (0.06 > 0.05): its edge is an FP too.
    off = pred(np.concatenate([JUNCTION.control_points[:1] + [3.0, 0.0], JUNCTION.control_points[1:]]), [[0, 1]])
    r = edges_of((off, JUNCTION))
    assert (r["tp"], r["fp"], r["fn"]) == (0, 1, 2)


def test_counters_add_up():
    gts, preds = random_lane_graphs(8, lanes=6, seed=11)
    a, b, union = EdgeMetrics(assoc_thresh=0.2), EdgeMetrics(assoc_thresh=0.2), EdgeMetrics(assoc_thresh=0.2)
    for k, (g, p) in enumerate(zip(gts, preds)):
        (a if k % 3 else b).update(p, g)
        union.update(p, g)
    total = np.add(a.counters(), b.counters())
    assert total.tolist() == union.counters()
    assert summarize_edge_counters(total) == union.compute()
    assert union.compute()["tp"] > 0 and union.compute()["fp"] > 0 and union.compute()["fn"] > 0  # a real mix
    with pytest.raises(ValueError, match="counters"):
        summarize_edge_counters([1.0, 2.0])


def test_outcomes_name_what_each_predicted_edge_is():
    # The junction found (A → B, A → C, and A → B again from a duplicate of A), reversed (B → A), between
    # lanes with no edge (B → C), to a lane 15 m aside (A → X), and inside one lane (A → its duplicate).
    cp = np.concatenate([JUNCTION.control_points, [lane(15, 5, 15, 40)], JUNCTION.control_points[:1] + [0.3, 0.0]])
    edges = [[0, 1], [0, 2], [4, 1], [1, 0], [1, 2], [0, 3], [0, 4], [0, 1]]  # the last one listed twice
    o = EdgeMetrics().outcomes(pred(cp, edges), JUNCTION)
    assert o == EdgeOutcomes(samples=1, kept=5, kept_assigned=4, gt_edges=2, predicted=7, found=3, found_distinct=2,
                             reversed=1, unconnected=1, unassigned_end=1, inside=1)
    assert o.false_positives == 3
    r = edges_of((pred(cp, edges), JUNCTION))
    assert (r["tp"], r["fp"]) == (o.found_distinct, o.false_positives)


def test_outcomes_agree_with_the_counters_and_add_up():
    gts, preds = random_lane_graphs(8, lanes=6, seed=11)
    m, total = EdgeMetrics(assoc_thresh=0.2), EdgeOutcomes()
    for g, p in zip(gts, preds):
        m.update(p, g)
        total = total + m.outcomes(p, g)
    r = m.compute()
    assert (total.samples, total.found_distinct, total.false_positives, total.gt_edges - total.found_distinct) == \
        (r["samples"], r["tp"], r["fp"], r["fn"])
    assert total.predicted == total.found + total.reversed + total.unconnected + total.unassigned_end + total.inside
    assert total.found and total.reversed and total.unconnected and total.inside  # a real mix
    # No lanes either side: nothing kept, nothing predicted.
    assert m.outcomes(LaneGraph.empty(), LaneGraph.empty()) == EdgeOutcomes(samples=1)


def test_self_pairs_and_sub_threshold_scores_never_count():
    cp = JUNCTION.control_points
    loops = pred(cp, [[0, 0], [1, 1], [2, 2]])
    r = edges_of((loops, JUNCTION))
    assert (r["tp"], r["fp"], r["fn"]) == (0, 0, 2)
    # An edge at exactly the edge threshold, and one to a lane at exactly the existence threshold.
    weak = pred(cp, [[0, 1], [0, 2]], scores=np.array([0.9, 0.9, 0.3]), edge_scores=np.array([0.4, 0.9]))
    r = edges_of((weak, JUNCTION))
    assert (r["tp"], r["fp"], r["fn"]) == (0, 0, 2)
    r = edges_of((weak, JUNCTION), exist_thresh=0.29, assoc_thresh=0.39)
    assert (r["tp"], r["fp"], r["fn"]) == (2, 0, 0)
    # A self-pair of an unassigned lane is no FP either; a repeated edge counts once.
    far = pred([lane(15, 5, 15, 40), lane(-15, 5, -15, 40)], [[0, 0], [0, 1], [0, 1]])
    assert edges_of((far, JUNCTION))["fp"] == 1


def test_samples_without_lanes_or_predictions():
    nothing = LaneGraph.empty()
    p = pred([lane(0, 5, 0, 25), lane(0, 25, 0, 45)], [[0, 1], [1, 0], [0, 0]])
    r = edges_of((p, nothing))
    assert (r["tp"], r["fp"], r["fn"], r["gt_edges"]) == (0, 2, 0, 0)
    r = edges_of((LaneGraph.empty(), JUNCTION))
    assert (r["tp"], r["fp"], r["fn"], r["gt_edges"]) == (0, 0, 2, 2) and r["C-F"] == 0


def test_a_chain_of_more_pieces_than_the_limit_is_refused_in_one_line():
    """Every run of consecutive pieces is a candidate (the work grows with the cube of the chain): a straight
    lane cut into MAX_CHAIN_LANES pieces is scored, one more piece is refused, naming the source and sample."""
    from lanegraph.metrics.edges import MAX_CHAIN_LANES, check_chains
    from lanegraph.metrics.score import score_graphs

    def cut(n):
        z = np.linspace(2.0, 46.0, n + 1)
        cp = np.array([lane(0, a, 0, b) for a, b in zip(z[:-1], z[1:])])
        return LaneGraph(cp, edges=np.stack([np.arange(n - 1), np.arange(1, n)], 1), sample_id="s/1")

    ok = cut(MAX_CHAIN_LANES)
    assert [len(g) for g in super_lanes(ok)[0]] == [MAX_CHAIN_LANES]
    whole = pred([lane(0, 2, 0, 46)])
    assert EdgeMetrics().assign(whole, ok)[1].tolist() == [0]  # the run of all pieces catches it
    too_long = cut(MAX_CHAIN_LANES + 1)
    message = (f"GT.jsonl: sample 's/1': {MAX_CHAIN_LANES + 1} lanes continue one another in one chain, above the "
               f"limit of {MAX_CHAIN_LANES} that C-F (edges) scores (docs/metrics.md)")
    with pytest.raises(InputError) as e:
        check_chains(too_long, source="GT.jsonl")
    assert str(e.value) == message
    with pytest.raises(InputError) as e:
        score_graphs([too_long], [whole], gt_source="GT.jsonl")
    assert str(e.value) == message
    with pytest.raises(InputError, match=f"^ground truth: sample 's/1': {MAX_CHAIN_LANES + 1} lanes continue"):
        EdgeMetrics().update(whole, too_long)


# Edge AP and the ceiling (docs/metrics.md, "Edge AP" and "The ceiling").

def ap_of(*pairs):
    from lanegraph.metrics.edges import EdgeAP

    m = EdgeAP()
    for p, g in pairs:
        m.update(p, g)
    return m.compute()


# The junction predicted exactly, four pairs listed: A → B 0.9 (TP), C → B 0.7 (FP: no such edge),
# A → C 0.6 (TP), B → A 0.2 (FP: reversed).
RANKED = pred(JUNCTION.control_points, [[0, 1], [2, 1], [0, 2], [1, 0]], edge_scores=[0.9, 0.7, 0.6, 0.2])
SHARP = LaneGraph(np.array([lane(0, 2, 0, 20), [[0, 20], [8, 28], [20, 30]]]), edges=np.array([[0, 1]]))  # 45°: 1 edge


def test_edge_ap_worked_case_a():
    r = ap_of((RANKED, JUNCTION))
    # P = 1 at rank 1 (R = 1/2), P = 2/3 at rank 3 (R = 2/2): AP = 1 · 1/2 + 2/3 · 1/2.
    assert r == {"AP": pytest.approx(5 / 6, abs=1e-12), "gt_edges": 2, "pairs": 4, "tp": 2, "fp": 2, "ignored": 0,
                 "samples": 1}
    # C-F (edges) at its threshold 0.4 keeps the first three: tp 2, fp 1.
    assert (edges_of((RANKED, JUNCTION))["tp"], edges_of((RANKED, JUNCTION))["fp"]) == (2, 1)


def test_edge_ap_duplicates_are_ignored_and_change_nothing():
    # (b): a copy A′ of A 0.3 m aside, A′ → B at 0.95 and A → A′ at 0.99: A′ → B now finds A → B, A → B
    # (0.9) is ignored (found already), A → A′ is inside one lane (ignored).
    cp = np.concatenate([JUNCTION.control_points, JUNCTION.control_points[:1] + [0.3, 0.0]])
    dup = pred(cp, [[0, 1], [2, 1], [0, 2], [1, 0], [3, 1], [0, 3]], edge_scores=[0.9, 0.7, 0.6, 0.2, 0.95, 0.99])
    r = ap_of((dup, JUNCTION))
    assert (r["AP"], r["pairs"], r["tp"], r["fp"], r["ignored"]) == (pytest.approx(5 / 6, abs=1e-12), 6, 2, 2, 2)
    ranked = EdgeMetrics().ranked(dup, JUNCTION)
    # Pairs in order A → B (found already), A → C, A → A′ (inside), B → A, C → B, A′ → B (the first to find A → B).
    assert ranked.outcomes.tolist() == [-1, 1, -1, 0, 0, 1]
    assert ranked.outcomes.dtype == np.int8 and ranked.scores.dtype == np.float32 and ranked.gt_edges == 2
    assert ranked.scores.tolist() == pytest.approx([0.9, 0.6, 0.99, 0.2, 0.7, 0.95])


def test_edge_ap_ties_are_one_group_taken_at_its_end():
    # (c): A → C moved to 0.75 (before C → B) gives AP 1; to 0.65 (after) 5/6; tied with C → B at 0.7, the
    # group {C → B, A → C} is scored at its end (P = 2/3 there): 5/6, as if the FP came first.
    at = lambda s: ap_of((pred(JUNCTION.control_points, [[0, 1], [2, 1], [0, 2], [1, 0]],
                               edge_scores=[0.9, 0.7, s, 0.2]), JUNCTION))["AP"]
    assert (at(0.75), at(0.65), at(0.7)) == (pytest.approx(1.0), pytest.approx(5 / 6), pytest.approx(5 / 6))
    # Two TPs tied with one FP: P = 2/3 at R = 1, whatever the order inside the tie.
    assert ap_of((pred(JUNCTION.control_points, [[0, 1], [2, 1], [0, 2]], edge_scores=[0.5, 0.5, 0.5]),
                  JUNCTION))["AP"] == pytest.approx(2 / 3)


def test_edge_ap_pools_the_dataset_and_counts_unreachable_edges():
    # (d): a second frame, the 45° turn predicted with its edge at 0.5: ranks 0.9 TP, 0.7 FP, 0.6 TP, 0.5 TP,
    # 0.2 FP over 3 super-edges: AP = (1 + 2/3 + 3/4) / 3.
    r = ap_of((RANKED, JUNCTION), (pred(SHARP.control_points, [[0, 1]], edge_scores=[0.5]), SHARP))
    assert (r["AP"], r["gt_edges"], r["tp"]) == (pytest.approx(29 / 36, abs=1e-12), 3, 3)
    # (e): the second frame predicts nothing; its super-edge still counts in recall: (1 + 2/3) / 3.
    r = ap_of((RANKED, JUNCTION), (LaneGraph.empty(), SHARP))
    assert (r["AP"], r["gt_edges"], r["tp"], r["pairs"]) == (pytest.approx(5 / 9, abs=1e-12), 3, 2, 4)


def test_edge_ap_without_predictions_edges_or_scorable_pairs_is_zero():
    nothing = LaneGraph.empty()
    assert ap_of((LaneGraph.empty(), JUNCTION)) == {"AP": 0.0, "gt_edges": 2, "pairs": 0, "tp": 0, "fp": 0,
                                                    "ignored": 0, "samples": 1}
    assert ap_of() == {"AP": 0.0, "gt_edges": 0, "pairs": 0, "tp": 0, "fp": 0, "ignored": 0, "samples": 0}
    # No ground-truth edge: linked duplicates are ignored, pairs on no lane are FPs; AP is 0, defined.
    one = LaneGraph(np.array([lane(0, 5, 0, 40)]))
    r = ap_of((pred([lane(0, 5, 0, 40), lane(0.3, 5, 0.3, 40)], [[0, 1], [1, 0]]), one))
    assert (r["AP"], r["gt_edges"], r["pairs"], r["ignored"]) == (0.0, 0, 2, 2)
    r = ap_of((pred(JUNCTION.control_points, [[0, 1], [0, 2]]), nothing))
    assert (r["AP"], r["gt_edges"], r["fp"]) == (0.0, 0, 2)
    # Every pair ignored (inside one lane), ground-truth edges there: AP 0.
    r = ap_of((pred(JUNCTION.control_points[[0, 0]] + [[0.0, 0.0]], [[0, 1], [1, 0]]), JUNCTION))
    assert (r["AP"], r["gt_edges"], r["pairs"], r["ignored"], r["tp"], r["fp"]) == (0.0, 2, 2, 2, 0, 0)


def test_edge_ap_ranks_each_distinct_pair_once_at_its_highest_probability():
    # A → B listed at 0.1 and 0.9 is one pair at 0.9; self-pairs and pairs to dropped lanes are not ranked;
    # probability 0 is ranked.
    cp = np.concatenate([JUNCTION.control_points, [lane(15, 5, 15, 40)]])
    p = pred(cp, [[0, 1], [0, 1], [0, 0], [0, 3], [0, 2]], scores=np.array([0.9, 0.9, 0.9, 0.2]),
             edge_scores=[0.1, 0.9, 1.0, 1.0, 0.0])
    ranked = EdgeMetrics().ranked(p, JUNCTION)
    assert ranked.scores.tolist() == [pytest.approx(0.9), 0.0] and ranked.outcomes.tolist() == [1, 1]
    assert ap_of((p, JUNCTION))["AP"] == pytest.approx(1.0)


def test_edge_ap_agrees_with_c_f_edges_at_every_threshold_and_with_sklearn():
    from lanegraph.metrics.edges import PAIR_IGNORED, PAIR_TP, EdgeAP

    gts, preds = random_lane_graphs(12, lanes=6, seed=21)
    ap = EdgeAP()
    for g, p in zip(gts, preds):
        ap.update(p, g)
    scores = np.concatenate([r.scores for r in ap.records])
    outcomes = np.concatenate([r.outcomes for r in ap.records])
    r = ap.compute()
    assert r["tp"] > 5 and r["fp"] > 5 and r["ignored"] > 5 and r["AP"] > 0  # a real mix
    # Above a threshold, the TP pairs are C-F (edges)'s TP and the FP pairs its FP.
    for thresh in (0.0, 0.13, 0.4, 0.77):
        e = edges_of(*zip(preds, gts), assoc_thresh=thresh)
        above = scores > thresh
        assert (e["tp"], e["fp"]) == (int((above & (outcomes == PAIR_TP)).sum()),
                                      int((above & (outcomes == 0)).sum())), thresh
        assert e["gt_edges"] == r["gt_edges"]
    # sklearn's AP has recall over the TP pairs only: ours is it times (TP pairs / super-edges).
    sklearn_metrics = pytest.importorskip("sklearn.metrics")
    keep = outcomes != PAIR_IGNORED
    want = sklearn_metrics.average_precision_score(outcomes[keep] == PAIR_TP, scores[keep]) * r["tp"] / r["gt_edges"]
    assert r["AP"] == pytest.approx(want, abs=1e-12)
    # Records pool: two halves added are the whole.
    a, b = EdgeAP(), EdgeAP()
    for k, (g, p) in enumerate(zip(gts, preds)):
        (a if k % 2 else b).update(p, g)
    assert (a + b).compute() == r | {"AP": pytest.approx(r["AP"], abs=1e-12)}


def ceiling_of(*pairs):
    from lanegraph.metrics.edges import EdgeCeiling

    m = EdgeCeiling()
    for p, g in pairs:
        m.update(p, g)
    return m.compute()


def test_the_ceiling_worked_cases():
    cp = JUNCTION.control_points
    # (a) the junction predicted exactly, no edge listed: C-F (edges) finds nothing, the ceiling both.
    r = ceiling_of((pred(cp), JUNCTION))
    assert (r["tp"], r["fn"]) == (2, 0) and r["C-R"] == pytest.approx(2 / 2.0001) and r["C-F"] == pytest.approx(EPS_F)
    assert edges_of((pred(cp), JUNCTION))["fn"] == 2
    # (b) only A and B predicted (and A twice): A → B is within reach, A → C is not.
    r = ceiling_of((pred(cp[[0, 1, 0]]), JUNCTION))
    assert r == {"tp": 1, "fn": 1, "C-R": pytest.approx(1 / 2.0001), "C-F": pytest.approx(0.66618, abs=1e-5)}
    # (c) A 3 m aside (beyond the gate, on no lane): nothing within reach.
    r = ceiling_of((pred(np.concatenate([cp[:1] + [3.0, 0.0], cp[1:]])), JUNCTION))
    assert (r["tp"], r["fn"], r["C-F"]) == (0, 2, 0.0)
    # No predictions, no ground truth.
    assert ceiling_of((LaneGraph.empty(), JUNCTION))["fn"] == 2
    assert ceiling_of((pred(cp, [[0, 1]]), LaneGraph.empty())) == {"C-F": 0.0, "C-R": 0.0, "tp": 0, "fn": 0}


def test_the_ceiling_bounds_c_f_edges_recall():
    from lanegraph.metrics.edges import EdgeCeiling

    gts, preds = random_lane_graphs(12, lanes=6, seed=21)
    ceiling, a, b = EdgeCeiling(), EdgeCeiling(), EdgeCeiling()
    for k, (g, p) in enumerate(zip(gts, preds)):
        ceiling.update(p, g)
        (a if k % 2 else b).update(p, g)
    e = edges_of(*zip(preds, gts), assoc_thresh=0.0)
    r = ceiling.compute()
    assert e["tp"] <= r["tp"] < r["tp"] + r["fn"] == e["gt_edges"]
    assert np.add(a.counters(), b.counters()).tolist() == ceiling.counters()
