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


@pytest.fixture(scope="session")
def drive(tmp_path_factory):
    """A 4 s synthetic drive as an MP4 at 6 fps, its poses (CSV with quaternions, 4x the frame rate) and camera.json."""
    import csv
    import json

    import cv2
    import numpy as np
    from scipy.spatial.transform import Rotation

    from lanegraph.data.pose_track import PoseTrack
    from lanegraph.data.synthetic_splits import LazySyntheticSequence
    from lanegraph.sim.world import SynthConfig

    root = tmp_path_factory.mktemp("video")
    seq = LazySyntheticSequence(33, SynthConfig(width=160, height=96, duration_s=4.0, rate_hz=6.0, keyframe_every=3))
    writer = cv2.VideoWriter(str(root / "drive.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 6.0, (160, 96))
    for pos in range(len(seq.frames)):
        writer.write(cv2.cvtColor(seq.image(pos), cv2.COLOR_RGB2BGR))
    writer.release()
    times = np.array([f.timestamp_s for f in seq.frames])
    fine = np.arange(0, times[-1] + 1e-9, 1 / 24)  # poses at 24 Hz, interpolated back to the frames
    track = PoseTrack(times, np.stack([f.world_from_ego for f in seq.frames]))
    with open(root / "poses.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["timestamp_s", "tx", "ty", "tz", "qw", "qx", "qy", "qz"])
        for t, m in zip(fine, track.at(fine)):
            x, y, z, qw = Rotation.from_matrix(m[:3, :3]).as_quat()
            w.writerow([t, *m[:3, 3], qw, x, y, z])
    (root / "camera.json").write_text(json.dumps(seq.camera.to_dict()))
    return root, seq
