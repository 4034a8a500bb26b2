"""``lanegraph predict --video``: a video with poses → one lane graph per frame and an overlay video, streamed."""

from __future__ import annotations

from pathlib import Path

from lanegraph.data.video_input import read_camera, read_poses, video_frames
from lanegraph.errors import InputError


def run_video_prediction(checkpoint: str | Path, video: str | Path, poses: str | Path, camera: str | Path,
                         out_dir: str | Path, past: int | None = None, future: int = 0, spacing_s: float | None = None,
                         fps: float | None = None, time_offset_s: float = 0.0, overlay: bool = True,
                         progress: bool = True) -> dict:
    """``lanegraph predict --video``: one lane graph per frame (predictions.jsonl) and an overlay video.

    Causal by default (``future`` 0: each frame's graph from it and its past frames); with future
    frames, a frame's graph comes out once they have arrived. Streaming (one backbone pass per
    frame) where the checkpoint allows it, else every output recomputes its frames. The outputs are
    written as ``predict --input`` writes them (:func:`~lanegraph.inference.predict.run_prediction`): an
    earlier run's removed first, this run's staged and moved into place at the end, predictions.jsonl last.
    """
    import cv2
    from tqdm import tqdm

    from lanegraph.atomic_files import move_into_place, staging_folder
    from lanegraph.graph.files import write_lane_graphs
    from lanegraph.inference.predict import OUTPUTS, OVERLAY, PREDICTIONS, start_clean
    from lanegraph.inference.streaming import StreamingPredictor
    from lanegraph.models.checkpoint import load_model
    from lanegraph.viz.prediction_picture import prediction_picture

    model, config, _ = load_model(checkpoint)
    model.eval()
    cam = read_camera(camera)
    track = read_poses(poses)
    past = config.data.past if past is None else past
    spacing = config.data.eval_spacing_s if spacing_s is None else spacing_s
    if getattr(model, "alignment", None) != "resample":
        raise InputError(f"{checkpoint}: video prediction streams frames and needs a model trained with "
                         "model.alignment=resample")
    stream = StreamingPredictor(model, cam, past, future, spacing)
    out = Path(out_dir)
    start_clean(out)  # the inputs are read: from here on the folder holds this run's outputs or none
    graphs, writer, held = [], None, {}
    with staging_folder(out, "predict") as staging:
        try:
            for k, (t, image) in enumerate(tqdm(video_frames(video, fps), desc="predict video", disable=not progress,
                                                unit="frame")):
                if image.shape[:2] != (cam.height, cam.width):
                    raise InputError(f"{video}: frame {k} is {image.shape[1]}x{image.shape[0]}, {camera} says "
                                     f"{cam.width}x{cam.height}")
                held[round(t, 6)] = image
                graph = stream.push(image, t, track.at(t + time_offset_s, tolerance_s=0.05))
                if graph is None:
                    continue
                t_ref = graph.extras["timestamp_s"]
                graph.sample_id = f"{Path(video).stem}/{int(round(t_ref * 1e3)):09d}"
                graphs.append(graph)
                ref_image = held.pop(round(t_ref, 6), image)
                held = {kk: v for kk, v in held.items() if kk > t_ref}
                if overlay:
                    pic = prediction_picture(ref_image, cam, graph, title=f"t = {t_ref:.2f} s")
                    if writer is None:
                        writer = _overlay_writer(staging / OVERLAY, video, fps, pic.shape[1], pic.shape[0])
                    writer.write(cv2.cvtColor(pic, cv2.COLOR_RGB2BGR))
        finally:
            if writer is not None:
                writer.release()  # the staging folder, and the video in it, go if this failed
        write_lane_graphs(staging / PREDICTIONS, graphs)
        move_into_place(staging, out, OUTPUTS)
    return {"frames": stream.backbone_passes, "graphs": len(graphs), "predictions": str(out / PREDICTIONS),
            "overlay": str(out / OVERLAY) if writer is not None else None,
            "window": {"past": past, "future": future, "spacing_s": spacing}}


def _overlay_writer(path: Path, video: str | Path, fps: float | None, width: int, height: int):
    """An mp4v writer at the video's own frame rate (else ``fps``, else 10 Hz)."""
    import cv2

    rate = fps or 10.0
    if Path(video).is_file():
        cap = cv2.VideoCapture(str(video))
        rate = cap.get(cv2.CAP_PROP_FPS) or rate
        cap.release()
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), rate, (width, height))
    if not writer.isOpened():  # OpenCV says nothing and writes nothing
        raise OSError(f"{path}: cannot write an MP4 video (no mp4v encoder in this OpenCV?)")
    return writer
