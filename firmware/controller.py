"""Command handling and run supervision of the PWM board, independent of the hardware.

``Controller`` turns request lines into replies and events and supervises a run:
it stops the output when the pulse train is done, when the host has been silent
longer than the watchdog interval, and when a run exceeds the on-time limit. The
output object and the millisecond/microsecond tick functions are passed in, so the
same code runs on the board, in the simulated board and under the test interpreter.
"""

from firmware import protocol
from firmware.timing import PERIOD_US_MAX, PERIOD_US_MIN, DUTY_MAX, DUTY_MIN, CYCLES_MAX, plan_drive

FIRMWARE = "capsule-pwm"
VERSION = "1.0.0"
WATCHDOG_MS_DEFAULT = 2000
WATCHDOG_MS_RANGE = (50, 60000)
LIMIT_MS_DEFAULT = 600000
LIMIT_MS_RANGE = (100, 3600000)


class Controller:
    """State machine ``idle``/``running``/``fault`` behind the JSON-lines protocol.

    ``output`` provides ``start(plan)``, ``stop() -> pulses begun``, ``finished()``
    and ``clock_hz``; ``clock`` provides ``ticks_ms()``, ``ticks_us()`` and
    ``ticks_diff(a, b)`` with MicroPython semantics.
    """

    def __init__(self, output, clock):
        self.output = output
        self.clock = clock
        self.state = "idle"
        self.plan = None
        self.watchdog_ms = WATCHDOG_MS_DEFAULT
        self.limit_ms = LIMIT_MS_DEFAULT
        self.pulses = 0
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
        if self.output.finished():
            return [self._stop("done")]
        if self.clock.ticks_diff(now, self._last_rx_ms) > self.watchdog_ms:
            return [self._stop("watchdog")]
        if self.clock.ticks_diff(now, self._start_ms) > self.limit_ms:
            return [self._stop("limit")]
        return []

    def pulses_so_far(self):
        """Pulses begun in the current or last run."""
        if self.state != "running":
            return self.pulses
        elapsed_us = self.clock.ticks_diff(self.clock.ticks_us(), self._start_us)
        begun = elapsed_us * self.plan.clock_hz // (1000000 * self.plan.period_cycles) + 1
        return min(begun, self.plan.cycles) if self.plan.cycles else begun

    def _stop(self, reason):
        self.pulses = self.output.stop()
        self.state = "idle"
        return self._stopped(reason)

    def _stopped(self, reason):
        return protocol.event("stopped", cycles=self.pulses, reason=reason, t_us=self.clock.ticks_us())

    def _configuration(self):
        if self.plan is None:
            return None
        return {
            "period_us": self.plan.period_us,
            "duty": self.plan.duty,
            "cycles": self.plan.cycles,
            "period_cycles": self.plan.period_cycles,
            "high_cycles": self.plan.high_cycles,
            "watchdog_ms": self.watchdog_ms,
            "limit_ms": self.limit_ms,
        }

    def _cmd_hello(self, request):
        return [protocol.reply(request["id"], firmware=FIRMWARE, version=VERSION,
                               protocol=protocol.PROTOCOL, clock_hz=self.output.clock_hz)]

    def _cmd_ping(self, request):
        return [protocol.reply(request["id"])]

    def _cmd_configure(self, request):
        if self.state == "running":
            raise protocol.ProtocolError("busy", "configure refused while running; stop first", request["id"])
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
        self._start_ms = self.clock.ticks_ms()
        self._start_us = self.clock.ticks_us()
        self.output.start(self.plan)
        self.state = "running"
        return [protocol.event("started", t_us=self._start_us),
                protocol.reply(request["id"], t_us=self._start_us)]

    def _cmd_stop(self, request):
        if self.state == "running":
            stopped = self._stop("host")
            return [stopped, protocol.reply(request["id"], cycles=self.pulses)]
        self.output.stop()
        self.state = "idle"
        return [protocol.reply(request["id"], cycles=self.pulses)]

    def _cmd_status(self, request):
        return [protocol.reply(request["id"], state=self.state, cycles=self.pulses_so_far(),
                               config=self._configuration())]
