"""Injected-fault counts in the recording equal the injector's own.

A short lockstep run over loopback (router, `swarm record`, plant and 3 agents as subprocesses)
with four fault rules in every process. Each process's FaultInjector logs its own final counts
at close (``FAULTS {json}`` on stderr); the recorder writes every ``FaultCounters`` published
on ``swarm/<run>/faults`` to the MCAP. The last recorded counters of each process (its total)
must equal what its injector logged, rule by rule, and be nonzero.

The leader's agent publishes its network trace (~0.3 MB) after the run, then its final counters:
this also checks that a process's last messages reach the recorder before its session closes
(swarm.wire.transport.Bus linger_s; without it the last trace and counters of an agent were missing
from the recording in ~40 % of loaded runs in peer mode).
"""

from __future__ import annotations

import itertools
import json
import signal
import time

import pytest
from conftest import start, stop

from swarm import faults
from swarm.processes.launcher import free_port
from swarm.recording.reader import read_messages
from swarm.wire import messages as msg

pytestmark = [pytest.mark.faults, pytest.mark.zenoh]

RUN = "faultrec"
TICKS = 60  # 30 s of the paper scenario at dt = 0.5 s
BUDGET_S = 50.0  # the whole distributed run, startup to the finalised MCAP
RULES = [
    "drop:state:p=0.3",  # published by the agents
    "dup:command:p=0.3",  # published by the agents
    "corrupt:state:p=0.3",  # published by the agents (after the drop rule)
    "partition:plant/state:from_s=5,to_s=10",  # published by the plant: ticks 10..19
]
# The counter each rule's kind moves (the others stay 0).
MOVES = {"drop": "dropped", "dup": "duplicated", "corrupt": "corrupted", "partition": "partitioned"}


def _lines(text: str, tag: str) -> list[dict]:
    return [json.loads(ln.split(tag, 1)[1]) for ln in text.splitlines() if tag in ln]


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    """The injectors' own final counts by UAV id (0 = the plant), the recorder's report and the
    recorded FaultCounters of each process in file order."""
    deadline = time.monotonic() + BUDGET_S

    def left() -> float:
        return max(1.0, deadline - time.monotonic())

    out_dir = tmp_path_factory.mktemp("faultrec")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    fa = [x for r in RULES for x in ("--fault", r)]
    router = start("router", "--listen", endpoint)
    procs = [router]
    try:
        time.sleep(0.5)
        # The recorder first, subscribed before anything is published.
        rec = start("record", "--connect", endpoint, "--run-id", RUN, "--out", str(out_dir))
        procs.append(rec)
        assert rec.stdout.readline().startswith(f"swarm record: run {RUN}")
        time.sleep(0.5)  # let the router propagate the subscription
        plant = start(
            "plant", "paper", "--connect", endpoint, "--run-id", RUN,
            "--set", f"scenario.duration_s={TICKS // 2}",
            "--deadline-ms", "2000", *fa,
        )  # fmt: skip
        procs.append(plant)
        common = ("--connect", endpoint, "--run-id", RUN, "--solver", "exact", *fa)
        agents = [start("agent", "--role", r, *common) for r in ("leader", "follower", "follower")]
        procs += agents
        p_out, p_err = plant.communicate(timeout=left())
        assert plant.returncode == 0, p_err[-3000:]
        summary = json.loads(next(ln for ln in p_out.splitlines() if ln.startswith("SUMMARY "))[8:])
        assert summary["ticks"] == TICKS
        errs = [p_err]
        for a in agents:
            _, a_err = a.communicate(timeout=left())
            assert a.returncode == 0, a_err[-3000:]
            errs.append(a_err)
        # Every publisher has exited (its final counters were put before its session closed);
        # let the last samples in flight reach the recorder, then stop it cleanly (SIGTERM:
        # it writes what is queued and finalises the file).
        time.sleep(1.0)
        rec.send_signal(signal.SIGTERM)
        r_out, r_err = rec.communicate(timeout=left())
        assert rec.returncode == 0, r_err[-3000:]
        report = json.loads(next(ln for ln in r_out.splitlines() if ln.startswith("RECORDED "))[9:])
    finally:
        for p in reversed(procs):
            stop(p)
    own: dict[int, dict] = {}
    for e in errs:
        for d in _lines(e, "FAULTS "):
            assert d["uav_id"] not in own, f"two injectors with UAV id {d['uav_id']}"
            own[d["uav_id"]] = d
    recorded: dict[int, list] = {}
    for topic, _, m in read_messages(out_dir / f"{RUN}.mcap"):
        if topic == "/faults":
            assert isinstance(m, msg.FaultCounters)
            recorded.setdefault(m.header.uav_id, []).append(m)
    return own, report, recorded


def _counts(m) -> list[dict[str, int]]:
    return [{k: getattr(r, k) for k in faults.COUNTERS} for r in m.rules]


def _total(m) -> int:
    return sum(sum(c.values()) for c in _counts(m))


def test_every_process_logged_its_counts_and_was_recorded(flown):
    own, report, recorded = flown
    roles = {u: d["role"] for u, d in own.items()}
    assert roles == {0: "plant", 1: "agent", 2: "agent", 3: "agent"}
    assert set(recorded) == set(own)
    assert report["per_topic"]["/faults"] == sum(len(v) for v in recorded.values())
    assert "FaultCounters" not in json.dumps(report["dropped"])


def test_recorded_fault_counts_equal_the_injectors_own(flown):
    own, _, recorded = flown
    for uid, seq in recorded.items():
        assert [[r.rule for r in m.rules] for m in seq] == [RULES] * len(seq), uid
    # per process, rule by rule: the last recorded counters = the injector's own final counts
    got = {uid: _counts(seq[-1]) for uid, seq in recorded.items()}
    mine = {uid: d["rules"] for uid, d in own.items()}
    history = {uid: [_total(m) for m in seq] for uid, seq in recorded.items()}
    assert got == mine, f"recorded totals per process, in file order: {history}"
    totals = dict.fromkeys(RULES, 0)
    for uid, seq in sorted(recorded.items()):
        for rule, g in zip(RULES, got[uid], strict=True):
            moved = MOVES[rule.split(":", 1)[0]]
            assert all(v == 0 for k, v in g.items() if k != moved), (uid, rule, g)
            totals[rule] += g[moved]
        # the counters only grow, so the last one is the total
        for a, b in itertools.pairwise(seq):
            for ca, cb in zip(_counts(a), _counts(b), strict=True):
                assert all(ca[k] <= cb[k] for k in faults.COUNTERS), (uid, ca, cb)
        # every process injected something (the plant: the partition of its plant/state)
        assert _total(seq[-1]) > 0, (uid, got[uid])
    print("recorded fault totals", totals)
    assert all(n > 0 for n in totals.values()), totals
    assert totals["partition:plant/state:from_s=5,to_s=10"] == 10  # ticks 10..19
    # every agent publishes one state and one command per tick
    for rule in RULES[:3]:
        assert totals[rule] < 3 * TICKS * 0.6, (rule, totals[rule])
