"""The SCPI function-generator dialects against the simulated instrument."""

import time

import pytest

from rig.instruments.errors import GarbledReply, ReplyTimeout, SettingOutOfRange, VersionMismatch
from rig.instruments.function_generator import DIALECTS, Keysight33500B
from rig.instruments.pwm_source import PwmSource
from rig.instruments.pwm_sources import open_pwm_source
from sim_bench.devices.function_generator import SimulatedFunctionGenerator


@pytest.fixture(params=sorted(DIALECTS))
def generator(request):
    with SimulatedFunctionGenerator(request.param) as simulated:
        yield simulated


def wait_for(condition, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.01)


def test_burst_of_exactly_n_cycles_then_idle_low(generator):
    with open_pwm_source(generator.dialect, generator.url, high_V=5.0) as source:
        assert isinstance(source, PwmSource)
        period_s, duty = source.configure(26.839e-3, 0.8, 4)
        assert period_s == pytest.approx(26.839e-3, rel=1e-7) and duty == 0.8
        source.start()
        wait_for(lambda: source.status().state == "idle")
        assert [(e.kind, e.cycles, e.reason) for e in source.events] == [
            ("started", None, None), ("stopped", 4, "done")]
    (run,) = generator.runs()
    assert (run.burst_cycles, run.cycles_done, run.high_V, run.low_V) == (4, 4, 5.0, 0.0)
    assert run.period_s == period_s and run.duty == duty
    assert run.t_stop_s == pytest.approx(run.t_start_s + 4 * period_s)
    assert not generator.output_on()


def test_continuous_run_until_stopped(generator):
    with open_pwm_source(generator.dialect, generator.url) as source:
        source.configure(20e-3, 0.5, 0)
        source.start()
        time.sleep(0.1)
        assert source.status().state == "running" and generator.output_on()
        source.stop()
        assert source.events[-1].reason == "host"
    (run,) = generator.runs()
    assert run.burst_cycles is None and run.t_stop_s is not None and run.cycles_done >= 5
    assert not generator.output_on()


def test_serial_transport_works_too(generator):
    with open_pwm_source(generator.dialect, generator.path) as source:
        assert source.configure(50e-3, 0.25, 2) == pytest.approx((50e-3, 0.25))


def test_exception_in_host_code_switches_the_output_off(generator):
    with pytest.raises(RuntimeError):
        with open_pwm_source(generator.dialect, generator.url) as source:
            source.configure(20e-3, 0.5, 0)
            source.start()
            raise RuntimeError("analysis crashed")
    assert not generator.output_on() and generator.runs()[-1].t_stop_s is not None


def test_a_read_back_garbled_once_is_asked_again_and_the_setting_kept(generator):
    with open_pwm_source(generator.dialect, generator.url) as source:
        source.configure(20e-3, 0.5, 0)
        generator.faults.garble_replies = 1
        source.configure(25e-3, 0.4, 0)
        source.start()
        assert generator.output_on()
        source.stop()


def test_a_reply_garbled_twice_raises_and_switches_the_output_off(generator):
    with open_pwm_source(generator.dialect, generator.url) as source:
        source.configure(20e-3, 0.5, 0)
        source.start()
        generator.faults.garble_replies = 2
        with pytest.raises(GarbledReply):
            source.stop()
        assert not generator.output_on()


def test_replies_missing_twice_time_out(generator):
    with open_pwm_source(generator.dialect, generator.url, timeout_s=0.2) as source:
        generator.faults.drop_replies = 2
        with pytest.raises(ReplyTimeout):
            source.configure(20e-3, 0.5, 3)


def test_wrong_instrument_is_refused():
    with SimulatedFunctionGenerator("rigol-dg1000z") as generator:
        with pytest.raises(VersionMismatch, match="Rigol"):
            Keysight33500B(generator.url)


def test_invalid_levels_are_refused_naming_the_field():
    with pytest.raises(SettingOutOfRange, match="high_V=12"):
        Keysight33500B("socket://127.0.0.1:9", high_V=12)
