"""What the plant flies when a UAV's command is missing (issue 6), without I/O.

Shared by the plant process and the in-process simulation with faults (`swarm.simnet`).

A missing command is replaced by the next command the UAV planned (sent with its last command:
networked MPC), then by a zero-order hold of the last one; after ``timeout_s`` of silence by a
safe command (the last turn rate held, slowing at ``SAFE_DECEL_MPS2`` to the loiter speed: an
orbit) so that a silent UAV flies predictably. Holding the last command instead of the plan
excites the heading loop's alternating mode (measured: 20 % command loss diverges with a hold,
not with the plan).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

from swarm.faults import SAFE_DECEL_MPS2

log = logging.getLogger("swarm.command_hold")


ENVELOPE_MARGIN = 1.0  # [m/s, rad/s] beyond the vehicle's limits: room for the disturbance


def in_envelope(vehicle, v_mps: float, omega_radps: float) -> bool:
    """Whether a received command is physically plausible for ``vehicle`` (its limits plus
    ENVELOPE_MARGIN); the plant rejects and counts the others, never integrates them."""
    m = ENVELOPE_MARGIN
    return (
        vehicle.v_min_mps - m <= v_mps <= vehicle.v_max_mps + m
        and abs(omega_radps) <= vehicle.omega_max_radps + m
    )


class CommandHold:
    """Last command, plan and silence streak of every UAV, keyed by UAV id."""

    def __init__(self, dt_s: float, timeout_s: float, loiter_mps: float) -> None:
        self.dt_s, self.timeout_s, self.loiter_mps = float(dt_s), float(timeout_s), loiter_mps
        self.last: dict[int, tuple[float, float]] = {}
        self.plans: dict[int, list[tuple[float, float]]] = {}
        self.streak: dict[int, int] = {}
        self.planned_commands = 0  # samples flown from a plan
        self.safe_commands = 0  # UAVs switched to the safe command (once per silence)

    def received(
        self, uav_id: int, v_mps: float, omega_radps: float, plan: Sequence[tuple[float, float]]
    ) -> None:
        """A command of this tick arrived, with its plan [(v, omega)] for the next ticks."""
        self.last[uav_id] = (float(v_mps), float(omega_radps))
        self.plans[uav_id] = list(plan)
        self.streak[uav_id] = 0

    def missed(self, uav_id: int) -> None:
        """No command this tick: the plan's next sample, a hold, or the safe command (an orbit)."""
        n = self.streak[uav_id] = self.streak.get(uav_id, 0) + 1
        plan = self.plans.get(uav_id, [])
        if n <= len(plan):
            self.last[uav_id] = plan[n - 1]
            self.planned_commands += 1
        if n * self.dt_s > self.timeout_s:
            if (n - 1) * self.dt_s <= self.timeout_s:
                log.warning("UAV %d: no command for %d ticks: safe command", uav_id, n)
                self.safe_commands += 1
            v_last, w_last = self.command(uav_id)
            v = max(self.loiter_mps, v_last - self.dt_s * SAFE_DECEL_MPS2)
            # Keep the last turn rate: an orbit, not a straight line out of the formation's
            # path (a UAV cut off for 10 s on the paper's circle came back in 10 s, not 30 s).
            self.last[uav_id] = (v, w_last)

    def command(self, uav_id: int) -> tuple[float, float]:
        """(v [m/s], omega [rad/s]) to fly this tick; before the UAV's first command the safe
        command (straight on at the loiter speed), not a standstill its reference flies away
        from."""
        return self.last.get(uav_id, (self.loiter_mps, 0.0))

    def forget(self, uav_id: int) -> None:
        """The UAV left the run."""
        for table in (self.last, self.plans, self.streak):
            table.pop(uav_id, None)
