"""Model predictions in edge units (ms, mN, mm/s), cached per parameter set and excitation."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from rig.ports.analysis import Prediction
from rig.api.schemas import ModelPrediction
from rig.ports.prediction import ModelPredictor
from sim_bench.params import ModelParams

SWEPT = ("period_ms", "duty", "force_mN")


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None


@lru_cache(maxsize=16)
def predictor(params: ModelParams) -> ModelPredictor:
    """The one model predictor (and its cache) of a parameter set."""
    return ModelPredictor(params)


def _edge(period_ms: float, duty: float, force_mN: float, result: Prediction) -> ModelPrediction:
    return ModelPrediction(
        period_ms=period_ms,
        duty=duty,
        force_mN=force_mN,
        velocity_mm_s=_finite(result.velocity * 1e3),
        max_force_mN=_finite(result.max_force * 1e3),
        impacting=result.impacting,
        period_multiplicity=result.period_multiplicity,
        converged=result.converged,
        message=result.message,
    )


def predict(params: ModelParams, period_ms: float, duty: float, force_mN: float) -> ModelPrediction:
    """The steady-state V_avg and A_f for one excitation given in edge units."""
    return _edge(period_ms, duty, force_mN, predictor(params).predict(period_ms * 1e-3, duty, force_mN * 1e-3))


def sweep(params: ModelParams, parameter: str, start: float, stop: float, points: int, fixed: dict[str, float]) -> list[ModelPrediction]:
    """Predictions at ``points`` values of ``parameter`` from ``start`` to ``stop`` (edge units).

    ``fixed`` gives the other two of ``period_ms``, ``duty``, ``force_mN``.
    """
    if parameter not in SWEPT:
        raise ValueError(f"parameter {parameter!r} is not one of {', '.join(SWEPT)}")
    out = []
    for value in np.linspace(start, stop, points):
        setting = {**fixed, parameter: float(value)}
        out.append(predict(params, setting["period_ms"], setting["duty"], setting["force_mN"]))
    return out
