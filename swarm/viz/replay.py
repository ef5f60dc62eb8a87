"""``swarm replay RUN.mcap [--save OUT.rrd | --serve-web | --connect URL]``.

Reads a recording (finalised or truncated) with `swarm.recording.arrays.load_recording` and logs it
to Rerun with the swarm blueprint (`swarm.viz.view`). Default: spawn a viewer. `--save` writes an
.rrd file (no viewer), `--serve-web` serves the web viewer until Ctrl-C and prints the one line
to open (``swarm replay: open http://127.0.0.1:9090?url=rerun%2Bhttp...``), `--connect` sends to a
running viewer (e.g. rerun+http://127.0.0.1:9876/proxy).

The viewer alone also opens our MCAP files natively (`rerun RUN.mcap`): the foxglove poses
show as InstancePoses3D / Transform3D, the swarm.* messages by protobuf reflection.
"""

from __future__ import annotations

import argparse
import socket
import sys
import time
from pathlib import Path

__all__ = ["main", "replay", "web_viewer_url"]

WEB_PORT = 9090  # Rerun's default web-viewer port (a free one if it is taken, as Rerun does)
BIND_IP = "127.0.0.1"


def web_viewer_url(web_port: int, relay_url: str, host: str = BIND_IP) -> str:
    """The address to open, in the form Rerun 0.47 logs it when it hosts a web viewer:
    ``http://127.0.0.1:9090?url=rerun%2Bhttp%3A%2F%2F127%2E0%2E0%2E1%3A9876%2Frelay`` (the relay's
    URL with every byte but ASCII letters and digits percent-encoded)."""
    quoted = "".join(
        c if c.isascii() and c.isalnum() else "".join(f"%{b:02X}" for b in c.encode())
        for c in relay_url
    )
    return f"http://{host}:{web_port}?url={quoted}"


def _web_port(bind_ip: str = BIND_IP, preferred: int = WEB_PORT) -> int:
    """`preferred` if it is free on `bind_ip`, else a free port."""
    for port in (preferred, 0):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            try:
                s.bind((bind_ip, port))
            except OSError:
                continue
            return int(s.getsockname()[1])
    raise RuntimeError(f"no free port on {bind_ip}")


def replay(
    path: Path,
    *,
    save: Path | None = None,
    serve_web: bool = False,
    connect: str | None = None,
    spawn: bool = True,
    on_url=None,
) -> float:
    """Log the recording at `path` to the chosen sink; returns the seconds it took. With
    `serve_web`, `on_url(url)` is called with the web viewer's address once it is served."""
    from swarm.recording.arrays import load_recording

    t0 = time.perf_counter()
    rec = load_recording(path)  # first: a bad file is reported before Rerun is imported
    import rerun as rr

    from swarm.viz import view as viz

    bp = viz.blueprint()
    rr.init(viz.APP_ID, recording_id=rec.run_id or path.stem, spawn=False)
    if save is not None:
        save.parent.mkdir(parents=True, exist_ok=True)
        rr.save(save, default_blueprint=bp)
    elif serve_web:
        relay = rr.serve_relay(bind_ip=BIND_IP, default_blueprint=bp)
        port = _web_port()
        rr.serve_web_viewer(bind_ip=BIND_IP, web_port=port, connect_to=relay)
        if on_url is not None:
            on_url(web_viewer_url(port, relay))
    elif connect:
        rr.connect_grpc(connect, default_blueprint=bp)
    elif spawn:
        rr.spawn(default_blueprint=bp)
    viz.log_recording(rec)
    stream = rr.get_global_data_recording()
    if stream is not None:
        stream.flush()
    if save is not None:
        rr.disconnect()  # closes the file (with its footer)
    return time.perf_counter() - t0


def main(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if not path.is_file():
        print(f"swarm replay: error: no such file: {path}", file=sys.stderr)
        return 2

    def show(url: str) -> None:
        print(f"swarm replay: open {url}", flush=True)

    from swarm.recording.reader import RecordingError, cli_reading

    try:
        with cli_reading("swarm replay"):  # a file cut short: one warning line, then the replay
            dt = replay(
                path, save=args.save, serve_web=args.serve_web, connect=args.connect, on_url=show
            )
    except RecordingError as exc:  # corrupt or hostile: its message names the file and byte
        print(f"swarm replay: error: {exc}", file=sys.stderr)
        return 2
    except (ValueError, RuntimeError) as exc:
        print(f"swarm replay: error: {path}: {exc}", file=sys.stderr)
        return 2
    where = args.save or ("the web viewer" if args.serve_web else args.connect or "the viewer")
    print(f"replayed {path} into {where} in {dt:.2f} s")
    if args.serve_web:
        print("serving the web viewer; Ctrl-C to stop", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0
