"""The plan of a calibration session and what it captures: shared by the session and the analysis.

Kept apart so that capturing (session.py) and fitting (analysis.py) both build on it
without importing each other.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field

import numpy as np


def staircase(points: int, top_n: float = 12.0) -> list[float]:
    """Loading levels for a unit press: log-spaced up to 3 N, then even steps to ``top_n`` (the knee needs them)."""
    n_log = max(round(points * 0.4), 2)
    levels = np.r_[np.geomspace(0.1, 3.0, n_log), np.linspace(3.0, top_n, points - n_log + 1)[1:]]
    return [round(float(f), 3) for f in levels]


@dataclass
class SessionConfig:
    """Everything that defines a session; the journal refuses to resume under different settings."""

    pad: str
    port: str
    gauge: str
    units: int = 10
    presses: int = 6          # many short presses: the film's press-to-press scatter averages out
    unit_forces: list[float] = field(default_factory=lambda: staircase(14))
    check_presses: int = 8   # held-out presses per unit: fewer leave the error figure itself too noisy (docs)
    unload_forces: list[float] = field(default_factory=lambda: [10.0, 8.0, 6.0, 4.0, 3.0, 2.0, 1.0])
    check_forces: list[float] = field(default_factory=lambda: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0])
    loads: list[float] = field(default_factory=lambda: [1.0, 3.0, 5.0, 11.0])
    check_load: float = 11.0
    block: int = 2
    unit_tip_diameter_mm: float = 1.5
    block_tip_area_mm2: float = 176.7
    crosstalk: bool = True
    ramp_s: float = 0.3
    settle_s: float = 0.3
    capture_s: float = 0.4
    baseline_s: float = 3.0
    press_baseline_s: float = 0.2
    preload_n: float = 0.1       # every unit press first holds this force ...
    preload_s: float = 6.0       # ... this long, so the film's creep has settled before any capture
    crosstalk_hold_s: float = 8.0
    crosstalk_capture_s: float = 2.0
    period_ms: float = 20.0
    precise: bool = True
    baud: int = 2_000_000

    def digest(self) -> str:
        """Fingerprint of the session plan. Ports are left out: a board may come back on another
        device after a replug; a journal from another (simulated) pad is caught on replay instead."""
        plan = {k: v for k, v in asdict(self).items() if k not in ("port", "gauge")}
        return hashlib.sha256(json.dumps(plan, sort_keys=True).encode()).hexdigest()[:16]


@dataclass
class Point:
    """One captured point: mean frame and mean gauge force over the capture window."""

    press: int
    step: str
    tag: str
    level: int              # -1 for the no-load baseline of the press
    target_n: float
    force_n: float
    force_sd_n: float
    t_s: float
    counts: np.ndarray      # (rows, cols) mean counts
    counts_sd: np.ndarray   # (rows, cols) std over the window
    rejected: int
    tips: list[list[float]]

    def to_json(self) -> str:
        d = asdict(self)
        d["counts"] = self.counts.tolist()
        d["counts_sd"] = self.counts_sd.tolist()
        return json.dumps(d, separators=(",", ":"))

    @classmethod
    def from_dict(cls, d: dict) -> Point:
        d = dict(d)
        d["counts"] = np.asarray(d["counts"], float)
        d["counts_sd"] = np.asarray(d["counts_sd"], float)
        return cls(**d)
