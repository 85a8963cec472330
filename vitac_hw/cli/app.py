"""Entry point of the `vitac-hw` command: assembles the command groups.

Every command module registers itself on ``app`` (or on ``bench_app``) when imported;
add a module here to make its commands appear.
"""

from __future__ import annotations

import sys

import typer

from vitac_hw import __version__
from vitac_hw.cli.bench import bench_app
from vitac_hw.errors import UserError

app = typer.Typer(
    help="vitac-hw: build, read, calibrate and use 3D-ViTac-style piezoresistive tactile pads.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
app.add_typer(bench_app, name="bench")


def _version(value: bool) -> None:
    if value:
        print(f"vitac-hw {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
) -> None:
    """vitac-hw: build, read, calibrate and use 3D-ViTac-style piezoresistive tactile pads."""


# Command modules (each registers its commands on import). One line per module, keep sorted.
# Each line looks like: from vitac_hw.cli import stream_cmds  # noqa: E402,F401
from vitac_hw.cli import board_cmds  # noqa: E402,F401,I001
from vitac_hw.cli import calibrate_cmds  # noqa: E402,F401,I001
from vitac_hw.cli import fab_cmds  # noqa: E402,F401,I001
from vitac_hw.cli import firmware_cmds  # noqa: E402,F401,I001
from vitac_hw.cli import policy_cmds  # noqa: E402,F401,I001
from vitac_hw.cli import pose_cmds  # noqa: E402,F401
from vitac_hw.cli import stream_cmds  # noqa: E402,F401


def main() -> None:
    """Console-script entry: any UserError becomes a one-line message and exit code 2."""
    try:
        app()
    except UserError as exc:
        print("error: " + " ".join(str(exc).split()), file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        sys.exit(130)
