"""Rendering a synthetic scene into a camera image (numpy + OpenCV; `lanegraph bench synth` times it).

Ground: the scene's painted ground raster is warped into the image with the ground homography,
from a coarser pyramid level the farther the ground is (so distant asphalt does not shimmer),
and fades into haze. Sky: a gradient above the true horizon. Objects: vertical boxes drawn in a
visibility order of their footprints — for boxes standing on a plane, painting them far to near
in that order gives exact occlusion — with back faces culled, Lambert shading, windows, and their
shadows on the ground. Then exposure, sensor noise and blur.

Convention: images are (H, W, 3) uint8 RGB; cameras are OpenCV (x right, y down, z forward) with
``world_from_cam`` the true pose of the camera (jitter included).
"""

from __future__ import annotations

import graphlib
from dataclasses import dataclass

import cv2
import numpy as np

from lanegraph.sim.ground_texture import GROUND_CLASSES, GroundTexture
from lanegraph.sim.scene_objects import Box
from lanegraph.sim.terrain import Terrain

NEAR_M = 0.15
_SHIFT = 3
_ONE = 1 << _SHIFT
SKY_ID, GROUND_ID = 0, 1  # object ids in the id image start at 2 (= group + 2)


@dataclass(frozen=True)
class LightStyle:
    """Sky, sun and camera response of a sequence."""

    sun_azimuth_rad: float = 0.8
    sun_elevation_rad: float = 0.7
    sunny: bool = True
    ambient: float = 0.55
    sky_top: tuple[float, float, float] = (70.0, 120.0, 200.0)
    sky_horizon: tuple[float, float, float] = (185.0, 205.0, 225.0)
    haze: tuple[float, float, float] = (175.0, 185.0, 195.0)
    fog_m: float = 400.0
    exposure: float = 1.0
    exposure_drift: float = 0.06
    noise_sigma: float = 3.0
    blur_sigma: float = 0.6
    shadow_strength: float = 0.45

    @property
    def sun_direction(self) -> np.ndarray:
        """Unit vector towards the sun, world (x, y, z)."""
        ce = np.cos(self.sun_elevation_rad)
        return np.array([ce * np.cos(self.sun_azimuth_rad), ce * np.sin(self.sun_azimuth_rad), np.sin(self.sun_elevation_rad)])


def clip_near(points_cam: np.ndarray, near: float = NEAR_M) -> np.ndarray:
    """Sutherland–Hodgman clip of a polygon (N, 3) in camera coordinates to z ≥ ``near``."""
    out = []
    n = len(points_cam)
    for k in range(n):
        a, b = points_cam[k], points_cam[(k + 1) % n]
        a_in, b_in = a[2] >= near, b[2] >= near
        if a_in:
            out.append(a)
        if a_in != b_in:
            t = (near - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out).reshape(-1, 3)


def _project(K: np.ndarray, points_cam: np.ndarray) -> np.ndarray:
    uvw = points_cam @ K.T
    return uvw[:, :2] / uvw[:, 2:3]


def _to_cv(uv: np.ndarray) -> np.ndarray:
    return np.round(np.clip(uv, -1e5, 1e5) * _ONE).astype(np.int32)


def visibility_order(footprints: list[np.ndarray], eye_xy: np.ndarray) -> list[int]:
    """Indices of convex footprints (each (M, 2)) in far-to-near painting order seen from ``eye_xy``.

    For two disjoint convex shapes whose angular extents overlap, one ray through the overlap
    tells which one hides the other; the resulting relation is acyclic, so a topological sort
    gives a correct painter's order. (Overlapping shapes fall back to distance order.)
    """
    n = len(footprints)
    if n <= 1:
        return list(range(n))
    m = max(len(f) for f in footprints)
    # Pad every polygon to m vertices by repeating its last one (zero-length edges never hit).
    poly = np.stack([np.concatenate([f, np.repeat(f[-1:], m - len(f), axis=0)]) for f in footprints]) - eye_xy
    centers = np.array([f.mean(axis=0) for f in footprints]) - eye_xy
    ref = np.arctan2(centers[:, 1], centers[:, 0])
    ang = np.arctan2(poly[..., 1], poly[..., 0]) - ref[:, None]
    ang = (ang + np.pi) % (2 * np.pi) - np.pi + ref[:, None]  # unwrapped around each shape's direction
    lo, hi = ang.min(axis=1), ang.max(axis=1)
    i, j = np.triu_indices(n, k=1)
    shift = 2 * np.pi * np.round(((lo[j] + hi[j]) - (lo[i] + hi[i])) / (4 * np.pi))
    a = np.maximum(lo[i], lo[j] - shift)
    b = np.minimum(hi[i], hi[j] - shift)
    overlap = a < b
    i, j, theta = i[overlap], j[overlap], ((a + b) / 2)[overlap]
    dist = np.linalg.norm(centers, axis=1)
    if not len(i):
        return list(np.argsort(-dist))
    d = np.stack([np.cos(theta), np.sin(theta)], axis=1)  # (k, 2)
    di, dj = _ray_entry(poly[i], d), _ray_entry(poly[j], d)
    sorter = graphlib.TopologicalSorter({k: set() for k in range(n)})
    for p, q, closer in zip(i.tolist(), j.tolist(), (di < dj).tolist()):
        if closer:
            sorter.add(p, q)  # q is behind p: paint q first
        else:
            sorter.add(q, p)
    try:
        return list(sorter.static_order())
    except graphlib.CycleError:
        return list(np.argsort(-dist))


def _ray_entry(poly: np.ndarray, d: np.ndarray) -> np.ndarray:
    """For rays t·d (k, 2) from the origin, the smallest t ≥ 0 meeting polygon (k, M, 2)'s boundary."""
    a = poly
    e = np.roll(poly, -1, axis=1) - a  # (k, M, 2)
    dx, dy = d[:, None, 0], d[:, None, 1]
    den = dx * e[..., 1] - dy * e[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (a[..., 0] * e[..., 1] - a[..., 1] * e[..., 0]) / den
        u = (a[..., 0] * dy - a[..., 1] * dx) / den
    ok = np.isfinite(t) & (t >= 0) & (u >= -1e-9) & (u <= 1 + 1e-9)
    t = np.where(ok, t, np.inf)
    best = t.min(axis=1)
    fallback = np.linalg.norm(poly, axis=2).min(axis=1)
    return np.where(np.isfinite(best), best, fallback)


class SceneRenderer:
    """Renders one scene (ground raster + static boxes + light) from any camera pose."""

    def __init__(
        self, texture: GroundTexture, static_boxes: list[Box], light: LightStyle, width: int, height: int,
        seed: int = 0, max_distance_m: float = 110.0, terrain: Terrain = Terrain(),
    ) -> None:
        self.texture = texture
        self.terrain = terrain
        self.static = static_boxes
        self.static_centers = np.array([b.footprint.mean(axis=0) for b in static_boxes]).reshape(-1, 2)
        self.static_radius = np.array([np.linalg.norm(b.footprint - b.footprint.mean(axis=0), axis=1).max()
                                       for b in static_boxes]).reshape(-1)
        self.light = light
        self.width, self.height = width, height
        self.max_distance_m = max_distance_m
        rng = np.random.default_rng(seed)
        rows = np.linspace(0.0, 1.0, 2 * height, dtype=np.float32)[:, None]
        top, horizon = np.array(light.sky_top, np.float32), np.array(light.sky_horizon, np.float32)
        t = np.clip(rows / 0.5, 0, 1) ** 0.7  # the canvas' middle row is the horizon
        self._sky = np.clip(top * (1 - t) + horizon * t, 0, 255).astype(np.uint8)[:, None, :].repeat(width, axis=1)
        noise = [rng.normal(0, light.noise_sigma, (height, width, 3)) for _ in range(4)]
        # Split into positive and negative parts so that adding is two saturating uint8 operations.
        self._noise = [(np.clip(n, 0, 255).astype(np.uint8), np.clip(-n, 0, 255).astype(np.uint8)) for n in noise]
        self._rng = rng

    # ------------------------------------------------------------------ api
    def render(
        self, K: np.ndarray, world_from_cam: np.ndarray, dynamic_boxes: list[Box] = (), frame: int = 0,
        with_ids: bool = False,
    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """The image (H, W, 3) uint8 RGB, and with ``with_ids`` the object-id image (H, W) int32
        (0 sky, 1 ground, group + 2 objects) and the ground-class image (H, W) uint8 (255 off-ground)."""
        cam_from_world = np.linalg.inv(world_from_cam)
        eye = world_from_cam[:3, 3]
        image = np.empty((self.height, self.width, 3), np.uint8)
        horizon = self._horizon(K, cam_from_world)
        self._draw_sky(image, K, cam_from_world, horizon)
        ground_mask, bands = self._draw_ground(image, K, cam_from_world, horizon)
        ids = classes = None
        if with_ids:
            ids = np.where(ground_mask > 0, GROUND_ID, SKY_ID).astype(np.int32)
            classes = self._ground_classes(K, cam_from_world, ground_mask, bands)
        boxes = self._visible_boxes(eye, world_from_cam, list(dynamic_boxes))
        if self.light.sunny:
            self._draw_shadows(image, K, cam_from_world, boxes, ground_mask)
        self._draw_boxes(image, ids, K, cam_from_world, eye, boxes)
        image = self._camera_response(image, frame)
        return image, ids, classes

    # --------------------------------------------------------------- ground
    def _horizon(self, K: np.ndarray, cam_from_world: np.ndarray, plane=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Horizon line l (3,) of the plane z = c + gx·x + gy·y (``plane`` = (c, gx, gy)), with
        l·(u, v, 1) > 0 below it (towards the ground)."""
        _, gx, gy = plane
        normal = np.array([-gx, -gy, 1.0]) / np.sqrt(1 + gx * gx + gy * gy)
        down_cam = cam_from_world[:3, :3] @ -normal
        # A pixel p looks down when down_cam · K⁻¹p > 0.
        return np.linalg.inv(K).T @ down_cam

    def _horizon_rows(self, line: np.ndarray) -> tuple[float, float]:
        """Rows of the horizon at the left and right image edges."""
        if abs(line[1]) < 1e-12:
            return -1e6, -1e6
        us = np.array([0.0, self.width - 1.0])
        vs = -(line[0] * us + line[2]) / line[1]
        return float(vs[0]), float(vs[1])

    def _draw_sky(self, image: np.ndarray, K, cam_from_world, horizon) -> None:
        vl, vr = self._horizon_rows(horizon)
        vh = int(np.clip((vl + vr) / 2, -self.height, 2 * self.height - 1))
        offset = int(np.clip(self.height - vh, 0, self.height))
        image[:] = self._sky[offset: offset + self.height]

    def _ground_homography(self, K, cam_from_world, level: int, plane=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Texel (col, row) of ``level`` → pixel, for ground on the plane z = c + gx·x + gy·y."""
        c, gx, gy = plane
        rt = cam_from_world[:3]
        h_cam_from_world_xy = np.stack([rt[:, 0] + gx * rt[:, 2], rt[:, 1] + gy * rt[:, 2], rt[:, 3] + c * rt[:, 2]], axis=1)
        return K @ h_cam_from_world_xy @ self.texture.world_from_texel(level)

    def _row_distances(self, K, cam_from_world, height_m: float | None = None) -> np.ndarray:
        """Ground distance (m) seen by each image row along the central column (inf above the horizon),
        for a level ground ``height_m`` below the camera (default: the camera's z)."""
        world_from_cam = np.linalg.inv(cam_from_world)
        v = np.arange(self.height, dtype=np.float64)
        pix = np.stack([np.full_like(v, self.width / 2), v, np.ones_like(v)], axis=1)
        rays = pix @ np.linalg.inv(K).T @ world_from_cam[:3, :3].T
        h = world_from_cam[2, 3] if height_m is None else height_m
        with np.errstate(divide="ignore", invalid="ignore"):
            s = np.where(rays[:, 2] < -1e-9, h / -rays[:, 2], np.inf)
        return s * np.linalg.norm(rays[:, :2], axis=1)

    def _ground_bands(self, K, cam_from_world, horizon) -> tuple[list[tuple[int, int, int, tuple]], np.ndarray, np.ndarray]:
        """Row bands of the ground [(row0, row1, pyramid level, plane)], the ground mask (H, W) uint8 and
        the ground distance of each row (central column).

        Flat ground is one plane, split where the pyramid level changes. Rolling terrain is split by
        distance into bands, each drawn with the tangent plane of the terrain at its middle.
        """
        world_from_cam = np.linalg.inv(cam_from_world)
        eye = world_from_cam[:3, 3]
        height = max(eye[2] - float(self.terrain.height(eye[:2])), 0.3)
        dist = self._row_distances(K, cam_from_world, height)
        footprint = dist**2 / (K[1, 1] * height) / self.texture.resolution_m

        def level_at(fp: float) -> int:
            return int(np.clip(np.floor(np.log2(max(fp, 1e-9) / 3.0)) + 1, 0, len(self.texture.levels) - 1))

        bands = []
        if self.terrain.flat:
            mask = self._below_horizon(horizon)
            vl, vr = self._horizon_rows(horizon)
            top = int(np.clip(np.floor(min(vl, vr)), 0, self.height))
            levels = np.array([level_at(f) for f in footprint])
            start = top
            for v in list(np.arange(top + 1, self.height)[np.diff(levels[top:]) != 0]) + [self.height]:
                if v > start:
                    bands.append((start, int(v), int(levels[start]), (0.0, 0.0, 0.0)))
                start = int(v)
            return bands, mask, dist
        forward = world_from_cam[:2, 2] / max(np.linalg.norm(world_from_cam[:2, 2]), 1e-9)
        edges = [0.0, 3.0, 6.0, 10.0, 15.0, 21.0, 28.0, 37.0, 48.0, 62.0, 80.0, 105.0, 140.0, 200.0, 400.0]
        mask = np.zeros((self.height, self.width), np.uint8)
        below = self.height
        for d0, d1 in zip(edges[:-1], edges[1:]):
            mid = eye[:2] + forward * (d0 + d1) / 2
            g = self.terrain.gradient(mid)
            plane = (float(self.terrain.height(mid) - g @ mid), float(g[0]), float(g[1]))
            far = eye[:2] + forward * d1
            p = np.array([far[0], far[1], plane[0] + g @ far]) @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
            line = self._horizon(K, cam_from_world, plane)
            vl, vr = self._horizon_rows(line)
            v_far = (K @ p)[1] / p[2] if p[2] > 0.1 else -np.inf
            top = int(np.clip(np.floor(max(v_far, min(vl, vr))), 0, self.height))
            if d1 == edges[-1]:
                top = int(np.clip(np.floor(min(vl, vr)), 0, self.height))
            if top < below:
                band_mask = self._below_horizon(line)
                band_mask[:top] = 0
                band_mask[below:] = 0
                mask |= band_mask
                fp = ((d0 + d1) / 2) ** 2 / (K[1, 1] * height) / self.texture.resolution_m
                bands.append((top, below, level_at(fp), plane))
                below = top
        return bands, mask, dist

    def _draw_ground(self, image: np.ndarray, K, cam_from_world, horizon) -> tuple[np.ndarray, list]:
        """Warp the ground raster below the horizon into ``image``; returns the ground mask (H, W) uint8 and the bands."""
        bands, mask, dist = self._ground_bands(K, cam_from_world, horizon)
        if not bands:
            return mask, bands
        top = min(b[0] for b in bands)
        ground = np.empty((self.height - top, self.width, 3), np.uint8)
        for r0, r1, level, plane in bands:
            shift = np.array([[1.0, 0, 0], [0, 1.0, -r0], [0, 0, 1.0]])
            cv2.warpPerspective(self.texture.levels[level], shift @ self._ground_homography(K, cam_from_world, level, plane),
                                (self.width, r1 - r0), ground[r0 - top: r1 - top], flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REPLICATE)
        # Haze: rows binned by their haze weight, each bin blended in one call.
        fog = 1.0 - np.exp(-np.minimum(dist[top:], 1e6) / self.light.fog_m)
        bins = np.minimum((fog * 12).astype(int), 11)
        haze = np.empty((1, self.width, 3), np.uint8)
        haze[:] = np.array(self.light.haze, np.uint8)
        edges = np.nonzero(np.diff(bins))[0] + 1
        for r0, r1 in zip(np.concatenate([[0], edges]), np.concatenate([edges, [len(bins)]])):
            alpha = float(fog[r0:r1].mean())
            if alpha > 0.03:
                band = ground[r0:r1]
                cv2.addWeighted(band, 1 - alpha, np.broadcast_to(haze, band.shape).copy(), alpha, 0.0, band)
        cv2.copyTo(ground, mask[top:], image[top:])
        return mask, bands

    def _below_horizon(self, horizon) -> np.ndarray:
        """(H, W) uint8 mask of pixels whose rays go down (the image rectangle clipped by the horizon)."""
        w, h = self.width, self.height
        rect = np.array([[-1.0, -1.0], [w + 1.0, -1.0], [w + 1.0, h + 1.0], [-1.0, h + 1.0]])
        side = rect @ horizon[:2] + horizon[2]
        poly = []
        for k in range(4):
            p, q, sp, sq = rect[k], rect[(k + 1) % 4], side[k], side[(k + 1) % 4]
            if sp > 0:
                poly.append(p)
            if (sp > 0) != (sq > 0):
                poly.append(p + (q - p) * (sp / (sp - sq)))
        mask = np.zeros((h, w), np.uint8)
        if len(poly) >= 3:
            cv2.fillConvexPoly(mask, _to_cv(np.array(poly)), 1, cv2.LINE_8, _SHIFT)
        return mask

    def _ground_classes(self, K, cam_from_world, ground_mask: np.ndarray, bands: list) -> np.ndarray:
        """(H, W) uint8 ground class of every pixel (255 off the ground), warped like the colours."""
        classes = np.full((self.height, self.width), GROUND_CLASSES["grass"], np.uint8)
        for r0, r1, _, plane in bands:
            shift = np.array([[1.0, 0, 0], [0, 1.0, -r0], [0, 0, 1.0]])
            cv2.warpPerspective(self.texture.classes, shift @ self._ground_homography(K, cam_from_world, 0, plane),
                                (self.width, r1 - r0), classes[r0:r1], flags=cv2.INTER_NEAREST,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=GROUND_CLASSES["grass"])
        classes[ground_mask == 0] = 255
        return classes

    # -------------------------------------------------------------- objects
    def _visible_boxes(self, eye: np.ndarray, world_from_cam: np.ndarray, dynamic: list[Box]) -> list[Box]:
        forward = world_from_cam[:2, 2]
        forward = forward / max(np.linalg.norm(forward), 1e-9)
        out = []
        if len(self.static):
            rel = self.static_centers - eye[:2]
            d = np.linalg.norm(rel, axis=1)
            ahead = rel @ forward + self.static_radius > 0
            keep = np.nonzero((d - self.static_radius < self.max_distance_m) & ahead)[0]
            out = [self.static[k] for k in keep]
        for b in dynamic:
            c = b.footprint.mean(axis=0) - eye[:2]
            r = np.linalg.norm(b.footprint - b.footprint.mean(axis=0), axis=1).max()
            # Never draw a vehicle the camera is inside of (or grazing).
            if np.linalg.norm(c) < r + 0.8:
                continue
            if np.linalg.norm(c) - r < self.max_distance_m and c @ forward + r > 0:
                out.append(b)
        return out

    def _groups(self, boxes: list[Box]) -> list[list[Box]]:
        groups: dict[int, list[Box]] = {}
        for b in boxes:
            groups.setdefault(b.group, []).append(b)
        # Within a group draw lower parts first (a tree's trunk, then its crown).
        return [sorted(g, key=lambda b: b.z0_m) for g in groups.values()]

    def _draw_boxes(self, image, ids, K, cam_from_world, eye, boxes: list[Box]) -> None:
        groups = self._groups(boxes)
        footprints = [np.concatenate([b.footprint for b in g]) for g in groups]
        hulls = [cv2.convexHull(f.astype(np.float32)).reshape(-1, 2).astype(np.float64) for f in footprints]
        sun = self.light.sun_direction
        for gi in visibility_order(hulls, eye[:2]):
            for box in groups[gi]:
                self._draw_box(image, ids, K, cam_from_world, eye, box, sun)

    def _shade(self, color: np.ndarray, normal: np.ndarray, sun: np.ndarray) -> tuple[int, int, int]:
        light = self.light
        if light.sunny:
            k = light.ambient + (1 - light.ambient) * max(float(normal @ sun), 0.0) * 1.1
        else:
            k = light.ambient + 0.25 * (normal[2] + 1) / 2 + 0.15
        c = np.clip(color * k, 0, 255)
        return int(c[0]), int(c[1]), int(c[2])

    def _fill(self, image, ids, K, cam_from_world, world_pts: np.ndarray, color, obj_id: int) -> float:
        """Fill a planar world polygon; returns its height in pixels (0 if not visible)."""
        return self._fill_cam(image, ids, K, world_pts @ cam_from_world[:3, :3].T + cam_from_world[:3, 3], color, obj_id)

    def _fill_cam(self, image, ids, K, cam: np.ndarray, color, obj_id: int, uv: np.ndarray | None = None) -> float:
        """Fill a planar polygon given in camera coordinates (``uv``: its projection, if all in front)."""
        if uv is None:
            cam = clip_near(cam)
            if len(cam) < 3:
                return 0.0
            uv = _project(K, cam)
        if uv[:, 0].max() < 0 or uv[:, 0].min() > self.width or uv[:, 1].max() < 0 or uv[:, 1].min() > self.height:
            return 0.0
        pts = _to_cv(uv)
        cv2.fillConvexPoly(image, pts, color, cv2.LINE_AA, _SHIFT)
        if ids is not None:
            cv2.fillConvexPoly(ids, pts, obj_id, cv2.LINE_8, _SHIFT)
        return float(uv[:, 1].max() - uv[:, 1].min())

    def _draw_box(self, image, ids, K, cam_from_world, eye, box: Box, sun) -> None:
        fp = box.footprint
        n = len(fp)
        obj_id = box.group + 2
        corners = np.concatenate([np.concatenate([fp, np.full((n, 1), box.z0_m)], axis=1),
                                  np.concatenate([fp, np.full((n, 1), box.z1_m)], axis=1)])  # bottom, top
        cam = corners @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
        all_front = cam[:, 2].min() >= NEAR_M
        uv = _project(K, cam) if all_front else None

        def face(idx: list[int], color) -> float:
            return self._fill_cam(image, ids, K, cam[idx], color, obj_id, None if uv is None else uv[idx])

        if eye[2] < box.z0_m:  # seen from below (tree crowns)
            face(list(range(n)), self._shade(box.color, np.array([0, 0, -1.0]), sun))
        for k in range(n):
            k1 = (k + 1) % n
            edge = fp[k1] - fp[k]
            normal = np.array([edge[1], -edge[0], 0.0])
            normal /= max(np.linalg.norm(normal), 1e-9)
            if (eye[:2] - fp[k]) @ normal[:2] <= 0:
                continue  # back face
            size = face([k, k1, n + k1, n + k], self._shade(box.color, normal, sun))
            if size > 12 and box.windows:
                self._draw_windows(image, K, cam_from_world, box, corners[k], corners[k1], normal, sun)
        if eye[2] > box.z1_m:
            face(list(range(n, 2 * n)), self._shade(box.color * 0.95, np.array([0, 0, 1.0]), sun))

    def _draw_windows(self, image, K, cam_from_world, box: Box, a: np.ndarray, b: np.ndarray, normal, sun) -> None:
        """Glass bands on a face from ``a`` to ``b`` (bottom corners): floors of buildings, a vehicle's side windows."""
        width = np.linalg.norm(b[:2] - a[:2])
        along = (b - a) / max(width, 1e-9)
        out = normal * 0.02
        if box.kind == "vehicle":
            h = box.z1_m - box.z0_m
            bands = [(box.z0_m + 0.58 * h, box.z0_m + 0.9 * h, 0.12 * width)]
            # A dark band for tyres and bumpers along the bottom.
            self._fill_quads(image, K, cam_from_world, a + out, b + out, along, [(box.z0_m, box.z0_m + 0.3, 0.0)], (25, 25, 28))
        else:
            floor_h = (box.z1_m - box.z0_m) / max(box.windows, 1)
            bands = [(box.z0_m + k * floor_h + 0.35 * floor_h, box.z0_m + k * floor_h + 0.8 * floor_h, 0.6)
                     for k in range(box.windows)]
        bands = [band for band in bands if width > 2 * band[2]]
        if bands:
            glass = self._shade(np.array([60.0, 75.0, 90.0]), normal, sun)
            self._fill_quads(image, K, cam_from_world, a + out, b + out, along, bands, glass)

    def _fill_quads(self, image, K, cam_from_world, a, b, along, bands, color) -> None:
        """Fill the quads [a + inset·along, b − inset·along] × [z0, z1] for each band (z0, z1, inset), in one call."""
        quads = np.empty((len(bands), 4, 3))
        for q, (z0, z1, inset) in enumerate(bands):
            p, r = a + along * inset, b - along * inset
            quads[q] = [p, r, r, p]
            quads[q, :2, 2], quads[q, 2:, 2] = z0, z1
        cam = quads @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
        if cam[..., 2].min() >= NEAR_M:
            uvw = cam @ K.T
            polys = list(_to_cv(uvw[..., :2] / uvw[..., 2:3]))
        else:
            polys = [_to_cv(_project(K, c)) for c in (clip_near(q) for q in cam) if len(c) >= 3]
        if polys:
            cv2.fillPoly(image, polys, color, cv2.LINE_AA, _SHIFT)

    def _draw_shadows(self, image, K, cam_from_world, boxes: list[Box], ground_mask: np.ndarray) -> None:
        sun = self.light.sun_direction
        if sun[2] <= 0.05:
            return
        shift_per_m = -sun[:2] / sun[2]  # ground displacement of a point's shadow per metre of height
        mask = np.zeros((self.height, self.width), np.uint8)
        for box in boxes:
            pts = np.concatenate([box.footprint + shift_per_m * (box.z0_m - box.ground_z_m),
                                  box.footprint + shift_per_m * (box.z1_m - box.ground_z_m)])
            hull = cv2.convexHull(pts.astype(np.float32)).reshape(-1, 2).astype(np.float64)
            ground = np.concatenate([hull, np.full((len(hull), 1), box.ground_z_m)], axis=1)
            cam = clip_near(ground @ cam_from_world[:3, :3].T + cam_from_world[:3, 3])
            if len(cam) >= 3:
                cv2.fillPoly(mask, [_to_cv(_project(K, cam))], 1, cv2.LINE_AA, _SHIFT)
        if not mask.any():
            return
        mask &= ground_mask
        dark = cv2.convertScaleAbs(image, alpha=1.0 - self.light.shadow_strength)
        cv2.copyTo(dark, mask, image)

    # --------------------------------------------------------------- camera
    def _camera_response(self, image: np.ndarray, frame: int) -> np.ndarray:
        light = self.light
        gain = light.exposure * (1.0 + light.exposure_drift * np.sin(frame * 0.05 + 1.3))
        image = cv2.convertScaleAbs(image, alpha=float(gain))
        if light.blur_sigma > 0.05:
            image = cv2.GaussianBlur(image, (0, 0), light.blur_sigma)
        if light.noise_sigma > 0:
            plus, minus = self._noise[(frame * 3 + 1) % len(self._noise)]
            cv2.add(image, plus, image)
            cv2.subtract(image, minus, image)
        return image
