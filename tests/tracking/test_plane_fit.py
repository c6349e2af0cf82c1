"""The plane fit's least-squares solver finds SciPy's minimum, and the perspective fit
recovers a known homography's scale without importing ``scipy.optimize``."""

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest
from scipy.optimize import least_squares

from tracking.markers import levenberg_marquardt, perspective_fit


def test_levenberg_marquardt_reaches_scipys_minimum_of_a_curved_problem():
    t = np.linspace(0.0, 3.0, 40)
    rng = np.random.default_rng(3)
    y = 2.5 * np.exp(-1.3 * t) * np.cos(4.0 * t + 0.4) + rng.normal(0.0, 0.01, t.size)

    def residuals(p):
        return p[0] * np.exp(-p[1] * t) * np.cos(p[2] * t + p[3]) - y

    x, fun = levenberg_marquardt(residuals, np.array([2.0, 1.0, 3.8, 0.0]))
    reference = least_squares(residuals, np.array([2.0, 1.0, 3.8, 0.0]), method="lm")
    assert x == pytest.approx(reference.x, rel=1e-6)
    assert fun @ fun == pytest.approx(reference.fun @ reference.fun, rel=1e-9)


def _marker(h: np.ndarray, cx: float, cy: float, angle: float, edge_mm: float) -> np.ndarray:
    half = edge_mm / 2
    square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    return cv2.perspectiveTransform((square @ rotation.T + [cx, cy]).reshape(-1, 1, 2), h).reshape(-1, 2)


def test_perspective_fit_recovers_the_plane_without_scipy_optimize():
    mm_to_px = np.array([[7.0, 0.3, 300.0], [0.1, 6.6, 200.0], [2e-4, 1e-4, 1.0]])
    centres = [(0, 0, 0.1), (60, 3, 0.0), (4, 45, -0.1), (62, 48, 0.05), (30, 24, 0.2)]
    markers = {i: _marker(mm_to_px, *c, 8.0) for i, c in enumerate(centres)}
    code = ("import sys, json, numpy as np\nfrom tracking.markers import perspective_fit\n"
            f"m = {{k: np.array(v) for k, v in {({k: v.tolist() for k, v in markers.items()})!r}.items()}}\n"
            "fit = perspective_fit(m, 8.0)\n"
            "print(json.dumps(['scipy.optimize' in sys.modules, fit.residual_px]))\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    imported, residual_px = json.loads(done.stdout.strip().splitlines()[-1])
    assert not imported and residual_px < 1e-6
    fit = perspective_fit(markers, 8.0)
    assert fit.residual_px < 1e-6
    px = np.stack([markers[0][0], markers[3][2]])
    mm = cv2.perspectiveTransform(px.reshape(-1, 1, 2), fit.homography).reshape(-1, 2)
    truth = cv2.perspectiveTransform(px.reshape(-1, 1, 2), np.linalg.inv(mm_to_px)).reshape(-1, 2)
    assert np.linalg.norm(mm[1] - mm[0]) == pytest.approx(np.linalg.norm(truth[1] - truth[0]), rel=1e-6)
