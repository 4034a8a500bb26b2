"""What `lanegraph bench paper` trains: budgets, scenes and the ablation's rows, read off the plan."""


def test_the_full_run_gives_every_main_model_12000_samples_from_600_scenes_and_the_ablation_one_budget():
    from pathlib import Path

    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset, SceneGroupedSampler
    from lanegraph.data.synthetic_splits import benchmark_sequences
    from lanegraph.config import config_to_dict
    from lanegraph.experiments.paper_plan import ABLATION_ROWS, RUNS, paper_configs, run_config

    configs = paper_configs(Path(__file__).resolve().parents[2] / "configs")  # the repository's configs/
    cfgs = {run.name: run_config(run, configs) for run in RUNS}
    main = [r.name for r in RUNS if r.group == "main"]
    assert sorted(main) == ["ours", "ours-seed1", "stetr", "stsu", "stsu-seed1"]
    for name in main:
        c = cfgs[name]
        assert c.optim.steps * c.optim.batch_size >= 12_000 and c.val_every == c.optim.steps // 4, name
        # The scenes the first 12,000 samples of the order visit (read off the order, nothing built).
        train = LaneGraphDataset(benchmark_sequences("train"), FrameSampling(0, 0))
        order = list(SceneGroupedSampler(train, c.seed, c.data.scenes_at_once, c.data.samples_per_scene))
        assert len({train.index[i][0] for i in order[:12_000]}) >= 600, name
        assert c.data.val_limit is None and c.data.val_frames_per_sequence, name  # all 50 val sequences
    assert len({(c.optim.lr, c.optim.batch_size, c.optim.warmup_steps, c.optim.steps) for n, c in cfgs.items()
                if n in main}) == 1
    assert {cfgs[n].seed for n in main} == {0, 1}
    ablation = [cfgs[r.name] for r in RUNS if r.group == "ablation"]
    assert len(ablation) == len(ABLATION_ROWS) == 4
    assert {c.optim.steps * c.optim.batch_size for c in ablation} == {6000}
    flags = [(c.data.random_frames, c.model.mask_unseen, c.data.window_s) for c in ablation]
    assert flags == [(False, False, 2.0), (True, False, 2.0), (True, True, 2.0), (True, True, 3.0)]
    assert flags[-1] == (cfgs["ours"].data.random_frames, cfgs["ours"].model.mask_unseen, cfgs["ours"].data.window_s)
    # The speed check: the last ablation row with the speed-ups off, nothing else changed.
    check = [r for r in RUNS if r.group == "speed check"]
    assert len(check) == 1
    slow, fast = config_to_dict(cfgs[check[0].name]), config_to_dict(ablation[-1])
    assert (slow["model"]["frozen_stem"], slow["model"]["attention_dropout"]) == (False, None)
    assert (fast["model"]["frozen_stem"], fast["model"]["attention_dropout"]) == (True, 0.0)
    slow["model"].update(frozen_stem=True, attention_dropout=0.0)
    assert slow == fast
