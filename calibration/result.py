"""What every fit returns: named estimates with standard uncertainties, details, a plot."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from calibration.quantities import check_estimates

NORMAL_COVERAGE_95 = 1.959963984540054
"""Coverage factor of the 95 % interval for a normal distribution (large dof)."""


@dataclass(frozen=True)
class Estimate:
    """A value with its standard (1-sigma) uncertainty in SI ``unit``.

    ``dof`` is the effective degrees of freedom of the uncertainty (None: large), which
    sets the coverage factor of the 95 % interval (Student t). ``method`` says how the
    value was obtained when it differs from the fit's method (a given coil dimension).
    ``spread`` [SI ``unit``] is the trial-to-trial standard deviation where the value is
    a mean over repeated trials (mu from the tilt test): what one trial scatters by,
    beside ``uncertainty``, the standard uncertainty of the mean.
    """

    name: str
    value: float
    uncertainty: float
    unit: str
    dof: float | None = None
    method: str | None = None
    spread: float | None = None

    @property
    def coverage_factor(self) -> float:
        """k such that value +- k * uncertainty is the 95 % interval."""
        if not self.dof:
            return NORMAL_COVERAGE_95
        from scipy import stats  # a heavy import, needed only here

        return float(stats.t.ppf(0.975, self.dof))

    @property
    def interval95(self) -> tuple[float, float]:
        """The 95 % interval (low, high)."""
        half = self.coverage_factor * self.uncertainty
        return self.value - half, self.value + half

    def text(self, scale: float = 1.0, unit: str | None = None) -> str:
        """'name = value ± uncertainty unit' (times ``scale`` when shown in ``unit``)."""
        shown = unit or ("" if self.unit == "1" else self.unit)
        return f"{self.name} = {format_value(self.value * scale, self.uncertainty * scale)} {shown}".rstrip()


@dataclass
class FitResult:
    """The outcome of one bench fit.

    ``estimates`` lists the values to store, headline first; ``details`` holds the
    quantities a person reads beside them (R^2, hysteresis, cross-checks), JSON-ready;
    ``method`` names the procedure; ``source`` is the input file and its SHA-256.
    ``correlations`` holds the correlation coefficient of each pair of jointly fitted
    estimates, keyed (name, name); ``notes`` are one-line remarks for the reader (the
    bookkeeping columns the fit ignored). ``details["adequate"]`` is False, with
    ``details["adequacy_reason"]``, when the fit's own model check fails
    (:mod:`calibration.adequacy`).
    An estimate outside its physical range (:mod:`calibration.quantities`) is refused.
    """

    kind: str
    method: str
    estimates: list[Estimate]
    details: dict[str, Any] = field(default_factory=dict)
    source_file: str | None = None
    source_sha256: str | None = None
    draw: Callable[[Any], None] | None = None
    correlations: dict[tuple[str, str], float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        check_estimates(self.estimates, f"{self.source_file}: " if self.source_file else "")

    @property
    def headline(self) -> Estimate:
        """The value this fit exists for."""
        return self.estimates[0]

    @property
    def adequate(self) -> bool:
        """False when the fit's model check found the data unlike its model."""
        return bool(self.details.get("adequate", True))

    def correlations_of(self, name: str) -> dict[str, float]:
        """Correlation coefficient of estimate ``name`` with each estimate fitted jointly with it."""
        out = {}
        for (a, b), r in self.correlations.items():
            if name in (a, b):
                out[b if a == name else a] = r
        return out

    def estimate(self, name: str) -> Estimate:
        """The estimate called ``name``."""
        for estimate in self.estimates:
            if estimate.name == name:
                return estimate
        raise KeyError(name)

    def to_json(self) -> dict[str, Any]:
        """JSON object: headline value, uncertainty, unit, interval, adequacy, then all estimates."""
        head = self.headline
        return {
            "kind": self.kind,
            "name": head.name,
            "value": head.value,
            "uncertainty": head.uncertainty,
            "unit": head.unit,
            "interval95": list(head.interval95),
            "spread": head.spread,
            "adequate": self.adequate,
            "adequacy_reason": self.details.get("adequacy_reason"),
            "method": self.method,
            "estimates": {e.name: self._estimate_json(e) for e in self.estimates},
            "notes": self.notes,
            "details": self.details,
            "source_file": self.source_file,
            "source_sha256": self.source_sha256,
        }

    def _estimate_json(self, e: Estimate) -> dict[str, Any]:
        out = {"value": e.value, "uncertainty": e.uncertainty, "unit": e.unit, "interval95": list(e.interval95)}
        if e.spread is not None:
            out["spread"] = e.spread
        correlation = self.correlations_of(e.name)
        if correlation:
            out["correlation"] = correlation
        return out

    def plot(self, path: str | Path) -> Path:
        """Write the lab-notebook figure (data, fit, residuals, value in the title) to ``path``."""
        if self.draw is None:
            raise ValueError(f"the {self.kind} fit has no plot")
        from matplotlib.backends.backend_agg import FigureCanvasAgg  # heavy; only for plots
        from matplotlib.figure import Figure

        figure = Figure(figsize=(8.0, 6.5), layout="constrained")
        FigureCanvasAgg(figure)
        self.draw(figure)
        path = Path(path)
        figure.savefig(path, dpi=120)
        return path


def source_fields(source) -> dict[str, str | None]:
    """``source_file`` and ``source_sha256`` of a :class:`FitResult` fitted from the bench
    table ``source`` (both None when the fit was given arrays)."""
    if not source:
        return {"source_file": None, "source_sha256": None}
    return {"source_file": str(source.path), "source_sha256": source.sha256}


def data_and_residual_axes(figure, title: str, source: str | None):
    """The two stacked axes of a notebook plot (data on top, residuals below) and the title."""
    top, bottom = figure.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    figure.suptitle(title + (f"\n{Path(source).name}" if source else ""), fontsize=11)
    bottom.axhline(0.0, color="0.4", lw=0.8)
    bottom.set_ylabel("residual")
    top.grid(alpha=0.3)
    bottom.grid(alpha=0.3)
    return top, bottom


def format_value(value: float, uncertainty: float | None) -> str:
    """'value ± uncertainty' with digits matched to the uncertainty."""
    if not uncertainty or not math.isfinite(uncertainty):
        return f"{value:.6g}"
    digits = max(2 - int(math.floor(math.log10(uncertainty))), 0)
    if abs(value) >= 1e5 or 0 < abs(value) < 1e-4:
        mantissa = int(math.floor(math.log10(abs(value)))) - int(math.floor(math.log10(uncertainty))) + 1
        return f"{value:.{max(mantissa, 1)}e} ± {uncertainty:.1e}"
    return f"{value:.{digits}f} ± {uncertainty:.{digits}f}"
