"""The operator at the bench, as the acquisitions see them: told things, asked things.

:class:`ConsoleOperator` prompts on the terminal; tests pass their own ``ask``, which
answers the prompt (and may act on a simulated bench, as the operator's hands would).
"""

from __future__ import annotations

from typing import Callable, Protocol

STOP_WORDS = ("q", "quit", "stop")


class AcquisitionStopped(Exception):
    """The operator chose to stop the acquisition at a prompt."""


class Operator(Protocol):
    """What an acquisition asks of the person at the bench."""

    def say(self, message: str) -> None: ...

    def confirm(self, message: str) -> None: ...

    def ask(self, message: str) -> str: ...


class ConsoleOperator:
    """Prompts through ``ask`` (default: ``input``, looked up at each prompt) and reports
    through ``say`` (default ``print``)."""

    def __init__(self, ask: Callable[[str], str] | None = None, say: Callable[[str], None] = print):
        self._ask = ask or (lambda prompt: input(prompt))
        self._say = say

    def say(self, message: str) -> None:
        self._say(message)

    def ask(self, message: str) -> str:
        """The operator's answer to ``message``; :class:`AcquisitionStopped` on q/quit/stop
        or when there is no more input."""
        try:
            answer = self._ask(f"{message} ").strip()
        except EOFError:
            raise AcquisitionStopped(f"no operator input (end of file) at: {message}") from None
        if answer.lower() in STOP_WORDS:
            raise AcquisitionStopped(f"stopped by the operator at: {message}")
        return answer

    def confirm(self, message: str) -> None:
        """Wait until the operator has done what ``message`` says (Enter), or stops (q)."""
        self.ask(f"{message} [Enter when done, q to stop]")
