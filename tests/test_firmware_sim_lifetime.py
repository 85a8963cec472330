"""The simavr board never outlives what started it: `vitac-hw firmware sim --pty` stops its harness
when it is terminated, interrupted or killed, and the harness ends at its --ms budget even where
SIGINT is ignored (a background job of a non-interactive shell).

Processes are followed by pid (the harness is found as the command's own child), never by name,
so boards that other tests run at the same time are left alone."""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vitac_hw.firmware.simboard import pressed_spot_maps

HANG_S = 120  # deadlines only bound a hang on a loaded machine


def _with_sigint(disposition: signal.Handlers, argv: list[str]) -> list[str]:
    """argv run with SIGINT set to ``disposition`` first (exec keeps the pid), whatever this test inherited."""
    setup = f"import os, signal, sys; signal.signal(signal.SIGINT, signal.{disposition.name}); " \
            "os.execv(sys.argv[1], sys.argv[1:])"
    return [sys.executable, "-c", setup, *argv]


def _children(pid: int) -> list[int]:
    """Pids whose parent is ``pid`` (from /proc: no name patterns)."""
    kids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            kids.append(int(entry.name))
    return kids


def _running(pid: int) -> bool:
    """Alive and not a zombie (a zombie holds no pty and burns no CPU; reaping it is its new parent's job)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _readline(proc: subprocess.Popen, timeout: float) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    return proc.stdout.readline() if ready else ""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGKILL], ids=lambda s: s.name)
def test_firmware_sim_pty_leaves_no_harness_behind(fw, sig):
    cli = [sys.executable, "-m", "vitac_hw", "firmware", "sim", "--elf", str(fw.elf), "--pty", "--seconds", "600"]
    proc = subprocess.Popen(_with_sigint(signal.SIG_DFL, cli), stdout=subprocess.PIPE, text=True)
    board = None
    try:
        path = _readline(proc, HANG_S).strip()
        assert path.startswith("/dev/"), f"no pty path on stdout (got {path!r})"
        boards = [k for k in _children(proc.pid) if Path(f"/proc/{k}/exe").resolve().name == "vitac_board"]
        assert len(boards) == 1, f"expected the command's one harness child, found {boards}"
        board = boards[0]
        os.kill(proc.pid, sig)
        proc.wait(HANG_S)
        if sig != signal.SIGKILL:
            assert proc.returncode == 0, f"exit code {proc.returncode} after {sig.name}"
        deadline = time.monotonic() + HANG_S
        while _running(board) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _running(board), f"harness {board} outlived `firmware sim --pty` after {sig.name}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if board is not None and _running(board):
            os.kill(board, signal.SIGKILL)


def test_pty_harness_ends_at_its_budget_with_sigint_ignored(fw, harness, tmp_path):
    """simavr's uart_pty_stop() ends its thread with SIGINT, which hung the harness forever when SIGINT
    was ignored. Now it exits 0 after --ms simulated ms and writes its summary (cycles past the budget)."""
    maps = tmp_path / "maps.f64"
    pressed_spot_maps(5, 9).astype("<f8").tofile(maps)
    summary = tmp_path / "summary.json"
    budget_ms = 300.0
    args = [str(harness), "--elf", str(fw.elf), "--ms", str(budget_ms), "--maps", str(maps), "--pty", "1",
            "--summary", str(summary)]
    proc = subprocess.Popen(_with_sigint(signal.SIG_IGN, args), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    try:
        _, err = proc.communicate(timeout=HANG_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"the harness did not end within {HANG_S} s of its {budget_ms:.0f} ms budget")
    assert proc.returncode == 0, err
    cycles = json.loads(summary.read_text())["cycles"]
    assert budget_ms * 16e3 <= cycles < budget_ms * 16e3 + 16e3  # 16 MHz: ended within 1 ms past the budget
