"""The capsule's motion as the camera needs it: position Xc(t) and the sync signal."""

from __future__ import annotations

from typing import Callable

import numpy as np

PositionFn = Callable[[np.ndarray], np.ndarray]
SyncFn = Callable[[np.ndarray], np.ndarray]


class Trajectory:
    """Capsule displacement along the coil axis over time, with the excitation's sync.

    Either sampled (``t_s`` [s] ascending, ``xc_m`` [m], linear interpolation, held
    constant outside the samples; ``sync`` a boolean array of the same length, held
    from each sample to the next) or live (:meth:`from_functions`, for a world that is
    being simulated while the camera films it).
    """

    def __init__(self, t_s, xc_m, sync=None):
        t = np.asarray(t_s, dtype=np.float64)
        x = np.asarray(xc_m, dtype=np.float64)
        if t.ndim != 1 or t.shape != x.shape or t.size < 1:
            raise ValueError(f"t_s and xc_m must be 1-D arrays of equal length, got shapes {t.shape} and {x.shape}")
        if np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0))
            raise ValueError(f"t_s must be strictly increasing, got t_s[{i}] = {t[i]:g} s then t_s[{i + 1}] = {t[i + 1]:g} s")
        self.t_s, self.xc_m = t, x
        if sync is None or callable(sync):
            self._sync_fn = sync
            self._sync = None
        else:
            s = np.asarray(sync, dtype=bool)
            if s.shape != t.shape:
                raise ValueError(f"sync must have the shape of t_s {t.shape}, got {s.shape}")
            self._sync_fn, self._sync = None, s
        self._position_fn = None

    @classmethod
    def from_functions(cls, position: PositionFn, sync: SyncFn | None = None) -> "Trajectory":
        """A live trajectory: ``position(t) -> Xc [m]`` and ``sync(t) -> bool``, both vectorised over t [s]."""
        obj = cls([0.0], [0.0], sync)
        obj._position_fn = position
        return obj

    def extend(self, t_s, xc_m, sync=None) -> None:
        """Append later samples (a world that steps and hands over what it computed).

        ``sync`` is required (same length) when the trajectory was made with a sync array.
        """
        if self._position_fn is not None:
            raise ValueError("a live trajectory made from functions cannot be extended with samples")
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        x = np.atleast_1d(np.asarray(xc_m, dtype=np.float64))
        if t.shape != x.shape:
            raise ValueError(f"extend needs t_s and xc_m of equal length, got shapes {t.shape} and {x.shape}")
        if np.any(np.diff(np.concatenate([self.t_s[-1:], t])) <= 0):
            raise ValueError(
                f"extend needs t_s increasing strictly after the last sample {self.t_s[-1]:g} s, got t_s from {t[0]:g} s"
            )
        if self._sync is not None:
            if sync is None or np.shape(sync) != t.shape:
                raise ValueError(f"sync must have the shape of t_s {t.shape}, got {np.shape(sync)}")
            self._sync = np.concatenate([self._sync, np.asarray(sync, dtype=bool)])
        self.t_s, self.xc_m = np.concatenate([self.t_s, t]), np.concatenate([self.xc_m, x])

    @property
    def t_end(self) -> float | None:
        """Last sample time [s], None for a live trajectory."""
        return None if self._position_fn is not None else float(self.t_s[-1])

    def position(self, t: np.ndarray) -> np.ndarray:
        """Xc at times t [m]."""
        t = np.asarray(t, dtype=np.float64)
        if self._position_fn is not None:
            return np.asarray(self._position_fn(t), dtype=np.float64)
        return np.interp(t, self.t_s, self.xc_m)

    def sync_on(self, t: np.ndarray) -> np.ndarray:
        """Whether the excitation runs at times t."""
        t = np.asarray(t, dtype=np.float64)
        if self._sync_fn is not None:
            return np.asarray(self._sync_fn(t), dtype=bool)
        if self._sync is None:
            return np.zeros(t.shape, dtype=bool)
        idx = np.searchsorted(self.t_s, t, side="right") - 1
        return np.where(idx >= 0, self._sync[np.clip(idx, 0, None)], False)
