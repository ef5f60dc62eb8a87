"""`swarm sim` writes an MCAP (same messages, same writer) that reads back per tick."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from swarm import config, sim
from swarm.recording.arrays import load_recording, recompute_summary
from swarm.recording.outputs import write_outputs
from swarm.recording.reader import read_metadata, topic_counts


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    res = sim.run(config.load("paper"))
    out = tmp_path_factory.mktemp("sim")
    return res, write_outputs(res, out)


def test_outputs_are_npz_and_mcap(paper):
    res, paths = paper
    assert [p.suffix for p in paths] == [".npz", ".mcap"]
    assert paths[0].stem == paths[1].stem == "sim-paper"
    with np.load(paths[0]) as z:
        assert np.array_equal(z["pose"], res.pose)
    meta = read_metadata(paths[1])["swarm"]
    assert meta["scenario"] == "paper" and "[mpc]" in meta["scenario_toml"]
    counts = topic_counts(paths[1])
    k = len(res.t_s)
    for u in res.uav_ids:
        for t in ("measurement", "command", "state", "telemetry", "pose"):
            assert counts[f"/uav/{u}/{t}"] == k
    assert counts["/plant/state"] == k + 1 and counts["/plant/summary"] == 1


def test_mcap_reads_back_the_same_per_tick_values(paper):
    res, paths = paper
    rec = load_recording(paths[1])
    k = len(res.t_s)
    assert rec.uav_ids == res.uav_ids and rec.ticks == k
    np.testing.assert_array_equal(rec.t_s, res.t_s)
    np.testing.assert_array_equal(rec.pose, res.pose)  # all K + 1 poses
    np.testing.assert_array_equal(rec.meas, res.pose[:k])
    for name in ("ref", "err", "u", "u_c", "d_hat", "cmd", "iterations", "residual"):
        np.testing.assert_array_equal(getattr(rec, name), getattr(res, name), err_msg=name)
    np.testing.assert_array_equal(rec.applied[:k], res.applied)
    np.testing.assert_array_equal(rec.d[:k], res.d)
    np.testing.assert_allclose(rec.solve_time_s, res.solve_time_s, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(rec.state[..., :3], res.pose[:k])
    np.testing.assert_array_equal(rec.state[..., 3:], res.cmd)
    assert rec.has_tel.all()
    if res.trace is not None:
        np.testing.assert_array_equal(rec.trace, np.asarray(res.trace).reshape(len(res.trace), -1))
        assert rec.trace_tick == res.scenario.solver.trace_tick


def test_metrics_from_the_mcap_equal_the_sim_summary(paper):
    res, paths = paper
    got = recompute_summary(load_recording(paths[1]))
    want = res.metrics
    assert got.min_separation_m == want.min_separation_m and got.ticks == want.ticks
    for g, w in zip(got.uavs, want.uavs, strict=True):
        gd, wd = dataclasses.asdict(g), dataclasses.asdict(w)
        for key in ("solve_time_p50_s", "solve_time_p99_s"):  # integer ns on the wire
            assert gd.pop(key) == pytest.approx(wd.pop(key), abs=1e-9)
        assert gd == wd


def test_cli_sim_writes_the_mcap(tmp_path):
    from swarm.cli import main

    assert (
        main(["sim", "paper", "--quiet", "--set", "scenario.duration_s=10", "--out", str(tmp_path)])
        == 0
    )
    rec = load_recording(tmp_path / "sim-paper.mcap")
    assert rec.ticks == 20 and rec.summary is not None and rec.summary.ticks == 20


def test_a_truncated_recording_loads_its_readable_prefix(paper, tmp_path):
    """No footer/summary (a killed recorder): the sequential scan gives the same values."""
    res, paths = paper
    data = paths[1].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    rec = load_recording(cut)
    k = rec.ticks
    assert 0 < k < len(res.t_s)
    assert rec.uav_ids == res.uav_ids and rec.metadata["scenario"] == "paper"
    ok = rec.has_tel.all(axis=1)
    assert ok[: k - 1].all()  # at most the last tick is incomplete
    np.testing.assert_array_equal(rec.err[ok], res.err[:k][ok])
    np.testing.assert_array_equal(rec.meas[: k - 1], res.pose[: k - 1])
    assert rec.counts["/uav/1/telemetry"] in (k - 1, k)
