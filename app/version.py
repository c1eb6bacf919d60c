"""The program's own version, from the installed package's metadata (pyproject.toml's)."""

from __future__ import annotations

from importlib import metadata


def program_version() -> str:
    """``wmrtrack``'s version, or "unknown" when the package is not installed."""
    try:
        return metadata.version("wmrtrack")
    except metadata.PackageNotFoundError:
        return "unknown"
