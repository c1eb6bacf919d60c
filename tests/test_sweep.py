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


KANAYAMA = """"control.controller" = ["kanayama"]
"peer.ky" = [100.0, 400.0]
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
        ".wmrtrack-output",
    }
    # a second sweep replaces its own earlier output whole
    assert main(["sweep", str(spec), "--out", str(tmp_path / "a"), "--jobs", "1", "--quiet"]) == 0


def test_bad_specs_are_one_line_errors_and_write_nothing(tmp_path: Path, capsys) -> None:
    cases = [
        ('colour = "red"\n' + SPEC, "unknown key 'colour'"),
        (SPEC.split("[grid]")[0] + "[grid]\n", "the grid is empty"),
        (SPEC.replace('"gains.k4"', '"gains.k9"'), "k9"),
        # a value the config refuses is named with the spec, not as a `--set`
        (SPEC.replace("25.0, 50.0", "-1.0"), "spec.toml: grid: gains.k4 = -1.0 is out of range"),
        # a peer's gain: only with that peer running, only its own gains, only positive
        (SPEC.replace('"gains.k4"', '"peer.ky"'), "peer.ky is a peer controller's gain"),
        (SPEC + KANAYAMA.replace("ky", "kz"), "spec.toml: grid: kanayama: unknown gain 'kz'"),
        (SPEC + KANAYAMA.replace("100.0, 400.0", "-3.0"), "kanayama: gain ky must be a positive"),
        # 1000 × 1000 values: refused at once with its size, not validated for minutes
        (
            SPEC.replace("25.0, 50.0", ", ".join(["1.0"] * 1000))
            + '"gains.k2" = ['
            + ", ".join(["1.0"] * 1000)
            + "]\n",
            "1000000 runs",
        ),
    ]
    for i, (text, message) in enumerate(cases):
        out = tmp_path / f"out{i}"
        assert main(["sweep", str(_write(tmp_path, text)), "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err
        assert not out.exists()


def test_out_follows_the_output_rules_before_any_cell_runs(tmp_path: Path, capsys) -> None:
    """--out like sim's: another program's folder, a file, the spec itself or an unwritable
    place is refused (exit 2, one line) and left byte-identical; nothing is half-written."""
    spec = _write(tmp_path, SPEC)
    spec_bytes = spec.read_bytes()
    foreign = tmp_path / "results"
    foreign.mkdir()
    (foreign / "sweep.csv").write_text("my own results\n")
    a_file = tmp_path / "notes.txt"
    a_file.write_text("keep me\n")
    for out, message in [
        (foreign, "holds no earlier wmrtrack output"),
        (a_file, "exists and is not a folder"),
        (spec, "is the sweep spec"),
        (tmp_path, "lies inside --out"),
        (Path("/proc/wmrtrack-sweep"), "cannot write the output folder"),
    ]:
        assert main(["sweep", str(spec), "--out", str(out), "--jobs", "1", "--quiet"]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err, err
    assert (foreign / "sweep.csv").read_text() == "my own results\n"
    assert sorted(p.name for p in foreign.iterdir()) == ["sweep.csv"]
    assert a_file.read_text() == "keep me\n"
    assert spec.read_bytes() == spec_bytes
    assert not [p for p in tmp_path.iterdir() if "wmrtrack-tmp" in p.name]


def test_jobs_has_a_range(tmp_path: Path, capsys) -> None:
    spec = _write(tmp_path, SPEC)
    for jobs in ("0", "-3", "100000", "two"):
        assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--jobs", jobs]) == 2
        err = capsys.readouterr().err.strip()
        assert "--jobs" in err and "\n" not in err
    assert not (tmp_path / "o").exists()


def test_a_synthetic_camera_sweep_runs_vision_in_each_cell(tmp_path: Path) -> None:
    """camera = "synthetic": each cell is the default `sim` (renderer and vision in the
    loop). A 7 s scenario keeps it short: the paper's start, line and the first 60° of arc
    (the figures are taken after settle, from the first curvature change)."""
    scenario = tmp_path / "short.toml"
    scenario.write_text(
        'name = "short"\nduration_s = 7.0\n[path]\nstart_xy_m = [0.28, 0.40]\n'
        "start_heading_deg = 0.0\n"
        "segments = [{ line_m = 0.45 }, { arc_radius_m = 0.27, arc_angle_deg = 60.0 }]\n"
        "[robot_start]\npoint_xy_m = [0.27, 0.39]\nheading_deg = 5.0\n"
    )
    spec = _write(
        tmp_path,
        SPEC.replace('["paper"]', f'["{scenario}"]')
        .replace('"none"', '"synthetic"')
        .replace("25.0, 50.0", "50.0"),
    )
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--jobs", "1", "--quiet"]) == 0
    (row,) = json.loads((out / "sweep.json").read_text())["rows"]
    assert row["stop_reason"] == "duration" and row["settle_s"] is not None
    # scored with vision in the loop: tracking (sub-millimetre), not the zero of a robot that
    # never moved
    assert 0.0 < row["cross_track_rms_mm"] < 2.0


def test_the_ray_engine_without_ray_names_the_extra(tmp_path: Path, monkeypatch, capsys) -> None:
    """Ray is an optional extra: without it, --engine ray is one line naming what to install,
    exit 2, before anything is written; --address alone (no --engine ray) is refused too."""
    import sys

    spec = _write(tmp_path, SPEC)
    out = tmp_path / "o"
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    assert main(["sweep", str(spec), "--out", str(out), "--engine", "ray"]) == 2
    err = capsys.readouterr().err.strip()
    assert "pip install 'wmrtrack[ray]'" in err and "\n" not in err
    assert main(["sweep", str(spec), "--out", str(out), "--address", "ray://h:10001"]) == 2
    err = capsys.readouterr().err.strip()
    assert "needs --engine ray" in err and "\n" not in err
    assert not out.exists()


def test_a_peer_is_swept_by_its_own_gains_and_scored_on_its_own_point(tmp_path: Path) -> None:
    """``peer.*`` keys set the running peer's gains over data/controllers/NAME.toml; its rows
    carry the cross-track of the point it tracks (Kanayama's law: the axle), and "best" is
    chosen on that."""
    text = SPEC.replace('"gains.k4" = [25.0, 50.0]\n', KANAYAMA)
    spec = _write(tmp_path, text)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "k"), "--quiet"]) == 0
    got = json.loads((tmp_path / "k" / "sweep.json").read_text())
    rows = got["rows"]
    assert [r["peer.ky"] for r in rows] == [100.0, 400.0]
    assert {r["tracked_point"] for r in rows} == {"axle"}
    assert rows[0]["tracked_rms_mm"] != rows[1]["tracked_rms_mm"]  # the gain reached the law
    assert got["best"]["paper"] == min(rows, key=lambda r: r["tracked_rms_mm"])
