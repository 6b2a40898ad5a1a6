import json

import pytest

from harvest_view_planning.cli import main


def test_hvp_scene_json_and_pngs(tmp_path, capsys):
    assert main(["scene", "--seed", "3", "--crop", "lemon", "--out", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("visible_fraction", "in_frame", "ideal_view", "distance_m"):
        assert key in out
    assert out["visible_fraction"] < 0.6 and not out["ideal_view"]
    for name in ("rgb", "depth", "segmentation", "panel"):
        assert (tmp_path / f"{name}.png").stat().st_size > 1000


def test_hvp_fk_json(capsys):
    assert main(["fk", "0", "-1.5708", "0", "-1.5708", "0", "0", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["tool0"]) >= {"position", "orientation_xyzw"} and len(out["camera"]["position"]) == 3
    # Arm straight up: tool0 is a2 + a3 above the shoulder, offset by d4 and d6.
    assert out["tool0"]["position"][2] == pytest.approx(0.1625 + 0.425 + 0.3922 + 0.0997, abs=1e-3)


def test_hvp_errors_are_clear(capsys):
    assert main(["fk", "0", "0", "9", "0", "0", "0"]) == 1
    assert "outside its limits" in capsys.readouterr().err
    assert main(["scene", "--seed", "3", "--viewpoint", "500", "--out", "/tmp/hvp-unused"]) == 1
    assert "index 500 does not exist" in capsys.readouterr().err


def test_hvp_ik_json_round_trips_with_fk(capsys):
    assert main(["fk", "-0.6", "-1.9", "2.3", "-0.3", "0.9", "-1.6", "--json"]) == 0
    cam = json.loads(capsys.readouterr().out)["camera"]
    assert main(["ik", *map(str, cam["position"] + cam["orientation_xyzw"]), "--seed-joints",
                 "-0.5", "-1.8", "2.2", "-0.2", "1.0", "-1.5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["success"] and out["position_error_m"] < 1e-4 and len(out["joints"]) == 6
    assert out["joints"] == pytest.approx([-0.6, -1.9, 2.3, -0.3, 0.9, -1.6], abs=1e-3)
    assert main(["ik", "3", "0", "0", "0", "0", "0", "1", "--json"]) == 1
    assert json.loads(capsys.readouterr().out)["success"] is False


def test_exit_status_tells_usage_errors_from_run_time_errors(capsys):
    with pytest.raises(SystemExit) as usage:
        main(["evaluate", "--scenes", "many"])  # argparse: a usage error
    assert usage.value.code == 2
    assert main(["fk", "0", "0", "9", "0", "0", "0"]) == 1  # a run-time error, with its reason
    assert "error:" in capsys.readouterr().err


def test_version_and_json_help(capsys):
    import re
    from pathlib import Path
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    want = re.search(r"<version>([^<]+)</version>", (Path(__file__).parents[2] / "package.xml").read_text()).group(1)
    assert capsys.readouterr().out.strip() == f"hvp (harvest_view_planning) {want}"
    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    assert "one JSON object on stdout" in capsys.readouterr().out


def test_ctrl_c_ends_a_long_command_without_a_traceback_and_keeps_finished_files(tmp_path):
    """SIGINT to hvp collect once its first episode file is written: exit 130, one line, no
    traceback, and every episode file it finished loads."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    from harvest_view_planning.episodes.dataset import load_dataset
    out = tmp_path / "demos"
    hvp = Path(__file__).parents[2] / "scripts" / "hvp"
    # As a shell in a terminal starts it: SIGINT at its default. A runner that starts the suite in
    # the background leaves SIGINT ignored, which a child inherits (Python then installs no
    # KeyboardInterrupt handler at all).
    proc = subprocess.Popen([sys.executable, str(hvp), "collect", "--episodes", "50",
                             "--out", str(out)], stderr=subprocess.PIPE, text=True, env=os.environ.copy(),
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 300
    while not list(out.glob("episode_*.hdf5")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert proc.poll() is None, proc.stderr.read()
    proc.send_signal(signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 130, err[-2000:]
    assert "Traceback" not in err and "interrupted" in err
    assert len(load_dataset(out)) >= 1


@pytest.mark.parametrize("flag", ["--dagger", "--recovery"])
def test_collect_with_the_policy_driving_refuses_bags_and_ros(flag, tmp_path, capsys):
    def refused(args, why):
        assert main(["collect", *args, "--episodes", "1", "--out", str(tmp_path)]) == 1
        assert why in capsys.readouterr().err
    for extra in ("--bags", "--ros"):
        refused([flag, "models/act_pepper.pt", extra], f"{flag} runs its episodes here or on --workers and writes HDF5 only")
    refused(["--dagger", "a.pt", "--recovery", "b.pt"], "choose one of --recovery and --dagger")
    assert not any(tmp_path.iterdir())  # nothing written


@pytest.mark.parametrize("args, why", [
    (["--disturbance-m", "0.06"], "give --disturbance too"),
    (["--offset-start-s", "1"], "give --disturbance too"),
    (["--disturbance", "sway", "--offset-start-s", "1"], "--disturbance sway moves no target"),
    (["--disturbance", "offset", "--disturbance-m", "0.5", "--split", "val"], "--disturbance-m) must be in [0, 0.2] m, got 0.5"),
])
def test_evaluate_refuses_disturbance_sizes_that_say_nothing_or_too_much(args, why, capsys):
    assert main(["evaluate", "--planner", "random", "--scenes", "1", *args]) == 1
    assert why in capsys.readouterr().err


def test_offset_start_reads_seconds_or_a_range_and_refuses_what_is_neither(capsys):
    from harvest_view_planning.cli import offset_start_arg
    assert offset_start_arg("1") == 1.0 and offset_start_arg("0.1:1.5") == (0.1, 1.5)
    for text, why in (("1.5:0.1", "0 <= lo <= hi <= 10 s"), ("soon", "expected seconds (1.0) or a range LO:HI"),
                      ("0.1:0.5:0.9", "expected seconds (1.0) or a range LO:HI"), ("11", "must be in [0, 10] s")):
        with pytest.raises(SystemExit) as exit_:  # a usage error (argparse)
            main(["evaluate", "--planner", "random", "--scenes", "1", "--disturbance", "offset", "--offset-start-s", text])
        assert exit_.value.code == 2 and why in capsys.readouterr().err


@pytest.mark.parametrize("override", [["--done-threshold", "0.7"], ["--done-patience", "3"], ["--done-max-twist", "0.05"],
                                      ["--done-run-on", "2"], ["--refusal-backoff", "0.5"], ["--refusal-hold", "3"],
                                      ["--creep-floor", "0.01"],
                                      ["--disturbance", "sway"], ["--ablate", "zero-dp"]])
def test_evaluate_through_ros_refuses_what_only_the_in_process_runner_does(override, capsys):
    """planner_node runs the checkpoint as shipped: a stop-rule override through --ros would be ignored."""
    assert main(["evaluate", "--ros", "--scenes", "1", *override]) == 1
    assert "in-process only" in capsys.readouterr().err


def test_only_the_expert_tracks_a_target_and_only_in_process(capsys):
    assert main(["evaluate", "--planner", "random", "--scenes", "1", "--expert-track-target"]) == 1
    assert "--planner random is not it" in capsys.readouterr().err
    assert main(["collect", "--ros", "--episodes", "1", "--track-target", "--out", "/tmp/never_written"]) == 1
    assert "in-process only" in capsys.readouterr().err
    assert main(["collect", "--dagger", "a.pt", "--episodes", "1", "--track-target", "--out", "/tmp/never_written"]) == 1
    assert "not built for --dagger" in capsys.readouterr().err


def test_the_feedback_expert_is_for_in_process_demonstrations_only(tmp_path, capsys):
    out = tmp_path / "never_written"

    def refused(args, why):
        assert main(["collect", *args, "--episodes", "1", "--expert", "feedback", "--out", str(out)]) == 1
        assert why in capsys.readouterr().err
    refused(["--ros"], "in-process only")
    refused(["--dagger", "a.pt"], "--dagger labels with the path expert's own rules: no --expert feedback")
    refused(["--recovery", "a.pt"], "--recovery labels with the path expert's own rules")
    refused(["--track-target"], "--expert feedback always heads for the target where it is now")
    assert not out.exists()
