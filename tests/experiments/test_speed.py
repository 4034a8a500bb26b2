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
