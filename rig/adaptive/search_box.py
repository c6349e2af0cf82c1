"""The box an adaptive plan searches and the trials it proposes inside it (SI units inside).

A point of the box is (period [s], duty [-], force [N]); the parameters the plan's
``[adaptive]`` section leaves out are fixed at their ``[defaults]`` value. Searches work
in unit coordinates, each free parameter mapped from [min, max] to [0, 1].
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from rig.engine.plan import Adaptive, Plan, TrialSpec, merged_settings, trial_spec

_EDGE = {"period_ms": 1e-3, "duty": 1.0, "force_mN": 1e-3}
"""Edge unit of each box field in SI (ms → s, mN → N)."""

Point = tuple[float, float, float]
"""(period [s], duty [-], force [N])."""


@dataclass(frozen=True)
class SearchBox:
    """An adaptive plan's box: ``low`` and ``high`` corners (equal for a fixed parameter),
    ``free`` the indices of the free parameters, ``settings`` the plan's other trial
    settings (edge units), ``adaptive`` its section and ``seed`` the search's seed."""

    low: Point
    high: Point
    free: tuple[int, ...]
    settings: dict
    adaptive: Adaptive
    seed: int

    @classmethod
    def of(cls, plan: Plan) -> "SearchBox":
        """The box of an adaptive plan; ``ValueError`` naming the field when a parameter is
        neither in the box nor in ``[defaults]`` or a trial at a corner would be invalid."""
        adaptive = plan.adaptive
        box = adaptive.free
        defaults = plan.defaults.model_dump()
        low, high = [], []
        for name, scale in _EDGE.items():
            if name in box:
                pair = box[name]
            elif defaults.get(name) is not None:
                pair = (defaults[name], defaults[name])
            else:
                raise ValueError(f"adaptive: {name} is neither in the box nor in [defaults]; "
                                 f"give it as [min, max] in [adaptive] or as a value in [defaults]")
            low.append(pair[0] * scale)
            high.append(pair[1] * scale)
        free = tuple(i for i, name in enumerate(_EDGE) if name in box)
        at_low = {name: value / scale for (name, scale), value in zip(_EDGE.items(), low)}
        settings = merged_settings(plan.defaults, at_low, "adaptive")
        seed = adaptive.seed if adaptive.seed is not None else plan.effective_seed or 0
        made = cls(tuple(low), tuple(high), free, settings, adaptive, seed)
        for corner in made.corners():
            made.trial(0, 0, 0, corner)
        return made

    @property
    def dimensions(self) -> int:
        """Number of free parameters."""
        return len(self.free)

    def point(self, unit: np.ndarray) -> Point:
        """The box point at unit coordinates ``unit`` (one per free parameter, 0..1)."""
        values = list(self.low)
        for i, u in zip(self.free, np.clip(unit, 0.0, 1.0)):
            values[i] = self.low[i] + float(u) * (self.high[i] - self.low[i])
        return (values[0], values[1], values[2])

    def corners(self) -> list[Point]:
        """Every corner of the box (2^dimensions)."""
        return [self.point(np.array(unit, dtype=float)) for unit in itertools.product((0.0, 1.0), repeat=self.dimensions)]

    def trial(self, index: int, setting: int, repeat: int, point: Point) -> TrialSpec:
        """The trial at ``point`` with the plan's durations, rest and label."""
        period, duty, force = point
        merged = {**self.settings, "period_ms": period * 1e3, "duty": duty, "force_mN": force * 1e3}
        where = f"adaptive point period_ms={period * 1e3:g}, duty={duty:g}, force_mN={force * 1e3:g}"
        return trial_spec(merged, index, setting, repeat, where)

    def worst_corner(self) -> Point:
        """Highest force and duty, at the box's period giving the longest trial."""
        _, duty, force = self.high
        return max(((self.low[0], duty, force), (self.high[0], duty, force)),
                   key=lambda point: self.trial(0, 0, 0, point).duration)

    def envelope(self) -> list[TrialSpec]:
        """Each corner once, then ``budget`` trials at the worst corner (see :func:`rig.engine.plan.envelope`)."""
        proposals = Proposals(self)
        corners = [proposals.propose(corner) for corner in self.corners()]
        return corners + [proposals.propose(self.worst_corner()) for _ in range(self.adaptive.budget)]


@dataclass
class Proposals:
    """Numbers the trials a search proposes: ``index`` in run order, one ``setting`` per
    distinct point, ``repeat`` counting that point's earlier trials."""

    box: SearchBox
    settings: dict[Point, int] = field(default_factory=dict)
    repeats: dict[int, int] = field(default_factory=dict)
    count: int = 0

    def propose(self, point: Point) -> TrialSpec:
        """The next trial, at ``point`` (rounded to 1 ns, 1e-9 duty, 1 nN so that a repeat is one setting)."""
        key = (round(point[0], 9), round(point[1], 9), round(point[2], 9))
        setting = self.settings.setdefault(key, len(self.settings))
        repeat = self.repeats.get(setting, 0)
        self.repeats[setting] = repeat + 1
        trial = self.box.trial(self.count, setting, repeat, key)
        self.count += 1
        return trial
