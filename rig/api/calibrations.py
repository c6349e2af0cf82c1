"""Bench fits for the API: a CSV upload fitted, kept in the data folder once accepted, merged into the calibration file."""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from calibration import CalibrationError, CalibrationFile
from calibration.fits import fit_table
from calibration.options import FitOptionError, FitOptions, Kind
from calibration.table import parse_bench_csv

__all__ = ["CalibrationBook", "FitOptionError", "FitOptions", "Kind"]

UPLOAD_DIR = "calibration-data"
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")


class CalibrationBook:
    """The calibration file in force and the bench data uploaded for it, in the data folder.

    Error messages name an upload by its filename and the calibration file by its name,
    never by a path on the server.
    """

    def __init__(self, path: Path, data_dir: Path) -> None:
        self.path = path
        self.upload_dir = data_dir / UPLOAD_DIR
        self._lock = threading.Lock()

    def current(self) -> CalibrationFile:
        """The file's content, or the nominal calibration when there is no file yet."""
        try:
            return CalibrationFile.load(self.path) if self.path.exists() else CalibrationFile.nominal()
        except CalibrationError as error:
            raise CalibrationError(str(error).replace(str(self.path), self.path.name)) from None

    def fit(self, kind: Kind, filename: str, content: bytes, options: dict[str, Any]) -> tuple[dict, Path]:
        """Fit the upload and merge the result into the file; the result and where the CSV is kept.

        Only an accepted upload is kept: a rejected one leaves nothing in the data folder.
        """
        shown = Path(filename or "upload.csv").name or "upload.csv"
        stem = _UNSAFE.sub("_", shown).strip("._") or "upload.csv"
        digest = hashlib.sha256(content).hexdigest()[:12]
        kept = self.upload_dir / f"{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}-{kind}-{digest}-{stem}"
        result = fit_table(kind, parse_bench_csv(content, shown), **options)
        result = dataclasses.replace(result, source_file=str(kept))
        with self._lock:
            merged = self.current().with_result(result)
            _write_atomically(kept, content)
            try:
                merged.save(self.path)
            except BaseException:
                kept.unlink(missing_ok=True)
                raise
        return result.to_json(), kept


def _write_atomically(path: Path, content: bytes) -> None:
    """``content`` at ``path``, whole or not at all (written beside it, then moved into place)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
    try:
        with os.fdopen(handle, "wb") as stream:
            stream.write(content)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
