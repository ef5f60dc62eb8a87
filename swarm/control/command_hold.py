"""What the plant flies when a UAV's command is missing, without I/O.

Shared by the plant process and the in-process simulation with faults (`swarm.sim.faulted`).

A missing command is replaced, in this order, by
1. the UAV's **policy** for that tick, sent with its last command (packetized predictive control
   with local feedback): the controller's affine law around its plan, u_c = u_c,plan +
   K (e - e_pred), evaluated on the tracking error of the UAV's true pose, which the plant
   knows (like an onboard autopilot) — see :class:`PolicySample`;
2. the next command the UAV planned (networked MPC), where it sent no policy;
3. a zero-order hold of the last one; after ``timeout_s`` of silence a safe command (the last
   turn rate held, slowing at ``SAFE_DECEL_MPS2`` to the loiter speed: an orbit) so that a
   silent UAV flies predictably.

Why the policy and not the plan alone or a hold: it closes the loop on the fresh pose (measured
in docs/design.md#command-hold-policy).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from swarm.config.scenario import ConfigError
from swarm.model.tracking import tracking_error
from swarm.model.unicycle import wrap_angle

log = logging.getLogger("swarm.control.command_hold")


ENVELOPE_MARGIN = 1.0  # [m/s, rad/s] beyond the vehicle's limits: room for the disturbance


def in_envelope(vehicle, v_mps: float, omega_radps: float) -> bool:
    """Whether a received command is physically plausible for ``vehicle`` (its limits plus
    ENVELOPE_MARGIN); the plant rejects and counts the others, never integrates them."""
    m = ENVELOPE_MARGIN
    return (
        vehicle.v_min_mps - m <= v_mps <= vehicle.v_max_mps + m
        and abs(omega_radps) <= vehicle.omega_max_radps + m
    )


class PolicySample(NamedTuple):
    """The controller's affine law for one future tick, sent with a command.

    ref (5,) [m, m, rad, m/s, rad/s]: that tick's reference (known a tick ahead: the leader's
    virtual trajectory, or the predecessor's broadcast of tick k + 1 - D, already received);
    e_pred (3,) [m, m, rad]: the tracking error the MPC predicts for it (its model, with the
    estimated disturbance); u_c (2,) [m/s, rad/s]: the compensated input planned for it;
    gain (2, 3): K = d u_c / d e there, the MPC's first-move sensitivity minus the observer's
    gain L (u_d = -d_hat and d_hat = z + L e, eq 27).
    """

    ref: np.ndarray
    e_pred: np.ndarray
    u_c: np.ndarray
    gain: np.ndarray


class Policy(Sequence):
    """A controller's policy for ticks k+1 .. k+M as arrays (what a command carries): refs
    (M, 5), e_pred (M, 3), u_c (M, 2), gains (M, 2, 3), row j for tick k+1+j. Item j is that
    tick's :class:`PolicySample` (views of the rows). Arrays, not M samples: building and
    flattening the samples into the command cost 15 us of an agent's tick (measured)."""

    __slots__ = ("e_pred", "gains", "refs", "u_c")

    def __init__(
        self, refs: np.ndarray, e_pred: np.ndarray, u_c: np.ndarray, gains: np.ndarray
    ) -> None:
        m = len(refs)
        shapes = (refs.shape, e_pred.shape, u_c.shape, gains.shape)
        if shapes != ((m, 5), (m, 3), (m, 2), (m, 2, 3)):
            raise ValueError(f"policy arrays of shapes {shapes}, not (M, 5/3/2/(2, 3))")
        self.refs, self.e_pred, self.u_c, self.gains = refs, e_pred, u_c, gains

    def __len__(self) -> int:
        return len(self.refs)

    def __getitem__(self, j):  # type: ignore[override]
        if isinstance(j, slice):
            return [self[i] for i in range(*j.indices(len(self)))]
        return PolicySample(self.refs[j], self.e_pred[j], self.u_c[j], self.gains[j])


NO_POLICY = Policy(np.zeros((0, 5)), np.zeros((0, 3)), np.zeros((0, 2)), np.zeros((0, 2, 3)))


def policy_command(
    s: PolicySample, pose: np.ndarray, vehicle, du_min: Sequence[float], du_max: Sequence[float]
) -> tuple[float, float]:
    """(v [m/s], omega [rad/s]) of policy sample ``s`` at the true pose (3,) [m, m, rad]:
    e = tracking_error(ref, pose), u_c = u_c,plan + K (e - e_pred) with the correction K (e -
    e_pred) clipped to the MPC's per-sample input change [du_min, du_max], then (v, omega) =
    (v_r cos(e_theta) - u_c1, omega_r - u_c2) saturated to ``vehicle``'s limits (eq 3, maths §3).

    The clip: far from the plan (the start-up transient's tens of metres) the linear law is not
    the MPC's, whose input moves are bounded by du; unclipped, 20 % command loss diverged in two
    seeds of five there (measured)."""
    e = tracking_error(s.ref, np.asarray(pose, dtype=float))
    de = e - s.e_pred
    de[2] = wrap_angle(de[2])
    corr = np.clip(s.gain @ de, du_min, du_max)
    u_c1, u_c2 = float(s.u_c[0] + corr[0]), float(s.u_c[1] + corr[1])
    v = float(s.ref[3]) * math.cos(e[2]) - u_c1
    w = float(s.ref[4]) - u_c2
    v = min(max(v, vehicle.v_min_mps), vehicle.v_max_mps)
    return v, min(max(w, -vehicle.omega_max_radps), vehicle.omega_max_radps)


class CommandHold:
    """Last command, plan, policy and silence streak of every UAV, keyed by UAV id.

    vehicle (limits v_min_mps, v_max_mps, omega_max_radps) and du_bounds ((2,) du_min, (2,)
    du_max: the MPC's) are needed to fly a policy; without them (or with ``use_policy`` False)
    the plan is flown even where a policy was sent."""

    def __init__(
        self,
        dt_s: float,
        timeout_s: float,
        loiter_mps: float,
        vehicle=None,
        du_bounds: tuple[Sequence[float], Sequence[float]] | None = None,
        use_policy: bool = True,
    ) -> None:
        self.dt_s, self.timeout_s, self.loiter_mps = float(dt_s), float(timeout_s), loiter_mps
        self.vehicle, self.du_bounds = vehicle, du_bounds
        self.use_policy = use_policy and vehicle is not None and du_bounds is not None
        self.last: dict[int, tuple[float, float]] = {}
        self.plans: dict[int, list[tuple[float, float]]] = {}
        self.policies: dict[int, Sequence[Sequence]] = {}
        self.streak: dict[int, int] = {}
        self.planned_commands = 0  # samples flown from a plan (its policy or its commands)
        self.policy_commands = 0  # of which from a policy
        self.safe_commands = 0  # UAVs switched to the safe command (once per silence)

    def received(
        self,
        uav_id: int,
        v_mps: float,
        omega_radps: float,
        plan: Sequence[tuple[float, float]],
        policy: Sequence[Sequence] = (),
    ) -> None:
        """A command of this tick arrived, with its plan [(v, omega)] and its policy for the
        next ticks: PolicySample's, or anything whose items unpack to their fields (such as
        swarm.wire.messages.CommandPolicy, decoded only where a command is lost)."""
        self.last[uav_id] = (float(v_mps), float(omega_radps))
        self.plans[uav_id] = list(plan)
        self.policies[uav_id] = policy
        self.streak[uav_id] = 0

    def missed(self, uav_id: int, pose: np.ndarray | None = None) -> None:
        """No command this tick: the policy at the UAV's true ``pose`` (3,) [m, m, rad] if one
        was sent for this tick, else the plan's next sample, a hold, or the safe command."""
        n = self.streak[uav_id] = self.streak.get(uav_id, 0) + 1
        plan = self.plans.get(uav_id, [])
        policy = self.policies.get(uav_id, [])
        if self.use_policy and pose is not None and n <= len(policy):
            du_min, du_max = self.du_bounds  # type: ignore[misc]
            s = PolicySample(*policy[n - 1])
            self.last[uav_id] = policy_command(s, pose, self.vehicle, du_min, du_max)
            self.planned_commands += 1
            self.policy_commands += 1
        elif n <= len(plan):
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
        for table in (self.last, self.plans, self.policies, self.streak):
            table.pop(uav_id, None)


SAFE_AFTER_S = 3.0


LOITER_MPS = 5.0


SAFE_DECEL_MPS2 = 1.0  # a UAV in safe mode (agent) or on the safe command (plant) slows this fast


def safe_mode_settings(sc: Any) -> tuple[float, float]:
    """(safe_after_s, loiter_mps) of a scenario's ``[faults]`` table: a follower whose
    predecessor has been silent longer than safe_after_s (default 3 s) holds its heading and
    slows to loiter_mps (default 5 m/s, within the vehicle's limits) until messages return."""
    table = dict(getattr(sc, "faults", None) or {})
    out = []
    for name, default in (("safe_after_s", SAFE_AFTER_S), ("loiter_mps", LOITER_MPS)):
        value = table.get(name, default)
        if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
            raise ConfigError(f"faults.{name}: expected a non-negative number, got {value!r}")
        out.append(float(value))
    vs = sc.vehicle
    return out[0], min(max(out[1], vs.v_min_mps), vs.v_max_mps)
