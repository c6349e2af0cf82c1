"""Closed-loop control of the capsule's progression: hold a speed, or move a distance and stop.

Both controllers are model-scheduled. The feedforward is the capsule model's steady-state
V_avg over the actuated drive parameter (:class:`~rig.control.feedforward.FeedforwardTable`),
inverted on one monotone segment; the feedback is a PI on the measured speed
(:class:`~rig.control.velocity_filter.VelocityFilter`) that corrects the *speed asked of the
model*, so the drive command is

    u = V_model⁻¹(target + Kp·e + ∫Ki·e dt),     e = target − measured   [m/s]

inverted on the segment. The model sets the direction and size of each step in u, so the
gains are dimensionless (Kp) and per second (Ki) whatever is actuated, and the loop gain is
the ratio of the real capsule's slope dV/du to the model's, near 1 where the model is
right. The default gains (Kp = 0.5, Ki = 4/s with the 0.35 s speed filter) keep a capsule
that steps one period late within 5 % of the target through a 12 % loss of speed for
model slopes off by a factor 0.8 to 2. Anti-windup by conditional integration: the
integral does not grow while the speed asked lies beyond what the segment reaches and the
error pushes it further out. Every command lies on the segment, hence inside the box and
every excluded stretch (A_f limit, the caller's ``allowed``) of the table. Optionally the
drive amplitude is trimmed too (:class:`ForceTrim`), slowly, for what drifts beyond the
actuated parameter's reach.

The engine calls ``update`` with each tracked frame. A decision is taken once per drive
period (the drive retunes at the next period boundary), a stop at any frame:

- :class:`Command`: drive from the next period boundary on at (period_s, duty, force_N);
- :class:`Stop`: switch the drive off now, with the reason; ``done`` when the goal was
  reached (a position controller holds there, the drive off), otherwise a guard tripped
  (tracker confidence below a threshold, or the speed off target by more than a bound for
  longer than a time): the engine switches the supply off too and marks the run stopped;
- None: nothing new; keep driving as commanded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rig.control.feedforward import FeedforwardTable, Segment
from rig.control.velocity_filter import VelocityFilter


@dataclass(frozen=True)
class Command:
    """Drive from the next period boundary on: period [s], duty [-], amplitude P_d [N]."""

    period_s: float
    duty: float
    force_N: float


@dataclass(frozen=True)
class Stop:
    """Switch the drive off now. ``done``: the goal was reached; otherwise a guard tripped."""

    reason: str
    done: bool = False


@dataclass(frozen=True)
class Gains:
    """PI gains on the speed error: ``proportional`` [-] (m/s of speed asked per m/s of error),
    ``integral_per_s`` [1/s]."""

    proportional: float = 0.5
    integral_per_s: float = 4.0

    def __post_init__(self):
        if not (self.proportional >= 0 and self.integral_per_s >= 0):
            raise ValueError(f"gains must be >= 0, got {self}")


@dataclass(frozen=True)
class ForceTrim:
    """A slow second actuator, the drive amplitude P_d [N] within ``box_N`` [min, max]: it moves
    so that the feedback's correction returns to zero and the actuated parameter to the
    feedforward's setting (mid-ranging). The wanted P_d moves by ``rate_per_s`` [1/s] of
    relative force per relative speed correction; the commanded P_d follows it in steps of at
    least ``step`` [-] (relative), at most one per ``interval_s`` [s], since each setting of a
    supply costs two exchanges on its slow serial line (the setting and its read-back), and a
    fault that persists switches the output off. Each step hands its effect over: the model's
    elasticity of V_avg to P_d says how much faster the step makes the capsule, and the PI's
    integral gives that much back at once, so that the amplitude and the actuated parameter do
    not both answer the same error (which overshoots). It takes up what drifts slowly beyond
    the actuated parameter's reach (the coil's pull falling as the capsule moves away, a
    lasting change of friction); the speed loop answers the fast part. The model's A_f
    (``max_force_N`` of the table) is that of the table's force, not of the trimmed one."""

    box_N: tuple[float, float]
    rate_per_s: float = 0.5
    step: float = 0.03
    interval_s: float = 1.0

    def __post_init__(self):
        low, high = self.box_N
        if not (0 < low <= high and math.isfinite(high) and self.rate_per_s > 0 and 0 <= self.step < 1
                and self.interval_s >= 0):
            raise ValueError(f"force trim out of range: {self}")


@dataclass(frozen=True)
class Guard:
    """When a controlled run is stopped: tracker confidence below ``min_confidence`` [-] (or no
    position) for at least ``lost_s`` [s] (0: the first such frame); the measured speed off
    target by more than ``deviation_m_s`` [m/s] for at least ``deviation_s`` [s]."""

    min_confidence: float = 0.6
    lost_s: float = 0.0
    deviation_m_s: float = 1.0e-3
    deviation_s: float = 1.0

    def __post_init__(self):
        if not (0 <= self.min_confidence <= 1 and self.lost_s >= 0 and self.deviation_m_s > 0 and self.deviation_s >= 0):
            raise ValueError(f"guard out of range: {self}")


class VelocityController:
    """Hold the capsule's speed at ``target_m_s`` [m/s] by actuating ``feedforward.actuate``.

    ``window_s`` [s] is the speed filter's nominal window (whole drive periods).
    ``force_trim``: P_d trimmed within its box as well (:class:`ForceTrim`; the engine sets
    the supply's voltage between periods), the box inside the rig's limits; None: the
    table's P_d throughout.
    """

    mode = "velocity"

    def __init__(self, target_m_s: float, feedforward: FeedforwardTable, gains: Gains = Gains(), guard: Guard = Guard(),
                 window_s: float = 0.35, force_trim: ForceTrim | None = None):
        self.feedforward, self.gains, self.guard, self.force_trim = feedforward, gains, guard, force_trim
        self.filter = VelocityFilter(window_s)
        self._force = feedforward.force_N if force_trim is None else min(max(feedforward.force_N, force_trim.box_N[0]),
                                                                          force_trim.box_N[1])
        self._force_wanted = self._force
        self._force_stepped: float | None = None
        self._segment: Segment | None = None
        self._integral = 0.0
        self._measured: float | None = None
        self._error: float | None = None
        self._t: float | None = None
        self._last_decision: float | None = None
        self._next_decision: float | None = None
        self._lost_since: float | None = None
        self._deviating_since: float | None = None
        self._stop: Stop | None = None
        self.set_target(target_m_s)

    @property
    def target(self) -> float:
        """The speed held [m/s]."""
        return self._target

    @property
    def command(self) -> Command:
        """The drive in force (before the first frame: the feedforward at the target)."""
        return self._command

    @property
    def measured(self) -> float | None:
        """The filtered measured speed [m/s] at the last decision (None before a full window)."""
        return self._measured

    @property
    def stopped(self) -> Stop | None:
        """Why the controller stopped, or None while it drives."""
        return self._stop

    def set_target(self, target_m_s: float) -> None:
        """Hold ``target_m_s`` [m/s] from the next decision on. The segment is kept if it reaches the
        new target (and with it the integral, the capsule's learnt offset from the model)."""
        if not math.isfinite(target_m_s):
            raise ValueError(f"target_m_s={target_m_s} must be finite")
        segment = self.feedforward.segment_for(target_m_s, prefer=self._segment)
        if segment is not self._segment:
            self._integral = 0.0
        self._segment, self._target = segment, float(target_m_s)
        self._deviating_since = None
        self._command, self._saturated = self._drive(self._target + self._integral)

    def _drive(self, asked: float) -> tuple[Command, bool]:
        """The command whose model speed on the segment is ``asked`` [m/s], and whether it is clamped."""
        u, saturated = self._segment.invert(asked)
        low, high = self.feedforward.box
        u = min(max(u, low), high)
        period, duty = self.feedforward.drive(u)
        return Command(period, duty, self._force), saturated

    def update(self, t_s: float, position_m: float, confidence: float, sigma_m: float | None = None) -> Command | Stop | None:
        """One tracked frame: time [s], capsule position [m] (NaN when lost), tracker confidence [-]
        and the position's standard uncertainty [m]. Returns the decision (module docstring)."""
        if self._stop is not None:
            return None
        self._t = t_s
        lost = self._lost(t_s, position_m, confidence)
        if lost is not None:
            return self._halt(lost)
        self.filter.add(t_s, position_m, sigma_m)
        if self._next_decision is None:
            self._last_decision = t_s
            self._next_decision = t_s + self._command.period_s
            return None
        if t_s < self._next_decision:
            return None
        deviation = self._decide(t_s)
        if deviation is not None:
            return self._halt(deviation)
        self._last_decision = t_s
        self._next_decision += self._command.period_s
        if self._next_decision <= t_s:
            self._next_decision = t_s + self._command.period_s
        return self._command

    def _lost(self, t_s: float, position_m: float, confidence: float) -> Stop | None:
        if math.isfinite(position_m) and confidence >= self.guard.min_confidence:
            self._lost_since = None
            return None
        if self._lost_since is None:
            self._lost_since = t_s
        if t_s - self._lost_since < self.guard.lost_s:
            return None
        return Stop(f"tracker lost the capsule at t = {t_s:.3f} s: confidence {confidence:.2f} below "
                    f"{self.guard.min_confidence:.2f}" + ("" if math.isfinite(position_m) else ", no position")
                    + (f" for {t_s - self._lost_since:.3f} s" if self.guard.lost_s > 0 else ""))

    def _decide(self, t_s: float) -> Stop | None:
        """The PI step at a period boundary; a stop if the speed has been off target too long."""
        measured = self.filter.velocity(t_s, self._command.period_s)
        self._measured = measured
        if measured is None:
            self._error = None
            self._command, self._saturated = self._drive(self._target + self._integral)
            return None
        error = self._target - measured
        self._error = error
        proportional = self.gains.proportional * error
        candidate = self._integral + self.gains.integral_per_s * error * (t_s - self._last_decision)
        low, high = self._segment.velocity_range
        asked = self._target + proportional + candidate
        held = (asked > high and error > 0) or (asked < low and error < 0)
        if not held:
            self._integral = candidate
        if self.force_trim is not None:
            self._trim(proportional + self._integral, t_s, t_s - self._last_decision)
        self._command, clamped = self._drive(self._target + proportional + self._integral)
        self._saturated = held or clamped
        if abs(error) <= self.guard.deviation_m_s:
            self._deviating_since = None
            return None
        if self._deviating_since is None:
            self._deviating_since = t_s
        if t_s - self._deviating_since < self.guard.deviation_s:
            return None
        return Stop(f"speed off target at t = {t_s:.3f} s: measured {measured * 1e3:.3f} mm/s against "
                    f"{self._target * 1e3:.3f} mm/s, more than {self.guard.deviation_m_s * 1e3:.3f} mm/s off for "
                    f"{t_s - self._deviating_since:.3f} s")

    def _trim(self, correction: float, t_s: float, dt: float) -> None:
        """Move the wanted P_d by the relative speed correction [m/s] over ``dt`` [s], and step the
        commanded P_d towards it, handing the step's effect over from the integral (:class:`ForceTrim`)."""
        trim = self.force_trim
        low, high = trim.box_N
        relative = correction / self._target if abs(self._target) > 1e-12 else 0.0
        self._force_wanted = min(max(self._force_wanted * math.exp(trim.rate_per_s * relative * dt), low), high)
        ratio = self._force_wanted / self._force
        due = self._force_stepped is None or t_s - self._force_stepped >= trim.interval_s
        large = abs(ratio - 1.0) >= trim.step or (ratio != 1.0 and self._force_wanted in (low, high))
        if not (due and large):
            return
        elasticity = self.feedforward.elasticity_at(self._actuated())
        if math.isfinite(elasticity):
            self._integral -= self._target * elasticity * math.log(ratio)
        self._force, self._force_stepped = self._force_wanted, t_s

    def _halt(self, stop: Stop) -> Stop:
        self._stop = stop
        return stop

    def restart(self) -> None:
        """Drive again after the drive was off: the speed filter and the decision clock start
        afresh with the next frame; the target, segment and integral (the capsule's learnt offset
        from the model) are kept; a guard's stop is cleared."""
        self.filter = VelocityFilter(self.filter.window_s, self.filter.min_periods)
        self._measured = self._error = None
        self._last_decision = self._next_decision = self._lost_since = self._deviating_since = None
        self._stop = None
        self._command, self._saturated = self._drive(self._target + self._integral)

    @property
    def model_velocity(self) -> float:
        """The model's V_avg [m/s] at the command in force."""
        return self.feedforward.velocity_at(self._actuated())

    def _actuated(self) -> float:
        return self._command.duty if self.feedforward.actuate == "duty" else self._command.period_s

    def state(self) -> dict:
        """The controller's state for the record (SI, units in the names; ``feedforward`` and
        ``command`` are values of the actuated parameter, ``actuate``: duty [-] or period [s])."""
        feedforward, _ = self._segment.invert(self._target)
        u = self._actuated()
        return {
            "mode": self.mode, "t_s": self._t, "actuate": self.feedforward.actuate, "target_m_s": self._target,
            "measured_m_s": self._measured, "error_m_s": self._error, "integral_m_s": self._integral,
            "feedforward": feedforward, "command": u, "command_period_s": self._command.period_s,
            "command_duty": self._command.duty, "command_force_N": self._command.force_N,
            "force_wanted_N": self._force_wanted,
            "model_velocity_m_s": self.model_velocity, "saturated": self._saturated,
            "segment": list(self._segment.u_range), "stopped": None if self._stop is None else self._stop.reason,
        }


class PositionController:
    """Move the capsule ``distance_m`` [m] from where the first frame sees it, at ``speed_m_s``
    [m/s], and stop there.

    The speed is held by a :class:`VelocityController`; a period's step (V·T, 0.09 mm at
    2.5 mm/s and 35 ms) is far below a useful tolerance, so the capsule cruises to the goal
    and the stop is taken ``stop_lead_s`` [s] (default: one drive period, the step the
    running period still makes) of travel at the measured speed ahead of it. After the stop
    (``Stop(done=True)``) the drive stays off and the capsule holds there; :meth:`set_target`
    with a goal more than ``tolerance_m`` [m] away drives again (the engine starts the drive
    with :attr:`command`; the decisions resume with the next frame).
    """

    mode = "position"

    def __init__(self, distance_m: float, feedforward: FeedforwardTable, speed_m_s: float, tolerance_m: float = 0.5e-3,
                 gains: Gains = Gains(), guard: Guard = Guard(), window_s: float = 0.35, stop_lead_s: float | None = None,
                 force_trim: ForceTrim | None = None):
        if not (speed_m_s > 0 and tolerance_m > 0 and (stop_lead_s is None or stop_lead_s >= 0)):
            raise ValueError(f"speed_m_s={speed_m_s}, tolerance_m={tolerance_m} must be > 0, stop_lead_s={stop_lead_s} >= 0")
        self.speed, self.tolerance, self.stop_lead_s = float(speed_m_s), float(tolerance_m), stop_lead_s
        self.inner = VelocityController(math.copysign(self.speed, distance_m), feedforward, gains, guard, window_s, force_trim)
        self._distance = float(distance_m)
        self._start: float | None = None
        self._position = 0.0
        self._stop: Stop | None = None

    @property
    def target(self) -> float:
        """The distance to move from the start [m]."""
        return self._distance

    @property
    def command(self) -> Command:
        """The drive in force."""
        return self.inner.command

    @property
    def stopped(self) -> Stop | None:
        """The stop (done or a guard's), or None while it drives."""
        return self._stop

    def set_target(self, distance_m: float) -> None:
        """Move to ``distance_m`` [m] from the start instead; after a done stop, drive again."""
        if not math.isfinite(distance_m):
            raise ValueError(f"distance_m={distance_m} must be finite")
        if self._stop is not None and not self._stop.done:
            raise ValueError(f"the controller stopped: {self._stop.reason}")
        self._distance = float(distance_m)
        remaining = self._distance - self._position
        self.inner.set_target(math.copysign(self.speed, remaining))
        if self._stop is not None and abs(remaining) > self.tolerance:
            self._stop = None
            self.inner.restart()

    def update(self, t_s: float, position_m: float, confidence: float, sigma_m: float | None = None) -> Command | Stop | None:
        """One tracked frame, as :meth:`VelocityController.update`; a done stop when the goal is reached."""
        if self._stop is not None:
            return None
        if self._start is None and math.isfinite(position_m):
            self._start = position_m
        decision = self.inner.update(t_s, position_m, confidence, sigma_m)
        if isinstance(decision, Stop):
            self._stop = decision
            return decision
        if self._start is None or not math.isfinite(position_m):
            return decision
        self._position = position_m - self._start
        direction = math.copysign(1.0, self.inner.target)
        ahead = (self._distance - self._position) * direction
        measured = self.inner.measured
        speed = (measured if measured is not None else self.inner.model_velocity) * direction
        lead = self.inner.command.period_s if self.stop_lead_s is None else self.stop_lead_s
        if ahead <= max(speed, 0.0) * lead:
            self._stop = Stop(f"target reached at t = {t_s:.3f} s: moved {self._position * 1e3:.3f} mm of "
                              f"{self._distance * 1e3:.3f} mm", done=True)
            return self._stop
        return decision

    def state(self) -> dict:
        """The inner speed loop's state with the position's (SI, units in the names)."""
        return {**self.inner.state(), "mode": self.mode, "target_m": self._distance, "position_m": self._position,
                "remaining_m": self._distance - self._position, "speed_m_s": self.inner.target,
                "stopped": None if self._stop is None else self._stop.reason}

