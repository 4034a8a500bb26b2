"""examples/onnx_predict.py: an exported model run with ONNX Runtime and numpy alone, from its metadata, gives
lanegraph's own decided lane graphs on the same frames — and never imports torch or lanegraph.

The clip is larger than the model's input (160×96 against 96×64: resize and K rescale), its first and last frames
lack window frames (the padding), and the model is a tiny untrained one whose heads are scaled so that its decided
graphs keep some lanes and edges and drop others."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ort = pytest.importorskip("onnxruntime", reason="the onnx extra")
pytest.importorskip("PIL", reason="the example reads images with Pillow")

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "onnx_predict.py"
CLIP_STEP = 6  # every 6th synthetic frame (12 Hz): frames 0.5 s apart, windows of ±2 s
CLIP_FRAMES = 9
CP_TOL_M = 1e-3
SCORE_TOL = 1e-4
MARGIN = 1e-5  # least distance of a decided score from its threshold


def _example():
    """The example as a module (it imports numpy, onnxruntime and PIL only)."""
    spec = importlib.util.spec_from_file_location("onnx_predict", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _checkpoint(root: Path) -> Path:
    """The export test's tiny model with 12 queries and heads scaled: existence and edge probabilities spread over
    (0, 1) instead of sitting near 1/3 and 1/2, so a wrong decoding or rule changes the decided graph."""
    from test_onnx_export import _checkpoint as tiny_checkpoint

    from lanegraph.models.checkpoint import load_model, save_checkpoint

    model, cfg, _ = load_model(tiny_checkpoint(root / "tiny", "model.alignment=resample", "model.n_queries=12"))
    with torch.no_grad():
        model.heads.existence.weight.mul_(8.0)
        model.heads.edge[-1].weight.mul_(20.0)
        model.heads.edge[-1].bias.sub_(0.6)
    return save_checkpoint(root / "ours", model, cfg)


def _write_clip(folder: Path) -> Path:
    """A `lanegraph predict --input` image folder: PNG frames (lossless: both sides read the same pixels),
    camera.json and poses.jsonl."""
    import cv2
    from tiny_ours import CFG

    from lanegraph.data.synthetic_splits import LazySyntheticSequence

    seq = LazySyntheticSequence(21, CFG)
    (folder / "images").mkdir(parents=True)
    lines = []
    for k in range(CLIP_FRAMES):
        frame = seq.frames[k * CLIP_STEP]
        name = f"images/{k:03d}.png"
        cv2.imwrite(str(folder / name), cv2.cvtColor(seq.image(k * CLIP_STEP), cv2.COLOR_RGB2BGR))
        lines.append(json.dumps({"image": name, "timestamp_s": frame.timestamp_s,
                                 "world_from_ego": frame.world_from_ego.tolist()}))
    (folder / "poses.jsonl").write_text("\n".join(lines) + "\n")
    (folder / "camera.json").write_text(json.dumps(seq.camera.to_dict()))
    return folder


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The example run on the clip in a fresh interpreter, with its imports listed (-X importtime)."""
    from lanegraph.inference.onnx_export import export_onnx

    root = tmp_path_factory.mktemp("onnx_example")
    ck = _checkpoint(root)
    files = export_onnx(ck, root / "export" / "ours.onnx", frames=3)
    clip = _write_clip(root / "clip")
    out = root / "graphs.jsonl"
    proc = subprocess.run([sys.executable, "-X", "importtime", str(EXAMPLE), "--model", str(files["aggregator"]),
                           "--clip", str(clip), "--out", str(out)], capture_output=True, text=True, timeout=300, cwd=root)
    return ck, clip, out, proc


def test_the_example_imports_neither_torch_nor_lanegraph(run):
    _, _, _, proc = run
    assert proc.returncode == 0, proc.stderr[-3000:]
    # -X importtime: "import time: self | cumulative | module", one line per module imported.
    modules = {line.rsplit("|", 1)[1].strip() for line in proc.stderr.splitlines() if line.startswith("import time:")}
    assert {"numpy", "onnxruntime", "PIL.Image"} <= modules  # the list is real
    banned = sorted(m for m in modules if m.split(".")[0] in ("torch", "torchvision", "lanegraph"))
    assert banned == []
    assert [line for line in proc.stderr.splitlines() if not line.startswith("import time:")] == []


def test_the_examples_decided_graphs_are_lanegraphs(run):
    """Frame by frame: lanegraph's predict_batch(...)[0].decided() on the same clip and window (the checkpoint's
    evaluation setting, which the export wrote into the metadata) — same lanes, same edges."""
    from lanegraph.data.batch import collate_samples
    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
    from lanegraph.graph.lane_graph import LaneGraph
    from lanegraph.inference.onnx_export import _decision_rule
    from lanegraph.inference.predict import open_prediction_input, predict_batch
    from lanegraph.models.checkpoint import load_model

    rule = _decision_rule()
    ck, clip, out, proc = run
    assert proc.returncode == 0, proc.stderr[-3000:]
    model, config, _ = load_model(ck)
    model.eval()
    seqs = open_prediction_input(clip)
    sampling = FrameSampling(config.data.past, config.data.future, spacing_s=config.data.eval_spacing_s)
    ds = LaneGraphDataset(seqs, sampling, positions=[list(range(CLIP_FRAMES))])
    got = [json.loads(line) for line in out.read_text().splitlines()]
    assert len(got) == len(ds) == CLIP_FRAMES
    lanes = edges = dropped = missing = 0
    for k, graph in enumerate(got):
        sample = ds[k]
        missing += sample.missing
        full = predict_batch(model, collate_samples([sample]))[0]
        want = full.decided()
        assert graph["sample_id"] == want.sample_id == f"clip/{k}"
        assert graph["frame"] == "cam_ground"
        LaneGraph.from_dict(graph, "example output")  # the design's format
        # Every decision away from its threshold by far more than float32 noise (ONNX Runtime and PyTorch agree to
        # ~1e-7 here), or either side could decide it its own way.
        lane_t, edge_t = rule["lane"]["threshold"], rule["edge"]["threshold"]
        among_kept = full.thresholded(lane_t)
        assert np.abs(full.scores - lane_t).min() > MARGIN and np.abs(among_kept.edge_scores - edge_t).min() > MARGIN
        cp = np.array([lane["control_points"] for lane in graph["lanes"]]).reshape(-1, 3, 2)
        assert cp.shape == want.control_points.shape, graph["sample_id"]
        np.testing.assert_allclose(cp, want.control_points, atol=CP_TOL_M, rtol=0, err_msg=graph["sample_id"])
        np.testing.assert_allclose([lane["score"] for lane in graph["lanes"]], want.scores, atol=SCORE_TOL, rtol=0)
        assert [tuple(e[:2]) for e in graph["edges"]] == [tuple(e) for e in want.edges.tolist()], graph["sample_id"]
        np.testing.assert_allclose([e[2] for e in graph["edges"]], want.edge_scores, atol=SCORE_TOL, rtol=0)
        lanes, edges, dropped = lanes + len(want), edges + len(want.edges), dropped + len(full) - len(want)
    # What the comparison covered: lanes and edges kept, lanes dropped, windows with frames missing.
    assert lanes > CLIP_FRAMES and edges > 0 and dropped > 0 and missing > 0


def test_the_examples_decoding_is_lanegraphs(exported_contract):
    """Random outputs decoded by the example from the metadata = outputs_to_lane_graphs(...)[0].decided()."""
    from lanegraph.models.decoding import outputs_to_lane_graphs

    g = torch.Generator().manual_seed(1)
    outputs = {"control_points": torch.rand(1, 12, 3, 2, generator=g),
               "existence_logits": 3 * torch.randn(1, 12, 3, generator=g),
               "edge_logits": 2 * torch.randn(1, 12, 12, generator=g)}
    want = outputs_to_lane_graphs(outputs)[0].decided()
    got = _example().decide(*(outputs[k][0].numpy() for k in ("control_points", "existence_logits", "edge_logits")),
                            exported_contract["postprocessing"])
    assert 0 < len(want) < 12 and 0 < len(want.edges)
    np.testing.assert_allclose([lane["control_points"] for lane in got["lanes"]], want.control_points, atol=1e-9, rtol=0)
    np.testing.assert_allclose([lane["score"] for lane in got["lanes"]], want.scores, atol=1e-6, rtol=0)
    assert [tuple(e[:2]) for e in got["edges"]] == [tuple(e) for e in want.edges.tolist()]


@pytest.mark.parametrize("snap", [False, True])
def test_the_examples_fused_edge_decoding_is_lanegraphs(exported_contract, snap):
    """A fused edge decoding (as bench edges writes into a checkpoint) applied by the example from the contract =
    lanegraph's decode_edges + decided on the same random outputs, snapped ends included."""
    from lanegraph.graph.edge_decoding import EdgeDecoding, decode_edges
    from lanegraph.inference.onnx_export import _decision_rule, _edge_decoding_rule
    from lanegraph.models.decoding import outputs_to_lane_graphs

    dec = EdgeDecoding("fused", (1.0, 0.8, -0.3, 0.3, 0.2, 0.1, 0.05, 0.1, 0.05, 0.1, 0.5), 0.35, snap_ends=snap)
    post = exported_contract["postprocessing"] | {"edge_decoding": _edge_decoding_rule(dec),
                                                  "decision": _decision_rule(dec)}
    post = json.loads(json.dumps(post))  # as a runtime reads it
    g = torch.Generator().manual_seed(2)
    outputs = {"control_points": torch.rand(1, 12, 3, 2, generator=g),
               "existence_logits": 3 * torch.randn(1, 12, 3, generator=g),
               "edge_logits": 2 * torch.randn(1, 12, 12, generator=g)}
    want = decode_edges(outputs_to_lane_graphs(outputs)[0], dec).decided(dec.exist_threshold, dec.edge_threshold)
    got = _example().decide(*(outputs[k][0].numpy() for k in ("control_points", "existence_logits", "edge_logits")),
                            post)
    assert 0 < len(want.edges)
    # torch's float32 softmax and sigmoid against the example's float64: ~1e-7 apart
    np.testing.assert_allclose([lane["control_points"] for lane in got["lanes"]], want.control_points, atol=1e-5, rtol=0)
    assert [tuple(e[:2]) for e in got["edges"]] == [tuple(e) for e in want.edges.tolist()]
    np.testing.assert_allclose([e[2] for e in got["edges"]], want.edge_scores, atol=1e-6, rtol=0)
    if snap:  # the ends moved: the decided edges' ends are closer than unsnapped
        plain = decode_edges(outputs_to_lane_graphs(outputs)[0], dec.but(snap_ends=False)).decided(0.3, 0.35)
        gap = lambda g: np.mean([np.linalg.norm(g.control_points[i, 2] - g.control_points[j, 0]) for i, j in g.edges])
        assert gap(want) < 0.9 * gap(plain)


@pytest.fixture(scope="module")
def exported_contract(run):
    from lanegraph.inference.onnx_export import read_contract

    ck, clip, out, _ = run
    return read_contract(out.parent / "export" / "ours.onnx")


def test_the_examples_preprocessing_is_the_models(tmp_path):
    """Image resize and K rescale (fit_images_to_model), the cam-ground frame (ego_from_cam_ground) and the
    window's frames (LaneGraphDataset.frame_positions), each against lanegraph's own code."""
    from PIL import Image
    from scipy.spatial.transform import Rotation

    from lanegraph.data.dataset import FrameSampling, LaneGraphDataset
    from lanegraph.data.sequence_format import FrameInfo
    from lanegraph.geometry.cam_ground import ego_from_cam_ground
    from lanegraph.models.image_encoder import fit_images_to_model

    example = _example()
    rgb = np.random.default_rng(0).integers(0, 256, (96, 160, 3), dtype=np.uint8)
    Image.fromarray(rgb).save(tmp_path / "frame.png")
    K = np.array([[120.0, 0.0, 81.0], [0.0, 130.0, 50.0], [0.0, 0.0, 1.0]])
    image, K_model = example.load_image(tmp_path / "frame.png", K, 96, 64)
    want_image, want_K = fit_images_to_model(torch.from_numpy(rgb.transpose(2, 0, 1).copy())[None],
                                             torch.from_numpy(K)[None], (96, 64))
    assert image.shape == (1, 3, 64, 96) and image.dtype == np.float32
    np.testing.assert_allclose(image, want_image.numpy(), atol=1e-5, rtol=0)
    np.testing.assert_allclose(K_model, want_K[0].numpy(), atol=1e-12, rtol=0)

    base = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # camera axes in ego: z forward, x right, y down
    ego_from_cam = np.eye(4)
    ego_from_cam[:3, :3] = Rotation.from_euler("zyx", [0.3, -0.08, 0.05]).as_matrix() @ base  # yawed, pitched, rolled
    ego_from_cam[:3, 3] = [1.4, -0.2, 1.6]
    np.testing.assert_allclose(example.ego_from_cam_ground(ego_from_cam), ego_from_cam_ground(ego_from_cam), atol=1e-12)

    times = np.array([0.0, 0.5, 1.0, 1.5, 3.5, 4.0, 4.6, 5.0])  # a gap and an uneven interval

    class Clip:
        frames = [FrameInfo(i, t, np.eye(4), False) for i, t in enumerate(times)]

    for past, future, spacing in ((1, 1, 2.0), (2, 0, 1.0), (0, 2, 0.5), (3, 1, 1.5)):
        ds = LaneGraphDataset([Clip()], FrameSampling(past, future, spacing), positions=[list(range(len(times)))])
        for ref in range(len(times)):
            assert example.window(times, ref, past, future, spacing) == ds.frame_positions(ref)[0], (past, future, ref)
