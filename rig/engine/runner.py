"""The campaign engine: runs a plan's trials on a rig, emits their records, reports progress.

Bluesky-like split: the plan (``rig.engine.plan``) is a procedure that proposes trials and
receives their results; this engine runs each proposed trial, once the limits pass it,
with checkpoints at trial boundaries (pause, resume, abort take effect there) and an
emergency stop that de-energises the coil at once from any thread. Everything a campaign
produces is a record (``rig.data.records``) emitted once on a stream that the recording, the
run index and the event bus subscribe to. Every way out of a
trial — success, exception, a vanished port, Ctrl-C, SIGTERM — passes through
:meth:`Rig.deenergise`; the campaign always ends ``completed``, ``failed`` or
``aborted``, never ``running``.

Use from a CLI (blocking, Ctrl-C arrives in the calling thread)::

    engine = CampaignEngine(rig, store, tracker, predictor)
    outcome = engine.run(plan)

or from a server (background thread)::

    campaign_id = engine.submit(plan)
    engine.pause(); engine.resume(); engine.abort(); engine.emergency_stop()
    engine.status(); engine.events.listen()
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import json
import logging
import math
import platform
import threading
import time
from typing import Callable

import cv2

from rig.engine.film import LiveFilm, SlidingVelocity
from rig.ports.analysis import LivePosition, Prediction, Predictor, TrackedTrial, Tracker, TrackingSession
from rig.ports.delivered import delivered_force
from rig.engine.events import EventBus
from rig.engine.plan import Plan, TrialSpec, control_trial, envelope, procedure
from rig.data.recording import CampaignRecorder, RecordingLogHandler
from rig.data.regime import detect_regime
from rig.data.records import (CameraTimestamp, CampaignStart, CampaignStop, ControlStop, PowerDown, PwmEvent, Record, SupplyReadback, TrackedCapsule, TrialResult,
                         TrialSpecRecord, TwinTrial, TwinTruth)
from rig.ports.rig import Rig, retried, steps_done
from rig.engine.safety import HEAT_WINDOW_S, check_plan, check_trials, trial_drive
from rig.data.store import RunStore, new_campaign_id
from rig.engine.stream import RecordStream, indexing, publishing, recording

log = logging.getLogger(__name__)

MONITOR_INTERVAL_S = 0.25
STOP_GRACE_S = 2.0
CAMERA_TAIL_S = 0.15
READBACK_TOLERANCE_V = 0.1
IDLE_READBACK_S = 1.0
LIVE_PUBLISH_HZ = 30.0
LIVE_VELOCITY_S = 1.0
CONTROL_POLL_S = 0.05
LOGGED = ("rig", "sim_bench", "calibration", "tracking")
"""Loggers whose warnings and errors a campaign records on ``/log``."""
PWM_EVENTS_KEPT = ("started", "stopped")
"""The PWM source's events a trial keeps to find its first pulse and its stop (not its
retunes: a controlled run has one per frame)."""


class CampaignBusy(RuntimeError):
    """Another campaign is driving the rig."""

    def __init__(self, campaign_id: str):
        self.campaign_id = campaign_id
        super().__init__(f"campaign {campaign_id} is already running on this rig")


class EmergencyStop(Exception):
    """Raised inside the engine thread after :meth:`CampaignEngine.emergency_stop`."""


class TrialFailed(RuntimeError):
    """A trial could not complete; the message says why."""


@dataclasses.dataclass
class CampaignStatus:
    """A consistent snapshot of the engine's campaign."""

    campaign_id: str | None = None
    name: str = ""
    state: str = "idle"
    message: str = ""
    trials_total: int = 0
    trials_done: int = 0
    current_trial: int | None = None
    results: list[dict] = dataclasses.field(default_factory=list)
    mcap_path: str | None = None
    report_path: str | None = None
    outcome: dict = dataclasses.field(default_factory=dict)
    """What an adaptive plan concluded: ``optimum`` or ``boundary``."""

    def to_json(self) -> dict:
        """The final document of ``capsule-rig run --json``."""
        return {"campaign_id": self.campaign_id, "name": self.name, "state": self.state, "message": self.message,
                "trials_total": self.trials_total, "trials_done": self.trials_done, "results": self.results,
                "recording": self.mcap_path, "report": self.report_path, **self.outcome}


def software_versions() -> dict[str, str]:
    """Versions of this software and of the libraries its results depend on."""
    versions = {"python": platform.python_version()}
    for name in ("capsule-rig", "numpy", "scipy", "opencv-python-headless", "mcap", "pydantic"):
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


class CampaignEngine:
    """Runs one campaign at a time on ``rig``; every public method is thread-safe."""

    def __init__(self, rig: Rig, store: RunStore, tracker: Tracker, predictor: Predictor,
                 report: Callable[[str], str] | None = None, events: EventBus | None = None):
        self.rig = rig
        self.store = store
        self.tracker = tracker
        self.predictor = predictor
        self.report = report
        self.events = events or EventBus()
        self.stream = RecordStream()
        self.stream.subscribe(publishing(self.events, lambda: self._status.campaign_id or ""))
        self._lock = threading.Lock()
        self._status = CampaignStatus()
        self._resume = threading.Event()
        self._resume.set()
        self._abort = threading.Event()
        self._emergency = threading.Event()
        self._energising = threading.Lock()
        self._thread: threading.Thread | None = None
        self._active = False
        self._epoch = time.monotonic()
        self._wall_offset = time.time() - time.monotonic()
        self._pwm_events: list = []
        self._recorder: CampaignRecorder | None = None
        self._on_volts: list[float] = []
        self._warm_lock = threading.Lock()
        self._warm = False
        self._plan: Plan | None = None
        self._control = None
        self._control_halt: tuple[str, str, float] | None = None
        rig.pwm.add_listener(self._on_pwm)

    # -- control, from any thread ------------------------------------------------------

    def prepare(self, plan: Plan) -> list[TrialSpec]:
        """The plan's envelope (its trials; an adaptive plan's budget at the worst corner of
        its box), safety-checked; raises ``PlanRefused`` (nothing moves)."""
        trials = envelope(plan)
        check_plan(trials, self.rig.coil, self.rig.limits)
        return trials

    def warm_up(self) -> None:
        """Compile what the trials and their analysis run (the rig's ``warm_ups``, the
        model) now, while nothing is energised; once per engine, each step announced by a
        ``preparing`` event (``step``; ``elapsed_s`` None when it begins, its duration [s]
        when it is done). Runs by itself at the start of a campaign."""
        with self._warm_lock:
            if self._warm:
                return
            for what, action in [*self.rig.warm_ups, ("the model's kernels", self.predictor.warm_up)]:
                self._publish("preparing", step=what, elapsed_s=None)
                started = time.monotonic()
                action()
                elapsed = time.monotonic() - started
                log.info("prepared %s in %.1f s", what, elapsed)
                self._publish("preparing", step=what, elapsed_s=elapsed)
            self._warm = True

    def submit(self, plan: Plan) -> str:
        """Start ``plan`` on a background thread; returns the campaign id at once."""
        campaign_id = self._begin(plan)
        self._thread = threading.Thread(target=self._execute, args=(campaign_id, plan), name="campaign", daemon=True)
        self._thread.start()
        return campaign_id

    def run(self, plan: Plan) -> CampaignStatus:
        """Run ``plan`` in the calling thread and return the final status.

        ``KeyboardInterrupt`` and ``SystemExit`` (SIGTERM in the CLI) leave the coil
        de-energised and the campaign ``aborted``, then propagate.
        """
        campaign_id = self._begin(plan)
        self._execute(campaign_id, plan)
        return self.status()

    def wait(self, timeout: float | None = None) -> bool:
        """Wait up to ``timeout`` [s] (None: for ever) for a submitted campaign to end; True when it has."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout)
            return not thread.is_alive()
        return True

    def pause(self) -> None:
        """Hold before the next trial (the running trial completes)."""
        with self._lock:
            if self._active and self._resume.is_set():
                self._resume.clear()
                self._publish("campaign_paused")

    def resume(self) -> None:
        with self._lock:
            if self._active and not self._resume.is_set():
                self._resume.set()
                self._publish("campaign_resumed")

    def abort(self) -> None:
        """End the campaign after the running trial; no further trial starts. A controlled
        run, one long trial, stops at once (``/control/stop`` reason ``operator``)."""
        self._abort.set()
        self._resume.set()

    def set_control_target(self, target: float) -> None:
        """Change a running controlled run's target, SI: m/s (velocity) or m from the start
        (position); ``RuntimeError`` when no controlled run is under way."""
        loop = self._control
        if loop is None:
            raise RuntimeError("no controlled run is under way")
        loop.set_target(target)

    def control_mode(self) -> str | None:
        """``velocity`` or ``position`` while a controlled run is under way, else None."""
        loop = self._control
        return None if loop is None else loop.mode

    def emergency_stop(self, reason: str = "emergency stop") -> list[str]:
        """De-energise the coil now, from any thread, and end the campaign.

        Returns once the PWM is stopped and the supply output is off (the failures of
        either step, if any, are returned and also raised in the engine thread); an
        output-on or PWM start already under way completes first, and none follows. The
        power-down is recorded on ``/rig/power`` when a campaign is running.
        """
        self._emergency.set()
        self._abort.set()
        self._resume.set()
        with self._energising:
            failures = self._power_down(reason)
        with self._lock:
            campaign_id = self._status.campaign_id
        if campaign_id:
            self._publish("fault", message=reason, failures=failures)
        return failures

    def status(self) -> CampaignStatus:
        with self._lock:
            return dataclasses.replace(self._status, results=list(self._status.results))

    @property
    def busy(self) -> bool:
        with self._lock:
            return self._active

    # -- the campaign --------------------------------------------------------------------

    def _begin(self, plan: Plan) -> str:
        self.prepare(plan)
        with self._lock:
            if self._active:
                raise CampaignBusy(self._status.campaign_id or "")
            self._active = True
            campaign_id = new_campaign_id(plan.name)
            self._epoch = time.monotonic()
            self._resume.set()
            self._abort.clear()
            self._emergency.clear()
        try:
            row = self.store.create_campaign(campaign_id, plan.name, self.rig.kind, plan.model_dump(mode="json"), plan.trial_count)
        except BaseException:
            with self._lock:
                self._active = False
            raise
        with self._lock:
            self._status = CampaignStatus(campaign_id, plan.name, "queued", "", plan.trial_count, mcap_path=row.mcap_path)
        return campaign_id

    def _now(self) -> float:
        """Rig clock [s]: time since the campaign began (the ``t_s`` the recording's topics carry)."""
        return time.monotonic() - self._epoch

    def _publish(self, kind: str, **data) -> None:
        self.events.publish(kind, self._status.campaign_id or "", **data)

    def _emit(self, record: Record, t_ns: int | None = None) -> None:
        self.stream.emit(record, t_ns)

    def _set_state(self, state: str, message: str = "") -> None:
        with self._lock:
            self._status.state = state
            self._status.message = message
        self.store.set_state(self._status.campaign_id, state, message)

    def _execute(self, campaign_id: str, plan: Plan) -> None:
        try:
            recorder = CampaignRecorder(self._status.mcap_path)
        except BaseException as error:
            self._set_state("failed", f"cannot create the recording: {error}")
            with self._lock:
                self._active = False
            raise
        self._recorder = recorder
        detach = [self.stream.subscribe(recording(recorder)), self.stream.subscribe(indexing(self.store, campaign_id)),
                  _forward_logging(recorder)]
        state, message = "failed", "the campaign ended unexpectedly"
        try:
            self._start_recording(recorder, campaign_id, plan)
            self._set_state("running")
            self._publish("campaign_started", name=plan.name, trials_total=self._status.trials_total)
            self.warm_up()
            state, message = self._trials(plan)
        except (KeyboardInterrupt, SystemExit) as interrupt:
            state = "aborted"
            message = "interrupted by Ctrl-C" if isinstance(interrupt, KeyboardInterrupt) else "terminated by a signal"
            raise
        except BaseException as error:
            state, message = "failed", f"{type(error).__name__}: {error}"
            log.error("campaign %s failed: %s", campaign_id, message, exc_info=log.isEnabledFor(logging.DEBUG))
        finally:
            try:
                failures = self._power_down(f"campaign {state}: {message}")
                self._idle_readback()
            except BaseException:
                state, message = "aborted", f"{message}; interrupted while de-energising".lstrip("; ")
                raise
            else:
                if failures:
                    state, message = "failed", f"{message}; COIL NOT CONFIRMED SAFE: {'; '.join(failures)}"
            finally:
                self._finish(recorder, detach, state, message)

    def _finish(self, recorder: CampaignRecorder, detach: list[Callable[[], None]], state: str, message: str) -> None:
        try:
            with self._lock:
                outcome = dict(self._status.outcome)
                done = self._status.trials_done
            self._emit(CampaignStop(campaign=self._status.campaign_id, t_s=self._now(), state=state, message=message,
                                    trials_done=done, **outcome))
            recorder.log(logging.INFO if state == "completed" else logging.ERROR, f"campaign {state}: {message}".rstrip(": "))
        except Exception as error:
            log.error("recording the end of the campaign: %s", error)
        finally:
            for stop in detach:
                stop()
            self._recorder = None
        try:
            recorder.close()
        except Exception as error:
            log.error("closing the recording: %s", error)
        report_path = None
        if self.report is not None and self._status.trials_done:
            try:
                report_path = self.report(self._status.campaign_id)
                self.store.set_report(self._status.campaign_id, report_path)
            except Exception as error:
                log.exception("report of campaign %s", self._status.campaign_id)
                message = f"{message}; the report failed: {error}".lstrip("; ")
        with self._lock:
            self._status.report_path = report_path
            self._status.current_trial = None
        self.events.drain()             # what the campaign published reaches its listeners before its end does
        self._set_state(state, message)
        self._publish("campaign_finished", state=state, message=message, report_path=report_path,
                      mcap_path=self._status.mcap_path)
        with self._lock:
            self._active = False

    def _start_recording(self, recorder: CampaignRecorder, campaign_id: str, plan: Plan) -> None:
        identities = self.rig.identities()
        recorder.metadata("software", software_versions())
        recorder.metadata("firmware", {k: json.dumps(v) if not isinstance(v, str) else v for k, v in identities.items()})
        calibration = self.rig.description.get("calibration", {})
        recorder.metadata("calibration", {"json": json.dumps(calibration)})
        start = CampaignStart(
            campaign=campaign_id, plan_name=plan.name, rig=self.rig.kind, instruments=identities,
            limits=self.rig.limits.model_dump(), calibration=calibration, model_params=self.rig.model_params.model_dump(),
            plan=plan.model_dump(mode="json"), trials=self._status.trials_total,
        )
        self._emit(start)
        recorder.attach_campaign(start)
        recorder.log(logging.INFO, f"campaign {campaign_id}: {self._status.trials_total} trial(s) of plan {plan.name!r} "
                                   f"on the {self.rig.kind} rig")
        recorder.flush()

    def _prior(self, period: float, duty: float, force: float) -> Prediction:
        """The model's steady state with the coil's RL time constant: an adaptive plan's prior."""
        return self.predictor.predict(period, duty, force, self.rig.coil.drive.time_constant)

    def _trials(self, plan: Plan) -> tuple[str, str]:
        """Run the trials the plan's procedure proposes, each checked against the limits
        together with the trials already run that share a heat window with it, until it
        ends or the campaign must stop."""
        self._plan = plan
        steps = procedure(plan, self._prior)
        done: list[TrialSpec] = []
        failed = 0
        try:
            trial = next(steps)
            while True:
                if done and done[-1].rest > 0:
                    self._rest(done[-1].rest)
                if not self._checkpoint():
                    break
                check_plan([*sharing_heat_window(done), trial], self.rig.coil, self.rig.limits)
                result, fatal = self._trial(trial)
                done.append(trial)
                self._idle_readback()
                if fatal:
                    return "failed", f"trial {trial.index} failed: {result.message}"
                if result.status == "aborted":
                    break
                if result.status == "stopped":
                    return "aborted", f"stopped: {result.message}"
                failed += result.status == "failed"
                trial = steps.send(result.model_dump())
        except StopIteration as end:
            with self._lock:
                self._status.outcome = dict(end.value or {})
        if self._emergency.is_set():
            return "aborted", "emergency stop"
        if self._abort.is_set():
            return "aborted", f"aborted by the operator after {self._status.trials_done} of {self._status.trials_total} trial(s)"
        return "completed", f"{len(done)} trial(s)" + (f", {failed} failed in the analysis" if failed else "")

    def _checkpoint(self) -> bool:
        """Trial boundary: wait while paused, reading the supply back every second; False
        when the campaign must end."""
        if not self._resume.is_set():
            self._set_state("paused")
            while not self._resume.wait(IDLE_READBACK_S):
                self._idle_readback()
            if not self._abort.is_set():
                self._set_state("running")
        return not self._abort.is_set()

    def _rest(self, seconds: float) -> None:
        """Coil de-energised between trials, the supply read back every second; cut short
        by abort or emergency stop."""
        end = time.monotonic() + seconds
        while not self._abort.wait(min(IDLE_READBACK_S, max(0.0, end - time.monotonic()))):
            if time.monotonic() >= end:
                return
            self._idle_readback()

    def _power_down(self, reason: str) -> list[str]:
        """:meth:`Rig.deenergise`, emitted as a ``PowerDown`` record with its times and
        outcome; the failures."""
        began = self._now()
        failures = self.rig.deenergise()
        pwm_stopped, supply_off = steps_done(failures)
        with self._lock:
            trial = self._status.current_trial
        try:
            self._emit(PowerDown(trial=trial, t_s=began, done_t_s=self._now(), reason=reason, pwm_stopped=pwm_stopped,
                                 supply_output_off=supply_off, failures=failures))
        except RuntimeError as error:
            log.warning("the power-down was not recorded: %s", error)
        return failures

    def _idle_readback(self) -> None:
        """Read the de-energised supply back between trials, so that what is published (and
        recorded) is the supply's state now; a failed read is logged, never fatal."""
        try:
            volts, amps = self.rig.supply.measure()
            on = bool(self.rig.supply.status().output_on)
        except Exception as error:
            log.warning("reading the supply back between trials: %s", error)
            return
        try:
            self._emit(SupplyReadback(trial=None, t_s=self._now(), voltage_V=volts, current_A=amps, output_on=on,
                                      set_voltage_V=0.0))
        except RuntimeError as error:
            log.warning("the supply readback was not recorded: %s", error)

    def _on_pwm(self, event) -> None:
        if event.kind not in PWM_EVENTS_KEPT:
            return
        with self._lock:
            self._pwm_events.append(event)

    def _check_emergency(self) -> None:
        if self._emergency.is_set():
            raise EmergencyStop("emergency stop")

    def _energise(self, action: Callable[[], object]) -> None:
        """Run ``action`` (a step that energises the coil) unless an emergency stop has
        been requested; exclusive with :meth:`emergency_stop`, so none runs after it."""
        with self._energising:
            self._check_emergency()
            action()

    # -- one trial -----------------------------------------------------------------------

    def _trial(self, trial: TrialSpec) -> tuple[TrialResult, bool]:
        """Run, analyse and record one trial; the result and whether the campaign must stop
        (the excitation failed or the coil could not be confirmed safe). A trial whose
        tracking or model prediction fails is recorded as failed and the campaign goes on."""
        with self._lock:
            self._status.current_trial = trial.index
        control = self._plan.control if self._plan is not None else None
        if control is not None:
            trial = self._start_control(trial)
        drive = trial_drive(trial, self.rig.coil, self.rig.limits)
        if control is not None:
            drive = dataclasses.replace(drive, current_limit=self._control_limit)
            self._plan_trial = trial
        spec = TrialSpecRecord(**trial.to_edge(), voltage_V=drive.voltage, current_limit_A=drive.current_limit, heat_J=drive.heat)
        self._emit(spec)
        result = TrialResult(trial=trial.index, setting=trial.setting, repeat=trial.repeat, period_ms=spec.period_ms,
                             duty=trial.duty, force_mN=spec.force_mN, voltage_V=drive.voltage,
                             window_start_s=trial.settle, window_end_s=trial.duration, started_s=self._now())
        fatal = False
        try:
            filmed = self._excite_and_film(trial, drive, result)
        except EmergencyStop:
            result.status, result.message = "aborted", "emergency stop during the trial"
        except (KeyboardInterrupt, SystemExit):
            self.rig.deenergise()
            result.status, result.message = "aborted", "interrupted during the trial"
            self._record_result(result)
            raise
        except Exception as error:
            log.error("trial %d failed: %s: %s", trial.index, type(error).__name__, error, exc_info=log.isEnabledFor(logging.DEBUG))
            result.status, result.message = "failed", f"{type(error).__name__}: {error}"
            fatal = True
        else:
            try:
                self._analyse(trial, filmed, result)
            except Exception as error:
                log.exception("analysis of trial %d failed", trial.index)
                result.status, result.message = "failed", f"analysis: {type(error).__name__}: {error}"
        finally:
            failures = self._power_down(f"end of trial {trial.index} ({result.status})")
            if failures:
                result.status, result.message = "failed", f"{result.message}; {'; '.join(failures)}".lstrip("; ")
                fatal = True
            if control is not None:
                self._end_control(trial, result)
        self._record_result(result)
        return result, fatal

    # -- a controlled run ----------------------------------------------------------------

    def _start_control(self, trial: TrialSpec) -> TrialSpec:
        """Build the controller of the plan's ``[control]``; the trial at its first command."""
        from rig.engine.control_loop import ControlLoop
        from rig.engine.control_run import controller_for

        plan = self._plan
        controller = controller_for(plan.control, trial, self.rig, self.predictor)
        first = controller.command
        command = first.duty if plan.control.actuate == "duty" else first.period_s * 1e3
        trial = dataclasses.replace(control_trial(plan, command), index=trial.index)
        self._control_halt = None
        self._control = ControlLoop(controller, self.rig.pwm, self._set_control_force, trial.index,
                                    lambda: self._pulse_start, self._emit, self._halt_control)
        self._control_limit = trial_drive(dataclasses.replace(trial, force=plan.control.trim_box_mN(trial.force_mN)[1] * 1e-3),
                                          self.rig.coil, self.rig.limits).current_limit
        return trial

    def _set_control_force(self, force: float, period: float, duty: float) -> float:
        """The supply voltage [V] for amplitude ``force`` [N] at (period [s], duty), set while
        the drive runs; ``TrialFailed`` when the rig's limits refuse it. Not retried: the
        driver asks a lost read-back again itself, and a setting that still fails has
        switched the output off, which the run must not carry on without."""
        probe = dataclasses.replace(self._plan_trial, force=force, period=period, duty=duty)
        refused = check_trials([probe], self.rig.coil, self.rig.limits)
        if refused:
            raise TrialFailed(f"the controller's amplitude {force * 1e3:.2f} mN is refused: {refused[0]}")
        voltage = trial_drive(probe, self.rig.coil, self.rig.limits).voltage
        self.rig.supply.set_voltage(voltage)
        self._voltage_set = voltage
        log.info("controlled run: P_d %.3f mN, supply %.3f V", force * 1e3, voltage)
        return voltage

    def _halt_control(self, kind: str, message: str) -> None:
        """End the controlled run now, from any thread: the PWM stops; unless it ran its length
        or arrived, the supply is switched off too."""
        with self._lock:
            if self._control_halt is not None:
                return
            self._control_halt = (kind, message, time.monotonic())
            loop = self._control
        if loop is not None:
            loop.stop()
        log.info("controlled run: %s: %s", kind, message)
        if kind in ("duration", "arrived"):
            retried(self.rig.pwm.stop)
        else:
            with self._energising:
                self._power_down(f"controlled run stopped ({kind}): {message}")

    def _end_control(self, trial: TrialSpec, result: TrialResult) -> None:
        """Record how the controlled run ended; a stop (the operator's or a guard's) marks the
        trial stopped, also when the run was too short for its analysis (the reason kept)."""
        loop, self._control = self._control, None
        halted = self._control_halt is not None and self._control_halt[0] not in ("duration", "arrived")
        kind, message, at = self._control_halt or ("failed", result.message or "the run ended before its controller",
                                                   time.monotonic())
        if halted and result.status == "ok":
            result.status, result.message = "stopped", message
        elif halted and result.status == "failed" and result.message.startswith("analysis: "):
            result.status, result.message = "stopped", f"{message} ({result.message})"
        position = loop.position_m if loop is not None else math.nan
        with self._lock:
            stopped = [e.t_s for e in self._pwm_events if e.kind == "stopped" and e.t_s >= at]
        self._emit(ControlStop(trial=trial.index, t_s=at - self._pulse_start, reason=kind, message=message,
                               position_mm=_finite(position * 1e3),
                               drive_stopped_t_s=stopped[0] - self._pulse_start if stopped else None))

    def _record_result(self, result: TrialResult) -> None:
        result.finished_s = self._now()
        with self._lock:
            self._status.results.append(result.model_dump())
            self._status.trials_done += 1
        self._emit(result)
        recorder = self._recorder
        if result.status != "ok":
            recorder.log(logging.ERROR, f"trial {result.trial} {result.status}: {result.message}")
        else:
            recorder.log(logging.INFO, f"trial {result.trial}: T = {result.actual_period_ms:.3f} ms, D = {result.actual_duty:.4f}, "
                                       f"P_d = {result.force_mN:.2f} mN, v = {result.velocity_mm_s:.3f} "
                                       f"± {result.velocity_uncertainty_mm_s:.3f} mm/s, model {result.model_velocity_mm_s:.3f} mm/s")
        recorder.flush()

    def _excite_and_film(self, trial: TrialSpec, drive, result: TrialResult) -> tuple[TrackingSession, float]:
        """Set the supply, configure and run the PWM while filming live; the trial's
        tracking session and the host time of the first pulse."""
        rig = self.rig
        control = self._control
        self._check_emergency()
        retried(rig.supply.output_off)
        retried(rig.supply.set_current_limit, drive.current_limit)
        retried(rig.supply.set_voltage, drive.voltage)
        period, duty = retried(rig.pwm.configure, trial.period, trial.duty, 0 if control else trial.cycles)
        result.actual_period_ms, result.actual_duty = period * 1e3, duty
        self._emit(self._pwm_event(trial, "configured", period_ms=period * 1e3, duty=duty, cycles=trial.cycles))
        self._check_emergency()
        if rig.before_trial is not None:
            rig.before_trial()
        self._on_volts = []
        self._energise(lambda: retried(rig.supply.output_on))
        self._voltage_set = drive.voltage
        self._readback(trial, drive.voltage, check_voltage=True)
        with self._lock:
            self._pwm_events = []
        self._pulse_start = time.monotonic()
        listeners = [self._live_publisher(trial, lambda: self._pulse_start)] + ([control] if control else [])
        film = LiveFilm(self.tracker.session(), rig.camera.fps, self._record_frame, listeners)
        rig.camera.start(film.offer)
        filming = True
        try:
            t_start = self._pulse_start = time.monotonic()
            self._energise(rig.pwm.start)
            self._emit(self._pwm_event(trial, "started", cycles=0))
            if control is not None:
                self._emit(control.target_record(0.0))
                control.start()
            length = self._plan.control.length_s if control else trial.duration
            deadline = t_start + length + STOP_GRACE_S
            next_readback, status = 0.0, None
            while True:
                try:
                    self._check_emergency()
                    film.check()
                    if control is not None and self._control_halt is not None:
                        break
                    now = time.monotonic()
                    if now >= next_readback:
                        self._readback(trial, self._voltage_set)
                        next_readback = now + MONITOR_INTERVAL_S
                    status = retried(rig.pwm.status)
                    elapsed = now - t_start
                    self._publish("trial_progress", trial=trial.index, elapsed_s=elapsed, duration_s=length,
                                  cycles=status.cycles)
                    if status.state == "fault":
                        raise TrialFailed("the PWM source reports a fault")
                    if control is not None and self._control_running(elapsed, status.state):
                        continue
                    if status.state == "idle" and elapsed > 0.05:
                        break
                    if now > deadline:
                        raise TrialFailed(f"the PWM source did not finish {trial.cycles} cycles within {trial.duration + STOP_GRACE_S:.1f} s")
                    time.sleep(min(MONITOR_INTERVAL_S, max(0.02, deadline - now)))
                except TrialFailed:
                    if control is not None and self._control_halt is not None:
                        break
                    raise
            cycles_done = None if status is None else status.cycles
            failures = self._power_down(f"trial {trial.index}: excitation done")
            if failures:
                raise TrialFailed("; ".join(failures))
            self._idle_readback()
            with self._lock:
                events = list(self._pwm_events)
            stopped = [e for e in events if e.kind == "stopped"]
            reason = stopped[-1].reason if stopped else "done"
            self._emit(self._pwm_event(trial, "stopped", cycles=cycles_done, reason=reason))
            if control is None and cycles_done is not None and cycles_done != trial.cycles:
                raise TrialFailed(f"the PWM source stopped after {cycles_done} of {trial.cycles} cycles (reason {reason})")
            time.sleep(CAMERA_TAIL_S)
            rig.camera.stop()
            filming = False
            session = film.close()
        finally:
            if filming:
                try:
                    rig.camera.stop()
                except Exception as error:
                    log.warning("stopping the camera: %s", error)
                try:
                    film.close()
                except Exception as error:
                    log.warning("closing the live film: %s", error)
        with self._lock:
            started = [e.t_s for e in self._pwm_events if e.kind == "started"]
        return session, (started[0] if started else t_start)

    def _control_running(self, elapsed: float, pwm_state: str) -> bool:
        """One look at a controlled run from the engine's loop: end it at its length or on
        the operator's abort; True while it goes on."""
        if self._control_halt is not None:
            return False
        control = self._plan.control
        if self._abort.is_set():
            self._halt_control("operator", "stopped by the operator")
        elif elapsed >= control.length_s:
            if control.mode == "velocity":
                self._halt_control("duration", f"ran its {control.length_s:g} s")
            else:
                self._halt_control("timeout", f"did not arrive within {control.length_s:g} s")
        elif pwm_state == "idle" and elapsed > 0.05:
            raise TrialFailed("the PWM source stopped during the controlled run")
        else:
            time.sleep(CONTROL_POLL_S)
            return True
        return False

    def _record_frame(self, image, t_host: float) -> None:
        """One camera frame to the recording's ``/camera/image`` (JPEG), and the camera's own
        timestamp of it to ``/camera/timestamps`` where the camera keeps one (``camera_time``)."""
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 85])
        if not ok:
            raise RuntimeError("a camera frame could not be encoded as JPEG")
        t_ns = self._wall_ns(t_host)
        self._recorder.write_image(jpeg.tobytes(), t_ns)
        camera_time = getattr(self.rig.camera, "camera_time", lambda t: None)(t_host)
        if camera_time is not None:
            self._emit(CameraTimestamp(t_host_s=t_host, t_camera_s=camera_time[0], clock=camera_time[1]), t_ns)

    def _live_publisher(self, trial: TrialSpec, t_zero: Callable[[], float]) -> Callable[[LivePosition], None]:
        """Publishes the live tracked position (``tracked_position``) at most
        ``LIVE_PUBLISH_HZ`` times a second, with the velocity over the last
        ``LIVE_VELOCITY_S``; ``t_s`` from ``t_zero()`` [s, host], the start of the excitation."""
        last = [-math.inf]
        velocity = SlidingVelocity(LIVE_VELOCITY_S)

        def publish(position: LivePosition) -> None:
            if not position.lost:
                velocity.add(position.t_host, position.x)
            if position.t_host - last[0] < 1.0 / LIVE_PUBLISH_HZ:
                return
            last[0] = position.t_host
            self._publish("tracked_position", trial=trial.index, t_s=position.t_host - t_zero(),
                          x_mm=_finite(position.x * 1e3), x_px=_finite(position.x_px), y_px=_finite(position.y_px),
                          confidence=_finite(position.confidence), lost=position.lost,
                          velocity_mm_s=_finite(velocity.value() * 1e3), live=True)

        return publish

    def _readback(self, trial: TrialSpec, set_voltage: float, check_voltage: bool = False) -> None:
        """Record the supply's measured output; a trial fails when the output is off (a driver
        switches it off on any error, even one a retry then got past), or with
        ``check_voltage`` when the voltage is not the one set."""
        supply = self.rig.supply
        volts, amps = retried(supply.measure)
        on = bool(retried(supply.status).output_on)
        self._emit(SupplyReadback(trial=trial.index, t_s=self._now(), voltage_V=volts, current_A=amps, output_on=on,
                                  set_voltage_V=set_voltage))
        if on:
            self._on_volts.append(volts)
        self._check_emergency()
        if not on or (check_voltage and abs(volts - set_voltage) > READBACK_TOLERANCE_V + 0.02 * set_voltage):
            raise TrialFailed(f"supply readback {volts:.3f} V, output {'on' if on else 'off'}; set {set_voltage:.3f} V, output on")

    def _pwm_event(self, trial: TrialSpec, event: str, period_ms=None, duty=None, cycles=None, reason=None) -> PwmEvent:
        return PwmEvent(trial=trial.index, event=event, t_s=self._now(), period_ms=period_ms, duty=duty, cycles=cycles,
                        reason=reason, source=type(self.rig.pwm).__name__)

    def _analyse(self, trial: TrialSpec, filmed: tuple[TrackingSession, float], result: TrialResult) -> None:
        """Finish the track, predict, and fill ``result``."""
        session, pulse_start = filmed
        if session.frames == 0:
            raise TrialFailed("the camera delivered no frames")
        tracked: TrackedTrial = session.result(pulse_start, (trial.settle, trial.duration))
        for k in range(tracked.frames):
            self._emit(TrackedCapsule(
                trial=trial.index, t_s=float(tracked.t[k]), x_mm=_finite(tracked.x[k] * 1e3), y_mm=_finite(tracked.y[k] * 1e3),
                confidence=_finite(tracked.confidence[k]), uncertainty_mm=_finite(tracked.uncertainty[k] * 1e3),
                lost=bool(tracked.lost[k]),
            ), self._wall_ns(tracked.t0_host + tracked.t[k]))
        self._recorder.write_markers(tracked, self._wall_ns, float(self.rig.description.get("marker_mm", 10.0)))
        if tracked.frames:
            last = tracked.frames - 1
            pixels = {} if tracked.x_px is None or tracked.y_px is None else {
                "x_px": _finite(tracked.x_px[last]), "y_px": _finite(tracked.y_px[last])}
            self._publish("tracked_position", trial=trial.index, t_s=float(tracked.t[last]),
                          x_mm=_finite(tracked.x[last] * 1e3), **pixels)
        if self.rig.truth_values is not None:
            self._emit(TwinTrial(trial=trial.index, **self.rig.truth_values()))
        if self.rig.truth is not None:
            filmed_s = float(tracked.t[-1]) if tracked.frames else trial.duration
            for t, x, xr, f in self.rig.truth(tracked.t0_host, tracked.t0_host + min(trial.duration, filmed_s)):
                self._emit(TwinTruth(trial=trial.index, t_s=float(t - tracked.t0_host), x_mm=float(x * 1e3),
                                     xr_mm=float(xr * 1e3), force_mN=float(f * 1e3)), self._wall_ns(t))
        period, duty = result.actual_period_ms * 1e-3, result.actual_duty
        delivered = delivered_force(self._on_volts, self.rig.coil)
        force, tau = (trial.force, 0.0) if delivered is None else (delivered.force, delivered.time_constant)
        if delivered is not None:
            for name, value in delivered.to_edge().items():
                setattr(result, name, value)
        prediction = self.predictor.predict(period, duty, force, tau)
        window = (float(tracked.window[0]), float(tracked.window[1]))
        measured_like = self.predictor.as_measured(period, duty, force, tau, window) if window[1] > window[0] else math.nan
        result.velocity_mm_s = _finite(tracked.velocity * 1e3)
        result.velocity_uncertainty_mm_s = _finite(tracked.velocity_uncertainty * 1e3)
        result.model_velocity_mm_s = _finite(measured_like * 1e3)
        result.model_steady_state_mm_s = _finite(prediction.velocity * 1e3)
        result.model_max_force_mN = _finite(prediction.max_force * 1e3)
        result.model_impacting = bool(prediction.impacting)
        result.frames, result.frames_lost = tracked.frames, tracked.frames_lost
        result.window_start_s, result.window_end_s = window
        regime = detect_regime(tracked.t, tracked.x, tracked.uncertainty, tracked.lost, period, duty, window)
        result.impacting_measured = regime.impacting
        result.impacting_confidence = regime.confidence if regime.impacting is not None else None
        if result.velocity_mm_s is None:
            result.status = "failed"
            result.message = f"analysis: tracking gave no velocity ({tracked.frames_lost} of {tracked.frames} frames lost)"

    def _wall_ns(self, t_monotonic: float) -> int:
        """Host monotonic time [s] → wall clock [ns] (for MCAP log times)."""
        return int((self._wall_offset + t_monotonic) * 1e9)


def sharing_heat_window(done: list[TrialSpec]) -> list[TrialSpec]:
    """The last of ``done`` whose planned time (excitation and rest) reaches within
    ``HEAT_WINDOW_S`` of the next trial's start: the only ones whose heat per minute the
    next trial can change, so each check costs the same however long the campaign."""
    span, start = 0.0, len(done)
    while start > 0 and span < HEAT_WINDOW_S:
        start -= 1
        span += done[start].duration + done[start].rest
    return done[start:]


def _forward_logging(recorder: CampaignRecorder) -> Callable[[], None]:
    """Send the rig's and the twin's Python log records (warnings and worse) to the
    recording's ``/log`` while the campaign records; returns the function that stops it."""
    handler = RecordingLogHandler(recorder)
    loggers = [logging.getLogger(name) for name in LOGGED]
    for logger in loggers:
        logger.addHandler(handler)

    def stop() -> None:
        for logger in loggers:
            logger.removeHandler(handler)

    return stop


def _finite(value) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None
