"""Bench fits for the API: a CSV upload kept in the data folder, fitted, merged into the calibration file."""

from __future__ import annotations

import hashlib
import re
import threading
import time
from pathlib import Path
from typing import Any

from calibration import CalibrationFile, fit_file
from calibration.options import FitOptionError, FitOptions, Kind

__all__ = ["CalibrationBook", "FitOptionError", "FitOptions", "Kind"]

UPLOAD_DIR = "calibration-data"
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")


class CalibrationBook:
    """The calibration file in force and the bench data uploaded for it, in the data folder."""

    def __init__(self, path: Path, data_dir: Path) -> None:
        self.path = path
        self.upload_dir = data_dir / UPLOAD_DIR
        self._lock = threading.Lock()

    def current(self) -> CalibrationFile:
        """The file's content, or the nominal calibration when there is no file yet."""
        return CalibrationFile.load(self.path) if self.path.exists() else CalibrationFile.nominal()

    def fit(self, kind: Kind, filename: str, content: bytes, options: dict[str, Any]) -> tuple[dict, Path]:
        """Keep the upload, fit it, merge the result into the file; the result and the kept CSV."""
        self.upload_dir.mkdir(parents=True, exist_ok=True)
        digest = hashlib.sha256(content).hexdigest()[:12]
        stem = _UNSAFE.sub("_", Path(filename or "upload.csv").name).strip("._") or "upload.csv"
        kept = self.upload_dir / f"{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}-{kind}-{digest}-{stem}"
        kept.write_bytes(content)
        result = fit_file(kind, kept, **options)
        with self._lock:
            self.current().with_result(result).save(self.path)
        return result.to_json(), kept
