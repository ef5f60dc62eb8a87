"""In-process simulation with faults (`swarm sim --fault RULE`): the wire's messages, no wire.

Every message the processes exchange per tick (the plant's Measurement, each agent's Command
and AgentState) is encoded as on the wire and passed through fault injectors
(:class:`swarm.faults.injector.FaultInjector`, the same rules, grammar and random streams as the
processes': one injector per publisher, role "plant" or "agent" and the UAV id), then decoded
by its receiver, which runs the processes' own logic: :class:`swarm.control.pilot.Pilot` for an
agent
(bridging, safe mode, lost measurements), :class:`swarm.control.command_hold.CommandHold` for the
plant (policy, plan, hold, safe command). Delays and reordering run on the simulation's clock (a
message delayed by 150 ms with dt = 100 ms is delivered before tick k + 2), so a run is
deterministic. The commands carry no telemetry here (nothing in the loop reads it; the
agents' do).

Per tick k: due delayed messages are delivered; the plant publishes every measurement; in
chain order each agent handles what it received (its measurement, its predecessor's states)
and publishes its command and state; the plant flies the commands of tick k that arrived and
fills the rest from :class:`CommandHold`; the world integrates.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from swarm import config as cfg
from swarm.control.command_hold import CommandHold, in_envelope, safe_mode_settings
from swarm.control.controller import network_trace
from swarm.control.pilot import Pilot
from swarm.faults.injector import COUNTERS, FaultInjector, Rule, rules_of_scenario
from swarm.model.tracking import tracking_error
from swarm.model.world import World, spawn_pose
from swarm.sim.result import SimResult, TickLog
from swarm.wire import keys
from swarm.wire import messages as msg

RUN_ID = "sim"
COMMAND_TIMEOUT_S = 2.0  # as the plant's default --command-timeout


@dataclass
class FaultReport:
    """What the injectors did (one entry per publisher) and what the receivers dropped."""

    injectors: list[dict] = field(default_factory=list)  # role, uav_id, rules, counters
    malformed_dropped: int = 0  # payloads the receivers could not decode
    command_misses: int = 0
    commands_rejected: int = 0  # outside the vehicle's envelope
    planned_commands: int = 0
    policy_commands: int = 0  # of the planned ones, flown from the policy
    safe_commands: int = 0

    def to_dict(self) -> dict:
        return {
            "injected": self.totals(),
            "command_misses": self.command_misses,
            "commands_rejected": self.commands_rejected,
            "planned_commands": self.planned_commands,
            "policy_commands": self.policy_commands,
            "safe_commands": self.safe_commands,
            "malformed_dropped": self.malformed_dropped,
            "injectors": self.injectors,
        }

    def format(self) -> str:
        """One line of what was injected and what the receivers saw."""
        inj = ", ".join(f"{k} {v}" for k, v in self.totals().items() if v) or "nothing"
        return (
            f"faults: injected {inj}; commands missed {self.command_misses} (flown from the "
            f"plan {self.planned_commands}, of which by its policy {self.policy_commands}, safe "
            f"{self.safe_commands}); malformed dropped "
            f"{self.malformed_dropped}"
        )

    def totals(self) -> dict[str, int]:
        out = dict.fromkeys(COUNTERS, 0)
        for inj in self.injectors:
            for counts in inj["counters"]:
                for k, v in counts.items():
                    out[k] = out.get(k, 0) + v
        return out


class _Clock:
    def __init__(self) -> None:
        self.now_s = 0.0

    def __call__(self) -> float:
        return self.now_s


def run(
    sc: cfg.Scenario,
    solver: str | None = None,
    *,
    rules: list[Rule] | None = None,
    seed: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    policy: bool = True,
) -> SimResult:
    """Run a scenario in process with fault rules (``rules`` plus the scenario's). The
    result's ``faults`` attribute is a :class:`FaultReport`. ``policy`` False: the plant flies
    the plan, never the policy, for a missing command (to compare)."""
    solver = solver or sc.solver.kind
    sc_rules, sc_seed = rules_of_scenario(sc)
    all_rules = list(rules or []) + sc_rules
    seed = seed if seed is not None else sc_seed if sc_seed is not None else sc.scenario.seed
    n, k_total, dt = sc.fleet.count, sc.ticks, sc.scenario.dt_s
    ids = list(range(1, n + 1))
    clock = _Clock()

    def injector(role: str, uav_id: int) -> FaultInjector:
        inj = FaultInjector(
            all_rules, run_id=RUN_ID, seed=seed, dt_s=dt, role=role, clock=clock,
            timer_thread=False, publish_period_s=math.inf,
        )  # fmt: skip
        inj.bind(uav_id=uav_id)
        return inj

    plant_inj = injector("plant", 0)
    agent_inj = {u: injector("agent", u) for u in ids}
    world = World(sc, np.random.default_rng(sc.scenario.seed))
    for i, uid in enumerate(ids):
        world.add(uid, spawn_pose(sc, i))
    pilots = {u: Pilot(sc, solver, predecessor_id=u - 1) for u in ids}
    _, loiter_mps = safe_mode_settings(sc)
    hold = CommandHold(dt, COMMAND_TIMEOUT_S, loiter_mps, sc.vehicle,
                       (sc.mpc.du_min, sc.mpc.du_max), use_policy=policy)  # fmt: skip
    drops = msg.DropCounter()
    inbox: dict[int, list[bytes]] = {u: [] for u in ids}  # measurements per UAV
    commands: list[bytes] = []  # at the plant
    held: set[int] = set()
    misses = rejected = 0

    def to_agent(u: int) -> Callable[[str, bytes], None]:
        return lambda key, p: agent_inj[u].on_receive(key, p, lambda _k, q: inbox[u].append(q))

    def to_plant(key: str, p: bytes) -> None:
        plant_inj.on_receive(key, p, lambda _k, q: commands.append(q))

    def to_follower(u: int) -> Callable[[str, bytes], None]:
        def deliver(_key: str, q: bytes) -> None:
            s = msg.try_decode(msg.AgentState, q, drops, run_id=RUN_ID)
            if s is not None:
                pilots[u].on_agent_state(s)

        return lambda key, p: agent_inj[u].on_receive(key, p, deliver)

    log = TickLog(k_total, n, world.states)

    def process_inboxes(k: int, stepped: list[bool]) -> None:
        """Each agent, in chain order, handles the measurements it received."""
        for i, u in enumerate(ids):
            for raw in inbox[u]:
                m = msg.try_decode(msg.Measurement, raw, drops, run_id=RUN_ID)
                if m is None or m.header.uav_id != u:
                    continue
                out = pilots[u].on_measurement(m)
                if out is None:
                    continue
                tk = m.header.tick
                c, s = msg.command_and_state(
                    RUN_ID, m, out.v_mps, out.omega_radps, out.plan, int(out.mode), out.policy
                )
                agent_inj[u].on_publish(keys.command_key(RUN_ID, u), msg.encode(c), to_plant)
                if u < n:
                    agent_inj[u].on_publish(keys.state_key(RUN_ID, u), msg.encode(s),
                                            to_follower(u + 1))  # fmt: skip
                if tk == k and out.step is not None:
                    log.step(k, i, out.step)
                    stepped[i] = True
                    if k == sc.solver.trace_tick and i == 0:
                        log.trace = network_trace(pilots[u].ctrl)
            inbox[u].clear()

    injectors = (plant_inj, *agent_inj.values())
    for k in range(k_total):
        clock.now_s = k * dt
        for inj in injectors:
            inj.pump()
        for i, u in enumerate(ids):
            p = world.states[i]
            last = hold.command(u)
            m = msg.new(msg.Measurement, RUN_ID, k, 0, u, predecessor_id=u - 1,
                        command_held=u in held, applied_v_mps=last[0], applied_omega_radps=last[1],
                        x_m=p[0], y_m=p[1], theta_rad=p[2], sim_time_s=k * dt)  # fmt: skip
            plant_inj.on_publish(keys.measurement_key(RUN_ID, u), msg.encode(m), to_agent(u))
        stepped = [False] * n
        process_inboxes(k, stepped)
        # Within the tick, messages delayed by less than its sample arrive in time (the plant
        # collects commands until the tick's end, as in real time): deliver them in time order.
        while True:
            due = [t for t in (inj.next_due() for inj in injectors) if t is not None]
            if not due or min(due) >= (k + 1) * dt:
                break
            clock.now_s = min(due)
            for inj in injectors:
                inj.pump()
            process_inboxes(k, stepped)
        for i, u in enumerate(ids):
            if not stepped[i]:  # the true tracking error all the same (metrics)
                ref, _ = pilots[u].reference(k)
                if ref is not None:
                    log.out["ref"][k, i] = ref
                    log.out["err"][k, i] = tracking_error(ref, world.states[i])
        got: dict[int, tuple] = {}
        for raw in commands:
            c = msg.try_decode(msg.Command, raw, drops, run_id=RUN_ID)
            if c is None or c.header.tick != k or c.header.uav_id not in pilots:
                continue  # malformed (counted), late or not flying
            if not in_envelope(sc.vehicle, c.v_mps, c.omega_radps):
                rejected += 1  # as the plant: never integrated
                continue
            plan = list(zip(c.plan_v_mps, c.plan_omega_radps, strict=True))
            got[c.header.uav_id] = (c.v_mps, c.omega_radps, plan, msg.policy_of(c))
        commands.clear()
        held = set()
        cmds = np.zeros((n, 2))
        for i, u in enumerate(ids):
            if u in got:
                hold.received(u, *got[u])
            else:
                held.add(u)
                misses += 1
                hold.missed(u, world.states[i])
            cmds[i] = hold.command(u)
        world.step(k, cmds)
        log.plant(k, cmds, world)
        if progress is not None:
            progress(k + 1, k_total)
    res = log.result(sc, solver, ids)
    named = [("plant", 0, plant_inj)] + [("agent", u, agent_inj[u]) for u in ids]
    res.faults = FaultReport(
        injectors=[
            {"role": r, "uav_id": u, "rules": [x.text for x in i.rules], "counters": i.counters}
            for r, u, i in named
        ],
        malformed_dropped=drops.total,
        command_misses=misses,
        commands_rejected=rejected,
        planned_commands=hold.planned_commands,
        policy_commands=hold.policy_commands,
        safe_commands=hold.safe_commands,
    )
    return res
