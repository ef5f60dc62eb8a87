"""``swarm replay RUN.mcap [--save OUT.rrd | --serve-web | --connect URL]``.

Reads a recording (finalised or truncated) with `swarm.recording.arrays.load_recording` and logs it
to Rerun with the swarm blueprint (`swarm.viz.view`). Default: spawn a viewer. `--save` writes an
.rrd file (no viewer), `--serve-web` serves the web viewer until Ctrl-C, `--connect` sends to a
running viewer (e.g. rerun+http://127.0.0.1:9876/proxy).

The viewer alone also opens our MCAP files natively (`rerun RUN.mcap`): the foxglove poses
show as InstancePoses3D / Transform3D, the swarm.* messages by protobuf reflection.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["main", "replay"]


def replay(
    path: Path,
    *,
    save: Path | None = None,
    serve_web: bool = False,
    connect: str | None = None,
    spawn: bool = True,
) -> float:
    """Log the recording at `path` to the chosen sink; returns the seconds it took."""
    import rerun as rr

    from swarm.recording.arrays import load_recording
    from swarm.viz import view as viz

    t0 = time.perf_counter()
    rec = load_recording(path)
    bp = viz.blueprint()
    rr.init(viz.APP_ID, recording_id=rec.run_id or path.stem, spawn=False)
    if save is not None:
        save.parent.mkdir(parents=True, exist_ok=True)
        rr.save(save, default_blueprint=bp)
    elif serve_web:
        url = rr.serve_grpc(default_blueprint=bp)
        rr.serve_web_viewer(connect_to=url)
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
    try:
        dt = replay(path, save=args.save, serve_web=args.serve_web, connect=args.connect)
    except ValueError as exc:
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
