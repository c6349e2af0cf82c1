"""The sync LED: lit while the excitation runs, so its first lighting is time zero."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Sampling grid of the LED search [px]: rows cost memory traffic, columns within a row
# are nearly free, so the grid is denser across; an LED spot of >= 15 px is seen.
_ROW_STRIDE = 12
_COL_STRIDE = 6
_MIN_STEP = 60.0
_SEARCH_FRAMES = 36000


@dataclass(frozen=True)
class SyncEvent:
    """When the LED first lit [s, video clock], the frame it appeared in, and where [px]."""

    t_s: float
    frame: int
    position_px: tuple[float, float]


class LedRecorder:
    """Keeps a coarse grid of green samples of each frame (or the mean of a given LED box).

    Without a box the LED is found afterwards as the compact patch that steps up the
    most, away from where the capsule went. Only the first ``max_frames`` frames
    (default ``_SEARCH_FRAMES``) are kept, so the excitation must start within them.
    """

    def __init__(self, roi: tuple[int, int, int, int] | None = None, max_frames: int | None = None):
        self.roi = roi
        self.max_frames = _SEARCH_FRAMES if max_frames is None else int(max_frames)
        self.samples: list[np.ndarray] = []

    def add(self, frame: np.ndarray) -> None:
        """Record one frame: BGR (its green) or grey (its brightness)."""
        if len(self.samples) >= self.max_frames:
            return
        if self.roi is not None:
            x, y, w, h = self.roi
            self.samples.append(np.array([frame[y:y + h, x:x + w].mean()], np.float32))
        else:
            rows = np.ascontiguousarray(frame[_ROW_STRIDE // 2::_ROW_STRIDE])  # then the gather stays in cache
            grid = rows[:, _COL_STRIDE // 2::_COL_STRIDE]
            self.samples.append((grid if grid.ndim == 2 else grid[..., 1]).copy())

    def first_pulse(self, times_s: np.ndarray, exposure_s: float, capsule_boxes_px: list[tuple[float, float, float, float]]) -> SyncEvent | None:
        """Time the LED first lit, or None when no LED lights up in the recording.

        A frame integrates the LED over its exposure centred on its timestamp, so the
        fraction of the step reached in the first lit frame places the onset inside it;
        an onset that fell between two exposures (short shutter) is put midway between
        the last dark and the first lit exposure.
        """
        if len(self.samples) < 3:
            return None
        stack = np.stack(self.samples)
        n = len(stack)
        if self.roi is not None:
            signal = stack[:, 0]
            where = (self.roi[0] + self.roi[2] / 2.0, self.roi[1] + self.roi[3] / 2.0)
        else:
            signal, where = self._led_signal(stack, capsule_boxes_px)
            if signal is None:
                return None
        off = float(np.median(signal[: max(2, min(5, n // 4))]))
        on_level = float(np.max(signal))
        if on_level - off < _MIN_STEP:
            return None
        half = off + 0.5 * (on_level - off)
        k = int(np.argmax(signal > half))
        following = signal[k:k + 8]
        on = float(np.median(following[following > half]))
        fraction = np.clip((signal - off) / (on - off), 0.0, 1.0)
        j = k - 1 if k > 0 and fraction[k - 1] > 0.05 else k
        t_on = times_s[j] + exposure_s / 2.0 - float(fraction[j]) * exposure_s
        if fraction[j] > 0.95 and j > 0:
            dark_end = times_s[j - 1] + exposure_s / 2.0
            t_on = 0.5 * (dark_end + t_on) if dark_end < t_on else t_on
        return SyncEvent(float(t_on), int(j), (float(where[0]), float(where[1])))

    def _led_signal(self, stack: np.ndarray, boxes) -> tuple[np.ndarray | None, tuple[float, float]]:
        n, gh, gw = stack.shape
        base = np.median(stack[: max(2, min(5, n // 4))], axis=0)
        rise = stack.max(axis=0) - base
        for x, y, w, h in boxes:
            c0, c1 = int((x - _COL_STRIDE) // _COL_STRIDE), int((x + w + _COL_STRIDE) // _COL_STRIDE) + 1
            r0, r1 = int((y - _ROW_STRIDE) // _ROW_STRIDE), int((y + h + _ROW_STRIDE) // _ROW_STRIDE) + 1
            rise[max(r0, 0):max(r1, 0), max(c0, 0):max(c1, 0)] = 0
        if rise.max() < _MIN_STEP:
            return None, (0.0, 0.0)
        r, c = np.unravel_index(int(np.argmax(rise)), rise.shape)
        patch = np.zeros_like(rise, dtype=bool)
        patch[max(r - 3, 0):r + 4, max(c - 6, 0):c + 7] = True
        cells = patch & (rise > 0.5 * rise[r, c])
        signal = stack[:, cells].mean(axis=1)
        rows, cols = np.nonzero(cells)
        return signal, (float(cols.mean() * _COL_STRIDE + _COL_STRIDE // 2),
                        float(rows.mean() * _ROW_STRIDE + _ROW_STRIDE // 2))
