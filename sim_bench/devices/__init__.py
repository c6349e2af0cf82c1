"""Simulated bench instruments on pseudo-terminals (and a socket), for the digital twin.

- ``board.SimulatedBoard``: the real PWM firmware on a simulated RP2040 (``fake_hw``);
  ``output_runs()``, ``drive_trace()``, ``sync_trace()`` give what its pins did.
- ``ka3005p.SimulatedKa3005p``: the DC supply; ``history()`` gives voltage set-point,
  current limit and output on/off over time, ``output_voltage_at(t_s)`` the terminal voltage.
- ``function_generator.SimulatedFunctionGenerator``: a SCPI generator of one dialect;
  ``runs()`` gives its square-wave runs.
- ``simulated_devices.SimulatedDevices``: all three in one process, with ``paths``.

All times are the host's ``time.monotonic()`` [s].
"""
