"""The string-stability ratio: each follower's RMS position error over its predecessor's."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm import config
from swarm.model.metrics import (
    RunSummary,
    UavMetrics,
    format_table,
    max_string_ratio,
    string_stability_ratios,
)
from swarm.recording.arrays import load_recording, recompute_summary
from swarm.recording.outputs import write_mcap
from swarm.sim import inprocess


def _uav(uid: int, rms: float) -> UavMetrics:
    return UavMetrics(uid, rms, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0.0, 0.0)


def test_hand_computed_ratios():
    # 2 / 1, 1 / 2, 0 / 1, 0.5 / 0
    assert string_stability_ratios([1.0, 2.0, 1.0, 0.0, 0.5]) == [2.0, 0.5, 0.0, math.inf]
    assert max_string_ratio([2.0, 0.5, 0.0, math.inf]) == math.inf
    assert string_stability_ratios([4.0, 1.0, 0.25]) == [0.25, 0.25]
    r = string_stability_ratios([0.0, 0.0, 3.0])  # 0 / 0, then 3 / 0
    assert math.isnan(r[0]) and r[1] == math.inf
    assert max_string_ratio([math.nan, 0.75]) == 0.75
    assert string_stability_ratios([1.3]) == [] and math.isnan(max_string_ratio([]))


def test_the_summary_carries_them():
    s = RunSummary("x", "dnn", 10, 0.1, 5.0, [_uav(1, 2.0), _uav(2, 3.0), _uav(3, 1.5)])
    assert s.string_stability_ratios == [1.5, 0.5] and s.string_stability_max_ratio == 1.5
    d = s.to_dict()
    assert d["string_stability_ratios"] == [1.5, 0.5] and d["string_stability_max_ratio"] == 1.5
    assert [u["id"] for u in d["uavs"]] == [1, 2, 3]
    table = format_table(s).splitlines()
    assert "max string ratio 1.500" in table[0] and table[1].endswith("rms/pred")
    assert table[3].endswith("1.500") and table[4].endswith("0.500")


@pytest.mark.slow
def test_a_run_s_ratios_are_numpy_s_on_its_arrays(tmp_path):
    sc = config.load("line-gust", ["fleet.count=6", "scenario.duration_s=40"])
    res = inprocess.run(sc)
    e = res.err[:, :, :2]  # (K, N, 2) x_e, y_e
    rms = np.sqrt(np.mean(np.sum(e**2, axis=2), axis=0))  # (N,)
    want = rms[1:] / rms[:-1]
    s = res.summary()
    np.testing.assert_allclose(s["string_stability_ratios"], want, rtol=1e-12)
    assert s["string_stability_max_ratio"] == pytest.approx(want.max(), rel=1e-12)
    # and the same from the recording, as `swarm report` computes them
    rec = load_recording(write_mcap(res, tmp_path / "r.mcap"))
    again = recompute_summary(rec)
    np.testing.assert_allclose(again.string_stability_ratios, want, rtol=1e-12)
