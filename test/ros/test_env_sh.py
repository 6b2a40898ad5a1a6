"""env.sh passes a command's own options through (catkin's setup.sh must not see them)."""
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_help_reaches_hvp_through_env_sh():
    proc = subprocess.run([str(ROOT / "env.sh"), "hvp", "evaluate", "--help"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "--planner {act,rvp,random,expert}" in proc.stdout
