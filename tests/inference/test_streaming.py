import numpy as np
import pytest
import torch

from lanegraph.data.batch import collate_samples
from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
from lanegraph.data.synthetic_splits import LazySyntheticSequence
from lanegraph.errors import InputError
from lanegraph.geometry.bev_grid import BEVGrid
from lanegraph.inference.predict import predict_batch
from lanegraph.inference.streaming import StreamingPredictor
from lanegraph.models.temporal_bev import TemporalBEVModel
from lanegraph.sim.world import SynthConfig

CFG = SynthConfig(width=160, height=96, duration_s=5.0, rate_hz=6.0, keyframe_every=3)


def _model(alignment="resample", mask_unseen=False):
    torch.manual_seed(0)
    return TemporalBEVModel(image_size=(160, 96), backbone="resnet18", feature_channels=16, output_stride=8,
                            fov_grid=BEVGrid((-36.0, 36.0), (0.0, 60.0), 2.0), d_model=32, n_heads=2, ffn_dim=64,
                            n_encoder=1, n_decoder=2, n_queries=10, bev_downsample=2, alignment=alignment,
                            mask_unseen=mask_unseen).eval()


@pytest.mark.parametrize("past, future, mask_unseen", [(1, 0, False), (1, 1, False), (2, 1, False), (1, 1, True)])
def test_streaming_outputs_equal_recomputed_ones_with_one_backbone_pass_per_frame(past, future, mask_unseen):
    model = _model(mask_unseen=mask_unseen)
    seq = LazySyntheticSequence(31, CFG)
    ds = LaneGraphDataset([seq], FrameSampling(past, future, spacing_s=1.0), positions=[range(len(seq.frames))])
    stream = StreamingPredictor(model, seq.camera, past, future, spacing_s=1.0)
    compared, most_cached = 0, 0
    for pos, frame in enumerate(seq.frames):
        graph = stream.push(seq.image(pos), frame.timestamp_s, frame.world_from_ego)
        most_cached = max(most_cached, stream.cached_frames)
        if graph is None:
            continue
        ref_pos = int(np.argmin([abs(f.timestamp_s - graph.extras["timestamp_s"]) for f in seq.frames]))
        sample = collate_samples([ds[ref_pos]])
        with torch.no_grad():
            again = predict_batch(model, sample)[0]
        np.testing.assert_allclose(graph.control_points, again.control_points, atol=1e-5)
        np.testing.assert_allclose(graph.scores, again.scores, atol=1e-6)
        compared += 1
    assert stream.backbone_passes == len(seq.frames)
    assert compared >= len(seq.frames) - 6 * future - 1  # every frame that has its future frames gets an output
    assert most_cached <= (past + future) * 6 + 2  # memory bounded by the window (6 Hz)


def test_streaming_refuses_what_it_cannot_do():
    seq = LazySyntheticSequence(31, CFG)
    with pytest.raises(InputError, match="alignment=resample"):
        StreamingPredictor(_model("warp"), seq.camera)
    stream = StreamingPredictor(_model(), seq.camera)
    stream.push(seq.image(0), 0.0, seq.frames[0].world_from_ego)
    with pytest.raises(InputError, match="timestamps must increase"):
        stream.push(seq.image(1), 0.0, seq.frames[1].world_from_ego)
    with pytest.raises(InputError, match="image is 80x96"):
        stream.push(seq.image(1)[:, :80], 1.0, seq.frames[1].world_from_ego)
    bad = seq.frames[1].world_from_ego.copy()
    bad[:3, :3] *= 2
    with pytest.raises(InputError, match="world_from_ego"):
        stream.push(seq.image(1), 1.0, bad)
