"""The calibration package's error type."""

from __future__ import annotations


class CalibrationError(ValueError):
    """Calibration input or file that cannot be used; the message names the culprit."""
