"""Guided calibration acquisition at the bench (paper section 4.2).

Each procedure drives and reads the instruments, asks the operator for what only a
person can do (move the coil, swap its leads, release the block, read a protractor),
appends every reading to its CSV file as it is taken (the format the ``calibration``
fits read) and can be resumed from that file:

- :mod:`rig.acquire.coil`: coil force on the balance at a series of positions and
  currents, both polarities;
- :mod:`rig.acquire.damping`: free vibration seen by a displacement sensor, from the
  release until the motion has decayed;
- :mod:`rig.acquire.friction`: tilt trials typed in until mu's interval is tight enough.
"""
