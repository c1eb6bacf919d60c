"""`wmrtrack sweep --engine ray`: the same rows as the local engine, a lost worker retried,
a cluster that does not answer refused on one line with exit 4.

Each test starts Ray itself (a local instance through the command, ~3 s) and shuts it down.
Skipped only where Ray is not installed; CI installs it (`.[test,ray]`), so there they run.
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from wmrtrack.app.cli import main
from wmrtrack.app.commands import sweep

pytest.importorskip("ray")

K2 = [250.0, 500.0, 1000.0, 2000.0]
K4 = [12.5, 25.0, 50.0, 100.0]
LATENCY_S = [0.0333333, 0.0666667]
# the paper's path cut to 8 s (past the settle, into the arc): a sim of 0.3 s, not 1 s,
# so that 32 cells on each engine stay a few seconds
SHORT_SCENARIO = """name = "paper-8s"
duration_s = 8.0

[path]
start_xy_m = [0.28, 0.40]
start_heading_deg = 0.0
segments = [{ line_m = 0.5 }, { arc_radius_m = 0.27, arc_angle_deg = 180.0 }]

[robot_start]
point_xy_m = [0.27, 0.39]
heading_deg = 5.0
"""


def _spec(tmp_path: Path, grid: dict[str, list[float]]) -> Path:
    scenario = tmp_path / "paper-8s.toml"
    scenario.write_text(SHORT_SCENARIO)
    lines = [f"scenarios = [{json.dumps(str(scenario))}]", 'camera = "none"', "seeds = [0]"]
    lines += ["", "[grid]", *(f'"{k}" = {json.dumps(v)}' for k, v in grid.items())]
    spec = tmp_path / "spec.toml"
    spec.write_text("\n".join(lines) + "\n")
    return spec


def _free_port() -> int:
    """A loopback port nobody listens on (bound, read, released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_ray_gives_the_local_engines_rows_in_the_same_order(tmp_path: Path, capsys) -> None:
    """The 4×4 (k2, k4) grid × 2 camera latencies: sweep.csv byte-identical on both engines."""
    grid = {"gains.k2": K2, "gains.k4": K4, "sim.camera_latency_s": LATENCY_S}
    spec = _spec(tmp_path, grid)
    local, ray_out = tmp_path / "local", tmp_path / "ray"
    assert main(["sweep", str(spec), "--out", str(local), "--jobs", "2", "--quiet"]) == 0
    capsys.readouterr()
    argv = ["sweep", str(spec), "--out", str(ray_out), "--engine", "ray", "--jobs", "2"]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "32 cells on Ray (local instance, 2 CPUs)" in captured.out
    assert "sweep: 32/32 cells" in captured.err  # progress, as the local engine shows it
    assert "sweep: 32/32 cells" not in captured.out  # stdout holds the results

    csv_local = (local / "sweep.csv").read_bytes()
    assert (ray_out / "sweep.csv").read_bytes() == csv_local
    assert json.loads((ray_out / "sweep.json").read_text()) == json.loads(
        (local / "sweep.json").read_text()
    )
    with open(local / "sweep.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    # the spec's order (the last key fastest), not the order the cells finished in
    keys = list(grid)
    order = [tuple(float(r[k]) for k in keys) for r in rows]
    assert order == list(itertools.product(K2, K4, LATENCY_S))
    # the cells differ from one another: equal tables are not equal because nothing ran
    assert len({r["cross_track_rms_mm"] for r in rows}) > 16
    assert all(r["stop_reason"] == "duration" for r in rows)


def test_a_worker_killed_mid_sweep_is_retried_and_the_sweep_completes(
    tmp_path: Path, monkeypatch
) -> None:
    """The cell k4 = 25 kills its own worker process on its first attempt (os._exit, as the
    OOM killer would); Ray re-runs it in a new worker and the table is the local engine's."""
    spec = _spec(tmp_path, {"gains.k4": K4})
    assert main(["sweep", str(spec), "--out", str(tmp_path / "local"), "--quiet"]) == 0
    attempts = tmp_path / "attempts"
    attempts.mkdir()

    def cell_that_dies_once(name, sc, camera, seed, cell):  # runs in the Ray workers
        import os

        from wmrtrack.app.commands.sweep import run_cell  # the worker's own, unpatched

        log = attempts / f"k4={cell['gains.k4']}"
        first = not log.exists()
        with open(log, "a") as fh:
            fh.write(f"{os.getpid()}\n")
        if first and cell["gains.k4"] == 25.0:
            os._exit(1)
        return run_cell(name, sc, camera, seed, cell)

    # the Ray engine sends whatever run_cell the command holds (pickled by value, as a
    # closure); the local engine's table above came from the real one
    monkeypatch.setattr(sweep, "run_cell", cell_that_dies_once)
    argv = ["sweep", str(spec), "--out", str(tmp_path / "ray"), "--engine", "ray", "--quiet"]
    assert main([*argv, "--jobs", "2"]) == 0

    pids = (attempts / "k4=25.0").read_text().split()
    assert len(pids) == 2 and pids[0] != pids[1]  # killed once, re-run in another worker
    for k4 in (12.5, 50.0, 100.0):
        assert len((attempts / f"k4={k4}").read_text().split()) == 1
    assert (tmp_path / "ray" / "sweep.csv").read_bytes() == (
        tmp_path / "local" / "sweep.csv"
    ).read_bytes()


@pytest.mark.parametrize(
    ("env", "message"),
    [
        # nothing listens: Ray Client's connection timeout (shortened through Ray's own
        # variables from ~30 s to ~3 s); the cluster's token check is off on both sides
        (
            {
                "RAY_AUTH_MODE": "disabled",
                "RAY_CLIENT_INITIAL_CONNECTION_TIMEOUT_S": "1",
                "RAY_CLIENT_MAX_CONNECTION_TIMEOUT_S": "1",
            },
            "cannot connect to the Ray cluster: ray client connection timeout",
        ),
        # a cluster with token authentication (Ray's default) and no token here: refused at
        # once by Ray, whose message says where the token goes
        ({"RAY_AUTH_MODE": "token", "HOME": "{tmp}"}, "auth_token"),
    ],
    ids=["no-answer", "no-token"],
)
def test_an_unreachable_cluster_is_one_line_exit_4_and_writes_nothing(
    tmp_path: Path, env: dict[str, str], message: str
) -> None:
    spec = _spec(tmp_path, {"gains.k4": [25.0]})
    out = tmp_path / "out"
    address = f"ray://127.0.0.1:{_free_port()}"
    # a process of its own: Ray reads these variables once, at import
    run_env = {**os.environ, **{k: v.format(tmp=tmp_path) for k, v in env.items()}}
    for name in ("RAY_ADDRESS", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH"):  # not from outside
        run_env.pop(name, None)
    argv = ["sweep", str(spec), "--out", str(out), "--engine", "ray", "--address", address]
    res = subprocess.run(
        [sys.executable, "-m", "wmrtrack.app.cli", *argv],
        env=run_env,
        capture_output=True,
        text=True,
        timeout=300,  # ~3 s idle; a guard against a hang, not a timing test
    )
    assert res.returncode == 4, res.stderr
    err = res.stderr.strip()
    assert "\n" not in err, err
    assert err.startswith(f"wmrtrack sweep: error: --address {address}: ") and message in err
    assert res.stdout == ""  # not even the progress line: no cell ran
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if "wmrtrack-tmp" in p.name]


def test_bad_addresses_and_jobs_with_an_address_are_exit_2(tmp_path: Path, capsys) -> None:
    spec = _spec(tmp_path, {"gains.k4": [25.0]})
    out = tmp_path / "out"
    base = ["sweep", str(spec), "--out", str(out), "--engine", "ray"]
    for address in ("localhost:10001", "ray://host", "ray://:10001", "ray://h:99999", "http://h:1"):
        assert main([*base, "--address", address]) == 2
        err = capsys.readouterr().err.strip()
        assert "--address must be ray://HOST:PORT" in err and "\n" not in err
    assert main([*base, "--address", "ray://127.0.0.1:10001", "--jobs", "2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--jobs" in err and "--address" in err and "\n" not in err
    assert not out.exists()


def test_a_local_instance_that_does_not_start_is_one_line_exit_4(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    """Ray's start-up deadlines, missed on a starved machine, end in a bare Exception from
    ray.init (as Ray 2.61 raises it): one line, exit 4, nothing written."""
    import ray

    def init_that_times_out(*args, **kwargs):
        raise Exception(
            "The current node timed out during startup. This could happen because some of "
            "the raylet failed to startup or the GCS has become overloaded."
        )

    monkeypatch.setattr(ray, "init", init_that_times_out)
    spec = _spec(tmp_path, {"gains.k4": [25.0]})
    out = tmp_path / "out"
    assert main(["sweep", str(spec), "--out", str(out), "--engine", "ray", "--quiet"]) == 4
    err = capsys.readouterr().err.strip()
    assert "the local Ray instance did not start: The current node timed out" in err
    assert "\n" not in err
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if "wmrtrack-tmp" in p.name]


def test_a_local_instance_runs_its_workers_at_the_sweeps_priority(monkeypatch) -> None:
    """Ray's default worker niceness (15) starved the cells beside other work: 410 s for the
    32 cells above beside two busy loops, 21 s idle. The local instance's workers run at the
    driver's niceness, and the variable that says so does not outlive the start."""
    import ray

    from wmrtrack.app import ray_engine

    monkeypatch.delenv(ray_engine.NICENESS_ENV, raising=False)
    ray_engine._connect(ray, None, 1)
    try:

        @ray.remote
        def niceness() -> int:
            return os.nice(0)

        assert ray.get(niceness.remote(), timeout=120) == os.nice(0)
    finally:
        ray.shutdown()
    assert ray_engine.NICENESS_ENV not in os.environ
