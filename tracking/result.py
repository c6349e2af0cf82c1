"""What tracking a video gives: plain arrays per frame and the summary figures."""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

CSV_COLUMNS = ("t", "x", "y", "confidence", "sigma_x", "lost")


def _fmt(value: float) -> str:
    return format(value, ".5f") if np.isfinite(value) else ""


@dataclass
class TrackResult:
    """Per-frame arrays (length ``frames``) and summary of one tracked video.

    Times ``t_s`` are seconds from time zero: the first sync-LED pulse when it was
    seen (``sync_time_s`` on the video clock), else the first frame. ``x_mm`` is the
    capsule displacement along the coil axis from its first tracked position (forward
    positive), ``y_mm`` across it; both NaN in lost frames. ``x_px, y_px`` are image
    positions of the tracked reference point.
    """

    t_s: np.ndarray
    frame_time_s: np.ndarray
    x_px: np.ndarray
    y_px: np.ndarray
    x_mm: np.ndarray
    y_mm: np.ndarray
    sigma_x_mm: np.ndarray
    confidence: np.ndarray
    lost: np.ndarray
    velocity_mm_s: np.ndarray
    v_avg_mm_s: float
    v_avg_sigma_mm_s: float
    window_s: tuple[float, float]
    mm_per_px: float
    scale_rel_sigma: float
    scale_source: str
    fps: float
    sync_time_s: float | None
    method: str
    warnings: list[str] = field(default_factory=list)

    @property
    def frames(self) -> int:
        """Number of frames read."""
        return int(self.t_s.size)

    @property
    def frames_lost(self) -> int:
        """Number of frames without a trusted position."""
        return int(np.count_nonzero(self.lost))

    def lost_intervals(self) -> list[tuple[float, float]]:
        """Runs of lost frames as (first, last) times [s]."""
        out = []
        idx = np.flatnonzero(self.lost)
        if idx.size:
            breaks = np.flatnonzero(np.diff(idx) > 1)
            starts = np.concatenate([[idx[0]], idx[breaks + 1]])
            ends = np.concatenate([idx[breaks], [idx[-1]]])
            out = [(float(self.t_s[a]), float(self.t_s[b])) for a, b in zip(starts, ends)]
        return out

    def summary(self) -> dict:
        """The figures of the track as JSON-ready values (units in the names)."""
        return {
            "velocity_mm_s": self.v_avg_mm_s,
            "velocity_uncertainty_mm_s": self.v_avg_sigma_mm_s,
            "window_s": list(self.window_s),
            "mm_per_px": self.mm_per_px,
            "mm_per_px_rel_uncertainty": self.scale_rel_sigma,
            "scale_source": self.scale_source,
            "fps": self.fps,
            "frames": self.frames,
            "frames_lost": self.frames_lost,
            "lost_intervals_s": [list(i) for i in self.lost_intervals()],
            "sync_time_s": self.sync_time_s,
            "displacement_mm": float(np.nanmax(self.x_mm) - np.nanmin(self.x_mm)) if np.any(np.isfinite(self.x_mm)) else None,
            "method": self.method,
            "warnings": list(self.warnings),
        }

    def to_csv(self, path: str | Path) -> Path:
        """Write t [s], x, y [mm], confidence, sigma_x [mm], lost (Tracker-style columns t, x, y).

        Lost frames have empty x, y."""
        path = Path(path)
        with path.open("w", newline="", encoding="utf-8") as fh:
            out = csv.writer(fh)
            out.writerow(CSV_COLUMNS)
            for t, x, y, c, s, lost in zip(self.t_s, self.x_mm, self.y_mm, self.confidence, self.sigma_x_mm, self.lost):
                out.writerow([f"{t:.6f}", _fmt(x), _fmt(y), f"{c:.4f}", _fmt(s), int(lost)])
        return path

    def plot(self, path: str | Path) -> Path:
        """Save displacement and velocity over time as an image (PNG, SVG or PDF)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5.5))
        ax1.plot(self.t_s, self.x_mm, lw=1.0, label="X_c")
        if self.frames_lost:
            ax1.plot(self.t_s[self.lost], np.zeros(self.frames_lost), "rx", ms=3, label="lost")
        ax1.axvspan(*self.window_s, color="0.9", zorder=0, label="v_avg window")
        ax1.set_ylabel("displacement along axis [mm]")
        ax1.set_title(f"v_avg = {self.v_avg_mm_s:.4g} ± {self.v_avg_sigma_mm_s:.2g} mm/s")
        ax1.legend(loc="best", fontsize=8)
        ax2.plot(self.t_s, self.velocity_mm_s, lw=0.8)
        ax2.set_ylabel("velocity [mm/s]")
        ax2.set_xlabel("time from sync [s]" if self.sync_time_s is not None else "time [s]")
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return Path(path)
