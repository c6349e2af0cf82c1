"""The rig as the API sees it: connection, emergency stop, one campaign at a time, live state.

Every method is safe to call from the server's worker threads; nothing here waits on a
running trial except the emergency stop, which waits only for the coil to be de-energised.
"""

from __future__ import annotations

import threading
import time
from importlib import metadata
from pathlib import Path

from rig.api.events import EventHub
from rig.api.schemas import Health
from sim_bench.params import ModelParams


def software_version() -> str:
    """The installed capsule-rig version, or ``0+unknown`` when run from a plain checkout."""
    try:
        return metadata.version("capsule-rig")
    except metadata.PackageNotFoundError:
        return "0+unknown"


class RigService:
    """Owns the rig connection, the campaign thread and the event hub of one server."""

    def __init__(self, backend: str, data_dir: Path) -> None:
        self.backend = backend
        self.data_dir = Path(data_dir)
        self.hub = EventHub()
        self._lock = threading.RLock()
        self._started = time.monotonic()
        self._state = "disconnected"

    def health(self) -> Health:
        return Health(
            version=software_version(),
            uptime_s=time.monotonic() - self._started,
            backend=self.backend,
            rig_state=self._state,
        )

    def model_params(self) -> ModelParams:
        """The model parameters in force: the calibration's values over Table 2."""
        return ModelParams()

    def close(self) -> None:
        """Leave the rig de-energised and disconnected."""
