"""Zenoh transport: one session per process, owned by a context manager.

Every process (router, plant, agent, recorder) opens its session through :class:`Bus`.
Choices, with the reasons measured in docs/design.md:
- multicast scouting is off: it does not cross container networks and makes tests leak
  into each other; processes connect to explicit router endpoints;
- state and command publishers use congestion control BLOCK and reliable transport: the
  default DROP loses messages silently under load;
- zenoh-python runs each subscriber's callback on a Python thread of its own, fed by a
  channel from Zenoh's network threads, so a slow callback delays only its own subscriber's
  samples. Most callbacks here only enqueue for the process's main thread; an agent handles
  its measurements right on their thread (one thread hand-off less per tick, measured);
- the session is always closed (a session with callback subscribers that is not closed can
  hang the interpreter at exit).
An optional fault injector (``swarm.faults.injector``) sits between the process and the wire.
"""

from __future__ import annotations

import contextlib
import json
import queue
import re
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import zenoh

DEFAULT_PORT = 7447
DEFAULT_LISTEN = f"tcp/0.0.0.0:{DEFAULT_PORT}"

Callback = Callable[[str, bytes], None]


class TransportError(RuntimeError):
    """The Zenoh session could not be opened or used (bad endpoint, config file)."""


# Zenoh's errors end with the Rust source line that raised them (" at /root/.cargo/...rs:388."):
# noise to a user, so it is cut from the message.
_RUST_LOCATION = re.compile(r"\s+at \S+\.rs:\d+\.?")


def zenoh_message(exc: BaseException) -> str:
    """``exc``'s message without Zenoh's Rust source locations."""
    return _RUST_LOCATION.sub("", str(exc)).strip()


def make_config(
    mode: str,
    connect: Iterable[str] = (),
    listen: Iterable[str] = (),
    config_file: Path | None = None,
    connect_timeout_s: float = 30.0,
) -> zenoh.Config:
    """A Zenoh config: ``mode`` client | peer | router, explicit endpoints, no multicast.

    A peer finds the other peers through the router it connects to (gossip) and then talks
    to them over direct links: half the latency of routing every sample (measured: 184 vs
    377 us round trip on loopback), and traffic survives a router restart. A client routes
    everything through its router (use it where peers cannot reach each other, e.g. NAT).
    Without a router within ``connect_timeout_s`` the session fails with a clear error.
    """
    try:
        conf = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    except Exception as exc:  # zenoh raises its own ZError with the parser's message
        raise TransportError(f"--zenoh-config {config_file}: {zenoh_message(exc)}") from None
    try:
        conf.insert_json5("mode", json.dumps(mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if connect := list(connect):
            conf.insert_json5("connect/endpoints", json.dumps(connect))
        if listen := list(listen):
            conf.insert_json5("listen/endpoints", json.dumps(listen))
        if connect and mode in ("client", "peer"):
            # Retry the router for a while (compose start order), then fail loudly.
            conf.insert_json5("connect/timeout_ms", str(int(connect_timeout_s * 1000)))
            conf.insert_json5("connect/exit_on_failure", "true")
        # A 1 s lease detects a dead (SIGKILLed, SIGSTOPped) peer quickly; the default is 10 s.
        conf.insert_json5("transport/link/tx/lease", "1000")
    except Exception as exc:
        raise TransportError(f"zenoh config: {zenoh_message(exc)}") from None
    return conf


class Bus:
    """A Zenoh session with the few operations the swarm needs.

    Publish encoded bytes, subscribe with a callback (run on the subscriber's own thread) or
    a queue (:meth:`subscribe_queue`), query a queryable, declare liveliness tokens.
    """

    def __init__(
        self,
        *,
        mode: str = "client",
        connect: Iterable[str] = (),
        listen: Iterable[str] = (),
        config_file: Path | None = None,
        faults: Any = None,
        connect_timeout_s: float = 30.0,
        linger_s: float = 0.0,
    ) -> None:
        connect = list(connect)
        self._conf = make_config(mode, connect, listen, config_file, connect_timeout_s)
        self._connect, self._connect_timeout_s = connect, connect_timeout_s
        # Closing a session drops what is still queued for a slow peer (measured: an agent's
        # last trace and fault counters missing from the recording in 12 of 32 loaded runs):
        # a process that published waits this long before closing.
        self.linger_s = linger_s
        self._published = False
        self.mode = mode
        self.faults = faults  # swarm.faults.injector.FaultInjector or None
        self._session: zenoh.Session | None = None
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._entities: list[Any] = []
        self._lock = threading.Lock()

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> Bus:
        try:
            self._session = zenoh.open(self._conf)
        except Exception as exc:
            text = zenoh_message(exc)
            if self._connect and "Unable to connect" in text:
                text += (
                    f" (waited {self._connect_timeout_s:g} s: is a Zenoh router, `swarm router`"
                    " or zenohd, listening there?)"
                )
            raise TransportError(f"cannot open a Zenoh session: {text}") from None
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self.faults is not None:
            self.faults.close()  # publishes the final counters
        if self._published and self.linger_s > 0 and self._session is not None:
            time.sleep(self.linger_s)
        with self._lock:
            entities, self._entities = self._entities, []
            self._publishers.clear()
        for ent in reversed(entities):
            with contextlib.suppress(Exception):  # gone with a dead session: nothing to release
                ent.undeclare()
        if self._session is not None:
            session, self._session = self._session, None
            session.close()

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise TransportError("the Zenoh session is not open (use Bus as a context manager)")
        return self._session

    # ------------------------------------------------------------------ pub / sub
    def _publisher(self, key: str) -> zenoh.Publisher:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self.session.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
            )
            with self._lock:
                self._publishers[key] = pub
                self._entities.append(pub)
        return pub

    def declare(self, *keys: str) -> None:
        """Declare publishers up front: the first sample of a publisher declared at put time
        can reach a subscriber after samples of older publishers, or not at all before the
        session closes."""
        for key in keys:
            self._publisher(key)

    def undeclare(self, key: str) -> None:
        """Undeclare the publisher on ``key``, if there is one."""
        with self._lock:
            pub = self._publishers.pop(key, None)
            if pub is not None:
                self._entities.remove(pub)
        if pub is not None:
            with contextlib.suppress(Exception):  # gone with a dead session: nothing to release
                pub.undeclare()

    def put(self, key: str, payload: bytes) -> None:
        """Publish ``payload`` on ``key`` (through the fault injector if any)."""
        if self.faults is not None:
            self.faults.on_publish(key, payload, self._put_raw)
        else:
            self._put_raw(key, payload)

    def _put_raw(self, key: str, payload: bytes) -> None:
        if self._session is not None:
            self._publisher(key).put(payload)
            self._published = True

    def subscribe(self, key_expr: str, callback: Callback) -> Any:
        """Call ``callback(key, payload)`` for each sample on ``key_expr``, on a thread of the
        subscriber's own (one sample at a time)."""
        sub = self.session.declare_subscriber(key_expr, lambda s: self.deliver(s, callback))
        with self._lock:
            self._entities.append(sub)
        return sub

    def deliver(self, sample: zenoh.Sample, callback: Callback) -> None:
        """``callback(key, payload)`` for a received sample, through the receive-side fault
        rules if any (pushed and polled subscriptions alike)."""
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        faults = self.faults  # may be set after the subscription (an agent, at its join)
        if faults is not None:
            faults.on_receive(key, payload, callback)
        else:
            callback(key, payload)

    def subscribe_polled(self, key_expr: str, capacity: int = 64) -> PolledSubscription:
        """Keep the samples on ``key_expr`` in Zenoh until :meth:`PolledSubscription.poll`
        (the newest ``capacity``: older ones are dropped, never the session blocked). No
        Python thread wakes when one arrives: for data wanted only when the process next
        acts (a follower's predecessor states: that thread cost 60 us per tick, measured)."""
        sub = self.session.declare_subscriber(key_expr, zenoh.handlers.RingChannel(capacity))
        with self._lock:
            self._entities.append(sub)
        return PolledSubscription(self, sub)

    def subscribe_queue(
        self, key_expr: str, q: queue.Queue | queue.SimpleQueue, tag: Any = None
    ) -> Any:
        """Enqueue ``(tag, key, payload)`` for each sample on ``key_expr``."""
        return self.subscribe(key_expr, lambda k, p: q.put((tag, k, p)))

    def unsubscribe(self, entity: Any) -> None:
        with self._lock:
            if entity in self._entities:
                self._entities.remove(entity)
        with contextlib.suppress(Exception):
            entity.undeclare()

    # ------------------------------------------------------------------ queries
    def queryable(self, key_expr: str, handler: Callable[[bytes], bytes | None]) -> Any:
        """Answer queries on ``key_expr`` with ``handler(request_payload) -> reply``."""

        def on_query(query: zenoh.Query) -> None:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            reply = handler(payload)
            if reply is not None:
                query.reply(query.key_expr, reply)

        q = self.session.declare_queryable(key_expr, on_query)
        with self._lock:
            self._entities.append(q)
        return q

    def query(self, key_expr: str, payload: bytes, timeout_s: float) -> list[bytes]:
        """Ask ``key_expr``; the payloads of the replies that arrived within ``timeout_s``."""
        out = []
        for reply in self.session.get(key_expr, payload=payload, timeout=timeout_s):
            if reply.ok is not None:
                out.append(reply.ok.payload.to_bytes())
        return out

    # ------------------------------------------------------------------ liveliness
    def token(self, key: str) -> Any:
        """Declare a liveliness token; undeclared on close (or seen dead on a crash)."""
        tok = self.session.liveliness().declare_token(key)
        with self._lock:
            self._entities.append(tok)
        return tok

    def watch_liveliness(self, key_expr: str, callback: Callable[[str, bool], None]) -> Any:
        """``callback(key, alive)`` when a token matching ``key_expr`` appears or vanishes
        (tokens alive at declaration are reported too)."""

        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        sub = self.session.liveliness().declare_subscriber(key_expr, on_sample, history=True)
        with self._lock:
            self._entities.append(sub)
        return sub


class PolledSubscription:
    """A subscriber whose samples wait in Zenoh until polled (:meth:`Bus.subscribe_polled`)."""

    def __init__(self, bus: Bus, sub: Any) -> None:
        self._bus, self.subscriber = bus, sub

    def poll(self, callback: Callback) -> int:
        """``callback(key, payload)`` for each sample received since the last poll, oldest
        first, through the bus's fault injector if any; returns how many were taken."""
        n = 0
        while (sample := self.subscriber.try_recv()) is not None:
            n += 1
            self._bus.deliver(sample, callback)
        return n


def drain(q: queue.Queue | queue.SimpleQueue, timeout_s: float) -> list:
    """All items of ``q``: wait up to ``timeout_s`` for the first, then take what is there."""
    items = []
    try:
        items.append(q.get(timeout=timeout_s) if timeout_s > 0 else q.get_nowait())
    except queue.Empty:
        return items
    while True:
        try:
            items.append(q.get_nowait())
        except queue.Empty:
            return items
