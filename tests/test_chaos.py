"""`swarm up --chaos`: process faults."""

from __future__ import annotations

import json

import pytest
from conftest import start

from swarm.config.scenario import ConfigError
from swarm.faults.chaos import ChaosAction, parse_chaos

pytestmark = pytest.mark.faults


def test_grammar():
    assert parse_chaos(["kill:3@40+restart:2.5", "stop:2@10-20", "router@100"]) == [
        ChaosAction("kill", 40.0, 3, restart_after_s=2.5),
        ChaosAction("stop", 10.0, 2, until_s=20.0),
        ChaosAction("router", 100.0),
    ]
    for bad, needle in [
        ("kill:3", "expected kill:UAV@T"),
        ("stop:2@20-10", "must follow"),
        ("kill:0@5", "UAV ids start at 1"),
        ("explode:1@2", "expected kill:UAV@T"),
    ]:
        with pytest.raises(ConfigError, match=needle):
            parse_chaos([bad])


@pytest.mark.zenoh
def test_scenario_crash_list_strings_and_tables():
    from swarm import config
    from swarm.faults.chaos import chaos_of_scenario

    sc = config.load("paper", ['faults.crash=["kill:3@40+restart:3"]'])
    assert parse_chaos(chaos_of_scenario(sc)) == [ChaosAction("kill", 40.0, 3, None, 3.0)]
    text = config.dumps(config.load("figure-eight"))  # a scenario without a [faults] table
    tables = """
[[faults.crash]]
kind = "stop"
uav = 2
at_s = 30.0
until_s = 35.0

[[faults.crash]]
kind = "router"
at_s = 100
"""
    got = parse_chaos(chaos_of_scenario(config.loads(text + tables)))
    assert got == [ChaosAction("stop", 30.0, 2, until_s=35.0), ChaosAction("router", 100.0)]
    for bad, needle in (
        ('[[faults.crash]]\nkind = "nuke"\nat_s = 1\n', "faults.crash[0].kind"),
        ('[[faults.crash]]\nkind = "kill"\nat_s = 1\n', "faults.crash[0].uav"),
        ('[[faults.crash]]\nkind = "stop"\nuav = 2\nat_s = 1\n', "until_s"),
        ('[[faults.crash]]\nkind = "kill"\nuav = 2\nat_s = -1\n', "at_s"),
        ('[[faults.crash]]\nkind = "kill"\nuav = 2\nat = 1\n', "unknown key"),
    ):
        with pytest.raises(ConfigError, match=needle.replace("[", r"\[").replace("]", r"\]")):
            chaos_of_scenario(config.loads(text + "\n" + bad))


def test_process_chaos_needs_one_uav_per_process():
    """Killing a process that flies several UAVs would take all of them down: refused, one
    line, before anything starts."""
    proc = start("up", "paper", "--uavs-per-agent", "2", "--chaos", "kill:2@10", "--no-record")
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert "--uavs-per-agent 1" in err and "Traceback" not in err


def _up_with_chaos(tmp_path, *actions: str, insecure: bool = False) -> tuple[str, dict]:
    """`swarm up paper` in real time at 10x with the chaos ``actions``: (stderr, summary)."""
    out = tmp_path / "s.json"
    chaos = [x for a in actions for x in ("--chaos", a)]
    proc = start(
        "up", "paper", "--no-record", "--realtime", "--speed", "10", "--json", str(out),
        *chaos, "--timeout", "120", *(["--insecure"] if insecure else []),
    )  # fmt: skip
    _, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err[-3000:]
    return err, json.loads(out.read_text())


def test_follower_killed_restarted_and_router_restarted_in_real_time(tmp_path):
    """UAV 3 SIGKILLed at t = 40 s and restarted 3 s later (it asks for its old id and rejoins
    at the tail); the router killed and restarted at t = 100 s. Real time at 10x."""
    err, s = _up_with_chaos(tmp_path, "kill:3@40+restart:3", "router@100")
    assert "SIGKILL UAV 3" in err and "restarting the router" in err
    assert s["departures"] == [3]
    assert sorted(s["joins"]) == [1, 2, 3, 3]  # UAV 3 twice: it rejoined with its old id
    assert s["ticks"] == 400
    for u in s["uavs"]:
        assert u["final_error_m"] < 0.5, u  # all converged again, the rejoined UAV included
    assert s["min_separation_m"] > 10.0


def test_a_follower_hung_past_the_departure_grace_rejoins_as_a_new_uav(tmp_path):
    """UAV 2 SIGSTOPped for 6 s of wall time (t = 40-100 s at 10x): the plant removes it
    (its 1 s lease, then the 3 s departure grace). Continued, its agent used to idle until
    the end of the run; now it finds its UAV gone from the plant's chain, joins again and
    flies the new UAV 4 at the tail, which converges. The launcher knows the process under
    its new UAV id too (a later chaos action on UAV 4 reaches it). Insecure: a secure agent
    asks for its certificate's UAV id (see the next test)."""
    err, s = _up_with_chaos(tmp_path, "stop:2@40-100", "stop:4@185-186", insecure=True)
    assert "SIGSTOP UAV 4 at t = 185 s" in err, err[-3000:]
    assert s["departures"] == [2]
    assert sorted(s["joins"]) == [1, 2, 3, 4]
    final = {u["id"]: u["final_error_m"] for u in s["uavs"]}
    assert final[4] < 0.5 and final[3] < 0.5, final  # UAV 3 re-linked to the leader


def test_a_hung_follower_rejoins_under_its_own_id_when_secure(tmp_path):
    """The same hang with credentials (the default): the agent holds uav-2's certificate and
    asks for UAV 2 again, so it rejoins as UAV 2 at the tail; no UAV 4 is made."""
    err, s = _up_with_chaos(tmp_path, "stop:2@40-100", "stop:4@185-186")
    assert s["secure"] is True
    assert "no live agent flies UAV 4" in err, err[-3000:]
    assert s["departures"] == [2]
    assert sorted(s["joins"]) == [1, 2, 2, 3]
    final = {u["id"]: u["final_error_m"] for u in s["uavs"]}
    assert sorted(final) == [1, 2, 3]
    assert final[2] < 0.5 and final[3] < 0.5, final
