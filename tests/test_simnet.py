"""`swarm sim --fault`: faults injected in process, through the wire's messages and logic.

The reliability bounds of docs/reliability.md, on the in-process simulation (deterministic: the
same rules and seed give the same run); the distributed runs of tests/test_faults.py show the
same on the wire.
"""

from __future__ import annotations

import numpy as np
import pytest

from swarm import config, sim
from swarm.faults.injector import parse_rules
from swarm.sim import faulted as simnet

pytestmark = pytest.mark.faults


@pytest.fixture(scope="module")
def scenario():
    return config.load("paper-disturbed")


@pytest.fixture(scope="module")
def fault_free(scenario):
    return sim.run(scenario)


def _run(sc, *rules):
    return simnet.run(sc, rules=parse_rules(list(rules)))


def _rms2(res) -> np.ndarray:
    return np.array([u.rms_error_second_half_m for u in res.metrics.uavs])


def _window_rms(res, lo_s: float, hi_s: float) -> np.ndarray:
    m = (res.t_s >= lo_s) & (res.t_s < hi_s)
    return np.sqrt((np.linalg.norm(res.err[m, :, :2], axis=2) ** 2).mean(axis=0))


def test_without_faults_the_networked_sim_is_the_sim(scenario, fault_free):
    """Every message encoded, injected (p = 0) and decoded: the same arithmetic, same order."""
    res = _run(scenario, "drop:*:p=0")
    assert np.array_equal(res.pose, fault_free.pose)
    assert np.array_equal(res.cmd, fault_free.cmd)
    assert res.faults.totals()["dropped"] == 0 and res.faults.command_misses == 0


def test_a_run_is_repeatable_and_its_seed_matters(scenario):
    a = _run(scenario, "drop:state:p=0.3")
    b = _run(scenario, "drop:state:p=0.3")
    c = _run(scenario, "drop:state:p=0.3,seed=5")
    assert np.array_equal(a.pose, b.pose)
    assert a.faults.injectors == b.faults.injectors
    assert not np.array_equal(a.pose, c.pose)


@pytest.mark.parametrize("seed", range(5))
def test_30_percent_state_loss_keeps_followers_within_twice_fault_free(scenario, fault_free, seed):
    res = _run(scenario, f"drop:state:p=0.3,seed={seed}")
    dropped = res.faults.totals()["dropped"]
    n_states = (scenario.fleet.count - 1) * scenario.ticks  # the last UAV has no follower
    assert 0.25 * n_states < dropped < 0.35 * n_states
    assert np.all(_rms2(res)[1:] <= 2.0 * _rms2(fault_free)[1:])


def test_corrupted_payloads_are_caught_and_count_as_lost(scenario, fault_free):
    """The CRC catches every corrupted state: none is flown into a reference (a single flipped
    bit of a pose, decoded, diverged the chain before), so corruption costs what a loss does."""
    res = _run(scenario, "corrupt:state:p=0.2")
    corrupted = res.faults.totals()["corrupted"]
    assert corrupted > 100 and res.faults.malformed_dropped == corrupted
    assert np.all(_rms2(res)[1:] <= 2.0 * _rms2(fault_free)[1:])


def test_delays_within_the_sample_change_nothing(scenario, fault_free):
    """Measurements and commands late by less than a sample still make their tick."""
    res = _run(scenario, "delay:measurement:ms=150", "delay:command:ms=300,jitter_ms=40")
    assert res.faults.totals()["delayed"] == 2 * 3 * scenario.ticks
    assert res.faults.command_misses == 0
    assert np.array_equal(res.pose, fault_free.pose)


def test_late_and_reordered_states_cost_nothing_once_flying(scenario, fault_free):
    """A state late by less than the time gap arrives before it is the reference; only at the
    start (before tick D the newest state is the reference) is a late one missed."""
    res = _run(scenario, "delay:state:ms=600", "reorder:state:p=0.3,hold_ms=400")
    assert res.faults.totals()["delayed"] > 0 and res.faults.totals()["reordered"] > 0
    assert np.allclose(_rms2(res), _rms2(fault_free), rtol=0.02)


def test_duplicated_commands_change_nothing(scenario, fault_free):
    res = _run(scenario, "dup:command:p=0.5,copies=2", "dup:measurement:p=0.5")
    assert res.faults.totals()["duplicated"] > 0
    assert np.array_equal(res.pose, fault_free.pose)


def test_partition_of_a_followers_state_recovers_within_20_s(scenario, fault_free):
    """UAV 2's broadcasts cut off from 60 to 70 s: UAV 3 bridges, then enters safe mode, and
    is back within 2x its fault-free error within 20 s of the end; everyone keeps apart."""
    res = _run(scenario, "partition:uav/2/state:from_s=60,to_s=70")
    assert res.faults.totals()["partitioned"] == 20
    assert res.metrics.min_separation_m > 10.0
    late = _window_rms(res, 90.0, 200.0)
    assert np.all(late <= 2.0 * _window_rms(fault_free, 90.0, 200.0))


def test_full_partition_of_a_uav_recovers_within_20_s(scenario, fault_free):
    """All of UAV 2's traffic (measurements, commands, state) cut off for 10 s: the plant flies
    its plan, then its safe command (an orbit at the loiter speed), UAV 3 its safe mode; the
    UAVs keep apart and every one is back within 2x fault-free 20 s after the end (with a
    straight-line safe command at 5 m/s UAV 3 needed 30 s, measured)."""
    res = _run(scenario, "partition:uav=2:from_s=60,to_s=70")
    assert res.faults.safe_commands >= 1
    assert res.metrics.min_separation_m > 10.0
    late = _window_rms(res, 90.0, 200.0)
    assert np.all(late <= 2.0 * _window_rms(fault_free, 90.0, 200.0))


@pytest.mark.parametrize("seed", range(5))
def test_20_percent_command_loss_keeps_every_uav_within_twice_fault_free(
    scenario, fault_free, seed
):
    """Every lost command is flown from the UAV's policy (its controller's affine law around
    the plan, on the true pose: swarm.control.command_hold) or plan; every UAV within 2x fault-free
    (measured 1.03-1.09x over seeds 0-4; with the plan alone 2.2-3.3x) and the UAVs apart."""
    res = _run(scenario, f"drop:command:p=0.2,seed={seed}")
    f = res.faults
    assert f.command_misses == f.totals()["dropped"] > 200
    assert f.planned_commands >= 0.9 * f.command_misses
    assert f.policy_commands >= 0.9 * f.command_misses
    assert res.metrics.min_separation_m > 10.0
    assert np.all(_rms2(res) <= 2.0 * _rms2(fault_free))


def test_20_percent_command_loss_with_the_plan_alone_is_worse(scenario, fault_free):
    """The comparison the policy is for: the plant flying the plan only (open loop over each
    lost sample) is bounded but above 2x (measured 2.3 / 2.2 / 2.8x at the default seed)."""
    res = simnet.run(scenario, rules=parse_rules(["drop:command:p=0.2"]), policy=False)
    assert res.faults.policy_commands == 0
    ratio = _rms2(res) / _rms2(fault_free)
    assert np.all(ratio <= 3.0) and np.any(ratio > 2.0)


def test_lost_measurements_are_bridged_by_the_plan_and_the_observer_model(scenario, fault_free):
    """The leader's measurements lost 20 % of the time: the plant flies its plan, and the
    controller runs its observer over the gap on the model (holding d_hat or ignoring the gap
    doubled the leader's error, measured)."""
    res = _run(scenario, "drop:uav/1/measurement:p=0.2")
    assert res.faults.command_misses == res.faults.totals()["dropped"]
    assert np.all(_rms2(res) <= 2.0 * _rms2(fault_free))  # measured 1.08 / 1.0 / 1.0x


def test_a_leader_cut_off_from_its_measurements_orbits_and_recovers_within_20_s(
    scenario, fault_free
):
    """The leader's measurements lost from 60 to 70 s: its agent cannot command, so the plant
    flies its policy, its plan, then the safe command (an orbit); its followers follow it.
    After the gap the controller restarts its disturbance estimate (rolling the model over
    the unknown inputs flown drove d_hat to its clip for 27 s, measured) and every UAV is
    back within 2x fault-free within 20 s; the UAVs keep apart (measured 13.5 m)."""
    res = _run(scenario, "partition:uav/1/measurement:from_s=60,to_s=70")
    assert res.faults.safe_commands == 1
    assert res.metrics.min_separation_m > 10.0
    late = _window_rms(res, 90.0, 200.0)
    assert np.all(late <= 2.0 * _window_rms(fault_free, 90.0, 200.0))


def test_scenario_fault_table_routes_sim_run_through_the_network(scenario):
    sc = config.load("paper-disturbed", ["faults.rules=['drop:state:p=0.3']", "faults.seed=3"])
    res = sim.run(sc)
    assert res.faults is not None and res.faults.totals()["dropped"] > 0
    again = simnet.run(scenario, rules=parse_rules(["drop:state:p=0.3"]), seed=3)
    assert np.array_equal(res.pose, again.pose)


def test_faulted_sim_recording_holds_each_injectors_counts(scenario, tmp_path):
    from swarm.recording.outputs import write_mcap
    from swarm.recording.reader import read_messages

    res = _run(scenario, "drop:command:p=0.2", "partition:uav/2/state:from_s=60,to_s=70")
    path = write_mcap(res, tmp_path / "f.mcap")
    got = {}
    for topic, _, m in read_messages(path):
        if topic.endswith("/faults"):
            got[m.header.uav_id] = [
                {k: getattr(r, k) for k in res.faults.injectors[0]["counters"][0]} for r in m.rules
            ]
    own = {inj["uav_id"]: inj["counters"] for inj in res.faults.injectors}
    assert got == own
    assert sum(c["dropped"] for cs in own.values() for c in cs) > 0
