"""A controlled run's loop: each live tracked frame to the controller, its commands to the
running PWM source, its stop back to the engine.

It listens on the live film's thread (:class:`rig.engine.film.LiveFilm`), so a frame is
answered as soon as it is tracked: a retune at the next drive period boundary, or a stop
that the engine carries out at once (:meth:`ControlLoop.__init__`'s ``halt``). A new
position run's stop is taken ahead of the goal by the travel of one drive period plus the
frame's age (the capsule moved on while the frame was delivered and tracked). A new
amplitude goes to the supply from a thread of its own, the newest one at most every
``SUPPLY_INTERVAL_S``, since a supply takes tens of milliseconds per command and the
amplitude's trim is slow. The target may change from another thread (:meth:`set_target`)
between two frames.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Callable

from rig.control.controllers import Command, PositionController, Stop, VelocityController
from rig.data.records import ControlCommand, ControlState, ControlTarget, Record
from rig.ports.analysis import LivePosition

RETUNE_DUTY_STEP = 1e-4
"""A new command retunes the source only when its duty moves by more than this [-] ..."""
RETUNE_PERIOD_STEP_S = 1e-6
"""... or its period by more than this [s]."""
SUPPLY_INTERVAL_S = 1.0
"""A new amplitude resets the supply voltage at most this often [s] (the controller's trim
steps no more often, :class:`rig.control.ForceTrim`)."""

Controller = VelocityController | PositionController


def stop_kind(stop: Stop) -> str:
    """The ``/control/stop`` reason of a controller's stop."""
    if stop.done:
        return "arrived"
    return "lost" if stop.reason.startswith("tracker lost") else "deviation"


class ControlLoop:
    """The film listener of a controlled run.

    ``pwm`` is the running source (its ``retune(period_s, duty)``); ``set_force(force_N,
    period_s, duty)`` sets the supply for a new amplitude and returns the voltage [V];
    ``t_zero()`` the host time [s] of the first pulse; ``emit(record)`` writes a record;
    ``halt(kind, message)`` ends the run now (the engine stops the PWM and, unless the goal
    was reached, switches the supply off).
    """

    def __init__(self, controller: Controller, pwm, set_force: Callable[[float, float, float], float], trial: int,
                 t_zero: Callable[[], float], emit: Callable[[Record], None], halt: Callable[[str, str], None]):
        self.controller, self._pwm, self._set_force, self._trial = controller, pwm, set_force, trial
        self._t_zero, self._emit, self._halt = t_zero, emit, halt
        self._lock = threading.Lock()
        self._in_force: Command = controller.command
        self.position_m = math.nan
        self._origin: float | None = None
        self._running = False
        self._force_posted = controller.command.force_N
        self._force_wanted: tuple[float, float, float] | None = None
        self._force_due = threading.Event()
        self._supply = threading.Thread(target=self._apply_forces, name="control-supply", daemon=True)

    def start(self) -> None:
        """The source runs: answer frames from now on (earlier ones are not the run's)."""
        self._running = True
        self._supply.start()

    def stop(self) -> None:
        """The run is ending: answer no more frames (a retune or a supply setting already
        under way may fail against the stopped drive, and is let go)."""
        self._running = False
        self._force_due.set()

    def _apply_forces(self) -> None:
        while True:
            self._force_due.wait()
            with self._lock:
                wanted, self._force_wanted = self._force_wanted, None
                self._force_due.clear()
            if not self._running:
                return
            if wanted is None:
                continue
            try:
                self._set_force(*wanted)
            except Exception as error:
                if self._running:
                    self._halt("limit", f"the amplitude {wanted[0] * 1e3:.2f} mN could not be set: {error}")
                return
            time.sleep(SUPPLY_INTERVAL_S)

    @property
    def mode(self) -> str:
        return self.controller.mode

    def target_record(self, t_s: float) -> ControlTarget:
        """The target in force as a ``/control/target`` record at ``t_s`` [s since the first pulse]."""
        target = self.controller.target * 1e3
        return ControlTarget(trial=self._trial, t_s=t_s, mode=self.mode,
                             **({"target_mm_s": target} if self.mode == "velocity" else {"target_mm": target}))

    def set_target(self, target: float) -> None:
        """A new target, SI (m/s in velocity mode, m from the start in position mode)."""
        with self._lock:
            self.controller.set_target(target)
            record = self.target_record(time.monotonic() - self._t_zero())
        self._emit(record)

    def __call__(self, position: LivePosition) -> None:
        if not self._running:
            return
        t = position.t_host - self._t_zero()
        with self._lock:
            if isinstance(self.controller, PositionController):
                self.controller.stop_lead_s = self.controller.command.period_s + max(0.0, time.monotonic() - position.t_host)
            decision = self.controller.update(t, position.x, position.confidence, position.uncertainty)
            state = self.controller.state()
        if not position.lost:
            if self._origin is None:
                self._origin = position.x
            self.position_m = position.x - self._origin
        self._emit(self._state_record(t, position, state))
        if isinstance(decision, Stop):
            self._halt(stop_kind(decision), decision.reason)
        elif isinstance(decision, Command):
            if decision.force_N != self._force_posted:
                with self._lock:
                    self._force_posted = decision.force_N
                    self._force_wanted = (decision.force_N, decision.period_s, decision.duty)
                self._force_due.set()
            if self._changed(decision):
                self._retune(decision, position, t)

    def _retune(self, decision: Command, position: LivePosition, t: float) -> None:
        """Retune the running source to ``decision``, recorded with its latencies."""
        try:
            actual_period, actual_duty = self._pwm.retune(decision.period_s, decision.duty)
        except Exception:
            if not self._running:
                return
            raise
        acknowledged = time.monotonic()
        self._in_force = decision
        in_rig = None if position.arrived_host is None else max(0.0, acknowledged - position.arrived_host) * 1e3
        self._emit(ControlCommand(trial=self._trial, t_s=acknowledged - self._t_zero(), frame_t_s=t,
                                  latency_ms=max(0.0, acknowledged - position.t_host) * 1e3, rig_latency_ms=in_rig,
                                  period_ms=decision.period_s * 1e3, duty=decision.duty,
                                  actual_period_ms=actual_period * 1e3, actual_duty=actual_duty,
                                  force_mN=decision.force_N * 1e3))

    def _changed(self, command: Command) -> bool:
        held = self._in_force
        return (abs(command.duty - held.duty) > RETUNE_DUTY_STEP
                or abs(command.period_s - held.period_s) > RETUNE_PERIOD_STEP_S)

    def _state_record(self, t: float, position: LivePosition, state: dict) -> ControlState:
        """The controller's ``state()`` (SI) as a ``/control/state`` record (edge units)."""
        error = state.get("error_m_s") if self.mode == "velocity" else state.get("remaining_m")
        actuated_unit = 1e3 if state.get("actuate") == "period" else 1.0
        detail = {name: float(value) for name, value in state.items()
                  if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)}
        return ControlState(
            trial=self._trial, t_s=t, position_mm=None if position.lost else self.position_m * 1e3,
            velocity_mm_s=_scaled(state.get("measured_m_s"), 1e3), confidence=_scaled(position.confidence, 1.0),
            error=_scaled(error, 1e3), feedforward=_scaled(state.get("feedforward"), actuated_unit),
            command=_scaled(state.get("command"), actuated_unit), saturated=bool(state.get("saturated")), detail=detail)


def _scaled(value, scale: float) -> float | None:
    """``value * scale``, None when there is no finite value."""
    return None if value is None or not math.isfinite(value) else float(value) * scale
