"""Unit positions, normals and order of a pad mounted on a finger.

The one source of truth for where each (row, col) of a frame sits in space. The
fabrication guide's order map, the pose tracker and the policy's tactile points all
call this module.

Finger frame convention: origin at the finger's base on its contact face, +x toward
the fingertip, +z the outward normal of the contact face (toward the grasped object),
+y = z cross x. The pad lies flat on the contact face (z = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vitac_hw.pad.design import AXES, PadDesign, load_design


@dataclass(frozen=True)
class PadGeometry:
    """Per-unit 3D positions (rows*cols, 3) and normals in the finger frame, row-major like frames."""

    design: PadDesign
    positions: np.ndarray
    normals: np.ndarray

    @property
    def rows(self) -> int:
        return self.design.rows

    @property
    def cols(self) -> int:
        return self.design.cols

    def unit_index(self, row: int, col: int) -> int:
        """Flat index of (row, col) in a frame and in ``positions``."""
        return row * self.design.cols + col

    def unit_at(self, point_xy_mm: tuple[float, float]) -> tuple[int, int] | None:
        """The (row, col) whose cell contains a finger-frame point on the face, or None if off the pad."""
        u, v = self.face_coords(np.asarray(point_xy_mm, float))
        p = self.design.pitch_mm
        r = int(np.floor(u / p + self.design.rows / 2))
        c = int(np.floor(v / p + self.design.cols / 2))
        if 0 <= r < self.design.rows and 0 <= c < self.design.cols:
            return r, c
        return None

    def face_coords(self, point_xy_mm: np.ndarray) -> tuple[float, float]:
        """Coordinates of a face point along the row and column axes, from the active-area centre."""
        row_dir, col_dir = _axes(self.design)
        d = np.asarray(point_xy_mm, float) - np.asarray(self.design.mounting.center_mm)
        return float(d @ row_dir), float(d @ col_dir)

    def grid_xy(self) -> np.ndarray:
        """(rows, cols, 2) finger-frame xy of each unit centre."""
        return self.positions[:, :2].reshape(self.design.rows, self.design.cols, 2)


def _axes(design: PadDesign) -> tuple[np.ndarray, np.ndarray]:
    return np.array(AXES[design.mounting.row_axis]), np.array(AXES[design.mounting.col_axis])


def pad_geometry(design: PadDesign | None = None) -> PadGeometry:
    """Geometry of a design (default: the paper's pad)."""
    d = design or load_design()
    row_dir, col_dir = _axes(d)
    r = (np.arange(d.rows) - (d.rows - 1) / 2) * d.pitch_mm
    c = (np.arange(d.cols) - (d.cols - 1) / 2) * d.pitch_mm
    rr, cc = np.meshgrid(r, c, indexing="ij")
    xy = np.asarray(d.mounting.center_mm) + rr[..., None] * row_dir + cc[..., None] * col_dir
    positions = np.zeros((d.rows * d.cols, 3))
    positions[:, :2] = xy.reshape(-1, 2)
    normals = np.tile([0.0, 0.0, 1.0], (d.rows * d.cols, 1))
    return PadGeometry(d, positions, normals)
