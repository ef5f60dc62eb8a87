"""swarm.sweeps / ``swarm sweep``: grid expansion, the table, resume, seed independence, errors."""

from __future__ import annotations

import math
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

import swarm
from swarm.config.scenario import ConfigError
from swarm.sweeps import expand, is_timing, parse_grid, parse_seeds, roles_of, seed_dependent
from swarm.sweeps._table import rows_of

pytestmark = pytest.mark.sweep

SHORT = {"scenario.duration_s": 20}
DROP = "drop:state:p=0.2"


# ---------------------------------------------------------------- grid and seeds
def test_seeds_are_a_half_open_range():
    assert parse_seeds("0:200") == list(range(200))
    assert parse_seeds("7:9") == [7, 8]
    assert parse_seeds("5") == [5]
    assert parse_seeds(range(3)) == [0, 1, 2]
    assert parse_seeds(None) is None


@pytest.mark.parametrize("bad", ["5:2", "3:3", "a:b", "-1:4", "1:2:3", "", f"0:{2**63 + 1}"])
def test_bad_seed_ranges_are_one_line_errors(bad):
    with pytest.raises(ConfigError, match=r"--seeds .*expected A:B") as exc:
        parse_seeds(bad)
    assert "\n" not in str(exc.value)


def test_a_seed_range_is_bounded():
    with pytest.raises(ConfigError, match="2000000 seeds; at most 1000000"):
        parse_seeds("0:2000000")


def test_grid_expands_to_the_product_first_axis_outermost_seeds_innermost():
    axes = parse_grid(["fleet.count=3,5", "fault=drop:state:p=0,0.1,0.2"])
    jobs, fixed = expand(
        "paper-disturbed", seeds=[0, 1], axes=axes, overrides=["scenario.duration_s=5"]
    )
    got = [(j.params["fleet.count"], j.params["drop:state:p"], j.params["seed"]) for j in jobs]
    want = [
        (3, 0.0, 0), (3, 0.0, 1), (3, 0.1, 0), (3, 0.1, 1), (3, 0.2, 0), (3, 0.2, 1),
        (5, 0.0, 0), (5, 0.0, 1), (5, 0.1, 0), (5, 0.1, 1), (5, 0.2, 0), (5, 0.2, 1),
    ]  # fmt: skip
    assert got == want and fixed == 0
    j = jobs[9]  # fleet.count 5, p = 0.1, seed 1
    assert j.scenario.fleet.count == 5 and j.scenario.scenario.seed == 1
    assert j.scenario.scenario.duration_s == 5
    assert [r.text for r in j.rules] == ["drop:state:p=0.1"] and j.params[
        "faults"
    ] == "drop:state:p=0.1"
    assert len({j.run_id for j in jobs}) == 12  # every run its own id


def test_grid_values_split_outside_brackets_and_a_rule_sweeps_several_parameters():
    (q,) = parse_grid(["mpc.q_weights=[1.0, 1.0, 1.0],[5.0, 5.0, 5.0]"])
    assert q.overrides == (("mpc.q_weights=[1.0, 1.0, 1.0]",), ("mpc.q_weights=[5.0, 5.0, 5.0]",))
    (b,) = parse_grid(["fault=burst:state:p_bad=0.05,0.1,p_good=0.3,0.5,loss_bad=0.9"])
    assert b.columns == ("burst:state:p_bad", "burst:state:p_good")
    assert b.values == ((0.05, 0.3), (0.05, 0.5), (0.1, 0.3), (0.1, 0.5))
    assert [r for (r,) in b.rules] == [
        "burst:state:p_bad=0.05,p_good=0.3,loss_bad=0.9",
        "burst:state:p_bad=0.05,p_good=0.5,loss_bad=0.9",
        "burst:state:p_bad=0.1,p_good=0.3,loss_bad=0.9",
        "burst:state:p_bad=0.1,p_good=0.5,loss_bad=0.9",
    ]
    (m,) = parse_grid({"observer.enabled": [True, False]})
    assert m.overrides == (("observer.enabled=true",), ("observer.enabled=false",))


@pytest.mark.parametrize(
    "item, match",
    [
        ("fleet.count", "expected KEY=V1,V2"),
        ("count=3,4", "not a dotted scenario key"),
        ("scenario.seed=1,2", "--seeds"),
        ("fleet.count=3,,4", "empty value"),
        ("fault=drop:state:p=0,2", r"p='2': a number in \[0, 1\]"),
        ("fault=bogus:state:p=0,1", "unknown kind"),
        ("fault=drop:state:0.1,p=0.2", "neither NAME=VALUE"),
    ],
)
def test_bad_grid_items_name_the_problem(item, match):
    with pytest.raises(ConfigError, match=match):
        parse_grid([item])


def test_a_bad_grid_value_names_the_scenario_field():
    with pytest.raises(ConfigError, match=r"fleet.count: got 0; allowed range \[1, 10000\]"):
        expand("paper", axes=parse_grid(["fleet.count=3,0"]))
    with pytest.raises(ConfigError, match=r"fleet\.cnt: unknown key"):
        expand("paper", axes=parse_grid(["fleet.cnt=3"]))


# ---------------------------------------------------------------- seed independence
def test_which_runs_depend_on_the_seed():
    from swarm.faults.injector import parse_rule

    sc = swarm.load_scenario("paper-disturbed")  # a sinusoid: a function of t only
    assert not seed_dependent(sc, [])
    assert seed_dependent(sc, [parse_rule(DROP)])
    assert not seed_dependent(sc, [parse_rule(DROP + ",seed=4")])  # a stream of its own
    assert seed_dependent(swarm.load_scenario("paper", {"disturbance.model": "random"}), [])
    table = swarm.load_scenario("paper", ['faults.rules=["drop:state:p=0.1"]'])
    assert seed_dependent(table, [])  # the scenario's own rule draws from scenario.seed
    fixed = swarm.load_scenario("paper", ['faults.rules=["drop:state:p=0.1"]', "faults.seed=3"])
    assert not seed_dependent(fixed, [parse_rule(DROP)])  # [faults] seed = 3 seeds them all


def test_a_seed_sweep_of_a_deterministic_scenario_runs_once_per_grid_point():
    axes = parse_grid(["fleet.count=3,4", "disturbance.model=sinusoid,random"])
    jobs, fixed = expand("paper-disturbed", seeds=list(range(50)), axes=axes)
    per_point = [sum(j.point == p for j in jobs) for p in range(4)]
    assert per_point == [1, 50, 1, 50] and fixed == 2
    res = swarm.sweep(
        "paper-disturbed", seeds="0:30", overrides={"scenario.duration_s": 5}, workers=1
    )
    assert (res.runs, res.executed, res.seed_independent) == (1, 1, 1)
    assert "does not depend on the seed" in res.notes[0] and "instead of 30" in res.notes[0]


# ---------------------------------------------------------------- the table
def test_every_summary_key_becomes_a_column_generically():
    """Keys the summary may gain (per UAV, per run, a list per UAV or per link) flow in."""
    summary = {
        "scenario": "s", "solver": "dnn", "ticks": 4, "new_run_metric": 2.5,
        "nested": {"a": 1, "b": {"c": 2.0}, "detail": [{"x": 1}]},
        "per_uav_list": [1.0, 2.0, 3.0], "per_link_list": [0.5, 0.7], "other_list": [1, 2, 3, 4, 5],
        "uavs": [{"id": 1, "rms_error_m": 0.1, "new_uav_metric": 9},
                 {"id": 2, "rms_error_m": 0.2, "new_uav_metric": 8},
                 {"id": 3, "rms_error_m": 0.3, "new_uav_metric": 7}],
    }  # fmt: skip
    params = {"scenario": "s", "seed": 1, "faults": "", "solver": "dnn"}
    rows, roles = rows_of(params, "abc", summary)
    assert [r["uav_id"] for r in rows] == [1, 2, 3] and [r["uav_index"] for r in rows] == [0, 1, 2]
    assert [r["new_uav_metric"] for r in rows] == [9, 8, 7]
    assert [r["per_uav_list"] for r in rows] == [1.0, 2.0, 3.0]
    assert [r["per_link_list"] for r in rows] == [None, 0.5, 0.7]  # on the downstream UAV
    assert all(r["new_run_metric"] == 2.5 and r["nested.b.c"] == 2.0 for r in rows)
    assert "other_list" not in rows[0] and "nested.detail" not in rows[0]
    assert rows[0]["scenario"] == "s" and "run.scenario" not in rows[0]  # no duplicate
    assert set(roles["per_run"]) == {"ticks", "new_run_metric", "nested.a", "nested.b.c"}
    assert roles["per_uav"] == ["rms_error_m", "new_uav_metric", "per_uav_list", "per_link_list"]


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    res = swarm.sweep("paper-disturbed", seeds="0:2", grid={"fleet.count": [3, 4]}, faults=[DROP],
                      overrides=SHORT, workers=1, out=out)  # fmt: skip
    return out, res


def test_the_table_has_one_row_per_run_and_uav(small_sweep):
    out, res = small_sweep
    assert (res.runs, res.executed, res.skipped, res.failed) == (4, 4, 0, [])
    table = pq.read_table(out / "runs.parquet")  # opened in one line
    assert table.num_rows == 2 * 3 + 2 * 4
    assert table.equals(res.table)
    cols = set(table.column_names)
    assert {
        "run_id",
        "scenario",
        "seed",
        "fleet.count",
        "faults",
        "solver",
        "uav_index",
        "uav_id",
    } <= cols
    assert {"rms_error_second_half_m", "min_separation_m", "faults.injected.dropped"} <= cols
    roles = roles_of(table)
    assert "rms_error_m" in roles["per_uav"] and "min_separation_m" in roles["per_run"]
    assert sorted({(r["fleet.count"], r["seed"]) for r in table.to_pylist()}) == [
        (3, 0), (3, 1), (4, 0), (4, 1)
    ]  # fmt: skip
    assert {p.name for p in res.figures} >= {"error_distribution.png", "error_along_chain.png",
                                             "error_vs_fleet.count.png"}  # fmt: skip
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in res.figures)
    text = res.format()
    assert "fleet.count=3" in text and "rms_error_second_half_m" in text


@pytest.mark.parametrize("count, seed", [(4, 1), (3, 0)])
def test_the_table_holds_what_simulate_gives_for_the_same_parameters(small_sweep, count, seed):
    _, res = small_sweep
    sc = swarm.load_scenario(
        "paper-disturbed", {**SHORT, "fleet.count": count, "scenario.seed": seed}
    )
    want = swarm.simulate(sc, faults=[DROP]).summary()
    rows = [r for r in res.table.to_pylist() if r["fleet.count"] == count and r["seed"] == seed]
    assert [r["uav_id"] for r in rows] == [u["id"] for u in want["uavs"]]
    for row, u in zip(rows, want["uavs"], strict=True):
        for key, value in u.items():
            if key != "id" and not is_timing(key):
                assert row[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
        assert row["min_separation_m"] == pytest.approx(want["min_separation_m"], rel=1e-9)
        assert row["faults.injected.dropped"] == want["faults"]["injected"]["dropped"]
        assert row["ticks"] == want["ticks"] == 40
    for key, value in want.items():  # every run-level field, whatever the summary holds
        if isinstance(value, float | int) and not is_timing(key):
            assert [r[key] for r in rows] == pytest.approx([value] * count, nan_ok=True), key
        elif isinstance(value, list) and len(value) == count - 1 and key != "uavs":
            assert [r[key] for r in rows[1:]] == pytest.approx(value, nan_ok=True), key
            assert rows[0][key] is None  # a per-link list: nothing on the leader's row


def test_a_rerun_skips_every_run_and_a_larger_one_runs_only_the_new(small_sweep):
    out, res = small_sweep
    kw = {"grid": {"fleet.count": [3, 4]}, "faults": [DROP], "overrides": SHORT, "workers": 1}
    again = swarm.sweep("paper-disturbed", seeds="0:2", out=out, figures=False, **kw)
    assert (again.executed, again.skipped) == (0, 4)
    assert again.table.equals(res.table)
    more = swarm.sweep("paper-disturbed", seeds="0:3", out=out, figures=False, **kw)
    assert (more.executed, more.skipped) == (2, 4)
    assert pq.read_table(out / "runs.parquet").num_rows == 3 * 3 + 3 * 4
    old = {r["run_id"]: r for r in res.table.to_pylist()}
    for r in more.table.to_pylist():  # the old rows are kept as they were
        if r["run_id"] in old and r["uav_index"] == old[r["run_id"]]["uav_index"]:
            assert r["rms_error_m"] == old[r["run_id"]]["rms_error_m"]


def test_record_writes_one_mcap_per_run(tmp_path):
    from swarm.recording.reader import read_metadata

    res = swarm.sweep("paper", seeds="0:2", faults=[DROP], overrides={"scenario.duration_s": 5},
                      workers=1, out=tmp_path, record=True, figures=False)  # fmt: skip
    files = sorted((tmp_path / "runs").glob("*.mcap"))
    assert [f.stem for f in files] == sorted(set(res.table.column("run_id").to_pylist()))
    for row in res.table.to_pylist()[::3]:  # each run's file holds that run
        meta = read_metadata(tmp_path / "runs" / f"{row['run_id']}.mcap")["swarm"]
        assert meta["seed"] == str(row["seed"]) and meta["scenario"] == "paper"


def test_sweep_rejects_bad_arguments():
    with pytest.raises(ConfigError, match="--workers"):
        swarm.sweep("paper", workers=0)
    with pytest.raises(ConfigError, match="--cluster 'nowhere'"):
        swarm.sweep("paper", cluster="nowhere")
    with pytest.raises(ConfigError, match="--record: needs an output directory"):
        swarm.sweep("paper", record=True)


# ---------------------------------------------------------------- the command line
def _swarm(*args, cwd):
    return subprocess.run([sys.executable, "-m", "swarm", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=300)  # fmt: skip


@pytest.mark.parametrize(
    "args, match",
    [
        (["--seeds", "5:2"], "--seeds '5:2'"),
        (["--grid", "fleet.count=3,0"], "fleet.count: got 0"),
        (["--grid", "fleet.cnt=3"], "fleet.cnt: unknown key"),
        (["--grid", "fault=drop:state:q=0,1"], "unknown parameter 'q'"),
        (["--fault", "bogus:state"], "unknown kind 'bogus'"),
        (["--workers", "0"], "--workers: expected an integer in [1, 1024]"),
        (["--cluster", "localhost"], "--cluster 'localhost'"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, match):
    done = _swarm("sweep", "paper", *args, cwd=tmp_path)
    assert done.returncode == 2, done.stderr
    # One error line (argparse's own errors come after its usage lines, as for every command)
    errors = [ln for ln in done.stderr.splitlines() if "error:" in ln]
    assert len(errors) == 1 and errors[0].startswith("swarm") and match in errors[0], done.stderr
    assert done.stderr.strip().splitlines()[-1] == errors[0]
    assert "Traceback" not in done.stderr and not list(tmp_path.iterdir())


def test_the_command_runs_on_two_workers_and_resumes(tmp_path):
    args = ["sweep", "paper-disturbed", "--fault", DROP, "--seeds", "0:4", "--workers", "2",
            "--set", "scenario.duration_s=20", "--out", "out"]  # fmt: skip
    done = _swarm(*args, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "4 runs, 4 run now, 0 already in the table" in done.stdout
    table = pq.read_table(tmp_path / "out" / "runs.parquet")
    assert table.num_rows == 12 and sorted(set(table.column("seed").to_pylist())) == [0, 1, 2, 3]
    api = swarm.sweep("paper-disturbed", seeds="0:4", faults=[DROP], overrides=SHORT, workers=1)
    keep = [c for c in table.column_names if not is_timing(c)]
    assert table.select(keep).to_pylist() == api.table.select(keep).to_pylist()
    again = _swarm(*args, cwd=tmp_path)
    assert again.returncode == 0 and "4 runs, 0 run now, 4 already in the table" in again.stdout
    for name in ("error_distribution.png", "error_along_chain.png"):
        assert (tmp_path / "out" / name).stat().st_size > 5000
    assert not math.isnan(table.column("rms_error_m").to_pylist()[0])
