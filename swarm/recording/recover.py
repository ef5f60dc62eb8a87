"""``swarm recover FILE [--out OUT]``: restore a finalised MCAP from a truncated recording.

Exit 0 for a complete or cut-short source (the readable prefix is written); exit 2 with one
line for a source that is not MCAP (nothing written) or is corrupt before its end (the records
before the corrupt one are written, the line says what is wrong and how much was kept)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from swarm.recording.reader import RecordingError, recover

__all__ = ["default_output", "recover_main"]


def default_output(src: Path) -> Path:
    """`run.mcap` -> `run.recovered.mcap` (next to the source)."""
    return src.with_name(f"{src.stem}.recovered.mcap")


def recover_main(args: argparse.Namespace) -> int:
    src = Path(args.file)
    if not src.is_file():
        print(f"swarm recover: error: no such file: {src}", file=sys.stderr)
        return 2
    dst = Path(args.out) if args.out else default_output(src)
    try:
        rep = recover(src, dst)
    except RecordingError as exc:  # not MCAP at all: nothing written
        print(f"swarm recover: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"swarm recover: error: {src}: {exc}", file=sys.stderr)
        return 2
    if rep.corruption:  # corrupt, not only cut short: what was before it is kept, exit 2
        print(f"swarm recover: error: {rep.corruption}; wrote them to {dst}", file=sys.stderr)
        return 2
    state = "was complete" if rep.source_complete else f"lost {rep.lost_tail_bytes} tail bytes"
    print(f"recovered {rep.messages} messages in {rep.chunks} chunks ({state}) -> {dst}")
    return 0
