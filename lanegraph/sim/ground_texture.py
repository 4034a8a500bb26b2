"""The painted ground of a synthetic scene: one top-down raster of asphalt, paint, sidewalk, grass.

The renderer warps this raster into each camera image with a homography, so the ground is
painted once per scene. Alongside the colours a class raster (:data:`GROUND_CLASSES`) records
what every texel is, which tests and statistics use to know what the camera sees.

Convention: texel (col, row) has its centre at world (x0 + (col + ½)·r, y1 − (row + ½)·r): rows
run from +y to −y like an image of a map seen from above with x to the right.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from lanegraph.sim.road_network import Marking, RoadNetwork

GROUND_CLASSES = {"grass": 0, "sidewalk": 1, "curb": 2, "asphalt": 3, "marking": 4}
_TILE = 256


@dataclass(frozen=True)
class GroundStyle:
    """Colours (RGB 0–255) and wear of a scene's ground."""

    asphalt: tuple[float, float, float] = (88.0, 88.0, 92.0)
    asphalt_variation: float = 14.0  # amplitude of large-scale mottling
    grain: float = 7.0  # fine texture amplitude
    sidewalk: tuple[float, float, float] = (160.0, 156.0, 150.0)
    curb: tuple[float, float, float] = (185.0, 183.0, 178.0)
    grass: tuple[float, float, float] = (80.0, 110.0, 55.0)
    white: tuple[float, float, float] = (225.0, 225.0, 220.0)
    yellow: tuple[float, float, float] = (215.0, 175.0, 50.0)
    patches: int = 12  # darker repaired patches of asphalt per 100 m × 100 m
    cracks: int = 25  # thin dark cracks per 100 m × 100 m


@dataclass
class GroundTexture:
    """Colour pyramid (level 0 first) and class raster of the ground over a world rectangle."""

    levels: list[np.ndarray]  # (H, W, 3) uint8 RGB, each level half the size of the previous
    classes: np.ndarray  # (H, W) uint8, GROUND_CLASSES
    x0: float
    y1: float
    resolution_m: float

    def world_from_texel(self, level: int = 0) -> np.ndarray:
        """(3, 3) homogeneous map from texel (col, row) of ``level`` to world (x, y)."""
        r = self.resolution_m
        a = np.array([[r, 0.0, self.x0 + 0.5 * r], [0.0, -r, self.y1 - 0.5 * r], [0.0, 0.0, 1.0]])
        # Texel centre (c, r) of level L sits at level-0 coordinate 2^L·c + (2^L − 1)/2.
        s = 2.0**level
        return a @ np.array([[s, 0.0, (s - 1) / 2], [0.0, s, (s - 1) / 2], [0.0, 0.0, 1.0]])


def _tiled_noise(rng: np.random.Generator, shape: tuple[int, int], scale_px: float, amplitude: float) -> np.ndarray:
    """Smooth noise (H, W) float32 with features of about ``scale_px`` texels, made from a repeated tile."""
    small = max(int(_TILE / max(scale_px, 1.0)), 2)
    tile = rng.normal(0, 1, (small, small)).astype(np.float32)
    tile = cv2.resize(tile, (_TILE, _TILE), interpolation=cv2.INTER_CUBIC)
    tile *= amplitude / max(float(tile.std()), 1e-6)
    reps = (shape[0] // _TILE + 1, shape[1] // _TILE + 1)
    # Offset each repetition differently-looking by flipping alternate tiles: hides the period.
    row = np.concatenate([tile, tile[:, ::-1]], axis=1)
    block = np.concatenate([row, row[::-1]], axis=0)
    full = np.tile(block, (reps[0] // 2 + 1, reps[1] // 2 + 1))
    return full[: shape[0], : shape[1]]


def paint_ground(
    network: RoadNetwork, bounds_min: np.ndarray, bounds_max: np.ndarray, rng: np.random.Generator,
    style: GroundStyle = GroundStyle(), resolution_m: float = 0.1, n_levels: int = 4,
) -> GroundTexture:
    """Paint the network's surfaces and markings over the world rectangle [bounds_min, bounds_max]."""
    r = resolution_m
    x0, y0 = float(bounds_min[0]), float(bounds_min[1])
    x1, y1 = float(bounds_max[0]), float(bounds_max[1])
    w, h = int(np.ceil((x1 - x0) / r)), int(np.ceil((y1 - y0) / r))

    def px(points: np.ndarray) -> np.ndarray:
        """World (N, 2) → texel coordinates with 4 fractional bits for cv2."""
        c = (points[:, 0] - x0) / r - 0.5
        rr = (y1 - points[:, 1]) / r - 0.5
        return np.round(np.stack([c, rr], axis=1) * 16).astype(np.int32)

    classes = np.zeros((h, w), np.uint8)
    for kind in ("sidewalk", "curb", "asphalt", "grass"):
        value = GROUND_CLASSES[kind]
        for s in network.surfaces:
            if s.kind != kind:
                continue
            if s.polygon is not None:
                cv2.fillPoly(classes, [px(s.polygon)], value, cv2.LINE_8, 4)
            else:
                thickness = max(int(round(s.width_m / r)), 1)
                cv2.polylines(classes, [px(s.polyline)], False, value, thickness, cv2.LINE_8, 4)

    # Colours by class (a palette look-up), then one brightness field for all texture.
    palette = np.zeros((256, 3), np.float32)
    for kind, value in GROUND_CLASSES.items():
        if kind != "marking":
            palette[value] = getattr(style, kind)
    color = palette[classes]
    shade = _tiled_noise(rng, (h, w), 40.0 / r / 10, style.asphalt_variation)
    shade += _tiled_noise(rng, (h, w), 1.0, style.grain)
    shade += _tiled_noise(rng, (h, w), 8.0, 12.0) * (classes == GROUND_CLASSES["grass"])
    area = (x1 - x0) * (y1 - y0) / 1e4
    wear = np.zeros((h, w), np.uint8)  # repaired patches (1) and cracks (2) of the asphalt
    for _ in range(int(style.patches * area)):
        c = rng.uniform([0, 0], [w, h])
        size = rng.uniform(1.0, 6.0, 2) / r
        box = cv2.boxPoints(((float(c[0]), float(c[1])), (float(size[0]), float(size[1])), float(rng.uniform(0, 90))))
        cv2.fillConvexPoly(wear, box.astype(np.int32), 1)
    for _ in range(int(style.cracks * area)):
        p = rng.uniform([0, 0], [w, h])
        pts = [p]
        for _ in range(int(rng.integers(3, 9))):
            pts.append(pts[-1] + rng.normal(0, 0.6 / r, 2))
        cv2.polylines(wear, [np.array(pts, np.int32)], False, 2, 1)
    darker = np.array([0.0, 12.0, 25.0], np.float32)[wear] * (classes == GROUND_CLASSES["asphalt"])
    shade -= darker
    color += shade[..., None]

    paint = np.zeros((h, w), np.uint8)
    for m in network.markings:
        _paint_marking(color, paint, m, px, r, style, rng)
    classes[paint > 0] = GROUND_CLASSES["marking"]
    level0 = np.clip(color, 0, 255).astype(np.uint8)
    levels = [level0]
    for _ in range(n_levels - 1):
        levels.append(cv2.pyrDown(levels[-1]))
    return GroundTexture(levels, classes, x0, y1, r)


def _dashes(polyline: np.ndarray, dash_m: float, gap_m: float, phase_m: float) -> list[np.ndarray]:
    seg = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    out = []
    start = phase_m
    while start < s[-1]:
        end = min(start + dash_m, s[-1])
        t = np.linspace(start, end, max(int((end - start) / 0.5) + 2, 2))
        out.append(np.stack([np.interp(t, s, polyline[:, 0]), np.interp(t, s, polyline[:, 1])], axis=1))
        start += dash_m + gap_m
    return out


def _paint_marking(color, paint, m: Marking, px, r, style: GroundStyle, rng) -> None:
    from lanegraph.sim.road_network import offset_polyline

    if m.style == "double":
        lines = [offset_polyline(m.polyline, 0.12), offset_polyline(m.polyline, -0.12)]
    elif m.style == "dashed":
        lines = _dashes(m.polyline, 3.0, float(rng.uniform(4.5, 9.0)), float(rng.uniform(0, 6)))
    else:
        lines = [m.polyline]
    thickness = max(int(round(m.width_m / r)), 1)
    lines = [px(line) for line in lines if len(line) >= 2]
    if not lines:
        return
    # Work inside the marking's bounding box only: a scene has hundreds of markings.
    allpts = np.concatenate(lines) // 16
    pad = thickness + 2
    c0, r0 = np.maximum(allpts.min(axis=0) - pad, 0)
    c1, r1 = np.minimum(allpts.max(axis=0) + pad + 1, [paint.shape[1], paint.shape[0]])
    if c1 <= c0 or r1 <= r0:
        return
    mask = np.zeros((r1 - r0, c1 - c0), np.uint8)
    offset = np.array([c0, r0], np.int32) * 16
    for line in lines:
        cv2.polylines(mask, [line - offset], False, 1, thickness, cv2.LINE_8, 4)
    sel = mask > 0
    if not sel.any():
        return
    # Worn paint: the paint's coverage drops with wear, patchily.
    keep = rng.random(int(sel.sum())) > m.wear * rng.uniform(0.5, 1.0)
    paint_color = np.array(style.yellow if m.color == "yellow" else style.white, np.float32)
    alpha = (1.0 - 0.6 * m.wear) * keep[:, None]
    roi = color[r0:r1, c0:c1]
    roi[sel] = roi[sel] * (1 - alpha) + paint_color * alpha
    idx = np.nonzero(sel)
    paint[r0 + idx[0][keep], c0 + idx[1][keep]] = 1
