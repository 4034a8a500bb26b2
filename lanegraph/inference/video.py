"""``lanegraph predict --video``: a video with poses → one lane graph per frame and an overlay video, streamed."""

from __future__ import annotations

from pathlib import Path

from lanegraph.data.video_input import open_video, read_camera, read_poses
from lanegraph.errors import InputError


def run_video_prediction(checkpoint: str | Path, video: str | Path, poses: str | Path, camera: str | Path,
                         out_dir: str | Path, past: int | None = None, future: int = 0, spacing_s: float | None = None,
                         fps: float | None = None, time_offset_s: float = 0.0, overlay: bool = True,
                         progress: bool = True, all_queries: bool = False, output_format: str = "jsonl",
                         edges: str = "checkpoint", edge_threshold: float | None = None, snap_ends: bool | None = None
                         ) -> dict:
    """``lanegraph predict --video``: one lane graph per frame (predictions.jsonl) and an overlay video.

    Causal by default (``future`` 0: each frame's graph from it and its past frames); with future
    frames, a frame's graph comes out once they have arrived. Streaming (one backbone pass per
    frame) where the checkpoint allows it, else every output recomputes its frames. The outputs are
    written as ``predict --input`` writes them (:func:`~lanegraph.inference.predict.run_prediction`): an
    earlier run's removed first, this run's staged and moved into place at the end, predictions.jsonl last;
    each graph the decided one unless ``all_queries``, with its frame's pose; ``output_format``
    "geojson" for predictions.geojson in the poses' world frame; edges scored and decided by the
    checkpoint's edge decoding (``edges``, ``edge_threshold``, ``snap_ends``: as ``lanegraph eval``'s).

    Frames are timed by the container's presentation timestamps where PyAV reads the video (a
    variable-frame-rate clip meets its poses), else at a constant rate (:func:`~lanegraph.data.video_input.open_video`);
    a camera.json with ``distortion`` has each frame undistorted, keeping K, before the model sees it. The
    overlay is H.264 where PyAV can encode it, else mp4v, at the input's average frame rate. Besides the
    graphs, the result says ``overlay_codec`` ("h264", "mp4v"; None without an overlay), ``decoder``
    ("pyav", "opencv", "images"), ``frame_times`` ("pts" or "constant rate") and ``undistorted``.
    """
    from tqdm import tqdm

    from lanegraph.atomic_files import move_into_place, staging_folder
    from lanegraph.geometry.camera import Undistorter
    from lanegraph.graph.edge_decoding import resolve_decoding
    from lanegraph.inference.predict import FORMATS, OUTPUTS, OVERLAY, start_clean, write_predictions
    from lanegraph.inference.streaming import StreamingPredictor
    from lanegraph.models.checkpoint import load_model
    from lanegraph.viz.prediction_picture import prediction_picture
    from lanegraph.viz.video_writer import VideoWriter

    if output_format not in FORMATS:
        raise InputError(f"--format: expected one of {', '.join(FORMATS)}, got {output_format!r}")
    model, config, metadata = load_model(checkpoint)
    model.eval()
    decoding = resolve_decoding(metadata, "model", edges, edge_threshold, snap_ends, str(checkpoint))
    recorded = read_camera(camera)
    undistort = Undistorter(recorded)  # maps made once; a camera.json without distortion costs nothing per frame
    cam = undistort.camera  # the model and the overlay see undistorted frames with the same K
    track = read_poses(poses)
    past = config.data.past if past is None else past
    spacing = config.data.eval_spacing_s if spacing_s is None else spacing_s
    if getattr(model, "alignment", None) != "resample":
        raise InputError(f"{checkpoint}: video prediction streams frames and needs a model trained with "
                         "model.alignment=resample")
    stream = StreamingPredictor(model, cam, past, future, spacing)
    out = Path(out_dir)
    graphs, writer = [], None
    with open_video(video, fps) as source:  # opened (and refused if unreadable) before the folder is touched
        start_clean(out)  # the inputs are read: from here on the folder holds this run's outputs or none
        with staging_folder(out, "predict") as staging:
            if overlay:  # the input's average rate (its own for a variable-rate clip), else fps, else 10 Hz
                writer = VideoWriter(staging / OVERLAY, source.rate_hz or fps or 10.0)
            try:
                # total: the container's frame count, so the bar shows an ETA (None where it has none: a count only).
                frames = tqdm(source, desc="predict video", disable=not progress, unit="frame", total=source.frame_count)
                for graph, ref_image in stream_video_graphs(stream, frames, undistort, track, time_offset_s,
                                                            Path(video).stem, all_queries, f"{video}", f"{camera}",
                                                            decoding):
                    graphs.append(graph)
                    if writer is not None:
                        # OpenCV's drawing: a matplotlib figure per frame cost as much as the model's pass.
                        t_ref = graph.extras["timestamp_s"]
                        writer.write(prediction_picture(ref_image, cam, graph, title=f"t = {t_ref:.2f} s",
                                                        edge_threshold=decoding.edge_threshold,
                                                        renderer="opencv"))
                if writer is not None:
                    writer.close()  # the staging folder, and the video in it, go if anything above failed
            except BaseException:
                if writer is not None:
                    writer.abort()
                raise
            written_to = write_predictions(staging, graphs, output_format)
            move_into_place(staging, out, OUTPUTS)
    wrote_overlay = writer is not None and writer.frames > 0
    return {"frames": stream.backbone_passes, "graphs": len(graphs), "predictions": str(out / written_to),
            "overlay": str(out / OVERLAY) if wrote_overlay else None,
            "window": {"past": past, "future": future, "spacing_s": spacing},
            # How the video was read and the overlay written: "h264" (PyAV) or "mp4v" (OpenCV), None without one.
            "overlay_codec": writer.codec if wrote_overlay else None,
            "decoder": source.backend, "frame_times": source.timing,
            "undistorted": recorded.is_distorted}



def stream_video_graphs(stream, frames, undistort, track, time_offset_s: float, name: str, all_queries: bool = False,
                        video_label: str = "video", camera_label: str = "camera.json", decoding=None):
    """(graph, its reference image) for each output of a :class:`StreamingPredictor` fed ``frames``
    ((t, image) pairs, time order): each graph decided (unless ``all_queries``), posed by ``track`` at its
    own time (+ ``time_offset_s``) and named ``NAME/<milliseconds>``; frames undistorted first; edges
    scored and decided by ``decoding`` (:class:`~lanegraph.graph.edge_decoding.EdgeDecoding`; default:
    the head's probability at 0.4)."""
    from lanegraph.graph.edge_decoding import EdgeDecoding, decode_edges
    from lanegraph.graph.world_frame import with_pose
    from lanegraph.inference.predict import decide

    decoding = EdgeDecoding() if decoding is None else decoding

    cam = undistort.camera
    held, held_poses = {}, {}
    for k, (t, image) in enumerate(frames):
        if image.shape[:2] != (cam.height, cam.width):
            raise InputError(f"{video_label}: frame {k} is {image.shape[1]}x{image.shape[0]}, {camera_label} says "
                             f"{cam.width}x{cam.height}")
        image = undistort(image)
        held[round(t, 6)] = image
        held_poses[round(t, 6)] = pose = track.at(t + time_offset_s, tolerance_s=0.05)
        graph = stream.push(image, t, pose)
        if graph is None:
            continue
        t_ref = graph.extras["timestamp_s"]
        graph.sample_id = f"{name}/{int(round(t_ref * 1e3)):09d}"
        graph = decode_edges(graph, decoding)
        graph = with_pose(graph if all_queries else decide(graph, decoding), held_poses.pop(round(t_ref, 6), pose),
                          cam.ego_from_cam, t_ref)
        ref_image = held.pop(round(t_ref, 6), image)
        held = {kk: v for kk, v in held.items() if kk > t_ref}
        held_poses = {kk: v for kk, v in held_poses.items() if kk > t_ref}
        yield graph, ref_image
