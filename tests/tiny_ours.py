"""A tiny Ours model and synthetic batches of it, shared by the model tests."""

import torch

from lanegraph.data.batch import collate_samples
from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
from lanegraph.data.synthetic_splits import LazySyntheticSequence
from lanegraph.geometry.bev_grid import BEVGrid
from lanegraph.models.temporal_bev import TemporalBEVModel
from lanegraph.sim.world import SynthConfig

CFG = SynthConfig(width=160, height=96, duration_s=6.0)


def tiny_model(**kw):
    torch.manual_seed(0)
    args = dict(image_size=(160, 96), backbone="resnet18", feature_channels=16, output_stride=8,
                fov_grid=BEVGrid((-36.0, 36.0), (0.0, 60.0), 2.0), d_model=32, n_heads=2, ffn_dim=64, n_encoder=1,
                n_decoder=2, n_queries=10, bev_downsample=2)
    args.update(kw)
    return TemporalBEVModel(**args)


def batch(past, future, n=2):
    ds = LaneGraphDataset([LazySyntheticSequence(21, CFG)], FrameSampling(past, future, spacing_s=1.0))
    return collate_samples([ds[6 + k] for k in range(n)])
