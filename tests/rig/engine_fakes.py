"""Small in-process fakes of the rig's devices, tracker and model for engine tests.

They keep the state a safety test asks about (is the PWM output high, is the supply
output on) and can be told to fail at a named step.
"""

from __future__ import annotations

import threading
import time
from typing import Callable

import numpy as np

from rig.ports.analysis import LivePosition, Prediction, TrackedTrial
from rig.assemble import coil_calibration
from rig.config import RigConfig
from rig.instruments.pwm_source import PwmSource, PwmStatus
from rig.ports.rig import Frame, Rig
from sim_bench.params import ModelParams
from tracking.errors import TrackingError

Velocity = Callable[[float, float], float]
"""(period [s], duty) → velocity [m/s]."""


class Failure:
    """Raise ``error`` when the step ``at`` is called: ``after`` earlier calls of it pass,
    then ``times`` calls fail (None: every later call)."""

    def __init__(self, at: str | None = None, error: BaseException | None = None, after: int = 0,
                 times: int | None = None):
        self.at, self.error, self.after, self.times = at, error, after, times
        self.calls: list[str] = []
        self.raised = 0

    def step(self, name: str) -> None:
        self.calls.append(name)
        if name == self.at and self.calls.count(name) > self.after and (self.times is None or self.raised < self.times):
            self.raised += 1
            raise self.error


class FakePwm(PwmSource):
    """Runs ``cycles`` periods in real time (0: until stopped); ``high`` is the output level;
    ``retunes`` lists each retune as (host time [s], period [s], duty)."""

    def __init__(self, failure: Failure | None = None):
        super().__init__()
        self.failure = failure or Failure()
        self.configured: tuple[float, float, int] | None = None
        self.high = False
        self._started: float | None = None
        self._cycles = 0
        self.retunes: list[tuple[float, float, float]] = []

    def retune(self, period_s: float, duty: float) -> tuple[float, float]:
        self.failure.step("retune")
        if self._started is None:
            raise RuntimeError("retune while idle")
        self.configured = (period_s, duty, self.configured[2])
        self.retunes.append((time.monotonic(), period_s, duty))
        return period_s, duty

    def configure(self, period_s: float, duty: float, cycles: int) -> tuple[float, float]:
        self.failure.step("configure")
        self.configured = (period_s, duty, cycles)
        return period_s, duty

    def start(self) -> None:
        self.failure.step("start")
        self._started, self.high = time.monotonic(), True
        self._emit("started")

    def _end(self, cycles: int, reason: str) -> None:
        self._started, self.high, self._cycles = None, False, cycles
        self._emit("stopped", cycles, reason)

    def stop(self) -> None:
        self.failure.step("stop")
        if self._started is not None:
            period, _, cycles = self.configured
            emitted = int((time.monotonic() - self._started) / period)
            self._end(min(cycles, emitted) if cycles else emitted, "host")
        self.high = False

    def status(self) -> PwmStatus:
        period, duty, cycles = self.configured or (None, None, 0)
        if self._started is not None and cycles and time.monotonic() - self._started >= period * cycles:
            self._end(cycles, "done")
        state = "running" if self._started is not None else "idle"
        return PwmStatus(state, self._cycles if state == "idle" else None, period, duty)

    def close(self) -> None:
        self.stop()


class SupplyState:
    def __init__(self, output_on: bool):
        self.output_on = output_on


class FakeSupply:
    """A supply into an ohmic coil of ``resistance`` [Ω]."""

    identity = "fake supply"

    def __init__(self, resistance: float, failure: Failure | None = None):
        self.resistance = resistance
        self.failure = failure or Failure()
        self.voltage = 0.0
        self.current_limit = 0.0
        self.on = False
        self.switched_on = 0

    def set_voltage(self, voltage_V: float) -> None:
        self.failure.step("set_voltage")
        self.voltage = voltage_V

    def set_current_limit(self, current_A: float) -> None:
        self.current_limit = current_A

    def output_on(self) -> None:
        self.failure.step("output_on")
        self.on = True
        self.switched_on += 1

    def output_off(self) -> None:
        self.failure.step("output_off")
        self.on = False

    def status(self) -> SupplyState:
        return SupplyState(self.on)

    def measure(self) -> tuple[float, float]:
        self.failure.step("measure")
        volts = self.voltage if self.on else 0.0
        return volts, volts / self.resistance

    def close(self) -> None:
        self.on = False


class FakeCamera:
    """Frames at ``fps`` between start and stop (blank images with their times), into the
    sink as they are taken or all at stop."""

    fps = 50.0

    def __init__(self, failure: Failure | None = None):
        self.failure = failure or Failure()
        self._started: float | None = None
        self._sink = None
        self._filming = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, sink=None) -> None:
        self.failure.step("camera_start")
        self._started, self._sink = time.monotonic(), sink
        if sink is not None:
            self._filming.set()
            self._thread = threading.Thread(target=self._film, daemon=True)
            self._thread.start()

    def _film(self) -> None:
        k = 0
        while self._filming.is_set():
            t = self._started + k / self.fps
            time.sleep(max(0.0, t - time.monotonic()))
            self._sink(Frame(np.zeros((8, 8, 3), np.uint8), t))
            k += 1

    def stop(self) -> list[Frame]:
        started, self._started = self._started, None
        if self._thread is not None:
            self._filming.clear()
            self._thread.join()
            self._thread = None
            return []
        times = np.arange(started, time.monotonic(), 1.0 / self.fps)
        return [Frame(np.zeros((8, 8, 3), np.uint8), float(t)) for t in times]

    def close(self) -> None:
        if self._started is not None:
            self.stop()


class FakeTracker:
    """A capsule that moves at ``velocity(T, D)`` of the drive the PWM runs, while it runs;
    lost (confidence 0) from ``lost_after_s`` [s] after a session's first frame."""

    def __init__(self, pwm: FakePwm, velocity: Velocity, lost_after_s: float | None = None):
        self.pwm, self.velocity, self.lost_after_s = pwm, velocity, lost_after_s

    def session(self) -> "FakeTrackingSession":
        self.last_session = FakeTrackingSession(self)
        return self.last_session


class FakeTrackingSession:
    """Frame times as they come; the capsule at ``velocity`` from the first frame."""

    def __init__(self, tracker: FakeTracker):
        self.tracker, self.times, self.x = tracker, [], 0.0

    @property
    def frames(self) -> int:
        return len(self.times)

    def _velocity(self) -> float:
        period, duty, _ = self.tracker.pwm.configured
        return self.tracker.velocity(period, duty)

    def add(self, image, t_host: float) -> LivePosition:
        if self.times and self.tracker.pwm.high:
            self.x += self._velocity() * (t_host - self.times[-1])
        self.times.append(t_host)
        lost_after = self.tracker.lost_after_s
        if lost_after is not None and t_host - self.times[0] >= lost_after:
            return LivePosition(len(self.times) - 1, t_host, np.nan, np.nan, np.nan, np.nan, np.nan, 0.0, True)
        return LivePosition(len(self.times) - 1, t_host, self.x, 0.0, 1e-5, 4.0 + self.x * 1e4, 4.0, 1.0, False)

    def result(self, pulse_start_host: float, window: tuple[float, float]) -> TrackedTrial:
        """As the tracker's: no average velocity from fewer than two frames in ``window``."""
        v = self._velocity()
        t = np.array(self.times) - pulse_start_host
        n = t.size
        if np.count_nonzero((t >= window[0]) & (t <= window[1])) < 2:
            raise TrackingError("fewer than two tracked frames: no average velocity")
        return TrackedTrial(t=t, x=v * t, y=np.zeros(n), confidence=np.ones(n), uncertainty=np.full(n, 1e-5),
                            lost=np.zeros(n, bool), velocity=v, velocity_uncertainty=2e-5, window=window,
                            t0_host=pulse_start_host, mm_per_px=0.1)


class FakePredictor:
    """The model as ``velocity(T, D)``; impacting above duty ``grazing``."""

    def __init__(self, velocity: Velocity, grazing: float = 0.5):
        self.velocity, self.grazing = velocity, grazing
        self.warmed = threading.Event()

    def warm_up(self) -> None:
        self.warmed.set()

    def predict(self, period: float, duty: float, force: float, time_constant: float = 0.0) -> Prediction:
        return Prediction(self.velocity(period, duty), 2 * force, duty > self.grazing)

    def as_measured(self, period, duty, force, time_constant, window) -> float:
        return self.velocity(period, duty)

    def displacement(self, period, duty, force, t_end, sample_rate, time_constant=0.0):
        t = np.arange(0.0, t_end, 1.0 / sample_rate)
        return t, self.velocity(period, duty) * t


class FakeBench:
    """A :class:`Rig` of fakes with the tracker and the predictor."""

    def __init__(self, measured: Velocity, model: Velocity | None = None, pwm_failure: Failure | None = None,
                 supply_failure: Failure | None = None, camera_failure: Failure | None = None):
        config = RigConfig()
        coil = coil_calibration(config)
        self.pwm = FakePwm(pwm_failure)
        self.supply = FakeSupply(coil.coil_resistance, supply_failure)
        self.camera = FakeCamera(camera_failure)
        self.rig = Rig(kind="sim", pwm=self.pwm, supply=self.supply, camera=self.camera, coil=coil,
                       limits=config.limits, model_params=ModelParams())
        self.tracker = FakeTracker(self.pwm, measured)
        self.predictor = FakePredictor(model or measured)

    @property
    def coil_safe(self) -> bool:
        return not self.pwm.high and not self.supply.on
