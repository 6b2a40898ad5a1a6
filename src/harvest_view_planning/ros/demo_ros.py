"""Run launch/demo.launch from Python (``hvp demo``, ``make demo``, and ``hvp evaluate --ros``:
:func:`evaluate_ros`) and read back what it wrote.

roslaunch uses the ROS master at ``ROS_MASTER_URI`` when one is running and otherwise starts
its own there; ``private_master=True`` picks a free port instead, so that nothing else on the
machine sees (or disturbs) the run.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from ..experiments.evaluate import RVP_MAX_CONTROL_STEPS, EvalSpec, read_results, refuse_training_scenes
from ..experiments.demo import clear_demo_results
from ..errors import HvpError
from ..common.jsonio import dumps

#: Lines of roslaunch's output worth repeating when the launch fails.
_PROBLEMS = ("cannot start", "[FATAL]", "[ERROR]", "Traceback", "Error")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_demo_launch(out: str | Path, launch_args: dict | None = None, private_master: bool = False,
                    echo: bool = True, timeout_s: float | None = None, log_path: str | Path | None = None) -> dict:
    """Run demo.launch until demo_node has finished; returns {"summary", "rows", "out", "wall_time_s"}.

    Args:
        out: the run folder (made absolute; the nodes run in ~/.ros).
        launch_args: demo.launch args (episodes, seed, crop, ...), values as str() gives them.
        private_master: start roslaunch's master on a free port instead of ROS_MASTER_URI.
        echo: pass roslaunch's output through to stderr (it always goes to ``log_path`` too).
        timeout_s: wall-clock limit of the whole launch.
        log_path: where roslaunch's output is kept (default OUT/roslaunch.log).

    Raises:
        HvpError: the launch ended without writing summary.json; the message repeats roslaunch's
            error lines (e.g. planner_node's "cannot start: ... checkpoint file not found; ...").
    """
    out = Path(out).expanduser().resolve()
    out.mkdir(parents=True, exist_ok=True)
    clear_demo_results(out)  # roslaunch.log stays until roslaunch writes the new one
    args = {**(launch_args or {}), "out_dir": str(out)}
    cmd = ["roslaunch", "harvest_view_planning", "demo.launch"] + [f"{k}:={v}" for k, v in args.items()]
    env = dict(os.environ)
    if private_master:
        port = _free_port()
        env["ROS_MASTER_URI"] = f"http://127.0.0.1:{port}"
        cmd[1:1] = ["-p", str(port)]
    log_path = Path(log_path) if log_path else out / "roslaunch.log"
    t0 = time.perf_counter()
    problems: list[str] = []
    with open(log_path, "w") as log:
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1)

        def pump():
            for line in proc.stdout:
                log.write(line)
                if echo:
                    sys.stderr.write(line)
                if any(p in line for p in _PROBLEMS) and "ROSInterruptException" not in line:
                    problems.append(line.strip())
        reader = threading.Thread(target=pump, daemon=True)
        reader.start()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            problems.append(f"demo.launch ran past {timeout_s:.0f} s and was stopped")
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)  # as Ctrl-C: roslaunch stops its nodes cleanly
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            reader.join(timeout=5)
    if not (out / "summary.json").is_file():
        detail = "\n  ".join(problems[-8:]) or f"roslaunch exited with code {proc.returncode}"
        raise HvpError(f"demo.launch ended without results (full output: {log_path}):\n  {detail}")
    rows, summary = read_results(out)
    return {"summary": summary, "rows": rows, "out": str(out), "wall_time_s": round(time.perf_counter() - t0, 1)}


def evaluate_ros(spec: EvalSpec, width: int = 128, height: int = 96) -> tuple[dict, str]:
    """``hvp evaluate --ros``: ``spec``'s episodes through the live graph (demo.launch on a private
    master: sim_node, robot_state_publisher, ik_node, planner_node, demo_node judging each
    episode by the simulator's ground truth), the published images ``width`` x ``height``.
    ACT and random run at full speed; RVP runs paced to the wall clock, so that its planning
    time passes in simulated time as the in-process runner counts it (the arm waits while it
    plans). Returns the summary and the run folder (default out/evaluate_ros)."""
    if spec.planner not in ("act", "rvp", "random"):
        raise HvpError(f"--ros runs the planners planner_node hosts (act, rvp, random), not {spec.planner!r}: the "
                       "expert needs the simulator's ground truth; run it in-process (without --ros)")
    refuse_training_scenes(spec.scene_plan, spec.training_seeds)
    out = Path(spec.out or "out/evaluate_ros")
    rvp = spec.planner == "rvp"
    launch_args = {"episodes": spec.scenes, "split": spec.split, "seed": spec.seed, "crop": spec.crop,
                   "occlusion": spec.occlusion,
                   "density": spec.density or 0, "planner": spec.planner,
                   "max_steps": RVP_MAX_CONTROL_STEPS if rvp else spec.max_steps, "max_views": spec.max_steps,
                   "checkpoint": str(Path(spec.checkpoint).resolve()) if spec.checkpoint else "",
                   "real_time_factor": 1 if rvp else 0, "episode_timeout": 600 if rvp else 180,
                   "width": width, "height": height}
    result = run_demo_launch(out, launch_args, private_master=True, echo=False,
                             timeout_s=600 + (660 if rvp else 120) * spec.scenes)
    summary = {**result["summary"], "ros": True, "wall_time_s": result["wall_time_s"]}
    if rvp:  # as in-process: max_steps counts RVP's planning iterations
        summary.update(max_steps=spec.max_steps, runner_max_steps=RVP_MAX_CONTROL_STEPS)
        (Path(result["out"]) / "summary.json").write_text(dumps(summary, indent=2) + "\n")
    return summary, result["out"]
