"""Runs every test/rostest/*.test with rostest (its own master) and fails on any failed case.

Kept under pytest so that `make test` is one runner with one summary line.
"""
import subprocess
from pathlib import Path

import pytest

TESTS = sorted(Path(__file__).parent.glob("*.test"))


def test_there_are_rostests():
    assert TESTS, "no .test files found"


@pytest.mark.parametrize("launch", TESTS, ids=[t.stem for t in TESTS])
def test_rostest(launch, tmp_path):
    proc = subprocess.run(["rostest", "harvest_view_planning", launch.name], capture_output=True, text=True,
                          timeout=600, env={**__import__("os").environ, "ROS_LOG_DIR": str(tmp_path)})
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0 and "RESULT: SUCCESS" in out, out[-6000:]
