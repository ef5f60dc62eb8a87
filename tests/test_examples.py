"""Every script in examples/ runs: a new example is tested as soon as it is in the folder.

Each runs as a user runs it (``python examples/NAME.py``, a fresh interpreter, no arguments,
in an empty working directory); its output is then checked: by a checker of its own below
when it has one, else only for exit code 0 and some output.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
TIMEOUT_S = 300  # a few seconds each; the first run of a changed install builds the kernels
NUMBER = r"[-+]?(?:\d+\.?\d*(?:[eE][-+]?\d+)?|inf|nan)"


def _numbers(line: str) -> list[float]:
    return [float(x) for x in re.findall(NUMBER, line)]


def check_simulate_paper(out: str, tmp: Path) -> None:
    import swarm

    rows = [_numbers(ln) for ln in out.splitlines() if re.match(r"^\s+\d+\s+\d", ln)]
    want = swarm.simulate("paper").summary()  # deterministic: the script's run, again
    assert [int(r[0]) for r in rows] == [u["id"] for u in want["uavs"]]
    for r, u in zip(rows, want["uavs"], strict=True):
        assert r[1] == pytest.approx(u["rms_error_m"], abs=1e-4)
        assert r[2] == pytest.approx(u["rms_error_second_half_m"], rel=1e-3, abs=1e-9)
        assert r[2] < r[1]  # the chain converged: the second half tracks better
    assert f"min separation {want['min_separation_m']:.2f} m" in out
    written = re.search(r"^wrote (.+\.png)$", out, re.M)
    assert written, out
    png = Path(written.group(1))
    assert png.is_relative_to(tmp)  # the default location, in the (test's) temp dir
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000  # three panels of lines


def check_solve_one_qp(out: str, tmp: Path) -> None:
    assert re.search(r"^status\s+SOLVED\b", out, re.M), out
    values = {m[1]: float(m[2]) for m in re.finditer(rf"^objective (\w+)\s+({NUMBER})", out, re.M)}
    assert set(values) == {"dnn", "exact"}
    assert math.isfinite(values["dnn"])
    assert values["dnn"] == pytest.approx(values["exact"], abs=1e-8)
    assert "(SOLVED)" in out.split("objective exact", 1)[1].splitlines()[0]
    residual = _numbers(re.search(r"^residual .*$", out, re.M).group(0))
    assert 0 <= residual[0] <= 1e-8 and 0 <= residual[1] <= 1e-8
    gap = re.search(rf"max \|x_dnn - x_exact\| = ({NUMBER})", out)
    assert gap and float(gap.group(1)) <= 1e-6


def check_scenario_faults(out: str, tmp: Path) -> None:
    head = re.search(r"(\d+) UAVs, (\d+) ticks, (\d+) state messages dropped", out)
    assert head, out
    n, ticks, dropped = (int(g) for g in head.groups())
    assert 0.1 * (n - 1) * ticks < dropped < 0.3 * n * ticks  # p = 0.2 of the broadcasts
    rows = [_numbers(ln) for ln in out.splitlines() if re.match(r"^\s+\d+\s+\d", ln)]
    assert [int(r[0]) for r in rows] == list(range(1, n + 1))
    for _, clean, hit, ratio in rows:
        assert 0 < clean < 1.0 and 0 < hit < 1.0  # both runs track (paper-disturbed)
        assert ratio == pytest.approx(hit / clean, abs=0.01)
    assert rows[0][1] == pytest.approx(rows[0][2], rel=1e-9)  # the leader receives no state


CHECKS = {
    "simulate_paper.py": check_simulate_paper,
    "solve_one_qp.py": check_solve_one_qp,
    "scenario_faults.py": check_scenario_faults,
}


def test_the_folder_holds_the_examples():
    assert {p.name for p in EXAMPLES} >= set(CHECKS)


@pytest.mark.parametrize("script", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_runs(script: Path, tmp_path: Path):
    text = script.read_text()
    assert len(text.splitlines()) < 60, "an example is short"
    assert text.startswith('"""') and 'if __name__ == "__main__":\n    main()' in text
    cwd, tmp = tmp_path / "cwd", tmp_path / "tmp"
    cwd.mkdir()
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp), "DISPLAY": ""}  # no display: a server, CI
    for name in ("MPLBACKEND", "WAYLAND_DISPLAY"):
        env.pop(name, None)
    done = subprocess.run(
        [sys.executable, str(script)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert "Traceback" not in done.stderr and done.stdout.strip()
    assert not list(cwd.iterdir()), "an example writes nothing into the working directory"
    check = CHECKS.get(script.name)
    if check is not None:
        check(done.stdout, tmp)
