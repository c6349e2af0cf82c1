"""Declarative instrument properties in the style of PyMeasure's ``Instrument.control``.

An instrument class declares its settings as class attributes::

    voltage = control("VSET1?", "VSET1:%05.2f", "Output voltage set-point [V].",
                      values=(0.0, 30.0), unit="V", verify=0.005)

Reading the attribute sends the query through the instrument's ``ask``; assigning it
checks the range (``SettingOutOfRange`` names the attribute, value and range), sends
the formatted command through ``write`` and, with ``verify``, reads the value back and
raises ``ReadbackMismatch`` if it differs by more than ``verify``. A read-back whose reply
is lost or garbled is asked once more (logged as a warning): the setting was written
either way, and what counts is the value it then reads back; a second lost reply is
raised.
"""

from __future__ import annotations

import logging
from typing import Any, Callable

from rig.instruments.errors import GarbledReply, ReadbackMismatch, ReplyTimeout, SettingOutOfRange

log = logging.getLogger(__name__)


class Instrument:
    """Base of a command-based instrument: subclasses implement ``ask`` and ``write``."""

    name = "instrument"

    def ask(self, command: str) -> str:
        raise NotImplementedError

    def write(self, command: str) -> None:
        raise NotImplementedError


def _parse(instrument: Instrument, command: str, reply: str, process: Callable[[str], Any]) -> Any:
    try:
        return process(reply)
    except (ValueError, TypeError, KeyError, IndexError) as error:
        raise GarbledReply(f"{instrument.name}: reply {reply!r} to {command!r} cannot be read: {error}") from error


class Control:
    """A readable and writable setting (see the module docstring)."""

    def __init__(self, get_command: str, set_command: str | None, doc: str, *,
                 values: tuple[float, float] | None = None, unit: str = "",
                 get_process: Callable[[str], Any] = float, set_process: Callable[[Any], Any] = lambda v: v,
                 verify: float | None = None):
        self.get_command = get_command
        self.set_command = set_command
        self.__doc__ = doc
        self.values = values
        self.unit = unit
        self.get_process = get_process
        self.set_process = set_process
        self.verify = verify
        self.name = "setting"

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name

    def __get__(self, instrument: Instrument | None, owner: type | None = None) -> Any:
        if instrument is None:
            return self
        return _parse(instrument, self.get_command, instrument.ask(self.get_command), self.get_process)

    def __set__(self, instrument: Instrument, value: Any) -> None:
        if self.set_command is None:
            raise AttributeError(f"{self.name} is read-only")
        if self.values is not None:
            low, high = self.values
            if not low <= value <= high:
                raise SettingOutOfRange(self.name, value, low, high, self.unit)
        instrument.write(self.set_command % self.set_process(value))
        if self.verify is not None:
            actual = self._read_back(instrument)
            if abs(actual - value) > self.verify:
                unit = f" {self.unit}" if self.unit else ""
                raise ReadbackMismatch(f"{instrument.name}: {self.name} set to {value}{unit} "
                                       f"but reads back {actual}{unit}")

    def _read_back(self, instrument: Instrument) -> Any:
        """The value just set, as the instrument reads it back; asked a second time when
        the first reply is lost or garbled."""
        try:
            return self.__get__(instrument)
        except (ReplyTimeout, GarbledReply) as error:
            log.warning("%s: the read-back of %s was lost (%s); asking again", instrument.name, self.name, error)
            return self.__get__(instrument)


def control(get_command: str, set_command: str, doc: str, **options: Any) -> Control:
    """A setting that can be written and read back."""
    return Control(get_command, set_command, doc, **options)


def measurement(get_command: str, doc: str, **options: Any) -> Control:
    """A read-only value."""
    return Control(get_command, None, doc, **options)
