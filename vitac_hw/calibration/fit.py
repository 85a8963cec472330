"""Per-unit force response: a robust segmented regression of log response on log force.

Why this model: Velostat conductance follows a power law in force (a straight line in
log-log) until the film saturates, where the line bends over. A broken line with a
smooth joint (softplus, sharpness ``k`` fitted too) puts the saturation onset at the
intersection of the two asymptotes, ``exp(psi)``, and gives its uncertainty from the
fit covariance. The response is the unit's conductance change recovered from the full
frame (normalize.py), so the fit sees the unit and not the cross-talk of its line.
``least_squares(loss="soft_l1")`` keeps a bumped or mis-synchronized point from pulling the fit.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.optimize import least_squares

PARAM_NAMES = ("a", "b1", "b2", "k", "psi")
LINEAR_TOL = 0.05      # the linear band ends where the curve leaves the power law by 5 % in conductance
SOFT_L1_SCALE = 0.03   # residual (log units, ~3 %) beyond which a point counts as an outlier
MIN_POINTS = 8


class FitError(ValueError):
    """Not enough usable points to fit a unit."""


def segmented_curve(x: np.ndarray, a: float, b1: float, b2: float, k: float, psi: float) -> np.ndarray:
    """log response at log force ``x``: slope b1 below the onset psi, slope b2 above, softplus joint."""
    x = np.asarray(x, float)
    return a + b1 * x + (b2 - b1) * np.logaddexp(0.0, k * (x - psi)) / k


def curve_inverse(y: np.ndarray, a, b1, b2, k, psi, x_range: tuple[float, float] = (-12.0, 5.0)) -> np.ndarray:
    """Force (N) whose curve value is ``y``; parameters may be arrays broadcasting against ``y``.

    Bisection in log force, vectorized over units and frames. A negative upper slope is
    floored at 0 (the softplus joint keeps the curve strictly increasing); values beyond the
    search range come back at its ends (0 N for no response at all, 148 N). Callers clip
    at the fitted range.
    """
    y = np.asarray(y, float)
    b2 = np.maximum(b2, 0.0)
    lo = np.full(np.broadcast_shapes(y.shape, np.shape(a), np.shape(psi)), x_range[0])
    hi = np.full_like(lo, x_range[1])
    y = np.where(np.isfinite(y), y, -np.inf)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        above = segmented_curve(mid, a, b1, b2, k, psi) > y
        hi = np.where(above, mid, hi)
        lo = np.where(above, lo, mid)
    return np.where(hi <= x_range[0] + 1e-6, 0.0, np.exp(0.5 * (lo + hi)))


@dataclass
class UnitFit:
    """Fitted response of one unit (or the pad-wide shape when ``row == col == -1``)."""

    row: int
    col: int
    a: float
    b1: float
    b2: float
    k: float
    psi: float
    psi_sigma: float
    f_min: float          # fitted force range (N): the inverse is valid inside it
    f_max: float
    r2: float
    rmse: float           # residual RMS in log response (~ relative error)
    n_points: int
    n_outliers: int
    hysteresis: float | None = None   # mean relative excess of the unloading branch, if measured

    @property
    def params(self) -> tuple[float, float, float, float, float]:
        return (self.a, self.b1, self.b2, self.k, self.psi)

    @property
    def onset_n(self) -> float:
        """Saturation onset (N): where the power-law and saturated asymptotes meet."""
        return float(np.exp(self.psi))

    @property
    def onset_sigma_n(self) -> float:
        return float(np.exp(self.psi) * self.psi_sigma)

    def linear_band(self) -> tuple[float, float]:
        """Force range (N) where the response stays within LINEAR_TOL of the power law."""
        slope_change = abs(self.b1 - self.b2)
        if slope_change < 1e-9:
            return (self.f_min, self.f_max)
        x_hi = self.psi + np.log(np.expm1(LINEAR_TOL * self.k / slope_change)) / self.k
        return (self.f_min, float(min(np.exp(x_hi), self.f_max)))

    def predict(self, force_n: np.ndarray) -> np.ndarray:
        """log response at the given forces."""
        return segmented_curve(np.log(np.asarray(force_n, float)), *self.params)

    def force(self, log_response: np.ndarray, log_gain: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Inverse map: force (N) from log response, and a mask that is True inside the fitted range.

        ``log_gain`` shifts the curve (per-unit equilibration of a pad-shape fit).
        """
        f = curve_inverse(np.asarray(log_response, float) - log_gain, *self.params)
        return f, (f >= self.f_min * (1 - 1e-9)) & (f <= self.f_max * (1 + 1e-9))

    def to_dict(self) -> dict:
        return asdict(self)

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


def fit_units(presses: list[Press]) -> list[UnitFit]:
    """Fit every unit at once: per-unit slope and onset, per-press intercept, a shared saturation shape.

    Why joint: a 0-12 N ramp reaches only ~1.3x the onset, too little to pin a free
    joint and upper slope per unit. The film's saturation shape (upper slope ``b2``,
    joint sharpness ``k``) is a material property, so it is shared; each press gets its
    own intercept because a piezoresistive film does not repeat exactly press to press.
    The unit's intercept ``a`` is the mean over its presses.
    """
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
    x_lo, x_hi = float(x.min()), float(x.max())

    def unpack(q: np.ndarray) -> tuple[np.ndarray, ...]:
        return q[:n_p], q[n_p:n_p + n_u], q[n_p + n_u:n_p + 2 * n_u], q[-2], q[-1]

    def resid(q: np.ndarray) -> np.ndarray:
        a, b1, psi, b2, k = unpack(q)
        return a[pr] + b1[u] * x + (b2 - b1[u]) * np.logaddexp(0.0, k * (x - psi[u])) / k - y

    intercept0 = np.array([np.median(y[pr == j] - x[pr == j]) if np.any(pr == j) else 0.0 for j in range(n_p)])
    q0 = np.r_[intercept0, np.ones(n_u), np.full(n_u, x_lo + 0.8 * (x_hi - x_lo)), 0.1, 6.0]
    lower = np.r_[np.full(n_p, -np.inf), np.full(n_u, 0.05), np.full(n_u, x_lo), -0.5, 1.0]
    upper = np.r_[np.full(n_p, np.inf), np.full(n_u, 3.0), np.full(n_u, x_hi), 1.0, 40.0]
    q0 = np.clip(q0, lower + 1e-6, upper - 1e-6)
    res = least_squares(resid, q0, bounds=(lower, upper), loss="soft_l1", f_scale=SOFT_L1_SCALE, x_scale="jac")
    a, b1, psi, b2, k = unpack(res.x)
    r = res.fun
    sigma2 = float(np.sum(r**2) / max(r.size - res.x.size, 1))
    cov = np.linalg.pinv(res.jac.T @ res.jac) * sigma2
    psi_var = np.diag(cov)[n_p + n_u:n_p + 2 * n_u]
    fits = []
    for i, (row, col) in enumerate(units):
        m = u == i
        press_ids = np.unique(pr[m])
        ri, yi = r[m], y[m]
        ss_tot = float(np.sum((yi - yi.mean()) ** 2)) or 1.0
        fits.append(UnitFit(row, col, float(np.mean(a[press_ids])), float(b1[i]), float(b2), float(k), float(psi[i]),
                            psi_sigma=float(np.sqrt(max(psi_var[i], 0.0))),
                            f_min=float(np.exp(x[m].min())), f_max=float(np.exp(x[m].max())),
                            r2=1.0 - float(np.sum(ri**2)) / ss_tot, rmse=float(np.sqrt(np.mean(ri**2))),
                            n_points=int(m.sum()), n_outliers=int(np.sum(np.abs(ri) > 3 * SOFT_L1_SCALE))))
    return fits


def hysteresis(fit: UnitFit, unload_force_n: np.ndarray, unload_log_response: np.ndarray) -> float | None:
    """Mean relative excess of the unloading branch over the fitted loading curve (None without data)."""
    f = np.asarray(unload_force_n, float)
    y = np.asarray(unload_log_response, float)
    keep = (f >= fit.f_min) & (f <= fit.f_max) & np.isfinite(y)
    if keep.sum() < 2:
        return None
    return float(np.mean(np.expm1(y[keep] - fit.predict(f[keep]))))


def pad_shape(fits: list[UnitFit]) -> UnitFit:
    """Pad-wide response shape: the median of the unit fits, for units that were not characterized."""
    if not fits:
        raise FitError("no unit fits to combine")
    med = {n: float(np.median([getattr(u, n) for u in fits])) for n in PARAM_NAMES}
    hyst = [u.hysteresis for u in fits if u.hysteresis is not None]
    return UnitFit(-1, -1, **med, psi_sigma=float(np.std([u.psi for u in fits]) / np.sqrt(len(fits))),
                   f_min=float(np.median([u.f_min for u in fits])), f_max=float(np.median([u.f_max for u in fits])),
                   r2=float(np.median([u.r2 for u in fits])), rmse=float(np.median([u.rmse for u in fits])),
                   n_points=sum(u.n_points for u in fits), n_outliers=sum(u.n_outliers for u in fits),
                   hysteresis=float(np.median(hyst)) if hyst else None)
