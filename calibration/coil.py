"""Coil force from balance readings: the magnet's moment and the axial offset of the datum.

The coil is held above the magnet, which sits on a lab balance; at each coil position
the balance is read at 0 A (the zero) and at several currents. The pull is
F = g (m_zero - m_reading), with the zero interpolated in row order between the zero
readings around each row (the balance drifts). The analytic on-axis model of
:mod:`sim_bench.coil` (thick solenoid of the given radii, length and turns acting on an
axially magnetised cylinder) is fitted with the magnet's moment and the axial offset
(coil mid-plane to the position datum) free: robustly first, then by generalised least
squares on the readings within 5 robust sigmas (readings that share a zero reading share
its noise), whose covariance gives the uncertainties, combined with the declared balance
resolution and accuracy, ammeter accuracy and position-scale resolution (type B,
:mod:`calibration.budget`); the moment, the offset and the pull per ampere at the magnet
are correlated, and the correlation coefficients are stored. The coil
resistance is fitted from a voltage column when one is logged, else taken as given.

A balance reading is any finite mass within +-10 kg: a tared balance reads zero and
negative masses (the magnet lifted), and only differences from the zero readings count.
Model check: the signs of the residuals (whitened for the shared zeros), in the order the
readings were taken, must not run in long stretches (:func:`calibration.adequacy.runs`).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy.linalg import cholesky, solve_triangular
from scipy.optimize import least_squares

from calibration import adequacy, quantities
from calibration.budget import Instruments, accuracy_u, combine, label, reading_term, resolution_u, systematic_term
from calibration.errors import CalibrationError
from calibration.quantities import Range
from calibration.result import Estimate, FitResult, data_and_residual_axes, source_fields
from calibration.robust import robust_sigma
from calibration.table import BenchTable
from sim_bench.coil import AxialMagnet, CoilDrive, SolenoidGeometry
from sim_bench.params import ModelParams

MIN_READINGS = 6
MIN_POSITIONS = 3
ZERO_CURRENT = 1e-6
"""Readings with |current| below this [A] are zero readings."""

GEOMETRY_NAMES = {
    "coil_inner_radius": ("inner_radius", "m"),
    "coil_outer_radius": ("outer_radius", "m"),
    "coil_length": ("length", "m"),
    "coil_turns": ("turns", "1"),
}
"""Calibration value name -> (SolenoidGeometry field, unit)."""

FORCE = Range(0.0)
"""A wanted pull [N]: finite and >= 0."""
VOLTAGE = Range(0.0)
"""A supply voltage [V]: finite and >= 0."""
BALANCE_READING = Range(-10.0, 10.0)
"""A balance reading [kg]: finite, within +-10 kg (a tared balance reads negative masses)."""


def zero_corrected_lift(current: np.ndarray, mass: np.ndarray, g: float, where: str = "") -> tuple[np.ndarray, np.ndarray]:
    """Pull [N] of each reading, g (interpolated zero reading - reading) [kg], and the tare weights.

    The second array W (rows x zero readings) gives each row's tare as W @ zeros; the
    pulls' noise covariance is then proportional to W W^T + I (readings share zeros).
    """
    zero = np.abs(current) < ZERO_CURRENT
    if not zero.any():
        raise CalibrationError(f"{where}no zero reading (a row at 0 A) to tare the balance")
    rows = np.arange(current.size)
    weights = np.column_stack([np.interp(rows, rows[zero], column) for column in np.eye(int(zero.sum()))])
    return g * (weights @ mass[zero] - mass), weights


def drive_from_values(values: dict[str, float]) -> CoilDrive:
    """A :class:`CoilDrive` from calibration values (names as in a calibration file, SI).

    Missing names keep the nominal bench coil of :mod:`sim_bench.coil`.
    """
    nominal = CoilDrive()
    geometry = nominal.geometry
    for name, (attribute, _) in GEOMETRY_NAMES.items():
        if name in values:
            value = values[name]
            geometry = replace(geometry, **{attribute: int(round(value)) if attribute == "turns" else value})
    magnet = AxialMagnet(moment=values.get("coil_moment", nominal.magnet.moment),
                         length=values.get("magnet_length", nominal.magnet.length))
    return CoilDrive(geometry=geometry, magnet=magnet, axial_offset=values.get("coil_axial_offset", 0.0),
                     resistance=values.get("coil_resistance"), inductance=values.get("coil_inductance"),
                     amplifier_drop=values.get("amplifier_drop", 0.0))


def check_drive(drive: CoilDrive) -> CoilDrive:
    """``drive`` when its resistance, inductance, moment, amplifier drop and winding are
    physically possible; :class:`CalibrationError` names the first that is not."""
    values = {
        "coil_resistance": drive.coil_resistance, "coil_inductance": drive.coil_inductance,
        "coil_moment": drive.magnet.moment, "magnet_length": drive.magnet.length,
        "coil_axial_offset": drive.axial_offset, "amplifier_drop": drive.amplifier_drop,
    }
    values.update({name: getattr(drive.geometry, attribute) for name, (attribute, _) in GEOMETRY_NAMES.items()})
    for name, value in values.items():
        quantities.check(name, value, "coil drive: ")
    return drive


def supply_voltage(drive: CoilDrive, force_N: float, position_m: float, **options) -> float:
    """:meth:`CoilDrive.voltage_for_force` [V] for a finite ``force_N`` >= 0 N at a finite
    ``position_m`` [m], refused unless the voltage is finite and >= 0 V."""
    if not FORCE.contains(force_N):
        raise CalibrationError(f"force {force_N * 1e3:g} mN is outside the allowed range: a finite force >= 0 mN")
    quantities.check("coil_magnet_position", position_m)
    voltage = float(drive.voltage_for_force(force_N, position_m, **options))
    if not VOLTAGE.contains(voltage):
        raise CalibrationError(
            f"force {force_N * 1e3:g} mN at {position_m * 1e3:g} mm needs {voltage:g} V by the coil calibration, "
            f"outside the allowed supply voltage range {VOLTAGE.text('V')} (check coil_resistance, coil_inductance, "
            f"coil_moment and amplifier_drop)"
        )
    return voltage


def _force_per_amp(unit: CoilDrive, q: np.ndarray, position: float) -> tuple[float, np.ndarray]:
    """Pull per ampere [N/A] at ``position`` for fitted (moment, offset) and its gradient in them."""
    value = float(q[0] * unit.force_per_amp(position + q[1]))
    step = 1e-7
    slope = float(q[0] * (unit.force_per_amp(position + q[1] + step) - unit.force_per_amp(position + q[1] - step))
                  / (2 * step))
    return value, np.array([value / q[0], slope])


def _type_b(instruments: Instruments, covariance_a: np.ndarray, values: np.ndarray, residual_sd: float,
            g: float, force_slope_rms: float) -> list:
    """Budget terms of (moment, offset[, pull per ampere]) from the declared instruments.

    A balance's resolution and a position scale's are per-reading errors; a balance's
    accuracy scales every pull (moment and pull per ampere by the same fraction, the
    offset not at all), an ammeter's scales every current (the same, opposite sign).
    """
    terms = []
    scale = np.array([values[0], 0.0, *values[2:]])
    if instruments.mass_resolution:
        terms.append(reading_term(label("balance resolution", instruments.mass_resolution * 1e3, "g", "resolution"),
                                  covariance_a, g * resolution_u(instruments.mass_resolution), residual_sd))
    if instruments.position_resolution:
        terms.append(reading_term(label("position resolution", instruments.position_resolution * 1e3, "mm",
                                        "resolution"),
                                  covariance_a, force_slope_rms * resolution_u(instruments.position_resolution),
                                  residual_sd))
    if instruments.mass_accuracy:
        terms.append(systematic_term(label("balance accuracy", instruments.mass_accuracy * 100, "%", "accuracy"),
                                     scale * accuracy_u(instruments.mass_accuracy)))
    if instruments.current_accuracy:
        terms.append(systematic_term(label("ammeter accuracy", instruments.current_accuracy * 100, "%", "accuracy"),
                                     -scale * accuracy_u(instruments.current_accuracy)))
    return terms


def fit_coil(position: np.ndarray, current: np.ndarray, mass: np.ndarray, geometry: SolenoidGeometry = SolenoidGeometry(),
             magnet_length: float = AxialMagnet().length, voltage: np.ndarray | None = None,
             resistance: float | None = None, inductance: float | None = None,
             magnet_position: float | None = None, amplifier_drop: float | None = None, g: float = ModelParams().g,
             instruments: Instruments = Instruments(), source: BenchTable | None = None) -> FitResult:
    """Moment [A m^2] and axial offset [m] from positions [m], currents [A], balance readings [kg].

    ``voltage`` [V] per reading gives the measured coil resistance; else ``resistance``
    [ohm] as given, else the winding's estimate. ``inductance`` [H] defaults to Wheeler's
    formula. ``magnet_position`` [m] (same datum as ``position``) is where the magnet sits
    in the capsule on the bench, ``amplifier_drop`` [V] what the power amplifier loses
    between supply and coil; both are stored for the rig. ``instruments`` declares the
    balance, ammeter and position scale's type-B figures.
    """
    where = f"{source.path}: " if source else ""
    p, i, m = (np.asarray(a, dtype=float) for a in (position, current, mass))
    outside = np.flatnonzero(~((m >= BALANCE_READING.low) & (m <= BALANCE_READING.high)))
    if outside.size:
        raise CalibrationError(f"{where}balance reading {m[outside[0]] * 1e3:g} g (reading {outside[0] + 1}) is outside "
                               f"the allowed range {BALANCE_READING.text('kg')}")
    lift, tare_weights = zero_corrected_lift(i, m, g, where)
    on = np.abs(i) >= ZERO_CURRENT
    if on.sum() < MIN_READINGS:
        raise CalibrationError(f"{where}{int(on.sum())} readings with current, at least {MIN_READINGS} are needed")
    if np.unique(np.round(p[on], 9)).size < MIN_POSITIONS:
        raise CalibrationError(f"{where}readings at {np.unique(p[on]).size} coil positions, at least {MIN_POSITIONS} are needed")
    p_on, i_on, f_on = p[on], i[on], lift[on]
    unit = CoilDrive(geometry=geometry, magnet=AxialMagnet(1.0, magnet_length))

    def residual(q: np.ndarray, sel=slice(None)) -> np.ndarray:
        return q[0] * unit.force(p_on[sel] + q[1], i_on[sel]) - f_on[sel]

    # start from the best offset on a grid that puts the nearest reading 1 to 150 mm
    # from the mid-plane, on either side, whatever the datum of the positions
    distances = np.linspace(1e-3, 0.15, 150)
    offsets = np.concatenate([distances - p_on.min(), -distances - p_on.max()])
    starts = []
    for offset in offsets:
        h = unit.force(p_on + offset, i_on)
        moment = float(h @ f_on / (h @ h)) if h @ h > 0 else 0.0
        starts.append((float(((moment * h - f_on) ** 2).sum()), moment, offset))
    _, m0, z0 = min(starts)
    scale_f = robust_sigma(f_on - m0 * unit.force(p_on + z0, i_on)) or 1e-6
    robust = least_squares(residual, [m0, z0], loss="soft_l1", f_scale=3 * scale_f, x_scale=[abs(m0) or 1.0, 1e-3])
    inliers = np.abs(residual(robust.x)) <= 5.0 * max(robust_sigma(residual(robust.x)), 1e-12)
    # generalised least squares: whiten with the covariance of readings that share zeros
    shared = tare_weights[on][inliers]
    whitening = cholesky(shared @ shared.T + np.eye(shared.shape[0]), lower=True)
    fit = least_squares(lambda q: solve_triangular(whitening, residual(q, inliers), lower=True), robust.x,
                        x_scale=[abs(robust.x[0]) or 1.0, 1e-3])
    dof = int(inliers.sum()) - 2
    if not fit.success or dof < 2:
        raise CalibrationError(f"{where}the coil-force fit did not converge ({fit.message})")
    s2 = 2.0 * fit.cost / dof
    try:
        covariance = np.linalg.inv(fit.jac.T @ fit.jac) * s2
    except np.linalg.LinAlgError as exc:
        raise CalibrationError(f"{where}the moment and the axial offset cannot both be fitted from these readings") from exc
    moment, offset = (float(v) for v in fit.x)
    u_moment, u_offset = (float(math.sqrt(v)) for v in np.diag(covariance))
    type_a_moment, type_a_offset = u_moment, u_offset
    if not (math.isfinite(u_moment) and math.isfinite(u_offset)):
        raise CalibrationError(f"{where}the coil-force fit did not converge (the covariance is singular)")
    if abs(moment) < 5.0 * u_moment:
        raise CalibrationError(
            f"{where}the readings show no coil force (moment {moment:.3g} ± {u_moment:.2g} A m^2): "
            f"is the coil connected, are the currents in A?"
        )
    if u_offset > 0.05:
        raise CalibrationError(f"{where}the coil-force fit did not converge (axial offset undetermined, "
                               f"{offset * 1e3:.3g} ± {u_offset * 1e3:.3g} mm)")
    f_fit = fit.x[0] * unit.force(p_on + fit.x[1], i_on)
    r2 = 1.0 - float(((f_on - f_fit)[inliers] ** 2).sum() / ((f_on[inliers] - f_on[inliers].mean()) ** 2).sum())

    joint = [Estimate("coil_moment", moment, u_moment, "A m^2", dof),
             Estimate("coil_axial_offset", offset, u_offset, "m", dof)]
    jacobian = np.eye(2)
    if magnet_position is not None:
        per_amp, gradient = _force_per_amp(unit, fit.x, magnet_position)
        joint.append(Estimate("coil_force_per_amp", per_amp, float(math.sqrt(gradient @ covariance @ gradient)), "N/A",
                              dof, method="coil model at the magnet position, moment-offset covariance propagated"))
        jacobian = np.vstack([jacobian, gradient])
    step = 1e-6
    slope = fit.x[0] * (unit.force(p_on + fit.x[1] + step, i_on) - unit.force(p_on + fit.x[1] - step, i_on)) / (2 * step)
    covariance_a = jacobian @ covariance @ jacobian.T
    terms = _type_b(instruments, covariance_a, np.array([e.value for e in joint]), math.sqrt(s2), g,
                    float(np.sqrt(np.mean(slope[inliers] ** 2))))
    joint, correlations, budget = combine(joint, covariance_a, terms)
    u_moment, u_offset = joint[0].uncertainty, joint[1].uncertainty
    estimates = joint[:2]
    if voltage is not None:
        v_on = np.asarray(voltage, dtype=float)[on]
        r_fit = float(v_on @ i_on / (i_on @ i_on))
        scatter = v_on - r_fit * i_on
        u_r = float(math.sqrt((scatter @ scatter) / (i_on.size - 1) / (i_on @ i_on)))
        resistance_method = "fitted from the logged coil voltage (V = R I through the origin)"
        estimates.append(Estimate("coil_resistance", r_fit, u_r, "ohm", i_on.size - 1, resistance_method))
    elif resistance is not None:
        resistance_method = "given (measured)"
        estimates.append(Estimate("coil_resistance", resistance, 0.0, "ohm", method=resistance_method))
    else:
        resistance_method = "estimated from the wire length (26 AWG copper at 20 degC), 10 %"
        estimates.append(Estimate("coil_resistance", geometry.resistance, 0.1 * geometry.resistance, "ohm",
                                  method=resistance_method))
    wheeler = inductance is None
    inductance_method = "Wheeler's multilayer formula, 10 %" if wheeler else "given (measured)"
    estimates.append(Estimate("coil_inductance", geometry.inductance if wheeler else inductance,
                              0.1 * geometry.inductance if wheeler else 0.0, "H", method=inductance_method))
    for name, (attribute, unit_name) in GEOMETRY_NAMES.items():
        estimates.append(Estimate(name, float(getattr(geometry, attribute)), 0.0, unit_name,
                                  method="given (winding geometry)"))
    estimates.append(Estimate("magnet_length", magnet_length, 0.0, "m", method="given (magnet geometry)"))
    if magnet_position is not None:
        estimates.append(Estimate("coil_magnet_position", magnet_position, 0.0, "m",
                                  method="given (magnet position on the bench, balance datum)"))
        estimates.append(joint[2])
    if amplifier_drop is not None:
        estimates.append(Estimate("amplifier_drop", amplifier_drop, 0.0, "V",
                                  method="given (supply minus coil voltage at the drive current)"))

    drive = drive_from_values({e.name: e.value for e in estimates})
    details: dict = {
        "readings": int(on.sum()),
        "readings_rejected": int((~inliers).sum()),
        "zero_readings": int((~on).sum()),
        "balance_noise_sd_N": math.sqrt(s2),
        "r_squared": r2,
        "time_constant_s": drive.time_constant,
        "correlation_moment_offset": correlations.get(("coil_moment", "coil_axial_offset"), 0.0),
        "correlation_moment_offset_type_a": float(covariance[0, 1] / (type_a_moment * type_a_offset)),
        "uncertainty_budget": budget,
        **adequacy.details([adequacy.runs(fit.fun, "the coil-force model (readings in file order)")]),
    }

    def draw(figure) -> None:
        title = (f"{estimates[0].text()},  axial offset = {offset * 1e3:.3f} ± {u_offset * 1e3:.3f} mm"
                 f",  R² = {r2:.5f}")
        top, bottom = data_and_residual_axes(figure, title, source and str(source.path))
        grid = np.linspace(p_on.min(), p_on.max(), 300)
        for n, level in enumerate(np.unique(np.round(i_on, 6))):
            sel = np.isclose(i_on, level)
            colour = f"C{n % 10}"
            top.plot(p_on[sel] * 1e3, f_on[sel] * 1e3, "o", ms=4, color=colour, label=f"{level * 1e3:g} mA")
            top.plot(grid * 1e3, drive.force(grid, level) * 1e3, "-", lw=1, color=colour)
            bottom.plot(p_on[sel] * 1e3, (f_on - f_fit)[sel] * 1e3, "o", ms=3, color=colour)
        if (~inliers).any():
            top.plot(p_on[~inliers] * 1e3, f_on[~inliers] * 1e3, "x", ms=9, color="tab:red", label="rejected")
        if magnet_position is not None:
            top.axvline(magnet_position * 1e3, color="0.3", ls=":", label="magnet on the bench")
        top.set_ylabel("pull on the magnet [mN]")
        top.legend(loc="upper right", fontsize=8, ncols=2)
        bottom.set_ylabel("residual [mN]")
        bottom.set_xlabel("coil position [mm]")

    return FitResult(
        kind="coil",
        method="balance readings, analytic thick-solenoid on-axis model (moment and axial offset fitted)",
        estimates=estimates,
        details=details,
        **source_fields(source),
        draw=draw,
        correlations=correlations,
    )


def lead_polarity(table: BenchTable) -> np.ndarray:
    """+1 or -1 per row from the bookkeeping column ``polarity`` (``+``: leads as wired,
    ``-``: leads swapped, the current reversed through the coil); all +1 without one."""
    label = table.label("polarity")
    if label is None:
        return np.ones(len(table))
    signs = {"+": 1.0, "-": -1.0}
    for row, cell in enumerate(label.values):
        if cell not in signs:
            raise CalibrationError(f"{table.path}: column '{label.header}' row {table.row_of(row)}: value {cell!r} "
                                   f"is not a lead polarity (allowed: + or -)")
    return np.array([signs[cell] for cell in label.values])


def coil_from_table(table: BenchTable, **options) -> FitResult:
    """Fit a balance file: columns position, current, mass (and optionally voltage, polarity).

    The current and voltage columns hold what the supply delivers (>= 0); a ``polarity``
    column of ``+``/``-`` says which rows had the coil's leads swapped, whose current and
    voltage the fit takes as negative (:func:`lead_polarity`).
    """
    position = table.get("position", "m")
    current = table.require("current", "A", lambda i: i >= 0,
                            "is not a drive current (must be >= 0 A: the supply drives the coil in one polarity; "
                            "mark swapped leads in a polarity column)")
    mass = table.require("mass", "kg", lambda m: (m >= BALANCE_READING.low) & (m <= BALANCE_READING.high),
                         f"is not a balance reading (allowed: {BALANCE_READING.text('kg')})")
    voltage = None
    if table.has("voltage"):
        voltage = table.require("voltage", "V", lambda v: (v >= 0) | (current < ZERO_CURRENT),
                                "is not the voltage of a driven coil (must be >= 0 V where the current is > 0 A)")
    polarity = lead_polarity(table)
    return fit_coil(position, polarity * current, mass, voltage=None if voltage is None else polarity * voltage,
                    source=table, **options)
