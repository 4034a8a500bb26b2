"""``lanegraph export``: a checkpoint of Ours as ONNX (opset 18), in the two parts online use runs.

- ``<name>.encoder.onnx`` — the per-frame work: image (1, 3, H, W) float in [0, 1] at the model's
  input size, K (1, 3, 3) for that size, cam_from_own_ground (1, 4, 4) → the frame's BEV map
  (1, C, Y, X) in its own cam-ground frame and its mask (1, 1, Y, X).
- ``<name>.onnx`` — aggregation and heads for a fixed number of frames T: the T cached maps
  (T, C, Y, X), masks (T, 1, Y, X) and own_from_ref_ground (T, 4, 4) → control_points (1, Q, 3, 2)
  in STSU's normalised BEV, existence_logits (1, Q, 3), edge_logits (1, Q, Q).

A runtime calls the encoder once per new frame, keeps the maps, and runs the second graph per
output — the streaming predictor's split (it needs a model with ``alignment="resample"``).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from lanegraph.errors import InputError
from lanegraph.geometry.bev_warp import resample_bev

OPSET = 18


class FrameEncoderGraph(nn.Module):
    def __init__(self, model) -> None:
        super().__init__()
        self.model = model

    def forward(self, image: torch.Tensor, K: torch.Tensor, cam_from_own_ground: torch.Tensor):
        return self.model.own_frame_maps(image, K, cam_from_own_ground)


class AggregationGraph(nn.Module):
    def __init__(self, model) -> None:
        super().__init__()
        self.model = model

    def forward(self, bev: torch.Tensor, mask: torch.Tensor, own_from_ref_ground: torch.Tensor):
        aligned, m = resample_bev(bev, mask, own_from_ref_ground, self.model.fov_grid)
        out = self.model.decode(aligned[None], m[None])
        return out["control_points"], out["existence_logits"], out["edge_logits"]


def _example_inputs(model, frames: int):
    width, height = model.image_size
    f = 0.8 * width
    K = torch.tensor([[[f, 0.0, width / 2], [0.0, f, height / 2], [0.0, 0.0, 1.0]]])
    pose = torch.eye(4)[None]
    pose[0, 1, 3] = 1.5  # camera 1.5 m above its ground
    image = torch.rand(1, 3, height, width)
    with torch.no_grad():
        bev, mask = model.own_frame_maps(image, K, pose)
    rel = torch.eye(4).repeat(frames, 1, 1)
    rel[:, 2, 3] = torch.linspace(-4.0, 4.0, frames)  # frames a few metres behind and ahead
    return (image, K, pose), (bev.repeat(frames, 1, 1, 1), mask.repeat(frames, 1, 1, 1), rel)


def export_onnx(checkpoint: str | Path, out: str | Path, frames: int = 3) -> dict[str, Path]:
    """Write ``out`` (aggregation + heads for ``frames`` frames) and ``out``'s ``.encoder.onnx`` sibling."""
    from lanegraph.models.checkpoint import load_model

    try:
        import onnx  # noqa: F401
    except ImportError:
        raise InputError("export needs onnx (pip install 'lanegraph[onnx]')") from None
    if frames < 1:
        raise InputError(f"--frames: expected >= 1, got {frames}")
    model, _, _ = load_model(checkpoint)
    model.eval()
    if getattr(model, "alignment", None) != "resample":
        raise InputError(f"{checkpoint}: export splits the model into a per-frame encoder and an aggregator, which "
                         "needs an Ours model with model.alignment=resample")
    out = Path(out)
    if out.suffix != ".onnx":
        raise InputError(f"{out}: expected a .onnx file name")
    out.parent.mkdir(parents=True, exist_ok=True)
    enc_path = out.with_name(out.stem + ".encoder.onnx")
    enc_inputs, agg_inputs = _example_inputs(model, frames)
    written = {}
    for graph, inputs, path, in_names, out_names in (
        (FrameEncoderGraph(model), enc_inputs, enc_path, ["image", "K", "cam_from_own_ground"], ["bev", "mask"]),
        (AggregationGraph(model), agg_inputs, out, ["bev", "mask", "own_from_ref_ground"],
         ["control_points", "existence_logits", "edge_logits"]),
    ):
        tmp = path.with_name(path.name + ".partial")
        try:
            torch.onnx.export(graph.eval(), inputs, str(tmp), opset_version=OPSET, input_names=in_names,
                              output_names=out_names, dynamo=False)
            tmp.replace(path)
        finally:
            tmp.unlink(missing_ok=True)
        written[path.name] = path
    return {"encoder": enc_path, "aggregator": out}


def onnx_parity(checkpoint: str | Path, files: dict[str, Path], frames: int = 3, seed: int = 0) -> float:
    """Largest absolute difference between ONNX Runtime and PyTorch over both graphs, on random inputs."""
    import onnxruntime as ort

    from lanegraph.models.checkpoint import load_model

    model, _, _ = load_model(checkpoint)
    model.eval()
    torch.manual_seed(seed)
    enc_inputs, agg_inputs = _example_inputs(model, frames)
    worst = 0.0
    for path, graph, inputs in ((files["encoder"], FrameEncoderGraph(model), enc_inputs),
                                (files["aggregator"], AggregationGraph(model), agg_inputs)):
        sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        feed = {i.name: x.numpy() for i, x in zip(sess.get_inputs(), inputs)}
        got = sess.run(None, feed)
        with torch.no_grad():
            want = graph(*inputs)
        for g, w in zip(got, want):
            worst = max(worst, float(abs(torch.from_numpy(g) - w).max()))
    return worst
