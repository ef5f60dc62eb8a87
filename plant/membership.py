"""Chain membership kept by the plant: who flies, in which order, who follows whom.

The chain is the join order: the leader first, then followers as they joined (a new or
rejoining follower goes to the tail). A UAV's predecessor is the live UAV before it; when
one leaves, its successor re-links to the departed UAV's predecessor.

Bounds (a join is a request from anyone who reaches the plant's queryable): ids are in
1..``max_id``, the chain holds at most ``capacity`` UAVs, and :class:`TokenBucket` limits the
rate of joins. A refusal whose reason starts with :data:`CHAIN_FULL` or :data:`RATE_LIMITED`
is worth asking again (``swarm agent`` does).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from swarm.wire.keys import MAX_UAV_ID

CHAIN_FULL = "chain full"  # a refusal's reason: a later join may succeed
RATE_LIMITED = "rate limited"  # likewise


class JoinRefused(Exception):
    """A join request that cannot be accepted; the message is sent back to the agent."""


@dataclass(frozen=True)
class Assignment:
    uav_id: int
    role: str  # "leader" | "follower"
    predecessor_id: int  # 0 for the leader
    index: int  # position in the chain when it joined


class Chain:
    """The ordered list of UAV ids; not thread-safe (the plant holds its lock)."""

    def __init__(self, max_id: int = MAX_UAV_ID) -> None:
        """``max_id``: the largest UAV id given or accepted (2..2**32 - 1, the wire's uint32)."""
        if not 2 <= max_id <= MAX_UAV_ID:
            raise ValueError(f"max_id must be in 2..{MAX_UAV_ID}, got {max_id}")
        self.max_id = int(max_id)
        self.order: list[int] = []
        self._members: set[int] = set()  # the ids of order, for a membership test per command
        self._next_id = 2  # 1 is the leader's
        self.ever: set[int] = set()

    def __contains__(self, uav_id: int) -> bool:
        return uav_id in self._members

    def __len__(self) -> int:
        return len(self.order)

    @property
    def leader(self) -> int | None:
        return self.order[0] if self.order and self.order[0] == 1 else None

    def join(self, role: str, requested_id: int = 0, capacity: int | None = None) -> Assignment:
        """Assign an id (the leader is UAV 1; followers get fresh ids or their old one);
        ``capacity``: refuse once the chain holds this many UAVs."""
        if capacity is not None and len(self.order) >= capacity:
            raise JoinRefused(f"{CHAIN_FULL}: {len(self.order)} of {capacity} UAVs fly")
        if not 0 <= requested_id <= self.max_id:
            raise JoinRefused(f"requested UAV id {requested_id} outside 1..{self.max_id}")
        if role == "leader":
            if 1 in self.order:
                raise JoinRefused("a leader (UAV 1) is already flying")
            uav_id = 1
            self.order.insert(0, 1)
            self._members.add(1)
        else:
            if requested_id == 1:
                raise JoinRefused("UAV id 1 is the leader's; join as --role leader")
            if requested_id:
                if requested_id in self.order:
                    raise JoinRefused(f"UAV id {requested_id} is already flying")
                uav_id = requested_id
            else:
                uav_id = self._fresh_id()
            self._next_id = max(self._next_id, uav_id + 1)
            self.order.append(uav_id)
            self._members.add(uav_id)
        self.ever.add(uav_id)
        return Assignment(uav_id, role, self.predecessor(uav_id), self.order.index(uav_id))

    def _fresh_id(self) -> int:
        """The next id never given; past ``max_id`` the smallest id not flying (a departed
        UAV's: its agent, if still about, finds itself in the chain again - rare, and bounded
        ids are what keeps every reply encodable)."""
        if self._next_id <= self.max_id:
            return self._next_id
        flying = set(self.order)
        unused = next((u for u in range(2, self.max_id + 1) if u not in self.ever), None)
        if unused is not None:
            return unused
        free = next((u for u in range(2, self.max_id + 1) if u not in flying), None)
        if free is None:  # every id flies: capacity would have refused first
            raise JoinRefused(f"{CHAIN_FULL}: every UAV id 2..{self.max_id} flies")
        return free

    def leave(self, uav_id: int) -> int | None:
        """Remove a UAV; returns the id of its successor (which re-links) or None."""
        if uav_id not in self.order:
            return None
        i = self.order.index(uav_id)
        self.order.remove(uav_id)
        self._members.discard(uav_id)
        return self.order[i] if i < len(self.order) else None

    def predecessor(self, uav_id: int) -> int:
        i = self.order.index(uav_id)
        return self.order[i - 1] if i > 0 else 0

    def links(self) -> list[tuple[int, int]]:
        return [(u, self.predecessor(u)) for u in self.order]


class TokenBucket:
    """At most ``burst`` events at once and ``rate_per_s`` on average; not thread-safe (the
    plant holds its lock)."""

    def __init__(self, rate_per_s: float, burst: int, clock=time.monotonic) -> None:
        if not rate_per_s > 0 or burst < 1:
            raise ValueError(f"need rate_per_s > 0 and burst >= 1, got {rate_per_s}, {burst}")
        self.rate_per_s, self.burst, self._clock = float(rate_per_s), int(burst), clock
        self._tokens = float(burst)
        self._at = clock()

    def take(self) -> bool:
        """One event: True if allowed (a token taken), False if over the rate."""
        now = self._clock()
        self._tokens = min(self.burst, self._tokens + (now - self._at) * self.rate_per_s)
        self._at = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False
