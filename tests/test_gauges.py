"""Gauge drivers against the simulated gauge: the force read back is the force the stand applies."""

from __future__ import annotations

import pytest
import serial

import vitac_hw  # noqa: F401  (registers sim://)
from vitac_hw.gauges import GaugeError, open_gauge, parse_reading
from vitac_hw.sim.indenter import SimStand
from vitac_hw.sim.rig import get_rig


@pytest.mark.parametrize(("reply", "newtons"), [
    ("4.285 N\r\n", 4.285), ("+1.000kgf", 9.80665), ("-0.500 lbF", -2.2241108), ("12.5 lb", 55.60277),
    ("+0.250NTO", 0.25), ("3", 3.0), ("250 gf", 2.4516625),
])
def test_parse_reading_converts_units(reply, newtons):
    assert parse_reading(reply) == pytest.approx(newtons, rel=1e-6)


@pytest.mark.parametrize("reply", ["*10", "", "N", "4.2 furlongs"])
def test_parse_reading_rejects_errors_and_garbage(reply):
    with pytest.raises(GaugeError):
        parse_reading(reply)


def _pressed_rig(name: str, force: float):
    rig = get_rig(name, seed=3, clock="virtual", scene="idle")
    board = serial.serial_for_url(f"sim://{name}?seed=3&clock=virtual&scene=idle", baudrate=2_000_000, timeout=0.5)
    stand = SimStand(rig)
    stand.place([(7.5, 7.5, 7.5)])
    stand.ramp_to([force], 0.0)
    return rig, board


@pytest.mark.parametrize("proto", ["mark10", "imada"])
def test_driver_reads_the_stand_force(proto):
    _, board = _pressed_rig(f"g-{proto}", 6.5)
    with open_gauge(f"sim://gauge?rig=g-{proto}&proto={proto}") as gauge:
        readings = [gauge.read() for _ in range(20)]
    board.close()
    assert sum(readings) / len(readings) == pytest.approx(6.5, abs=0.01)


def test_mark10_reads_newtons_whatever_unit_the_gauge_was_left_in():
    _, board = _pressed_rig("g-units", 4.0)
    port = serial.serial_for_url("sim://gauge?rig=g-units", timeout=0.5)
    port.write(b"LB\r?\r")                 # a previous user left it in pounds
    value, unit = port.read_until(b"\n").decode().split()
    assert unit.lower() == "lb" and float(value) == pytest.approx(4.0 / 4.4482216, abs=0.01)
    port.close()
    with open_gauge("sim://gauge?rig=g-units") as gauge:   # the driver selects newtons on open
        assert gauge.read() == pytest.approx(4.0, abs=0.02)
    board.close()


def test_mark10_zero_tares_the_load():
    _, board = _pressed_rig("g-zero", 2.0)
    with open_gauge("sim://gauge?rig=g-zero") as gauge:
        gauge.zero()
        assert gauge.read() == pytest.approx(0.0, abs=0.02)
    board.close()


def test_missing_gauge_is_a_one_line_error():
    with pytest.raises(GaugeError, match="cannot open gauge"):
        open_gauge("mark10:/dev/does-not-exist-vitac")


def test_silent_gauge_is_reported():
    with open_gauge("imada:loop://", timeout_s=0.05) as gauge:   # a loopback echoes "D\r" back: not a reading
        with pytest.raises(GaugeError):
            gauge.read()


def test_unplugged_gauge_is_a_gauge_error_not_a_traceback():
    from vitac_hw.gauges.mark10 import Mark10

    port = serial.serial_for_url("loop://", timeout=0.05)
    gauge = Mark10(port, "mark10:loop://")
    port.close()                             # the cable is pulled: pyserial raises on every call
    with pytest.raises(GaugeError, match="unplugged"):
        gauge.read()
