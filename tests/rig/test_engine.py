"""The campaign engine in process against small fakes: the record stream, the procedure
protocol, checkpoints, and the coil de-energised on every way out."""

import threading
import time

import pytest

from rig.engine.plan import parse_plan
from rig.data.recording import read_recording
from rig.data.records import (CampaignStart, CampaignStop, PowerDown, PwmEvent, SupplyReadback, TrackedCapsule, TrialResult,
                         TrialSpecRecord)
from rig.engine.runner import CampaignEngine
from rig.engine.safety import PlanRefused
from rig.data.store import RunStore
from tests.rig.engine_fakes import FakeBench, Failure


def ridge(period: float, duty: float) -> float:
    """Fastest at T = 40 ms [m/s]."""
    return 5e-3 - 2e-6 * (period * 1e3 - 40.0) ** 2


def grid(name: str, periods, **defaults):
    return parse_plan({"name": name, "defaults": {"duty": 0.8, "force_mN": 6.8, "duration_s": 0.1, "settle_s": 0.02,
                                                   "rest_s": 0.0, **defaults}, "grid": {"period_ms": periods}})


class Collected:
    """Every record the engine emits, in order."""

    def __init__(self, engine: CampaignEngine):
        self.records = []
        engine.stream.subscribe(lambda record, t_ns: self.records.append(record))

    def of(self, kind):
        return [r for r in self.records if isinstance(r, kind)]


@pytest.fixture
def bench():
    return FakeBench(ridge)


def engine_on(bench: FakeBench, tmp_path) -> CampaignEngine:
    return CampaignEngine(bench.rig, RunStore(tmp_path / "data"), bench.tracker, bench.predictor)


def test_a_grid_emits_each_record_once_to_recording_index_and_stream(bench, tmp_path):
    engine = engine_on(bench, tmp_path)
    seen = Collected(engine)
    status = engine.run(grid("grid", [30.0, 40.0]))
    assert status.state == "completed" and bench.coil_safe
    kinds = [type(r) for r in seen.records]
    assert kinds[0] is CampaignStart and kinds[-1] is CampaignStop
    first = kinds.index(TrialSpecRecord)
    trial = kinds[first:kinds.index(TrialResult) + 1]
    assert trial[:2] == [TrialSpecRecord, PwmEvent] and SupplyReadback in trial and TrackedCapsule in trial
    assert trial[-2:] == [PowerDown, TrialResult]
    results = seen.of(TrialResult)
    assert [r.period_ms for r in results] == pytest.approx([30.0, 40.0])
    assert [r.velocity_mm_s for r in results] == pytest.approx([4.8, 5.0])
    assert engine.store.trials(status.campaign_id) == [r.model_dump() for r in results]
    recording = read_recording(status.mcap_path)
    assert recording.on("/trial/result") == [r.model_dump(mode="json") for r in results]
    assert len(recording.on("/tracking/capsule")) == len(seen.of(TrackedCapsule))
    assert recording.on("/campaign/stop")[0]["state"] == "completed"
    document = status.to_json()
    assert document["campaign_id"] == status.campaign_id and document["results"] == [r.model_dump() for r in results]


@pytest.mark.parametrize("step, owner", [("configure", "pwm"), ("start", "pwm"), ("camera_start", "camera"),
                                         ("measure", "supply")])
def test_an_error_at_any_step_fails_the_campaign_with_the_coil_off(tmp_path, step, owner):
    failure = Failure(step, OSError(f"{step} broke"))
    bench = FakeBench(ridge, **{f"{owner}_failure": failure})
    engine = engine_on(bench, tmp_path)
    seen = Collected(engine)
    status = engine.run(grid("broken", [30.0, 40.0]))
    assert status.state == "failed" and f"{step} broke" in status.message
    assert bench.coil_safe
    assert [r.status for r in seen.of(TrialResult)] == ["failed"]
    assert seen.of(PowerDown)[-1].pwm_stopped and seen.of(PowerDown)[-1].supply_output_off


@pytest.mark.parametrize("interrupt", [KeyboardInterrupt(), SystemExit(143)])
def test_an_interrupt_mid_trial_aborts_with_the_coil_off_and_propagates(tmp_path, interrupt):
    bench = FakeBench(ridge, supply_failure=Failure("measure", interrupt, after=1))
    engine = engine_on(bench, tmp_path)
    with pytest.raises(type(interrupt)):
        engine.run(grid("interrupted", [30.0]))
    assert bench.coil_safe
    assert engine.status().state == "aborted"
    assert engine.store.campaign(engine.status().campaign_id).state == "aborted"


def test_an_emergency_stop_from_another_thread_de_energises_during_the_trial(tmp_path, bench):
    engine = engine_on(bench, tmp_path)
    seen = Collected(engine)
    engine.submit(grid("stopped", [30.0, 40.0], duration_s=2.0))
    assert _wait(lambda: bench.pwm.high)
    began = time.monotonic()
    assert engine.emergency_stop() == []
    assert time.monotonic() - began < 5.0 and bench.coil_safe
    assert engine.wait(10)
    status = engine.status()
    assert status.state == "aborted" and status.message == "emergency stop"
    assert [r.status for r in seen.of(TrialResult)] == ["aborted"]
    assert any(p.reason == "emergency stop" for p in seen.of(PowerDown))
    assert bench.supply.switched_on == 1


def test_pause_holds_at_the_next_boundary_and_abort_ends_the_campaign_there(tmp_path, bench):
    engine = engine_on(bench, tmp_path)
    engine.submit(grid("paused", [30.0, 40.0, 50.0]))
    assert _wait(lambda: bench.pwm.high)
    engine.pause()
    assert _wait(lambda: engine.status().state == "paused")
    assert engine.status().trials_done == 1 and bench.coil_safe
    engine.resume()
    assert _wait(lambda: engine.status().trials_done == 2)
    engine.abort()
    assert engine.wait(10)
    status = engine.status()
    assert status.state == "aborted" and status.trials_done in (2, 3) and bench.coil_safe


def test_a_proposed_trial_beyond_the_limits_is_refused_before_anything_moves(tmp_path, bench, monkeypatch):
    import rig.engine.runner

    plan = grid("proposer", [30.0])
    good = rig.engine.plan.expand(plan)[0]

    def proposer(plan, prior):
        yield good
        yield rig.engine.plan.TrialSpec(**{**good.__dict__, "index": 1, "setting": 1, "force": 0.4})
        return {}

    monkeypatch.setattr(rig.engine.runner, "procedure", proposer)
    engine = engine_on(bench, tmp_path)
    status = engine.run(plan)
    assert status.state == "failed" and "force_mN" in status.message
    assert status.trials_done == 1 and bench.supply.switched_on == 1 and bench.coil_safe


def test_an_adaptive_plan_receives_its_results_and_reports_its_optimum(tmp_path, bench):
    plan = parse_plan({"name": "fastest", "defaults": {"duty": 0.8, "force_mN": 6.8, "duration_s": 0.1, "settle_s": 0.02},
                       "adaptive": {"objective": "max_velocity", "period_ms": [20.0, 60.0], "budget": 6, "seed": 1}})
    engine = engine_on(bench, tmp_path)
    seen = Collected(engine)
    status = engine.run(plan)
    assert status.state == "completed" and bench.coil_safe
    periods = [r.period_ms for r in seen.of(TrialResult)]
    assert 1 <= len(periods) <= 6 and all(20.0 <= p <= 60.0 for p in periods)
    optimum = status.to_json()["optimum"]
    assert optimum["period_ms"] == pytest.approx(40.0, abs=6.0)
    assert seen.of(CampaignStop)[0].optimum == optimum
    assert engine.store.campaign(status.campaign_id).outcome == {"optimum": optimum}


def test_a_plan_over_the_limits_moves_nothing(tmp_path, bench):
    engine = engine_on(bench, tmp_path)
    with pytest.raises(PlanRefused):
        engine.run(grid("hot", [30.0], force_mN=400.0))
    assert bench.supply.switched_on == 0 and bench.pwm.configured is None
    assert engine.store.campaigns() == []


def _wait(predicate, timeout=10.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False


def test_concurrent_stops_and_a_running_campaign_never_leave_the_output_on(tmp_path, bench):
    engine = engine_on(bench, tmp_path)
    engine.submit(grid("race", [30.0, 40.0, 50.0], duration_s=0.3))
    assert _wait(lambda: bench.supply.on)
    stops = [threading.Thread(target=engine.emergency_stop) for _ in range(8)]
    for thread in stops:
        thread.start()
    for thread in stops:
        thread.join(5)
    assert engine.wait(10) and bench.coil_safe and engine.status().state == "aborted"


def test_runs_list_and_show_print_the_index_as_json(tmp_path, bench, capsys):
    import json

    from rig.cli import main

    engine = engine_on(bench, tmp_path)
    status = engine.run(grid("listed", [30.0, 40.0]))
    capsys.readouterr()
    assert main(["runs", "list", "--out", str(tmp_path / "data"), "--json"]) == 0
    [listed] = json.loads(capsys.readouterr().out)
    assert listed["id"] == status.campaign_id and listed["state"] == "completed" and listed["trials_done"] == 2
    assert main(["runs", "show", status.campaign_id, "--out", str(tmp_path / "data"), "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["results"] == status.results and shown["outcome"] == {}


def test_run_check_json_describes_an_adaptive_plan_without_starting_anything(tmp_path, capsys):
    import json

    from rig.cli import main

    path = tmp_path / "fastest.toml"
    path.write_text('name = "fastest"\n[defaults]\nduty = 0.8\nforce_mN = 6.8\nduration_s = 1.0\n'
                    '[adaptive]\nobjective = "max_velocity"\nperiod_ms = [20.0, 60.0]\nbudget = 12\n', encoding="utf-8")
    assert main(["run", str(path), "--rig", "sim", "--check", "--json"]) == 0
    checked = json.loads(capsys.readouterr().out)
    assert checked == {"plan": "fastest", "trials": 12, "adaptive": "max_velocity", "box": {"period_ms": [20.0, 60.0]},
                       "within_limits": True}


def test_a_readback_hiccup_that_its_retry_clears_is_logged_not_fatal(tmp_path, caplog):
    from rig.instruments.errors import ReplyTimeout

    failure = Failure("measure", ReplyTimeout("supply: reply to 'IOUT1?': got 0 of 5 bytes"), after=2, times=1)
    bench = FakeBench(ridge, supply_failure=failure)
    status = engine_on(bench, tmp_path).run(grid("hiccup", [30.0, 40.0]))
    assert status.state == "completed" and [r["status"] for r in status.results] == ["ok", "ok"]
    assert failure.raised == 1 and "retrying" in caplog.text and bench.coil_safe
    [retry] = [line for line in read_recording(status.mcap_path).on("/log") if "retrying" in line["message"]]
    assert retry["name"] == "rig.ports.rig" and retry["file"].endswith("rig/ports/rig.py") and retry["line"] > 0 and retry["level"] == 3


def test_a_readback_fault_that_persists_fails_the_campaign_and_de_energises(tmp_path):
    from rig.instruments.errors import ReplyTimeout

    failure = Failure("measure", ReplyTimeout("supply: reply to 'IOUT1?': got 0 of 5 bytes"), after=2)
    bench = FakeBench(ridge, supply_failure=failure)
    engine = engine_on(bench, tmp_path)
    seen = Collected(engine)
    status = engine.run(grid("persistent", [30.0, 40.0]))
    assert status.state == "failed" and "IOUT1" in status.message
    assert failure.raised >= 3 and bench.coil_safe and bench.supply.switched_on == 1
    assert seen.of(PowerDown)[0].reason.startswith("end of trial 0 (failed)")


def test_the_report_of_an_adaptive_campaign_shows_the_search_and_its_optimum(tmp_path, bench):
    from rig.data.compare import build_report

    plan = parse_plan({"name": "searched", "defaults": {"duty": 0.8, "force_mN": 6.8, "duration_s": 0.1, "settle_s": 0.02},
                       "adaptive": {"objective": "max_velocity", "period_ms": [20.0, 60.0], "budget": 4, "seed": 2}})
    store = RunStore(tmp_path / "data")
    engine = CampaignEngine(bench.rig, store, bench.tracker, bench.predictor,
                            report=lambda campaign_id: str(build_report(store, campaign_id, bench.predictor, draws=10)))
    status = engine.run(plan)
    assert status.state == "completed", status.message
    report = tmp_path / "data" / status.campaign_id / "report"
    assert (report / "search.png").stat().st_size > 10_000
    page = (report / "index.html").read_text(encoding="utf-8")
    assert 'src="search.png"' in page and "search optimum" in page


def test_each_proposed_trial_is_checked_with_the_trials_that_share_its_heat_window(bench):
    from rig.engine.plan import expand
    from rig.engine.runner import sharing_heat_window
    from rig.engine.safety import check_trials

    trials = expand(grid("long", [30.0 + i for i in range(40)], duration_s=5.0, rest_s=2.0))
    done, proposed = trials[:-1], trials[-1]
    recent = sharing_heat_window(done)
    assert [t.index for t in recent] == list(range(30, 39))
    limits = bench.rig.limits.model_copy(update={"minute_heat_max_J": 0.5})
    whole, trimmed = ([v for v in check_trials([*before, proposed], bench.rig.coil, limits) if v.trial == proposed.index]
                      for before in (done, recent))
    assert [(v.field, v.allowed) for v in whole] == [(v.field, v.allowed) for v in trimmed] == [
        ("heat_per_minute_J", "<= 0.5 J within 60 s")]
    assert trimmed[0].value == pytest.approx(whole[0].value, rel=1e-12)
