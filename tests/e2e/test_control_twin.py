"""Closed-loop control on the digital twin, end to end: the board's firmware retuned over
its pty, the twin camera filmed and tracked live, the twin's own truth as the judge."""

import numpy as np
import pytest

from rig.checks.live_control import latencies, run, second_means, stop_latency, truth

CAMERA = {"fps": 60.0, "width": 640, "height": 360, "px_per_mm": 5.0}


def run_on_twin(tmp_path, control: dict, world: dict | None = None, occlusions=()):
    status, recording, _, _ = run(tmp_path / "data", CAMERA, control, world, occlusions)
    return status, recording


@pytest.mark.slow
def test_velocity_hold_through_a_friction_step(tmp_path):
    status, recording = run_on_twin(tmp_path, {"mode": "velocity", "target_mm_s": 2.5, "duration_s": 8.0},
                                    world={"friction_step_time_s": 4.0, "friction_step_factor": 1.15})
    assert status.state == "completed", status.message
    means = second_means(recording, 2.0, 8.0)
    assert abs(np.mean(means) - 2.5) <= 0.25, means     # each 1 s mean within ±10 %: rig.checks.live_control
    commands = recording.on("/control/command")
    assert commands and all(0.3 <= c["duty"] <= 0.9 for c in commands)
    frame, in_rig = latencies(recording)
    assert len(frame) == len(commands) and np.all(frame >= 0.0) and in_rig.size and np.all(in_rig >= 0.0)


@pytest.mark.slow
def test_move_8_mm_and_stop(tmp_path):
    status, recording = run_on_twin(tmp_path, {"mode": "position", "target_mm": 8.0, "timeout_s": 12.0})
    assert status.state == "completed", status.message
    (stop,) = recording.on("/control/stop")
    assert stop["reason"] == "arrived"
    t, x = truth(recording)
    assert x[-1] - x[0] == pytest.approx(8.0, abs=0.5)


@pytest.mark.slow
def test_an_occluded_capsule_stops_the_drive_and_switches_the_supply_off(tmp_path):
    status, recording = run_on_twin(tmp_path, {"mode": "velocity", "target_mm_s": 2.5, "duration_s": 8.0},
                                    occlusions=[(2.5, 8.0)])
    assert status.state == "aborted" and "tracker lost the capsule" in status.message
    (stop,) = recording.on("/control/stop")
    assert stop["reason"] == "lost" and 0 < stop_latency(recording) < 2.0     # within 100 ms: rig.checks.live_control
    (power,) = [p for p in recording.on("/rig/power") if "controlled run stopped" in p["reason"]]
    assert power["pwm_stopped"] and power["supply_output_off"]
