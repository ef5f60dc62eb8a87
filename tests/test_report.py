"""`swarm report` writes every figure (paper Figs 6-11, solver) and the metrics table."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import start

from swarm import config, sim
from swarm.recording.outputs import sim_messages, write_mcap
from swarm.recording.writer import McapRecorder
from swarm.viz.report import FIGURES


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    res = sim.run(config.load("paper-disturbed"))
    d = tmp_path_factory.mktemp("report")
    return res, write_mcap(res, d / "disturbed.mcap"), d


def _check_png(path) -> None:
    import matplotlib.image as mpimg

    assert path.stat().st_size > 15_000, path
    img = mpimg.imread(path)
    assert img.shape[0] > 300 and img.shape[1] > 300
    # drawn: many distinct colours, not a blank canvas
    flat = (img[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
    assert len(np.unique(flat, axis=0)) > 50, path


def test_report_writes_every_figure_and_the_metrics(paper, tmp_path):
    res, path, _ = paper
    out = tmp_path / "rep"
    proc = start("report", str(path), "--out", str(out))
    stdout, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err[-3000:]
    for name in FIGURES:
        _check_png(out / name)
        assert f"wrote {out / name}" in stdout
    assert len(FIGURES) == 7 and {f[:5] for f in FIGURES[:6]} == {
        f"fig{i:02d}" for i in range(6, 12)
    }
    md = (out / "metrics.md").read_text()
    for u in res.metrics.uavs:
        assert f"| {u.id} | {u.rms_error_m:.4g} |" in md
    assert md.count("| yes |") == len(res.uav_ids) and "| NO |" not in md


def test_report_without_trace_or_summary(paper, tmp_path):
    """A recording cut before the end (no RunSummary) and without NetworkTrace still reports."""
    res, _, _ = paper
    src = tmp_path / "partial.mcap"
    with McapRecorder(src, metadata={"scenario": "paper-disturbed"}) as rec:
        for topic, m in sim_messages(res, "partial"):
            if topic.endswith("/trace") or topic == "/plant/summary" or m.header.tick >= 100:
                continue
            rec.write(topic, m, log_time_ns=m.header.stamp_ns)
    from swarm.viz.report import write_report

    paths = write_report(src, tmp_path / "out")
    for p in paths[:-1]:
        _check_png(p)
    md = paths[-1].read_text()
    assert "100 ticks" in md and "RunSummary" not in md


def test_a_uav_gone_before_the_second_half_matches_its_summary(paper):
    """The RunSummary sends a metric without samples as -1 (no NaN on the wire), the
    recomputation gives NaN: the same, shown as n/a (every departed UAV read 'NO' before)."""
    import dataclasses

    from swarm.recording.arrays import load_recording, recompute_summary
    from swarm.viz.report import metrics_markdown

    _, path, _ = paper
    rec = load_recording(path)
    rec.has_tel = rec.has_tel & (rec.t_s < 80.0)[:, None]  # UAV telemetry ends at 80 s of 200
    again = recompute_summary(rec)
    assert all(np.isnan(u.rms_error_second_half_m) for u in again.uavs)
    for wire, u in zip(rec.summary.uavs, again.uavs, strict=True):  # as the plant sends them
        for f in dataclasses.fields(u):
            v = getattr(u, f.name)
            if f.name != "id" and hasattr(wire, f.name):
                setattr(wire, f.name, -1.0 if isinstance(v, float) and np.isnan(v) else v)
    md = metrics_markdown(rec)
    own = md[md.index("own RunSummary") :]
    assert own.count("| yes |") == len(rec.uav_ids) and "| NO |" not in own
    assert own.count("| n/a |") == len(rec.uav_ids) and "| -1 |" not in own


def test_report_of_a_missing_file_is_a_usage_error(tmp_path):
    proc = start("report", str(tmp_path / "nope.mcap"), "--out", str(tmp_path))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2 and "no such file" in err
