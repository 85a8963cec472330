"""Contact model: how a rigid indenter pressed onto the pad spreads its force over the units.

The pad is a thin compliant layer on a soft finger, so a Winkler foundation fits it:
each patch of pad pushes back in proportion to how far the indenter has sunk into it.
Given the gap between the indenter surface and the pad at each point and the total
force, we find the indentation depth that balances the force. A flat gauge tip then
gives a uniform pressure over its footprint, a sphere or a hex-key edge a peaked one.

Coordinates are pad face coordinates (u along rows, v along columns, mm, origin at the
active-area centre), as returned by ``PadGeometry.face_coords``.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq

SUBSAMPLES = 6  # sample points per cell side: partial coverage of a cell counts in proportion
STIFFNESS_N_PER_MM3 = 0.5  # foundation stiffness of pad on TPU finger: pressure (N/mm^2) per mm of sinking


def sample_points(rows: int, cols: int, pitch_mm: float, sub: int = SUBSAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """(u, v) of ``sub x sub`` sample points inside every cell, shape (rows*sub, cols*sub) each."""
    off = (np.arange(sub) + 0.5) / sub
    u = ((np.arange(rows)[:, None] + off[None, :]).ravel() - rows / 2) * pitch_mm
    v = ((np.arange(cols)[:, None] + off[None, :]).ravel() - cols / 2) * pitch_mm
    return np.meshgrid(u, v, indexing="ij")


def bin_to_cells(fine: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """Sum a (rows*sub, cols*sub) map into (rows, cols) cells."""
    sub = fine.shape[0] // rows
    return fine.reshape(rows, sub, cols, sub).sum(axis=(1, 3))


def forces_from_gap(gap_mm: np.ndarray, total_force_n: float, rows: int, cols: int, pitch_mm: float,
                    stiffness: float = STIFFNESS_N_PER_MM3) -> np.ndarray:
    """Per-unit force (N) for an indenter whose surface is ``gap_mm`` above each sample point.

    ``gap_mm`` is on the fine sample grid of :func:`sample_points` (inf where the indenter is
    absent). The indenter sinks until the foundation carries ``total_force_n``.
    """
    gap = np.asarray(gap_mm, float)
    finite = np.isfinite(gap)
    if total_force_n <= 0 or not finite.any():
        return np.zeros((rows, cols))
    rel = np.where(finite, gap - gap[finite].min(), np.inf)
    k = stiffness * (pitch_mm * rows / gap.shape[0]) ** 2   # N per mm of penetration, per sample point

    def excess(d: float) -> float:
        return k * np.clip(d - rel, 0.0, None).sum() - total_force_n

    hi = 1e-3
    while excess(hi) < 0:
        hi *= 2.0
    d = brentq(excess, 0.0, hi, xtol=1e-9)
    pen = np.clip(d - rel, 0.0, None)
    return bin_to_cells(pen * (total_force_n / pen.sum()), rows, cols)


def round_tip_forces(center_uv_mm: tuple[float, float], radius_mm: float, force_n: float,
                     rows: int, cols: int, pitch_mm: float) -> np.ndarray:
    """Per-unit force under a flat round gauge tip: uniform pressure over its footprint.

    Force falling on the film outside the active cells is lost, as on the real pad.
    """
    u, v = sample_points(rows, cols, pitch_mm)
    inside = (u - center_uv_mm[0]) ** 2 + (v - center_uv_mm[1]) ** 2 <= radius_mm**2
    cell_area = (pitch_mm / u.shape[0] * rows) ** 2
    pressure = force_n / (np.pi * radius_mm**2)
    return bin_to_cells(inside * pressure * cell_area, rows, cols)


def sphere_forces(center_uv_mm: tuple[float, float], radius_mm: float, force_n: float,
                  rows: int, cols: int, pitch_mm: float) -> np.ndarray:
    """Per-unit force under a rigid sphere (a fingertip-like press)."""
    u, v = sample_points(rows, cols, pitch_mm)
    d2 = (u - center_uv_mm[0]) ** 2 + (v - center_uv_mm[1]) ** 2
    gap = np.where(d2 < radius_mm**2, radius_mm - np.sqrt(np.clip(radius_mm**2 - d2, 0, None)), np.inf)
    return forces_from_gap(gap, force_n, rows, cols, pitch_mm)
