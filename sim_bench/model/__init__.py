"""Exact event-driven capsule model (paper eqs. 1-13): simulation, steady states, sweeps, maps."""

from sim_bench.model.steady_state import SteadyState, steady_state

__all__ = ["SteadyState", "steady_state"]
