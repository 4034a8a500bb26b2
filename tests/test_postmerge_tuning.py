from lanegraph.cli import main
from lanegraph.postmerge_tuning import tune_postmerge, tuning_markdown


def test_every_combination_is_scored_and_the_best_by_m_f_is_chosen(tiny_checkpoint, tiny_dataset):
    grid = {"prob": (0.0, 0.5), "direction": (0.8,), "distance_m": (1.0, 3.0)}
    result = tune_postmerge(str(tiny_checkpoint), str(tiny_dataset), limit=1, spacing_s=1.0, grid=grid, progress=False)
    assert len(result["rows"]) == 4 and result["samples"] == 7
    assert result["best"]["M-F"] == max(r["M-F"] for r in result["rows"])
    assert all(0 <= r[k] <= 1 for r in result["rows"] for k in ("M-F", "Detect", "C-F"))
    text = tuning_markdown(result, "cmd")
    assert text.count("(chosen)") == 1 and "`cmd`" in text


def test_tuning_on_test_data_is_refused(capsys):
    assert main(["bench", "postmerge", "--checkpoint", "x.json", "--data", "synthetic:test"]) == 2
    assert "never on test" in capsys.readouterr().err
