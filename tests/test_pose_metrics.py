"""Metrics: checked on poses whose errors are known by construction."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vitac_hw.pose.metrics import add, add_s, along_axis_mm, rotation_error_deg, symmetric_rotation_error_deg
from vitac_hw.pose.objects import hex_key, peg


def _turn(axis, deg, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(np.radians(deg) * np.asarray(axis, float)).as_matrix()
    m[:3, 3] = t
    return m


def test_add_of_a_translation_is_its_length():
    key = hex_key()
    pts = key.surface_points(500)
    truth = _turn([0, 0, 1], 30, [5, 6, 7])
    est = truth.copy()
    est[:3, 3] += [3.0, 4.0, 0.0]
    assert add(est, truth, pts) == pytest.approx(5.0)
    assert add_s(est, truth, pts) <= 5.0 + 1e-9


def test_rotation_error_is_the_geodesic_angle():
    a = _turn([1, 2, 3] / np.linalg.norm([1, 2, 3]), 37.0)
    assert rotation_error_deg(a, np.eye(4)) == pytest.approx(37.0)
    assert rotation_error_deg(_turn([0, 1, 0], 179.0), np.eye(4)) == pytest.approx(179.0)


def test_hex_key_turns_by_60_degrees_about_its_arm_are_free():
    key = hex_key()
    truth = _turn([0.3, 0.5, 0.8] / np.linalg.norm([0.3, 0.5, 0.8]), 50, [10, 0, 0])
    for k, extra in ((1, 0.0), (2, 2.0), (5, -3.0)):
        est = truth @ _turn(key.axis_dir, 60.0 * k + extra)
        assert rotation_error_deg(est, truth) == pytest.approx(abs(60.0 * k + extra) if k < 3 else
                                                               360 - abs(60.0 * k + extra), abs=1e-6)
        assert symmetric_rotation_error_deg(est, truth, key) == pytest.approx(abs(extra), abs=1e-4)
    # a turn about another axis is not forgiven
    tilt = truth @ _turn([0, 1, 0], 60.0)
    assert symmetric_rotation_error_deg(tilt, truth, key) == pytest.approx(60.0, abs=1e-6)


def test_slide_along_the_arm_is_reported_separately():
    key = hex_key()
    truth = _turn([0, 0, 1], 20, [1, 2, 3])
    est = truth @ _turn([1, 0, 0], 0.0, [4.0, 0.0, 0.0])          # 4 mm along the arm, in the object frame
    assert along_axis_mm(est, truth, key) == pytest.approx(4.0)
    est = truth @ _turn([1, 0, 0], 0.0, [0.0, 3.0, 0.0])          # sideways: nothing along the arm
    assert along_axis_mm(est, truth, key) == pytest.approx(0.0, abs=1e-9)


def test_add_s_forgives_a_peg_spinning_about_its_axis():
    p = peg()
    pts = p.surface_points(3000)
    est = _turn(p.axis_dir, 40.0)
    assert add(est, np.eye(4), pts) > 2.0
    assert add_s(est, np.eye(4), pts) < 0.6
