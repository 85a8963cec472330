"""Generate ``firmware/vitac_hw/pins.h`` from ``kicad/pinmap.toml``, the one pin map.

The header is committed so the firmware builds without Python (Arduino IDE), and a test
checks that the committed copy equals what this module generates, so editing only one
side fails CI. Run ``python -m vitac_hw.firmware.pins`` to rewrite it, ``--check`` to compare.
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from pathlib import Path

from vitac_hw.errors import UserError

REPO = Path(__file__).resolve().parents[2]
PINMAP = REPO / "kicad" / "pinmap.toml"
HEADER = REPO / "firmware" / "vitac_hw" / "pins.h"
DIGITAL = ("SR_DATA", "SR_CLOCK", "SR_LATCH", "MUX_S0", "MUX_S1", "MUX_S2", "MUX_S3", "MUX_EN")


def load_signals(path: Path = PINMAP) -> dict[str, dict]:
    """The ``[signals.*]`` tables of the pin map, checked for the fields the firmware needs."""
    try:
        signals = tomllib.loads(path.read_text())["signals"]
    except (OSError, tomllib.TOMLDecodeError, KeyError) as exc:
        raise UserError(f"cannot read pin map {path}: {exc}") from exc
    for name in (*DIGITAL, "ADC_SENSE"):
        sig = signals.get(name)
        if sig is None:
            raise UserError(f"pin map {path} lacks signal {name}")
        if sig.get("port") not in ("B", "C", "D") or not 0 <= int(sig.get("bit", -1)) <= 7:
            raise UserError(f"pin map {path}: {name} needs port B/C/D and bit 0..7")
    mux = [signals[f"MUX_S{i}"] for i in range(4)]
    if len({s["port"] for s in mux}) != 1 or [s["bit"] for s in mux] != list(range(mux[0]["bit"], mux[0]["bit"] + 4)):
        raise UserError("MUX_S0..S3 must be four consecutive bits of one port (the firmware writes them at once)")
    if "adc_channel" not in signals["ADC_SENSE"]:
        raise UserError("ADC_SENSE needs adc_channel")
    return signals


def render_header(signals: dict[str, dict]) -> str:
    """C header text: PORT/DDR/PIN register names and bit numbers for every signal."""
    lines = [
        "/* Generated from kicad/pinmap.toml by `python -m vitac_hw.firmware.pins`. Do not edit. */",
        "#ifndef VITAC_PINS_H",
        "#define VITAC_PINS_H",
        "",
    ]
    for name in DIGITAL:
        sig = signals[name]
        port, bit = sig["port"], int(sig["bit"])
        lines += [
            f"/* {name}: Nano {sig.get('nano', '?')}, net {sig.get('net', name)} */",
            f"#define {name}_PORT PORT{port}",
            f"#define {name}_DDR DDR{port}",
            f"#define {name}_PIN PIN{port}",
            f"#define {name}_BIT {bit}",
            f"#define {name}_PORT_CHAR '{port}'",
        ]
    s0 = signals["MUX_S0"]
    adc = signals["ADC_SENSE"]
    lines += [
        "/* MUX_S0..S3 are consecutive bits of one port: channel c is written as c << MUX_SHIFT. */",
        f"#define MUX_SEL_PORT PORT{s0['port']}",
        f"#define MUX_SEL_DDR DDR{s0['port']}",
        f"#define MUX_SHIFT {int(s0['bit'])}",
        "#define MUX_MASK (0x0F << MUX_SHIFT)",
        f"/* ADC_SENSE: Nano {adc.get('nano', '?')}, net {adc.get('net', 'SENSE')} */",
        f"#define ADC_SENSE_CHANNEL {int(adc['adc_channel'])}",
        "",
        "#endif",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="fail if the committed header is stale")
    parser.add_argument("--pinmap", type=Path, default=PINMAP)
    parser.add_argument("--out", type=Path, default=HEADER)
    args = parser.parse_args(argv)
    try:
        text = render_header(load_signals(args.pinmap))
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.check:
        current = args.out.read_text() if args.out.exists() else ""
        if current != text:
            print(f"error: {args.out} is stale; run python -m vitac_hw.firmware.pins", file=sys.stderr)
            return 1
        return 0
    args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
