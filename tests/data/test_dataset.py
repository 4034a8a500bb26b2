import numpy as np
import pytest
import torch

from lanegraph.data.dataset import FrameSampling, LaneGraphDataset, SceneGroupedSampler, open_sequences
from lanegraph.data.synthetic_splits import LazySyntheticSequence, split_seeds
from lanegraph.errors import InputError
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


def _count_calls(seq, method: str) -> list:
    """Wrap ``seq.<method>(position)`` so that every call's position is recorded in the returned list."""
    calls, original = [], getattr(seq, method)

    def counting(position):
        calls.append(position)
        return original(position)

    setattr(seq, method, counting)
    return calls


def test_cached_sequences_read_each_frame_once_and_stay_bounded():
    from lanegraph.data.dataset import cached_sequences

    seq = LazySyntheticSequence(23, SynthConfig(width=160, height=96, duration_s=4.0))
    calls = _count_calls(seq, "image")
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


def test_cached_sequences_keep_frame_lists_and_labels_once_read():
    """What a cached sequence read once (camera, frame list, labels) is not asked of the sequence again: for a
    synthetic one each would rebuild the scene once the scene cache has moved on."""
    from lanegraph.data.dataset import cached_sequences

    seq = LazySyntheticSequence(23, SynthConfig(width=160, height=96, duration_s=4.0))
    calls = _count_calls(seq, "label")
    (cached,) = cached_sequences([seq], max_frames=None)
    first = [cached.label(p) for p in cached.labelled_positions()]
    again = [cached.label(p) for p in cached.labelled_positions()]
    assert calls == cached.labelled_positions() and all(a is b for a, b in zip(first, again))
    assert cached.frames is cached.frames and cached.camera is cached.camera


def test_frames_per_sequence_keeps_evenly_spaced_labelled_frames_of_every_sequence():
    from lanegraph.data.dataset import evenly_spaced

    assert evenly_spaced(list(range(41)), 6) == [0, 8, 16, 24, 32, 40]
    assert evenly_spaced([3, 5], 6) == [3, 5] and evenly_spaced([1, 2, 3], 1) == [2]
    seqs = [LazySyntheticSequence(s, SynthConfig(width=160, height=96, duration_s=4.0)) for s in (23, 24)]
    full = LaneGraphDataset(seqs, FrameSampling(0, 0))
    ds = LaneGraphDataset(seqs, FrameSampling(0, 0), frames_per_sequence=3)
    labelled = seqs[0].labelled_positions()
    assert ds.index == [(si, p) for si in (0, 1) for p in (labelled[0], labelled[len(labelled) // 2], labelled[-1])]
    assert len(full) == 2 * len(labelled) > len(ds)
    with pytest.raises(InputError, match="frames_per_sequence: expected >= 1"):
        LaneGraphDataset(seqs, FrameSampling(0, 0), frames_per_sequence=0)


def test_random_frames_keep_one_to_all_frames_with_the_reference_reproducibly():
    sampling = FrameSampling(past=1, future=1, window_s=2.0, random_frames=True)
    a = LaneGraphDataset(_synthetic(1), sampling, seed=3)
    b = LaneGraphDataset(_synthetic(1), sampling, seed=3)
    sizes, windows = [], set()
    for epoch in range(40):
        a.set_epoch(epoch)
        b.set_epoch(epoch)
        for item in range(4, 9):  # t = 2 … 4 s of a 6 s sequence: every offset within ±2 s exists
            positions, ref, missing = a.frame_positions(item)
            assert (positions, ref, missing) == b.frame_positions(item)  # from (seed, epoch, item)
            ref_pos = a.index[item][1]
            assert positions[ref] == ref_pos and missing == 0  # dropped frames are not "missing" ones
            assert positions == sorted(positions) and all(0 < abs(p - ref_pos) <= 24 for p in positions if p != ref_pos)
            sizes.append(len(positions))
            windows.add(tuple(np.sign(np.array(positions) - ref_pos)))
    assert set(sizes) == {1, 2, 3}
    assert all(abs(sizes.count(n) / len(sizes) - 1 / 3) < 0.12 for n in (1, 2, 3))
    assert windows == {(0,), (-1, 0), (0, 1), (-1, 0, 1)}  # two frames: the past one or the future one
    # A sample holds the frames it says.
    a.set_epoch(0)
    s = a[6]
    assert s.images.shape[0] == s.offsets_s.shape[0] == len(a.frame_positions(6)[0]) and s.offsets_s[s.ref] == 0
    # Another seed draws other windows.
    c = LaneGraphDataset(_synthetic(1), sampling, seed=4)
    assert [c.frame_positions(i) for i in range(4, 9)] != [a.frame_positions(i) for i in range(4, 9)]


def test_random_frames_sizes_and_subsets_are_uniform():
    sampling = FrameSampling(past=2, future=2, window_s=3.0, random_frames=True)
    full = FrameSampling(past=2, future=2, window_s=3.0)
    sizes, kept_past = np.zeros(6), 0
    for k in range(3000):
        off = sampling.offsets(np.random.default_rng([0, 0, k]))
        assert (off == 0).sum() == 1 and np.all(np.diff(off) > 0)
        assert set(off) <= set(full.offsets(np.random.default_rng([0, 0, k])))  # kept offsets: the full window's
        sizes[len(off)] += 1
        kept_past += int((off < 0).sum())
    np.testing.assert_allclose(sizes[1:] / 3000, 0.2, atol=0.03)  # 1 … 5 frames, equally often
    assert abs(kept_past / sizes[1:].dot(np.arange(5)) - 0.5) < 0.03  # past and future frames kept alike
    # Off (the default), and in evaluation (fixed spacing), every frame is requested.
    assert len(full.offsets(np.random.default_rng(0))) == 5
    fixed = FrameSampling(past=2, future=2, spacing_s=2.0, random_frames=True)
    np.testing.assert_array_equal(fixed.offsets(None), [-4.0, -2.0, 0.0, 2.0, 4.0])
    ds = LaneGraphDataset(_synthetic(1), FrameSampling(1, 1, spacing_s=2.0, random_frames=True), seed=3)
    assert all(len(ds.frame_positions(i)[0]) == 3 for i in range(4, 9))


def test_a_3_s_window_puts_the_2_s_test_spacing_inside_the_training_range():
    sampling = FrameSampling(past=1, future=1, window_s=3.0)
    offsets = np.stack([sampling.offsets(np.random.default_rng([0, 0, k])) for k in range(2000)])
    assert offsets[:, 0].min() >= -3.0 and offsets[:, 0].max() <= -0.25
    assert offsets[:, 2].min() >= 0.25 and offsets[:, 2].max() <= 3.0
    assert (np.abs(offsets[:, [0, 2]]) > 2.0).mean() > 0.25  # beyond ±2 s: 2 s is no longer the edge
    ds = LaneGraphDataset(_synthetic(1), sampling, seed=0)
    positions, _, missing = ds.frame_positions(6)  # t = 3 s of 6 s: every offset within ±3 s exists
    assert len(positions) == 3 and missing == 0 and all(abs(p - 36) <= 36 for p in positions)


def _fake_dataset(per_scene: list[int]) -> LaneGraphDataset:
    """A dataset of nothing but its index: scene s has per_scene[s] samples (what the sampler reads)."""
    ds = LaneGraphDataset.__new__(LaneGraphDataset)
    ds.index = [(s, k) for s, n in enumerate(per_scene) for k in range(n)]
    return ds


def test_samples_per_scene_caps_each_scene_and_visits_every_scene_each_epoch():
    ds = _fake_dataset([41] * 30 + [3])
    sampler = SceneGroupedSampler(ds, seed=1, scenes_at_once=4, samples_per_scene=5)
    assert len(sampler) == 30 * 5 + 3
    epochs = []
    for epoch in range(2):
        sampler.set_epoch(epoch)
        order = list(sampler)
        assert len(order) == len(sampler) and len(set(order)) == len(order)
        per = {}
        for item in order:
            per.setdefault(ds.index[item][0], []).append(item)
        assert len(per) == 31 and max(len(v) for v in per.values()) == 5 and len(per[30]) == 3
        # Scenes come a group at a time: the first 20 samples come from at most 4 scenes.
        assert len({ds.index[i][0] for i in order[:20]}) <= 4
        epochs.append(order)
    assert set(epochs[0]) != set(epochs[1])  # other samples of each scene in another epoch
    again = SceneGroupedSampler(ds, seed=1, scenes_at_once=4, samples_per_scene=5)
    again.set_epoch(1)
    assert list(again) == epochs[1]  # reproducible from (seed, epoch)


def test_scenes_visited_counts_the_scenes_of_the_first_samples_of_the_order_across_epochs():
    """Two scenes at a time over four: 10 samples come from 2 scenes, a whole epoch from all 4, five epochs from
    the same 4; one scene at a time with each capped at 2 samples: 3 samples come from 2 scenes."""
    sampler = SceneGroupedSampler(_fake_dataset([5] * 4), seed=0, scenes_at_once=2)
    assert [sampler.scenes_visited(n) for n in (0, 1, 10, 20, 100)] == [0, 1, 2, 4, 4]
    capped = SceneGroupedSampler(_fake_dataset([5] * 4), seed=0, scenes_at_once=1, samples_per_scene=2)
    assert len(capped) == 8 and capped.scenes_visited(8) == 4 and capped.scenes_visited(3) == 2
    first = list(capped)  # read off the order itself: the scenes of epoch 0's first 5 samples
    assert capped.scenes_visited(5) == len({i // 5 for i in first[:5]}) == 3  # item i belongs to scene i // 5
    capped.set_epoch(1)
    assert capped.scenes_visited(5) == 3 and capped.scenes_visited(10) == 4  # from epoch 0, whatever the sampler's
    assert SceneGroupedSampler(_fake_dataset([]), seed=0).scenes_visited(10) == 0


def test_without_a_cap_the_order_is_the_one_earlier_releases_trained_with():
    ds = _fake_dataset([7, 5, 9])
    capped = SceneGroupedSampler(ds, seed=3, scenes_at_once=2, samples_per_scene=None)
    assert len(capped) == 21 and sorted(capped) == list(range(21))
    rng = np.random.default_rng([3, 0])  # the original recipe: scenes permuted, then each group's samples
    scenes = rng.permutation([0, 1, 2]).tolist()
    by = {0: list(range(7)), 1: list(range(7, 12)), 2: list(range(12, 21))}
    want = [i for g in (scenes[:2], scenes[2:]) for i in rng.permutation([j for s in g for j in by[s]]).tolist()]
    assert list(capped) == want
    with pytest.raises(InputError, match="samples_per_scene"):
        SceneGroupedSampler(ds, samples_per_scene=0)
