"""A synthetic multi-camera scene: what three RGB-D cameras around a table would hand the observation builder.

Used by ``vitac-hw bench policy`` and the tests, so the benchmark measures realistic clouds
(a table with objects inside the workspace, floor and walls outside it) instead of a unit cube.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vitac_hw.policy.sampling import Box

WORKSPACE = Box(lo=(-300.0, -300.0, -5.0), hi=(300.0, 300.0, 300.0))


@dataclass(frozen=True)
class Scene:
    """Per-view camera-frame clouds (m, 3) in mm, camera-to-base extrinsics, and the base-frame truth."""

    clouds: list[np.ndarray]
    extrinsics: list[np.ndarray]
    base_points: list[np.ndarray]


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Camera-to-base 4x4 of a camera at ``eye`` whose +z looks at ``target`` (OpenCV-style optical frame)."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 1e-9 else np.array([1.0, 0.0, 0.0])
    y = np.cross(z, x)
    t = np.eye(4)
    t[:3, :3] = np.column_stack([x, y, z])
    t[:3, 3] = eye
    return t


def _surface_points(rng: np.random.Generator, n: int) -> np.ndarray:
    """Base-frame samples of a table top, two boxes and a ball, plus clutter outside the workspace."""
    parts = []
    n_table, n_obj, n_out = int(0.5 * n), int(0.3 * n), n - int(0.5 * n) - int(0.3 * n)
    parts.append(np.column_stack([rng.uniform(-400, 400, n_table), rng.uniform(-400, 400, n_table),
                                  rng.normal(0.0, 0.8, n_table)]))
    for centre, half in (((80.0, -60.0, 40.0), (40.0, 30.0, 40.0)), ((-120.0, 90.0, 25.0), (25.0, 60.0, 25.0))):
        face = rng.uniform(-1, 1, (n_obj // 3, 3))
        axis = rng.integers(0, 3, n_obj // 3)
        face[np.arange(face.shape[0]), axis] = np.sign(face[np.arange(face.shape[0]), axis])
        parts.append(np.asarray(centre) + face * np.asarray(half))
    n_ball = n_obj - 2 * (n_obj // 3)
    d = rng.normal(size=(n_ball, 3))
    parts.append(np.array([0.0, 150.0, 35.0]) + 35.0 * d / np.linalg.norm(d, axis=1, keepdims=True))
    parts.append(np.column_stack([rng.uniform(-1500, 1500, n_out), np.full(n_out, 1200.0) + rng.normal(0, 2, n_out),
                                  rng.uniform(-800, 1500, n_out)]))
    return np.concatenate(parts)


def make_scene(n_views: int = 3, points_per_view: int = 50_000, seed: int = 0) -> Scene:
    """``n_views`` cameras on a ring above the table, each seeing ``points_per_view`` points with 1 mm noise."""
    rng = np.random.default_rng(seed)
    clouds, extrinsics, truth = [], [], []
    for i in range(n_views):
        angle = 2 * np.pi * i / max(n_views, 1)
        eye = np.array([900 * np.cos(angle), 900 * np.sin(angle), 700.0])
        ext = look_at(eye, np.array([0.0, 0.0, 0.0]))
        base = _surface_points(rng, points_per_view)
        base += rng.normal(0.0, 1.0, base.shape)
        cam = (base - ext[:3, 3]) @ ext[:3, :3]
        clouds.append(cam.astype(np.float32))
        extrinsics.append(ext)
        truth.append(base)
    return Scene(clouds, extrinsics, truth)
