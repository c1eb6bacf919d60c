"""Errors that are the user's to fix: the CLI prints them on one line and exits non-zero."""

from __future__ import annotations

EXIT_SAFETY_STOP = 5  # a run (live or simulated) that a safety stop ended


class UserError(Exception):
    """A mistake in the command line, a file or the setup, with the exit code to use.

    Exit codes: 2 bad input (usage, file, config); 3 no marker / nothing detected;
    4 hardware not reachable; 5 a safety stop ended the run.
    """

    def __init__(self, message: str, exit_code: int = 2) -> None:
        super().__init__(message)
        self.exit_code = exit_code
