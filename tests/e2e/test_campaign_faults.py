"""Faults of a running campaign process: SIGTERM, Ctrl-C and kill -9."""

import signal
import sqlite3
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

from campaign_helpers import capsule_rig, wait_for, write_plan
from rig.data.recording import read_recording
from rig.data.store import RunStore
from sim_bench.devices.board import SimulatedBoard
from sim_bench.devices.ka3005p import SimulatedKa3005p


@pytest.fixture
def bench(tmp_path):
    """Simulated instruments on ptys in this process, a video file as the camera, and a
    rig configuration naming them: ``capsule-rig run --rig bench`` in a subprocess drives
    them exactly as it would drive the bench."""
    video = tmp_path / "camera.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 20.0, (160, 120))
    rng = np.random.default_rng(0)
    for _ in range(400):
        writer.write(rng.integers(0, 255, (120, 160, 3), dtype=np.uint8))
    writer.release()
    with SimulatedBoard() as board, SimulatedKa3005p(load_ohm=10.7) as supply:
        config = tmp_path / "rig.toml"
        config.write_text(
            f'[pwm]\nkind = "board"\nurl = "{board.path}"\n[supply]\nurl = "{supply.path}"\n'
            f'[camera]\nsource = "{video}"\n'
        )
        yield board, supply, config


def running(board):
    runs = board.output_runs()
    return bool(runs) and runs[-1].t_stop_s is None


@pytest.mark.parametrize("signum, code, words", [(signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted")])
def test_signal_mid_trial_stops_pwm_and_supply(bench, tmp_path, signum, code, words):
    board, supply, config = bench
    plan = write_plan(tmp_path / "long.toml", "signal", [30.0], duration_s=8.0)
    process = capsule_rig("run", plan, "--rig", "bench", "--config", config, "--out", tmp_path / "data")
    try:
        assert wait_for(lambda: process.poll() is not None or (running(board) and supply.state.output_on), timeout=60)
        assert process.poll() is None, process.communicate()[1]
        time.sleep(0.3)
        process.send_signal(signum)
        stdout, stderr = process.communicate(timeout=20)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == code, stderr
    assert words in stderr
    last = board.output_runs()[-1]
    assert last.t_stop_s is not None and last.reason == "host"
    assert board.drive_level(time.monotonic()) == 0
    assert not supply.state.output_on
    store = RunStore(tmp_path / "data")
    [campaign] = store.campaigns()
    assert campaign.state == "aborted"


def test_kill_9_mid_campaign_keeps_completed_trials(tmp_path):
    plan = write_plan(tmp_path / "three.toml", "killed", [30.0, 35.0, 40.0], duration_s=1.0, rest_s=0.0)
    out = tmp_path / "data"
    process = capsule_rig("run", plan, "--rig", "sim", "--out", out)
    try:
        def one_done():
            if not (out / "index.sqlite").exists():
                return False
            rows = RunStore(out).campaigns()
            return bool(rows) and len(RunStore(out).trials(rows[0].id)) >= 1
        assert wait_for(one_done, timeout=120, interval=0.05)
        process.send_signal(signal.SIGKILL)
        process.communicate(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
    with sqlite3.connect(out / "index.sqlite") as db:
        [(campaign_id, state)] = db.execute("SELECT id, state FROM campaigns").fetchall()
    assert state == "running"  # as the killed runner left it
    shown = subprocess.run([sys.executable, "-m", "rig.cli", "runs", "show", campaign_id, "--out", out],
                           capture_output=True, text=True)
    assert shown.returncode == 0 and "state:     failed" in shown.stdout
    store = RunStore(out)
    campaign = store.campaign(campaign_id)
    assert campaign.state == "failed" and "recovered" in campaign.message
    indexed = store.trials(campaign.id)
    recording = read_recording(campaign.mcap_path)
    assert recording.complete
    results = recording.on("/trial/result")
    assert [r["trial"] for r in results] == [t["trial"] for t in indexed]
    assert len(indexed) >= 1 and all(t["status"] == "ok" for t in indexed)
    done = {t["trial"] for t in indexed}
    assert {m["trial"] for m in recording.on("/tracking/capsule")} >= done
