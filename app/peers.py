"""The peer controllers' gains, committed as data (data/controllers/NAME.toml), and the
step that runs one of them in the loop's place of eq. 23 (control/controllers.py)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from wmrtrack.app.config import DATA_DIR, read_toml
from wmrtrack.app.errors import UserError
from wmrtrack.control.controllers import KanayamaGains, RppGains, StanleyGains

PEER_GAINS: dict[str, type] = {"kanayama": KanayamaGains, "rpp": RppGains, "stanley": StanleyGains}
CONTROLLER_DIR = DATA_DIR / "controllers"


def peer_gains(name: str, values: dict[str, Any] | None = None, path: Path | None = None) -> Any:
    """The gains of peer ``name``: data/controllers/NAME.toml (or ``path``), then ``values``."""
    cls = PEER_GAINS[name]
    file = path or CONTROLLER_DIR / f"{name}.toml"
    raw: dict[str, Any] = read_toml(file).get("gains", {}) if file.exists() else {}
    raw = {**raw, **(values or {})}
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(raw) - known)
    if unknown:
        raise UserError(f"{file}: unknown gain {unknown[0]!r} (known: {', '.join(sorted(known))})")
    for k, v in raw.items():
        if isinstance(v, bool) or not isinstance(v, int | float) or not v > 0:
            raise UserError(f"{file}: gain {k} must be a positive number, got {v!r}")
    return cls(**{k: float(v) for k, v in raw.items()})
