"""Design files: bad ones get a one-line error naming the field; split pads build per-board sections."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from vitac_hw.cli.app import app
from vitac_hw.pad.design import DESIGN_DIR, DesignError, PadDesign, design_from_dict, load_design
from vitac_hw.pad.geometry import pad_geometry

BAD = {
    "negative pitch": ("rows = 16\ncols = 16\npitch_mm = -1.75\n", "pitch_mm"),
    "more threads than pins": ("rows = 16\ncols = 16\n[connector]\npins = 12\n", "connector.pins"),
    "unknown top key": ("rows = 16\ncols = 16\ncolour = 'red'\n", "colour"),
    "unknown section key": ("rows = 16\n[thread]\ngauge = 3\n", "gauge"),
    "too many lines for one board": ("rows = 12\ncols = 32\n", "readout"),
    "three boards": ("rows = 12\ncols = 32\n[readout]\nboards = 3\n", "readout.boards"),
    "bad split axis": ("[readout]\nsplit = 'diagonal'\n", "readout.split"),
    "velostat beyond film": ("[templates]\nvelostat_overlap_mm = 5\n", "templates.velostat_overlap_mm"),
    "unknown finger": ("[mounting]\nfinger = 'claw'\n", "mounting.finger"),
    "not toml": ("rows = = 3\n", "not valid TOML"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_design_file_gets_one_line_error_naming_the_field(tmp_path, case):
    text, field = BAD[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    res = CliRunner().invoke(app, ["fab", "guide", "--design", str(path), "--out", str(tmp_path / "out")])
    assert res.exit_code != 0
    err = res.stderr.strip()
    assert "Traceback" not in res.output + err
    assert len(err.splitlines()) == 1 and err.startswith("error:") and field in err


def test_split_design_covers_every_unit_once_within_board_limits():
    d = load_design(DESIGN_DIR / "vitac-12x32.toml")
    seen = set()
    for rows, cols in d.sections():
        assert len(rows) <= 16 and len(cols) <= 16
        seen |= {(r, c) for r in rows for c in cols}
    assert seen == {(r, c) for r in range(12) for c in range(32)}
    assert pad_geometry(d).positions.shape == (384, 3)


def test_default_design_file_is_the_paper_pad_on_one_board():
    d = load_design()
    assert (d.rows, d.cols, d.pitch_mm, d.readout.boards) == (16, 16, 1.75, 1)
    assert d == PadDesign()  # the file spells out the defaults, so code that builds PadDesign() agrees
    with pytest.raises(DesignError, match="thread.ohm_per_m"):
        design_from_dict({"thread": {"ohm_per_m": 0}})
