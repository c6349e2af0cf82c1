"""PwmBoard against the simulated board: round trips, refusals and transport failures."""

import time

import pytest

from rig.instruments.errors import (CommandRejected, GarbledReply, PortError, ReplyTimeout, SettingOutOfRange,
                                    VersionMismatch)
from rig.instruments.pwm_board import PwmBoard
from rig.instruments.pwm_source import PwmSource
from rig.instruments.pwm_sources import open_pwm_source
from rig.ports.rig import retried


def test_every_command_round_trips(board):
    with open_pwm_source("board", board.path) as pwm:
        assert isinstance(pwm, PwmSource)
        assert pwm.identity["firmware"] == "capsule-pwm" and pwm.clock_hz == 125_000_000
        assert pwm.configure(26.839e-3, 0.8, 3) == pytest.approx((26.839e-3, 0.8), abs=1e-8)
        status = pwm.status()
        assert (status.state, status.cycles) == ("idle", 0)
        assert status.period_s == pytest.approx(26.839e-3, abs=4e-9)
        pwm.ping()
        pwm.start()
        while pwm.running:
            time.sleep(0.01)
        assert pwm.status().cycles == 3
        kinds = [(e.kind, e.reason) for e in pwm.events]
        assert kinds == [("started", None), ("stopped", "done")]
    assert [m["cmd"] for _, m in board.requests()][-1] == "stop"


def test_configure_out_of_range_is_refused_before_sending(board):
    with PwmBoard(board.path) as pwm:
        with pytest.raises(SettingOutOfRange, match=r"period_s=0.3 .*0.005..0.2 s"):
            pwm.configure(0.3, 0.5, 1)
        with pytest.raises(SettingOutOfRange, match="cycles"):
            pwm.configure(0.03, 0.5, -1)
    assert not [r for _, r in board.requests() if r.get("cmd") == "configure"]


def test_heartbeat_not_faster_than_the_watchdog_is_refused_before_connecting():
    with pytest.raises(SettingOutOfRange, match=r"heartbeat_s=2.0 .*0..2.0 s"):
        PwmBoard("/dev/does-not-exist-pwm", watchdog_s=2.0, heartbeat_s=2.0)
    with pytest.raises(SettingOutOfRange, match=r"heartbeat_s=0 "):
        PwmBoard("/dev/does-not-exist-pwm", heartbeat_s=0)


def test_board_refusal_raises_command_rejected_with_its_code(board):
    with PwmBoard(board.path) as pwm:
        with pytest.raises(CommandRejected) as refused:
            pwm.start()
        assert refused.value.code == "not_configured"


def test_version_mismatch_is_refused(board):
    board.faults.reply_overrides["hello"] = {"protocol": 2}
    with pytest.raises(VersionMismatch, match="protocol 2"):
        PwmBoard(board.path)


def test_missing_port_is_a_port_error():
    with pytest.raises(PortError, match="cannot open"):
        PwmBoard("/dev/does-not-exist-pwm")


def test_port_dying_mid_session_is_a_port_error(board):
    pwm = PwmBoard(board.path)
    board.close()
    with pytest.raises(PortError):
        for _ in range(50):
            pwm.status()
            time.sleep(0.02)
    pwm.close()


@pytest.mark.parametrize("fault", ["garbled", "unreadable counts", "missing"])
def test_a_lost_status_reply_raises_and_leaves_the_run_to_the_callers_retry(board, fault):
    with PwmBoard(board.path, timeout_s=0.3) as pwm:
        pwm.configure(20e-3, 0.5, 0)
        pwm.start()
        if fault == "garbled":
            board.faults.garble_replies["status"] = 1
        elif fault == "unreadable counts":
            board.faults.reply_overrides["status"] = {"config": {"period_cycles": "many", "high_cycles": 1}}
        else:
            board.faults.drop_replies["status"] = 1
        with pytest.raises((GarbledReply, ReplyTimeout)):
            pwm.status()
        board.faults.reply_overrides.clear()
        assert retried(pwm.status).state == "running"
        assert board.output_runs() == [] or board.output_runs()[-1].reason != "host"


def test_a_garbled_reply_to_a_command_stops_the_output(board):
    with PwmBoard(board.path) as pwm:
        pwm.configure(20e-3, 0.5, 0)
        pwm.start()
        board.faults.garble_replies["ping"] = 1
        with pytest.raises(GarbledReply, match="garbled"):
            pwm.ping()
        assert board.output_runs()[-1].reason == "host"
        assert pwm.status().state == "idle"


def test_heartbeat_keeps_a_long_run_alive_past_the_watchdog(board):
    with PwmBoard(board.path, watchdog_s=1.0) as pwm:
        pwm.configure(20e-3, 0.5, 0)
        pwm.start()
        time.sleep(3.0)
        assert board.output_runs()[-1].t_stop_s is None
    assert board.output_runs()[-1].reason == "host"
