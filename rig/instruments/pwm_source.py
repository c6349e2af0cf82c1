"""The common interface of every PWM source (our board, a bench function generator).

A runner holds a ``PwmSource`` and needs nothing else (the kinds and how to open
them are in :mod:`rig.instruments.pwm_sources`)::

    with open_pwm_source("board", "/dev/ttyACM0") as source:
        source.add_listener(print)
        period_s, duty = source.configure(35e-3, 0.8, cycles=100)
        source.start()

``configure`` returns the *actual* period [s] and duty the source will produce.
``retune`` changes period and duty while the drive runs (where the source can; the
others raise ``Unsupported`` naming why). ``close()``, leaving the ``with`` block (also
by an exception) and any error inside a driver stop the output first.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass
from typing import Callable

from rig.instruments.errors import SettingOutOfRange, Unsupported

PERIOD_RANGE_S = (5e-3, 0.2)
DUTY_RANGE = (0.05, 0.95)
CYCLES_MAX = 0xFFFFFFFF
EVENTS_KEPT = 1000
"""The newest events a source keeps in ``events`` (a controlled run retunes it at every frame;
listeners are given every one)."""


@dataclass(frozen=True)
class PwmEvent:
    """A change of the output: ``kind`` is ``started``, ``retuned`` or ``stopped``.

    ``t_s`` is the host ``time.monotonic()`` when the driver learnt of it. For
    ``stopped``: ``cycles`` the pulses emitted and ``reason`` (``done``, ``host``,
    ``watchdog``, ``limit``, ``fault``, ``closed``). For ``retuned``: the actual
    ``period_s`` and ``duty`` now in effect; ``cycles`` the index of their first period
    (0 = the run's first) and ``since_start_s`` the time from the run's first rising
    edge to that period's rising edge [s], both None where the source cannot tell.
    """

    kind: str
    t_s: float
    cycles: int | None = None
    reason: str | None = None
    period_s: float | None = None
    duty: float | None = None
    since_start_s: float | None = None


@dataclass(frozen=True)
class PwmStatus:
    """``state`` is ``idle``, ``running`` or ``fault``; ``cycles`` pulses emitted in the
    current or last run (None if the source cannot tell); the configured period [s] and duty."""

    state: str
    cycles: int | None
    period_s: float | None
    duty: float | None


def check_setting(period_s: float, duty: float) -> None:
    """Raise ``SettingOutOfRange`` unless period [s] and duty are ones every PWM source accepts."""
    if not PERIOD_RANGE_S[0] <= period_s <= PERIOD_RANGE_S[1]:
        raise SettingOutOfRange("period_s", period_s, *PERIOD_RANGE_S, unit="s")
    if not DUTY_RANGE[0] <= duty <= DUTY_RANGE[1]:
        raise SettingOutOfRange("duty", duty, *DUTY_RANGE)


def check_drive(period_s: float, duty: float, cycles: int) -> None:
    """Raise ``SettingOutOfRange`` unless the drive is one every PWM source accepts."""
    check_setting(period_s, duty)
    if isinstance(cycles, bool) or not isinstance(cycles, int) or not 0 <= cycles <= CYCLES_MAX:
        raise SettingOutOfRange("cycles", cycles, 0, CYCLES_MAX)


class PwmSource(ABC):
    """Rectangular drive of ``cycles`` periods (0 = until stopped), output low when idle."""

    def __init__(self) -> None:
        self._listeners: list[Callable[[PwmEvent], None]] = []
        self._listener_lock = threading.Lock()
        self.events: deque[PwmEvent] = deque(maxlen=EVENTS_KEPT)

    def add_listener(self, callback: Callable[[PwmEvent], None]) -> None:
        """Call ``callback(event)`` for every ``PwmEvent`` (from a driver thread)."""
        with self._listener_lock:
            self._listeners.append(callback)

    def _emit(self, kind: str, cycles: int | None = None, reason: str | None = None, **fields) -> PwmEvent:
        event = PwmEvent(kind, time.monotonic(), cycles, reason, **fields)
        with self._listener_lock:
            self.events.append(event)
            listeners = list(self._listeners)
        for callback in listeners:
            callback(event)
        return event

    @abstractmethod
    def configure(self, period_s: float, duty: float, cycles: int) -> tuple[float, float]:
        """Set the drive; returns the actual (period_s, duty). Refused while running."""

    @abstractmethod
    def start(self) -> None:
        """Start the configured drive."""

    def retune(self, period_s: float, duty: float) -> tuple[float, float]:
        """Change period [s] and duty of the running drive without stopping it; returns
        the actual (period_s, duty). When the change takes effect, how the periods
        around it look and whether the count goes on are the source's (see its class);
        a ``retuned`` event follows once it is in effect. Refused when not running.

        This source cannot: raises ``Unsupported`` before anything is sent.
        """
        raise Unsupported(f"{getattr(self, 'name', type(self).__name__)}: cannot change period and duty "
                          f"while running; stop, configure and start again")

    @abstractmethod
    def stop(self) -> None:
        """Stop the drive at once, output low."""

    @abstractmethod
    def status(self) -> PwmStatus:
        """The source's state."""

    @abstractmethod
    def close(self) -> None:
        """Stop the output, then release the port."""

    def __enter__(self) -> "PwmSource":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
