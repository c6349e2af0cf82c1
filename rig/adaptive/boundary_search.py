"""The grazing boundary D*(T): where the orbit starts impacting, by bisection in duty.

At each of ``period_columns`` periods evenly spread over the box, the search brackets
the duty where the measured regime changes and halves the bracket until it is at most
2 × ``duty_tolerance`` wide; D* is its middle. The model prior seeds it: its own D*(T)
from a scan of the column, and the side of the boundary that impacts (the side most
of the prior's columns agree on; the low duties when none says). The first trial goes
``duty_tolerance`` below the prior's D* (or to the box's edge where the prior sees no
boundary); while every trial of a column lies on one side, the next steps outwards by a
doubling stride (2, 4, 8 … × ``duty_tolerance``), and a column whose box edge shows the
same regime has no boundary in the box (one boundary per column assumed). A trial's
label is its ``impacting_measured``; only when that is None is it ``model_impacting``,
and each column counts such trials (``model_labels``). Each column may use the budget
left less one trial for each column after it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Generator

import numpy as np

from rig.engine.plan import Prior, TrialSpec
from rig.adaptive.search_box import Proposals, SearchBox


@dataclass
class Column:
    """The trials of one period column: duties [-] with their labels (True: impacting)."""

    period: float
    low: float
    high: float
    tolerance: float
    impacting_below: bool
    labels: dict[float, bool] = field(default_factory=dict)
    model_labels: int = 0
    trials: int = 0

    @property
    def below(self) -> float | None:
        """Highest duty labelled as the low side of the boundary."""
        return max((d for d, lab in self.labels.items() if lab == self.impacting_below), default=None)

    @property
    def above(self) -> float | None:
        """Lowest duty labelled as the high side, above :attr:`below`."""
        floor = self.below
        return min((d for d, lab in self.labels.items() if lab != self.impacting_below and (floor is None or d > floor)),
                   default=None)

    @property
    def settled(self) -> bool:
        """Bracketed to 2 × tolerance, or one regime up to the box's edge."""
        below, above = self.below, self.above
        if below is not None and above is not None:
            return above - below <= 2 * self.tolerance + 1e-12
        return below is not None and below >= self.high - 1e-12 or above is not None and above <= self.low + 1e-12

    def next_duty(self, seed: float) -> float | None:
        """The duty of the next trial, None when the column is settled; ``seed`` is the
        prior's D* (``low`` or ``high`` when the prior sees the boundary off the box)."""
        below, above = self.below, self.above
        if self.settled:
            return None
        if below is not None and above is not None:
            return 0.5 * (below + above)
        if below is None and above is None:
            return seed if seed in (self.low, self.high) else max(self.low, seed - self.tolerance)
        stride = 2 * self.tolerance * 2 ** (len(self.labels) - 1)
        return min(self.high, below + stride) if above is None else max(self.low, above - stride)

    def add(self, duty: float, result: dict) -> None:
        """Label ``duty`` from a trial's result (edge units); a trial without a label adds none."""
        self.trials += 1
        label = result.get("impacting_measured")
        if label is None:
            label = result.get("model_impacting")
            self.model_labels += label is not None
        if label is not None:
            self.labels[duty] = bool(label)

    def point(self) -> dict:
        """The column's D* in edge units: ``duty`` (None without a boundary in the box, with
        ``regime`` then the regime throughout), ``duty_bracket`` and the trial counts."""
        below, above = self.below, self.above
        found = below is not None and above is not None
        regime = None
        if not found and self.labels:
            side = self.impacting_below if above is None else not self.impacting_below
            regime = "impacting" if side else "not impacting"
        return {
            "period_ms": self.period * 1e3, "duty": 0.5 * (below + above) if found else None,
            "duty_bracket": [below, above] if found else None, "regime": regime,
            "settled": self.settled,
            "trials": self.trials, "model_labels": self.model_labels,
        }


def prior_boundary(prior: Prior, period: float, force: float, low: float, high: float, step: float) -> list[bool]:
    """The prior's labels (True: impacting) along the duty column [low, high] every ``step``."""
    duties = np.linspace(low, high, max(2, int(np.ceil((high - low) / step)) + 1))
    return [bool(prior(period, float(d), force).impacting) for d in duties]


def boundary_search(box: SearchBox, prior: Prior) -> Generator[TrialSpec, dict, dict]:
    """The ``boundary`` procedure (see the module): yields trials inside ``box``, receives
    their results, returns ``{"boundary": [{"period_ms", "duty", ...}, ...]}`` in edge units."""
    adaptive = box.adaptive
    force = box.low[2]
    low, high = box.low[1], box.high[1]
    step = adaptive.duty_tolerance / 2
    periods = np.linspace(box.low[0], box.high[0], adaptive.period_columns) if adaptive.period_columns > 1 \
        else np.array([0.5 * (box.low[0] + box.high[0])])
    maps = [prior_boundary(prior, float(p), force, low, high, step) for p in periods]
    impacting_below = sum(m[0] and not m[-1] for m in maps) >= sum(m[-1] and not m[0] for m in maps)
    duties = np.linspace(low, high, len(maps[0]))
    proposals = Proposals(box)
    columns = []
    for number, (period, labels) in enumerate(zip(periods, maps)):
        column = Column(float(period), low, high, adaptive.duty_tolerance, impacting_below)
        other = [i for i, lab in enumerate(labels) if lab != impacting_below]
        seed = high if not other else low if other[0] == 0 else float(0.5 * (duties[other[0] - 1] + duties[other[0]]))
        allowance = adaptive.budget - proposals.count - (len(periods) - number - 1)
        while column.trials < allowance and (duty := column.next_duty(seed)) is not None:
            result = yield proposals.propose((column.period, duty, force))
            column.add(duty, result)
        columns.append(column)
    return {"boundary": [column.point() for column in columns]}
