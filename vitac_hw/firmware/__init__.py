"""Reading-board firmware: pin header generation, build, flash, and the simavr board runner."""
