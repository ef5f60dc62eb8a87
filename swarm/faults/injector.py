"""Fault injection on the transport: lost, late, duplicated, reordered, corrupt messages.

A :class:`FaultInjector` sits between a process and the Zenoh wire (``Bus(faults=...)``). Every
put passes ``on_publish`` and every received sample ``on_receive``; each matching rule may drop,
delay, duplicate, reorder or corrupt it. Randomness comes from a seeded numpy Generator per
rule, so a run is repeatable. Counters of every injected fault are published as
``FaultCounters`` on ``swarm/<run>/faults`` every ``PUBLISH_PERIOD_S`` and at close.

Grammar of a rule (``--fault RULE``, repeatable; or ``rules = [...]`` in a scenario's
``[faults]`` table, with an optional ``seed = N``)::

    RULE    := KIND ":" TARGET [":" PARAMS]
    TARGET  := TOPIC | SUFFIX | "uav=" ID | "*"
    PARAMS  := NAME "=" VALUE ("," NAME "=" VALUE)*

    TOPIC   a per-UAV topic (measurement, command, state, telemetry, trace): every UAV's
    SUFFIX  a key suffix after swarm/<run>/, "*" matching one chunk: uav/2/state, plant/state
    uav=ID  every per-UAV key of that UAV (uav/ID/*)

    drop:TARGET:p=P                      drop each message with probability P
    burst:TARGET:p_bad=A,p_good=B[,loss_bad=1,loss_good=0]
                                         Gilbert-Elliott burst loss: good->bad with A,
                                         bad->good with B per message, lose with loss_*
    delay:TARGET:ms=M[,jitter_ms=J]      deliver M ms late (+ uniform 0..J ms), p=1 default
    dup:TARGET:p=P[,copies=N]            send N extra copies (default 1) with probability P
    reorder:TARGET:p=P[,hold_ms=H]       hold a message and release it after the next one on
                                         the same key (or after H ms, default 500)
    corrupt:TARGET:p=P[,bytes=N]         XOR N random bytes (default 1) with nonzero values
    partition:TARGET:from_s=T0,to_s=T1[,clock=sim|wall]
                                         drop everything in [T0, T1): sim time = header tick x
                                         dt (default), or wall seconds since the injector began

Every rule takes ``side=publish|receive`` (default publish: each message meets a rule once,
at its one publisher, even when every process is given the same rules) and ``seed=N``;
drop, dup, reorder, corrupt and delay take ``p``. Example: ``drop:state:p=0.3``,
``burst:command:p_bad=0.05,p_good=0.3``, ``delay:state:ms=200,jitter_ms=50``,
``partition:uav=2:from_s=60,to_s=70``.
"""

from __future__ import annotations

import contextlib
import heapq
import itertools
import json
import logging
import math
import threading
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from swarm.config.scenario import ConfigError
from swarm.control.command_hold import safe_mode_settings
from swarm.wire import keys

Send = Callable[[str, bytes], None]
log = logging.getLogger("swarm.faults.injector")

PUBLISH_PERIOD_S = 1.0
KINDS = ("drop", "burst", "delay", "dup", "reorder", "corrupt", "partition")
COUNTERS = ("dropped", "delayed", "duplicated", "reordered", "corrupted", "partitioned")
_COMMON = {"side": None, "seed": None}
# kind -> {param: (default, lo, hi)}; default None means required.
_PARAMS: dict[str, dict[str, tuple[float | None, float, float]]] = {
    "drop": {"p": (None, 0.0, 1.0)},
    "burst": {
        "p_bad": (None, 0.0, 1.0),
        "p_good": (None, 0.0, 1.0),
        "loss_bad": (1.0, 0.0, 1.0),
        "loss_good": (0.0, 0.0, 1.0),
    },
    "delay": {
        "ms": (None, 0.0, 600_000.0),
        "jitter_ms": (0.0, 0.0, 600_000.0),
        "p": (1.0, 0.0, 1.0),
    },
    "dup": {"p": (None, 0.0, 1.0), "copies": (1.0, 1.0, 100.0)},
    "reorder": {"p": (None, 0.0, 1.0), "hold_ms": (500.0, 0.0, 600_000.0)},
    "corrupt": {"p": (None, 0.0, 1.0), "bytes": (1.0, 1.0, 1e6)},
    "partition": {"from_s": (None, 0.0, math.inf), "to_s": (None, 0.0, math.inf)},
}
_UAV_TOPICS = sorted(t.value for t in keys.UAV_TOPICS)


def _err(text: str, why: str) -> ConfigError:
    return ConfigError(f"--fault {text!r}: {why}")


@dataclass
class Rule:
    """One parsed rule."""

    text: str
    kind: str
    target: tuple[str, ...]  # key chunks after swarm/<run>/, "*" matching one chunk
    params: dict[str, float]
    side: str = "publish"
    clock: str = "sim"
    seed: int | None = None

    def matches(self, key: str) -> bool:
        parts = key.split("/")[2:]
        if self.target == ("*",):
            return parts[:1] != ["faults"]
        return len(parts) == len(self.target) and all(
            t in ("*", p) for t, p in zip(self.target, parts, strict=True)
        )

    def key_expr(self, run_id: str) -> str:
        if self.target == ("*",):
            return f"{keys.PREFIX}/{run_id}/**"
        return "/".join((keys.PREFIX, run_id, *self.target))


def _parse_target(text: str, target: str) -> tuple[str, ...]:
    allowed = f"a topic ({', '.join(_UAV_TOPICS)}), a key suffix like uav/2/state, uav=ID or *"
    if target == "*":
        return ("*",)
    if target.startswith("uav="):
        uid = target[4:]
        if not uid.isdigit() or not 1 <= int(uid) <= keys.MAX_UAV_ID:
            raise _err(text, f"bad UAV id {uid!r} in target (allowed: {allowed})")
        return ("uav", str(int(uid)), "*")
    if target in _UAV_TOPICS:
        return ("uav", "*", target)
    parts = tuple(target.split("/"))
    if len(parts) < 2 or any(not p for p in parts) or parts[0] == "faults":
        raise _err(text, f"unknown target {target!r} (allowed: {allowed})")
    return parts


def parse_rule(text: str) -> Rule:
    """Parse one rule (grammar in the module docstring); ConfigError naming it otherwise."""
    if not isinstance(text, str):
        raise ConfigError(f"--fault {text!r}: a rule is a string like 'drop:state:p=0.3'")
    pieces = text.strip().split(":")
    kind = pieces[0]
    if kind not in KINDS:
        raise _err(text, f"unknown kind {kind!r} (allowed: {', '.join(KINDS)})")
    spec = _PARAMS[kind]
    usage = ",".join(spec) + ",side,seed" + (",clock" if kind == "partition" else "")
    if len(pieces) not in (2, 3) or not pieces[1]:
        raise _err(text, f"expected {kind}:TARGET:PARAMS (params: {usage})")
    target = _parse_target(text, pieces[1])
    given: dict[str, str] = {}
    for item in pieces[2].split(",") if len(pieces) == 3 and pieces[2] else []:
        name, eq, value = item.partition("=")
        name = name.strip()
        if not eq or not name:
            raise _err(text, f"parameter {item!r} is not NAME=VALUE (params: {usage})")
        if (
            name not in spec
            and name not in _COMMON
            and not (kind == "partition" and name == "clock")
        ):
            raise _err(text, f"unknown parameter {name!r} for {kind} (allowed: {usage})")
        if name in given:
            raise _err(text, f"parameter {name!r} given twice")
        given[name] = value.strip()
    side = given.pop("side", "publish")
    if side not in ("publish", "receive"):
        raise _err(text, f"side={side!r}: allowed publish or receive")
    clock = given.pop("clock", "sim")
    if clock not in ("sim", "wall"):
        raise _err(text, f"clock={clock!r}: allowed sim or wall")
    seed = None
    if "seed" in given:
        s = given.pop("seed")
        if not s.isdigit():
            raise _err(text, f"seed={s!r}: a non-negative integer")
        seed = int(s)
    params: dict[str, float] = {}
    for name, (default, lo, hi) in spec.items():
        if name not in given:
            if default is None:
                raise _err(text, f"missing parameter {name!r} (params: {usage})")
            params[name] = default
            continue
        try:
            value = float(given[name])
        except ValueError:
            value = math.nan
        if not lo <= value <= hi:
            raise _err(text, f"{name}={given[name]!r}: a number in [{lo:g}, {hi:g}]")
        params[name] = value
    if kind == "partition" and params["to_s"] <= params["from_s"]:
        raise _err(text, "to_s must be greater than from_s")
    return Rule(text, kind, target, params, side, clock, seed)


def parse_rules(items: list[str]) -> list[Rule]:
    """Parse every rule; ConfigError (one line, naming the rule) on the first bad one."""
    return [parse_rule(t) for t in items]


@dataclass
class _State:
    """Per-rule mutable state: counters, rng, burst chain states, reorder slots."""

    rng: np.random.Generator
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(COUNTERS, 0))
    bad: dict[str, bool] = field(default_factory=dict)
    held: dict[str, tuple[int, bytes, Send]] = field(default_factory=dict)


class FaultInjector:
    """Applies rules to a process's traffic. Thread-safe (Zenoh callbacks run on its threads).

    ``dt_s`` converts a header tick to sim time for partitions (:meth:`bind` sets it later for
    agents, which learn the scenario at join). ``run_id`` names the counters' key.
    """

    def __init__(
        self,
        rules: list[Rule],
        *,
        run_id: str = "default",
        seed: int = 0,
        dt_s: float | None = None,
        role: str = "",
        uav_id: int = 0,
        publish_period_s: float = PUBLISH_PERIOD_S,
        clock: Callable[[], float] = time.monotonic,
        timer_thread: bool = True,
    ) -> None:
        self.rules = list(rules)
        # Without the timer thread (the in-process simulation, on its own clock), delayed and
        # held messages wait for :meth:`pump`.
        self.timer_thread = timer_thread
        self.run_id = keys.validate_run_id(run_id)
        self.seed, self.role, self.dt_s = int(seed), role, dt_s
        self.publish_period_s = publish_period_s
        self._clock = clock
        self._t0 = clock()
        self._lock = threading.RLock()
        self._cv = threading.Condition(self._lock)
        self._heap: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = itertools.count()
        self._thread: threading.Thread | None = None
        self._closed = False
        self._counter_send: Send | None = None
        self._last_publish = clock()
        self._last_tick = 0
        self.uav_id = 0
        self.bind(uav_id=uav_id, dt_s=dt_s)
        self.published: list[Any] = []  # FaultCounters sent (the last is the total)

    # ------------------------------------------------------------------ configuration
    def bind(self, *, uav_id: int | None = None, dt_s: float | None = None) -> None:
        """Set the process's UAV id (reseeds, so UAVs draw independent streams) and dt."""
        with self._lock:
            if dt_s is not None:
                self.dt_s = dt_s
            if uav_id is not None:
                self.uav_id = int(uav_id)
                role = zlib.crc32(self.role.encode())
                self.states = [
                    _State(
                        np.random.default_rng(
                            [self.seed if r.seed is None else r.seed, i, role, self.uav_id]
                        )
                    )
                    for i, r in enumerate(self.rules)
                ]

    @property
    def counters(self) -> list[dict[str, int]]:
        """The injector's own counts, one dict per rule (same order as ``rules``)."""
        with self._lock:
            return [dict(s.counts) for s in self.states]

    def totals(self) -> dict[str, int]:
        out = dict.fromkeys(COUNTERS, 0)
        for c in self.counters:
            for k, v in c.items():
                out[k] += v
        return out

    # ------------------------------------------------------------------ hooks
    def on_publish(self, key: str, payload: bytes, send: Send) -> None:
        if self._counter_send is None:
            self._counter_send = send
        self._apply("publish", key, payload, send)
        self._maybe_publish()

    def on_receive(self, key: str, payload: bytes, deliver: Send) -> None:
        self._apply("receive", key, payload, deliver)

    def _apply(self, side: str, key: str, payload: bytes, out: Send) -> None:
        idx = [i for i, r in enumerate(self.rules) if r.side == side and r.matches(key)]
        if not idx:
            out(key, payload)
            return
        tick = self._tick(payload)  # also the counters' header tick: the latest tick seen
        with self._lock:
            sends: list[tuple[float, bytes]] = [(0.0, payload)]  # (delay s, payload)
            for i in idx:
                if not sends:
                    break
                sends = self._rule(self.rules[i], self.states[i], key, sends, out, tick)
        for delay, p in sends:
            if delay > 0:
                self._schedule(delay, lambda p=p: out(key, p))
            else:
                out(key, p)

    def _tick(self, payload: bytes) -> int | None:
        from swarm.wire import messages as msg

        try:
            t = int(msg.peek_header(payload).tick)
        except Exception:
            return None
        self._last_tick = max(self._last_tick, t)
        return t

    def _rule(self, rule: Rule, st: _State, key: str, sends, out: Send, tick: int | None):
        p, rng, c = rule.params, st.rng, st.counts
        kind = rule.kind
        if kind == "drop":
            kept = [s for s in sends if rng.random() >= p["p"]]
            c["dropped"] += len(sends) - len(kept)
            return kept
        if kind == "burst":
            kept = []
            for s in sends:
                bad = st.bad.get(key, False)
                bad = (rng.random() >= p["p_good"]) if bad else (rng.random() < p["p_bad"])
                st.bad[key] = bad
                if rng.random() < (p["loss_bad"] if bad else p["loss_good"]):
                    c["dropped"] += 1
                else:
                    kept.append(s)
            return kept
        if kind == "partition":
            if rule.clock == "wall":
                t = self._clock() - self._t0
            else:
                if tick is None or self.dt_s is None:
                    return sends  # no sim time known: cannot place it in the window
                t = tick * self.dt_s
            if p["from_s"] <= t < p["to_s"]:
                c["partitioned"] += len(sends)
                return []
            return sends
        if kind == "delay":
            res = []
            for d, s in sends:
                if rng.random() < p["p"]:
                    d += (p["ms"] + rng.uniform(0.0, p["jitter_ms"])) * 1e-3
                    c["delayed"] += 1
                res.append((d, s))
            return res
        if kind == "dup":
            res = []
            for s in sends:
                res.append(s)
                if rng.random() < p["p"]:
                    n = int(p["copies"])
                    res.extend([s] * n)
                    c["duplicated"] += n
            return res
        if kind == "corrupt":
            res = []
            for d, s in sends:
                if s and rng.random() < p["p"]:
                    b = bytearray(s)
                    n = min(int(p["bytes"]), len(b))
                    pos = rng.choice(len(b), size=n, replace=False)
                    for i, x in zip(pos, rng.integers(1, 256, size=n), strict=True):
                        b[int(i)] ^= int(x)
                    s = bytes(b)
                    c["corrupted"] += 1
                res.append((d, s))
            return res
        if kind == "reorder":
            res = []
            for d, s in sends:
                held = st.held.pop(key, None)
                if held is None and rng.random() < p["p"]:
                    token = next(self._seq)
                    st.held[key] = (token, s, out)
                    c["reordered"] += 1
                    self._schedule(p["hold_ms"] * 1e-3, lambda t=token: self._release(st, key, t))
                    continue
                res.append((d, s))
                if held is not None:
                    res.append((d, held[1]))  # the held one goes after the newer message
            return res
        raise AssertionError(kind)

    def _release(self, st: _State, key: str, token: int) -> None:
        with self._lock:
            held = st.held.get(key)
            if held is None or held[0] != token:
                return
            del st.held[key]
        held[2](key, held[1])

    # ------------------------------------------------------------------ timer thread
    def _schedule(self, delay_s: float, fn: Callable[[], None]) -> None:
        with self._cv:
            if self._closed:
                return
            heapq.heappush(self._heap, (self._clock() + delay_s, next(self._seq), fn))
            if self._thread is None and self.timer_thread:
                self._thread = threading.Thread(target=self._timer, name="faults", daemon=True)
                self._thread.start()
            self._cv.notify()

    def _timer(self) -> None:
        while True:
            with self._cv:
                while not self._closed and (not self._heap or self._heap[0][0] > self._clock()):
                    wait = self._heap[0][0] - self._clock() if self._heap else None
                    self._cv.wait(timeout=wait)
                if self._closed:
                    return
                _, _, fn = heapq.heappop(self._heap)
            # The session may be closing: a late message is just lost.
            with contextlib.suppress(Exception):
                fn()

    # ------------------------------------------------------------------ counters
    def counters_message(self):
        from swarm.wire import messages as msg

        m = msg.new(msg.FaultCounters, self.run_id, self._last_tick, time.time_ns(), self.uav_id)
        for r, c in zip(self.rules, self.counters, strict=True):
            m.rules.add(rule=r.text, key_expr=r.key_expr(self.run_id), **c)
        return m

    def _maybe_publish(self, force: bool = False) -> None:
        send = self._counter_send
        if send is None or not self.rules:
            return
        now = self._clock()
        with self._lock:
            if not force and now - self._last_publish < self.publish_period_s:
                return
            self._last_publish = now
            m = self.counters_message()
            self.published.append(m)
        from swarm.wire import messages as msg

        with contextlib.suppress(Exception):
            send(keys.faults_key(self.run_id), msg.encode(m))

    def next_due(self) -> float | None:
        """Clock time of the next delayed or held message, or None."""
        with self._cv:
            return self._heap[0][0] if self._heap else None

    def pump(self) -> None:
        """Deliver the delayed and held messages that are due by the clock (no timer thread)."""
        while True:
            with self._cv:
                if not self._heap or self._heap[0][0] > self._clock():
                    return
                _, _, fn = heapq.heappop(self._heap)
            fn()

    def flush(self) -> None:
        """Deliver every delayed or held message now (used at close)."""
        with self._cv:
            pending, self._heap = self._heap, []
        for _, _, fn in sorted(pending):
            with contextlib.suppress(Exception):
                fn()

    def close(self, send: Send | None = None) -> None:
        """Deliver what is pending, publish the final counters, stop the timer thread."""
        if send is not None:
            self._counter_send = send
        self.flush()
        self._maybe_publish(force=True)
        if self.rules:  # the injector's own counts, for comparison with the published ones
            own = {"uav_id": self.uav_id, "role": self.role, "rules": self.counters}
            log.info("FAULTS %s", json.dumps(own))
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)


def rules_of_scenario(sc: Any) -> tuple[list[Rule], int | None]:
    """Rules and seed of a scenario's ``[faults]`` table (``rules = [...]``, ``seed = N``)."""
    table = dict(getattr(sc, "faults", None) or {})
    allowed = {"rules", "seed", "crash", "safe_after_s", "loiter_mps"}
    unknown = set(table) - allowed
    if unknown:
        raise ConfigError(
            f"faults: unknown key(s) {sorted(unknown)} (allowed: {', '.join(sorted(allowed))})"
        )
    safe_mode_settings(sc)
    items = table.get("rules", [])
    if not isinstance(items, list):
        raise ConfigError(f"faults.rules: expected a list of rule strings, got {items!r}")
    seed = table.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ConfigError(f"faults.seed: expected a non-negative integer, got {seed!r}")
    return parse_rules(items), seed


def injector_from_args(args: Any, sc: Any, role: str) -> FaultInjector | None:
    """The process's fault injector (CLI ``--fault`` rules plus the scenario's), or None."""
    rules = parse_rules(list(getattr(args, "faults", []) or []))
    seed = None
    if sc is not None:
        sc_rules, seed = rules_of_scenario(sc)
        rules += sc_rules
    if not rules:
        return None
    if seed is None:
        seed = sc.scenario.seed if sc is not None else 0
    return FaultInjector(
        rules,
        run_id=getattr(args, "run_id", "default") or "default",
        seed=seed,
        dt_s=sc.scenario.dt_s if sc is not None else None,
        role=role,
    )
