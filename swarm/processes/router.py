"""``swarm router``: a Zenoh router opened from Python (the embedded default of ``swarm up``).

With ``--credentials DIR`` it listens on TLS only (``tls/[::]:7447`` unless ``--listen``),
admits only clients whose certificate DIR's CA signed, and enforces DIR's access control."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
from pathlib import Path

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


def _config_listen(config_file: Path) -> list[str]:
    """The listen endpoints of a config written by ``swarm credentials`` (plain JSON)."""
    return list(json.loads(Path(config_file).read_text())["listen"]["endpoints"])


def main(args: argparse.Namespace) -> int:
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    listen = args.listen or [DEFAULT_LISTEN]
    if getattr(args, "credentials", None) is not None and not args.listen:
        listen = _config_listen(args.zenoh_config)  # the role's: tls/[::]:7447
    try:
        serve(listen, args.zenoh_config, stop=stop)
    except TransportError as exc:
        print(f"swarm router: error: {exc}", file=sys.stderr)
        return 2
    return 0
