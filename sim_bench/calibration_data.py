"""Synthetic bench calibration data with known truth, as the bench instruments write it.

Each generator draws one data set from true values with realistic imperfections:
sensor noise, offsets, slow drift and a few outliers. The CSV headers carry the units
(``displacement_mm,force_N``) so the files read like the real instruments' exports.
Defaults are the paper's Table 2 prototype (k = 62 N/m, c = 0.0156 N s/m, mu = 0.2293)
and the bench coil of :mod:`sim_bench.coil`.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim_bench.coil import AxialMagnet, CoilDrive, SolenoidGeometry
from sim_bench.params import ModelParams

FRICTION_FORMS = ("angle", "base", "slope")


@dataclass
class BenchData:
    """A generated data set: CSV ``header`` (unit-suffixed), ``rows``, and the ``truth`` [SI]."""

    header: list[str]
    rows: np.ndarray
    truth: dict[str, float]
    notes: list[str] = field(default_factory=list)

    def write_csv(self, path: str | Path) -> Path:
        """Write as CSV: '# ' note lines, the header, one row per sample."""
        path = Path(path)
        with path.open("w", newline="", encoding="utf-8") as stream:
            for note in self.notes:
                stream.write(f"# {note}\n")
            writer = csv.writer(stream)
            writer.writerow(self.header)
            writer.writerows([[f"{v:.10g}" for v in row] for row in self.rows])
        return path


def spring_data(rng: np.random.Generator, stiffness: float = ModelParams().k, contact_offset: float | None = None,
                travel: float | None = None, points_per_branch: int = 300, noise: float | None = None,
                hysteresis_force: float | None = None, outliers: int = 3, nonlinearity: float = 0.0) -> BenchData:
    """Force-deflection test: load to ``travel`` [m] and unload at constant speed.

    Before ``contact_offset`` [m] (default 0.2 mm for a spring, 0.03 mm for a stiff
    constraint) the rod does not touch (force zero); above 80 % of the
    travel the part stiffens (coil bind, constraint bottoming out). Friction in the fixture
    shifts loading up and unloading down by ``hysteresis_force`` [N]; the load cell drifts
    and has white noise and a few spikes. ``nonlinearity`` b makes the part progressive
    over its whole travel, F = k e (1 + b e / e_max) for engagement e (stiffness k at
    contact, k (1 + 2 b) at full travel): not one stiffness, which the fit must say.
    Truth: stiffness [N/m] (at contact) and contact offset [m].
    """
    if contact_offset is None:
        contact_offset = 0.2e-3 if stiffness < 1e3 else 0.03e-3
    if travel is None:
        travel = contact_offset + 0.5 / stiffness if stiffness < 1e3 else contact_offset + 3.0 / stiffness
    peak_force = stiffness * (travel - contact_offset)
    noise = 2e-3 * peak_force if noise is None else noise
    hysteresis_force = 0.01 * peak_force if hysteresis_force is None else hysteresis_force
    up = np.linspace(0.0, travel, points_per_branch)
    x = np.concatenate([up, up[-2::-1]])
    direction = np.concatenate([np.ones(points_per_branch), -np.ones(points_per_branch - 1)])
    speed = travel / 60.0  # one minute per branch
    t = np.arange(x.size) * (travel / (points_per_branch - 1)) / speed
    engaged = np.clip(x - contact_offset, 0.0, None)
    bend_start = contact_offset + 0.8 * (travel - contact_offset)
    stiffening = 4.0 * stiffness / (travel - contact_offset) * np.clip(x - bend_start, 0.0, None) ** 2
    seated = np.tanh(engaged / (0.005 * (travel - contact_offset)))
    progressive = nonlinearity * stiffness * engaged**2 / (travel - contact_offset)
    force = stiffness * engaged + progressive + stiffening + direction * hysteresis_force * seated
    force += 0.5 * noise * t / t[-1] + rng.normal(0.0, noise, x.size)
    spike_rows = rng.choice(np.arange(5, x.size - 5), size=outliers, replace=False)
    force[spike_rows] += rng.choice([-1.0, 1.0], outliers) * 25.0 * noise
    x_read = x + rng.normal(0.0, 1e-7, x.size)
    return BenchData(
        header=["time_s", "displacement_mm", "force_N"],
        rows=np.column_stack([t, x_read * 1e3, force]),
        truth={"stiffness": stiffness, "contact_offset": contact_offset},
        notes=["static force-deflection test, loading then unloading"],
    )


def damping_data(rng: np.random.Generator, damping: float = ModelParams().c, stiffness: float = ModelParams().k,
                 mass: float = 5.0e-3, amplitude: float = 2.0e-3, sample_rate: float = 1000.0,
                 duration: float = 3.0, hold: float = 0.2, noise: float = 3e-6, outliers: int = 4,
                 dry_friction: float = 0.0) -> BenchData:
    """Free vibration of a block of ``mass`` [kg] on the spring, seen by a laser sensor.

    The block is held at ``amplitude`` [m] for ``hold`` [s], then released. The sensor
    reads a stand-off (offset) that drifts slowly, with white noise and dropout spikes.
    ``dry_friction`` [N] adds a Coulomb force against the motion (the block rubbing on
    its guide): the amplitude then falls by 2 F/k every half cycle besides the
    exponential decay, and the block sticks once the spring cannot overcome F. The
    motion is exact (each half cycle is a damped cosine about the shifted equilibrium).
    Truth: damping c [N s/m], stiffness [N/m], mass [kg], zeta, omega_n.
    """
    omega_n = math.sqrt(stiffness / mass)
    zeta = damping / (2.0 * math.sqrt(stiffness * mass))
    omega_d = omega_n * math.sqrt(1.0 - zeta**2)
    t = np.arange(0.0, duration, 1.0 / sample_rate)
    tau = np.clip(t - hold, 0.0, None)
    x = free_vibration(tau, amplitude, zeta * omega_n, omega_d, dry_friction / stiffness)
    stand_off = 30e-3 + rng.uniform(-1e-3, 1e-3)
    drift = rng.normal(0.0, 10e-6)  # m/s, thermal
    reading = stand_off + drift * t + x + rng.normal(0.0, noise, t.size)
    spike_rows = rng.choice(np.arange(t.size), size=outliers, replace=False)
    reading[spike_rows] += rng.choice([-1.0, 1.0], outliers) * rng.uniform(0.2, 1.0, outliers) * amplitude
    return BenchData(
        header=["time_s", "displacement_mm"],
        rows=np.column_stack([t, reading * 1e3]),
        truth={"damping": damping, "stiffness": stiffness, "mass": mass, "zeta": zeta, "omega_n": omega_n},
        notes=[f"free vibration, vibrating mass {mass * 1e3:g} g, laser displacement sensor"],
    )


def free_vibration(tau: np.ndarray, amplitude: float, sigma: float, omega_d: float, shift: float) -> np.ndarray:
    """Displacement after release from ``amplitude`` at rest: viscous decay ``sigma`` [1/s],
    damped frequency ``omega_d``, Coulomb friction shifting the equilibrium by ``shift``
    [m] against the motion in each half cycle; the block stops where |x| <= shift."""
    half = math.pi / omega_d
    x = np.empty_like(tau)
    start, turn = amplitude, 0
    while True:
        sel = (tau >= turn * half) & (tau < (turn + 1) * half)
        if abs(start) <= shift:
            x[tau >= turn * half] = start
            return x
        centre = math.copysign(shift, start)
        u = tau[sel] - turn * half
        x[sel] = centre + (start - centre) * np.exp(-sigma * u) * (np.cos(omega_d * u) + sigma / omega_d * np.sin(omega_d * u))
        start = centre - (start - centre) * math.exp(-sigma * half)
        turn += 1
        if turn * half > tau.max():
            return x


def friction_data(rng: np.random.Generator, friction: float = ModelParams().mu, trials: int = 10,
                  form: str = "angle", spread: float = 0.006, outlier_probability: float = 0.3) -> BenchData:
    """Tilt test: the angle at which the capsule starts to slide, one row per trial.

    The friction coefficient scatters from trial to trial by ``spread`` (surface and
    placement); the inclinometer reads to about 0.1 deg, a ruler to 0.5 mm. With
    probability ``outlier_probability`` one trial slipped early (a jolt). ``form`` picks
    the columns: 'angle' (angle_deg), 'base' (height_mm, base_mm), 'slope'
    (height_mm, slope_mm). Truth: friction (the mean coefficient).
    """
    if form not in FRICTION_FORMS:
        raise ValueError(f"form must be one of {', '.join(FRICTION_FORMS)}, got {form!r}")
    mu = friction + rng.normal(0.0, spread, trials)
    if rng.random() < outlier_probability:
        mu[rng.integers(trials)] *= 0.7
    theta = np.arctan(mu)
    if form == "angle":
        return BenchData(["angle_deg"], np.degrees(theta + rng.normal(0.0, 0.1 * math.pi / 180, trials))[:, None],
                         {"friction": friction}, ["tilt test, angle at the onset of sliding"])
    if form == "base":
        base = np.full(trials, 300e-3)
        height = base * np.tan(theta) + rng.normal(0.0, 0.5e-3, trials)
        return BenchData(["height_mm", "base_mm"], np.column_stack([height, base]) * 1e3,
                         {"friction": friction}, ["tilt test, height over horizontal base"])
    slope = np.full(trials, 400e-3)
    height = slope * np.sin(theta) + rng.normal(0.0, 0.5e-3, trials)
    return BenchData(["height_mm", "slope_mm"], np.column_stack([height, slope]) * 1e3,
                     {"friction": friction}, ["tilt test, height over slope length"])


def coil_data(rng: np.random.Generator, moment: float = AxialMagnet().moment, axial_offset: float = 8.0e-3,
              geometry: SolenoidGeometry = SolenoidGeometry(), magnet_length: float = AxialMagnet().length,
              positions: np.ndarray | None = None, currents: np.ndarray | None = None,
              resistance: float = 11.2, tare: float = 25.31e-3, noise: float = 0.2e-6,
              drift: float = 0.5e-6, outliers: int = 1) -> BenchData:
    """Coil above the magnet on a lab balance: readings at each coil position and current.

    ``positions`` [m] are read from a datum ``axial_offset`` [m] short of the coil
    mid-plane. At each position the first reading is at 0 A (the zero), then one per
    current [A]. The balance (0.1 mg readability, ``noise`` [kg]) drifts by ``drift``
    [kg] over the run; one reading may be a misread. The coil voltage is logged too
    (resistance [ohm], warm winding). Truth: moment [A m^2], axial offset [m], resistance.
    """
    positions = np.arange(20e-3, 61e-3, 5e-3) if positions is None else np.asarray(positions)
    currents = np.array([0.0, 0.1, 0.2, 0.3, 0.4, 0.5]) if currents is None else np.asarray(currents)
    drive = CoilDrive(geometry=geometry, magnet=AxialMagnet(moment, magnet_length), axial_offset=axial_offset)
    p, i = (a.ravel() for a in np.meshgrid(positions, currents, indexing="ij"))
    lift = drive.force(p, i)
    reading = tare - lift / 9.81 + drift * np.linspace(0.0, 1.0, p.size) + rng.normal(0.0, noise, p.size)
    reading = np.round(reading * 1e7) / 1e7
    misread = rng.choice(np.flatnonzero(i > 0), size=outliers, replace=False)
    reading[misread] += rng.choice([-1.0, 1.0], outliers) * 30 * noise
    voltage = i * resistance + rng.normal(0.0, 2e-3, p.size) * (i > 0)
    return BenchData(
        header=["position_mm", "current_A", "mass_g", "voltage_V"],
        rows=np.column_stack([p * 1e3, i, reading * 1e3, voltage]),
        truth={"moment": moment, "axial_offset": axial_offset, "resistance": resistance},
        notes=["coil above the magnet on a balance; rows at 0 A are the zero reading",
               f"coil: inner radius {geometry.inner_radius * 1e3:g} mm, outer radius "
               f"{geometry.outer_radius * 1e3:g} mm, length {geometry.length * 1e3:g} mm, "
               f"{geometry.turns} turns; magnet length {magnet_length * 1e3:g} mm"],
    )


GENERATORS = {"spring": spring_data, "damping": damping_data, "friction": friction_data, "coil": coil_data}
KINDS = tuple(GENERATORS)


def generate(kind: str, seed: int | None = None, **options) -> BenchData:
    """One data set of ``kind`` (spring, damping, friction, coil) from ``seed``."""
    if kind not in GENERATORS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")
    return GENERATORS[kind](np.random.default_rng(seed), **options)
