"""`wmrtrack sweep`: deterministic cells whatever the workers, one-line errors, nothing
half-written."""

from __future__ import annotations

import json
from pathlib import Path

from wmrtrack.app.cli import main

SPEC = """scenarios = ["paper"]
camera = "none"
seeds = [0]

[grid]
"gains.k4" = [25.0, 50.0]
"""


def _write(tmp_path: Path, text: str) -> Path:
    spec = tmp_path / "spec.toml"
    spec.write_text(text)
    return spec


def test_results_do_not_depend_on_the_workers(tmp_path: Path) -> None:
    spec = _write(tmp_path, SPEC)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "a"), "--jobs", "1", "--quiet"]) == 0
    assert main(["sweep", str(spec), "--out", str(tmp_path / "b"), "--jobs", "2", "--quiet"]) == 0
    a = json.loads((tmp_path / "a" / "sweep.json").read_text())
    b = json.loads((tmp_path / "b" / "sweep.json").read_text())
    assert a == b and len(a["rows"]) == 2
    assert {p.name for p in (tmp_path / "a").iterdir()} == {
        "sweep.csv",
        "sweep.json",
        "tradeoff.png",
    }


def test_bad_specs_are_one_line_errors_and_write_nothing(tmp_path: Path, capsys) -> None:
    cases = [
        ('colour = "red"\n' + SPEC, "unknown key 'colour'"),
        (SPEC.split("[grid]")[0] + "[grid]\n", "the grid is empty"),
        (SPEC.replace('"gains.k4"', '"gains.k9"'), "k9"),
    ]
    for i, (text, message) in enumerate(cases):
        out = tmp_path / f"out{i}"
        assert main(["sweep", str(_write(tmp_path, text)), "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err
        assert not out.exists()
