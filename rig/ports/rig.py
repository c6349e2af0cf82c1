"""The rig: the instruments a campaign drives, built for the bench or for the digital twin.

A :class:`Rig` holds a PWM source (``rig.instruments.pwm_source.PwmSource``), a DC
supply, a camera, the coil calibration (force → supply voltage) and the safety limits.
:meth:`Rig.deenergise` is the one way the coil is made safe: PWM stopped, supply output
off, each attempted even when the other fails; it may be called from any thread.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, NamedTuple, Protocol

import numpy as np

from rig.instruments.errors import GarbledReply, ReadbackMismatch, ReplyTimeout
from rig.instruments.pwm_source import PwmSource
from rig.engine.safety import ForceToVoltage, SafetyLimits
from sim_bench.params import ModelParams

log = logging.getLogger(__name__)


class Supply(Protocol):
    """What the runner needs of the programmable DC supply (``rig.instruments.ka3005p``), SI units."""

    identity: str

    def set_voltage(self, voltage_V: float) -> None: ...
    def set_current_limit(self, current_A: float) -> None: ...
    def output_on(self) -> None: ...
    def output_off(self) -> None: ...
    def status(self): ...
    def measure(self) -> tuple[float, float]: ...
    def close(self) -> None: ...


class SerializedSupply:
    """A supply whose every command is exclusive: the engine's read-backs and an emergency
    stop from another thread never interleave their bytes on the one serial line."""

    def __init__(self, supply: Supply):
        self.inner = supply
        self._lock = threading.RLock()

    @property
    def identity(self) -> str:
        return str(getattr(self.inner, "identity", ""))

    def _call(self, name: str, *args):
        with self._lock:
            return getattr(self.inner, name)(*args)

    def set_voltage(self, voltage_V: float) -> None:
        self._call("set_voltage", voltage_V)

    def set_current_limit(self, current_A: float) -> None:
        self._call("set_current_limit", current_A)

    def output_on(self) -> None:
        self._call("output_on")

    def output_off(self) -> None:
        self._call("output_off")

    def status(self):
        return self._call("status")

    def measure(self) -> tuple[float, float]:
        return self._call("measure")

    def close(self) -> None:
        self._call("close")


class Frame(NamedTuple):
    """One camera frame: BGR image and its timestamp [s, host monotonic clock, mid-exposure]."""

    image: np.ndarray
    t: float


class Camera(Protocol):
    """A camera that films a trial: frames between :meth:`start` and :meth:`stop`.

    With a ``sink`` each frame goes to ``sink(frame)`` as it is taken (on the camera's
    thread) and is not kept: :meth:`stop` then returns no frames. Without one, :meth:`stop`
    returns them all. A camera with a clock of its own also has ``camera_time(t)``: its
    timestamp [s] of the frame stamped ``t`` and that clock's name, or None
    (``rig.data.records.CameraTimestamp``).
    """

    fps: float

    def start(self, sink: Callable[[Frame], None] | None = None) -> None: ...
    def stop(self) -> list[Frame]: ...
    def close(self) -> None: ...


TRANSIENT = (ReplyTimeout, GarbledReply, ReadbackMismatch)
STOP_PWM = "stop the PWM"
SUPPLY_OFF = "switch the supply output off"


def steps_done(failures: list[str]) -> tuple[bool, bool]:
    """Whether :meth:`Rig.deenergise` stopped the PWM and switched the supply off, from its failures."""
    return (not any(STOP_PWM in failure for failure in failures),
            not any(SUPPLY_OFF in failure for failure in failures))
RETRY_PAUSE_S = 0.1


def retried(action: Callable, *args, attempts: int = 3):
    """``action(*args)``, repeated after a transient instrument error (a lost or garbled
    reply, a read-back that did not match); a dead port or any other error is raised at once."""
    for attempt in range(attempts):
        try:
            return action(*args)
        except TRANSIENT as error:
            if attempt == attempts - 1:
                raise
            log.warning("%s; retrying (%d of %d)", error, attempt + 2, attempts)
            time.sleep(RETRY_PAUSE_S)


@dataclass
class Rig:
    """Instruments and calibration of one bench (``kind`` ``bench``) or of the twin (``sim``).

    ``warm_ups`` are ``(what, action)`` steps the engine runs once before the first
    trial, while nothing is energised, so that no trial waits for them (the twin
    compiles its world's integrator); ``before_trial`` runs just before the supply
    output goes on (the twin puts the capsule back on its start mark);
    ``truth(t0, t1)`` gives the twin's true trajectory rows (t [s], X_c [m], X_r [m],
    force [N]); ``truth_values()`` the physical values the twin used in the trial just run
    (edge units, named with them); ``twin`` holds the simulated devices and world by name (empty on the
    bench).
    """

    kind: str
    pwm: PwmSource
    supply: Supply
    camera: Camera
    coil: ForceToVoltage
    limits: SafetyLimits
    model_params: ModelParams
    description: dict = field(default_factory=dict)
    warm_ups: list[tuple[str, Callable[[], None]]] = field(default_factory=list)
    before_trial: Callable[[], None] | None = None
    truth: Callable[[float, float], np.ndarray] | None = None
    truth_values: Callable[[], dict] | None = None
    closers: list[Callable[[], None]] = field(default_factory=list)
    twin: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._safe_lock = threading.Lock()
        if not isinstance(self.supply, SerializedSupply):
            self.supply = SerializedSupply(self.supply)

    def deenergise(self) -> list[str]:
        """Stop the PWM and switch the supply output off, each tried up to three times;
        returns the failures (empty when safe). An interrupt (Ctrl-C, SIGTERM) during one
        step does not skip the other: it is raised once both have been tried."""
        failures = []
        interrupt: BaseException | None = None
        with self._safe_lock:
            for what, action in ((STOP_PWM, self.pwm.stop), (SUPPLY_OFF, self.supply.output_off)):
                try:
                    retried(action, attempts=3)
                except Exception as error:
                    failures.append(f"could not {what}: {error}")
                    log.error("could not %s: %s", what, error)
                except BaseException as error:
                    interrupt = interrupt or error
        if interrupt is not None:
            raise interrupt
        return failures

    def identities(self) -> dict:
        """Instrument identities and firmware versions, for the recording's metadata."""
        out = {"rig": self.kind, **self.description}
        out["pwm"] = dict(getattr(self.pwm, "identity", {}) or {})
        out["supply"] = self.supply.identity
        return out

    def close(self) -> None:
        """De-energise, then release every instrument (the twin's devices last)."""
        self.deenergise()
        for closer in (self.camera.close, self.pwm.close, self.supply.close, *self.closers):
            try:
                closer()
            except Exception as error:
                log.warning("closing the rig: %s", error)

    def __enter__(self) -> "Rig":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
