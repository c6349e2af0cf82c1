"""Base of a simulated instrument whose background threads serve its ports until ``close()``."""

from __future__ import annotations

import threading
from typing import Callable

THREAD_JOIN_S = 5.0


class ServedDevice:
    """Runs the serving threads and stops them on ``close()``; a context manager.

    A subclass calls ``_serve((thread_name, target), ...)`` at the end of ``__init__``;
    each target loops until ``self._closing`` is set. Once every thread has ended (or
    ``THREAD_JOIN_S`` [s] passed) ``close()`` calls ``_release()``, which closes the
    subclass's ports.
    """

    def _serve(self, *threads: tuple[str, Callable[[], None]]) -> None:
        self._closing = threading.Event()
        self._threads = [threading.Thread(target=target, name=name, daemon=True) for name, target in threads]
        for thread in self._threads:
            thread.start()

    def _release(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Stop serving (outputs go low / off), then close the ports."""
        if self._closing.is_set():
            return
        self._closing.set()
        for thread in self._threads:
            thread.join(timeout=THREAD_JOIN_S)
        self._release()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
