"""Simulated grasps with known ground truth, built from the pad physics: the tracker's benchmark.

For every frame and finger we cast rays along the pad normal from the fine contact-sample
grid to the object mesh (its true pose), press the object in with the Winkler contact
model for the phase's grip force, and read the result through a simulated pad
(``PadModel``: gain spread, cross-talk, noise, drift, dead lines on some seeds). The
tracker sees only ADC counts and the gripper state, like on the real robot.

Phases: ``one_finger`` (the object rests against finger 0, finger 1 stands off),
``two_fingers`` (the gripper closes and the wrist moves), ``rotation`` (the object turns
in the grasp about the closing axis) and ``slip`` (it slides toward the palm).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from vitac_hw.pad.contact import forces_from_gap, sample_points
from vitac_hw.pad.design import AXES
from vitac_hw.pad.physics import PadModel
from vitac_hw.points import GripperModel
from vitac_hw.pose.field import column_hits
from vitac_hw.pose.objects import ObjectModel
from vitac_hw.pose.observe import grasp_pivot

PHASES = ("one_finger", "two_fingers", "rotation", "slip")
_RAY_START_MM = -3.0      # rays start this far behind the pad face, so a slightly sunk object still counts
_TOUCH_MM = 0.3           # a finger whose nearest object point is farther than this carries no force


@dataclass(frozen=True)
class SequenceSpec:
    """Everything that shapes one simulated grasp; the same spec and seed give the same sequence."""

    seed: int = 0
    rate_hz: float = 10.0
    steps: tuple[int, int, int, int] = (10, 12, 12, 8)   # per phase, in PHASES order
    touch_force_n: float = 2.0
    grip_force_n: float = 4.0
    standoff_mm: float = 1.5          # gap of finger 1 in the one-finger phase
    rotation_deg: float = 20.0        # in-hand turn over the rotation phase
    slip_mm: float = 4.0              # slide over the slip phase
    wrist_mm_per_step: float = 2.0    # end-effector motion while holding
    wrist_deg_per_step: float = 1.0
    prior_trans_mm: float = 3.0       # how far the real grasp lands from the planned one (1 sigma) ...
    prior_rot_deg: float = 6.0        # ... and how far it turns in the pad plane
    threshold_counts: float = 8.0     # baseline-subtracted counts above which a unit is a contact
    grasp_shift_mm: tuple[float, float] = (0.0, 0.0)   # move the planned grasp across / along the fingers
    dead_lines: bool | None = None    # None: the pad seed decides
    adc_mode: str = "fast"            # readout noise: "fast" (1 MHz ADC clock, ~8 bits) or "precise"


@dataclass
class Step:
    t: float
    phase: str
    ee_pose: np.ndarray       # (4, 4) end-effector-to-base
    opening_mm: float
    counts: np.ndarray        # (2, rows, cols) raw ADC counts of finger 0 and finger 1
    truth: np.ndarray         # (4, 4) object-to-base


@dataclass
class Sequence:
    spec: SequenceSpec
    prior_pose: np.ndarray    # planned object-to-base pose at the first step: the tracker's prior mean
    baseline: np.ndarray      # (2, rows, cols) unloaded counts (median of frames before the grasp)
    steps: list[Step] = field(default_factory=list)


def simulate(obj: ObjectModel, spec: SequenceSpec, gripper: GripperModel | None = None) -> Sequence:
    """One seeded grasp of ``obj``; see the module docstring for the phases."""
    grip = gripper or GripperModel()
    rng = np.random.default_rng([0x9A5B, spec.seed])
    pads = [PadModel.from_seed(2 * spec.seed + k, grip.pad.rows, grip.pad.cols, spec.dead_lines) for k in (0, 1)]
    baseline = np.stack([np.median([p.read(np.zeros(p.shape), 0.05 * i, spec.adc_mode) for i in range(5)], axis=0)
                         for p in pads])

    grasp_to_ee = np.eye(4)
    grasp_to_ee[:3, 3] = grasp_pivot(grip, np.eye(4), 0.0)
    shift = np.eye(4)
    shift[[0, 2], 3] = spec.grasp_shift_mm
    planned = grasp_to_ee @ shift @ obj.grasp
    actual = _in_plane_offset(rng, spec) @ shift @ obj.grasp
    half, centre_y = _thickness(actual, obj)
    actual[1, 3] -= centre_y                                  # centred between the fingers when closed

    ee = np.eye(4)
    ee[:3, :3] = Rotation.random(random_state=rng.integers(2**31)).as_matrix()
    ee[:3, 3] = rng.uniform(-200.0, 200.0, 3)
    twist_axis = _unit(rng.normal(size=3))
    twist_dir = _unit(rng.normal(size=3))
    seq = Sequence(spec, ee @ planned, baseline)
    t = 0.5
    for phase, n in zip(PHASES, spec.steps, strict=True):
        for k in range(n):
            rel, opening, force = _phase_state(phase, (k + 1) / n, actual, half, spec)
            if phase != "one_finger" and (phase != "two_fingers" or k >= 2):   # still while the grip settles
                ee = ee @ _wrist_step(twist_axis, twist_dir, spec)
            truth = ee @ grasp_to_ee @ rel
            counts = np.stack([pad.read(press(grip, finger, truth, obj, f), t, spec.adc_mode)
                               for pad, finger, f in zip(pads, grip.finger_poses(ee, opening), force, strict=True)])
            seq.steps.append(Step(t, phase, ee.copy(), opening, counts, truth))
            t += 1.0 / spec.rate_hz
    return seq


def _phase_state(phase: str, frac: float, actual: np.ndarray, half: float,
                 spec: SequenceSpec) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Object-in-grasp pose, gripper opening and both fingers' forces ``frac`` of the way through a phase."""
    rel = actual.copy()
    if phase == "one_finger":
        rel[1, 3] += spec.standoff_mm / 2                        # resting against finger 0 (grasp +y)
        return rel, 2 * half + spec.standoff_mm, (spec.touch_force_n * min(1.0, 3 * frac), 0.0)
    if phase == "rotation":
        rel = _about_y(spec.rotation_deg * frac) @ actual
    elif phase == "slip":
        rel = _about_y(spec.rotation_deg) @ actual
        rel[2, 3] -= spec.slip_mm * frac                         # toward the palm
    return rel, 2 * half, (spec.grip_force_n, spec.grip_force_n)


def press(gripper: GripperModel, finger_pose: np.ndarray, obj_pose: np.ndarray, obj: ObjectModel,
          force_n: float) -> np.ndarray:
    """(rows, cols) unit forces when ``obj`` at ``obj_pose`` is pressed onto one finger's pad with ``force_n``."""
    pad = gripper.pad
    d = pad.design
    gap = pad_gap(gripper, finger_pose, obj_pose, obj)
    if force_n <= 0 or not np.isfinite(gap).any() or np.nanmin(gap) > _TOUCH_MM:
        return np.zeros((d.rows, d.cols))
    return forces_from_gap(gap, force_n, d.rows, d.cols, d.pitch_mm)


def pad_gap(gripper: GripperModel, finger_pose: np.ndarray, obj_pose: np.ndarray, obj: ObjectModel) -> np.ndarray:
    """Distance along the pad normal from each fine contact sample to the object surface (inf: no object)."""
    d = gripper.pad.design
    u, v = sample_points(d.rows, d.cols, d.pitch_mm)
    row_dir, col_dir = np.array(AXES[d.mounting.row_axis]), np.array(AXES[d.mounting.col_axis])
    xy = np.asarray(d.mounting.center_mm) + u[..., None] * row_dir + v[..., None] * col_dir
    to_finger = np.linalg.inv(finger_pose) @ obj_pose
    tri = obj.mesh.triangles @ to_finger[:3, :3].T + to_finger[:3, 3]
    lo, hi = xy.reshape(-1, 2).min(axis=0), xy.reshape(-1, 2).max(axis=0)
    near = ((tri[:, :, 2].min(axis=1) < 5.0) & (tri[:, :, 2].max(axis=1) > _RAY_START_MM)
            & (tri[:, :, :2].max(axis=1) >= lo).all(axis=1) & (tri[:, :, :2].min(axis=1) <= hi).all(axis=1))
    gap = np.full(u.shape, np.inf)
    x, y = xy[..., 0].ravel(), xy[..., 1].ravel()
    for f in np.flatnonzero(near):
        z = column_hits(tri[f], x, y).reshape(u.shape)
        gap = np.where(z > _RAY_START_MM, np.minimum(gap, z), gap)
    return gap


def _in_plane_offset(rng: np.random.Generator, spec: SequenceSpec) -> np.ndarray:
    """Grasp-frame offset: translation across and along the fingers, turn about the closing axis."""
    off = _about_y(rng.normal(0.0, spec.prior_rot_deg))
    off[[0, 2], 3] = rng.normal(0.0, spec.prior_trans_mm, 2)
    return off


def _thickness(rel: np.ndarray, obj: ObjectModel) -> tuple[float, float]:
    """Half the object's extent along the closing axis, and the middle of that extent (grasp frame)."""
    y = obj.mesh.vertices @ rel[1, :3] + rel[1, 3]
    return float(y.max() - y.min()) / 2, float(y.max() + y.min()) / 2


def _about_y(deg: float) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_euler("y", deg, degrees=True).as_matrix()
    return m


def _wrist_step(axis: np.ndarray, direction: np.ndarray, spec: SequenceSpec) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(axis * np.radians(spec.wrist_deg_per_step)).as_matrix()
    m[:3, 3] = direction * spec.wrist_mm_per_step
    return m


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)
