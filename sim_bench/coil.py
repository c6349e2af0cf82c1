"""Coil physics: on-axis field of a thick solenoid, force on an axial magnet, RL drive.

Everything is SI (m, A, T, N, V, ohm, H, s). The axial coordinate ``position`` is the
distance along the coil axis from the coil's mid-plane to the magnet's centre; a
positive force pulls the magnet towards the coil's mid-plane (attraction, the
direction the bench coil pulls the T-shaped magnet when the current is on).

The bench coil (paper section 4.1) is 26 AWG copper wire, 912 turns. Its winding
geometry is not published; the defaults of :class:`SolenoidGeometry` are a layout
that holds 912 turns of 26 AWG (0.455 mm over the enamel) at a fill factor of about
0.8, and give the paper's operating forces (4-8 mN) for a few hundred milliamps at a
magnet 40 mm from the mid-plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

MU0 = 4e-7 * math.pi
"""Vacuum permeability [H/m] (the pre-2019 exact value; the 2019 value differs by 1e-10)."""

COPPER_RESISTIVITY_20C = 1.724e-8
"""Resistivity of annealed copper at 20 degC [ohm m]."""

AWG26_DIAMETER = 0.4049e-3
"""Bare diameter of 26 AWG wire [m]."""

NOMINAL_MAGNET_POSITION = 40.0e-3
"""Working distance of the magnet from the coil mid-plane on the bench [m]."""


def awg26_resistance_per_metre() -> float:
    """Resistance of 26 AWG copper wire at 20 degC [ohm/m] (about 0.134 ohm/m)."""
    return COPPER_RESISTIVITY_20C / (math.pi * AWG26_DIAMETER**2 / 4.0)


@dataclass(frozen=True)
class SolenoidGeometry:
    """A thick (multilayer) solenoid with a uniform winding.

    inner_radius, outer_radius, length [m]; turns [-]; wire_diameter [m] (bare copper,
    used for the resistance estimate).
    """

    inner_radius: float = 6.0e-3
    outer_radius: float = 22.0e-3
    length: float = 15.0e-3
    turns: int = 912
    wire_diameter: float = AWG26_DIAMETER

    def __post_init__(self) -> None:
        if not 0 <= self.inner_radius < self.outer_radius:
            raise ValueError(
                f"coil radii must satisfy 0 <= inner_radius < outer_radius, got "
                f"inner_radius={self.inner_radius} m, outer_radius={self.outer_radius} m"
            )
        if self.length <= 0:
            raise ValueError(f"coil length must be > 0 m, got {self.length} m")
        if self.turns < 1:
            raise ValueError(f"coil turns must be >= 1, got {self.turns}")
        if self.wire_diameter <= 0:
            raise ValueError(f"wire diameter must be > 0 m, got {self.wire_diameter} m")

    @property
    def mean_radius(self) -> float:
        """Mean winding radius [m]."""
        return 0.5 * (self.inner_radius + self.outer_radius)

    @property
    def wire_length(self) -> float:
        """Length of wire in the winding [m] (turns times the mean turn length)."""
        return self.turns * 2.0 * math.pi * self.mean_radius

    @property
    def resistance(self) -> float:
        """DC resistance of the winding at 20 degC [ohm]."""
        area = math.pi * self.wire_diameter**2 / 4.0
        return COPPER_RESISTIVITY_20C * self.wire_length / area

    @property
    def inductance(self) -> float:
        """Self-inductance by Wheeler's multilayer formula [H] (a few percent accurate).

        L = 31.6e-6 N^2 a^2 / (6 a + 9 l + 10 d), a mean radius, l length, d winding depth [m].
        """
        a = self.mean_radius
        depth = self.outer_radius - self.inner_radius
        return 31.6e-6 * self.turns**2 * a**2 / (6.0 * a + 9.0 * self.length + 10.0 * depth)

    def field_per_amp(self, position: np.ndarray | float) -> np.ndarray:
        """On-axis axial flux density per ampere, B(z)/I [T/A], z from the mid-plane [m].

        Closed form of the Biot-Savart integral over the winding cross-section:
        B = mu0 J / 2 [F(z + l/2) - F(z - l/2)], F(u) = u ln((r2 + sqrt(r2^2 + u^2)) /
        (r1 + sqrt(r1^2 + u^2))), J = N I / ((r2 - r1) l).
        """
        z = np.asarray(position, dtype=float)
        return self._density_per_amp() * (self._f(z + self.length / 2) - self._f(z - self.length / 2))

    def gradient_per_amp(self, position: np.ndarray | float) -> np.ndarray:
        """On-axis dB/dz per ampere [T/(m A)] at z from the mid-plane [m]."""
        z = np.asarray(position, dtype=float)
        return self._density_per_amp() * (self._df(z + self.length / 2) - self._df(z - self.length / 2))

    def _density_per_amp(self) -> float:
        return MU0 * self.turns / (2.0 * (self.outer_radius - self.inner_radius) * self.length)

    def _f(self, u: np.ndarray) -> np.ndarray:
        r1, r2 = self.inner_radius, self.outer_radius
        return u * np.log((r2 + np.hypot(r2, u)) / (r1 + np.hypot(r1, u)))

    def _df(self, u: np.ndarray) -> np.ndarray:
        r1, r2 = self.inner_radius, self.outer_radius
        s1, s2 = np.hypot(r1, u), np.hypot(r2, u)
        return np.log((r2 + s2) / (r1 + s1)) + u * u * (1.0 / (s2 * (r2 + s2)) - 1.0 / (s1 * (r1 + s1)))


@dataclass(frozen=True)
class AxialMagnet:
    """An axially magnetised cylinder on the coil axis, moment aligned with the axis.

    moment [A m^2] (positive when aligned so that the coil attracts it); length [m] of
    the magnetised body (0 for a point dipole).
    """

    moment: float = 0.24
    length: float = 5.0e-3

    def __post_init__(self) -> None:
        if self.length < 0:
            raise ValueError(f"magnet length must be >= 0 m, got {self.length} m")


def pull_per_amp(geometry: SolenoidGeometry, magnet: AxialMagnet, position: np.ndarray | float) -> np.ndarray:
    """Force per ampere pulling the magnet towards the coil mid-plane [N/A].

    A uniformly magnetised cylinder of length Lm on the axis feels
    F = (m / Lm) [B(z + Lm/2) - B(z - Lm/2)] along +z (the magnetic-charge model with the
    on-axis field on both end faces), i.e. m times dB/dz averaged over its length; for
    Lm = 0 this is the dipole force m dB/dz. The pull is that force towards z = 0.
    """
    z = np.asarray(position, dtype=float)
    if magnet.length == 0:
        axial = magnet.moment * geometry.gradient_per_amp(z)
    else:
        half = magnet.length / 2
        axial = magnet.moment / magnet.length * (geometry.field_per_amp(z + half) - geometry.field_per_amp(z - half))
    return -np.sign(np.where(z == 0, 1.0, z)) * axial


def rl_current(time: np.ndarray | float, voltage: float, resistance: float, inductance: float,
               initial_current: float = 0.0) -> np.ndarray:
    """Current [A] at ``time`` [s] after a voltage step to ``voltage`` [V] across R [ohm], L [H].

    i(t) = V/R + (i0 - V/R) exp(-t R / L).
    """
    t = np.asarray(time, dtype=float)
    final = voltage / resistance
    return final + (initial_current - final) * np.exp(-t * resistance / inductance)


def on_phase_current_factor(resistance: float, inductance: float, on_time: float,
                            period: float | None = None) -> float:
    """Mean current over the on-phase as a fraction of the final current V/R [-].

    With ``period`` None the current starts from zero at each switch-on (the off-phase
    is long against L/R). With ``period`` [s] the square-wave drive is in periodic steady
    state: the current starts from what is left after the off-phase of length
    period - on_time, in which the winding discharges through the amplifier (0 V).
    """
    if on_time <= 0:
        raise ValueError(f"on_time must be > 0 s, got {on_time} s")
    tau = inductance / resistance
    on = on_time / tau
    start = 0.0
    if period is not None:
        if period <= on_time:
            raise ValueError(f"period must exceed on_time {on_time} s, got {period} s")
        off = (period - on_time) / tau
        # i_on_end = 1 + (start - 1) exp(-on) ; start = i_on_end exp(-off)  ->  solve for start
        start = math.exp(-off) * (math.expm1(-on) / math.expm1(-(on + off)) if on + off > 0 else 1.0)
    if on == 0.0:
        return start
    # mean of 1 + (start - 1) exp(-t/tau) over [0, on_time]
    return 1.0 + (start - 1.0) * -math.expm1(-on) / on


@dataclass(frozen=True)
class CoilDrive:
    """The bench coil driving the capsule magnet: geometry, magnet, electrical values.

    ``axial_offset`` [m] is added to every position before the field is evaluated (the
    distance from the position datum to the coil mid-plane, as found by calibration).
    ``resistance`` [ohm] and ``inductance`` [H] default to the geometry's estimates.
    ``amplifier_drop`` [V] is the supply voltage the power amplifier loses at the coil
    current (the OPA544 output cannot swing to its rail); the coil sees supply minus drop.
    """

    geometry: SolenoidGeometry = SolenoidGeometry()
    magnet: AxialMagnet = AxialMagnet()
    axial_offset: float = 0.0
    resistance: float | None = None
    inductance: float | None = None
    amplifier_drop: float = 0.0

    @property
    def coil_resistance(self) -> float:
        """Winding resistance in use [ohm]."""
        return self.geometry.resistance if self.resistance is None else self.resistance

    @property
    def coil_inductance(self) -> float:
        """Winding inductance in use [H]."""
        return self.geometry.inductance if self.inductance is None else self.inductance

    @property
    def time_constant(self) -> float:
        """L/R [s]."""
        return self.coil_inductance / self.coil_resistance

    def with_moment(self, moment: float) -> "CoilDrive":
        """The same drive with another magnet moment [A m^2]."""
        return replace(self, magnet=replace(self.magnet, moment=moment))

    def force_per_amp(self, position_m: np.ndarray | float) -> np.ndarray:
        """Pull on the magnet per ampere [N/A] at ``position_m`` [m]."""
        return pull_per_amp(self.geometry, self.magnet, np.asarray(position_m, dtype=float) + self.axial_offset)

    def force(self, position_m: np.ndarray | float, current_A: np.ndarray | float) -> np.ndarray:
        """Pull on the magnet [N] at ``position_m`` [m] for coil current ``current_A`` [A]."""
        return np.asarray(current_A, dtype=float) * self.force_per_amp(position_m)

    def current(self, time_s: np.ndarray | float, supply_voltage_V: float, initial_current_A: float = 0.0) -> np.ndarray:
        """Coil current [A] at ``time_s`` [s] after the amplifier switches to ``supply_voltage_V``."""
        coil_voltage = max(supply_voltage_V - self.amplifier_drop, 0.0)
        return rl_current(time_s, coil_voltage, self.coil_resistance, self.coil_inductance, initial_current_A)

    def current_for_force(self, force_N: float, position_m: float) -> float:
        """Steady current [A] that pulls with ``force_N`` [N] at ``position_m`` [m]."""
        per_amp = float(self.force_per_amp(position_m))
        if per_amp == 0 or not math.isfinite(per_amp):
            raise ValueError(f"the coil exerts no axial force at position {position_m} m")
        current = force_N / per_amp
        if current < 0:
            raise ValueError(
                f"force {force_N} N needs a reversed current at position {position_m} m "
                f"(the coil pushes there with this polarity)"
            )
        return current

    def voltage_for_force(self, force_N: float, position_m: float, on_time_s: float | None = None,
                          period_s: float | None = None, basis: str = "mean",
                          supply_range_V: tuple[float, float] | None = (0.6, 25.0)) -> float:
        """Supply voltage [V] for a wanted pull ``force_N`` [N] at ``position_m`` [m].

        basis "mean": the force averaged over the on-phase ``on_time_s`` [s] equals
        ``force_N`` (same impulse as the model's rectangular P_d), the RL rise included;
        with ``period_s`` the drive is in periodic steady state. basis "final": the
        force after the current has settled equals ``force_N`` (``on_time_s`` unused).
        Raises ValueError when the voltage falls outside ``supply_range_V`` [V].
        """
        if force_N < 0 or not math.isfinite(force_N):
            raise ValueError(f"force must be a finite value >= 0 N, got {force_N} N")
        current = self.current_for_force(force_N, position_m)
        if basis == "mean":
            if on_time_s is None:
                raise ValueError("basis 'mean' needs on_time_s, the on-phase duration D*T in s")
            current /= on_phase_current_factor(self.coil_resistance, self.coil_inductance, on_time_s, period_s)
        elif basis != "final":
            raise ValueError(f"basis must be 'mean' or 'final', got {basis!r}")
        voltage = current * self.coil_resistance + (self.amplifier_drop if current > 0 else 0.0)
        if supply_range_V is not None:
            low, high = supply_range_V
            if voltage > high or (0 < voltage < low):
                raise ValueError(
                    f"force {force_N * 1e3:.3g} mN at position {position_m * 1e3:.3g} mm needs "
                    f"{voltage:.3g} V, outside the supply range {low}-{high} V"
                )
        return voltage
