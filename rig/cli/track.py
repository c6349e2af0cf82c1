"""``capsule-rig track VIDEO``: capsule displacement and average velocity from a video."""

from __future__ import annotations

import argparse
import json
import sys

COMMANDS = {"track": "track the capsule in a video: displacement in mm and average velocity (eq. 14)"}


def _box(text: str) -> tuple[int, int, int, int]:
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--roi {text!r} must be x,y,w,h in integer pixels") from None
    if len(values) != 4 or values[2] <= 0 or values[3] <= 0 or min(values[:2]) < 0:
        raise ValueError(f"--roi {text!r} must be x,y,w,h with x,y >= 0 and w,h > 0 [px]")
    return values


def _window(text: str) -> tuple[float, float]:
    try:
        t0, t1 = (float(v) for v in text.split(":"))
    except ValueError:
        raise ValueError(f"--window {text!r} must be t0:t1 in seconds") from None
    if not t1 > t0:
        raise ValueError(f"--window {text!r} needs t1 > t0 [s]")
    return t0, t1


def _number(name: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"{name} {text!r} is not a number") from None


def _angle(text: str) -> float:
    value = _number("--axis-deg", text)
    if not -180.0 <= value <= 180.0:
        raise ValueError(f"--axis-deg {value} must be in [-180, 180]")
    return value


def _target(text: str) -> tuple[int, int, float]:
    try:
        grid, square = text.split(":")
        cols, rows = (int(v) for v in grid.lower().split("x"))
        square_mm = float(square)
    except ValueError:
        raise ValueError(f"--target {text!r} must be COLSxROWS:SQUARE_MM, e.g. 9x6:5") from None
    if cols < 2 or rows < 2 or not square_mm > 0:
        raise ValueError(f"--target {text!r}: at least 2x2 inner corners and a square > 0 mm")
    return cols, rows, square_mm


def _positive(name: str, text: str | None) -> float | None:
    if text is None:
        return None
    value = _number(name, text)
    if not value > 0:
        raise ValueError(f"{name} {value} must be > 0")
    return value


def _fraction(name: str, text: str) -> float:
    value = _number(name, text)
    if not 0.0 < value < 1.0:
        raise ValueError(f"{name} {value} must be in (0, 1)")
    return value


def register(commands: argparse._SubParsersAction) -> None:
    """Add ``track`` to the command parser."""
    p = commands.add_parser(
        "track",
        help=COMMANDS["track"],
        description="Track the capsule in a video file: scale from ArUco markers (or --mm-per-px), "
        "time zero from the sync LED, per-frame position with confidence, v_avg over a window.",
    )
    p.add_argument("video", help="video file (any format OpenCV reads)")
    p.add_argument("--marker-mm", default="10", help="edge of the ArUco markers' black square [mm] (default 10)")
    p.add_argument("--dictionary", default="DICT_4X4_50", help="OpenCV ArUco dictionary of the markers (default DICT_4X4_50)")
    p.add_argument("--mm-per-px", help="known scale [mm/px] instead of markers")
    p.add_argument("--axis-deg", help="coil axis direction, counter-clockwise from image +x [deg] (default: from the markers)")
    p.add_argument("--no-perspective", action="store_true", help="uniform scale even with four markers (no homography)")
    p.add_argument("--target", help="chessboard on the bench in the first frame, COLSxROWS:SQUARE_MM (inner corners), for the plane homography")
    p.add_argument("--camera-model", help="JSON with camera_matrix and dist_coeffs (OpenCV calibration) to undo lens distortion")
    p.add_argument("--roi", help="capsule box in the first frame x,y,w,h [px] (default: found automatically)")
    p.add_argument("--window", help="v_avg window t0:t1 [s from the first sync pulse]")
    p.add_argument("--velocity", choices=("savgol", "central"), default="savgol", help="per-frame velocity estimator")
    p.add_argument("--min-confidence", default="0.6", help="normalised correlation below which a frame is lost (0..1)")
    p.add_argument("--out", required=True, help="CSV file to write (t [s], x, y [mm], confidence, sigma_x [mm], lost)")
    p.add_argument("--plot", help="image of displacement and velocity to write (PNG, SVG, PDF)")
    p.add_argument("--json", action="store_true", help="print one JSON object with the results")
    p.set_defaults(handler=run)


def _frame_bar():
    """A progress bar of the frames tracked on stderr, and the callback that moves it."""
    from tqdm import tqdm

    bar = tqdm(unit="frame", file=sys.stderr, leave=False)

    def progress(done: int, total: int | None) -> None:
        if total and bar.total != total:
            bar.total = total
        bar.update(done - bar.n)

    return bar, progress


def run(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """Track, write the CSV (and plot), print the figures; 2 on bad input (a progress bar
    only when stderr is a terminal: otherwise tqdm is not even imported)."""
    from tracking import load_camera_model, track_video

    bar, progress = _frame_bar() if sys.stderr.isatty() else (None, None)
    try:
        options = dict(
            marker_mm=_positive("--marker-mm", args.marker_mm),
            mm_per_px=_positive("--mm-per-px", args.mm_per_px),
            axis_deg=None if args.axis_deg is None else _angle(args.axis_deg),
            target=None if args.target is None else _target(args.target),
            roi=None if args.roi is None else _box(args.roi),
            window=None if args.window is None else _window(args.window),
            min_confidence=_fraction("--min-confidence", args.min_confidence),
        )
        camera_matrix, dist_coeffs = load_camera_model(args.camera_model) if args.camera_model else (None, None)
        result = track_video(
            args.video, camera_matrix=camera_matrix, dist_coeffs=dist_coeffs, dictionary=args.dictionary,
            perspective=not args.no_perspective, velocity_method=args.velocity, progress=progress, **options,
        )
        result.to_csv(args.out)
        if args.plot:
            result.plot(args.plot)
    except (ValueError, OSError) as exc:
        print(f"capsule-rig track: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if bar is not None:
            bar.close()
    summary = result.summary()
    if args.json:
        print(json.dumps(summary, allow_nan=False, default=_plain))
    else:
        print(f"v_avg = {result.v_avg_mm_s:.4f} ± {result.v_avg_sigma_mm_s:.4f} mm/s over "
              f"{result.window_s[0]:.3f}:{result.window_s[1]:.3f} s")
        print(f"scale = {result.mm_per_px:.6f} mm/px ({result.scale_source}, ±{100 * result.scale_rel_sigma:.3f} %)")
        print(f"frames = {result.frames}, lost = {result.frames_lost}"
              + ("" if result.sync_time_s is None else f", sync at {result.sync_time_s:.4f} s"))
        for w in result.warnings:
            print(f"warning: {w}", file=sys.stderr)
    return 0


def _plain(value):
    import numpy as np

    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")
