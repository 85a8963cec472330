"""The calibration report: the paper's characterization figures as PNGs, collected in one HTML page.

Figures: reading vs force per characterized unit (with the fitted curve, the linear band
and the saturation onset), the fit residuals, the block-sum heat map and box plot per load, a before/after
normalization comparison on the verification pass, and a summary table.
"""

from __future__ import annotations

import html
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from vitac_hw.calibration.analysis import Analysis  # noqa: E402

DPI = 110


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path.name


def plot_units(an: Analysis, path: Path) -> str:
    """Response vs force per unit: measured points, fitted curve, linear band and onset."""
    fits = an.calibration.unit_fits
    n = len(fits)
    ncol = min(5, n)
    nrow = int(np.ceil(n / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.1 * ncol, 2.7 * nrow), squeeze=False, sharex=True, sharey=True)
    for ax, u in zip(axes.flat, fits, strict=False):
        d = an.unit_data[(u.row, u.col)]
        ax.scatter(d["force"], np.exp(d["y"]), s=7, color="tab:blue", label="loading")
        if d["unload_force"].size:
            ax.scatter(d["unload_force"], np.exp(d["unload_y"]), s=9, marker="x", color="tab:orange",
                       label="unloading")
        f = np.geomspace(u.f_min, u.f_max, 200)
        ax.plot(f, np.exp(u.predict(f)), color="k", lw=1, label="fit")
        lo, hi = u.linear_band()
        ax.axvspan(lo, hi, color="tab:green", alpha=0.08, label="linear band")
        ax.axvline(u.onset_n, color="tab:red", lw=1, ls="--", label=f"onset {u.onset_n:.1f}±{u.onset_sigma_n:.1f} N")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(f"unit ({u.row}, {u.col})  R²={u.r2:.4f}", fontsize=9)
        ax.legend(fontsize=6, loc="upper left")
    for ax in axes.flat[n:]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("gauge force (N)")
    for ax in axes[:, 0]:
        ax.set_ylabel("conductance change (µS)")
    fig.suptitle("Unit response (cross-talk removed) vs force, log-log", fontsize=11)
    return _save(fig, path)


def plot_residuals(an: Analysis, path: Path) -> str:
    """Fit residuals of every loading point, per unit: what the segmented model leaves unexplained."""
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for u in an.calibration.unit_fits:
        d = an.unit_data[(u.row, u.col)]
        ok = np.isfinite(d["y"])
        ax.plot(d["force"][ok], 100 * np.expm1(d["y"][ok] - u.predict(d["force"][ok])), "o", ms=2.5,
                label=f"({u.row},{u.col})")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("gauge force (N)")
    ax.set_ylabel("residual (%)")
    ax.set_title("Fit residuals, loading branch (press-to-press scatter included)", fontsize=10)
    ax.legend(fontsize=6, ncol=2)
    return _save(fig, path)


def plot_units_counts(an: Analysis, path: Path) -> str:
    """The paper's view: raw reading (counts above baseline) vs log force, all units on one axis."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for u in an.calibration.unit_fits:
        d = an.unit_data[(u.row, u.col)]
        ax.plot(d["force"], d["counts"], "o", ms=2.5, label=f"({u.row},{u.col})")
    onset = an.calibration.saturation_n
    ax.axvline(onset, color="tab:red", ls="--", lw=1, label=f"pad onset {onset:.1f} N")
    ax.set_xscale("log")
    ax.set_xlabel("gauge force (N)")
    ax.set_ylabel("reading (counts above baseline)")
    ax.set_title("Reading vs force, characterized units")
    ax.legend(fontsize=6, ncol=2)
    return _save(fig, path)


def plot_heatmaps(an: Analysis, path: Path) -> str:
    """Block-sum heat map per load, raw counts (the paper's 8 x 8 consistency maps)."""
    loads = sorted(an.block_loads)
    fig, axes = plt.subplots(1, len(loads), figsize=(3.2 * len(loads), 3.0), squeeze=False)
    for ax, load in zip(axes[0], loads, strict=True):
        m = an.block_loads[load]["before"]
        im = ax.imshow(m, cmap="viridis")
        ax.set_title(f"{load:g} N  (CV {np.nanstd(m) / np.nanmean(m):.1%})", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        fig.colorbar(im, ax=ax, fraction=0.046, label="counts")
    fig.suptitle("Block sums (2x2 units) under the round tip, raw", fontsize=11)
    return _save(fig, path)


def plot_boxes(an: Analysis, path: Path) -> str:
    """Box plot of block sums per load, raw counts and calibrated newtons."""
    loads = sorted(an.block_loads)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(9, 3.4))
    raw = [an.block_loads[x]["before"][np.isfinite(an.block_loads[x]["before"])] for x in loads]
    cal = [an.block_loads[x]["after"][np.isfinite(an.block_loads[x]["after"])] for x in loads]
    labels = [f"{x:g} N" for x in loads]
    a1.boxplot(raw, tick_labels=labels)
    a1.set_ylabel("block sum (counts)")
    a1.set_title("raw readings")
    a2.boxplot(cal, tick_labels=labels)
    a2.set_ylabel("block sum (N)")
    a2.set_title("calibrated")
    return _save(fig, path)


def plot_before_after(an: Analysis, path: Path) -> str:
    """Verification pass (presses not used for the gains): block sums before and after normalization."""
    before, after = an.verify["before"], an.verify["after"]
    fig, axes = plt.subplots(1, 3, figsize=(10.5, 3.2))
    for ax, m, title, unit in ((axes[0], before / np.nanmean(before), "raw", "counts"),
                               (axes[1], after / np.nanmean(after), "normalized", "N")):
        im = ax.imshow(m, cmap="coolwarm", vmin=0.7, vmax=1.3)
        ax.set_title(f"{title}: CV {np.nanstd(m) / np.nanmean(m):.1%}", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        fig.colorbar(im, ax=ax, fraction=0.046, label=f"block sum / mean ({unit})")
    axes[2].hist(before[np.isfinite(before)] / np.nanmean(before), bins=15, alpha=0.6, label="raw")
    axes[2].hist(after[np.isfinite(after)] / np.nanmean(after), bins=15, alpha=0.6, label="normalized")
    axes[2].set_xlabel("block sum / mean")
    axes[2].legend(fontsize=8)
    fig.suptitle("Verification pass: equilibration", fontsize=11)
    return _save(fig, path)


def plot_check(an: Analysis, path: Path) -> str:
    """Held-out presses: estimated force against the gauge."""
    c = an.check
    fig, ax = plt.subplots(figsize=(4.4, 4.0))
    ax.scatter(c["gauge"], c["estimate"], s=10)
    top = max(float(np.max(c["gauge"])), 1.0) * 1.1
    ax.plot([0, top], [0, top], "k", lw=0.8)
    ax.set_xlabel("gauge force (N)")
    ax.set_ylabel("calibrated force (N)")
    ax.set_title(f"held-out presses: rel. RMSE {an.metrics.get('force_rel_rmse', float('nan')):.1%}", fontsize=9)
    return _save(fig, path)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k}: {_fmt(x)}" for k, x in v.items())
    if isinstance(v, list):
        return ", ".join(map(str, v)) or "none"
    return str(v)


def write_report(an: Analysis, directory: Path) -> Path:
    """Write every figure and ``index.html`` into ``directory``; returns the HTML path."""
    directory.mkdir(parents=True, exist_ok=True)
    figures = [("Unit response and fits", plot_units(an, directory / "units.png")),
               ("Fit residuals", plot_residuals(an, directory / "residuals.png")),
               ("Reading vs force", plot_units_counts(an, directory / "units_counts.png"))]
    if an.block_loads:
        figures += [("Block heat maps per load", plot_heatmaps(an, directory / "blocks_heatmap.png")),
                    ("Block sums per load", plot_boxes(an, directory / "blocks_box.png"))]
    if an.verify:
        figures.append(("Before / after normalization", plot_before_after(an, directory / "before_after.png")))
    if an.check.get("gauge") is not None and an.check["gauge"].size:
        figures.append(("Held-out presses", plot_check(an, directory / "check.png")))
    cal = an.calibration
    rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(_fmt(v))}</td></tr>" for k, v in an.metrics.items())
    unit_rows = "".join(
        f"<tr><td>({u.row}, {u.col})</td><td>{u.b1:.3f}</td><td>{u.onset_n:.2f} ± {u.onset_sigma_n:.2f}</td>"
        f"<td>{u.linear_band()[0]:.2f}–{u.linear_band()[1]:.2f}</td><td>{u.r2:.5f}</td><td>{u.rmse:.4f}</td>"
        f"<td>{'' if u.hysteresis is None else f'{u.hysteresis:.1%}'}</td></tr>" for u in cal.unit_fits)
    meta = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(_fmt(v))}</td></tr>" for k, v in cal.meta.items()
                   if k != "session")
    figs = "".join(f"<h2>{html.escape(t)}</h2><img src='{f}' alt='{html.escape(t)}'>" for t, f in figures)
    page = f"""<!doctype html><html><head><meta charset="utf-8"><title>Calibration of {html.escape(cal.pad)}</title>
<style>body{{font-family:sans-serif;max-width:1200px;margin:auto}}img{{max-width:100%}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:2px 8px;text-align:left}}</style></head><body>
<h1>Calibration of pad {html.escape(cal.pad)}</h1>
<table>{meta}</table>
<h2>Summary</h2><table>{rows}</table>
<h2>Characterized units</h2>
<table><tr><th>unit</th><th>power-law slope</th><th>saturation onset (N)</th><th>linear band (N)</th><th>R²</th>
<th>residual RMS (log)</th><th>hysteresis</th></tr>{unit_rows}</table>
{figs}
</body></html>
"""
    path = directory / "index.html"
    path.write_text(page, encoding="utf-8")
    return path
