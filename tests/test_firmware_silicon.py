"""The twin behaves like the silicon where day one on a real Nano depends on it: the USART's transmit
buffer, the real bootloaders after a DTR reset, the watchdog, RC settling of the sense node and the
ADC's transfer function; and the host waits for a booting board, `identify` names a pad.

Expectations come from the ATmega328P datasheet (stated at each test), from tiny test programs
whose right answer is known by hand, and from the project's host decoder."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from vitac_hw import protocol as P
from vitac_hw.codec import decode_bytes
from vitac_hw.firmware.build import build_firmware
from vitac_hw.firmware.simboard import board_pty, bootloader_hex, run_board
from vitac_hw.pad.physics import adc_code

USART_PROGRAM = r"""
#include <avr/io.h>
static void put(uint8_t b) { while (!(UCSR0A & _BV(UDRE0))) {} UDR0 = b; }
int main(void)
{
    UCSR0A = _BV(U2X0);
    UBRR0H = 0; UBRR0L = 1;                      /* 1 Mbaud at 16 MHz */
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);          /* 8N1: 10 bits a frame */
    UCSR0B = _BV(TXEN0);
    uint8_t s0 = UCSR0A;
    UDR0 = 'a';                                  /* to the shift register at once: buffer empty again */
    uint8_t s1 = UCSR0A;
    UDR0 = 'b';                                  /* waits in the buffer: UDRE0 = 0 */
    uint8_t s2 = UCSR0A;
    UDR0 = 'c';                                  /* buffer full: the USART ignores it */
    put('d');
    put((uint8_t)('0' + ((s0 >> UDRE0) & 1)));
    put((uint8_t)('0' + ((s1 >> UDRE0) & 1)));
    put((uint8_t)('0' + ((s2 >> UDRE0) & 1)));
    for (;;) {}
}
"""


def _inside_code_maps(rng: np.random.Generator, n: int) -> np.ndarray:
    maps = (rng.integers(0, 1024, (n, 16, 16)) + rng.uniform(0.4, 0.6, (n, 16, 16))) / 1024.0
    maps[0, :, ::2], maps[0, :, 1::2] = 0.5 / 1024, 1023.5 / 1024   # full-scale steps at every switch
    return maps


def test_usart_transmit_buffer_and_lost_write(harness, tmp_path):
    """Datasheet 20.6 and 20.11: UDR0 is a one-byte buffer in front of the shift register; UDRE0 is
    set while it is empty; a write while UDRE0 = 0 is ignored. Bytes leave 10 bit times apart."""
    src = tmp_path / "usart.c"
    src.write_text(USART_PROGRAM)
    elf = tmp_path / "usart.elf"
    subprocess.run(["avr-gcc", "-mmcu=atmega328p", "-Os", "-o", str(elf), str(src)], check=True)
    run = run_board(elf, 0.002, harness=harness)
    assert run.tx == b"abd110"          # 'c' lost; UDRE0 read 1, 1 (a went to the shift register), 0
    assert run.summary["lost_tx_bytes"] == 1 and run.summary["tx_written"] == 7
    bit = 8 * 2                          # U2X: 8 cycles a bit, UBRR + 1 = 2
    gaps = np.diff(run.tx_cycles.astype(np.int64))
    assert gaps[0] == 10 * bit           # 'b' waited in the buffer: it follows 'a' back to back
    assert np.all(gaps >= 10 * bit)      # never faster than one 8N1 frame


def test_fast_streaming_loses_no_transmit_byte(fw, harness):
    """The main loop's UDRE test and UDR0 write share one interrupt-free section: with the real
    transmit buffer in the twin, 2 Mbaud fast streaming writes no byte to a full buffer."""
    maps = _inside_code_maps(np.random.default_rng(21), 17)
    run = run_board(fw.elf, 0.004 + 300 / 290, maps, [(0.002, P.cmd_start())], harness=harness)
    dec = decode_bytes(run.tx)
    assert run.summary["lost_tx_bytes"] == 0 and dec.counters.crc_errors == 0
    n = len(dec.batch)
    assert n >= 300
    assert np.array_equal(dec.batch.samples, adc_code(maps[np.arange(n) % len(maps)]))


def test_harness_adc_is_the_datasheet_transfer_function(harness, tmp_path):
    """Datasheet 24.7: ADC = Vin * 1024 / Vref, truncated to 0..1023. The harness's conversion (with
    the millivolts it hands simavr) must give that code on both sides of every code boundary."""
    k = np.arange(1024)
    v = np.concatenate([k / 1024, np.nextafter(k / 1024, -1), (k + 0.5) / 1024, [1.0, 1.2, -0.1]])
    src, out = tmp_path / "v.f64", tmp_path / "c.u16"
    v.astype("<f8").tofile(src)
    subprocess.run([str(harness), "--adc-table", str(src), str(out)], check=True)
    got = np.fromfile(out, dtype="<u2")
    expect = np.clip(np.floor(v * 1024), 0, 1023)   # Vin / Vref = v
    assert np.array_equal(got, expect)


def test_slow_rc_node_is_caught(fw, harness):
    """The sense node settles as an RC step; a node four times slower than the board's (tau 4 us)
    leaves full-scale steps short of their value at the sample-and-hold, and the harness says so."""
    maps = _inside_code_maps(np.random.default_rng(5), 3)
    host = [(0.002, P.cmd_start())]
    ok = run_board(fw.elf, 0.03, maps, host, harness=harness)
    slow = run_board(fw.elf, 0.03, maps, host, tau_ns=4000, harness=harness)
    assert ok.summary["unsettled"] == 0 and ok.summary["max_settle_error_lsb"] < 0.5
    assert slow.summary["unsettled"] > 100 and slow.summary["max_settle_error_lsb"] > 1
    got = decode_bytes(slow.tx).batch
    assert not np.array_equal(got.samples, adc_code(maps[np.arange(len(got)) % 3]))


@pytest.mark.parametrize("bootloader", ["atmegaboot", "optiboot"])
def test_real_bootloader_start_and_watchdog_recovery(harness, bootloader):
    """Through the real bootloader after a DTR reset: INFO and frames within 3 s; a firmware hung on
    purpose streams again within 3 s, without a power cycle, and its next INFO has the watchdog flag."""
    from vitac_hw.firmware.bench import recovery_run, startup_run

    assert bootloader_hex(bootloader).exists()
    start = startup_run(bootloader)
    assert start["info_s"] is not None and 0 < start["info_s"] < 3
    assert start["first_frame_s"] is not None and start["first_frame_s"] < 3
    rec = recovery_run(bootloader)
    assert rec["recovered_s"] is not None and rec["recovered_s"] < 3
    assert rec["watchdog_flag"] is True


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "vitac_hw", *args], capture_output=True, text=True)


@pytest.mark.parametrize("bootloader", ["atmegaboot", "optiboot"])
def test_info_answers_first_call_after_the_dtr_reset(fw, harness, bootloader):
    """`vitac-hw info --port PTY` on the twin behind a pty: opening it resets the board into its real
    bootloader (the harness counts the DTR reset); the first call still gets INFO."""
    maps = _inside_code_maps(np.random.default_rng(2), 2)
    with board_pty(fw.elf, 120.0, maps, harness=harness, bootloader=bootloader) as path:
        proc = _cli("info", "--port", path, "--json", "--wait", "60")  # --wait bounds a hang on a loaded machine
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info["rows"] == 16 and info["baud"] == 2_000_000 and info["watchdog"] is False


def test_identify_round_trips_on_the_twin(fw, harness):
    maps = _inside_code_maps(np.random.default_rng(3), 2)
    with board_pty(fw.elf, 120.0, maps, harness=harness) as path:
        ident = _cli("identify", "--port", path, "--pad", "finger-L3", "--serial", "12345", "--rows", "9",
                     "--cols", "12", "--json", "--wait", "60")
        info = _cli("info", "--port", path, "--json", "--wait", "60")  # a second open: EEPROM kept
    assert ident.returncode == 0, ident.stderr
    assert info.returncode == 0, info.stderr
    got = json.loads(ident.stdout)
    assert (got["pad_id"], got["serial"], got["rows"], got["cols"]) == ("finger-L3", 12345, 9, 12)
    assert json.loads(info.stdout) == got


def test_identify_round_trips_on_sim_and_rejects_bad_names():
    proc = _cli("identify", "--port", "sim://idsim?boot=0&clock=virtual", "--pad", "left-index", "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["pad_id"] == "left-index"
    for bad in ("../etc", "a/b", "x" * 17, ""):
        proc = _cli("identify", "--port", "sim://idsim?boot=0&clock=virtual", "--pad", bad)
        assert proc.returncode == 2 and "invalid pad name" in proc.stderr and "Traceback" not in proc.stderr


def test_sim_board_boot_delay_is_fixed_by_the_seed_and_waited_for():
    """sim:// boots like a Nano after the DTR reset (1.4-1.6 s, the seed decides; boot=0: at once);
    commands sent meanwhile are lost, and the host's INFO resend waits it out (rig time, virtual clock)."""
    import serial

    from vitac_hw.io.stream import await_info
    from vitac_hw.urls.protocol_sim import boot_time_s

    times = {s: boot_time_s(s) for s in range(20)}
    assert all(1.4 <= t <= 1.6 for t in times.values()) and len(set(times.values())) == 20
    assert boot_time_s(3) == times[3]
    port = serial.serial_for_url("sim://bootd?seed=3&clock=virtual", baudrate=2_000_000, timeout=0.05)
    rig = port._rig
    t0 = rig.clock.now()
    port.write(P.cmd_info())
    assert port.read(1000) == b""                      # the bootloader ate it
    info, _ = await_info(port, wait_s=30)
    assert info.pad_id == "bootd" and rig.clock.now() - t0 >= times[3]
    port.close()
    quick = serial.serial_for_url("sim://bootq?seed=3&clock=virtual&boot=0", baudrate=2_000_000, timeout=0.05)
    quick.write(P.cmd_info())
    assert isinstance(decode_bytes(quick.read(45)).replies[0], P.Info)
    quick.close()


def test_plain_watchdog_reset_fails_on_both_bootloaders(harness):
    """Control for the watchdog design: the same hung firmware with a plain watchdog reset
    (-DBUG_WDT_RESET_MODE) locks the old ATmegaBOOT in a reset loop (WDRF keeps the watchdog on at
    16 ms, datasheet 10.9.2) and never streams again, and under optiboot (which clears MCUSR) it
    streams again without the watchdog flag. The real bootloaders in the twin show both faults."""
    from vitac_hw.firmware.bench import DTR_S, RESEND_S, timed_messages

    bad = build_firmware(2_000_000, ("BUG_HANG_AFTER=5", "BUG_WDT_RESET_MODE"))
    host = [(DTR_S + k * RESEND_S, P.cmd_info() + P.cmd_start()) for k in range(14)]
    old = run_board(bad.elf, 3.7, np.full((1, 16, 16), 0.5), host, bootloader="atmegaboot", dtr_s=DTR_S)
    frames = [m for _, m in timed_messages(old) if isinstance(m, P.Frame)]
    assert [f.seq for f in frames] == [0, 1, 2, 3, 4]            # hung for good
    assert old.summary["resets"] - old.summary["dtr_resets"] > 20  # the reset loop
    opti = run_board(bad.elf, 3.7, np.full((1, 16, 16), 0.5), host, bootloader="optiboot", dtr_s=DTR_S)
    msgs = timed_messages(opti)
    seqs = [m.seq for _, m in msgs if isinstance(m, P.Frame)]
    assert seqs[:6] == [0, 1, 2, 3, 4, 0]                        # it came back...
    assert not any(m.watchdog for _, m in msgs if isinstance(m, P.Info))  # ...but cannot say why


def test_adc_ring_overrun_is_never_silent(harness):
    """A main loop that stalls 8 ms once (-DBUG_STALL_AT=5) lets the ADC lap the 256-sample ring.
    The frame being packed goes out with an inverted CRC (the host drops it), the next one carries
    flag bit 2 (docs/protocol.md), and no frame with wrong samples passes unflagged."""
    bad = build_firmware(2_000_000, ("BUG_STALL_AT=5",))
    maps = _inside_code_maps(np.random.default_rng(1), 7)
    run = run_board(bad.elf, 0.06, maps, [(0.002, P.cmd_start())], harness=harness)
    dec = decode_bytes(run.tx)
    got = dec.batch
    seq = got.seq.astype(int)
    wrong = (got.samples != adc_code(maps[seq % 7])).reshape(len(seq), -1).any(axis=1)
    flagged = (got.flags & P.FLAG_OVERRUN) != 0
    assert dec.counters.crc_errors == 1 and flagged.sum() == 1
    first = int(np.flatnonzero(flagged)[0])
    assert seq[first] - seq[first - 1] == 2          # the lapped frame before it was dropped
    assert not (wrong & ~flagged).any()               # wrong samples only where the flag says so
    assert not wrong[first + 1:].any()                # and the stream is right again after it
