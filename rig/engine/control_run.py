"""The controller of a plan's ``[control]`` section, scheduled on the rig's model."""

from __future__ import annotations

import dataclasses
import math

from rig.control.controllers import ForceTrim, Guard, PositionController, VelocityController
from rig.control.feedforward import FeedforwardTable
from rig.engine.plan import Control, TrialSpec
from rig.engine.safety import check_trials
from rig.ports.rig import Rig


def controller_for(control: Control, trial: TrialSpec, rig: Rig, predictor=None) -> VelocityController | PositionController:
    """A velocity or position controller for ``control`` (edge units), with the fixed
    parameters of ``trial`` and a feedforward table of the rig's model over the actuated
    box, leaving out the commands the rig's limits or ``max_force_mN`` refuse, and the
    amplitude's trim within ``control.trim_box_mN``."""
    low, high = control.box
    box = (low, high) if control.actuate == "duty" else (low * 1e-3, high * 1e-3)
    fixed = trial.period if control.actuate == "duty" else trial.duty

    def allowed(period: float, duty: float) -> bool:
        probe = dataclasses.replace(trial, period=period, duty=duty, cycles=max(1, round(trial.duration / period)))
        return not check_trials([probe], rig.coil, rig.limits)

    table = FeedforwardTable.from_model(
        rig.model_params, control.actuate, box, fixed, trial.force, time_constant_s=rig.coil.drive.time_constant,
        max_force_N=None if control.max_force_mN is None else control.max_force_mN * 1e-3, allowed=allowed)
    low_mN, high_mN = control.trim_box_mN(trial.force_mN)
    trim = ForceTrim((low_mN * 1e-3, high_mN * 1e-3)) if high_mN > low_mN else None
    guard = Guard(min_confidence=control.min_confidence,
                  deviation_m_s=math.inf if control.max_error_mm_s is None else control.max_error_mm_s * 1e-3,
                  deviation_s=control.max_error_s)
    if control.mode == "velocity":
        return VelocityController(control.target_mm_s * 1e-3, table, guard=guard, force_trim=trim)
    return PositionController(control.target_mm * 1e-3, table, control.speed_mm_s * 1e-3,
                              tolerance_m=control.tolerance_mm * 1e-3, guard=guard, force_trim=trim)
