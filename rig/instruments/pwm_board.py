"""Driver of our RP2040 PWM board (JSON-lines protocol, ``firmware/``).

Connecting performs the ``hello`` handshake (refusing another firmware or protocol
version with ``VersionMismatch``) and stops any output. ``retune`` changes period and
duty of a running drive at its next period boundary, in whole periods, the count going
on (firmware ≥ 1.1.0; ``firmware/README.md``). While a run is on, a heartbeat
``ping`` keeps the board's watchdog fed; if this process dies, the board stops by
itself after its watchdog interval. Every reply has a timeout; a garbled reply raises
``GarbledReply``, a dead port ``PortError``; each error inside the driver first tries
to stop the output.
"""

from __future__ import annotations

import itertools
import json
import threading

from rig.instruments.errors import (CommandRejected, GarbledReply, InstrumentError, PortError, ReplyTimeout,
                                    SettingOutOfRange, Unsupported, VersionMismatch)
from rig.instruments.pwm_source import PwmSource, PwmStatus, check_drive, check_setting
from rig.instruments.safety import switch_off_on_error, switch_off_unless_lost_reply
from rig.instruments.transport import SerialTransport

FIRMWARE = "capsule-pwm"
PROTOCOL = 1
RETUNE_VERSION = (1, 1, 0)
BAUDRATE = 115200
MAX_LINE = 256


class _Pending:
    """A request waiting for its reply: ``done`` is set once ``reply`` or ``error`` is."""

    def __init__(self) -> None:
        self.done = threading.Event()
        self.reply: dict | None = None
        self.error: InstrumentError | None = None


class PwmBoard(PwmSource):
    """Our PWM board on ``url``.

    ``timeout_s``: limit on every reply [s]; ``watchdog_s``: silence after which the
    board stops a run by itself [s]; ``heartbeat_s``: ping interval while running
    (default a quarter of the watchdog) [s]; ``limit_s``: longest run [s].
    """

    name = "pwm_board"

    def __init__(self, url: str, timeout_s: float = 1.0, watchdog_s: float = 2.0,
                 heartbeat_s: float | None = None, limit_s: float = 600.0):
        super().__init__()
        if not 0.05 <= watchdog_s <= 60:
            raise SettingOutOfRange("watchdog_s", watchdog_s, 0.05, 60, "s")
        if not 0.1 <= limit_s <= 3600:
            raise SettingOutOfRange("limit_s", limit_s, 0.1, 3600, "s")
        heartbeat_s = heartbeat_s if heartbeat_s is not None else watchdog_s / 4
        if not 0 < heartbeat_s < watchdog_s:
            raise SettingOutOfRange("heartbeat_s", heartbeat_s, 0, watchdog_s, "s (exclusive: pings must come "
                                    "more often than the watchdog interval)")
        self.url = url
        self.timeout_s = timeout_s
        self.watchdog_s = watchdog_s
        self.heartbeat_s = heartbeat_s
        self.limit_s = limit_s
        self.clock_hz: int | None = None
        self.identity: dict = {}
        self.running = False
        self._ids = itertools.count(1)
        self._pending: dict[int, _Pending] = {}
        self._lock = threading.Lock()
        self._dead: PortError | None = None
        self._closing = threading.Event()
        self._heartbeat_wake = threading.Event()
        self._transport = SerialTransport(url, BAUDRATE, timeout_s, name=self.name)
        self._reader = threading.Thread(target=self._read_loop, name="pwm-board-reader", daemon=True)
        self._reader.start()
        self._heartbeat = threading.Thread(target=self._heartbeat_loop, name="pwm-board-heartbeat", daemon=True)
        self._heartbeat.start()
        try:
            self._handshake()
            self._request("stop")
        except BaseException:
            self._shutdown()
            raise

    def _handshake(self) -> None:
        reply = self._request("hello")
        self.identity = reply
        if reply.get("firmware") != FIRMWARE or reply.get("protocol") != PROTOCOL:
            raise VersionMismatch(f"{self.name}: board at {self.url!r} runs firmware {reply.get('firmware')!r} "
                                  f"{reply.get('version')!r} with protocol {reply.get('protocol')!r}; "
                                  f"this driver needs {FIRMWARE!r} protocol {PROTOCOL}")
        clock_hz = reply.get("clock_hz")
        if not isinstance(clock_hz, int) or clock_hz <= 0:
            raise GarbledReply(f"{self.name}: hello reply has no valid clock_hz: {reply!r}")
        self.clock_hz = clock_hz

    # -- protocol plumbing -------------------------------------------------------------

    def _send(self, command: str, fields: dict, pending: _Pending | None) -> int:
        request_id = next(self._ids)
        line = json.dumps({"id": request_id, "cmd": command, **fields}).encode() + b"\n"
        if len(line) > MAX_LINE:
            raise ValueError(f"request {command!r} is {len(line)} bytes, the board takes at most {MAX_LINE}")
        with self._lock:
            if self._dead is not None:
                raise self._dead
            if pending is not None:
                self._pending[request_id] = pending
        self._transport.write(line)
        return request_id

    def _request(self, command: str, fields: dict | None = None) -> dict:
        """Send ``command`` and wait for its reply; raises on timeout, garbage or refusal."""
        pending = _Pending()
        request_id = self._send(command, fields or {}, pending)
        try:
            if not pending.done.wait(self.timeout_s):
                raise ReplyTimeout(f"{self.name}: no reply to {command!r} within {self.timeout_s} s")
        finally:
            with self._lock:
                self._pending.pop(request_id, None)
        if pending.error is not None:
            raise pending.error
        reply = pending.reply
        if not reply.get("ok"):
            raise CommandRejected(f"{self.name}: {command!r} refused: {reply.get('error')}: {reply.get('msg')}",
                                  reply.get("error"))
        return reply

    def _read_loop(self) -> None:
        while not self._closing.is_set():
            try:
                line = self._transport.read_line(0.05, max_bytes=4 * MAX_LINE)
            except PortError as error:
                self._port_died(error)
                return
            if line is not None:
                self._dispatch(line)

    def _port_died(self, error: PortError) -> None:
        with self._lock:
            if self._closing.is_set():
                return
            self._dead = error
            pending = list(self._pending.values())
        for slot in pending:
            slot.error = error
            slot.done.set()
        if self.running:
            self.running = False
            self._emit("stopped", None, "port")

    def _dispatch(self, line: bytes) -> None:
        """Route one received line: an event to the listeners, a reply to its request.

        A reply without ``id`` (the board's fault report) and a garbled line go to the
        oldest waiting request, the garbled one as ``GarbledReply``.
        """
        try:
            message = json.loads(line)
        except ValueError:
            message = None
        if isinstance(message, dict) and isinstance(message.get("evt"), str):
            self._on_event(message)
            return
        is_reply = isinstance(message, dict) and "ok" in message and (
            message.get("id") is None or isinstance(message.get("id"), int))
        with self._lock:
            if is_reply and message.get("id") is not None:
                slot = self._pending.get(message["id"])
            else:
                slot = self._pending[min(self._pending)] if self._pending else None
        if slot is None:
            return
        if is_reply:
            slot.reply = message
        else:
            slot.error = GarbledReply(f"{self.name}: garbled reply {line[:80]!r}")
        slot.done.set()

    def _on_event(self, message: dict) -> None:
        if message["evt"] == "started":
            self.running = True
            self._heartbeat_wake.set()
            self._emit("started")
        elif message["evt"] == "retuned":
            self._on_retuned(message)
        elif message["evt"] == "stopped":
            self.running = False
            self._emit("stopped", message.get("cycles"), message.get("reason"))

    def _on_retuned(self, message: dict) -> None:
        try:
            period, high = int(message["period_cycles"]), int(message["high_cycles"])
            first, start = int(message["cycle"]), int(message["start_cycles"])
        except (KeyError, TypeError, ValueError):
            self._emit("retuned")
            return
        self._emit("retuned", first, period_s=period / self.clock_hz, duty=high / period,
                   since_start_s=start / self.clock_hz)

    def _heartbeat_loop(self) -> None:
        while not self._closing.is_set():
            if not self.running:
                self._heartbeat_wake.wait(0.1)
                self._heartbeat_wake.clear()
                continue
            try:
                self._send("ping", {}, None)
            except (InstrumentError, ValueError):
                pass
            self._closing.wait(self.heartbeat_s)

    def _safely(self, action, *args):
        return switch_off_on_error(self._stop_quietly, action, *args)

    def _stop_quietly(self) -> None:
        try:
            self._request("stop")
        except (InstrumentError, ValueError):
            pass

    # -- PwmSource ---------------------------------------------------------------------

    def configure(self, period_s: float, duty: float, cycles: int) -> tuple[float, float]:
        check_drive(period_s, duty, cycles)
        reply = self._safely(self._request, "configure", {
            "period_us": round(period_s * 1e6, 3), "duty": duty, "cycles": cycles,
            "watchdog_ms": round(self.watchdog_s * 1000), "limit_ms": round(self.limit_s * 1000)})
        return self._safely(self._actual, reply)

    def _actual(self, reply: dict) -> tuple[float, float]:
        try:
            period_cycles, high_cycles = int(reply["period_cycles"]), int(reply["high_cycles"])
        except (KeyError, TypeError, ValueError) as error:
            raise GarbledReply(f"{self.name}: reply lacks the cycle counts: {reply!r}") from error
        return period_cycles / self.clock_hz, high_cycles / period_cycles

    def retune(self, period_s: float, duty: float) -> tuple[float, float]:
        """Change period [s] and duty of the running drive; returns the actual (period_s, duty).

        The new setting starts with the first period boundary the board reaches after
        the request (the period under way ends as it was): whole periods of the old
        setting, then whole periods of the new one, the sync output high throughout and
        the run's cycle count going on (a finite run still ends after its ``cycles``).
        With a retune still waiting for its boundary, a newer one replaces any older one
        waiting behind it. A ``retuned`` event (``cycles`` = its first period) follows.
        Refused by the board (``CommandRejected``, code ``not_running``) unless running;
        ``Unsupported`` if the firmware predates retune.
        """
        check_setting(period_s, duty)
        version = self._version()
        if version is not None and version < RETUNE_VERSION:
            raise Unsupported(f"{self.name}: firmware {self.identity.get('version')} at {self.url!r} has no retune "
                              f"(needs {'.'.join(map(str, RETUNE_VERSION))} or later; flash firmware/)")
        reply = self._safely(self._request, "retune", {"period_us": round(period_s * 1e6, 3), "duty": duty})
        return self._safely(self._actual, reply)

    def _version(self) -> tuple[int, ...] | None:
        try:
            return tuple(int(part) for part in str(self.identity.get("version")).split("."))
        except ValueError:
            return None

    def start(self) -> None:
        self._safely(self._request, "start")
        self.running = True
        self._heartbeat_wake.set()

    def stop(self) -> None:
        self._safely(self._request, "stop")

    def ping(self) -> None:
        self._safely(self._request, "ping")

    def status(self) -> PwmStatus:
        reply = switch_off_unless_lost_reply(self._stop_quietly, self._request, "status")
        return switch_off_unless_lost_reply(self._stop_quietly, self._status_from, reply)

    def _status_from(self, reply: dict) -> PwmStatus:
        try:
            config = reply.get("config") or {}
            period, high = config.get("period_cycles"), config.get("high_cycles")
            return PwmStatus(state=reply.get("state"), cycles=reply.get("cycles"),
                             period_s=period / self.clock_hz if period else None,
                             duty=high / period if period and high else None)
        except (AttributeError, TypeError) as error:
            raise GarbledReply(f"{self.name}: status reply has no valid config cycle counts: {reply!r}") from error

    def close(self) -> None:
        """Stop the output (best effort), then close the port."""
        if self._closing.is_set():
            return
        if self._dead is None:
            self._stop_quietly()
        self._shutdown()

    def _shutdown(self) -> None:
        self._closing.set()
        self._heartbeat_wake.set()
        self._reader.join(timeout=2)
        self._heartbeat.join(timeout=2)
        self._transport.close()
