import pytest
from conftest import TINY_MODEL


@pytest.fixture(scope="module")
def tiny_overrides(tiny_dataset):
    return (f"data.train={tiny_dataset}", f"data.val={tiny_dataset}", "data.val_limit=1", "optim.batch_size=1",
            *TINY_MODEL)


def test_bench_train_splits_time_into_batches_and_steps_and_counts_scenes(tiny_overrides):
    from lanegraph.experiments.speed import bench_train

    r = bench_train(None, tiny_overrides, steps=2, warmup_steps=1, schedule_samples=5)
    assert r["steps"] == 2 and r["batch_size"] == 1 and r["samples_per_hour"] > 0
    per_sample = r["data_s_per_sample"] + r["step_s_per_sample"]
    assert r["samples_per_hour"] == pytest.approx(3600 / per_sample, rel=0.05)
    # The tiny dataset's train split is one sequence: any schedule visits exactly that one scene.
    assert r["training_scenes"] == 1 and r["distinct_scenes"] == 1


def test_scenes_visited_follows_the_scene_grouped_order():
    """Two scenes at a time over four scenes: the first samples visit at most two, a whole epoch all four."""
    from lanegraph.data.dataset import LaneGraphDataset, SceneGroupedSampler
    from lanegraph.experiments.speed import _scenes_visited

    class FakeTrainer:  # what _scenes_visited reads of a trainer: its dataset and order
        def __init__(self, per_scene, scenes_at_once):
            self.train_set = LaneGraphDataset.__new__(LaneGraphDataset)
            self.train_set.index = [(s, k) for s in range(4) for k in range(per_scene)]  # len() reads it
            self.scenes_at_once = scenes_at_once

        def _order(self, epoch):
            sampler = SceneGroupedSampler(self.train_set, 0, self.scenes_at_once)
            sampler.set_epoch(epoch)
            return list(sampler)

        def epoch_length(self):
            return len(self.train_set.index)

    t = FakeTrainer(per_scene=5, scenes_at_once=2)
    assert _scenes_visited(t, 10) == 2 and _scenes_visited(t, 20) == 4 and _scenes_visited(t, 1) == 1
