"""Uncertainty budgets by the GUM: the fit's type-A covariance plus the type-B terms declared.

The instruments' figures are declared by the user (:class:`Instruments`). A resolution
r (the smallest step an instrument shows) is a rectangular distribution of full width
r, standard uncertainty r/sqrt(12); an accuracy (class, limits of error) +-a is a
rectangular distribution of half width a, standard uncertainty a/sqrt(3). A term enters
the jointly fitted values in one of two ways:

- a *reading* term (:func:`reading_term`) is an independent error on every reading, of
  standard uncertainty u_r: it propagates through the fit as the readings' own noise
  does, so its covariance is the type-A covariance times (u_r / s)^2, s the residual
  standard deviation the type-A covariance was computed from;
- a *systematic* term (:func:`systematic_term`) is one error shared by every reading (a
  scale or zero error): it shifts the fitted values together, by a vector of signed
  standard-uncertainty contributions.

The combined covariance is the sum (terms independent), the effective degrees of
freedom Welch-Satterthwaite's with infinite dof for type-B terms, and every
correlation coefficient comes from the combined covariance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from calibration.result import Estimate

SQRT3 = math.sqrt(3.0)
SQRT12 = math.sqrt(12.0)


@dataclass(frozen=True)
class Instruments:
    """Type-B figures of the bench instruments [SI], None where not declared.

    Resolutions are the instrument's step; accuracies are limits of error, relative
    (fraction of the reading) for ``*_accuracy`` of a load cell, displacement sensor,
    balance and ammeter, absolute for the protractor (``angle_accuracy`` [rad]) and
    the ruler (``length_accuracy`` [m]).
    """

    force_resolution: float | None = None
    force_accuracy: float | None = None
    displacement_resolution: float | None = None
    displacement_accuracy: float | None = None
    mass_resolution: float | None = None
    mass_accuracy: float | None = None
    current_accuracy: float | None = None
    position_resolution: float | None = None
    angle_resolution: float | None = None
    angle_accuracy: float | None = None
    length_resolution: float | None = None
    length_accuracy: float | None = None

    def declared(self) -> dict[str, float]:
        """The figures given (name -> value [SI])."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}


@dataclass(frozen=True)
class Term:
    """One type-B term: what it is (``label``) and its covariance over the fitted values."""

    label: str
    covariance: np.ndarray


def resolution_u(step: float) -> float:
    """Standard uncertainty of a reading quantised to ``step``: step / sqrt(12)."""
    return step / SQRT12


def accuracy_u(limit: float) -> float:
    """Standard uncertainty of an error within +-``limit`` (rectangular): limit / sqrt(3)."""
    return limit / SQRT3


def reading_term(label: str, covariance_a: np.ndarray, reading_u: float, residual_sd: float) -> Term:
    """A per-reading error of standard uncertainty ``reading_u`` (in the unit of ``residual_sd``)."""
    ratio = reading_u / residual_sd if residual_sd > 0 else 0.0
    return Term(label, ratio**2 * np.asarray(covariance_a, dtype=float))


def systematic_term(label: str, shifts) -> Term:
    """An error shared by every reading, shifting the fitted values by ``shifts`` (signed, 1 sigma)."""
    s = np.atleast_1d(np.asarray(shifts, dtype=float))
    return Term(label, np.outer(s, s))


def combine(estimates: list[Estimate], covariance_a: np.ndarray, terms: list[Term]):
    """The ``estimates`` (fitted jointly, type-A ``covariance_a``) with every term added.

    Returns (estimates with combined uncertainty and effective dof, correlations keyed
    (name, name) for pairs with a non-zero coefficient, budget per name for ``details``).
    """
    cov_a = np.atleast_2d(np.asarray(covariance_a, dtype=float))
    total = cov_a + sum((t.covariance for t in terms), np.zeros_like(cov_a))
    out, budget = [], {}
    for n, estimate in enumerate(estimates):
        u_a, u_c = math.sqrt(max(cov_a[n, n], 0.0)), math.sqrt(max(total[n, n], 0.0))
        dof = estimate.dof
        if dof and u_a > 0:
            dof = dof * (u_c / u_a) ** 4
        out.append(replace(estimate, uncertainty=u_c, dof=dof))
        budget[estimate.name] = {
            "type_a": u_a,
            "type_a_dof": estimate.dof,
            "type_b": {t.label: math.sqrt(max(t.covariance[n, n], 0.0)) for t in terms},
            "combined": u_c,
            "dof_effective": dof,
            "unit": estimate.unit,
        }
    correlations = {}
    for i in range(len(estimates)):
        for j in range(i + 1, len(estimates)):
            scale = math.sqrt(total[i, i] * total[j, j])
            r = float(np.clip(total[i, j] / scale, -1.0, 1.0)) if scale > 0 else 0.0
            if abs(r) > 1e-12:
                correlations[(estimates[i].name, estimates[j].name)] = r
    return out, correlations, budget


def label(what: str, figure: float, unit: str, kind: str) -> str:
    """'balance resolution 0.1 mg (rectangular, r/sqrt 12)' for a budget entry."""
    rule = "r/sqrt(12)" if kind == "resolution" else "a/sqrt(3)"
    return f"{what} {figure:g} {unit} (rectangular, {rule})"
