"""Runs last: no process started by the test suite may be left behind."""

import time

from conftest import STARTED, marked_processes


def test_no_process_started_by_the_suite_is_left():
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and (
        marked_processes() or any(p.poll() is None for p in STARTED)
    ):
        time.sleep(0.2)
    assert [p.pid for p in STARTED if p.poll() is None] == []
    assert marked_processes() == []
