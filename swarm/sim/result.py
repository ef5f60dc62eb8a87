"""The result of a run, in-process or faulted: per-tick arrays, their summary and the log
that fills them."""

from __future__ import annotations

import copy
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarm import config as cfg
from swarm.control.controller import ControlStep
from swarm.model.metrics import RunSummary, min_separation, uav_metrics
from swarm.model.world import World
from swarm.qp.problem import QPStatus


@dataclass
class SimResult:
    """The per-tick arrays of one run, in process (:func:`swarm.simulate`, ``swarm sim``).

    K is the number of ticks (``scenario.ticks``), N the number of UAVs, in chain order
    (index 0 the leader). Tick k is at time ``t_s[k] = k * dt``.

    Attributes
    ----------
    scenario : Scenario
        The scenario that ran.
    solver : str
        The QP solver of every controller: ``"dnn"``, ``"pdnn"`` or ``"exact"``.
    uav_ids : list of int, length N
        The UAV ids, in chain order (1 the leader).
    t_s : (K,) float [s]
        Tick times.
    pose : (K+1, N, 3) float [m, m, rad]
        True states [x, y, theta] at ticks 0..K (row K: after the last tick).
    ref : (K, N, 5) float [m, m, rad, m/s, rad/s]
        The reference each UAV tracked: [x_r, y_r, theta_r, v_r, omega_r].
    err : (K, N, 3) float [m, m, rad]
        Body-frame tracking error [x_e, y_e, theta_e].
    cmd : (K, N, 2) float [m/s, rad/s]
        The commands [v, omega] the plant flew over each tick.
    applied : (K, N, 2) float [m/s, rad/s]
        The inputs the vehicles received: commands clipped to the envelope, disturbance added.
    u : (K, N, 2) float [m/s, rad/s]
        The MPC's error-model input u(k) = u(k-1) + du*(k) (maths §3, eq 19).
    u_c : (K, N, 2) float [m/s, rad/s]
        The compensated error-model input u + K_d d_hat (eq 25), from which ``cmd`` is formed.
    d : (K, N, 2) float [m/s, rad/s]
        The true input disturbance.
    d_hat : (K, N, 2) float [m/s, rad/s]
        The observer's estimate of ``d`` (a physical disturbance, comparable to ``d``).
    status : (K, N) int
        :class:`~swarm.qp.problem.QPStatus` values (0 SOLVED; 5 NOT_RUN: the approach law flew).
    iterations : (K, N) int
        Network iterations (dual-network sweeps) of each QP.
    residual : (K, N) float
        ∞-norm KKT residual of each QP's answer.
    solve_time_s : (K, N) float [s]
        Wall time of each QP solve.
    step_time_s : (K, N) float [s]
        Wall time of each controller step (the QP included).
    wall_time_s : float [s]
        Wall time of the whole run.
    trace : (T, n + m) float or None
        The network's state trajectory at tick ``solver.trace_tick`` of the leader (Fig 9).
    metrics : RunSummary or None
        The run's metrics (:class:`swarm.model.metrics.RunSummary`); :meth:`summary` is its
        JSON form.
    faults : FaultReport or None
        What the fault injectors did (:class:`swarm.sim.faulted.FaultReport`), for a run
        with fault rules; None otherwise.

    Examples
    --------
    >>> import swarm
    >>> res = swarm.simulate("paper")
    >>> res.t_s.shape, res.pose.shape, res.err.shape, res.u.shape, res.status.shape
    ((400,), (401, 3, 3), (400, 3, 3), (400, 3, 2), (400, 3))
    >>> bool((res.status == swarm.QPStatus.SOLVED.value).all())
    True
    """

    scenario: cfg.Scenario
    solver: str
    uav_ids: list[int]
    t_s: np.ndarray
    pose: np.ndarray
    ref: np.ndarray
    err: np.ndarray
    cmd: np.ndarray
    applied: np.ndarray
    d: np.ndarray
    d_hat: np.ndarray
    u: np.ndarray
    u_c: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    solve_time_s: np.ndarray
    step_time_s: np.ndarray
    wall_time_s: float = 0.0
    trace: np.ndarray | None = None
    metrics: RunSummary | None = field(default=None)
    faults: Any = None  # swarm.sim.faulted.FaultReport of a run with fault rules

    def summary(self) -> dict[str, Any]:
        """The run's summary as a JSON-ready dict: what ``swarm sim --json FILE`` writes.

        Returns
        -------
        dict
            ``scenario``, ``solver``, ``ticks``, ``wall_time_s``, ``min_separation_m``,
            ``uavs`` (one dict of metrics per UAV: RMS errors [m], input violation,
            iteration and solve-time percentiles), ``string_stability_ratios`` (N - 1,) and
            ``string_stability_max_ratio`` (each follower's RMS error over its
            predecessor's, :func:`swarm.model.metrics.string_stability_ratios`); for a run
            with fault rules also ``faults`` (what was injected and what the receivers
            did). A new dict each call.

        Examples
        --------
        >>> import swarm
        >>> s = swarm.simulate("paper").summary()
        >>> s["scenario"], s["ticks"], [u["id"] for u in s["uavs"]]
        ('paper', 400, [1, 2, 3])
        >>> hit = swarm.simulate("paper", faults=["drop:state:p=0.2"])
        >>> "faults" in s, "faults" in hit.summary()
        (False, True)
        """
        metrics = self.metrics if self.metrics is not None else summarize(self)
        out = metrics.to_dict()
        if self.faults is not None:
            out["faults"] = copy.deepcopy(self.faults.to_dict())
        return out

    def save_npz(self, path: str | os.PathLike) -> Path:
        """Write every array to one compressed ``.npz`` file (:func:`numpy.load` reads it).

        Parameters
        ----------
        path : str or path-like
            The file to write (numpy appends ``.npz`` when it lacks the suffix).

        Returns
        -------
        Path
            ``path``. The file holds ``uav_ids``, ``t_s``, ``pose``, ``ref``, ``err``,
            ``cmd``, ``applied``, ``d``, ``d_hat``, ``u``, ``u_c``, ``status``,
            ``iterations``, ``residual``, ``solve_time_s``, ``step_time_s`` and, when
            recorded, ``trace``.

        Examples
        --------
        >>> import numpy, swarm
        >>> path = swarm.simulate("paper").save_npz(tmp_path / "run.npz")  # doctest: +SKIP
        >>> numpy.load(path)["pose"].shape  # doctest: +SKIP
        (401, 3, 3)
        """
        arrays = {
            k: getattr(self, k)
            for k in (
                "t_s",
                "pose",
                "ref",
                "err",
                "cmd",
                "applied",
                "d",
                "d_hat",
                "u",
                "u_c",
                "status",
                "iterations",
                "residual",
                "solve_time_s",
                "step_time_s",
            )
        }
        if self.trace is not None:
            arrays["trace"] = self.trace
        np.savez_compressed(path, uav_ids=np.asarray(self.uav_ids), **arrays)
        return Path(path)


def summarize(res: SimResult) -> RunSummary:
    """Metrics of a run."""
    sc = res.scenario
    u_min, u_max = np.asarray(sc.mpc.u_min), np.asarray(sc.mpc.u_max)
    uavs = [
        uav_metrics(
            uid,
            res.t_s,
            res.err[:, i, :2],
            res.u[:, i],
            u_min,
            u_max,
            res.iterations[:, i],
            res.solve_time_s[:, i],
            sc.scenario.duration_s,
            res.status[:, i] != QPStatus.NOT_RUN.value,
        )
        for i, uid in enumerate(res.uav_ids)
    ]
    return RunSummary(
        scenario=sc.scenario.name,
        solver=res.solver,
        ticks=len(res.t_s),
        wall_time_s=res.wall_time_s,
        min_separation_m=min_separation(res.pose[:, :, :2]),
        uavs=uavs,
    )


class TickLog:
    """Collects the per-tick arrays of a :class:`SimResult` for K ticks and N UAVs."""

    def __init__(self, k_total: int, n: int, initial_pose: np.ndarray) -> None:
        shape = (k_total, n)
        widths = (("ref", 5), ("err", 3), ("cmd", 2), ("applied", 2), ("d", 2), ("d_hat", 2),
                  ("u", 2), ("u_c", 2))  # fmt: skip
        self.out = {k: np.zeros((*shape, w)) for k, w in widths}
        self.status = np.zeros(shape, dtype=np.int32)
        self.iters = np.zeros(shape, dtype=np.int64)
        self.resid, self.solve_t, self.step_t = np.zeros(shape), np.zeros(shape), np.zeros(shape)
        self.pose = np.zeros((k_total + 1, n, 3))
        self.pose[0] = initial_pose
        self.trace: np.ndarray | None = None
        self.t_wall = time.perf_counter()

    def step(self, k: int, i: int, st: ControlStep) -> None:
        """UAV i's controller step of tick k."""
        out = self.out
        out["ref"][k, i], out["err"][k, i] = st.ref, st.e
        out["u"][k, i], out["u_c"][k, i], out["d_hat"][k, i] = st.u, st.u_c, -st.d_hat
        self.status[k, i], self.iters[k, i] = st.qp.status.value, st.qp.iterations
        self.resid[k, i], self.solve_t[k, i] = st.qp.residual, st.qp.solve_time_s
        self.step_t[k, i] = st.step_time_s

    def plant(self, k: int, cmds: np.ndarray, world: World) -> None:
        """The commands (N, 2) flown over tick k and the world after it."""
        self.out["cmd"][k] = cmds
        self.out["applied"][k], self.out["d"][k] = world.last_applied, world.last_d
        self.pose[k + 1] = world.states

    def result(self, sc: cfg.Scenario, solver: str, ids: list[int]) -> SimResult:
        o = self.out
        res = SimResult(
            sc, solver, ids, np.arange(len(self.status)) * sc.scenario.dt_s, self.pose,
            o["ref"], o["err"], o["cmd"], o["applied"], o["d"], o["d_hat"], o["u"], o["u_c"],
            self.status, self.iters, self.resid, self.solve_t, self.step_t,
            wall_time_s=time.perf_counter() - self.t_wall, trace=self.trace,
        )  # fmt: skip
        res.metrics = summarize(res)
        return res
