"""The odometry calibration the particle filter learns (wheel and track scale factors), and its file in the state directory.

The calibration (`base.Calibration`) is the cloud's weighted mean and SD of
the three scale factors. `save_calibration` writes it as JSON atomically (a temporary file in
the same directory, fsync'd, renamed over the old one), so a power cut
leaves the old file or the new one, never half of one. `load_calibration`
reads it back; a missing file is the first start (None), and an unreadable,
malformed or implausible one is logged as a warning and also gives None:
the filter then starts from its configured prior, never crashes.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from dataclasses import asdict
from pathlib import Path

import structlog
from pydantic import BaseModel, ConfigDict, Field, FiniteFloat, ValidationError

from wheelchaird.localisation.base import Calibration

log = structlog.get_logger(__name__)

FILE_NAME = "calibration.json"
# The SD below which a scale factor counts as learnt (the particle filter's calibration state "converged").
CONVERGED_SD = 0.005


class _CalibrationFile(BaseModel):
    """calibration.json: version 1."""

    model_config = ConfigDict(extra="forbid")
    version: int = Field(1, ge=1, le=1)
    left: FiniteFloat = Field(gt=0.5, lt=1.5)
    right: FiniteFloat = Field(gt=0.5, lt=1.5)
    track: FiniteFloat = Field(gt=0.5, lt=1.5)
    sd_left: FiniteFloat = Field(gt=0.0, lt=0.5)
    sd_right: FiniteFloat = Field(gt=0.0, lt=0.5)
    sd_track: FiniteFloat = Field(gt=0.0, lt=0.5)


def load_calibration(state_dir: Path | None) -> Calibration | None:
    """The calibration saved in `state_dir`, or None (first start, or a bad file: logged, never raised)."""
    if state_dir is None:
        return None
    path = Path(state_dir) / FILE_NAME
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        log.warning("calibration_unreadable", path=str(path), error=str(exc))
        return None
    try:
        data = _CalibrationFile.model_validate(json.loads(text))
    except (ValueError, ValidationError) as exc:  # JSONDecodeError is a ValueError
        first = str(exc).splitlines()[0]
        log.warning("calibration_corrupt", path=str(path), error=first, action="starting from the prior")
        return None
    return Calibration(data.left, data.right, data.track, data.sd_left, data.sd_right, data.sd_track)


def save_calibration(state_dir: Path | None, calibration: Calibration) -> bool:
    """Write the calibration atomically into `state_dir`; False (logged) if it cannot be written."""
    if state_dir is None:
        return False
    values = asdict(calibration)
    if not all(math.isfinite(v) for v in values.values()):
        log.warning("calibration_not_saved", reason="non-finite")
        return False
    try:
        body = _CalibrationFile(**values).model_dump_json()
    except ValidationError as exc:
        log.warning("calibration_not_saved", reason=str(exc).splitlines()[0])
        return False
    directory = Path(state_dir)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=".calibration.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                f.write(body + "\n")
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, directory / FILE_NAME)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError as exc:
        log.warning("calibration_not_saved", path=str(directory / FILE_NAME), error=str(exc))
        return False
    return True
