"""Lane graphs of a clip from a `lanegraph export`ed model, with ONNX Runtime and numpy only (no torch, no lanegraph).

    python examples/onnx_predict.py --model ours.onnx --clip CLIP --out graphs.jsonl

CLIP is a folder with camera.json ({"K": 3x3, "width": W, "height": H, "ego_from_cam": 4x4}) and poses.jsonl (or a
sequence's frames.jsonl): one line per frame, {"image": "images/000001.png", "timestamp_s": t, "world_from_ego": 4x4}.
Everything about the model (image size, window, pre- and post-processing, thresholds) is read from the metadata of
ours.onnx; ours.encoder.onnx must lie beside it. Writes one decided lane graph per frame as JSON Lines (lanegraph's
format, docs/design.md 4.1): metres, in that frame's cam-ground BEV (x right, z forward). See docs/onnx.md.
"""

import argparse
import json
import operator
import os
from pathlib import Path

import numpy as np
import onnxruntime as ort
from PIL import Image

KEEP = {">": operator.gt, ">=": operator.ge}


def session(path: Path) -> ort.InferenceSession:
    return ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])


def read_contract(sess: ort.InferenceSession, path: Path) -> dict:
    meta = sess.get_modelmeta().custom_metadata_map
    if "lanegraph.contract" not in meta:
        raise SystemExit(f"{path}: no lanegraph.contract metadata (not written by lanegraph export)")
    return json.loads(meta["lanegraph.contract"])


def ego_from_cam_ground(ego_from_cam: np.ndarray) -> np.ndarray:
    """(4, 4) the camera's cam-ground frame -> ego: on the ground below the camera, z along the optical axis
    projected on the ground, y down, x right (contract: preprocessing.geometry)."""
    forward = np.array([ego_from_cam[0, 2], ego_from_cam[1, 2], 0.0])
    z = forward / np.linalg.norm(forward)
    y = np.array([0.0, 0.0, -1.0])
    g = np.eye(4)
    g[:3, :3] = np.stack([np.cross(y, z), y, z], axis=1)
    g[:2, 3] = ego_from_cam[:2, 3]
    return g


def load_image(path: Path, K: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """An image file -> (1, 3, height, width) float32 RGB in [0, 1], and K (3, 3) for that size."""
    img = np.asarray(Image.open(path).convert("RGB"), dtype=np.float32) / 255.0  # (H, W, 3)
    h, w = img.shape[:2]
    if (w, h) != (width, height):
        # Antialiased bilinear on float values (PIL's "F" mode, one channel at a time), as the model's own
        # resize; rounding back to 8 bits first would move every pixel by up to half a grey level.
        img = np.stack([np.asarray(Image.fromarray(np.ascontiguousarray(img[..., c])).resize(
            (width, height), Image.Resampling.BILINEAR)) for c in range(3)], axis=-1)
        sx, sy = width / w, height / h  # pixel centres on integers: u' + 0.5 = (u + 0.5) * sx
        K = np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]]) @ K
    return np.ascontiguousarray(img.transpose(2, 0, 1)[None]), K


def window(times: np.ndarray, ref: int, past: int, future: int, spacing_s: float) -> list[int]:
    """The frames of the reference's window (positions, in time order): for each offset the nearest frame
    within 0.6 x the median frame interval; a frame that is not there (or already taken) is left out."""
    tol = 0.6 * float(np.median(np.diff(times))) if len(times) > 1 else 0.0
    picks = []
    for k in range(-past, future + 1):
        target = times[ref] + k * spacing_s
        p = ref if k == 0 else int(np.argmin(np.abs(times - target)))
        if k == 0 or (abs(times[p] - target) <= tol and p != ref and p not in picks):
            picks.append(p)
    return picks


def _logit(p: np.ndarray) -> np.ndarray:
    p = np.clip(p, 1e-6, 1 - 1e-6)
    return np.log(p) - np.log1p(-p)


def _unit(v: np.ndarray, chord: np.ndarray) -> np.ndarray:
    v = np.where((np.linalg.norm(v, axis=-1) > 1e-9)[..., None], v, chord)
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def edge_scores(metres: np.ndarray, score: np.ndarray, edge_p: np.ndarray, rule: dict) -> np.ndarray:
    """Every pair's edge score (Q, Q) by the contract's postprocessing.edge_decoding."""
    if rule["rule"] == "probability":
        return edge_p
    chord = metres[:, 2] - metres[:, 0]
    start, end = _unit(metres[:, 1] - metres[:, 0], chord), _unit(metres[:, 2] - metres[:, 1], chord)
    s = rule["gap_scale_m"]
    d = metres[None, :, 0] - metres[:, None, 2]  # [i, j]: end of i -> start of j, (Q, Q, 2)
    ahead = (d * end[:, None]).sum(-1)
    aside = np.abs(d[..., 0] * end[:, None, 1] - d[..., 1] * end[:, None, 0])
    t = np.linspace(0.0, 1.0, rule["curve_samples"])[:, None]
    pts = (1 - t) ** 2 * metres[:, None, 0] + 2 * t * (1 - t) * metres[:, None, 1] + t ** 2 * metres[:, None, 2]
    end_to_j = np.linalg.norm(pts[None, :] - metres[:, None, None, 2], axis=-1).min(-1)  # [i, j]
    start_to_i = np.linalg.norm(pts[:, None] - metres[None, :, None, 0], axis=-1).min(-1)  # [i, j]
    le = _logit(score)
    features = np.stack([_logit(edge_p), _logit(edge_p.T), np.broadcast_to(le[:, None], ahead.shape),
                         np.broadcast_to(le[None, :], ahead.shape), -np.linalg.norm(d, axis=-1) / s, ahead / s,
                         -aside / s, -end_to_j / s, -start_to_i / s, end @ start.T], axis=-1)  # rule["features"]
    w = np.asarray(rule["weights"])
    return 1.0 / (1.0 + np.exp(-np.clip(w[0] + features @ w[1:], -50, 50)))  # self-pairs too


def snap(metres: np.ndarray, score: np.ndarray, edges: list[tuple[int, int]]) -> np.ndarray:
    """The decided edges' ends moved together (postprocessing.edge_decoding.snap)."""
    out, ends, starts = metres.copy(), {}, {}
    for i, j in edges:
        target = (score[i] * metres[i, 2] + score[j] * metres[j, 0]) / (score[i] + score[j])
        ends.setdefault(i, []).append(target)
        starts.setdefault(j, []).append(target)
    for i, targets in ends.items():
        out[i, 2] = np.mean(targets, axis=0)
    for j, targets in starts.items():
        out[j, 0] = np.mean(targets, axis=0)
    return out


def decide(control_points: np.ndarray, existence_logits: np.ndarray, edge_logits: np.ndarray, post: dict) -> dict:
    """The aggregator's outputs for one sample -> the decided graph's lanes and edges (contract: postprocessing)."""
    logits = existence_logits.astype(np.float64)
    e = np.exp(logits - logits.max(-1, keepdims=True))
    score = (e / e.sum(-1, keepdims=True))[:, post["existence"]["lane_index"]]  # softmax over the 3 classes
    cp = control_points.astype(np.float64)
    (x0, x1), (z0, z1) = post["control_points"]["x_range_m"], post["control_points"]["z_range_m"]
    metres = np.stack([x0 + cp[..., 0] * (x1 - x0), z1 - cp[..., 1] * (z1 - z0)], axis=-1)  # (Q, 3, 2)
    edge_p = 1.0 / (1.0 + np.exp(-edge_logits.astype(np.float64)))  # sigmoid; [i, j]: end of i -> start of j
    rule = post.get("edge_decoding", {"rule": "probability", "snap_ends": False})
    edge_s = edge_scores(metres, score, edge_p, rule)
    lane_rule, edge_rule = post["decision"]["lane"], post["decision"]["edge"]
    kept = [q for q in range(len(score)) if KEEP[lane_rule["keep"]](score[q], lane_rule["threshold"])]
    pairs = [(a, b, i, j) for a, i in enumerate(kept) for b, j in enumerate(kept)
             if (a != b or edge_rule["self_loops"]) and KEEP[edge_rule["keep"]](edge_s[i, j], edge_rule["threshold"])]
    if rule["snap_ends"]:
        metres = snap(metres, score, [(i, j) for _, _, i, j in pairs if i != j])
    return {"lanes": [{"control_points": metres[q].tolist(), "score": float(score[q])} for q in kept],
            "edges": [[a, b, float(edge_s[i, j])] for a, b, i, j in pairs]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", required=True, type=Path, help="the aggregator FILE.onnx (FILE.encoder.onnx beside it)")
    ap.add_argument("--clip", required=True, type=Path, help="folder with camera.json and poses.jsonl (or frames.jsonl)")
    ap.add_argument("--out", required=True, type=Path, help="lane graphs, one JSON object a line")
    ap.add_argument("--past", type=int, help="frames before the reference (default: the metadata's window)")
    ap.add_argument("--future", type=int, help="frames after the reference (default: the metadata's window)")
    ap.add_argument("--spacing-s", type=float, help="seconds between window frames (default: the metadata's)")
    args = ap.parse_args()

    aggregator = session(args.model)
    contract = read_contract(aggregator, args.model)
    encoder = session(args.model.with_name(contract["files"]["encoder"]))
    image_spec = contract["preprocessing"]["image"]
    # Each input's shape and dtype, by graph: bev (T, C, Y, X), mask (T, 1, Y, X), own_from_ref_ground (T, 4, 4), ...
    spec = {g: {i["name"]: i for i in contract["graphs"][g]["inputs"]} for g in ("encoder", "aggregator")}
    agg = spec["aggregator"]
    win = contract["window"]
    past = win["past"] if args.past is None else args.past
    future = win["future"] if args.future is None else args.future
    spacing_s = win["spacing_s"] if args.spacing_s is None else args.spacing_s
    if past < 0 or future < 0 or past + future + 1 > win["frames"]:
        raise SystemExit(f"--past {past} --future {future}: the model takes at most {win['frames']} frames")

    camera = json.loads((args.clip / "camera.json").read_text())
    if camera.get("distortion"):
        raise SystemExit(f"{args.clip / 'camera.json'}: undistort the images first; this example takes pinhole cameras")
    K_clip, ego_from_cam = np.array(camera["K"], dtype=np.float64), np.array(camera["ego_from_cam"], dtype=np.float64)
    ground = ego_from_cam_ground(ego_from_cam)
    cam_from_own = (np.linalg.inv(ego_from_cam) @ ground)[None].astype(spec["encoder"]["cam_from_own_ground"]["dtype"])
    poses_file = args.clip / "poses.jsonl" if (args.clip / "poses.jsonl").exists() else args.clip / "frames.jsonl"
    frames = [json.loads(line) for line in poses_file.read_text().splitlines() if line.strip()]
    times = np.array([f["timestamp_s"] for f in frames], dtype=np.float64)
    world_from_ego = np.array([f["world_from_ego"] for f in frames], dtype=np.float64)

    cache: dict[int, list[np.ndarray]] = {}  # frame position -> its encoder outputs (bev, mask), while a window needs them
    lines = []
    for ref in range(len(frames)):
        picks = window(times, ref, past, future, spacing_s)
        cache = {p: v for p, v in cache.items() if p >= min(picks)}  # windows move forward: older frames are done
        for p in picks:
            if p not in cache:
                image, K = load_image(args.clip / frames[p]["image"], K_clip, image_spec["width"], image_spec["height"])
                cache[p] = encoder.run(None, {"image": image, "K": K[None].astype(spec["encoder"]["K"]["dtype"]),
                                              "cam_from_own_ground": cam_from_own})
        # A frame the window lacks stays zeros with a zero mask (and an identity pose): as if left out.
        bev, mask = (np.zeros(agg[n]["shape"], agg[n]["dtype"]) for n in ("bev", "mask"))
        own_from_ref = np.tile(np.eye(4), (agg["own_from_ref_ground"]["shape"][0], 1, 1))
        for t, p in enumerate(picks):
            bev[t], mask[t] = cache[p][0][0], cache[p][1][0]
            own_from_ref[t] = np.linalg.inv(ground) @ np.linalg.inv(world_from_ego[p]) @ world_from_ego[ref] @ ground
        own_from_ref = own_from_ref.astype(agg["own_from_ref_ground"]["dtype"])
        cp, existence, edge = aggregator.run(None, {"bev": bev, "mask": mask, "own_from_ref_ground": own_from_ref})
        graph = decide(cp[0], existence[0], edge[0], contract["postprocessing"])
        sample_id = f"{args.clip.name}/{frames[ref].get('index', ref)}"
        lines.append(json.dumps({"sample_id": sample_id, "timestamp_s": float(times[ref]), "frame": "cam_ground", **graph}))

    tmp = args.out.with_name(args.out.name + ".partial")  # written whole, then renamed: never half a file
    tmp.write_text("".join(line + "\n" for line in lines))
    os.replace(tmp, args.out)
    print(f"{args.out}: {len(lines)} lane graphs")


if __name__ == "__main__":
    main()
