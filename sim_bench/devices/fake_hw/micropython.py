"""Fake ``micropython`` module: the one function the firmware calls."""

from __future__ import annotations


def kbd_intr(char: int) -> None:
    """On the board this disables Ctrl-C on stdin; nothing to do on the host."""
