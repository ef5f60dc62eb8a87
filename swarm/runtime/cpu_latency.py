"""A CPU wake-up latency request (Linux PM QoS) held while a swarm process runs.

Every lockstep tick is a chain of wake-ups: the plant publishes, each agent's Zenoh thread and
main thread wake, compute and publish, the plant's threads wake. When a core idles between
them, the kernel's cpuidle governor may put it in a deep idle state; on this project's 2-core
VM (cpuidle driver ``haltpoll``, host polling off) that is a ``HLT`` exit to the hypervisor,
and the thread that wakes then runs its next code 5-15x slower than in a hot loop (measured by
``bench/messages.py``'s last column). Writing a maximum latency to ``/dev/cpu_dma_latency``
and keeping the file open is the kernel's interface for asking it not to (the request ends
when the file is closed, so a crashed process cannot leave it behind); real-time tools
(cyclictest, tuned's latency-performance profile) do the same. With 0 the idle cores poll:
the ticks get shorter (``bench/distributed.py --cpu-latency both``) and idle cores burn power.

The request is machine-wide: one process per host (``swarm up`` holds it for all its
children) is enough. It needs write access to the device (root; in a container the device
mapped in); without it the process runs on, with a warning, as it would without the option.
"""

from __future__ import annotations

import contextlib
import logging
import os
import struct
from collections.abc import Iterator
from pathlib import Path

DEVICE = Path("/dev/cpu_dma_latency")
MAX_US = 2_000_000_000  # the kernel's default request, PM_QOS_CPU_LATENCY_DEFAULT_VALUE

log = logging.getLogger("swarm.runtime.cpu_latency")


def check_us(value: int, field: str = "--cpu-latency-us") -> int:
    """``value`` as a latency request in microseconds, or a ValueError naming ``field``."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_US:
        raise ValueError(f"{field} must be an integer in [0, {MAX_US}] microseconds, got {value!r}")
    return value


@contextlib.contextmanager
def cpu_latency_request(
    max_us: int | None, device: Path = DEVICE, who: str = "swarm"
) -> Iterator[bool]:
    """Hold a request that no core sleeps deeper than ``max_us`` [us] to wake; None: none.

    Yields whether the request is in force. A device that cannot be opened or written (no
    permission, no PM QoS in the kernel) is a warning naming the device and the reason, not an
    error: the run's results do not depend on it, only its tick times.
    """
    if max_us is None:
        yield False
        return
    check_us(max_us)
    try:
        fd = os.open(device, os.O_WRONLY)
    except OSError as exc:
        log.warning(
            "%s: --cpu-latency-us %d not applied: cannot open %s (%s); it needs write access "
            "(root, or the device mapped into the container)", who, max_us, device, exc.strerror
        )  # fmt: skip
        yield False
        return
    try:
        # The kernel reads a native s32 (or a hex string); any other size is EINVAL.
        os.write(fd, struct.pack("=i", max_us))
    except OSError as exc:
        os.close(fd)
        log.warning("%s: --cpu-latency-us %d not applied: %s: %s", who, max_us, device, exc)
        yield False
        return
    log.info("%s: CPU wake-up latency held at <= %d us (%s)", who, max_us, device)
    try:
        yield True
    finally:
        os.close(fd)  # ends the request


def current_us(device: Path = DEVICE) -> int:
    """The machine's CPU latency limit in force now [us] (reading the device needs root)."""
    with open(device, "rb") as f:
        return struct.unpack("=i", f.read(4))[0]
