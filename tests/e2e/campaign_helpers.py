"""Helpers of the end-to-end tests: the command line in a subprocess, plan files, polling."""

import subprocess
import sys
import time
from pathlib import Path


def capsule_rig(*args, **kwargs) -> subprocess.Popen:
    """``capsule-rig ARGS`` in a subprocess of this checkout."""
    return subprocess.Popen([sys.executable, "-m", "rig.cli", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)


def write_plan(path: Path, name: str, periods, duration_s: float, repeats: int = 1, settle_s: float = 0.3, rest_s: float = 0.1) -> Path:
    path.write_text(
        f'name = "{name}"\n[defaults]\nduty = 0.8\nforce_mN = 6.8\nduration_s = {duration_s}\nsettle_s = {settle_s}\n'
        f"repeats = {repeats}\nrest_s = {rest_s}\n[grid]\nperiod_ms = {list(periods)}\n"
    )
    return path


def wait_for(predicate, timeout: float = 60.0, interval: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return False
