"""swarm.sweep on a real Dask cluster (a LocalCluster of two worker processes on loopback)
gives the same table as the local run."""

from __future__ import annotations

import pytest

import swarm
from swarm.sweeps import is_timing

distributed = pytest.importorskip("distributed", reason="the 'cluster' extra (Dask) is missing")

pytestmark = [pytest.mark.sweep, pytest.mark.timeout(300)]

ARGS = {
    "seeds": "0:3",
    "grid": {"fault": "drop:state:p=0.1,0.3"},
    "overrides": {"scenario.duration_s": 20},
    "figures": False,
}


def _comparable(table):
    return table.select([c for c in table.column_names if not is_timing(c)]).to_pylist()


def test_a_sweep_on_a_dask_cluster_equals_the_local_one(tmp_path, monkeypatch):
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    local = swarm.sweep("paper-disturbed", workers=1, out=tmp_path / "local", **ARGS)
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        timeout=60,
    ) as cluster:
        remote = swarm.sweep("paper-disturbed", cluster=cluster.scheduler_address,
                             out=tmp_path / "cluster", **ARGS)  # fmt: skip
        assert (remote.runs, remote.executed, remote.failed) == (6, 6, [])
        assert remote.table.num_rows == 6 * 3
        assert _comparable(remote.table) == _comparable(local.table)
        # DASK_SCHEDULER_ADDRESS stands for --cluster; the table is complete: nothing runs
        monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster.scheduler_address)
        again = swarm.sweep("paper-disturbed", out=tmp_path / "cluster", **ARGS)
        assert (again.executed, again.skipped) == (0, 6)


def test_an_unreachable_scheduler_is_a_config_error(monkeypatch):
    from swarm.config.scenario import ConfigError
    from swarm.sweeps import _runner

    monkeypatch.setattr(_runner, "CONNECT_TIMEOUT_S", 2.0)
    with pytest.raises(ConfigError, match=r"--cluster 'tcp://127\.0\.0\.1:1': cannot reach"):
        swarm.sweep("paper", cluster="tcp://127.0.0.1:1", overrides={"scenario.duration_s": 5})
