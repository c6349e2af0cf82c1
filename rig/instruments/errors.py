"""Exceptions of the instrument drivers; every one names the instrument and what went wrong."""

from __future__ import annotations


class InstrumentError(Exception):
    """Base of every driver error."""


class PortError(InstrumentError):
    """The port cannot be opened or died (unplugged, closed by the other side, I/O error)."""


class ReplyTimeout(InstrumentError):
    """An expected reply did not arrive in time."""


class GarbledReply(InstrumentError):
    """A reply arrived but is not what the protocol allows."""


class VersionMismatch(InstrumentError):
    """The instrument speaks a protocol or firmware this driver does not support."""


class CommandRejected(InstrumentError):
    """The instrument refused a command (its error code and message are kept)."""

    def __init__(self, message: str, code: str | None = None):
        super().__init__(message)
        self.code = code


class ReadbackMismatch(InstrumentError):
    """A setting read back differs from the value written."""


class Unsupported(InstrumentError, NotImplementedError):
    """The instrument (or its mode, or its firmware) cannot do what was asked; the message
    names the limitation. Raised before anything is sent, so the output is as it was."""


class SettingOutOfRange(InstrumentError, ValueError):
    """A requested setting lies outside what the instrument accepts."""

    def __init__(self, name: str, value: object, low: float, high: float, unit: str = ""):
        unit = f" {unit}" if unit else ""
        super().__init__(f"{name}={value!r} is outside the allowed range {low}..{high}{unit}")
        self.name = name
        self.value = value
