"""The benchmark behind `vitac-hw pose --json`: per-phase errors over seeded simulated grasps."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from vitac_hw.points import GripperModel
from vitac_hw.pose.field import DistanceField
from vitac_hw.pose.filter import FilterConfig
from vitac_hw.pose.metrics import add_s, pose_errors, symmetric_rotation_error_deg
from vitac_hw.pose.objects import ObjectModel
from vitac_hw.pose.sequences import PHASES, Sequence, SequenceSpec, simulate
from vitac_hw.pose.track import Estimate, Reading, track

TWO_FINGER_UPDATES = 10      # acceptance: errors after this many updates with both fingers in contact
COVER_MM, COVER_DEG = 5.0, 10.0


@dataclass
class SequenceResult:
    sequence: Sequence
    estimates: list[Estimate]


def run_sequence(obj: ObjectModel, field: DistanceField, spec: SequenceSpec, config: FilterConfig | None = None,
                 gripper: GripperModel | None = None) -> SequenceResult:
    """Simulate one grasp and track it, with the same gripper and pads on both sides."""
    grip = gripper or GripperModel()
    seq = simulate(obj, spec, grip)
    readings = [Reading(s.t, s.ee_pose, s.opening_mm, s.counts) for s in seq.steps]
    est = track(readings, obj, field, seq.prior_pose, spec.prior_trans_mm, spec.prior_rot_deg, seq.baseline,
                spec.threshold_counts, config, grip, seed=spec.seed)
    return SequenceResult(seq, est)


def covered(est: Estimate, truth: np.ndarray, obj: ObjectModel, pts: np.ndarray) -> bool:
    """Does any reported mode lie within 5 mm ADD-S and 10 deg (symmetry-aware) of the truth?"""
    return any(add_s(m.pose, truth, pts) <= COVER_MM and symmetric_rotation_error_deg(m.pose, truth, obj) <= COVER_DEG
               for m in est.modes)


def summarize(results: list[SequenceResult], obj: ObjectModel) -> dict:
    """The JSON contract: two_fingers and one_finger blocks, then per-phase medians and speed."""
    pts = obj.surface_points()
    phase_err: dict[str, list[dict]] = {p: [] for p in PHASES}
    two, cover, n_modes, step_s = [], [], [], []
    for res in results:
        steps = res.sequence.steps
        phases = [s.phase for s in steps]
        for s, e in zip(steps, res.estimates, strict=True):
            step_s.append(e.step_s)
            if e.best is not None:
                phase_err[s.phase].append(pose_errors(e.best, s.truth, obj, pts))
        if "two_fingers" in phases:
            n_two = phases.count("two_fingers")
            i_two = phases.index("two_fingers") + min(TWO_FINGER_UPDATES, n_two) - 1
            two.append(pose_errors(res.estimates[i_two].best, steps[i_two].truth, obj, pts))
        if "one_finger" in phases:
            i_one = len(phases) - phases[::-1].index("one_finger") - 1
            cover.append(covered(res.estimates[i_one], steps[i_one].truth, obj, pts))
            n_modes.append(len(res.estimates[i_one].modes))

    def med(rows: list[dict], key: str) -> float:
        return float(np.median([r[key] for r in rows])) if rows else float("nan")

    keys = ("add_mm", "add_s_mm", "rot_deg", "rot_sym_deg", "along_axis_mm")
    return {
        "object": obj.name,
        "sequences": len(results),
        "two_fingers": {f"{k}_median": med(two, k) for k in keys} | {"updates": TWO_FINGER_UPDATES},
        "one_finger": {"truth_covered_fraction": float(np.mean(cover)) if cover else float("nan"),
                       "modes_median": float(np.median(n_modes)) if n_modes else float("nan"),
                       "cover_mm": COVER_MM, "cover_deg": COVER_DEG},
        "phases": {p: {f"{k}_median": med(rows, k) for k in keys} for p, rows in phase_err.items()},
        "speed": {"step_ms_median": 1e3 * float(np.median(step_s)), "step_hz": 1.0 / float(np.median(step_s))},
    }


def benchmark(obj: ObjectModel, field: DistanceField, sequences: int, seed: int, config: FilterConfig | None = None,
              spec: SequenceSpec | None = None, progress: Callable[[], None] | None = None,
              gripper: GripperModel | None = None) -> tuple[dict, list]:
    """Track ``sequences`` seeded grasps (seeds seed, seed+1, ...) and summarize them."""
    base = spec or SequenceSpec()
    results = []
    for k in range(sequences):
        results.append(run_sequence(obj, field, replace(base, seed=seed + k), config, gripper))
        if progress:
            progress()
    return summarize(results, obj), results
