"""Independent reference solution of the capsule model with scipy ``solve_ivp``.

Used only as a baseline by the tests and the model benchmark: it integrates the
first-order system (5) mode by mode with an adaptive Runge-Kutta method and
terminal event functions for every mode switch, so it shares no code with the
closed-form solver.  With ``excitation.time_constant`` tau > 0 the excitation force
is the RL current's, Fe(t) = Fe_inf + (Fe(t_phase) - Fe_inf) exp(-(t - t_phase) / tau)
within each forcing phase, evaluated inside the right-hand side; steady orbits start
every period from the periodic current, which this module derives on its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from sim_bench.params import Excitation, ModelParams


@dataclass(frozen=True)
class ReferenceOrbit:
    """V_avg [m/s], A_f [N], orbit multiplicity and forcing periods simulated."""

    velocity: float
    max_force: float
    multiplicity: int
    periods: int
    converged: bool


class IvpReference:
    """The model as an ODE with discrete mode flags (contact, slip) for ``solve_ivp``."""

    def __init__(self, params: ModelParams, excitation: Excitation, rtol: float = 1e-11, method: str = "DOP853"):
        self.p = params
        self.ex = excitation
        self.pf = params.friction_force
        self.rtol = rtol
        self.method = method
        self.x_scale = (excitation.force + self.pf) / params.k + params.gap1 + params.gap2
        self.v_scale = self.x_scale * np.sqrt(params.k / params.m_magnet)
        self.tau = excitation.time_constant

    def periodic_start_force(self) -> float:
        """Fe [N] at phase 0 of the periodic RL current: the fixed point of one period's
        rise, 1 - (1 - f) e^{-DT/tau}, then decay, times e^{-(1-D)T/tau}."""
        if self.tau == 0.0:
            return 0.0
        rise = np.exp(-self.ex.duty * self.ex.period / self.tau)
        fall = np.exp(-(1.0 - self.ex.duty) * self.ex.period / self.tau)
        # f = (P + (f - P) rise) fall
        return float(self.ex.force * (1.0 - rise) * fall / (1.0 - rise * fall))

    def forcing(self, on: bool, t_phase: float, fe_phase: float):
        """Fe(t) [N] in a forcing phase that starts at t_phase with Fe = fe_phase."""
        target = self.ex.force if on else 0.0
        if self.tau == 0.0:
            return lambda t: target
        tau = self.tau
        return lambda t: target + (fe_phase - target) * np.exp(-(t - t_phase) / tau)

    def fmc(self, contact: int, xr: float, vr: float) -> float:
        p = self.p
        f = p.k * xr + p.c * vr
        if contact == 1:
            f += p.k1 * (xr - p.gap1)
        elif contact == 2:
            f += p.k2 * (xr + p.gap2)
        return f

    def rhs(self, contact: int, slip: int, fe):
        p = self.p

        def f(t, y):
            xm, vm, xc, vc = y
            fmc = self.fmc(contact, xm - xc, vm - vc)
            am = (fe(t) - fmc) / p.m_magnet
            ac = 0.0 if slip == 0 else (fmc - slip * self.pf) / p.m_capsule
            return [vm, am, vc if slip != 0 else 0.0, ac]

        return f

    def classify(self, y, contact_hint=None):
        xr, vr = y[0] - y[2], y[1] - y[3]
        if contact_hint is None:
            contact = 1 if xr > self.p.gap1 else (2 if xr < -self.p.gap2 else 0)
        else:
            contact = contact_hint
        fmc = self.fmc(contact, xr, vr)
        if y[3] > 0:
            slip = 1
        elif y[3] < 0:
            slip = -1
        else:
            slip = 1 if fmc > self.pf else (-1 if fmc < -self.pf else 0)
        return contact, slip

    def _events(self, contact: int, slip: int, fe):
        p = self.p
        evs = []
        if contact == 0:
            evs.append(("k1", lambda t, y: p.gap1 - (y[0] - y[2])))
            evs.append(("k2", lambda t, y: (y[0] - y[2]) + p.gap2))
        elif contact == 1:
            evs.append(("nc", lambda t, y: (y[0] - y[2]) - p.gap1))
        else:
            evs.append(("nc", lambda t, y: -((y[0] - y[2]) + p.gap2)))
        if slip == 0:
            evs.append(("fwd", lambda t, y: self.pf - self.fmc(contact, y[0] - y[2], y[1] - y[3])))
            evs.append(("bwd", lambda t, y: self.fmc(contact, y[0] - y[2], y[1] - y[3]) + self.pf))
        else:
            evs.append(("vc", lambda t, y: slip * y[3]))
        funcs = []
        for _, g in evs:
            g.terminal = True
            g.direction = -1
            funcs.append(g)
        rhs = self.rhs(contact, slip, fe)

        def dfmc(t, y):
            d = rhs(t, y)
            ar = d[1] - d[3]
            kk = p.k + (p.k1 if contact == 1 else 0.0) + (p.k2 if contact == 2 else 0.0)
            return kk * (y[1] - y[3]) + p.c * ar

        dfmc.terminal = False
        dfmc.direction = 0
        funcs.append(dfmc)
        return [name for name, _ in evs], funcs, rhs

    def advance(self, y, t0, t1, mode, stats, fe0: float = 0.0):
        """Integrate from t0 to t1 (one forcing phase, Fe = fe0 at t0 under the RL excitation),
        switching modes at events; returns (y, mode, Fe at t1)."""
        on = (t0 - np.floor(t0 / self.ex.period + 1e-9) * self.ex.period) < self.ex.duty * self.ex.period - 1e-15
        fe = self.forcing(on, t0, fe0)
        contact, slip = mode
        t = t0
        y = np.array(y, dtype=float)
        while t < t1:
            names, funcs, rhs = self._events(contact, slip, fe)
            sol = solve_ivp(rhs, (t, t1), y, method=self.method, rtol=self.rtol, atol=1e-14, events=funcs)
            stats["fmax"] = max(stats["fmax"], abs(self.fmc(contact, y[0] - y[2], y[1] - y[3])))
            for yy in sol.y_events[-1]:
                stats["fmax"] = max(stats["fmax"], abs(self.fmc(contact, yy[0] - yy[2], yy[1] - yy[3])))
            y = sol.y[:, -1].copy()
            t = sol.t[-1]
            stats["fmax"] = max(stats["fmax"], abs(self.fmc(contact, y[0] - y[2], y[1] - y[3])))
            if sol.status != 1:
                break
            fired = [i for i in range(len(names)) if sol.t_events[i].size]
            name = names[fired[0]]
            if name == "k1":
                contact = 1
            elif name == "k2":
                contact = 2
            elif name == "nc":
                contact = 0
            elif name == "fwd":
                slip = 1
            elif name == "bwd":
                slip = -1
            else:
                y[3] = 0.0
                f = self.fmc(contact, y[0] - y[2], y[1] - y[3])
                slip = 1 if f > self.pf else (-1 if f < -self.pf else 0)
        return y, (contact, slip), float(fe(t1))

    def period_map(self, y, k, mode, stats, fe0: float | None = None):
        """One period from t = kT; Fe starts at fe0 (the periodic current when None).
        Returns (y, mode, Fe at the period's end)."""
        T, DT = self.ex.period, self.ex.duty * self.ex.period
        fe = self.periodic_start_force() if fe0 is None else fe0
        y, mode, fe = self.advance(y, k * T, k * T + DT, mode, stats, fe)
        y, mode, fe = self.advance(y, k * T + DT, (k + 1) * T, mode, stats, fe)
        return y, mode, fe

    def steady_orbit(self, max_periods: int = 3000, tol: float = 1e-9, max_mult: int = 4, x0=None) -> ReferenceOrbit:
        """Iterate from x0 = (Xm, Vm, Xc, Vc) (rest when None) until the stroboscopic states
        close after n <= max_mult periods."""
        y = np.zeros(4) if x0 is None else np.array(x0, dtype=float)
        mode = self.classify(y)
        hist = [y.copy()]
        fmax = []
        for k in range(max_periods):
            stats = {"fmax": 0.0}
            y, mode, _ = self.period_map(y, k, mode, stats)
            hist.append(y.copy())
            fmax.append(stats["fmax"])
            z = np.array([y[0] - y[2], y[1] - y[3], y[3]])
            shorter = np.inf
            for n in range(1, min(max_mult, k + 1) + 1):
                w = hist[-1 - n]
                zw = np.array([w[0] - w[2], w[1] - w[3], w[3]])
                d = max(abs(z[0] - zw[0]) / self.x_scale, abs(z[1] - zw[1]) / self.v_scale, abs(z[2] - zw[2]) / self.v_scale)
                # a period-n closure counts only when all shorter ones are far from closing
                if d < tol and shorter > 1e3 * d:
                    v = (y[2] - w[2]) / (n * self.ex.period)
                    return ReferenceOrbit(v, max(fmax[-n:]), n, k + 1, True)
                shorter = min(shorter, d)
        w = hist[-2]
        return ReferenceOrbit((y[2] - w[2]) / self.ex.period, fmax[-1], 1, max_periods, False)


def reference_steady_state(
    params: ModelParams, excitation: Excitation, rtol: float = 1e-11, x0=None, tol: float = 1e-9
) -> ReferenceOrbit:
    """Steady orbit from x0 = (Xm, Vm, Xc, Vc) (rest when None) by event-located adaptive
    integration, closed to the scaled tolerance ``tol``."""
    return IvpReference(params, excitation, rtol=rtol).steady_orbit(x0=x0, tol=tol)


def reference_trajectory(
    params: ModelParams, excitation: Excitation, periods: int, x0=None, fe0: float = 0.0, rtol: float = 1e-11
) -> tuple[np.ndarray, float]:
    """(Xm, Vm, Xc, Vc) and Fe [N] after ``periods`` forcing periods from x0 (rest when None)
    with excitation force fe0 [N] at t = 0."""
    ref = IvpReference(params, excitation, rtol=rtol)
    y = np.zeros(4) if x0 is None else np.array(x0, dtype=float)
    mode = ref.classify(y)
    fe = float(fe0)
    for k in range(periods):
        y, mode, fe = ref.period_map(y, k, mode, {"fmax": 0.0}, fe)
    return y, fe
