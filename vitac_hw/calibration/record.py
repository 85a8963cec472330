"""The per-pad calibration record: ``calibration/pads/<pad>/calibration.json`` plus ``.npy`` arrays.

Why this shape: the JSON is what a reviewer diffs (who, when, which firmware, rig and
gauge, every unit fit, the dead units); the per-unit maps sit beside it as plain
``.npy`` arrays, loaded with ``allow_pickle=False``. Loading checks the schema, the
array shapes and, when given, the board's pad id, and fails with one clear line.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vitac_hw.calibration.fit import UnitFit, curve_inverse
from vitac_hw.calibration.normalize import conductance_us, drift_shift, log_response
from vitac_hw.errors import UserError
from vitac_hw.pad.design import REPO_ROOT

SCHEMA_VERSION = 1
PADS_DIR = REPO_ROOT / "calibration" / "pads"
PAD_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
ARRAYS = ("baseline_counts", "noise_lsb", "drift_lsb_per_min", "a", "b1", "psi", "f_min", "f_max", "log_gain",
          "dead")


class CalibrationError(UserError):
    """A calibration record is missing, malformed, or belongs to another pad."""


def validate_pad_name(name: str) -> str:
    """A pad name is a directory name: letters, digits, '-', '_', '.', no separators, no '..'."""
    if not PAD_NAME_RE.match(name or "") or ".." in name:
        raise CalibrationError(f"invalid pad name {name!r}: use 1-64 letters, digits, '-', '_' or '.', "
                               "starting with a letter or digit, without '/' or '..'")
    return name


@dataclass
class Calibrated:
    """A calibrated batch of frames: newtons, [0, 1], and where the estimate is inside the fitted range."""

    force_n: np.ndarray
    normalized: np.ndarray
    in_range: np.ndarray


@dataclass
class Calibration:
    """Everything needed to turn a pad's raw frames into force; see docs/calibration.md."""

    pad: str
    meta: dict
    baseline_counts: np.ndarray   # (rows, cols) reference no-load frame (mean counts)
    noise_lsb: np.ndarray         # no-load noise per unit
    drift_lsb_per_min: np.ndarray  # baseline drift per unit over the session
    adc_shift_lsb: float          # the ADC's offset at the reference baseline
    a: np.ndarray                 # per-unit curve: intercept (equilibration gain included), power-law slope, log onset
    b1: np.ndarray
    psi: np.ndarray
    b2: float                     # shared saturation shape: upper slope, joint sharpness
    k: float
    f_min: np.ndarray             # per-unit valid force range (N)
    f_max: np.ndarray
    log_gain: np.ndarray          # measured equilibration gain (log) against the pad shape, NaN if never measured
    dead: np.ndarray              # (rows, cols) bool
    unit_fits: list[UnitFit] = field(default_factory=list)
    pad_fit: UnitFit | None = None
    metrics: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.baseline_counts.shape)

    @property
    def saturation_n(self) -> float:
        """Pad-wide saturation onset: the top of the normalized [0, 1] scale."""
        return float(np.exp(np.median(self.psi[~self.dead]))) if (~self.dead).any() else float("nan")

    # --- applying ------------------------------------------------------------------

    def apply(self, frames: np.ndarray, baseline: np.ndarray | None = None) -> Calibrated:
        """Newtons and [0, 1] for frames (n, rows, cols) or one frame (rows, cols).

        ``baseline`` is optional no-load frames (or their mean) taken just before: with it
        the readout drift since calibration is removed; without it the calibration's own
        baseline is used. Dead units read 0 and are never in range; above the fitted range
        the force is held at its top (saturated) and flagged.
        """
        counts = np.asarray(frames, float)
        if counts.shape[-2:] != self.shape:
            raise CalibrationError(f"frames are {counts.shape[-2]}x{counts.shape[-1]}, the calibration of "
                                   f"{self.pad} is {self.shape[0]}x{self.shape[1]}")
        base = self.baseline_counts
        if baseline is not None:
            b = np.asarray(baseline, float)
            base = b.mean(axis=0) if b.ndim == 3 else b
        shift = self.adc_shift_lsb + drift_shift(base, self.baseline_counts, ~self.dead)
        delta = conductance_us(counts, shift) - conductance_us(base, shift)
        y = log_response(delta)
        force = curve_inverse(y, self.a, self.b1, self.b2, self.k, self.psi)
        loaded = np.isfinite(y) & (delta > 0)
        in_range = loaded & ~self.dead & (force >= self.f_min) & (force <= self.f_max)
        # above the fitted range the film is saturated: report the top of the range, flagged
        force = np.where(loaded & ~self.dead, np.minimum(force, self.f_max), 0.0)
        return Calibrated(force, np.clip(force / self.saturation_n, 0.0, 1.0), in_range)

    def check_board(self, pad_id: str, rows: int, cols: int) -> None:
        """Refuse a board whose EEPROM pad id or geometry is not this calibration's."""
        if pad_id and pad_id != self.pad:
            raise CalibrationError(f"the board reports pad id {pad_id!r}, this calibration is for {self.pad!r}")
        if (rows, cols) != self.shape:
            raise CalibrationError(f"the board streams {rows}x{cols}, the calibration of {self.pad} is "
                                   f"{self.shape[0]}x{self.shape[1]}")

    # --- files ---------------------------------------------------------------------

    def save(self, directory: Path) -> Path:
        """Write calibration.json and the arrays into ``directory``; returns the JSON path."""
        directory.mkdir(parents=True, exist_ok=True)
        for name in ARRAYS:
            np.save(directory / f"{name}.npy", np.asarray(getattr(self, name)), allow_pickle=False)
        doc = {
            "schema_version": SCHEMA_VERSION,
            "pad": self.pad,
            **self.meta,
            "rows": self.shape[0], "cols": self.shape[1],
            "adc_shift_lsb": self.adc_shift_lsb,
            "shape": {"b2": self.b2, "k": self.k},
            "saturation_onset_n": self.saturation_n,
            "dead_units": [[int(r), int(c)] for r, c in zip(*np.nonzero(self.dead), strict=True)],
            "pad_fit": self.pad_fit.to_dict() if self.pad_fit else None,
            "unit_fits": [u.to_dict() for u in self.unit_fits],
            "metrics": self.metrics,
            "arrays": {name: f"{name}.npy" for name in ARRAYS},
        }
        path = directory / "calibration.json"
        path.write_text(json.dumps(doc, indent=2, default=_json_default) + "\n", encoding="utf-8")
        return path

    @classmethod
    def load(cls, pad_or_path: str | Path, pads_dir: Path = PADS_DIR) -> Calibration:
        """Load by pad name (from ``calibration/pads/``) or by a directory or calibration.json path."""
        p = Path(pad_or_path)
        if p.suffix == ".json" or p.is_dir() or len(p.parts) > 1:
            path = p if p.suffix == ".json" else p / "calibration.json"
        else:
            path = pads_dir / validate_pad_name(str(pad_or_path)) / "calibration.json"
        if not path.is_file():
            raise CalibrationError(f"no calibration record at {path}: run `vitac-hw calibrate {p.stem}` first")
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise CalibrationError(f"{path} is not valid JSON: {exc}") from None
        return cls._from_doc(doc, path)

    @classmethod
    def _from_doc(cls, doc: dict, path: Path) -> Calibration:
        if not isinstance(doc, dict) or doc.get("schema_version") != SCHEMA_VERSION:
            got = doc.get("schema_version") if isinstance(doc, dict) else None
            raise CalibrationError(f"{path}: schema_version {got!r}, this vitac-hw reads {SCHEMA_VERSION}")
        try:
            pad = validate_pad_name(doc["pad"])
            rows, cols = int(doc["rows"]), int(doc["cols"])
            arrays = {}
            for name in ARRAYS:
                file = str(doc["arrays"][name])
                if Path(file).name != file or file.startswith("."):
                    raise CalibrationError(f"{path}: array file {file!r} must be a plain name beside the record")
                try:
                    arr = np.load(path.parent / file, allow_pickle=False)
                except (OSError, ValueError) as exc:
                    raise CalibrationError(f"{path}: array {name} unreadable: {exc}") from None
                if arr.shape != (rows, cols):
                    raise CalibrationError(f"{path}: array {name} is {arr.shape}, expected ({rows}, {cols})")
                arrays[name] = arr
            meta_keys = ("date", "firmware", "rig", "gauge", "session")
            return cls(pad=pad, meta={k: doc[k] for k in meta_keys if k in doc},
                       adc_shift_lsb=float(doc["adc_shift_lsb"]),
                       b2=float(doc["shape"]["b2"]), k=float(doc["shape"]["k"]),
                       unit_fits=[UnitFit.from_dict(u) for u in doc["unit_fits"]],
                       pad_fit=UnitFit.from_dict(doc["pad_fit"]) if doc.get("pad_fit") else None,
                       metrics=doc.get("metrics", {}), **{k: (v.astype(bool) if k == "dead" else v.astype(float))
                                                          for k, v in arrays.items()})
        except CalibrationError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationError(f"{path}: malformed record ({type(exc).__name__}: {exc})") from None


def _json_default(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    raise TypeError(f"not JSON serializable: {type(o).__name__}")
