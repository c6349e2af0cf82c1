"""The one rule every driver follows: an error while talking to the instrument de-energises the coil."""

from __future__ import annotations

from typing import Any, Callable

from rig.instruments.errors import SettingOutOfRange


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
