"""Flash the firmware HEX through the Arduino Nano's serial bootloader with avrdude.

Nanos ship with two bootloaders: optiboot at 115200 baud and the old ATmegaBOOT at 57600,
so a failed attempt at 115200 is retried at 57600 before giving up.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from vitac_hw.errors import UserError

BOOTLOADER_BAUDS = (115200, 57600)


def avrdude_command(avrdude: str, port: str, hex_path: Path, baud: int) -> list[str]:
    return [avrdude, "-c", "arduino", "-p", "m328p", "-P", port, "-b", str(baud), "-D",
            "-U", f"flash:w:{hex_path}:i"]


def flash(port: str, hex_path: Path, bauds: tuple[int, ...] = BOOTLOADER_BAUDS) -> int:
    """Write ``hex_path`` to the board on ``port``; returns the bootloader baud that worked."""
    avrdude = shutil.which("avrdude")
    if avrdude is None:
        raise UserError("avrdude not found on PATH; install it (apt-get install avrdude) or flash from the Arduino IDE")
    if not Path(port).exists():
        raise UserError(f"serial port {port} does not exist; plug the Nano in and pick it from `vitac-hw ports`")
    if not Path(hex_path).exists():
        raise UserError(f"firmware {hex_path} not found; run `vitac-hw firmware build` first")
    errors = []
    for baud in bauds:
        proc = subprocess.run(avrdude_command(avrdude, port, hex_path, baud), capture_output=True, text=True)
        if proc.returncode == 0:
            return baud
        last = (proc.stderr or proc.stdout).strip().splitlines()
        errors.append(f"{baud}: {last[-1] if last else 'failed'}")
    raise UserError(f"avrdude could not program {port} ({'; '.join(errors)}); check the port and press reset")
