import pytest
from conftest import TINY_MODEL


@pytest.fixture(scope="module")
def tiny_overrides(tiny_dataset):
    return (f"data.train={tiny_dataset}", f"data.val={tiny_dataset}", "data.val_limit=1", "optim.batch_size=1",
            *TINY_MODEL)


def test_bench_train_splits_time_into_batches_and_steps_and_counts_scenes(tiny_overrides):
    from lanegraph.experiments.speed import bench_train, machine_description

    r = bench_train(None, tiny_overrides, steps=2, warmup_steps=1, schedule_samples=5)
    assert r["steps"] == 2 and r["batch_size"] == 1 and r["samples_per_hour"] > 0
    per_sample = r["data_s_per_sample"] + r["step_s_per_sample"]
    assert r["samples_per_hour"] == pytest.approx(3600 / per_sample, rel=0.05)
    # The tiny dataset's train split is one sequence: any schedule visits exactly that one scene.
    assert r["training_scenes"] == 1 and r["distinct_scenes"] == 1
    assert r["machine"] == machine_description()


def test_the_machine_a_timing_ran_on_names_the_cpu_model(tmp_path):
    from lanegraph.experiments.speed import cpu_model, machine_description

    intel = tmp_path / "intel"
    intel.write_text("processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R) Platinum 8488C\n"
                     "flags\t\t: fpu amx_bf16\n\nprocessor\t: 1\nmodel name\t: Intel(R) Xeon(R) Platinum 8488C\n")
    assert cpu_model(str(intel)) == "Intel(R) Xeon(R) Platinum 8488C"
    arm = tmp_path / "arm"  # aarch64 kernels name no model: the platform's answer, or None
    arm.write_text("processor\t: 0\nBogoMIPS\t: 50.00\nCPU part\t: 0xd0c\n")
    import platform

    assert cpu_model(str(arm)) == (platform.processor() or None) == cpu_model(str(tmp_path / "missing"))
    here = cpu_model()
    described = machine_description()
    assert described.endswith(" cores, torch " + __import__("torch").__version__.split("+")[0])
    assert (f"({here})" in described) == (here is not None)
