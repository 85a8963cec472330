"""Shared test helpers.

``require_tool`` is how a test asks for a system tool (kicad-cli, avr-gcc, simavr...):
on a developer machine without it the test skips, but with CI=true a missing tool is a
failure, because CI installs every tool the suite needs.
"""

from __future__ import annotations

import os
import shutil

import pytest


def require_tool(*names: str) -> None:
    missing = [n for n in names if shutil.which(n) is None]
    if not missing:
        return
    msg = f"missing system tool(s): {', '.join(missing)}; run scripts/setup.sh"
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(msg)
    pytest.skip(msg)


@pytest.fixture
def tool():
    """Fixture form: ``tool("kicad-cli")`` inside a test."""
    return require_tool
