"""bench map: fused and union maps of a split, scored, with fusion's share of the time."""

import pytest

from lanegraph.errors import InputError
from lanegraph.experiments.drive_maps import bench_drive_maps, drive_maps_markdown


def test_bench_map_scores_fused_and_union_maps_of_a_split(tiny_resample_checkpoint, tmp_path):
    result = bench_drive_maps(str(tiny_resample_checkpoint), "val", limit=1, every=20, progress=False)
    assert result["sequences"] == 1 and set(result["mean_over_sequences"]) == {"fused", "union"}
    (name, per), = result["per_sequence"].items()
    assert per["frames"] == len(range(0, 241, 20)) and per["fused"]["true_lanes"] > 0
    for kind in ("fused", "union"):
        assert all(0.0 <= v <= 1.0 for v in result["mean_over_sequences"][kind].values())
    assert result["predict_s"] > 0 and 0 <= result["fusion_over_predict"] < 1
    assert result["stability"]["frame_pairs"] == per["frames"] - 1 == per["stability"]["frame_pairs"]
    text = drive_maps_markdown(result, "lanegraph bench map ...")
    assert "| fused |" in text and "| union |" in text and "GEO-F 1 m" in text and "flicker" in text
    with pytest.raises(InputError, match="--every"):
        bench_drive_maps(str(tiny_resample_checkpoint), "val", limit=1, every=0, progress=False)


def test_a_rerun_with_a_cache_fuses_the_kept_graphs_without_predicting(tiny_resample_checkpoint, tmp_path, monkeypatch):
    import lanegraph.inference.mapping as mapping
    from lanegraph.graph.lane_map import FusionSettings

    first = bench_drive_maps(str(tiny_resample_checkpoint), "val", limit=1, every=20, progress=False, cache=tmp_path)

    def no_prediction(*args, **kwargs):
        raise AssertionError("predicted again although the cache holds the drive's graphs")

    monkeypatch.setattr(mapping, "drive_graphs", no_prediction)
    again = bench_drive_maps(str(tiny_resample_checkpoint), "val", limit=1, every=20, progress=False, cache=tmp_path)
    assert again["per_sequence"] == first["per_sequence"] and again["predict_s"] == first["predict_s"]  # the cache's time
    other = bench_drive_maps(str(tiny_resample_checkpoint), "val", limit=1, every=20, progress=False, cache=tmp_path,
                             settings=FusionSettings(min_support=1))
    assert other["settings"]["min_support"] == 1  # other fusion settings on the same graphs
    with pytest.raises(InputError, match="made by"):  # graphs of another frame rate are not mixed in
        bench_drive_maps(str(tiny_resample_checkpoint), "val", limit=1, every=10, progress=False, cache=tmp_path)
