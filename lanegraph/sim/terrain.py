"""Gentle slopes: the ground height of a synthetic scene as a smooth function of world (x, y).

h(x, y) = A · sin(2π (d · p) / L + φ) with d a unit direction: rolling terrain whose steepest grade
is 2πA/L. The car follows the terrain (its pose gets pitch and roll), so the ground ahead is not
the plane the car stands on — one more reason a flat-ground warp is never exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Terrain:
    amplitude_m: float = 0.0
    wavelength_m: float = 400.0
    direction_rad: float = 0.0
    phase_rad: float = 0.0

    @classmethod
    def with_grade(cls, max_grade: float, wavelength_m: float, direction_rad: float, phase_rad: float) -> "Terrain":
        """Rolling terrain whose steepest slope is ``max_grade`` (rise over run, e.g. 0.04 = 4 %)."""
        return cls(max_grade * wavelength_m / (2 * np.pi), wavelength_m, direction_rad, phase_rad)

    @property
    def flat(self) -> bool:
        return self.amplitude_m == 0.0

    @property
    def max_grade(self) -> float:
        return 2 * np.pi * self.amplitude_m / self.wavelength_m

    def _arg(self, xy: np.ndarray) -> np.ndarray:
        d = np.array([np.cos(self.direction_rad), np.sin(self.direction_rad)])
        return 2 * np.pi * (np.asarray(xy, dtype=np.float64) @ d) / self.wavelength_m + self.phase_rad

    def height(self, xy: np.ndarray) -> np.ndarray:
        """Ground height (...,) at world points (..., 2)."""
        return self.amplitude_m * np.sin(self._arg(xy))

    def gradient(self, xy: np.ndarray) -> np.ndarray:
        """∂h/∂(x, y) (..., 2) at world points (..., 2)."""
        d = np.array([np.cos(self.direction_rad), np.sin(self.direction_rad)])
        k = 2 * np.pi / self.wavelength_m
        return (self.amplitude_m * k * np.cos(self._arg(xy)))[..., None] * d
