"""``swarm recover FILE [--out OUT]``: restore a finalised MCAP from a truncated recording."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from swarm.recording.reader import recover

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
    except ValueError as exc:
        print(f"swarm recover: error: {src}: {exc}", file=sys.stderr)
        return 2
    state = "was complete" if rep.source_complete else f"lost {rep.lost_tail_bytes} tail bytes"
    print(f"recovered {rep.messages} messages in {rep.chunks} chunks ({state}) -> {dst}")
    return 0
