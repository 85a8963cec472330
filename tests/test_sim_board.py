"""The simulated board over its pyserial URL: commands, replies, garbage, modes, unplug."""

import time

import numpy as np
import pytest
import serial

import vitac_hw  # noqa: F401
from vitac_hw import protocol as P
from vitac_hw.codec import Ack, Decoder, ErrorReply
from vitac_hw.io.stream import BoardStream, MultiStream


def _open(url="sim://simt?boot=0&seed=1&clock=virtual"):
    return serial.serial_for_url(url, baudrate=2_000_000, timeout=0.2)


def _collect(port, dec, n_frames):
    msgs = []
    while sum(isinstance(m, P.Frame) for m in msgs) < n_frames:
        msgs += dec.feed(port.read(4096))
    return msgs


def test_info_start_stop_and_frames_decode():
    port, dec = _open(), Decoder()
    port.write(P.cmd_info())
    msgs = dec.feed(port.read(P.HEADER_SIZE + 37 + 2))
    assert isinstance(msgs[0], P.Info) and msgs[0].pad_id == "simt" and msgs[0].rows == 16
    port.write(P.cmd_start())
    msgs = _collect(port, dec, 50)
    assert isinstance(msgs[0], Ack) and msgs[0].cmd_type == P.MsgType.START
    frames = [m for m in msgs if isinstance(m, P.Frame)]
    assert [f.seq for f in frames] == list(range(len(frames)))
    port.write(P.cmd_stop())
    tail = dec.feed(port.read(100000))
    assert any(isinstance(m, Ack) and m.cmd_type == P.MsgType.STOP for m in tail)
    assert port.read(1000) == b""  # nothing after STOP
    assert dec.crc_errors == 0 and dec.dropped == 0


def test_errors_for_unknown_malformed_and_corrupt_commands_while_streaming():
    port, dec = _open("sim://simerr?boot=0&seed=2&clock=virtual"), Decoder()
    port.write(P.cmd_start())
    _collect(port, dec, 5)
    port.write(P.encode_message(0x55))                                  # unknown type
    port.write(P.encode_message(P.MsgType.SET_MODE, b"\x01"))           # bad length
    bad = bytearray(P.cmd_info())
    bad[-1] ^= 0xFF
    port.write(bytes(bad))                                              # bad CRC
    port.write(P.cmd_set_mode(P.Mode.FAST)[:-2] + b"\x00\x00")          # bad CRC again
    port.write(P.encode_message(P.MsgType.SET_MODE, bytes([7, 0, 0, 0, 0])))  # bad value
    port.write(b"\x00\xff garbage \xa5\x5a\x01")                        # line noise
    msgs = _collect(port, dec, 40)
    errors = [(m.cmd_type, m.code) for m in msgs if isinstance(m, ErrorReply)]
    assert (0x55, P.ErrorCode.UNKNOWN_TYPE) in errors
    assert (P.MsgType.SET_MODE, P.ErrorCode.BAD_LENGTH) in errors
    assert errors.count((0, P.ErrorCode.BAD_CRC)) == 2
    assert (P.MsgType.SET_MODE, P.ErrorCode.BAD_VALUE) in errors
    assert dec.crc_errors == 0 and dec.dropped == 0  # frames kept flowing, intact


def test_precise_mode_is_flagged_and_four_times_slower():
    port, dec = _open("sim://simmode?boot=0&seed=3&clock=virtual"), Decoder()
    port.write(P.cmd_start())
    fast = [m for m in _collect(port, dec, 30) if isinstance(m, P.Frame)]
    port.write(P.cmd_set_mode(P.Mode.PRECISE))
    msgs = _collect(port, dec, 60)
    precise = [m for m in msgs if isinstance(m, P.Frame) and m.flags & P.FLAG_PRECISE]
    assert fast[0].flags & P.FLAG_PRECISE == 0 and len(precise) > 10
    dt_fast = np.diff([f.board_us for f in fast]).mean()
    dt_precise = np.diff([f.board_us for f in precise]).mean()
    assert 3.5 < dt_precise / dt_fast < 4.5
    assert 280 < 1e6 / dt_fast < 300  # fast: 13 us x 256 conversions plus row switches


def test_frame_period_setting_paces_frames():
    port, dec = _open("sim://simrate?boot=0&seed=3&clock=virtual"), Decoder()
    port.write(P.cmd_set_mode(P.Mode.FAST, 33333) + P.cmd_start())
    frames = [m for m in _collect(port, dec, 10) if isinstance(m, P.Frame)]
    assert np.allclose(np.diff([f.board_us for f in frames]), 33333, atol=1)


def test_wrong_baud_reads_garbage_only():
    port = serial.serial_for_url("sim://simbaud?boot=0&seed=1&clock=virtual", baudrate=115200, timeout=0.2)
    port.write(P.cmd_info() + P.cmd_start())
    dec = Decoder()
    assert dec.feed(port.read(5000)) == []


def test_unknown_option_and_bad_name_are_refused():
    with pytest.raises(serial.SerialException, match="unknown sim:// option"):
        _open("sim://x?boot=0&sead=1")
    with pytest.raises(serial.SerialException, match="device name"):
        _open("sim://../etc")


def test_gauge_reads_the_force_the_pad_feels():
    board = _open("sim://simgauge?boot=0&seed=1&clock=virtual&scene=demo")
    gauge = serial.serial_for_url("sim://gauge?rig=simgauge", timeout=0.2)
    rig = board._rig
    board.write(P.cmd_start())
    board.read(338 * 50)
    gauge.write(b"?\r")
    line = gauge.readline().decode()
    value, unit = line.split()
    truth = rig.total_force(rig.clock.now())
    assert unit == "N" and abs(float(value) - truth) < 0.02


HANG_S = 120.0  # only bounds a hang: every wait below ends on its condition


def test_stream_survives_unplug_and_replug():
    # the cable is out for 2 s of the (real-time) rig clock: a reader starved by a loaded machine for a
    # good part of that still reads while it is out, so the unplug is seen; the rest is counted in frames
    s = BoardStream("sim://simplug?boot=0&seed=4&unplug_after=0.3&unplug_for=2").start()
    try:
        deadline = time.monotonic() + HANG_S
        seen_after = 0
        while seen_after <= 20 and time.monotonic() < deadline:
            try:
                s.queue.get(timeout=0.1)
            except Exception:
                continue
            if s.reconnects:
                seen_after += 1
        assert s.reconnects >= 1 and seen_after > 20, f"reconnects {s.reconnects}, frames after {seen_after}"
    finally:
        s.stop()


def test_several_boards_at_once_are_stamped_with_host_and_board_time():
    t0 = time.time()
    with MultiStream(["sim://mA?boot=0&seed=1", "sim://mB?boot=0&seed=2"]) as m:
        got = {0: [], 1: []}
        deadline = time.monotonic() + HANG_S
        for tf in m.frames():
            got[tf.stream].append(tf)
            if min(len(v) for v in got.values()) >= 30 or time.monotonic() > deadline:
                break
        t1 = time.time()
    for frames in got.values():
        assert len(frames) >= 30
        host = np.array([f.host_time for f in frames])
        board = np.array([f.board_time for f in frames])
        assert np.all(np.diff(board) > 0) and np.all(np.diff(host) >= 0)
        # host stamps are UNIX times taken while the frames arrived (not a monotonic clock, not board time)
        assert t0 <= host[0] and host[-1] <= t1


def test_loop_port_streams_through_the_same_reader():
    s = BoardStream("loop://").start()
    try:
        frames = b"".join(P.encode_frame(i, 1000 * i, np.full((16, 16), i)) for i in range(5))
        s._port.write(b"noise" + frames)
        got = [s.queue.get(timeout=HANG_S) for _ in range(5)]
    finally:
        s.stop()
    assert [g.frame.seq for g in got] == list(range(5)) and got[4].samples.max() == 4


def test_discovery_lists_nano_adapters_with_their_info(monkeypatch):
    from serial.tools import list_ports_common

    from vitac_hw.io import ports

    nano = list_ports_common.ListPortInfo("sim://disc1?boot=0&seed=3")
    nano.vid, nano.pid, nano.serial_number, nano.description = 0x1A86, 0x7523, "A1B2C3", "USB2.0-Serial"
    other = list_ports_common.ListPortInfo("/dev/ttyS0")
    monkeypatch.setattr(ports.list_ports, "comports", lambda: [nano, other])
    found = ports.list_boards()
    assert [e.device for e in found] == ["sim://disc1?boot=0&seed=3"]  # the non-Nano port is not listed
    assert found[0].usb_serial == "A1B2C3" and found[0].adapter == "CH340"
    assert found[0].info["pad_id"] == "disc1" and found[0].info["rows"] == 16
    assert [e.device for e in ports.list_boards(probe=False, all_ports=True)] == ["/dev/ttyS0", "sim://disc1?boot=0&seed=3"]
