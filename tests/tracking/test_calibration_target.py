"""Chessboard target: lens model from several views, plane homography from one."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sim_bench.camera import CameraConfig, SyntheticCamera, Trajectory
from tracking import calibrate_camera, load_camera_model, track_video
from tracking.calibrate import board_homography

W, H = 960, 540
K = np.array([[900.0, 0.0, 479.5], [0.0, 900.0, 269.5], [0.0, 0.0, 1.0]])
D = np.array([-0.12, 0.05, 0.0, 0.0, 0.0])
PATTERN, SQUARE_MM = (9, 6), 20.0


def _board_image(px_per_square: int = 40) -> np.ndarray:
    cols, rows = PATTERN[0] + 1, PATTERN[1] + 1
    cells = (np.add.outer(np.arange(rows), np.arange(cols)) % 2 == 0).astype(np.uint8) * 255
    board = cv2.resize(cells, (cols * px_per_square, rows * px_per_square), interpolation=cv2.INTER_NEAREST)
    return cv2.copyMakeBorder(board, px_per_square, px_per_square, px_per_square, px_per_square, cv2.BORDER_CONSTANT, value=255)


def _view(rvec, tvec_mm, px_per_square=40) -> np.ndarray:
    """The board seen by camera (K, D) at pose (rvec, tvec [mm]), drawn by inverse mapping."""
    board = _board_image(px_per_square)
    r, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
    mm_per_board_px = SQUARE_MM / px_per_square
    # board pixel (u, v) -> board mm (u - s) * mm_per_px with the first inner corner at mm (0, 0)
    to_mm = np.array([[mm_per_board_px, 0, -2 * SQUARE_MM], [0, mm_per_board_px, -2 * SQUARE_MM], [0, 0, 1]])
    plane_to_image = K @ np.column_stack([r[:, 0], r[:, 1], np.asarray(tvec_mm, dtype=np.float64)]) @ to_mm
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    und = cv2.undistortPoints(np.stack([xs.ravel(), ys.ravel()], 1).reshape(-1, 1, 2), K, D, P=K)
    src = cv2.perspectiveTransform(und, np.linalg.inv(plane_to_image)).reshape(H, W, 2).astype(np.float32)
    return cv2.remap(board, src[..., 0], src[..., 1], cv2.INTER_LINEAR, borderValue=128)


def test_lens_model_from_views_and_saved_for_the_tracker(tmp_path):
    poses = [((0.0, 0.0, 0.0), (-80, -50, 420)), ((0.35, 0.0, 0.0), (-80, -50, 430)),
             ((-0.3, 0.2, 0.05), (-90, -40, 450)), ((0.0, -0.4, 0.0), (-70, -55, 440)),
             ((0.25, 0.3, -0.1), (-100, -60, 480))]
    model = calibrate_camera([_view(r, t) for r, t in poses], PATTERN, SQUARE_MM)
    assert model.views == 5 and model.rms_px < 0.3
    assert model.camera_matrix[0, 0] == pytest.approx(900.0, rel=0.02)
    assert model.dist_coeffs[0] == pytest.approx(D[0], abs=0.02)
    k, d = load_camera_model(model.save(tmp_path / "cam.json"))
    np.testing.assert_allclose(k, model.camera_matrix)


def test_board_on_the_bench_gives_the_plane_homography():
    gray = _view((0.15, 0.0, 0.0), (-80, -50, 420))
    und = lambda p: cv2.undistortPoints(p.reshape(-1, 1, 2), K, D, P=K).reshape(-1, 2)
    h, rms = board_homography(gray, PATTERN, SQUARE_MM, und)
    assert rms < 0.05
    corners = cv2.findChessboardCorners(gray, PATTERN)[1].reshape(-1, 2)
    mm = cv2.perspectiveTransform(und(corners).reshape(-1, 1, 2), h).reshape(-1, 2)
    assert np.linalg.norm(mm[1] - mm[0]) == pytest.approx(SQUARE_MM, rel=0.01)


def test_track_video_uses_a_target_in_the_first_frame():
    cam = SyntheticCamera(CameraConfig(width=640, height=360, px_per_mm=5.0, marker_mm=8.0))
    frames = list(cam.frames(Trajectory(np.array([0.0, 1.0]), np.array([0.0, 5e-3])), duration_s=0.4))
    first = frames[0][0].copy()
    board = _board_image(10)
    first[5:5 + board.shape[0], 110:110 + board.shape[1]] = board[..., None]
    frames[0] = (first, frames[0][1])
    r = track_video(iter(frames), target=(9, 6, 2.0), sync=False)
    assert r.scale_source == "9x6 chessboard"
    assert r.mm_per_px == pytest.approx(0.2, rel=0.01)
    assert r.v_avg_mm_s == pytest.approx(5.0, rel=0.03)
