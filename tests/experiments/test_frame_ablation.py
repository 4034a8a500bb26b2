import numpy as np
import pytest
import torch

from lanegraph.data.dataset import FrameSampling, LaneGraphDataset, cached_sequences
from lanegraph.data.synthetic_splits import LazySyntheticSequence
from lanegraph.experiments.frame_ablation import evaluate_frame_grid, window_subset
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
