"""Chain membership kept by the plant: who flies, in which order, who follows whom.

The chain is the join order: the leader first, then followers as they joined (a new or
rejoining follower goes to the tail). A UAV's predecessor is the live UAV before it; when
one leaves, its successor re-links to the departed UAV's predecessor.
"""

from __future__ import annotations

from dataclasses import dataclass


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

    def __init__(self) -> None:
        self.order: list[int] = []
        self._next_id = 2  # 1 is the leader's
        self.ever: set[int] = set()

    def __contains__(self, uav_id: int) -> bool:
        return uav_id in self.order

    def __len__(self) -> int:
        return len(self.order)

    @property
    def leader(self) -> int | None:
        return self.order[0] if self.order and self.order[0] == 1 else None

    def join(self, role: str, requested_id: int = 0) -> Assignment:
        """Assign an id (the leader is UAV 1; followers get fresh ids or their old one)."""
        if role == "leader":
            if 1 in self.order:
                raise JoinRefused("a leader (UAV 1) is already flying")
            uav_id = 1
            self.order.insert(0, 1)
        else:
            if requested_id == 1:
                raise JoinRefused("UAV id 1 is the leader's; join as --role leader")
            if requested_id:
                if requested_id in self.order:
                    raise JoinRefused(f"UAV id {requested_id} is already flying")
                uav_id = requested_id
            else:
                uav_id = self._next_id
            self._next_id = max(self._next_id, uav_id + 1)
            self.order.append(uav_id)
        self.ever.add(uav_id)
        return Assignment(uav_id, role, self.predecessor(uav_id), self.order.index(uav_id))

    def leave(self, uav_id: int) -> int | None:
        """Remove a UAV; returns the id of its successor (which re-links) or None."""
        if uav_id not in self.order:
            return None
        i = self.order.index(uav_id)
        self.order.remove(uav_id)
        return self.order[i] if i < len(self.order) else None

    def predecessor(self, uav_id: int) -> int:
        i = self.order.index(uav_id)
        return self.order[i - 1] if i > 0 else 0

    def links(self) -> list[tuple[int, int]]:
        return [(u, self.predecessor(u)) for u in self.order]
