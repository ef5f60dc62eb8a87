"""The ``swarm`` command line: sim, sweep, up, plant, agent, router, record, replay, report,
recover.

Errors in user input (scenario files, ``--set`` values, arguments) print one line
``swarm: error: ...`` and exit with code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path

from swarm import __version__
from swarm.config.scenario import SOLVER_KINDS, ConfigError
from swarm.runtime.cpu_latency import MAX_US

EXIT_USAGE = 2


def _env(name: str, default: str | None = None) -> str | None:
    value = os.environ.get(name)
    return value if value not in (None, "") else default


def _env_list(name: str) -> list[str]:
    value = _env(name)
    return [v.strip() for v in value.split(",") if v.strip()] if value else []


# Zenoh's endpoint form: <protocol>/<address>[?<metadata>][#<config>]. Only the form is checked
# here (Zenoh knows its protocols); without it a typo met a page of Zenoh's JSON5 parser.
_ENDPOINT = re.compile(r"[A-Za-z][A-Za-z0-9+.-]*/[^?#\s]+(\?[^#\s]*)?(#\S*)?")


def endpoint(text: str) -> str:
    """An argparse type: a Zenoh endpoint such as ``tcp/127.0.0.1:7447``."""
    if not _ENDPOINT.fullmatch(text):
        raise argparse.ArgumentTypeError(
            f"expected a Zenoh endpoint <protocol>/<address>, e.g. tcp/127.0.0.1:7447, got {text!r}"
        )
    return text


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def _count(lo: int, hi: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected an integer in [{lo}, {hi}], got {text!r}"
            ) from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer in [{lo}, {hi}], got {value}")
        return value

    return parse


def _add_scenario(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "scenario",
        nargs="?",
        default=_env("SWARM_SCENARIO", "paper"),
        help="shipped scenario name (paper, paper-disturbed, paper-constant, figure-eight, "
        "line-gust, waypoints) or a .toml file [env SWARM_SCENARIO, default paper]",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario value with a dotted TOML key, e.g. observer.enabled=false",
    )


def _add_faults(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--fault",
        dest="faults",
        action="append",
        default=[],
        metavar="RULE",
        help="inject a fault, e.g. 'drop:state:p=0.3' (grammar in README 'Fault injection')",
    )


def _add_zenoh(p: argparse.ArgumentParser) -> None:
    p.set_defaults(zenoh_process=True)
    p.add_argument(
        "--connect",
        action="append",
        default=None,  # SWARM_CONNECT when no --connect is given (see main)
        type=endpoint,
        metavar="ENDPOINT",
        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable) "
        "[env SWARM_CONNECT]",
    )
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        type=endpoint,
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on (repeatable)",
    )
    p.add_argument("--zenoh-config", type=Path, metavar="FILE", help="Zenoh JSON5 config file")
    _add_credentials(p)
    p.add_argument(
        "--mode",
        choices=("peer", "client"),
        default=_env("SWARM_ZENOH_MODE", "peer"),
        help="Zenoh mode: peer (direct links, discovered through the router) or client (all "
        "traffic through the router) [env SWARM_ZENOH_MODE, default peer]",
    )
    p.add_argument(
        "--run-id",
        default=_env("SWARM_RUN_ID", "default"),
        help="run id scoping every key expression [env SWARM_RUN_ID, default 'default']",
    )


def _add_credentials(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--credentials",
        type=Path,
        metavar="DIR",
        help="a set from `swarm credentials init`: TLS with this role's certificate, as a Zenoh "
        "client of the router (docs/security.md); instead of --zenoh-config",
    )
    p.add_argument(
        "--credentials-role",
        metavar="ROLE",
        help="the role in DIR (default: plant, recorder, router; an agent: uav-<--id>, the "
        "leader uav-1; an agent with --uavs M: a group role uavs-I-J, as swarm up issues)",
    )


def _add_cpu_latency(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--cpu-latency-us",
        type=_count(0, MAX_US),
        default=_env("SWARM_CPU_LATENCY_US"),  # a string default goes through ``type`` too
        metavar="US",
        help="hold a Linux PM QoS request that no core idles deeper than this to wake "
        "(/dev/cpu_dma_latency, needs root; 0: idle cores poll): shorter lockstep ticks for "
        "idle power (README 'Measured performance') [env SWARM_CPU_LATENCY_US, default none]",
    )


def _add_timebase(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--realtime",
        action="store_true",
        default=_env("SWARM_REALTIME", "0") == "1",
        help="tick on the wall clock instead of lockstep [env SWARM_REALTIME=1]",
    )
    p.add_argument(
        "--speed",
        type=_positive_float,
        default=float(_env("SWARM_SPEED", "1.0")),
        help="real-time speed-up factor (with --realtime) [env SWARM_SPEED, default 1]",
    )


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser of every subcommand (also used to check docker-compose.yml)."""
    parser = argparse.ArgumentParser(
        prog="swarm",
        description="Leader-follower UAV chain under MPC solved by a dynamic neural network.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("sim", help="run a scenario in process (no network)")
    _add_scenario(p)
    p.add_argument("--solver", choices=SOLVER_KINDS, help="QP solver (default: scenario's)")
    p.add_argument("--json", type=Path, metavar="PATH", help="write the summary as JSON")
    p.add_argument("--out", type=Path, default=Path("recordings"), help="output directory")
    p.add_argument("--no-record", action="store_true", help="write no trajectory or MCAP files")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    _add_faults(p)

    p = sub.add_parser(
        "sweep",
        help="Monte-Carlo sweep: many in-process runs over seeds, grid values and faults",
        description="Run SCENARIO for every seed and grid point, in worker processes (or on "
        "a Dask cluster), into one table DIR/runs.parquet (one row per run x UAV) and "
        "figures DIR/*.png. A re-run with the same DIR skips the runs already in the table.",
    )
    _add_scenario(p)
    p.add_argument("--seeds", metavar="A:B", help="seeds A..B-1 (default: the scenario's seed)")
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="a grid axis: a scenario key and its values (fleet.count=3,5,10), or a fault "
        "rule whose parameter takes each value ('fault=drop:state:p=0,0.1,0.2'); repeatable, "
        "the runs are the product",
    )
    _add_faults(p)
    p.add_argument("--solver", choices=SOLVER_KINDS, help="QP solver (default: scenario's)")
    p.add_argument(
        "--workers",
        type=_count(1, 1024),
        default=None,
        metavar="N",
        help="local worker processes (default: the number of CPUs; 1: in this process)",
    )
    p.add_argument(
        "--cluster",
        default=None,
        metavar="ADDRESS",
        help="a Dask scheduler, e.g. tcp://HOST:8786 (pip install 'swarm[cluster]') "
        "[env DASK_SCHEDULER_ADDRESS]",
    )
    p.add_argument(
        "--out", type=Path, default=None, metavar="DIR", help="output directory "
        "(default sweeps/<scenario>)",
    )  # fmt: skip
    p.add_argument("--record", action="store_true", help="write each run's DIR/runs/<id>.mcap")

    p = sub.add_parser("up", help="run router, plant, agents and recorder as local processes")
    _add_scenario(p)
    p.add_argument(
        "--followers",
        type=_count(0, 500),
        default=None,
        help="number of followers (default: the scenario's fleet.count - 1)",
    )
    p.add_argument(
        "--uavs-per-agent",
        type=_count(1, 1000),
        default=1,
        metavar="M",
        help="UAVs per agent process (default 1, the architecture; more: fewer processes for a "
        "many-UAV simulation on one machine, see README 'Scaling')",
    )
    _add_timebase(p)
    p.add_argument("--solver", choices=SOLVER_KINDS, help="QP solver (default: scenario's)")
    p.add_argument("--json", type=Path, metavar="PATH", help="write the summary as JSON")
    p.add_argument("--out", type=Path, default=Path("recordings"), help="recording directory")
    p.add_argument("--no-record", action="store_true", help="start no recorder")
    p.add_argument("--viewer", action="store_true", help="stream live to a Rerun viewer")
    p.add_argument(
        "--chaos",
        action="append",
        default=[],
        metavar="ACTION",
        help="process fault, e.g. 'kill:3@60' or 'kill:3@60+restart:5' or 'stop:2@40-50' or "
        "'router@80'",
    )
    p.add_argument(
        "--port", type=_count(0, 65535), default=0, help="router TCP port (0: pick a free one)"
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--secure",
        dest="secure",
        action="store_true",
        default=None,
        help="TLS with a certificate per process and the router's access control, from a "
        "credential set made for this run (docs/security.md); every process a Zenoh client "
        "(the default)",
    )
    g.add_argument(
        "--insecure",
        dest="secure",
        action="store_false",
        help="plain TCP, no authentication (needed for --mode peer; see docs/security.md)",
    )
    p.add_argument(
        "--mode",
        choices=("auto", "peer", "client"),
        default="auto",
        help="Zenoh mode of every process: peer (direct links; needs --insecure), client (all "
        "through the router) or auto (default: client; with --insecure peer below 20 agent "
        "processes, client from 20 on: the full mesh costs CPU and memory)",
    )
    p.add_argument(
        "--timeout", type=_positive_float, default=600.0, help="give up after this many seconds"
    )
    _add_cpu_latency(p)
    _add_faults(p)

    p = sub.add_parser("plant", help="the plant process: true states, disturbances, clock")
    _add_scenario(p)
    _add_zenoh(p)
    _add_timebase(p)
    p.add_argument(
        "--min-agents",
        type=_count(1, 10000),
        default=int(_env("SWARM_MIN_AGENTS", "0") or 0) or None,
        help="start when this many agents joined [env SWARM_MIN_AGENTS, default fleet.count]",
    )
    p.add_argument(
        "--join-timeout", type=_positive_float, default=120.0, help="seconds to wait for agents"
    )
    p.add_argument(
        "--deadline-ms", type=_positive_float, default=2000.0, help="lockstep command deadline"
    )
    p.add_argument(
        "--command-timeout",
        type=_positive_float,
        default=2.0,
        help="seconds of missing commands after which a UAV gets a safe command (its last turn "
        "rate held, slowing to faults.loiter_mps: an orbit)",
    )
    p.add_argument(
        "--departure-grace",
        type=_positive_float,
        default=3.0,
        help="seconds a UAV's liveliness token must stay gone before it counts as departed",
    )
    p.add_argument(
        "--max-uavs",
        type=_count(1, 100_000),
        default=None,
        help="UAVs the chain holds at once (default 1000, or the run's size if larger; before "
        "the start: the agents the run starts with); further joins get 'chain full'",
    )
    p.add_argument(
        "--max-uav-id",
        type=_count(2, 2**32 - 1),
        default=None,
        help="largest UAV id a join may ask for or get (default 100000, above --max-uavs)",
    )
    p.add_argument(
        "--join-rate",
        type=_positive_float,
        default=50.0,
        help="joins per second accepted on average (default 50; more get 'rate limited')",
    )
    p.add_argument(
        "--join-burst", type=_count(1, 100_000), default=100, help="joins at once (default 100)"
    )
    p.add_argument(
        "--join-token-timeout",
        type=_positive_float,
        default=30.0,
        help="seconds a joined agent has to show its liveliness token before its join is "
        "forgotten (default 30)",
    )
    p.add_argument("--json", type=Path, metavar="PATH", help="write the summary as JSON")
    p.add_argument(
        "--trajectory",
        type=Path,
        metavar="PATH",
        help="write true states to .npz (keeps every tick's poses: memory grows with the run)",
    )
    p.add_argument("--progress", action="store_true", help="print PROGRESS lines (for swarm up)")
    _add_cpu_latency(p)
    _add_faults(p)

    p = sub.add_parser("agent", help="one UAV's controller process")
    p.add_argument("--role", choices=("leader", "follower"), default=_env("SWARM_ROLE", "follower"))
    p.add_argument("--id", type=_count(0, 100000), default=0, help="requested UAV id (0: any)")
    p.add_argument("--name", default="", help="agent name for logs")
    p.add_argument(
        "--uavs",
        type=_count(1, 1000),
        default=1,
        help="UAVs this process flies (default 1; more: each joins at the tail in turn, all on "
        "one session, for many-UAV simulations on one machine)",
    )
    p.add_argument("--solver", choices=SOLVER_KINDS, help="QP solver (default: scenario's)")
    p.add_argument(
        "--join-timeout", type=_positive_float, default=120.0, help="seconds to find the plant"
    )
    _add_cpu_latency(p)
    _add_zenoh(p)
    _add_faults(p)

    p = sub.add_parser("router", help="a Zenoh router")
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        type=endpoint,
        metavar="ENDPOINT",
        help="endpoint to listen on (default tcp/0.0.0.0:7447)",
    )
    p.add_argument("--zenoh-config", type=Path, metavar="FILE", help="Zenoh JSON5 config file")
    _add_credentials(p)

    p = sub.add_parser("record", help="record a run to MCAP (and stream to Rerun)")
    _add_zenoh(p)
    p.add_argument(
        "--out", type=Path, default=Path(_env("SWARM_OUT", "recordings")), help="output directory"
    )
    p.add_argument(
        "--rerun-url", default=_env("SWARM_RERUN_URL"), help="stream to this Rerun viewer"
    )
    p.add_argument("--viewer", action="store_true", help="spawn a Rerun viewer and stream to it")

    p = sub.add_parser("replay", help="replay an MCAP recording in Rerun")
    p.add_argument("file", type=Path)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--save", type=Path, metavar="OUT.rrd", help="write an .rrd file")
    g.add_argument("--serve-web", action="store_true", help="serve the web viewer")
    g.add_argument("--connect", metavar="URL", help="send to a running viewer")

    p = sub.add_parser("report", help="figures (paper Figs 6-11) and metrics from a recording")
    p.add_argument("file", type=Path)
    p.add_argument("--out", type=Path, default=Path("report"), help="output directory")

    p = sub.add_parser(
        "kernels",
        help="the numeric kernels compiled ahead of time (agents run in ~70 MB instead of 180)",
        description="Compile the kernels ahead of time (numba pycc, needs a C compiler), or "
        "show which kernels this install runs. SWARM_KERNELS=auto|jit|aot selects (default "
        "auto: the compiled module when built, else numba's JIT); SWARM_KERNELS_DIR is where "
        "the module lives (default ~/.cache/swarm). `swarm up` and `swarm sim` build it when "
        "missing.",
    )
    p.add_argument("action", choices=("build", "status"), help="build the module, or show")

    from swarm.security.roles import add_parser as add_credentials_parser

    add_credentials_parser(sub)

    p = sub.add_parser("recover", help="restore a complete MCAP file from a truncated one")
    p.add_argument("file", type=Path)
    p.add_argument("--out", type=Path, help="output file (default FILE with .recovered.mcap)")
    return parser


def _write_json(path: Path | None, data: dict) -> None:
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=2, allow_nan=True) + "\n")


def cmd_sim(args: argparse.Namespace) -> int:
    from swarm import api, config
    from swarm.faults.injector import parse_rules
    from swarm.model.metrics import format_table

    sc = config.load(args.scenario, args.overrides)
    rules = parse_rules(args.faults)  # the grammar is checked before anything runs
    # swarm.simulate's own dispatch (faulted or not); main() settled the kernels
    res = api.dispatch(sc, args.solver, rules, progress=not args.quiet)
    print(format_table(res.metrics))
    if res.faults is not None:
        print(res.faults.format())
    _write_json(args.json, res.summary())  # the same dict as swarm.simulate(...).summary()
    if not args.no_record:
        from swarm.recording.outputs import write_outputs

        for path in write_outputs(res, args.out):
            print(f"wrote {path}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from swarm import api, config

    sc = config.load(args.scenario, args.overrides)
    out = args.out or Path("sweeps") / re.sub(r"[^A-Za-z0-9_.-]", "_", sc.scenario.name)
    res = api.sweep(sc, seeds=args.seeds, grid=args.grid, faults=args.faults,
                    solver=args.solver, workers=args.workers, cluster=args.cluster, out=out,
                    record=args.record, progress=True)  # fmt: skip
    print(
        f"sweep: {res.runs} runs, {res.executed} run now, {res.skipped} already in the table, "
        f"{len(res.failed)} failed; {res.table.num_rows} rows; {res.wall_time_s:.1f} s"
    )
    print(res.format())
    for path in [res.path, *res.figures]:
        print(f"wrote {path}")
    for run_id, error in res.failed[:5]:
        print(f"swarm: run {run_id} failed: {error}", file=sys.stderr)
    return 1 if res.failed else 0


def cmd_kernels(args: argparse.Namespace) -> int:
    from swarm.runtime import jit

    path = jit.module_path()
    if args.action == "build":  # always builds: a remembered failure is retried
        try:
            print(jit.build_in_subprocess())
        except jit.KernelError as exc:
            print(f"swarm: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
        return 0
    built = "built" if path.exists() else "not built"
    failed = None if path.exists() else jit.failed_build()
    if failed is not None:
        built += f"; its last build failed: {failed}; retry with `swarm kernels build`"
    print(f"SWARM_KERNELS={jit.mode()}; module {path} ({built})")
    try:
        runs = jit.active_mode()
    except jit.KernelError as exc:  # SWARM_KERNELS=aot without the module
        runs = f"nothing: {exc}"
    print(f"this install runs: {runs}")
    return 0


COMMANDS = {
    "sim": cmd_sim,
    "sweep": cmd_sweep,
    "kernels": cmd_kernels,
    "up": "swarm.processes.launcher:main",
    "plant": "swarm.plant.plant:main",
    "agent": "swarm.agents.agent:main",
    "router": "swarm.processes.router:main",
    "record": "swarm.processes.recorder:main",
    "replay": "swarm.viz.replay:main",
    "report": "swarm.viz.report:main",
    "recover": "swarm.recording.recover:recover_main",
    "credentials": "swarm.security.credentials:main",
}


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    """Parse a command line, environment defaults applied (also used to check compose files)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "zenoh_process", False) and args.connect is None:
        args.connect = _env_list("SWARM_CONNECT")  # --connect replaces it, never adds to it
        for value in args.connect:
            try:
                endpoint(value)
            except argparse.ArgumentTypeError as exc:
                parser.error(f"environment SWARM_CONNECT: {exc}")
    return args


# Zenoh's runtime per process (an environment value wins): RX_WORKERS receive workers of its own,
# so a peer cut off the network cannot freeze it (docs/design.md#zenoh-runtime-and-receive-workers).
RX_WORKERS = 16
_RX = f"rx: (worker_threads: {RX_WORKERS})"
# Plant and agents: the other stages on the one application worker.
_ONE_WORKER = (
    f"(app: (worker_threads: 1), {_RX}, "
    "tx: (handover: app), net: (handover: app), acc: (handover: app))"
)
_ZENOH_DEFAULT = f"({_RX})"  # router and recorder: Zenoh's default otherwise
ZENOH_RUNTIMES = {
    "plant": _ONE_WORKER,
    "agent": _ONE_WORKER,
    "router": _ZENOH_DEFAULT,
    "record": _ZENOH_DEFAULT,
}


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    if args.command in ZENOH_RUNTIMES:
        os.environ.setdefault("ZENOH_RUNTIME", ZENOH_RUNTIMES[args.command])
    handler = COMMANDS[args.command]
    if getattr(args, "credentials", None) is not None:
        from swarm.security.roles import CredentialError, apply_credentials

        try:
            apply_credentials(args, args.command)  # --zenoh-config: the role's, client mode
        except CredentialError as exc:
            print(f"swarm: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
    from swarm.runtime import jit

    if args.command == "sim":  # a bad scenario (one too large for memory) before a kernel build
        from swarm import config

        try:
            config.load(args.scenario, args.overrides)
        except ConfigError as exc:
            print(f"swarm: error: {exc}", file=sys.stderr)
            return EXIT_USAGE
    try:
        jit.mode()  # SWARM_KERNELS validated
        if args.command in ("sim", "sweep", "up"):  # before any kernel import, here or a child
            jit.ensure_built()
    except jit.KernelError as exc:  # one line, the cause named: never a traceback
        print(f"swarm: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:  # during a build: the build process is gone, nothing remembered
        return 130
    if isinstance(handler, str):
        import importlib

        module, func = handler.split(":")
        handler = getattr(importlib.import_module(module), func)
    try:
        code = int(handler(args) or 0)
        sys.stdout.flush()  # a reader gone from the pipe shows here, not at the exit
        return code
    except ConfigError as exc:
        print(f"swarm: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # `swarm sim paper | head -1`: the reader left, as for any filter
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no flush error at exit
        return 141


if __name__ == "__main__":
    sys.exit(main())
