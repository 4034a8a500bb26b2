import dataclasses

import numpy as np
import pytest
import torch

from lanegraph.data.dataset import FrameSampling, LaneGraphDataset, cached_sequences
from lanegraph.data.synthetic_splits import LazySyntheticSequence
from lanegraph.experiments.frame_ablation import OwnFrameMaps, evaluate_frame_grid, window_subset
from lanegraph.geometry.bev_grid import BEVGrid
from lanegraph.inference.evaluate import evaluate_model
from lanegraph.models.temporal_bev import TemporalBEVModel
from lanegraph.sim.world import SynthConfig

CFG = SynthConfig(width=160, height=96, duration_s=5.0, rate_hz=4.0, keyframe_every=2)


def _model(alignment):
    torch.manual_seed(0)
    return TemporalBEVModel(image_size=(160, 96), backbone="resnet18", feature_channels=16, output_stride=8,
                            fov_grid=BEVGrid((-36.0, 36.0), (0.0, 60.0), 2.0), d_model=32, n_heads=2, ffn_dim=64,
                            n_encoder=1, n_decoder=2, n_queries=10, bev_downsample=2, alignment=alignment).eval()


def test_a_window_subset_has_the_frames_a_smaller_window_reads():
    seqs = [LazySyntheticSequence(33, CFG)]
    big = LaneGraphDataset(seqs, FrameSampling(2, 2, spacing_s=1.0))
    for p, f in [(0, 0), (1, 0), (0, 2), (2, 1)]:
        small = LaneGraphDataset(seqs, FrameSampling(p, f, spacing_s=1.0))
        for i in range(len(big)):
            sub, want = window_subset(big[i], p, f, 1.0), small[i]
            assert torch.equal(sub.offsets_s, want.offsets_s) and sub.ref == want.ref
            assert torch.equal(sub.images, want.images)
            assert torch.equal(sub.cam_from_ref_ground, want.cam_from_ref_ground)


@pytest.mark.parametrize("alignment", ["resample", "warp"])
def test_one_pass_gives_the_metrics_of_separate_evaluations(alignment):
    model = _model(alignment)
    seqs = cached_sequences([LazySyntheticSequence(33, CFG)])
    grid, preds = evaluate_frame_grid(model, seqs, max_past=1, max_future=2, spacing_s=1.0, per_sequence=True)
    assert set(grid) == {(p, f) for p in range(2) for f in range(3)}
    for (p, f), got in grid.items():
        want, want_preds = evaluate_model(model, seqs, p, f, spacing_s=1.0, per_sequence=True)
        assert list(got["per_sequence"]) == list(want["per_sequence"]) == [seqs[0].name]
        np.testing.assert_allclose(got["per_sequence"][seqs[0].name], want["per_sequence"][seqs[0].name], atol=1e-6)
        assert got["samples"] == want["samples"] == len(preds[(p, f)]) > 5
        for a, b in zip(preds[(p, f)], want_preds):
            assert a.sample_id == b.sample_id
            np.testing.assert_allclose(a.control_points, b.control_points, atol=1e-5)
            np.testing.assert_allclose(a.scores, b.scores, atol=1e-6)
            np.testing.assert_allclose(a.edge_scores, b.edge_scores, atol=1e-6)
        for key in ("M-F", "Detect", "C-F"):
            assert got[key] == pytest.approx(want[key], abs=1e-9), (p, f, key)
    # The windows differ: more frames change the outputs (else the comparison above proves little).
    assert not np.allclose(preds[(0, 0)][3].scores, preds[(1, 2)][3].scores)


def test_each_frame_is_encoded_once_however_many_windows_hold_it():
    model = _model("resample")
    seqs = cached_sequences([LazySyntheticSequence(33, CFG)])
    ds = LaneGraphDataset(seqs, FrameSampling(1, 2, spacing_s=1.0))
    own = OwnFrameMaps(model)
    frames = set()
    with torch.no_grad():
        for i in range(len(ds)):
            positions = ds.frame_positions(i)[0]
            sample = ds[i]
            maps, masks = own(sample, ds.index[i][0], positions)
            frames.update(positions)
            # The kept maps are the ones this sample's frames get when encoded on their own.
            want = _own_maps_of(model, sample)
            assert torch.equal(maps, want[0]) and torch.equal(masks, want[1])
    assert own.encoded == len(frames) < sum(len(ds.frame_positions(i)[0]) for i in range(len(ds)))


@torch.no_grad()
def _own_maps_of(model, sample):
    """A sample's frames encoded on their own, as evaluation does (one frame at a time, no gradients)."""
    from lanegraph.models.image_encoder import fit_images_to_model

    images, K = fit_images_to_model(sample.images, sample.K, model.image_size)
    mounting = model.camera_mounting(sample.cam_from_ref_ground[None], torch.tensor([sample.ref]))
    return model.own_frame_maps(images, K, mounting.repeat(len(images), 1, 1))


def test_a_frame_seen_with_another_mounting_is_encoded_again():
    model = _model("resample")
    seqs = cached_sequences([LazySyntheticSequence(33, CFG)])
    ds = LaneGraphDataset(seqs, FrameSampling(1, 0, spacing_s=1.0))
    own = OwnFrameMaps(model)
    sample = ds[2]
    positions = ds.frame_positions(2)[0]
    with torch.no_grad():
        own(sample, 0, positions)
        moved = sample.cam_from_ref_ground.clone()
        moved[..., 2, 3] += 0.05  # the camera 5 cm higher above its ground
        other = own(dataclasses.replace(sample, cam_from_ref_ground=moved), 0, positions)
    assert own.encoded == 2 * len(positions)
    assert torch.equal(other[0], _own_maps_of(model, dataclasses.replace(sample, cam_from_ref_ground=moved))[0])


def test_a_subset_of_windows_is_what_the_full_grid_gives_for_them():
    model = _model("resample")
    seqs = cached_sequences([LazySyntheticSequence(33, CFG)])
    full, _ = evaluate_frame_grid(model, seqs, max_past=1, max_future=1, spacing_s=1.0)
    some, preds = evaluate_frame_grid(model, seqs, max_past=1, max_future=1, spacing_s=1.0, windows=[(0, 0), (1, 1)])
    assert set(some) == set(preds) == {(0, 0), (1, 1)}
    for w in some:
        assert some[w]["M-F"] == full[w]["M-F"] and some[w]["C-F"] == full[w]["C-F"]
    with pytest.raises(ValueError, match="outside"):
        evaluate_frame_grid(model, seqs, max_past=1, max_future=1, spacing_s=1.0, windows=[(2, 0)])


def test_an_interrupted_evaluation_goes_on_from_its_finished_sequences(tmp_path, monkeypatch):
    import lanegraph.experiments.frame_ablation as fa

    model = _model("resample")
    seqs = cached_sequences([LazySyntheticSequence(33, CFG), LazySyntheticSequence(34, CFG)])
    want, _ = evaluate_frame_grid(model, seqs, max_past=1, max_future=1, spacing_s=1.0, per_sequence=True)
    calls = []
    real = fa._predict_window
    monkeypatch.setattr(fa, "_predict_window", lambda *a: calls.append(1) or real(*a))
    partial = tmp_path / "partial"
    first, _ = evaluate_frame_grid(model, seqs, max_past=1, max_future=1, spacing_s=1.0, per_sequence=True,
                                   partial=partial, identity={"step": 7})
    assert sorted(f.name for f in partial.iterdir()) == ["0000.json", "0001.json", "meta.json"]
    everything = len(calls)
    (partial / "0001.json").unlink()  # stopped during the second sequence
    calls.clear()
    again, _ = evaluate_frame_grid(model, seqs, max_past=1, max_future=1, spacing_s=1.0, per_sequence=True,
                                   partial=partial, identity={"step": 7})
    assert 0 < len(calls) < everything  # only the second sequence predicted again
    assert first[(0, 0)]["earlier_s"] == 0 < again[(0, 0)]["earlier_s"]  # the first sequence's time, from its file
    for got in (first, again):  # what is kept is all the metrics read: every number is the same
        for w in want:
            for key in ("M-F", "Detect", "C-F", "strict", "edges", "sequence_mean", "stability"):
                assert got[w][key] == want[w][key], (w, key)
            for name in want[w]["per_sequence"]:
                np.testing.assert_array_equal(got[w]["per_sequence"][name], want[w]["per_sequence"][name])
    calls.clear()
    evaluate_frame_grid(model, seqs, max_past=1, max_future=1, spacing_s=1.0, partial=partial, identity={"step": 8})
    assert len(calls) == everything  # another checkpoint: nothing kept is reused


def test_the_metrics_read_only_the_scored_part_of_a_prediction():
    from lanegraph.experiments.frame_ablation import scored_part
    from lanegraph.inference.evaluate import prediction_stability
    from lanegraph.metrics.score import score_graphs

    model = _model("resample")
    seqs = cached_sequences([LazySyntheticSequence(33, CFG)])
    ds = LaneGraphDataset(seqs, FrameSampling(0, 0, spacing_s=1.0))
    _, preds = evaluate_frame_grid(model, seqs, max_past=0, max_future=0, spacing_s=1.0)
    gts = [ds[i].truth() for i in range(len(ds))]
    rng = np.random.default_rng(0)
    # Scores spread over [0, 1]: some lanes and edges below the thresholds, self-pairs among the edges.
    raw = [dataclasses.replace(g, scores=rng.uniform(0, 1, len(g)), edge_scores=rng.uniform(0, 1, len(g.edges)))
           for g in preds[(0, 0)]]
    part = [scored_part(g) for g in raw]
    assert sum(len(p) for p in part) < sum(len(g) for g in raw) and sum(len(p.edges) for p in part) < sum(len(g.edges) for g in raw)
    assert any((p.edges[:, 0] == p.edges[:, 1]).any() for p in part)
    want, got = score_graphs(gts, raw, per_sequence=True), score_graphs(gts, part, per_sequence=True)
    for key in ("M-F", "Detect", "C-F", "strict", "edges", "sequence_mean", "by_distance"):
        assert got[key] == want[key], key  # edge AP included: it ranks every pair of kept lanes, kept whatever its score
    assert want["C-F"] > 0 and want["edges"]["tp"] + want["edges"]["fp"] > 0  # edges were counted at all
    assert prediction_stability(ds, part) == prediction_stability(ds, raw)
