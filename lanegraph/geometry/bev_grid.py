"""A regular grid on the ground plane of a cam-ground frame (the bird's-eye view, BEV).

Convention: rows run from far to near (row 0 is the largest z, as in STSU's images and its
normalised BEV ``y_n = (z_max − z) / (z_max − z_min)``), columns from left to right (increasing
x). Cell (row, col) covers x ∈ [x_min + col·r, x_min + (col+1)·r) and
z ∈ (z_max − (row+1)·r, z_max − row·r]; its centre is at half a cell from those edges. A point's
continuous cell coordinate is ``col_f = (x − x_min)/r − 0.5``, so a cell centre has an integer
coordinate — matching ``grid_sample(..., align_corners=False)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lanegraph.errors import InputError


@dataclass(frozen=True)
class BEVGrid:
    """Ground area x ∈ ``x_range_m``, z ∈ ``z_range_m`` (metres, cam-ground frame) in square cells."""

    x_range_m: tuple[float, float] = (-25.0, 25.0)
    z_range_m: tuple[float, float] = (1.0, 50.0)
    resolution_m: float = 0.25

    def __post_init__(self) -> None:
        object.__setattr__(self, "x_range_m", tuple(float(v) for v in self.x_range_m))
        object.__setattr__(self, "z_range_m", tuple(float(v) for v in self.z_range_m))
        object.__setattr__(self, "resolution_m", float(self.resolution_m))
        (x0, x1), (z0, z1), r = self.x_range_m, self.z_range_m, self.resolution_m
        if not (np.isfinite([x0, x1, z0, z1, r]).all() and x1 > x0 and z1 > z0 and r > 0):
            raise InputError(f"BEV grid: need x_min < x_max, z_min < z_max, resolution > 0; got {self}")
        for name, extent in (("x", x1 - x0), ("z", z1 - z0)):
            cells = extent / r
            if abs(cells - round(cells)) > 1e-6:
                raise InputError(f"BEV grid: the {name} extent {extent} m is not a whole number of {r} m cells")

    # ------------------------------------------------------------------ size
    @property
    def n_cols(self) -> int:
        return int(round((self.x_range_m[1] - self.x_range_m[0]) / self.resolution_m))

    @property
    def n_rows(self) -> int:
        return int(round((self.z_range_m[1] - self.z_range_m[0]) / self.resolution_m))

    @property
    def shape(self) -> tuple[int, int]:
        """(Y, X) = (rows, cols)."""
        return self.n_rows, self.n_cols

    def with_margin(self, left_m: float, right_m: float, near_m: float, far_m: float) -> "BEVGrid":
        """A larger grid with the same resolution (e.g. the FOV grid around the target grid)."""
        return BEVGrid(
            (self.x_range_m[0] - left_m, self.x_range_m[1] + right_m),
            (self.z_range_m[0] - near_m, self.z_range_m[1] + far_m),
            self.resolution_m,
        )

    # --------------------------------------------------------- metric ↔ cell
    def cell_from_metric(self, points_xz: np.ndarray) -> np.ndarray:
        """Metric (x, z) (..., 2) → continuous (col, row) (..., 2); centres are integers."""
        p = np.asarray(points_xz, dtype=np.float64)
        col = (p[..., 0] - self.x_range_m[0]) / self.resolution_m - 0.5
        row = (self.z_range_m[1] - p[..., 1]) / self.resolution_m - 0.5
        return np.stack([col, row], axis=-1)

    def metric_from_cell(self, cells: np.ndarray) -> np.ndarray:
        """Continuous (col, row) (..., 2) → metric (x, z) (..., 2)."""
        c = np.asarray(cells, dtype=np.float64)
        x = self.x_range_m[0] + (c[..., 0] + 0.5) * self.resolution_m
        z = self.z_range_m[1] - (c[..., 1] + 0.5) * self.resolution_m
        return np.stack([x, z], axis=-1)

    def cell_centers(self) -> np.ndarray:
        """Metric (x, z) of every cell centre, (Y, X, 2)."""
        rows, cols = np.meshgrid(np.arange(self.n_rows), np.arange(self.n_cols), indexing="ij")
        return self.metric_from_cell(np.stack([cols, rows], axis=-1))

    def contains(self, points_xz: np.ndarray) -> np.ndarray:
        """Boolean (...,): point lies inside the grid's area (edges included)."""
        p = np.asarray(points_xz, dtype=np.float64)
        (x0, x1), (z0, z1) = self.x_range_m, self.z_range_m
        return (p[..., 0] >= x0) & (p[..., 0] <= x1) & (p[..., 1] >= z0) & (p[..., 1] <= z1)

    # ------------------------------------------------- STSU normalised frame
    def normalized_from_metric(self, points_xz):
        """Metric (x, z) (..., 2) → STSU's normalised (x_n, y_n), [0, 1]² inside the grid:
        x_n = (x − x_min)/w, y_n = (z_max − z)/h. The one place of this formula: numpy arrays (float64)
        and torch tensors (their dtype and device, differentiable) alike."""
        (x0, x1), (z0, z1) = self.x_range_m, self.z_range_m
        if _is_tensor(points_xz):
            import torch

            return torch.stack([(points_xz[..., 0] - x0) / (x1 - x0), (z1 - points_xz[..., 1]) / (z1 - z0)], dim=-1)
        p = np.asarray(points_xz, dtype=np.float64)
        return np.stack([(p[..., 0] - x0) / (x1 - x0), (z1 - p[..., 1]) / (z1 - z0)], axis=-1)

    def metric_from_normalized(self, points_n: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`normalized_from_metric`."""
        p = np.asarray(points_n, dtype=np.float64)
        (x0, x1), (z0, z1) = self.x_range_m, self.z_range_m
        return np.stack([x0 + p[..., 0] * (x1 - x0), z1 - p[..., 1] * (z1 - z0)], axis=-1)

    # ------------------------------------------------------------ file format
    def to_dict(self) -> dict:
        return {"x_range_m": list(self.x_range_m), "z_range_m": list(self.z_range_m), "resolution_m": self.resolution_m}

    @classmethod
    def from_dict(cls, data: object, source: str = "bev") -> "BEVGrid":
        keys = {"x_range_m", "z_range_m", "resolution_m"}
        if not isinstance(data, dict) or set(data) != keys:
            raise InputError(f"{source}: expected an object with exactly the keys {sorted(keys)}")
        try:
            return cls(tuple(data["x_range_m"]), tuple(data["z_range_m"]), data["resolution_m"])
        except (TypeError, ValueError) as e:
            raise InputError(f"{source}: {e}") from None


#: The target area of the paper and STSU: 50 m × 49 m at 0.25 m → 196 rows × 200 columns.
TARGET_GRID = BEVGrid((-25.0, 25.0), (1.0, 50.0), 0.25)


def default_fov_grid(target: BEVGrid = TARGET_GRID, margin_m: float = 10.0) -> BEVGrid:
    """The target grid grown by ``margin_m`` to the sides and far, and down to z = 0 near.

    Past and future frames see ground that the reference frame does not: the margin keeps it.
    """
    near = target.z_range_m[0]  # down to the reference camera's own ground point
    return target.with_margin(margin_m, margin_m, near, margin_m)


def _is_tensor(x) -> bool:
    """A torch tensor, without importing torch for numpy callers."""
    return type(x).__module__.startswith("torch")
