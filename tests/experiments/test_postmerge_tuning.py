from lanegraph.cli import main
from lanegraph.experiments.postmerge_tuning import (
    choose_thresholds,
    tune_postmerge,
    tuning_markdown,
)


def test_every_combination_is_scored_and_the_choice_follows_the_rule(tiny_checkpoint, tiny_dataset):
    grid = {"prob": (0.0, 0.3), "direction": (0.8,), "distance_m": (1.0, 3.0)}
    result = tune_postmerge(str(tiny_checkpoint), str(tiny_dataset), limit=1, spacing_s=1.0, grid=grid, progress=False)
    assert len(result["rows"]) == 4 and result["samples"] == 7
    assert result["best"] == choose_thresholds(result["rows"]) and result["best"]["prob"] == 0.3
    assert all(0 <= r[k] <= 1 for r in result["rows"] for k in ("M-F", "Detect", "C-F"))
    text = tuning_markdown(result, "cmd")
    assert text.count("(chosen)") == 1 and "`cmd`" in text


def test_tuning_on_test_data_is_refused(capsys):
    assert main(["bench", "postmerge", "--checkpoint", "x.json", "--data", "synthetic:test"]) == 2
    assert "never on test" in capsys.readouterr().err


def test_the_choice_keeps_the_metrics_existence_threshold_and_weighs_all_three_metrics():
    rows = [{"prob": 0.7, "direction": 0.8, "distance_m": 0.25, "M-F": 0.60, "Detect": 0.69, "C-F": 0.52},
            {"prob": 0.3, "direction": 0.8, "distance_m": 0.25, "M-F": 0.551, "Detect": 0.743, "C-F": 0.581},
            {"prob": 0.3, "direction": 0.8, "distance_m": 1.5, "M-F": 0.546, "Detect": 0.731, "C-F": 0.604}]
    assert choose_thresholds(rows) is rows[2]  # mean 0.627 against 0.625; the 0.7 row is another threshold
    assert choose_thresholds(rows[:1]) is rows[0]  # no row at 0.3: the best of those given
