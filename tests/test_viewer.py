"""What the Rerun viewer opens on: the sim-time timeline, the map y-up (x east, y north), and
the web viewer's address printed by ``swarm replay --serve-web``; and the recording loader's
two reads (`mcap`'s indexed reader, the sequential fallback) agreeing."""

from __future__ import annotations

import os
import re
import select
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from conftest import start, stop
from test_replay import ENV, rrd_verify

from swarm import config, sim
from swarm.recording import arrays
from swarm.recording.outputs import sim_messages, write_mcap
from swarm.viz import view
from swarm.viz.replay import web_viewer_url

RUB = [3, 1, 6]  # ViewCoordinates [Right, Up, Back]: x right, y up


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    res = sim.run(config.load("paper"))  # long enough for several chunks
    return res, write_mcap(res, tmp_path_factory.mktemp("viewer") / "paper.mcap")


def blueprint_columns(rrd: Path) -> dict[str, dict[str, list]]:
    """The .rrd's blueprint store: per entity, per component column, the values."""
    from rerun.chunk import RrdReader

    reader = RrdReader(rrd)
    (store,) = reader.blueprints()
    out: dict[str, dict[str, list]] = {}
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        cols = out.setdefault(chunk.entity_path, {})
        for name in (n for n in batch.schema.names if ":" in n):  # components, no times
            cols.setdefault(name, []).extend(batch.column(name).to_pylist())
    return out


def recording_chunks(rrd: Path) -> dict[str, list]:
    """The recording store's chunks by entity."""
    from rerun.chunk import RrdReader

    out: dict[str, list] = {}
    for chunk in RrdReader(rrd).stream():
        out.setdefault(chunk.entity_path, []).append(chunk)
    return out


def assert_opens_on_sim_time_with_the_map_y_up(rrd: Path) -> None:
    bp = blueprint_columns(rrd)
    assert bp["/time_panel"]["TimePanelBlueprint:timeline"] == [["sim_time"]]
    axes = [
        cols["SpatialInformation:axes"]
        for path, cols in bp.items()
        if "SpatialInformation:axes" in cols
    ]
    assert axes == [[[RUB]]]  # one view, the map, x right and y up
    map_view = [p for p, c in bp.items() if c.get("ViewBlueprint:space_origin") == [["/map"]]]
    assert len(map_view) == 1 and f"{map_view[0]}/SpatialInformation" in bp
    chunks = recording_chunks(rrd)
    (vc,) = chunks["/map"]
    assert vc.is_static
    assert vc.to_record_batch().column("ViewCoordinates:xyz").to_pylist() == [[RUB]]


def test_the_blueprint_opens_on_sim_time_and_draws_the_map_y_up():
    bp = view.blueprint()
    assert bp.time_panel.timeline == view.TIMELINE == "sim_time"
    map_view = bp.root_container.contents[0]
    assert map_view.name == "Map" and str(map_view.origin) == "/map"
    info = map_view.properties["SpatialInformation"]
    assert info.axes.as_arrow_array().to_pylist() == [RUB]


def test_replay_rrd_opens_on_sim_time_with_data_in_every_tab(small, tmp_path):
    res, path = small
    rrd = tmp_path / "replay.rrd"
    proc = start("replay", str(path), "--save", str(rrd), env=ENV)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    rrd_verify(rrd)
    assert_opens_on_sim_time_with_the_map_y_up(rrd)
    chunks = recording_chunks(rrd)
    # every tab's entities have rows on the timeline the viewer opens on
    for prefix in ("/map/uav", "/errors/", "/inputs/", "/disturbance/", "/solver/", "/network/"):
        temporal = [c for p, cs in chunks.items() if p.startswith(prefix) for c in cs
                    if not c.is_static]  # fmt: skip
        assert temporal and all("sim_time" in c.timeline_names for c in temporal), prefix
    # the network trace: on nn_iteration (Fig 9's axis) and inside its tick on sim_time
    if res.trace is not None:
        (c,) = chunks["/network/state0"]
        b = c.to_record_batch()
        assert b.column("nn_iteration").to_pylist() == list(range(len(res.trace)))
        t_k = res.scenario.solver.trace_tick * res.scenario.scenario.dt_s
        sim_t = b.column("sim_time").cast("int64").to_numpy() * 1e-9  # duration [ns]
        assert (np.diff(sim_t) > 0).all()
        assert t_k <= sim_t[0] and sim_t[-1] < t_k + res.scenario.scenario.dt_s
    # y-up is the view's, not the data's: positions are logged as flown (y north, positive on
    # the paper's circle about (0, 500))
    pos = np.concatenate([
        np.array(c.to_record_batch().column("Points2D:positions").to_pylist())[:, 0]
        for c in chunks["/map/uav1/pose"] if not c.is_static
    ])  # fmt: skip
    np.testing.assert_allclose(pos, res.pose[:, 0, :2], atol=1e-3, rtol=1e-6)


def test_live_view_opens_on_sim_time_with_the_map_y_up(small, tmp_path):
    res, _ = small
    rrd = tmp_path / "live.rrd"
    live = view.LiveViz("live", save=str(rrd))
    for topic, m in sim_messages(res, "live"):
        if m.header.tick < 5:
            live.log_message(topic, m)
    live.close()
    rrd_verify(rrd)
    assert_opens_on_sim_time_with_the_map_y_up(rrd)


def test_web_viewer_url_is_rerun_s_form():
    assert web_viewer_url(9090, "rerun+http://127.0.0.1:9876/relay") == (
        "http://127.0.0.1:9090?url=rerun%2Bhttp%3A%2F%2F127%2E0%2E0%2E1%3A9876%2Frelay"
    )


def test_serve_web_prints_the_address_to_open(small):
    _, path = small
    env = {**ENV, "BROWSER": "true"}  # no browser is opened in a test
    proc = start("replay", str(path), "--serve-web", env=env)
    try:
        line, deadline = "", time.monotonic() + 120
        while "open" not in line and time.monotonic() < deadline:
            ready, _, _ = select.select([proc.stdout], [], [], 1.0)
            if ready:
                line = proc.stdout.readline()
                assert line or proc.poll() is None, proc.stderr.read()[-3000:]
        m = re.fullmatch(r"swarm replay: open (http://127\.0\.0\.1:(\d+)\?url=(\S+))\n", line)
        assert m, line
        relay = urllib.request.unquote(m.group(3))
        assert re.fullmatch(r"rerun\+http://127\.0\.0\.1:\d+/relay", relay), relay
        with urllib.request.urlopen(m.group(1), timeout=30) as r:
            assert r.status == 200 and b"<html" in r.read().lower()
    finally:
        stop(proc)


def test_a_garbage_file_is_one_clear_line(tmp_path):
    bad = tmp_path / "garbage.mcap"
    bad.write_bytes(os.urandom(4096))
    proc = start("replay", str(bad), "--save", str(tmp_path / "x.rrd"), env=ENV)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert err.strip().splitlines() == [f"swarm replay: error: {bad}: not an MCAP file (bad magic)"]


def _same_rows(a, b) -> None:
    for kind in a.KINDS:
        np.testing.assert_array_equal(np.asarray(a.rows[kind]), np.asarray(b.rows[kind]))
    assert [t.SerializeToString() for t in a.traces] == [t.SerializeToString() for t in b.traces]
    assert [t.SerializeToString() for t in a.topologies] == [
        t.SerializeToString() for t in b.topologies
    ]
    assert a.summary == b.summary and a.scenario_toml == b.scenario_toml
    assert (a.run_id, a.dt_s) == (b.run_id, b.dt_s)


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_the_indexed_and_the_sequential_read_agree(small, workers):
    """Also read in stretches of log time by worker processes: the same rows in file order."""
    _, path = small
    indexed = arrays._read_indexed(path, workers=workers)
    assert indexed is not None
    sequential = arrays._read_sequential(path)
    assert indexed[0] == sequential[0] and indexed[0]["scenario"] == "paper"
    assert indexed[2] == sequential[2]
    assert len(sequential[1].rows["tel"]) > 0 and sequential[1].summary is not None
    _same_rows(indexed[1], sequential[1])


def test_rows_extend_keeps_file_order():
    a, b = arrays._Rows(), arrays._Rows()
    a.rows["cmd"], b.rows["cmd"] = [(0, 1, 1.0, 0.0)], [(1, 1, 2.0, 0.0), (2, 1, 3.0, 0.0)]
    a.frozen().extend(b.frozen())
    np.testing.assert_array_equal(a.rows["cmd"][:, 2], [1.0, 2.0, 3.0])


def test_a_file_without_footer_is_read_sequentially(small, tmp_path):
    res, path = small
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) * 2 // 3])
    assert arrays._read_indexed(cut) is None
    rec = arrays.load_recording(cut)
    assert 0 < rec.ticks < len(res.t_s) and rec.metadata["scenario"] == "paper"
    np.testing.assert_array_equal(rec.meas[: rec.ticks - 1], res.pose[: rec.ticks - 1])
