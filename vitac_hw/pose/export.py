"""Per-step pose table (CSV): the heaviest mode's pose, the number of modes, and errors when truth is known."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from vitac_hw.errors import UserError
from vitac_hw.pose.metrics import pose_errors
from vitac_hw.pose.objects import ObjectModel
from vitac_hw.pose.track import Estimate

ERROR_KEYS = ("add_mm", "add_s_mm", "rot_deg", "rot_sym_deg", "along_axis_mm")
COLUMNS = ("run", "step", "t", "phase", "contacts", "modes", "weight", "x_mm", "y_mm", "z_mm",
           "qx", "qy", "qz", "qw", *ERROR_KEYS)


def estimate_rows(run: str, estimates: list[Estimate], truths: list[np.ndarray | None], phases: list[str],
                  obj: ObjectModel, pts: np.ndarray) -> list[dict]:
    """One row per step: pose as position + quaternion (x, y, z, w) of the object in the base frame."""
    rows = []
    for i, (e, truth, phase) in enumerate(zip(estimates, truths, phases, strict=True)):
        row: dict = {"run": run, "step": i, "t": round(e.t, 4), "phase": phase, "contacts": e.contacts,
                     "modes": len(e.modes)}
        if e.best is not None:
            q = Rotation.from_matrix(e.best[:3, :3]).as_quat()
            row |= {"weight": e.modes[0].weight, "x_mm": e.best[0, 3], "y_mm": e.best[1, 3], "z_mm": e.best[2, 3],
                    "qx": q[0], "qy": q[1], "qz": q[2], "qw": q[3]}
            if truth is not None:
                row |= pose_errors(e.best, truth, obj, pts)
        rows.append(row)
    return rows


def write_csv(path: Path, rows: list[dict]) -> Path:
    try:
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, COLUMNS, restval="")
            w.writeheader()
            for r in rows:
                w.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()})
    except OSError as exc:
        raise UserError(f"cannot write {path}: {exc.strerror or exc}") from None
    return path
