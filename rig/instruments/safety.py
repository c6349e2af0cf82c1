"""The one rule every driver follows: an error while talking to the instrument de-energises
the coil. A read-only query whose reply was lost or garbled changed nothing, so it is
left to the caller's retry: one that the retry clears is a hiccup, one that persists
fails the trial, and the engine de-energises."""

from __future__ import annotations

from typing import Any, Callable

from rig.instruments.errors import GarbledReply, ReplyTimeout, SettingOutOfRange


def switch_off_on_error(switch_off: Callable[[], None], action: Callable[..., Any], *args: Any) -> Any:
    """``action(*args)``; on any error, ``switch_off()`` (which must not raise) and re-raise.

    ``SettingOutOfRange`` is re-raised without switching off: it is raised before
    anything is sent, so the output is as it was.
    """
    try:
        return action(*args)
    except SettingOutOfRange:
        raise
    except BaseException:
        switch_off()
        raise


def switch_off_unless_lost_reply(switch_off: Callable[[], None], query: Callable[..., Any], *args: Any) -> Any:
    """``query(*args)`` for a query that changes nothing: a lost or garbled reply
    (``ReplyTimeout``, ``GarbledReply``) is re-raised for the caller to retry, with the
    output as it was; any other error switches off as :func:`switch_off_on_error`."""
    try:
        return query(*args)
    except (ReplyTimeout, GarbledReply):
        raise
    except BaseException:
        switch_off()
        raise
