"""Build a :class:`Rig` for the bench (from the rig configuration) or for the digital twin.

The twin (``--rig sim``) runs in this process: the real firmware on the simulated
board and the simulated KA3005P, each behind a pty and driven by the production
drivers; the world integrates what they output; the twin camera films the world.
"""

from __future__ import annotations

import json
import time
from dataclasses import replace

import numpy as np

from rig.ports.coil_calibration import CoilCalibration
from rig.config import RigConfig
from rig.instruments.ka3005p import Ka3005pSupply
from rig.instruments.pwm_board import PwmBoard
from rig.instruments.pwm_sources import open_pwm_source
from rig.ports.rig import Rig
from sim_bench.coil import CoilDrive
from sim_bench.params import ModelParams

TRUTH_INTERVAL_S = 2e-3
"""The twin's truth (``/twin/truth``) every this long [s]."""
LIVE_RECORD_S = 30.0
"""The live twin's world keeps its full-rate trajectory this far back [s] (the camera films the present)."""
LIVE_BOARD_LOG_S = 60.0
"""The live twin's board keeps its exchange with the driver this far back [s] (a controlled run retunes it at
every frame; every run's stop and setting are kept)."""
CALIBRATED_AS = {"resistance_ohm": "coil_resistance", "inductance_H": "coil_inductance", "axial_offset_mm": "coil_axial_offset",
                 "magnet_moment_A_m2": "coil_moment", "position_mm": "coil_magnet_position"}
"""``[coil]`` settings of the rig configuration and the calibration-file values they replace."""


def coil_calibration(config: RigConfig) -> CoilCalibration:
    """The coil as calibrated (the calibration file, else the nominal bench coil), with the
    values the ``[coil]`` section gives explicitly taking precedence."""
    settings = config.coil
    given = settings.model_fields_set
    calibration = config.calibration_file()
    drive = calibration.coil() if calibration is not None else CoilDrive()
    changes = {}
    if "resistance_ohm" in given:
        changes["resistance"] = settings.resistance_ohm
    if "inductance_H" in given:
        changes["inductance"] = settings.inductance_H
    if "axial_offset_mm" in given:
        changes["axial_offset"] = settings.axial_offset_mm * 1e-3
    if "magnet_moment_A_m2" in given:
        changes["magnet"] = replace(drive.magnet, moment=settings.magnet_moment_A_m2)
    drive = replace(drive, **changes)
    position = settings.position_mm * 1e-3
    if calibration is not None and "position_mm" not in given:
        position = calibration.magnet_position(position)
    overridden = {CALIBRATED_AS[name] for name in given if name in CALIBRATED_AS}
    stated = {} if calibration is None else {
        name: entry.uncertainty for name, entry in calibration.values.items()
        if name.startswith("coil_") and entry.uncertainty is not None and name not in overridden}
    from rig.config import ConfigError

    try:
        return CoilCalibration(drive, position, settings.force_min_mN * 1e-3, settings.force_max_mN * 1e-3, stated)
    except ValueError as error:  # CalibrationError included
        raise ConfigError(f"coil: {error}") from None


def calibration_record(config: RigConfig, coil: CoilCalibration) -> dict:
    """The calibration in force, for the recording: the coil as used and the file's values."""
    calibration = config.calibration_file()
    record = {"coil": coil.to_json(), "file": None, "values": [], "identified": None}
    if calibration is not None:
        record.update(file=str(config.model.calibration), values=calibration.rows(),
                      identified=None if calibration.identified is None else calibration.identified.model_dump(mode="json"))
    return json.loads(json.dumps(record, default=str))


def twin_physics(config: RigConfig, coil: CoilCalibration) -> tuple[ModelParams, CoilDrive]:
    """The twin world's nominal capsule parameters and coil: the calibration's bench values,
    not those of its ``identified`` section, which model the world and do not change it
    (its ``force_scale`` taken back out of the coil unless ``[coil]`` sets the moment)."""
    calibration = config.calibration_file()
    if calibration is None or calibration.identified is None:
        return config.model_params(), coil.drive
    scale = calibration.identified.values.get("force_scale")
    drive = coil.drive
    if scale is not None and "magnet_moment_A_m2" not in config.coil.model_fields_set:
        drive = drive.with_moment(drive.magnet.moment / scale.value)
    return calibration.model_copy(update={"identified": None}).model_params(), drive


def build_rig(kind: str, config: RigConfig) -> Rig:
    """``kind`` is ``sim`` or ``bench``."""
    if kind == "sim":
        return build_twin(config)
    if kind == "bench":
        return build_bench(config)
    raise ValueError(f"--rig {kind!r}: allowed are sim, bench")


BOARD_LIMIT_GRACE_S = 60.0
"""The board's own on-time limit lies this far [s] beyond the rig's longest trial."""


def board_run_limit(config: RigConfig) -> float:
    """The PWM board's on-time limit [s]: the rig's longest trial (``[limits]
    trial_duration_max_s``) plus :data:`BOARD_LIMIT_GRACE_S`, within the board's 3600 s; a
    backstop for a host that can no longer stop the run, never the first to end one."""
    return min(3600.0, config.limits.trial_duration_max_s + BOARD_LIMIT_GRACE_S)


def build_bench(config: RigConfig) -> Rig:
    """Connect the bench instruments named in the configuration."""
    from rig.ports.camera import OpenCvCamera

    config.require_bench()
    coil = coil_calibration(config)
    params = config.model_params()
    if config.pwm.kind == "board":
        pwm = PwmBoard(config.pwm.url, watchdog_s=config.pwm.watchdog_s, limit_s=board_run_limit(config))
    else:
        pwm = open_pwm_source(config.pwm.kind, config.pwm.url)
    try:
        supply = Ka3005pSupply(config.supply.url)
        try:
            asked = config.camera
            camera = OpenCvCamera(asked.source, asked.fps, asked.width, asked.height, backend=asked.backend,
                                  fourcc=asked.fourcc, exposure_ms=asked.exposure_ms, gain=asked.gain)
        except BaseException:
            supply.close()
            raise
    except BaseException:
        pwm.close()
        raise
    return Rig(
        kind="bench", pwm=pwm, supply=supply, camera=camera, coil=coil, limits=config.limits, model_params=params,
        description={"calibration": calibration_record(config, coil), "pwm_url": config.pwm.url, "supply_url": config.supply.url,
                     "camera_source": str(config.camera.source), "marker_mm": config.camera.marker_mm,
                     "camera_backend": camera.backend, "camera_settings": camera.settings},
    )


def twin_camera_config(config: RigConfig):
    """The twin camera's settings: 640 x 360 at 30 fps, 5 px/mm, 4 ms exposure, mild noise and JPEG, unless configured
    (``[camera] fps``, as for the bench camera, then any field of ``[twin] camera``)."""
    from sim_bench.camera import CameraConfig

    defaults = {"width": 640, "height": 360, "fps": 30.0, "px_per_mm": 5.0, "noise_sigma": 2.0, "jpeg_quality": 90,
                "exposure_s": 0.004}
    frame_rate = {} if config.camera.fps is None else {"fps": config.camera.fps}
    return CameraConfig(**{**defaults, **frame_rate, **config.twin.camera})


def build_twin(config: RigConfig) -> Rig:
    """Start the simulated devices, connect the production drivers, assemble world and camera."""
    from sim_bench.camera import SyntheticCamera
    from sim_bench.devices.board import SimulatedBoard
    from sim_bench.devices.ka3005p import SimulatedKa3005p
    from sim_bench.twin_camera import TwinCamera, level_at
    from sim_bench.world import RecordedDrive, World, WorldConfig

    coil = coil_calibration(config)
    params = config.model_params()
    world_params, world_coil = twin_physics(config, coil)
    world_config = WorldConfig(**{"params": world_params, "coil_distance": coil.position, "record_window_s": LIVE_RECORD_S,
                                  "history_dt": TRUTH_INTERVAL_S, **config.twin.world})
    board = SimulatedBoard(log_window_s=LIVE_BOARD_LOG_S)
    supply_device = SimulatedKa3005p(load_ohm=coil.coil_resistance)
    opened: list = []
    try:
        pwm = PwmBoard(board.path, watchdog_s=config.pwm.watchdog_s if config.pwm else 2.0, limit_s=board_run_limit(config))
        opened.append(pwm)
        supply = Ka3005pSupply(supply_device.path)
        opened.append(supply)

        def supply_trace(since: float) -> list[tuple[float, float]]:
            return [(s.t_s, s.voltage_set_V if s.output_on else 0.0) for s in supply_device.history(since)]

        world = World(world_config, world_coil, RecordedDrive(board.drive_trace, supply_trace), time.monotonic())
        camera_config = twin_camera_config(config)
        camera = TwinCamera(SyntheticCamera(camera_config), world, lambda t: level_at(board.sync_trace(float(np.min(t))), t),
                            config.twin.occlusions_s)
    except BaseException:
        for instrument in reversed(opened):
            instrument.close()
        supply_device.close()
        board.close()
        raise

    def truth(t0: float, t1: float) -> np.ndarray:
        rows = world.history()
        return rows[(rows[:, 0] >= t0) & (rows[:, 0] <= t1)]

    def truth_values() -> dict:
        values = world.trial_values()
        volts = next((s.voltage_set_V for s in reversed(supply_device.history()) if s.output_on), 0.0)
        coil_volts = max(volts - coil.drive.amplifier_drop, 0.0)
        values["delivered_force_mN"] = values["pull_per_amp_mN_A"] * coil_volts / coil.coil_resistance
        return values

    return Rig(
        kind="sim", pwm=pwm, supply=supply, camera=camera, coil=coil, limits=config.limits, model_params=params,
        description={
            "calibration": calibration_record(config, coil),
            "pwm_port": board.path,
            "supply_port": supply_device.path,
            "marker_mm": camera_config.marker_mm,
            "world": world_config.model_dump(mode="json"),
            "world_physical": world.physical.__dict__,
            "camera": camera_config.model_dump(mode="json"),
        },
        warm_ups=[("the twin world's integrator", world.warm_up)],
        before_trial=lambda: world.reset(time.monotonic()),
        truth=truth,
        truth_values=truth_values,
        closers=[supply_device.close, board.close],
        twin={"board": board, "supply": supply_device, "world": world},
    )
