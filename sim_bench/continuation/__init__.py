"""Path-following of the capsule model's periodic orbits: branches, bifurcations, curves, optima.

All values in SI units (s, -, N, m, m/s).

- ``ShootingMap``: the n-period stroboscopic map with exact derivatives, Newton on P^n(z) = z.
- ``continue_orbits``: one-parameter pseudo-arclength continuation in T, D or P_d with
  special points (grazing, fold, period doubling, stick boundary, mode change) located
  and period-2n branches switched onto.
- ``follow_special_points`` / ``follow_level``: two-parameter curves in (T, D) of grazing
  and fold points, iso-A_f and iso-V_avg; ``CurveProblem.locate_extremum`` finds the
  fastest or gentlest orbit along a curve.
- ``optimise``: max V_avg under an A_f cap, or least A_f for a wanted V_avg.
"""

from sim_bench.continuation.analysis import ContinuationResult, continue_orbits
from sim_bench.continuation.curves import CurveProblem, follow_level, follow_special_points
from sim_bench.continuation.optimise import OperatingPoint, optimise
from sim_bench.continuation.shooting import MapEvaluation, OrbitError, ShootingMap
from sim_bench.continuation.special_points import SpecialPoint

__all__ = [
    "ContinuationResult",
    "CurveProblem",
    "MapEvaluation",
    "OperatingPoint",
    "OrbitError",
    "ShootingMap",
    "SpecialPoint",
    "continue_orbits",
    "follow_level",
    "follow_special_points",
    "optimise",
]
