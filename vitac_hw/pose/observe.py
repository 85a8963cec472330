"""From two pads' frames and the gripper state to what the filter weighs: contacts and free-space probes."""

from __future__ import annotations

import numpy as np

from vitac_hw.points import GripperModel, active_points
from vitac_hw.pose.filter import Observation

FREE_STRIDE = 3   # every third unit in each direction probes free space: enough to catch a misplaced arm
MAX_BEHIND = 16   # probes inside the finger only need to rule out the mirror pose: a few suffice


def observe(gripper: GripperModel, ee_pose: np.ndarray, opening_mm: float, frames: np.ndarray,
            threshold: float, behind_mm: float = 2.0) -> Observation:
    """Contacts of both fingers (units above ``threshold``), free units on a sparse lattice, and
    points ``behind_mm`` inside the finger under up to ``MAX_BEHIND`` evenly spread contacts.

    ``frames`` is (2, rows, cols): baseline-subtracted counts or calibrated values.
    """
    pad = gripper.pad
    lattice = np.zeros((pad.rows, pad.cols), bool)
    lattice[::FREE_STRIDE, ::FREE_STRIDE] = True
    contacts, free, behind = [], [], []
    for pose, frame in zip(gripper.finger_poses(ee_pose, opening_mm), frames, strict=True):
        pts, normals = active_points(pad, pose, frame, threshold)
        contacts.append(pts)
        behind.append(pts - behind_mm * normals)
        quiet = (np.asarray(frame) <= threshold) & lattice
        free.append(active_points(pad, pose, quiet.astype(float), 0.5)[0])
    behind_all = np.vstack(behind)
    pick = np.linspace(0, len(behind_all) - 1, min(MAX_BEHIND, len(behind_all))).round().astype(int)
    return Observation(np.vstack(contacts), np.vstack(free), behind_all[pick])


def grasp_pivot(gripper: GripperModel, ee_pose: np.ndarray, opening_mm: float) -> np.ndarray:
    """Base-frame point midway between the two pad centres: where in-hand motion turns about."""
    centre = gripper.pad.positions.mean(axis=0)
    f0, f1 = gripper.finger_poses(ee_pose, opening_mm)
    return 0.5 * (f0[:3, :3] @ centre + f0[:3, 3] + f1[:3, :3] @ centre + f1[:3, 3])
