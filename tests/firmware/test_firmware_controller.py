"""The firmware's protocol handling and run supervision, on the fake RP2040 under CPython."""

import json
import time

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware import protocol
from sim_bench.devices import fake_hw
from firmware.controller import Controller
from firmware.pulse_pio import DRIVE_PIN, SYNC_PIN, PulseOutput


def send(controller, request):
    return controller.handle(json.dumps(request).encode())


def configured(chip, clock, **fields):
    controller = Controller(PulseOutput(), clock)
    reply = send(controller, {"id": 1, "cmd": "configure", "period_us": 5000, "duty": 0.5, "cycles": 0, **fields})
    assert reply[0]["ok"], reply
    return controller


def test_output_is_low_at_boot(chip, clock):
    Controller(PulseOutput(), clock)
    assert chip.level(DRIVE_PIN) == 0 and chip.level(SYNC_PIN) == 0


def test_hello_reports_identity_and_clock(chip, clock):
    reply = send(Controller(PulseOutput(), clock), {"id": 7, "cmd": "hello"})[0]
    assert reply == {"id": 7, "ok": True, "firmware": "capsule-pwm", "version": "1.1.1",
                     "protocol": protocol.PROTOCOL, "clock_hz": 125_000_000}


def test_bad_lines_get_error_replies_and_change_nothing(chip, clock):
    controller = configured(chip, clock)
    before = controller._configuration()
    cases = [(b"not json", "bad_json"), (b"\xff\xfe", "bad_json"), (b"[1, 2]", "bad_request"),
             (b'{"cmd": "start"}', "bad_request"), (b'{"id": 2}', "bad_request"),
             (b'{"id": 3, "cmd": "launch"}', "unknown_cmd"), (None, "too_long"),
             (b'{"id": 4, "cmd": "configure", "period_us": 4000, "duty": 0.5, "cycles": 1}', "bad_value"),
             (b'{"id": 5, "cmd": "configure", "period_us": 35000, "duty": 0.99, "cycles": 1}', "bad_value"),
             (b'{"id": 6, "cmd": "configure", "period_us": 35000, "duty": 0.5, "cycles": 1.5}', "bad_value"),
             (b'{"id": 8, "cmd": "configure", "period_us": 35000, "duty": true, "cycles": 1}', "bad_value")]
    for line, code in cases:
        replies = controller.handle(line)
        assert len(replies) == 1 and replies[0]["ok"] is False and replies[0]["error"] == code, (line, replies)
        assert replies[0]["msg"]
    assert controller._configuration() == before and controller.state == "idle"
    assert chip.level(DRIVE_PIN) == 0


def test_oversized_line_is_reported_once_by_the_line_reader():
    reader = protocol.LineReader()
    assert reader.feed(b"x" * 300 + b"\n" + b'{"id": 1}\n') == [None, b'{"id": 1}']


def test_start_without_configure_is_refused(chip, clock):
    reply = send(Controller(PulseOutput(), clock), {"id": 1, "cmd": "start"})[0]
    assert reply["error"] == "not_configured"
    assert chip.level(DRIVE_PIN) == 0


def test_configure_while_running_is_refused(chip, clock):
    controller = configured(chip, clock)
    send(controller, {"id": 2, "cmd": "start"})
    reply = send(controller, {"id": 3, "cmd": "configure", "period_us": 9000, "duty": 0.5, "cycles": 1})[0]
    assert reply["error"] == "busy"
    assert controller.plan.period_cycles == 625_000
    send(controller, {"id": 4, "cmd": "stop"})


def test_host_silence_stops_the_run_with_reason_watchdog(chip, clock):
    controller = configured(chip, clock, watchdog_ms=100)
    send(controller, {"id": 2, "cmd": "start"})
    clock.us += 99_000
    assert controller.poll() == []
    clock.us += 2_000
    (stopped,) = controller.poll()
    assert stopped["evt"] == "stopped" and stopped["reason"] == "watchdog"
    assert controller.state == "idle" and chip.level(DRIVE_PIN) == 0 and chip.level(SYNC_PIN) == 0


def test_run_longer_than_the_on_time_limit_stops_with_reason_limit(chip, clock):
    controller = configured(chip, clock, watchdog_ms=60000, limit_ms=1000)
    send(controller, {"id": 2, "cmd": "start"})
    for _ in range(12):
        clock.us += 100_000
        send(controller, {"id": 3, "cmd": "ping"})
        events = controller.poll()
        if events:
            break
    assert events[0]["reason"] == "limit" and chip.level(DRIVE_PIN) == 0


def test_unexpected_error_forces_output_low_and_fault(chip, clock):
    controller = configured(chip, clock)
    send(controller, {"id": 2, "cmd": "start"})
    controller._cmd_status = lambda request: 1 / 0
    replies = send(controller, {"id": 3, "cmd": "status"})
    assert replies[0]["error"] == "fault" and replies[1]["reason"] == "fault"
    assert controller.state == "fault" and chip.level(DRIVE_PIN) == 0
    assert send(controller, {"id": 4, "cmd": "start"})[0]["error"] == "fault"


def test_hardware_watchdog_resets_a_hung_board_with_the_output_low(chip, clock):
    import machine

    controller = configured(chip, clock)
    machine.WDT(timeout=50)
    send(controller, {"id": 2, "cmd": "start"})
    time.sleep(0.02)
    assert chip.level(SYNC_PIN) == 1
    deadline = time.monotonic() + 5
    while not chip.check_watchdog() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert chip.resets and chip.level(DRIVE_PIN) == 0 and chip.level(SYNC_PIN) == 0


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=10),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=10)
requests = st.fixed_dictionaries({}, optional={
    "id": st.integers() | json_values, "cmd": st.sampled_from(protocol.COMMANDS + ("launch", "")) | json_values,
    "period_us": st.floats(allow_nan=False) | json_values, "duty": st.floats() | json_values,
    "cycles": st.integers() | json_values, "watchdog_ms": st.integers() | json_values})
valid_lines = st.sampled_from([b'{"id": 1, "cmd": "configure", "period_us": 5000, "duty": 0.5, "cycles": 0}',
                               b'{"id": 2, "cmd": "start"}', b'{"id": 3, "cmd": "stop"}'])
lines = st.one_of(st.binary(max_size=300), json_values.map(lambda v: json.dumps(v).encode()),
                  requests.map(lambda r: json.dumps(r).encode()), valid_lines)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(configured_first=st.booleans(), stream=st.lists(lines, max_size=8), split=st.integers(1, 64))
def test_fuzzed_lines_never_crash_and_only_a_valid_start_starts_the_output(clock, configured_first, stream, split):
    if configured_first:
        stream = [b'{"id": 1, "cmd": "configure", "period_us": 5000, "duty": 0.5, "cycles": 0}', *stream]
    chip = fake_hw.Chip()
    with chip.activated():
        check_stream(chip, clock, stream, split)


def check_stream(chip, clock, stream, split):
    controller = Controller(PulseOutput(), clock)
    reader = protocol.LineReader()
    data = b"\n".join(stream) + b"\n"
    valid_starts = 0
    for offset in range(0, len(data), split):
        for line in reader.feed(data[offset:offset + split]):
            try:
                is_start = protocol.parse_request(line)["cmd"] == "start"
            except protocol.ProtocolError:
                is_start = False
            replies = controller.handle(line)
            for message in replies:
                protocol.encode(message)
            valid_starts += is_start and any(m.get("ok") for m in replies if "id" in m)
        controller.poll()
    assert controller.state in ("idle", "fault", "running")
    started = any(level for _, level in chip.trace(SYNC_PIN))
    assert started == bool(valid_starts)
    controller.handle(b'{"id": 0, "cmd": "stop"}')
    assert chip.level(DRIVE_PIN) == 0 and chip.level(SYNC_PIN) == 0
