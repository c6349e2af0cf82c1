"""Numbers and ranges on the command line: one syntax, ``start:stop:step`` (stop included).

``model sweep`` and ``model map`` take the grid start, start + step, ... up to stop;
``model continue`` follows the branch from start to stop and takes the step, when given,
as the largest change of the parameter between branch points (``start:stop`` leaves the
steps to the continuation). Every error names the option, the value and the form allowed.
"""

from __future__ import annotations

import math

FORM = "start:stop:step"
OPTIONAL_STEP_FORM = "start:stop[:step]"


class ArgumentError(Exception):
    """A bad command-line value; the message names the option."""


def parse_number(text: str, name: str) -> float:
    """A finite float from ``text``."""
    try:
        value = float(text)
    except ValueError:
        raise ArgumentError(f"{name}: {text!r} is not a number") from None
    if not math.isfinite(value):
        raise ArgumentError(f"{name}: {text!r} is not a finite number")
    return value


class Span:
    """A range in the option's own unit: start, stop and step (None when not given)."""

    __slots__ = ("start", "stop", "step")

    def __init__(self, start: float, stop: float, step: float | None):
        self.start, self.stop, self.step = start, stop, step

    def grid(self) -> list[float]:
        """start, start + step, ... up to stop (included, to within 1e-9 of a step)."""
        count = int(math.floor((self.stop - self.start) / self.step + 1e-9)) + 1
        return [self.start + self.step * i for i in range(count)]


def parse_span(text: str, name: str, step_required: bool = True) -> Span | None:
    """The range ``text`` names, or None when it is one number (checked as a number).

    A grid (``step_required``) is ``start:stop:step`` with stop >= start; otherwise the
    step may be left out and stop must exceed start. The step must be > 0.
    """
    form = FORM if step_required else OPTIONAL_STEP_FORM
    parts = text.split(":")
    if len(parts) == 1:
        parse_number(text, name)
        return None
    if len(parts) not in ((3,) if step_required else (2, 3)):
        raise ArgumentError(f"{name}: {text!r} is neither a number nor a range {form}")
    values = []
    for part, field in zip(parts, ("start", "stop", "step")):
        try:
            values.append(parse_number(part, name))
        except ArgumentError:
            raise ArgumentError(f"{name}: {field} {part!r} of {text!r} is not a finite number (form {form})") from None
    start, stop = values[0], values[1]
    step = values[2] if len(values) == 3 else None
    if stop < start or (stop == start and not step_required):
        relation = ">=" if step_required else ">"
        raise ArgumentError(f"{name}: empty range {text!r}: stop must be {relation} start (form {form})")
    if step is not None and not step > 0:
        raise ArgumentError(f"{name}: step {parts[2]!r} of {text!r} must be > 0 (form {form})")
    return Span(start, stop, step)
