"""Periodic orbits as fixed points of the n-period stroboscopic map, with exact Jacobians.

``ShootingMap(params).evaluate(z, parameters, n)`` returns P^n(z) for the reduced
state z = (Xr, Vr, Vc) at forcing phase 0 and parameters (T, D, P_d) [s, -, N],
with the exact monodromy matrix, the derivatives with respect to (T, D, P_d),
the capsule displacement over the n periods and its gradient, the orbit's
extremes and its mode sequence.  ``correct`` is Newton's method on the shooting
residual P^n(z) - z at fixed parameters.  ``ShootingMap(params, time_constant)``
with the coil's L/R > 0 [s] is the map under the RL excitation (every period
starting from the periodic current); the time constant is not a continuation
parameter.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sim_bench.continuation import variational as var
from sim_bench.model.events import next_zero
from sim_bench.model.events import extremes_rl
from sim_bench.model.modes import (
    P_TAU,
    P_VSCALE,
    P_XSCALE,
    homogeneous,
    mode_coefficients,
    mode_name,
    pack,
    rl_coefficients,
)
from sim_bench.model.stepper import (
    EVENT_COLUMNS,
    OK,
    S_FMAX,
    S_TK1,
    S_TK2,
    S_TSTICK,
    S_XRMAX,
    S_XRMIN,
    SEGMENT_COLUMNS,
)
from sim_bench.params import ModelParams

PARAMETERS = ("period", "duty", "force")
"""Names of the continuation parameters, in the order of the parameter vector (SI)."""


class OrbitError(RuntimeError):
    """The flow could not be advanced (mode switches chatter) or Newton failed."""


@dataclass(frozen=True, eq=False)
class MapEvaluation:
    """P^n at one reduced state and parameter vector, with its exact derivatives.

    z, image: (Xr, Vr, Vc) at t = 0 and t = nT [m, m/s, m/s]; parameters:
    (T, D, P_d) [s, -, N]; monodromy: dP^n/dz; parameter_jacobian: dP^n/d(T, D, P_d);
    displacement: Xc(nT) - Xc(0) [m] and displacement_gradient its derivative with
    respect to (z, T, D, P_d); max_force: max |fmc| [N]; xr_min, xr_max [m];
    stick_time, k1_time, k2_time: time spent stuck / in contact [s];
    modes: Table 1 codes of the mode sequence (segments of positive length).
    """

    z: np.ndarray
    parameters: np.ndarray
    multiplicity: int
    image: np.ndarray
    monodromy: np.ndarray
    parameter_jacobian: np.ndarray
    displacement: float
    displacement_gradient: np.ndarray
    max_force: float
    xr_min: float
    xr_max: float
    stick_time: float
    k1_time: float
    k2_time: float
    modes: tuple[int, ...]
    scales: np.ndarray = field(repr=False)
    segments: np.ndarray = field(repr=False)
    """recorded segments: start time [s], (Xr, Vr, Xc, Vc) at the start, contact, slip, forcing"""

    @property
    def residual(self) -> np.ndarray:
        """Shooting residual P^n(z) - z."""
        return self.image - self.z

    @property
    def residual_norm(self) -> float:
        """Scaled max-norm of the residual (the model's closure measure)."""
        return float(np.max(np.abs(self.residual) / self.scales))

    @property
    def orbit_time(self) -> float:
        """n T [s]."""
        return self.multiplicity * float(self.parameters[0])

    @property
    def velocity(self) -> float:
        """V_avg over the n periods (eq. 12) [m/s]."""
        return self.displacement / self.orbit_time

    @property
    def velocity_gradient(self) -> np.ndarray:
        """dV_avg / d(z, T, D, P_d)."""
        grad = self.displacement_gradient / self.orbit_time
        grad[3] -= self.velocity / float(self.parameters[0])
        return grad

    @property
    def multipliers(self) -> np.ndarray:
        """Floquet multipliers: eigenvalues of the monodromy matrix, largest modulus first."""
        mu = np.linalg.eigvals(self.monodromy)
        return mu[np.argsort(-np.abs(mu))]

    @property
    def stable(self) -> bool:
        """All Floquet multipliers inside the unit circle."""
        return bool(np.max(np.abs(self.multipliers)) < 1.0)

    @property
    def mode_names(self) -> tuple[str, ...]:
        """Table 1 names of the mode sequence."""
        return tuple(mode_name(code) for code in self.modes)


class ShootingMap:
    """The n-period stroboscopic map of the capsule model for one set of ModelParams and
    coil time constant [s] (0: the rectangle)."""

    def __init__(self, params: ModelParams, time_constant: float = 0.0):
        self.params = params
        self.time_constant = float(time_constant)
        self._segments = np.zeros((512, SEGMENT_COLUMNS))
        self._events = np.zeros((512, EVENT_COLUMNS))
        self._packed: dict[float, np.ndarray] = {}

    def packed(self, force: float) -> np.ndarray:
        """Kernel parameter vector for excitation amplitude ``force`` [N]."""
        p = self._packed.get(force)
        if p is None:
            if len(self._packed) > 64:
                self._packed.clear()
            p = self._packed[force] = pack(self.params, force, self.time_constant)
        return p

    def scales(self, force: float) -> np.ndarray:
        """Scales of (Xr, Vr, Vc) used in norms [m, m/s, m/s]."""
        p = self.packed(force)
        return np.array([p[P_XSCALE], p[P_VSCALE], p[P_VSCALE]])

    def evaluate(self, z, parameters, n: int = 1) -> MapEvaluation:
        """P^n(z) at parameters (T, D, P_d) with its exact derivatives."""
        z = np.asarray(z, dtype=float)
        lam = np.asarray(parameters, dtype=float)
        period, duty, force = float(lam[0]), float(lam[1]), float(lam[2])
        if not (period > 0 and 0 < duty < 1 and force >= 0 and np.all(np.isfinite(z))):
            raise OrbitError(f"map evaluated outside its domain: z={z}, (T, D, P_d)={lam}")
        p = self.packed(force)
        counts = np.zeros(2, dtype=np.int64)
        stats = np.zeros(6)
        sens = np.zeros((4, var.N_COLUMNS))
        u_end = np.zeros(4)
        while True:
            status = var.run_map(
                p, period, duty, force, z, int(n), self._segments, self._events, counts, stats, sens, u_end
            )
            if status != var.BUFFER_TOO_SMALL:
                break
            self._segments = np.zeros((2 * max(counts[0], self._segments.shape[0]), SEGMENT_COLUMNS))
            self._events = np.zeros((2 * max(counts[1], self._events.shape[0]), EVENT_COLUMNS))
        if status != OK:
            raise OrbitError(f"mode switches chatter without time advancing at (T, D, P_d)={lam}")
        rows = [var.R_XR, var.R_VR, var.R_VC]
        return MapEvaluation(
            z=z.copy(),
            parameters=lam.copy(),
            multiplicity=int(n),
            image=u_end[rows].copy(),
            monodromy=sens[np.ix_(rows, range(3))].copy(),
            parameter_jacobian=sens[np.ix_(rows, range(3, 6))].copy(),
            displacement=float(u_end[var.R_XC]),
            displacement_gradient=sens[var.R_XC].copy(),
            max_force=float(stats[S_FMAX]),
            xr_min=float(stats[S_XRMIN]),
            xr_max=float(stats[S_XRMAX]),
            stick_time=float(stats[S_TSTICK]),
            k1_time=float(stats[S_TK1]),
            k2_time=float(stats[S_TK2]),
            modes=_mode_sequence(self._segments, int(counts[0]), n * period),
            scales=self.scales(force),
            segments=self._segments[: int(counts[0])].copy(),
        )

    def correct(self, z, parameters, n: int = 1, *, tol: float = 1e-12, max_iterations: int = 40) -> MapEvaluation:
        """Damped Newton on P^n(z) - z = 0 at fixed parameters; returns the converged evaluation.

        A step is halved until the scaled residual falls: the map is piecewise
        smooth and full steps can cycle across a grazing contact.
        """
        ev = self.evaluate(z, parameters, n)
        for _ in range(max_iterations):
            if ev.residual_norm < tol:
                return ev
            try:
                step = -np.linalg.solve(ev.monodromy - np.eye(3), ev.residual)
            except np.linalg.LinAlgError as exc:
                raise OrbitError(f"singular shooting Jacobian at (T, D, P_d)={ev.parameters}") from exc
            for _ in range(30):
                try:
                    trial = self.evaluate(ev.z + step, parameters, n)
                except OrbitError:
                    step *= 0.5
                    continue
                if trial.residual_norm < ev.residual_norm:
                    break
                step *= 0.5
            else:
                break
            ev = trial
        if ev.residual_norm < 1e2 * tol:
            return ev
        raise OrbitError(f"Newton did not converge at (T, D, P_d)={ev.parameters}: residual {ev.residual_norm:.3g}")


def segment_table(ev: MapEvaluation, shooting: ShootingMap) -> list[tuple[int, float, float, float]]:
    """(mode code, duration [s], min Xr [m], max Xr [m]) of each positive-length segment, repeats merged."""
    p = shooting.packed(float(ev.parameters[2]))
    seg = ev.segments
    t_end = ev.orbit_time
    rows: list[list] = []
    for k in range(seg.shape[0]):
        stop = seg[k + 1, 0] if k + 1 < seg.shape[0] else t_end
        dt = stop - seg[k, 0]
        if dt <= 0.0:
            continue
        contact, slip, forcing = int(seg[k, 5]), int(seg[k, 6]), int(seg[k, 7])
        fe = float(ev.parameters[2]) if forcing == 1 else 0.0
        amp = seg[k, 8] - fe if p[P_TAU] > 0.0 else 0.0
        lo, hi = _xr_range(p, contact, slip, fe, seg[k, 1], seg[k, 2], dt, amp)
        code = 6 * contact + 2 * slip + forcing
        if rows and rows[-1][0] == code:
            rows[-1][1] += dt
            rows[-1][2] = min(rows[-1][2], lo)
            rows[-1][3] = max(rows[-1][3], hi)
        else:
            rows.append([code, dt, lo, hi])
    return [tuple(r) for r in rows]


def _xr_range(p, contact, slip, fe, xr0, vr0, dt, amp: float = 0.0) -> tuple[float, float]:
    """Extremes of Xr over one segment of the closed-form solution (RL amplitude ``amp`` [N])."""
    _, _, xeq, alpha, w0sq, _ = mode_coefficients(p, contact, slip, fe)
    if amp != 0.0:
        lam, b0, b1, delta = rl_coefficients(p, alpha, w0sq, amp)
        lo, hi = extremes_rl(xeq, xr0 - xeq - b0, vr0 + lam * b0 - b1, b0, b1, lam, delta, dt, alpha, w0sq, xr0, xr0)
        return float(lo), float(hi)
    z0, dz0 = xr0 - xeq, vr0
    ddz0 = -2.0 * alpha * dz0 - w0sq * z0
    values = [xr0, xeq + homogeneous(z0, dz0, dt, alpha, w0sq)[0]]
    t = 0.0
    for _ in range(1000):
        t = next_zero(dz0, ddz0, t, alpha, w0sq)
        if not t < dt:
            break
        values.append(xeq + homogeneous(z0, dz0, t, alpha, w0sq)[0])
    return min(values), max(values)


def _mode_sequence(segments: np.ndarray, n_segments: int, t_end: float) -> tuple[int, ...]:
    """Codes of the recorded segments of positive length, consecutive repeats merged."""
    if n_segments == 0:
        return ()
    seg = segments[:n_segments]
    stops = np.append(seg[1:, 0], t_end)
    keep = stops - seg[:, 0] > 0.0
    codes = (6 * seg[keep, 5] + 2 * seg[keep, 6] + seg[keep, 7]).astype(int)
    out: list[int] = []
    for code in codes:
        if not out or out[-1] != code:
            out.append(int(code))
    return tuple(out)
