"""A small built-in scene: a junction seen by a nuScenes-like front camera, drawn flat-shaded.

It exercises the whole geometric pipeline without any data: map lanes (polylines + successors)
→ clipped to the target area and the camera's field of view → Bezier lanes with edges → pictures
in BEV and in the camera image. ``lanegraph demo`` uses it until a trained model ships, and the
README's pictures come from it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from lanegraph.geometry.bev_grid import TARGET_GRID
from lanegraph.geometry.bezier import resample_polyline
from lanegraph.geometry.cam_ground import pixels_to_ground
from lanegraph.geometry.camera import EGO_FROM_OPENCV, NUSCENES_FRONT_K, Camera
from lanegraph.geometry.rigid_transform import make_rigid, rotation_from_rpy
from lanegraph.graph.clipping import ConvexRegion, lanes_from_polylines
from lanegraph.graph.lane_graph import LaneGraph


def nuscenes_like_camera(
    width: int = 800, height: int = 448, height_m: float = 1.51, pitch_deg: float = 1.5, roll_deg: float = 0.8,
    yaw_deg: float = 0.0,
) -> Camera:
    """A CAM_FRONT-like camera (1600×900, fx 1266, about 64° horizontal FOV) resized to ``width``×``height``.

    ``pitch_deg`` > 0 looks down; ``roll_deg`` > 0 rolls clockwise as seen from behind.
    """
    K = NUSCENES_FRONT_K
    # Tilts in ego axes: pitch about ego y (positive = nose down), roll about ego x.
    rot = rotation_from_rpy(np.radians(roll_deg), np.radians(pitch_deg), np.radians(yaw_deg)) @ EGO_FROM_OPENCV
    full = Camera(K, 1600, 900, make_rigid(rot, np.array([1.70, 0.0, height_m])))
    return full.resized(width, height) if (width, height) != (1600, 900) else full


def _arc(center, radius, a0_deg, a1_deg, n=40) -> np.ndarray:
    a = np.radians(np.linspace(a0_deg, a1_deg, n))
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)], axis=1)


def _line(p0, p1, n=20) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) * np.asarray(p0, float) + t * np.asarray(p1, float)


def example_map_lanes() -> tuple[list[np.ndarray], list[list[int]]]:
    """Centerline polylines (metres, cam-ground BEV) and successors of a two-way road with a junction.

    Right-hand traffic, lanes 3.5 m wide: the ego road runs forward through a junction spanning
    z ∈ [26, 38] m with a cross road; a loop road on the left leaves the target area at the far
    edge and comes back, so it is seen as two pieces.
    """
    w = 1.75
    lanes = [
        _line((w, -6.0), (w, 26.0)),  # 0 ego lane, up to the junction
        _line((w, 26.0), (w, 38.0)),  # 1 straight through the junction (connector)
        _line((w, 38.0), (w, 70.0)),  # 2 beyond the junction
        _arc((w + 6.0, 26.0), 6.0, 180, 90),  # 3 right-turn connector, ends heading right (+x)
        _line((w + 6.0, 32.0), (40.0, 32.0)),  # 4 cross road after the right turn
        _line((-w, 70.0), (-w, 38.0)),  # 5 oncoming, before the junction
        _line((-w, 38.0), (-w, 26.0)),  # 6 oncoming through the junction (connector)
        _line((-w, 26.0), (-w, -6.0)),  # 7 oncoming, passing the ego car
        _line((-40.0, 32.0), (-w - 6.0, 32.0)),  # 8 cross road from the left, up to the junction
        _arc((-w - 6.0, 26.0), 6.0, 90, 0),  # 9 its right-turn connector into the oncoming lane 7
        _arc((-10.0, 45.0), 8.0, -60, 240, n=80),  # 10 loop road, beyond the far edge and back
    ]
    successors = [[1, 3], [2], [], [4], [], [6], [7], [], [9], [7], []]
    return lanes, successors


def example_lane_graph(camera: Camera) -> LaneGraph:
    """The example map lanes as the camera sees them: clipped to target area ∩ field of view."""
    lanes, successors = example_map_lanes()
    region = ConvexRegion.from_grid(TARGET_GRID).intersect(ConvexRegion.field_of_view(camera.horizontal_fov_rad / 2))
    graph, _ = lanes_from_polylines(lanes, successors, region, min_length_m=2.5, sample_id="example/000000")
    return graph


def render_flat_ground(camera: Camera, polylines: list[np.ndarray], lane_width_m: float = 3.5, seed: int = 0) -> np.ndarray:
    """A plain flat-shaded image (H, W, 3) uint8 RGB: sky, grass, asphalt around the given centerlines.

    Only a backdrop for pictures of the geometry; the synthetic world renders real scenes.
    """
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
    ground_xz, hit = pixels_to_ground(camera, np.stack([u, v], axis=-1).astype(np.float64))
    image = np.empty((camera.height, camera.width, 3), dtype=np.float64)
    sky_t = np.clip(v / max(camera.height * 0.5, 1), 0, 1)[..., None]
    image[:] = (1 - sky_t) * np.array([110, 150, 205]) + sky_t * np.array([190, 210, 230])
    dense = np.concatenate([resample_polyline(p, 0.1) for p in polylines])  # points ≈ segments
    tree = cKDTree(dense)
    dist, _ = tree.query(ground_xz[hit], distance_upper_bound=lane_width_m)
    road = dist <= lane_width_m / 2 + 0.05
    ground = np.where(road[:, None], np.array([92.0, 92.0, 96.0]), np.array([86.0, 120.0, 60.0]))
    ground += rng.normal(0, 3, size=ground.shape)
    image[hit] = ground
    return np.clip(image, 0, 255).astype(np.uint8)


def write_example(out_dir: str | Path) -> dict[str, Path]:
    """Write the example's pictures and files into ``out_dir``; returns what was written."""
    import cv2

    from lanegraph.graph.files import write_lane_graphs
    from lanegraph.viz.bev_plot import save_bev_plot
    from lanegraph.viz.image_overlay import draw_ground_grid, draw_lane_graph

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # Crop away most of the sky: the picture is about the ground (and the crop keeps K true).
    camera = nuscenes_like_camera().cropped(0, 190, 800, 258)
    graph = example_lane_graph(camera)
    lanes, _ = example_map_lanes()
    image = render_flat_ground(camera, lanes)
    image = draw_ground_grid(image, camera)
    image = draw_lane_graph(image, graph, camera)
    paths = {
        "bev": out / "example_bev.png",
        "camera": out / "example_camera.png",
        "lane_graph": out / "example_lane_graph.json",
    }
    save_bev_plot(graph, paths["bev"], half_fov_rad=camera.horizontal_fov_rad / 2,
                  title="example: map lanes clipped to target area ∩ FOV")
    if not cv2.imwrite(str(paths["camera"]), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
        raise OSError(f"{paths['camera']}: could not write the image")
    write_lane_graphs(paths["lane_graph"], [graph])
    return paths
