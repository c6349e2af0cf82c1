# Protocol and timing checks of the firmware, run under the real MicroPython interpreter
# (WebAssembly port) by test_firmware_micropython.py. Prints one line per check and
# "ALL OK <n>" at the end; any failure raises.
import json
import sys

import micropython_hw

micropython_hw.install()

from firmware import protocol
from firmware.controller import Controller
from firmware.pulse_pio import PulseOutput
from firmware.timing import plan_drive
from manual_clock import ManualClock
from retune_scenario import DRIVE_PIN, SYNC_PIN, Xorshift, check_scenario, run_scenario

CLOCK_HZ = 125000000
checks = []


def check(name):
    def register(function):
        checks.append((name, function))
        return function
    return register


class Output:
    clock_hz = CLOCK_HZ

    def __init__(self):
        self.plan = None
        self.started = 0
        self.done = False

    def start(self, plan):
        self.plan = plan
        self.started += 1

    def stop(self):
        was = self.plan
        self.plan = None
        return 0 if was is None else (was.cycles if self.done else 1)

    def finished(self):
        return self.plan is not None and self.done

    def can_retune(self):
        return False

    def switched(self):
        return []


class HwBench:
    """The controller and the real pulse output on ``micropython_hw``'s cycle clock."""

    clock_hz = micropython_hw.CLOCK_HZ

    def __init__(self):
        micropython_hw.reset()
        self.controller = Controller(PulseOutput(), micropython_hw.Clock())

    @property
    def cycle(self):
        return micropython_hw.chip.cycle

    def handle(self, request):
        return send(self.controller, request)

    def poll(self):
        return self.controller.poll()

    def advance_to(self, cycle):
        micropython_hw.advance_to(cycle)

    def edges(self, pin):
        return micropython_hw.edges(pin)


def send(controller, request):
    return controller.handle(json.dumps(request).encode())


def replies_of(messages):
    return [m for m in messages if "id" in m]


@check("period error over 20-80 ms")
def period_error():
    worst = 0.0
    period = 20000.0
    while period <= 80000.0:
        plan = plan_drive(period, 0.8, 1, CLOCK_HZ)
        worst = max(worst, abs(plan.period_us - period))
        period += 7.123
    assert worst <= 1.0, worst
    print("worst period error us", worst)


@check("35 ms 0.8 is exact in cycles")
def exact_plan():
    plan = plan_drive(35000.0, 0.8, 100, CLOCK_HZ)
    assert (plan.period_cycles, plan.high_cycles) == (4375000, 3500000)
    assert plan.program_words() == (99, 3499998, 874989)


@check("out-of-range drive refused")
def refused():
    for args in ((4999.0, 0.5, 1), (200001.0, 0.5, 1), (35000.0, 0.01, 1), (35000.0, 0.5, -1)):
        try:
            plan_drive(args[0], args[1], args[2], CLOCK_HZ)
        except ValueError:
            continue
        raise AssertionError(args)


@check("hello and configure replies")
def hello_configure():
    controller = Controller(Output(), ManualClock())
    hello = send(controller, {"id": 1, "cmd": "hello"})[0]
    assert hello["ok"] and hello["protocol"] == protocol.PROTOCOL and hello["clock_hz"] == CLOCK_HZ
    reply = send(controller, {"id": 2, "cmd": "configure", "period_us": 35000, "duty": 0.8, "cycles": 100})[0]
    assert reply["ok"] and reply["period_cycles"] == 4375000 and reply["high_cycles"] == 3500000
    assert abs(reply["duty"] - 0.8) < 1e-9


@check("malformed lines are refused and change nothing")
def malformed():
    output = Output()
    controller = Controller(output, ManualClock())
    for line, code in ((b"garbage", "bad_json"), (b"\xff\xfe", "bad_json"), (b"[1]", "bad_request"),
                       (b'{"id": 1, "cmd": "fly"}', "unknown_cmd"), (None, "too_long"),
                       (b'{"id": 2, "cmd": "start"}', "not_configured"),
                       (b'{"id": 3, "cmd": "configure", "period_us": 1, "duty": 0.5, "cycles": 1}', "bad_value")):
        (reply,) = controller.handle(line)
        assert reply["ok"] is False and reply["error"] == code, (line, reply)
        protocol.encode(reply)
    assert output.started == 0 and controller.plan is None and controller.state == "idle"


@check("line reader splits and limits lines")
def line_reader():
    reader = protocol.LineReader()
    assert reader.feed(b'{"a"') == []
    assert reader.feed(b': 1}\n' + b"x" * 300 + b"\nok\r\n") == [b'{"a": 1}', None, b"ok\r"]


@check("start, done and stop events")
def run_cycle():
    output, clock = Output(), ManualClock()
    controller = Controller(output, clock)
    send(controller, {"id": 1, "cmd": "configure", "period_us": 5000, "duty": 0.5, "cycles": 3})
    messages = send(controller, {"id": 2, "cmd": "start"})
    assert messages[0]["evt"] == "started" and replies_of(messages)[0]["ok"] and output.started == 1
    assert send(controller, {"id": 3, "cmd": "status"})[0]["state"] == "running"
    output.done = True
    (stopped,) = controller.poll()
    assert stopped["evt"] == "stopped" and stopped["reason"] == "done" and stopped["cycles"] == 3
    assert send(controller, {"id": 4, "cmd": "status"})[0]["state"] == "idle"


@check("host silence stops the run (watchdog)")
def watchdog():
    output, clock = Output(), ManualClock()
    controller = Controller(output, clock)
    send(controller, {"id": 1, "cmd": "configure", "period_us": 5000, "duty": 0.5, "cycles": 0, "watchdog_ms": 200})
    send(controller, {"id": 2, "cmd": "start"})
    clock.us += 150000
    send(controller, {"id": 3, "cmd": "ping"})
    clock.us += 150000
    assert controller.poll() == []
    clock.us += 60000
    (stopped,) = controller.poll()
    assert stopped["reason"] == "watchdog" and output.plan is None


@check("on-time limit stops the run")
def limit():
    output, clock = Output(), ManualClock()
    controller = Controller(output, clock)
    send(controller, {"id": 1, "cmd": "configure", "period_us": 5000, "duty": 0.5, "cycles": 0,
                      "watchdog_ms": 60000, "limit_ms": 500})
    send(controller, {"id": 2, "cmd": "start"})
    clock.us += 501000
    (stopped,) = controller.poll()
    assert stopped["reason"] == "limit" and output.plan is None


@check("host stop")
def host_stop():
    output, clock = Output(), ManualClock()
    controller = Controller(output, clock)
    send(controller, {"id": 1, "cmd": "configure", "period_us": 5000, "duty": 0.5, "cycles": 0})
    send(controller, {"id": 2, "cmd": "start"})
    messages = send(controller, {"id": 3, "cmd": "stop"})
    assert messages[0]["reason"] == "host" and replies_of(messages)[0]["ok"] and output.plan is None


@check("retunes at random moments give whole periods of each setting, sync spanning them")
def retunes_at_random_moments():
    retunes = 0
    for seed in range(24):
        bench = HwBench()
        record = run_scenario(bench, Xorshift(seed))
        check_scenario(record, bench.edges(DRIVE_PIN), bench.edges(SYNC_PIN))
        retunes += len(record.requests)
    assert retunes > 100, retunes
    print("retunes checked", retunes)


@check("retune refused when idle, out of range or with a fixed field")
def retune_refused():
    bench = HwBench()
    (reply,) = bench.handle({"id": 1, "cmd": "retune", "period_us": 20000, "duty": 0.5})
    assert reply["error"] == "not_running" and "configure" in reply["msg"], reply
    bench.handle({"id": 2, "cmd": "configure", "period_us": 20000, "duty": 0.5, "cycles": 0})
    bench.handle({"id": 3, "cmd": "start"})
    for fields, code, word in (({"period_us": 4000, "duty": 0.5}, "bad_value", "period_us=4000"),
                               ({"period_us": 20000, "duty": 0.99}, "bad_value", "0.05..0.95"),
                               ({"period_us": 20000, "duty": 0.5, "limit_ms": 100}, "bad_request", "limit_ms")):
        request = {"id": 4, "cmd": "retune"}
        request.update(fields)
        (reply,) = bench.handle(request)
        assert reply["error"] == code and word in reply["msg"], reply
    status = bench.handle({"id": 5, "cmd": "status"})[0]
    assert status["pending"] is None and status["config"]["period_cycles"] == 2500000, status


for name, function in checks:
    function()
    print("CHECK", name, "ok")
print("ALL OK", len(checks), sys.implementation.name)
