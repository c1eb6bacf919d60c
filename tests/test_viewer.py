"""The rerun recording read back with rerun's own reader (rerun.chunk.RrdReader): what the
viewer will show. A 3 s sim with the synthetic camera (and one without a camera): the
floor view's axes, R and P on the ``frame`` timeline over every frame of the run, every
series over the run's whole time, the streamed values equal to the batch ones, and the
blueprint's views. Adds ~7 s of CPU to the suite (~20 s wall on two shared cores).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
import rerun.chunk as rrc

from wmrtrack.app import viz
from wmrtrack.app.cli import main
from wmrtrack.app.loop import TickRecord
from wmrtrack.app.runlog import FIELDS, read_run_log
from wmrtrack.app.sim.scenario import load_scenario

SECONDS = "3"


@dataclass
class Entity:
    """An entity's temporal rows, concatenated over its chunks, and its static columns."""

    times: dict[str, list] = field(default_factory=lambda: defaultdict(list))
    columns: dict[str, list] = field(default_factory=lambda: defaultdict(list))
    static: dict[str, list] = field(default_factory=dict)


def read_recording(path: Path) -> dict[str, Entity]:
    """Every entity of the recording store of ``path``; rows in time order per entity."""
    out: dict[str, Entity] = defaultdict(Entity)
    for chunk in rrc.RrdReader(path).stream():
        rb = chunk.to_record_batch()
        e = out[chunk.entity_path]
        for name in rb.schema.names:
            if "RowId" in name:
                continue
            col = rb.column(name)
            if chunk.is_static:
                e.static[name] = col.to_pylist()
            elif name in chunk.timeline_names:
                e.times[name] += col.cast("int64").to_pylist()
            else:
                e.columns[name] += col.to_pylist()
        if not chunk.is_static:
            for tl in ("time", "frame"):  # a timeline missing from a chunk: mark its rows
                if tl not in chunk.timeline_names:
                    e.times[tl] += [None] * chunk.num_rows
    return out


def blueprint_views(path: Path) -> dict[str, dict[str, object]]:
    """The views of the recording's blueprint: origin → {kind, name, and their settings}."""
    reader = rrc.RrdReader(path)
    store = reader.blueprints()[0]
    props: dict[str, dict[str, object]] = defaultdict(dict)
    for chunk in reader.stream(store=store):
        rb = chunk.to_record_batch()
        for name in rb.schema.names:
            if "RowId" in name or name in chunk.timeline_names:
                continue
            props[chunk.entity_path][name] = rb.column(name).to_pylist()[-1]
    views: dict[str, dict[str, object]] = {}
    for entity, p in props.items():
        if "ViewBlueprint:space_origin" not in p:
            continue
        settings: dict[str, object] = {
            "kind": p["ViewBlueprint:class_identifier"][0],
            "name": p["ViewBlueprint:display_name"][0],
        }
        for sub, q in props.items():
            if sub.startswith(entity + "/"):
                settings.update(q)
        views[p["ViewBlueprint:space_origin"][0]] = settings
    return views


@pytest.fixture(scope="module")
def camera_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("viewer") / "sim"
    assert main(["sim", "--seconds", SECONDS, "--out", str(out), "--quiet", "--no-plots"]) == 0
    return out


@pytest.fixture(scope="module")
def camera_recording(camera_run: Path) -> dict[str, Entity]:
    return read_recording(camera_run / "recording.rrd")


def test_floor_view_has_y_up(camera_recording: dict[str, Entity]) -> None:
    xyz = camera_recording["/floor"].static["ViewCoordinates:xyz"][0][0]  # row 0, instance 0
    view_dir = rr.components.ViewCoordinates.ViewDir
    assert xyz[:2] == [view_dir.Right.value, view_dir.Up.value]  # x right, y up on screen


def test_r_and_p_on_frame_span_the_runs_frames(
    camera_run: Path, camera_recording: dict[str, Entity]
) -> None:
    frames_seen = np.loadtxt(camera_run / "vision.csv", delimiter=",", skiprows=1, usecols=0)
    for name in ("/floor/R", "/floor/P", "/floor/robot"):
        e = camera_recording[name]
        frame = e.times["frame"]
        assert None not in frame, f"{name}: rows without a frame"
        # one row per frame, every frame of the run (the bug was every row on the last)
        assert sorted(frame) == sorted(int(i) for i in frames_seen), name
        t_s = np.asarray(e.times["time"]) * 1e-9
        assert np.all(np.diff(t_s) > 0), f"{name}: time does not advance with the frames"
    # R moves along the path with the frames, it is not one point repeated
    r = np.array([p[0] for p in camera_recording["/floor/R"].columns["Points2D:positions"]])
    assert np.ptp(r[:, 0]) > 0.1  # [m] 3 s at 0.1 m/s after the start


def test_series_cover_the_run_on_time_and_frame(
    camera_run: Path, camera_recording: dict[str, Entity]
) -> None:
    cols = read_run_log(camera_run / "log.csv")
    t_log = cols["t_s"]
    frames = camera_recording["/floor/R"].times["frame"]
    first_frame, last_frame = int(min(frames)), int(max(frames))
    for s in viz.SERIES:
        e = camera_recording["/" + s.entity]
        t_s = np.asarray(e.times["time"]) * 1e-9
        assert len(t_s) == len(t_log), s.entity
        assert t_s[0] == pytest.approx(t_log[0], abs=1e-6)
        assert t_s[-1] == pytest.approx(t_log[-1], abs=1e-6)
        frame = e.times["frame"]
        assert None not in frame, f"{s.entity}: ticks off the frame timeline"
        assert frame[0] == first_frame and frame[-1] >= last_frame - 1, s.entity
        assert np.all(np.diff(frame) >= 0), s.entity
    # the latency chain: one value per frame that reached a command, as steps
    chain = camera_recording["/timing/total"]
    assert len(chain.columns["Scalars:scalars"]) > 60  # ~30 per second
    assert chain.static["SeriesLines:interpolation_mode"] is not None


def test_streamed_values_equal_the_batch_ones(
    camera_run: Path, camera_recording: dict[str, Entity], tmp_path: Path
) -> None:
    """What the run streamed (in FILE_CHUNK_S chunks), and the same log streamed in live
    STREAM_CHUNK_S chunks, equal what the batch sends for the whole log."""
    cols = read_run_log(camera_run / "log.csv")
    path = load_scenario("paper").path
    batch_rrd, live_rrd = tmp_path / "batch.rrd", tmp_path / "live.rrd"
    rec = viz.open_recording(batch_rrd)
    viz.log_run_columns(rec, cols, path, d_m=0.08, half_axle_m=0.105)
    viz.close(rec)
    rec = viz.open_recording(live_rrd)
    stream = viz.SeriesStream(rec, d_m=0.08, half_axle_m=0.105, per_frame=False, live=True)
    assert stream.chunk_s == viz.STREAM_CHUNK_S
    for i in range(len(cols["t_s"])):
        stream(TickRecord(**{f: cols[f][i] for f in FIELDS}))
    stream.close()
    viz.close(rec)
    batch, live = read_recording(batch_rrd), read_recording(live_rrd)
    n_chunks = sum(1 for c in rrc.RrdReader(live_rrd).stream() if c.entity_path == "/errors/e1")
    assert n_chunks >= float(SECONDS) / viz.STREAM_CHUNK_S  # it did stream in chunks
    for s in viz.SERIES:
        b = np.array(batch["/" + s.entity].columns["Scalars:scalars"], dtype=float).ravel()
        np.testing.assert_array_equal(b, s.values(cols), err_msg=s.entity)
        for streamed in (camera_recording["/" + s.entity], live["/" + s.entity]):
            assert streamed.times["time"] == batch["/" + s.entity].times["time"], s.entity
            a = np.array(streamed.columns["Scalars:scalars"], dtype=float).ravel()
            np.testing.assert_array_equal(a, b, err_msg=s.entity)


def test_blueprint_views(camera_recording: dict[str, Entity], camera_run: Path) -> None:
    views = blueprint_views(camera_run / "recording.rrd")
    assert views["camera"]["kind"] == "2D"
    floor = views["floor"]
    assert floor["kind"] == "2D" and floor["Rulers:visible"] == [True]
    bounds = floor["VisualBounds2D:range"][0]
    path = np.array(camera_recording["/floor/path"].static["LineStrips2D:strips"][0][0])
    # the whole path inside, with at least the 5 cm margin on every side
    assert bounds["x_range"][0] <= path[:, 0].min() - 0.05
    assert bounds["x_range"][1] >= path[:, 0].max() + 0.05
    assert bounds["y_range"][0] <= path[:, 1].min() - 0.05
    assert bounds["y_range"][1] >= path[:, 1].max() + 0.05
    plots = {o: v for o, v in views.items() if v["kind"] == "TimeSeries"}
    # every series is in a plot, and e3 [deg] is not on the axis of e1, e2 [mm]
    assert {s.entity.split("/")[0] for s in viz.SERIES} <= set(plots)
    assert "[mm]" in plots["errors"]["name"] and "[deg]" in plots["heading_error"]["name"]
    lo, hi = plots["torque"]["ScalarAxis:range"][0]
    assert 0.1 < hi < 1.0 and lo == -hi  # [N·m] not the start's spike


def test_without_camera_the_floor_comes_from_the_ticks(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    args = ["sim", "--camera", "none", "--seconds", SECONDS, "--out", str(out), "--quiet"]
    assert main([*args, "--no-plots"]) == 0
    recording = read_recording(out / "recording.rrd")
    t_log = read_run_log(out / "log.csv")["t_s"]
    r_t = np.asarray(recording["/floor/R"].times["time"]) * 1e-9
    assert r_t[0] == pytest.approx(t_log[0], abs=1e-6)
    assert r_t[-1] == pytest.approx(t_log[-1], abs=viz.FLOOR_SAMPLE_S)
    assert len(r_t) == pytest.approx(float(SECONDS) / viz.FLOOR_SAMPLE_S, rel=0.1)
    e1 = recording["/errors/e1"].times["time"]
    assert len(e1) == len(t_log)


def test_other_tape_pieces_are_drawn_on_the_floor_and_the_image(tmp_path: Path) -> None:
    """What path detection left out (issue 12: a distractor strip, a cable) is in the
    recording, in its own colour, on the floor in metres and on the image in its pixels."""
    from wmrtrack.app import palette

    pieces = (np.array([[0.8, 0.55], [0.92, 0.55]]), np.array([[0.55, 0.85], [0.55, 0.93]]))
    pieces_px = [np.array([[100.0, 200.0], [160.0, 204.0]]), np.array([[300.0, 50.0], [302, 90]])]
    rrd = tmp_path / "r.rrd"
    rec = viz.open_recording(rrd, with_camera=True, floor_xy_m=np.vstack(pieces))
    viz.log_other_pieces(rec, pieces, pieces_px, scale=0.5)
    viz.close(rec)
    got = read_recording(rrd)
    floor = got["/floor/path/others"].static
    strips = next(v for k, v in floor.items() if k.endswith("strips"))[0]
    assert np.allclose(np.array(strips[0]), pieces[0]) and np.allclose(strips[1], pieces[1])
    (colour,) = next(v for k, v in floor.items() if k.endswith("colors"))[0]
    r, g, b = palette.PATH_OTHERS
    assert colour == (r << 24) | (g << 16) | (b << 8) | 0xFF  # RGBA, packed
    image = got["/camera/image/path/others"].static
    strips = next(v for k, v in image.items() if k.endswith("strips"))[0]
    assert np.allclose(strips[0], pieces_px[0] * 0.5)  # at the viewer's image scale


def test_vision_sigma_is_beside_the_errors(camera_recording: dict[str, Entity]) -> None:
    """Every frame with a marker carries vision's 1-σ of its pose, in the plots of e1/e2 and
    e3, on the frame timeline; the synthetic camera's is sub-millimetre and non-zero."""
    frames = camera_recording["/camera/image/marker"].times["frame"]
    for entity, lo, hi in (
        ("/errors/position_sigma", 1e-3, 1.0),  # [mm]
        ("/heading_error/heading_sigma", 1e-4, 1.0),  # [deg]
    ):
        e = camera_recording[entity]
        values = np.array([v for row in e.columns["Scalars:scalars"] for v in row])
        assert len(values) >= len(frames) > 30  # every frame, not only those drawn
        assert np.all((values > lo) & (values < hi)), (entity, values.min(), values.max())
        assert set(frames) <= set(e.times["frame"])
    assert "SeriesLines:names" in str(camera_recording["/errors/position_sigma"].static)
