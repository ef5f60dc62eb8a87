"""One UAV's controller: MPC + neural-network QP solver + disturbance observer.

The paper's Table 1 per sample k, with SPEC's corrections:
  1. e(k) from the measured pose and the reference (eq 2);
  2. d_hat(k) from the observer (eq 27);
  3. QP of eq 15-18 for x_tilde = [e(k); u(k-1)], solved by the network (eq 20-23);
  4. u(k) = u(k-1) + du*(k) (eq 19), u_c = u + K_d d_hat (eq 6, 25);
  5. (v, omega) = (v_r cos(theta_e) - u_c1, omega_r - u_c2), saturated to the vehicle's
     envelope; the observer is advanced with the input actually applied (eq 28).

The observer's advance over sample k is made at the start of step k + 1, when the plant may
have said that it applied another command over that sample (ours was lost or late, and it
held an older one): the observer and u(k-1) then use the input really applied. Feeding them
the command we only *meant* to apply makes each held command look like a disturbance step,
which the observer (pole 0.5) and the MPC amplify into a divergent oscillation (measured with
20 % of the commands dropped).

With each command the controller also sends a **policy** for the next ticks whose references
it already knows (:meth:`Controller._policy`, :class:`swarm.command_hold.PolicySample`): its
affine law around the plan, which the plant flies on the UAV's true pose when a command is
lost (packetized predictive control with local feedback).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from swarm.command_hold import NO_POLICY, Policy
from swarm.config import Scenario
from swarm.errors import discrete_error_model, input_at, tracking_error
from swarm.mpc import (
    MpcProblem,
    MpcWeights,
    first_move_gain,
    plan_rollout_nb,
    policy_rollout_nb,
    shift_row_multipliers,
)
from swarm.observer import DisturbanceObserver, compensation
from swarm.qp import QPResult, QPStatus

_NO_PREVIEW = np.zeros((0, 2))


def planned_commands(
    du: np.ndarray, e: np.ndarray, u: np.ndarray, u_c: np.ndarray, u_d: np.ndarray,
    v_r: float, w_r: float, dt_s: float, v_min: float, v_max: float, w_max: float,
    preview: np.ndarray | None = None,
) -> np.ndarray:  # fmt: skip
    """(Nc - 1, 2) planned (v [m/s], omega [rad/s]) from the optimal du (2 Nc,).

    e (3,), u, u_c, u_d (2,) of tick k. The reference speeds are held over the horizon, as in
    the MPC's prediction, unless ``preview`` (M, 2) gives those of ticks k+1 .. k+M [m/s,
    rad/s] (a follower knows its next D references: its predecessor broadcast them already);
    beyond M the last one is held."""
    steps = np.ascontiguousarray(du, dtype=float).reshape(-1, 2)
    out = np.empty((len(steps) - 1, 2))
    pv = _NO_PREVIEW if preview is None else np.asarray(preview, dtype=float)
    plan_rollout_nb(steps, np.asarray(e, dtype=float), np.asarray(u, dtype=float),
                    np.asarray(u_c, dtype=float), np.asarray(u_d, dtype=float), float(v_r),
                    float(w_r), pv, dt_s, v_min, v_max, w_max, out)  # fmt: skip
    return out


def mpc_weights(sc: Scenario) -> MpcWeights:
    """The MPC weights and bounds of a scenario as float arrays."""
    m = sc.mpc
    a = lambda v: np.asarray(v, dtype=float)  # noqa: E731
    return MpcWeights(
        n_p=m.horizon_predict,
        n_c=m.horizon_control,
        dt_s=sc.scenario.dt_s,
        q_w=a(m.q_weights),
        r_w=a(m.r_weights),
        rho=a(m.rho),
        u_min=a(m.u_min),
        u_max=a(m.u_max),
        du_min=a(m.du_min),
        du_max=a(m.du_max),
        v1max=a(m.v1max),
        v2max=a(m.v2max),
        eps_max=float(m.slack_max),
    )


@dataclass(frozen=True)
class ControlStep:
    """What one controller step produced (telemetry).

    v_mps, omega_radps: the command; e (3,) [m, m, rad]; ref (5,); u, u_c, d_hat (2,) in
    error-model input units [m/s, rad/s] (d_hat estimates minus the physical disturbance).
    """

    v_mps: float
    omega_radps: float
    e: np.ndarray
    ref: np.ndarray
    u: np.ndarray
    u_c: np.ndarray
    d_hat: np.ndarray
    qp: QPResult
    step_time_s: float
    plan: np.ndarray  # (Nc - 1, 2) planned (v, omega) for ticks k+1.. (see planned_commands)
    policy: Policy = NO_POLICY  # for ticks k+1.. (see Controller._policy)


class Controller:
    """Holds u(k-1), the observer and a solver; :meth:`step` once per sample."""

    def __init__(self, sc: Scenario, solver: str | None = None) -> None:
        from swarm.solvers import make_solver

        self.sc = sc
        self.weights = mpc_weights(sc)
        self.problem = MpcProblem(self.weights)
        self.solver_kind = solver or sc.solver.kind
        self.solver = make_solver(
            self.solver_kind,
            self.problem.n,
            self.problem.m,
            tol=sc.solver.tol,
            max_iter=sc.solver.max_iter,
        )
        self._setup_done = False
        self.observer = (
            DisturbanceObserver(sc.observer.gain, sc.scenario.dt_s, sc.observer.d_hat_max)
            if sc.observer.enabled
            else None
        )
        self.u_prev = np.zeros(2)
        self._y_prev: np.ndarray | None = None
        self._pending: tuple | None = None  # the last sample, observer not yet advanced
        self._last_plan = np.zeros((0, 2))
        self._gains: dict[tuple[float, float], np.ndarray] = {}  # see _cached_gain
        vs = sc.vehicle
        self._limits = (vs.v_min_mps, vs.v_max_mps, vs.omega_max_radps)

    def new_reference_source(self) -> None:
        """The reference now comes from another UAV (the chain re-linked): its error jumps,
        which the observer (eq 27) would read as a huge disturbance. Restart the estimate
        (d_hat = 0 at the next step, as at the start)."""
        self._pending = None
        if self.observer is not None:
            self.observer.z = None

    def _close_sample(self, applied: tuple[float, float] | None) -> None:
        """Advance the observer over the previous sample (eq 28) with the input applied:
        ours, or ``applied`` (v [m/s], omega [rad/s]) when the plant held another command."""
        if self._pending is None:
            return
        d_hat, e, u_c, u_d, v_r, w_r = self._pending
        self._pending = None
        if applied is not None:
            u_c = input_at(v_r, w_r, e, *applied)
            self.u_prev = u_c - u_d  # the MPC input this applied input corresponds to
        if self.observer is not None:
            self.observer.advance(d_hat, e, u_c, v_r, w_r)

    def _close_gap(
        self, applied: tuple[float, float] | None, gap: int, gap_refs: np.ndarray | None
    ) -> None:
        """The measurements of the last ``gap`` samples were lost. Our last command was flown
        over its sample, then the plant flew our plan (``applied``: what it says it flew over
        the last one). The observer (eq 27-28) is run over the gap on the errors the model
        predicts from the inputs flown, and u(k-1) is the last input flown; holding d_hat over
        the gap instead doubled the leader's error under 20 % measurement loss (measured). A gap
        longer than the plan restarts the estimate instead (the inputs flown are unknown)."""
        if self._pending is None:
            return
        plan = self._last_plan
        if gap > len(plan):
            # Beyond the plan the plant flew a hold or its safe command: inputs this model
            # cannot know, whose roll-out the observer would read as a huge disturbance.
            # Restart the estimate (d_hat = 0 at the next step, as at the start; measured: a
            # leader cut off for 10 s was back in 20 s, not 27 s with d_hat bang-banging) from
            # the input last flown.
            _, e, _, _, v_r, w_r = self._pending
            self._pending = None
            if applied is not None:
                self.u_prev = input_at(v_r, w_r, e, *applied)
            if self.observer is not None:
                self.observer.z = None
            return
        d_hat, e, u_c, _, v_r, w_r = self._pending
        self._close_sample(None)
        dt = self.sc.scenario.dt_s
        for i in range(gap):
            a_bar, b_bar = discrete_error_model(v_r, w_r, dt)
            e = a_bar @ e + b_bar @ (u_c + d_hat)  # the model with the estimated disturbance
            if gap_refs is not None and i < len(gap_refs):  # the reference speeds of the gap
                v_r, w_r = float(gap_refs[i][0]), float(gap_refs[i][1])
            if i == gap - 1 and applied is not None:
                flown = applied
            elif len(plan):
                flown = plan[min(i, len(plan) - 1)]
            else:
                flown = (v_r * math.cos(e[2]) - u_c[0], w_r - u_c[1])  # a hold
            u_c = input_at(v_r, w_r, e, flown[0], flown[1])
            if self.observer is not None:
                d_hat = self.observer.estimate(e)
                self.observer.advance(d_hat, e, u_c, v_r, w_r)
            self.u_prev = u_c - (compensation(d_hat) if self.observer is not None else 0.0)

    def step(
        self,
        pose: np.ndarray,
        ref: np.ndarray,
        applied: tuple[float, float] | None = None,
        gap_ticks: int = 0,
        preview: np.ndarray | None = None,
        gap_refs: np.ndarray | None = None,
        refs: np.ndarray | None = None,
    ) -> ControlStep:
        """One sample. pose : (3,) [m, m, rad] measured; ref : (5,) [m, m, rad, m/s, rad/s];
        applied : the (v, omega) the plant applied over the previous sample if it was not the
        command of our previous step (None: it was); gap_ticks : samples since our previous
        step whose measurements were lost (0: none); preview : (M, 2) the reference speeds of the
        next ticks if known (for the plan, see :func:`planned_commands`); gap_refs : (gap, 2) the
        reference speeds of the unmeasured samples, if known; refs : (M, 5) the references of
        ticks k+1 .. k+M if known (for the policy, see :meth:`_policy`)."""
        t0 = time.perf_counter_ns()
        if gap_ticks > 0:
            self._close_gap(applied, gap_ticks, gap_refs)
        else:
            self._close_sample(applied)
        ref = np.asarray(ref, dtype=float)
        e = tracking_error(ref, np.asarray(pose, dtype=float))
        v_r, w_r = float(ref[3]), float(ref[4])
        d_hat = self.observer.estimate(e) if self.observer is not None else np.zeros(2)

        prob = self.problem
        prob.update(v_r, w_r, e, self.u_prev)
        if not self._setup_done:
            self.solver.setup(prob.P, prob.q, prob.G, prob.h, prob.lb, prob.ub)
            self._setup_done = True
            y0 = None
        else:
            self.solver.update(P=prob.P, q=prob.q, h=prob.h)
            y0 = None if self._y_prev is None else shift_row_multipliers(self._y_prev, prob.wts.n_c)
        qp = self.solver.solve(y0=y0)
        if qp.status == QPStatus.SOLVED:
            self._y_prev = qp.y
            du = qp.x[:2]
        else:
            # Never fly an uncertified answer: hold u(k-1) (du = 0), which is feasible for the
            # hard rows of the next QP, and keep the old warm start.
            du = np.zeros(2)
        u = self.u_prev + du  # eq 19
        u_d = compensation(d_hat) if self.observer is not None else np.zeros(2)
        u_c = u + u_d  # eq 6

        v = v_r * math.cos(e[2]) - u_c[0]
        w = w_r - u_c[1]
        v_min, v_max, w_max = self._limits
        v_sat = min(max(v, v_min), v_max)
        w_sat = min(max(w, -w_max), w_max)
        if v_sat != v or w_sat != w:  # the observer must see the input actually applied
            u_c = input_at(v_r, w_r, e, v_sat, w_sat)
        self._pending = (d_hat, e, u_c, u_d, v_r, w_r)
        self.u_prev = u
        plan = self._last_plan = self._plan(qp, e, u, u_c, u_d, v_r, w_r, preview)
        policy = self._policy(qp, e, u, u_c, u_d, d_hat, v_r, w_r, refs)
        return ControlStep(
            v_sat, w_sat, e, ref, u, u_c, d_hat, qp, (time.perf_counter_ns() - t0) * 1e-9, plan,
            policy,
        )  # fmt: skip

    def _cached_gain(self, v_r: float, w_r: float) -> np.ndarray:
        """:meth:`policy_gain`, remembered for the last few reference speeds: a follower's
        references of ticks k+1 .. k+D were already those of its previous ticks' policies."""
        key = (v_r, w_r)
        k = self._gains.get(key)
        if k is None:
            if len(self._gains) >= 16:
                self._gains.clear()
            k = self._gains[key] = self.policy_gain(v_r, w_r)
            k.setflags(write=False)  # the cache's: the policies copy it
        return k

    def policy_gain(self, v_r: float, w_r: float) -> np.ndarray:
        """(2, 3) K = d u_c / d e of this controller's law at reference speeds [m/s, rad/s]:
        u_c = u(k-1) + du*(e) + u_d with du* the MPC's first move
        (:func:`swarm.mpc.first_move_gain`, constraints inactive) and u_d = -d_hat,
        d_hat = z + L e (eq 27, z fixed by the previous sample), so K = K_mpc - L."""
        k = first_move_gain(self.weights, v_r, w_r)[:, :3]
        return k - self.observer.gain if self.observer is not None else k.copy()

    def _policy(self, qp: QPResult, e, u, u_c, u_d, d_hat, v_r: float, w_r: float, refs) -> Policy:
        """The policy for ticks k+1 .. k+M (M = min(Nc - 1, len(refs))): the plan's sample j
        (u(k+j) = u(k) + the planned du's, u_d held: at the predicted error the observer's
        estimate does not change), the error the MPC predicts for it (e rolled forward with
        the model and the input flown plus d_hat: the disturbance it compensates), the
        reference of that tick and the law's gain there (:meth:`policy_gain`). The plant flies
        it when the command of tick k+j is missing (:func:`swarm.command_hold.policy_command`).

        Why: the plan alone is open loop over the lost sample; this feeds back the pose the
        plant sees. Measured on paper-disturbed with 20 % of the commands lost: 1.03-1.09x the
        fault-free error, against 2.2-3.3x with the plan. Rolling e forward without d_hat (as
        the plan's speeds do) biases e_pred by B d_hat: 9-12x (median, measured)."""
        n_c = self.weights.n_c
        if refs is None or not len(refs) or qp.status != QPStatus.SOLVED or n_c < 2:
            return NO_POLICY
        refs = np.array(refs[: n_c - 1], dtype=float)  # a copy: the samples keep its rows
        m = len(refs)
        e_pred, u_cs = np.empty((m, 3)), np.empty((m, 2))
        policy_rollout_nb(qp.x[: 2 * n_c].reshape(-1, 2), e, u, u_c, u_d, d_hat, v_r, w_r, refs,
                          self.weights.dt_s, e_pred, u_cs)  # fmt: skip
        gains = np.empty((m, 2, 3))
        for i, (v, w) in enumerate(refs[:, 3:5].tolist()):
            gains[i] = self._cached_gain(v, w)
        return Policy(refs, e_pred, u_cs, gains)

    def _plan(self, qp: QPResult, e, u, u_c, u_d, v_r: float, w_r: float, preview) -> np.ndarray:
        """The commands the MPC plans for ticks k+1 .. k+Nc-1: u(k+j) = u(k) + sum du (eq 19
        continued), e rolled forward with the model the MPC used (eq 5). Sent with the command
        so that the plant can fly the plan while commands are lost (networked MPC): holding
        the last command instead excites the heading loop's alternating mode (a held command
        of the wrong sign; measured: 20 % loss diverges with a hold, not with the plan)."""
        n_c = self.weights.n_c
        if qp.status != QPStatus.SOLVED or n_c < 2:
            return np.zeros((0, 2))
        v_min, v_max, w_max = self._limits
        return planned_commands(qp.x[: 2 * n_c], e, u, u_c, u_d, v_r, w_r, self.sc.scenario.dt_s,
                                v_min, v_max, w_max, preview)  # fmt: skip
