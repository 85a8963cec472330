"""`python -m vitac_hw` runs the CLI, the same as the `vitac-hw` command."""

from vitac_hw.cli.app import main

main()
