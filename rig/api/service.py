"""The rig as the API sees it: connection, emergency stop, one campaign at a time, live state.

Every method is safe to call from the server's worker threads. Status reads come from
memory (the engine's snapshot, the latest readback), never from the instruments, so a
burst of requests cannot slow a trial; only the emergency stop waits, and only for the
coil to be de-energised.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

from calibration import CalibrationError
from rig import software_version
from rig.api.acquisition import CoilAcquisitionRequest, CoilAcquisitions, CoilAcquisitionStatus
from rig.api.calibrations import CalibrationBook, FitOptionError, FitOptions
from rig.api.errors import ApiError, Conflict, FieldError, InvalidInput, NotFound
from rig.api.events import EventHub
from rig.api.frames import FrameTap
from rig.api.live import LiveState
from rig.api.schemas import CalibrationFit, CalibrationState, CampaignComparison, DeviceInfo, Health, PwmStatus, RigStatus, StopReport, SupplyReadback
from rig.data.agreement import DRAWS
from rig.campaign import Session, open_session
from rig.data.campaign_comparison import compare_campaign
from rig.config import ConfigError, RigConfig, load_rig_config
from rig.engine.plan import Plan, PlanError, TrialSpec, envelope, expand
from rig.ports.rig import steps_done
from rig.engine.runner import CampaignBusy, CampaignEngine
from rig.engine.safety import PlanRefused
from rig.data.store import FINAL_STATES, STATES as CAMPAIGN_STATES, CampaignRow, RunStore, UnknownCampaign, validate_campaign_id
from sim_bench.params import ModelParams

CALIBRATION_FILE = "calibration.json"
IDLE_READBACK_S = 1.0
FINISHED_CACHE = 256
STOP_LOCK_WAIT_S = 1.0


class ServiceConfigError(ValueError):
    """The rig configuration cannot be used; the message names the field."""


def _planned(plan: Plan) -> list[TrialSpec]:
    """The trials a plan lays out in advance: a grid's; an adaptive plan's are known as it proposes them."""
    return [] if plan.adaptive is not None else expand(plan)


@dataclass(frozen=True)
class CampaignView:
    """A campaign as the API reports it: the index row, its planned and recorded trials."""

    row: CampaignRow
    specs: list[TrialSpec]
    results: dict[int, dict]
    running_trial: int | None
    active: bool
    outcome: dict = field(default_factory=dict)


class RigService:
    """Owns the rig session (instruments and engine), the run index and the event hub of one server.

    ``session_factory`` connects the rig and returns a :class:`rig.campaign.Session`; by
    default it opens the ``backend`` rig with ``config`` over ``data_dir``.
    """

    def __init__(
        self,
        backend: str,
        data_dir: Path,
        config: RigConfig | None = None,
        session_factory: Callable[[], Session] | None = None,
    ) -> None:
        self.backend = backend
        self.data_dir = Path(data_dir)
        self.config = config or RigConfig()
        self.store = RunStore(self.data_dir)
        self.store.reconcile()
        self.hub = EventHub()
        self._session_factory = session_factory or (lambda: open_session(backend, self.config, self.data_dir))
        self._lock = threading.RLock()
        self._device_lock = threading.Lock()
        self._started = time.monotonic()
        self._session: Session | None = None
        self._unsubscribe: Callable[[], None] | None = None
        self._frames: FrameTap | None = None
        self._fault: str | None = None
        self._connecting = False
        self._last_stop: StopReport | None = None
        self._stopper = ThreadPoolExecutor(max_workers=1, thread_name_prefix="emergency-stop")
        self._stop_claim = threading.Lock()
        self._stop_running: Future[StopReport] | None = None
        self.live = LiveState(self.hub, self._publish_rig, lambda: self._wake.set(), self._mark_frame, self._progress)
        self._closing = threading.Event()
        self._wake = threading.Event()
        self._poller: threading.Thread | None = None
        self.calibrations = CalibrationBook(self._calibration_path(), self.data_dir)
        if self.config.model.calibration is None and self.calibrations.path.exists():
            self.config.model.calibration = str(self.calibrations.path)
        self._model_params = self.config.model_params()
        self._active: CampaignView | None = None
        self.release_failures: list[str] = []
        self._idle_fault: str | None = None
        self._finished: dict[str, CampaignView] = {}
        self.acquisitions = CoilAcquisitions(self.hub, self.data_dir, self.fit_calibration)

    @property
    def _rig(self):
        session = self._session
        return None if session is None else session.rig

    @property
    def _engine(self) -> CampaignEngine | None:
        session = self._session
        return None if session is None else session.engine

    @classmethod
    def from_options(cls, backend: str, config_path: Path | None, data_dir: Path) -> "RigService":
        """The service for ``capsule-rig serve --rig BACKEND [--config FILE] --data DIR``."""
        try:
            config = load_rig_config(config_path)
            if backend == "bench":
                config.require_bench()
            return cls(backend, data_dir, config)
        except ConfigError as error:
            raise ServiceConfigError(str(error)) from None

    # -- state -----------------------------------------------------------------------------

    def _active_campaign_id(self) -> str | None:
        engine = self._engine
        if engine is None or not engine.busy:
            return None
        return engine.status().campaign_id

    def _state(self) -> str:
        if self._connecting:
            return "connecting"
        if self._fault is not None:
            return "fault"
        if self._rig is None:
            return "disconnected"
        return "running" if self._active_campaign_id() else "idle"

    def health(self) -> Health:
        return Health(
            version=software_version(),
            uptime_s=time.monotonic() - self._started,
            backend=self.backend,
            rig_state=self._state(),
            active_campaign_id=self._active_campaign_id(),
        )

    def status(self) -> RigStatus:
        """The rig's state and latest readbacks, from memory."""
        rig = self._rig
        devices: list[DeviceInfo] = []
        if rig is not None:
            devices = _devices(rig)
        return RigStatus(
            backend=self.backend,
            state=self._state(),
            connected=rig is not None,
            devices=devices,
            safety_limits=(rig.limits if rig is not None else self.config.limits).model_dump(),
            supply=_aged(self.live.supply),
            pwm=self.live.pwm,
            active_campaign_id=self._active_campaign_id(),
            last_stop=self._last_stop,
            fault=self._fault,
        )

    def model_params(self) -> ModelParams:
        """The model parameters in force: the connected rig's, else the configuration's."""
        rig = self._rig
        return rig.model_params if rig is not None else self._model_params

    def _calibration_path(self) -> Path:
        """The configuration's calibration file, else ``calibration.json`` in the data folder."""
        named = self.config.model.calibration
        if named is None:
            return (self.data_dir / CALIBRATION_FILE).resolve()
        path = Path(named)
        return (path if path.is_absolute() else self.config.base_dir / path).resolve()

    def fit_calibration(self, kind: str, filename: str, content: bytes, options: FitOptions) -> CalibrationFit:
        """Fit bench data and merge it into the calibration file; 422 names what is wrong."""
        try:
            settings = options.for_kind(kind)
        except FitOptionError as error:
            field = FieldError(field=error.field, value=error.value, allowed=error.allowed, message=str(error), location="query")
            raise InvalidInput(str(error), [field]) from None
        try:
            result, kept = self.calibrations.fit(kind, filename, content, settings)
        except CalibrationError as error:
            raise InvalidInput(str(error), [FieldError(field="file", value=filename, message=str(error), location="form")]) from None
        with self._lock:
            self.config.model.calibration = str(self.calibrations.path)
            self._model_params = self.config.model_params()
            applies = "now" if self._session is None else "at the next connect"
        self.hub.publish("calibration", {"kind": kind, "name": result["name"], "value": result["value"], "unit": result["unit"]})
        return CalibrationFit(kind=kind, result=result, saved_to=str(self.calibrations.path), data_file=str(kept), applies=applies)

    def calibration_state(self) -> CalibrationState:
        try:
            content = self.calibrations.current()
        except CalibrationError as error:
            raise ApiError(409, "calibration_unreadable", str(error)) from None
        return CalibrationState(
            path=str(self.calibrations.path),
            calibration=content.model_dump(mode="json", exclude_none=True),
            model_params=self.model_params().model_dump(),
        )

    # -- connection ------------------------------------------------------------------------

    def connect(self) -> RigStatus:
        """Open the instruments (or start the twin); a no-op when connected."""
        with self._lock:
            if self._rig is not None:
                return self.status()
            self._connecting = True
            self._publish_rig()
            try:
                session = self._session_factory()
            except Exception as error:
                self._fault = f"connecting the {self.backend} rig failed: {error}"
                raise ApiError(503, "rig_unavailable", self._fault) from None
            finally:
                self._connecting = False
            self._frames = FrameTap(session.rig.camera)
            session.rig.camera = self._frames
            self._unsubscribe = session.engine.events.subscribe(self.live.on_engine_event)
            self._session = session
            self._fault = None
            self._closing.clear()
            self._poller = threading.Thread(target=self._poll_idle, name="api-readback", daemon=True)
            self._poller.start()
        self._read_idle()
        self._publish_rig()
        return self.status()

    def disconnect(self) -> RigStatus:
        """De-energise and release the instruments; refused while a campaign runs."""
        with self._lock:
            running = self._active_campaign_id()
            if running:
                raise _busy(running, f"campaign {running} is running; abort it or press the emergency stop first")
            self.acquisitions.refuse_while_driving("disconnect the rig", rig_supply_only=True)
            self._release()
        self._publish_rig()
        return self.status()

    def _release(self) -> None:
        session, self._session, self._frames = self._session, None, None
        self._closing.set()
        self._wake.set()
        poller, self._poller = self._poller, None
        if poller is not None:
            poller.join(5)
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None
        if session is not None:
            with self._device_lock:
                self.release_failures = session.rig.deenergise()
                session.close()
        self.live.reset()
        self._fault = None

    def close(self) -> None:
        """At server shutdown: stop any campaign or acquisition, leave the coil de-energised, release the rig."""
        self.acquisitions.close()
        with self._lock:
            engine = self._engine
            if engine is not None and engine.busy:
                engine.emergency_stop("the server is shutting down")
                engine.wait(30)
            self._release()
        self._stopper.shutdown(wait=True)

    # -- emergency stop ----------------------------------------------------------------------

    def request_stop(self) -> tuple[Future[StopReport], bool]:
        """The emergency stop under way, or one started now on the stop's own thread; and
        whether it was started by this call. Concurrent stops never queue behind each other."""
        with self._stop_claim:
            running = self._stop_running
            if running is not None and not running.done():
                return running, False
            self._stop_running = self._stopper.submit(self.emergency_stop)
            return self._stop_running, True

    def emergency_stop(self) -> StopReport:
        """Stop the PWM and switch the supply off now; returns once both are done (or failed)."""
        rig, engine = self._rig, self._engine
        campaign_id = self._active_campaign_id()
        acquisition_failures = self.acquisitions.stop("emergency stop from the operator API")
        if rig is None:
            report = _stop_report(self.release_failures + acquisition_failures, None,
                                  "the rig is not connected; it was de-energised when it was released")
        else:
            if engine is not None and campaign_id:
                failures = engine.emergency_stop("emergency stop from the operator API")
            else:
                locked = self._device_lock.acquire(timeout=STOP_LOCK_WAIT_S)
                try:
                    failures = rig.deenergise()
                finally:
                    if locked:
                        self._device_lock.release()
            failures = failures + acquisition_failures
            report = _stop_report(failures, campaign_id, "PWM stopped and supply output off")
            self._fault = None if not failures else "emergency stop incomplete: " + report.message
        self._last_stop = report
        self.live.stopped(report)
        self._wake.set()
        return report

    # -- campaigns ---------------------------------------------------------------------------

    def check(self, plan: Plan) -> list[TrialSpec]:
        """Expand ``plan`` and check it against the connected rig's limits (the configured
        rig's when none is connected); 422 lists every offending trial and field. Holds no lock."""
        engine = self._engine
        try:
            if engine is not None:
                return engine.prepare(plan)
            from rig.assemble import coil_calibration
            from rig.engine.safety import check_plan

            trials = envelope(plan)
            check_plan(trials, coil_calibration(self.config), self.config.limits)
            return trials
        except PlanError as error:
            raise InvalidInput(str(error), _plan_field_errors(str(error))) from None
        except PlanRefused as error:
            raise InvalidInput(str(error), [_violation_error(v) for v in error.violations]) from None

    def submit(self, plan: Plan) -> tuple[str, int]:
        """Start ``plan``; its id and the number of trials. 409 while another runs.

        The plan is checked before the service's lock is taken, so that a large plan
        never holds up the stop, the status or another request."""
        engine = self._engine
        if engine is None:
            raise Conflict("rig_not_connected", "the rig is not connected; POST /rig/connect first")
        if running := self._active_campaign_id():
            raise _busy(running)
        self.check(plan)
        with self._lock:
            if self._engine is not engine:
                raise Conflict("rig_not_connected", "the rig was disconnected while the plan was checked; connect and submit again")
            running = self._active_campaign_id()
            if running:
                raise _busy(running)
            self.acquisitions.refuse_while_driving("submit the campaign")
            with self._device_lock:
                try:
                    campaign_id = engine.submit(plan)
                except CampaignBusy as error:
                    raise _busy(error.campaign_id) from None
            self._active = CampaignView(self.store.campaign(campaign_id), _planned(plan), {}, None, True)
            self._last_stop = None
        return campaign_id, plan.trial_count

    def _engine_for(self, campaign_id: str) -> CampaignEngine:
        view = self.campaign(campaign_id)
        engine = self._engine
        if not view.active or engine is None:
            raise Conflict("campaign_not_running", f"campaign {campaign_id} is {view.row.state}, not running")
        return engine

    def pause(self, campaign_id: str) -> None:
        self._engine_for(campaign_id).pause()

    def resume(self, campaign_id: str) -> None:
        self._engine_for(campaign_id).resume()

    def abort(self, campaign_id: str) -> None:
        self._engine_for(campaign_id).abort()

    def set_control_target(self, campaign_id: str, target_mm_s: float | None, target_mm: float | None) -> str:
        """The running controlled run's new target (edge units); its mode. 409 when the
        campaign is not a controlled run under way, 422 when the target is not its mode's."""
        engine = self._engine_for(campaign_id)
        mode = engine.control_mode()
        if mode is None:
            raise Conflict("not_controlled", f"campaign {campaign_id} has no controlled run under way")
        wanted, given = ("target_mm_s", target_mm_s) if mode == "velocity" else ("target_mm", target_mm)
        if given is None:
            message = f"a {mode} run takes {wanted}"
            raise InvalidInput(message, [FieldError(field=wanted, allowed=f"{wanted} for a {mode} run", message=message)])
        try:
            engine.set_control_target(given * 1e-3)
        except RuntimeError as error:
            raise Conflict("not_controlled", f"campaign {campaign_id}: {error}") from error
        except ValueError as error:
            message = f"{wanted}={given}: {error}"
            raise InvalidInput(message, [FieldError(field=wanted, value=given, message=message)]) from error
        return mode

    def campaigns(self, limit: int) -> list[CampaignRow]:
        return self.store.campaigns(limit)

    def campaign(self, campaign_id: str) -> CampaignView:
        """One campaign with its planned trials and the results so far; 404 when unknown."""
        view = self.campaign_in_memory(campaign_id)
        if view is not None:
            return view
        try:
            validate_campaign_id(campaign_id)
            row = self.store.campaign(campaign_id)
        except (ValueError, UnknownCampaign):
            raise NotFound("campaign", campaign_id) from None
        results = {r["trial"]: r for r in self.store.trials(campaign_id)}
        try:
            specs = _planned(Plan.model_validate(row.plan))
        except (ValueError, PlanError):
            specs = []
        view = CampaignView(row, specs, results, None, False, row.outcome)
        if row.state in FINAL_STATES and self._active_campaign_id() != campaign_id:
            with self._lock:
                self._finished[campaign_id] = view
                while len(self._finished) > FINISHED_CACHE:
                    self._finished.pop(next(iter(self._finished)))
        return view

    def campaign_in_memory(self, campaign_id: str) -> CampaignView | None:
        """The running campaign from the engine's snapshot, or a finished one already read;
        None when the run index must be read. Never touches the disk."""
        engine, active = self._engine, self._active
        if engine is not None and active is not None and active.row.id == campaign_id:
            status = engine.status()
            if status.campaign_id == campaign_id and engine.busy:
                state = status.state if status.state in CAMPAIGN_STATES else active.row.state
                row = replace(active.row, state=state, message=status.message)
                results = {r["trial"]: r for r in status.results}
                return CampaignView(row, active.specs, results, status.current_trial, True, status.outcome)
        return self._finished.get(campaign_id)

    def campaign_file(self, campaign_id: str, which: str, name: str | None = None) -> Path:
        """The MCAP recording or a file of the report, inside the data folder; 404 when absent."""
        row = self.campaign(campaign_id).row
        root = self.data_dir.resolve()
        if which == "recording":
            path = Path(row.mcap_path)
        else:
            if not row.report_path:
                raise NotFound("report for campaign", campaign_id)
            report = Path(row.report_path)
            folder = report if report.is_dir() else report.parent
            path = folder / (name or (report.name if report.is_file() else "index.html"))
            root = folder.resolve()
        path = path.resolve()
        if not path.is_relative_to(root) or not path.is_file():
            raise NotFound(which if name is None else f"report file {name!r} of campaign", campaign_id)
        return path

    def comparison(self, campaign_id: str, draws: int = DRAWS) -> CampaignComparison:
        """The campaign against the model (:func:`rig.data.campaign_comparison.compare_campaign`, ``draws``
        Monte Carlo draws per setting); 404 when unknown, 409 while it has no recording yet."""
        row = self.campaign(campaign_id).row
        if not Path(row.mcap_path).is_file():
            raise ApiError(409, "no_recording", f"campaign {campaign_id} has no recording yet")
        return CampaignComparison.model_validate(compare_campaign(self.store, campaign_id, draws=draws).to_json())

    # -- live data ---------------------------------------------------------------------------

    def latest_frame_jpeg(self) -> bytes | None:
        """The latest camera frame as JPEG with the tracked position drawn, or None."""
        frames = self._frames
        if frames is None:
            return None
        return frames.latest_jpeg()

    def _mark_frame(self, position: dict) -> None:
        frames = self._frames
        if frames is not None:
            frames.mark(position)

    def _publish_rig(self) -> None:
        self.hub.publish("rig", {"state": self._state(), "backend": self.backend, "fault": self._fault})

    def _poll_idle(self) -> None:
        while not self._closing.is_set():
            self._wake.wait(IDLE_READBACK_S)
            self._wake.clear()
            if not self._closing.is_set():
                self._read_idle()

    def _read_idle(self) -> None:
        """Read the supply and the PWM state while no campaign drives the rig."""
        rig = self._rig
        if rig is None or self._active_campaign_id():
            return
        if not self._device_lock.acquire(timeout=0.1):
            return
        try:
            if self._active_campaign_id():
                return
            voltage, current = rig.supply.measure()
            output_on = bool(rig.supply.status().output_on)
            pwm_state = rig.pwm.status().state
        except Exception as error:
            message = f"reading the idle rig failed: {error}"
            if message != self._idle_fault:
                self.hub.publish("fault", {"message": message})
            self._idle_fault = message
            return
        finally:
            self._device_lock.release()
        self._idle_fault = None
        self.live.read(SupplyReadback(voltage_V=voltage, current_A=current, output_on=output_on, time_s=time.time()),
                       PwmStatus(state=pwm_state))

    def _progress(self) -> tuple[int, int] | None:
        engine = self._engine
        if engine is None:
            return None
        status = engine.status()
        return status.trials_done, status.trials_total

    # -- coil calibration acquisition ----------------------------------------------------------

    def start_coil_acquisition(self, request: CoilAcquisitionRequest, options: FitOptions) -> CoilAcquisitionStatus:
        """Start the coil acquisition of ``request`` (:mod:`rig.api.acquisition`) on the supply at its
        ``supply_url``, or on the connected rig's when it names none. 409 while a campaign or another
        acquisition drives the rig, or when it names no supply and the rig is not connected; 422 for
        a value out of range; 503 when an instrument cannot be opened."""
        with self._lock:
            if running := self._active_campaign_id():
                raise _busy(running, f"campaign {running} is driving the rig; start the acquisition once it has finished")
            rig = self._rig
            if request.supply_url is None and rig is None:
                raise Conflict("rig_not_connected", "supply_url is not given and the rig is not connected: POST "
                                                    "/rig/connect to use the rig's supply, or give supply_url")
            rig_ports = () if rig is None else (rig.description.get("supply_port"), rig.description.get("supply_url"))
            if request.supply_url is not None and request.supply_url in rig_ports:
                message = f"supply_url {request.supply_url} is the connected rig's supply: leave supply_url out to use it"
                raise InvalidInput(message, [FieldError(field="supply_url", value=request.supply_url, location="body",
                                                        allowed="another port than the rig's, or null", message=message)])
            return self.acquisitions.start(request, options, rig.supply if request.supply_url is None else None)


def _aged(reading: SupplyReadback) -> SupplyReadback:
    """The reading with its age now."""
    if reading.time_s is None:
        return reading
    return reading.model_copy(update={"age_s": max(0.0, time.time() - reading.time_s)})


def _stop_report(failures: list[str], campaign_id: str | None, done: str) -> StopReport:
    """What a de-energising did, from the failures of its two steps (PWM, supply)."""
    pwm_stopped, supply_off = steps_done(failures)
    return StopReport(
        state="stopped" if not failures else "incomplete",
        stopped=not failures,
        pwm_stopped=pwm_stopped,
        supply_output_off=supply_off,
        campaign_id=campaign_id,
        time_s=time.time(),
        message="; ".join(failures) if failures else done,
    )


def _busy(campaign_id: str, message: str | None = None) -> Conflict:
    """409 naming the campaign that drives the rig."""
    return Conflict(
        "campaign_running",
        message or f"campaign {campaign_id} is driving the rig; one campaign at a time",
        running_campaign_id=campaign_id,
        running_campaign_url=f"/campaigns/{campaign_id}",
    )


def _devices(rig) -> list[DeviceInfo]:
    identity = rig.identities()
    pwm = identity.get("pwm") or {}
    description = rig.description
    return [
        DeviceInfo(
            role="pwm_source",
            identity=str(pwm.get("firmware") or pwm.get("identity") or type(rig.pwm).__name__),
            firmware_version=str(pwm["version"]) if pwm.get("version") is not None else None,
            port=description.get("pwm_port") or description.get("pwm_url"),
        ),
        DeviceInfo(
            role="supply",
            identity=str(identity.get("supply") or "unknown"),
            port=description.get("supply_port") or description.get("supply_url"),
        ),
        DeviceInfo(role="camera", identity=type(rig.camera.inner).__name__, port=description.get("camera_source")),
    ]


def _plan_field_errors(message: str) -> list[FieldError]:
    return [FieldError(field="plan", message=message)]


def _violation_error(violation) -> FieldError:
    return FieldError(
        field=f"trials[{violation.trial}].{violation.field}",
        value=violation.value,
        allowed=violation.allowed,
        message=str(violation),
    )
