"""Transport floor of the lockstep tick: the swarm's messages, agents that compute nothing.

    python bench/transport_floor.py [--sizes 1 3 10 30 50] [--ticks 200] [--mode peer|client]
                                    [--agents python [rust]] [--json PATH]

How much of bench/distributed.py's lockstep tick is Zenoh-Python and the process layout, and how
much the swarm's own work (protobuf, controller, integrator)? A router, a plant and N agents run
exactly the swarm's message pattern on the same ``swarm.wire.transport.Bus`` (Zenoh config, QoS,
declared publishers, the agents' threading: each measurement answered on its subscriber's
thread, the predecessor's states polled then; the CLI's Zenoh runtime)
and ``swarm.wire.keys``, and echo: per tick the plant puts N measurements (80 B) in UAV order; agent
u answers its measurement with a command (790 B, a real Command with policy and telemetry) and
then a state (90 B), which agent u+1 reads and drops; the plant waits for the N commands (2 s
deadline, else a miss, as plant/plant.py) and puts one plant state (60 B per UAV). Payloads are
the tick ('<q') and padding. distributed.py's tick minus this one is the swarm's computation.

Tick: perf_counter from before the first measurement put to the last command in; --ticks ticks
after 20 warm-up ticks. CPU: every process's, from /proc (ns, see cpu_s), read while the plant
pauses before the first counted tick and after the last. CPU lower bound of the tick = all
processes' CPU per tick / os.cpu_count(): no overlap makes the tick shorter (and on a shared
machine the cores are not all ours). ``--role plant|agent``: the children (the parent starts them).

``--agents python rust`` runs each N twice, back to back: with these Python echo agents, then
with the same echo agent written in Rust on Zenoh's own crate (``bench/floor_rs``, built here by
``cargo build --release`` on first use, about 4 min; it needs cargo). The plant and the router
stay as they are: the difference is what an agent process written in Rust would save in
transport alone (the N = 50 target of docs/performance.md), measured in one run.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import queue
import select
import shutil
import statistics
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

from swarm.cli import ZENOH_RUNTIMES
from swarm.processes.launcher import free_port
from swarm.processes.launcher import swarm_cmd as swarm
from swarm.wire import keys
from swarm.wire.transport import Bus, drain

ROOT = Path(__file__).resolve().parents[1]
TICK = struct.Struct("<q")  # the first 8 bytes of every payload
MEASUREMENT_B, COMMAND_B, STATE_B, PLANT_STATE_B_PER_UAV = 80, 790, 90, 60
DEADLINE_S = 2.0  # plant/plant.py's lockstep default (--deadline-ms 2000)
WARMUP = 20
SETTLE_S = 0.5  # after the last agent's token: its subscriptions reach the plant's session
PLANT_GONE_S = 15.0  # an agent exits when the plant's token is gone this long (agents/agent.py)
HANDSHAKE_S = 30.0  # the plant waits this long for the parent at each CPU mark
AGENTS = ("python", "rust")
RUST_CRATE = ROOT / "bench" / "floor_rs"


def rust_agent() -> Path:
    """The Rust echo agent, built (or brought up to date) by cargo, in ``CARGO_TARGET_DIR``
    (default the crate's ``target/``); RuntimeError without cargo or when the build fails."""
    cargo = shutil.which("cargo")
    if cargo is None:
        raise RuntimeError("--agents rust needs cargo (Rust's build tool) on PATH")
    build = subprocess.run(
        [cargo, "build", "--release", "--locked", "--quiet", "--manifest-path",
         str(RUST_CRATE / "Cargo.toml")],
        capture_output=True, text=True, timeout=1800,
    )  # fmt: skip
    if build.returncode != 0:
        raise RuntimeError(f"cargo build of {RUST_CRATE} failed:\n{build.stderr[-3000:]}")
    target = Path(os.environ.get("CARGO_TARGET_DIR") or RUST_CRATE / "target")
    return target / "release" / "swarm-floor-echo"


def cpu_s(pid: int) -> float:
    """CPU seconds of a process: its threads' run time in ns from /proc/<pid>/task/*/schedstat
    (bench/distributed.py's utime + stime have 10 ms resolution, a whole agent's CPU over 200
    ticks here). Threads that exited are not counted: Zenoh's and Python's are stable during
    a run (measured: the same count, and the same total as utime + stime over 6 s)."""
    total = 0
    for task in Path(f"/proc/{pid}/task").glob("*/schedstat"):
        with contextlib.suppress(OSError, ValueError):  # a thread that just exited
            total += int(task.read_text().split()[0])
    return total * 1e-9 if total else float("nan")


def echo_agent(a: argparse.Namespace) -> int:
    """UAV a.uav: a command then a state for each measurement, answered on the measurement's
    subscriber thread; the predecessor's states wait in Zenoh and are read (then dropped) at
    each measurement, as agents/agent.py does."""
    run, u = a.run_id, a.uav
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    gone_since: list[float | None] = [None]  # a token can vanish a while under load (1 s lease)

    def on_plant(_key: str, alive: bool) -> None:
        gone_since[0] = None if alive else time.monotonic()

    ckey, skey = keys.command_key(run, u), keys.state_key(run, u)
    cpad, spad = bytes(COMMAND_B - TICK.size), bytes(STATE_B - TICK.size)
    with Bus(mode=a.mode, connect=[a.connect], linger_s=0.5) as bus:
        bus.declare(skey, ckey)
        bus.subscribe_queue(keys.summary_key(run), inbox, "done")
        states = bus.subscribe_polled(keys.state_key(run, u - 1)) if u > 1 else None

        def on_measurement(_key: str, payload: bytes) -> None:
            if states is not None:
                states.poll(lambda _k, p: TICK.unpack_from(p))  # read, then dropped
            (k,) = TICK.unpack_from(payload)
            bus.put(ckey, TICK.pack(k) + cpad)
            bus.put(skey, TICK.pack(k) + spad)

        bus.subscribe(keys.measurement_key(run, u), on_measurement)
        bus.watch_liveliness(keys.alive_plant_key(run), on_plant)
        bus.token(keys.alive_uav_key(run, u))  # after the subscriptions, as agents/agent.py
        t_end = time.monotonic() + a.timeout_s
        while (now := time.monotonic()) < t_end and now - (gone_since[0] or now) < PLANT_GONE_S:
            if drain(inbox, 0.2):  # the run summary
                return 0
    return 3  # the plant vanished or the timeout passed


def _mark(name: str) -> bool:
    """Tell the parent (which reads everyone's CPU now) and wait for its go."""
    print(f"MARK {name}", flush=True)
    ready, _, _ = select.select([sys.stdin], [], [], HANDSHAKE_S)
    return bool(ready) and sys.stdin.readline().strip() == "go"


def echo_plant(a: argparse.Namespace) -> int:
    """The lockstep loop of plant/plant.py without the physics; prints RESULT <json>."""
    import numpy as np  # the plant's own percentiles (np.percentile, as plant/plant.py)

    run, n = a.run_id, a.n
    ids = range(1, n + 1)
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    seen: set[int] = set()
    all_in = threading.Event()
    alive_keys = {keys.alive_uav_key(run, u): u for u in ids}
    mkeys = [keys.measurement_key(run, u) for u in ids]
    ckeys = {keys.command_key(run, u): u for u in ids}

    def on_alive(key: str, alive: bool) -> None:
        if alive and key in alive_keys:
            seen.add(alive_keys[key])
            if len(seen) == n:
                all_in.set()

    with Bus(mode=a.mode, connect=[a.connect], linger_s=0.5) as bus:
        bus.declare(*mkeys, keys.plant_state_key(run), keys.summary_key(run))
        bus.token(keys.alive_plant_key(run))
        bus.subscribe_queue(keys.uav_topic_wildcard(run, keys.Topic.COMMAND), inbox, "command")
        bus.watch_liveliness(keys.alive_wildcard(run), on_alive)
        if not all_in.wait(a.timeout_s):
            print("RESULT " + json.dumps({"error": f"{len(seen)} of {n} agents"}), flush=True)
            return 2
        time.sleep(SETTLE_S)
        times: list[float] = []
        misses = [0, 0]  # in the warm-up, counted
        mpad, ppad = bytes(MEASUREMENT_B - TICK.size), bytes(PLANT_STATE_B_PER_UAV * n - TICK.size)
        cpu0 = 0.0
        for k in range(a.warmup + a.ticks):
            if k == a.warmup:
                if not _mark("warm"):
                    return 2
                cpu0 = time.process_time()
            t0 = time.perf_counter()
            mpayload = TICK.pack(k) + mpad
            for key in mkeys:
                bus.put(key, mpayload)
            waiting, t_end = set(ids), time.monotonic() + DEADLINE_S
            while waiting and (left := t_end - time.monotonic()) > 0:
                for _tag, key, payload in drain(inbox, min(left, 0.05)):
                    if TICK.unpack_from(payload)[0] == k:  # a late one of k - 1 is dropped
                        waiting.discard(ckeys.get(key, 0))
            if k >= a.warmup:
                times.append(time.perf_counter() - t0)
            misses[k >= a.warmup] += len(waiting)
            bus.put(keys.plant_state_key(run), TICK.pack(k) + ppad)
        self_ms = (time.process_time() - cpu0) * 1e3 / a.ticks
        if not _mark("end"):
            return 2
        p50, p99 = (float(np.percentile(times, q)) * 1e3 for q in (50, 99))
        res = {"tick_p50_ms": p50, "tick_p99_ms": p99, "misses": misses[1],
               "warmup_misses": misses[0], "plant_cpu_ms_per_tick_self": self_ms}  # fmt: skip
        print("RESULT " + json.dumps(res), flush=True)
        bus.put(keys.summary_key(run), TICK.pack(-1))  # the agents exit on it
    return 0


def _reap(p: subprocess.Popen, until: float) -> bool:
    """Wait for ``p`` until monotonic time ``until``, then kill it; True if it was killed."""
    with contextlib.suppress(subprocess.TimeoutExpired):
        p.wait(timeout=max(0.0, until - time.monotonic()))
    if p.poll() is None:
        p.kill()
        p.wait()
        return True
    return False


def run_floor(
    n: int,
    ticks: int,
    mode: str,
    warmup: int = WARMUP,
    timeout_s: float = 300.0,
    language: str = "python",
) -> dict:
    """One router, one echo plant and n echo agents written in ``language`` (python or rust)
    on loopback; the floor numbers of one N. Raises TimeoutError or RuntimeError when the run
    fails; no child outlives the call."""
    if language not in AGENTS:
        raise ValueError(f"language: got {language!r}; allowed: {', '.join(AGENTS)}")
    ep = f"tcp/127.0.0.1:{free_port()}"
    rid, me = f"floor{n}", [sys.executable, str(Path(__file__).resolve())]
    common = ["--connect", ep, "--mode", mode, "--run-id", rid, "--timeout-s", str(timeout_s)]
    agent_cmd = [str(rust_agent())] if language == "rust" else [*me, "--role", "agent"]
    # Plant and agents on the Zenoh runtime `swarm plant|agent` set (swarm/cli.py).
    env = {"ZENOH_RUNTIME": ZENOH_RUNTIMES["agent"]} | dict(os.environ)
    t_end = time.monotonic() + timeout_s
    router = subprocess.Popen(swarm("router", "--listen", ep), stdout=subprocess.DEVNULL)
    procs, agents, ok = [router], [], False
    try:
        time.sleep(0.5)
        plant = subprocess.Popen(
            [*me, "--role", "plant", "--n", str(n), "--ticks", str(ticks), "--warmup", str(warmup),
             *common],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, cwd=ROOT, env=env,
        )  # fmt: skip
        procs.append(plant)
        for u in range(1, n + 1):
            agents.append(subprocess.Popen([*agent_cmd, "--uav", str(u), *common], env=env))
            procs.append(agents[-1])
        marks: list[dict] = []
        while True:  # one line at a time: the plant waits for a go after each MARK
            left = t_end - time.monotonic()
            if left <= 0 or not select.select([plant.stdout], [], [], left)[0]:
                raise TimeoutError(f"N={n}: no result from the plant in {timeout_s} s")
            line = plant.stdout.readline()
            if not line:
                raise RuntimeError(f"N={n}: the plant exited ({plant.wait()}) without a result")
            if line.startswith("MARK "):
                cpu = {"plant": cpu_s(plant.pid), "router": cpu_s(router.pid)}
                marks.append(cpu | {a.pid: cpu_s(a.pid) for a in agents})
                plant.stdin.write("go\n")
                plant.stdin.flush()
            elif line.startswith("RESULT "):
                result = json.loads(line[len("RESULT ") :])
                break
        if "error" in result:
            raise RuntimeError(f"N={n}: plant: {result['error']}")
        per_tick = {p: (marks[1][p] - marks[0][p]) * 1e3 / ticks for p in marks[0]}
        plant_ms, router_ms = per_tick.pop("plant"), per_tick.pop("router")
        agent_ms = list(per_tick.values())
        total, ok = plant_ms + router_ms + sum(agent_ms), True
    finally:  # the agents exit on the plant's "done" (at worst 15 s after its exit), or SIGKILL
        grace_end = time.monotonic() + (PLANT_GONE_S + 5.0 if ok else 0.0)
        killed = sum(_reap(p, grace_end) for p in procs[1:])
        router.terminate()
        _reap(router, grace_end + 5.0)
    cpu = {"plant": plant_ms, "router": router_ms, "agent_median": statistics.median(agent_ms),
           "agent_max": max(agent_ms), "agents_sum": sum(agent_ms), "total": total}  # fmt: skip
    return {
        "n": n, "mode": mode, "agents": language, "ticks": ticks, **result, "cpu_ms_per_tick": cpu,
        "cpu_bound_ms": total / (os.cpu_count() or 1),
        "agent_exit_codes": [a.returncode for a in agents],
        "killed": killed,  # children still alive after the run (0 expected)
        "pids": [p.pid for p in procs],
    }  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 3, 10, 30, 50])
    ap.add_argument("--ticks", type=int, default=200, help="counted ticks (after 20 warm-up)")
    ap.add_argument("--mode", choices=("peer", "client"), default="peer")
    ap.add_argument(
        "--agents", choices=AGENTS, nargs="+", default=["python"],
        help="the echo agents' language; several: each N once with each, back to back",
    )  # fmt: skip
    ap.add_argument("--json", type=Path)
    ap.add_argument("--role", choices=("plant", "agent"), help=argparse.SUPPRESS)
    for opt, typ in (("--connect", str), ("--run-id", str), ("--n", int), ("--uav", int)):
        ap.add_argument(opt, type=typ, help=argparse.SUPPRESS)
    ap.add_argument("--warmup", type=int, default=WARMUP, help=argparse.SUPPRESS)
    ap.add_argument("--timeout-s", type=float, default=300.0, help="per N (default 300)")
    a = ap.parse_args()
    if a.role == "plant":
        return echo_plant(a)
    if a.role == "agent":
        return echo_agent(a)
    rows = []
    for n in a.sizes:
        for language in a.agents:
            try:
                rows.append(run_floor(n, a.ticks, a.mode, timeout_s=a.timeout_s, language=language))
            except (TimeoutError, RuntimeError) as exc:  # the children are gone; the next runs
                print(f"transport floor: {exc}", file=sys.stderr)
                rows.append({"n": n, "mode": a.mode, "agents": language, "error": str(exc)})
    print(
        f"transport floor, {a.mode} mode, {a.ticks} ticks, {os.cpu_count()} CPUs; tick p50 and p99,"
    )
    print("CPU per tick of plant, router, agent (median), all; CPU bound = all / CPUs [ms]")
    print("      N  agents     p50     p99  misses   plant  router   agent     all   bound")
    for r in rows:
        if "error" in r:
            print(f"{r['n']:>7} {r['agents']:>7} {r['error']}")
            continue
        c = r["cpu_ms_per_tick"]
        cpu = (c["plant"], c["router"], c["agent_median"], c["total"], r["cpu_bound_ms"])
        print(
            f"{r['n']:>7} {r['agents']:>7} {r['tick_p50_ms']:>7.2f} {r['tick_p99_ms']:>7.2f} "
            f"{r['misses']:>7} " + " ".join(f"{x:>7.2f}" for x in cpu)
        )
    if a.json:
        out = {"sizes": rows, "mode": a.mode, "ticks": a.ticks, "cpus": os.cpu_count()}
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
