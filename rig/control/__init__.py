"""Closed-loop control of the capsule: model-scheduled speed and position controllers, pure logic.

``FeedforwardTable.from_model(...)`` once before the run; then the engine feeds each tracked
frame to ``VelocityController.update`` or ``PositionController.update`` and acts on the
returned :class:`Command` (retune at the next period boundary) or :class:`Stop`.
"""

from rig.control.controllers import Command, ForceTrim, Gains, Guard, PositionController, Stop, VelocityController
from rig.control.feedforward import FeedforwardTable, Segment
from rig.control.velocity_filter import VelocityFilter

__all__ = ["Command", "FeedforwardTable", "ForceTrim", "Gains", "Guard", "PositionController", "Segment", "Stop", "VelocityController",
           "VelocityFilter"]
