"""A scenario whose per-tick arrays would not fit in memory is one ConfigError before anything is
allocated: `swarm.load_scenario`, `swarm.simulate` and `swarm sim` (exit 2, one line)."""

from __future__ import annotations

import os
import re
import resource
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import swarm
from swarm.config import scenario as sc_mod
from swarm.config.scenario import BYTES_PER_UAV_TICK, MEMORY_LIMIT_ENV, ConfigError

pytestmark = pytest.mark.security

ROOT = Path(__file__).resolve().parents[1]
# Each value in range, together 1e9 ticks x 3 UAVs: 1.5e12 B at 512 B per UAV-tick (hand: 1e6 /
# 1e-3 = 1e9 ticks; x 3 = 3e9 UAV-ticks; x 512 = 1.536e12 B = 1.40 TiB), more than any machine.
HUGE = ["scenario.duration_s=1e6", "scenario.dt_s=0.001"]


def test_load_scenario_names_the_fields_and_the_sizes():
    with pytest.raises(ConfigError) as info:
        swarm.load_scenario("paper", HUGE)
    text = str(info.value)
    assert "\n" not in text
    assert text.startswith("scenario.duration_s / scenario.dt_s x fleet.count = ")
    assert "1,000,000 s / 0.001 s x 3 = 3e+09 UAV-ticks" in text
    assert "~1.4 TiB" in text and "the limit is" in text and MEMORY_LIMIT_ENV in text


def test_simulate_raises_before_allocating():
    """The same through swarm.simulate (a name and overrides loaded inside): peak RSS grows by
    far less than the 1.4 TiB the arrays would need (no array was made)."""
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(ConfigError, match=r"UAV-ticks needs ~1\.4 TiB"):
        swarm.simulate(swarm.load_scenario("paper", HUGE))
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 100 * 1024  # KiB


def test_the_limit_is_the_boundary(monkeypatch):
    """With the limit set to 1 MiB: 2048 UAV-ticks (1 MiB / 512 B, by hand) pass, one more tick
    of 3 UAVs does not."""
    monkeypatch.setenv(MEMORY_LIMIT_ENV, str(1 / 1024))  # GiB: 1 MiB
    assert sc_mod.memory_limit_bytes() == 2**20
    fits = 2**20 // BYTES_PER_UAV_TICK  # 2048 UAV-ticks
    assert swarm.load_scenario("paper", {"fleet.count": 4, "scenario.duration_s": 256}).ticks == 512
    assert fits == 512 * 4
    with pytest.raises(ConfigError, match=rf"the limit is 1 MiB \(set by {MEMORY_LIMIT_ENV}\)"):
        swarm.load_scenario("paper", {"fleet.count": 4, "scenario.duration_s": 256.5})


def test_a_bad_limit_is_a_config_error(monkeypatch):
    monkeypatch.setenv(MEMORY_LIMIT_ENV, "lots")
    with pytest.raises(ConfigError, match=f"{MEMORY_LIMIT_ENV}: got 'lots'"):
        swarm.load_scenario("paper")


def test_the_default_limit_is_half_the_physical_memory(monkeypatch):
    monkeypatch.delenv(MEMORY_LIMIT_ENV, raising=False)
    meminfo = Path("/proc/meminfo").read_text()
    total_kib = int(re.search(r"MemTotal:\s+(\d+) kB", meminfo).group(1))
    # /proc/meminfo's total leaves out the kernel's own reserve: within 5 % of sysconf's
    assert abs(sc_mod.memory_limit_bytes() - total_kib * 1024 / 2) < 0.05 * total_kib * 1024


def test_swarm_sim_exits_2_with_one_line(tmp_path):
    args = ["sim", "paper", "--quiet", "--out", str(tmp_path)]
    for o in HUGE:
        args += ["--set", o]
    run = subprocess.run(
        [sys.executable, "-m", "swarm", *args], capture_output=True, text=True, timeout=600,
        cwd=ROOT, env={**os.environ, "SWARM_KERNELS": "auto"},
    )  # fmt: skip
    assert run.returncode == 2, run.stderr[-2000:]
    errors = [ln for ln in run.stderr.splitlines() if ln.startswith("swarm: error: ")]
    assert len(errors) == 1 and "Traceback" not in run.stderr, run.stderr
    assert "scenario.duration_s / scenario.dt_s x fleet.count" in errors[0]
    assert not list(tmp_path.iterdir())  # nothing written


def test_a_recording_of_forged_ticks_without_a_scenario_is_refused(tmp_path):
    """No scenario in the file: the (tick, UAV) grid is bounded by the messages read (a 6 KB
    file with tick 5e8 would need 150 GB of arrays)."""
    code = textwrap.dedent(
        """
        import sys
        from swarm.recording.writer import McapRecorder
        from swarm.wire import messages as sm
        with McapRecorder(sys.argv[1], metadata={}) as rec:
            for k in (0, 1, 2, 500_000_000):
                rec.write("/uav/1/measurement", sm.new(sm.Measurement, "x", k, k, 1), 10**9 + k)
        """
    )
    path = tmp_path / "forged.mcap"
    subprocess.run([sys.executable, "-c", code, str(path)], check=True, timeout=120, cwd=ROOT)
    from swarm.recording.arrays import RecordingError, load_recording

    with pytest.raises(RecordingError, match=r"ticks 0\.\.500000000 x 1 UAV ids .* forged"):
        load_recording(path)
