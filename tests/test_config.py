import math

import pytest

from swarm import config
from swarm.config.scenario import ConfigError

SHIPPED = sorted(p.stem for p in config.SCENARIO_DIR.glob("*.toml"))


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenarios_load(name):
    sc = config.load(name)
    assert sc.scenario.name == name
    assert sc.ticks >= 1


def test_paper_has_every_spec_parameter():
    sc = config.load("paper")
    assert (sc.scenario.duration_s, sc.scenario.dt_s) == (200.0, 0.5)
    assert (sc.mpc.horizon_predict, sc.mpc.horizon_control) == (5, 5)
    assert sc.mpc.q_weights == (5.0, 5.0, 5.0) and sc.mpc.r_weights == (1.0, 1.0)
    assert sc.mpc.rho == (10.0, 10.0)
    assert sc.mpc.u_max == (30.0, math.pi / 4) and sc.mpc.u_min == (-30.0, -math.pi / 4)
    assert sc.mpc.du_max == (5.0, math.pi / 10) and sc.mpc.du_min == (-5.0, -math.pi / 10)
    assert sc.mpc.v1max == (0.5, 0.5) and sc.mpc.v2max == (0.1, 0.1) and sc.mpc.slack_max == 1.0
    assert sc.disturbance.d_max == (0.1, 0.1)
    assert sc.observer.gain == [(1.0, 0.0, 0.0), (0.0, 0.0, 1.0)]
    assert sc.fleet.count == 3 and sc.fleet.initial_poses[0] == (-15.0, -10.0, 0.15)


@pytest.mark.parametrize(
    "text, needle",
    [
        ("[mpc]\nhorizon_predict = 0\n", "mpc.horizon_predict: got 0; allowed range [1, 100]"),
        ("[mpc]\nhorizon_predict = 2.5\n", "mpc.horizon_predict: got 2.5; expected an integer"),
        ("[mpc]\nbogus = 1\n", "mpc.bogus: unknown key"),
        ("[nope]\n", "nope: unknown table"),
        ("[observer]\nenabled = 1\n", "observer.enabled: got 1; expected true or false"),
        ("[disturbance]\nmodel = 'storm'\n", "disturbance.model: got 'storm'; allowed: none"),
        ("[mpc]\nu_max = [1.0]\n", "mpc.u_max: got [1.0]; expected a list of 2 numbers"),
        ("[mpc]\nrho = [10.0, -1.0]\n", "mpc.rho[1]: got -1.0; allowed range"),
        ("[mpc]\nhorizon_predict = 3\nhorizon_control = 4\n", "mpc.horizon_control: got 4"),
        ("[scenario]\ndt_s = 'fast'\n", "scenario.dt_s: got 'fast'; expected a float"),
        ("not toml [", "invalid TOML"),
    ],
)
def test_bad_values_name_the_field(text, needle):
    with pytest.raises(ConfigError) as exc:
        config.loads(text)
    assert needle in str(exc.value)
    assert "\n" not in str(exc.value)


def test_overrides():
    sc = config.load(
        "paper", ["observer.enabled=false", "disturbance.model=constant", "mpc.rho=[1.0, 2.0]"]
    )
    assert sc.observer.enabled is False
    assert sc.disturbance.model == "constant"
    assert sc.mpc.rho == (1.0, 2.0)
    again = config.loads(sc.source_toml, sc.overrides)
    assert again == sc
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        config.load("paper", ["observer.enabled"])
    with pytest.raises(ConfigError, match=r"solver\.tol: got 5\.0"):
        config.load("paper", ["solver.tol=5.0"])


def test_unknown_scenario_name_lists_shipped():
    with pytest.raises(ConfigError, match="paper-disturbed"):
        config.load("no-such-scenario")


def test_replace_validates_and_records_the_replaced_sections():
    import dataclasses

    sc = config.load("paper")
    four = config.replace(sc, fleet=dataclasses.replace(sc.fleet, count=4))
    assert four.fleet.count == 4
    assert config.loads(four.source_toml).fleet.count == 4  # what a recording keeps
    assert config.with_overrides(four, ["scenario.seed=3"]).fleet.count == 4
    with pytest.raises(config.ConfigError, match=r"fleet\.count"):
        config.replace(sc, fleet=dataclasses.replace(sc.fleet, count=0))
