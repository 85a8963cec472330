"""`--json` output is strict JSON: a value that is not a finite number is null, never NaN or Infinity."""

from __future__ import annotations

import json

import numpy as np
import pytest

from vitac_hw.cli.common import print_json


def _refuse(name: str):
    raise ValueError(f"not JSON: {name}")


def test_non_finite_numbers_are_null_in_every_container(capsys):
    print_json({"nan": float("nan"), "list": [1.5, float("inf")], "array": np.array([np.nan, 2.0]),
                "scalar": np.float64("-inf"), "nested": {"t": (3, np.float32("nan"))}, "ok": np.int64(4)})
    out = capsys.readouterr().out
    doc = json.loads(out, parse_constant=_refuse)      # what jq or JavaScript would accept
    assert doc == {"nan": None, "list": [1.5, None], "array": [None, 2.0], "scalar": None,
                   "nested": {"t": [3, None]}, "ok": 4}


def test_a_value_json_cannot_hold_still_fails_loudly():
    with pytest.raises(TypeError, match="not JSON serializable"):
        print_json({"x": object()})
