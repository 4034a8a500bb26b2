"""Fixtures shared by several test modules."""

import pytest

TINY_MODEL = ["model.image_width=160", "model.image_height=96", "model.d_model=32", "model.n_heads=2", "model.ffn_dim=32",
              "model.n_encoder=1", "model.n_decoder=2", "model.n_queries=8", "model.feature_channels=8",
              "model.bev_resolution_m=2.0", "model.bev_downsample=2"]


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """A §4.2 dataset of two short 160×96 synthetic sequences (one train, one val)."""
    from lanegraph.sim.dataset_writer import generate_dataset
    from lanegraph.sim.world import SynthConfig

    root = tmp_path_factory.mktemp("tiny_dataset")
    generate_dataset(root, 2, seed=40, config=SynthConfig(width=160, height=96, duration_s=3.0), val_fraction=0.5,
                     progress=False)
    return root


@pytest.fixture(scope="session")
def tiny_checkpoint(tiny_dataset, tmp_path_factory):
    """A tiny Ours checkpoint trained for two steps (its outputs are not meaningful, its shapes are)."""
    from lanegraph.config import load_config
    from lanegraph.training.trainer import Trainer

    out = tmp_path_factory.mktemp("tiny_run")
    cfg = load_config(None, [f"data.train={tiny_dataset}", f"data.val={tiny_dataset}", "data.val_limit=1", *TINY_MODEL,
                             "optim.steps=2", "val_every=100", "data.eval_spacing_s=1.0"])
    Trainer(cfg, out).run(progress=False)
    return out / "last.json"


@pytest.fixture(scope="session")
def tiny_resample_checkpoint(tiny_dataset, tmp_path_factory):
    """Like tiny_checkpoint, with alignment=resample (what streaming and video prediction need)."""
    from lanegraph.config import load_config
    from lanegraph.training.trainer import Trainer

    out = tmp_path_factory.mktemp("tiny_resample_run")
    cfg = load_config(None, [f"data.train={tiny_dataset}", f"data.val={tiny_dataset}", "data.val_limit=1", *TINY_MODEL,
                             "model.alignment=resample", "optim.steps=1", "val_every=100", "data.eval_spacing_s=1.0"])
    Trainer(cfg, out).run(progress=False)
    return out / "last.json"
