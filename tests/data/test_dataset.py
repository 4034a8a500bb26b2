import numpy as np
import pytest
import torch

from lanegraph.data.dataset import FrameSampling, LaneGraphDataset, SceneGroupedSampler, open_sequences
from lanegraph.data.synthetic_splits import LazySyntheticSequence, split_seeds
from lanegraph.geometry.bev_warp import cam_from_reference_ground
from lanegraph.sim.dataset_writer import generate_dataset
from lanegraph.sim.world import SynthConfig

CFG = SynthConfig(width=160, height=96, duration_s=6.0)


def _synthetic(n=2):
    return [LazySyntheticSequence(s, CFG) for s in (11, 12)[:n]]


def test_fixed_sampling_shapes_and_missing_frames(capsys):
    ds = LaneGraphDataset(_synthetic(1), FrameSampling(past=1, future=1, spacing_s=2.0))
    assert len(ds) == 13  # keyframes at 0, 0.5, …, 6 s
    first = ds[0]  # t = 0: no past frame exists
    assert first.images.shape == (2, 3, 96, 160) and first.images.dtype == torch.uint8
    assert first.missing == 1 and first.ref == 0
    assert "not in the sequence" in capsys.readouterr().err
    mid = ds[6]  # t = 3 s: frames at 1, 3, 5 s
    assert mid.images.shape[0] == 3 and mid.ref == 1 and mid.missing == 0
    torch.testing.assert_close(mid.offsets_s, torch.tensor([-2.0, 0.0, 2.0]))
    assert mid.cam_from_ref_ground.shape == (3, 4, 4) and mid.K.shape == (3, 3, 3)
    # The reference frame's own transform is its camera-from-cam-ground.
    seq = ds.sequences[0]
    expected = cam_from_reference_ground(seq.camera.ego_from_cam, seq.frames[36].world_from_ego, seq.frames[36].world_from_ego)
    np.testing.assert_allclose(mid.cam_from_ref_ground[1].numpy(), expected, atol=1e-5)
    g = mid.control_points.shape[0]
    assert mid.control_points.shape == (g, 3, 2) and mid.adjacency.shape == (g, g)
    assert mid.centerlines.shape == (196, 200) and mid.centerlines.sum() > 0
    assert mid.sample_id == "synth000011/000036"


def test_single_frame_and_future_only():
    ds = LaneGraphDataset(_synthetic(1), FrameSampling(past=0, future=0))
    assert ds[3].images.shape[0] == 1
    ds = LaneGraphDataset(_synthetic(1), FrameSampling(past=0, future=2, spacing_s=1.0))
    s = ds[2]
    assert s.ref == 0 and s.offsets_s.tolist() == [0.0, 1.0, 2.0]


def test_random_sampling_is_reproducible_and_changes_with_epoch():
    sampling = FrameSampling(past=1, future=1, window_s=2.0)
    a = LaneGraphDataset(_synthetic(1), sampling, seed=3)
    b = LaneGraphDataset(_synthetic(1), sampling, seed=3)
    assert a.frame_positions(6) == b.frame_positions(6)
    offsets = set()
    for epoch in range(6):
        a.set_epoch(epoch)
        positions, ref, _ = a.frame_positions(6)
        assert positions[ref] == 36 and all(abs(p - 36) <= 24 for p in positions)
        offsets.add(tuple(positions))
    assert len(offsets) > 1


def test_disk_and_synthetic_sources_give_the_same_samples(tmp_path):
    generate_dataset(tmp_path, 1, seed=11, config=CFG, val_fraction=0.0, progress=False)
    disk = LaneGraphDataset(open_sequences(str(tmp_path), "train"), FrameSampling(1, 1, 2.0))
    synth = LaneGraphDataset(_synthetic(1), FrameSampling(1, 1, 2.0))
    a, b = disk[6], synth[6]
    assert a.sample_id == b.sample_id
    torch.testing.assert_close(a.control_points, b.control_points)
    torch.testing.assert_close(a.cam_from_ref_ground, b.cam_from_ref_ground)
    # JPEG: close, not equal.
    assert (a.images.float() - b.images.float()).abs().mean() < 4


def test_scene_grouped_sampler_visits_scenes_one_at_a_time():
    ds = LaneGraphDataset(_synthetic(2), FrameSampling(0, 0))
    order = list(SceneGroupedSampler(ds, seed=0))
    assert sorted(order) == list(range(len(ds)))
    scenes = [ds.index[i][0] for i in order]
    assert sum(1 for a, b in zip(scenes, scenes[1:]) if a != b) == 1


def test_benchmark_splits_are_fixed_and_disjoint():
    train, val, test = split_seeds("train"), split_seeds("val"), split_seeds("test")
    assert len(train) == 1000 and len(val) == 50 and len(test) == 50
    assert not (set(train) & set(val)) and not (set(val) & set(test))
    assert [s.name for s in open_sequences("synthetic:val", limit=2)] == ["synth200000", "synth200001"]
    from lanegraph.errors import InputError

    with pytest.raises(InputError, match="unknown split"):
        open_sequences("synthetic:nope")


def test_cached_sequences_read_each_frame_once_and_stay_bounded():
    from lanegraph.data.dataset import cached_sequences

    seq = LazySyntheticSequence(23, SynthConfig(width=160, height=96, duration_s=4.0))
    calls = []
    original = seq.image

    def counting(position):
        calls.append(position)
        return original(position)

    seq.image = counting
    (cached,) = cached_sequences([seq], max_frames=16)
    ds = LaneGraphDataset([cached], FrameSampling(1, 1, spacing_s=1.0))
    plain = LaneGraphDataset([LazySyntheticSequence(23, SynthConfig(width=160, height=96, duration_s=4.0))],
                             FrameSampling(1, 1, spacing_s=1.0))
    for i in range(len(ds)):
        assert torch.equal(ds[i].images, plain[i].images)
    assert len(calls) == len(set(calls))  # in-order reading: every frame rendered once
    (small,) = cached_sequences([seq], max_frames=4)
    for i in range(len(ds)):
        LaneGraphDataset([small], FrameSampling(1, 1, spacing_s=1.0))[i]
    assert len(small._store.images) == 4  # bounded
