"""The registry of PWM sources: every kind a rig configuration may name, and how to open it."""

from __future__ import annotations

from rig.instruments.function_generator import DIALECTS
from rig.instruments.pwm_board import PwmBoard
from rig.instruments.pwm_source import PwmSource

PWM_SOURCES: dict[str, type[PwmSource]] = {"board": PwmBoard, **DIALECTS}
"""Kind → driver class: our RP2040 board and the function generators' SCPI dialects."""


def open_pwm_source(kind: str, url: str, **options) -> PwmSource:
    """A connected PWM source of ``kind`` (a key of :data:`PWM_SOURCES`); ``url`` a port
    path or ``socket://host:port``; ``options`` go to the driver."""
    try:
        driver = PWM_SOURCES[kind]
    except KeyError:
        raise ValueError(f"kind={kind!r} is not a PWM source; allowed: {', '.join(PWM_SOURCES)}") from None
    return driver(url, **options)
