"""The model's steady-state V_avg over the actuated drive parameter, inverted for a target speed.

The table is built once, before a controlled run, at a few dozen points across the box of
the actuated parameter (duty [-] or period [s]) with the other drive parameters fixed.
V_avg is not monotone over a box (Fig. 15a, Fig. 17: it rises to an impacting peak, dips
and rises again), so a speed is reached at several settings; the table splits into
*segments*, maximal runs of points where V_avg is strictly monotone, and a target is
inverted by linear interpolation inside one segment. A short reversal between two long
runs the same way (a dip of less than ``BRIDGE_FRACTION`` of either run's speed span, as
a mode change in the orbit leaves) is bridged: the three are one segment whose speed is
the monotone envelope, so the command steps over the dip rather than stopping at it.
Points the caller excludes (a model A_f above ``max_force_N``, a setting ``allowed``
refuses, an orbit the model did not converge to) end a segment, so no command of a
segment lies in an excluded stretch. The table also keeps, at each point, how V_avg
answers the drive amplitude (its elasticity d ln|V| / d ln P_d), which a trim of P_d needs
to hand its effect over from the actuated parameter.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

ACTUATED = ("duty", "period")
BRIDGE_FRACTION = 0.25
"""A reversal whose speed span is below this fraction of both neighbouring runs' is bridged."""
ELASTICITY_STEP = 0.05
"""The relative step in P_d over which the model's elasticity of V_avg is taken [-]."""


@dataclass(frozen=True)
class Segment:
    """A stretch of the table where V_avg [m/s] is monotone in the actuated value ``u``
    (ascending): strictly, or as the envelope over a bridged dip, flat there; ``max_force``
    [N] is the model's A_f at each point (NaN where unknown)."""

    u: np.ndarray
    velocity: np.ndarray
    max_force: np.ndarray

    @property
    def increasing(self) -> bool:
        """V_avg rises with u."""
        return bool(self.velocity[-1] > self.velocity[0])

    @property
    def u_range(self) -> tuple[float, float]:
        """(lowest, highest) actuated value of the segment."""
        return float(self.u[0]), float(self.u[-1])

    @property
    def velocity_range(self) -> tuple[float, float]:
        """(lowest, highest) V_avg [m/s] the segment reaches."""
        return float(self.velocity.min()), float(self.velocity.max())

    def contains(self, velocity: float) -> bool:
        """The segment reaches ``velocity`` [m/s]."""
        low, high = self.velocity_range
        return low <= velocity <= high

    def distance(self, velocity: float) -> float:
        """How far ``velocity`` [m/s] lies outside the segment's range (0 inside)."""
        low, high = self.velocity_range
        return max(low - velocity, velocity - high, 0.0)

    def invert(self, velocity: float) -> tuple[float, bool]:
        """The actuated value whose model V_avg is ``velocity`` [m/s], and whether it had to be
        clamped to the segment's end (``velocity`` out of its range)."""
        u, v = (self.u, self.velocity) if self.increasing else (self.u[::-1], self.velocity[::-1])
        low, high = float(v[0]), float(v[-1])
        if not low < velocity <= high:
            return float(u[0] if velocity <= low else u[-1]), not low <= velocity <= high
        i = int(np.searchsorted(v, velocity, side="left"))
        share = (velocity - v[i - 1]) / (v[i] - v[i - 1])
        return float(u[i - 1] + share * (u[i] - u[i - 1])), False

    def max_force_at(self, u: float) -> float:
        """The model's A_f [N] at actuated value ``u``, interpolated."""
        return float(np.interp(u, self.u, self.max_force))


class FeedforwardTable:
    """Model V_avg [m/s] against the actuated drive parameter, with the fixed ones.

    ``actuate`` is ``"duty"`` (``u`` the duty [-], ``fixed`` the period [s]) or
    ``"period"`` (``u`` the period [s], ``fixed`` the duty [-]); ``force_N`` is the drive
    amplitude P_d [N]. ``u`` must ascend and span the box; ``usable`` marks the points a
    command may use (default all); ``elasticity`` is d ln|V_avg| / d ln P_d [-] at each point
    (NaN where unknown, the default).
    """

    def __init__(self, actuate: str, fixed: float, force_N: float, u: Sequence[float], velocity: Sequence[float],
                 max_force: Sequence[float] | None = None, usable: Sequence[bool] | None = None,
                 elasticity: Sequence[float] | None = None):
        if actuate not in ACTUATED:
            raise ValueError(f"actuate={actuate!r} must be one of {ACTUATED}")
        self.actuate, self.fixed, self.force_N = actuate, float(fixed), float(force_N)
        self.u = np.asarray(u, dtype=float)
        self.velocity = np.asarray(velocity, dtype=float)
        self.max_force = np.full(self.u.size, np.nan) if max_force is None else np.asarray(max_force, dtype=float)
        self.usable = np.ones(self.u.size, bool) if usable is None else np.asarray(usable, dtype=bool)
        self.elasticity = np.full(self.u.size, np.nan) if elasticity is None else np.asarray(elasticity, dtype=float)
        if not (self.u.ndim == 1 and self.u.size >= 2 and self.velocity.shape == self.u.shape
                and self.max_force.shape == self.u.shape and self.usable.shape == self.u.shape
                and self.elasticity.shape == self.u.shape):
            raise ValueError("u, velocity, max_force, usable and elasticity must be 1-D of the same length, at least 2")
        if not np.all(np.diff(self.u) > 0):
            raise ValueError("u must ascend strictly")
        self.usable &= np.isfinite(self.velocity)
        self.segments = self._split()
        if not self.segments:
            raise ValueError(f"V_avg is nowhere monotone over usable points in the {actuate} box "
                             f"[{self.u[0]:g}, {self.u[-1]:g}]")

    @property
    def box(self) -> tuple[float, float]:
        """[min, max] of the actuated parameter (duty [-] or period [s])."""
        return float(self.u[0]), float(self.u[-1])

    def drive(self, u: float) -> tuple[float, float]:
        """(period [s], duty [-]) with the actuated parameter at ``u``."""
        return (self.fixed, u) if self.actuate == "duty" else (u, self.fixed)

    def velocity_at(self, u: float) -> float:
        """The model's V_avg [m/s] at actuated value ``u``, interpolated."""
        return float(np.interp(u, self.u, self.velocity))

    def elasticity_at(self, u: float) -> float:
        """The model's d ln|V_avg| / d ln P_d [-] at actuated value ``u``, interpolated (NaN where unknown)."""
        return float(np.interp(u, self.u, self.elasticity))

    def _split(self) -> list[Segment]:
        """Maximal runs of usable points with V_avg strictly monotone (a turning point belongs to
        both sides), short dips between two runs the same way bridged."""
        runs, start, sign = [], None, 0
        for i in range(self.u.size - 1):
            step = np.sign(self.velocity[i + 1] - self.velocity[i]) if self.usable[i] and self.usable[i + 1] else 0
            if start is not None and step != sign:
                runs.append([start, i, sign])
                start = None
            if start is None and step != 0:
                start, sign = i, step
        if start is not None:
            runs.append([start, self.u.size - 1, sign])
        while (dip := self._bridgeable(runs)) is not None:
            runs[dip - 1: dip + 2] = [[runs[dip - 1][0], runs[dip + 1][1], runs[dip - 1][2]]]
        return [self._segment(*run) for run in runs]

    def _bridgeable(self, runs: list[list]) -> int | None:
        """The index of the shortest run that is a short dip between two joined runs the other way, or None."""

        def span(run) -> float:
            return abs(float(self.velocity[run[1]] - self.velocity[run[0]]))

        dips = [k for k in range(1, len(runs) - 1)
                if runs[k - 1][1] == runs[k][0] and runs[k][1] == runs[k + 1][0] and runs[k - 1][2] == runs[k + 1][2]
                and span(runs[k]) < BRIDGE_FRACTION * min(span(runs[k - 1]), span(runs[k + 1]))]
        return min(dips, key=lambda k: span(runs[k])) if dips else None

    def _segment(self, first: int, last: int, sign: float) -> Segment:
        part = slice(first, last + 1)
        velocity = self.velocity[part]
        envelope = np.maximum.accumulate(velocity) if sign > 0 else np.minimum.accumulate(velocity)
        return Segment(self.u[part].copy(), envelope, self.max_force[part].copy())

    def segment_for(self, velocity: float, prefer: Segment | None = None) -> Segment:
        """The segment to reach ``velocity`` [m/s] on: ``prefer`` if it reaches it; else, of those
        that reach it, the one with the lowest model A_f there (the gentlest drive; the widest
        speed range where A_f is unknown); else the one that comes closest."""
        reaching = [s for s in self.segments if s.contains(velocity)]
        if prefer is not None and any(s is prefer for s in reaching):
            return prefer
        if not reaching:
            return min(self.segments, key=lambda s: s.distance(velocity))

        def gentleness(segment: Segment) -> tuple[float, float]:
            force = segment.max_force_at(segment.invert(velocity)[0])
            low, high = segment.velocity_range
            return (force if np.isfinite(force) else np.inf, low - high)

        return min(reaching, key=gentleness)

    @classmethod
    def from_model(cls, params, actuate: str, box: tuple[float, float], fixed: float, force_N: float,
                   time_constant_s: float = 0.0, points: int = 41, max_force_N: float | None = None,
                   allowed: Callable[[float, float], bool] | None = None) -> "FeedforwardTable":
        """The table of the capsule model's steady states (``sim_bench.model.steady_state``) with
        ``params`` (``ModelParams``: calibrated or identified) at ``points`` evenly spaced values
        over ``box`` of the actuated parameter. The coil's time constant ``time_constant_s`` [s]
        shapes the force as on the bench. A point is unusable where the orbit did not converge,
        where its A_f exceeds ``max_force_N`` [N], or where ``allowed(period_s, duty)`` is false
        (the rig's safety limits, say). The elasticity to P_d is taken from a second orbit at
        ``ELASTICITY_STEP`` more force, NaN where either orbit did not converge or is at rest."""
        from sim_bench.model import steady_state
        from sim_bench.params import Excitation

        low, high = box
        if not low < high:
            raise ValueError(f"box {box} must have min < max")
        u = np.linspace(low, high, points)
        velocity, max_force, usable = np.empty(points), np.empty(points), np.ones(points, bool)
        elasticity = np.full(points, np.nan)
        for i, value in enumerate(u):
            period, duty = (fixed, value) if actuate == "duty" else (value, fixed)
            orbit = steady_state(params, Excitation(period=period, duty=duty, force=force_N, time_constant=time_constant_s))
            velocity[i], max_force[i] = orbit.velocity, orbit.max_force
            usable[i] = (orbit.converged and (max_force_N is None or orbit.max_force <= max_force_N)
                         and (allowed is None or allowed(period, duty)))
            stronger = steady_state(params, Excitation(period=period, duty=duty, force=force_N * (1 + ELASTICITY_STEP),
                                                       time_constant=time_constant_s))
            if orbit.converged and stronger.converged and orbit.velocity * stronger.velocity > 0:
                elasticity[i] = np.log(stronger.velocity / orbit.velocity) / np.log1p(ELASTICITY_STEP)
        return cls(actuate, fixed, force_N, u, velocity, max_force, usable, elasticity)
