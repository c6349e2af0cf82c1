"""Fake ``micropython`` module: the few functions the firmware calls."""

from __future__ import annotations


def const(value):
    return value


def kbd_intr(char: int) -> None:
    """On the board this disables Ctrl-C on stdin; nothing to do on the host."""


def alloc_emergency_exception_buf(size: int) -> None:
    """Nothing to allocate on the host."""
