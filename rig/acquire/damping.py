"""Free vibration from a displacement sensor: trigger on the release, record until the motion decays.

The operator displaces the block and holds it; the sensor's first ``baseline_s`` [s] of
samples give the held level and the noise (robust, from successive differences). The
release is the first sample farther than ``trigger_sigmas`` noise sigmas from the held
level; the record starts ``pre_trigger_s`` before it (the fit finds the release in the
record itself) and ends once the peak-to-peak motion over the last ``window_s`` has
fallen below ``decay_fraction`` of that over the first window after the release, or
after ``max_duration_s``. Rows ``time_s,displacement_mm`` (time from the first recorded
sample) are appended to the file in batches of ``flush_s`` as they come, so an
interruption keeps what was recorded. A free vibration cannot be continued: a resumed
file whose record ended is fitted as it is, one that was cut short must be recorded anew.
"""

from __future__ import annotations

import collections
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from rig.acquire.data_log import DataLog, DataLogError
from rig.acquire.operator import Operator
from rig.instruments.displacement_sensor import DisplacementSensor

HEADER = ["time_s", "displacement_mm"]
END_NOTE = "end: "


class NoRelease(Exception):
    """The block was not released (no motion beyond the trigger level) within the time allowed."""


@dataclass(frozen=True)
class DampingPlan:
    """Trigger and stop settings (s, fractions and noise sigmas)."""

    baseline_s: float = 0.2
    trigger_sigmas: float = 10.0
    pre_trigger_s: float = 0.2
    window_s: float = 0.5
    decay_fraction: float = 0.05
    max_duration_s: float = 30.0
    release_timeout_s: float = 60.0
    flush_s: float = 0.1

    def __post_init__(self) -> None:
        for name, low, high in (("baseline_s", 0.01, 10.0), ("trigger_sigmas", 3.0, 1000.0),
                                ("pre_trigger_s", 0.0, 10.0), ("window_s", 0.01, 10.0),
                                ("decay_fraction", 0.001, 0.9), ("max_duration_s", 0.1, 3600.0),
                                ("release_timeout_s", 0.1, 3600.0), ("flush_s", 0.001, 10.0)):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and low <= value <= high):
                raise ValueError(f"{name}: {value!r} is outside the allowed range {low:g}..{high:g}")

    def to_json(self) -> dict[str, Any]:
        return dict(self.__dict__)


def needs_recording(log: DataLog) -> bool:
    """False when the file holds a complete record (an ``# end:`` note follows its rows),
    True when it holds none yet; :class:`DataLogError` when its record was cut short."""
    if not log.rows:
        return True
    if any(line.startswith("# " + END_NOTE) for line in log.path.read_text(encoding="utf-8").splitlines()):
        return False
    raise DataLogError(f"{log.path}: the free-vibration record was cut short at t = {log.rows[-1]['time_s']} s; a "
                       f"release cannot be continued: record a new file (the rows so far stay in it)")


def _noise(values: np.ndarray) -> float:
    """Robust white-noise sigma from successive differences [same unit as ``values``]."""
    return float(1.4826 * np.median(np.abs(np.diff(values) - np.median(np.diff(values)))) / math.sqrt(2.0))


class FreeVibrationRecorder:
    """Records one release from ``sensor`` into ``log`` (see the module docstring)."""

    def __init__(self, sensor: DisplacementSensor, log: DataLog, operator: Operator, plan: DampingPlan = DampingPlan()):
        self.sensor = sensor
        self.log = log
        self.operator = operator
        self.plan = plan

    def run(self) -> None:
        """Prompt, wait for the release, record until the motion decays; note how it ended."""
        self.operator.confirm("displace the block to its start and hold it still; release it when told")
        samples = self.sensor.samples()
        level, noise, held = self._baseline(samples)
        threshold = self.plan.trigger_sigmas * max(noise, 1e-9)
        self.operator.say(f"held at {level * 1e3:.4f} mm (noise {noise * 1e6:.2g} um): release the block now "
                          f"(trigger at {threshold * 1e6:.3g} um)")
        first_time = self._wait_for_release(samples, level, threshold, held)
        reason = self._record_until_decayed(samples, first_time)
        self.log.note(END_NOTE + reason)
        self.operator.say(f"recorded {len(self.log.rows)} samples: {reason}")

    def _baseline(self, samples) -> tuple[float, float, collections.deque]:
        needed = max(int(self.plan.baseline_s * self.sensor.rate_hz), 10)
        keep = max(int(self.plan.pre_trigger_s * self.sensor.rate_hz), 1)
        held = collections.deque(maxlen=max(keep, needed))
        for _ in range(needed):
            held.append(next(samples))
        values = np.array([x for _, x in held])
        return float(np.median(values)), _noise(values), collections.deque(held, maxlen=keep)

    def _wait_for_release(self, samples, level: float, threshold: float, held: collections.deque) -> float:
        deadline = time.monotonic() + self.plan.release_timeout_s
        for t, x in samples:
            held.append((t, x))
            if abs(x - level) > threshold:
                first_time = held[0][0]
                self.log.extend([self._row(ts, xs, first_time) for ts, xs in held])
                return first_time
            if time.monotonic() > deadline:
                raise NoRelease(f"no release within {self.plan.release_timeout_s:g} s: the reading stayed within "
                                f"{threshold * 1e6:.3g} um of the held level {level * 1e3:.4f} mm")
        raise NoRelease("the sensor stopped before the release")

    def _record_until_decayed(self, samples, first_time: float) -> str:
        rate = self.sensor.rate_hz
        window = collections.deque(maxlen=max(int(self.plan.window_s * rate), 4))
        batch: list[dict[str, float]] = []
        reference = None
        last_flush = time.monotonic()
        try:
            for t, x in samples:
                batch.append(self._row(t, x, first_time))
                window.append(x)
                if time.monotonic() - last_flush >= self.plan.flush_s:
                    self.log.extend(batch)
                    batch, last_flush = [], time.monotonic()
                if len(window) < window.maxlen:
                    continue
                spread = max(window) - min(window)
                if reference is None:
                    reference = spread
                    window.clear()
                elif spread < self.plan.decay_fraction * reference:
                    return (f"decayed: peak-to-peak {spread * 1e6:.3g} um over the last {self.plan.window_s:g} s, "
                            f"below {self.plan.decay_fraction:g} of the first {reference * 1e6:.4g} um")
                if t - first_time >= self.plan.max_duration_s:
                    return f"stopped after {self.plan.max_duration_s:g} s before the motion decayed"
        finally:
            if batch:
                self.log.extend(batch)
        return "the sensor stopped"

    @staticmethod
    def _row(t: float, x: float, first_time: float) -> dict[str, float]:
        return {"time_s": float(t - first_time), "displacement_mm": float(x * 1e3)}


def open_damping_log(path, plan: DampingPlan, resume: bool, notes: list[str]) -> DataLog:
    """A new file for ``plan``, or the file to resume."""
    if resume:
        return DataLog.resume(path, HEADER)
    return DataLog.create(path, HEADER, plan.to_json(), notes)
