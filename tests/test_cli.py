"""The command line: one-line errors with exit code 2, the summary JSON of `swarm sim`."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from swarm.cli import build_parser


def _swarm(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "swarm.cli", *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
    )


@pytest.mark.parametrize(
    "args, needle",
    [
        (["sim", "no-such"], "scenario: 'no-such' is not a file or a shipped scenario"),
        (
            ["sim", "paper", "--set", "mpc.horizon_predict=0"],
            "mpc.horizon_predict: got 0; allowed range",
        ),
        (["sim", "paper", "--set", "observer.enabled=maybe"], "observer.enabled: got 'maybe'"),
        (["sim", "paper", "--set", "novalue"], "expected KEY=VALUE"),
        (["sim", "paper", "--set", "mpc.typo=1"], "mpc.typo: unknown key"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, needle):
    out = _swarm(*args)
    assert out.returncode == 2
    err = out.stderr.strip()
    assert needle in err
    assert len(err.splitlines()) == 1 and "Traceback" not in err


def test_bad_scenario_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[mpc]\nrho = [1.0, 'x']\n")
    out = _swarm("sim", str(bad))
    assert out.returncode == 2 and "mpc.rho[1]: got 'x'" in out.stderr
    garbage = tmp_path / "garbage.toml"
    garbage.write_bytes(b"\xff\xfe[[[")
    out = _swarm("sim", str(garbage))
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "args",
    [
        ["plant", "paper", "--connect", "garbage"],
        ["agent", "--role", "leader", "--connect", "127.0.0.1:7447"],
        ["router", "--listen", "tcp/"],
        ["record", "--run-id", "r", "--listen", "tcp/127.0.0.1:7447 x"],
    ],
)
def test_a_malformed_endpoint_is_refused_before_zenoh_sees_it(args):
    out = _swarm(*args)
    assert out.returncode == 2
    assert "expected a Zenoh endpoint <protocol>/<address>" in out.stderr
    assert "Json5Err" not in out.stderr and "Traceback" not in out.stderr


def test_endpoints_of_every_form_zenoh_documents_are_accepted():
    for ep in (
        "tcp/127.0.0.1:7447",
        "tcp/[::1]:7447",
        "udp/host-a:7447",
        "unixsock-stream/tmp/zenoh.sock",
        "tls/router.example:7447?iface=eth0#rel=1",
    ):
        args = build_parser().parse_args(["agent", "--role", "leader", "--connect", ep])
        assert args.connect == [ep]


def test_a_malformed_swarm_connect_names_the_variable(monkeypatch):
    from swarm.cli import parse_args

    monkeypatch.setenv("SWARM_CONNECT", "tcp/127.0.0.1:7447,oops")
    with pytest.raises(SystemExit) as exit_info:
        parse_args(["plant", "paper"])
    assert exit_info.value.code == 2
    monkeypatch.setenv("SWARM_CONNECT", "tcp/127.0.0.1:7447,udp/10.0.0.2:7447")
    assert parse_args(["plant", "paper"]).connect == ["tcp/127.0.0.1:7447", "udp/10.0.0.2:7447"]


def test_no_router_is_one_line_without_zenohs_source_locations():
    from swarm.processes.launcher import free_port

    ep = f"tcp/127.0.0.1:{free_port()}"  # nothing listens there
    out = _swarm("agent", "--role", "leader", "--connect", ep, "--join-timeout", "1")
    assert out.returncode == 2
    err = out.stderr.strip().splitlines()[-1]
    assert err.startswith("swarm agent: error: cannot open a Zenoh session") and ep in err
    assert ".rs:" not in err and "waited 1 s: is a Zenoh router" in err


def test_swarm_up_refuses_a_bad_fault_rule_before_starting_a_child():
    out = _swarm("up", "paper", "--fault", "drop:nosuch")
    assert out.returncode == 2
    assert "--fault 'drop:nosuch': unknown target 'nosuch'" in out.stderr
    assert "plant failed" not in out.stderr and "PROGRESS" not in out.stdout


def test_bad_arguments_exit_2():
    out = _swarm("up", "--followers", "-3")
    assert out.returncode == 2 and "--followers" in out.stderr
    out = _swarm("sim", "--solver", "magic")
    assert out.returncode == 2 and "invalid choice" in out.stderr


def test_sim_json_summary(tmp_path):
    js = tmp_path / "s.json"
    out = _swarm("sim", "paper", "--json", str(js), "--out", str(tmp_path / "rec"), "--quiet")
    assert out.returncode == 0, out.stderr
    data = json.loads(js.read_text())
    assert set(data) >= {"scenario", "solver", "ticks", "wall_time_s", "min_separation_m", "uavs"}
    assert data["ticks"] == 400 and len(data["uavs"]) == 3
    keys = {
        "id",
        "rms_error_m",
        "rms_error_second_half_m",
        "final_error_m",
        "max_u_violation",
        "solver_iterations_p50",
        "solver_iterations_p99",
        "solver_iterations_max",
        "solve_time_p50_s",
        "solve_time_p99_s",
    }
    assert all(set(u) >= keys for u in data["uavs"])
    assert all(u["rms_error_second_half_m"] < 0.01 for u in data["uavs"])
    assert "scenario paper" in out.stdout  # the table


def test_every_subcommand_has_help():
    parser = build_parser()
    for cmd in ("sim", "up", "plant", "agent", "router", "record", "replay", "report", "recover"):
        with pytest.raises(SystemExit) as exc:
            parser.parse_args([cmd, "--help"])
        assert exc.value.code == 0


@pytest.mark.parametrize(
    ("argv", "mode"),
    [
        # Secure (the default): every process a client of the router, whose ACL sees it all.
        (["up", "paper"], "client"),
        (["up", "paper", "--secure"], "client"),
        (["up", "paper", "--followers", "49", "--uavs-per-agent", "25"], "client"),
        (["up", "paper", "--mode", "client"], "client"),
        # --insecure: auto by the agent process count.
        (["up", "paper", "--insecure"], "peer"),  # 3 agent processes
        (["up", "paper", "--insecure", "--followers", "18"], "peer"),  # 19
        (["up", "paper", "--insecure", "--followers", "19"], "client"),  # 20: mesh > a hop
        (["up", "paper", "--insecure", "--followers", "49", "--uavs-per-agent", "25"], "peer"),
        (["up", "paper", "--insecure", "--followers", "49", "--mode", "peer"], "peer"),  # explicit
        (["up", "paper", "--insecure", "--mode", "client"], "client"),
    ],
)
def test_swarm_up_picks_the_zenoh_mode_by_process_count(argv, mode):
    import shutil

    from swarm.cli import parse_args
    from swarm.processes.launcher import Launcher

    launcher = Launcher(parse_args(argv))
    try:
        assert launcher.zenoh_mode() == mode
        assert launcher.secure is ("--insecure" not in argv)
    finally:
        shutil.rmtree(launcher.log_dir)


@pytest.mark.parametrize("extra", [[], ["--secure"]])
def test_swarm_up_refuses_peer_mode_unless_insecure(extra):
    out = _swarm("up", "paper", "--mode", "peer", *extra)
    assert out.returncode == 2
    assert out.stderr.strip() == (
        "swarm: error: --mode peer: peer mode bypasses the router's access control; add --insecure"
    )


def test_a_closed_pipe_ends_quietly():
    """`swarm sim paper | head -1`: no traceback when the reader leaves early."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "swarm.cli", "sim", "paper", "--no-record"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    proc.stdout.close()  # the reader leaves before the first line
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) in (0, 141), err
    assert "Traceback" not in err and "BrokenPipe" not in err
