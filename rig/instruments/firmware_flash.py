"""The PWM board's firmware copied and checked over the board's MicroPython REPL (mpremote).

The board's REPL answers only with the maintenance jumper fitted (GP15 to GND at reset,
``firmware/README.md``); without it the firmware serves its protocol from boot with
Ctrl-C disabled, and only the ``hello`` handshake can be had. The files are those of
the installed ``firmware`` package: ``pico_main.py`` goes to ``/main.py`` on the board,
every other ``.py`` file to ``/firmware/``. Hashes are SHA-256, computed on the board by
its ``hashlib``. Needs mpremote (``pip install "capsule-rig[firmware]"``), which talks
to the board over its serial port.
"""

from __future__ import annotations

import ast
import hashlib
import time
from dataclasses import dataclass, field
from importlib import resources

from rig.instruments.errors import InstrumentError
from rig.instruments.pwm_board import PwmBoard

BOARD_PACKAGE = "/firmware"
ENTRY_POINT = ("pico_main.py", "/main.py")
BANNER = b"raw REPL; CTRL-B to exit\r\n"
REPL_WAIT_S = 3.0
"""How long the board's line may stay quiet before it answers Ctrl-A with the raw REPL's banner, or,
serving the protocol, the probe's line with an error [s]."""
HANDSHAKE_TIMEOUT_S = 3.0
"""How long ``check``'s hello over the protocol may take [s] (a board just reset boots first)."""
JUMPER = ("fit the maintenance jumper (GP15 to GND), reset the board (unplug and plug it in) and try again; "
          "firmware/README.md")


class FirmwareToolError(RuntimeError):
    """The board or mpremote cannot do what was asked; the message says why and what to do."""


class NotAtRepl(FirmwareToolError):
    """The board does not answer at its REPL: its firmware serves the protocol."""


@dataclass(frozen=True)
class FirmwareFile:
    """One file of the installed firmware package and where it goes on the board."""

    name: str
    remote: str
    data: bytes

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()


def package_files() -> list[FirmwareFile]:
    """The installed ``firmware`` package's files, the board's ``/main.py`` last (it is
    what boots, so it is written once the package it imports is complete)."""
    files = [FirmwareFile(entry.name, ENTRY_POINT[1] if entry.name == ENTRY_POINT[0] else f"{BOARD_PACKAGE}/{entry.name}",
                          entry.read_bytes())
             for entry in resources.files("firmware").iterdir() if entry.name.endswith(".py")]
    return sorted(files, key=lambda f: (f.remote == ENTRY_POINT[1], f.remote))


@dataclass(frozen=True)
class FileState:
    """A package file beside the board's copy: ``sha256`` of the package's, ``board_sha256``
    of the board's (None: the board has no such file)."""

    name: str
    remote: str
    sha256: str
    board_sha256: str | None

    @property
    def state(self) -> str:
        """``same``, ``differs`` or ``missing`` (on the board)."""
        if self.board_sha256 is None:
            return "missing"
        return "same" if self.board_sha256 == self.sha256 else "differs"

    def to_json(self) -> dict:
        return {"name": self.name, "remote": self.remote, "state": self.state, "sha256": self.sha256,
                "board_sha256": self.board_sha256}


@dataclass
class BoardFiles:
    """What the board holds against the package: each package file, and the files in
    ``/firmware`` on the board that the package does not have (``extra``)."""

    files: list[FileState]
    extra: list[str] = field(default_factory=list)

    @property
    def differing(self) -> list[FileState]:
        return [f for f in self.files if f.state != "same"]

    def to_json(self) -> dict:
        return {"files": [f.to_json() for f in self.files], "extra": self.extra}


_HASHES = """\
import hashlib, binascii, os
def _sha(p):
    try:
        f = open(p, 'rb')
    except OSError:
        return None
    h = hashlib.sha256()
    b = bytearray(512)
    m = memoryview(b)
    while True:
        n = f.readinto(b)
        if not n:
            break
        h.update(m[:n])
    f.close()
    return binascii.hexlify(h.digest()).decode()
try:
    _ls = os.listdir({package!r})
except OSError:
    _ls = []
print(repr(([_sha(p) for p in {paths!r}], _ls)))
"""

_IMPLEMENTATION = """\
import sys
_i = sys.implementation
print(repr((_i.name, '.'.join(str(v) for v in _i.version[:3]), getattr(_i, '_machine', ''), sys.version)))
"""


class BoardRepl:
    """The board's raw REPL on serial port ``port``, through mpremote's transport.

    Opening it sends Ctrl-C, Ctrl-A and waits :data:`REPL_WAIT_S` for the raw REPL;
    a board that serves the protocol instead (no maintenance jumper) raises
    :class:`NotAtRepl`, its protocol left as it was (the probe's line is ended and
    the board's answer to it read away)."""

    def __init__(self, port: str):
        try:
            from mpremote.transport import TransportError
            from mpremote.transport_serial import SerialTransport
        except ImportError:
            raise FirmwareToolError('mpremote is not installed: pip install "capsule-rig[firmware]"') from None
        self._errors = TransportError
        self.port = port
        try:
            self._transport = SerialTransport(port)
        except TransportError as error:
            raise FirmwareToolError(f"cannot open the board's port {port!r}: {error}") from None
        try:
            self._probe()
            self._transport.enter_raw_repl(soft_reset=False)
        except BaseException:
            self._transport.close()
            raise

    def _probe(self) -> None:
        serial = self._transport.serial
        serial.write(b"\r\x03\x03\r\x01")
        if BANNER in self._read(until=BANNER, quiet_s=REPL_WAIT_S):
            return
        serial.write(b"\n")
        self._read(until=b"\n", quiet_s=REPL_WAIT_S)
        raise NotAtRepl(f"the board on {self.port} does not answer at its REPL: its firmware serves the protocol; {JUMPER}")

    def _read(self, until: bytes, quiet_s: float) -> bytes:
        """Bytes until ``until`` has arrived, the line stayed quiet for ``quiet_s`` [s] or it
        chattered for four times that."""
        serial, data = self._transport.serial, b""
        last = time.monotonic()
        deadline = last + 4 * quiet_s
        while until not in data and time.monotonic() - last < quiet_s and time.monotonic() < deadline:
            waiting = serial.in_waiting
            if waiting:
                data += serial.read(waiting)
                last = time.monotonic()
            else:
                time.sleep(0.01)
        return data

    def run(self, code: str) -> str:
        """Execute ``code`` on the board; its printed output. An exception on the board
        raises :class:`FirmwareToolError` with the board's traceback."""
        try:
            output, error = self._transport.exec_raw(code)
        except self._errors as failure:
            raise FirmwareToolError(f"the board on {self.port} stopped answering at its REPL: {failure}") from None
        if error:
            raise FirmwareToolError(f"the board on {self.port} failed running {code.splitlines()[0]!r}: "
                                    f"{error.decode(errors='replace').strip()}")
        return output.decode(errors="replace")

    def implementation(self) -> dict:
        """The board's MicroPython: ``name``, ``version`` (e.g. ``1.27.0``), ``machine`` and ``sys.version``."""
        name, version, machine, full = ast.literal_eval(self.run(_IMPLEMENTATION).strip())
        return {"name": name, "version": version, "machine": machine, "sys_version": full}

    def files(self, files: list[FirmwareFile]) -> BoardFiles:
        """Hash each package file's copy on the board and list ``/firmware`` there."""
        remote = [f.remote for f in files]
        hashes, listed = ast.literal_eval(self.run(_HASHES.format(package=BOARD_PACKAGE, paths=remote)).strip())
        known = {f.name for f in files if f.remote.startswith(BOARD_PACKAGE + "/")}
        extra = sorted(f"{BOARD_PACKAGE}/{name}" for name in listed if name not in known)
        return BoardFiles([FileState(f.name, f.remote, f.sha256, h) for f, h in zip(files, hashes)], extra)

    def write(self, file: FirmwareFile) -> None:
        """Write ``file`` to its place on the board: to ``<remote>.part`` first, then renamed over it."""
        part = file.remote + ".part"
        self.run(f"import os\ntry:\n    os.mkdir({BOARD_PACKAGE!r})\nexcept OSError:\n    pass")
        try:
            self._transport.fs_writefile(part, file.data)
        except self._errors as failure:
            raise FirmwareToolError(f"writing {file.remote} on the board on {self.port} failed: {failure}") from None
        self.run(f"import os\nos.rename({part!r}, {file.remote!r})")

    def start_protocol(self) -> None:
        """Serve the protocol from the board's REPL, as ``/main.py`` does at boot without
        the jumper, until the board is reset (it disables Ctrl-C)."""
        try:
            self._transport.exec_raw_no_follow("from firmware.main import run\nrun()")
        except self._errors as failure:
            raise FirmwareToolError(f"the board on {self.port} did not start its protocol: {failure}") from None

    def close(self) -> None:
        self._transport.close()

    def __enter__(self) -> "BoardRepl":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class FlashReport:
    """What ``flash`` did: the files written and the board's files after it."""

    port: str
    micropython: dict
    written: list[str]
    after: BoardFiles

    @property
    def ok(self) -> bool:
        return not self.after.differing

    def to_json(self) -> dict:
        return {"port": self.port, "micropython": self.micropython, "written": self.written, **self.after.to_json(),
                "ok": self.ok}


def flash(port: str) -> FlashReport:
    """Copy every package file the board lacks or holds otherwise, then hash them all
    again; :class:`NotAtRepl` without the maintenance jumper."""
    files = package_files()
    with BoardRepl(port) as repl:
        micropython = repl.implementation()
        before = {f.remote: f.state for f in repl.files(files).files}
        written = []
        for file in files:
            if before[file.remote] != "same":
                repl.write(file)
                written.append(file.remote)
        after = repl.files(files)
    return FlashReport(port, micropython, written, after)


@dataclass
class CheckReport:
    """What ``check`` found: the board's MicroPython and files (None where its REPL could
    not be reached), the firmware's ``hello`` (None where it did not answer) and why
    anything is missing (``notes``)."""

    port: str
    micropython: dict | None = None
    board: BoardFiles | None = None
    hello: dict | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.board is not None and not self.board.differing and self.hello is not None

    def to_json(self) -> dict:
        return {"port": self.port, "micropython": self.micropython,
                **(self.board.to_json() if self.board is not None else {"files": None, "extra": None}),
                "hello": self.hello, "notes": self.notes, "ok": self.ok}


def handshake(port: str) -> dict:
    """The firmware's ``hello`` reply over the serial protocol (``firmware``, ``version``,
    ``protocol``, ``clock_hz``), through ``PwmBoard``, which stops any output."""
    board = PwmBoard(port, timeout_s=HANDSHAKE_TIMEOUT_S)
    try:
        return {key: value for key, value in board.identity.items() if key not in ("id", "ok")}
    finally:
        board.close()


def check(port: str) -> CheckReport:
    """Compare the board's files with the package's and run the ``hello`` handshake.

    At the REPL (maintenance jumper fitted): MicroPython's version and the file hashes,
    then the protocol is started from the REPL for the handshake (not when a file is
    missing); the board serves it until reset. Without the jumper: the handshake only."""
    report = CheckReport(port)
    try:
        with BoardRepl(port) as repl:
            report.micropython = repl.implementation()
            report.board = repl.files(package_files())
            missing = [f.remote for f in report.board.files if f.state == "missing"]
            if missing:
                report.notes.append(f"protocol not started: the board lacks {', '.join(missing)} "
                                    f"(capsule-rig firmware flash {port})")
                return report
            repl.start_protocol()
    except NotAtRepl:
        report.notes.append(f"files not compared, MicroPython version unknown: the board serves the protocol; {JUMPER}")
    try:
        report.hello = handshake(port)
    except InstrumentError as error:
        report.notes.append(f"hello handshake failed: {error}")
    return report
