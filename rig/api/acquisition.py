"""The coil calibration acquisition run from the operator API, in a background thread.

The procedure is :class:`rig.acquire.coil.CoilAcquisition`, as ``capsule-rig calibrate
coil --acquire`` runs it; the person at the bench answers its prompts from the console
(``POST /acquisitions/{id}/confirm``) instead of the terminal (:class:`ApiOperator`).
While it waits at a prompt the balance is read every :data:`LIVE_READ_S` seconds, and
while it waits for a stable weight every :data:`SETTLING_READ_S` seconds; each reading is
a ``balance`` event, so that the operator sees the pan as the coil moves and settles.
Each state change, prompt and row written is an ``acquisition`` event carrying the
acquisition's status.

Cancelling (and the emergency stop) switches the supply output off before it returns and
keeps it off (:class:`CancellableSupply`); the procedure stops at its next step, the rows
so far staying in the file, which ``capsule-rig calibrate coil --acquire --resume FILE``
continues. Once every reading is taken the instruments are released, the file is fitted
and merged into the calibration file in force as an upload to ``POST /calibration/coil``
is, and the fit's lab-notebook plot is drawn.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections import deque
from contextlib import ExitStack
from pathlib import Path
from typing import Any, Callable, Literal

from pydantic import BaseModel, ConfigDict, Field

from calibration.options import FitOptionError, FitOptions
from rig.acquire.coil import (CURRENT_RANGE_A, REPEATS_RANGE, VOLTAGE_LIMIT_RANGE_V, CoilAcquisition, CoilPlan,
                              CoilPlanError, SupplyNotSwitchedOff, coil_notes, coil_steps, open_coil_log)
from rig.acquire.operator import AcquisitionStopped
from rig.api.errors import ApiError, Conflict, FieldError, InvalidInput, NotFound
from rig.api.events import EventHub
from rig.api.schemas import CalibrationFit
from rig.instruments.balance import BALANCE_PROTOCOLS, Balance, BalanceNotStable, open_balance
from rig.instruments.balance_formats import BalanceReading
from rig.instruments.errors import InstrumentError
from rig.instruments.ka3005p import Ka3005pSupply
from rig.ports.rig import SUPPLY_OFF, retried

ACQUISITION_DIR = "acquisitions"
LIVE_READ_S = 0.25
SETTLING_READ_S = 0.1
STABLE_TIMEOUT_RANGE_S = (0.0, 600.0)
BAUD_RANGE = (300, 921600)
MAX_POSITIONS = 1000
MAX_CURRENTS = 50
MESSAGES_KEPT = 100
ACQUISITIONS_KEPT = 20
CLOSE_WAIT_S = 30.0
ACQUISITION_ID = r"^coil-[0-9]{8}T[0-9]{6}Z(-[0-9]{1,4})?$"

AcquisitionState = Literal["running", "waiting", "cancelling", "fitting", "completed", "cancelled", "failed"]
DRIVING = ("running", "cancelling")
FINAL = ("completed", "cancelled", "failed")


class CoilAcquisitionRequest(BaseModel):
    """A coil acquisition: the plan (as ``calibrate coil --acquire`` takes it) and the instruments."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, json_schema_extra={"examples": [{
        "positions_mm": [2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30], "currents_A": [0.5],
        "balance_url": "/dev/ttyUSB0"}]})

    positions_mm: list[float] = Field(min_length=1, max_length=MAX_POSITIONS,
                                      description="coil positions from the balance datum [mm], in the order walked")
    currents_A: list[float] = Field(
        min_length=1, max_length=MAX_CURRENTS,
        description=f"coil currents [A], magnitudes, each {CURRENT_RANGE_A[0]:g} < I <= {CURRENT_RANGE_A[1]:g}: "
                    f"each is driven in both polarities unless reverse is false")
    repeats: int = Field(1, ge=REPEATS_RANGE[0], le=REPEATS_RANGE[1],
                         description="readings per position, polarity and current")
    reverse: bool = Field(True, description="both polarities (the operator swaps the leads at a prompt)")
    voltage_limit_V: float = Field(12.0, gt=VOLTAGE_LIMIT_RANGE_V[0], le=VOLTAGE_LIMIT_RANGE_V[1],
                                   description="supply voltage set-point in constant-current drive [V]")
    stable_timeout_s: float = Field(20.0, gt=STABLE_TIMEOUT_RANGE_S[0], le=STABLE_TIMEOUT_RANGE_S[1],
                                    description="longest wait for a stable balance reading [s]")
    balance_url: str = Field(min_length=1, max_length=200, description="balance port (/dev/ttyUSB0, socket://host:port)")
    balance_protocol: Literal[tuple(BALANCE_PROTOCOLS)] = Field("mt-sics", description="balance protocol")
    balance_baud: int = Field(9600, ge=BAUD_RANGE[0], le=BAUD_RANGE[1], description="balance baud rate [Bd]")
    supply_url: str | None = Field(None, min_length=1, max_length=200,
                                   description="KA3005P port feeding the coil directly; null: the connected rig's supply")

    def plan(self) -> CoilPlan:
        """The acquisition's plan (SI); 422 naming the field, value and allowed range."""
        try:
            return CoilPlan(tuple(p * 1e-3 for p in self.positions_mm), tuple(self.currents_A), self.repeats,
                            self.reverse, self.voltage_limit_V)
        except CoilPlanError as error:
            raise InvalidInput(str(error), [FieldError(field=error.field, value=error.value, allowed=error.allowed,
                                                       message=str(error), location="body")]) from None


class ConfirmRequest(BaseModel):
    """The operator has done what the prompt asks (moved the coil, swapped the leads)."""

    model_config = ConfigDict(extra="forbid")

    prompt: int = Field(ge=1, description="the id of the prompt done (the status's prompt.id)")


class AcquisitionStep(BaseModel):
    """One reading of the plan."""

    index: int = Field(ge=0, description="its number in the plan (the data file's step column)")
    position_mm: float
    polarity: Literal["+", "-"] = Field(description="the coil's leads: + as wired, - swapped")
    current_A: float = Field(ge=0, description="the current wanted [A]; 0: a zero reading")


class AcquisitionProgress(BaseModel):
    rows_written: int = Field(ge=0, description="readings in the data file so far")
    readings_total: int = Field(ge=1, description="readings the plan takes")
    position_index: int | None = Field(description="0-based index of the position of the next reading; null once all are taken")
    positions_total: int = Field(ge=1)
    step: AcquisitionStep | None = Field(description="the reading under way or next; null once all are taken")


class AcquisitionPrompt(BaseModel):
    """What the operator is asked to do; the acquisition waits until it is confirmed."""

    id: int = Field(ge=1, description="give it to POST /acquisitions/{id}/confirm")
    message: str
    time_s: float = Field(description="when asked, seconds since the epoch")


class BalanceShown(BaseModel):
    """The latest balance reading: the mass on the pan [g] and whether the balance calls it stable,
    or why it could not be read."""

    reading_g: float | None = None
    stable: bool | None = None
    error: str | None = None
    time_s: float = Field(description="when read, seconds since the epoch")


class CoilAcquisitionStatus(BaseModel):
    """A coil acquisition: its state, progress, the prompt waiting for the operator, the latest
    balance reading and, once it has completed, the fit."""

    id: str
    url: str
    state: AcquisitionState = Field(description=(
        "running: taking readings; waiting: for the operator to confirm the prompt; cancelling: the supply is off, "
        "the procedure is stopping; fitting: every reading taken, instruments released; completed, cancelled, failed"))
    plan: dict[str, Any] = Field(description="positions_mm, currents_A, repeats, reverse, voltage_limit_V")
    balance: str = Field(description="the balance's protocol, identity and port")
    supply: str = Field(description="the supply's identity, and its port or that it is the rig's")
    data_file: str = Field(description="the CSV the readings are written to, row by row")
    data_url: str
    progress: AcquisitionProgress
    prompt: AcquisitionPrompt | None = None
    reading: BalanceShown | None = None
    messages: list[str] = Field(description=f"what the procedure said, oldest first (the last {MESSAGES_KEPT})")
    error: str | None = Field(None, description="why it failed or was cancelled, and where the rows are")
    fit: CalibrationFit | None = Field(None, description="the coil fit merged into the calibration file, once completed")
    plot_url: str | None = Field(None, description="the fit's lab-notebook plot (PNG), once completed")
    started_s: float
    finished_s: float | None = None


class CancellableSupply:
    """The acquisition's supply. :meth:`cancel` switches its output off and from then on it
    refuses to switch it on (:class:`AcquisitionStopped`), so nothing energises the coil once a
    cancel has returned."""

    def __init__(self, supply) -> None:
        self.inner = supply
        self._lock = threading.Lock()
        self._cancelled: str | None = None

    def set_voltage(self, voltage_V: float) -> None:
        self.inner.set_voltage(voltage_V)

    def set_current_limit(self, current_A: float) -> None:
        self.inner.set_current_limit(current_A)

    def measure(self) -> tuple[float, float]:
        """(voltage [V], current [A]) measured at the output."""
        return self.inner.measure()

    def output_off(self) -> None:
        self.inner.output_off()

    def output_on(self) -> None:
        with self._lock:
            if self._cancelled is not None:
                raise AcquisitionStopped(self._cancelled)
            self.inner.output_on()

    def cancel(self, reason: str) -> list[str]:
        """Switch the output off now and keep it off; the failures (empty when it is off)."""
        with self._lock:
            self._cancelled = reason
            try:
                retried(self.inner.output_off)
            except InstrumentError as error:
                return [f"could not {SUPPLY_OFF} (coil acquisition): {error}"]
        return []


class LiveBalance:
    """``balance`` with every reading it takes handed to ``shown`` (a :class:`BalanceShown`).

    :meth:`stable_weight` reads the balance every :data:`SETTLING_READ_S` until it calls the
    weight stable, then returns the driver's own stable reading, as the command line records;
    it raises :class:`AcquisitionStopped` once ``stopped()`` gives a reason.
    """

    def __init__(self, balance: Balance, shown: Callable[[BalanceShown], None], stopped: Callable[[], str | None]):
        self.inner = balance
        self.name = balance.name
        self._shown = shown
        self._stopped = stopped

    def show(self) -> None:
        """Read the balance once and hand the reading on; a failure is handed on, not raised
        (the next stable reading reports a balance that is gone)."""
        try:
            reading = self.inner.weight()
        except InstrumentError as error:
            self._shown(BalanceShown(error=str(error), time_s=time.time()))
            return
        self._show(reading)

    def _show(self, reading: BalanceReading) -> None:
        self._shown(BalanceShown(reading_g=reading.mass_kg * 1e3, stable=reading.stable, time_s=time.time()))

    def stable_weight(self, timeout_s: float) -> BalanceReading:
        """The next stable reading; :class:`BalanceNotStable` after ``timeout_s`` [s] naming the last one."""
        deadline = time.monotonic() + timeout_s
        while True:
            reason = self._stopped()
            if reason is not None:
                raise AcquisitionStopped(reason)
            reading = self.inner.weight()
            self._show(reading)
            if reading.stable:
                break
            if time.monotonic() >= deadline:
                raise BalanceNotStable(f"{self.name}: no stable weight within {timeout_s:g} s (it shows "
                                       f"{reading.mass_kg * 1e3:.5g} g, dynamic: {reading.raw!r}); is the balance "
                                       f"in a draught or touched?")
            time.sleep(SETTLING_READ_S)
        reading = self.inner.stable_weight(timeout_s)
        self._show(reading)
        return reading

    def close(self) -> None:
        self.inner.close()


class ApiOperator:
    """The person at the console, as :class:`rig.acquire.coil.CoilAcquisition` sees them: the
    ``say`` and ``confirm`` of :class:`rig.acquire.operator.Operator` (the coil procedure asks
    for nothing typed).

    ``say`` hands each message to ``told``. ``confirm`` shows its prompt (``prompted``) and
    waits until :meth:`answer` is given its id, calling ``waiting()`` between waits of
    :data:`LIVE_READ_S` (the live balance reading); after :meth:`stop` the wait, and any
    later one, raises :class:`AcquisitionStopped`.
    """

    def __init__(self, told: Callable[[str], None], prompted: Callable[[], None], waiting: Callable[[], None]):
        self._told = told
        self._prompted = prompted
        self._waiting = waiting
        self._condition = threading.Condition()
        self._ids = itertools.count(1)
        self._answered = 0
        self._stopped: str | None = None
        self.prompt: AcquisitionPrompt | None = None

    def say(self, message: str) -> None:
        self._told(message)

    def confirm(self, message: str) -> None:
        with self._condition:
            self._raise_if_stopped(message)
            prompt = AcquisitionPrompt(id=next(self._ids), message=message, time_s=time.time())
            self.prompt = prompt
        self._prompted()
        while True:
            self._waiting()
            with self._condition:
                done = self._condition.wait_for(lambda: self._answered == prompt.id or self._stopped is not None,
                                                LIVE_READ_S)
                self._raise_if_stopped(message)
                if done:
                    return

    def _raise_if_stopped(self, message: str) -> None:
        if self._stopped is not None:
            self.prompt = None
            raise AcquisitionStopped(f"{self._stopped} at: {message}")

    def answer(self, prompt_id: int) -> None:
        """The operator has done what prompt ``prompt_id`` asks; 409 when it is not the one waiting."""
        with self._condition:
            waiting = self.prompt
            if waiting is None or waiting.id != prompt_id:
                now = f"prompt {waiting.id} is waiting" if waiting is not None else "no prompt is waiting"
                raise Conflict("no_such_prompt", f"prompt {prompt_id} is not waiting for confirmation ({now})")
            self._answered = prompt_id
            self.prompt = None
            self._condition.notify_all()

    def stop(self, reason: str) -> None:
        """Make the wait under way, and every later one, raise :class:`AcquisitionStopped` with ``reason``."""
        with self._condition:
            self._stopped = reason
            self._condition.notify_all()

    @property
    def stopped(self) -> str | None:
        """Why the acquisition was stopped, or None."""
        return self._stopped


class CoilAcquisitionRun:
    """One coil acquisition: the procedure on its own thread, then the fit.

    ``merge(kind, filename, content, options)`` fits the finished file and merges it into the
    calibration file (:meth:`rig.api.service.RigService.fit_calibration`); ``owns_supply``
    says whether the supply is closed at the end (one opened for the acquisition) or left
    open (the rig's).
    """

    def __init__(self, ident: str, plan: CoilPlan, request: CoilAcquisitionRequest, options: FitOptions,
                 supply, supply_text: str, owns_supply: bool, balance: Balance, balance_text: str, path: Path,
                 hub: EventHub, merge: Callable[[str, str, bytes, FitOptions], CalibrationFit]):
        self.id = ident
        self.plan = plan
        self.request = request
        self.options = options
        self.supply = CancellableSupply(supply)
        self.supply_text = supply_text
        self.uses_rig_supply = not owns_supply
        self.path = path
        self.plot_path = path.with_suffix(".png")
        self._hub = hub
        self._merge = merge
        self._lock = threading.RLock()
        self._state: AcquisitionState = "running"
        self._messages: deque[str] = deque(maxlen=MESSAGES_KEPT)
        self._reading: BalanceShown | None = None
        self._error: str | None = None
        self._fit: CalibrationFit | None = None
        self._started = time.time()
        self._finished: float | None = None
        self._steps = coil_steps(plan)
        self._per_position = (2 if plan.reverse else 1) * (1 + len(plan.currents_A) * plan.repeats)
        self.operator = ApiOperator(self._told, self._publish, self._show_live)
        self.balance = LiveBalance(balance, self._shown, lambda: self.operator.stopped)
        self.balance_text = balance_text
        notes = coil_notes(getattr(supply, "identity", "unknown"), balance_text) + [
            f"acquired through the operator API, acquisition {ident}"]
        self.log, _ = open_coil_log(path, plan, False, notes)
        self._thread = threading.Thread(target=self._run, name=f"acquisition-{ident}", daemon=True)

    # -- state -------------------------------------------------------------------------------

    @property
    def state(self) -> AcquisitionState:
        return self._state

    @property
    def driving(self) -> bool:
        """True while the procedure may still switch the supply on (until its instruments are released)."""
        return self._state in DRIVING

    def status(self) -> CoilAcquisitionStatus:
        with self._lock:
            prompt = self.operator.prompt
            state = "waiting" if self._state == "running" and prompt is not None else self._state
            url = f"/acquisitions/{self.id}"
            return CoilAcquisitionStatus(
                id=self.id, url=url, state=state, plan=self.plan.to_json(), balance=self.balance_text,
                supply=self.supply_text, data_file=str(self.path), data_url=f"{url}/data.csv",
                progress=self._progress(), prompt=prompt, reading=self._reading, messages=list(self._messages),
                error=self._error, fit=self._fit,
                plot_url=f"{url}/plot.png" if self._fit is not None and self.plot_path.is_file() else None,
                started_s=self._started, finished_s=self._finished)

    def _progress(self) -> AcquisitionProgress:
        done = len(self.log.rows)
        step = self._steps[done] if done < len(self._steps) else None
        return AcquisitionProgress(
            rows_written=done, readings_total=len(self._steps), positions_total=len(self.plan.positions_m),
            position_index=None if step is None else min(done // self._per_position, len(self.plan.positions_m) - 1),
            step=None if step is None else AcquisitionStep(index=step.index, position_mm=step.position_m * 1e3,
                                                            polarity=step.polarity, current_A=step.current_A))

    def _publish(self) -> None:
        self._hub.publish("acquisition", self.status().model_dump(mode="json"))

    def _told(self, message: str) -> None:
        with self._lock:
            self._messages.append(message)
        self._publish()

    def _shown(self, reading: BalanceShown) -> None:
        with self._lock:
            self._reading = reading
        self._hub.publish("balance", {"acquisition_id": self.id, **reading.model_dump(exclude={"time_s"}, exclude_none=True)})

    def _show_live(self) -> None:
        self.balance.show()

    # -- operator ----------------------------------------------------------------------------

    def start(self) -> None:
        self._thread.start()
        self._publish()

    def confirm(self, prompt_id: int) -> CoilAcquisitionStatus:
        self.operator.answer(prompt_id)
        self._publish()
        return self.status()

    def stop(self, reason: str) -> list[str]:
        """Stop taking readings: the supply output off now and kept off, the procedure ending at
        its next step; the failures to switch it off (empty when it is off)."""
        with self._lock:
            if not self.driving:
                return []
            if self._state == "running":
                self._state = "cancelling"
            self.operator.stop(reason)
            failures = self.supply.cancel(reason)
        self._publish()
        return failures

    def join(self, timeout_s: float) -> None:
        self._thread.join(timeout_s)

    # -- the thread --------------------------------------------------------------------------

    def _run(self) -> None:
        failure = self._take_readings()
        with self._lock:
            self._release()
            if failure is not None:
                self._finish(*failure)
                return
            self._state = "fitting"
        self._publish()
        self._fit_readings()

    def _take_readings(self) -> tuple[AcquisitionState, str] | None:
        """Run the procedure; None when every reading is in the file, else the final state and why."""
        try:
            with self.log:
                CoilAcquisition(self.plan, self.supply, self.balance, self.operator, self.log,
                                self.request.stable_timeout_s).run()
        except AcquisitionStopped as stopped:
            return "cancelled", f"{stopped}; supply output off; {self._rows_kept()}"
        except SupplyNotSwitchedOff as error:
            return "failed", f"{error}; {self._rows_kept()}"
        except Exception as error:
            return "failed", f"{error}; supply output off; {self._rows_kept()}"
        return None

    def _rows_kept(self) -> str:
        return (f"the {len(self.log.rows)} rows so far are in {self.path}; continue with capsule-rig calibrate coil "
                f"--acquire --resume {self.path}")

    def _release(self) -> None:
        """Close the balance, and the supply when it was opened for the acquisition (its output off first)."""
        closers = [self.balance.close] + ([] if self.uses_rig_supply else [self.supply.inner.close])
        for closer in closers:
            try:
                closer()
            except InstrumentError as error:
                self._told(f"closing an instrument failed: {error}")

    def _fit_readings(self) -> None:
        from calibration.fits import fit_file

        try:
            result = fit_file("coil", self.path, **self.options.for_kind("coil"))
            result.plot(self.plot_path)
            fit = self._merge("coil", self.path.name, self.path.read_bytes(), self.options)
        except Exception as error:
            self._finish("failed", f"fitting the readings failed: {error}; the readings are in {self.path}")
            return
        with self._lock:
            self._fit = fit
        self._finish("completed", None)

    def _finish(self, state: AcquisitionState, error: str | None) -> None:
        with self._lock:
            self._state = state
            self._error = error
            self._finished = time.time()
            if error is not None:
                self._messages.append(error)
        self._publish()


class CoilAcquisitions:
    """This server's coil acquisitions (the last :data:`ACQUISITIONS_KEPT`), at most one taking readings at a time.

    Files go to ``data_dir/acquisitions/<id>.csv`` and ``.png``; ``merge`` fits and merges a
    finished file (:meth:`rig.api.service.RigService.fit_calibration`).
    """

    def __init__(self, hub: EventHub, data_dir: Path, merge: Callable[[str, str, bytes, FitOptions], CalibrationFit]):
        self._hub = hub
        self.folder = Path(data_dir) / ACQUISITION_DIR
        self._merge = merge
        self._lock = threading.Lock()
        self._starting = threading.Lock()
        self._runs: dict[str, CoilAcquisitionRun] = {}

    def driving(self) -> CoilAcquisitionRun | None:
        """The acquisition taking readings, or None."""
        with self._lock:
            return next((run for run in self._runs.values() if run.driving), None)

    def refuse_while_driving(self, action: str, rig_supply_only: bool = False) -> None:
        """409 naming the acquisition that drives a supply (with ``rig_supply_only``: the rig's)."""
        run = self.driving()
        if run is not None and (run.uses_rig_supply or not rig_supply_only):
            raise Conflict("acquisition_running", f"coil acquisition {run.id} is driving the supply; {action} once it "
                                                  f"has finished, or cancel it (POST /acquisitions/{run.id}/cancel)")

    def start(self, request: CoilAcquisitionRequest, options: FitOptions, rig_supply=None) -> CoilAcquisitionStatus:
        """Open the instruments and start ``request`` on ``rig_supply``, or on the supply at its
        ``supply_url``; 422 for a plan value or fit option out of range, 409 while another
        acquisition takes readings, 503 when an instrument cannot be opened."""
        plan = request.plan()
        try:
            options.for_kind("coil")
        except FitOptionError as error:
            raise InvalidInput(str(error), [FieldError(field=error.field, value=error.value, allowed=error.allowed,
                                                       message=str(error), location="query")]) from None
        with self._starting:
            self.refuse_while_driving("start another")
            self.folder.mkdir(parents=True, exist_ok=True)
            run = self._open(self._new_id(), plan, request, options, rig_supply)
            with self._lock:
                self._runs[run.id] = run
                finished = [key for key, kept in self._runs.items() if kept.state in FINAL]
                for key in finished[:max(0, len(self._runs) - ACQUISITIONS_KEPT)]:
                    del self._runs[key]
        run.start()
        return run.status()

    def _open(self, ident: str, plan: CoilPlan, request: CoilAcquisitionRequest, options: FitOptions,
              rig_supply) -> CoilAcquisitionRun:
        """The acquisition ``ident`` with its instruments open and its file started; nothing is
        left open when that fails."""
        with ExitStack() as opened:
            balance = _opened("balance_url", request.balance_url, lambda: open_balance(
                request.balance_url, request.balance_protocol, baudrate=request.balance_baud))
            opened.callback(balance.close)
            balance_text = f"{request.balance_protocol} {getattr(balance, 'identity', 'balance')} on {request.balance_url}"
            if rig_supply is None:
                supply = _opened("supply_url", request.supply_url, lambda: Ka3005pSupply(request.supply_url))
                opened.callback(supply.close)
                supply_text = f"{supply.identity} on {request.supply_url}"
            else:
                supply, supply_text = rig_supply, f"the rig's supply ({rig_supply.identity})"
            run = CoilAcquisitionRun(ident, plan, request, options, supply, supply_text, rig_supply is None, balance,
                                     balance_text, self.folder / f"{ident}.csv", self._hub, self._merge)
            opened.pop_all()
            return run

    def _new_id(self) -> str:
        """``coil-<UTC time>``, numbered ``-2``, ``-3`` ... after an acquisition started in the same second."""
        stamp = "coil-" + time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        ident, number = stamp, 1
        while ident in self._runs or (self.folder / f"{ident}.csv").exists():
            number += 1
            ident = f"{stamp}-{number}"
        return ident

    def get(self, ident: str) -> CoilAcquisitionRun:
        """The acquisition ``ident``; 404 when this server has none by that id."""
        with self._lock:
            run = self._runs.get(ident)
        if run is None:
            raise NotFound("coil acquisition", ident)
        return run

    def list(self) -> list[CoilAcquisitionStatus]:
        """Every acquisition kept, newest first."""
        with self._lock:
            runs = list(self._runs.values())
        return [run.status() for run in reversed(runs)]

    def cancel(self, ident: str) -> CoilAcquisitionStatus:
        """Cancel acquisition ``ident``: returns once the supply output is off (503 when it could
        not be switched off); 409 when it takes no more readings."""
        run = self.get(ident)
        if not run.driving:
            raise Conflict("acquisition_not_running", f"coil acquisition {ident} is {run.status().state}: it takes "
                                                      f"no more readings and the supply is not driven")
        failures = run.stop("cancelled by the operator")
        if failures:
            raise ApiError(503, "supply_not_off", "; ".join(failures) + ": switch the supply off by hand")
        return run.status()

    def stop(self, reason: str) -> list[str]:
        """Stop the acquisition taking readings, if any (its supply output off); the failures."""
        run = self.driving()
        return [] if run is None else run.stop(reason)

    def close(self) -> None:
        """At server shutdown: stop the acquisition taking readings and wait for its thread."""
        self.stop("the server is shutting down")
        with self._lock:
            runs = list(self._runs.values())
        for run in runs:
            run.join(CLOSE_WAIT_S)


def _opened(field: str, url: str, opener: Callable[[], Any]) -> Any:
    """The instrument ``opener`` opens; 503 naming ``field`` and ``url`` when it cannot."""
    try:
        return opener()
    except (InstrumentError, ValueError, OSError) as error:
        raise ApiError(503, "instrument_unavailable", f"{field} {url}: {error}") from None
