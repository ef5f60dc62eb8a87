"""``swarm up``: the embedded default. Router, plant, agents and recorder as child processes.

One command, no Docker, no external router: a Zenoh router on a free loopback port, the plant,
one agent per UAV and the recorder, all children of this process. On completion, Ctrl-C or any
child's failure every child is stopped (SIGTERM, then SIGKILL), and the one that failed is
named with the tail of its stderr. Children also die with the launcher (PR_SET_PDEATHSIG).

Secure by default (``--insecure`` to opt out): the launcher first issues a credential set for
the run alone (``swarm.security``: a CA, a certificate per process, the router's access control
scoped to the run id) in a private temporary directory, removed when the run ends. The router
then listens on TLS only and every other process is a Zenoh client holding its role's
certificate: the plant ``plant``, the recorder ``recorder``, the agent of UAV k ``uav-k``, an
agent flying UAVs i..j (``--uavs-per-agent``) the group role ``uavs-i-j``. Agents join one
after the other (the next starts once the last one's UAVs joined), so each UAV's id is its
chain position, as in an insecure run. ``--mode peer`` needs ``--insecure``: peers' direct
links would bypass the router's access control; ``--mode auto`` is client when secure.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from swarm import config as cfg
from swarm.faults.chaos import ChaosAction, chaos_of_scenario, parse_chaos
from swarm.faults.injector import parse_rules
from swarm.model.metrics import RunSummary, UavMetrics, format_table
from swarm.runtime.cpu_latency import cpu_latency_request
from swarm.runtime.progress import Progress
from swarm.security.policy import group_role

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that is free now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Child:
    name: str
    argv: list[str]
    proc: subprocess.Popen | None = None
    log_path: Path | None = None
    stdout_lines: list[str] = field(default_factory=list)

    def start(self, log_dir: Path, on_line=None) -> None:
        self.log_path = log_dir / f"{self.name}.log"
        err = self.log_path.open("wb")
        self.proc = subprocess.Popen(
            self.argv,
            stdout=subprocess.PIPE,
            stderr=err,
            stdin=subprocess.DEVNULL,
            preexec_fn=_die_with_parent,
            text=True,
            bufsize=1,
        )
        err.close()

        def pump() -> None:
            assert self.proc is not None and self.proc.stdout is not None
            for line in self.proc.stdout:
                self.stdout_lines.append(line.rstrip("\n"))
                if on_line is not None:
                    on_line(self, line)

        threading.Thread(target=pump, daemon=True).start()

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stderr_tail(self, n: int = 8) -> str:
        if self.log_path is None or not self.log_path.exists():
            return ""
        lines = self.log_path.read_text(errors="replace").strip().splitlines()
        return "\n".join(lines[-n:])


CLIENT_FROM_PROCESSES = 20  # agent processes from which `swarm up --mode auto` picks client
# `swarm up` without --secure/--insecure. bench/secure.py: secure/insecure tick p50 0.97x at
# N = 3 in client mode (8 + 8 runs), so the access-controlled bus costs no measurable tick.
SECURE_DEFAULT = True
JOIN_WAIT_S = 120.0  # a secure run's agent that has not joined by then fails the run


def swarm_cmd(*args: str) -> list[str]:
    """A child's command line. -P: the working directory never shadows the installed package
    (in a checkout, ./swarm lacks swarm.agents and swarm.plant, which install from agents/ and
    plant/)."""
    return [sys.executable, "-P", "-m", "swarm.cli", *args]


class Launcher:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        overrides = list(args.overrides)
        if args.followers is not None:
            overrides.append(f"fleet.count={args.followers + 1}")
        if args.solver:
            overrides.append(f"solver.kind={args.solver!r}".replace("'", '"'))
        self.sc = cfg.load(args.scenario, overrides)  # validate before starting anything
        self.overrides = overrides
        self.run_id = f"{self.sc.scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"
        self.children: list[Child] = []
        self.summary: dict | None = None
        self.progress = Progress(self.sc.ticks)
        self.failed: Child | None = None
        parse_rules(list(args.faults))  # a bad --fault fails here, not in a child
        self.chaos = parse_chaos(list(args.chaos) + chaos_of_scenario(self.sc))
        self.uavs_per_agent = int(getattr(args, "uavs_per_agent", 1) or 1)
        if self.uavs_per_agent > 1 and any(c.kind in ("kill", "stop") for c in self.chaos):
            raise cfg.ConfigError(
                "--chaos kill/stop act on one UAV's process: they need --uavs-per-agent 1"
            )
        secure = getattr(args, "secure", None)
        self.secure = SECURE_DEFAULT if secure is None else bool(secure)
        if self.secure and getattr(args, "mode", "auto") == "peer":
            raise cfg.ConfigError(
                "--mode peer: peer mode bypasses the router's access control; add --insecure"
            )
        self.credentials: Path | None = None  # the run's credential set (secure)
        self.credential_setup_s: float | None = None
        self.sim_time_s = 0.0
        self.uav_of: dict[int, Child] = {}  # UAV id -> the agent flying it
        self.later: list[tuple[float, object]] = []  # (wall time, action) to do later
        self.expected_exit: set[int] = set()  # pids we killed on purpose
        self.log_dir = Path(tempfile.mkdtemp(prefix="swarm-up-"))  # last: a refusal leaves none

    def _on_plant_line(self, child: Child, line: str) -> None:
        if line.startswith("PROGRESS "):
            k, total = line.split()[1:3]
            self.sim_time_s = int(k) * self.sc.scenario.dt_s
            self.progress.update(int(k), int(total))
        elif line.startswith("SUMMARY "):
            self.summary = json.loads(line[len("SUMMARY ") :])

    def zenoh_mode(self) -> str:
        """--mode, with auto resolved: peer for fewer than CLIENT_FROM_PROCESSES agent
        processes, client from there on (bench/distributed.py, one UAV per process: peer
        4.2 / 15.7 / 44 ms per tick at N = 10 / 30 / 50, client 5.0 / 12.7 / 26 ms; 89 MB
        per agent in a 50-peer mesh, 70 MB as clients)."""
        mode = getattr(self.args, "mode", "auto") or "auto"
        if self.secure:
            return "client"
        if mode != "auto":
            return mode
        processes = -(-self.sc.fleet.count // self.uavs_per_agent)
        return "client" if processes >= CLIENT_FROM_PROCESSES else "peer"

    def spawn(self, name: str, argv: list[str], on_line=None) -> Child:
        child = Child(name, argv)
        child.start(self.log_dir, on_line)
        self.children.append(child)
        return child

    def agent_spans(self) -> list[tuple[int, int]]:
        """(first, last) UAV id of each agent process, in start order."""
        n, m = self.sc.fleet.count, self.uavs_per_agent
        return [(first, min(first + m - 1, n)) for first in range(1, n + 1, m)]

    def make_credentials(self) -> list[str]:
        """A credential set for this run alone, in a private temporary directory; the
        ``--credentials DIR`` argument every child gets. With several UAVs per agent, a group
        role per agent process (its certificate admits exactly its UAVs' keys) instead of
        one role per UAV."""
        from swarm.security.credentials import init_credentials  # cryptography: secure only

        t0 = time.perf_counter()
        tmp = Path(tempfile.mkdtemp(prefix="swarm-up-credentials-"))  # 0700
        self.credentials = tmp / "credentials"
        grouped = self.uavs_per_agent > 1
        init_credentials(
            self.credentials,
            self.sc.fleet.count,
            run=self.run_id,
            groups=self.agent_spans() if grouped else (),
            uav_roles=not grouped,
        )
        self.credential_setup_s = time.perf_counter() - t0
        return ["--credentials", str(self.credentials)]

    def remove_credentials(self) -> None:
        if self.credentials is not None:
            shutil.rmtree(self.credentials.parent, ignore_errors=True)

    def start_all(self) -> None:
        a = self.args
        port = a.port or free_port()
        creds = self.make_credentials() if self.secure else []
        self.endpoint = f"{'tls' if self.secure else 'tcp'}/127.0.0.1:{port}"
        self.router = self.spawn("router", swarm_cmd("router", "--listen", self.endpoint, *creds))
        common = ["--connect", self.endpoint, "--run-id", self.run_id]
        if self.secure:
            common += creds  # client mode, no listen endpoint: --credentials sets both
        else:
            common += ["--listen", "tcp/127.0.0.1:0", "--mode", self.zenoh_mode()]
        faults = [x for f in a.faults for x in ("--fault", f)]
        sets = [x for o in self.overrides for x in ("--set", o)]
        if not a.no_record:
            # The recorder first, and subscribed, before anything is published: zero loss.
            rec = ["record", *common, "--out", str(a.out)]
            if a.viewer:
                rec.append("--viewer")
            ready = threading.Event()
            recorder = self.spawn(
                "recorder",
                swarm_cmd(*rec),
                lambda c, line: ready.set() if line.startswith("swarm record: run") else None,
            )
            t_end = time.monotonic() + 60.0
            while not ready.wait(0.05):
                if not recorder.alive() or time.monotonic() > t_end:
                    self.failed = recorder
                    raise RuntimeError("the recorder did not start")
        plant = ["plant", a.scenario, *sets, *common, "--progress", *faults]
        if a.realtime:
            plant += ["--realtime", "--speed", str(a.speed)]
        if self.secure:  # the agents join one by one, each within JOIN_WAIT_S (wait_joined)
            plant += ["--join-timeout", f"{JOIN_WAIT_S * self.sc.fleet.count:g}"]
        self.plant = self.spawn("plant", swarm_cmd(*plant), self._on_plant_line)
        self.agent_args = [*common, *faults]
        if self.secure:
            for first, last in self.agent_spans():
                role = "leader" if first == 1 else "follower"
                if self.uavs_per_agent == 1:
                    child = self.spawn_agent(role, uav_id=first)
                else:
                    group = group_role(first, last)
                    child = self.spawn_agent(role, uavs=last - first + 1, credentials_role=group)
                self.wait_joined(child, range(first, last + 1))
            return
        m, left = self.uavs_per_agent, self.sc.fleet.count
        while left > 0:
            n = min(m, left)
            self.spawn_agent("leader" if left == self.sc.fleet.count else "follower", uavs=n)
            left -= n

    def wait_joined(self, child: Child, uavs: range) -> None:
        """Until ``child`` says each of ``uavs`` joined (it dies or JOIN_WAIT_S pass: a
        failure)."""
        t_end = time.monotonic() + JOIN_WAIT_S
        while any(self.uav_of.get(u) is not child for u in uavs):
            if not child.alive() or time.monotonic() > t_end or not self.plant.alive():
                self.failed = child if not child.alive() or self.plant.alive() else self.plant
                missing = [u for u in uavs if self.uav_of.get(u) is not child]
                raise RuntimeError(f"UAV {missing[0]}'s agent did not join")
            time.sleep(0.02)

    def spawn_agent(
        self, role: str, uav_id: int = 0, uavs: int = 1, credentials_role: str | None = None
    ) -> Child:
        def on_line(child: Child, line: str) -> None:
            # "UAV 2 (follower) joined run ...", "UAV 2 rejoined run ... as UAV 4, ..."
            if line.startswith("swarm agent: UAV "):
                for uav in re.findall(r"UAV (\d+)", line):
                    self.uav_of[int(uav)] = child

        n = sum(c.name.startswith("agent") for c in self.children) + 1
        # The leader asks for no id (it is UAV 1); --credentials takes uav-1's for it.
        extra = ["--id", str(uav_id)] if uav_id and role != "leader" else []
        if uavs > 1:
            extra += ["--uavs", str(uavs)]
        if credentials_role is not None:  # a group's: --credentials sets the first --id
            extra += ["--credentials-role", credentials_role]
        return self.spawn(
            f"agent-{n}", swarm_cmd("agent", "--role", role, *extra, *self.agent_args), on_line
        )

    def run_chaos(self) -> None:
        """Carry out the --chaos actions that are due (sim time from the plant's progress)."""
        now = time.monotonic()
        for when, fn in [x for x in self.later if x[0] <= now]:
            self.later.remove((when, fn))
            fn()
        for act in [a for a in self.chaos if a.at_s <= self.sim_time_s]:
            self.chaos.remove(act)
            if act.kind == "router":
                print(
                    f"swarm up: chaos: restarting the router at t = {act.at_s:g} s", file=sys.stderr
                )
                self.expected_exit.add(self.router.proc.pid)
                self.router.proc.kill()
                self.router.proc.wait()
                self.router = self.spawn("router", self.router.argv)
                continue
            child = self.uav_of.get(act.uav_id)
            if child is None or not child.alive():
                print(f"swarm up: chaos: no live agent flies UAV {act.uav_id}", file=sys.stderr)
                continue
            if act.kind == "kill":
                print(
                    f"swarm up: chaos: SIGKILL UAV {act.uav_id} at t = {act.at_s:g} s",
                    file=sys.stderr,
                )
                self.expected_exit.add(child.proc.pid)
                child.proc.kill()
                if act.restart_after_s is not None:
                    uid = act.uav_id
                    self.later.append(
                        (now + act.restart_after_s, lambda u=uid: self.spawn_agent("follower", u))
                    )
            elif act.kind == "stop":
                print(
                    f"swarm up: chaos: SIGSTOP UAV {act.uav_id} at t = {act.at_s:g} s",
                    file=sys.stderr,
                )
                child.proc.send_signal(signal.SIGSTOP)
                self.chaos.append(ChaosAction("cont", act.until_s, act.uav_id))
            else:  # cont
                print(
                    f"swarm up: chaos: SIGCONT UAV {act.uav_id} at t = {act.at_s:g} s",
                    file=sys.stderr,
                )
                child.proc.send_signal(signal.SIGCONT)

    def wait(self) -> int:
        t_end = time.monotonic() + self.args.timeout
        with self.progress:
            while True:
                if not self.plant.alive():
                    break
                self.run_chaos()
                for c in self.children:
                    if (
                        c is not self.plant
                        and not c.alive()
                        and c.proc.returncode not in (0, None)
                        and c.proc.pid not in self.expected_exit
                    ):
                        self.failed = c
                        return 1
                if time.monotonic() > t_end:
                    print(f"swarm up: timeout after {self.args.timeout:g} s", file=sys.stderr)
                    return 1
                time.sleep(0.05)
        if self.plant.proc.returncode != 0:
            self.failed = self.plant
            return 1
        return 0

    def stop_all(self) -> None:
        # Agents first (they exit by themselves on the summary), recorder next (it finalises
        # the MCAP on SIGTERM), router last.
        order = [c for c in self.children if c.name.startswith("agent")]
        order += [c for c in self.children if c.name in ("plant", "recorder")]
        order += [c for c in self.children if c.name == "router"]
        for group in (order[:-1], order[-1:]):
            deadline = time.monotonic() + 5.0
            for c in group:
                if c.alive() and c.name in ("recorder", "router"):
                    c.proc.send_signal(signal.SIGTERM)
            for c in group:
                while c.alive() and time.monotonic() < deadline:
                    time.sleep(0.02)
                if c.alive():
                    c.proc.terminate()
            for c in group:
                try:
                    c.proc.wait(timeout=3.0)
                except subprocess.TimeoutExpired:
                    c.proc.kill()
                    c.proc.wait()


def summary_from_dict(d: dict) -> RunSummary:
    return RunSummary(
        scenario=d["scenario"],
        solver=d["solver"],
        ticks=d["ticks"],
        wall_time_s=d["wall_time_s"],
        min_separation_m=d["min_separation_m"],
        uavs=[UavMetrics(**u) for u in d["uavs"]],
    )


def main(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    launcher = Launcher(args)
    rc = 1
    # One request per machine holds for every child (the limit is machine-wide).
    latency = cpu_latency_request(args.cpu_latency_us, who="swarm up")
    try:
        with latency as held:
            if held:
                print(
                    f"swarm up: idle cores wake within {args.cpu_latency_us} us for this run "
                    "(a PM QoS request on /dev/cpu_dma_latency)",
                    file=sys.stderr,
                )
            launcher.start_all()
            rc = launcher.wait()
    except RuntimeError as exc:
        print(f"swarm up: {exc}", file=sys.stderr)
    except KeyboardInterrupt:
        print("swarm up: interrupted; stopping every child", file=sys.stderr)
        rc = 130
    finally:
        launcher.stop_all()
        launcher.remove_credentials()
    if launcher.failed is not None:
        c = launcher.failed
        print(
            f"swarm up: {c.name} failed (exit code {c.proc.returncode}):\n{c.stderr_tail()}",
            file=sys.stderr,
        )
    if launcher.summary is not None:
        s = launcher.summary
        s["launcher_wall_time_s"] = time.perf_counter() - t0
        s["run_id"] = launcher.run_id
        s["secure"] = launcher.secure
        s["credential_setup_s"] = launcher.credential_setup_s
        print(format_table(summary_from_dict(s)))
        print(
            f"command misses {s.get('command_misses')}, departures {s.get('departures')}, "
            f"wall time including process start {s['launcher_wall_time_s']:.2f} s"
        )
        if args.json:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(s, indent=2) + "\n")
    elif rc == 0:
        rc = 1
        print("swarm up: the plant printed no summary", file=sys.stderr)
    return rc
