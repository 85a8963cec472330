"""Tactile point cloud: where each pad unit is in the robot's base frame, and which ones touch.

The pose tracker and the policy's observation both need the same thing: the 3D position
of every unit of both fingers' pads, given the end-effector pose and the gripper opening,
with the frame value attached. This module holds the one gripper model they share, so the
two cannot drift apart.

Conventions (all lengths in mm, transforms are 4x4 homogeneous, "A-to-B" maps A coordinates
into B):

* End-effector (EE) frame of the parallel gripper: origin on the closing axis midway between
  the fingers, +z the approach direction (palm toward fingertips), +y the closing axis,
  pointing from finger 1 to finger 0, +x = y cross z.
* Finger frame (as in :mod:`vitac_hw.pad.geometry`): origin at the finger's base on its contact
  face, +x toward the fingertip, +z the outward normal of the contact face (toward the object,
  so toward the other finger), pad flat at z = 0.
* Finger 0 sits at EE y = +opening/2 and faces -y; finger 1 sits at y = -opening/2 and faces +y.
  Both fingers' +x is the EE +z. ``opening_mm`` is the distance between the two contact faces.
"""

from __future__ import annotations

import numpy as np

from vitac_hw.errors import UserError
from vitac_hw.pad.geometry import PadGeometry, pad_geometry

# Finger-frame axes (columns x, y, z) expressed in the EE frame, see the module docstring.
_FINGER_ROTATIONS = (
    np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]),   # finger 0: x=+z_ee, y=-x_ee, z=-y_ee
    np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),     # finger 1: x=+z_ee, y=+x_ee, z=+y_ee
)


class GripperModel:
    """A parallel two-finger gripper carrying one pad per finger.

    ``finger_base_mm`` is how far along the approach axis the finger base (finger-frame origin)
    sits from the EE origin; the pad's own placement on the finger comes from the pad design.
    """

    def __init__(self, geometry: PadGeometry | None = None, finger_base_mm: float = 0.0,
                 max_opening_mm: float = 150.0) -> None:
        self.pad = geometry if geometry is not None else pad_geometry()
        self.finger_base_mm = float(finger_base_mm)
        self.max_opening_mm = float(max_opening_mm)

    def finger_poses(self, ee_pose: np.ndarray, opening_mm: float) -> list[np.ndarray]:
        """Finger-frame-to-base transforms of finger 0 and finger 1 for an EE-to-base pose."""
        ee = _check_pose(ee_pose, "ee_pose")
        if not np.isfinite(opening_mm) or not 0.0 <= opening_mm <= self.max_opening_mm:
            raise UserError(f"gripper opening {opening_mm} mm is outside 0..{self.max_opening_mm} mm")
        poses = []
        for side, rot in zip((1.0, -1.0), _FINGER_ROTATIONS, strict=True):
            local = np.eye(4)
            local[:3, :3] = rot
            local[:3, 3] = (0.0, side * opening_mm / 2.0, self.finger_base_mm)
            poses.append(ee @ local)
        return poses


def _check_pose(pose: np.ndarray, name: str) -> np.ndarray:
    t = np.asarray(pose, float)
    if t.shape != (4, 4) or not np.isfinite(t).all():
        raise UserError(f"{name} must be a finite 4x4 transform, got shape {t.shape}")
    return t


def _flat_frame(geometry: PadGeometry, frame: np.ndarray) -> np.ndarray:
    f = np.asarray(frame, float)
    n = geometry.rows * geometry.cols
    if f.size != n or f.shape not in ((geometry.rows, geometry.cols), (n,)):
        raise UserError(f"frame has shape {f.shape}, the pad has {geometry.rows}x{geometry.cols} units")
    return f.reshape(n)


def tactile_points(geometry: PadGeometry, finger_pose: np.ndarray, frame: np.ndarray) -> np.ndarray:
    """(rows*cols, 4): every unit's base-frame xyz (mm) and its frame value, row-major like frames."""
    t = _check_pose(finger_pose, "finger_pose")
    values = _flat_frame(geometry, frame)
    xyz = geometry.positions @ t[:3, :3].T + t[:3, 3]
    return np.column_stack([xyz, values])


def active_points(geometry: PadGeometry, finger_pose: np.ndarray, frame: np.ndarray,
                  threshold: float) -> tuple[np.ndarray, np.ndarray]:
    """Base-frame points (n, 3) and outward normals (n, 3) of the units whose value exceeds ``threshold``.

    ``frame`` may be raw counts (threshold above the no-load level) or a calibrated frame.
    """
    t = _check_pose(finger_pose, "finger_pose")
    active = _flat_frame(geometry, frame) > threshold
    xyz = geometry.positions[active] @ t[:3, :3].T + t[:3, 3]
    normals = geometry.normals[active] @ t[:3, :3].T
    return xyz, normals
