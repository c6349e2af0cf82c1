"""Compiling the model's kernels ahead of use.

Numba compiles a kernel on its first call (or loads it from its cache), which takes
from about a second to tens of seconds and holds the GIL while the compiler's Python
code runs. A program that runs the model while other threads must answer promptly
(the twin's simulated instruments, a driver's heartbeat) calls :func:`warm_up` first.
"""

from __future__ import annotations

from sim_bench.model.simulate import simulate
from sim_bench.model.steady_state import steady_state
from sim_bench.params import Excitation, ModelParams

_EXCITATION = Excitation(period=0.03, duty=0.8, force=6.8e-3)


def warm_up(params: ModelParams | None = None) -> None:
    """Compile every kernel behind :func:`steady_state` and :func:`simulate` (with and
    without a sample rate) by running each on a problem of two forcing periods."""
    params = params or ModelParams()
    steady_state(params, _EXCITATION, max_periods=2)
    simulate(params, _EXCITATION, 2 * _EXCITATION.period, sample_rate=1e3)
    simulate(params, _EXCITATION, 2 * _EXCITATION.period)
