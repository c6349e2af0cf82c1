"""Controlled runs in the engine against fakes: the controller on the live film, its
retunes, its records, its stops, and the coil de-energised on every way out."""

import threading
import time

import numpy as np
import pytest

from rig.control.feedforward import FeedforwardTable
from rig.data.recording import read_recording
from rig.data.records import ControlCommand, ControlState, ControlStop, ControlTarget, PowerDown
from rig.engine.plan import parse_plan
from rig.engine.runner import CampaignEngine
from rig.data.store import RunStore
from sim_bench.params import ModelParams
from rig.instruments.errors import ReadbackMismatch
from tests.rig.engine_fakes import Failure, FakeBench
from tests.rig.test_engine import Collected

PERIOD_S, FORCE_N = 0.036, 6.8e-3


@pytest.fixture(scope="module")
def model_table():
    return FeedforwardTable.from_model(ModelParams(), "duty", (0.3, 0.9), PERIOD_S, FORCE_N, points=41)


def slower_than_model(table, factor=0.8):
    """A capsule at ``factor`` times the model's speed [m/s] of (T, D)."""
    return lambda period, duty: factor * table.velocity_at(duty)


def control_plan(settle_s=0.0, **control):
    return parse_plan({"name": "hold", "defaults": {"period_ms": PERIOD_S * 1e3, "force_mN": FORCE_N * 1e3,
                                                    "settle_s": settle_s},
                       "control": {"actuate": "duty", "duty": [0.3, 0.9], **control}})


def run(bench, tmp_path, plan):
    engine = CampaignEngine(bench.rig, RunStore(tmp_path / "data"), bench.tracker, bench.predictor)
    seen = Collected(engine)
    return engine, engine.run(plan), seen


def test_a_velocity_hold_retunes_the_running_drive_until_it_holds_the_target(model_table, tmp_path):
    bench = FakeBench(slower_than_model(model_table))
    bench.camera.fps = 60.0
    engine, status, seen = run(bench, tmp_path, control_plan(mode="velocity", target_mm_s=2.5, duration_s=4.0))
    assert status.state == "completed" and bench.coil_safe, status.message
    assert bench.pwm.configured[2] == 0
    assert len(bench.pwm.retunes) >= 5
    duties = [d for _, _, d in bench.pwm.retunes]
    assert all(0.3 <= d <= 0.9 for d in duties)
    final_duty = duties[-1]
    assert 0.8 * model_table.velocity_at(final_duty) == pytest.approx(2.5e-3, rel=0.1)
    states, commands = seen.of(ControlState), seen.of(ControlCommand)
    assert len(states) > 3.5 * 60 and len(commands) == len(bench.pwm.retunes)
    assert all(c.latency_ms >= 0 for c in commands)
    (stop,) = seen.of(ControlStop)
    assert stop.reason == "duration" and stop.position_mm > 0
    assert [t.target_mm_s for t in seen.of(ControlTarget)] == [2.5]
    topics = read_recording(status.mcap_path).topics
    for topic in ("/control/state", "/control/command", "/control/target", "/control/stop"):
        assert topic in topics


def test_a_lost_capsule_stops_the_drive_and_switches_the_supply_off_with_the_reason(model_table, tmp_path):
    bench = FakeBench(slower_than_model(model_table))
    bench.camera.fps = 60.0
    bench.tracker.lost_after_s = 1.0
    engine, status, seen = run(bench, tmp_path, control_plan(mode="velocity", target_mm_s=2.5, duration_s=6.0))
    assert status.state == "aborted" and status.message.startswith("stopped: tracker lost the capsule"), status.message
    assert bench.coil_safe
    (stop,) = seen.of(ControlStop)
    assert stop.reason == "lost"
    result = status.results[0]
    assert result["status"] == "stopped" and "tracker lost" in result["message"]
    first_lost = min(s.t_s for s in seen.of(ControlState) if s.position_mm is None and s.t_s > 0.5)
    power = [p for p in seen.of(PowerDown) if "controlled run stopped" in p.reason]
    assert power and power[0].pwm_stopped and power[0].supply_output_off
    assert 0.0 <= stop.t_s - first_lost < 0.1


def test_a_position_run_stops_within_its_tolerance(model_table, tmp_path):
    bench = FakeBench(slower_than_model(model_table, 1.1))
    bench.camera.fps = 60.0
    engine, status, seen = run(bench, tmp_path, control_plan(mode="position", target_mm=3.0, timeout_s=6.0,
                                                             speed_mm_s=2.5))
    assert status.state == "completed" and bench.coil_safe, status.message
    (stop,) = seen.of(ControlStop)
    assert stop.reason == "arrived"
    x_final = bench.tracker.last_session.x
    assert x_final * 1e3 == pytest.approx(3.0, abs=0.5)


def test_the_operator_changes_the_target_live_and_stops_the_run(model_table, tmp_path):
    bench = FakeBench(slower_than_model(model_table))
    bench.camera.fps = 60.0
    engine = CampaignEngine(bench.rig, RunStore(tmp_path / "data"), bench.tracker, bench.predictor)
    seen = Collected(engine)
    engine.submit(control_plan(mode="velocity", target_mm_s=2.0, duration_s=30.0))
    deadline = time.monotonic() + 20
    while engine.control_mode() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(1.0)
    engine.set_control_target(3.0e-3)
    time.sleep(0.5)
    engine.abort()
    engine.wait(20)
    status = engine.status()
    assert status.state == "aborted" and bench.coil_safe
    assert [t.target_mm_s for t in seen.of(ControlTarget)] == [2.0, 3.0]
    assert seen.of(ControlStop)[0].reason == "operator"
    with pytest.raises(RuntimeError, match="no controlled run"):
        engine.set_control_target(1e-3)


def test_a_run_stopped_before_its_window_has_frames_is_stopped_not_failed(model_table, tmp_path):
    bench = FakeBench(slower_than_model(model_table))
    bench.camera.fps = 60.0
    engine = CampaignEngine(bench.rig, RunStore(tmp_path / "data"), bench.tracker, bench.predictor)
    engine.submit(control_plan(settle_s=10.0, mode="velocity", target_mm_s=2.0, duration_s=30.0))
    deadline = time.monotonic() + 20
    while engine.control_mode() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    engine.abort()
    engine.wait(20)
    status = engine.status()
    assert status.state == "aborted" and status.message.startswith("stopped: stopped by the operator"), status.message
    assert bench.coil_safe
    result = status.results[0]
    assert result["status"] == "stopped" and result["message"].startswith("stopped by the operator"), result


def test_an_amplitude_the_supply_fails_to_set_stops_the_run_at_once_without_a_retry(model_table, tmp_path):
    failing = Failure("set_voltage", ReadbackMismatch("fake supply: voltage set to 3 V but reads back 0 V"), after=1)
    bench = FakeBench(slower_than_model(model_table, 0.6), supply_failure=failing)
    bench.camera.fps = 60.0
    engine, status, seen = run(bench, tmp_path, control_plan(mode="velocity", target_mm_s=2.5, duration_s=8.0))
    assert status.state == "aborted" and "could not be set" in status.message, status.message
    assert bench.coil_safe
    (stop,) = seen.of(ControlStop)
    assert stop.reason == "limit" and stop.t_s < 7.0
    assert failing.calls.count("set_voltage") == 2
