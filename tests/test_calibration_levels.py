"""The equilibration presses narrow each characterized unit's level: recovered hidden level errors.

The samples are drawn here from a stated model of the bench (a unit's fitted level off by the
mean of its fitting presses' scatter; each block press a fresh draw of the same scatter, plus
reading noise that falls with force, plus an offset common to every unit), not from levels.py.
"""

from __future__ import annotations

import numpy as np

from vitac_hw.calibration.levels import BlockSample, level_shifts

SCATTER = 0.03        # the film's press-to-press scatter (ln, 1 sigma)
FIT_PRESSES = 6
LOADS = (3.0, 5.0, 11.0)
SHARE = 0.017         # a fully covered unit's share of the block load


def _bench(seed: int, units: int = 300, presses: int = 10, block_scatter: float = SCATTER,
           common: float = 0.0, level_sd: float = SCATTER / np.sqrt(FIT_PRESSES)):
    """Hidden level errors of the fitted curves, and the block samples a session would capture."""
    rng = np.random.default_rng(seed)
    errors = {(u // 16, u % 16): rng.normal(0.0, level_sd) for u in range(units)}
    samples = []
    for u, err in errors.items():
        for k in range(presses):
            draw = rng.normal(0.0, block_scatter)
            for load in LOADS:
                f = SHARE * load
                noise = rng.normal(0.0, 0.0004 / f)      # ~1 LSB of a ~100-count reading at 0.19 N
                residual = draw - err + common * load / 11 + noise
                samples.append(BlockSample(u, 1000 * u[0] + 50 * u[1] + k, load, residual, f))
    return errors, samples


def _rms(errors, shifts) -> tuple[float, float]:
    before = np.array(list(errors.values()))
    after = np.array([e + shifts.get(u, (0.0, 0))[0] for u, e in errors.items()])
    return float(np.sqrt(np.mean(before**2))), float(np.sqrt(np.mean(after**2)))


def test_block_presses_narrow_the_level_as_their_count_predicts():
    errors, samples = _bench(1)
    shifts = level_shifts(samples, SCATTER**2 / FIT_PRESSES)
    assert len(shifts) == len(errors) and {n for _, n in shifts.values()} == {10}
    before, after = _rms(errors, shifts)
    # 6 fitting and 10 block presses, each one draw of the scatter: sqrt(6 / 16) = 0.61 of the error left
    assert 0.52 < after / before < 0.72, (before, after)


def test_an_offset_common_to_every_unit_moves_no_level():
    errors, samples = _bench(2, common=0.04, level_sd=0.0)     # block presses read 4 % high on every unit
    shifts = level_shifts(samples, SCATTER**2 / FIT_PRESSES)
    assert max(abs(s) for s, _ in shifts.values()) < 0.02        # the scatter alone: ~0.006 rms
    assert abs(np.mean([s for s, _ in shifts.values()])) < 1e-9


def test_block_presses_that_carry_no_information_barely_move_a_level():
    errors, samples = _bench(3, block_scatter=0.30)             # a tip that loads the unit anyhow
    before, after = _rms(errors, level_shifts(samples, SCATTER**2 / FIT_PRESSES))
    assert after < 1.05 * before


def test_too_few_presses_or_units_leave_the_levels_alone():
    errors, samples = _bench(4, units=20, presses=2)
    assert level_shifts(samples, SCATTER**2 / FIT_PRESSES) == {}
    errors, samples = _bench(5, units=2)
    assert level_shifts(samples, SCATTER**2 / FIT_PRESSES) == {}
    errors, samples = _bench(6, units=20)
    assert level_shifts(samples, float("nan")) == {}
