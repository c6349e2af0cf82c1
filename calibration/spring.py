"""Stiffness from a static force-deflection test (helical spring k, constraints k1, k2).

The test machine loads the part and unloads it again, once or in several cycles; rows
are in acquisition order. Rows where the displacement rises form the loading branch,
rows where it falls the unloading branch (a compression test exported with negative
displacement and force is turned round first).
The linear range is found from the data: the window of displacement, on both branches,
over which a straight line fits as well as a cubic (F-test, p > 0.001) and which spans
the largest change of force, less 5 % at each end. Inside it both branches share one stiffness with their own
intercepts (the hysteresis of a friction-type loss shifts a branch, not its slope), plus
a linear load-cell drift when a time column is present. The contact offset is the
displacement where the mean of the two branch lines is at zero force (for a constraint:
where the rod meets it). The stiffness and the contact offset are fitted together: their
correlation is stored, and their uncertainties combine the fit's (type A) with the
declared load-cell and displacement-sensor resolution and accuracy (type B,
:mod:`calibration.budget`).

Model checks (:mod:`calibration.adequacy`): inside the linear range a quadratic term
added to the joint fit must not be significant (|t| <= 4); and the linear range must
span at least half of the engaged travel (contact offset to the largest displacement),
else the part does not behave as one stiffness over its working range and the value
quoted is only a local slope.
"""

from __future__ import annotations

import numpy as np
from scipy import stats
from scipy.ndimage import median_filter

from calibration import adequacy
from calibration.budget import Instruments, accuracy_u, combine, label, reading_term, resolution_u, systematic_term
from calibration.errors import CalibrationError
from calibration.result import Estimate, FitResult, data_and_residual_axes, source_fields
from calibration.robust import spikes
from calibration.table import BenchTable

MIN_POINTS = 12
MIN_WINDOW_POINTS = 8
LINEARITY_P = 1e-3
MARGIN = 0.05
STIFFNESS_NAMES = ("k", "k1", "k2")
MIN_RANGE_FRACTION = 0.5
"""Smallest share of the engaged travel the linear range may span for an adequate fit."""


def _branches(displacement: np.ndarray) -> np.ndarray:
    """True for rows where the displacement rises (loading), False where it falls.

    The direction is that of the running-median-smoothed displacement from each row to
    the next, so several load-unload cycles and a noisy displacement channel both work.
    """
    smooth = median_filter(displacement, size=5, mode="nearest")
    direction = np.sign(np.diff(smooth))
    moving = np.flatnonzero(direction)
    if moving.size == 0:
        return np.ones(displacement.size, dtype=bool)
    # rows where the smoothed displacement stands still take the direction before them
    filled = direction[moving[np.clip(np.searchsorted(moving, np.arange(direction.size), side="right") - 1, 0, None)]]
    return np.append(filled > 0, filled[-1] > 0)


def _spikes_per_branch(force: np.ndarray, loading: np.ndarray) -> np.ndarray:
    """Force spikes, looked for along each monotonic run (a turning point is not a spike)."""
    out = np.zeros(force.size, dtype=bool)
    starts = np.concatenate([[0], np.flatnonzero(np.diff(loading.astype(int))) + 1, [force.size]])
    for a, b in zip(starts[:-1], starts[1:]):
        out[a:b] = spikes(force[a:b])
    return out


def _lstsq(design: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float]:
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    residual = y - design @ coef
    return coef, float(residual @ residual)


def _window_test(x: np.ndarray, y: np.ndarray) -> tuple[float, int, float]:
    """(F statistic of a cubic against a line, its denominator dof, force span of the line)."""
    u = (x - x.mean()) / (np.ptp(x) or 1.0)
    cubic = np.vander(u, 4)
    _, rss3 = _lstsq(cubic, y)
    coef1, rss1 = _lstsq(cubic[:, 2:], y)
    dof = x.size - 4
    f = ((rss1 - rss3) / 2.0) / (rss3 / dof) if rss3 > 0 else (0.0 if rss1 <= 1e-30 else np.inf)
    return f, dof, abs(coef1[0])


def linear_range(x: np.ndarray, y: np.ndarray, grid: int = 16) -> tuple[float, float]:
    """Displacement range (low, high) [m] of the widest linear, loaded window of one branch.

    Windows start and end on a grid of the sorted points; a window is linear when a cubic
    does not fit it better than a line (F-test, p > LINEARITY_P), and loaded when its
    force span is at least half the largest such span (this leaves out the flat approach
    before contact). The widest by displacement is chosen (not the steepest, which would
    favour noise that raises the slope) and trimmed by MARGIN of its length at each end,
    where a slight bend escapes the test.
    """
    order = np.argsort(x)
    xs, ys = x[order], y[order]
    edges = np.unique(np.round(np.linspace(0, xs.size, grid + 1)).astype(int))
    minimum = max(MIN_WINDOW_POINTS, xs.size // 10)
    windows = [(a, b) for a in edges for b in edges if b - a >= minimum]
    if not windows:
        raise CalibrationError(f"only {xs.size} points on a branch, too few to find a linear range")
    tests = np.array([_window_test(xs[a:b], ys[a:b]) for a, b in windows])
    linear = stats.f.sf(tests[:, 0], 2, tests[:, 1]) > LINEARITY_P
    if not linear.any():
        raise CalibrationError("no linear range found in the force-deflection data (the curve bends everywhere)")
    steep = linear & (tests[:, 2] > 0.5 * tests[linear, 2].max())
    widths = np.array([xs[b - 1] - xs[a] for a, b in windows])
    a, b = windows[int(np.argmax(np.where(steep, widths, -np.inf)))]
    low, high = float(xs[a]), float(xs[b - 1])
    trim = MARGIN * (high - low)
    return low + trim, high - trim


def _type_b(instruments: Instruments, covariance_a: np.ndarray, k: float, offset: float, residual_sd: float) -> list:
    """Budget terms of (k, contact offset): resolutions per reading; a load-cell scale error
    scales k only, a displacement scale error scales k down and the offset up."""
    terms = []
    if instruments.force_resolution:
        terms.append(reading_term(label("load-cell resolution", instruments.force_resolution * 1e3, "mN", "resolution"),
                                  covariance_a, resolution_u(instruments.force_resolution), residual_sd))
    if instruments.displacement_resolution:
        terms.append(reading_term(label("displacement resolution", instruments.displacement_resolution * 1e3, "mm",
                                        "resolution"),
                                  covariance_a, k * resolution_u(instruments.displacement_resolution), residual_sd))
    if instruments.force_accuracy:
        terms.append(systematic_term(label("load-cell accuracy", instruments.force_accuracy * 100, "%", "accuracy"),
                                     [k * accuracy_u(instruments.force_accuracy), 0.0]))
    if instruments.displacement_accuracy:
        u = accuracy_u(instruments.displacement_accuracy)
        terms.append(systematic_term(label("displacement accuracy", instruments.displacement_accuracy * 100, "%",
                                           "accuracy"), [-k * u, offset * u]))
    return terms


def _checks(x: np.ndarray, f: np.ndarray, design: np.ndarray, in_range: np.ndarray, low: float, high: float,
            offset: float) -> list:
    """The spring fit's model checks: curvature inside the range, and the range's share of the travel."""
    u = (x[in_range] - x[in_range].mean()) / (np.ptp(x[in_range]) or 1.0)
    checks = [adequacy.curvature(adequacy.added_term_t(design, f[in_range], u * u),
                                 "the straight force-deflection line")]
    engaged = float(x.max() - max(offset, float(x.min())))
    fraction = (high - low) / engaged if engaged > 0 else 0.0
    passed = fraction >= MIN_RANGE_FRACTION
    reason = None if passed else (f"the curve is linear over only {fraction:.0%} of the engaged travel (threshold "
                                  f">= {MIN_RANGE_FRACTION:.0%}): the part is not one stiffness over its working range")
    checks.append(adequacy.Check(f"linear range / engaged travel >= {MIN_RANGE_FRACTION:g}", fraction,
                                 MIN_RANGE_FRACTION, passed, reason))
    return checks


def fit_spring(displacement: np.ndarray, force: np.ndarray, time: np.ndarray | None = None,
               name: str = "k", instruments: Instruments = Instruments(), source: BenchTable | None = None) -> FitResult:
    """Stiffness ``name`` [N/m] from displacement [m] and force [N] (and time [s]) arrays;
    ``instruments`` declares the load cell's and displacement sensor's type-B figures."""
    if name not in STIFFNESS_NAMES:
        raise CalibrationError(f"stiffness name must be one of {', '.join(STIFFNESS_NAMES)}, got {name!r}")
    x = np.asarray(displacement, dtype=float)
    f = np.asarray(force, dtype=float)
    where = f"{source.path}: " if source else ""
    if x.size < MIN_POINTS:
        raise CalibrationError(f"{where}{x.size} force-deflection points, at least {MIN_POINTS} are needed")
    if np.ptp(x) <= 0:
        raise CalibrationError(f"{where}the displacement does not change (all rows {x[0]:g} m)")
    if abs(x.min()) > abs(x.max()):  # compression exported as negative displacement and force
        x, f = -x, -f
    loading = _branches(x)
    clean = ~_spikes_per_branch(f, loading)
    has_unloading = int((~loading & clean).sum()) >= MIN_WINDOW_POINTS
    if not has_unloading:
        loading[:] = True
    low, high = linear_range(x[loading & clean], f[loading & clean])
    if has_unloading:
        low_u, high_u = linear_range(x[~loading & clean], f[~loading & clean])
        low, high = max(low, low_u), min(high, high_u)
        if high <= low:
            raise CalibrationError(f"{where}the loading and unloading branches have no common linear range")
    in_range = clean & (x >= low) & (x <= high)
    use_drift = time is not None and has_unloading
    for _ in range(2):
        columns = [x, loading.astype(float)]
        if has_unloading:
            columns.append((~loading).astype(float))
        if use_drift:
            columns.append(time - time.mean())
        design = np.column_stack(columns)[in_range]
        if design.shape[0] < design.shape[1] + 4:
            raise CalibrationError(f"{where}only {design.shape[0]} points in the linear range, too few for a fit")
        coef, rss = _lstsq(design, f[in_range])
        dof = design.shape[0] - design.shape[1]
        s2 = rss / dof
        residual_all = f - np.column_stack(columns) @ coef
        keep = in_range & (np.abs(residual_all) <= 4.5 * np.sqrt(s2))
        if keep.sum() == in_range.sum():
            break
        in_range = keep
    covariance = s2 * np.linalg.inv(design.T @ design)
    k, u_k = float(coef[0]), float(np.sqrt(covariance[0, 0]))
    if k <= 0:
        raise CalibrationError(f"{where}the fitted stiffness {k:g} N/m is not positive (force falls with displacement)")
    y = f[in_range]
    r2 = 1.0 - rss / float(((y - y.mean()) ** 2).sum())
    intercepts = coef[1:3] if has_unloading else coef[1:2]
    weights = np.zeros(coef.size)
    weights[1 : 1 + intercepts.size] = 1.0 / intercepts.size
    mean_intercept = float(weights @ coef)
    offset = -mean_intercept / k
    gradient = np.zeros(coef.size)
    gradient[0] = mean_intercept / k**2
    gradient[1 : 1 + intercepts.size] = -1.0 / (intercepts.size * k)
    jacobian = np.vstack([np.eye(coef.size)[0], gradient])
    covariance_a = jacobian @ covariance @ jacobian.T
    estimates, correlations, budget = combine(
        [Estimate(name, k, u_k, "N/m", dof), Estimate(f"{name}_contact_offset", offset, float(np.sqrt(covariance_a[1, 1])),
                                                      "m", dof)],
        covariance_a, _type_b(instruments, covariance_a, k, offset, float(np.sqrt(s2))))

    details: dict = {
        "linear_range_m": [low, high],
        "points_used": int(in_range.sum()),
        "points_rejected_as_spikes": int((~clean).sum()),
        "r_squared": r2,
        "residual_sd_N": float(np.sqrt(s2)),
        "correlation_stiffness_offset": correlations.get((name, f"{name}_contact_offset"), 0.0),
        "uncertainty_budget": budget,
        **adequacy.details(_checks(x, f, np.column_stack(columns)[in_range], in_range, low, high, offset)),
    }
    if has_unloading:
        details.update(_hysteresis(x[clean], f[clean], loading[clean]))
        details["hysteresis_force_N"] = float((coef[1] - coef[2]) / 2.0)
        for label, mask in (("loading", loading), ("unloading", ~loading)):
            sel = in_range & mask
            slope = np.polyfit(x[sel], f[sel], 1)[0]
            details[f"{label}_stiffness_N_per_m"] = float(slope)
    if use_drift:
        details["force_drift_N_per_s"] = float(coef[-1])

    fitted = np.column_stack(columns) @ coef

    def draw(figure) -> None:
        headline = estimates[0].text(1e-3, "kN/m") if k >= 1e3 else estimates[0].text()
        top, bottom = data_and_residual_axes(figure, f"{headline},  R² = {r2:.5f}", source and str(source.path))
        for label, mask, colour in (("loading", loading, "tab:blue"), ("unloading", ~loading, "tab:orange")):
            if mask.any():
                top.plot(x[mask] * 1e3, f[mask] * 1e3, ".", ms=3, color=colour, label=label)
        top.plot(x[~clean] * 1e3, f[~clean] * 1e3, "x", color="tab:red", label="rejected spike")
        for mask in (loading, ~loading):
            sel = in_range & mask
            if sel.any():
                order = np.argsort(x[sel])
                top.plot(x[sel][order] * 1e3, fitted[sel][order] * 1e3, "-", color="k", lw=1.2)
        top.axvspan(low * 1e3, high * 1e3, color="tab:green", alpha=0.08, label="linear range")
        top.set_ylabel("force [mN]")
        top.legend(loc="upper left", fontsize=8)
        bottom.plot(x[in_range] * 1e3, (f - fitted)[in_range] * 1e3, ".", ms=3, color="k")
        bottom.set_ylabel("residual [mN]")
        bottom.set_xlabel("displacement [mm]")

    return FitResult(
        kind="spring",
        method="static force-deflection, joint linear fit of loading and unloading in the automatic linear range",
        estimates=estimates,
        details=details,
        **source_fields(source),
        draw=draw,
        correlations=correlations,
    )


def _hysteresis(x: np.ndarray, f: np.ndarray, loading: np.ndarray) -> dict:
    """Energy lost in the load-unload loop [J] and as a fraction of the loading work."""
    xl, fl = x[loading], f[loading]
    xu, fu = x[~loading], f[~loading]
    low, high = max(xl.min(), xu.min()), min(xl.max(), xu.max())
    grid = np.linspace(low, high, 400)
    ol, ou = np.argsort(xl), np.argsort(xu)
    load = np.interp(grid, xl[ol], fl[ol])
    unload = np.interp(grid, xu[ou], fu[ou])
    loss = float(np.trapezoid(load - unload, grid))
    work = float(np.trapezoid(load, grid))
    return {"hysteresis_energy_J": loss, "hysteresis_loss_ratio": loss / work if work > 0 else float("nan")}


def spring_from_table(table: BenchTable, name: str = "k", instruments: Instruments = Instruments()) -> FitResult:
    """Fit a force-deflection file: columns displacement, force, optionally time."""
    x = table.get("displacement", "m")
    f = table.get("force", "N")
    t = table.require_increasing("time", "s") if table.has("time") else None
    return fit_spring(x, f, t, name=name, instruments=instruments, source=table)
