"""Runs every test/rostest/*.test with rostest (its own master) and fails on any failed case.

Kept under pytest so that `make test` is one runner with one summary line. On a failure the
message leads with what the test itself said (the failures and errors in its rosunit XML, and
any table it wrote to ROS_LOG_DIR) before the tail of rostest's output, so a long log cannot
push the reason out of view.
"""
import os
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

TESTS = sorted(Path(__file__).parent.glob("*.test"))


def test_there_are_rostests():
    assert TESTS, "no .test files found"


def what_failed(home):
    """The failure and error texts of every rosunit result under ``home``, and any *.md table."""
    parts = []
    for xml in sorted(Path(home).rglob("rosunit-*.xml")):
        for case in ET.parse(xml).getroot().iter("testcase"):
            for bad in list(case.iter("failure")) + list(case.iter("error")):
                parts.append(f"{case.get('classname')}.{case.get('name')}: {bad.get('message') or ''}\n{bad.text or ''}")
    for table in sorted(Path(home).rglob("*.md")):
        parts.append(f"{table.name}:\n{table.read_text()}")
    return "\n".join(parts)


@pytest.mark.parametrize("launch", TESTS, ids=[t.stem for t in TESTS])
def test_rostest(launch, tmp_path):
    # ROS_HOME here: the test's rosunit XML lands in tmp_path/test_results, read back on failure.
    env = {**os.environ, "ROS_LOG_DIR": str(tmp_path), "ROS_HOME": str(tmp_path)}
    proc = subprocess.run(["rostest", "harvest_view_planning", launch.name], capture_output=True, text=True,
                          timeout=600, env=env)
    out = proc.stdout + proc.stderr
    if proc.returncode != 0 or "RESULT: SUCCESS" not in out:
        pytest.fail(f"{launch.name} failed (rc {proc.returncode}).\n{what_failed(tmp_path)[:12000]}\n"
                    f"--- rostest's last output ---\n{out[-4000:]}", pytrace=False)
