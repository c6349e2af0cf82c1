"""Command handling and run supervision of the PWM board, independent of the hardware.

``Controller`` turns request lines into replies and events and supervises a run:
it stops the output when the pulse train is done, when the host has been silent
longer than the watchdog interval, and when a run exceeds the on-time limit, and it
hands retunes to the output one at a time (the newest waiting one wins). The output
object and the millisecond/microsecond tick functions are passed in, so the same code
runs on the board, in the simulated board and under the test interpreter.
"""

from firmware import protocol
from firmware.timing import PERIOD_US_MAX, PERIOD_US_MIN, DUTY_MAX, DUTY_MIN, CYCLES_MAX, plan_drive

FIRMWARE = "capsule-pwm"
VERSION = "1.1.1"
WATCHDOG_MS_DEFAULT = 2000
WATCHDOG_MS_RANGE = (50, 60000)
LIMIT_MS_DEFAULT = 600000
LIMIT_MS_RANGE = (100, 3600000)
RETUNE_FIXED = ("cycles", "watchdog_ms", "limit_ms")


class Controller:
    """State machine ``idle``/``running``/``fault`` behind the JSON-lines protocol.

    ``output`` provides ``start(plan)``, ``stop() -> pulses begun``, ``finished()``,
    ``can_retune()``, ``retune(plan)``, ``switched() -> [first period index, ...]``
    and ``clock_hz``; ``clock`` provides ``ticks_ms()``, ``ticks_us()`` and
    ``ticks_diff(a, b)`` with MicroPython semantics.

    While running, ``plan`` is the setting in effect; ``_handed`` is a retune the
    output holds for its next period boundary, ``_waiting`` the newest retune behind
    it; ``_segment_pulse``/``_segment_cycles`` are the index and start (clock cycles
    after the first rising edge) of the first period of ``plan``.
    """

    def __init__(self, output, clock):
        self.output = output
        self.clock = clock
        self.state = "idle"
        self.plan = None
        self.watchdog_ms = WATCHDOG_MS_DEFAULT
        self.limit_ms = LIMIT_MS_DEFAULT
        self.pulses = 0
        self._handed = None
        self._waiting = None
        self._segment_pulse = 0
        self._segment_cycles = 0
        self._last_rx_ms = clock.ticks_ms()
        self._start_ms = 0
        self._start_us = 0

    def handle(self, line):
        """Replies and events for one received line (bytes, or None if oversized)."""
        self._last_rx_ms = self.clock.ticks_ms()
        try:
            request = protocol.parse_request(line)
            return getattr(self, "_cmd_" + request["cmd"])(request)
        except protocol.ProtocolError as error:
            return [protocol.error_reply(error)]
        except Exception as error:  # any unexpected failure leaves the output low
            return self.fault("internal error: %s" % error)

    def fault(self, msg):
        """Force the output low and enter ``fault``; the messages that report it."""
        was_running = self.state == "running"
        pulses = self.output.stop()
        self.state = "fault"
        self._handed = self._waiting = None
        messages = [{"id": None, "ok": False, "error": "fault", "msg": msg}]
        if was_running:
            self.pulses = pulses
            messages.append(self._stopped("fault"))
        return messages

    def poll(self):
        """Events of the running supervision; call at least every few milliseconds."""
        if self.state != "running":
            return []
        now = self.clock.ticks_ms()
        messages = self._follow_retunes()
        if self.output.finished():
            return messages + self._stop("done")
        if self.clock.ticks_diff(now, self._last_rx_ms) > self.watchdog_ms:
            return messages + self._stop("watchdog")
        if self.clock.ticks_diff(now, self._start_ms) > self.limit_ms:
            return messages + self._stop("limit")
        return messages

    def pulses_so_far(self):
        """Pulses begun in the current or last run."""
        if self.state != "running":
            return self.pulses
        elapsed_us = self.clock.ticks_diff(self.clock.ticks_us(), self._start_us)
        elapsed_cycles = elapsed_us * self.plan.clock_hz // 1000000
        begun = self._segment_pulse + max(0, elapsed_cycles - self._segment_cycles) // self.plan.period_cycles + 1
        return min(begun, self.plan.cycles) if self.plan.cycles else begun

    def _follow_retunes(self):
        """``retuned`` events for the retunes the output took; hands it the waiting one.

        Whether the output is free is asked before its reports are read: the output
        reports a retune before it frees the slot, so a free slot means the report of
        the retune that held it is among those read, and at most one is ever unread.
        """
        free = self.output.can_retune()
        messages = self._switch_events()
        if self._waiting is not None and free:
            self.output.retune(self._waiting)
            self._handed = self._waiting
            self._waiting = None
        return messages

    def _switch_events(self):
        messages = []
        for first in self.output.switched():
            self._segment_cycles += (first - self._segment_pulse) * self.plan.period_cycles
            self._segment_pulse = first
            self.plan = self._handed
            self._handed = None
            messages.append(protocol.event("retuned", cycle=first, start_cycles=self._segment_cycles,
                                           **self._plan_fields(self.plan)))
        return messages

    def _stop(self, reason):
        self.pulses = self.output.stop()
        messages = self._switch_events()
        self.state = "idle"
        self._handed = self._waiting = None
        messages.append(self._stopped(reason))
        return messages

    def _stopped(self, reason):
        return protocol.event("stopped", cycles=self.pulses, reason=reason, t_us=self.clock.ticks_us())

    @staticmethod
    def _plan_fields(plan):
        return {"period_us": plan.period_us, "duty": plan.duty,
                "period_cycles": plan.period_cycles, "high_cycles": plan.high_cycles}

    def _configuration(self):
        if self.plan is None:
            return None
        fields = self._plan_fields(self.plan)
        fields["cycles"] = self.plan.cycles
        fields["watchdog_ms"] = self.watchdog_ms
        fields["limit_ms"] = self.limit_ms
        return fields

    def _pending(self):
        newest = self._waiting if self._waiting is not None else self._handed
        return None if newest is None else self._plan_fields(newest)

    def _cmd_hello(self, request):
        return [protocol.reply(request["id"], firmware=FIRMWARE, version=VERSION,
                               protocol=protocol.PROTOCOL, clock_hz=self.output.clock_hz)]

    def _cmd_ping(self, request):
        return [protocol.reply(request["id"])]

    def _cmd_configure(self, request):
        if self.state == "running":
            raise protocol.ProtocolError("busy", "configure refused while running; stop first, or retune "
                                         "period_us and duty", request["id"])
        period_us = protocol.number_field(request, "period_us", PERIOD_US_MIN, PERIOD_US_MAX)
        duty = protocol.number_field(request, "duty", DUTY_MIN, DUTY_MAX)
        cycles = protocol.number_field(request, "cycles", 0, CYCLES_MAX, integer=True)
        watchdog_ms = protocol.number_field(request, "watchdog_ms", WATCHDOG_MS_RANGE[0], WATCHDOG_MS_RANGE[1],
                                            default=WATCHDOG_MS_DEFAULT, integer=True)
        limit_ms = protocol.number_field(request, "limit_ms", LIMIT_MS_RANGE[0], LIMIT_MS_RANGE[1],
                                         default=LIMIT_MS_DEFAULT, integer=True)
        self.plan = plan_drive(period_us, duty, cycles, self.output.clock_hz)
        self.watchdog_ms = watchdog_ms
        self.limit_ms = limit_ms
        if self.state == "fault":
            self.state = "idle"
        fields = self._configuration()
        return [protocol.reply(request["id"], **fields)]

    def _cmd_start(self, request):
        if self.state == "running":
            raise protocol.ProtocolError("busy", "already running", request["id"])
        if self.state == "fault":
            raise protocol.ProtocolError("fault", "board is in fault; send stop or configure to clear it",
                                         request["id"])
        if self.plan is None:
            raise protocol.ProtocolError("not_configured", "configure before start", request["id"])
        self.pulses = 0
        self._segment_pulse = 0
        self._segment_cycles = 0
        self._start_ms = self.clock.ticks_ms()
        self._start_us = self.clock.ticks_us()
        self.output.start(self.plan)
        self.state = "running"
        return [protocol.event("started", t_us=self._start_us),
                protocol.reply(request["id"], t_us=self._start_us)]

    def _cmd_retune(self, request):
        if self.state != "running":
            raise protocol.ProtocolError("not_running", "retune changes a running drive and the board is %s; "
                                         "use configure" % self.state, request["id"])
        for name in RETUNE_FIXED:
            if name in request:
                raise protocol.ProtocolError("bad_request", "retune takes period_us and duty only; %s stays as "
                                             "configured" % name, request["id"])
        period_us = protocol.number_field(request, "period_us", PERIOD_US_MIN, PERIOD_US_MAX)
        duty = protocol.number_field(request, "duty", DUTY_MIN, DUTY_MAX)
        plan = plan_drive(period_us, duty, self.plan.cycles, self.output.clock_hz)
        self._waiting = plan
        messages = self._follow_retunes()
        messages.append(protocol.reply(request["id"], **self._plan_fields(plan)))
        return messages

    def _cmd_stop(self, request):
        if self.state == "running":
            messages = self._stop("host")
            messages.append(protocol.reply(request["id"], cycles=self.pulses))
            return messages
        self.output.stop()
        self.state = "idle"
        return [protocol.reply(request["id"], cycles=self.pulses)]

    def _cmd_status(self, request):
        return [protocol.reply(request["id"], state=self.state, cycles=self.pulses_so_far(),
                               config=self._configuration(), pending=self._pending())]
