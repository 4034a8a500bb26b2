import numpy as np
import pytest
import torch

from lanegraph.data.batch import Batch, Sample, collate_samples
from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
from lanegraph.data.synthetic_splits import LazySyntheticSequence
from lanegraph.geometry.rigid_transform import make_rigid
from lanegraph.sim.world import SynthConfig


def _sample(t: int, ref: int, lanes: int = 2, sample_id: str = "seq/000001", h: int = 4, w: int = 6) -> Sample:
    """A hand-made sample: frame k's image is filled with k + 1, its pose moves k metres forward."""
    poses = np.stack([make_rigid(np.eye(3), np.array([float(k), 0.0, 0.0])) for k in range(t)])
    cp = torch.arange(lanes * 6, dtype=torch.float32).reshape(lanes, 3, 2)
    adjacency = torch.zeros(lanes, lanes, dtype=torch.bool)
    if lanes > 1:
        adjacency[0, 1] = True
    return Sample(images=torch.stack([torch.full((3, h, w), k + 1, dtype=torch.uint8) for k in range(t)]),
                  K=torch.eye(3).repeat(t, 1, 1) * torch.arange(1, t + 1, dtype=torch.float32)[:, None, None],
                  ego_from_cam=torch.eye(4), world_from_ego=torch.from_numpy(poses),
                  cam_from_ref_ground=torch.from_numpy(poses.copy()),
                  offsets_s=torch.arange(t, dtype=torch.float32) - ref, ref=ref, control_points=cp,
                  adjacency=adjacency, centerlines=torch.zeros(5, 7, dtype=torch.uint8), sample_id=sample_id)


def test_collate_pads_short_windows_with_black_frames_and_their_last_geometry():
    a, b = _sample(1, 0, lanes=1, sample_id="a/0"), _sample(3, 1, lanes=2, sample_id="b/0")
    batch = collate_samples([a, b])
    assert batch.images.shape == (2, 3, 3, 4, 6) and len(batch) == 2
    assert batch.frame_mask.tolist() == [[True, False, False], [True, True, True]]
    assert batch.images[0, 1:].sum() == 0 and torch.equal(batch.images[1], b.images)
    # Padding repeats the last real frame's matrices: every transform stays invertible.
    assert torch.equal(batch.cam_from_ref_ground[0, 2], a.cam_from_ref_ground[0])
    assert torch.equal(batch.K[0, 1], a.K[0]) and torch.linalg.det(batch.K[0]).abs().min() > 0
    assert batch.ref.tolist() == [0, 1] and batch.ref.dtype == torch.int64
    assert [len(c) for c in batch.control_points] == [1, 2] and batch.sample_id == ["a/0", "b/0"]
    assert batch.world_from_ego.dtype == torch.float64 and batch.centerlines.shape == (2, 5, 7)


def test_collate_of_nothing_is_an_error():
    with pytest.raises(ValueError, match="no samples"):
        collate_samples([])


def test_with_frames_keeps_the_chosen_frames_and_moves_the_reference():
    s = _sample(5, 2)
    sub = s.with_frames([1, 2, 4])
    assert sub.n_frames == 3 and sub.ref == 1
    assert sub.images[:, 0, 0, 0].tolist() == [2, 3, 5]  # frames 1, 2, 4
    assert sub.offsets_s.tolist() == [-1.0, 0.0, 2.0]
    assert torch.equal(sub.cam_from_ref_ground, s.cam_from_ref_ground[[1, 2, 4]])
    assert torch.equal(sub.K, s.K[[1, 2, 4]]) and torch.equal(sub.world_from_ego, s.world_from_ego[[1, 2, 4]])
    assert sub.sample_id == s.sample_id and torch.equal(sub.control_points, s.control_points)
    assert s.n_frames == 5 and s.ref == 2  # the original is untouched
    with pytest.raises(ValueError, match="reference"):
        s.with_frames([0, 1])


def test_truth_and_reference_image():
    s = _sample(3, 1, lanes=3)
    truth = s.truth()
    assert truth.sample_id == s.sample_id and len(truth) == 3
    np.testing.assert_array_equal(truth.control_points, s.control_points.double().numpy())
    assert truth.edges.tolist() == [[0, 1]]
    image = s.reference_image()
    assert image.shape == (4, 6, 3) and (image == 2).all()  # frame 1 is filled with 2


def test_to_moves_every_tensor_and_the_lists_of_tensors():
    batch = collate_samples([_sample(2, 0), _sample(1, 0)])
    moved = batch.to("meta")
    for name in ("images", "K", "ego_from_cam", "world_from_ego", "cam_from_ref_ground", "offsets_s", "frame_mask",
                 "ref", "centerlines"):
        assert getattr(moved, name).device.type == "meta", name
    assert all(c.device.type == "meta" for c in moved.control_points + moved.adjacency)
    assert moved.sample_id == batch.sample_id and moved.missing == batch.missing
    assert batch.images.device.type == "cpu"  # a new batch, the old one as it was
    assert isinstance(moved, Batch)


def test_collate_pads_frames_and_keeps_lanes_in_lists():
    ds = LaneGraphDataset([LazySyntheticSequence(11, SynthConfig(width=160, height=96, duration_s=6.0))], FrameSampling(past=1, future=1, spacing_s=2.0))
    batch = collate_samples([ds[0], ds[6]])
    assert batch.images.shape == (2, 3, 3, 96, 160)
    assert batch.frame_mask.tolist() == [[True, True, False], [True, True, True]]
    assert batch.images[0, 2].abs().sum() == 0
    assert len(batch.control_points) == 2 and batch.centerlines.shape == (2, 196, 200)
