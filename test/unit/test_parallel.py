"""Episodes on Ray workers (parallel.run_episodes): the same rows and files as one process, a
worker that dies has its episode played again elsewhere, Ctrl-C keeps what finished.

The Ray tests share one two-node cluster on this machine (ray.cluster_utils.Cluster, each node
one CPU, on the loopback interface), as ``hvp evaluate --ray-address`` would use a real one;
the Ctrl-C test starts ``hvp evaluate --workers 2`` with a private local instance."""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from harvest_view_planning.experiments import evaluate as evaluate_module
from harvest_view_planning.experiments.collect import CollectSpec, collect
from harvest_view_planning.experiments.evaluate import EvalJob, EvalSpec, evaluate

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
WALL_CLOCK = {"wall_time_per_step_s"}  # a measurement, not a result: differs between any two runs
EVAL = dict(planner="random", scenes=4, max_steps=8)  # random: its walks draw from an episode counter


def rows_of(folder: Path) -> list[dict]:
    """The rows without their measurements: the times to the ideal view and to the stop less the
    planner's CPU time beyond the period that the runner added to them (``compute_overflow_s``,
    which a first torch call or a busy core can make differ between two runs)."""
    rows = []
    with open(folder / "episodes.csv", newline="") as f:
        for r in csv.DictReader(f):
            overflow = float(r.pop("compute_overflow_s"))
            for key in ("time_s", "time_to_stop_s"):
                r[key] = f"{float(r[key]) - overflow:.9f}"
            rows.append({k: v for k, v in r.items() if k not in WALL_CLOCK})
    return rows


def hdf5_contents(folder: Path) -> dict:
    import h5py
    out = {}
    for path in sorted(folder.glob("episode_*.hdf5")):
        with h5py.File(path, "r") as f:
            items = {}
            f.visititems(lambda name, obj: items.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None)
            attrs = {k: v for k, v in f.attrs.items() if k not in WALL_CLOCK}
            overflow = float(attrs.pop("compute_overflow_s", 0.0))  # as in rows_of
            for key in ("time_to_ideal_s", "time_to_stop_s"):
                if key in attrs:
                    attrs[key] = round(float(attrs[key]) - overflow, 9)
        out[path.name] = (items, attrs)
    return out


def assert_same_hdf5(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for name in a:
        (da, aa), (db, ab) = a[name], b[name]
        assert sorted(da) == sorted(db) and sorted(aa) == sorted(ab), name
        for key in da:
            assert same(da[key], db[key]), (name, key)
        for key in aa:
            assert same(aa[key], ab[key]), (name, key)


def summary_results(summary: dict) -> str:
    """A collection's summary without its measurements: the wall time, the worker count, and the
    mean time to the ideal view (a mean of times with the thinking time in them; the episodes'
    times are compared net of it, in their files)."""
    skip = ("out", "wall_time_s", "workers", "mean_time_to_ideal_s")
    return json.dumps({k: v for k, v in summary.items() if k not in skip}, sort_keys=True)


def same(x, y) -> bool:
    """Equal values, NaN equal to NaN (an episode that never reached an ideal view has no time)."""
    x, y = np.asarray(x), np.asarray(y)
    return np.array_equal(x, y, equal_nan=x.dtype.kind == "f" and y.dtype.kind == "f")


class DyingEvalJob(EvalJob):
    """EvalJob whose worker kills its own process (SIGKILL) when first handed episode 1."""

    def run(self, state, i):
        marker = Path(self.spec.out) / "worker_killed"
        if i == 1 and not marker.exists():
            marker.write_text(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)
        return super().run(state, i)


@pytest.fixture(scope="module")
def cluster():
    """Two Ray nodes of one CPU each on 127.0.0.1. Ray would rewrite a loopback address to the
    machine's own (RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 keeps it), and the workers import this
    module (DyingEvalJob) from PYTHONPATH."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
        mp.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))
        from ray._private import ray_constants
        from ray.cluster_utils import Cluster
        mp.setattr(ray_constants, "ENABLE_RAY_CLUSTER", False)
        node = {"num_cpus": 1, "node_ip_address": "127.0.0.1", "object_store_memory": 100 * 2 ** 20}
        c = Cluster(initialize_head=True, head_node_args={**node, "include_dashboard": False})
        c.add_node(**node)
        c.wait_for_nodes()
        yield c
        c.shutdown()


@pytest.fixture(scope="module")
def in_process(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval1")
    evaluate(EvalSpec(**EVAL, out=out), progress=False)
    return out


def test_in_process_runs_never_import_ray():
    code = ("import sys\nfrom harvest_view_planning import cli\nfrom harvest_view_planning.experiments import collect, evaluate\n"
            "from harvest_view_planning.common import parallel\n"
            "o = parallel.run_episodes(type('J', (), {'open': lambda s: 0, 'run': lambda s, st, i: i * i, "
            "'close': lambda s, st: None})(), 3, progress=False)\n"
            "assert o.in_order() == [0, 1, 4], o\nassert 'ray' not in sys.modules\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_evaluation_on_a_two_node_cluster_gives_the_in_process_rows(cluster, in_process, tmp_path):
    summary = evaluate(EvalSpec(**EVAL, out=tmp_path), progress=False, workers=2, address=cluster.address)
    assert summary["workers"] == 2 and summary["retried_episodes"] == []
    assert rows_of(tmp_path) == rows_of(in_process)
    assert (tmp_path / "summary.md").read_text().split("|")[:-3] == (in_process / "summary.md").read_text().split("|")[:-3]
    one, two = np.load(in_process / "trajectories.npz"), np.load(tmp_path / "trajectories.npz")
    assert list(one) == list(two) and all(np.array_equal(one[k], two[k]) for k in one)


def test_collection_on_workers_writes_the_in_process_files(cluster, tmp_path):
    spec = dict(episodes=4, seed=7, max_steps=6, noise=1.0)  # DART: labels and scales seeded per episode
    one = collect(CollectSpec(**spec, out=tmp_path / "one"), progress=False)
    two = collect(CollectSpec(**spec, out=tmp_path / "two"), progress=False, workers=2, address=cluster.address)
    assert_same_hdf5(hdf5_contents(tmp_path / "one"), hdf5_contents(tmp_path / "two"))
    assert len(hdf5_contents(tmp_path / "two")) == 4
    assert summary_results(one) == summary_results(two)


def test_detector_confidence_on_workers_gives_the_in_process_table(cluster, tmp_path):
    """hvp detect confidence --workers 2: each worker loads the detector, scores both ends of its
    episodes; the rows, the table and the example views are those of one process."""
    from harvest_view_planning.detector.confidence import ConfidenceSpec, run_confidence
    spec = dict(planner="random", scenes=3, max_steps=8, crop="pepper", examples=2)
    one = run_confidence(ConfidenceSpec(**spec, out=tmp_path / "one"), progress=False)
    two = run_confidence(ConfidenceSpec(**spec, out=tmp_path / "two"), progress=False, workers=2,
                         address=cluster.address)
    assert one["workers"] == 1 and two["workers"] == 2
    assert rows_of(tmp_path / "one") == rows_of(tmp_path / "two")
    assert len(rows_of(tmp_path / "one")) == 3 and "final_confidence" in rows_of(tmp_path / "one")[0]
    assert (tmp_path / "one" / "summary.md").read_text() == (tmp_path / "two" / "summary.md").read_text()
    assert (tmp_path / "two" / "examples.png").is_file()


def test_a_study_on_workers_gives_the_in_process_demonstrations_and_table(cluster, tmp_path):
    """hvp study crops --workers 2: the collection and the evaluation on workers, training in the
    driver; the same demonstrations, the same evaluation rows. Both trainings on one torch
    thread: building a policy sets one (make_planner), and a thread count of its own would
    train to other last digits."""
    import torch

    from harvest_view_planning.experiments.study import run_crops
    torch.set_num_threads(1)
    kw = dict(crops=("tomato",), demos=2, steps=3, scenes=2, seed=0)
    run_crops(tmp_path / "one", **kw)
    run_crops(tmp_path / "two", **kw, workers=2, address=cluster.address)
    assert_same_hdf5(hdf5_contents(tmp_path / "one" / "tomato" / "demos"), hdf5_contents(tmp_path / "two" / "tomato" / "demos"))
    assert rows_of(tmp_path / "one" / "tomato" / "eval") == rows_of(tmp_path / "two" / "tomato" / "eval")
    assert json.loads((tmp_path / "two" / "tomato" / "eval" / "summary.json").read_text())["workers"] == 2


def test_a_killed_worker_has_its_episode_retried_on_another(cluster, in_process, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(evaluate_module, "EvalJob", DyingEvalJob)
    summary = evaluate(EvalSpec(**EVAL, out=tmp_path), workers=2, address=cluster.address)
    killed = int((tmp_path / "worker_killed").read_text())
    assert killed != os.getpid()
    assert [r["episode"] for r in summary["retried_episodes"]] == [1]
    assert json.loads((tmp_path / "summary.json").read_text())["retried_episodes"][0]["seed"] == 1_000_001
    assert "episode 1 is retried on another worker" in capsys.readouterr().err
    assert rows_of(tmp_path) == rows_of(in_process)  # none lost, none twice, the same episodes


def test_ctrl_c_stops_the_workers_and_keeps_what_finished(tmp_path):
    """SIGINT once the first episode has come back: exit status 130, the finished rows written,
    summary.json marked interrupted, and the private Ray instance gone with its workers (each in
    a process group of its own, all in the run's session)."""
    out = tmp_path / "eval"
    cmd = [sys.executable, str(ROOT / "scripts" / "hvp"), "evaluate", "--planner", "random", "--scenes", "40",
           "--max-steps", "8", "--out", str(out), "--workers", "2"]
    # SIGINT as a terminal leaves it: a test runner started in the background by a shell without
    # job control (`make test &`) ignores SIGINT, its children inherit that, and Python then
    # installs no KeyboardInterrupt handler (the run went on to 40/40 after the Ctrl-C).
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    seen = b""
    while b"1/40" not in seen:  # tqdm's count: an episode has finished
        chunk = proc.stderr.read1(4096)
        assert chunk, seen.decode(errors="replace")[-2000:]
        seen += chunk
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole foreground group
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (seen + err).decode(errors="replace")[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and 1 <= summary["episodes"] < 40
    assert len(rows_of(out)) == summary["episodes"] == 40 - len(summary["episodes_missing"])
    left = subprocess.run(["pgrep", "-s", str(proc.pid)], capture_output=True, text=True).stdout.split()
    assert not left, f"processes of the interrupted run still alive: {left}"


def test_the_scaling_benchmark_replaces_its_own_section_only(tmp_path):
    from harvest_view_planning.experiments.bench import SCALING_BEGIN, write_scaling_md
    r = {"date": "2026-12-16", "machine": "2 cores", "load_average_start": 2.0, "load_average_end": 2.5, "workers": 2,
         "scenes": 20, "evaluate_1_s": 60.0, "evaluate_2_s": 40.0, "evaluate_speedup": 1.5, "train_samples": 100,
         "batch_size": 32, "train_1_steps_per_s": 4.0, "train_2_steps_per_s": 5.0, "train_speedup": 1.25,
         "train_steps": 40, "train_1_wall_s": 12.0, "train_2_wall_s": 15.0, "ray_init_s": 3.0, "ray_startup_s": 8.0,
         "evaluate_same_results": True, "reached": "17/20",
         "evaluate_1_cpu_s_per_episode": 1.5, "evaluate_2_cpu_s_per_episode": 1.6}
    md = tmp_path / "BENCHMARKS.md"
    md.write_text("# Benchmarks\n\nother text\n")
    write_scaling_md(md, r)
    write_scaling_md(md, {**r, "evaluate_speedup": 1.7})
    text = md.read_text()
    assert text.startswith("# Benchmarks\n\nother text\n") and text.count(SCALING_BEGIN) == 1
    assert "## Scaling out" in text and "**1.7x**" in text and "**1.5x**" not in text


@pytest.mark.parametrize("kind", ["dagger", "recovery"])
def test_dagger_and_recovery_collections_on_workers_write_the_in_process_files(cluster, tmp_path, kind):
    """hvp collect --dagger / --recovery (the shipped policy drives, the expert labels or takes
    over) on two workers: the same episode files as in one process."""
    from harvest_view_planning.act.shipped import shipped_checkpoint
    from harvest_view_planning.experiments.dagger import collect_dagger
    from harvest_view_planning.experiments.recovery import collect_recovery
    fn = {"dagger": collect_dagger, "recovery": collect_recovery}[kind]
    spec = dict(episodes=2, seed=400, max_steps=12, goal_depth=0.3)
    one = fn(CollectSpec(**spec, out=tmp_path / "one"), str(shipped_checkpoint()), progress=False)
    two = fn(CollectSpec(**spec, out=tmp_path / "two"), str(shipped_checkpoint()), progress=False, workers=2,
             address=cluster.address)
    written = hdf5_contents(tmp_path / "two")
    assert len(written) >= 1, two  # something to compare
    assert_same_hdf5(hdf5_contents(tmp_path / "one"), written)
    assert summary_results(one) == summary_results(two) and two["workers"] == 2


def test_stop_tuning_rollouts_on_workers_are_the_in_process_ones(cluster, tmp_path):
    """hvp tune-stop --workers 2: each worker switches its own policy's stop off and records what
    the stop rule saw at every step; the rollouts, in scene order, are those of one process."""
    from harvest_view_planning.experiments import stoptune
    one = stoptune.record(None, 3, max_steps=10, progress=False)
    two = stoptune.record(None, 3, max_steps=10, progress=False, workers=2, address=cluster.address)
    assert [r.seed for r in one] == [r.seed for r in two] == [900000, 900001, 900002]
    for a, b in zip(one, two):
        assert len(a.p_done) == 10  # the stop was off: every episode ran its whole budget
        assert np.array_equal(a.p_done, b.p_done) and np.array_equal(a.twist_norm, b.twist_norm)
        assert np.array_equal(a.ideal, b.ideal) and a.dt == b.dt
