"""User-facing errors: the CLI prints their message as one line and exits with code 2."""
from __future__ import annotations


class UavsecError(Exception):
    """An error caused by user input (a file, field, option or row); never a bug."""

    exit_code = 2


class ConfigError(UavsecError):
    """A configuration value or file is invalid."""


class InputFileError(UavsecError):
    """An input file (plan CSV, run directory, checkpoint, MCAP) is unreadable or invalid."""


class TrainingDiverged(UavsecError):
    """Training produced NaN or inf; the last good checkpoint is kept."""
