"""The official 3D-ViTac board's wiring: its wiring file, the generated headers, vitac-hw firmware built
for it (RCLK tied to SRCLK) and a board printing the official format, both on the simavr twin."""

import subprocess
import sys
import time

import numpy as np
import pytest
import serial

from vitac_hw import protocol as P
from vitac_hw.board import pinmap
from vitac_hw.codec import decode_bytes
from vitac_hw.codec_3dvitac import AsciiDecoder, sniff_format
from vitac_hw.firmware import pins
from vitac_hw.firmware.bench import inside_code_maps
from vitac_hw.firmware.build import build_firmware, build_official_ascii
from vitac_hw.firmware.simboard import run_board
from vitac_hw.pad.physics import adc_code


def test_official_wiring_file_matches_the_sketch_facts():
    """Facts from MatrixArray.ino: data D2, clock D3, no latch, S0-S3 D4-D7, inhibit D8, sense A0;
    the Nano's port bits come from the NANO_PINS table, not from the file."""
    sig = pinmap.load_pinmap(pinmap.wiring_path("3dvitac"))
    assert pinmap.self_check(sig) == []
    want = {"SR_DATA": "D2", "SR_CLOCK": "D3", "MUX_S0": "D4", "MUX_S1": "D5", "MUX_S2": "D6", "MUX_S3": "D7",
            "MUX_EN": "D8", "ADC_SENSE": "A0"}
    for name, nano in want.items():
        assert (sig[name].nano, sig[name].port, sig[name].bit) == (nano, *pinmap.NANO_PINS[nano][1:])
    assert sig["SR_LATCH"].tied_to == "SR_CLOCK" and sig["SR_LATCH"].net == sig["SR_CLOCK"].net


def test_generated_headers_are_current_and_follow_the_wiring():
    assert pins.main(["--check"]) == 0
    h = pins.HEADERS["3dvitac"].read_text()
    assert "#define SR_DATA_PORT PORTD" in h and "#define SR_DATA_BIT 2" in h and "#define SR_CLOCK_BIT 3" in h
    assert "#define SR_LATCH_TIED 1" in h and "SR_LATCH_PORT" not in h
    assert '#include "pins_3dvitac.h"' in pins.HEADER.read_text()


def test_a_tied_signal_must_be_tied_to_the_clock(tmp_path):
    bad = pins.WIRINGS["3dvitac"].read_text().replace('tied_to = "SR_CLOCK"', 'tied_to = "MUX_EN"')
    (tmp_path / "w.toml").write_text(bad)
    assert pins.main(["--wiring", "3dvitac", "--pinmap", str(tmp_path / "w.toml"), "--out",
                      str(tmp_path / "p.h")]) == 2


def test_vitac_firmware_on_the_official_wiring_puts_each_sample_on_its_unit(harness):
    """Random maps, a different one each frame: every sample must be its own unit's code, so a
    one-clock lag of the outputs (RCLK tied to SRCLK) would show as mismatches. The voltages lie well
    inside a code, so the RC-settled node (docs/board.md) has one right answer."""
    fw = build_firmware(2_000_000, board="3dvitac")
    maps = inside_code_maps(np.random.default_rng(4), 32)
    run = run_board(fw.elf, 0.2, maps, [(0.002, P.cmd_set_mode(P.Mode.FAST)), (0.003, P.cmd_start())],
                    harness=harness, wiring="3dvitac")
    got = decode_bytes(run.tx).batch
    n = len(got)
    assert n >= 40
    assert np.array_equal(got.samples, adc_code(maps[np.arange(n) % len(maps)]))
    assert run.faults == {"unsettled": 0, "multi_line": 0, "lost_tx_bytes": 0}
    starts = run.frame_start_s[2:n]
    assert (len(starts) - 1) / (starts[-1] - starts[0]) >= 290  # fast mode, simulated time


def test_this_projects_firmware_reads_nothing_right_on_the_official_wiring(harness):
    """Negative control: the wiring matters (firmware for kicad/pinmap.toml on the official board)."""
    fw = build_firmware(2_000_000)
    maps = np.random.default_rng(4).uniform(0, 1, (8, 16, 16))
    run = run_board(fw.elf, 0.05, maps, [(0.002, P.cmd_start())], harness=harness, wiring="3dvitac")
    got = decode_bytes(run.tx).batch
    assert got is None or not np.array_equal(got.samples[0], adc_code(maps[0]))


def test_official_format_board_in_the_twin_decodes_to_the_injected_maps(harness):
    elf = build_official_ascii()
    maps = inside_code_maps(np.random.default_rng(2), 8)
    # The stand-in samples right after each shift, as the official sketch does (no settling wait): with
    # the board's RC node (tau 0.8 us) its first line reads ~9 % low. This test is about the format, so
    # the node is made fast here; the settling itself is docs/board.md's and test_firmware_silicon's.
    run = run_board(elf, 0.12, maps, harness=harness, wiring="3dvitac", tau_ns=50)
    assert sniff_format(run.tx) == "3dvitac"
    dec = AsciiDecoder()
    frames = [f.samples for f in dec.feed(run.tx, final=True)]
    assert len(frames) >= 8 and dec.counters.malformed_lines == 0
    expect = adc_code(maps) >> 2
    for k, f in enumerate(frames):
        assert np.array_equal(f, expect[k % 8]), f"frame {k}"


@pytest.mark.parametrize("wiring", ["3dvitac"])
def test_firmware_sim_pty_serves_a_pressed_spot(harness, wiring):
    elf = build_official_ascii()
    proc = subprocess.Popen([sys.executable, "-m", "vitac_hw", "firmware", "sim", "--elf", str(elf), "--wiring",
                             wiring, "--pty", "--seconds", "120", "--spot", "11,3"], stdout=subprocess.PIPE, text=True)
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/")
        port = serial.Serial(path, 2_000_000, timeout=0.2)
        dec, frames = AsciiDecoder(synced=False), []
        deadline = time.monotonic() + 60  # bounds a hang only
        while len(frames) < 3 and time.monotonic() < deadline:
            frames += [f.samples for f in dec.feed(port.read(4096))]
        port.close()
        assert len(frames) >= 3
        peak = np.unravel_index(np.argmax(np.mean(frames, axis=0)), (16, 16))
        assert tuple(int(x) for x in peak) == (11, 3)
    finally:
        proc.terminate()  # the board would serve 120 s (a bound that a loaded machine cannot reach); it stops now
        proc.wait(timeout=60)


def test_board_pinmap_checks_the_official_wiring(tmp_path):
    r = subprocess.run([sys.executable, "-m", "vitac_hw", "board", "pinmap", "--wiring", "3dvitac", "--json"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and '"ok": true' in r.stdout
    bad = pins.WIRINGS["3dvitac"].read_text().replace('nano = "D2"', 'nano = "D9"')
    (tmp_path / "w.toml").write_text(bad)
    r = subprocess.run([sys.executable, "-m", "vitac_hw", "board", "pinmap", "--wiring", "3dvitac", "--pinmap",
                        str(tmp_path / "w.toml")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "D9 is PB1" in r.stderr + r.stdout


def test_arduino_ide_build_with_the_documented_define_scans_the_official_wiring(harness, tmp_path):
    """Uncomment VITAC_BOARD_3DVITAC in board.h (as docs/migration-3dvitac.md says), build the sketch
    folder the way the Arduino IDE does, and run it on the twin wired as the official board."""
    import shutil

    sketch = tmp_path / "vitac_hw"
    shutil.copytree(pins.HEADER.parent, sketch)
    board_h = sketch / "board.h"
    text = board_h.read_text()
    assert "/* #define VITAC_BOARD_3DVITAC */" in text
    board_h.write_text(text.replace("/* #define VITAC_BOARD_3DVITAC */", "#define VITAC_BOARD_3DVITAC"))
    flags = ["-mmcu=atmega328p", "-DF_CPU=16000000L", "-DARDUINO=10819", "-DARDUINO_AVR_NANO", "-Os", "-flto",
             "-ffunction-sections", "-fdata-sections", "-I", str(sketch)]
    objs = []
    for src in sorted(sketch.glob("*.c")) + sorted(sketch.glob("*.S")):
        obj = tmp_path / (src.name + ".o")
        lang = ["-x", "assembler-with-cpp"] if src.suffix == ".S" else ["-std=gnu11"]
        subprocess.run(["avr-gcc", *flags, *lang, "-c", str(src), "-o", str(obj)], check=True)
        objs.append(str(obj))
    elf = tmp_path / "sketch.elf"
    subprocess.run(["avr-gcc", *flags, "-Wl,--gc-sections", "-o", str(elf), *objs], check=True)
    maps = inside_code_maps(np.random.default_rng(8), 4)
    run = run_board(elf, 0.05, maps, [(0.002, P.cmd_start())], harness=harness, wiring="3dvitac")
    got = decode_bytes(run.tx).batch
    assert got is not None and len(got) >= 5
    assert np.array_equal(got.samples, adc_code(maps[np.arange(len(got)) % 4]))
