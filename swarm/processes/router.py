"""``swarm router``: a Zenoh router opened from Python (the embedded default of ``swarm up``)."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from swarm.wire.transport import DEFAULT_LISTEN, Bus, TransportError


def serve(
    listen: list[str],
    config_file=None,
    ready: threading.Event | None = None,
    stop: threading.Event | None = None,
) -> None:
    """Run a router on ``listen`` endpoints until ``stop`` is set (or SIGINT/SIGTERM)."""
    stop = stop or threading.Event()
    with Bus(mode="router", listen=listen, config_file=config_file):
        print(f"swarm router: listening on {', '.join(listen)}", flush=True)
        if ready is not None:
            ready.set()
        stop.wait()


def main(args: argparse.Namespace) -> int:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        serve(args.listen or [DEFAULT_LISTEN], args.zenoh_config, stop=stop)
    except TransportError as exc:
        print(f"swarm router: error: {exc}", file=sys.stderr)
        return 2
    return 0
