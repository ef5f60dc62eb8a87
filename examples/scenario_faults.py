"""Define a scenario in Python, drop 20 % of the UAVs' state messages, compare the errors.

Each follower tracks its predecessor's broadcast state; a lost broadcast leaves it to bridge
the gap from the last ones it received (swarm.control.pilot).
"""

import dataclasses

import swarm


def main() -> None:
    # Start from a shipped scenario; dotted overrides are validated like `swarm sim --set`.
    sc = swarm.load_scenario("paper-disturbed", {"scenario.duration_s": 120.0})
    # Scenarios are frozen dataclasses: replace a whole section (here a fourth UAV, which
    # spawns behind the last of the listed initial poses).
    sc = swarm.config.replace(sc, fleet=dataclasses.replace(sc.fleet, count=4))

    clean = swarm.simulate(sc)
    # The rule grammar of `swarm sim --fault`: drop each AgentState message with p = 0.2.
    hit = swarm.simulate(sc, faults=["drop:state:p=0.2"])

    dropped = hit.summary()["faults"]["injected"]["dropped"]
    print(
        f"{sc.scenario.name}: {sc.fleet.count} UAVs, {sc.ticks} ticks, "
        f"{dropped} state messages dropped"
    )
    print("uav  rms clean [m]  rms dropped [m]  ratio   (RMS over the second half)")
    for a, b in zip(clean.summary()["uavs"], hit.summary()["uavs"], strict=True):
        ra, rb = a["rms_error_second_half_m"], b["rms_error_second_half_m"]
        print(f"{a['id']:>3}  {ra:13.4f}  {rb:15.4f}  {rb / ra:5.2f}")
    print(
        f"min separation: clean {clean.summary()['min_separation_m']:.2f} m, "
        f"dropped {hit.summary()['min_separation_m']:.2f} m"
    )


if __name__ == "__main__":
    main()
