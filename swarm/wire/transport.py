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
  hang the interpreter at exit);
- sizes are bounded (docs/security.md, "Sizes"): Zenoh reassembles no message above
  :data:`DEFAULT_MAX_MESSAGE_BYTES` (``transport/link/rx/max_message_size``, env
  ``SWARM_MAX_MESSAGE_BYTES``; it drops a larger one at the link, which stays up); a sample
  larger than its message class allows (``swarm.wire.messages.MAX_PAYLOAD_BYTES``) is dropped
  before it is copied out of Zenoh; every queue a callback fills holds a bounded number of
  bytes (Zenoh-python's own hand-off to a callback thread is unbounded: not used). Every drop
  is counted in :attr:`Bus.drops` and logged once per kind.
An optional fault injector (``swarm.faults.injector``) sits between the process and the wire.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import queue
import re
import socket
import threading
import time
import weakref
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import zenoh

from swarm.wire import keys
from swarm.wire import messages as msg

DEFAULT_PORT = 7447
DEFAULT_LISTEN = f"tcp/0.0.0.0:{DEFAULT_PORT}"

Callback = Callable[[str, bytes], None]

log = logging.getLogger("swarm.wire.transport")

MAX_MESSAGE_KEY = "transport/link/rx/max_message_size"
MAX_MESSAGE_ENV = "SWARM_MAX_MESSAGE_BYTES"
# The largest message a process reassembles. Zenoh's default is 1 GiB: three 100 MB payloads
# on a command key grew the plant from 57 to 625 MB (with 16 MiB: +15 to +46 MB, with 8 MiB
# +9 MB, measured). The largest real messages (docs/security.md, "Sizes"): a NetworkTrace of a
# paper QP that never converges, 20001 x 52 doubles = 8.32 MB (a converged one: 0.32 MB); a
# RunSummary, PlantState or Topology of 10000 UAVs 0.69, 0.70 and 0.53 MB; a Command at the
# largest horizon (100) 15 KB. A trace above the limit (horizons beyond the paper's that do not
# converge: up to 160 MB) is not sent: logged once and counted by the sender.
DEFAULT_MAX_MESSAGE_BYTES = 8 << 20
MAX_MESSAGE_RANGE = (64 << 10, 1 << 30)  # allowed values of SWARM_MAX_MESSAGE_BYTES
_ZENOH_MAX_MESSAGE = 1 << 30  # Zenoh's own default (a config file that leaves it alone)
# Bytes a subscribe_queue inbox holds (payloads plus _ITEM_BYTES each) before it drops: 32 MiB
# are 2 ticks of 1000 UAVs' commands at horizon 100 (15 KB each), 30 ticks of 1000 paper
# commands (1 KB), 50 s of the recorder's 50-UAV 10 Hz load (650 KB/s). A consumer that far
# behind is stuck, and the backlog no longer grows its memory.
INBOX_MAX_BYTES = 32 << 20
# Bytes waiting for a callback subscriber's thread (Bus.subscribe): 4 MiB are thousands of
# ticks of the measurements or states one subscriber gets per tick.
SUBSCRIBER_MAX_BYTES = 4 << 20
_ITEM_BYTES = 200  # a queued tuple, its bytes object and key string, beyond the payload


def max_message_bytes(value: int | str | None = None) -> int:
    """The message size limit: ``value``, else env ``SWARM_MAX_MESSAGE_BYTES``, else
    :data:`DEFAULT_MAX_MESSAGE_BYTES`; :class:`TransportError` outside MAX_MESSAGE_RANGE."""
    where = "max_message_bytes"
    if value is None:
        value = os.environ.get(MAX_MESSAGE_ENV) or None
        where = f"environment {MAX_MESSAGE_ENV}"
    if value is None:
        return DEFAULT_MAX_MESSAGE_BYTES
    lo, hi = MAX_MESSAGE_RANGE
    try:
        n = int(value)
    except (TypeError, ValueError):
        n = None
    if n is None or not lo <= n <= hi:
        raise TransportError(f"{where}: expected an integer in [{lo}, {hi}] (bytes), got {value!r}")
    return n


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
    max_message: int | None = None,
) -> zenoh.Config:
    """A Zenoh config: ``mode`` client | peer | router, explicit endpoints, no multicast,
    messages up to ``max_message`` bytes (None: :func:`max_message_bytes`; a ``config_file``
    that sets transport/link/rx/max_message_size keeps its value).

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
        # A config file's own limit wins (one that differs from Zenoh's default).
        if config_file is None or _configured_max_message(conf) == _ZENOH_MAX_MESSAGE:
            conf.insert_json5(MAX_MESSAGE_KEY, str(max_message_bytes(max_message)))
    except TransportError:
        raise
    except Exception as exc:
        raise TransportError(f"zenoh config: {zenoh_message(exc)}") from None
    return conf


def _configured_max_message(conf: zenoh.Config) -> int:
    """The config's transport/link/rx/max_message_size [bytes]."""
    return int(json.loads(conf.get_json(MAX_MESSAGE_KEY)))


def _config_endpoints(conf: zenoh.Config) -> list[str]:
    """The config's connect endpoints when they are one list (not one per mode), else []."""
    try:
        value = json.loads(conf.get_json("connect/endpoints"))
    except Exception:
        return []
    return [e for e in value if isinstance(e, str)] if isinstance(value, list) else []


def _accepts_tcp(endpoint: str, timeout_s: float = 1.0) -> bool:
    """Whether the host:port of a tcp/ or tls/ endpoint accepts a TCP connection now."""
    proto, _, rest = endpoint.partition("/")
    host, _, port = re.split(r"[?#]", rest, maxsplit=1)[0].rpartition(":")
    if proto not in ("tcp", "tls") or not port.isdigit():
        return False
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            return True
    except OSError:
        return False


class Bus:
    """A Zenoh session with the few operations the swarm needs.

    Publish encoded bytes, subscribe with a callback (run on the subscriber's own thread) or
    a queue (:meth:`subscribe_queue`), query a queryable, declare liveliness tokens.
    ``max_message``: the largest message [bytes] sent or received (None:
    :func:`max_message_bytes`); :attr:`drops` counts what was not sent or not delivered
    (``<Class>.too_large``, ``inbox_full.<tag>``, ``backlog.<key expr>``, ``too_large_to_send``).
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
        max_message: int | None = None,
    ) -> None:
        connect = list(connect)
        self._conf = make_config(mode, connect, listen, config_file, connect_timeout_s, max_message)
        self.max_message_bytes = _configured_max_message(self._conf)
        self.drops = msg.DropCounter()
        # key -> (largest payload, class name); cleared when full: keys are the sender's choice
        self._limits: dict[str, tuple[int, str]] = {}
        self._workers: list[tuple[threading.Thread, queue.SimpleQueue]] = []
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
            endpoints = self._connect or _config_endpoints(self._conf)
            if endpoints and "Unable to connect" in text:
                if any(_accepts_tcp(e) for e in endpoints):
                    # Zenoh says the same for a refused TLS handshake as for no router at all;
                    # a port that accepts TCP has a listener, so it refused this process.
                    text += (
                        f" (the router at {', '.join(endpoints)} refused this process's "
                        "credentials, or none were given; see docs/security.md)"
                    )
                else:
                    text += (
                        f" (waited {self._connect_timeout_s:g} s: is a Zenoh router, `swarm "
                        "router` or zenohd, listening there?)"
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
        with self._lock:
            workers, self._workers = self._workers, []
        for thread, inbox in workers:  # no callback runs once the bus is closed
            inbox.put(None)
            if thread is not threading.current_thread():
                thread.join(timeout=5.0)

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
            if len(payload) > self.max_message_bytes:  # every receiver would drop it
                if self.drops.record("too_large_to_send"):
                    log.warning(
                        "not sending %d bytes on %s: above the %d-byte message limit (%s; "
                        "further ones counted)", len(payload), key, self.max_message_bytes,
                        MAX_MESSAGE_ENV,
                    )  # fmt: skip
                return
            self._publisher(key).put(payload)
            self._published = True

    def _dropped(self, kind: str, detail: str) -> None:
        if self.drops.record(kind):
            log.warning("dropping %s (%s; further ones counted)", kind, detail)

    def _limit(self, key: str) -> tuple[int, str]:
        """The largest payload a sample on ``key`` may have, and its message class's name."""
        entry = self._limits.get(key)
        if entry is None:
            try:
                cls = msg.message_class(keys.parse_key(key).topic)
            except keys.InvalidKeyError:
                cls = None
            limit = msg.MAX_PAYLOAD_BYTES.get(cls, self.max_message_bytes)  # type: ignore[arg-type]
            entry = (min(limit, self.max_message_bytes), cls.__name__ if cls else "message")
            if len(self._limits) >= 4096:
                self._limits.clear()
            self._limits[key] = entry
        return entry

    def admit(self, sample: zenoh.Sample) -> tuple[str, bytes] | None:
        """``(key, payload)`` of a received sample, or None (counted) if it is larger than its
        message class allows: checked before the payload is copied out of Zenoh."""
        key, n = str(sample.key_expr), len(sample.payload)
        limit, name = self._limit(key)
        if n > limit:
            self._dropped(f"{name}.too_large", f"{n} bytes on {key}, at most {limit}")
            return None
        return key, sample.payload.to_bytes()

    def dispatch(self, key: str, payload: bytes, callback: Callback) -> None:
        """``callback(key, payload)`` through the receive-side fault rules if any."""
        faults = self.faults  # may be set after the subscription (an agent, at its join)
        if faults is not None:
            faults.on_receive(key, payload, callback)
        else:
            callback(key, payload)

    def deliver(self, sample: zenoh.Sample, callback: Callback) -> None:
        """``callback(key, payload)`` for a received sample, through the receive-side fault
        rules if any; no size check (the subscriptions check with :meth:`admit` first)."""
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        faults = self.faults  # may be set after the subscription (an agent, at its join)
        if faults is not None:
            faults.on_receive(key, payload, callback)
        else:
            callback(key, payload)

    def _deliver_admitted(self, sample: zenoh.Sample, callback: Callback) -> None:
        got = self.admit(sample)
        if got is not None:
            self.dispatch(*got, callback)

    def subscribe_direct(self, key_expr: str, callback: Callback) -> Any:
        """Call ``callback(key, payload)`` for each sample on ``key_expr`` on Zenoh's receive
        thread: for a callback that only enqueues (into a queue bounded with :func:`bound`).
        A full queue then costs a drop, never memory: Zenoh-python's hand-off to a callback
        thread of its own is unbounded (measured: 200 MB behind a slow callback)."""
        handler = zenoh.handlers.Callback(
            lambda s: self._deliver_admitted(s, callback), indirect=False
        )
        sub = self.session.declare_subscriber(key_expr, handler)
        with self._lock:
            self._entities.append(sub)
        return sub

    def subscribe(
        self, key_expr: str, callback: Callback, max_bytes: int = SUBSCRIBER_MAX_BYTES
    ) -> Any:
        """Call ``callback(key, payload)`` for each sample on ``key_expr``, on a thread of the
        subscriber's own (one sample at a time). Samples waiting for that thread hold at most
        ``max_bytes``: more are dropped and counted (``backlog.<key_expr>``)."""
        inbox: queue.SimpleQueue = queue.SimpleQueue()
        bound(inbox, max_bytes)
        kind = f"backlog.{key_expr}"

        def on_sample(sample: zenoh.Sample) -> None:  # Zenoh's receive thread: enqueue only
            got = self.admit(sample)
            if got is not None and not offer(inbox, got):
                self._dropped(kind, f"its callback is {max_bytes} bytes behind")

        def serve() -> None:
            while (item := inbox.get()) is not None:
                release(inbox, item)
                try:
                    self.dispatch(*item, callback)
                except Exception:  # one bad sample must not stop the subscription
                    if self.drops.record(f"callback_error.{key_expr}"):
                        log.exception("subscriber callback on %s failed (further ones counted)",
                                      key_expr)  # fmt: skip

        worker = threading.Thread(target=serve, name=f"sub:{key_expr}", daemon=True)
        handler = zenoh.handlers.Callback(on_sample, drop=lambda: inbox.put(None), indirect=False)
        sub = self.session.declare_subscriber(key_expr, handler)
        worker.start()
        with self._lock:
            self._entities.append(sub)
            self._workers = [w for w in self._workers if w[0].is_alive()]
            self._workers.append((worker, inbox))
        return sub

    def subscribe_polled(self, key_expr: str, capacity: int = 64) -> PolledSubscription:
        """Keep the samples on ``key_expr`` in Zenoh until :meth:`PolledSubscription.poll`
        (the newest ``capacity``: older ones are dropped, never the session blocked). No
        Python thread wakes when one arrives: for data wanted only when the process next
        acts (a follower's predecessor states: that thread cost 60 us per tick, measured).
        Bounded by count in Zenoh: at worst ``capacity`` messages of the link's limit wait (the
        class's limit is checked at the poll)."""
        sub = self.session.declare_subscriber(key_expr, zenoh.handlers.RingChannel(capacity))
        with self._lock:
            self._entities.append(sub)
        return PolledSubscription(self, sub, admit=self.admit)

    def subscribe_queue(
        self,
        key_expr: str,
        q: queue.Queue | queue.SimpleQueue,
        tag: Any = None,
        max_bytes: int = INBOX_MAX_BYTES,
    ) -> Any:
        """Enqueue ``(tag, key, payload)`` for each sample on ``key_expr`` (on Zenoh's receive
        thread). ``q`` holds at most ``max_bytes`` (shared by every subscription into it; take
        from it with :func:`drain`): more are dropped and counted (``inbox_full.<tag>``)."""
        bound(q, max_bytes)
        kind = f"inbox_full.{tag}"

        def put(k: str, p: bytes) -> None:
            if not offer(q, (tag, k, p)):
                self._dropped(kind, f"{key_expr}: its queue holds {max_bytes} bytes")

        return self.subscribe_direct(key_expr, put)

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

    def __init__(
        self,
        bus: Bus,
        sub: Any,
        admit: Callable[[zenoh.Sample], tuple[str, bytes] | None] | None = None,
    ) -> None:
        """``admit``: the size check (:meth:`Bus.admit`) before a sample is copied; None: none."""
        self._bus, self.subscriber, self._admit = bus, sub, admit

    def poll(self, callback: Callback) -> int:
        """``callback(key, payload)`` for each sample received since the last poll, oldest
        first, through the bus's fault injector if any; returns how many were taken (an
        oversized one too: taken, dropped and counted)."""
        n = 0
        while (sample := self.subscriber.try_recv()) is not None:
            n += 1
            if self._admit is None:
                self._bus.deliver(sample, callback)
            elif (got := self._admit(sample)) is not None:
                self._bus.dispatch(*got, callback)
        return n


class _Budget:
    """Bytes held by a bounded queue (:func:`bound`)."""

    __slots__ = ("held", "lock", "max_bytes")

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes, self.held, self.lock = max_bytes, 0, threading.Lock()


# queue -> its budget; weak: a queue's budget goes with it.
_BUDGETS: weakref.WeakKeyDictionary[Any, _Budget] = weakref.WeakKeyDictionary()


def _size(item: tuple) -> int:
    return len(item[-1]) + _ITEM_BYTES  # the payload is an item's last element


def bound(q: queue.Queue | queue.SimpleQueue, max_bytes: int) -> None:
    """Let ``q`` hold at most ``max_bytes`` of items put with :func:`offer` (payload last) and
    taken with :func:`drain` or :func:`release`; a queue bound twice keeps the smaller bound."""
    if max_bytes <= 0:
        raise ValueError(f"max_bytes must be positive, got {max_bytes}")
    budget = _BUDGETS.get(q)
    if budget is None:
        _BUDGETS[q] = _Budget(max_bytes)
    else:
        budget.max_bytes = min(budget.max_bytes, max_bytes)


def offer(q: queue.Queue | queue.SimpleQueue, item: tuple) -> bool:
    """Put ``item`` (its last element the payload) into ``q`` unless that would exceed the
    queue's bound; False: not put (the caller counts the drop)."""
    budget = _BUDGETS.get(q)
    if budget is not None:
        n = _size(item)
        with budget.lock:
            if budget.held + n > budget.max_bytes:
                return False
            budget.held += n
    q.put(item)
    return True


def release(q: queue.Queue | queue.SimpleQueue, item: tuple) -> None:
    """``item`` was taken from ``q`` (not through :func:`drain`): its bytes are free again."""
    budget = _BUDGETS.get(q)
    if budget is not None:
        with budget.lock:
            budget.held = max(0, budget.held - _size(item))


def held_bytes(q: queue.Queue | queue.SimpleQueue) -> int:
    """Bytes a bounded queue holds now (0 for an unbounded one)."""
    budget = _BUDGETS.get(q)
    return budget.held if budget is not None else 0


def drain(q: queue.Queue | queue.SimpleQueue, timeout_s: float) -> list:
    """All items of ``q``: wait up to ``timeout_s`` for the first, then take what is there
    (their bytes released from the queue's bound, if any)."""
    items = []
    try:
        items.append(q.get(timeout=timeout_s) if timeout_s > 0 else q.get_nowait())
    except queue.Empty:
        return items
    while True:
        try:
            items.append(q.get_nowait())
        except queue.Empty:
            break
    budget = _BUDGETS.get(q)
    if budget is not None:
        n = sum(_size(item) for item in items)
        with budget.lock:
            budget.held = max(0, budget.held - n)
    return items
