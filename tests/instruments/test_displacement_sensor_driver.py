"""Displacement sensor drivers against the simulated sensor over a pty, and the Keyence reply parser."""

import threading

import pytest

from rig.instruments.displacement_sensor import (KeyenceLkG, OutOfRange, StreamingDisplacementSensor,
                                                 open_displacement_sensor, parse_keyence_value)
from rig.instruments.errors import CommandRejected, GarbledReply, ReplyTimeout
from sim_bench.devices.displacement_sensor import SimulatedDisplacementSensor
from sim_bench.devices.pty_port import PtyPort


def test_the_stream_is_timed_by_sample_index_and_read_in_metres():
    with SimulatedDisplacementSensor("stream", rate_hz=500, noise_m=0.0) as sim:
        sensor = StreamingDisplacementSensor(sim.path, rate_hz=500)
        try:
            samples = sensor.samples()
            first = [next(samples) for _ in range(200)]
        finally:
            sensor.close()
    assert [t for t, _ in first[:3]] == [0.0, 0.002, 0.004]
    assert all(x == pytest.approx(32.0e-3) for _, x in first)   # stand-off 30 mm + held 2 mm


def test_the_keyence_is_polled_and_follows_the_release():
    with SimulatedDisplacementSensor("keyence-lk-g", noise_m=0.0) as sim:
        sensor = KeyenceLkG(sim.path, rate_hz=200)
        try:
            assert sensor.read() == pytest.approx(32.0e-3)
            sim.release()
            samples = sensor.samples()
            moved = [next(samples) for _ in range(40)]
        finally:
            sensor.close()
    assert min(x for _, x in moved) < 31.0e-3
    assert all(b[0] > a[0] for a, b in zip(moved, moved[1:]))


def test_a_silent_stream_and_a_garbled_line_name_what_happened():
    port = PtyPort()
    try:
        sensor = open_displacement_sensor(port.path, "stream", 1000.0)
        sensor.transport.timeout_s = 0.2
        with pytest.raises(ReplyTimeout, match=r"no reading within 0.2 s \(is it streaming at 1000 Hz"):
            next(sensor.samples())
        samples = sensor.samples()
        threading.Timer(0.05, port.write, [b"0.5\n1.0\n2.0\nabc\n"]).start()
        assert next(samples) == (0.0, 1.0e-3)   # the first line may be a tail: dropped
        assert next(samples) == (0.001, 2.0e-3)
        with pytest.raises(GarbledReply, match=r"line 'abc' is not a number"):
            next(samples)
        sensor.close()
    finally:
        port.close()


@pytest.mark.parametrize("reply, error, text", [
    ("ER,M1,22", CommandRejected, "invalid parameter"), ("M1,+FFFFFFF", OutOfRange, "out of range"),
    ("M1,-FFFFFFF", OutOfRange, "no target"), ("M2,+01.2345", GarbledReply, "is not 'M1,<sign><value>'"),
    ("M1,+01.2x45", GarbledReply, "is not a number"),
])
def test_keyence_replies_that_are_not_a_value(reply, error, text):
    with pytest.raises(error, match=text):
        parse_keyence_value(reply)


def test_keyence_value_is_in_mm():
    assert parse_keyence_value("M1,-00.1234") == pytest.approx(-0.1234e-3)


def test_bad_sensor_settings_name_the_field_and_range():
    with pytest.raises(ValueError, match=r"rate_hz=0 is outside the allowed range 1..100000 Hz"):
        open_displacement_sensor("/dev/null", "stream", 0)
    with pytest.raises(ValueError, match=r"protocol 'laser' is not one of stream, keyence-lk-g"):
        open_displacement_sensor("/dev/null", "laser", 100)
