"""The controllers in closed loop on the twin's world, integrated directly (rig.checks.control)."""

import numpy as np
import pytest

from rig.checks import control
from rig.control import Command, Stop


@pytest.fixture(scope="module")
def table():
    return control.feedforward()


def test_the_model_reaches_the_speed_on_its_gentle_branch(table):
    segment = table.segment_for(control.SPEED_M_S)
    duty, clamped = segment.invert(control.SPEED_M_S)
    assert not clamped and not segment.increasing and 0.8 < duty < 0.9
    assert segment.max_force_at(duty) < 0.015


def test_speed_is_held_within_ten_percent_through_the_friction_step(table):
    loop = control.velocity_hold(seed=0, table=table)
    speeds, held = control.held(loop)
    assert held, speeds
    assert not any(isinstance(d, Stop) for _, d in loop.decisions)
    commands = [d for _, d in loop.decisions if isinstance(d, Command)]
    assert all(0.3 <= c.duty <= 0.9 for c in commands)
    forces = [c.force_N for c in commands]
    assert forces[-1] > 1.1 * control.FORCE_N                   # P_d raised as the coil falls behind
    assert all(control.FORCE_TRIM.box_N[0] <= f <= control.FORCE_TRIM.box_N[1] for f in forces)


def test_without_the_force_trimmed_the_deviation_guard_stops_the_run(table):
    loop = control.velocity_hold(seed=0, table=table, trim_force=False)
    stops = [d for _, d in loop.decisions if isinstance(d, Stop)]
    assert len(stops) == 1 and not stops[0].done and "speed off target" in stops[0].reason
    assert not control.held(loop)[1]


def test_the_capsule_moves_eight_millimetres_and_stops_there(table):
    loop, controller = control.position_move(seed=0, table=table)
    stops = [d for _, d in loop.decisions if isinstance(d, Stop)]
    assert len(stops) == 1 and stops[0].done
    assert abs(control.resting_error(loop)) <= 0.5e-3
    assert controller.state()["remaining_m"] == pytest.approx(0.0, abs=0.5e-3)
