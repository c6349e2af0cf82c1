"""Simulated displacement sensor on a pty watching the twin's free-vibration test.

A block of ``mass_kg`` on the capsule's helical spring (``ModelParams`` k and c unless
given) is held at ``amplitude_m`` from rest and let go when :meth:`release` says; the
motion after the release is the exact damped cosine of
:func:`sim_bench.calibration_data.free_vibration`. The sensor reads the stand-off
``stand_off_m`` plus the displacement with white noise ``noise_m``.

``protocol`` ``stream``: one number per line (mm, ``%.5f``) at ``rate_hz``, sample n at
n / rate_hz after the start, sent in real time (lines due are sent every couple of
milliseconds). ``keyence-lk-g``: answers each ``M1`` poll with ``M1,+01.2345`` (mm) at
the host time of the poll. Times are the host's ``time.monotonic()`` [s].
"""

from __future__ import annotations

import math
import time

import numpy as np

from sim_bench.calibration_data import free_vibration
from sim_bench.devices.pty_port import PtyPort
from sim_bench.devices.served_device import ServedDevice
from sim_bench.params import ModelParams

PROTOCOLS = ("stream", "keyence-lk-g")
TICK_S = 0.002


class SimulatedDisplacementSensor(ServedDevice):
    """The sensor on ``path``; use as a context manager or call ``close()``."""

    def __init__(self, protocol: str = "stream", rate_hz: float = 1000.0, mass_kg: float = 5.0e-3,
                 stiffness: float = ModelParams().k, damping: float = ModelParams().c, amplitude_m: float = 2.0e-3,
                 stand_off_m: float = 30.0e-3, noise_m: float = 3.0e-6, seed: int | None = None):
        if protocol not in PROTOCOLS:
            raise ValueError(f"displacement sensor protocol {protocol!r} is not one of {', '.join(PROTOCOLS)}")
        self.protocol = protocol
        self.rate_hz = rate_hz
        self.amplitude_m = amplitude_m
        self.stand_off_m = stand_off_m
        self.noise_m = noise_m
        omega_n = math.sqrt(stiffness / mass_kg)
        zeta = damping / (2.0 * math.sqrt(stiffness * mass_kg))
        self._sigma = zeta * omega_n
        self._omega_d = omega_n * math.sqrt(1.0 - zeta**2)
        self._rng = np.random.default_rng(seed)
        self._release_at = math.inf
        self.polls = 0
        self.port = PtyPort()
        self.path = self.port.path
        self._t0 = time.monotonic()
        self._serve(("sim-displacement-sensor", self._serve_stream if protocol == "stream" else self._serve_polls))

    def _release(self) -> None:
        self.port.close()

    def release(self, after_s: float = 0.0) -> None:
        """Let the block go ``after_s`` [s] from now."""
        self._release_at = time.monotonic() + after_s

    def reading_m(self, t_s: np.ndarray) -> np.ndarray:
        """What the sensor reads at host times ``t_s`` [s]: stand-off, motion and noise [m]."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        since = np.clip(t - self._release_at, 0.0, None) if math.isfinite(self._release_at) else np.zeros_like(t)
        motion = free_vibration(since, self.amplitude_m, self._sigma, self._omega_d, 0.0)
        return self.stand_off_m + motion + self._rng.normal(0.0, self.noise_m, t.size)

    def _serve_stream(self) -> None:
        sent = 0
        while not self._closing.is_set():
            due = int((time.monotonic() - self._t0) * self.rate_hz) + 1
            if due > sent:
                values = self.reading_m(self._t0 + np.arange(sent, due) / self.rate_hz)
                self.port.write("".join(f"{v * 1e3:.5f}\n" for v in values).encode("ascii"))
                sent = due
            time.sleep(TICK_S)

    def _serve_polls(self) -> None:
        buffer = bytearray()
        while not self._closing.is_set():
            if not self.port.wait_readable(TICK_S * 10):
                continue
            buffer += self.port.read()
            while (end := buffer.find(b"\r")) >= 0:
                command = bytes(buffer[:end]).strip()
                del buffer[: end + 1]
                if command == b"M1":
                    self.polls += 1
                    value_mm = float(self.reading_m(time.monotonic())[0]) * 1e3
                    self.port.write(b"M1,%+08.4f\r" % value_mm)
                else:
                    self.port.write(b"ER," + command[:2] + b",00\r")
