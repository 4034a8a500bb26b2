"""``lanegraph export``: a checkpoint of Ours as ONNX (opset 18), in the two parts online use runs.

- ``<name>.encoder.onnx`` — the per-frame work: image (1, 3, H, W) float in [0, 1] at the model's
  input size, K (1, 3, 3) for that size, cam_from_own_ground (1, 4, 4) → the frame's BEV map
  (1, C, Y, X) in its own cam-ground frame and its mask (1, 1, Y, X).
- ``<name>.onnx`` — aggregation and heads for a fixed number of frames T: the T cached maps
  (T, C, Y, X), masks (T, 1, Y, X) and own_from_ref_ground (T, 4, 4) → control_points (1, Q, 3, 2)
  in STSU's normalised BEV, existence_logits (1, Q, 3), edge_logits (1, Q, Q).

A runtime calls the encoder once per new frame, keeps the maps, and runs the second graph per
output — the streaming predictor's split (it needs a model with ``alignment="resample"``).

Both files carry the contract a runtime without lanegraph needs (``metadata_props``, docs/onnx.md):
the JSON document under :data:`CONTRACT_KEY` and a few flat keys (:func:`onnx_contract`).
"""

from __future__ import annotations

import inspect
import io
import json
import warnings
from pathlib import Path

import numpy as np
import torch
from torch import nn

from lanegraph.errors import InputError
from lanegraph.geometry.bev_warp import resample_bev

OPSET = 18
CONTRACT_KEY = "lanegraph.contract"
CONTRACT_FORMAT = "lanegraph-onnx/1"
ENCODER_IO = (["image", "K", "cam_from_own_ground"], ["bev", "mask"])
AGGREGATOR_IO = (["bev", "mask", "own_from_ref_ground"], ["control_points", "existence_logits", "edge_logits"])
#: Which of the 3 existence classes is "lane" (LaneHeads: lane / no object / unused; outputs_to_lane_graphs
#: reads class 0 of the softmax). tests/inference/test_onnx_export.py checks it against the decoding.
LANE_CLASS = 0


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


def _decision_rule(decoding=None) -> dict:
    """How :meth:`LaneGraph.decided` decides at ``decoding``'s thresholds (the checkpoint's edge decoding;
    default: the head's probability at 0.4),
    and whether a score equal to a threshold is kept and a self-loop survives (probed on tiny graphs), so
    the metadata follows the code if either changes."""
    from lanegraph.graph.edge_decoding import EdgeDecoding
    from lanegraph.graph.lane_graph import LaneGraph

    decoding = EdgeDecoding() if decoding is None else decoding
    lane_t, edge_t = decoding.exist_threshold, decoding.edge_threshold
    lane_at_t = LaneGraph(np.zeros((1, 3, 2)), np.array([lane_t])).decided(lane_t, edge_t)
    edges = LaneGraph(np.zeros((2, 3, 2)), np.ones(2), np.array([[0, 1], [0, 0]]),
                      np.array([edge_t, 1.0])).decided(lane_t, edge_t)
    kept = {tuple(e) for e in edges.edges.tolist()}
    return {
        "lane": {"score": "existence probability", "keep": ">=" if len(lane_at_t) else ">", "threshold": lane_t},
        "edge": {"score": "edge score (postprocessing.edge_decoding)", "keep": ">=" if (0, 1) in kept else ">", "threshold": edge_t,
                 "self_loops": (0, 0) in kept, "among": "the kept lanes only, renumbered 0, 1, ... in query order"},
    }


def _io(names: list[str], tensors, meanings: dict[str, str]) -> list[dict]:
    return [{"name": n, "shape": list(t.shape), "dtype": str(t.dtype).removeprefix("torch."), "meaning": meanings[n]}
            for n, t in zip(names, tensors)]


def _edge_decoding_rule(decoding) -> dict:
    """The checkpoint's edge decoding as a runtime without lanegraph applies it (docs/onnx.md, section 4)."""
    from lanegraph.graph.edge_decoding import CURVE_SAMPLES, FEATURES, GAP_SCALE_M

    rule = {"rule": decoding.rule, "chosen_on": decoding.chosen_on, "snap_ends": decoding.snap_ends}
    if decoding.rule == "probability":
        return rule | {"score": "the edge probability itself"}
    return rule | {
        "score": "for every pair (i, j), i = j included: sigmoid(weights[0] + sum_k weights[k + 1] * features[k])",
        "weights": list(decoding.weights), "features": list(FEATURES), "gap_scale_m": GAP_SCALE_M,
        "curve_samples": CURVE_SAMPLES,
        "definitions": {
            "p_ij": "the edge probability (sigmoid of edge_logits[i, j]); p_ji the reverse pair's",
            "e_i": "lane i's existence probability", "logit": "log(p / (1 - p)), p clipped to [1e-6, 1 - 1e-6]",
            "s": "gap_scale_m", "d": "P0 of lane j - P2 of lane i, metres", "gap": "|d|",
            "ahead": "d . u, u = lane i's unit end tangent", "aside": "|d x u| (2-D cross product)",
            "end_i to curve j": "distance from P2 of lane i to the nearest of lane j's curve_samples points "
                                "(t = k / (curve_samples - 1))",
            "start_j to curve i": "distance from P0 of lane j to the nearest of lane i's curve_samples points",
            "cos heading": "u . v, v = lane j's unit start tangent",
            "tangents": "end P2 - P1, start P1 - P0; the chord P2 - P0 where one is zero; normalised"},
        "snap": "with snap_ends: for every decided edge i -> j the end of i and the start of j move to their mean "
                "weighted by e_i, e_j; an end with several decided edges to the mean of its targets"}


def onnx_contract(model, config, frames: int, files: dict[str, Path], examples, decoding=None) -> dict:
    """The JSON contract stored in both files: everything a runtime without lanegraph needs to feed the
    graphs and decode their outputs into a decided lane graph (docs/onnx.md). Shapes and dtypes are the
    traced examples' (``examples`` = the two graphs' (inputs, outputs)); constants come from the code
    the torch path runs (encoder normalisation, decoding grid, LaneGraph.decided) and the checkpoint's edge
    ``decoding`` (:class:`~lanegraph.graph.edge_decoding.EdgeDecoding`; default: the head's probability)."""
    import lanegraph
    from lanegraph.graph.edge_decoding import EdgeDecoding
    from lanegraph.models.decoding import outputs_to_lane_graphs

    width, height = model.image_size
    grid = inspect.signature(outputs_to_lane_graphs).parameters["grid"].default  # the grid decoding maps into
    (x0, x1), (z0, z1) = grid.x_range_m, grid.z_range_m
    d = config.data
    # The window a runtime fills by default: the checkpoint's own evaluation window when it has T frames,
    # else the T - 1 frames before the reference (causal, as streaming runs).
    past, future = (d.past, d.future) if d.past + d.future + 1 == frames else (frames - 1, 0)
    (enc_in, enc_out), (agg_in, agg_out) = examples
    return {
        "format": CONTRACT_FORMAT,
        "lanegraph_version": lanegraph.__version__,
        "model": {"kind": config.model.kind, "frames": frames, "aggregation": model.aggregation,
                  "alignment": model.alignment, "mask_unseen": bool(model.mask_unseen), "queries": agg_out[0].shape[1]},
        "opset": OPSET,
        "dynamic_axes": [],
        "files": {"encoder": files["encoder"].name, "aggregator": files["aggregator"].name},
        "graphs": {
            "encoder": {
                "runs": "once per frame; keep its outputs for the aggregator",
                "inputs": _io(ENCODER_IO[0], enc_in, {
                    "image": "the frame, RGB, values in [0, 1], resized to the model's image size (preprocessing.image)",
                    "K": "intrinsics for the resized image (preprocessing.intrinsics)",
                    "cam_from_own_ground": "the frame's own cam-ground frame -> its camera (preprocessing.geometry)"}),
                "outputs": _io(ENCODER_IO[1], enc_out, {
                    "bev": "the frame's BEV features on bev_grid, in its own cam-ground frame",
                    "mask": "1 where the frame sees the BEV cell, else 0"}),
                "bev_grid": model.fov_grid.to_dict(),
            },
            "aggregator": {
                "runs": "once per output, on the encoder outputs of the window's T frames in any order",
                "inputs": _io(AGGREGATOR_IO[0], agg_in, {
                    "bev": "the T frames' encoder bev outputs, concatenated on axis 0",
                    "mask": "the T frames' encoder mask outputs, in the same order",
                    "own_from_ref_ground": "per frame: the reference's cam-ground frame -> the frame's own cam-ground "
                                           "frame (preprocessing.geometry)"}),
                "outputs": _io(AGGREGATOR_IO[1], agg_out, {
                    "control_points": "per query, 3 Bezier control points (x_n, y_n), normalised BEV (postprocessing)",
                    "existence_logits": "per query, logits of (lane, no object, unused)",
                    "edge_logits": "[0, i, j]: logit that the end of lane i joins the start of lane j"}),
                "missing_frames": "a window frame the recording lacks: feed bev and mask zeros and an identity "
                                  "own_from_ref_ground; the outputs equal the model's on the frames it has",
            },
        },
        "window": {"frames": frames, "past": past, "future": future, "spacing_s": d.eval_spacing_s,
                   "pick": "for each offset k * spacing_s (k = -past..future) the frame nearest in time, if within "
                           "0.6 x the median frame interval and not already picked; else missing"},
        "preprocessing": {
            "image": {"width": width, "height": height, "channels": "RGB", "layout": "NCHW", "dtype": "float32",
                      "value_range": [0.0, 1.0], "from_uint8": "divide by 255",
                      "resize": "bilinear with antialiasing (torch interpolate antialias=True, align_corners=False; "
                                "PIL BILINEAR on float values), only when the image is not width x height",
                      # float32 buffers written back as the decimals they were made from (0.485, not 0.48500001)
                      "normalization": {"mean": [float(f"{v:.7g}") for v in model.encoder.mean.flatten().tolist()],
                                        "std": [float(f"{v:.7g}") for v in model.encoder.std.flatten().tolist()],
                                        "applied": "inside the encoder graph; feed values in [0, 1]"}},
            "intrinsics": {
                "K_model": "S @ K for an image resized from W x H to width x height, with "
                           "S = [[sx, 0, 0.5*sx - 0.5], [0, sy, 0.5*sy - 0.5], [0, 0, 1]], sx = width / W, sy = height / H",
                "why": "pixel centres at integer coordinates: u' + 0.5 = (u + 0.5) * sx"},
            "geometry": {
                "frames": "ego: x forward, y left, z up; camera: OpenCV (x right, y down, z forward); "
                          "transforms a_from_b map b coordinates to a, 4x4, metres",
                "ego_from_cam_ground": "z axis = the optical axis ego_from_cam[:3, 2] with its z entry set to 0, "
                                       "normalised; y axis = (0, 0, -1); x axis = y x z (cross product); "
                                       "origin = (ego_from_cam[0, 3], ego_from_cam[1, 3], 0)",
                "cam_from_own_ground": "inv(ego_from_cam) @ ego_from_cam_ground (the same for every frame)",
                "own_from_ref_ground": "inv(ego_from_cam_ground) @ inv(world_from_ego[frame]) @ world_from_ego[ref] "
                                       "@ ego_from_cam_ground (identity for the reference itself)",
                "precision": "compute in float64, cast to the input dtype last"},
        },
        "postprocessing": {
            "existence": {"output": "existence_logits", "activation": "softmax", "axis": -1, "lane_index": LANE_CLASS},
            "control_points": {"output": "control_points", "x_m": "x_min + x_n * (x_max - x_min)",
                               "z_m": "z_max - y_n * (z_max - z_min)", "x_range_m": [x0, x1], "z_range_m": [z0, z1],
                               "frame": "the reference frame's cam-ground BEV (x right, z forward), metres"},
            "edges": {"output": "edge_logits", "activation": "sigmoid", "pairs": "every ordered pair (i, j), row-major"},
            "edge_decoding": _edge_decoding_rule(decoding or EdgeDecoding()),
            "decision": _decision_rule(decoding or EdgeDecoding()),
            "lane_graph": "docs/design.md 4.1: {sample_id, frame: cam_ground, lanes: [{control_points, score}], "
                          "edges: [[i, j, p]]}",
        },
    }


def _metadata(contract: dict, graph: str) -> dict[str, str]:
    """The ``metadata_props`` of one file: the contract plus flat keys for a quick look (all strings)."""
    width, height = contract["preprocessing"]["image"]["width"], contract["preprocessing"]["image"]["height"]
    return {
        CONTRACT_KEY: json.dumps(contract),
        "lanegraph.graph": graph,
        "lanegraph.version": contract["lanegraph_version"],
        "lanegraph.model_kind": contract["model"]["kind"],
        "lanegraph.frames": str(contract["model"]["frames"]),
        "lanegraph.image_size": json.dumps([width, height]),
    }


def _trace_to_onnx(graph: nn.Module, inputs, in_names: list[str], out_names: list[str]) -> bytes:
    """One graph exported with the TorchScript exporter (static shapes), as bytes."""
    buf = io.BytesIO()
    with warnings.catch_warnings():
        # torch's notices that dynamo=False is its legacy exporter (and that it calls one of its own
        # deprecated helpers): kept on purpose. The dynamo exporter would write the weights as external
        # data next to the file and log its constant folding, and its graphs are not the ones tested here.
        warnings.filterwarnings("ignore", message="You are using the legacy TorchScript-based ONNX export",
                                category=DeprecationWarning)
        warnings.filterwarnings("ignore", message="The feature will be removed", category=DeprecationWarning,
                                module=r"torch\.onnx\.")
        # The tracer flags every Python check on a tensor's shape (MultiheadAttention's and group_norm's
        # own argument checks in torch.nn.functional). The shapes are fixed by the example inputs (no
        # dynamic axes), so those checks hold for every input the graph accepts.
        warnings.filterwarnings("ignore", message="Converting a tensor to a Python boolean",
                                category=torch.jit.TracerWarning, module=r"torch\.nn\.functional$")
        # The same notice from our model code, as right for fixed shapes: the argument checks of
        # ImageEncoder.forward, warp_to_bev and resample_bev, the sine embeddings' check of a d_model that
        # decode reads off a shape, and its loop over the decoder layers' outputs. To go once that code
        # skips its checks while tracing (torch.jit.is_tracing()) and takes d_model and the layers as such.
        ours = r"lanegraph\.(geometry\.bev_warp|models\.(image_encoder|positional_encoding))$"
        warnings.filterwarnings("ignore", message="Converting a tensor to a Python boolean",
                                category=torch.jit.TracerWarning, module=ours)
        warnings.filterwarnings("ignore", message="Iterating over a tensor", category=torch.jit.TracerWarning,
                                module=r"lanegraph\.models\.temporal_bev$")
        # The BEV grid's cell centres become a constant of the graph: they are one, the grid is the model's.
        warnings.filterwarnings("ignore", message=r"torch\.as_tensor results are registered as constants",
                                category=torch.jit.TracerWarning, module=r"lanegraph\.geometry\.bev_warp$")
        torch.onnx.export(graph.eval(), inputs, buf, opset_version=OPSET, input_names=in_names,
                          output_names=out_names, dynamo=False)
    return buf.getvalue()


def export_onnx(checkpoint: str | Path, out: str | Path, frames: int = 3) -> dict[str, Path]:
    """Write ``out`` (aggregation + heads for ``frames`` frames) and ``out``'s ``.encoder.onnx`` sibling,
    each with the contract in its metadata (:func:`onnx_contract`), atomically."""
    from lanegraph.atomic_files import atomic_write_bytes
    from lanegraph.models.checkpoint import load_model

    try:
        import onnx
    except ImportError:
        raise InputError("export needs onnx (pip install 'lanegraph[onnx]')") from None
    if frames < 1:
        raise InputError(f"--frames: expected >= 1, got {frames}")
    model, config, metadata = load_model(checkpoint)
    model.eval()
    if getattr(model, "alignment", None) != "resample":
        raise InputError(f"{checkpoint}: export splits the model into a per-frame encoder and an aggregator, which "
                         "needs an Ours model with model.alignment=resample")
    out = Path(out)
    if out.suffix != ".onnx":
        raise InputError(f"{out}: expected a .onnx file name")
    files = {"encoder": out.with_name(out.stem + ".encoder.onnx"), "aggregator": out}
    enc_inputs, agg_inputs = _example_inputs(model, frames)
    parts = {"encoder": (FrameEncoderGraph(model), enc_inputs, ENCODER_IO),
             "aggregator": (AggregationGraph(model), agg_inputs, AGGREGATOR_IO)}
    with torch.no_grad():
        examples = [(inputs, graph(*inputs)) for graph, inputs, _ in parts.values()]
    from lanegraph.graph.edge_decoding import EdgeDecoding

    decoding = EdgeDecoding.of_checkpoint(metadata, "model", str(checkpoint))
    contract = onnx_contract(model, config, frames, files, examples, decoding)
    protos = {}
    for name, (graph, inputs, (in_names, out_names)) in parts.items():
        proto = onnx.load_from_string(_trace_to_onnx(graph, inputs, in_names, out_names))
        onnx.helper.set_model_props(proto, _metadata(contract, name))
        proto.doc_string = f"lanegraph {name} graph; the contract is the JSON under metadata '{CONTRACT_KEY}' (docs/onnx.md)"
        protos[name] = proto
    for name, proto in protos.items():  # both traced before either is written
        atomic_write_bytes(files[name], proto.SerializeToString())
    return files


def read_contract(path: str | Path) -> dict:
    """The contract stored in an exported file (either of the two), as a dict."""
    import onnx
    from google.protobuf.message import DecodeError

    from lanegraph.input_files import parse_json, read_bytes

    try:
        proto = onnx.load_from_string(read_bytes(path, "ONNX model", limit=None))
    except DecodeError:
        raise InputError(f"{path}: not an ONNX model") from None
    props = {p.key: p.value for p in proto.metadata_props}
    if CONTRACT_KEY not in props:
        raise InputError(f"{path}: no '{CONTRACT_KEY}' metadata (not written by lanegraph export)")
    return parse_json(props[CONTRACT_KEY], f"{path}: metadata {CONTRACT_KEY}")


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
