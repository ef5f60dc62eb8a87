"""Rerun: `rerun mcap convert` reads our MCAP natively; `swarm replay --save` writes a valid .rrd
with the swarm view (map, time series, network trace)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import start

from swarm import config, sim
from swarm.recording.arrays import load_recording
from swarm.recording.outputs import write_mcap

ENV = {**os.environ, "RERUN_ANALYTICS": "false"}


def rerun_cli() -> str:
    found = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    assert found, "the rerun CLI ships with rerun-sdk, a dependency"
    return found


def rrd_verify(rrd: Path) -> None:
    run = subprocess.run(
        [rerun_cli(), "rrd", "verify", str(rrd)],
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
    )
    assert run.returncode == 0, run.stderr[-3000:]


def mcap_convert(mcap: Path, rrd: Path) -> None:
    run = subprocess.run(
        [rerun_cli(), "mcap", "convert", str(mcap), "-o", str(rrd)],
        capture_output=True, text=True, timeout=120, env=ENV,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    rrd_verify(rrd)


def rrd_columns(rrd: Path, column: str) -> dict[str, list]:
    """Values of one component column (e.g. "Points2D:positions") per entity, all rows."""
    from rerun.chunk import RrdReader

    out: dict[str, list] = {}
    for chunk in RrdReader(rrd).stream():
        batch = chunk.to_record_batch()
        if column in batch.schema.names:
            out.setdefault(chunk.entity_path, []).extend(batch.column(column).to_pylist())
    return out


def native_poses(rrd: Path) -> tuple[dict[str, list], dict[str, list]]:
    """From a converted MCAP: InstancePoses3D translations per entity and Transform3D
    translations per child frame."""
    poses = rrd_columns(rrd, "InstancePoses3D:translations")
    tf: dict[str, list] = {}
    from rerun.chunk import RrdReader

    for chunk in RrdReader(rrd).stream():
        b = chunk.to_record_batch()
        if "Transform3D:child_frame" in b.schema.names:
            rows = zip(
                b.column("Transform3D:child_frame").to_pylist(),
                b.column("Transform3D:translation").to_pylist(),
                strict=True,
            )
            for child, xyz in rows:
                tf.setdefault(child[0], []).append(xyz[0])
    return poses, tf


def assert_native_poses(mcap: Path, rrd: Path, meas: np.ndarray, uav_ids: list[int]) -> None:
    """Every UAV's measured poses come out of `rerun mcap convert` (order-free comparison)."""
    mcap_convert(mcap, rrd)
    poses, tf = native_poses(rrd)
    for j, u in enumerate(uav_ids):
        want = meas[:, j, :2]
        want = want[np.isfinite(want).all(axis=1)]
        got = np.array([row[0][:2] for row in poses[f"/uav/{u}/pose"]])
        assert got.shape == want.shape, (u, got.shape, want.shape)
        np.testing.assert_allclose(
            np.sort(got, axis=0), np.sort(want, axis=0), atol=1e-3, rtol=1e-6
        )
        got_tf = np.array([xyz[:2] for xyz in tf[f"uav{u}"]])
        np.testing.assert_allclose(
            np.sort(got_tf, axis=0), np.sort(want, axis=0), atol=1e-3, rtol=1e-6
        )


@pytest.fixture(scope="module")
def sim_mcap(tmp_path_factory):
    res = sim.run(config.load("paper"))
    path = write_mcap(res, tmp_path_factory.mktemp("replay") / "paper.mcap")
    return res, path


def test_rerun_mcap_convert_yields_poses_for_every_uav(sim_mcap, tmp_path):
    res, path = sim_mcap
    k = len(res.t_s)
    assert_native_poses(path, tmp_path / "native.rrd", res.pose[:k], res.uav_ids)


def test_replay_save_writes_a_verified_rrd_with_the_swarm_view(sim_mcap, tmp_path):
    res, path = sim_mcap
    rrd = tmp_path / "out.rrd"
    proc = start("replay", str(path), "--save", str(rrd), env=ENV)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    assert "replayed" in out
    rrd_verify(rrd)
    k = len(res.t_s)
    points = rrd_columns(rrd, "Points2D:positions")
    for j, u in enumerate(res.uav_ids):
        got = np.array([row[0] for row in points[f"/map/uav{u}/pose"]])
        np.testing.assert_allclose(got, res.pose[:, j, :2], atol=1e-3, rtol=1e-6)  # float32
    scalars = rrd_columns(rrd, "Scalars:scalars")
    for j, u in enumerate(res.uav_ids):
        for group, values in (
            ("errors/xe", res.err[:, j, 0]), ("errors/ye", res.err[:, j, 1]),
            ("inputs/v", res.cmd[:, j, 0]), ("inputs/omega", res.cmd[:, j, 1]),
            ("solver/iterations", res.iterations[:, j]),
            ("disturbance/v", res.d_hat[:, j, 0]),
        ):  # fmt: skip
            entity = f"/{group}/uav{u}" + ("/d_hat" if group.startswith("dist") else "")
            got = np.array([row[0] for row in scalars[entity]])
            assert len(got) == k, entity
            np.testing.assert_allclose(got, values, rtol=1e-9, atol=1e-12, err_msg=entity)
    strips = rrd_columns(rrd, "LineStrips2D:strips")
    assert "/map/reference" in strips and "/map/uav1/path" in strips
    # formation links: per pose row one strip through the chain, leader to tail
    assert len(strips["/map/links"]) == k + 1
    for row, xy in zip(strips["/map/links"], res.pose[..., :2], strict=True):
        assert len(row) == 1
        np.testing.assert_allclose(np.array(row[0]), xy, atol=1e-3, rtol=1e-6)
    if res.trace is not None:
        assert len(scalars["/network/state0"]) == len(res.trace)


def test_replay_of_a_missing_file_is_a_usage_error(tmp_path):
    proc = start("replay", str(tmp_path / "nope.mcap"), "--save", str(tmp_path / "x.rrd"))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "no such file" in err


def test_loaded_recording_matches_what_replay_logs(sim_mcap):
    res, path = sim_mcap
    rec = load_recording(path)
    assert rec.uav_ids == res.uav_ids and rec.pose.shape == res.pose.shape


def test_live_view_logs_every_message_kind(sim_mcap, tmp_path):
    """The recorder's live stream (`swarm record --viewer`), saved to a file instead."""
    from swarm.recording.outputs import sim_messages
    from swarm.viz.view import LiveViz

    res, _ = sim_mcap
    rrd = tmp_path / "live.rrd"
    live = LiveViz("live", save=str(rrd))
    for topic, m in sim_messages(res, "live"):
        if m.header.tick < 20:
            live.log_message(topic, m)
    live.close()
    rrd_verify(rrd)
    points = rrd_columns(rrd, "Points2D:positions")
    scalars = rrd_columns(rrd, "Scalars:scalars")
    for j, u in enumerate(res.uav_ids):
        got = np.array([row[0] for row in points[f"/map/uav{u}/pose"]])
        np.testing.assert_allclose(got, res.pose[:20, j, :2], atol=1e-3, rtol=1e-6)
        assert len(scalars[f"/errors/xe/uav{u}"]) == 20
        assert len(scalars[f"/inputs/v/uav{u}"]) == 20
        assert len(scalars[f"/disturbance/v/uav{u}/d"]) == 20
