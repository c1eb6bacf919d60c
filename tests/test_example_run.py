"""The shipped example recording replays on a fresh checkout and matches what it recorded
(process replay: a change in perception or control shows up here as a divergence)."""

from __future__ import annotations

import json
from pathlib import Path

from wmrtrack.app.cli import main

EXAMPLE = Path(__file__).resolve().parents[1] / "data" / "example-run"


def test_example_recording_replays_and_checks(tmp_path: Path) -> None:
    assert main(["replay", str(EXAMPLE), "--out", str(tmp_path), "--check", "--quiet"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["frames"] == 31 and summary["check"]["passed"]
    assert {p.name for p in (tmp_path / "plots").iterdir()} >= {"fig4_errors.png", "fig9_xy.png"}
