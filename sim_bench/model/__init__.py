"""Exact event-driven capsule model (paper eqs. 1-13): simulation, steady states, sweeps and maps.

The public state vector is x = (Xm, Vm, Xc, Vc) [m, m/s, m, m/s] at phase 0 of the
forcing; the kernels work on u = (Xr, Vr, Xc, Vc) and the stroboscopic map on
z = (Xr, Vr, Vc) (see ``sim_bench.model.modes``).  Per-mode closed-form
propagation, flow Jacobians and saltation matrices are in ``modes``; event
location on the closed form in ``events``; the period kernel in ``stepper``;
the stroboscopic map and its Newton acceleration in ``stroboscopic``, and
``period_map`` gives P^n(z) with its exact Jacobian for continuation methods.

The kernels are numba-compiled with ``cache=True``.  Numba checks a cached kernel
only against its own source file, so after editing ``modes``, ``events`` or
``stepper`` delete ``sim_bench/model/__pycache__/*.nb[ic]`` before measuring.
"""

from sim_bench.model.maps import MapResult, map
from sim_bench.model.poincare import MapImage, period_map
from sim_bench.model.simulate import Event, SimulationResult, simulate
from sim_bench.model.steady_state import SteadyState, steady_state
from sim_bench.model.sweep import SolutionTable, SweepResult, sweep

__all__ = [
    "Event",
    "MapImage",
    "MapResult",
    "SimulationResult",
    "SolutionTable",
    "SteadyState",
    "SweepResult",
    "map",
    "period_map",
    "simulate",
    "steady_state",
    "sweep",
]
