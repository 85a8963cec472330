"""`vitac-hw calibrate PAD`: the guided, resumable force calibration of one pad."""

from __future__ import annotations

import os
import time
from pathlib import Path

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from vitac_hw.cli.bench import bench_app
from vitac_hw.cli.common import console, fail, print_json
from vitac_hw.cli.root import app
from vitac_hw.errors import UserError


def _floats(text: str, what: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        fail(f"{what} must be comma-separated numbers, got {text!r}")
    if not values or any(v <= 0 for v in values):
        fail(f"{what} must be positive numbers, got {text!r}")
    return values


@app.command("calibrate")
def calibrate(
    pad: str = typer.Argument(..., help="Pad name (matched against the board's pad id); names the record folder."),
    port: str = typer.Option(None, "--port", "-p", help="Board port: /dev/ttyUSB0, COM3, or sim://PAD?seed=N."),
    gauge: str = typer.Option(None, "--gauge", "-g", help="Force gauge: mark10:PORT, imada:PORT, a bare port "
                              "(Mark-10), or sim://gauge."),
    out: Path = typer.Option(None, "--out", help="Record folder (default: calibration/pads/PAD)."),
    workdir: Path = typer.Option(None, "--workdir", help="Session journal folder (default: OUT/session)."),
    fresh: bool = typer.Option(False, "--fresh", help="Discard the journal and start over."),
    units: int = typer.Option(10, "--units", min=1, max=64, help="Units to characterize, spread over the pad."),
    presses: int = typer.Option(6, "--presses", min=1, max=12, help="Loading presses per characterized unit."),
    levels: int = typer.Option(14, "--points", min=8, max=64, help="Force levels per unit press, 0.1-12 N."),
    check_presses: int = typer.Option(4, "--check-presses", min=1, max=5,
                                      help="Held-out presses per unit (they measure the force error)."),
    loads: str = typer.Option("1,3,5,11", "--loads", help="Block-consistency loads (N), comma-separated."),
    check_load: float = typer.Option(None, "--check-load", help="Verification-pass load (default: heaviest)."),
    crosstalk: bool = typer.Option(None, "--crosstalk/--no-crosstalk", help="Multi-contact cross-talk check (needs a "
                                   "multi-pin fixture on real hardware) (default: on for sim://)."),
    report: bool = typer.Option(True, "--report/--no-report", help="Write the HTML/PNG report."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """Characterize a pad with a force gauge and write its calibration record.

    Steps: no-load baseline; 8x8 block consistency at --loads with a 176.7 mm^2 round tip;
    dead-unit and dead-line detection; unit characterization (0.1-12 N staircases, the last
    with an unloading branch); held-out check presses; a verification pass over the blocks; the
    cross-talk check; fit; record; report. Every captured point is journaled, so rerunning
    the same command after a crash, an unplugged gauge or Ctrl-C resumes.
    On sim:// it runs unattended and adds the errors against the simulated pad's truth.
    """
    from vitac_hw.calibration.analysis import analyze
    from vitac_hw.calibration.plan import SessionConfig, staircase
    from vitac_hw.calibration.record import PADS_DIR, validate_pad_name
    from vitac_hw.calibration.session import Session, is_sim

    try:
        validate_pad_name(pad)
    except UserError as exc:
        fail(str(exc))
    if not port:
        fail("give --port: the board's serial port, or sim://PAD for the simulated rig")
    if not gauge:
        fail("give --gauge: mark10:PORT, imada:PORT, or sim://gauge with a sim:// port")
    block_loads = _floats(loads, "--loads")
    sim = is_sim(port)
    config = SessionConfig(pad=pad, port=port, gauge=gauge, units=units, presses=presses,
                           unit_forces=staircase(levels), check_presses=check_presses, loads=block_loads,
                           check_load=check_load or max(block_loads), crosstalk=sim if crosstalk is None else crosstalk)
    out = out or PADS_DIR / pad
    workdir = workdir or out / "session"
    t0 = time.monotonic()
    with Progress(TextColumn("{task.description:<44}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=console, transient=True, disable=not sim) as progress:
        task = progress.add_task("connecting", total=None)

        def show(text: str, done: int, total: int) -> None:
            progress.update(task, description=text[:44], completed=done, total=total)

        session = Session(config, workdir, fresh=fresh, console=console, progress=show)
        try:
            points, ctx = session.run()
        except KeyboardInterrupt:
            fail("interrupted: everything captured so far is journaled; rerun the same command to resume", 130)
        progress.update(task, description="fitting")
        info = ctx["info"]
        meta = {"date": time.strftime("%Y-%m-%d"), "firmware": ".".join(map(str, info.firmware)),
                "rig": {"port": ctx["port"], "board_serial": info.serial, "board_pad_id": info.pad_id,
                        "simulated": sim},
                "gauge": {"url": ctx["gauge"], "model": ctx["gauge_model"]},
                "session": {"journal": os.path.relpath(workdir / "journal.jsonl", out), "started": ctx["started"],
                            "config_digest": config.digest()}}
        rig = ctx["rig"]
        an = analyze(points, config, meta, rig.params if rig is not None else None)
        record = an.calibration.save(out)
        report_path = None
        if report:
            from vitac_hw.calibration.report import write_report

            progress.update(task, description="report")
            report_path = write_report(an, out / "report")
    result = {**an.metrics, "record": str(record), "report": str(report_path) if report_path else None,
              "elapsed_s": round(time.monotonic() - t0, 1)}
    if as_json:
        print_json(result)
        return
    m = an.metrics
    nan = float("nan")
    dead = ", ".join(m["dead_lines_found"]) or "none"
    console.print(f"[bold]{pad}[/bold]: record {record}" + (f", report {report_path}" if report_path else ""))
    console.print(f"  saturation onset {m['saturation_onset_n']:.2f} N, held-out force error "
                  f"{m.get('force_rel_rmse', nan):.1%} RMS, block CV {m.get('cv_before', nan):.1%}"
                  f" -> {m.get('cv_after', nan):.1%}, dead lines: {dead}")


@bench_app.command("calibration")
def bench_calibration(
    frames: int = typer.Option(2000, min=1, help="Frames per batch to calibrate."),
    repeats: int = typer.Option(3, min=1, help="Best of this many runs."),
) -> None:
    """Calibrated frames per second (`Calibration.apply` on a batch) and the joint fit time, as JSON."""
    import numpy as np

    from vitac_hw.calibration.fit import Press, fit_units
    from vitac_hw.calibration.record import Calibration
    from vitac_hw.pad.physics import ADC_LEVELS, G_AT_1N, KNEE_SHARPNESS, PadParams

    params = PadParams.from_seed(0)
    shape = (params.rows, params.cols)
    cal = Calibration(pad="bench", meta={}, baseline_counts=params.true_voltage(np.zeros(shape)) * ADC_LEVELS,
                      noise_lsb=np.ones(shape), drift_lsb_per_min=np.zeros(shape), adc_shift_lsb=0.0,
                      a=np.log(params.gain * G_AT_1N * 1e6), b1=params.alpha, psi=np.log(params.f_sat), b2=0.0,
                      k=KNEE_SHARPNESS, f_min=np.full(shape, 0.1), f_max=np.full(shape, 12.0),
                      log_gain=np.zeros(shape), dead=~params.alive_mask())
    rng = np.random.default_rng(0)
    batch = np.stack([params.true_voltage(rng.uniform(0, 6, shape) * (rng.random(shape) < 0.2)) * ADC_LEVELS
                      for _ in range(min(frames, 64))])
    batch = np.resize(batch, (frames, *shape))
    best = min(_timed(lambda: cal.apply(batch)) for _ in range(repeats))
    forces = np.geomspace(0.1, 12, 28)
    presses = [Press(r, c, forces, np.log(params.gain[r, c] * G_AT_1N * 1e6) + params.alpha[r, c] * np.log(forces)
                     - params.alpha[r, c] * np.log1p((forces / params.f_sat[r, c]) ** KNEE_SHARPNESS) / KNEE_SHARPNESS)
               for r, c in [(1, 2), (4, 9), (7, 5), (10, 12), (13, 3)] * 3]
    fit_s = min(_timed(lambda: fit_units(presses)) for _ in range(repeats))
    print_json({"apply_frames_per_s": frames / best, "frames": frames, "fit_s_5_units_x_3_presses": fit_s})


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0
