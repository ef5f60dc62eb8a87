"""Key expressions: layout, round trips, rejection of bad run ids / UAV ids / keys, and that
Zenoh itself accepts and matches them as intended."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
import zenoh
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.wire import keys
from swarm.wire.keys import InvalidKeyError, Topic

run_ids = st.from_regex(r"\A[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}\Z")
uav_ids = st.integers(1, keys.MAX_UAV_ID)


def test_layout() -> None:
    r = "run-1"
    assert keys.measurement_key(r, 3) == "swarm/run-1/uav/3/measurement"
    assert keys.command_key(r, 3) == "swarm/run-1/uav/3/command"
    assert keys.state_key(r, 3) == "swarm/run-1/uav/3/state"
    assert keys.telemetry_key(r, 3) == "swarm/run-1/uav/3/telemetry"
    assert keys.trace_key(r, 3) == "swarm/run-1/uav/3/trace"
    assert keys.plant_state_key(r) == "swarm/run-1/plant/state"
    assert keys.join_key(r) == "swarm/run-1/plant/join"
    assert keys.topology_key(r) == "swarm/run-1/plant/topology"
    assert keys.summary_key(r) == "swarm/run-1/plant/summary"
    assert keys.faults_key(r) == "swarm/run-1/faults"
    assert keys.alive_uav_key(r, 3) == "swarm/run-1/alive/uav/3"
    assert keys.alive_plant_key(r) == "swarm/run-1/alive/plant"
    assert keys.run_wildcard(r) == "swarm/run-1/**"
    assert keys.all_runs_wildcard() == "swarm/**"
    assert keys.uav_topic_wildcard(r, Topic.COMMAND) == "swarm/run-1/uav/*/command"
    assert keys.alive_wildcard(r) == "swarm/run-1/alive/**"


def _all_keys(run: str, uav: int) -> list[str]:
    return [
        keys.key(run, t, uav if t in keys.UAV_TOPICS or t is Topic.ALIVE_UAV else None)
        for t in Topic
    ]


@settings(max_examples=300, deadline=None)
@given(run=run_ids, uav=uav_ids)
def test_round_trip(run: str, uav: int) -> None:
    for k in _all_keys(run, uav):
        parsed = keys.parse_key(k)
        assert parsed.run_id == run
        assert parsed.key == k
        per_uav = parsed.topic in keys.UAV_TOPICS or parsed.topic is Topic.ALIVE_UAV
        assert parsed.uav_id == (uav if per_uav else None)


def test_every_topic_parses_to_itself() -> None:
    seen = {keys.parse_key(k).topic for k in _all_keys("r", 7)}
    assert seen == set(Topic)


@settings(max_examples=100, deadline=None)
@given(run=run_ids, uav=uav_ids)
def test_zenoh_accepts_and_matches(run: str, uav: int) -> None:
    everything = zenoh.KeyExpr(keys.run_wildcard(run))
    other_run = zenoh.KeyExpr(keys.run_wildcard(run + "x" if len(run) < 64 else run[:-1]))
    for k in _all_keys(run, uav):
        ke = zenoh.KeyExpr(k)  # raises if zenoh rejects the key
        assert str(ke) == k  # already canonical
        assert everything.includes(ke)
        assert not other_run.intersects(ke)
        assert zenoh.KeyExpr(keys.all_runs_wildcard()).includes(ke)
    for t in keys.UAV_TOPICS:
        wild = zenoh.KeyExpr(keys.uav_topic_wildcard(run, t))
        assert wild.includes(zenoh.KeyExpr(keys.key(run, t, uav)))
        for other in keys.UAV_TOPICS - {t}:
            assert not wild.intersects(zenoh.KeyExpr(keys.key(run, other, uav)))
    alive = zenoh.KeyExpr(keys.alive_wildcard(run))
    assert alive.includes(zenoh.KeyExpr(keys.alive_uav_key(run, uav)))
    assert alive.includes(zenoh.KeyExpr(keys.alive_plant_key(run)))
    assert not alive.intersects(zenoh.KeyExpr(keys.state_key(run, uav)))


@pytest.mark.parametrize(
    "bad",
    [
        "",
        "a/b",
        "a*",
        "**",
        "a b",
        "-x",
        ".x",
        "_x",
        "x" * 65,
        "ü",
        "$x",
        "a#b",
        "a?b",
        "a:b",
        "a\n",
    ],
)
def test_bad_run_ids_rejected(bad: str) -> None:
    with pytest.raises(InvalidKeyError) as info:
        keys.validate_run_id(bad)
    assert "A-Z a-z 0-9 _ . -" in str(info.value)  # the error names the allowed characters
    with pytest.raises(InvalidKeyError):
        keys.state_key(bad, 1)
    with pytest.raises(InvalidKeyError):
        keys.run_wildcard(bad)


def test_good_run_ids() -> None:
    for good in ("a", "0", "run-2024-05-01T12.00.00_seed3", "A" * 64):
        assert keys.validate_run_id(good) == good


@pytest.mark.parametrize("bad", [0, -1, 2**32, True, False, 1.0, "3", None])
def test_bad_uav_ids_rejected(bad: object) -> None:
    with pytest.raises(InvalidKeyError, match="UAV id"):
        keys.validate_uav_id(bad)  # type: ignore[arg-type]
    with pytest.raises(InvalidKeyError):
        keys.command_key("r", bad)  # type: ignore[arg-type]


def test_uav_id_required_exactly_for_per_uav_topics() -> None:
    with pytest.raises(InvalidKeyError, match="needs a UAV id"):
        keys.key("r", Topic.STATE)
    with pytest.raises(InvalidKeyError, match="takes no UAV id"):
        keys.key("r", Topic.PLANT_STATE, 3)
    with pytest.raises(InvalidKeyError, match="unknown topic"):
        keys.key("r", "nope")
    with pytest.raises(InvalidKeyError, match="not a per-UAV topic"):
        keys.uav_topic_wildcard("r", Topic.JOIN)
    assert keys.key("r", "plant/state") == "swarm/r/plant/state"


@pytest.mark.parametrize(
    ("bad", "why"),
    [
        ("foo/r/uav/1/state", "not of the form"),
        ("swarm", "not of the form"),
        ("swarm/r", "not of the form"),
        ("swarm/a b/uav/1/state", "invalid run id"),
        ("swarm/*/uav/1/state", "invalid run id"),
        ("swarm/r/uav/01/state", "UAV id"),
        ("swarm/r/uav/0/state", "UAV id"),
        ("swarm/r/uav/-1/state", "UAV id"),
        ("swarm/r/uav/4294967296/state", "UAV id"),
        ("swarm/r/uav/*/state", "UAV id"),
        ("swarm/r/uav/1/unknown", "unknown UAV topic"),
        ("swarm/r/uav/1/state/extra", "unknown topic"),
        ("swarm/r/uav/1", "unknown topic"),
        ("swarm/r/plant/unknown", "unknown topic"),
        ("swarm/r/plant", "unknown topic"),
        ("swarm/r/alive/uav/x", "UAV id"),
        ("swarm/r/alive/uav", "unknown topic"),
        ("swarm/r/**", "unknown topic"),
        ("swarm/r/measurement", "unknown topic"),
        ("swarm/r/faults/", "unknown topic"),
    ],
)
def test_parse_rejects_with_a_clear_error(bad: str, why: str) -> None:
    with pytest.raises(InvalidKeyError, match=why) as info:
        keys.parse_key(bad)
    assert repr(bad) in str(info.value) or why == "not of the form"


def test_parse_rejects_non_strings() -> None:
    with pytest.raises(InvalidKeyError):
        keys.parse_key(b"swarm/r/faults")  # type: ignore[arg-type]


def test_mcap_topics() -> None:
    assert keys.mcap_topic(keys.parse_key("swarm/r/uav/3/state")) == "/uav/3/state"
    assert keys.mcap_topic(keys.parse_key("swarm/r/plant/state")) == "/plant/state"
    assert keys.mcap_topic(keys.parse_key("swarm/r/faults")) == "/faults"
    assert keys.mcap_topic(keys.parse_key("swarm/r/alive/uav/2")) == "/alive/uav/2"
    assert keys.mcap_topic(keys.parse_key("swarm/r/alive/plant")) == "/alive/plant"


def test_no_zenoh_import_in_pure_modules() -> None:
    """swarm.wire.keys and swarm.wire.messages stay importable without zenoh/rerun/mcap."""
    root = Path(keys.__file__).resolve().parent
    for name in ("keys.py", "messages.py"):
        imported: set[str] = set()
        for node in ast.walk(ast.parse((root / name).read_text())):
            if isinstance(node, ast.Import):
                imported |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module:
                imported.add(node.module.split(".")[0])
        assert not imported & {"zenoh", "rerun", "mcap", "mcap_protobuf"}, (name, imported)


def test_the_key_cache_keeps_refusing_what_it_refused():
    """Keys are cached; a cached 1 must not let True through, nor an unhashable run id crash."""
    assert keys.command_key("cache-run", 1) == "swarm/cache-run/uav/1/command"
    with pytest.raises(keys.InvalidKeyError, match="invalid UAV id True"):
        keys.command_key("cache-run", True)
    with pytest.raises(keys.InvalidKeyError, match="invalid run id"):
        keys.key(["cache-run"], keys.Topic.COMMAND, 1)
