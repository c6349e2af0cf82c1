"""The engine on the digital twin: real firmware and drivers over ptys, real world and camera."""

import threading
import time

import pytest

from rig.campaign import open_session
from rig.config import RigConfig
from rig.plan import parse_plan
from rig.safety import PlanRefused


def plan(name, periods, duration_s=0.6, **extra):
    defaults = {"duty": 0.8, "force_mN": 6.8, "duration_s": duration_s, "settle_s": 0.1, "rest_s": 0.0, **extra}
    return parse_plan({"name": name, "defaults": defaults, "grid": {"period_ms": periods}})


@pytest.fixture
def session(tmp_path):
    with open_session("sim", RigConfig(), tmp_path / "data") as session:
        yield session


def coil_is_safe(rig):
    board, supply = rig.twin["board"], rig.twin["supply"]
    return board.drive_level(time.monotonic()) == 0 and not supply.state.output_on


def wait_for(predicate, timeout=20.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return False


def test_limit_breaking_plan_moves_nothing(session):
    bad = parse_plan({"name": "bad", "defaults": {"cycles": 10}, "trials": [
        {"period_ms": 30, "duty": 0.8, "force_mN": 6.8},
        {"period_ms": 2, "duty": 0.8, "force_mN": 6.8},
        {"period_ms": 30, "duty": 0.8, "force_mN": 400},
    ]})
    with pytest.raises(PlanRefused) as refused:
        session.engine.submit(bad)
    assert {(v.trial, v.field) for v in refused.value.violations} == {(1, "period_ms"), (2, "force_mN")}
    board, supply = session.rig.twin["board"], session.rig.twin["supply"]
    commands = [r.get("cmd") for _, r in board.requests()]
    assert "configure" not in commands and "start" not in commands
    assert not any(state.output_on for state in supply.history())
    assert board.output_runs() == []
    assert session.store.campaigns() == []


def test_board_port_vanishing_fails_the_trial_and_stops_safely(session):
    events = session.engine.events.listen()
    campaign_id = session.engine.submit(plan("vanish", [30, 40], duration_s=3.0))
    board = session.rig.twin["board"]
    assert wait_for(lambda: board.output_runs() and board.output_runs()[-1].t_stop_s is None)
    board.close()
    assert session.engine.wait(30)
    status = session.engine.status()
    assert status.state == "failed"
    assert status.trials_done == 1 and status.results[0]["status"] == "failed"
    assert "pwm_board" in status.results[0]["message"] or "port" in status.results[0]["message"].lower()
    assert "trial 0 failed" in status.message
    assert not session.rig.twin["supply"].state.output_on
    assert session.store.campaign(campaign_id).state == "failed"
    kinds = []
    while (event := events.get(0.5)) is not None:
        kinds.append(event.kind)
    assert kinds[-1] == "campaign_finished" and "trial_finished" in kinds


def test_emergency_stop_from_another_thread_deenergises_at_once(session):
    session.engine.submit(plan("estop", [30], duration_s=4.0))
    board = session.rig.twin["board"]
    assert wait_for(lambda: board.output_runs() and board.output_runs()[-1].t_stop_s is None)
    failures = []
    stopper = threading.Thread(target=lambda: failures.extend(session.engine.emergency_stop()))
    stopper.start()
    stopper.join(5)
    assert failures == []
    assert coil_is_safe(session.rig)
    assert session.engine.wait(30)
    status = session.engine.status()
    assert status.state == "aborted" and status.message == "emergency stop"
    assert status.results[0]["status"] == "aborted"


def test_pause_resume_and_abort_act_at_trial_boundaries(session):
    engine = session.engine
    with engine.events.listen() as events:
        campaign_id = engine.submit(plan("pause", [30, 35, 40, 45]))
        while (event := events.get(10)).kind != "trial_started":
            pass
    engine.pause()
    assert wait_for(lambda: engine.status().state == "paused")
    time.sleep(0.5)
    assert engine.status().trials_done == 1
    assert coil_is_safe(session.rig)
    engine.resume()
    assert wait_for(lambda: engine.status().trials_done >= 2)
    engine.abort()
    assert engine.wait(30)
    status = engine.status()
    assert status.state == "aborted" and status.trials_done in (2, 3)
    assert all(r["status"] == "ok" for r in status.results)
    assert len(session.store.trials(campaign_id)) == status.trials_done
    assert coil_is_safe(session.rig)
