"""PwmBoard.retune against the simulated board (the real firmware) over a pty: whole periods
of the old then the new setting, the count going on, refusals, and the interface default."""

import time

import pytest

from rig.instruments.errors import CommandRejected, SettingOutOfRange, Unsupported
from rig.instruments.pwm_board import PwmBoard
from rig.instruments.pwm_source import EVENTS_KEPT, PwmSource

CLOCK_HZ = 125_000_000


def wait_for(condition, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.005)


def cycles(t_s):
    return round(t_s * CLOCK_HZ)


def retuned(pwm):
    return [e for e in pwm.events if e.kind == "retuned"]


def test_a_retune_while_running_gives_whole_periods_then_the_new_setting(board):
    with PwmBoard(board.path) as pwm:
        pwm.configure(20e-3, 0.5, 0)
        pwm.start()
        wait_for(lambda: board.output_runs() and board.output_runs()[-1].cycles_done >= 2)
        assert pwm.retune(12.3456e-3, 0.3) == pytest.approx((12.3456e-3, 0.3), abs=1e-8)
        wait_for(lambda: retuned(pwm))
        assert pwm.status().period_s == pytest.approx(12.3456e-3, abs=4e-9)
        wait_for(lambda: board.output_runs()[-1].cycles_done >= retuned(pwm)[0].cycles + 3)
        pwm.stop()
    (event,) = retuned(pwm)
    (run,) = board.output_runs()
    assert [(first, cycles(period), round(duty, 6)) for first, period, duty in run.settings] == [
        (0, 2_500_000, 0.5), (event.cycles, cycles(12.3456e-3), 0.3)]
    assert (cycles(event.period_s), event.duty) == (cycles(12.3456e-3), pytest.approx(0.3, abs=1e-8))
    rises = [rise for rise, _ in run.pulses]
    assert cycles(event.since_start_s) == cycles(rises[event.cycles] - rises[0])
    assert run.reason == "host"


def test_a_finite_run_still_ends_after_its_cycles_whatever_the_retunes(board):
    with PwmBoard(board.path) as pwm:
        pwm.configure(10e-3, 0.5, 400)
        pwm.start()
        for number, period_s in enumerate((6e-3, 8e-3), start=1):
            wait_for(lambda: board.output_runs() and board.output_runs()[-1].cycles_done >= 5 * number)
            pwm.retune(period_s, 0.25)
            wait_for(lambda: len(retuned(pwm)) == number)
        wait_for(lambda: not pwm.running)
        assert pwm.status().cycles == 400
    (run,) = board.output_runs()
    assert [e.reason for e in pwm.events if e.kind == "stopped"] == ["done"] and run.cycles_done == 400
    assert [(cycles(period), duty) for _, period, duty in run.settings] == [
        (1_250_000, 0.5), (750_000, 0.25), (1_000_000, 0.25)]
    assert [first for first, _, _ in run.settings][1:] == [e.cycles for e in retuned(pwm)]
    assert run.t_stop_s - run.pulses[-1][0] == pytest.approx(8e-3, abs=1e-9)


def test_retune_when_idle_is_refused_by_the_board(board):
    with PwmBoard(board.path) as pwm:
        pwm.configure(20e-3, 0.5, 0)
        with pytest.raises(CommandRejected, match="use configure") as refused:
            pwm.retune(10e-3, 0.5)
        assert refused.value.code == "not_running"


def test_an_out_of_range_retune_is_refused_before_sending_and_the_run_goes_on(board):
    with PwmBoard(board.path) as pwm:
        pwm.configure(20e-3, 0.5, 0)
        pwm.start()
        with pytest.raises(SettingOutOfRange, match=r"duty=0.97 .*0.05..0.95"):
            pwm.retune(20e-3, 0.97)
        assert pwm.status().state == "running"
    assert not [r for _, r in board.requests() if r.get("cmd") == "retune"]


def test_firmware_without_retune_is_named_and_nothing_is_sent(board):
    board.faults.reply_overrides["hello"] = {"version": "1.0.0"}
    with PwmBoard(board.path) as pwm:
        pwm.configure(20e-3, 0.5, 0)
        pwm.start()
        with pytest.raises(Unsupported, match=r"firmware 1.0.0 .*needs 1.1.0"):
            pwm.retune(10e-3, 0.5)
        assert pwm.status().state == "running"
    assert not [r for _, r in board.requests() if r.get("cmd") == "retune"]


def test_a_source_without_retune_says_so():
    class Fixed(PwmSource):
        name = "fixed_source"
        configure = start = stop = status = close = lambda self, *args: None

    with pytest.raises(Unsupported, match="fixed_source: cannot change period and duty while running"):
        Fixed().retune(20e-3, 0.5)
    assert issubclass(Unsupported, NotImplementedError)


def test_a_source_keeps_its_newest_events_and_gives_its_listeners_every_one():
    class Fixed(PwmSource):
        configure = start = stop = status = close = lambda self, *args: None

    source, heard = Fixed(), []
    source.add_listener(heard.append)
    for cycle in range(EVENTS_KEPT + 10):
        source._emit("retuned", cycles=cycle)
    assert len(heard) == EVENTS_KEPT + 10
    assert [event.cycles for event in source.events] == list(range(10, EVENTS_KEPT + 10))
