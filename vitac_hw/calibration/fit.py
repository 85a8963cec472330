"""Per-unit force response without assuming its family: monotone smoothing splines in log-log.

Why this model: a piezoresistive film's conductance is roughly a power law in force (a
straight line in log-log) whose slope falls as force rises and drops at saturation, but
the shape of that fall differs from film to film (a sharp knee, a gentle one, a curve that
bends all along). A parametric knee fits only the family it was written for. So each unit
is fitted with a cubic B-spline in ``x = ln F``, constrained to be non-decreasing
(non-negative coefficient increments), with

- one intercept per press, because a film does not repeat exactly press to press;
- a smoothness penalty on the slope changes between knots;
- a pull of every unit's shape towards a shared pad shape, which decides the curve where a
  unit has few points and gives way where it has many.

It is one bounded linear least-squares problem (``scipy.optimize.lsq_linear``), made robust
to bumped points by a few Huber reweightings.

The saturation onset is read off the fitted curve, not off a parameter: it is the lowest
force above the band's reference where the log-log slope falls below ``ONSET_SLOPE_FRACTION``
of the slope over ``ONSET_REF_N`` (``onset_from_curve``). The simulated pad's truth is
measured by the same function on its noise-free curve.

The paper's own characterization, reading (counts above baseline) = a + b ln F over the
linear band, is ``log_fit``: the report shows it beside this conductance model, which is the
one used for the inverse map.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.interpolate import BSpline
from scipy.optimize import lsq_linear

ONSET_SLOPE_FRACTION = 0.5     # saturation onset: the log-log slope has fallen to half ...
ONSET_REF_N = (1.0, 4.0)       # ... of its mean (chord) slope over this band
LOG_BAND_N = (1.0, 9.0)        # the paper's linear band for reading = a + b ln F
LOG_FIT_TOL = 0.05             # readings leave the log line at saturation by more than 5 % of the line
CURVE_X = np.linspace(np.log(0.02), np.log(20.0), 161)   # the stored curve grid, ln N
INTERIOR_KNOTS = 9             # spline knots inside the data range (placed at quantiles of the data)
# Penalties, each as "a change this large costs as much as one point 1 % off the curve":
SMOOTH = 0.03
SHARE = 0.1                    # a unit's increment differing from the pad's shared one
POINT_COST = 0.01
HUBER = 2.5                    # residuals beyond this many robust sigmas are down-weighted
OUTLIER_SIGMAS = 5.0
OUTLIER_FLOOR = 0.03           # a point counts as an outlier beyond max(5 sigma, 3 %)
MIN_POINTS = 8


class FitError(ValueError):
    """Not enough usable points to fit a unit."""


def onset_from_curve(x: np.ndarray, y: np.ndarray, ref_n: tuple[float, float] = ONSET_REF_N,
                     fraction: float = ONSET_SLOPE_FRACTION) -> float:
    """Saturation onset (N) of a curve y(ln F): the lowest force above ``ref_n[1]`` where the
    log-log slope falls below ``fraction`` of the chord slope over ``ref_n``. NaN if it never does
    within the curve's range."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    lo, hi = np.log(ref_n[0]), np.log(ref_n[1])
    ref = (np.interp(hi, x, y) - np.interp(lo, x, y)) / (hi - lo)
    slope = np.gradient(y, x)
    above = (x > hi) & (slope < fraction * ref)
    if ref <= 0 or not above.any():
        return float("nan")
    i = int(np.argmax(above))
    if i == 0:
        return float(np.exp(x[0]))
    s0, s1 = slope[i - 1] - fraction * ref, slope[i] - fraction * ref
    t = s0 / (s0 - s1) if s0 != s1 else 1.0
    return float(np.exp(x[i - 1] + t * (x[i] - x[i - 1])))


@dataclass
class LogFit:
    """The paper's characterization: reading = a + b ln F over ``band_n``, and where readings leave it."""

    a: float
    b: float
    r2: float
    band_n: list[float]
    saturation_n: float

    def to_dict(self) -> dict:
        return asdict(self)


def log_fit(force_n: np.ndarray, reading: np.ndarray, band_n: tuple[float, float] = LOG_BAND_N,
            tol: float = LOG_FIT_TOL) -> LogFit:
    """Least-squares reading = a + b ln F inside the band; saturation where the mean reading at a
    force level falls below the line by more than ``tol`` of the line (interpolated in ln F)."""
    f, r = np.asarray(force_n, float), np.asarray(reading, float)
    ok = np.isfinite(f) & np.isfinite(r) & (f > 0)
    f, r = f[ok], r[ok]
    band = (f >= band_n[0] * 0.98) & (f <= band_n[1] * 1.02)
    if band.sum() < 3:
        return LogFit(float("nan"), float("nan"), float("nan"), list(band_n), float("nan"))
    b, a = np.polyfit(np.log(f[band]), r[band], 1)
    resid = r[band] - (a + b * np.log(f[band]))
    ss_tot = float(np.sum((r[band] - r[band].mean()) ** 2)) or 1.0
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot
    levels = np.unique(np.round(f, 1))
    means = np.array([r[np.abs(np.round(f, 1) - lv) < 1e-9].mean() for lv in levels])
    line = a + b * np.log(levels)
    gap = (line - means) / np.maximum(np.abs(line), 1e-9)
    start = np.sqrt(band_n[0] * band_n[1])
    sat = float("nan")
    for i in range(1, len(levels)):
        if levels[i] > start and gap[i] > tol:
            g0, g1 = gap[i - 1], gap[i]
            t = (tol - g0) / (g1 - g0) if g1 != g0 and g0 < tol else 0.0
            sat = float(np.exp(np.log(levels[i - 1]) + t * (np.log(levels[i]) - np.log(levels[i - 1]))))
            break
    return LogFit(float(a), float(b), float(r2), [float(band_n[0]), float(band_n[1])], sat)


def curve_force(y: np.ndarray, curve_x: np.ndarray, curve_y: np.ndarray) -> np.ndarray:
    """Force (N) where a monotone curve (rows of ``curve_y`` on ``curve_x``) reaches ``y``.

    ``curve_y`` is (..., M) broadcasting against ``y``; below the curve the lowest segment is
    extrapolated (a power law), above it the force is the top of the grid; -inf gives 0 N.
    """
    y = np.asarray(y, float)
    cy = np.broadcast_to(curve_y, (*np.broadcast_shapes(y.shape, curve_y.shape[:-1]), curve_y.shape[-1]))
    cy = np.maximum.accumulate(cy + np.arange(cy.shape[-1]) * 1e-9, axis=-1)
    yy = np.broadcast_to(y, cy.shape[:-1])
    idx = np.clip(np.sum(cy < yy[..., None], axis=-1), 1, cy.shape[-1] - 1)
    y0 = np.take_along_axis(cy, (idx - 1)[..., None], -1)[..., 0]
    y1 = np.take_along_axis(cy, idx[..., None], -1)[..., 0]
    x0, x1 = curve_x[idx - 1], curve_x[idx]
    x = x0 + (yy - y0) * (x1 - x0) / np.maximum(y1 - y0, 1e-12)
    x = np.minimum(x, curve_x[-1])
    return np.where(np.isfinite(yy), np.exp(x), 0.0)


@dataclass
class UnitFit:
    """Fitted response of one unit (or the pad-wide shape when ``row == col == -1``).

    ``curve_y`` is ln(dG/uS) on ``CURVE_X``: the spline inside the fitted range, a power law
    continuing its lowest slope below it, flat above it (saturated).
    """

    row: int
    col: int
    curve_y: list[float]
    onset_n: float          # saturation onset by ``onset_from_curve`` (NaN: not reached in range)
    onset_sigma_n: float
    f_min: float            # fitted force range (N): the inverse is valid inside it
    f_max: float
    r2: float               # against the unit's mean curve: press-to-press scatter included
    rmse: float             # residual RMS in log response (~ relative error), scatter included
    rmse_within: float      # the same with each press's own intercept: what the curve shape leaves
    n_points: int
    n_presses: int
    n_outliers: int
    hysteresis: float | None = None   # mean relative excess of the unloading branch, if measured
    log_fit: dict | None = None       # the paper's reading = a + b ln F (LogFit.to_dict)
    press_scatter: float = float("nan")   # press-to-press scatter of the level (ln, 1 sigma): the spread of
    #                                       the fitted press intercepts, what no single press can average out
    level_shift: float = 0.0    # ln shift of the curve by the equilibration presses (levels.py)
    level_presses: int = 0      # the block presses that shift rests on

    @property
    def curve(self) -> np.ndarray:
        return np.asarray(self.curve_y, float)

    def predict(self, force_n: np.ndarray) -> np.ndarray:
        """log response at the given forces."""
        return np.interp(np.log(np.asarray(force_n, float)), CURVE_X, self.curve)

    def slope(self, force_n: np.ndarray) -> np.ndarray:
        """Log-log slope of the fitted curve at the given forces."""
        return np.interp(np.log(np.asarray(force_n, float)), CURVE_X, np.gradient(self.curve, CURVE_X))

    def force(self, log_response: np.ndarray, log_gain: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Inverse map: force (N) from log response, and a mask that is True inside the fitted range."""
        f = curve_force(np.asarray(log_response, float) - log_gain, CURVE_X, self.curve)
        return f, (f >= self.f_min * (1 - 1e-9)) & (f <= self.f_max * (1 + 1e-9))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["curve_y"] = [round(float(v), 6) for v in self.curve_y]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> UnitFit:
        return cls(**d)


@dataclass
class Press:
    """The loading branch of one press of one unit: gauge forces (N) and log responses."""

    row: int
    col: int
    force_n: np.ndarray
    log_response: np.ndarray


def _tail_basis(x: np.ndarray, knots: np.ndarray) -> np.ndarray:
    """Cumulative B-spline basis: column j is the sum of B-splines j+1..; non-negative weights on it
    make a non-decreasing curve that is 0 at the left end (the press intercept carries the level)."""
    b = BSpline.design_matrix(np.clip(x, knots[3], knots[-4]), knots, 3).toarray()
    return np.cumsum(b[:, ::-1], axis=1)[:, ::-1][:, 1:]


def _knots(x: np.ndarray, min_gap: float = 0.15) -> np.ndarray:
    """Clamped cubic knots: interior knots at quantiles of the force levels (levels closer than 10 %
    in force count once), at least ``min_gap`` apart in ln F."""
    lo, hi = float(x.min()), float(x.max())
    levels = np.unique(np.round(x, 1))
    inner = []
    for k in np.quantile(levels, np.linspace(0, 1, INTERIOR_KNOTS + 2)[1:-1]):
        if k - lo >= min_gap and hi - k >= min_gap and (not inner or k - inner[-1] >= min_gap):
            inner.append(float(k))
    return np.r_[[lo] * 4, inner, [hi] * 4]


def fit_units(presses: list[Press]) -> list[UnitFit]:
    """Fit every unit at once (see the module docstring); returns one UnitFit per unit."""
    units = sorted({(p.row, p.col) for p in presses})
    if not units:
        raise FitError("no presses to fit")
    uidx = {u: i for i, u in enumerate(units)}
    xs, ys, us, ps = [], [], [], []
    for j, p in enumerate(presses):
        f, y = np.asarray(p.force_n, float), np.asarray(p.log_response, float)
        keep = np.isfinite(y) & np.isfinite(f) & (f > 0)
        xs.append(np.log(f[keep]))
        ys.append(y[keep])
        us.append(np.full(keep.sum(), uidx[(p.row, p.col)]))
        ps.append(np.full(keep.sum(), j))
    x, y, u, pr = (np.concatenate(v) for v in (xs, ys, us, ps))
    counts = np.bincount(u, minlength=len(units))
    if counts.min() < MIN_POINTS:
        bad = units[int(np.argmin(counts))]
        raise FitError(f"unit {bad}: {counts.min()} usable points, need {MIN_POINTS}")
    n_p, n_u = len(presses), len(units)
    knots = _knots(x)
    tb = _tail_basis(x, knots)
    m = tb.shape[1]
    n_par = n_p + (n_u + 1) * m          # press intercepts, unit increments, shared increments

    def ucol(i: int) -> slice:
        return slice(n_p + i * m, n_p + (i + 1) * m)

    shared = slice(n_p + n_u * m, n_par)
    design = np.zeros((x.size, n_par))
    design[np.arange(x.size), pr] = 1.0
    for i in range(n_u):
        design[u == i, ucol(i)] = tb[u == i]
    diff = np.diff(np.eye(m), axis=0)
    pen = []
    for i in range(n_u + 1):
        cols = ucol(i) if i < n_u else shared
        block = np.zeros((m - 1, n_par))
        block[:, cols] = diff * (POINT_COST / SMOOTH)
        pen.append(block)
        if i < n_u:
            share = np.zeros((m, n_par))
            share[:, ucol(i)] = np.eye(m)
            share[:, shared] = -np.eye(m)
            pen.append(share * (POINT_COST / SHARE))
    penalty = np.vstack(pen)
    lower = np.r_[np.full(n_p, -np.inf), np.zeros((n_u + 1) * m)]
    upper = np.full(n_par, np.inf)
    w = np.ones(x.size)
    q = None
    for _ in range(4):
        a_mat = np.vstack([design * w[:, None], penalty])
        b_vec = np.r_[y * w, np.zeros(penalty.shape[0])]
        q = lsq_linear(a_mat, b_vec, bounds=(lower, upper), method="bvls" if q is None else "trf",
                       lsmr_tol="auto").x
        r = design @ q - y
        sigma = max(1.4826 * float(np.median(np.abs(r - np.median(r)))), 1e-4)
        w = np.sqrt(np.minimum(1.0, HUBER * sigma / np.maximum(np.abs(r), 1e-12)))
    r = design @ q - y
    sigma_all = float(np.sqrt(np.sum((w * r) ** 2) / max(x.size - n_p - n_u * 3, 1)))
    info = np.vstack([design * w[:, None], penalty])
    cov = np.linalg.pinv(info.T @ info) * sigma_all**2
    fits = []
    grid_in = (CURVE_X >= knots[0]) & (CURVE_X <= knots[-1])
    tb_grid = _tail_basis(CURVE_X, knots)
    for i, (row, col) in enumerate(units):
        mi = u == i
        press_ids = np.unique(pr[mi])
        scatter = float(np.std(q[press_ids], ddof=1)) if press_ids.size >= 3 else float("nan")
        delta = q[ucol(i)]
        level = float(np.mean(q[press_ids]))
        curve = _extend(level + tb_grid @ delta, grid_in)
        xi, yi = x[mi], y[mi]
        lo_x, hi_x = float(xi.min()), float(xi.max())
        onset, onset_sigma = _onset(curve, lo_x, hi_x, tb, knots, delta, cov[ucol(i), ucol(i)])
        resid_mean = yi - np.interp(xi, CURVE_X, curve)
        ss_tot = float(np.sum((yi - yi.mean()) ** 2)) or 1.0
        fits.append(UnitFit(
            row, col, curve.tolist(), onset, onset_sigma, f_min=float(np.exp(lo_x)), f_max=float(np.exp(hi_x)),
            r2=1.0 - float(np.sum(resid_mean**2)) / ss_tot, rmse=float(np.sqrt(np.mean(resid_mean**2))),
            rmse_within=float(np.sqrt(np.mean(r[mi] ** 2))), n_points=int(mi.sum()), n_presses=int(press_ids.size),
            n_outliers=int(np.sum(np.abs(r[mi]) > max(OUTLIER_SIGMAS * sigma, OUTLIER_FLOOR))),
            press_scatter=scatter))
    return fits


def _extend(curve: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Continue a curve known on ``inside`` of CURVE_X: flat above (saturated); below, a power law
    with the chord slope over the lowest factor of 3 in force (a spline's end slope is too noisy)."""
    idx = np.nonzero(inside)[0]
    lo, hi = idx[0], idx[-1]
    out = curve.copy()
    top = min(hi, int(np.searchsorted(CURVE_X, CURVE_X[lo] + np.log(3.0))))
    slope = (curve[top] - curve[lo]) / (CURVE_X[top] - CURVE_X[lo]) if top > lo else 1.0
    out[:lo] = curve[lo] + float(np.clip(slope, 0.3, 2.0)) * (CURVE_X[:lo] - CURVE_X[lo])
    out[hi + 1:] = curve[hi]
    return out


def _onset(curve, lo_x, hi_x, tb, knots, delta, cov_uu) -> tuple[float, float]:
    """Onset on the fitted range, and its 1-sigma uncertainty by the delta method on the spline weights."""
    fine = np.linspace(lo_x, hi_x, 600)
    yf = np.interp(fine, CURVE_X, curve)
    spline_y = _tail_basis(fine, knots) @ delta
    onset = onset_from_curve(fine, spline_y if spline_y.size else yf)
    if not np.isfinite(onset):
        return onset, float("nan")
    xs = np.log(onset)
    h = 1e-3
    t_slope = (_tail_basis(np.array([xs + h]), knots) - _tail_basis(np.array([xs - h]), knots))[0] / (2 * h)
    lo, hi = np.log(ONSET_REF_N[0]), np.log(ONSET_REF_N[1])
    t_ref = (_tail_basis(np.array([hi]), knots) - _tail_basis(np.array([lo]), knots))[0] / (hi - lo)
    grad = t_slope - ONSET_SLOPE_FRACTION * t_ref
    curv = ((_tail_basis(np.array([xs + h]), knots) - 2 * _tail_basis(np.array([xs]), knots)
             + _tail_basis(np.array([xs - h]), knots))[0] / h**2) @ delta
    var = float(grad @ cov_uu @ grad)
    sigma_x = np.sqrt(max(var, 0.0)) / max(abs(float(curv)), 1e-6)
    return onset, float(onset * min(sigma_x, 1.0))


def hysteresis(fit: UnitFit, unload_force_n: np.ndarray, unload_log_response: np.ndarray,
               load_force_n: np.ndarray, load_log_response: np.ndarray) -> float | None:
    """Mean relative excess of the unloading branch over the loading curve (None without data).

    The loading branch is the same press's: a press sits above or below the unit's mean curve by
    the film's press-to-press scatter (~3 %, a third of the hysteresis itself), and both branches
    of one press share it, so the excess is taken over the curve moved to that press's level.
    """
    f, y = np.asarray(unload_force_n, float), np.asarray(unload_log_response, float)
    fl, yl = np.asarray(load_force_n, float), np.asarray(load_log_response, float)
    keep = (f >= fit.f_min) & (f <= fit.f_max) & np.isfinite(y)
    keep_l = (fl >= fit.f_min) & (fl <= fit.f_max) & np.isfinite(yl)
    if keep.sum() < 2 or keep_l.sum() < 2:
        return None
    level = float(np.median(yl[keep_l] - fit.predict(fl[keep_l])))
    return float(np.mean(np.expm1(y[keep] - level - fit.predict(f[keep]))))


def pad_shape(fits: list[UnitFit]) -> UnitFit:
    """Pad-wide curve for units that were not characterized: the pointwise median of the unit curves
    (each taken relative to its value at 1 N, then set at the median level), and its onset."""
    if not fits:
        raise FitError("no unit fits to combine")
    curves = np.array([u.curve for u in fits])
    at_1n = np.array([np.interp(0.0, CURVE_X, c) for c in curves])
    curve = np.median(curves - at_1n[:, None], axis=0) + float(np.median(at_1n))
    f_min, f_max = float(np.median([u.f_min for u in fits])), float(np.median([u.f_max for u in fits]))
    inside = (CURVE_X >= np.log(f_min)) & (CURVE_X <= np.log(f_max))
    onset = onset_from_curve(CURVE_X[inside], curve[inside])
    onsets = np.array([u.onset_n for u in fits], float)
    hyst = [u.hysteresis for u in fits if u.hysteresis is not None]
    return UnitFit(-1, -1, curve.tolist(), onset, float(np.nanstd(onsets) / np.sqrt(max(np.isfinite(onsets).sum(), 1))),
                   f_min=f_min, f_max=f_max, r2=float(np.median([u.r2 for u in fits])),
                   rmse=float(np.median([u.rmse for u in fits])),
                   rmse_within=float(np.median([u.rmse_within for u in fits])),
                   n_points=sum(u.n_points for u in fits), n_presses=sum(u.n_presses for u in fits),
                   n_outliers=sum(u.n_outliers for u in fits), hysteresis=float(np.median(hyst)) if hyst else None,
                   press_scatter=median_finite([u.press_scatter for u in fits]))


def median_finite(values: list[float]) -> float:
    """Median of the finite values; NaN if there are none (a unit fit may have no scatter estimate)."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else float("nan")
