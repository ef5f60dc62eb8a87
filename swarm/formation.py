"""Time-gap formation (SPEC §2): a follower's reference is its predecessor's broadcast.

UAV i at tick k tracks UAV i-1's broadcast state (x, y, theta, v, omega) of tick k - D.
The buffer also bridges lost messages: a missing state is dead-reckoned from the nearest
earlier one with its commanded speeds (the unicycle's closed form, eq 1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.model import unicycle_exact, wrap_angle


@dataclass(frozen=True)
class BufferedReference:
    """A reference (5,) [m, m, rad, m/s, rad/s] with how it was obtained.

    source_tick: tick of the broadcast it came from; predicted_ticks: how many samples it was
    dead-reckoned over (0 = received as is).
    """

    ref: np.ndarray
    source_tick: int
    predicted_ticks: int


class PredecessorBuffer:
    """The last ``capacity`` broadcast states of one predecessor, keyed by tick."""

    def __init__(self, time_gap_ticks: int, dt_s: float, capacity: int = 256) -> None:
        self.gap = int(time_gap_ticks)
        self.dt_s = float(dt_s)
        self.capacity = max(int(capacity), self.gap + 2)
        self._states: dict[int, np.ndarray] = {}
        self.latest_tick = -1

    def __len__(self) -> int:
        return len(self._states)

    def clear(self) -> None:
        """Forget everything (the chain re-linked to another predecessor)."""
        self._states.clear()
        self.latest_tick = -1

    def push(self, tick: int, state: np.ndarray) -> None:
        """Store the broadcast (5,) [x_m, y_m, theta_rad, v_mps, omega_radps] of ``tick``."""
        self._states[int(tick)] = np.asarray(state, dtype=float).copy()
        self.latest_tick = max(self.latest_tick, int(tick))
        if len(self._states) > self.capacity:
            for old in sorted(self._states)[: len(self._states) - self.capacity]:
                del self._states[old]

    def correct_speeds(self, tick: int, v_mps: float, omega_radps: float) -> None:
        """The speeds really flown over ``tick`` (the broadcast ones were the commanded ones,
        and the plant applied others because the command was lost)."""
        if int(tick) in self._states:
            self._states[int(tick)][3:5] = (v_mps, omega_radps)

    def has(self, tick: int) -> bool:
        return int(tick) in self._states

    def wanted_tick(self, k: int) -> int:
        """The tick whose state is the reference at tick k: k - D, or 0 before tick D."""
        return max(int(k) - self.gap, 0)

    def reference(self, k: int) -> BufferedReference | None:
        """Reference for tick k, dead-reckoned if its state is missing; None if empty."""
        if not self._states:
            return None
        j = self.wanted_tick(k)
        if j in self._states:
            return BufferedReference(self._states[j], j, 0)
        earlier = [t for t in self._states if t < j]
        if not earlier:  # nothing before it yet: the oldest state received (SPEC §2)
            first = min(self._states)
            return BufferedReference(self._states[first], first, 0)
        j0 = max(earlier)
        s = self._states[j0]
        pose = unicycle_exact(s[:3], s[3], s[4], (j - j0) * self.dt_s)
        ref = np.array([pose[0], pose[1], wrap_angle(pose[2]), s[3], s[4]])
        return BufferedReference(ref, j0, j - j0)
