import json

import numpy as np
import pytest

from lanegraph.errors import InputError
from lanegraph.experiments.edge_benchmark import (
    CONTENDERS,
    OLD_RULE,
    RECORD_FILE,
    _cache_name,
    edge_decoding_lines,
    run_edge_benchmark,
)
from lanegraph.experiments.prediction_cache import CachedSplit, write_cache
from lanegraph.graph.edge_decoding import EdgeDecoding
from lanegraph.graph.lane_graph import LaneGraph


def _straight(z0, z1, x=0.0):
    return [[x, z0], [x, (z0 + z1) / 2], [x, z1]]


def _split(rng, n=8, name="s"):
    """Ground truths with one real edge (a bend, so no continuation chain) and predictions whose head
    probabilities are noise but whose true successor touches: only the geometry tells the edge."""
    preds, truths = [], []
    for k in range(n):
        x = float(k % 3)
        cp = np.array([_straight(5, 20, x), [[x, 20], [x + 8, 24], [x + 10, 32]], _straight(5, 40, x + 12)])
        truths.append(LaneGraph(cp, edges=np.array([[0, 1]]), sample_id=f"{name}{k // 4}/{k}"))
        p = np.concatenate([cp + rng.normal(0, 0.1, cp.shape), [_straight(5, 30, -20.0)]])
        ii, jj = np.meshgrid(range(4), range(4), indexing="ij")
        pairs = np.stack([ii.ravel(), jj.ravel()], 1)
        preds.append(LaneGraph(p, rng.uniform(0.5, 1, 4), pairs, rng.uniform(0, 1, 16), truths[-1].sample_id))
    return CachedSplit(preds, truths, 1.0)


@pytest.fixture
def record(tmp_path):
    rec, cache = tmp_path / "record", tmp_path / "cache"
    rec.mkdir()
    for run, sha in (("stsu", "a" * 64), ("ours", "b" * 64)):
        (rec / f"{run}.json").write_text(json.dumps({"format": "lanegraph-checkpoint/1", "sha256": sha,
                                                     "metadata": {"step": 5}}, indent=1) + "\n")
    rng = np.random.default_rng(0)
    for c in CONTENDERS:
        for split in ("val", "test"):
            write_cache(cache / _cache_name(c, split), _split(rng, name=split))
    shipped = tmp_path / "shipped.json"
    shipped.write_text(json.dumps({"sha256": "b" * 64, "metadata": {"edge_decoding": {"other": {}}}}))
    return rec, cache, shipped


def test_bench_from_caches(record):
    rec, cache, shipped = record
    out = run_edge_benchmark(rec, cache, shipped=shipped, progress=False)
    assert json.loads((rec / RECORD_FILE).read_text()) == json.loads(json.dumps(out))
    ours = out["methods"]["Ours(3)"]
    old, fused = ours["test"][OLD_RULE]["edges"], ours["test"]["fused"]["edges"]
    assert fused["C-F"] > old["C-F"]  # the geometry finds what the noisy head cannot
    assert "AP" in fused and "ceiling" in fused and "by_distance" in ours["test"]["fused"]
    assert ours["decoding"]["rule"] == "fused" and "synthetic:val" in ours["decoding"]["chosen_on"]
    assert out["methods"]["Ours(1)"]["decoding"] == ours["decoding"]  # Ours(1) runs with its checkpoint's
    meta = json.loads((rec / "ours.json").read_text())["metadata"]
    assert meta["step"] == 5 and EdgeDecoding.of_checkpoint(meta) == EdgeDecoding.from_dict(ours["decoding"])
    stsu = json.loads((rec / "stsu.json").read_text())["metadata"]["edge_decoding"]
    assert set(stsu) == {"model", "postmerge"}
    ship = json.loads(shipped.read_text())["metadata"]["edge_decoding"]
    assert set(ship) == {"other", "model"}  # the shipped checkpoint has Ours's weights: updated, others kept
    assert sorted(out["checkpoints"]) == sorted([str(rec / "stsu.json"), str(rec / "ours.json"),
                                                 f"lanegraph/shipped/{shipped.name}"])


def test_document_section(record):
    rec, cache, shipped = record
    out = run_edge_benchmark(rec, cache, shipped=shipped, progress=False)
    text = "\n".join(edge_decoding_lines(out))
    assert text.count("| Ours(3) |") >= 3 + 1 + 6 + 1  # three rules, an interval row, two rules x three bands, weights
    assert "head probability (release 0.2)" in text and "← default" in text and "PostMerge(3) against STSU(1)" in text
    ours = out["methods"]["Ours(3)"]["test"]["fused"]["edges"]
    assert f"| {100 * ours['C-F']:.2f} |" in text
    assert edge_decoding_lines(None) == []


def test_bench_needs_the_record(tmp_path):
    with pytest.raises(InputError, match="keeps no checkpoint"):
        run_edge_benchmark(tmp_path, tmp_path / "cache", progress=False)


def test_decoding_picture(tmp_path):
    from lanegraph.experiments.edge_benchmark import decoding_picture
    from lanegraph.graph.edge_decoding import FEATURES

    split = _split(np.random.default_rng(3), n=8)
    split.truths[5] = LaneGraph(split.truths[5].control_points, edges=np.array([[0, 1], [1, 2]]),
                                sample_id=split.truths[5].sample_id)  # the frame with the most true edges
    dec = EdgeDecoding("fused", (0.0,) * (len(FEATURES) + 1), 0.3)
    drawn = decoding_picture(split, dec, tmp_path / "p.png", "Ours(3)", frames=2)
    assert drawn[0] == split.truths[5].sample_id and len({d.rsplit("/", 1)[0] for d in drawn}) == 2
    assert (tmp_path / "p.png").stat().st_size > 20_000
