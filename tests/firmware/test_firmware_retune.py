"""The ``retune`` request on the fake RP2040, in whole system-clock cycles on a chip clock
that only the test moves: random retunes give whole periods of each setting, refusals
name what is wrong and change nothing, and the watchdog and on-time limit still act."""

import json

import pytest
from retune_scenario import (DRIVE_PIN, LOOK_CYCLES, SYNC_PIN, Xorshift, check_scenario, run_scenario,
                             transitions)

from firmware.controller import Controller
from firmware.pulse_pio import PulseOutput
from firmware.timing import plan_drive
from sim_bench.devices import fake_hw

CLOCK_HZ = fake_hw.SYSTEM_CLOCK_HZ
MS = CLOCK_HZ // 1000


class FakeChipBench:
    """The controller and pulse output on a fake chip whose time is ``cycle`` [cycles]."""

    clock_hz = CLOCK_HZ

    def __init__(self):
        self.cycle = 0
        self.chip = fake_hw.Chip(now=lambda: self.cycle / CLOCK_HZ)
        with self.chip.activated():
            self.controller = Controller(PulseOutput(), self.chip.clock)

    def handle(self, request):
        with self.chip.activated():
            return self.controller.handle(json.dumps(request).encode())

    def poll(self):
        with self.chip.activated():
            return self.controller.poll()

    def advance_to(self, cycle):
        self.cycle = cycle

    def edges(self, pin):
        return [(round(t_s * CLOCK_HZ), level) for t_s, level in self.chip.trace(pin)]

    def run_for(self, cycles, poll_every=2 * MS):
        """Advance ``cycles`` polling every ``poll_every`` cycles; the events polled."""
        messages = []
        end = self.cycle + cycles
        while self.cycle < end:
            self.advance_to(min(end, self.cycle + poll_every))
            messages += self.poll()
        return messages


def started(bench, period_us=20000, duty=0.5, cycles=0, **fields):
    reply = bench.handle({"id": 1, "cmd": "configure", "period_us": period_us, "duty": duty, "cycles": cycles,
                          **fields})[0]
    assert reply["ok"], reply
    assert bench.handle({"id": 2, "cmd": "start"})[-1]["ok"]
    return reply


def test_retunes_at_random_moments_give_whole_periods_of_the_old_then_the_new_setting():
    retunes = periods = 0
    for seed in range(120):
        bench = FakeChipBench()
        record = run_scenario(bench, Xorshift(seed))
        check_scenario(record, bench.edges(DRIVE_PIN), bench.edges(SYNC_PIN))
        retunes += len(record.requests)
        periods += len(transitions(bench.edges(DRIVE_PIN), record.start)[0])
    assert retunes > 500 and periods > 2000


def test_a_retune_starts_at_the_next_boundary_and_the_count_goes_on():
    bench = FakeChipBench()
    started(bench, period_us=10000, duty=0.5, cycles=12)
    bench.run_for(25 * MS)
    messages = bench.handle({"id": 3, "cmd": "retune", "period_us": 7000, "duty": 0.25})
    assert messages[-1] == {"id": 3, "ok": True, "period_us": 7000.0, "duty": 0.25,
                            "period_cycles": 875_000, "high_cycles": 218_750}
    status = bench.handle({"id": 4, "cmd": "status"})[0]
    assert status["config"]["period_cycles"] == 1_250_000 and status["pending"]["period_cycles"] == 875_000
    events = bench.run_for(200 * MS)
    retuned = [m for m in events if m.get("evt") == "retuned"]
    assert retuned == [{"evt": "retuned", "cycle": 3, "start_cycles": 3 * 1_250_000, "period_us": 7000.0,
                        "duty": 0.25, "period_cycles": 875_000, "high_cycles": 218_750}]
    assert [m["cycles"] for m in events if m.get("evt") == "stopped"] == [12]
    rises, falls = transitions(bench.edges(DRIVE_PIN), 0)
    assert [b - a for a, b in zip(rises, rises[1:])] == [1_250_000] * 3 + [875_000] * 8
    status = bench.handle({"id": 5, "cmd": "status"})[0]
    assert status["state"] == "idle" and status["cycles"] == 12 and status["pending"] is None
    assert (status["config"]["period_cycles"], status["config"]["cycles"]) == (875_000, 12)


def test_the_newest_waiting_retune_replaces_an_older_one():
    bench = FakeChipBench()
    started(bench, period_us=10000)
    bench.run_for(3 * MS)
    for number, period_us in enumerate((6000, 7000, 8000)):
        assert bench.handle({"id": 3 + number, "cmd": "retune", "period_us": period_us, "duty": 0.5})[-1]["ok"]
    events = bench.run_for(60 * MS)
    assert [(m["cycle"], m["period_us"]) for m in events if m.get("evt") == "retuned"] == [(1, 6000.0),
                                                                                              (2, 8000.0)]


def test_a_retune_not_in_effect_when_the_run_stops_is_dropped():
    bench = FakeChipBench()
    started(bench, period_us=10000)
    bench.run_for(3 * MS)
    bench.handle({"id": 3, "cmd": "retune", "period_us": 6000, "duty": 0.5})
    messages = bench.handle({"id": 4, "cmd": "stop"})
    assert [m.get("evt") for m in messages] == ["stopped", None] and messages[0]["cycles"] == 1
    status = bench.handle({"id": 5, "cmd": "status"})[0]
    assert status["config"]["period_cycles"] == 1_250_000 and status["pending"] is None


def test_retune_when_idle_is_refused_and_configure_is_named():
    bench = FakeChipBench()
    (reply,) = bench.handle({"id": 1, "cmd": "retune", "period_us": 20000, "duty": 0.5})
    assert reply["error"] == "not_running" and "idle" in reply["msg"] and "configure" in reply["msg"]
    started(bench, cycles=2)
    bench.run_for(50 * MS)
    (reply,) = bench.handle({"id": 3, "cmd": "retune", "period_us": 20000, "duty": 0.5})
    assert reply["error"] == "not_running"
    assert bench.handle({"id": 4, "cmd": "status"})[0]["config"]["cycles"] == 2


@pytest.mark.parametrize("fields, code, words", [
    ({"period_us": 4999, "duty": 0.5}, "bad_value", ["period_us=4999", "5000..200000"]),
    ({"period_us": 200000.5, "duty": 0.5}, "bad_value", ["period_us=200000.5", "5000..200000"]),
    ({"period_us": 20000, "duty": 0.96}, "bad_value", ["duty=0.96", "0.05..0.95"]),
    ({"period_us": 20000, "duty": "half"}, "bad_value", ["duty='half'", "0.05..0.95"]),
    ({"duty": 0.5}, "bad_value", ["period_us is required", "5000..200000"]),
    ({"period_us": 20000, "duty": 0.5, "cycles": 5}, "bad_request", ["cycles stays as configured"]),
    ({"period_us": 20000, "duty": 0.5, "watchdog_ms": 100}, "bad_request", ["watchdog_ms stays"]),
])
def test_an_invalid_retune_names_the_field_and_range_and_changes_nothing(fields, code, words):
    bench = FakeChipBench()
    started(bench, period_us=10000)
    bench.run_for(5 * MS)
    (reply,) = bench.handle({"id": 3, "cmd": "retune", **fields})
    assert reply["ok"] is False and reply["error"] == code and reply["id"] == 3
    assert all(word in reply["msg"] for word in words), reply["msg"]
    events = bench.run_for(50 * MS)
    assert not [m for m in events if m.get("evt")]
    rises, _ = transitions(bench.edges(DRIVE_PIN), 0)
    assert {b - a for a, b in zip(rises, rises[1:])} == {1_250_000}


def test_retunes_keep_the_watchdog_and_do_not_restart_the_on_time_limit():
    bench = FakeChipBench()
    started(bench, period_us=10000, watchdog_ms=60000, limit_ms=300)
    for number in range(14):
        bench.run_for(20 * MS)
        bench.handle({"id": 3 + number, "cmd": "retune", "period_us": 10000 + 500 * number, "duty": 0.5})
    events = bench.run_for(40 * MS)
    assert [m["reason"] for m in events if m.get("evt") == "stopped"] == ["limit"]

    bench = FakeChipBench()
    started(bench, period_us=10000, watchdog_ms=100)
    bench.run_for(60 * MS)
    bench.handle({"id": 3, "cmd": "retune", "period_us": 12000, "duty": 0.3})
    events = bench.run_for(99 * MS)
    assert not [m for m in events if m.get("evt") == "stopped"]
    events = bench.run_for(4 * MS)
    assert [m["reason"] for m in events if m.get("evt") == "stopped"] == ["watchdog"]
    assert bench.chip.level(DRIVE_PIN) == 0 and bench.chip.level(SYNC_PIN) == 0


def test_a_pair_of_retune_words_split_across_the_pio_look_waits_for_the_next_boundary():
    clock = {"cycle": 0, "step": 0}

    def now():
        t_s = clock["cycle"] / CLOCK_HZ
        clock["cycle"] += clock["step"]
        return t_s

    chip = fake_hw.Chip(now=now)
    with chip.activated():
        output = PulseOutput()
        old, new = plan_drive(10000, 0.5, 0, CLOCK_HZ), plan_drive(7000, 0.25, 0, CLOCK_HZ)
        output.start(old)
        clock["cycle"] = 1000
        (first_rise,), _ = transitions([(round(t * CLOCK_HZ), v) for t, v in chip.trace(DRIVE_PIN)], 1)
        clock["cycle"], clock["step"] = first_rise + old.period_cycles - LOOK_CYCLES - 1, 2
        output.retune(new)
        clock["step"] = 0
        clock["cycle"] += 4 * old.period_cycles
        rises, falls = transitions([(round(t * CLOCK_HZ), v) for t, v in chip.trace(DRIVE_PIN)], 1)
        assert output.switched() == [2]
        output.stop()
    periods = [(b - a, f - a) for a, b, f in zip(rises, rises[1:], falls)]
    assert periods[:4] == [(old.period_cycles, old.high_cycles)] * 2 + [(new.period_cycles, new.high_cycles)] * 2
