"""retune on the SCPI function generators against the simulated instrument: a continuous run
is retuned with the output left on (frequency, then duty, not on a period boundary), a
burst is refused naming why, and nothing is sent for a refused retune."""

import time

import pytest

from rig.instruments.errors import CommandRejected, SettingOutOfRange, Unsupported
from rig.instruments.function_generator import DIALECTS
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


def test_a_continuous_run_is_retuned_with_the_output_on(generator):
    with open_pwm_source(generator.dialect, generator.url) as source:
        source.configure(20e-3, 0.5, 0)
        source.start()
        wait_for(lambda: generator.runs()[-1].cycles_done >= 2)
        assert source.retune(12.5e-3, 0.3) == pytest.approx((12.5e-3, 0.3), rel=1e-9)
        assert generator.output_on() and len(generator.runs()) == 1
        status = source.status()
        assert (status.state, status.period_s, status.duty) == ("running", pytest.approx(12.5e-3), 0.3)
        source.stop()
    (run,) = generator.runs()
    assert [(period, duty) for _, period, duty in run.changes] == [(pytest.approx(12.5e-3), 0.5),
                                                                   (pytest.approx(12.5e-3), 0.3)]
    assert run.t_start_s < run.changes[0][0] < run.changes[1][0] < run.t_stop_s
    (retuned,) = [e for e in source.events if e.kind == "retuned"]
    assert (retuned.period_s, retuned.duty, retuned.cycles) == (pytest.approx(12.5e-3), 0.3, None)


def test_a_burst_is_not_retuned_and_still_ends_after_its_cycles(generator):
    with open_pwm_source(generator.dialect, generator.url) as source:
        source.configure(20e-3, 0.5, 10)
        source.start()
        with pytest.raises(Unsupported, match=r"cannot retune a burst of 10 cycles.*cycles=0"):
            source.retune(12.5e-3, 0.3)
        wait_for(lambda: source.status().state == "idle")
    (run,) = generator.runs()
    assert run.changes == () and run.cycles_done == 10
    assert [(e.kind, e.cycles, e.reason) for e in source.events] == [("started", None, None), ("stopped", 10, "done")]


def test_retune_with_the_output_off_or_out_of_range_is_refused_before_sending(generator):
    with open_pwm_source(generator.dialect, generator.url) as source:
        source.configure(20e-3, 0.5, 0)
        with pytest.raises(CommandRejected, match="output is off; use configure") as refused:
            source.retune(12.5e-3, 0.3)
        assert refused.value.code == "not_running"
        source.start()
        with pytest.raises(SettingOutOfRange, match=r"period_s=0.25 .*0.005..0.2 s"):
            source.retune(0.25, 0.3)
        assert source.status().period_s == pytest.approx(20e-3)
    assert generator.runs()[-1].changes == ()
