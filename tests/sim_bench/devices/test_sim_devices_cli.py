"""``capsule-rig sim devices --json`` serves all instruments until interrupted."""

import json
import signal
import subprocess
import sys

import pytest

from rig.cli import main
from rig.instruments.function_generator import Keysight33500B
from rig.instruments.ka3005p import Ka3005pSupply
from rig.instruments.pwm_board import PwmBoard
from sim_bench.coil import CoilDrive


def test_sim_devices_prints_paths_first_and_serves_them_until_ctrl_c():
    process = subprocess.Popen([sys.executable, "-m", "rig.cli", "sim", "devices", "--json"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        paths = json.loads(process.stdout.readline())
        assert set(paths) == {"pwm_board", "supply", "function_generator"}
        assert paths["function_generator"].startswith("socket://127.0.0.1:")
        with PwmBoard(paths["pwm_board"]) as board:
            assert board.configure(35e-3, 0.8, 1) == (0.035, 0.8)
        with Ka3005pSupply(paths["supply"]) as supply:
            coil_ohm = CoilDrive().coil_resistance
            supply.set_current_limit(round(1.05 * 3.03 / coil_ohm, 3))
            supply.set_voltage(3.03)
            supply.output_on()
            volts, amps = supply.measure()
            supply.output_off()
            assert volts == pytest.approx(3.03, abs=0.01) and amps == pytest.approx(3.03 / coil_ohm, abs=0.002)
        with Keysight33500B(paths["function_generator"]) as generator:
            assert generator.configure(20e-3, 0.5, 2) == (0.02, 0.5)
        process.send_signal(signal.SIGINT)
        assert process.wait(10) == 0
    finally:
        process.kill()
        process.stdout.close()
        process.stderr.close()


def test_unknown_dialect_is_a_one_line_usage_error(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["sim", "devices", "--generator-dialect", "tek"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'tek'" in capsys.readouterr().err.splitlines()[-1]
