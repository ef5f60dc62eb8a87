"""The public API of ``import swarm``: the same results as the command line, a light import,
an exact ``__all__``, and errors that name the field."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest

import swarm

# The names the module docstring documents (its "Public names" section), and only those.
PUBLIC = {
    "ConfigError",
    "QPResult",
    "QPStatus",
    "Scenario",
    "SimResult",
    "__version__",
    "load_scenario",
    "simulate",
    "solve_qp",
    "sweep",
}
# Wall-clock measurements: they differ between any two runs (checked to vary, below).
TIMINGS = {"wall_time_s", "solve_time_p50_s", "solve_time_p99_s"}
HEAVY = ("numba", "zenoh", "rerun", "mcap", "mcap_protobuf", "matplotlib")


def _python(code: str, timeout: float = 300) -> subprocess.CompletedProcess:
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return done


def _api_summary(expr: str) -> dict:
    code = f"import json, swarm\nr = {expr}\nprint('SUMMARY ' + json.dumps(r.summary()))"
    out = _python(code).stdout
    return json.loads(out.split("SUMMARY ", 1)[1])


def _cli_summary(tmp_path, *args: str) -> dict:
    path = tmp_path / "summary.json"
    done = subprocess.run(
        [sys.executable, "-m", "swarm", "sim", *args, "--json", str(path), "--no-record",
         "--quiet"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    assert not (tmp_path / "recordings").exists()  # --no-record
    return json.loads(path.read_text())


def _differences(a, b, path: str = "") -> list[str]:
    """Where two summaries differ, the timings aside (which must be numbers on both sides)."""
    if isinstance(a, dict) and isinstance(b, dict):
        if set(a) != set(b):
            return [f"{path}: keys {sorted(set(a) ^ set(b))}"]
        out = []
        for key in a:
            if key in TIMINGS:
                if not all(isinstance(v, float) and v >= 0 for v in (a[key], b[key])):
                    out.append(f"{path}.{key}: {a[key]!r} vs {b[key]!r}")
                continue
            out += _differences(a[key], b[key], f"{path}.{key}")
        return out
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{path}: {len(a)} vs {len(b)} items"]
        return [
            d
            for i, (x, y) in enumerate(zip(a, b, strict=True))
            for d in _differences(x, y, f"{path}[{i}]")
        ]
    both_nan = isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)
    if type(a) is not type(b) or (a != b and not both_nan):
        return [f"{path}: {a!r} vs {b!r}"]
    return []


def _timings(summary: dict) -> list[float]:
    return [summary["wall_time_s"]] + [
        u[k] for u in summary["uavs"] for k in ("solve_time_p50_s", "solve_time_p99_s")
    ]


def test_simulate_gives_the_summary_of_swarm_sim(tmp_path):
    api = _api_summary("swarm.simulate(swarm.load_scenario('paper'))")
    cli = _cli_summary(tmp_path, "paper")
    assert _differences(api, cli) == []
    assert "faults" not in api
    assert api["scenario"] == "paper" and api["ticks"] == 400 and len(api["uavs"]) == 3
    # Only the timings are left out of the comparison: they do vary from run to run.
    assert _timings(api) != _timings(cli)


def test_a_faulted_simulate_gives_the_summary_of_swarm_sim_fault(tmp_path):
    rule = "drop:state:p=0.2"
    api = _api_summary(f"swarm.simulate('paper-disturbed', faults=[{rule!r}])")
    cli = _cli_summary(tmp_path, "paper-disturbed", "--fault", rule)
    assert _differences(api, cli) == []
    assert api["faults"]["injected"]["dropped"] > 0
    assert all(i["rules"] == [rule] for i in api["faults"]["injectors"])
    # ... and the comparison sees what a fault changes.
    clean = _cli_summary(tmp_path, "paper-disturbed")
    assert "faults" not in clean
    del api["faults"]
    assert _differences(api, clean)


def test_summary_is_built_from_the_metrics_and_is_a_fresh_dict():
    sc = swarm.load_scenario("paper-disturbed", {"scenario.duration_s": 20.0})
    res = swarm.simulate(sc, faults=["drop:state:p=0.5"])
    s = res.summary()
    assert s == {**res.metrics.to_dict(), "faults": res.faults.to_dict()}
    s["faults"]["injectors"].clear()
    s["uavs"].clear()
    assert res.summary()["faults"]["injectors"] and res.summary()["uavs"]
    assert "faults" not in swarm.simulate(sc).summary()


def test_import_swarm_is_light():
    code = (
        "import sys, json, swarm\n"
        "sc = swarm.load_scenario('paper', {'fleet.count': 4})\n"
        "assert isinstance(sc, swarm.Scenario) and issubclass(swarm.ConfigError, ValueError)\n"
        "from swarm.runtime.jit import KERNEL_MODULES\n"
        "kernels = ['swarm.' + m for m in KERNEL_MODULES]\n"
        f"print(json.dumps([m for m in [*{list(HEAVY)!r}, *kernels] if m in sys.modules]))"
    )  # fmt: skip
    assert json.loads(_python(code).stdout) == []


def test_python_m_swarm_version_is_light_and_prints_the_version():
    done = subprocess.run(
        [sys.executable, "-m", "swarm", "--version"], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0 and done.stdout.strip() == f"swarm {swarm.__version__}"
    assert re.fullmatch(r"\d+\.\d+\.\d+", swarm.__version__)
    code = (
        "import json, runpy, sys\n"
        "sys.argv = ['swarm', '--version']\n"
        "try:\n    runpy.run_module('swarm', run_name='__main__')\n"
        "except SystemExit as exc:\n    assert exc.code == 0\n"
        f"print(json.dumps([m for m in {list(HEAVY)!r} if m in sys.modules]))"
    )
    out = _python(code).stdout
    assert json.loads(out.splitlines()[-1]) == []


def test_all_is_the_documented_list_and_every_name_resolves():
    assert sorted(swarm.__all__) == sorted(PUBLIC) and len(swarm.__all__) == len(PUBLIC)
    section = swarm.__doc__.split("Public names\n------------\n", 1)[1].split("\n\n", 1)[0]
    assert {line.split()[0] for line in section.splitlines()} == PUBLIC
    for name in swarm.__all__:
        assert getattr(swarm, name) is not None, name
    assert set(swarm.__all__) <= set(dir(swarm))
    with pytest.raises(AttributeError, match="no_such_name"):
        swarm.no_such_name  # noqa: B018
    assert swarm.QPStatus.SOLVED.value == 0 and swarm.SimResult.__name__ == "SimResult"
    assert swarm.config.replace is not None  # subpackages on first access


@pytest.mark.parametrize("name", ["load_scenario", "simulate", "solve_qp", "sweep"])
def test_every_function_has_a_numpydoc_docstring(name):
    doc = getattr(swarm, name).__doc__
    for section in ("Parameters", "Returns", "Raises", "Examples"):
        assert f"\n    {section}\n    {'-' * len(section)}\n" in doc, (name, section)


def test_the_documented_shapes_of_simresult_are_its_arrays(tmp_path):
    sc = swarm.load_scenario("paper", {"scenario.duration_s": 5.0})
    res = swarm.simulate(sc, solver="exact")
    k, n = sc.ticks, sc.fleet.count
    doc = swarm.SimResult.__doc__
    documented = re.findall(r"^    (\w+) : \(([^)]*)\)", doc, re.M)
    names = {name for name, _ in documented}
    assert names >= {
        "t_s",
        "pose",
        "ref",
        "err",
        "cmd",
        "applied",
        "u",
        "u_c",
        "d",
        "d_hat",
        "status",
        "iterations",
        "residual",
        "solve_time_s",
        "step_time_s",
        "trace",
    }
    for name, shape in documented:
        if name == "trace":
            assert res.trace is not None and res.trace.ndim == 2
            continue
        want = tuple(eval(dim, {"K": k, "N": n}) for dim in shape.split(",") if dim.strip())
        assert getattr(res, name).shape == want, name
    assert len(res.uav_ids) == n
    saved = np.load(res.save_npz(tmp_path / "run.npz"))
    assert set(saved.files) == {*names, "uav_ids"}
    np.testing.assert_array_equal(saved["pose"], res.pose)


@pytest.mark.parametrize(
    "overrides, field",
    [
        ({"mpc.horizon_predict": 0}, "mpc.horizon_predict: got 0; allowed range"),
        (["mpc.horizon_predict=0"], "mpc.horizon_predict: got 0; allowed range"),
        ({"observer.enabled": "maybe"}, "observer.enabled: got 'maybe'"),
        ({"mpc.typo": 1}, "mpc.typo: unknown key"),
        ({"fleet.count": object()}, "fleet.count: got <object"),
        (["novalue"], "expected KEY=VALUE"),
    ],
)
def test_a_bad_override_raises_config_error_naming_the_field(overrides, field):
    with pytest.raises(swarm.ConfigError) as info:
        swarm.load_scenario("paper", overrides)
    assert field in str(info.value)


def test_overrides_as_a_mapping_or_strings_are_the_same_scenario():
    a = swarm.load_scenario("paper", {"fleet.count": 5, "observer.enabled": False,
                                      "mpc.rho": np.array([2.0, 3.0])})  # fmt: skip
    b = swarm.load_scenario("paper", ["fleet.count=5", "observer.enabled=false",
                                      "mpc.rho=[2.0, 3.0]"])  # fmt: skip
    assert a == b and a.fleet.count == 5 and a.observer.enabled is False
    assert a.mpc.rho == (2.0, 3.0) or list(a.mpc.rho) == [2.0, 3.0]
    assert swarm.load_scenario("paper") == swarm.load_scenario("paper", None)


def test_simulate_refuses_bad_arguments():
    with pytest.raises(ValueError, match="solver must be one of"):
        swarm.simulate("paper", solver="osqp")
    with pytest.raises(TypeError, match="scenario"):
        swarm.simulate(42)
    with pytest.raises(swarm.ConfigError, match="no-such"):
        swarm.simulate("no-such")
    with pytest.raises(swarm.ConfigError):
        swarm.simulate("paper", faults=["explode:everything"])


def test_solve_qp_takes_equality_rows():
    """swarm.solve_qp forwards A x = b: the hand-solved projection of q's minimiser onto the
    plane x1 + x2 + x3 = 1 (P = I, q = 0: x = 1/3 each), with y_eq its multiplier."""
    P, q = np.eye(3), np.zeros(3)
    A, b = np.ones((1, 3)), np.array([1.0])
    for solver in ("dnn", "exact"):
        r = swarm.solve_qp(P, q, A=A, b=b, solver=solver, tol=1e-9)
        assert r.status is swarm.QPStatus.SOLVED
        np.testing.assert_allclose(r.x, [1 / 3] * 3, atol=1e-8)
        # stationarity: P x + q + Aᵀ y_eq = 0, so y_eq = -1/3
        np.testing.assert_allclose(r.y_eq, [-1 / 3], atol=1e-8)
