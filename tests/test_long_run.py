"""A 40,000-tick lockstep run: no process grows with the run's length.

The plant kept every tick's truth and each UAV's telemetry for its summary (69 -> 123 MB RSS
over this run, about 0.7 KB per UAV-tick); it keeps running statistics now
(swarm.model.running). The run is what ``swarm up paper --set scenario.duration_s=20000
--no-record`` starts: a router, the plant and three agents on loopback, lockstep.
"""

from __future__ import annotations

import json
import threading

import pytest
from conftest import proc_status_kib, start, stop

pytestmark = [pytest.mark.zenoh, pytest.mark.slow, pytest.mark.security]

DURATION_S = 20_000  # 40,000 ticks of 0.5 s
GROWTH_MAX_KB = 10 * 1024


@pytest.mark.timeout(1200)
def test_a_40000_tick_run_does_not_grow_any_process(router):
    run_id = "longrun"
    plant = start("plant", "paper", "--set", f"scenario.duration_s={DURATION_S}", "--connect",
                  router, "--run-id", run_id, "--progress")  # fmt: skip
    agents = [
        start("agent", "--role", role, "--connect", router, "--run-id", run_id)
        for role in ("leader", "follower", "follower")
    ]
    procs = {"plant": plant} | {f"agent-{i + 1}": a for i, a in enumerate(agents)}
    samples: dict[str, dict[str, int]] = {"25%": {}, "100%": {}}
    summary: list[dict] = []
    total = 2 * DURATION_S

    def read_plant() -> None:
        for line in plant.stdout:
            if line.startswith("PROGRESS "):
                k = int(line.split()[1])
                at = "25%" if k == total // 4 else "100%" if k == total else None
                if at is not None:
                    for name, p in procs.items():
                        samples[at][name] = proc_status_kib(p.pid)
            elif line.startswith("SUMMARY "):
                summary.append(json.loads(line[len("SUMMARY ") :]))

    reader = threading.Thread(target=read_plant, daemon=True)
    reader.start()
    codes = {}
    try:
        plant.wait(timeout=1100)
        for name, p in procs.items():  # the agents leave on the plant's summary
            p.wait(timeout=60)
            codes[name] = p.returncode
    finally:
        for p in procs.values():
            stop(p)
    reader.join(10)
    growth = {n: samples["100%"].get(n, 0) - samples["25%"].get(n, 0) for n in procs}
    print("RSS kB at 25 % and at the end:", samples, "growth:", growth)
    assert codes == dict.fromkeys(procs, 0), (codes, plant.stderr.read()[-3000:])
    assert summary and summary[0]["ticks"] == total
    assert summary[0]["command_misses"] == 0
    assert set(samples["25%"]) == set(procs) == set(samples["100%"]), samples
    for name, kb in growth.items():
        assert kb <= GROWTH_MAX_KB, f"{name} grew {kb} kB over the run: {samples}"
