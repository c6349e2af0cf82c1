"""The digital twin's world: what the simulated instruments output, turned into capsule motion.

The amplifier's output follows the PWM source, with the swing set by the supply (both
read from the simulated devices' recorded histories through a :class:`DriveSource`).
The coil current rises and falls with the winding's time constant L/R; the force on the
magnet is that current times the coil's pull per ampere at the magnet's *current*
distance from the coil; the capsule model is integrated with this force.

The world deliberately differs from the model (each difference configurable in
:class:`WorldConfig`):

- intestinal friction that depends on the sliding velocity, the law of paper §2.2,
  8.778·|V_c|^0.25 + 2.518. Read as F_f [mN] with V_c [m/s] it gives 4.1–7.5 mN at
  sliding speeds of 1–100 mm/s (read with V_c in mm/s it would exceed the Coulomb P_f =
  7.8 mN at every speed above 0.8 mm/s and stop the capsule, so m/s it is). Used as is
  (``friction="velocity"``), its sliding friction is well below P_f and the capsule runs
  about three times faster than the model, which contradicts the paper's remark that the
  dynamics were "almost the same" as with Coulomb friction; the default
  ``"velocity-scaled"`` keeps the law's shape and scales it to equal P_f at
  ``friction_reference_speed``. Break-away from rest needs the static μ(M_m + M_c)g.
- the coil pushes the magnet away from itself, so the force falls as the capsule moves
  forward: by default exponentially over ``falloff_length``; with ``falloff="coil"``
  through the coil model's pull at the magnet's actual distance (steep: about 8 % per mm
  at 40 mm for the default coil);
- the RL rise of the coil current instead of a rectangular force;
- a small random scatter of the physical parameters around their nominal values, and of
  the friction from one trial to the next, so that repeats differ.

Two disturbances, off by default, test closed-loop control: a friction step (every
friction force, break-away and sliding, multiplied by ``friction_step_factor`` from
``friction_step_time_s`` after the capsule was put on its start mark) and a friction patch
(multiplied by ``friction_patch_factor`` while the capsule's displacement from its start
mark lies in [``friction_patch_start_m``, ``friction_patch_end_m``)); inside a patch after
the step both factors apply.

Integration is a fixed-step semi-implicit Euler scheme compiled with numba (5 µs steps,
over 200 per contact oscillation of the stiffer end stop), with the stick–slip switch
resolved per step; it runs far faster than real time. The compiled integrator releases
the GIL, so that the simulated instruments' serving threads keep answering while the
camera thread advances the world; :meth:`World.warm_up` compiles it ahead of the first
trial.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Protocol

import numba
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from sim_bench.model.fixed_step import capsule_step
from sim_bench.params import ModelParams
from sim_bench.row_spool import RowSpool


class DriveSource(Protocol):
    """The amplifier output as the simulated instruments actually produced it."""

    def segments(self, t0: float, t1: float) -> list[tuple[float, float]]:
        """Piecewise-constant amplifier output voltage over [t0, t1): ``[(t_start, volts), ...]``,
        the first entry starting at ``t0`` [s, rig clock]."""


class CoilForce(Protocol):
    """What the world needs of the coil model (``sim_bench.coil.CoilDrive``)."""

    coil_resistance: float
    coil_inductance: float

    def force_per_amp(self, position_m): ...


class WorldConfig(BaseModel):
    """How the twin's world differs from the model. SI units."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    params: ModelParams = Field(default_factory=ModelParams, description="nominal capsule parameters")
    friction: str = Field("velocity-scaled", pattern="^(velocity|velocity-scaled|coulomb)$",
                          description="sliding friction law")
    friction_gain_mN: float = Field(8.778, ge=0, description="a in F_f[mN] = a·|V[m/s]|^b + c")
    friction_exponent: float = Field(0.25, gt=0, description="b")
    friction_offset_mN: float = Field(2.518, ge=0, description="c")
    friction_reference_speed: float = Field(0.01, gt=0, description="speed at which the scaled law equals P_f [m/s]")
    coil_distance: float = Field(0.040, gt=0, description="coil mid-plane to the magnet at the start mark [m]")
    falloff: str = Field("exponential", pattern="^(exponential|coil|none)$",
                         description="how the force falls as the magnet moves away from the coil")
    falloff_length: float = Field(0.1, gt=0, description="e-folding length of the exponential falloff [m]")
    coil_dynamics: bool = Field(True, description="RL rise of the coil current (else ideal rectangular force)")
    scatter: float = Field(0.03, ge=0, le=0.3, description="relative standard deviation of k, c, mu, k1, k2")
    trial_scatter: float = Field(0.03, ge=0, le=0.3,
                                 description="relative standard deviation of the friction from one trial to the next "
                                             "(the intestine is not the same everywhere the capsule is put down)")
    seed: int = 0
    dt: float = Field(5e-6, gt=0, le=1e-4, description="integration step [s]")
    record_dt: float = Field(2.5e-4, gt=0, description="interval of the recorded trajectory [s]")
    record_window_s: float | None = Field(None, gt=0, allow_inf_nan=False,
                                          description="keep the trajectory at record_dt only this far back [s], for a "
                                                      "live twin filmed for minutes (None: all since the reset)")
    history_dt: float = Field(2e-3, gt=0, allow_inf_nan=False,
                              description="interval of the trajectory's long-term record, history() [s]")
    friction_step_time_s: float = Field(0.0, ge=0, allow_inf_nan=False,
                                        description="time after the capsule was put on its start mark from which "
                                                    "friction_step_factor applies [s]")
    friction_step_factor: float = Field(1.0, gt=0, allow_inf_nan=False,
                                        description="factor on the break-away and sliding friction from "
                                                    "friction_step_time_s on (1: no step)")
    friction_patch_start_m: float = Field(0.0, allow_inf_nan=False,
                                          description="capsule displacement from its start mark where the patch begins [m]")
    friction_patch_end_m: float = Field(0.0, allow_inf_nan=False,
                                        description="capsule displacement from its start mark where the patch ends [m]")
    friction_patch_factor: float = Field(1.0, gt=0, allow_inf_nan=False,
                                         description="factor on the break-away and sliding friction inside the patch "
                                                     "(1: no patch)")

    @model_validator(mode="after")
    def _patch_has_length(self) -> "WorldConfig":
        if self.friction_patch_factor != 1.0 and not self.friction_patch_end_m > self.friction_patch_start_m:
            raise ValueError(f"friction_patch_end_m ({self.friction_patch_end_m}) must exceed friction_patch_start_m "
                             f"({self.friction_patch_start_m}) when friction_patch_factor is not 1")
        return self

    def disturbance(self) -> np.ndarray:
        """[step time after reset [s], step factor, patch start [m], patch end [m], patch factor] for the kernel."""
        return np.array([self.friction_step_time_s, self.friction_step_factor, self.friction_patch_start_m,
                         self.friction_patch_end_m, self.friction_patch_factor])


@dataclass(frozen=True)
class Physical:
    """The world's actual parameter values (nominal values with their scatter)."""

    m_magnet: float
    m_capsule: float
    k: float
    c: float
    k1: float
    k2: float
    gap1: float
    gap2: float
    static_friction: float  # break-away force [N]


def scattered(params: ModelParams, scatter: float, seed: int) -> Physical:
    """Nominal parameters with a relative Gaussian scatter (clipped at 3 sigma) on k, c, μ, k1, k2."""
    rng = np.random.default_rng(seed)

    def vary(value: float) -> float:
        return float(value * (1.0 + scatter * np.clip(rng.standard_normal(), -3, 3)))

    mu = vary(params.mu)
    return Physical(
        m_magnet=params.m_magnet,
        m_capsule=params.m_capsule,
        k=vary(params.k),
        c=vary(params.c),
        k1=vary(params.k1),
        k2=vary(params.k2),
        gap1=params.gap1,
        gap2=params.gap2,
        static_friction=mu * (params.m_magnet + params.m_capsule) * params.g,
    )


@numba.njit(cache=True, nogil=True)
def _disturbance_factor(t_since_reset, xc, disturbance):
    """The factor on every friction force at ``t_since_reset`` [s] and capsule displacement ``xc`` [m]
    (``disturbance`` as :meth:`WorldConfig.disturbance`)."""
    factor = disturbance[1] if t_since_reset >= disturbance[0] else 1.0
    if disturbance[2] <= xc < disturbance[3]:
        factor *= disturbance[4]
    return factor


@numba.njit(cache=True, nogil=True)
def _integrate(state, t0, t1, dt, volts, resistance, inductance, phys, friction, table_z, table_f,
               dynamics, record_dt, next_record, out, t_reset, disturbance):
    """Advance ``state`` = [xc, vc, xm, vm, current] from t0 to t1 [s] at constant amplifier
    output ``volts``; write (t, xc, xr, force) rows into ``out`` at every record time.
    The friction of ``phys`` and ``friction`` is multiplied by the disturbance factor at the
    time since ``t_reset`` [s] and the capsule's displacement (``_disturbance_factor``).
    Returns (number of rows written, next record time)."""
    xc, vc, xm, vm, cur = state[0], state[1], state[2], state[3], state[4]
    steps = int(math.ceil((t1 - t0) / dt - 1e-9))
    if steps < 1:
        steps = 1
    h = (t1 - t0) / steps
    final = volts / resistance
    decay = math.exp(-h * resistance / inductance) if dynamics else 0.0
    scaled_phys = phys.copy()
    scaled_friction = friction.copy()
    factor = 1.0
    rows = 0
    t = t0
    for _ in range(steps):
        now = _disturbance_factor(t - t_reset, xc, disturbance)
        if now != factor:
            factor = now
            scaled_phys[8] = phys[8] * factor
            scaled_friction[1] = friction[1] * factor
            scaled_friction[3] = friction[3] * factor
        per_amp = np.interp(xm, table_z, table_f)
        force = cur * per_amp
        xc, vc, xm, vm = capsule_step(xc, vc, xm, vm, force, h, scaled_phys, scaled_friction)
        cur = final + (cur - final) * decay
        t += h
        while next_record <= t + 1e-12 and rows < out.shape[0]:
            out[rows, 0] = next_record
            out[rows, 1] = xc
            out[rows, 2] = xm - xc
            out[rows, 3] = force
            rows += 1
            next_record += record_dt
    state[0], state[1], state[2], state[3], state[4] = xc, vc, xm, vm, cur
    return rows, next_record


@dataclass(frozen=True)
class SquareWaveDrive:
    """An ideal rectangular amplifier output: ``volts`` while (t - t_start) mod period < duty·period,
    for ``cycles`` periods from ``t_start`` [s] (0 = forever); 0 V otherwise."""

    period: float
    duty: float
    volts: float
    t_start: float = 0.0
    cycles: int = 0

    def segments(self, t0: float, t1: float) -> list[tuple[float, float]]:
        end = math.inf if self.cycles == 0 else self.t_start + self.cycles * self.period
        edges: list[tuple[float, float]] = []
        n = max(0, math.floor((t0 - self.t_start) / self.period))
        while True:
            start = self.t_start + n * self.period
            if start >= t1 or start >= end:
                break
            edges.append((start, self.volts))
            edges.append((start + self.duty * self.period, 0.0))
            n += 1
        edges.append((end, 0.0)) if end < t1 else None
        level = 0.0
        out = [(t0, 0.0)]
        for t, v in edges:
            if t <= t0:
                level = v
                out[0] = (t0, level)
            elif t < t1:
                out.append((t, v))
        return out


class RecordedDrive:
    """The amplifier output from the instruments' recorded histories.

    ``drive_trace(since)`` gives the PWM output's level changes ``[(t, 0|1), ...]``;
    ``supply_trace(since)`` the supply's output voltage changes ``[(t, volts), ...]`` (0 V
    while its output is off); each from the change in force at ``since`` [s] on. The amplifier gives the supply's voltage while the PWM is
    high, 0 V otherwise. Times are the host's monotonic clock [s].
    """

    def __init__(self, drive_trace, supply_trace):
        self.drive_trace = drive_trace
        self.supply_trace = supply_trace

    def segments(self, t0: float, t1: float) -> list[tuple[float, float]]:
        changes = sorted(
            [(t, "pwm", float(v)) for t, v in self.drive_trace(t0) if t < t1]
            + [(t, "supply", float(v)) for t, v in self.supply_trace(t0) if t < t1]
        )
        level, volts = 0.0, 0.0
        out: list[tuple[float, float]] = []
        for t, which, value in changes:
            if which == "pwm":
                level = value
            else:
                volts = value
            output = volts if level > 0 else 0.0
            if t <= t0:
                out = [(t0, output)]
            elif not out or out[-1][1] != output:
                out.append((t, output))
        return out or [(t0, 0.0)]


class World:
    """The twin's physical world; thread-safe (the camera thread advances it, the runner resets it)."""

    def __init__(self, config: WorldConfig, coil: CoilForce, drive: DriveSource, t_start: float):
        self.config = config
        self.coil = coil
        self.drive = drive
        self.physical = scattered(config.params, config.scatter, config.seed)
        self._lock = threading.Lock()
        self._phys = np.array([
            self.physical.m_magnet, self.physical.m_capsule, self.physical.k, self.physical.c, self.physical.k1,
            self.physical.k2, self.physical.gap1, self.physical.gap2, self.physical.static_friction,
        ])
        self._friction_base = self._friction_law()
        self._static_base = self.physical.static_friction
        self._friction = self._friction_base.copy()
        self._rng = np.random.default_rng([config.seed, 1])
        self.friction_factor = 1.0
        self._table_z = np.linspace(-0.03, 0.12, 3001)
        self._table_f = self._pull_table(self._table_z)
        self._inductance = coil.coil_inductance if config.coil_dynamics else 1e-12
        self._disturbance = config.disturbance()
        self._track = np.empty((4096, 4))
        self._history = RowSpool(4)
        self._history_every = max(1, int(round(config.history_dt / config.record_dt)))
        self._reset_locked(t_start)

    def _friction_law(self) -> np.ndarray:
        """[law on?, a, b, c] of the sliding friction a·|V|^b + c [N, m/s] for the kernel."""
        cfg = self.config
        if cfg.friction == "coulomb":
            return np.array([0.0, 0.0, 1.0, 0.0])
        a, b, c = cfg.friction_gain_mN * 1e-3, cfg.friction_exponent, cfg.friction_offset_mN * 1e-3
        if cfg.friction == "velocity-scaled":
            scale = self.physical.static_friction / (a * cfg.friction_reference_speed**b + c)
            a, c = a * scale, c * scale
        return np.array([1.0, a, b, c])

    def _pull_table(self, displacement: np.ndarray) -> np.ndarray:
        """Coil push per ampere [N/A] against the magnet's displacement from its start mark [m]."""
        cfg = self.config
        at_start = abs(float(np.asarray(self.coil.force_per_amp(cfg.coil_distance))))
        if cfg.falloff == "coil":
            return np.abs(np.asarray(self.coil.force_per_amp(cfg.coil_distance + displacement), dtype=float))
        if cfg.falloff == "exponential":
            return at_start * np.exp(-displacement / cfg.falloff_length)
        return np.full_like(displacement, at_start)

    def _reset_locked(self, t: float) -> None:
        current = getattr(self, "_state", np.zeros(5))[4]
        self._state = np.array([0.0, 0.0, 0.0, 0.0, current])
        self._time = t
        self._t_reset = t
        self._next_record = t
        self._recorded = 0
        self._history.clear()
        self._total = 0

    def reset(self, t: float) -> None:
        """Put the capsule back on its start mark at rest (the operator's job between trials),
        the world's time moved on to ``t`` [s]; the coil's current is kept and the friction
        where the capsule now lies drawn afresh (``trial_scatter``)."""
        with self._lock:
            if t > self._time and any(volts != 0.0 for _, volts in self.drive.segments(self._time, t)):
                self.advance_locked(t)
            else:
                self._coast_locked(t)
            self._reset_locked(t)
            factor = 1.0 + self.config.trial_scatter * float(np.clip(self._rng.standard_normal(), -3, 3))
            self.friction_factor = factor
            self._phys[8] = self._static_base * factor
            self._friction = self._friction_base.copy()
            self._friction[1] *= factor
            self._friction[3] *= factor

    def trial_values(self) -> dict:
        """The physical values the world runs the current trial with, in edge units (named
        with them): the scattered parameters, the static friction with this trial's factor,
        the friction law and falloff, the coil's pull per ampere at the start mark and L/R."""
        cfg, phys = self.config, self.physical
        with self._lock:
            static = float(self._phys[8])
            factor = float(self.friction_factor)
        return {
            "m_magnet_g": phys.m_magnet * 1e3, "m_capsule_g": phys.m_capsule * 1e3, "k_N_m": phys.k, "c_N_s_m": phys.c,
            "k1_N_m": phys.k1, "k2_N_m": phys.k2, "gap1_mm": phys.gap1 * 1e3, "gap2_mm": phys.gap2 * 1e3,
            "static_friction_mN": static * 1e3, "friction_factor": factor, "friction": cfg.friction, "falloff": cfg.falloff,
            "coil_dynamics": cfg.coil_dynamics, "pull_per_amp_mN_A": float(self._table_f[np.searchsorted(self._table_z, 0.0)]) * 1e3,
            "coil_time_constant_ms": (self._inductance / self.coil.coil_resistance) * 1e3 if cfg.coil_dynamics else 0.0,
        }

    @property
    def time(self) -> float:
        """The world's current time [s, rig clock]."""
        return self._time

    def _coast_locked(self, t: float) -> None:
        """Move the world's time on to ``t`` [s] while nothing drove the coil: its current
        decays through L/R, and the capsule, about to be put back, is not integrated (a rig
        left idle for minutes would otherwise integrate every 5 µs of it before the trial)."""
        if t <= self._time:
            return
        if self.config.coil_dynamics and self._inductance > 0:
            self._state[4] *= math.exp(-(t - self._time) * self.coil.coil_resistance / self._inductance)
        else:
            self._state[4] = 0.0
        self._time = t

    def advance_to(self, t: float) -> None:
        """Integrate up to time ``t`` [s] with the drive the instruments produced meanwhile."""
        with self._lock:
            self.advance_locked(t)

    def advance_locked(self, t: float) -> None:
        if t <= self._time:
            return
        segments = self.drive.segments(self._time, t)
        bounds = [s for s, _ in segments[1:]] + [t]
        out = np.empty((int((t - self._time) / self.config.record_dt) + 2, 4))
        for (start, volts), end in zip(segments, bounds):
            if end <= start:
                continue
            rows, self._next_record = self._run_integrator(self._state, start, end, volts, self._next_record, out)
            if rows:
                self._record(out[:rows])
        self._time = t

    def _record(self, rows: np.ndarray) -> None:
        """Append trajectory rows to the trial's record, a buffer that doubles when full (the
        camera reads it at every frame: no copy of the whole record per read), and every
        ``history_dt`` of them to the history; with ``record_window_s``, rows older than that
        are let go from the record once it spans twice as long."""
        every = self._history_every
        first = (-self._total) % every
        self._history.extend(rows[first::every])
        self._track, self._recorded = _appended(self._track, self._recorded, rows)
        self._total += rows.shape[0]
        window = self.config.record_window_s
        if window is not None and self._track[self._recorded - 1, 0] - self._track[0, 0] > 2 * window:
            drop = int(np.searchsorted(self._track[: self._recorded, 0], self._track[self._recorded - 1, 0] - window))
            self._track[: self._recorded - drop] = self._track[drop: self._recorded]
            self._recorded -= drop

    def _run_integrator(self, state: np.ndarray, t0: float, t1: float, volts: float, next_record: float,
                   out: np.ndarray) -> tuple[int, float]:
        """The compiled integrator from ``t0`` to ``t1`` [s] at amplifier output ``volts`` [V]."""
        cfg = self.config
        return _integrate(
            state, float(t0), float(t1), float(cfg.dt), float(volts), float(self.coil.coil_resistance), float(self._inductance),
            self._phys, self._friction, self._table_z, self._table_f, bool(cfg.coil_dynamics), float(cfg.record_dt),
            float(next_record), out, float(self._t_reset), self._disturbance,
        )

    def warm_up(self) -> None:
        """Compile the integrator (or load it from numba's cache) by integrating a few steps
        of a scratch copy of the state, so that no trial waits for the compiler; the
        world itself is left as it was."""
        with self._lock:
            out = np.empty((2, 4))
            self._run_integrator(self._state.copy(), 0.0, 4 * self.config.dt, 0.0, 0.0, out)

    def trajectory(self) -> np.ndarray:
        """Rows (t [s], x_capsule [m], x_relative [m], force [N]) recorded since the last reset
        every ``record_dt`` (with ``record_window_s``: at least that far back)."""
        with self._lock:
            return self._track[: self._recorded].copy()

    def history(self) -> np.ndarray:
        """The same rows every ``history_dt`` since the last reset, however long ago (the
        older ones are kept in a temporary file, :class:`RowSpool`)."""
        with self._lock:
            return self._history.rows()

    def capsule_position(self, times: np.ndarray | float) -> np.ndarray:
        """Capsule displacement [m] from its start mark at ``times`` [s] (advancing as needed;
        from the history where the record has let the time go)."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        with self._lock:
            self.advance_locked(float(times.max()))
            if self._recorded == 0:
                return np.zeros(times.shape)
            rows = self._track[: self._recorded]
            if times.min() < rows[0, 0] and len(self._history):
                older = self._history.rows()
                rows = np.concatenate([older[older[:, 0] < rows[0, 0]], rows])
            first = max(0, int(np.searchsorted(rows[:, 0], times.min())) - 1)
            last = int(np.searchsorted(rows[:, 0], times.max(), side="right")) + 1
            return np.interp(times, rows[first:last, 0], rows[first:last, 1])


def _appended(buffer: np.ndarray, used: int, rows: np.ndarray) -> tuple[np.ndarray, int]:
    """``rows`` written after the first ``used`` rows of ``buffer``, which doubles when full;
    (the buffer, rows used)."""
    end = used + rows.shape[0]
    if end > buffer.shape[0]:
        grown = np.empty((max(end, 2 * buffer.shape[0]), buffer.shape[1]))
        grown[:used] = buffer[:used]
        buffer = grown
    buffer[used:end] = rows
    return buffer, end
