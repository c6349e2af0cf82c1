"""``calibrate damping --acquire`` end to end on the simulated displacement sensor over a real pty."""

import json
import threading
import time

import pytest

from rig.cli import main
from sim_bench.devices.displacement_sensor import SimulatedDisplacementSensor
from sim_bench.params import ModelParams


class ReleasingOperator:
    """Holds the block, then lets it go a moment after being told to: a streaming sensor's
    samples wait in the port for the host, a polled one is read only while the host polls,
    so there the block goes once the host has polled the still block for a third of a second."""

    def __init__(self, sensor):
        self.sensor = sensor

    def __call__(self, prompt: str) -> str:
        assert "hold it still" in prompt
        if self.sensor.protocol == "stream":
            self.sensor.release(after_s=0.5)
            return ""
        start, wanted = self.sensor.polls, round(self.sensor.rate_hz / 3)

        def once_polled() -> None:
            deadline = time.monotonic() + 60
            while self.sensor.polls < start + wanted and time.monotonic() < deadline:
                time.sleep(0.01)
            self.sensor.release(after_s=0.1)

        threading.Thread(target=once_polled, daemon=True).start()
        return ""


@pytest.mark.parametrize("protocol, rate_hz, mass_g", [("stream", 1000, 5), ("keyence-lk-g", 300, 20)])
def test_damping_acquisition_recovers_the_twins_c(tmp_path, monkeypatch, capsys, protocol, rate_hz, mass_g):
    """A streamed sample is timed by its index, so c's interval holds; a polled one by the
    host's clock, whose jitter on a loaded machine (and the simulated controller's own
    scheduling) is not in the fit's budget: there c must come within 1 %. The polled block
    is heavier, so that its decay (9 s) outlasts a host that stops polling for a second or two."""
    with SimulatedDisplacementSensor(protocol, rate_hz=rate_hz, mass_kg=mass_g * 1e-3, seed=2) as sensor:
        monkeypatch.setattr("builtins.input", ReleasingOperator(sensor))
        csv_path = tmp_path / "free.csv"
        status = main(["calibrate", "damping", "--acquire", str(csv_path), "--sensor", sensor.path,
                       "--sensor-protocol", protocol, "--rate-hz", str(rate_hz), "--mass-g", str(mass_g), "--json"])
    assert status == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "decayed: peak-to-peak" in out
    result = json.loads(out.splitlines()[-1])
    low, high = result["interval95"]
    assert result["name"] == "c"
    if protocol == "stream":
        assert low <= ModelParams().c <= high
    else:
        assert result["value"] == pytest.approx(ModelParams().c, rel=0.01)
    assert "# end: decayed" in csv_path.read_text()
    assert main(["calibrate", "damping", "--resume", str(csv_path), "--sensor", "/dev/null", "--mass-g", str(mass_g)]) == 0
    assert "the record is complete" in capsys.readouterr().out


def test_a_cut_short_free_vibration_is_not_continued(tmp_path, capsys):
    csv_path = tmp_path / "free.csv"
    csv_path.write_text('# plan: {}\ntime_s,displacement_mm\n0,32\n0.001,31.99\n')
    assert main(["calibrate", "damping", "--resume", str(csv_path), "--sensor", "/dev/null", "--mass-g", "5"]) == 2
    assert "cut short at t = 0.001 s" in capsys.readouterr().err
