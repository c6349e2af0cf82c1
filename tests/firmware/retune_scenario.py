"""Retunes at random moments and the check of what the pins did, for the firmware under
CPython (fake RP2040) and under the WebAssembly MicroPython (``micropython_hw``).

A *bench* runs the real controller and pulse output on a chip clock counted in system
clock cycles: ``handle(request) -> messages``, ``poll() -> messages``,
``advance_to(cycle)``, ``cycle`` (now), ``edges(pin) -> [(cycle, level), ...]`` and
``clock_hz``. ``run_scenario`` configures a random drive (a finite train or until
stopped), starts it, sends 3 to 8 retunes at random moments (some within one period,
so that one waits and a newer one replaces it) while polling every 2 ms as the board's
loop does, and lets the train end or stops it. ``check_scenario`` then asserts, in
whole cycles, that every period is exactly the period and high time of the setting
in effect, that settings change only where the ``retuned`` events say, in request
order, that a retune sent while none is pending starts at the first period boundary
the PIO reaches after it, that the newest retune is in effect at the end, and that the
sync output is high from the first rising edge to the end of the last period.
"""

MASK = 0xFFFFFFFF
DRIVE_PIN = 16
SYNC_PIN = 17
LOOK_CYCLES = 8
POLLS_PER_S = 500
PERIOD_US_RANGE = (5000, 31000)


class Xorshift:
    """A small deterministic random source (the same on both interpreters)."""

    def __init__(self, seed):
        self.state = (seed * 2654435761 + 1) & MASK or 1

    def next(self):
        x = self.state
        x ^= (x << 13) & MASK
        x ^= x >> 17
        x ^= (x << 5) & MASK
        self.state = x
        return x

    def below(self, n):
        return self.next() % n

    def uniform(self, low, high):
        return low + (high - low) * (self.next() / MASK)


def random_setting(rng):
    """A random (period_us, duty) inside the board's range, period up to 31 ms."""
    period_us = PERIOD_US_RANGE[0] + rng.below(PERIOD_US_RANGE[1] - PERIOD_US_RANGE[0]) + rng.below(1000) / 1000
    return period_us, round(rng.uniform(0.05, 0.95), 4)


class Record:
    """What a scenario did: ``log`` holds ``(cycle, message)`` of every reply and event,
    ``requests`` ``(cycle, (period_cycles, high_cycles), pending_before)`` per retune."""

    def __init__(self, cycles):
        self.cycles = cycles
        self.log = []
        self.requests = []
        self.start = None
        self.stop = None
        self.initial = None


class _Loop:
    """The board's main loop on a bench: polls every 2 ms, noting every message."""

    def __init__(self, bench, record):
        self.bench = bench
        self.record = record
        self.poll_cycles = bench.clock_hz // POLLS_PER_S
        self.next_poll = bench.cycle + self.poll_cycles

    def note(self, messages):
        for message in messages:
            self.record.log.append((self.bench.cycle, message))
        return messages

    def send(self, request):
        return self.note(self.bench.handle(request))

    def run_until(self, cycle):
        while self.next_poll <= cycle:
            self.bench.advance_to(self.next_poll)
            self.note(self.bench.poll())
            self.next_poll += self.poll_cycles
        self.bench.advance_to(cycle)


def run_scenario(bench, rng):
    """Drive ``bench`` through one random scenario; returns its ``Record``."""
    finite = rng.below(2) == 0
    record = Record(10 + rng.below(30) if finite else 0)
    loop = _Loop(bench, record)
    min_period = bench.clock_hz * PERIOD_US_RANGE[0] // 1000000
    period_us, duty = random_setting(rng)
    (reply,) = loop.send({"id": 1, "cmd": "configure", "period_us": period_us, "duty": duty,
                          "cycles": record.cycles, "watchdog_ms": 60000, "limit_ms": 3600000})
    assert reply["ok"], reply
    record.initial = (reply["period_cycles"], reply["high_cycles"])
    loop.run_until(bench.cycle + rng.below(loop.poll_cycles))
    record.start = bench.cycle
    assert loop.send({"id": 2, "cmd": "start"})[-1]["ok"]
    horizon = record.cycles * min_period // 2 if finite else bench.clock_hz * 3 // 10
    moments = []
    for _ in range(3 + rng.below(6)):
        if moments and rng.below(3) == 0:
            moments.append(moments[-1] + rng.below(min_period // 5))
        else:
            moments.append(record.start + rng.below(horizon))
    moments.sort()
    for number, moment in enumerate(moments):
        loop.run_until(moment)
        period_us, duty = random_setting(rng)
        messages = loop.send({"id": 10 + number, "cmd": "retune", "period_us": period_us, "duty": duty})
        reply = messages[-1]
        assert reply["ok"] and reply["id"] == 10 + number, messages
        pending = bool(record.requests) and not applied(record, len(record.requests) - 1)
        record.requests.append((moment, (reply["period_cycles"], reply["high_cycles"]), pending))
    if finite:
        end = bench.cycle + record.cycles * bench.clock_hz * PERIOD_US_RANGE[1] // 1000000
        while not stopped(record) and bench.cycle < end:
            loop.run_until(loop.next_poll)
        assert stopped(record), "the finite train did not end"
    else:
        loop.run_until(bench.cycle + bench.clock_hz // 10 + rng.below(loop.poll_cycles))
        record.stop = bench.cycle
        loop.send({"id": 99, "cmd": "stop"})
    return record


def events(record, name):
    return [(cycle, message) for cycle, message in record.log if message.get("evt") == name]


def stopped(record):
    return bool(events(record, "stopped"))


def applied(record, index):
    """True once request ``index`` has a ``retuned`` event with its values."""
    return any(event_setting(message) == record.requests[index][1] for _, message in events(record, "retuned"))


def event_setting(message):
    return message["period_cycles"], message["high_cycles"]


def transitions(trace, start):
    """Rising and falling edges of a ``(cycle, level)`` trace at or after ``start``."""
    rises = [cycle for cycle, level in trace if level and cycle >= start]
    falls = [cycle for cycle, level in trace if not level and cycle >= start]
    return rises, falls


def check_scenario(record, drive_trace, sync_trace):
    """Raise ``AssertionError`` naming the first way the pins broke the retune contract."""
    rises, falls = transitions(drive_trace, record.start)
    sync_rises, sync_falls = transitions(sync_trace, record.start)
    stops = events(record, "stopped")
    assert len(stops) == 1, stops
    stop_event = stops[0][1]
    assert stop_event["cycles"] == len(rises), (stop_event, len(rises))
    retuned = [message for _, message in events(record, "retuned")]
    settings = [record.initial] + [event_setting(m) for m in retuned]
    firsts = [0] + [m["cycle"] for m in retuned]
    assert firsts == sorted(firsts) and len(set(firsts)) == len(firsts), firsts

    def setting_of(period):
        index = 0
        while index + 1 < len(firsts) and firsts[index + 1] <= period:
            index += 1
        return settings[index]

    end = sync_falls[0]
    assert sync_rises == [rises[0]] and len(sync_falls) == 1, (sync_rises, sync_falls, rises[:1])
    if record.cycles:
        assert stop_event["reason"] == "done" and len(rises) == record.cycles, (stop_event, len(rises))
        period, high = setting_of(len(rises) - 1)
        assert end - rises[-1] == period and falls[-1] - rises[-1] == high, "last period not whole"
    else:
        assert stop_event["reason"] == "host" and end == record.stop, (stop_event, end, record.stop)
    for index in range(len(rises) - 1):
        measured = (rises[index + 1] - rises[index], falls[index] - rises[index])
        assert measured == setting_of(index), "period %d: %r, setting %r" % (index, measured, setting_of(index))
    for message in retuned:
        assert message["start_cycles"] == rises[message["cycle"]] - rises[0], message
    order = [-1]
    for setting in settings[1:]:
        later = [i for i, request in enumerate(record.requests) if request[1] == setting and i > order[-1]]
        assert later, "setting %r is not a later request than the one before it" % (setting,)
        order.append(later[0])
    assert settings[-1] == record.requests[-1][1], "the newest retune is not in effect at the end"
    for moment, setting, pending in record.requests:
        if setting not in settings:
            continue
        first = firsts[settings.index(setting)]
        assert rises[first] - LOOK_CYCLES >= moment, "retune at %d took effect before it was sent" % moment
        if not pending:
            boundary = [k for k in range(1, len(rises)) if rises[k] - LOOK_CYCLES >= moment][0]
            assert first == boundary, "retune at cycle %d started at period %d, not %d" % (moment, first, boundary)
