"""The real firmware on the simulated board, driven by the production driver over a pty."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from rig.instruments.pwm_board import PwmBoard
from sim_bench.devices.board import SimulatedBoard


def wait_for(condition, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached")
        time.sleep(0.01)


def test_100_pulses_of_35_ms_at_duty_0_8_end_low_with_sync_spanning_them(board):
    stopped = []
    with PwmBoard(board.path) as pwm:
        pwm.add_listener(lambda event: stopped.append(event) if event.kind == "stopped" else None)
        period_s, duty = pwm.configure(35.000e-3, 0.800, 100)
        pwm.start()
        wait_for(lambda: stopped)
    assert (period_s, duty) == (0.035, 0.8)
    assert (stopped[0].cycles, stopped[0].reason) == (100, "done")
    (run,) = board.output_runs()
    assert (run.cycles_done, run.reason) == (100, "done")
    assert run.period_s == pytest.approx(period_s, abs=1e-12) and run.duty == pytest.approx(duty, abs=1e-9)
    rises = [rise for rise, _ in run.pulses]
    for (rise, fall), next_rise in zip(run.pulses, rises[1:] + [None]):
        assert fall - rise == pytest.approx(duty * period_s, abs=1e-9)
        if next_rise is not None:
            assert next_rise - rise == pytest.approx(period_s, abs=1e-9)
    assert run.t_start_s == rises[0]
    assert run.t_stop_s == pytest.approx(rises[-1] + period_s, abs=1e-9)
    assert board.drive_trace()[-1][1] == 0 and board.sync_trace()[-1][1] == 0
    assert board.drive_level(run.t_stop_s + 1e-6) == 0


def test_stop_during_a_pulse_drives_the_output_low_at_once(board):
    with PwmBoard(board.path) as pwm:
        pwm.configure(200e-3, 0.95, 0)
        pwm.start()
        wait_for(lambda: board.output_runs() and board.output_runs()[0].pulses[-1][1] is None
                 and time.monotonic() - board.output_runs()[0].pulses[-1][0] > 0.01)
        pwm.stop()
        (run,) = board.output_runs()
        rise, fall = run.pulses[-1]
        received = [t for t, r in board.requests() if r.get("cmd") == "stop"][-1]
        replied = [t for t, m in board.messages() if m.get("evt") == "stopped"][-1]
        assert received <= fall <= replied
        assert fall - rise < 0.19
        assert run.reason == "host" and run.t_stop_s == fall
        assert board.drive_level(time.monotonic()) == 0


def test_exception_in_host_code_stops_the_output(board):
    with pytest.raises(RuntimeError):
        with PwmBoard(board.path) as pwm:
            pwm.configure(20e-3, 0.5, 0)
            pwm.start()
            wait_for(lambda: len(board.output_runs()) == 1)
            raise RuntimeError("analysis crashed")
    (run,) = board.output_runs()
    assert run.reason == "host" and run.t_stop_s is not None
    assert board.sync_trace()[-1][1] == 0 and board.drive_trace()[-1][1] == 0


HOST_SCRIPT = textwrap.dedent("""
    import sys, time
    from rig.instruments.pwm_board import PwmBoard
    pwm = PwmBoard(sys.argv[1], watchdog_s=1.0)
    pwm.configure(20e-3, 0.5, 0)
    pwm.start()
    print("running", flush=True)
    time.sleep(60)
""")


def test_killed_host_process_lets_the_board_stop_within_its_watchdog(board):
    host = subprocess.Popen([sys.executable, "-c", HOST_SCRIPT, board.path], stdout=subprocess.PIPE, text=True)
    try:
        assert host.stdout.readline().strip() == "running"
        time.sleep(1.5)
        assert board.output_runs()[-1].t_stop_s is None
        os.kill(host.pid, signal.SIGKILL)
        host.wait(5)
        wait_for(lambda: board.output_runs()[-1].t_stop_s is not None, timeout_s=5)
    finally:
        host.kill()
        host.stdout.close()
    run = board.output_runs()[-1]
    last_heard = board.requests()[-1][0]
    assert run.reason == "watchdog"
    assert 1.0 <= run.t_stop_s - last_heard <= 1.0 + 1.0
    assert board.drive_trace()[-1][1] == 0


def test_hung_firmware_is_reset_by_the_hardware_watchdog_and_boots_low(board):
    with PwmBoard(board.path, watchdog_s=10) as pwm:
        pwm.configure(20e-3, 0.5, 0)
        pwm.start()
        wait_for(lambda: board.output_runs())
        board.hang_firmware()
        wait_for(lambda: board.resets, timeout_s=10)
        run = board.output_runs()[-1]
        assert run.reason == "reset" and board.drive_trace()[-1][1] == 0
    with PwmBoard(board.path) as pwm:
        assert pwm.status().state == "idle"


def test_a_log_window_lets_the_exchange_go_and_keeps_every_runs_stop_and_setting():
    with SimulatedBoard(log_window_s=0.3) as board, PwmBoard(board.path) as pwm:
        pwm.configure(50e-3, 0.4, 0)
        pwm.start()
        pwm.stop()
        pwm.configure(30e-3, 0.6, 0)
        pwm.start()
        for duty in (0.62, 0.64, 0.66):
            pwm.retune(30e-3, duty)
            time.sleep(0.05)
        wait_for(lambda: board.output_runs()[-1].cycles_done >= 12)
        pwm.stop()
        sent = time.monotonic()
        while time.monotonic() - sent < 0.6:
            pwm.ping()
            time.sleep(0.02)
        requests, messages = board.requests(), board.messages()
    assert {r.get("cmd") for _, r in requests} == {"ping"}
    assert requests[-1][0] - requests[0][0] <= 0.3 and messages[-1][0] - messages[0][0] <= 0.3
    first, second = board.output_runs()
    assert (first.reason, second.reason) == ("host", "host")
    assert first.settings == ((0, pytest.approx(50e-3, abs=1e-9), pytest.approx(0.4, abs=1e-6)),)
    assert second.settings[0] == (0, pytest.approx(30e-3, abs=1e-9), pytest.approx(0.6, abs=1e-6))
    assert second.settings[-1][2] == pytest.approx(0.66, abs=1e-6)


def test_requests_that_arrive_together_are_each_answered_in_order(board):
    """The firmware reads what has arrived up to each line's end at once, then handles that line."""
    burst = b'{"id": 1, "cmd": "ping"}\n{"id": 2, "cmd": "status"}\n{"id": 3, "cmd": "ping"}\n'
    with open(board.path, "r+b", buffering=0) as port:
        port.write(burst)
        replies = b""
        deadline = time.monotonic() + 10
        while replies.count(b"\n") < 3 and time.monotonic() < deadline:
            replies += os.read(port.fileno(), 4096)
    answered = [json.loads(line) for line in replies.splitlines()]
    assert [m["id"] for m in answered] == [1, 2, 3] and all(m["ok"] for m in answered)
    assert answered[1]["state"] == "idle"
    assert [r.get("id") for _, r in board.requests()][-3:] == [1, 2, 3]
