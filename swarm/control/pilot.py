"""One UAV's onboard logic, without I/O: reference, staleness, safe mode, controller.

The agent process (`agents/agent.py`) and the in-process simulation with faults
(`swarm.sim.faulted`) both fly this, so a fault injected in `swarm sim` meets the same logic as one
injected on the wire.

Per measurement of tick k: the reference is the mission trajectory (no predecessor) or the
predecessor's broadcast of tick k - D from a :class:`BridgingBuffer` (dead-reckoned when it is
missing); a predecessor silent for longer than ``safe_after_s`` puts the UAV in safe mode (hold
heading, slow to the loiter speed at ``SAFE_DECEL_MPS2``) until its messages return.

Lost measurements (the UAV's own, from the plant): the plant flew the policy or plan sent with
the last command meanwhile (networked MPC, :class:`swarm.control.command_hold.CommandHold`). At
the next
measurement the controller closes the last sample it computed, runs its observer over the gap
on the errors the model predicts from the inputs flown (with the gap's reference speeds), and
takes u(k-1) from what the plant says it flew (:meth:`swarm.control.controller.Controller.step`,
``gap_ticks``, ``gap_refs``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from swarm.config.scenario import Scenario
from swarm.control.command_hold import NO_POLICY, SAFE_DECEL_MPS2, Policy, safe_mode_settings
from swarm.control.controller import Controller, ControlStep
from swarm.control.formation import BridgingBuffer
from swarm.model.reference import trajectory_of
from swarm.qp.problem import QPStatus

log = logging.getLogger("swarm.control.pilot")


class Mode(IntEnum):
    """Flight mode (values as the wire's ``Mode`` enum)."""

    NORMAL = 1  # fresh predecessor data, MPC tracking
    DEAD_RECKONING = 2  # the predecessor's state of k - D extrapolated
    SAFE = 3  # predecessor silent too long (or never heard): safe command
    APPROACH = 4  # far from the reference: the approach law, not the MPC (swarm.control.approach)


@dataclass(frozen=True)
class PilotOutput:
    """The command of one tick: v_mps, omega_radps; ``step`` is None in safe mode."""

    v_mps: float
    omega_radps: float
    mode: Mode
    stale_ticks: int
    step: ControlStep | None

    @property
    def plan(self) -> np.ndarray:
        """(Nc - 1, 2) planned (v, omega) for the next ticks; empty in safe mode."""
        return self.step.plan if self.step is not None else np.zeros((0, 2))

    @property
    def policy(self) -> Policy:
        """The controller's policy for the next ticks (swarm.control.command_hold.Policy); empty in
        safe mode."""
        return self.step.policy if self.step is not None else NO_POLICY


class Pilot:
    """Reference source + controller + safe mode of one UAV."""

    def __init__(self, sc: Scenario, solver: str | None = None, predecessor_id: int = 0) -> None:
        self.sc = sc
        self.dt_s = sc.scenario.dt_s
        self.ctrl = Controller(sc, solver)
        self.trajectory = trajectory_of(sc)
        self.buffer = BridgingBuffer(sc.formation.time_gap_ticks, self.dt_s)
        self.safe_after_s, self.loiter_mps = safe_mode_settings(sc)
        self.safe = False
        self.last_v_mps = sc.vehicle.v_min_mps
        self.last_tick = -1
        self.pred_id = 0
        self.subscribed_from_tick = 0
        self.relink(predecessor_id, 0)

    def relink(self, pred_id: int, tick: int) -> None:
        """Follow ``pred_id`` (0: the mission trajectory) from ``tick`` on."""
        self.buffer.clear()
        if tick > 0:
            self.ctrl.new_reference_source()
        self.pred_id, self.subscribed_from_tick = int(pred_id), int(tick)

    def on_state(
        self, tick: int, state: np.ndarray, applied_before: tuple[float, float] | None = None
    ) -> None:
        """The predecessor's broadcast of ``tick``: state (5,) [m, m, rad, m/s, rad/s];
        ``applied_before`` the (v, omega) the plant really flew over tick - 1 when it was not
        the command broadcast then (that command was lost)."""
        self.buffer.push(tick, state)
        if applied_before is not None:
            self.buffer.correct_speeds(tick - 1, *applied_before)

    def on_agent_state(self, s) -> None:
        """A decoded AgentState: the predecessor's broadcast (others are ignored)."""
        if s.header.uav_id != self.pred_id:
            return
        state = np.array([s.x_m, s.y_m, s.theta_rad, s.v_mps, s.omega_radps])
        # prev_command_held: the previous broadcast's speeds were not the ones flown.
        flown = (s.applied_v_mps, s.applied_omega_radps) if s.prev_command_held else None
        self.on_state(s.header.tick, state, flown)

    def on_measurement(self, m) -> PilotOutput | None:
        """:meth:`step` on a decoded Measurement (its pose, and what the plant flew over the
        last tick if it was not our command)."""
        pose = np.array([m.x_m, m.y_m, m.theta_rad])
        applied = (m.applied_v_mps, m.applied_omega_radps) if m.command_held else None
        return self.step(m.header.tick, pose, applied)

    def reference(self, k: int) -> tuple[np.ndarray | None, int]:
        """(ref (5,) or None if nothing was ever heard, dead-reckoned ticks) for tick k."""
        if self.pred_id == 0:
            return self.trajectory.at(k * self.dt_s), 0
        br = self.buffer.reference(k)
        return (None, 0) if br is None else (br.ref, br.predicted_ticks)

    def preview(self, k: int, upcoming: np.ndarray | None = None) -> np.ndarray | None:
        """(M, 2) reference speeds [m/s, rad/s] of ticks k+1 .. k+M already received (the
        time gap D puts the predecessor's broadcasts of k+1-D .. k ahead of the follower), for
        the plan: the speeds of :meth:`upcoming` (given, if already computed). None for the
        leader: its plan holds the speeds, as the MPC's prediction does."""
        if self.pred_id == 0:
            return None
        up = self.upcoming(k) if upcoming is None else upcoming
        return None if up is None else up[:, 3:5]

    def upcoming(self, k: int) -> np.ndarray | None:
        """(M, 5) references of ticks k+1 .. k+M known now (M <= Nc - 1), for the policy sent
        with the command: the mission trajectory's, or the predecessor's broadcasts already
        received (with D = 3 the next three)."""
        n = self.sc.mpc.horizon_control - 1
        if self.pred_id == 0:
            rows = [self.trajectory.at((k + j) * self.dt_s) for j in range(1, n + 1)]
        else:
            rows = self.buffer.upcoming(k, n)
        return np.array(rows, dtype=float) if rows else None

    def step(
        self, k: int, pose: np.ndarray, applied: tuple[float, float] | None = None
    ) -> PilotOutput | None:
        """The command for tick k from the measured pose (3,) [m, m, rad]; ``applied`` the
        (v, omega) the plant flew over tick k - 1 if it was not our command. None for a
        measurement that is not newer than the last one (duplicate or late)."""
        if k <= self.last_tick:
            return None
        gap = k - self.last_tick - 1 if self.last_tick >= 0 else 0
        self.last_tick = k
        ref, stale = self.reference(k)
        if ref is not None and stale * self.dt_s > self.safe_after_s:
            if not self.safe:
                log.warning("predecessor %d silent %d ticks: safe mode", self.pred_id, stale)
            self.safe = True
            # Safe mode: hold heading, slow gently to the loiter speed (followers keep apart).
            dv = SAFE_DECEL_MPS2 * self.dt_s
            v = min(max(self.loiter_mps, self.last_v_mps - dv), self.last_v_mps + dv)
            self.last_v_mps = v
            return PilotOutput(v, 0.0, Mode.SAFE, stale, None)
        if ref is None:  # nothing heard yet: hold heading at the minimum speed
            v = self.sc.vehicle.v_min_mps
            self.last_v_mps = v
            return PilotOutput(v, 0.0, Mode.SAFE, 0, None)
        if self.safe:
            log.info("predecessor %d back: leaving safe mode", self.pred_id)
            self.safe = False
        gap_refs = None
        if gap > 0 and self.pred_id != 0:
            refs = [self.reference(t)[0] for t in range(k - gap, k)]
            if all(r is not None for r in refs):
                gap_refs = np.array([r[3:5] for r in refs])
        ahead = self.upcoming(k)
        st = self.ctrl.step(pose, ref, applied, gap, self.preview(k, ahead), gap_refs, ahead)
        self.last_v_mps = st.v_mps
        if st.qp.status is QPStatus.NOT_RUN:
            mode = Mode.APPROACH
        else:
            mode = Mode.NORMAL if stale == 0 else Mode.DEAD_RECKONING
        return PilotOutput(st.v_mps, st.omega_radps, mode, stale, st)
