"""Damping coefficient c from a free-vibration test by the logarithmic decrement.

A block of known mass on the spring is displaced, held and released; a laser sensor
records its displacement. The record is cleaned (sensor dropouts removed), the release
found (the end of the held, largest excursion), and a damped sinusoid with a linear
baseline x = A exp(-sigma t) cos(omega_d t + phi) + b0 + b1 t is fitted by least squares
(Levenberg-Marquardt, refitted without the samples beyond 5 robust sigmas): its
baseline removes the sensor's stand-off and drift, and it is the cross-check with its
own uncertainty. On the baseline-free record every extremum is located between samples
(vertex of a parabola through the samples around it); the extremum times give omega_d
and an evenly spaced grid, and each amplitude X_j is the value at its grid time of a
damped cosine fitted to the quarter periods either side. The logarithmic decrement delta
is the slope of ln|X_j| against the half-cycle index j (times -2), by weighted least
squares over all extrema above the noise floor, its uncertainty from their scatter;
delta over n whole cycles, (1/n) ln(X_0/X_n), is given beside it as the paper does.
Then zeta = delta / sqrt(4 pi^2 + delta^2) (exact; the small-damping form delta / 2 pi
beside it), omega_n = omega_d / sqrt(1 - zeta^2) and c = 2 m omega_n zeta = m delta omega_d / pi.
The uncertainty of c combines the decrement's and the period's (type A) with the mass's
stated uncertainty and the declared balance and displacement-sensor figures (type B,
:mod:`calibration.budget`; a scale error of the sensor cancels in the decrement).

Model checks (:mod:`calibration.adequacy`): viscous damping decays exponentially, so
ln|X_j| is a straight line in j. Dry (Coulomb) friction takes a fixed 2 F/k off every
half cycle, so the decay turns linear and ln|X_j| bends down (the log-decrement ratios
drift). The fit is inadequate when a quadratic term in the weighted fit of ln|X_j|
against j has a t statistic (standard error from the scatter about the fit) above 4 in
size, or when the damped sinusoid's residual standard deviation exceeds 1.5 times the
sensor noise the record itself shows (from its fourth differences, which a smooth
motion does not have): its small uncertainty would then describe a wrong model.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import least_squares

from calibration import adequacy, quantities
from calibration.budget import Instruments, accuracy_u, combine, label, reading_term, resolution_u, systematic_term
from calibration.errors import CalibrationError
from calibration.result import Estimate, FitResult, data_and_residual_axes, source_fields
from calibration.robust import difference_noise, robust_sigma, spikes
from calibration.table import BenchTable

MIN_SAMPLES = 50
MIN_CYCLES = 3
MIN_SAMPLES_PER_CYCLE = 12
NOISE_FLOOR = 20.0
"""Extrema smaller than this many noise sigmas are left out of the decrement."""


def _crossings(y: np.ndarray, hysteresis: float) -> np.ndarray:
    """Indices where y has changed sign, ignoring wiggles smaller than ``hysteresis``.

    Each index is the first sample beyond the hysteresis band on the new side.
    """
    side = np.sign(y) * (np.abs(y) > hysteresis)
    beyond = np.flatnonzero(side)
    sides = side[beyond]
    return beyond[1:][sides[1:] != sides[:-1]]


def _largest_in_half_cycles(y: np.ndarray, crossings: np.ndarray) -> np.ndarray:
    """Index of the largest |y| between each pair of successive crossings."""
    return np.array([a + int(np.argmax(np.abs(y[a:b]))) for a, b in zip(crossings[:-1], crossings[1:])], dtype=int)


def _local_parabolas(t: np.ndarray, y: np.ndarray, centres: np.ndarray, half_width: int) -> list:
    """(centre time, coefficients, covariance factor) of a parabola fitted to the samples
    within ``half_width`` of each centre index."""
    out = []
    for i in centres:
        lo, hi = max(i - half_width, 0), min(i + half_width + 1, y.size)
        design = np.vander(t[lo:hi] - t[i], 3)
        coef, *_ = np.linalg.lstsq(design, y[lo:hi], rcond=None)
        out.append((t[i], coef, np.linalg.inv(design.T @ design)))
    return out


def _extremum_times(parabolas: list, reach: float) -> np.ndarray:
    """Sub-sample time of each extremum: the vertex of its parabola, or the centre sample
    when the vertex lies farther than ``reach`` [s] from it (a flat or noisy top)."""
    times = []
    for centre, (a, b, _), _ in parabolas:
        vertex = -b / (2 * a) if a != 0 else 0.0
        times.append(centre + (vertex if abs(vertex) <= reach else 0.0))
    return np.asarray(times)


def _local_amplitudes(t: np.ndarray, y: np.ndarray, times: np.ndarray, omega: float, sigma: float,
                      noise_variance: float) -> tuple[np.ndarray, np.ndarray]:
    """Value at each of ``times`` of exp(-sigma u) (a cos(omega u) + b sin(omega u)), u = t - time,
    fitted to the samples within a quarter period: the values and their variances (NaN
    where fewer than 4 samples fall inside, at the ends of the record)."""
    quarter = 0.5 * math.pi / omega
    values, variances = [], []
    for time in times:
        lo, hi = np.searchsorted(t, [time - quarter, time + quarter])
        if hi - lo < 4:
            values.append(math.nan)
            variances.append(math.nan)
            continue
        u = t[lo:hi] - time
        decay = np.exp(-sigma * u)
        design = np.column_stack([decay * np.cos(omega * u), decay * np.sin(omega * u)])
        coef, *_ = np.linalg.lstsq(design, y[lo:hi], rcond=None)
        values.append(coef[0])
        variances.append(noise_variance * np.linalg.inv(design.T @ design)[0, 0])
    return np.asarray(values), np.asarray(variances)


def _spike_window(x: np.ndarray) -> int:
    """Odd running-median length, about a sixteenth of a cycle (at least 3 samples), for
    dropout detection: short enough that the median follows the oscillation."""
    low, high = np.percentile(x, [1, 99])
    crossings = _crossings(x - np.median(x), 0.1 * (high - low))
    if crossings.size < 3:
        return 3
    samples_per_cycle = 2.0 * float(np.median(np.diff(crossings)))
    return max(3, 2 * int(samples_per_cycle / 32) + 1)


def _release(x: np.ndarray, noise: float) -> int:
    """Index of the last sample before the block leaves its held (largest) excursion."""
    deviation = x - np.median(x[int(0.7 * x.size):])
    top = int(np.argmax(np.abs(deviation)))
    level = np.sign(deviation[top]) * deviation
    plateau = float(np.median(level[level >= level[top] - 8.0 * noise]))
    below = np.flatnonzero(level[top:] < plateau - 6.0 * noise)
    return top + (int(below[0]) - 1 if below.size else 0)


def _weighted_line(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Weighted straight line y = p0 + p1 x: coefficients, covariance scaled by the scatter, dof."""
    design = np.column_stack([np.ones_like(x), x])
    sw = np.sqrt(w)
    coef, *_ = np.linalg.lstsq(design * sw[:, None], y * sw, rcond=None)
    dof = x.size - 2
    chi2 = float((w * (y - design @ coef) ** 2).sum())
    covariance = np.linalg.inv((design * w[:, None]).T @ design) * chi2 / dof
    return coef, covariance, dof


def _model(p: np.ndarray, tau: np.ndarray) -> np.ndarray:
    amplitude, sigma, omega, phase, b0, b1 = p
    return amplitude * np.exp(-sigma * tau) * np.cos(omega * tau + phase) + b0 + b1 * tau


def _jacobian(p: np.ndarray, tau: np.ndarray) -> np.ndarray:
    amplitude, sigma, omega, phase, _, _ = p
    decay = np.exp(-sigma * tau)
    cos, sin = np.cos(omega * tau + phase), np.sin(omega * tau + phase)
    return np.column_stack([
        decay * cos,
        -amplitude * tau * decay * cos,
        -amplitude * tau * decay * sin,
        -amplitude * decay * sin,
        np.ones_like(tau),
        tau,
    ])


def _fit_damped_sinusoid(tau: np.ndarray, y: np.ndarray, baseline: float, crossings: np.ndarray,
                         half_period: float, where: str):
    """Least-squares damped sinusoid with linear baseline: (result, inlier mask, noise variance,
    covariance of A, sigma, omega_d, phi, b0, b1). Samples beyond 5 robust sigmas of a first
    fit are left out of the second."""
    amplitude = y[0] - baseline
    omega = math.pi / half_period
    later = np.abs(y[crossings[2]:crossings[3]] - baseline).max() if crossings.size > 3 else abs(amplitude) / 2
    decay = max(math.log(abs(amplitude) / max(later, 1e-30)) / (2 * half_period), 1e-6)
    start = np.array([amplitude, decay, omega, 0.0, baseline, 0.0])
    scale = np.array([abs(amplitude), decay, omega, 1.0, abs(amplitude), abs(amplitude) / tau[-1]])
    preliminary = least_squares(lambda p: _model(p, tau) - y, start, lambda p: _jacobian(p, tau),
                                method="lm", x_scale=scale)
    residual = y - _model(preliminary.x, tau)
    inliers = np.abs(residual) <= 5.0 * robust_sigma(residual)
    fit = least_squares(lambda p: _model(p, tau[inliers]) - y[inliers], preliminary.x,
                        lambda p: _jacobian(p, tau[inliers]), method="lm", x_scale=scale)
    if not fit.success or fit.x[1] <= 0 or fit.x[2] <= 0:
        raise CalibrationError(f"{where}the damped-sinusoid fit did not converge ({fit.message})")
    s2 = 2.0 * fit.cost / (int(inliers.sum()) - fit.x.size)
    return fit, inliers, s2, np.linalg.inv(fit.jac.T @ fit.jac) * s2


def _type_b(instruments: Instruments, c: float, u_a: float, mass: float, mass_uncertainty: float,
            residual_sd: float) -> list:
    """Budget terms of c: the sensor's resolution per reading; the mass's stated uncertainty,
    the balance's resolution and accuracy (c is proportional to the mass)."""
    terms = []
    if instruments.displacement_resolution:
        terms.append(reading_term(label("displacement resolution", instruments.displacement_resolution * 1e3, "mm",
                                        "resolution"),
                                  np.array([[u_a**2]]), resolution_u(instruments.displacement_resolution), residual_sd))
    if mass_uncertainty:
        terms.append(systematic_term("vibrating mass (stated standard uncertainty)", [c * mass_uncertainty / mass]))
    if instruments.mass_resolution:
        terms.append(systematic_term(label("balance resolution", instruments.mass_resolution * 1e3, "g", "resolution"),
                                     [c * resolution_u(instruments.mass_resolution) / mass]))
    if instruments.mass_accuracy:
        terms.append(systematic_term(label("balance accuracy", instruments.mass_accuracy * 100, "%", "accuracy"),
                                     [c * accuracy_u(instruments.mass_accuracy)]))
    return terms


def fit_damping(time: np.ndarray, displacement: np.ndarray, mass: float, mass_uncertainty: float = 0.0,
                instruments: Instruments = Instruments(), source: BenchTable | None = None) -> FitResult:
    """Damping coefficient [N s/m] from time [s] and displacement [m] of a block of ``mass`` [kg];
    ``instruments`` declares the sensor's and the balance's type-B figures."""
    where = f"{source.path}: " if source else ""
    t = np.asarray(time, dtype=float)
    x = np.asarray(displacement, dtype=float)
    quantities.check("mass", mass, "the vibrating ")
    quantities.check("mass_uncertainty", mass_uncertainty, "the vibrating ")
    if t.size < MIN_SAMPLES:
        raise CalibrationError(f"{where}{t.size} samples, at least {MIN_SAMPLES} are needed")
    if np.any(np.diff(t) <= 0):
        row = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise CalibrationError(f"{where}time does not increase at sample {row} ({t[row]:g} s after {t[row - 1]:g} s)")
    dropouts = spikes(x, window=_spike_window(x))
    t, x = t[~dropouts], x[~dropouts]
    # pre-fit noise scale: second differences, capped for coarse sampling where the
    # signal's own curvature dominates them (the fit below gives the real noise)
    excursion = float(np.ptp(x))
    noise = min(robust_sigma(np.diff(x, 2)) / math.sqrt(6.0), 0.01 * excursion) or 1e-3 * excursion
    release = _release(x, noise)
    tau, y = t[release:] - t[release], x[release:]
    baseline = float(np.mean(y[y.size // 2:]))
    crossings = _crossings(y - baseline, 5.0 * noise)
    if crossings.size < 2 * MIN_CYCLES + 1:
        raise CalibrationError(
            f"{where}the record holds {max(crossings.size - 1, 0) / 2:g} cycles of free vibration after the "
            f"release at {t[release]:g} s, at least {MIN_CYCLES} are needed"
        )
    half_period = float(np.median(np.diff(tau[crossings])))
    samples_per_cycle = 2 * half_period / float(np.median(np.diff(tau)))
    if samples_per_cycle < MIN_SAMPLES_PER_CYCLE:
        raise CalibrationError(
            f"{where}{samples_per_cycle:.1f} samples per cycle of the vibration, at least "
            f"{MIN_SAMPLES_PER_CYCLE} are needed to locate its extrema (raise the sensor's sample rate)"
        )
    fit, inliers, s2, cov_ls = _fit_damped_sinusoid(tau, y, baseline, crossings, half_period, where)
    sigma_ls, u_sigma_ls = float(fit.x[1]), float(math.sqrt(cov_ls[1, 1]))

    # from here on only the samples the sinusoid fit kept, without the baseline
    tau, y = tau[inliers], y[inliers]
    free = y - (fit.x[4] + fit.x[5] * tau)
    crossings = _crossings(free, 5.0 * math.sqrt(s2))
    half_width = max(2, int(round(samples_per_cycle / 16)))
    parabolas = _local_parabolas(tau, free, _largest_in_half_cycles(free, crossings), half_width)
    rough_times = _extremum_times(parabolas, half_width * float(np.median(np.diff(tau))))
    rough_values, _ = _local_amplitudes(tau, free, rough_times, float(fit.x[2]), sigma_ls, s2)
    usable = np.abs(np.nan_to_num(rough_values)) > NOISE_FLOOR * math.sqrt(s2)
    if usable.size:
        usable &= np.cumsum(~usable) == 0
    if usable.sum() < 2 * MIN_CYCLES:
        raise CalibrationError(
            f"{where}only {usable.sum()} extrema stand {NOISE_FLOOR:g} noise sigmas above the noise, "
            f"{2 * MIN_CYCLES} ({MIN_CYCLES} cycles) are needed"
        )
    rough_times = rough_times[usable]
    index = np.concatenate([[0.0], np.cumsum(np.rint(np.diff(rough_times) / half_period))])
    period_coef, period_cov, _ = _weighted_line(index, rough_times, np.ones_like(rough_times))
    # The extrema of a damped oscillation are evenly spaced. Each amplitude is the value
    # at its time on the fitted grid of a local damped cosine fitted to the quarter
    # periods either side: linear in the data (unbiased), free of the shape error a
    # parabola has, and independent of its neighbours' samples.
    times = period_coef[0] + period_coef[1] * index
    values, variances = _local_amplitudes(tau, free, times, float(fit.x[2]), sigma_ls, s2)
    inside = np.isfinite(values)
    index, times, values, variances = index[inside], times[inside], values[inside], variances[inside]
    log_amplitude = np.log(np.abs(values)) + variances / (2.0 * values**2)
    # weights A^2 / var(A) from the fitted envelope, not from the noisy amplitudes
    # themselves (that would favour extrema that noise has enlarged and bias delta low)
    coef, _, _ = _weighted_line(index, log_amplitude, values**2 / variances)
    envelope = np.exp(coef[0] + coef[1] * index)
    coef, cov, dof = _weighted_line(index, log_amplitude, envelope**2 / variances)
    delta, u_delta = float(-2.0 * coef[1]), float(2.0 * math.sqrt(cov[1, 1]))
    if delta <= 0:
        raise CalibrationError(f"{where}the oscillation does not decay (logarithmic decrement {delta:g})")
    omega_d = math.pi / float(period_coef[1])
    u_omega_d = omega_d * math.sqrt(period_cov[1, 1]) / period_coef[1]
    zeta = delta / math.sqrt(4 * math.pi**2 + delta**2)
    u_zeta = u_delta * 4 * math.pi**2 / (4 * math.pi**2 + delta**2) ** 1.5
    omega_n = omega_d / math.sqrt(1.0 - zeta**2)
    c = mass * delta * omega_d / math.pi
    u_c_a = c * math.sqrt((u_delta / delta) ** 2 + (u_omega_d / omega_d) ** 2)
    [headline], _, budget = combine([Estimate("c", c, u_c_a, "N s/m", dof)], np.array([[u_c_a**2]]),
                                    _type_b(instruments, c, u_c_a, mass, mass_uncertainty, math.sqrt(s2)))
    u_c = headline.uncertainty
    checks = [
        adequacy.curvature(adequacy.quadratic_t(index, log_amplitude, envelope**2 / variances),
                           "the exponential decay (ln amplitude against half cycle)"),
        adequacy.noise_ratio(math.sqrt(s2), difference_noise(y), "the damped sinusoid"),
    ]
    peaks = (index - index[0]) % 2 == 0
    whole = int((index[peaks][-1] - index[0]) // 2)
    delta_n = float(math.log(abs(values[0]) / abs(values[peaks][-1])) / whole)
    c_ls = 2.0 * mass * sigma_ls
    u_c_ls = c_ls * math.sqrt((u_sigma_ls / sigma_ls) ** 2 + (mass_uncertainty / mass) ** 2)

    estimates = [headline]
    details = {
        "logarithmic_decrement": delta,
        "logarithmic_decrement_uncertainty": u_delta,
        "logarithmic_decrement_over_n_cycles": {"n": whole, "delta": delta_n},
        "zeta": zeta,
        "zeta_uncertainty": u_zeta,
        "zeta_small_damping": delta / (2 * math.pi),
        "c_small_damping_form": 2.0 * mass * omega_n * delta / (2 * math.pi),
        "omega_d_rad_s": omega_d,
        "omega_n_rad_s": omega_n,
        "omega_n_uncertainty_rad_s": u_omega_d,
        "mass_kg": mass,
        "extrema_used": int(values.size),
        "release_time_s": float(t[release]),
        "samples_rejected_as_dropouts": int(dropouts.sum() + (~inliers).sum()),
        "least_squares": {
            "c": c_ls, "uncertainty": u_c_ls,
            "zeta": sigma_ls / math.hypot(sigma_ls, fit.x[2]), "omega_d_rad_s": float(fit.x[2]),
            "offset_m": float(fit.x[4]), "drift_m_per_s": float(fit.x[5]),
            "residual_sd_m": math.sqrt(s2),
            "agrees_with_decrement": bool(abs(c - c_ls) <= 2.0 * math.hypot(u_c, u_c_ls)),
        },
        "uncertainty_budget": budget,
        "noise_sd_m": difference_noise(y),
        **adequacy.details(checks),
    }

    def draw(figure) -> None:
        title = f"{estimates[0].text()},  ζ = {zeta:.5f},  ω_n = {omega_n:.2f} rad/s"
        top, bottom = data_and_residual_axes(figure, title, source and str(source.path))
        tau_fine = np.linspace(0, tau[-1], 4000)
        top.plot(tau, free * 1e3, ".", ms=1.5, color="tab:blue", label="data, baseline removed")
        top.plot(tau_fine, (_model(fit.x, tau_fine) - fit.x[4] - fit.x[5] * tau_fine) * 1e3, "-", lw=0.7,
                 color="k", label=f"damped sinusoid, c = {c_ls:.5g} ± {u_c_ls:.1e} N s/m")
        envelope = np.exp(coef[0] + coef[1] * (tau_fine - period_coef[0]) / period_coef[1]) * 1e3
        top.plot(tau_fine, envelope, "--", color="tab:red", lw=1, label=f"decrement δ = {delta:.5f} ± {u_delta:.1e}")
        top.plot(tau_fine, -envelope, "--", color="tab:red", lw=1)
        top.plot(times, values * 1e3, "o", ms=3, mfc="none", color="tab:red", label="extrema (sub-sample)")
        top.set_ylabel("displacement [mm]")
        top.legend(loc="upper right", fontsize=8)
        bottom.plot(tau, (y - _model(fit.x, tau)) * 1e6, ".", ms=1.5, color="k")
        bottom.set_ylabel("residual [µm]")
        bottom.set_xlabel("time after release [s]")

    return FitResult(
        kind="damping",
        method="free vibration, logarithmic decrement (exact zeta), cross-checked by a damped-sinusoid fit",
        estimates=estimates,
        details=details,
        **source_fields(source),
        draw=draw,
    )


def damping_from_table(table: BenchTable, mass: float, mass_uncertainty: float = 0.0,
                       instruments: Instruments = Instruments()) -> FitResult:
    """Fit a free-vibration file (columns time, displacement) for a vibrating ``mass`` [kg]."""
    t = table.require_increasing("time", "s")
    x = table.get("displacement", "m")
    return fit_damping(t, x, mass, mass_uncertainty, instruments, source=table)
