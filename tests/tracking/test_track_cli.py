"""``capsule-rig track`` as a user runs it, on a real video file."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import select
import struct
import subprocess
import sys
import termios
import time

import pytest

from sim_bench.camera import CameraConfig
from tracking_films import film, ramp


@pytest.fixture
def track_cli(cli_in_process):
    """``capsule-rig track ARGS`` in process."""
    return lambda *args: cli_in_process("track", *args)


@pytest.fixture(scope="module")
def small_film(films_dir):
    t, x = ramp(5e-3, 0.2)
    return film(films_dir, "cli", CameraConfig(width=640, height=360, px_per_mm=5.0, marker_mm=8.0), t, x, 0.2, 1.4)


def test_track_json_csv_and_plot(small_film, tmp_path, track_cli):
    out, plot = tmp_path / "track.csv", tmp_path / "track.png"
    proc = track_cli(small_film.path, "--marker-mm", 8, "--window", "0.1:1.1", "--out", out, "--plot", plot, "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    for key in ("velocity_mm_s", "velocity_uncertainty_mm_s", "mm_per_px", "frames", "frames_lost"):
        assert key in data
    assert data["velocity_mm_s"] == pytest.approx(5.0, rel=0.02)
    assert data["mm_per_px"] == pytest.approx(0.2, rel=0.002)
    assert data["frames"] == len(small_film.truth_px) and data["frames_lost"] == 0
    assert data["window_s"] == [0.1, 1.1]
    assert out.read_text().splitlines()[0].startswith("t,x,y,")
    assert plot.stat().st_size > 1000


def test_track_text_output(small_film, tmp_path, track_cli):
    proc = track_cli(small_film.path, "--marker-mm", 8, "--out", tmp_path / "t.csv")
    assert proc.returncode == 0, proc.stderr
    assert "v_avg = " in proc.stdout and "mm/s" in proc.stdout and "mm/px" in proc.stdout


@pytest.mark.parametrize("extra, message", [
    ((), "cannot be opened"),
    (("--roi", "1,2,3"), "--roi"),
    (("--window", "2:1"), "--window"),
    (("--target", "9x6"), "--target"),
    (("--marker-mm", "-3"), "--marker-mm"),
    (("--min-confidence", "1.5"), "--min-confidence"),
])
def test_track_bad_input_is_one_line_exit_2(tmp_path, extra, message, track_cli):
    bad = tmp_path / "bad.avi"
    bad.write_bytes(b"garbage")
    proc = track_cli(bad, "--out", tmp_path / "o.csv", *extra)
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.strip().splitlines() if line]
    assert len(lines) == 1 and message in lines[0]


def test_the_progress_bar_shows_on_a_terminal_only(small_film, tmp_path):
    code = ("import sys\nfrom rig.cli import main\n"
            f"status = main(['track', {str(small_film.path)!r}, '--marker-mm', '8', '--out', {str(tmp_path / 't.csv')!r}])\n"
            "print('tqdm' in sys.modules, status)\n")
    plain = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert plain.stdout.splitlines()[-1] == "False 0" and "frame" not in plain.stderr
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    written = b""
    try:
        shown = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=follower, text=True)
        deadline = time.monotonic() + 120
        while (shown.poll() is None and time.monotonic() < deadline) or select.select([leader], [], [], 0.1)[0]:
            if select.select([leader], [], [], 0.1)[0]:
                written += os.read(leader, 65536)
        shown.kill()
        out = shown.stdout.read()
        shown.stdout.close()
    finally:
        os.close(leader)
        os.close(follower)
    assert out.splitlines()[-1] == "True 0"
    assert b"frame" in written
