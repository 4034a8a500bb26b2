"""A synthetic driving sequence from one seed: road network, drive, camera, traffic, pictures, labels.

Everything about a sequence follows from ``(seed, SynthConfig)``: the layout and its paint, the
route and speed of the ego car, the camera's calibration and its per-frame pitch/roll jitter
(the car body moving on its suspension, which the recorded calibration does not know — so a
flat-ground warp with the recorded camera is never exact), buildings, trees, parked and moving
vehicles, light and camera response. Frames are rendered on demand.

Frames: 12 Hz like nuScenes' cameras; every 6th frame (2 Hz) is a labelled keyframe. Labels are
docs/design.md §4.1 lane graphs in the *recorded* camera's cam-ground frame: lanes clipped to the target
area and to the camera's horizontal field of view, pieces shorter than 10 cells dropped, fitted
with 3 control points, edges from the network.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lanegraph.data.map_labels import label_from_map
from lanegraph.data.sequence_format import FrameInfo
from lanegraph.errors import InputError
from lanegraph.geometry.bev_grid import TARGET_GRID, BEVGrid
from lanegraph.geometry.cam_ground import ego_from_cam_ground
from lanegraph.geometry.camera import EGO_FROM_OPENCV, NUSCENES_FRONT_K, Camera
from lanegraph.geometry.rigid_transform import (
    compose,
    make_rigid,
    rotation_from_rpy,
    transform_points,
)
from lanegraph.graph.lane_graph import LaneGraph
from lanegraph.graph.lane_map import WorldLane
from lanegraph.sim.driving import drive, random_route, route_polyline
from lanegraph.sim.ground_texture import GroundStyle, paint_ground
from lanegraph.sim.renderer import LightStyle, SceneRenderer
from lanegraph.sim.road_layouts import LAYOUTS, make_layout
from lanegraph.sim.road_network import RoadNetwork
from lanegraph.sim.scene_objects import place_static_objects, place_traffic
from lanegraph.sim.terrain import Terrain


@dataclass(frozen=True)
class SynthConfig:
    """What every synthetic sequence shares; the seed decides the rest."""

    width: int = 800
    height: int = 448
    duration_s: float = 20.0
    rate_hz: float = 12.0
    keyframe_every: int = 6
    layouts: tuple[str, ...] = LAYOUTS
    left_hand_p: float = 0.25
    texture_resolution_m: float = 0.1
    vehicles: int = 14
    min_lane_length_m: float = 2.5  # STSU: lines shorter than 10 cells are dropped
    slope_share: float = 0.3  # share of sequences on rolling terrain (gentle slopes)
    max_grade_range: tuple[float, float] = (0.015, 0.05)
    grid: BEVGrid = field(default=TARGET_GRID)

    def __post_init__(self) -> None:
        if self.n_frames < 2:  # a drive needs two poses (speeds, body motion): one frame is no clip
            raise InputError(f"duration: {self.duration_s:g} s at {self.rate_hz:g} Hz is {self.n_frames} frame; "
                             f"a synthetic clip needs at least 2 (a duration of {1 / self.rate_hz:.3g} s or more)")

    @property
    def n_frames(self) -> int:
        return int(round(self.duration_s * self.rate_hz)) + 1


def _light(rng: np.random.Generator) -> LightStyle:
    sunny = bool(rng.random() < 0.65)
    overcast_sky = np.array([150.0, 158.0, 168.0]) * rng.uniform(0.85, 1.1)
    return LightStyle(
        sun_azimuth_rad=float(rng.uniform(-np.pi, np.pi)),
        sun_elevation_rad=float(rng.uniform(0.25, 1.2)),
        sunny=sunny,
        ambient=float(rng.uniform(0.45, 0.65)) if sunny else float(rng.uniform(0.6, 0.8)),
        sky_top=tuple(np.array([70.0, 120.0, 200.0]) * rng.uniform(0.8, 1.15)) if sunny else tuple(overcast_sky * 0.85),
        sky_horizon=tuple(np.array([185.0, 205.0, 225.0]) * rng.uniform(0.9, 1.05)) if sunny else tuple(overcast_sky),
        haze=tuple(np.array([175.0, 185.0, 195.0]) * rng.uniform(0.85, 1.05)),
        fog_m=float(rng.uniform(150.0, 600.0)),
        exposure=float(rng.uniform(0.8, 1.2)),
        exposure_drift=float(rng.uniform(0.0, 0.1)),
        noise_sigma=float(rng.uniform(1.0, 5.0)),
        blur_sigma=float(rng.uniform(0.3, 0.7)),
        shadow_strength=float(rng.uniform(0.3, 0.55)),
    )


def _ground_style(rng: np.random.Generator) -> GroundStyle:
    tone = rng.uniform(60.0, 120.0)
    return GroundStyle(
        asphalt=(tone, tone, tone * rng.uniform(1.0, 1.08)),
        asphalt_variation=float(rng.uniform(3.0, 9.0)),
        grain=float(rng.uniform(4.0, 8.0)),
        sidewalk=tuple(np.array([160.0, 156.0, 150.0]) * rng.uniform(0.8, 1.1)),
        grass=tuple(np.array([80.0, 110.0, 55.0]) * rng.uniform(0.7, 1.2)),
        white=tuple(np.array([225.0, 225.0, 220.0]) * rng.uniform(0.85, 1.0)),
        patches=int(rng.integers(0, 25)),
        cracks=int(rng.integers(0, 50)),
    )


def _camera_mount(rng: np.random.Generator, config: SynthConfig) -> Camera:
    K = NUSCENES_FRONT_K.copy()
    K[0, 0] *= rng.uniform(0.95, 1.05)
    K[1, 1] = K[0, 0] * rng.uniform(0.995, 1.005)
    K[0, 2] += rng.uniform(-15, 15)
    K[1, 2] += rng.uniform(-15, 15)
    pitch, roll, yaw = np.radians(rng.uniform(-0.5, 3.0)), np.radians(rng.uniform(-1.0, 1.0)), np.radians(rng.uniform(-1.0, 1.0))
    rot = rotation_from_rpy(roll, pitch, yaw) @ EGO_FROM_OPENCV
    mount = make_rigid(rot, np.array([rng.uniform(1.3, 1.9), rng.uniform(-0.1, 0.1), rng.uniform(1.4, 1.8)]))
    return Camera(K, 1600, 900, mount).resized(config.width, config.height)


@dataclass
class GivenWorld:
    """A road network from a real map (:mod:`lanegraph.sim.map_import`) to drive in instead of a generated town.

    ``recorded``: (times_s (N,), world_from_ego (N, 4, 4)) in the map's frame — the ego then follows
    that trajectory (flattened onto the ground) instead of a random route; ``camera``: a real
    calibration to use instead of a random nuScenes-like mount; ``offset`` (2,) was subtracted from
    the map's x, y to centre the network.
    """

    name: str
    kind: str
    network: "RoadNetwork"
    offset: np.ndarray
    camera: Camera | None = None
    recorded: tuple[np.ndarray, np.ndarray] | None = None

    def recorded_trajectory(self, rate_hz: float, max_duration_s: float):
        """The recorded drive resampled at ``rate_hz`` from its start, for up to ``max_duration_s``."""
        from lanegraph.data.pose_track import PoseTrack
        from lanegraph.sim.driving import Trajectory

        t, poses = self.recorded
        track = PoseTrack(np.asarray(t, dtype=np.float64) - t[0], poses, self.name)
        span = min(track.span_s[1], max_duration_s)
        times = np.arange(int(np.floor(span * rate_hz + 1e-9)) + 1) / rate_hz
        q = track.at(times)
        pos = q[:, :2, 3] - self.offset
        headings = np.arctan2(q[:, 1, 0], q[:, 0, 0])
        step = np.linalg.norm(np.diff(pos, axis=0), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(step)])
        speeds = np.gradient(arc, times) if len(times) > 1 else np.zeros(1)
        return Trajectory(times, pos, headings, speeds, arc)

    def lanes_along(self, path: np.ndarray, within_m: float = 1.5) -> list[int]:
        """Lanes whose centerline passes within ``within_m`` of the path (the ego's own lanes)."""
        from scipy.spatial import cKDTree

        tree = cKDTree(path)
        return [i for i, lane in enumerate(self.network.lanes) if np.isfinite(tree.query(lane.centerline, 1,
                distance_upper_bound=within_m)[0]).any()]


class SyntheticSequence:
    """One synthetic sequence. Cheap to construct compared with rendering all its frames."""

    def __init__(self, seed: int, config: SynthConfig = SynthConfig(), world: "GivenWorld | None" = None) -> None:
        self.seed, self.config, self.world = seed, config, world
        speed_range = (5.0, 15.0)
        if world is None:
            for attempt in range(10):
                # A layout without a long enough route is redrawn: deterministically, from the same seed.
                rng = np.random.default_rng([seed, 7] if attempt == 0 else [seed, 7, attempt])
                self.layout = str(rng.choice(config.layouts))
                self.left_hand = bool(rng.random() < config.left_hand_p)
                try:
                    self.network = make_layout(self.layout, rng, self.left_hand)
                    centers = np.array(self.network.junction_centers).reshape(-1, 2)
                    route = random_route(self.network, rng, config.duration_s * speed_range[1] + 60.0,
                                         near=centers.mean(axis=0) if len(centers) else None)
                    break
                except ValueError:
                    if attempt == 9:
                        raise
        else:
            rng = np.random.default_rng([seed, 7])
            self.layout, self.network, self.left_hand = world.kind, world.network, world.network.left_hand
            if world.recorded is None:
                try:
                    route = random_route(self.network, rng, config.duration_s * speed_range[1] + 60.0)
                except ValueError:
                    raise InputError(f"{world.name}: no chain of successor lanes is long enough for a "
                                     f"{config.duration_s:g} s drive") from None
        if world is not None and world.recorded is not None:
            self.trajectory = world.recorded_trajectory(config.rate_hz, config.duration_s)
            line = self.trajectory.positions
            route = world.lanes_along(line)
        else:
            line = route_polyline(self.network, route)
            start = float(rng.uniform(0.0, 20.0))
            self.trajectory = drive(line, rng, config.duration_s, config.rate_hz, speed_range,
                                    float(rng.uniform(0.05, 0.3)), start)
        n_frames = len(self.trajectory.times_s)
        times = np.arange(n_frames) / config.rate_hz
        self.route = route
        self.camera = _camera_mount(rng, config)
        if world is not None and world.camera is not None:
            cam = world.camera
            self.camera = cam.resized(int(round(cam.width * config.height / cam.height)), config.height)
        # Gentle slopes from a separate stream, so that they change nothing else about the sequence.
        slope_rng = np.random.default_rng([seed, 11])
        self.terrain = Terrain()
        if slope_rng.random() < config.slope_share:
            self.terrain = Terrain.with_grade(float(slope_rng.uniform(*config.max_grade_range)),
                                              float(slope_rng.uniform(250.0, 600.0)),
                                              float(slope_rng.uniform(0, 2 * np.pi)), float(slope_rng.uniform(0, 2 * np.pi)))
        self.frames = [
            FrameInfo(i, float(times[i]), self._pose_on_terrain(self.trajectory.positions[i], self.trajectory.headings[i]),
                      i % config.keyframe_every == 0)
            for i in range(n_frames)
        ]
        # Body pitch and roll on the suspension: smooth noise plus pitch from braking/acceleration.
        accel = np.gradient(self.trajectory.speeds, times)
        smooth = np.ones(min(9, len(times))) / min(9, len(times))  # a clip shorter than the kernel keeps its length
        pitch = np.convolve(rng.normal(0, 0.5, len(times)), smooth, "same") + 0.25 * accel
        roll = np.convolve(rng.normal(0, 0.3, len(times)), smooth, "same")
        self._body = [make_rigid(rotation_from_rpy(np.radians(r), np.radians(p), 0.0), np.zeros(3)) for r, p in zip(roll, pitch)]

        center = self.trajectory.positions.mean(axis=0)
        radius = float(np.linalg.norm(self.trajectory.positions - center, axis=1).max() + 110.0)
        lo = self.trajectory.positions.min(axis=0) - 110.0
        hi = self.trajectory.positions.max(axis=0) + 110.0
        self.texture = paint_ground(self.network, lo, hi, rng, _ground_style(rng), config.texture_resolution_m)
        self.static_boxes = place_static_objects(self.network, rng, center, radius,
                                                 building_density=float(rng.uniform(0.3, 0.9)),
                                                 tree_density=float(rng.uniform(0.2, 0.8)),
                                                 parked_share=float(rng.uniform(0.2, 0.8)))
        self.static_boxes = [b.lifted(float(self.terrain.height(b.footprint.mean(axis=0)))) for b in self.static_boxes]
        self.vehicles = place_traffic(self.network, rng, times, route, self.trajectory.arc_m, line, center, radius,
                                      n_vehicles=config.vehicles, leader_p=0.6)
        self.renderer = SceneRenderer(self.texture, self.static_boxes, _light(rng), self.camera.width, self.camera.height,
                                      seed=int(rng.integers(2**31)), terrain=self.terrain)

    def _pose_on_terrain(self, xy: np.ndarray, heading: float) -> np.ndarray:
        """world_from_ego of a car at ``xy`` heading ``heading``, standing on the terrain (pitch, roll, height)."""
        g = self.terrain.gradient(xy)
        forward = np.array([np.cos(heading), np.sin(heading)])
        left = np.array([-np.sin(heading), np.cos(heading)])
        pitch = -np.arctan(g @ forward)  # nose up when climbing (positive pitch is nose down)
        roll = np.arctan(g @ left)  # left side up when the ground rises to the left
        return make_rigid(rotation_from_rpy(roll, pitch, heading), np.array([xy[0], xy[1], float(self.terrain.height(xy))]))

    # ------------------------------------------------------------------ frames
    def __len__(self) -> int:
        return len(self.frames)

    @property
    def name(self) -> str:
        return f"synth{self.seed:06d}" if self.world is None else f"{self.world.name}_{self.seed:06d}"

    def true_ego_from_cam(self, index: int) -> np.ndarray:
        """The camera's actual mounting at frame ``index`` (calibration × body jitter)."""
        return compose(self._body[index], self.camera.ego_from_cam)

    def true_world_from_cam(self, index: int) -> np.ndarray:
        return compose(self.frames[index].world_from_ego, self.true_ego_from_cam(index))

    def render(self, index: int, with_ids: bool = False):
        """Image (H, W, 3) uint8 RGB of frame ``index``; with ``with_ids`` also the id and ground-class images."""
        boxes = self.moving_boxes(index)
        image, ids, classes = self.renderer.render(self.camera.K, self.true_world_from_cam(index), boxes, index, with_ids)
        return (image, ids, classes) if with_ids else image

    def image(self, position: int) -> np.ndarray:
        """Frame ``position`` as (H, W, 3) uint8 RGB (the :class:`~lanegraph.data.sequence_format.Sequence` interface)."""
        return self.render(position)

    def moving_boxes(self, index: int):
        """Boxes (world coordinates, on the terrain) of the moving vehicles present at frame ``index``."""
        boxes = [b for v in self.vehicles if (b := v.box_at(index)) is not None]
        return [b.lifted(float(self.terrain.height(b.footprint.mean(axis=0)))) for b in boxes]

    def ground_points_world(self, index: int, points_xz: np.ndarray) -> np.ndarray:
        """World points (N, 3) on the terrain below BEV points (N, 2) of frame ``index``'s cam-ground frame.

        (Labels are the terrain's lanes seen from above in the cam-ground frame; this inverts that.)
        """
        world_from_ground = self.world_from_cam_ground(index)
        xz = np.asarray(points_xz, dtype=np.float64)
        y = np.zeros(len(xz))  # cam-ground y points down
        for _ in range(4):
            world = transform_points(world_from_ground, np.stack([xz[:, 0], y, xz[:, 1]], axis=1))
            dz = self.terrain.height(world[:, :2]) - world[:, 2]
            y = y - dz / max(-world_from_ground[2, 1], 1e-6)
        return transform_points(world_from_ground, np.stack([xz[:, 0], y, xz[:, 1]], axis=1))

    # ------------------------------------------------------------------ labels
    def world_from_cam_ground(self, index: int) -> np.ndarray:
        """(4, 4) recorded cam-ground frame of ``index`` → world."""
        return compose(self.frames[index].world_from_ego, ego_from_cam_ground(self.camera.ego_from_cam))

    def label(self, index: int) -> LaneGraph:
        """The ground-truth lane graph of frame ``index`` in its recorded cam-ground frame."""
        lanes = self.network.lanes
        centerlines = [np.concatenate([lane.centerline, self.terrain.height(lane.centerline)[:, None]], axis=1)
                       for lane in lanes]
        return label_from_map(centerlines, [lane.successors for lane in lanes], self.world_from_cam_ground(index),
                              self.camera, self.config.grid, self.config.min_lane_length_m, f"{self.name}/{index:06d}")

    def true_map(self, near_m: float = 100.0) -> list[WorldLane]:
        """The world's lanes the drive passes within ``near_m`` of (whole lanes, world polylines (M, 3) on
        the terrain, successors among them): the true map a drive's fused map is scored on (clipped to
        the area the camera saw by the scorer)."""
        from scipy.spatial import cKDTree

        path = cKDTree(np.array([f.world_from_ego[:2, 3] for f in self.frames]))
        lanes = self.network.lanes
        kept = [k for k, lane in enumerate(lanes)
                if np.isfinite(path.query(lane.centerline, distance_upper_bound=near_m)[0]).any()]
        new_id = {k: i for i, k in enumerate(kept)}
        return [WorldLane(new_id[k], np.concatenate([lanes[k].centerline, self.terrain.height(lanes[k].centerline)[:, None]],
                                                    axis=1), 1, 1.0, [new_id[j] for j in lanes[k].successors if j in new_id])
                for k in kept]
