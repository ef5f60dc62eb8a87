"""One UAV's controller: MPC + neural-network QP solver + disturbance observer.

The paper's Table 1 per sample k, with the corrections of docs/paper-corrections.md:
  1. e(k) from the measured pose and the reference (eq 2);
  2. d_hat(k) from the observer (eq 27);
  3. QP of eq 15-18 for x_tilde = [e(k); u(k-1)], solved by the network (eq 20-23);
  4. u(k) = u(k-1) + du*(k) (eq 19), u_c = u + K_d d_hat (eq 6, 25);
  5. (v, omega) = (v_r cos(theta_e) - u_c1, omega_r - u_c2), saturated to the vehicle's
     envelope; the observer is advanced with the input actually applied, u_c after the
     saturation (eq 28: its B_bar multiplies what the plant receives), and u(k-1) of the next
     step is u(k), the MPC's own input: the compensation is never part of u(k-1).

Far from the reference (beyond ``approach.enter_m``), where the model linearised at zero error
no longer holds, the controller flies a nonlinear tracking law instead of steps 3-5 until the
error is small again (:mod:`swarm.control.approach`); the MPC then resumes from the input flown.

The observer's advance over sample k is made at the start of step k + 1, when the plant may
have said that it applied another command over that sample (ours was lost or late, and it
held an older one): eq 28 is then driven by the u_c really applied, and u(k-1) becomes the
MPC input that gives it, u_c - u_d (that sample's compensation taken out, as in step 5).
Feeding them the command we only *meant* to apply makes each held command look like a
disturbance step, which the observer (pole 0.5) and the MPC amplify into a divergent
oscillation (measured with 20 % of the commands dropped). Without a lost command the loop is
exactly steps 1-5 (tests/test_observer_loop.py).

With each command the controller also sends a **policy** for the next ticks whose references
it already knows (:meth:`Controller._policy`, :class:`swarm.control.command_hold.PolicySample`): its
affine law around the plan, which the plant flies on the UAV's true pose when a command is
lost (packetized predictive control with local feedback).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from swarm.config.scenario import Scenario
from swarm.control import kernels as sk
from swarm.control.approach import approach_command, is_far
from swarm.control.command_hold import NO_POLICY, Policy
from swarm.control.kernels import post_step_nb, pre_step_nb
from swarm.control.mpc import MpcProblem, MpcWeights, first_move_gain, shift_row_multipliers
from swarm.control.observer import DisturbanceObserver, compensation
from swarm.model.tracking import discrete_error_model, input_at
from swarm.qp.problem import QPResult, QPStatus, make_result
from swarm.qp.workspace import WorkspaceSolver

_NO_PREVIEW = np.zeros((0, 2))
_NO_REFS = np.zeros((0, 5))
_EMPTY = np.zeros(0)
_NOT_RUN = make_result(_EMPTY, QPStatus.NOT_RUN, 0, 0.0, 0.0, _EMPTY, _EMPTY, _EMPTY, 0.0)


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
    plan: np.ndarray  # (Nc - 1, 2) planned (v, omega) for ticks k+1.. (see Controller.step)
    policy: Policy = NO_POLICY  # for ticks k+1.. (see Controller._policy)


class Controller:
    """Holds u(k-1), the observer and a solver; :meth:`step` once per sample."""

    def __init__(self, sc: Scenario, solver: str | None = None) -> None:
        from swarm.qp.solvers import make_solver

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
        # The state between steps, in one array the step's kernels read and write
        # (swarm.control.kernels): u(k-1), the observer's z, the sample awaiting its observer
        # advance, the last row multipliers. The attributes below are views of it.
        self._cs = np.zeros(sk.n_state(self.problem.m))
        self.observer = (
            DisturbanceObserver(sc.observer.gain, sc.scenario.dt_s, sc.observer.d_hat_max,
                                state=self._cs[sk.C_Z : sk.C_ZSET + 1])
            if sc.observer.enabled
            else None
        )  # fmt: skip
        self._last_plan = np.zeros((0, 2))
        self._gains: dict[tuple[float, float], np.ndarray] = {}  # see _cached_gain
        vs = sc.vehicle
        self._limits = (vs.v_min_mps, vs.v_max_mps, vs.omega_max_radps)
        self._workspace = isinstance(self.solver, WorkspaceSolver)
        self._par = _parameters(self.weights, self.observer, self._limits)
        self._out = np.zeros(sk.n_out(self.weights.n_c))
        self._gain = self.observer.gain if self.observer is not None else np.zeros((2, 3))
        self._i_minus_lbd = (
            self.observer.i_minus_lbd if self.observer is not None else np.zeros((2, 2))
        )
        self._no_ws = (np.zeros(1), np.zeros(1, dtype=np.int64))  # not read: par[P_WS] = 0
        self.approaching = False  # the approach law flew the last step (swarm.control.approach)

    @property
    def u_prev(self) -> np.ndarray:
        """(2,) u(k-1), the MPC input of the previous step [m/s, rad/s] (a copy)."""
        return self._cs[sk.C_U : sk.C_U + 2].copy()

    @u_prev.setter
    def u_prev(self, value: np.ndarray) -> None:
        self._cs[sk.C_U : sk.C_U + 2] = value

    @property
    def _pending(self) -> tuple | None:
        """The last sample, its observer advance not made yet: (d_hat, e, u_c, u_d, v_r,
        w_r), or None."""
        cs = self._cs
        if not cs[sk.C_PSET]:
            return None
        return (cs[sk.C_PDHAT : sk.C_PDHAT + 2].copy(), cs[sk.C_PE : sk.C_PE + 3].copy(),
                cs[sk.C_PUC : sk.C_PUC + 2].copy(), cs[sk.C_PUD : sk.C_PUD + 2].copy(),
                float(cs[sk.C_PVR]), float(cs[sk.C_PWR]))  # fmt: skip

    @_pending.setter
    def _pending(self, value: tuple | None) -> None:
        cs = self._cs
        if value is None:
            cs[sk.C_PSET] = 0.0
            return
        d_hat, e, u_c, u_d, v_r, w_r = value
        cs[sk.C_PDHAT : sk.C_PDHAT + 2], cs[sk.C_PE : sk.C_PE + 3] = d_hat, e
        cs[sk.C_PUC : sk.C_PUC + 2], cs[sk.C_PUD : sk.C_PUD + 2] = u_c, u_d
        cs[sk.C_PVR], cs[sk.C_PWR], cs[sk.C_PSET] = v_r, w_r, 1.0

    def new_reference_source(self) -> None:
        """The reference now comes from another UAV (the chain re-linked): its error jumps,
        which the observer (eq 27) would read as a huge disturbance. Restart the estimate
        (d_hat = 0 at the next step, as at the start)."""
        self._pending = None
        if self.observer is not None:
            self.observer.z = None

    def _close_sample(self) -> None:
        """Advance the observer over the previous sample (eq 28) with our input, flown over it
        (a sample the plant flew another input over is closed by the pre-step instead)."""
        if self._pending is None:
            return
        d_hat, e, u_c, _, v_r, w_r = self._pending
        self._pending = None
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
        self._close_sample()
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
        next ticks if known (for the plan, held beyond them); gap_refs : (gap, 2) the
        reference speeds of the unmeasured samples, if known; refs : (M, 5) the references of
        ticks k+1 .. k+M if known (for the policy, see :meth:`_policy`).

        Steps 1-3 and 4-5 of Table 1 are one compiled call each around the solve
        (:mod:`swarm.control.kernels`)."""
        t0 = time.perf_counter_ns()
        cs = self._cs
        if gap_ticks > 0:
            self._close_gap(applied, gap_ticks, gap_refs)
        elif applied is not None:  # the pre-step closes the last sample with it
            cs[sk.C_ASET], cs[sk.C_AV], cs[sk.C_AW] = 1.0, applied[0], applied[1]
        ref = np.ascontiguousarray(ref, dtype=float)
        pose = np.ascontiguousarray(pose, dtype=float)
        prob, out = self.problem, self._out
        fast = self._setup_done and self._workspace
        self._par[sk.P_WS] = 1.0 if fast else 0.0
        fw, iw = self.solver.workspace if fast else self._no_ws  # type: ignore[attr-defined]
        pre_step_nb(fw, iw, cs, self._par, self._gain, self._i_minus_lbd, pose, ref, prob.P,
                    prob.q, prob.h, out)  # fmt: skip
        self.approaching = is_far(out[sk.O_E : sk.O_E + 3], self.approaching, self.sc.approach)
        if self.approaching:
            return self._approach_step(ref, t0)
        y0 = None
        if not self._setup_done:
            self.solver.setup(prob.P, prob.q, prob.G, prob.h, prob.lb, prob.ub)
            self._setup_done = True
        elif not fast:
            self.solver.update(P=prob.P, q=prob.q, h=prob.h)
            if cs[sk.C_YSET]:
                y0 = shift_row_multipliers(cs[sk.C_Y :].copy(), prob.wts.n_c)
        qp = self.solver.solve(y0=y0)
        solved = qp.status == QPStatus.SOLVED
        n_c = self.weights.n_c
        if refs is not None and len(refs) and solved and n_c >= 2:
            refs = np.array(refs[: n_c - 1], dtype=float)  # a copy: the policy keeps its rows
        else:
            refs = _NO_REFS
        pv = _NO_PREVIEW if preview is None else np.ascontiguousarray(preview, dtype=float)
        x, y = np.ascontiguousarray(qp.x), np.ascontiguousarray(qp.y)
        post_step_nb(cs, self._par, solved, x, y, pv, refs, ref, out)
        o = out.copy()
        e, d_hat = o[sk.O_E : sk.O_E + 3], o[sk.O_DHAT : sk.O_DHAT + 2]
        u, u_c = o[sk.O_U : sk.O_U + 2], o[sk.O_UC : sk.O_UC + 2]
        # The plan (swarm.control.mpc.plan_rollout_nb): the commands the MPC plans for ticks k+1 ..
        # k+Nc-1, u(k+j) = u(k) + sum du (eq 19 continued), e rolled forward with the model it
        # used (eq 5). Sent with the command so that the plant can fly it while commands are
        # lost (networked MPC): holding the last command instead excites the heading loop's
        # alternating mode (a held command of the wrong sign; measured: 20 % loss diverges
        # with a hold, not with the plan).
        if solved and n_c >= 2:
            plan = o[sk.O_PLAN : sk.O_PLAN + 2 * (n_c - 1)].reshape(n_c - 1, 2)
        else:
            plan = np.zeros((0, 2))
        self._last_plan = plan
        policy = self._policy(o, refs, n_c)
        return ControlStep(
            float(o[sk.O_V]), float(o[sk.O_W]), e, ref, u, u_c, d_hat, qp,
            (time.perf_counter_ns() - t0) * 1e-9, plan, policy,
        )  # fmt: skip

    def _approach_step(self, ref: np.ndarray, t0_ns: int) -> ControlStep:
        """Steps 3-5 replaced by the approach law (:mod:`swarm.control.approach`): no QP is solved.
        The MPC resumes from the input flown (u(k-1), for its increments), with the observer
        started afresh (d_hat = 0): samples this far from the linearisation say nothing about
        the disturbance; fed to the observer they drove its estimate from clip to clip."""
        cs = self._cs
        e = self._out[sk.O_E : sk.O_E + 3].copy()
        v_r, w_r = float(ref[3]), float(ref[4])
        v, w = approach_command(e, v_r, w_r, self.sc.approach, self.sc.vehicle)
        u_c = input_at(v_r, w_r, e, v, w)  # the error-model input flown (maths §3)
        cs[sk.C_U : sk.C_U + 2] = u_c
        cs[sk.C_PSET] = 0.0  # no sample awaits the observer's advance
        cs[sk.C_ZSET] = 0.0  # the next estimate starts from d_hat = 0
        self._last_plan = np.zeros((0, 2))
        return ControlStep(
            v, w, e, ref, u_c, u_c.copy(), np.zeros(2), _NOT_RUN,
            (time.perf_counter_ns() - t0_ns) * 1e-9, self._last_plan,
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
        (:func:`swarm.control.mpc.first_move_gain`, constraints inactive) and u_d = -d_hat,
        d_hat = z + L e (eq 27, z fixed by the previous sample), so K = K_mpc - L."""
        k = first_move_gain(self.weights, v_r, w_r)[:, :3]
        return k - self.observer.gain if self.observer is not None else k.copy()

    def _policy(self, out: np.ndarray, refs: np.ndarray, n_c: int) -> Policy:
        """The policy for ticks k+1 .. k+M (M = min(Nc - 1, len(refs))): the plan's sample j
        (u(k+j) = u(k) + the planned du's, u_d held: at the predicted error the observer's
        estimate does not change), the error the MPC predicts for it (e rolled forward with
        the model and the input flown plus d_hat: the disturbance it compensates), the
        reference of that tick and the law's gain there (:meth:`policy_gain`). The plant flies
        it when the command of tick k+j is missing
        (:func:`swarm.control.command_hold.policy_command`); the roll-outs are
        :func:`swarm.control.kernels.post_step_nb`'s (``out``).

        Why: the plan alone is open loop over the lost sample; this feeds back the pose the
        plant sees. Measured on paper-disturbed with 20 % of the commands lost: 1.03-1.09x the
        fault-free error, against 2.2-3.3x with the plan. Rolling e forward without d_hat (as
        the plan's speeds do) biases e_pred by B d_hat: 9-12x (median, measured)."""
        m = len(refs)
        if m == 0:
            return NO_POLICY
        base = sk.o_policy(n_c)
        e_pred = out[base : base + 3 * m].reshape(m, 3)
        u_cs = out[base + 3 * (n_c - 1) : base + 3 * (n_c - 1) + 2 * m].reshape(m, 2)
        gains = np.empty((m, 2, 3))
        for i, (v, w) in enumerate(refs[:, 3:5].tolist()):
            gains[i] = self._cached_gain(v, w)
        return Policy(refs, e_pred, u_cs, gains)


def _parameters(wts: MpcWeights, observer: DisturbanceObserver | None, limits) -> np.ndarray:
    """The ``par`` array of :mod:`swarm.control.kernels`."""
    par = np.zeros(sk.N_PAR)
    par[sk.P_DT], par[sk.P_NP], par[sk.P_NC] = wts.dt_s, wts.n_p, wts.n_c
    par[sk.P_OBS] = 1.0 if observer is not None else 0.0
    for at, v in ((sk.P_QW, wts.q_w), (sk.P_RW, wts.r_w), (sk.P_RHO, wts.rho),
                  (sk.P_UMIN, wts.u_min), (sk.P_UMAX, wts.u_max), (sk.P_DUMIN, wts.du_min),
                  (sk.P_DUMAX, wts.du_max)):  # fmt: skip
        par[at : at + len(v)] = v
    if observer is not None:
        par[sk.P_DMAX : sk.P_DMAX + 2] = observer.d_hat_max
    par[sk.P_VMIN], par[sk.P_VMAX], par[sk.P_WMAX] = limits
    return par


def network_trace(ctrl: Controller) -> np.ndarray | None:
    """The paper network's state trajectory on this controller's current QP (Fig 9)."""
    from swarm.qp.primal_dual import solve_with_trajectory

    p = ctrl.problem
    return solve_with_trajectory(p.P, p.q, p.G, p.h, p.lb, p.ub, tol=ctrl.sc.solver.tol)
