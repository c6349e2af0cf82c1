"""Bench calibrations: spring and constraint stiffness, damping, friction, coil force."""
