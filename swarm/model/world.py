"""The plant's physics (maths §1): true states, disturbances, limits, RK4 integration.

Shared by the in-process simulation and the plant process, so that both do the same
arithmetic in the same order (lockstep runs reproduce ``swarm sim`` exactly).
"""

from __future__ import annotations

import numpy as np

from swarm.config.scenario import Scenario
from swarm.model.disturbance import Disturbance, DisturbanceSpec
from swarm.model.unicycle import apply_limits, rk4_step_all, rk4_step_all_staged


def spawn_pose(sc: Scenario, index: int) -> np.ndarray:
    """Initial pose (3,) [m, m, rad] of the UAV at chain position ``index`` (0 = leader).

    Poses listed in the scenario are used first; beyond the list each UAV spawns
    ``spawn_spacing_m`` behind the last listed one, alternating sides by 10 m.
    """
    poses = sc.fleet.initial_poses
    if index < len(poses):
        return np.array(poses[index], dtype=float)
    last = np.array(poses[-1], dtype=float)
    extra = index - len(poses) + 1
    side = 10.0 if extra % 2 else -10.0
    return np.array([last[0] - sc.fleet.spawn_spacing_m * extra, last[1] + side, 0.0])


def disturbance_spec(sc: Scenario) -> DisturbanceSpec:
    """The :class:`DisturbanceSpec` of a scenario's ``[disturbance]`` table."""
    d = sc.disturbance
    return DisturbanceSpec(
        model=d.model,
        d_max=d.d_max,
        constant=d.constant,
        constant_alternating=d.constant_alternating,
        amplitude=d.amplitude,
        freq_radps=d.freq_radps,
        phase_rad=d.phase_rad,
        phase_per_uav_rad=d.phase_per_uav_rad,
        gust_start_s=d.gust_start_s,
        gust_duration_s=d.gust_duration_s,
    )


class World:
    """True states of the UAVs in the order of ``uav_ids``; one :meth:`step` per sample.

    ``last_d`` (N, 2) is d(t_k) at the start of the last sample stepped (what a recording calls
    d of tick k; the random model's draw, held over the sample); ``last_applied`` (N, 2) is
    limits(command + d(t_k)), the applied input at the sample's start.
    """

    def __init__(self, sc: Scenario, rng: np.random.Generator) -> None:
        self.sc = sc
        self.disturbance = Disturbance(disturbance_spec(sc), rng)
        self.uav_ids: list[int] = []
        self.states = np.zeros((0, 3))
        self.last_d = np.zeros((0, 2))
        self.last_applied = np.zeros((0, 2))

    def add(self, uav_id: int, pose: np.ndarray) -> None:
        """Add a UAV with its pose (3,) [m, m, rad]."""
        self.uav_ids.append(int(uav_id))
        self.states = np.vstack([self.states, np.asarray(pose, dtype=float).reshape(1, 3)])
        self.last_d = np.vstack([self.last_d, np.zeros((1, 2))])
        self.last_applied = np.vstack([self.last_applied, np.zeros((1, 2))])

    def remove(self, uav_id: int) -> None:
        i = self.uav_ids.index(int(uav_id))
        del self.uav_ids[i]
        self.states = np.delete(self.states, i, axis=0)
        self.last_d = np.delete(self.last_d, i, axis=0)
        self.last_applied = np.delete(self.last_applied, i, axis=0)

    def pose(self, uav_id: int) -> np.ndarray:
        return self.states[self.uav_ids.index(int(uav_id))].copy()

    def step(self, k: int, commands: np.ndarray) -> None:
        """Advance from tick k to k + 1 with commands (N, 2) [m/s, rad/s] in uav_ids order.

        The command is held over the sample (zero-order hold); applied speeds =
        limits(command + d(t)) (maths §1) at every RK4 stage time t (each sub-step's start,
        midpoint and end) for a disturbance that is a function of t (sinusoid, gust), the
        vehicle limits applied at each stage; none, constant and random (a draw per sample)
        are constant over the sample and integrated as such.
        """
        vs = self.sc.vehicle
        dt, sub = self.sc.scenario.dt_s, self.sc.plant.rk4_substeps
        ids = np.asarray(self.uav_ids)
        t0 = k * dt
        d = self.disturbance.sample(t0, ids)
        v, w = apply_limits(
            commands[:, 0] + d[:, 0],
            commands[:, 1] + d[:, 1],
            vs.v_min_mps,
            vs.v_max_mps,
            vs.omega_max_radps,
        )
        self.last_d = d
        self.last_applied = np.column_stack([v, w])
        if self.disturbance.time_varying and len(ids):
            # stage times t_k + m h / 2, m = 1 .. 2 sub (m = 0 is t_k, evaluated above)
            t = t0 + np.arange(1, 2 * sub + 1) * (0.5 * dt / sub)
            ds = self.disturbance.at_times(t, ids)  # (2 sub, N, 2)
            vst, wst = apply_limits(
                commands[None, :, 0] + ds[:, :, 0],
                commands[None, :, 1] + ds[:, :, 1],
                vs.v_min_mps,
                vs.v_max_mps,
                vs.omega_max_radps,
            )
            if not (np.all(vst == v) and np.all(wst == w)):  # else constant (gust off, limits)
                v_st = np.empty((len(ids), 2 * sub + 1))
                w_st = np.empty((len(ids), 2 * sub + 1))
                v_st[:, 0], w_st[:, 0] = v, w
                v_st[:, 1:], w_st[:, 1:] = vst.T, wst.T
                rk4_step_all_staged(self.states, v_st, w_st, dt, sub)
                return
        rk4_step_all(self.states, v, w, dt, sub)
