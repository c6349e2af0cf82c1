"""A real uvicorn server on a free loopback port, in a thread, for the API tests."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path

import httpx
import pytest
from rig.api import create_app
from rig.api.auth import ApiToken
from rig.api.server import ApiServer

TOKEN = "test-token-0123456789"
FINAL_STATES = {"completed", "failed", "aborted", "stopped"}
LONG_PLAN_TOML = """
name = "api-long"
[defaults]
duty = 0.8
force_mN = 6.8
cycles = 400
[[trials]]
period_ms = 30.0
"""


class LiveServer:
    """uvicorn serving ``app`` on 127.0.0.1:<free port> until :meth:`stop`."""

    def __init__(self, app) -> None:
        self.app = app
        self._socket = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._socket.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._socket.bind(("127.0.0.1", 0))
        self.port = self._socket.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}"
        self._server = ApiServer(app, log_level="warning", lifespan="on", timeout_graceful_shutdown=5)
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [self._socket]}, daemon=True)

    def start(self) -> "LiveServer":
        self._thread.start()
        deadline = time.monotonic() + 20
        while not self._server.started:
            if time.monotonic() > deadline or not self._thread.is_alive():
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        self._server.request_exit()
        self._thread.join(10)
        self._socket.close()

    def client(self, token: str | None = TOKEN, **kwargs) -> httpx.Client:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=kwargs.pop("timeout", 30.0), **kwargs)


def serve(service) -> LiveServer:
    return LiveServer(create_app(service, ApiToken(TOKEN, None))).start()


@pytest.fixture
def data_dir(tmp_path: Path) -> Path:
    return tmp_path / "data"


def twin_devices(service):
    """The simulated PWM board and KA3005P behind the connected twin (what the pins and
    the supply's output really do, independent of the drivers)."""
    from sim_bench.devices.board import SimulatedBoard
    from sim_bench.devices.ka3005p import SimulatedKa3005p

    owners = [getattr(closer, "__self__", None) for closer in service._session.rig.closers]
    board = next(o for o in owners if isinstance(o, SimulatedBoard))
    supply = next(o for o in owners if isinstance(o, SimulatedKa3005p))
    return board, supply


def coil_deenergised(board, supply) -> bool:
    """The supply output is off and the drive pin is low with no run in progress."""
    now = time.monotonic()
    runs = board.output_runs()
    running = bool(runs) and runs[-1].t_stop_s is None
    return not supply.state.output_on and board.drive_level(now) == 0 and not running


def wait_until(predicate, timeout_s: float = 60.0, interval_s: float = 0.05):
    """Poll ``predicate`` until it returns a true value; that value, or AssertionError."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"condition not met within {timeout_s} s")
        time.sleep(interval_s)


def campaign_state(client: httpx.Client, campaign_id: str) -> dict:
    reply = client.get(f"/campaigns/{campaign_id}")
    assert reply.status_code == 200, reply.text
    return reply.json()


def wait_for_state(client: httpx.Client, campaign_id: str, states: set[str], timeout_s: float = 90.0) -> dict:
    return wait_until(
        lambda: (body := campaign_state(client, campaign_id)) and body["state"] in states and body, timeout_s, 0.1
    )


class EventReader:
    """Reads /events in a thread and keeps every event as (name, data)."""

    def __init__(self, url: str, token: str | None = None) -> None:
        import json

        self._json = json
        self.events: list[tuple[str, dict]] = []
        self._stop = threading.Event()
        self._headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._url = url
        self._thread = threading.Thread(target=self._read, daemon=True)
        self.connected = threading.Event()

    def start(self) -> "EventReader":
        self._thread.start()
        assert self.connected.wait(10), "the event stream did not open"
        return self

    def _read(self) -> None:
        with httpx.Client(timeout=httpx.Timeout(5.0, read=None)) as client:
            with client.stream("GET", self._url + "/events", headers=self._headers) as response:
                assert response.status_code == 200
                self.content_type = response.headers["content-type"]
                self.connected.set()
                name, data = "message", ""
                for line in response.iter_lines():
                    if self._stop.is_set():
                        return
                    if line.startswith("event:"):
                        name = line[6:].strip()
                    elif line.startswith("data:"):
                        data += line[5:].strip()
                    elif line == "" and data:
                        self.events.append((name, self._json.loads(data)))
                        name, data = "message", ""

    def named(self, name: str) -> list[dict]:
        return [data for kind, data in list(self.events) if kind == name]

    def stop(self) -> None:
        self._stop.set()


@pytest.fixture(scope="session")
def twin_server(tmp_path_factory):
    """One server over the connected twin for the module's campaign tests."""
    from rig.api.service import RigService

    service = RigService("sim", tmp_path_factory.mktemp("api-twin"))
    live = serve(service)
    with live.client() as client:
        reply = client.post("/rig/connect")
        assert reply.status_code == 200, reply.text
    live.service = service
    yield live
    live.stop()
