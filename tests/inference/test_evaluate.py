"""``lanegraph eval`` (lanegraph.inference.evaluate) through the command line: its numbers are those
``lanegraph score`` gives on the predictions it wrote against the dataset's own labels."""

import json

from lanegraph.cli import main
from lanegraph.data.sequence_format import read_dataset_index

METRICS = ("M-F", "Detect", "C-F", "mean_precision", "mean_recall", "C-P", "C-R")


def _run(capsys, argv):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_eval_equals_score_on_its_predictions_against_the_labels(tiny_checkpoint, tiny_dataset, tmp_path, capsys):
    preds = tmp_path / "pred.jsonl"
    code, out, err = _run(capsys, ["eval", "--checkpoint", str(tiny_checkpoint), "--data", str(tiny_dataset), "--json",
                                   "--quiet", "--past", "0", "--future", "0", "--predictions", str(preds)])
    assert code == 0, err
    result = json.loads(out)
    assert set(METRICS) <= set(result) and set(METRICS) <= set(result["strict"])
    assert (result["frames"]["past"], result["frames"]["future"]) == (0, 0)
    assert result["split"] == "val" and result["method"] == "model" and result["data"] == str(tiny_dataset)

    # The ground truth: labels.jsonl of every sequence of the val split, as one file.
    names = read_dataset_index(tiny_dataset).splits["val"]
    labels = [line for name in names for line in (tiny_dataset / name / "labels.jsonl").read_text().splitlines()
              if line.strip()]
    gt = tmp_path / "gt.jsonl"
    gt.write_text("\n".join(labels) + "\n")
    ids = [json.loads(line)["sample_id"] for line in labels]
    predicted = [json.loads(line) for line in preds.read_text().splitlines()]
    # One prediction per labelled frame, with every query (8) and every ordered pair of queries.
    assert sorted(p["sample_id"] for p in predicted) == sorted(ids) and result["samples"] == len(ids) > 0
    assert all(len(p["lanes"]) == 8 and len(p["edges"]) == 64 for p in predicted)

    code, out, err = _run(capsys, ["score", "--gt", str(gt), "--pred", str(preds), "--json"])
    assert code == 0, err
    scored = json.loads(out)
    assert scored["missing_predictions"] == 0 and scored["samples"] == result["samples"]
    assert 0 < result["M-F"] < 1 and 0 < result["Detect"] < 1  # numbers of their own: the equality says something
    for key in METRICS:
        assert abs(scored[key] - result[key]) < 1e-9, key
        assert abs(scored["strict"][key] - result["strict"][key]) < 1e-9, ("strict", key)


def test_more_frames_are_read_when_asked(tiny_checkpoint, tiny_dataset, tmp_path, capsys):
    """--past/--future reach the model: with a neighbour frame the predictions change (same labelled frames)."""
    runs = {}
    for past in ("0", "1"):
        preds = tmp_path / f"pred{past}.jsonl"
        code, out, err = _run(capsys, ["eval", "--checkpoint", str(tiny_checkpoint), "--data", str(tiny_dataset),
                                       "--json", "--quiet", "--past", past, "--future", "0", "--spacing", "1.0",
                                       "--predictions", str(preds)])
        assert code == 0, err
        runs[past] = (json.loads(out), {g["sample_id"]: g for g in map(json.loads, preds.read_text().splitlines())})
    assert runs["1"][0]["frames"] == {"past": 1, "future": 0, "spacing_s": 1.0}
    assert runs["0"][1].keys() == runs["1"][1].keys()
    assert any(runs["0"][1][k]["lanes"] != runs["1"][1][k]["lanes"] for k in runs["0"][1])


def test_a_bad_data_path_is_one_error_line(tiny_checkpoint, tmp_path, capsys):
    missing = tmp_path / "no-such-dataset"
    code, out, err = _run(capsys, ["eval", "--checkpoint", str(tiny_checkpoint), "--data", str(missing), "--json",
                                   "--quiet", "--past", "0", "--future", "0", "--predictions",
                                   str(tmp_path / "pred.jsonl")])
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and err.startswith("lanegraph eval: error: ") and str(missing) in err
    assert "Traceback" not in err and not (tmp_path / "pred.jsonl").exists()


def test_an_empty_split_and_an_unwritable_predictions_path_are_refused_before_predicting(tiny_checkpoint, tiny_dataset,
                                                                                        tmp_path, monkeypatch):
    import shutil

    import pytest

    from lanegraph.errors import InputError
    from lanegraph.inference import evaluate

    def never(*args, **kwargs):
        raise AssertionError("predicted although refused")

    monkeypatch.setattr(evaluate, "evaluate_model", never)
    data = tmp_path / "data"
    shutil.copytree(tiny_dataset, data)
    index = json.loads((data / "dataset.json").read_text())
    index["splits"]["val"] = []
    (data / "dataset.json").write_text(json.dumps(index))
    with pytest.raises(InputError, match=r"split 'val' has no labelled frame to evaluate: it has no sequence; the "
                                         r"dataset holds train: 1 sequence\(s\), val: 0 sequence\(s\)"):
        evaluate.evaluate_checkpoint(tiny_checkpoint, str(data), progress=False)
    (tmp_path / "file").write_text("")
    with pytest.raises(NotADirectoryError):
        evaluate.evaluate_checkpoint(tiny_checkpoint, str(tiny_dataset), predictions_out=tmp_path / "file" / "p.jsonl")
    with pytest.raises(InputError, match="--predictions .*p.json: expected a .jsonl file"):
        evaluate.evaluate_checkpoint(tiny_checkpoint, str(tiny_dataset), predictions_out=tmp_path / "p.json")


def _with_decoding(tiny_checkpoint, tmp_path, decoding):
    """A copy of the tiny checkpoint whose metadata names ``decoding`` for the model's own frames."""
    import shutil

    for suffix in (".json", ".safetensors"):
        shutil.copy(tiny_checkpoint.with_suffix(suffix), tmp_path / f"ck{suffix}")
    meta = json.loads((tmp_path / "ck.json").read_text())
    meta["metadata"]["edge_decoding"] = {"model": decoding.to_dict()}
    (tmp_path / "ck.json").write_text(json.dumps(meta))
    return tmp_path / "ck.json"


def test_eval_uses_the_checkpoints_edge_decoding_and_head_restores_the_old_rule(tiny_checkpoint, tiny_dataset,
                                                                                tmp_path, capsys):
    from lanegraph.graph.edge_decoding import FEATURES, EdgeDecoding

    # Every pair scores σ(−20) ≈ 0: no pair is an edge, where the untrained head links many.
    nothing = EdgeDecoding("fused", (-20.0,) + (0.0,) * len(FEATURES), 0.5, chosen_on="test")
    ck = _with_decoding(tiny_checkpoint, tmp_path, nothing)
    base = ["eval", "--checkpoint", str(ck), "--data", str(tiny_dataset), "--json", "--quiet", "--past", "0",
            "--future", "0"]
    code, out, err = _run(capsys, base)
    assert code == 0, err
    fused = json.loads(out)
    assert fused["edge_decoding"]["rule"] == "fused" and fused["edge_decoding"]["edge_threshold"] == 0.5
    code, out, err = _run(capsys, base + ["--edges", "head"])
    head = json.loads(out)
    assert head["edge_decoding"]["rule"] == "probability" and head["edge_decoding"]["edge_threshold"] == 0.4
    assert fused["edges"]["ranking"]["pairs"] == head["edges"]["ranking"]["pairs"]  # the same lanes and pairs
    assert fused["edges"]["tp"] + fused["edges"]["fp"] == 0 < head["edges"]["tp"] + head["edges"]["fp"]
    assert fused["M-F"] == head["M-F"]  # lanes are not touched without snapping
    code, out, err = _run(capsys, base + ["--edges", "head", "--edge-threshold", "0.3", "--snap-ends"])
    snapped = json.loads(out)
    assert snapped["edge_decoding"]["snap_ends"] and snapped["edge_decoding"]["edge_threshold"] == 0.3
    assert snapped["M-F"] != head["M-F"]  # the decided edges' ends pulled together'


def test_a_broken_edge_decoding_is_one_line(tiny_checkpoint, tiny_dataset, tmp_path, capsys):
    from lanegraph.graph.edge_decoding import EdgeDecoding

    ck = _with_decoding(tiny_checkpoint, tmp_path, EdgeDecoding())
    meta = json.loads(ck.read_text())
    meta["metadata"]["edge_decoding"] = {"model": {"rule": "fused", "weights": [1.0]}}
    ck.write_text(json.dumps(meta))
    code, out, err = _run(capsys, ["eval", "--checkpoint", str(ck), "--data", str(tiny_dataset), "--quiet"])
    assert code != 0 and "metadata.edge_decoding.model" in err and "weights" in err and "Traceback" not in err
