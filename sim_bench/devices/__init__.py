"""Simulated bench instruments on pseudo-terminals (and a socket), for the digital twin.

Each device speaks the real instrument's bytes, so the production drivers in
``rig.instruments`` talk to them unchanged, and each records what its output actually
did. All times are the host's ``time.monotonic()`` [s], so records of different devices
line up with each other and with anything else the host timestamps.

``board.SimulatedBoard`` (``path``: pty) runs the real firmware on a simulated RP2040
(``fake_hw``). Its pins are the ground truth of the drive:

- ``output_runs()`` → ``[OutputRun]`` with ``t_start_s`` (first rising edge = sync
  rise), ``t_stop_s`` (sync fall, None while running), ``period_s`` and ``duty`` (exact,
  whole 8 ns clock cycles), ``cycles_done`` (rising edges emitted), ``pulses`` (every
  ``(t_rise_s, t_fall_s)``; the last fall is None while the pulse is high) and
  ``reason`` (``done``/``host``/``watchdog``/``limit``/``fault``/``reset``);
- ``drive_trace()``/``sync_trace()`` → every level change ``(t_s, level)`` since boot;
  ``drive_level(t_s)`` → 0 or 1.

``ka3005p.SimulatedKa3005p`` (``path``: pty) is the supply that sets the amplifier's
swing: ``history()`` → ``[SupplyState(t_s, voltage_set_V, current_limit_A,
output_on)]`` (one per change, first = power-on), ``output_voltage_at(t_s)`` → terminal
voltage [V] (0 when off, current-limited into ``load_ohm``).

``function_generator.SimulatedFunctionGenerator`` (``url``: socket, ``path``: pty) is
the alternative PWM source: ``runs()`` → ``[GeneratorRun(t_start_s, t_stop_s,
period_s, duty, high_V, low_V, burst_cycles, cycles_done)]``.

``simulated_devices.SimulatedDevices`` starts all three (``paths`` for the drivers).

The calibration set-ups have their own: ``balance.SimulatedBalance`` (MT-SICS, Ohaus or
Sartorius on a pty; reading = tare + ``pan_force_N(t)`` / g through a settling lag, with
drift, noise and ``faults``), ``coil_on_balance.SimulatedCoilCalibrationBench`` (that
balance under the coil fed by a simulated KA3005P; ``setup.position_m`` and
``setup.leads_swapped`` are the operator's hands) and
``displacement_sensor.SimulatedDisplacementSensor`` (the twin's free vibration after
``release()``, streamed or Keyence LK-G polled).
The coil drive at time t is then, for the board::

    high = devices.board.drive_level(t)                       # amplifier input 0/1
    swing_V = devices.supply.output_voltage_at(t)              # amplifier output when high
    coil_voltage_V = swing_V if high else 0.0

and for a whole run, integrate over ``run.pulses`` with the supply's history.
"""
