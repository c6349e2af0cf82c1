"""The engine on the digital twin: real firmware and drivers over ptys, real world and camera."""

import threading
import time

import pytest

from rig.campaign import open_session
from rig.config import RigConfig
from rig.engine.plan import parse_plan
from rig.engine.safety import PlanRefused


def plan(name, periods, duration_s=0.6, **extra):
    defaults = {"duty": 0.8, "force_mN": 6.8, "duration_s": duration_s, "settle_s": 0.1, "rest_s": 0.0, **extra}
    return parse_plan({"name": name, "defaults": defaults, "grid": {"period_ms": periods}})


@pytest.fixture
def session(tmp_path):
    with open_session("sim", RigConfig(), tmp_path / "data") as session:
        session.engine.warm_up()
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


def test_board_port_vanishing_fails_the_trial_and_stops_safely(session, caplog):
    caplog.set_level("INFO")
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
    assert [r for r in caplog.records if r.exc_info] == [], "a vanished port is reported in one line, without a traceback"
    assert any("trial 0 failed" in r.getMessage() and r.levelname == "ERROR" for r in caplog.records)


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
    paused_after = engine.status().trials_done
    assert paused_after in (1, 2)                          # the running trial finishes first
    time.sleep(0.5)
    assert engine.status().trials_done == paused_after
    assert coil_is_safe(session.rig)
    engine.resume()
    assert wait_for(lambda: engine.status().trials_done >= paused_after + 1)
    engine.abort()
    assert engine.wait(30)
    status = engine.status()
    assert status.state == "aborted" and paused_after + 1 <= status.trials_done < 4
    assert all(r["status"] == "ok" for r in status.results)
    assert len(session.store.trials(campaign_id)) == status.trials_done
    assert coil_is_safe(session.rig)



def test_kernels_are_compiled_before_anything_is_energised_and_no_trial_compiles(tmp_path, monkeypatch):
    from sim_bench import world
    from sim_bench.model import stepper, stroboscopic
    from sim_bench.model.simulate import sample_segments

    kernels = (world._integrate, stroboscopic.find_orbit, stepper.advance_period, stepper.initial_mode, sample_segments)
    with open_session("sim", RigConfig(), tmp_path / "data") as session:
        supply, board = session.rig.twin["supply"], session.rig.twin["board"]
        seen = []
        warm_up_model = session.predictor.warm_up

        def warm_up_and_look():
            warm_up_model()
            seen.append((any(s.output_on for s in supply.history()), board.output_runs(),
                         [tuple(k.signatures) for k in kernels]))

        monkeypatch.setattr(session.predictor, "warm_up", warm_up_and_look)
        with session.engine.events.listen() as events:
            status = session.engine.run(plan("warm", [30], duration_s=0.3))
            kinds = []
            while (event := events.get(0.5)) is not None:
                kinds.append((event.kind, event.data.get("step"), event.data.get("elapsed_s") is not None))
        assert status.state == "completed", status.message
        assert any(s.output_on for s in supply.history()) and board.output_runs()
        assert [k for k in kinds if k[0] == "preparing"] == [
            ("preparing", step, done) for step in ("the twin world's integrator", "the model's kernels")
            for done in (False, True)]
        assert kinds.index(("preparing", "the model's kernels", True)) < kinds.index(("trial_started", None, False))
        [(energised, runs, compiled)] = seen
        assert not energised and runs == []
        assert all(compiled)
        assert [tuple(k.signatures) for k in kernels] == compiled, "a trial compiled a kernel anew"
        assert all(k.targetoptions["nogil"] for k in kernels), "the serving threads must run while a kernel does"
        session.engine.warm_up()
        assert len(seen) == 1


def _supply_dropping_replies_mid_trial(session, drops: int):
    """Run two 3 s trials, the supply dropping ``drops`` replies once the first is under way; the final status."""
    session.engine.submit(plan(f"drops-{drops}", [30, 40], duration_s=3.0))
    board, supply = session.rig.twin["board"], session.rig.twin["supply"]
    assert wait_for(lambda: board.output_runs() and board.output_runs()[-1].t_stop_s is None)
    supply.faults.drop_replies = drops
    assert session.engine.wait(30)
    return session.engine.status()


def test_one_lost_supply_reply_mid_trial_is_retried_and_the_campaign_completes(session):
    status = _supply_dropping_replies_mid_trial(session, 1)
    assert status.state == "completed", status.message
    assert [r["status"] for r in status.results] == ["ok", "ok"]
    assert coil_is_safe(session.rig)


def test_a_supply_that_stops_answering_mid_trial_fails_the_campaign_with_the_coil_off(session):
    status = _supply_dropping_replies_mid_trial(session, 4)
    assert status.state == "failed" and status.trials_done == 1
    assert status.results[0]["status"] == "failed" and "ReplyTimeout" in status.results[0]["message"]
    assert session.rig.twin["board"].output_runs()[-1].t_stop_s is not None
    assert wait_for(lambda: coil_is_safe(session.rig), timeout=5)


def test_an_emergency_stop_just_before_the_output_goes_on_keeps_the_coil_off(session):
    rig, engine = session.rig, session.engine
    supply = rig.twin["supply"]
    reset = rig.before_trial
    stopped_at = []

    def stop_from_another_thread():
        reset()
        stopper = threading.Thread(target=engine.emergency_stop)
        stopper.start()
        stopper.join(5)
        stopped_at.append(len(supply.history()))

    rig.before_trial = stop_from_another_thread
    status = engine.run(plan("estop-race", [30]))
    assert status.state == "aborted" and status.message == "emergency stop"
    assert not any(state.output_on for state in supply.history()[stopped_at[0]:])
    assert rig.twin["board"].output_runs() == []


def test_interrupts_while_stopping_the_pwm_still_switches_the_supply_off_and_ends_the_campaign(session):
    rig, engine = session.rig, session.engine
    pwm_stop = rig.pwm.stop

    def interrupted_stop():
        pwm_stop()
        raise KeyboardInterrupt

    rig.pwm.stop = interrupted_stop
    try:
        with pytest.raises(KeyboardInterrupt):
            engine.run(plan("ctrl-c-in-stop", [30]))
    finally:
        rig.pwm.stop = pwm_stop
    assert coil_is_safe(rig)
    assert engine.status().state == "aborted" and not engine.busy
