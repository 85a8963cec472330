"""The paper's tactile ablations as transforms: coarser resolution (block pooling) and binarization.

A transform maps ``(frame, geometry) -> (frame, geometry)`` so the pooled readings stay attached
to positions: a pooled unit sits at the centre of its block of original units, taken from the
pad geometry (the one source of truth), so 8x8 and 4x4 tactile points lie on the same finger
surface as the 16x16 ones.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from vitac_hw.errors import UserError
from vitac_hw.pad.geometry import PadGeometry


def _blocks(a: np.ndarray, k: int) -> np.ndarray:
    """Average a (rows, cols, *tail) array over k x k blocks -> (rows/k, cols/k, *tail)."""
    rows, cols = a.shape[:2]
    return a.reshape(rows // k, k, cols // k, k, *a.shape[2:]).mean(axis=(1, 3))


def pool_frame(frame: np.ndarray, k: int) -> np.ndarray:
    """Mean of each k x k block of a (rows, cols) frame, e.g. 16x16 -> 8x8 with k = 2."""
    f = np.asarray(frame, float)
    if f.ndim != 2:
        raise UserError(f"pooling needs a (rows, cols) frame, got shape {f.shape}")
    _check_divisible(f.shape[0], f.shape[1], k)
    return _blocks(f, k)


def pool_geometry(geometry: PadGeometry, k: int) -> PadGeometry:
    """Geometry of the pooled pad: one unit per k x k block, at the block's centre, with its mean normal."""
    r, c = geometry.rows, geometry.cols
    _check_divisible(r, c, k)
    pos = _blocks(geometry.positions.reshape(r, c, 3), k).reshape(-1, 3)
    nrm = _blocks(geometry.normals.reshape(r, c, 3), k).reshape(-1, 3)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    design = replace(geometry.design, name=f"{geometry.design.name}-pool{k}", rows=r // k, cols=c // k,
                     pitch_mm=geometry.design.pitch_mm * k)
    return PadGeometry(design, pos, nrm)


def _check_divisible(rows: int, cols: int, k: int) -> None:
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
        raise UserError(f"pooling block size must be a positive integer, got {k!r}")
    if rows % k or cols % k:
        raise UserError(f"a {rows}x{cols} pad cannot be pooled in {k}x{k} blocks (not divisible)")


class Pool:
    """Resolution ablation: ``Pool(2)`` turns 16x16 into 8x8, ``Pool(4)`` into 4x4."""

    def __init__(self, k: int) -> None:
        _check_divisible(k, k, k)
        self.k = k

    def __call__(self, frame: np.ndarray, geometry: PadGeometry) -> tuple[np.ndarray, PadGeometry]:
        return pool_frame(frame, self.k), pool_geometry(geometry, self.k)


class Binarize:
    """Contact/no-contact ablation: 1 where the reading exceeds ``threshold``, else 0."""

    def __init__(self, threshold: float) -> None:
        if not np.isfinite(threshold):
            raise UserError(f"binarization threshold must be a finite number, got {threshold!r}")
        self.threshold = float(threshold)

    def __call__(self, frame: np.ndarray, geometry: PadGeometry) -> tuple[np.ndarray, PadGeometry]:
        return (np.asarray(frame, float) > self.threshold).astype(float), geometry
