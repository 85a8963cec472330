"""Break the code on purpose where the self-referential tests used to guard it, and check a test notices.

Each mutation is one textual edit of one source file, applied to a scratch copy of the work tree (never to
the tree itself); the named tests then run on that copy and must FAIL. A mutation that the tests survive is
printed as SURVIVED and the script exits 1. Run it from the repository root with the project venv:

    .venv/bin/python scripts/mutation_check.py            # all mutations
    .venv/bin/python scripts/mutation_check.py axis rmse  # some of them

It is a developer check, not part of the suite: each mutation runs a few test files (a minute or two).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SKIP = shutil.ignore_patterns(".venv", ".git", "build", "__pycache__", ".pytest_cache", ".ruff_cache", "*.elf",
                              "*.o", "*.hex")


@dataclass(frozen=True)
class Mutation:
    name: str
    what: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]


MUTATIONS = [
    Mutation("axis", "the order map's axis: rows laid along the column axis and back",
             "vitac_hw/pad/geometry.py",
             "return np.array(AXES[design.mounting.row_axis]), np.array(AXES[design.mounting.col_axis])",
             "return np.array(AXES[design.mounting.col_axis]), np.array(AXES[design.mounting.row_axis])",
             ("tests/test_fab_order_map.py",)),
    Mutation("knee", "the fit's saturation knee: onset where the slope falls to 40 % instead of 50 %",
             "vitac_hw/calibration/fit.py",
             "ONSET_SLOPE_FRACTION = 0.5", "ONSET_SLOPE_FRACTION = 0.4",
             ("tests/test_calibration_fit.py",)),
    Mutation("rmse", "the metrics' RMSE: mean absolute error reported as the RMS error",
             "vitac_hw/calibration/analysis.py",
             'm["force_rel_rmse"] = float(np.sqrt(np.mean(rel**2)))',
             'm["force_rel_rmse"] = float(np.mean(np.abs(rel)))',
             ("tests/test_calibration_session.py::test_full_session_meets_every_acceptance_figure",)),
    Mutation("normalization", "the export's normalization: newtons written where force / onset belongs",
             "vitac_hw/policy/calibrated.py",
             "return by_stream[stream_id].apply(counts).normalized",
             "return by_stream[stream_id].apply(counts).force_n",
             ("tests/test_policy_export.py",)),
    Mutation("units", "the gauge unit conversion: the pound-force 1 % off",
             "vitac_hw/gauges/base.py",
             '"lbf": LBF_N,', '"lbf": LBF_N * 1.01,',
             ("tests/test_gauges.py",)),
    Mutation("levels", "the block presses' level weight set to 1: their mean replaces the fit's level, unweighed",
             "vitac_hw/calibration/levels.py",
             "weight = fit_level_var / (fit_level_var + block_var)", "weight = 1.0",
             ("tests/test_calibration_levels.py",)),
    Mutation("hysteresis", "the hysteresis against the unit's mean curve, not its own press's level",
             "vitac_hw/calibration/fit.py",
             "level = float(np.median(yl[keep_l] - fit.predict(fl[keep_l])))", "level = 0.0",
             ("tests/test_calibration_fit.py",)),
]


def _pytest(work: Path, tests: tuple[str, ...]) -> int:
    # PYTHONPATH puts the copy ahead of the editable install, for the tests and for every `vitac-hw`
    # or `python -m vitac_hw` they start
    env = {**os.environ, "PYTHONPATH": str(work)}
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *tests],
                          cwd=work, capture_output=True, text=True, env=env).returncode


def run(m: Mutation | None, tests: tuple[str, ...]) -> bool:
    """True when the tests fail on the copy (mutated by ``m``; None: the control, unmutated)."""
    with tempfile.TemporaryDirectory(prefix=f"mutant-{m.name if m else 'control'}-") as tmp:
        work = Path(tmp) / "tree"
        shutil.copytree(ROOT, work, ignore=SKIP)
        if m is not None:
            src = work / m.path
            text = src.read_text()
            if text.count(m.old) != 1:
                raise SystemExit(f"mutation {m.name}: the text to break is not found once in {m.path}; "
                                 "update the script")
            src.write_text(text.replace(m.old, m.new))
        return _pytest(work, tests) != 0


def main(names: list[str]) -> int:
    chosen = [m for m in MUTATIONS if not names or m.name in names]
    # control: the same tests on an unmutated copy must pass, or a "caught" would mean nothing
    tests = tuple(dict.fromkeys(t for m in chosen for t in m.tests))
    if run(None, tests):
        print(f"the tests fail on an unmutated copy: {', '.join(tests)}; fix that first", flush=True)
        return 2
    print(f"control  the unmutated copy passes {', '.join(tests)}", flush=True)
    survived = 0
    for m in chosen:
        caught = run(m, m.tests)
        survived += not caught
        print(f"{'caught  ' if caught else 'SURVIVED'} {m.name:12s} {m.what}  [{', '.join(m.tests)}]", flush=True)
    return 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
