"""The controllers against a stepping capsule: model V_avg times a friction factor, one period late, filmed at 60 fps."""

import math

import numpy as np
import pytest

from tests.control.plant import SteppingCapsule, run, window_speeds
from rig.control import Command, FeedforwardTable, ForceTrim, Gains, Guard, PositionController, Stop, VelocityController

U = np.linspace(0.3, 0.9, 41)
TARGET = 2.5e-3


def falling_table():
    """V_avg falling with duty from 4 to 1 mm/s (the model's high-duty branch)."""
    return FeedforwardTable("duty", 0.035, 6.8e-3, U, 4e-3 - 3e-3 * (U - 0.3) / 0.6, np.full(U.size, 0.011))


def commands(decisions):
    return [d for d in decisions if isinstance(d, Command)]


@pytest.mark.parametrize("gain", [0.8, 1.0, 1.4, 2.0])
def test_speed_is_held_through_a_friction_step_whatever_the_model_misses(gain):
    table = falling_table()
    controller = VelocityController(TARGET, table)
    plant = SteppingCapsule(table, controller.command, lambda t, x: gain * (0.88 if t >= 4.0 else 1.0))
    times, truth, decisions, states = run(controller, plant, 8.0)
    speeds = window_speeds(times, truth, 2.0, 8.0)
    assert np.all(np.abs(speeds / TARGET - 1.0) < 0.05)
    assert controller.stopped is None
    assert states[-1]["measured_m_s"] == pytest.approx(TARGET, rel=0.03)
    assert states[-1]["integral_m_s"] == pytest.approx(TARGET / (gain * 0.88) - TARGET, rel=0.15, abs=5e-5)


def test_one_decision_per_drive_period_each_inside_the_box():
    table = falling_table()
    controller = VelocityController(TARGET, table)
    plant = SteppingCapsule(table, controller.command)
    _, _, decisions, _ = run(controller, plant, 4.0)
    issued = commands(decisions)
    assert len(issued) == pytest.approx(4.0 / 0.035, rel=0.1)
    assert all(0.3 <= c.duty <= 0.9 and c.period_s == 0.035 and c.force_N == 6.8e-3 for c in issued)


def test_a_rising_table_and_period_actuation_are_steered_the_same_way():
    periods = np.linspace(0.02, 0.05, 31)
    table = FeedforwardTable("period", 0.8, 6.8e-3, periods, 1e-3 + 4e-3 * (periods - 0.02) / 0.03)
    controller = VelocityController(TARGET, table)
    plant = SteppingCapsule(table, controller.command, lambda t, x: 1.2)
    times, truth, decisions, _ = run(controller, plant, 6.0)
    assert np.all(np.abs(window_speeds(times, truth, 3.0, 6.0) / TARGET - 1.0) < 0.05)
    assert all(0.02 <= c.period_s <= 0.05 and c.duty == 0.8 for c in commands(decisions))


def test_an_unreachable_speed_saturates_without_windup_and_the_deviation_guard_stops_it():
    table = falling_table()
    controller = VelocityController(TARGET, table, guard=Guard(deviation_m_s=1e-3, deviation_s=1.0))
    plant = SteppingCapsule(table, controller.command, lambda t, x: 0.3 if t >= 2.0 else 1.0)
    times, _, decisions, states = run(controller, plant, 10.0)
    stop = next(d for d in decisions if isinstance(d, Stop))
    assert not stop.done and "speed off target" in stop.reason
    saturated = [s for s in states if s["saturated"]]
    assert saturated and saturated[-1]["command"] < 0.32
    # conditional integration: the integral stops where the segment's end is asked, 4 mm/s
    assert max(s["integral_m_s"] for s in states) < 4e-3 - TARGET + 1e-3
    assert decisions.index(stop) < len(decisions) - 1 and all(d is None for d in decisions[decisions.index(stop) + 1:])


def test_a_saturated_loop_recovers_at_once_when_the_disturbance_goes():
    table = falling_table()
    controller = VelocityController(TARGET, table, guard=Guard(deviation_s=30.0, deviation_m_s=5e-3))
    plant = SteppingCapsule(table, controller.command, lambda t, x: 0.5 if 1.0 <= t < 4.0 else 1.0)
    times, truth, _, _ = run(controller, plant, 8.0)
    assert np.all(np.abs(window_speeds(times, truth, 6.0, 8.0) / TARGET - 1.0) < 0.05)


def test_the_force_trim_takes_up_a_slow_drift_beyond_the_actuated_box():
    table = falling_table()
    fading = lambda t, x: math.exp(-x / 0.025)         # the coil's pull falling 4 %/mm along the path
    plain = VelocityController(TARGET, table, guard=Guard(deviation_s=30.0, deviation_m_s=5e-3))
    times, truth, _, _ = run(plain, SteppingCapsule(table, plain.command, fading), 8.0)
    assert window_speeds(times, truth, 6.0, 8.0).max() < 0.9 * TARGET
    trim = ForceTrim((0.5 * table.force_N, 2.5 * table.force_N))
    trimmed = VelocityController(TARGET, table, force_trim=trim)
    times, truth, decisions, states = run(trimmed, SteppingCapsule(table, trimmed.command, fading), 8.0)
    assert np.all(np.abs(window_speeds(times, truth, 2.0, 8.0) / TARGET - 1.0) < 0.05)
    forces = [c.force_N for c in commands(decisions)]
    assert forces[-1] > 1.3 * table.force_N and max(forces) <= trim.box_N[1]
    assert not any(s["saturated"] for s in states[len(states) // 4:])       # the duty kept inside its reach


def test_each_step_of_the_force_trim_hands_its_effect_over_from_the_integral():
    def hold(elasticity):
        table = FeedforwardTable("duty", 0.035, 6.8e-3, U, 4e-3 - 3e-3 * (U - 0.3) / 0.6, np.full(U.size, 0.011),
                                 elasticity=np.full(U.size, elasticity))
        trim = ForceTrim((0.5 * table.force_N, 2.5 * table.force_N))
        controller = VelocityController(TARGET, table, force_trim=trim, guard=Guard(deviation_s=30.0, deviation_m_s=5e-3))
        plant = SteppingCapsule(table, controller.command, lambda t, x: 0.7 if t >= 2.0 else 1.0)
        times, truth, decisions, _ = run(controller, plant, 12.0)
        return window_speeds(times, truth, 3.0, 12.0, 0.5) / TARGET, commands(decisions), trim

    speeds, issued, trim = hold(2.0)            # the plant's own elasticity: its speed goes as P_d squared
    assert np.all(np.abs(speeds - 1.0) < 0.05)
    assert issued[-1].force_N > 1.15 * 6.8e-3
    steps = [(i, c.force_N) for i, c in enumerate(issued) if i and c.force_N != issued[i - 1].force_N]
    assert all(abs(f / issued[i - 1].force_N - 1) >= trim.step for i, f in steps)
    assert all(b - a >= trim.interval_s / 0.035 - 1 for (a, _), (b, _) in zip(steps, steps[1:]))
    unhanded, _, _ = hold(float("nan"))          # no elasticity known: the integral and the trim both answer
    assert unhanded.max() > 1.10


def test_the_force_trim_raises_the_amplitude_for_a_capsule_held_going_backwards():
    backward = -(4e-3 - 3e-3 * (U - 0.3) / 0.6)
    table = FeedforwardTable("duty", 0.035, 6.8e-3, U, backward, np.full(U.size, 0.011), elasticity=np.full(U.size, 2.0))
    controller = VelocityController(-TARGET, table, force_trim=ForceTrim((0.5 * table.force_N, 2.5 * table.force_N)),
                                    guard=Guard(deviation_s=30.0, deviation_m_s=5e-3))
    plant = SteppingCapsule(table, controller.command, lambda t, x: math.exp(x / 0.025))     # falling 4 %/mm behind
    times, truth, decisions, _ = run(controller, plant, 8.0)
    assert np.all(np.abs(window_speeds(times, truth, 2.0, 8.0) / -TARGET - 1.0) < 0.05)
    assert commands(decisions)[-1].force_N > 1.15 * table.force_N


def test_the_target_changes_live():
    table = falling_table()
    controller = VelocityController(TARGET, table)
    plant = SteppingCapsule(table, controller.command, lambda t, x: 1.1)
    run(controller, plant, 4.0)
    controller.set_target(1.5e-3)
    times = np.arange(4.0, 8.0, 1 / 60) + 0.25 / 60
    positions = []
    for t in times:
        positions.append(plant.position(float(t)))
        plant.act(float(t), controller.update(float(t), positions[-1], 1.0, 1e-5))
    speeds = window_speeds(times, np.array(positions), 6.0, 8.0)
    assert np.all(np.abs(speeds / 1.5e-3 - 1.0) < 0.05)
    assert controller.state()["target_m_s"] == 1.5e-3


def test_a_lost_capsule_stops_the_drive_with_the_reason():
    table = falling_table()
    controller = VelocityController(TARGET, table)
    plant = SteppingCapsule(table, controller.command)
    _, _, decisions, states = run(controller, plant, 3.0, confidence=lambda t: 0.2 if t > 2.0 else 0.95)
    stops = [d for d in decisions if isinstance(d, Stop)]
    assert len(stops) == 1 and not stops[0].done and "confidence 0.20 below 0.60" in stops[0].reason
    assert decisions.index(stops[0]) == int(np.argmax(np.arange(len(decisions)) / 60 + 0.25 / 60 > 2.0))
    assert states[-1]["stopped"] == stops[0].reason


def test_a_short_loss_within_the_grace_time_is_ridden_through():
    table = falling_table()
    controller = VelocityController(TARGET, table, guard=Guard(lost_s=0.1))
    plant = SteppingCapsule(table, controller.command)
    _, _, decisions, _ = run(controller, plant, 3.0, confidence=lambda t: 0.0 if 1.0 < t < 1.06 else 0.95)
    assert not any(isinstance(d, Stop) for d in decisions)
    controller = VelocityController(TARGET, table, guard=Guard(lost_s=0.1))
    _, _, decisions, _ = run(controller, SteppingCapsule(table, controller.command), 3.0,
                             confidence=lambda t: 0.0 if t > 1.0 else 0.95)
    stop = next(d for d in decisions if isinstance(d, Stop))
    assert "no position" in stop.reason and "for 0.1" in stop.reason


def test_state_carries_what_the_record_needs():
    table = falling_table()
    controller = VelocityController(TARGET, table)
    state = controller.state()
    assert {"target_m_s", "measured_m_s", "error_m_s", "integral_m_s", "feedforward", "command", "command_period_s",
            "command_duty", "command_force_N", "saturated", "actuate", "stopped"} <= state.keys()
    assert state["measured_m_s"] is None and state["feedforward"] == pytest.approx(0.6) == state["command"]


def test_position_is_reached_and_held():
    table = falling_table()
    controller = PositionController(8e-3, table, TARGET)
    plant = SteppingCapsule(table, controller.command, lambda t, x: 0.9)
    times, truth, decisions, states = run(controller, plant, 6.0)
    stops = [d for d in decisions if isinstance(d, Stop)]
    assert len(stops) == 1 and stops[0].done and "target reached" in stops[0].reason
    assert truth[-1] == pytest.approx(8e-3, abs=0.1e-3)
    assert states[-1]["remaining_m"] == pytest.approx(0.0, abs=0.1e-3)
    assert all(d is None for d in decisions[decisions.index(stops[0]) + 1:])


def test_a_new_goal_after_the_stop_drives_again():
    table = falling_table()
    controller = PositionController(2e-3, table, TARGET)
    plant = SteppingCapsule(table, controller.command)
    run(controller, plant, 2.0)
    assert controller.stopped is not None and controller.stopped.done
    controller.set_target(2.2e-3)                  # within the tolerance: stays where it is
    assert controller.stopped is not None
    controller.set_target(5e-3)
    assert controller.stopped is None
    plant.stopped_at = None
    plant.pending = controller.command
    positions = []
    for t in np.arange(2.0, 5.0, 1 / 60):
        x = plant.position(float(t))
        positions.append(x)
        plant.act(float(t), controller.update(float(t), x, 1.0, 1e-5))
    assert controller.stopped is not None and controller.stopped.done
    assert positions[-1] == pytest.approx(5e-3, abs=0.1e-3)


def test_guards_and_gains_are_checked():
    with pytest.raises(ValueError):
        Gains(proportional=-1.0)
    with pytest.raises(ValueError):
        Guard(min_confidence=1.5)
    with pytest.raises(ValueError):
        ForceTrim((7e-3, 6e-3))
    with pytest.raises(ValueError):
        PositionController(8e-3, falling_table(), 0.0)
    with pytest.raises(ValueError):
        VelocityController(float("nan"), falling_table())
